"""Cartilage layers as one-element-thick wedge (pentahedron) solids.

The IR gives a layer as surface points with normals and thicknesses.  The
surface patch is triangulated (the bone mesh's own faces when the points are
its vertices, else a Delaunay triangulation in the patch's tangent plane), and
each triangle is extruded along the point normals by the local thickness.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

MIN_THICKNESS = 0.05  # mm: thinner layer points are raised to this so no wedge is flat


@dataclass(frozen=True)
class LayerMesh:
    inner: np.ndarray  # (n, 3) points on the bone surface
    outer: np.ndarray  # (n, 3) inner + thickness * normal
    triangles: np.ndarray  # (m, 3) indices into inner/outer, wound along the normals
    n_thickened: int  # points raised to MIN_THICKNESS


def triangulate_patch(points: np.ndarray, normals: np.ndarray,
                      mesh_vertices: np.ndarray | None = None,
                      mesh_faces: np.ndarray | None = None) -> np.ndarray:
    """Triangles over the layer points, oriented so their normals follow `normals`."""
    tris = _faces_from_mesh(points, mesh_vertices, mesh_faces)
    if tris is None or len(tris) == 0:
        tris = _delaunay_in_tangent_plane(points, normals)
    return _orient(points, normals, tris)


def _faces_from_mesh(points, vertices, faces):
    """Bone-mesh faces whose three vertices are all layer points (None if points are not vertices)."""
    if vertices is None or faces is None or len(points) < 3:
        return None
    dist, idx = cKDTree(points).query(vertices, distance_upper_bound=1e-6)
    hit = np.isfinite(dist)
    if hit.sum() < 0.9 * len(points):
        return None
    vertex_to_point = np.full(len(vertices), -1)
    vertex_to_point[hit] = idx[hit]
    mapped = vertex_to_point[np.asarray(faces)]
    return mapped[(mapped >= 0).all(axis=1)]


def _delaunay_in_tangent_plane(points, normals):
    centred = points - points.mean(axis=0)
    n_mean = normals.mean(axis=0)
    n_mean /= np.linalg.norm(n_mean)
    u = np.linalg.svd(centred - np.outer(centred @ n_mean, n_mean))[2][0]
    v = np.cross(n_mean, u)
    uv = np.column_stack([centred @ u, centred @ v])
    tris = Delaunay(uv).simplices
    # Drop triangles that bridge across the patch boundary or a concavity.
    edges = np.linalg.norm(points[tris] - points[np.roll(tris, 1, axis=1)], axis=2).max(axis=1)
    spacing = np.median(cKDTree(points).query(points, k=2)[0][:, 1])
    return tris[edges <= 3.0 * spacing]


def _orient(points, normals, tris):
    a, b, c = (points[tris[:, k]] for k in range(3))
    face_n = np.cross(b - a, c - a)
    keep = np.linalg.norm(face_n, axis=1) > 1e-10
    tris, face_n = tris[keep], face_n[keep]
    flip = np.einsum("ij,ij->i", face_n, normals[tris].sum(axis=1)) < 0
    tris = tris.copy()
    tris[flip] = tris[flip][:, [0, 2, 1]]
    return tris


def extrude(points, normals, thickness, triangles) -> LayerMesh:
    """Outer surface = inner points moved along the unit normals by the thickness."""
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    t = np.maximum(thickness, MIN_THICKNESS)
    outer = points + n * t[:, None]
    return LayerMesh(points, outer, triangles, int((thickness < MIN_THICKNESS).sum()))


def wedge_nodes(tri: np.ndarray, n_points: int) -> list[int]:
    """0-based node indices of the wedge in LS-DYNA's 8-node order N1 N2 N3 N4 N5 N5 N6 N6.

    Inner triangle (a, b, c), outer (a', b', c'): N1=a N2=b N3=b' N4=a' N5=c N6=c'.
    Outer index k is stored as n_points + k.  With (a, b, c) wound along the
    outward normal this ordering has a negative Jacobian, so b and c swap.
    """
    a, c, b = (int(i) for i in tri)
    return [a, b, b + n_points, a + n_points, c, c, c + n_points, c + n_points]


_GAUSS = np.array([-1.0, 1.0]) / np.sqrt(3.0)
_XI = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float)


def hexa_volume(xyz: np.ndarray) -> float:
    """Signed volume of an 8-node (possibly degenerate) hexahedron, 2x2x2 Gauss rule.

    Positive for LS-DYNA's node order; a wedge written with repeated nodes
    gets its true volume, so the same function checks tets, wedges and hexes.
    """
    vol = 0.0
    for g1 in _GAUSS:
        for g2 in _GAUSS:
            for g3 in _GAUSS:
                g = np.array([g1, g2, g3])
                dN = np.empty((8, 3))
                for k in range(3):
                    others = [m for m in range(3) if m != k]
                    dN[:, k] = _XI[:, k] / 8.0 * np.prod(1.0 + _XI[:, others] * g[others], axis=1)
                vol += np.linalg.det(xyz.T @ dN)
    return float(vol)

"""Where a hypothesised structure could attach: sites from the bone meshes.

A missing ligament between two bones is placed where they come close (within
a gap window typical of the structure), at a few well-separated regions of
that zone; points are mesh vertices (mesh coordinates, as spec sites use).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.spatial import cKDTree

from anklelang.geometry.meshes import load_mesh
from anklelang.model import Model

DISTAL_ZONE = 70.0  # mm of a long bone (tibia, fibula) above its distal tip that may hold a site
LONG_BONES = ("tibia", "fibula")


@lru_cache(maxsize=32)
def _vertices(path: str, long_bone: bool) -> np.ndarray:
    v = np.asarray(load_mesh(path).vertices, float)
    if long_bone:
        v = v[v[:, 2] < v[:, 2].min() + DISTAL_ZONE]
    return v


def candidate_sites(model: Model, a: str, b: str, window: tuple[float, float], k: int) -> list[dict]:
    va = _vertices(model.bone(a).mesh_file, a in LONG_BONES)
    vb = _vertices(model.bone(b).mesh_file, b in LONG_BONES)
    dist, idx = cKDTree(vb).query(va)
    sel = (dist >= window[0]) & (dist <= window[1])
    if sel.sum() < k:
        return []
    pts = va[sel]
    if k == 1:
        labels = np.zeros(len(pts), int)
        centres = pts.mean(axis=0, keepdims=True)
    else:
        centres, labels = kmeans2(pts, k, seed=0, minit="++")
    out = []
    for c in range(len(centres)):
        members = np.flatnonzero(labels == c)
        if members.size == 0:
            continue
        m = members[np.argmin(np.linalg.norm(pts[members] - centres[c], axis=1))]
        ia = np.flatnonzero(sel)[m]
        pa, pb = va[ia], vb[idx[ia]]
        fiber = pb - pa
        fiber = fiber / max(np.linalg.norm(fiber), 1e-9)
        e = np.eye(3)[int(np.argmin(np.abs(fiber)))]
        along = np.cross(fiber, e)
        along /= np.linalg.norm(along)
        spread = np.sqrt(np.mean(np.sum((pts[members] - centres[c]) ** 2, axis=1)))
        out.append({"point_a": tuple(float(x) for x in pa), "point_b": tuple(float(x) for x in pb),
                    "along": tuple(float(x) for x in along), "gap": float(dist[ia]),
                    "zone_size": int(members.size), "zone_radius": float(spread)})
    out.sort(key=lambda s: -s["zone_size"])
    return out


def posterior_world(model: Model) -> np.ndarray:
    """The mesh frame's posterior direction (+Y of BodyParts3D, LPS) in the world frame."""
    R = model.bone(model.ground).T[:3, :3]
    d = R @ np.array([0.0, 1.0, 0.0])
    return d / np.linalg.norm(d)


def achilles_insertion(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(mesh point, world point) of the posterior calcaneal tuberosity: the most posterior vertices."""
    bone = model.bone("calcaneus")
    v = _vertices(bone.mesh_file, False)
    y = v[:, 1]
    tip = v[y >= y.max() - 3.0].mean(axis=0)
    p = v[np.argmin(np.linalg.norm(v - tip, axis=1))]
    w = bone.T @ np.append(p, 1.0)
    return p, w[:3]

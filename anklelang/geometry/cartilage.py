"""Cartilage layers on articular regions, sized to close the joint gap.

The meshes have no cartilage and their joints touch or slightly overlap (see
meshes/SOURCE.md).  A layer is a set of surface samples of one bone facing
the opposing bone, each with an outward normal, an area and a thickness.
With automatic thickness each of the two facing layers takes half of the
local gap minus residual/2, so the pair leaves `residual` mm between them
wherever the gap lies within [2*min_thickness + residual, 2*max_thickness +
residual]; smaller gaps start slightly pre-compressed, larger ones stay open.
The gap is the closest-point distance, which is not exactly symmetric
between the two bones where their surfaces are not parallel (joint margins).
"""
from __future__ import annotations

import numpy as np
import trimesh

from anklelang.geometry.closest import SurfaceIndex

MIN_THICKNESS = 0.3  # mm: an automatic layer is never thinner (a thinner max_thickness is an error in the spec)


def auto_thickness(gap, residual: float, min_thickness: float, max_thickness: float) -> np.ndarray:
    """Half the local gap minus residual/2, clipped to [min_thickness, max_thickness]."""
    return np.clip((np.asarray(gap, float) - residual) / 2.0, min_thickness, max_thickness)


def _candidate_faces(mesh: trimesh.Trimesh, opposing: SurfaceIndex, within: float) -> np.ndarray:
    """Faces that may hold a point closer than `within`: the signed distance is
    1-Lipschitz, so some vertex of such a face is within within + longest edge."""
    _, dv, _, _ = opposing.nearest(mesh.vertices)
    tri_d = dv[mesh.faces].min(axis=1)
    edges = np.asarray(mesh.triangles, float)
    longest = np.max(np.linalg.norm(edges - np.roll(edges, 1, axis=1), axis=2), axis=1)
    return np.nonzero(tri_d < within + longest)[0]


def _region(mesh, opposing: SurfaceIndex, within, spacing, facing_cos, exclude_above_z):
    """Subdivided surface pieces of `mesh` facing `opposing` within `within` mm."""
    cand = _candidate_faces(mesh, opposing, within)
    if len(cand) == 0:
        raise ValueError(f"no part of the bone surface lies within {within} mm of the opposing bone")
    sv, sf, parent = trimesh.remesh.subdivide_to_size(
        np.asarray(mesh.vertices, float), np.asarray(mesh.faces)[cand], max_edge=spacing,
        return_index=True)
    tri = sv[sf]
    centers = tri.mean(axis=1)
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    normals = np.asarray(mesh.face_normals, float)[cand][parent]
    _, gap, _, n_opp = opposing.nearest(centers)
    keep = (gap < within) & (np.einsum("ij,ij->i", normals, n_opp) <= -facing_cos)
    if exclude_above_z is not None:
        keep &= centers[:, 2] <= exclude_above_z
    if not keep.any():
        raise ValueError(f"no part of the bone surface within {within} mm faces the opposing bone")
    return centers[keep], normals[keep], areas[keep], gap[keep]


def build_layer(mesh: trimesh.Trimesh, opposing_mesh: trimesh.Trimesh, within: float,
                thickness: float | None = None, max_thickness: float = 3.0,
                residual: float = 0.1, min_thickness: float = MIN_THICKNESS,
                exclude_above_z: float | None = None, *, spacing: float = 1.0,
                facing_cos: float = 0.5, opposing_thickness: float | None = None) -> dict:
    """A cartilage layer on `mesh` facing `opposing_mesh` (same coordinates, mm).

    Region: pieces of `mesh` (faces subdivided to <= `spacing` mm edges) whose
    centre has signed distance to the opposing bone < `within` and whose
    normal faces the opposing surface (n . n_opposing <= -facing_cos).
    exclude_above_z drops pieces whose centre has z above it, in the given
    coordinates (e.g. a crop cap).
    Automatic thickness: auto_thickness() of the local gap when the opposing
    layer is automatic too; if opposing_thickness is given (0 = bare bone),
    the gap minus residual minus that thickness, clipped the same way.
    Returns points (k,3), normals (k,3), areas (k,), thickness (k,), gap (k,)
    (bone-to-bone signed distance), gap_before (min gap) and gap_after (min of
    gap - own thickness - opposing thickness, the opposing layer following
    the automatic rule unless opposing_thickness is given).
    """
    if within <= 0:
        raise ValueError(f"cartilage 'within' must be > 0 mm, got {within}")
    if not 0 < min_thickness <= max_thickness:
        raise ValueError("cartilage thickness bounds must satisfy 0 < min_thickness <= max_thickness")
    if thickness is not None and thickness <= 0:
        raise ValueError(f"cartilage thickness must be > 0 mm, got {thickness}")
    if residual < 0:
        raise ValueError("cartilage residual gap must be >= 0")
    opp = SurfaceIndex.of(opposing_mesh)
    pts, normals, areas, gap = _region(mesh, opp, within, spacing, facing_cos, exclude_above_z)
    if opposing_thickness is None:
        auto = auto_thickness(gap, residual, min_thickness, max_thickness)
        t_opp = auto
    else:  # the opposing layer is fixed (0 = bare bone): fill what it leaves
        t_opp = np.full(len(gap), float(opposing_thickness))
        auto = np.clip(gap - residual - t_opp, min_thickness, max_thickness)
    t = auto if thickness is None else np.full(len(gap), float(thickness))
    return dict(points=pts, normals=normals, areas=areas, thickness=t, gap=gap,
                gap_before=float(gap.min()), gap_after=float((gap - t - t_opp).min()))

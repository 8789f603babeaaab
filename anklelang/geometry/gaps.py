"""Bone-to-bone joint gaps and interpenetration (method of meshes/SOURCE.md section 6).

Points on each surface (all vertices plus area-weighted random samples) get
their exact signed distance to the other bone (negative = inside it); both
directions are measured and the minimum taken.
"""
from __future__ import annotations

import numpy as np
import trimesh

from anklelang.geometry.closest import SurfaceIndex


def sample_surface(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> np.ndarray:
    """`count` area-weighted uniform random points on the surface (reproducible)."""
    rng = np.random.default_rng(seed)
    area = np.asarray(mesh.area_faces, float)
    faces = rng.choice(len(area), size=int(count), p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    u, v, w = 1.0 - s, s * (1.0 - r2), s * r2
    tri = np.asarray(mesh.triangles, float)[faces]
    return tri[:, 0] * u[:, None] + tri[:, 1] * v[:, None] + tri[:, 2] * w[:, None]


def joint_gap(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, samples: int = 20000,
              seed: int = 0) -> dict:
    """Gap between two bones given in the same coordinates.

    Returns min_gap (mm, negative = interpenetration), max_penetration (>= 0),
    area_within_1mm / area_within_2mm (mm^2 of bone A whose signed distance to
    B is below 1 / 2 mm, including overlap) and closest_point (where min_gap
    occurs, on whichever surface attains it).
    """
    if samples < 1:
        raise ValueError("samples must be >= 1")
    ia, ib = SurfaceIndex.of(mesh_a), SurfaceIndex.of(mesh_b)
    sa = sample_surface(mesh_a, samples, seed)
    sb = sample_surface(mesh_b, samples, seed + 1)
    pa = np.vstack([np.asarray(mesh_a.vertices, float), sa])
    pb = np.vstack([np.asarray(mesh_b.vertices, float), sb])
    _, da, _, _ = ib.nearest(pa)
    _, db, _, _ = ia.nearest(pb)
    ka, kb = int(np.argmin(da)), int(np.argmin(db))
    if da[ka] <= db[kb]:
        gap, where = float(da[ka]), pa[ka]
    else:
        gap, where = float(db[kb]), pb[kb]
    d_samples = da[len(mesh_a.vertices):]
    area = float(mesh_a.area)
    return dict(min_gap=gap, max_penetration=max(0.0, -gap),
                area_within_1mm=area * float(np.mean(d_samples < 1.0)),
                area_within_2mm=area * float(np.mean(d_samples < 2.0)),
                closest_point=np.asarray(where, float))

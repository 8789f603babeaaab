"""Interosseous membrane fibers stacked proximally by a geometric series.

Thesis (section 2.3): the distance between fiber j and j+1 (proximally) is
d_j = first_spacing * skewness**(j-1), j = 1..n-1; the two most distal
fibers are first_spacing (1 mm) apart.  Skewness > 1 crowds the fibers
distally, where the membrane is thicker.
"""
from __future__ import annotations

import numpy as np
import trimesh



def project_in_plane(mesh: trimesh.Trimesh, point, normal) -> np.ndarray:
    """Closest point to `point` on the mesh's cross-section by the plane through
    `point` with `normal` (keeps the fiber at its level along the bone)."""
    p = np.asarray(point, float)
    segs = trimesh.intersections.mesh_plane(mesh, plane_normal=normal, plane_origin=p)
    if len(segs) == 0:
        raise ValueError("the IOM fiber level does not cut the bone")
    a, b = segs[:, 0], segs[:, 1]
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    q = a + ab * t[:, None]
    return q[np.argmin(np.einsum("ij,ij->i", q - p, q - p))]


def iom_positions(n: int, skewness: float, first_spacing: float) -> np.ndarray:
    """Distances (mm) of fibers 1..n from the distal-most fiber: 0, d_1, d_1+d_2, ..."""
    if n < 1:
        raise ValueError(f"IOM needs at least 1 fiber, got {n}")
    if skewness <= 0:
        raise ValueError(f"IOM skewness must be > 0, got {skewness}")
    if first_spacing <= 0:
        raise ValueError(f"IOM first spacing must be > 0 mm, got {first_spacing}")
    d = first_spacing * skewness ** np.arange(n - 1, dtype=float)
    return np.concatenate([[0.0], np.cumsum(d)])


def _check_within(mesh: trimesh.Trimesh, start: np.ndarray, u: np.ndarray, reach: float,
                  what: str, end_margin: float) -> None:
    extent = float(np.max((np.asarray(mesh.vertices) - start) @ u))
    if reach > extent - end_margin:
        raise ValueError(
            f"IOM runs past the end of the {what}: the most proximal fiber would sit "
            f"{reach:.1f} mm proximal to the distal fiber, but the {what} mesh only extends "
            f"{extent:.1f} mm in that direction (less {end_margin:.0f} mm kept clear of its end); "
            f"use fewer fibers, a smaller skewness or a smaller first spacing")


def place_iom(tibia_mesh: trimesh.Trimesh, fibula_mesh: trimesh.Trimesh, distal_tibia,
              distal_fibula, proximal_dir, n: int, skewness: float, first_spacing: float,
              *, end_margin: float = 2.0):
    """(tibia points (n,3), fibula points (n,3), positions (n,)) for the IOM.

    Fiber 1 is at the distal points; fiber j+1 sits positions[j] mm along
    `proximal_dir` from them, each end projected onto its bone within the
    cross-section plane at that level (so the spacing along the bone is
    exactly the series, even where the surface is oblique).  Raises
    ValueError if the stack reaches within `end_margin` mm of either bone's
    proximal end (for the cropped meshes: the flat cap, which is not anatomy).
    """
    u = np.asarray(proximal_dir, dtype=float)
    norm = np.linalg.norm(u)
    if norm < 1e-12:
        raise ValueError("IOM proximal direction has zero length")
    u = u / norm
    pos = iom_positions(int(n), float(skewness), float(first_spacing))
    tib0 = np.asarray(distal_tibia, dtype=float).reshape(3)
    fib0 = np.asarray(distal_fibula, dtype=float).reshape(3)
    _check_within(tibia_mesh, tib0, u, pos[-1], "tibia", end_margin)
    _check_within(fibula_mesh, fib0, u, pos[-1], "fibula", end_margin)
    tib = np.array([project_in_plane(tibia_mesh, tib0 + s * u, u) for s in pos])
    fib = np.array([project_in_plane(fibula_mesh, fib0 + s * u, u) for s in pos])
    return tib, fib, pos

"""Attachment sites on bone surfaces: projection and even spreading of fibers.

Fiber j of a ligament joins origin point j to insertion point j, so both
sites must be spread with the same ordering: point j sits at parameter
t_j = -0.5 + j/(n-1) along the site's width (row-major for a patch).
"""
from __future__ import annotations

import math

import numpy as np
import trimesh

from anklelang.geometry.closest import SurfaceIndex


def project_to_surface(mesh: trimesh.Trimesh, point):
    """(closest surface point (3,), distance, outward face normal (3,))."""
    closest, dist, normal = project_points(mesh, np.asarray(point, dtype=float).reshape(1, 3))
    return closest[0], float(dist[0]), normal[0]


def project_points(mesh: trimesh.Trimesh, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised project_to_surface: (closest (m,3), distance (m,), face normals (m,3))."""
    index = SurfaceIndex.of(mesh)
    closest, d, face, _ = index.nearest(np.asarray(points, dtype=float).reshape(-1, 3), signed=False)
    return closest, d, index.face_normals[face].copy()


def _tangent(d, normal, what: str) -> np.ndarray:
    d = np.asarray(d, dtype=float)
    t = d - np.dot(d, normal) * normal
    n = np.linalg.norm(t)
    if n < 1e-6 * max(1.0, np.linalg.norm(d)):
        raise ValueError(f"{what} is (nearly) normal to the surface at the site centre; "
                         "it has no direction in the tangent plane")
    return t / n


def grid_layout(n: int, width: float, width2: float) -> list[tuple[float, float]]:
    """Parameters (t, s) in [-0.5, 0.5]^2 for n points, row-major (rows along s).

    Columns follow the aspect ratio width:width2; rows get n//rows or one more
    point so every row spans the full width.
    """
    if n < 1:
        raise ValueError(f"number of points must be >= 1, got {n}")
    if n == 1:
        return [(0.0, 0.0)]
    if width2 <= 0:
        return [(-0.5 + j / (n - 1), 0.0) for j in range(n)]
    cols = max(1, min(n, round(math.sqrt(n * width / width2)))) if width > 0 else 1
    rows = math.ceil(n / cols)
    out = []
    base, extra = divmod(n, rows)
    for r in range(rows):
        k = base + (1 if r < extra else 0)
        s = 0.0 if rows == 1 else -0.5 + r / (rows - 1)
        for c in range(k):
            t = 0.0 if k == 1 else -0.5 + c / (k - 1)
            out.append((t, s))
    return out


def spread_site(mesh: trimesh.Trimesh, center, width: float, direction, n: int,
                width2: float = 0.0, direction2=None) -> np.ndarray:
    """n points on the surface spread over `width` (and `width2`) around `center`.

    `direction` is projected into the tangent plane at the (projected) centre;
    the points are laid out there and each is projected back onto the surface.
    For a patch (width2 > 0) `direction2` defaults to normal x direction.
    n == 1 gives the projected centre.  Ordering: see grid_layout().
    """
    if width < 0 or width2 < 0:
        raise ValueError("site widths must be >= 0")
    c, _, normal = project_to_surface(mesh, center)
    layout = grid_layout(int(n), float(width), float(width2))
    if n == 1:
        return c[None, :]
    u = _tangent(direction, normal, "site direction")
    v = np.zeros(3)
    if width2 > 0:
        if direction2 is None:
            v = np.cross(normal, u)
        else:
            v = _tangent(direction2, normal, "site direction2")
            v = v - np.dot(v, u) * u
            if np.linalg.norm(v) < 1e-6:
                raise ValueError("site direction2 is parallel to direction")
        v = v / np.linalg.norm(v)
    ts = np.array(layout)
    offsets = np.outer(ts[:, 0] * width, u) + np.outer(ts[:, 1] * width2, v)
    return _project_keeping_distance(mesh, c, offsets)


def _project_keeping_distance(mesh, c, offsets, iterations: int = 6) -> np.ndarray:
    """Project c + offsets onto the surface, stretching each offset so that the
    projected point stays |offset| from c (curvature would otherwise pull the
    fibers together and shrink the site)."""
    target = np.linalg.norm(offsets, axis=1)
    scale = np.ones(len(offsets))
    moving = target > 1e-9
    pts, _, _ = project_points(mesh, c + offsets)
    for _ in range(iterations):
        got = np.linalg.norm(pts - c, axis=1)
        ok = moving & (got > 1e-9)
        if not ok.any() or np.all(np.abs(got[ok] - target[ok]) < 1e-4):
            break
        scale[ok] = np.clip(scale[ok] * target[ok] / got[ok], 0.2, 4.0)
        pts, _, _ = project_points(mesh, c + offsets * scale[:, None])
    return pts

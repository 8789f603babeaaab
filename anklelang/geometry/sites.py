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


def smooth_normals(mesh: trimesh.Trimesh, points) -> tuple[np.ndarray, np.ndarray]:
    """(closest surface points (m,3), unit normals (m,3) interpolated there from the vertex normals).

    A facet's own normal jumps where a point crosses an edge (20-25 deg between neighbouring facets of
    the shipped tibia), so anything laid out in "the" tangent plane jumps with it; the barycentric blend
    of the angle-weighted vertex normals is the same on both sides of an edge and at a vertex, so it
    changes continuously as the point slides over the mesh."""
    index = SurfaceIndex.of(mesh)
    closest, _d, face, _ = index.nearest(np.asarray(points, dtype=float).reshape(-1, 3), signed=False)
    tri = index.tri[face]
    v0, v1, v2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], closest - tri[:, 0]
    d00, d01, d11 = (np.einsum("ij,ij->i", a, b) for a, b in ((v0, v0), (v0, v1), (v1, v1)))
    d20, d21 = np.einsum("ij,ij->i", v2, v0), np.einsum("ij,ij->i", v2, v1)
    den = np.where(np.abs(d00 * d11 - d01 ** 2) > 1e-18, d00 * d11 - d01 ** 2, 1.0)
    b1 = np.clip((d11 * d20 - d01 * d21) / den, 0.0, 1.0)
    b2 = np.clip((d00 * d21 - d01 * d20) / den, 0.0, 1.0)
    b0 = np.clip(1.0 - b1 - b2, 0.0, 1.0)
    vn = index.vertex_normals / np.maximum(np.linalg.norm(index.vertex_normals, axis=1, keepdims=True), 1e-12)
    f = index.faces[face]
    n = b0[:, None] * vn[f[:, 0]] + b1[:, None] * vn[f[:, 1]] + b2[:, None] * vn[f[:, 2]]
    return closest, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def smooth_tangent(mesh: trimesh.Trimesh, point, direction) -> np.ndarray:
    """`direction` projected into the tangent plane of the interpolated normal at `point` (unit)."""
    _, n = smooth_normals(mesh, point)
    return _tangent(direction, n[0], "direction")


WALK_STEP = 0.25  # mm per step of walk_on_surface: a step's query stays within ~0.01 mm of the surface


def walk_on_surface(mesh: trimesh.Trimesh, start, displacement) -> np.ndarray:
    """The surface point reached from `start` by following the tangential part of the constant vector
    `displacement` (mm) in steps of <= WALK_STEP, each projected back onto the surface.

    Projecting start + displacement in one go jumps wherever the offset point crosses the bone's medial
    axis (inside a convex bone a few mm of offset is enough: 0.3 mm jumps on the fibula); small steps
    along the interpolated tangent plane keep every query next to the surface, so the point reached
    moves continuously with `displacement`."""
    disp = np.asarray(displacement, dtype=float)
    c, n = smooth_normals(mesh, start)
    n_steps = max(1, int(np.ceil(np.linalg.norm(disp) / WALK_STEP)))
    step = disp / n_steps
    for _ in range(n_steps):
        c, n = smooth_normals(mesh, c[0] + step - np.dot(step, n[0]) * n[0])
    return c[0]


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

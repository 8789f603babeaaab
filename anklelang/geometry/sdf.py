"""Signed distance grids of bones for fast contact queries.

Build (in the mesh's own coordinates, mm):
1. inside/outside of every voxel from signed ray crossings along each grid
   column (exact winding numbers, one pass over the triangles);
2. a Euclidean distance transform of the voxelised surface samples selects
   the band within `margin` of the surface and, per voxel, the nearest
   surface voxel (which remembers one face through it);
3. within `exact_band` mm of the surface, the exact closest-point distance
   (KD-tree candidate faces, exact point-triangle distance);
4. farther out in the band, the exact distance to that face and its edge
   neighbours: an upper bound, p99 error < 0.1 mm, max ~0.3 mm;
5. outside the band values are clamped to +-margin.
Grids are cached on disk (npz) by geometry hash + parameters in
$ANKLELANG_CACHE/sdf (default ~/.cache/anklelang/sdf).

Query: trilinear interpolation of distance and its analytic gradient.
Points outside the grid get +margin and zero gradient.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_VERSION = 1
# trimesh, scipy.ndimage and the closest-point kernels are imported by `build` and `_compute` only: a
# grid read back from a cache (anklelang.contact_cache) needs none of them (~1 s of imports)


def cache_dir() -> Path:
    root = os.environ.get("ANKLELANG_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "anklelang"
    return base / "sdf"


@dataclass(frozen=True)
class SignedDistanceGrid:
    lo: np.ndarray  # (3,) coordinates of voxel (0,0,0)
    spacing: float
    values: np.ndarray  # (nx, ny, nz), negative inside
    margin: float

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    @property
    def hi(self) -> np.ndarray:
        return self.lo + self.spacing * (np.array(self.shape) - 1)

    # ------------------------------------------------------------ build
    @classmethod
    def build(cls, mesh: trimesh.Trimesh, spacing: float = 0.5, margin: float = 4.0,
              region=None, *, exact_band: float = 2.0, use_cache: bool = True) -> "SignedDistanceGrid":
        """Grid over the mesh bounds (or `region` = (lo, hi) box) grown by margin."""
        from anklelang.geometry.meshes import geometry_key

        if spacing <= 0 or margin <= 0:
            raise ValueError("SDF spacing and margin must be > 0")
        lo = np.asarray(mesh.bounds[0], float) - margin
        hi = np.asarray(mesh.bounds[1], float) + margin
        if region is not None:
            rlo, rhi = (np.asarray(r, float).reshape(3) for r in region)
            lo, hi = np.maximum(lo, rlo), np.minimum(hi, rhi)
            if np.any(hi <= lo):
                raise ValueError("SDF region does not overlap the mesh bounds (+ margin)")
        params = dict(v=_VERSION, spacing=float(spacing), margin=float(margin),
                      lo=np.round(lo, 9).tolist(), hi=np.round(hi, 9).tolist(),
                      exact_band=float(exact_band))
        tag = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]
        path = cache_dir() / f"{geometry_key(mesh)[:24]}_{tag}.npz"
        if use_cache and path.is_file():
            try:
                with np.load(path) as z:
                    return cls(z["lo"].copy(), float(z["spacing"]), z["values"].astype(np.float64),
                               float(z["margin"]))
            except (OSError, KeyError, ValueError, EOFError):
                pass  # unreadable cache entry: rebuild and overwrite
        grid = cls._compute(mesh, lo, hi, float(spacing), float(margin), float(exact_band))
        if use_cache:
            grid._save(path)
        return grid

    @classmethod
    def _compute(cls, mesh, lo, hi, h, margin, exact_band) -> "SignedDistanceGrid":
        from scipy import ndimage

        from anklelang.geometry.closest import SurfaceIndex, closest_on_triangles

        shape = np.floor((hi - lo) / h + 1e-9).astype(int) + 1
        xs, ys, zs = (lo[k] + h * np.arange(shape[k]) for k in range(3))
        index = SurfaceIndex.of(mesh)

        # 1. winding number per voxel from crossings along each (x, y) column
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        line, zc, sign = index.columns.crossings(np.column_stack([gx.ravel(), gy.ravel()]))
        k = np.ceil((zc - lo[2]) / h).astype(int) - 1  # crossing lies above voxels 0..k
        keep = k >= 0
        k = np.minimum(k[keep], shape[2] - 1)
        deposit = np.zeros((shape[0] * shape[1], shape[2]))
        np.add.at(deposit, (line[keep], k), sign[keep])
        winding = np.cumsum(deposit[:, ::-1], axis=1)[:, ::-1].reshape(shape)
        inside = winding > 0.5

        # 2. band from a distance transform of voxelised surface samples; each
        #    marked voxel remembers the face of a sample inside it
        sv = np.rint((index.sample_points - lo) / h).astype(int)
        ok = np.all((sv >= 0) & (sv < shape), axis=1)
        surf_face = np.full(shape, -1, dtype=np.int64)
        surf_face[tuple(sv[ok].T)] = index.sample_face[ok]
        approx, nearest_voxel = ndimage.distance_transform_edt(surf_face < 0, return_indices=True)
        approx *= h
        band = approx <= margin + h

        # 3. exact closest points (KD-tree candidate faces) near the surface
        values = np.full(shape, margin)
        bidx = np.nonzero(band)
        pts = np.column_stack([xs[bidx[0]], ys[bidx[1]], zs[bidx[2]]])
        d = np.empty(len(pts))
        near = approx[bidx] <= exact_band + h
        if near.any():
            d[near] = index.nearest(pts[near], k=4, signed=False)[1]

        # 4. farther out: the face of the nearest marked voxel and its edge neighbours
        far = ~near
        if far.any():
            nv = tuple(nearest_voxel[:, bidx[0][far], bidx[1][far], bidx[2][far]])
            f0 = surf_face[nv]
            ring = np.column_stack([f0, index.face_neighbors[f0]])
            ring = np.where(ring < 0, f0[:, None], ring)
            pf = pts[far]
            best = np.full(len(pf), np.inf)
            for c in range(ring.shape[1]):
                t = index.tri[ring[:, c]]
                q, _ = closest_on_triangles(pf, t[:, 0], t[:, 1], t[:, 2])
                best = np.minimum(best, np.einsum("ij,ij->i", pf - q, pf - q))
            d[far] = np.sqrt(best)
        values[bidx] = np.minimum(d, margin)
        values[inside] *= -1.0
        values[inside & ~band] = -margin
        return cls(lo.copy(), h, values, margin)

    def _save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
        os.close(fd)
        np.savez_compressed(tmp, lo=self.lo, spacing=self.spacing,
                            values=self.values.astype(np.float32), margin=self.margin)
        os.replace(tmp, path)

    # ------------------------------------------------------------ query
    def query(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance (m,), gradient (m,3)) by trilinear interpolation."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        g = (P - self.lo) * (1.0 / self.spacing)
        n = self.values.shape
        valid = ((g[:, 0] >= 0) & (g[:, 1] >= 0) & (g[:, 2] >= 0)
                 & (g[:, 0] < n[0] - 1) & (g[:, 1] < n[1] - 1) & (g[:, 2] < n[2] - 1))
        dist = np.full(len(P), self.margin)
        grad = np.zeros((len(P), 3))
        every = bool(valid.all())
        if not every and not valid.any():
            return dist, grad
        gv = g if every else g[valid]
        iv = gv.astype(np.int64)  # floor, since gv >= 0
        f = gv - iv
        flat = self.values.reshape(-1)
        sx, sy = n[1] * n[2], n[2]
        b = iv[:, 0] * sx + iv[:, 1] * sy + iv[:, 2]
        c000 = flat[b]; c100 = flat[b + sx]
        c010 = flat[b + sy]; c110 = flat[b + sx + sy]
        c001 = flat[b + 1]; c101 = flat[b + sx + 1]
        c011 = flat[b + sy + 1]; c111 = flat[b + sx + sy + 1]
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        c00 = c000 + (c100 - c000) * fx
        c10 = c010 + (c110 - c010) * fx
        c01 = c001 + (c101 - c001) * fx
        c11 = c011 + (c111 - c011) * fx
        c0 = c00 + (c10 - c00) * fy
        c1 = c01 + (c11 - c01) * fy
        val = c0 + (c1 - c0) * fz
        dx0 = (c100 - c000) + ((c110 - c010) - (c100 - c000)) * fy
        dx1 = (c101 - c001) + ((c111 - c011) - (c101 - c001)) * fy
        ddx = dx0 + (dx1 - dx0) * fz
        ddy = (c10 - c00) + ((c11 - c01) - (c10 - c00)) * fz
        ddz = c1 - c0
        gr = np.column_stack([ddx, ddy, ddz]) * (1.0 / self.spacing)
        if every:
            return val, gr
        dist[valid] = val
        grad[valid] = gr
        return dist, grad

"""Inside tests by counting signed crossings of vertical rays (+Z).

The winding number of a closed, outward-wound mesh at p is the sum, over the
faces a +Z ray from p crosses, of +1 for a face whose normal points up (the
ray leaves the solid) and -1 for one pointing down.  Unlike parity (what
trimesh.contains does), this counts overlapping shells correctly: the merged
forefoot's cuneiform/metatarsal shells overlap, and a point in an overlap
has winding 2 but even parity.

Triangles are bucketed on an XY grid so each ray meets only nearby faces.
Ray XY positions are nudged by 1e-7 mm to avoid exact edge hits.
"""
from __future__ import annotations

import numpy as np

_NUDGE = np.array([1.0e-7 * 0.6180339887, 1.0e-7 * 0.4142135623])


class ColumnIndex:
    """Triangles (F,3,3) bucketed by their XY bounding boxes."""

    def __init__(self, triangles: np.ndarray, cell: float = 2.0):
        self.tri = np.asarray(triangles, dtype=float)
        xy = self.tri[:, :, :2]
        self.lo = xy.reshape(-1, 2).min(axis=0) - 1e-6
        self.cell = float(cell)
        self.shape = np.maximum(1, np.ceil((xy.reshape(-1, 2).max(axis=0) + 1e-6 - self.lo) / cell)).astype(int)
        i0 = np.floor((xy.min(axis=1) - self.lo) / cell).astype(int)
        i1 = np.floor((xy.max(axis=1) - self.lo) / cell).astype(int)
        i0 = np.clip(i0, 0, self.shape - 1)
        i1 = np.clip(i1, 0, self.shape - 1)
        nx = i1[:, 0] - i0[:, 0] + 1
        ny = i1[:, 1] - i0[:, 1] + 1
        counts = nx * ny
        tri_id = np.repeat(np.arange(len(self.tri)), counts)
        start = np.repeat(np.cumsum(counts) - counts, counts)
        local = np.arange(counts.sum()) - start
        cx = i0[tri_id, 0] + local % nx[tri_id]
        cy = i0[tri_id, 1] + local // nx[tri_id]
        cell_id = cx * self.shape[1] + cy
        order = np.argsort(cell_id, kind="stable")
        self.cell_tri = tri_id[order]
        ncell = int(self.shape[0] * self.shape[1])
        self.cell_start = np.searchsorted(cell_id[order], np.arange(ncell + 1))
        e1 = self.tri[:, 1] - self.tri[:, 0]
        e2 = self.tri[:, 2] - self.tri[:, 0]
        self.nz = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # z of the (unnormalised) normal

    def crossings(self, xy: np.ndarray):
        """For vertical lines at xy (m,2): (line index, z of crossing, sign) arrays."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2) + _NUDGE
        c = np.floor((xy - self.lo) / self.cell).astype(int)
        ok = np.all((c >= 0) & (c < self.shape), axis=1)
        line = np.nonzero(ok)[0]
        cid = c[ok, 0] * self.shape[1] + c[ok, 1]
        s0 = self.cell_start[cid]
        cnt = self.cell_start[cid + 1] - s0
        pl = np.repeat(line, cnt)
        off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        pt = self.cell_tri[np.repeat(s0, cnt) + off]
        t = self.tri[pt]
        p = xy[pl]
        a, b, cc = t[:, 0, :2], t[:, 1, :2], t[:, 2, :2]

        def edge(u, v, q):
            return (v[:, 0] - u[:, 0]) * (q[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (q[:, 0] - u[:, 0])

        w0 = edge(b, cc, p)
        w1 = edge(cc, a, p)
        w2 = edge(a, b, p)
        area = self.nz[pt]
        s = np.sign(area)
        hit = (area != 0) & (w0 * s >= 0) & (w1 * s >= 0) & (w2 * s >= 0)
        pl, pt, t, w0, w1, w2, area = pl[hit], pt[hit], t[hit], w0[hit], w1[hit], w2[hit], area[hit]
        z = (w0 * t[:, 0, 2] + w1 * t[:, 1, 2] + w2 * t[:, 2, 2]) / area
        return pl, z, np.sign(area)

    def winding(self, points: np.ndarray) -> np.ndarray:
        """Winding number (integer-valued float) at each point (m,3)."""
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.zeros(len(P))
        for s in range(0, len(P), 20000):
            p = P[s:s + 20000]
            line, z, sign = self.crossings(p[:, :2])
            above = z > p[line, 2]
            out[s:s + 20000] = np.bincount(line[above], weights=sign[above], minlength=len(p))
        return out

    def inside(self, points: np.ndarray) -> np.ndarray:
        return self.winding(points) > 0.5

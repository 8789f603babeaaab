"""A C1 reading of a signed-distance grid for contact mechanics.

Trilinear interpolation (SignedDistanceGrid.query) has a gradient that jumps at
every cell face, so the contact force is discontinuous and Newton stalls in a
2-cycle just above a 1e-6 residual.  Here the same grid values are read as the
control points of a quadratic B-spline: value, gradient and Hessian are
continuous / piecewise continuous, the force is the exact gradient of the
energy, and the smoothing error is h^2/8 * d'' (about 1e-3 mm for h = 0.5 mm on
bone surfaces).  The grid itself (building, caching) is
anklelang.geometry.sdf's; this only changes how it is read.
"""
from __future__ import annotations

import numpy as np


def _weights(t):
    """Quadratic B-spline weights, first and second derivatives at offsets -1, 0, +1 (t in [-1/2, 1/2])."""
    w = np.stack([0.5 * (0.5 - t) ** 2, 0.75 - t * t, 0.5 * (0.5 + t) ** 2], axis=-1)
    dw = np.stack([t - 0.5, -2.0 * t, t + 0.5], axis=-1)
    ddw = np.broadcast_to(np.array([1.0, -2.0, 1.0]), t.shape + (3,))
    return w, dw, ddw


class SmoothDistanceField:
    """query(q) -> (d, grad d) and hessian(q) on a grid with lo, spacing, values, margin.

    Points whose 3x3x3 stencil leaves the grid read as `margin` (far outside)
    with zero gradient, the convention of SignedDistanceGrid.query.
    """

    def __init__(self, grid):
        self.grid = grid
        self.lo = np.asarray(grid.lo, float)
        self.h = float(grid.spacing)
        self.values = np.ascontiguousarray(grid.values, dtype=float)
        self.margin = float(grid.margin)
        nx, ny, nz = self.values.shape
        self._flat = self.values.ravel()
        self._n = np.array([nx, ny, nz])
        o = np.arange(-1, 2)
        self._offsets = (o[:, None, None] * ny * nz + o[None, :, None] * nz + o[None, None, :]).ravel()
        self._strides = np.array([ny * nz, nz, 1])

    def _stencil(self, q):
        g = (np.asarray(q, float).reshape(-1, 3) - self.lo) / self.h
        i = np.rint(g).astype(np.int64)
        ok = np.all((i >= 1) & (i <= self._n - 2), axis=1)
        return g, i, ok

    def _gather(self, i):
        base = i @ self._strides
        return self._flat[base[:, None] + self._offsets[None, :]].reshape(-1, 3, 3, 3)

    def query(self, q):
        g, i, ok = self._stencil(q)
        d = np.full(len(g), self.margin)
        grad = np.zeros((len(g), 3))
        if not ok.any():
            return d, grad
        V = self._gather(i[ok])
        t = g[ok] - i[ok]
        w, dw, _ = _weights(t)
        wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
        dx, dy, dz = dw[:, 0], dw[:, 1], dw[:, 2]
        Vz = np.einsum("nabc,nc->nab", V, wz)
        Vzd = np.einsum("nabc,nc->nab", V, dz)
        Vyz = np.einsum("nab,nb->na", Vz, wy)
        d[ok] = np.einsum("na,na->n", Vyz, wx)
        gx = np.einsum("na,na->n", Vyz, dx)
        gy = np.einsum("na,na->n", np.einsum("nab,nb->na", Vz, dy), wx)
        gz = np.einsum("na,na->n", np.einsum("nab,nb->na", Vzd, wy), wx)
        grad[ok] = np.column_stack([gx, gy, gz]) / self.h
        return d, grad

    def hessian(self, q):
        g, i, ok = self._stencil(q)
        H = np.zeros((len(g), 3, 3))
        if not ok.any():
            return H
        V = self._gather(i[ok])
        w, dw, ddw = _weights(g[ok] - i[ok])
        sets = (w, dw, ddw)
        out = np.zeros((int(ok.sum()), 3, 3))
        for a in range(3):
            for b in range(a, 3):
                order = [0, 0, 0]
                order[a] += 1
                order[b] += 1
                wx, wy, wz = (sets[order[k]][:, k] for k in range(3))
                val = np.einsum("nabc,na,nb,nc->n", V, wx, wy, wz)
                out[:, a, b] = out[:, b, a] = val
        H[ok] = out / self.h**2
        return H

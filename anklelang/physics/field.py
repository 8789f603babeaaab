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

    def evaluate(self, q, hessian: bool = False):
        """(d, grad, Hessian or None) at body-frame points q: the compiled kernel."""
        from anklelang.physics.field_kernels import field_evaluate

        q = np.ascontiguousarray(q, dtype=float).reshape(-1, 3)
        d, grad, H = field_evaluate(self.values, self.lo, self.h, self.margin, q, hessian)
        return d, grad, (H if hessian else None)

    def evaluate_numpy(self, q, hessian: bool = False):
        """The numpy reference of `evaluate` (one 27-point gather, separable contraction)."""
        g, i, ok = self._stencil(q)
        m = len(g)
        d = np.full(m, self.margin)
        grad = np.zeros((m, 3))
        H = np.zeros((m, 3, 3)) if hessian else None
        if not ok.any():
            return d, grad, H
        V = self._gather(i[ok])  # (n, a, b, c) = x, y, z offsets
        w, dw, ddw = _weights(g[ok] - i[ok])
        W = np.stack([w, dw, ddw], axis=1)  # (n, order, axis, offset)
        # separable contraction: C[n, ox, oy, oz] = sum_abc V[n,a,b,c] Wx[ox,a] Wy[oy,b] Wz[oz,c]
        A = np.matmul(V, np.swapaxes(W[:, :, 2, :], 1, 2)[:, None])  # (n, a, b, oz)
        B = np.matmul(W[:, :, 1, :][:, None], A)  # (n, a, oy, oz)
        C = np.matmul(W[:, :, 0, :], B.reshape(len(V), 3, 9)).reshape(-1, 3, 3, 3)  # (n, ox, oy, oz)
        h = self.h
        d[ok] = C[:, 0, 0, 0]
        grad[ok] = np.column_stack([C[:, 1, 0, 0], C[:, 0, 1, 0], C[:, 0, 0, 1]]) / h
        if hessian:
            Hk = np.empty((len(V), 3, 3))
            Hk[:, 0, 0], Hk[:, 1, 1], Hk[:, 2, 2] = C[:, 2, 0, 0], C[:, 0, 2, 0], C[:, 0, 0, 2]
            Hk[:, 0, 1] = Hk[:, 1, 0] = C[:, 1, 1, 0]
            Hk[:, 0, 2] = Hk[:, 2, 0] = C[:, 1, 0, 1]
            Hk[:, 1, 2] = Hk[:, 2, 1] = C[:, 0, 1, 1]
            H[ok] = Hk / h**2
        return d, grad, H

    def query(self, q):
        d, grad, _ = self.evaluate(q)
        return d, grad

    def hessian(self, q):
        return self.evaluate(q, hessian=True)[2]

"""Compiled (numba) reads of a contact distance field: the quadratic B-spline of a grid.

The value, gradient and Hessian at a body-frame point (`_bspline_point`, the value alone
in `_bspline_value`: most contact candidates are decided by it), every point of a set
(`field_evaluate`, `side_gaps`), and the Verlet-list skin test (`corner_motion`).  The
numpy reference is `anklelang.physics.field.SmoothDistanceField.evaluate_numpy`; the
B-spline makes force and tangent continuous across cells (a trilinear read made Newton
stall in a 2-cycle, docs/performance.md).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _weights(t):
    """Quadratic B-spline weights and their derivatives at offsets -1, 0, +1 (t in [-1/2, 1/2])."""
    return 0.5 * (0.5 - t) ** 2, 0.75 - t * t, 0.5 * (0.5 + t) ** 2, t - 0.5, -2.0 * t, t + 0.5


@njit(cache=True, inline="always")
def _bspline_point(V, lo, h, margin, q0, q1, q2, out_g, out_H, want_hess):
    """Quadratic B-spline read of the grid V at one body-frame point: d (returned), grad, Hessian."""
    nx, ny, nz = V.shape
    g0, g1, g2 = (q0 - lo[0]) / h, (q1 - lo[1]) / h, (q2 - lo[2]) / h
    i0, i1, i2 = int(np.rint(g0)), int(np.rint(g1)), int(np.rint(g2))
    if i0 < 1 or i1 < 1 or i2 < 1 or i0 > nx - 2 or i1 > ny - 2 or i2 > nz - 2:
        out_g[:] = 0.0
        if want_hess:
            out_H[:, :] = 0.0
        return margin
    wx0, wx1, wx2, dx0, dx1, dx2 = _weights(g0 - i0)
    wy0, wy1, wy2, dy0, dy1, dy2 = _weights(g1 - i1)
    wz0, wz1, wz2, dz0, dz1, dz2 = _weights(g2 - i2)
    wx, dx = (wx0, wx1, wx2), (dx0, dx1, dx2)
    wy, dy = (wy0, wy1, wy2), (dy0, dy1, dy2)
    wz, dz = (wz0, wz1, wz2), (dz0, dz1, dz2)
    dd = (1.0, -2.0, 1.0)
    d = 0.0
    gx = gy = gz = 0.0
    hxx = hyy = hzz = hxy = hxz = hyz = 0.0
    for a in range(3):
        for b in range(3):
            wab, dab, wdab = wx[a] * wy[b], dx[a] * wy[b], wx[a] * dy[b]
            for c in range(3):
                v = V[i0 + a - 1, i1 + b - 1, i2 + c - 1]
                d += wab * wz[c] * v
                gx += dab * wz[c] * v
                gy += wdab * wz[c] * v
                gz += wab * dz[c] * v
                if want_hess:
                    hxx += dd[a] * wy[b] * wz[c] * v
                    hyy += wx[a] * dd[b] * wz[c] * v
                    hzz += wab * dd[c] * v
                    hxy += dx[a] * dy[b] * wz[c] * v
                    hxz += dab * dz[c] * v
                    hyz += wdab * dz[c] * v
    out_g[0], out_g[1], out_g[2] = gx / h, gy / h, gz / h
    if want_hess:
        h2 = h * h
        out_H[0, 0], out_H[1, 1], out_H[2, 2] = hxx / h2, hyy / h2, hzz / h2
        out_H[0, 1] = out_H[1, 0] = hxy / h2
        out_H[0, 2] = out_H[2, 0] = hxz / h2
        out_H[1, 2] = out_H[2, 1] = hyz / h2
    return d


@njit(cache=True, inline="always")
def _bspline_value(V, lo, h, margin, q0, q1, q2):
    """The field value alone (as _bspline_point's d, same arithmetic order)."""
    nx, ny, nz = V.shape
    g0, g1, g2 = (q0 - lo[0]) / h, (q1 - lo[1]) / h, (q2 - lo[2]) / h
    i0, i1, i2 = int(np.rint(g0)), int(np.rint(g1)), int(np.rint(g2))
    if i0 < 1 or i1 < 1 or i2 < 1 or i0 > nx - 2 or i1 > ny - 2 or i2 > nz - 2:
        return margin
    wx0, wx1, wx2, _a, _b, _c = _weights(g0 - i0)
    wy0, wy1, wy2, _a, _b, _c = _weights(g1 - i1)
    wz0, wz1, wz2, _a, _b, _c = _weights(g2 - i2)
    wx, wy, wz = (wx0, wx1, wx2), (wy0, wy1, wy2), (wz0, wz1, wz2)
    d = 0.0
    for a in range(3):
        for b in range(3):
            wab = wx[a] * wy[b]
            for c in range(3):
                d += wab * wz[c] * V[i0 + a - 1, i1 + b - 1, i2 + c - 1]
    return d


@njit(cache=True)
def corner_motion(corners, dR, dp):
    """Largest displacement of the box corners under x -> dR x + dp (the Verlet-list skin test)."""
    out = 0.0
    for j in range(corners.shape[0]):
        s = 0.0
        for r in range(3):
            v = dR[r, 0] * corners[j, 0] + dR[r, 1] * corners[j, 1] + dR[r, 2] * corners[j, 2] + dp[r]
            s += v * v
        out = max(out, s)
    return np.sqrt(out)


@njit(cache=True)
def field_evaluate(V, lo, h, margin, q, want_hess):
    """(d (n,), grad (n, 3), Hessian (n, 3, 3)) of the B-spline field at points q (n, 3)."""
    n = q.shape[0]
    d = np.empty(n)
    g = np.empty((n, 3))
    H = np.zeros((n if want_hess else 0, 3, 3))
    tmp = np.zeros((3, 3))
    for j in range(n):
        if want_hess:
            d[j] = _bspline_point(V, lo, h, margin, q[j, 0], q[j, 1], q[j, 2], g[j], H[j], True)
        else:
            d[j] = _bspline_point(V, lo, h, margin, q[j, 0], q[j, 1], q[j, 2], g[j], tmp, False)
    return d, g, H


@njit(cache=True)
def side_gaps(P, Rrel, prel, thick, V, lo, h, margin):
    """Gap d - T of every point of a side (A's points P moved into B's frame by Rrel, prel)."""
    n = P.shape[0]
    out = np.empty(n)
    g = np.empty(3)
    H = np.zeros((3, 3))
    for j in range(n):
        q0 = Rrel[0, 0] * P[j, 0] + Rrel[0, 1] * P[j, 1] + Rrel[0, 2] * P[j, 2] + prel[0]
        q1 = Rrel[1, 0] * P[j, 0] + Rrel[1, 1] * P[j, 1] + Rrel[1, 2] * P[j, 2] + prel[1]
        q2 = Rrel[2, 0] * P[j, 0] + Rrel[2, 1] * P[j, 1] + Rrel[2, 2] * P[j, 2] + prel[2]
        out[j] = _bspline_point(V, lo, h, margin, q0, q1, q2, g, H, False) - thick[j]
    return out

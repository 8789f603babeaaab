"""Compiled (numba) kernels of the force model: distance-field reads, contact sides, fibers.

Each kernel computes exactly what the numpy reference path computes
(SmoothDistanceField.evaluate_numpy, forces.ForceModel._side_numpy /
_fibers_numpy, cartilage.contact_side_terms), fused into one pass per point so
no temporaries are allocated; tests cross-check them to 1e-9 relative.  The
static driver spends its time here: a Newton iteration on the refined spec reads
~3000 contact points and ~300 fibers.

A contact side is reduced in bone B's body frame, where the field lives:
with q the point in B's frame, n = grad d, m = q x n and prel = A's origin in B,
the generalized-force Jacobian of d is J = T (n, m) with a constant 12x6 T,
and the field-curvature term is Pk^T [sum (I|[q])^T a p Hd (I|[q])] Pk with a
constant 6x12 Pk, so each point only adds to a few 6x6 / 3x3 sums; the 12x12
block is assembled once and rotated to world axes with R_B.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from anklelang.physics.cartilage import BONY_ONSET

# contraction into FMAs and reassociation of the sums (no inf/nan assumptions: the margin reads stay exact)
FAST = {"contract", "reassoc", "nsz", "arcp"}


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
def side_force_gap(P, idx, areas, thick, Rrel, prel, V, lo, h, margin, bony, e, s, segE, k):
    """(sum a p grad d in B's frame, min gap d - T) over the points idx of a side (read-outs)."""
    f = np.zeros(3)
    g = np.empty(3)
    Hd = np.zeros((3, 3))
    gap = np.inf
    for jj in range(idx.shape[0]):
        j = idx[jj]
        q0 = Rrel[0, 0] * P[j, 0] + Rrel[0, 1] * P[j, 1] + Rrel[0, 2] * P[j, 2] + prel[0]
        q1 = Rrel[1, 0] * P[j, 0] + Rrel[1, 1] * P[j, 1] + Rrel[1, 2] * P[j, 2] + prel[1]
        q2 = Rrel[2, 0] * P[j, 0] + Rrel[2, 1] * P[j, 1] + Rrel[2, 2] * P[j, 2] + prel[2]
        d = _bspline_point(V, lo, h, margin, q0, q1, q2, g, Hd, False)
        gap = min(gap, d - thick[j])
        delta = thick[j] - d
        if delta > 0.0:
            ap = areas[j] * _pressure(delta, thick[j], bony, e, s, segE, k)[0]
            for r in range(3):
                f[r] += ap * g[r]
    return f, gap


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


@njit(cache=True, inline="always")
def _rounded_penalty(x, k):
    """(p, dp, w) of cartilage.rounded_penalty at one overlap x."""
    d0 = BONY_ONSET
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x < d0:
        return 0.5 * k * x * x / d0, k * x / d0, k * x ** 3 / (6.0 * d0)
    return k * (x - 0.5 * d0), k, k * (0.5 * x * x - 0.5 * d0 * x + d0 * d0 / 6.0)


@njit(cache=True, inline="always")
def _pressure(delta, T, bony, e, s, segE, k):
    """(p, dp/d delta, w) of ContactSide.pressure at one active point."""
    if bony:
        return _rounded_penalty(delta, k)
    x = delta / T
    xc = max(x, e[0])
    K = e.shape[0]
    i = 0
    while i < K - 2 and e[i + 1] <= xc:
        i += 1
    slope = (s[i + 1] - s[i]) / (e[i + 1] - e[i])
    dx = xc - e[i]
    p = s[i] + slope * dx
    w = (segE[i] + s[i] * dx + 0.5 * slope * dx * dx) * T
    dp = slope / T
    if k > 0.0:
        bp, bdp, bw = _rounded_penalty(delta - T, k)
        p += bp
        dp += bdp
        w += bw
    return p, dp, w


@njit(cache=True, inline="always")
def _skew_into(v, S):
    S[0, 0] = S[1, 1] = S[2, 2] = 0.0
    S[0, 1], S[0, 2], S[1, 2] = -v[2], v[1], -v[0]
    S[1, 0], S[2, 0], S[2, 1] = v[2], -v[1], v[0]


@njit(cache=True)
def _skew(v):
    S = np.zeros((3, 3))
    S[0, 1], S[0, 2], S[1, 2] = -v[2], v[1], -v[0]
    S[1, 0], S[2, 0], S[2, 1] = v[2], -v[1], v[0]
    return S


@njit(cache=True)
def relative_pose(R, p, ia, ib):
    """(R_rel, p_rel): A's pose in B's body frame."""
    Rb = R[ib]
    return np.ascontiguousarray(Rb.T @ R[ia]), Rb.T @ (p[ia] - p[ib])


@njit(cache=True)
def contact_side_culled(P, idx, areas, thick, R, p, ia, ib, Rrel0, prel0, corners, skin, V, lo, h, margin,
                        bony, e, s, segE, k, Q, H, tangent):
    """contact_side at the poses R, p if A moved less than `skin` relative to B since the candidate
    list idx was made at (Rrel0, prel0): (energy, sum of |force|, True); else (0, 0, False), untouched."""
    Rrel, prel = relative_pose(R, p, ia, ib)
    if corner_motion(corners, Rrel - Rrel0, prel - prel0) > skin:
        return 0.0, 0.0, False
    E, sc = contact_side(P, idx, areas, thick, Rrel, prel, np.ascontiguousarray(R[ib]), ia, ib, V, lo, h,
                         margin, bony, e, s, segE, k, Q, H, tangent, np.zeros((0, 4)))
    return E, sc, True


@njit(cache=True, fastmath=FAST)
def contact_side(P, idx, areas, thick, Rrel, prel, Rb, ia, ib, V, lo, h, margin,
                 bony, e, s, segE, k, Q, H, tangent, normal_out):
    """Add one side's contact forces to Q (m, 6) and (if `tangent`) its Hessian to H (6m, 6m).

    Only the candidate points `idx` are read.  Returns (energy, sum of |force|).  normal_out
    (n, 4) or (0, 4): if given, each point in contact gets (area * pressure, grad d in B's
    frame) there (the friction law's normal forces; the caller zeroes the others).
    """
    want_out = normal_out.shape[0] > 0
    f = np.zeros(3)  # sum a p n (B frame)
    tau = np.zeros(3)  # sum a p q x n
    U = np.zeros((6, 6))  # sum a dp u u^T, u = (n, q x n)
    Vc = np.zeros((6, 6))  # sum (I|[q])^T a p Hd (I|[q])
    Sb = np.zeros((3, 3))  # sum a p n q^T
    g = np.empty(3)
    Hd = np.zeros((3, 3))
    Sq = np.zeros((3, 3))
    MS = np.zeros((3, 3))
    u = np.empty(6)
    E = 0.0
    scale = 0.0
    q = np.empty(3)
    for jj in range(idx.shape[0]):
        j = idx[jj]
        for r in range(3):
            q[r] = Rrel[r, 0] * P[j, 0] + Rrel[r, 1] * P[j, 1] + Rrel[r, 2] * P[j, 2] + prel[r]
        if not thick[j] - _bspline_value(V, lo, h, margin, q[0], q[1], q[2]) > 0.0:
            continue  # most candidates are not in contact: the value alone decides
        d = _bspline_point(V, lo, h, margin, q[0], q[1], q[2], g, Hd, tangent)
        delta = thick[j] - d
        p, dp, w = _pressure(delta, thick[j], bony, e, s, segE, k)
        a = areas[j]
        ap = a * p
        E += a * w
        scale += ap
        if want_out:
            normal_out[j, 0] = ap
            normal_out[j, 1], normal_out[j, 2], normal_out[j, 3] = g[0], g[1], g[2]
        m0 = q[1] * g[2] - q[2] * g[1]
        m1 = q[2] * g[0] - q[0] * g[2]
        m2 = q[0] * g[1] - q[1] * g[0]
        for r in range(3):
            f[r] += ap * g[r]
        tau[0] += ap * m0
        tau[1] += ap * m1
        tau[2] += ap * m2
        if not tangent:
            continue
        u[0], u[1], u[2], u[3], u[4], u[5] = g[0], g[1], g[2], m0, m1, m2
        adp = a * dp
        for r in range(6):
            ur = adp * u[r]
            for c in range(r, 6):
                U[r, c] += ur * u[c]
        for r in range(3):
            for c in range(3):
                Sb[r, c] += ap * g[r] * q[c]
        # (I|[q])^T M (I|[q]), M = a p Hd: blocks M, M[q], [q]^T M, [q]^T M [q]
        _skew_into(q, Sq)
        for r in range(3):
            for c in range(3):
                Vc[r, c] += ap * Hd[r, c]
                ms = ap * (Hd[r, 0] * Sq[0, c] + Hd[r, 1] * Sq[1, c] + Hd[r, 2] * Sq[2, c])
                MS[r, c] = ms
                Vc[r, 3 + c] += ms
                Vc[3 + c, r] += ms
        for r in range(3):
            for c in range(r, 3):
                Vc[3 + r, 3 + c] += Sq[0, r] * MS[0, c] + Sq[1, r] * MS[1, c] + Sq[2, r] * MS[2, c]
    for r in range(6):  # the upper triangles were accumulated
        for c in range(r):
            U[r, c] = U[c, r]
    for r in range(3):
        for c in range(r):
            Vc[3 + r, 3 + c] = Vc[3 + c, 3 + r]
    # generalized forces in B's frame -> world, added to both bones
    tau_a = tau - np.cross(prel, f)
    fw = Rb @ f
    ta = Rb @ tau_a
    tb = Rb @ tau
    for r in range(3):
        Q[ia, r] += fw[r]
        Q[ia, 3 + r] += ta[r]
        Q[ib, r] -= fw[r]
        Q[ib, 3 + r] -= tb[r]
    if not tangent or scale == 0.0:
        return E, scale
    I3 = np.eye(3)
    Sp = _skew(prel)
    T = np.zeros((12, 6))
    T[0:3, 0:3] = I3
    T[3:6, 0:3] = -Sp
    T[3:6, 3:6] = I3
    T[6:9, 0:3] = -I3
    T[9:12, 3:6] = -I3
    Pk = np.zeros((6, 12))
    Pk[0:3, 0:3] = I3
    Pk[0:3, 3:6] = Sp
    Pk[0:3, 6:9] = -I3
    Pk[3:6, 3:6] = -I3
    Pk[3:6, 9:12] = I3
    Hb = T @ U @ T.T - Pk.T @ Vc @ Pk
    Sa = Sb - np.outer(f, prel)
    sa, sb = np.trace(Sa), np.trace(Sb)
    N = _skew(f)
    Ga = 0.5 * (Sa + Sa.T) - sa * I3
    Gb = 0.5 * (Sb + Sb.T) - sb * I3
    C = -Sa + sa * I3
    Hb[3:6, 3:6] -= Ga
    Hb[9:12, 9:12] -= Gb
    Hb[6:9, 9:12] -= N
    Hb[9:12, 6:9] -= N.T
    Hb[0:3, 9:12] += N
    Hb[9:12, 0:3] += N.T
    Hb[3:6, 9:12] -= C
    Hb[9:12, 3:6] -= C.T
    # rotate every 3x3 block to world axes (Rb4 Hb Rb4^T) and add to the bone blocks
    Rb4 = np.zeros((12, 12))
    for bk in range(4):
        Rb4[3 * bk:3 * bk + 3, 3 * bk:3 * bk + 3] = Rb
    Hw = Rb4 @ Hb @ Rb4.T
    for x in range(2):
        bx = ia if x == 0 else ib
        for y in range(2):
            by = ia if y == 0 else ib
            for r in range(6):
                for c in range(6):
                    H[6 * bx + r, 6 * by + c] += Hw[6 * x + r, 6 * y + c]
    return E, scale


@njit(cache=True)
def fibers(R, p, fb_o, fb_i, fl_o, fl_i, L0, toe, kf, Q, H, tangent):
    """Add every fiber's tension to Q (m, 6) and its tangent to H; returns (energy, sum of tension)."""
    E = 0.0
    scale = 0.0
    ro = np.empty(3)
    ri = np.empty(3)
    v = np.empty(3)
    u = np.empty(3)
    K = np.empty((3, 3))
    J = np.zeros((3, 12))
    A = np.empty((3, 12))
    B = np.empty((12, 12))
    for r in range(3):
        J[r, r] = -1.0
        J[r, 6 + r] = 1.0
    for j in range(L0.shape[0]):
        bo, bi = fb_o[j], fb_i[j]
        for r in range(3):
            ro[r] = R[bo, r, 0] * fl_o[j, 0] + R[bo, r, 1] * fl_o[j, 1] + R[bo, r, 2] * fl_o[j, 2]
            ri[r] = R[bi, r, 0] * fl_i[j, 0] + R[bi, r, 1] * fl_i[j, 1] + R[bi, r, 2] * fl_i[j, 2]
            v[r] = (ri[r] + p[bi, r]) - (ro[r] + p[bo, r])
        L = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        st = L - L0[j] - toe[j]
        if st <= 0.0:
            continue
        k = kf[j]
        fj = k * st
        E += 0.5 * k * st * st
        scale += fj
        for r in range(3):
            u[r] = v[r] / L
        f0, f1, f2 = fj * u[0], fj * u[1], fj * u[2]
        Q[bo, 0] += f0
        Q[bo, 1] += f1
        Q[bo, 2] += f2
        Q[bo, 3] += ro[1] * f2 - ro[2] * f1
        Q[bo, 4] += ro[2] * f0 - ro[0] * f2
        Q[bo, 5] += ro[0] * f1 - ro[1] * f0
        Q[bi, 0] -= f0
        Q[bi, 1] -= f1
        Q[bi, 2] -= f2
        Q[bi, 3] -= ri[1] * f2 - ri[2] * f1
        Q[bi, 4] -= ri[2] * f0 - ri[0] * f2
        Q[bi, 5] -= ri[0] * f1 - ri[1] * f0
        if not tangent:
            continue
        c = fj / L
        for r in range(3):
            for cc in range(3):
                K[r, cc] = (k - c) * u[r] * u[cc] + (c if r == cc else 0.0)
        # J = [-I, [ro], I, -[ri]]
        J[0, 4], J[0, 5], J[1, 3], J[1, 5], J[2, 3], J[2, 4] = -ro[2], ro[1], ro[2], -ro[0], -ro[1], ro[0]
        J[0, 10], J[0, 11], J[1, 9], J[1, 11], J[2, 9], J[2, 10] = ri[2], -ri[1], -ri[2], ri[0], ri[1], -ri[0]
        for r in range(3):
            for cc in range(12):
                A[r, cc] = K[r, 0] * J[0, cc] + K[r, 1] * J[1, cc] + K[r, 2] * J[2, cc]
        for r in range(12):
            for cc in range(r, 12):
                B[r, cc] = J[0, r] * A[0, cc] + J[1, r] * A[1, cc] + J[2, r] * A[2, cc]
        for r in range(12):
            for cc in range(r):
                B[r, cc] = B[cc, r]
        # _G(g, r) = sym(g r^T) - (g.r) I, with g = -fu at the origin and fu at the insertion
        fu = (f0, f1, f2)
        tro = fu[0] * ro[0] + fu[1] * ro[1] + fu[2] * ro[2]
        tri = fu[0] * ri[0] + fu[1] * ri[1] + fu[2] * ri[2]
        for r in range(3):
            for cc in range(3):
                B[3 + r, 3 + cc] -= 0.5 * (fu[r] * ro[cc] + fu[cc] * ro[r])
                B[9 + r, 9 + cc] += 0.5 * (fu[r] * ri[cc] + fu[cc] * ri[r])
            B[3 + r, 3 + r] += tro
            B[9 + r, 9 + r] -= tri
        for x in range(2):
            bx = bo if x == 0 else bi
            for y in range(2):
                by = bo if y == 0 else bi
                for r in range(6):
                    for cc in range(6):
                        H[6 * bx + r, 6 * by + cc] += B[6 * x + r, 6 * y + cc]
    return E, scale


@njit(cache=True, fastmath=FAST)
def all_contacts(P, areas, thick, side_start, side_a, side_b, side_field, side_bony, side_k,
                 law_start, law_e, law_s, law_segE, corners, V_all, f_off, f_shape, f_lo, f_h, f_margin,
                 cand, ncand, Rrel0, prel0, skin, cull_gap, R, p, Q, H, tangent, normal_out):
    """Every contact side in one call (no per-side dispatch): Verlet culling, then contact_side.

    Side s owns points side_start[s]:side_start[s+1] of the packed arrays and reads field
    side_field[s] (flat V_all[f_off:...] of shape f_shape); its candidate list lives in
    cand[side_start[s]:side_start[s] + ncand[s]] (ncand < 0: none yet) and was made at the
    relative pose (Rrel0[s], prel0[s]).  Returns (energy, sum of |force|).  normal_out (n, 4):
    every point's (area * pressure, grad d in B's frame), zero where not in contact.
    """
    normal_out[:, :] = 0.0
    E = 0.0
    scale = 0.0
    for s in range(side_start.shape[0] - 1):
        a0, a1 = side_start[s], side_start[s + 1]
        ia, ib = side_a[s], side_b[s]
        fi = side_field[s]
        nx, ny, nz = f_shape[fi, 0], f_shape[fi, 1], f_shape[fi, 2]
        V = V_all[f_off[fi]:f_off[fi] + nx * ny * nz].reshape((nx, ny, nz))
        lo, h, margin = f_lo[fi], f_h[fi], f_margin[fi]
        Rrel, prel = relative_pose(R, p, ia, ib)
        Pk = P[a0:a1]
        if ncand[s] < 0 or corner_motion(corners[s], Rrel - Rrel0[s], prel - prel0[s]) > skin:
            gaps = side_gaps(Pk, Rrel, prel, thick[a0:a1], V, lo, h, margin)
            n = 0
            for j in range(a1 - a0):
                if gaps[j] <= cull_gap:
                    cand[a0 + n] = j
                    n += 1
            ncand[s] = n
            Rrel0[s] = Rrel
            prel0[s] = prel
        n = ncand[s]
        if n == 0:
            continue
        l0, l1 = law_start[s], law_start[s + 1]
        e_s, sc = contact_side(Pk, cand[a0:a0 + n], areas[a0:a1], thick[a0:a1], Rrel, prel,
                               np.ascontiguousarray(R[ib]), ia, ib, V, lo, h, margin, side_bony[s],
                               law_e[l0:l1], law_s[l0:l1], law_segE[l0:l1], side_k[s], Q, H, tangent,
                               normal_out[a0:a1])
        E += e_s
        scale += sc
    return E, scale


@njit(cache=True)
def dead_loads(R, p, bone, local, F, Q, H, tangent):
    """Dead loads F (world) at body-fixed points: generalized forces, the -G(F, r) rotation stiffness,
    and (returned) the potential -F.x and sum of |F|."""
    E = 0.0
    scale = 0.0
    for j in range(bone.shape[0]):
        b = bone[j]
        r = np.empty(3)
        for i in range(3):
            r[i] = R[b, i, 0] * local[j, 0] + R[b, i, 1] * local[j, 1] + R[b, i, 2] * local[j, 2]
        f = F[j]
        Q[b, 0] += f[0]
        Q[b, 1] += f[1]
        Q[b, 2] += f[2]
        Q[b, 3] += r[1] * f[2] - r[2] * f[1]
        Q[b, 4] += r[2] * f[0] - r[0] * f[2]
        Q[b, 5] += r[0] * f[1] - r[1] * f[0]
        E -= f[0] * (r[0] + p[b, 0]) + f[1] * (r[1] + p[b, 1]) + f[2] * (r[2] + p[b, 2])
        scale += np.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        if tangent:
            fr = f[0] * r[0] + f[1] * r[1] + f[2] * r[2]
            for i in range(3):
                for k in range(3):
                    H[6 * b + 3 + i, 6 * b + 3 + k] -= 0.5 * (f[i] * r[k] + f[k] * r[i])
                H[6 * b + 3 + i, 6 * b + 3 + i] += fr
    return E, scale

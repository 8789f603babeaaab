"""Compiled (numba) contact kernels of the force model: every contact side in one pass.

Each kernel computes exactly what the numpy reference path computes
(`anklelang.physics.forces_reference.side_numpy`, cartilage.contact_side_terms), fused
into one pass per point so no temporaries are allocated; tests cross-check them to 1e-9
relative.  The static driver spends most of its time here: a Newton iteration on the
refined spec reads ~3000 contact points.  The field reads are `field_kernels`'.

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

import anklelang.physics.kernel_stamp  # noqa: F401  (first: one cache stamp for all the kernel files)

from anklelang.physics.block_kernels import add_pair_block
from anklelang.physics.cartilage import BONY_ONSET
from anklelang.physics.field_kernels import _bspline_point, _bspline_value, corner_motion, side_gaps

# the slope bound of a distance field's B-spline read assumed by the candidate filter of
# all_contacts: a point whose gap was g when the Verlet list was made cannot be in contact before A
# has moved g / CULL_LIPSCHITZ relative to B.  Twice the sqrt(3) of the Verlet rule itself
# (forces.CULL_GAP), for the fields' few steeper cells (float32 values, thin-bone interiors)
CULL_LIPSCHITZ = 2.0 * np.sqrt(3.0)

# contraction into FMAs and reassociation of the sums (no inf/nan assumptions: the margin reads stay exact)
FAST = {"contract", "reassoc", "nsz", "arcp"}


@njit(cache=True)
def side_force_gap(P, idx, areas, thick, Rrel, prel, V, lo, h, margin, bony, e, s, segE, k):
    """(sum a p grad d in B's frame, min gap d - T) over the points idx of a side (read-outs).

    The value read decides (as in contact_side); the gradient is read only where in contact.
    Without fastmath the value read is bit for bit _bspline_point's d."""
    f = np.zeros(3)
    g = np.empty(3)
    Hd = np.zeros((3, 3))
    gap = np.inf
    for jj in range(idx.shape[0]):
        j = idx[jj]
        q0 = Rrel[0, 0] * P[j, 0] + Rrel[0, 1] * P[j, 1] + Rrel[0, 2] * P[j, 2] + prel[0]
        q1 = Rrel[1, 0] * P[j, 0] + Rrel[1, 1] * P[j, 1] + Rrel[1, 2] * P[j, 2] + prel[1]
        q2 = Rrel[2, 0] * P[j, 0] + Rrel[2, 1] * P[j, 1] + Rrel[2, 2] * P[j, 2] + prel[2]
        d = _bspline_value(V, lo, h, margin, q0, q1, q2)
        gap = min(gap, d - thick[j])
        delta = thick[j] - d
        if delta > 0.0:
            _bspline_point(V, lo, h, margin, q0, q1, q2, g, Hd, False)
            ap = areas[j] * _pressure(delta, thick[j], bony, e, s, segE, k)[0]
            for r in range(3):
                f[r] += ap * g[r]
    return f, gap


@njit(cache=True, inline="always")
def _side_view(s, P, thick, side_start, side_a, side_b, side_field, corners, V_all, f_off, f_shape, f_lo, f_h,
               f_margin, cand, ncand, Rrel0, prel0, cgap, skin, cull_gap, R, p):
    """Side s of the packed arrays at the poses R, p: its field (V, lo, h, margin), A's pose in B's
    frame (Rrel, prel) and how far A moved relative to B since its Verlet list was made (0 when it
    is made now); the list cand[side_start[s]:][:ncand[s]] is brought up to date first (rebuilt
    when A moved more than `skin`: the points whose gap d - T is <= cull_gap then, each gap kept
    in cgap beside it)."""
    a0, a1 = side_start[s], side_start[s + 1]
    fi = side_field[s]
    nx, ny, nz = f_shape[fi, 0], f_shape[fi, 1], f_shape[fi, 2]
    V = V_all[f_off[fi]:f_off[fi] + nx * ny * nz].reshape((nx, ny, nz))
    lo, h, margin = f_lo[fi], f_h[fi], f_margin[fi]
    Rrel, prel = relative_pose(R, p, side_a[s], side_b[s])
    motion = corner_motion(corners[s], Rrel - Rrel0[s], prel - prel0[s]) if ncand[s] >= 0 else np.inf
    if motion > skin:
        gaps = side_gaps(P[a0:a1], Rrel, prel, thick[a0:a1], V, lo, h, margin)
        n = 0
        for j in range(a1 - a0):
            if gaps[j] <= cull_gap:
                cand[a0 + n] = j
                cgap[a0 + n] = gaps[j]
                n += 1
        ncand[s] = n
        Rrel0[s] = Rrel
        prel0[s] = prel
        motion = 0.0
    return V, lo, h, margin, Rrel, prel, motion


@njit(cache=True)
def all_force_gaps(P, areas, thick, side_start, side_a, side_b, side_field, side_bony, side_k,
                   law_start, law_e, law_s, law_segE, corners, V_all, f_off, f_shape, f_lo, f_h, f_margin,
                   cand, ncand, Rrel0, prel0, cgap, skin, cull_gap, R, p, only):
    """contact_state's read-out of the sides `only` (bool (k,)) in one call: (force on A, world
    (k, 3); min gap d - T (k,)), zero / inf for the others.

    Its own Verlet lists (cand/ncand/Rrel0/prel0, the evaluation's rule: rebuilt when A moved more
    than `skin` relative to B, candidates = recorded gap <= cull_gap); a side with no candidate
    reads every point (the exact minimum)."""
    k = side_start.shape[0] - 1
    F = np.zeros((k, 3))
    gaps = np.full(k, np.inf)
    for s in range(k):
        if not only[s]:
            continue
        a0, a1 = side_start[s], side_start[s + 1]
        ib = side_b[s]
        V, lo, h, margin, Rrel, prel, _m = _side_view(s, P, thick, side_start, side_a, side_b, side_field,
                                                      corners, V_all, f_off, f_shape, f_lo, f_h, f_margin, cand,
                                                      ncand, Rrel0, prel0, cgap, skin, cull_gap, R, p)
        Pk = P[a0:a1]
        n = ncand[s]
        idx = cand[a0:a0 + n] if n > 0 else np.arange(a1 - a0)
        l0, l1 = law_start[s], law_start[s + 1]
        fb, gaps[s] = side_force_gap(Pk, idx, areas[a0:a1], thick[a0:a1], Rrel, prel, V, lo, h, margin,
                                     side_bony[s], law_e[l0:l1], law_s[l0:l1], law_segE[l0:l1], side_k[s])
        Rb = R[ib]
        for r in range(3):
            F[s, r] = Rb[r, 0] * fb[0] + Rb[r, 1] * fb[1] + Rb[r, 2] * fb[2]
    return F, gaps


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
                         margin, bony, e, s, segE, k, Q, H, tangent, np.zeros((0, 5)), False)
    return E, sc, True


@njit(cache=True, fastmath=FAST)
def contact_side(P, idx, areas, thick, Rrel, prel, Rb, ia, ib, V, lo, h, margin,
                 bony, e, s, segE, k, Q, H, tangent, normal_out, energy_only):
    """Add one side's contact forces to Q (m, 6) and (if `tangent`) its Hessian to H (6m, 6m).

    Only the candidate points `idx` are read.  Returns (energy, sum of |force|).  normal_out
    (n, 5) or (0, 5): if given, each point in contact gets (area * pressure, grad d in B's
    frame, overlap T - d) there (the friction law's normal forces, the read-outs' forces and
    gaps; the caller zeroes the others).
    energy_only: the energy and force scale alone (Q, H, normal_out untouched), from the value
    reads only; the overlap is taken from the value read in both modes, so the energy is the
    same bit for bit (a line-search trial needs nothing else).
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
        delta = thick[j] - _bspline_value(V, lo, h, margin, q[0], q[1], q[2])
        if not delta > 0.0:
            continue  # most candidates are not in contact: the value alone decides
        p, dp, w = _pressure(delta, thick[j], bony, e, s, segE, k)
        a = areas[j]
        ap = a * p
        E += a * w
        scale += ap
        if energy_only:
            continue
        _bspline_point(V, lo, h, margin, q[0], q[1], q[2], g, Hd, tangent)
        if want_out:
            normal_out[j, 0] = ap
            normal_out[j, 1], normal_out[j, 2], normal_out[j, 3] = g[0], g[1], g[2]
            normal_out[j, 4] = delta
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
    if energy_only:
        return E, scale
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
    add_pair_block(H, Hw, ia, ib)
    return E, scale


@njit(cache=True, fastmath=FAST)
def all_contacts(P, areas, thick, side_start, side_a, side_b, side_field, side_bony, side_k,
                 law_start, law_e, law_s, law_segE, corners, V_all, f_off, f_shape, f_lo, f_h, f_margin,
                 cand, ncand, Rrel0, prel0, cgap, skin, cull_gap, R, p, Q, H, tangent, normal_out,
                 energy_only):
    """Every contact side in one call (no per-side dispatch): Verlet culling, then contact_side.

    Side s owns points side_start[s]:side_start[s+1] of the packed arrays and reads field
    side_field[s] (flat V_all[f_off:...] of shape f_shape); its candidate list lives in
    cand[side_start[s]:side_start[s] + ncand[s]] (ncand < 0: none yet), with each candidate's gap
    in cgap, and was made at the relative pose (Rrel0[s], prel0[s]).  Of the list only the
    candidates whose recorded gap is below CULL_LIPSCHITZ x the motion since then are read: the
    others cannot touch yet (the field's slope bound of the Verlet rule itself), and a point out of
    contact adds nothing, so energy, forces and tangent are the same bit for bit; a Newton iterate
    near the list's pose reads little more than the points in contact.  Returns (energy, sum of
    |force|).  normal_out (n, 5): every point's (area * pressure, grad d in B's frame, overlap),
    zero where not in contact (all zero with energy_only: the energy alone, see contact_side).
    """
    normal_out[:, :] = 0.0
    E = 0.0
    scale = 0.0
    sel = np.empty(P.shape[0], np.int64)
    for s in range(side_start.shape[0] - 1):
        a0, a1 = side_start[s], side_start[s + 1]
        ia, ib = side_a[s], side_b[s]
        V, lo, h, margin, Rrel, prel, motion = _side_view(s, P, thick, side_start, side_a, side_b, side_field,
                                                          corners, V_all, f_off, f_shape, f_lo, f_h, f_margin,
                                                          cand, ncand, Rrel0, prel0, cgap, skin, cull_gap, R, p)
        Pk = P[a0:a1]
        n = ncand[s]
        reach = CULL_LIPSCHITZ * motion
        m = 0
        for jj in range(n):  # the candidates in their list order (the sums' order unchanged)
            if cgap[a0 + jj] <= reach:
                sel[m] = cand[a0 + jj]
                m += 1
        if m == 0:
            continue
        l0, l1 = law_start[s], law_start[s + 1]
        e_s, sc = contact_side(Pk, sel[:m], areas[a0:a1], thick[a0:a1], Rrel, prel,
                               np.ascontiguousarray(R[ib]), ia, ib, V, lo, h, margin, side_bony[s],
                               law_e[l0:l1], law_s[l0:l1], law_segE[l0:l1], side_k[s], Q, H, tangent,
                               normal_out[a0:a1], energy_only)
        E += e_s
        scale += sc
    return E, scale

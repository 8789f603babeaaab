"""The numpy reference of the force model: fibers, contact sides and dead loads.

What the compiled kernels (`contact_kernels`, `fiber_kernels`) must reproduce; tests
cross-check them to 1e-9 (`ForceModel(..., kernels=False)` evaluates through here).  It
also serves distance fields that are not grids (analytic test fields), which only the
per-side path can read.
"""
from __future__ import annotations

import numpy as np

from anklelang.physics.cartilage import ContactSide, contact_side_terms
from anklelang.physics.fiber import fiber_energy, fiber_force
from anklelang.physics.kinematics import skew


def _G(g: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hessian (3x3, per row) of 1/2 g.(w x (w x r)) in w: sym(g r^T) - (g.r) I."""
    gr = np.einsum("...i,...j->...ij", g, r)
    return 0.5 * (gr + np.swapaxes(gr, -1, -2)) - np.einsum("...i,...i->...", g, r)[..., None, None] * np.eye(3)


def fibers_numpy(fm, R, p, Q, H):
    """fm's fiber forces and tangent into Q, H: (energy, sum of tension)."""
    if len(fm.f_L0) == 0:
        return 0.0, 0.0
    xo, xi, v, L = fm.fiber_lengths(R, p)
    f = fiber_force(L, fm.f_L0, fm.f_toe, fm.f_k)
    E = float(fiber_energy(L, fm.f_L0, fm.f_toe, fm.f_k).sum())
    act = np.nonzero(f > 0.0)[0]
    if len(act) == 0:
        return E, 0.0
    f, L, v = f[act], L[act], v[act]
    u = v / L[:, None]
    bo, bi = fm.fb_o[act], fm.fb_i[act]
    r_o = xo[act] - p[bo]
    r_i = xi[act] - p[bi]
    fu = f[:, None] * u
    # generalized forces: the origin bone is pulled toward the insertion and back
    _scatter_q(Q, bo, fu, np.cross(r_o, fu))
    _scatter_q(Q, bi, -fu, -np.cross(r_i, fu))
    if H is not None:
        k = fm.f_k[act]
        K = k[:, None, None] * u[:, :, None] * u[:, None, :] \
            + (f / L)[:, None, None] * (np.eye(3) - u[:, :, None] * u[:, None, :])
        J = np.zeros((len(act), 3, 12))
        J[:, :, 0:3] = -np.eye(3)
        J[:, :, 3:6] = skew(r_o)
        J[:, :, 6:9] = np.eye(3)
        J[:, :, 9:12] = -skew(r_i)
        B = np.einsum("nki,nkl,nlj->nij", J, K, J)
        B[:, 3:6, 3:6] += _G(-fu, r_o)
        B[:, 9:12, 9:12] += _G(fu, r_i)
        _scatter_pairs(H, fm.f_pair[act], bo, bi, B)
    return E, float(f.sum())


def side_numpy(fm, side: ContactSide, R, p, Q, H):
    """One contact side's forces and tangent into Q, H: (energy, sum of |force|)."""
    idx, x, d, g, Hl = fm._side_candidates_full(side, R, p, hessian=H is not None)
    delta = side.thickness[idx] - d
    act = np.nonzero(delta > 0.0)[0]
    if len(act) == 0:
        return 0.0, 0.0
    ia, ib = side.bone_a, side.bone_b
    pts = idx[act]
    delta = delta[act]
    pr, dpr, w = side.pressure(delta, side.thickness[pts])
    area = side.areas[pts]
    E = float((area * w).sum())
    n = g[act] @ R[ib].T  # grad d in world (unit for an exact distance field)
    xa = x[act]
    Hw = None
    if Hl is not None:  # field curvature, body frame of B -> world
        Rb = R[ib]
        Hw = np.matmul(np.matmul(Rb, Hl[act]), Rb.T)
    q12, h12 = contact_side_terms(n, xa - p[ia], xa - p[ib], area, pr, dpr, Hw, tangent=H is not None)
    Q[ia] += q12[:6]
    Q[ib] += q12[6:]
    if H is not None:
        _add_block(H, ia, ib, h12)
    return E, float((area * pr).sum())


def loads_numpy(fm, R, p, Q, H):
    """The dead loads' forces and rotation stiffness into Q, H: (potential, sum of |F|)."""
    b = fm.load_bone
    r = np.einsum("nij,nj->ni", R[b], fm.load_local)
    x = r + p[b]
    F = fm.load_F
    tau = np.cross(r, F)
    G = -_G(F, r) if H is not None else None
    for j, bj in enumerate(b):
        Q[bj, :3] += F[j]
        Q[bj, 3:] += tau[j]
        if G is not None:
            H[6 * bj + 3:6 * bj + 6, 6 * bj + 3:6 * bj + 6] += G[j]
    return float(-(F * x).sum()), float(np.linalg.norm(F, axis=1).sum())


def _scatter_q(Q, bones, F, T):
    np.add.at(Q[:, :3], bones, F)
    np.add.at(Q[:, 3:], bones, T)


def _add_block(H, a, b, blk):
    sa, sb = slice(6 * a, 6 * a + 6), slice(6 * b, 6 * b + 6)
    H[sa, sa] += blk[:6, :6]
    H[sa, sb] += blk[:6, 6:]
    H[sb, sa] += blk[6:, :6]
    H[sb, sb] += blk[6:, 6:]


def _scatter_pairs(H, pair, bo, bi, B):
    """Sum the 12x12 blocks of consecutive elements sharing a bone pair (pair sorted)."""
    starts = np.r_[0, np.nonzero(np.diff(pair))[0] + 1]
    sums = np.add.reduceat(B, starts, axis=0)
    for s, blk in zip(starts, sums):
        _add_block(H, int(bo[s]), int(bi[s]), blk)

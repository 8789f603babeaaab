"""Compiled (numba) pieces of the static solver's Newton iteration that numpy does slowly for
small systems: the regularised Cholesky step and the chart move of the bone poses.

The static driver makes ~10^3-10^4 Newton trials per run on 6-30 free DOFs; in numpy the
Cholesky factor, two general solves and one Rodrigues formula per bone cost ~60 us of
interpreter and LAPACK dispatch per trial, more than the solve itself on small models
(the diagnosis's 3 mm contact samples).  Same arithmetic as the numpy versions
(`backends.dart.static_solver`, `kinematics.rotvec_to_matrix`) up to roundoff.
"""
from __future__ import annotations

import numpy as np
from numba import njit

import anklelang.physics.kernel_stamp  # noqa: F401  (first: one cache stamp for all the kernel files)


@njit(cache=True)
def _cholesky_solve(A, shift, b, L, y):
    """y = (A + shift I)^-1 b by Cholesky (L, y: work arrays); False if not positive definite."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j] + shift
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:  # also NaN: LAPACK's dpotrf test
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    for i in range(n):  # L z = b
        t = b[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T y = z
        t = y[i]
        for k in range(i + 1, n):
            t -= L[k, i] * y[k]
        y[i] = t / L[i, i]
    return True


@njit(cache=True)
def regularised_newton_step(Hs, g, mu, hmax):
    """Solve (H + mu' I) y = -g with the smallest mu' >= mu (of a x10 ladder) that makes the matrix
    positive definite; -g / mu' if none of 30 does."""
    n = g.shape[0]
    L = np.zeros((n, n))
    y = np.empty(n)
    mg = -g
    mu_try = max(mu, 1e-10 * hmax)
    for _ in range(30):
        if _cholesky_solve(Hs, mu_try, mg, L, y):
            return y
        mu_try = max(mu_try * 10.0, 1e-6 * hmax, 1e-6)
    return mg / mu_try


@njit(cache=True)
def sufficient_decrease(Et, E, alpha, slope, force_scale):
    """Armijo's test of a trial energy, with an allowance for the roundoff of energies of order
    force_scale (shared by the compiled Newton loop and its Python reference)."""
    roundoff = 1e-11 * (abs(E) + force_scale + 1.0)
    return Et <= E + 1e-4 * alpha * slope + roundoff


@njit(cache=True)
def raised_damping(mu, hmax):
    """The Levenberg damping after a step that does not descend: ten times larger, and at least
    1e-6 of the largest scaled pivot."""
    return max(mu * 10.0, 1e-6 * hmax, 1e-6)


@njit(cache=True)
def damping_after_step(mu, alpha, hmax):
    """The damping after an accepted step: a tenth after a full step, zero once negligible."""
    mu = mu * 0.1 if alpha == 1.0 else mu
    return 0.0 if mu < 1e-12 * hmax else mu


@njit(cache=True)
def move_poses(R, p, full):
    """(R', p'): every bone b moved by full[b] = (t, w) in the local chart, R' = exp([w]) R, p' = p + t."""
    R2 = R.copy()
    p2 = p.copy()
    K = np.zeros((3, 3))
    A = np.empty((3, 3))
    for b in range(p.shape[0]):
        for r in range(3):
            p2[b, r] = p[b, r] + full[b, r]
        w0, w1, w2 = full[b, 3], full[b, 4], full[b, 5]
        if abs(w0) + abs(w1) + abs(w2) == 0.0:
            continue
        th = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        K[0, 1], K[0, 2], K[1, 2] = -w2, w1, -w0
        K[1, 0], K[2, 0], K[2, 1] = w2, -w1, w0
        if th < 1e-8:
            c1, c2 = 1.0, 0.5
        else:
            c1, c2 = np.sin(th) / th, (1.0 - np.cos(th)) / th ** 2
        for r in range(3):
            for c in range(3):
                kk = K[r, 0] * K[0, c] + K[r, 1] * K[1, c] + K[r, 2] * K[2, c]
                A[r, c] = (1.0 if r == c else 0.0) + c1 * K[r, c] + c2 * kk
        for r in range(3):
            for c in range(3):
                R2[b, r, c] = A[r, 0] * R[b, 0, c] + A[r, 1] * R[b, 1, c] + A[r, 2] * R[b, 2, c]
    return R2, p2


@njit(cache=True)
def pose_increments(R0, p0, R1, p1):
    """(m, 6): per bone (p1 - p0, the world rotation vector of R1 R0^T), the inverse of the chart
    move (kinematics.matrix_to_rotvec per bone, angle in [0, pi])."""
    m = p0.shape[0]
    out = np.empty((m, 6))
    D = np.empty((3, 3))
    for b in range(m):
        for r in range(3):
            out[b, r] = p1[b, r] - p0[b, r]
            for c in range(3):
                D[r, c] = R1[b, r, 0] * R0[b, c, 0] + R1[b, r, 1] * R0[b, c, 1] + R1[b, r, 2] * R0[b, c, 2]
        c = min(max((D[0, 0] + D[1, 1] + D[2, 2] - 1.0) / 2.0, -1.0), 1.0)
        th = np.arccos(c)
        v0, v1, v2 = D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]
        if th < 1e-8:
            f = 0.5
        elif np.pi - th < 1e-6:  # near pi: the axis from the symmetric part
            i = 0
            for k in range(1, 3):
                if D[k, k] > D[i, i]:
                    i = k
            s = np.sqrt(max((D[i, i] + 1.0) / 2.0, 1e-300))
            for r in range(3):
                out[b, 3 + r] = ((D[r, i] + (1.0 if r == i else 0.0)) / 2.0) / s * th
            continue
        else:
            f = th / (2.0 * np.sin(th))
        out[b, 3], out[b, 4], out[b, 5] = f * v0, f * v1, f * v2
    return out

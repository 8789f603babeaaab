"""The static solver's Newton iteration in one compiled call (`backends.dart.static_solver`).

Why: a Newton iteration of the static driver is ~10 compiled kernel calls (fibers, contact,
loads, friction, lag, Cholesky step, chart move) glued by Python and small numpy operations;
on the reference ankle that glue cost ~0.5 ms an iteration, a fifth of the static driver's time
(docs/performance.md, "Static driver").  Here the same loop (`StaticSolver._newton`, which stays
the reference and the path for force models without packed grid fields) calls the same kernels
from compiled code: the same arithmetic, the same sequence of evaluations, trials and lags, so
the same iterates up to the summation order of a few dot products (roundoff).

The force model travels as tuples of its arrays: fibers (`fib`), the packed contact sides with
their Verlet lists (`packed`, mutated as in `ForceModel.evaluate`), the dead loads (`loads`), the
friction state (`fric`, its lag `muN`/`nrm` re-taken in place in follow mode) and the proximal
term of a damped descent (`prox`: metric W, centre pose, its tangent; `backends.dart.snap_through`).

Compile time (it is part of every installation, docs/performance.md "Session 8"): the loop's
pieces (`_frictionless`, `_energy`, `_with_friction`, `_proximal_term`, `_residual`) are inlined
into `newton` by numba (`inline="always"`) instead of being compiled functions of their own, each
of which LLVM re-optimised and code-generated with its own copy of every kernel it calls; and flags
go to the other kernels as plain bools, `bool(False)` rather than `False`, because numba compiles a
kernel once more for every literal True/False it is passed (a `Literal[bool]` signature beside
the `bool` one of the Python callers).  The two took the install compile from 183 to 111 s of CPU
(load 9); the arithmetic is the same (answers byte-identical).
"""
from __future__ import annotations

import numpy as np
from numba import njit

import anklelang.physics.kernel_stamp  # noqa: F401  (first: one cache stamp for all the kernel files)

from anklelang.physics.contact_kernels import all_contacts
from anklelang.physics.fiber_kernels import dead_loads, fibers
from anklelang.physics.friction_kernel import friction, lag
from anklelang.physics.newton_kernels import (damping_after_step, move_poses, pose_increments, raised_damping,
                                              regularised_newton_step, sufficient_decrease)

@njit(cache=True, inline="always")
def _proximal_term(R, p, prox, Q, energy_only):
    """The proximal term 1/2 d^T W d (d: pose increment from the centre) at (R, p): subtracts its
    restoring force W d from Q (unless energy_only) and returns its energy."""
    W, Rc, pc = prox[0], prox[1], prox[2]
    d = pose_increments(Rc, pc, R, p)
    e = 0.0
    for b in range(d.shape[0]):
        for r in range(6):
            f = 0.0
            for c in range(6):
                f += W[b, r, c] * d[b, c]
            e += d[b, r] * f
            if not energy_only:
                Q[b, r] -= f
    return 0.5 * e


@njit(cache=True, inline="always")
def _frictionless(R, p, fib, has_fib, packed, skin, gap, normal_out, loads, has_loads, prox, has_prox,
                  tangent):
    """ForceModel.evaluate without friction (and Proximal.evaluate's term): (Q, E, H, scale)."""
    m = p.shape[0]
    Q = np.zeros((m, 6))
    H = np.zeros((6 * m, 6 * m)) if tangent else np.zeros((0, 0))
    E, scale = 0.0, 0.0
    if has_fib:
        E, scale = fibers(R, p, fib[0], fib[1], fib[2], fib[3], fib[4], fib[5], fib[6], Q, H, tangent)
    e, s = all_contacts(*packed, skin, gap, R, p, Q, H, tangent, normal_out, False)
    E += e
    scale += s
    if has_loads:
        e, s = dead_loads(R, p, loads[0], loads[1], loads[2], Q, H, tangent)
        E += e
        scale += s
    if has_prox:
        E += _proximal_term(R, p, prox, Q, bool(False))
        if tangent:
            H += prox[3]
    return Q, E, H, scale


@njit(cache=True, inline="always")
def _energy(R, p, fib, has_fib, packed, skin, gap, normal_out, loads, has_loads, prox, has_prox, fric,
            has_fric):
    """ForceModel.energy (Proximal.energy): the energy alone of a shortened line-search trial."""
    m = p.shape[0]
    Q = np.zeros((m, 6))
    no_h = np.zeros((0, 0))
    E = 0.0
    if has_fib:
        E, _s = fibers(R, p, fib[0], fib[1], fib[2], fib[3], fib[4], fib[5], fib[6], Q, no_h, bool(False))
    e, _s = all_contacts(*packed, skin, gap, R, p, Q, no_h, False, normal_out, True)
    E += e
    if has_loads:
        E += dead_loads(R, p, loads[0], loads[1], loads[2], Q, no_h, bool(False))[0]
    if has_prox:
        E += _proximal_term(R, p, prox, Q, bool(True))
    if has_fric:
        E += friction(R, p, fric[0], fric[1], fric[2], fric[3], fric[4], fric[5], fric[6], Q, no_h,
                     bool(False))[0]
    return E


@njit(cache=True, inline="always")
def _with_friction(R, p, Q0, E0, H0, s0, fric, tangent):
    """ForceModel.with_friction: the frictionless parts plus friction at the current lag."""
    Q = Q0.copy()
    H = H0.copy() if tangent else np.zeros((0, 0))
    e, s, _k = friction(R, p, fric[0], fric[1], fric[2], fric[3], fric[4], fric[5], fric[6], Q, H, tangent)
    return Q, E0 + e, H, s0 + s


@njit(cache=True, inline="always")
def _residual(Q, scale, free, force_scale):
    q = Q.ravel()
    t = 0.0
    for i in range(free.shape[0]):
        r = q[free[i]] * scale[free[i]]
        t += r * r
    return np.sqrt(t) / (force_scale + 1.0)


@njit(cache=True)
def newton(R, p, free, max_iter, follow, Q, E, H, sc, Q0, E0, H0, s0, scale, tol, ftol, max_step,
           fib, has_fib, packed, skin, gap, normal_out, loads, has_loads, prox, has_prox, fric, has_fric):
    """StaticSolver._newton from the evaluation (Q, E, H, sc) at (R, p), its frictionless part
    (Q0, E0, H0, s0): (status, R, p, residual, iterations, Q, E, H, sc, Q0, E0, H0, s0, normal
    forces left at the returned pose); status 0 converged, 1 iterations used up, 2 line search
    failed (the evaluation is then the last accepted iterate's)."""
    nf = free.shape[0]
    S = np.empty(nf)
    for i in range(nf):
        S[i] = scale[free[i]]
    m6 = 6 * p.shape[0]
    full = np.zeros(m6)
    g = np.empty(nf)
    Hs = np.empty((nf, nf))
    mu = 0.0
    change = np.inf if follow else 0.0
    normal_here = False
    Rt, pt = R, p
    tQ0, tE0, tH0, ts0 = Q0, E0, H0, s0
    tQ, tE, tH, ts = Q, E, H, sc
    for it in range(1, max_iter + 1):
        res = _residual(Q, scale, free, sc)
        if res <= tol and change <= ftol * (sc + 1.0):
            return 0, R, p, res, it - 1, Q, E, H, sc, Q0, E0, H0, s0, normal_here
        q = Q.ravel()
        hmax = 0.0
        for i in range(nf):
            g[i] = -q[free[i]] * S[i]
            for j in range(nf):
                Hs[i, j] = H[free[i], free[j]] * S[i] * S[j]
            hmax = max(hmax, abs(Hs[i, i]))
        hmax = max(hmax, 1e-12)
        accepted = False
        alpha = 1.0
        et_full = False
        for _attempt in range(12):
            y = regularised_newton_step(Hs, g, mu, hmax)
            n_inf = np.abs(y).max()
            if n_inf > max_step:
                y *= max_step / n_inf
            slope = 0.0
            for i in range(nf):
                slope += g[i] * y[i]
            if slope >= 0:
                mu = raised_damping(mu, hmax)
                continue
            alpha = 1.0
            for _ls in range(10):
                for i in range(nf):
                    full[free[i]] = alpha * y[i] * S[i]
                Rt, pt = move_poses(R, p, full.reshape(-1, 6))
                if alpha < 1.0:
                    et_full = False
                    Et = _energy(Rt, pt, fib, has_fib, packed, skin, gap, normal_out, loads, has_loads,
                                 prox, has_prox, fric, has_fric)
                else:
                    et_full = True
                    tQ0, tE0, tH0, ts0 = _frictionless(Rt, pt, fib, has_fib, packed, skin, gap, normal_out,
                                                       loads, has_loads, prox, has_prox, bool(True))
                    if has_fric:
                        tQ, tE, tH, ts = _with_friction(Rt, pt, tQ0, tE0, tH0, ts0, fric, not follow)
                    else:
                        tQ, tE, tH, ts = tQ0, tE0, tH0, ts0
                    Et = tE
                if sufficient_decrease(Et, E, alpha, slope, sc):
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            mu = raised_damping(mu, hmax)
        if not accepted:
            return 2, R, p, res, it - 1, Q, E, H, sc, Q0, E0, H0, s0, False
        R, p = Rt, pt
        mu = damping_after_step(mu, alpha, hmax)
        if not et_full:  # a shortened step: evaluated in full now
            tQ0, tE0, tH0, ts0 = _frictionless(R, p, fib, has_fib, packed, skin, gap, normal_out, loads,
                                               has_loads, prox, has_prox, bool(True))
            if has_fric and not follow:
                tQ, tE, tH, ts = _with_friction(R, p, tQ0, tE0, tH0, ts0, fric, bool(True))
            else:
                tQ, tE, tH, ts = tQ0, tE0, tH0, ts0
        normal_here = True
        Q0, E0, H0, s0 = tQ0, tE0, tH0, ts0
        if follow:  # the normal forces of this iterate re-taken (its contact pass left them)
            change = lag(normal_out, fric[7], fric[5], fric[4])
            Q, E, H, sc = _with_friction(R, p, Q0, E0, H0, s0, fric, bool(True))
        else:
            Q, E, H, sc = tQ, tE, tH, ts
    res = _residual(Q, scale, free, sc)
    if res <= tol and change <= ftol * (sc + 1.0):
        return 0, R, p, res, max_iter, Q, E, H, sc, Q0, E0, H0, s0, normal_here
    return 1, R, p, res, max_iter, Q, E, H, sc, Q0, E0, H0, s0, normal_here

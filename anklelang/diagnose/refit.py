"""Refit a screened candidate: bounded nonlinear least squares over all its parameters, then its evidence.

Started from the best of a few multiples of the screen's linear estimate (a load's joints stiffen as they
seat, a slack band overshoots), continued along the effect while far from the noise (continuation.py),
given the same toe recalibration as the model without it, and scored against it (stats.evidence); the
standard errors come from the Jacobian at the fit (none on a bound, none for a parameter the recordings
do not depend on).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from anklelang.diagnose import stats
from anklelang.diagnose.continuation import RAY_ROUNDS, ray_points
from anklelang.diagnose.mechanisms import Candidate
from anklelang.diagnose.observations import Observations, rms
from anklelang.diagnose.recalibrate import Recalibration
from anklelang.diagnose.screen import Screen


@dataclass
class Fit:
    cand: Candidate
    x: np.ndarray
    z_fit: np.ndarray
    chi2_fit: float
    chi2_mech_recal: float
    recal_values: dict[str, float]
    z_hold_after: np.ndarray | None
    evidence: stats.Evidence
    evaluations: int
    note: str = ""
    se: np.ndarray | None = None  # standard error per parameter (NaN on a bound)
    J: np.ndarray | None = None  # Jacobian of z in the parameters at the fit (fitted cases)
    z_mech_recal: np.ndarray | None = None  # z with the mechanism and its recalibration
    cv: dict | None = None  # leave-one-case-out prediction (crossvalidate.py)
    on_bounds: list[str] = field(default_factory=list)  # parameters that ended on a bound (sentences)
    alternatives: list[dict] = field(default_factory=list)  # fits the data cannot separate from this one
    profile: list[dict] = field(default_factory=list)  # amplitude pinned, the rest refitted (identify.py)
    unidentified: list[str] = field(default_factory=list)  # parameters the recorded values do not depend on

    def describe_with_se(self) -> dict[str, tuple[float, float]]:
        """Reported parameters (cand.describe) with SEs propagated through describe() linearly."""
        base = self.cand.describe(self.x)
        if self.se is None or not len(self.x):
            return {k: (v, float("nan")) for k, v in base.items()}
        out = {}
        lo, hi = self.cand.bounds()
        grads = []
        for j in range(len(self.x)):
            h = 1e-6 * (hi[j] - lo[j])
            xp = self.x.copy()
            xp[j] += h
            d = self.cand.describe(xp)
            grads.append({k: (d[k] - base[k]) / h for k in base})
        for key, v in base.items():
            terms = [g[key] * s for g, s in zip(grads, self.se) if g[key] != 0.0]
            out[key] = (v, float(np.sqrt(sum(t * t for t in terms))) if terms else float("nan"))
        return out



REFIT_ITERATIONS = 8  # Jacobian evaluations per refit (each costs k runs per protocol, in parallel)
EXTRA_ROUNDS = 2  # more rounds of REFIT_ITERATIONS for a fit that ran out of evaluations while still gaining
CONTINUE_GAIN = 0.10  # ... by at least this fraction of its chi-square in the round
CONTINUE_ABOVE = 1.5  # ... and whose reduced chi-square is still above this (noise: 1)
# starts along the linear screen's estimate: the response of a load or a tension-only band is not linear,
# so the projection may undershoot (seating stiffens with load) or overshoot (slack fibers)
START_FRACTIONS = (0.3, 1.0, 3.0)
REFIT_STEP = 0.01  # finite-difference step as a fraction of each parameter's range


def _fd_jacobian(ev, cand: Candidate, obs: Observations, x: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """Forward differences of z in every parameter, the k runs as one parallel batch."""
    lo, hi = cand.bounds()
    span = hi - lo
    pts, hs = [], []
    for j in range(len(x)):
        h = REFIT_STEP * span[j]
        if x[j] + h > hi[j]:
            h = -h
        xp = x.copy()
        xp[j] += h
        pts.append(xp)
        hs.append(h)
    zs = ev.z_batch([(cand, p, obs, None) for p in pts])
    zs = [np.full(len(obs), PENALTY_Z) if z is None else z for z in zs]
    return np.column_stack([(z - f0) / h for z, h in zip(zs, hs)])


def standard_errors(cand: Candidate, x: np.ndarray, z: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Asymptotic SE of each fitted parameter: s^2 (J'J)^-1 with s^2 the reduced chi-square (>= 1).

    z is already in units of the recording SDs, so s^2 = 1 when the mechanism explains the data
    to within noise; a larger s^2 widens the intervals for a fit that is still poor.  A parameter
    on its bound gets NaN: there the quadratic approximation does not hold.
    """
    n, k = J.shape
    s2 = max(1.0, float(z @ z) / max(n - k, 1))
    cov = s2 * np.linalg.pinv(J.T @ J)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    lo, hi = cand.bounds()
    tol = 1e-3 * (hi - lo)
    se[(x <= lo + tol) | (x >= hi - tol)] = np.nan
    se[~identified(J)] = np.nan  # the recordings do not depend on it: no SE, not "0 +- 0"
    return se


def identified(J: np.ndarray) -> np.ndarray:
    """Per parameter: do the recorded values depend on it at the fit (a non-zero Jacobian column)?
    (Measured: a calcaneus marker frame's rotations move none of the recorded calcaneus dx, dy.)"""
    return np.linalg.norm(J, axis=0) > 1e-9 if J.size else np.zeros(J.shape[1], bool)


def _least_squares(ev, cand: Candidate, obs: Observations, x0: np.ndarray, count: list[int],
                   max_nfev: int = REFIT_ITERATIONS, rounds: int = 1 + EXTRA_ROUNDS
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Bounded nonlinear least squares with a forward-difference Jacobian evaluated as one batch.

    Returns (x, z at x, the Jacobian at x if one was computed there, else None): the refit reuses
    them for the standard errors instead of simulating the same points again."""
    lo, hi = cand.bounds()
    span = hi - lo
    cache: dict[bytes, np.ndarray] = {}
    jacs: dict[bytes, np.ndarray] = {}

    def fun(x):
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            count[0] += 1
            cache[key] = ev.z_batch([(cand, np.asarray(x, float), obs, None)])[0]
            if cache[key] is None:
                cache[key] = np.full(len(obs), PENALTY_Z)
        return cache[key]

    def jac(x):
        x = np.asarray(x, float)
        key = x.tobytes()
        if key not in jacs:
            count[0] += len(x)
            jacs[key] = _fd_jacobian(ev, cand, obs, x, fun(x))
        return jacs[key]

    def best_seen():  # the best point so far (trf may end on a rejected step)
        key, z = min(cache.items(), key=lambda kv: float(kv[1] @ kv[1]))
        return np.frombuffer(key, float).copy(), z

    x0 = np.minimum(np.maximum(x0, lo + 1e-6 * span), hi - 1e-6 * span)
    chi_start = float(fun(x0) @ fun(x0))
    for _round in range(rounds):
        sol = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale=span / 10.0,
                            max_nfev=max_nfev, ftol=1e-3, xtol=1e-3, gtol=1e-6)
        fun(sol.x)
        x0, zb = best_seen()
        chi = float(zb @ zb)
        # go on only while a round that ran out of evaluations still gains much and the fit is still
        # far from the noise (a load far beyond the screen's linear estimate: the first round stopped at
        # 69 of 180 N on a navicular pull); a wrong mechanism plateaus and stops here
        if sol.status != 0 or chi > (1.0 - CONTINUE_GAIN) * chi_start or chi <= CONTINUE_ABOVE * len(obs):
            break
        chi_start = chi
    # still far from the noise: probe the same effect larger and smaller (continuation.py) and resume the
    # local fit from a probe that gains much (a bump along the way stopped it)
    for _round in range(RAY_ROUNDS if rounds > 1 else 0):
        if chi <= CONTINUE_ABOVE * len(obs):
            break
        pts = [p for p in ray_points(cand, x0) if p.tobytes() not in cache]
        if not pts:
            break
        count[0] += len(pts)
        for p, z in zip(pts, ev.z_batch([(cand, p, obs, None) for p in pts])):
            cache[p.tobytes()] = np.full(len(obs), PENALTY_Z) if z is None else z
        xr, zr = best_seen()
        if float(zr @ zr) > (1.0 - CONTINUE_GAIN) * chi:
            break
        xr = np.minimum(np.maximum(xr, lo + 1e-6 * span), hi - 1e-6 * span)
        least_squares(fun, xr, jac=jac, bounds=(lo, hi), x_scale=span / 10.0,
                      max_nfev=REFIT_ITERATIONS, ftol=1e-3, xtol=1e-3, gtol=1e-6)
        x0, zb = best_seen()
        chi = float(zb @ zb)
    return x0, zb, jacs.get(x0.tobytes())


PENALTY_Z = 50.0  # z of a point whose run failed (as Evaluator.z)


def refit(ev, sc: Screen, obs: Observations, rc: Recalibration, hold: Observations | None,
          chi2_recal: float, z_hold_ref: np.ndarray | None) -> Fit:
    cand = sc.cand
    count = [0]
    if cand.k == 0:
        x, se, J = np.zeros(0), np.zeros(0), np.zeros((len(obs), 0))
        z = ev.z_batch([(cand, None, obs, None)])[0]
        z = np.full(len(obs), PENALTY_Z) if z is None else z
        count[0] = 1
    else:
        lo, hi = cand.bounds()
        off = cand.x_off()
        # try a few multiples of the linear projection in one parallel batch and start from the best
        starts = []
        for frac in START_FRACTIONS:
            x0 = np.clip(off + frac * (sc.x_lin - off), lo, hi)
            for j, p in enumerate(cand.params):
                if not p.screened and x0[j] == p.off and p.screen != p.off:
                    x0[j] = p.screen
            starts.append(x0)
        zs = ev.z_batch([(cand, x0, obs, None) for x0 in starts])
        count[0] += len(starts)
        best = min(range(len(starts)), key=lambda i: np.inf if zs[i] is None else float(zs[i] @ zs[i]))
        x, z, J = _least_squares(ev, cand, obs, starts[best], count)
        if J is None:
            count[0] += len(x)
            J = _fd_jacobian(ev, cand, obs, x, z)
        se = standard_errors(cand, x, z, J)
    chi_fit = float(z @ z)
    # give the mechanism the same recalibration chance as the model without it (verified)
    d = rc.solve(z)
    recal = rc.values(d) if d.size else {}
    chi_mr, z_mr = chi_fit, z
    # the recalibrated fit and the held-out prediction in one parallel batch
    has_hold = hold is not None and len(hold) > 0
    jobs = ([(cand, x, obs, recal)] if recal else []) + ([(cand, x, hold, None)] if has_hold else [])
    zs = ev.z_batch(jobs) if jobs else []
    z_hold = zs[-1] if has_hold else None
    if z_hold is None and has_hold:
        z_hold = np.full(len(hold), PENALTY_Z)
    if recal:
        z_r = zs[0]
        if z_r is not None and float(z_r @ z_r) < chi_fit:
            chi_mr, z_mr = float(z_r @ z_r), z_r
        else:
            recal = {}
    ev_ = stats.evidence(chi2_recal, chi_mr, len(z), max(cand.k, 1), len(rc.paths),
                         rms(z_hold_ref) if z_hold is not None else None,
                         rms(z_hold) if z_hold is not None else None)
    return Fit(cand, x, z, chi_fit, chi_mr, recal, z_hold, ev_, count[0], se=se, J=J, z_mech_recal=z_mr,
               on_bounds=cand.on_bounds(x),
               unidentified=[f"{p.name} is not identified: the recorded values do not depend on it (left at "
                             f"{v:.4g} {p.unit})" for p, v, ok in zip(cand.params, x, identified(J)) if not ok])


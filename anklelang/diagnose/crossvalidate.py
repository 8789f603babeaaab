"""Leave-one-case-out prediction of a refitted mechanism (what choose.py decides on).

For each fitted case c the mechanism's parameters and the toe recalibration are
re-fitted to the *other* fitted cases, and case c is then simulated with them.
The re-fit is one bounded Gauss-Newton step from the fit to all fitted cases,
on the Jacobians already computed there (exact for a linear response; the
prediction itself is a full simulation).  The held-out cases are never used.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from anklelang.diagnose.observations import Observations

RIDGE = 1e-2  # relative weight of the pull toward the full fit (per column norm)


def _recal_vector(rc, values: dict) -> np.ndarray:
    return np.array([values.get(p, v) for p, v in zip(rc.paths, rc.x0)], float) - rc.x0 if rc.paths else np.zeros(0)


def _loo(ev, cand, x, d, z, J, lo, hi, obs: Observations, rc) -> dict | None:
    cases = obs.cases()
    if len(cases) < 2:
        return None
    k = len(x)
    A = np.hstack([J, rc.J]) if rc.J.shape[1] else J
    lb = np.r_[lo - x, rc.lower - rc.x0 - d]
    ub = np.r_[hi - x, rc.upper - rc.x0 - d]
    # a small ridge toward "no change": a direction the other cases do not see stays where the full
    # fit put it instead of wandering anywhere within its bounds
    ridge = RIDGE * np.diag(np.linalg.norm(A, axis=0) + 1e-12) if A.shape[1] else A[:0]
    jobs, steps = [], []
    for c in cases:
        train = obs.case != c
        if A.shape[1]:
            low = np.minimum(lb, 0.0)
            At = np.vstack([A[train], ridge])
            zt = np.r_[z[train], np.zeros(A.shape[1])]
            step = lsq_linear(At, -zt, bounds=(low, np.maximum(ub, low + 1e-9))).x
        else:
            step = np.zeros(0)
        xc, dc = x + step[:k], d + step[k:]
        recal = rc.values(dc) if rc.paths else None
        jobs.append((cand, xc if k else None, obs.subset(obs.case == c), recal))
        steps.append(step)
    zs = ev.z_batch(jobs)
    per_case = {}
    for c, zc in zip(cases, zs):
        per_case[c] = float("inf") if zc is None else float(zc @ zc)
    return {"chi2": float(sum(per_case.values())), "per_case": per_case}


def cross_validate(ev, fit, obs: Observations, rc) -> dict | None:
    """Leave-one-case-out chi-square of a refitted mechanism (+ its recalibration)."""
    cand = fit.cand
    lo, hi = cand.bounds()
    z = fit.z_mech_recal if fit.z_mech_recal is not None else fit.z_fit
    J = fit.J if fit.J is not None else np.zeros((len(z), 0))
    return _loo(ev, cand, np.asarray(fit.x, float), _recal_vector(rc, fit.recal_values), z, J, lo, hi, obs, rc)


def cross_validate_recal(ev, obs: Observations, rc, z_recal: np.ndarray, recal_values: dict) -> dict | None:
    """The same for the model without any mechanism (toe recalibration only)."""
    e = np.zeros(0)
    return _loo(ev, None, e, _recal_vector(rc, recal_values), z_recal, np.zeros((len(z_recal), 0)), e, e, obs, rc)

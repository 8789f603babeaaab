"""Leave-one-case-out prediction of a refitted mechanism (what choose.py decides on).

For each fitted case c the mechanism's parameters are re-fitted to the *other*
fitted cases, and case c is then simulated with them.  The re-fit is one bounded
Gauss-Newton step from the fit to all fitted cases, on the Jacobian already
computed there (exact for a linear response; the prediction itself is a full
simulation), with a small ridge toward the full fit, and the step shrunk by how much
the other cases gain from it (by k / gain: a gain of k is what k parameters buy from
noise alone).  Cases that barely see the mechanism then leave it where the full fit
put it (they carry no information about it); cases that contradict it move it.  The
held-out cases are never used.

Besides each left-out case's chi-square, the result keeps what the choice needs to tell a test from
none (choose.choice_score): each case's chi-square in the fit to all fitted cases (`fit_per_case`) and
each case's **leverage** (`leverage`): the largest eigenvalue of the case's block of the fit's hat
matrix, J_c (J'J + ridge)^-1 J_c', from the Jacobian already computed (no run).  It is the share of
the information on some direction of the parameters that case c's prediction depends on which c itself
holds: near 1, the other cases do not see that direction, so c's left-out prediction is not a
prediction from them (the re-fit leaves it where c's own data put it); 0, c's prediction does not
depend on the parameters at all.

The toe recalibration is a calibration both models share (the model with the
mechanism and the model without it): it stays at each model's fit to all fitted
cases.  Re-fitting nine collinear toe regions to two cases instead moves them
along directions those cases do not see, and the left-out case is then mispredicted
by either model (measured on the concealed talocalcaneal band: 520-560 of the
left-out ER30's chi-square for every model, mechanism or not), so the comparison
says nothing about the mechanism.  What this asks is whether the mechanism's own
parameters transfer from some cases to another.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear

from anklelang.diagnose.observations import Observations

RIDGE = 1e-2  # relative weight of the pull toward the full fit (per column norm)


def leverage(J: np.ndarray, obs: Observations) -> dict[str, float]:
    """Each fitted case's leverage (module docstring): max eigenvalue of J_c (J'J + ridge)^-1 J_c'."""
    from scipy.linalg import eigh

    A = J.T @ J + np.diag((RIDGE * (np.linalg.norm(J, axis=0) + 1e-12)) ** 2)
    A += np.eye(len(A)) * 1e-12 * max(float(np.max(np.diag(A))), 1e-300)
    out = {}
    for c in obs.cases():
        Jc = J[obs.case == c]
        out[c] = float(min(1.0, max(0.0, eigh(Jc.T @ Jc, A, eigvals_only=True)[-1]))) if Jc.size else 0.0
    return out


def _loo(ev, cand, x, z, J, lo, hi, obs: Observations, recal: dict | None) -> dict | None:
    cases = obs.cases()
    if len(cases) < 2:
        return None
    k = len(x)
    fit_per_case = {c: float(z[obs.case == c] @ z[obs.case == c]) for c in cases}
    extra = {"fit_per_case": fit_per_case, "refitted_parameters": float(k)}
    if k and np.all(np.isfinite(J)):  # (no leverage: choose.cases_tested counts every left-out case)
        try:
            extra["leverage"] = leverage(J, obs)
        except np.linalg.LinAlgError:
            pass
    if k == 0:  # nothing to re-fit: the left-out cases are predicted by the fit itself
        return {"chi2": float(sum(fit_per_case.values())), "per_case": dict(fit_per_case), **extra}
    # a small ridge toward "no change": a direction the other cases do not see stays where the full
    # fit put it instead of wandering anywhere within its bounds
    ridge = RIDGE * np.diag(np.linalg.norm(J, axis=0) + 1e-12)
    lb, ub = np.minimum(lo - x, 0.0), np.maximum(hi - x, 0.0)
    jobs = []
    for c in cases:
        train = obs.case != c
        At = np.vstack([J[train], ridge])
        zt = np.r_[z[train], np.zeros(k)]
        step = lsq_linear(At, -zt, bounds=(lb, np.maximum(ub, lb + 1e-9))).x
        # shrink the move toward the full fit by how much the other cases want it (positive-part
        # James-Stein): a chi-square gain of k is what k parameters buy from noise alone, so cases that
        # barely see the mechanism do not move it (they have no information), cases that contradict it do
        gain = float(z[train] @ z[train] - np.sum((z[train] + J[train] @ step) ** 2))
        step = step * (max(0.0, 1.0 - k / gain) if gain > 0 else 0.0)
        jobs.append((cand, np.clip(x + step, lo, hi), obs.subset(obs.case == c), recal or None))
    zs = ev.z_batch(jobs)
    per_case = {c: (float("inf") if zc is None else float(zc @ zc)) for c, zc in zip(cases, zs)}
    return {"chi2": float(sum(per_case.values())), "per_case": per_case, **extra}


def cross_validate(ev, fit, obs: Observations, rc=None) -> dict | None:
    """Leave-one-case-out chi-square of a refitted mechanism (its toe recalibration held)."""
    cand = fit.cand
    lo, hi = cand.bounds()
    z = fit.z_mech_recal if fit.z_mech_recal is not None else fit.z_fit
    if fit.J is None and cand.k:  # left at its start (rank.DOMINATED): nothing to re-fit from (choose.unrefitted)
        return None
    J = fit.J if fit.J is not None else np.zeros((len(z), 0))
    x = np.asarray(fit.x, float)
    if J.shape[1] != len(x):
        x, J, lo, hi = np.zeros(0), np.zeros((len(z), 0)), np.zeros(0), np.zeros(0)
    return _loo(ev, cand, x, z, J, lo, hi, obs, fit.recal_values)


def cross_validate_recal(ev, obs: Observations, rc, z_recal: np.ndarray, recal_values: dict) -> dict | None:
    """The same for the model without any mechanism: its recalibration is held, so this is its fit."""
    e = np.zeros(0)
    return _loo(ev, None, e, z_recal, np.zeros((len(z_recal), 0)), e, e, obs, recal_values)

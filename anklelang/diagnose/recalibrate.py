"""What re-fitting the existing model alone could fix: the toe regions' Jacobian (the recalibration subspace).

Every mechanism is judged by what it explains *beyond* this: the nine ankle ligaments' toe regions (bounds
0-0.2 l0, thesis 3.3) are what a re-fit of the spec as given could change, so an effect they absorb is no
evidence of missing physics (the toe_null case).

The recalibration is iterated (`iterate`, session 14): chord steps on the same Jacobian, each verified by a
simulation, while the fitted cases' chi-square falls by CHORD_GAIN or more.  A toe region's response is far
from linear (slack, then taut), so one linearised step leaves part of what the toes can absorb, and the
likelihood-ratio test of a mechanism is then made against a null model short of its own optimum: on toe_null
(proof tier) one step left chi-square 83.2, two more 66.7 (the truth's own toes: 72.6), and the syndesmotic
stiffening at its 10 x bound, 65.9, had "gained" 17.3 of what the toes alone reach.  A mechanism that passes
against the one-step model and not against the iterated one gets the same iterations (`same_chance`), so its
verdict is decided at the same recalibration effort.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import lsq_linear

from anklelang.diagnose.observations import Observations

TOE_STEP = 0.3  # mm, finite-difference step on the existing toe regions
CHORD_STEPS = 3  # further verified toe steps on the same Jacobian at most ...
CHORD_GAIN = 1.0  # ... while each lowers the chi-square by this (a parameter's expected gain on noise alone)


@dataclass
class Recalibration:
    paths: list[str]
    x0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    J: np.ndarray  # (n_fit, m)
    failed: list[str] = field(default_factory=list)  # toe regions whose finite-difference run failed (left out)

    def solve(self, z: np.ndarray) -> np.ndarray:
        """Toe changes minimising ||z + J d|| within bounds (linearised)."""
        if not self.paths:
            return np.zeros(0)
        return lsq_linear(self.J, -z, bounds=(self.lower - self.x0, self.upper - self.x0)).x

    def values(self, d: np.ndarray) -> dict[str, float]:
        return {p: float(v) for p, v in zip(self.paths, self.x0 + d)}

    def offsets(self, values: dict[str, float]) -> np.ndarray:
        """The toe changes d of `values` (the inverse of values(); a path not in it: unchanged)."""
        return np.array([values.get(p, v) - v for p, v in zip(self.paths, self.x0)], float)

    def step(self, z: np.ndarray, d: np.ndarray) -> np.ndarray:
        """The next chord step from toe changes d at residual z: the same Jacobian, the bounds kept."""
        lo, hi = self.lower - self.x0 - d, self.upper - self.x0 - d
        return d + lsq_linear(self.J, -z, bounds=(lo, np.maximum(hi, lo + 1e-12))).x


def _chi2(z) -> float:
    return float("inf") if z is None else float(z @ z)


def iterate(ev, rc: Recalibration, obs: Observations, starts: list[tuple]) -> list[tuple]:
    """Chord iterations of the toe recalibration for several models at once (module docstring).

    starts: (cand, x, d, z) per model (cand None: the spec as given), d its toe changes so far and z its
    verified residual there.  Returns (d, z, steps) per model: the last step that lowered the chi-square by
    CHORD_GAIN, its residual, and how many steps were accepted.  One batch of runs per round."""
    state = [[c, x, np.asarray(d, float), z, 0, bool(rc.paths) and z is not None] for c, x, d, z in starts]
    for _ in range(CHORD_STEPS):
        live = [s for s in state if s[5]]
        if not live:
            break
        nxt = [rc.step(s[3], s[2]) for s in live]
        zs = ev.z_batch([(s[0], s[1], obs, rc.values(dn)) for s, dn in zip(live, nxt)])
        for s, dn, zn in zip(live, nxt, zs):
            if _chi2(zn) <= _chi2(s[3]) - CHORD_GAIN:
                s[2], s[3], s[4] = dn, zn, s[4] + 1
            else:
                s[5] = False
    return [(d, z, n) for _, _, d, z, n, _ in state]


def same_chance(ev, rc: Recalibration, obs: Observations, fits: list, chi2_one_step: float, chi2_recal: float,
                k_recal: int) -> None:
    """Give each fit whose verdict the iterations decide (it passes the likelihood-ratio and BIC tests against
    the one-step recalibrated model, chi2_one_step, and not against the iterated one, chi2_recal) the
    iterations the model without it had, then score every fit against chi2_recal: the mechanism's chi-square,
    its toes and its evidence are updated in place.  A fit that passes against the iterated model with one
    step is not iterated (it would only gain: a run set a step spared for every strong fit)."""
    from anklelang.diagnose import stats

    n = len(obs)

    def passes(chi_null, f):
        e = stats.evidence(chi_null, f.chi2_mech_recal, n, max(f.cand.k, 1), k_recal)
        return e.passes_lr and e.passes_bic

    todo = [f for f in fits if f.z_mech_recal is not None and getattr(f, "chord_steps", None) is None
            and passes(chi2_one_step, f) and not passes(chi2_recal, f)]
    if todo and rc.paths:
        done = iterate(ev, rc, obs, [(f.cand, f.x, rc.offsets(f.recal_values) if f.recal_values else
                                      np.zeros(len(rc.paths)), f.z_mech_recal) for f in todo])
        for f, (d, z, steps) in zip(todo, done):
            f.chord_steps = steps
            if steps:
                f.recal_values, f.z_mech_recal, f.chi2_mech_recal = rc.values(d), z, _chi2(z)
    for f in fits:
        e = f.evidence
        f.evidence = stats.evidence(chi2_recal, f.chi2_mech_recal, n, max(f.cand.k, 1), k_recal,
                                    e.heldout_rms_before, e.heldout_rms_after)



def recalibration(ev, obs: Observations, z0: np.ndarray) -> Recalibration:
    """Jacobian of z with respect to the existing model's recalibration parameters (toe regions)."""
    steps = []
    for path, value, lower, upper in ev.recal_parameters():
        up, down = upper - value, value - lower
        h = min(TOE_STEP, up) if up >= down else -min(TOE_STEP, down)
        if abs(h) >= 1e-3:  # else no room to recalibrate within the bounds
            steps.append((path, value, lower, upper, h))
    zs = ev.z_batch([(None, None, obs, {path: value + h}) for path, value, _, _, h in steps])
    paths, x0, lo, hi, cols, failed = [], [], [], [], [], []
    for (path, value, lower, upper, h), z1 in zip(steps, zs):
        if z1 is None:  # its run failed (z_batch: a response not reached): no derivative, not recalibrated
            failed.append(path)
            continue
        col = (z1 - z0) / h
        if not np.any(np.abs(col) > 1e-6):
            continue  # this toe region does not touch the recorded responses
        paths.append(path)
        x0.append(value)
        lo.append(lower)
        hi.append(upper)
        cols.append(col)
    J = np.column_stack(cols) if cols else np.zeros((len(z0), 0))
    return Recalibration(paths, np.array(x0), np.array(lo), np.array(hi), J, failed)


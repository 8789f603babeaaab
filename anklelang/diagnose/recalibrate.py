"""What re-fitting the existing model alone could fix: the toe regions' Jacobian (the recalibration subspace).

Every mechanism is judged by what it explains *beyond* this: the nine ankle ligaments' toe regions (bounds
0-0.2 l0, thesis 3.3) are what a re-fit of the spec as given could change, so an effect they absorb is no
evidence of missing physics (the toe_null case).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from anklelang.diagnose.observations import Observations

TOE_STEP = 0.3  # mm, finite-difference step on the existing toe regions


@dataclass
class Recalibration:
    paths: list[str]
    x0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    J: np.ndarray  # (n_fit, m)

    def solve(self, z: np.ndarray) -> np.ndarray:
        """Toe changes minimising ||z + J d|| within bounds (linearised)."""
        if not self.paths:
            return np.zeros(0)
        return lsq_linear(self.J, -z, bounds=(self.lower - self.x0, self.upper - self.x0)).x

    def values(self, d: np.ndarray) -> dict[str, float]:
        return {p: float(v) for p, v in zip(self.paths, self.x0 + d)}



def recalibration(ev, obs: Observations, z0: np.ndarray) -> Recalibration:
    """Jacobian of z with respect to the existing model's recalibration parameters (toe regions)."""
    steps = []
    for path, value, lower, upper in ev.recal_parameters():
        up, down = upper - value, value - lower
        h = min(TOE_STEP, up) if up >= down else -min(TOE_STEP, down)
        if abs(h) >= 1e-3:  # else no room to recalibrate within the bounds
            steps.append((path, value, lower, upper, h))
    zs = ev.z_batch([(None, None, obs, {path: value + h}) for path, value, _, _, h in steps])
    paths, x0, lo, hi, cols = [], [], [], [], []
    for (path, value, lower, upper, h), z1 in zip(steps, zs):
        col = (z1 - z0) / h
        if not np.any(np.abs(col) > 1e-6):
            continue  # this toe region does not touch the recorded responses
        paths.append(path)
        x0.append(value)
        lo.append(lower)
        hi.append(upper)
        cols.append(col)
    J = np.column_stack(cols) if cols else np.zeros((len(z0), 0))
    return Recalibration(paths, np.array(x0), np.array(lo), np.array(hi), J)


"""The second optimizer (spec keyword `lm`, a historical name): bounded trust-region least
squares (scipy 'trf', not Levenberg-Marquardt proper, which cannot honour bounds) on the joint
residual vector of all loading cases, with finite-difference sensitivities.

The fast static driver makes one evaluation cheap and deterministic, so a forward
difference per design variable gives a usable Jacobian; its columns are evaluated
as one parallel batch.  Bounds are honoured by scipy's 'trf' (trust-region reflective)
method; a step that would leave the box is taken backwards.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

# a failed evaluation (simulation did not converge) gets this residual, so the
# optimizer backs away from it instead of stopping
FAILED_RESIDUAL = 1.0e3


@dataclass
class TrustRegionResult:
    x: np.ndarray
    cost: float  # 0.5 * sum of squared residuals
    residuals: np.ndarray
    jacobian: np.ndarray  # at x, d residual / d x (physical units)
    evaluations: int  # evaluator calls (each runs every case)
    iterations: int
    status: str


class CachedResiduals:
    """Residual vectors by x, so the base point of a Jacobian is never re-evaluated."""

    def __init__(self, batch: Callable[[list[np.ndarray]], list[np.ndarray | None]], size: int):
        self.batch, self.size = batch, size
        self.cache: dict[bytes, np.ndarray] = {}
        self.evaluations = 0

    def many(self, xs: list[np.ndarray]) -> list[np.ndarray]:
        todo = [x for x in xs if x.tobytes() not in self.cache]
        uniq = {x.tobytes(): x for x in todo}
        if uniq:
            out = self.batch(list(uniq.values()))
            self.evaluations += len(uniq)
            for key, r in zip(uniq, out):
                self.cache[key] = (np.full(self.size, FAILED_RESIDUAL) if r is None
                                   else np.asarray(r, float))
        return [self.cache[x.tobytes()] for x in xs]

    def one(self, x: np.ndarray) -> np.ndarray:
        return self.many([np.asarray(x, float)])[0]


def fd_jacobian(res: CachedResiduals, x: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                step: np.ndarray) -> np.ndarray:
    """Forward differences (backward at the upper bound), all columns in one batch."""
    x = np.asarray(x, float)
    points, steps = [], []
    for j in range(len(x)):
        h = step[j] if x[j] + step[j] <= upper[j] else -step[j]
        xj = x.copy()
        xj[j] += h
        points.append(xj)
        steps.append(h)
    base, *cols = res.many([x] + points)
    return np.column_stack([(c - base) / h for c, h in zip(cols, steps)])


def trust_region_minimize(batch: Callable[[list[np.ndarray]], list[np.ndarray | None]], size: int, x0: np.ndarray,
                lower: np.ndarray, upper: np.ndarray, *, fd_step: float = 0.01,
                max_evaluations: int = 200, xtol: float = 1e-4, ftol: float = 1e-6) -> TrustRegionResult:
    """Least squares from x0; fd_step is the difference step as a fraction of each range."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    span = upper - lower
    step = fd_step * span
    res = CachedResiduals(batch, size)
    x0 = np.clip(np.asarray(x0, float), lower, upper)
    n = len(x0)
    max_nfev = max(2, max_evaluations // (n + 1))
    sol = least_squares(res.one, x0, jac=lambda x: fd_jacobian(res, x, lower, upper, step),
                        bounds=(lower, upper), method="trf", x_scale=span, max_nfev=max_nfev,
                        xtol=xtol, ftol=ftol)
    x = np.clip(sol.x, lower, upper)
    r = res.one(x)
    jac = fd_jacobian(res, x, lower, upper, step)
    return TrustRegionResult(x, 0.5 * float(r @ r), r, jac, res.evaluations, int(sol.nfev), sol.message)

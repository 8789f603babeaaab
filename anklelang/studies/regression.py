"""Multivariate linear regression of a response on range-normalised design variables (section 3.2).

    y = b0 + sum_p (b_p / dx_p) x_p

so every b_p is "the change of y over the full range of x_p", in the response's
unit, and coefficients of different variables compare directly.  The confidence
interval is b_p +- dB_p/2 with dB_p = 2 t_{alpha/2} sqrt(sigma^2 C_pp), C = (X'X)^-1,
and x_p is significant when |b_p| >= dB_p/2 (equivalently p < alpha).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Coefficient:
    variable: str
    b: float  # change of the response over the variable's full range
    delta_b: float  # full width of the 100(1-alpha)% interval
    p_value: float

    @property
    def ci_low(self) -> float:
        return self.b - 0.5 * self.delta_b

    @property
    def ci_high(self) -> float:
        return self.b + 0.5 * self.delta_b

    @property
    def significant(self) -> bool:
        # strict: a coefficient of 0 with a zero-width interval (a response that never varies) is not
        return abs(self.b) > 0.5 * self.delta_b


@dataclass(frozen=True)
class Fit:
    response: str
    intercept: float
    coefficients: tuple[Coefficient, ...]
    mr2: float  # coefficient of multiple determination
    sigma2: float  # residual variance
    residuals: np.ndarray  # y - y_hat, one per sample used
    n: int
    alpha: float
    constant: bool = False  # the response had one value in every sample: nothing was regressed

    def top(self, k: int = 6) -> list[Coefficient]:
        """The k most significant coefficients (smallest p, then largest |b|), as in Appendix 1."""
        return sorted(self.coefficients, key=lambda c: (c.p_value, -abs(c.b), c.variable))[:k]

    def coefficient(self, variable: str) -> Coefficient:
        for c in self.coefficients:
            if c.variable == variable:
                return c
        raise KeyError(variable)


def fit_response(x: np.ndarray, y: np.ndarray, names: list[str], spans: np.ndarray,
                 response: str = "y", alpha: float = 0.05) -> Fit:
    """Least-squares fit of y (N,) on x (N, s) normalised by `spans` (the ranges dx_p).

    A variable that does not vary in the samples gets b = 0, p = 1 (it cannot be estimated).
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    spans = np.asarray(spans, float)
    n, s = x.shape
    if y.shape != (n,):
        raise ValueError("x and y have different sample counts")
    varies = np.ptp(x, axis=0) > 0 if n else np.zeros(s, bool)
    cols = np.flatnonzero(varies)
    a = np.column_stack([np.ones(n), x[:, cols] / spans[cols]])
    dof = n - a.shape[1]
    if dof <= 0:
        raise ValueError(f"response {response!r}: {n} samples cannot fit {a.shape[1]} coefficients "
                         "(need more samples than design variables + 1)")
    if n and np.ptp(y) <= 1e-12 * max(1.0, float(np.abs(y).max())):
        # a prescribed DOF (e.g. the driven bone's pitch in a pure rotation): lstsq would return round-off
        # coefficients with round-off errors, and p values of noise
        return Fit(response, float(y.mean()), tuple(Coefficient(v, 0.0, 0.0, 1.0) for v in names), float("nan"),
                   0.0, np.zeros(n), n, alpha, constant=True)
    beta, *_ = np.linalg.lstsq(a, y, rcond=None)
    fitted = a @ beta
    resid = y - fitted
    sse = float(resid @ resid)
    sigma2 = sse / dof
    cmat = np.linalg.pinv(a.T @ a)
    se = np.sqrt(np.maximum(sigma2 * np.diag(cmat), 0.0))
    t_crit = stats.t.ppf(1 - alpha / 2, dof)
    coefs = []
    k = 1
    for p_idx, name in enumerate(names):
        if not varies[p_idx]:
            coefs.append(Coefficient(name, 0.0, float("inf"), 1.0))
            continue
        b, sd = float(beta[k]), float(se[k])
        if sd > 0:
            pv = float(2 * stats.t.sf(abs(b) / sd, dof))
        else:
            pv = 0.0 if b != 0 else 1.0
        coefs.append(Coefficient(name, b, float(2 * t_crit * sd), pv))
        k += 1
    sst = float(np.sum((y - y.mean()) ** 2))
    ssr = float(np.sum((fitted - y.mean()) ** 2))
    mr2 = ssr / sst if sst > 0 else float("nan")
    return Fit(response, float(beta[0]), tuple(coefs), mr2, sigma2, resid, n, alpha)

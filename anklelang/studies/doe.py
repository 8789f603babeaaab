"""Maximin Latin hypercube designs (section 3.2: Carnell's maximinLHS, N = 1000).

A Latin hypercube puts exactly one point in each of the N equal strata of every
variable.  Among such designs we want the one whose closest pair of points is as
far apart as possible, so the design space is covered evenly.  scipy's
``LatinHypercube`` has no maximin criterion, so we search: several random
hypercubes, then simulated annealing on column-wise swaps (a swap keeps every
column a permutation of its strata) scored by the Morris-Mitchell phi_p
criterion, whose minimiser tends to the maximin design as p grows.

Everything is driven by one ``numpy`` generator seeded by the caller and by an
iteration budget (never wall time), so the same seed gives the same design.

Integer variables (fiber numbers) use stratified rounding: stratum k of N maps
to level floor(k * L / N) of the L levels, so every level gets floor(N/L) or
ceil(N/L) points and the design stays balanced.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Variable:
    """A design variable as the sampler sees it (a path and its bounds)."""

    name: str
    lower: float
    upper: float
    integer: bool = False

    @property
    def levels(self) -> int:
        return int(round(self.upper)) - int(round(self.lower)) + 1

    @property
    def span(self) -> float:
        return self.upper - self.lower


@dataclass(frozen=True)
class Design:
    """N samples x s variables: unit-cube coordinates and physical values."""

    variables: tuple[Variable, ...]
    unit: np.ndarray  # (N, s) in [0, 1]; integer columns hold their level centres
    values: np.ndarray  # (N, s) physical units; integer columns hold integers
    seed: int

    @property
    def n(self) -> int:
        return self.unit.shape[0]

    def rows(self) -> list[dict[str, float]]:
        """One parameter dict per sample (integers as Python ints)."""
        out = []
        for row in self.values:
            out.append({v.name: (int(round(x)) if v.integer else float(x))
                        for v, x in zip(self.variables, row)})
        return out


def min_distance(points: np.ndarray) -> float:
    """Smallest Euclidean distance between two rows."""
    d2 = _sq_distances(points)
    np.fill_diagonal(d2, np.inf)
    return float(np.sqrt(d2.min()))


def random_lhs(n: int, variables: list[Variable] | tuple[Variable, ...], rng: np.random.Generator) -> np.ndarray:
    """A random Latin hypercube in unit coordinates (integer columns discretised)."""
    cols = [rng.permutation(_column_values(n, v, rng)) for v in variables]
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def maximin_lhs(n: int, variables: list[Variable] | tuple[Variable, ...], seed: int, *,
                starts: int = 10, iterations: int | None = None, p: float = 20.0) -> Design:
    """The best of `starts` random hypercubes, improved by simulated annealing.

    `iterations` is the number of proposed swaps (default scales with N*s, capped so
    N = 1000, s = 20 takes a few seconds).
    """
    variables = tuple(variables)
    if n < 2:
        raise ValueError("a Latin hypercube needs at least 2 samples")
    for v in variables:
        if not v.upper > v.lower:
            raise ValueError(f"design variable {v.name!r}: upper bound {v.upper} must exceed lower {v.lower}")
    rng = np.random.default_rng(seed)
    s = len(variables)
    if s == 0:
        raise ValueError("a design needs at least one variable")
    best, best_phi = None, np.inf
    for _ in range(max(1, starts)):
        cand = random_lhs(n, variables, rng)
        phi = _phi(cand, p)
        if phi < best_phi:
            best, best_phi = cand, phi
    if iterations is None:
        iterations = int(min(20000, 40 * n * s ** 0.5))
    unit = _anneal(best, rng, iterations, p)
    return Design(variables, unit, _to_values(unit, variables), seed)


# -- internals ---------------------------------------------------------------------------
def _column_values(n: int, v: Variable, rng: np.random.Generator) -> np.ndarray:
    k = np.arange(n)
    if not v.integer:
        return (k + rng.random(n)) / n
    levels = v.levels
    if levels <= n:  # balanced: each level floor(N/L) or ceil(N/L) times
        lev = (k * levels) // n
    else:  # more levels than samples: one jittered level per stratum
        lev = np.floor((k + rng.random(n)) * levels / n).astype(int)
    return (lev + 0.5) / levels


def _to_values(unit: np.ndarray, variables) -> np.ndarray:
    out = np.empty_like(unit)
    for j, v in enumerate(variables):
        if v.integer:
            out[:, j] = int(round(v.lower)) + np.floor(unit[:, j] * v.levels + 1e-9)
        else:
            out[:, j] = v.lower + unit[:, j] * v.span
    return out


def _sq_distances(x: np.ndarray) -> np.ndarray:
    g = x @ x.T
    sq = np.diag(g)
    return np.maximum(sq[:, None] + sq[None, :] - 2 * g, 0.0)


def _phi(x: np.ndarray, p: float) -> float:
    d2 = _sq_distances(x)
    iu = np.triu_indices(x.shape[0], 1)
    d2 = d2[iu]
    m = d2.min()
    if m <= 0:
        return np.inf
    # scaled by the min distance to avoid overflow: phi = dmin^-1 * (sum (d/dmin)^-p)^(1/p)
    return float(np.sum((d2 / m) ** (-p / 2)) ** (1 / p) / np.sqrt(m))


def _anneal(x: np.ndarray, rng: np.random.Generator, iterations: int, p: float) -> np.ndarray:
    """Simulated annealing on the sum of d^-p; a swap changes only rows i and j."""
    x = x.copy()
    n, s = x.shape
    d2 = _sq_distances(x)
    np.fill_diagonal(d2, np.inf)
    scale = d2.min()
    if scale <= 0:
        scale = 1e-12
    terms = (d2 / scale) ** (-p / 2)  # pair contributions, inf diagonal -> 0
    total = terms.sum() / 2
    best, best_total = x.copy(), total
    temp = 0.05 * total / n
    cool = (1e-4) ** (1.0 / max(iterations, 1))
    critical = (0, 1)
    for it in range(iterations):
        if it % 64 == 0:  # refresh the closest pair now and then (an O(N^2) scan)
            flat = int(np.argmax(terms))
            critical = (flat // n, flat % n)
        if rng.random() < 0.5:  # target a row of the closest pair (Morris & Mitchell)
            i = critical[int(rng.random() < 0.5)]
        else:
            i = int(rng.integers(n))
        j = int(rng.integers(n - 1))
        j += j >= i
        col = int(rng.integers(s))
        if x[i, col] == x[j, col]:
            continue
        xi, xj = x[i].copy(), x[j].copy()
        xi[col], xj[col] = xj[col], xi[col]
        new_i = np.sum((x - xi) ** 2, axis=1)
        new_j = np.sum((x - xj) ** 2, axis=1)
        new_i[i] = new_i[j] = new_j[i] = new_j[j] = np.inf
        if new_i.min() <= 0 or new_j.min() <= 0:
            continue
        ti = (new_i / scale) ** (-p / 2)
        tj = (new_j / scale) ** (-p / 2)
        old = terms[i].sum() + terms[j].sum() - 2 * terms[i, j]
        new = ti.sum() + tj.sum()
        delta = new - old
        if delta < 0 or rng.random() < np.exp(-delta / max(temp, 1e-300)):
            x[i], x[j] = xi, xj
            pair = terms[i, j]
            terms[i, :] = ti
            terms[:, i] = ti
            terms[j, :] = tj
            terms[:, j] = tj
            terms[i, j] = terms[j, i] = pair
            terms[i, i] = terms[j, j] = 0.0
            total += delta
            if total < best_total:
                best, best_total = x.copy(), total
        temp *= cool
    return best

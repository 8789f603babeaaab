"""The thesis's optimizer (section 3.3): a small genetic algorithm per sub-optimization,
and the outer loop that fixes a design variable once all sub-optimizations agree.

GA: real-coded, population 5 by default (as in LS-OPT's run in the thesis), elitism,
tournament selection, blend (BLX-alpha) crossover, Gaussian mutation, all seeded.
A generation is evaluated as one batch, so its members run in parallel.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

BatchObjective = Callable[[list[np.ndarray]], list[float]]


@dataclass
class GAResult:
    x: np.ndarray
    f: float
    evaluations: int
    generations: int
    converged: bool
    history: list[float] = field(default_factory=list)  # best objective per generation


def ga_minimize(objective: BatchObjective, lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator, *,
                population: int = 5, generations: int = 10, elite: int = 1, crossover: float = 0.9,
                mutation: float = 0.2, sigma: float = 0.1, tol: float = 0.01,
                x0: np.ndarray | None = None) -> GAResult:
    """Minimise a batch objective in the box [lower, upper].

    Converged when the population's objective spread falls below `tol` (the thesis's
    tolerance 0.01); otherwise stops after `generations` generations.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    span = upper - lower
    n = len(lower)
    if population < 2:
        raise ValueError("the GA needs a population of at least 2")
    pop = lower + rng.random((population, n)) * span
    if x0 is not None:
        pop[0] = np.clip(x0, lower, upper)
    fit = np.array(_safe(objective([p for p in pop])))
    evals = population
    history = [float(fit.min())]
    converged = False
    gen = 1
    while gen < generations:
        order = np.argsort(fit, kind="stable")
        children = [pop[i].copy() for i in order[:elite]]
        while len(children) < population:
            a, b = _tournament(fit, rng), _tournament(fit, rng)
            pa, pb = pop[a], pop[b]
            if rng.random() < crossover:  # BLX-0.5
                lo, hi = np.minimum(pa, pb), np.maximum(pa, pb)
                ext = 0.5 * (hi - lo)
                child = rng.uniform(lo - ext, hi + ext)
            else:
                child = pa.copy()
            mask = rng.random(n) < mutation
            child = child + mask * rng.normal(0.0, sigma, n) * span
            children.append(np.clip(child, lower, upper))
        new = np.array(children)
        new_fit = np.concatenate([fit[order[:elite]], _safe(objective([c for c in new[elite:]]))])
        evals += population - elite
        pop, fit = new, new_fit
        gen += 1
        history.append(float(fit.min()))
        finite = fit[np.isfinite(fit)]
        if len(finite) == len(fit) and finite.max() - finite.min() < tol:
            converged = True
            break
    best = int(np.argmin(fit))
    return GAResult(pop[best].copy(), float(fit[best]), evals, gen, converged, history)


def _safe(values) -> np.ndarray:
    v = np.asarray(values, float)
    return np.where(np.isfinite(v), v, np.inf)


def _tournament(fit: np.ndarray, rng: np.random.Generator) -> int:
    i, j = rng.integers(len(fit), size=2)
    return int(i if fit[i] <= fit[j] else j)


def agreed_variables(solutions: list[np.ndarray], spans: np.ndarray, tol: float = 0.05) -> np.ndarray:
    """The outer-loop rule: variable p is settled when every sub-optimization's value
    lies within tol * range of the others (max - min <= tol * dx_p)."""
    x = np.asarray(solutions, float)
    return (x.max(axis=0) - x.min(axis=0)) <= tol * np.asarray(spans, float) + 1e-12


@dataclass
class OuterResult:
    x: np.ndarray
    fixed: np.ndarray  # bool per variable: settled by the 5 % rule
    iterations: int
    evaluations: int  # evaluator calls
    sub_objectives: dict[str, float]  # final objective per sub-optimization
    log: list[dict] = field(default_factory=list)


def outer_loop(sub_objectives: dict[str, Callable[[list[np.ndarray]], list[float]]], lower: np.ndarray,
               upper: np.ndarray, seed: int, *, max_outer: int = 10, tol_fix: float = 0.05,
               x0: np.ndarray | None = None, **ga_options) -> OuterResult:
    """Figure 28: run every sub-optimization on the free variables; fix the agreed ones; repeat.

    `sub_objectives[case](list of full x) -> objectives`.  Variables never agreed on are
    returned as the mean over the sub-optimizations (and `fixed` is False for them).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    span = upper - lower
    n = len(lower)
    x_fixed = np.full(n, np.nan)
    fixed = np.zeros(n, bool)
    current = np.clip(np.zeros(n) if x0 is None else np.asarray(x0, float), lower, upper)
    evals = 0
    log: list[dict] = []
    finals: dict[str, float] = {}
    sols: dict[str, np.ndarray] = {}
    it = 0
    for it in range(1, max_outer + 1):
        free = ~fixed
        sols = {}
        for ci, (case, fn) in enumerate(sub_objectives.items()):
            rng = np.random.default_rng([seed, it, ci])

            def batch(xs, fn=fn):
                full = []
                for xf in xs:
                    x = current.copy()
                    x[fixed] = x_fixed[fixed]
                    x[free] = xf
                    full.append(x)
                return fn(full)

            res = ga_minimize(batch, lower[free], upper[free], rng, x0=current[free], **ga_options)
            evals += res.evaluations
            x = current.copy()
            x[fixed] = x_fixed[fixed]
            x[free] = res.x
            sols[case] = x
            finals[case] = res.f
            log.append({"outer": it, "case": case, "objective": res.f, "generations": res.generations,
                        "evaluations": res.evaluations, "x": x.tolist()})
        agree = agreed_variables(list(sols.values()), span, tol_fix) & free
        mean = np.mean(list(sols.values()), axis=0)
        x_fixed[agree] = mean[agree]
        fixed |= agree
        current = mean
        if fixed.all():
            break
    x = np.where(fixed, x_fixed, np.mean(list(sols.values()), axis=0))
    return OuterResult(x, fixed, it, evals, finals, log)

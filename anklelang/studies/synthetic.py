"""Synthetic evaluators with known answers, to test and benchmark the study machinery.

They stand in for the simulator behind the same `EvaluatorRef` interface, so the
sampler, store, executors, regression and optimizers are checked against truths
we know exactly (a linear function's coefficients, a twin's toe regions).
Noise is a deterministic function of the parameters and the seed, so a sample
gives the same value whenever and wherever it is evaluated (resume, Dask).
"""
from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np


def _param_rng(params: dict, seed: int) -> np.random.Generator:
    text = json.dumps({k: float(v) for k, v in sorted(params.items())}, sort_keys=True) + f"|{seed}"
    return np.random.default_rng(int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little"))


def linear_response(coefficients: dict[str, dict[str, float]], intercepts: dict[str, float] | None = None,
                    noise_sd: float = 0.0, seed: int = 0, sleep: float = 0.0,
                    crash_above: dict[str, float] | None = None,
                    fail_above: dict[str, float] | None = None):
    """y_r = a_r + sum_p coefficients[r][p] * x_p + N(0, noise_sd^2).

    `crash_above={var: v}` kills the worker process (os._exit) when params[var] > v;
    `fail_above` raises instead (a failed sample); `sleep` makes evaluations slow.
    """
    intercepts = intercepts or {}

    def evaluate(params: dict[str, float]) -> dict[str, float]:
        if sleep:
            time.sleep(sleep)
        for var, v in (crash_above or {}).items():
            if params[var] > v:
                os._exit(13)
        for var, v in (fail_above or {}).items():
            if params[var] > v:
                raise RuntimeError(f"synthetic failure: {var} = {params[var]:g} > {v:g}")
        rng = _param_rng(params, seed)
        out = {}
        for r in sorted(coefficients):
            y = intercepts.get(r, 0.0) + sum(c * float(params[p]) for p, c in coefficients[r].items())
            out[r] = y + (noise_sd * rng.standard_normal() if noise_sd else 0.0)
        return out

    return evaluate


TWIN_BONES = ("fibula", "talus", "navicular")
TWIN_QUANTITIES = ("yaw", "pitch", "roll", "dx", "dy", "dz")


def toe_twin(variables: list[str], cases: list[str], responses: list[str] | None = None, seed: int = 0,
             slack: dict[str, list[str]] | None = None, stretch: float = 3.0, fibers: int = 20):
    """A cheap stand-in for the ankle: bone motions driven by bilinear ligaments.

    Ligament j is stretched by `stretch`*u_cj mm in case c; its toe region x_j takes up
    part of that stretch, so the response depends on min(x_j, stretch_cj) and goes flat
    once the ligament is slack (x_j beyond the stretch).  `slack={case: [variables]}` makes
    variables slack in those cases (stretch 0), i.e. not identifiable from them.
    Keys: "CASE/bone.quantity" and "CASE/LIGAMENT.force" (the case plays the protocol);
    `responses` selects keys by [CASE/]BONE.QUANTITY, any "@deg" suffix is ignored.
    """
    from anklelang.studies.responses import ResponseKey

    rng = np.random.default_rng(seed)
    n_r = len(TWIN_BONES) * len(TWIN_QUANTITIES)
    slack = slack or {}
    table = {}
    for c in cases:
        a = rng.normal(0.0, 1.5, size=(n_r, len(variables)))
        s = stretch * rng.uniform(0.6, 1.0, size=len(variables))
        for j, v in enumerate(variables):
            if v in slack.get(c, []):
                s[j] = 0.0
        base = rng.normal(0.0, 4.0, size=n_r)
        base += np.sign(base) * 2.0  # keep mean |experimental| away from 0
        table[c] = (a, s, base)

    def evaluate(params: dict[str, float]) -> dict[str, float]:
        x = np.array([float(params[v]) for v in variables])
        out = {}
        for c in cases:
            a, s, base = table[c]
            taken = np.minimum(np.maximum(x, 0.0), s)
            y = base - a @ (s - taken)  # tighter ligaments (small toe) pull bones further
            k = 0
            for b in TWIN_BONES:
                for q in TWIN_QUANTITIES:
                    out[f"{c}/{b}.{q}"] = float(y[k])
                    k += 1
            for j, v in enumerate(variables):
                lig = v.split(".")[1] if v.count(".") >= 2 else v
                out[f"{c}/{lig}.force"] = float(20.0 * fibers * max(0.0, s[j] - x[j]))
        if responses is None:
            return out
        picked = {}
        for r in responses:
            k = ResponseKey.parse(r)
            picked[r] = out[f"{k.protocol or cases[0]}/{k.bone}.{k.quantity}"]
        return picked

    return evaluate


def study_linear(responses: list[str], variables: list[str], seed: int = 0, noise_sd: float = 0.05,
                 sleep: float = 0.0):
    """A linear function of a study's own variables (for `anklec study --evaluator`).

    Response r depends on variable p with coefficient a_rp ~ N(0, 1) per unit of the
    variable, drawn from `seed`; so the regression has a known answer.
    """
    rng = np.random.default_rng(seed)
    coefficients = {r: {v: float(rng.normal()) for v in variables} for r in responses}
    return linear_response(coefficients, noise_sd=noise_sd, seed=seed, sleep=sleep)

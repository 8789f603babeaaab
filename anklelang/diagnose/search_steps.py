"""The load step of the search: as coarse as the recorded angles allow, checked against the spec's steps.

Why: a diagnosis is hundreds of static runs, and at the spec's 0.5 deg steps a run costs 2-3 x one at
10 deg steps.  The recordings are read only at their input angles, so the steps between them buy
nothing unless the path between them changes where the model ends up (a snap-through, a joint that
seats late).  Whether it does is checked, not assumed: the spec as given is simulated at the coarse step
and at its own steps, and the coarse step is searched with only if the two agree at every recorded
point within a fraction of that point's recording uncertainty; of the steps that agree the one with the
fewest force-model passes is used (a work count: reproducible, unlike CPU time on a shared machine), and
the spec's own steps if none agrees or none is cheaper.  The chosen mechanism is checked the same way at the end (pipeline.py), and the
reported "after" numbers are always simulations at the spec's steps (what `anklec run` gives).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from anklelang.diagnose.observations import Observations

MAX_STEP_DEG = 10.0  # never coarser: the proof cases were built at 10 deg (tests/concealed_cases.py)
TRIES = 4  # the recorded spacing, then 1/2, 1/4 and 1/8 of it (each counted: a finer step can be cheaper)
AGREE_MAX = 1.0  # |coarse - spec's steps| / recording uncertainty at every recorded point ...
AGREE_RMS = 0.3  # ... and in RMS over the recorded points (the recording noise is 1)
MILLIDEG = 1000  # angles are compared on a 0.001 deg grid


@dataclass
class StepCheck:
    """Which step the search ran at and what the check measured (units of the recording uncertainty)."""
    step_deg: float | None  # None: the spec's own steps
    tried: list[dict] = field(default_factory=list)  # {"step_deg", "rms", "max", "where"} per tried step
    final: dict | None = None  # the same comparison for the chosen mechanism (set by the pipeline)
    reason: str = ""
    spec_cpu_s: float = 0.0  # CPU of one run set of the spec as given at its own steps (the tried: "cpu_s")
    spec_work: int = 0  # its force-model passes (the tried: "work"; what the choice compares)

    def as_json(self) -> dict:
        return {"step_deg": self.step_deg, "tried": self.tried, "final": self.final, "reason": self.reason,
                "spec_steps_cpu_s": self.spec_cpu_s, "spec_steps_work": self.spec_work}

    def sentence(self) -> str:
        if self.step_deg is None:
            return f"the search ran at the spec's own steps ({self.reason})"
        t = next(t for t in self.tried if t["step_deg"] == self.step_deg)
        s = (f"the search ran at {self.step_deg:g} deg steps (the recorded angles all lie on them; "
             f"{t['work']} force evaluations per run set against {self.spec_work} at the spec's steps, "
             f"{t['cpu_s']:.1f} against {self.spec_cpu_s:.1f} s CPU): the spec as "
             f"given differs there from its own steps by RMS {t['rms']:.2f} and at most {t['max']:.2f} recording "
             f"SDs at the recorded points (accepted below {AGREE_RMS:g} and {AGREE_MAX:g})")
        if self.final is not None:
            f = self.final
            s += (f"; the chosen mechanism by RMS {f['rms']:.2f}, at most {f['max']:.2f}"
                  + ("" if f["agree"] else f" ({f['where']}): MORE than the tolerance, so the fit at the coarse "
                     "step and the reported numbers at the spec's steps differ; re-run with --step-deg finer"))
        return s


def spec_step_deg(model, protocols: list[str]) -> float:
    """The finest step (deg) of any rotate phase of these protocols, as the spec writes it."""
    out = math.inf
    for p in model.protocols:
        if p.name not in protocols:
            continue
        for ph in p.phases:
            if ph.kind == "rotate" and ph.rotation is not None and ph.steps:
                out = min(out, abs(math.degrees(ph.rotation.angle)) / ph.steps)
    return out


def recorded_spacing(model, obs: Observations) -> float | None:
    """The largest step (deg, at most MAX_STEP_DEG) on which every recorded input angle and every
    recorded protocol's last rotation end lie (they are read in the last phase; None: no angles)."""
    grid = [abs(a) for a in obs.input_deg if np.isfinite(a) and abs(a) > 1e-9]
    for p in model.protocols:
        if p.name in obs.protocols():
            rot = [ph for ph in p.phases if ph.kind == "rotate" and ph.rotation is not None]
            if rot:
                grid.append(abs(math.degrees(rot[-1].rotation.angle)))
    ints = [int(round(a * MILLIDEG)) for a in grid]
    if not ints or any(abs(i - a * MILLIDEG) > 1e-3 * MILLIDEG for i, a in zip(ints, grid)):
        return None
    g = 0
    for i in ints:
        g = math.gcd(g, i)
    if g == 0:
        return None
    s = g / MILLIDEG
    return s / math.ceil(s / MAX_STEP_DEG - 1e-9)


def _run_sets(ev, obs: Observations, steps: list) -> list[tuple]:
    """What `ev.predict(None, None, obs)` and the force-model passes and CPU around it give at each step, with
    every protocol of every step a task of its own on the workers (Evaluator.base_runs).  As `predict` does,
    a run set whose protocol fails has no values and its later protocols are not its runs (not counted, not
    kept), and the evaluator keeps the runs it made as its own."""
    from anklelang.results import SimulationError

    protos = obs.protocols()
    got = ev.base_runs([(p, s) for s in steps for p in protos])
    out = []
    for i, step in enumerate(steps):
        runs, work, cpu, failed = {}, 0, 0.0, False
        for p, (r, w, c) in zip(protos, got[i * len(protos):(i + 1) * len(protos)]):
            ev.adopt_run(p, step, r)
            work, cpu = work + w, cpu + c
            if isinstance(r, SimulationError):
                failed = True
                break
            runs[p] = r
        out.append((np.full(len(obs), np.nan) if failed else ev.read(runs, obs, ev.base), work, cpu))
    return out


def compare(obs: Observations, coarse: np.ndarray, fine: np.ndarray) -> dict:
    """RMS and max of |coarse - fine| in recording SDs over the points both runs reached."""
    d = (np.asarray(coarse) - np.asarray(fine)) / obs.scale
    ok = np.isfinite(d)
    if not ok.all():  # a point one of them did not reach is a disagreement
        i = int(np.flatnonzero(~ok)[0])
        return {"rms": math.inf, "max": math.inf, "agree": False,
                "where": f"{obs.case[i]} {obs.bone[i]} {obs.quantity[i]} at {obs.input_deg[i]:g} deg not reached"}
    i = int(np.argmax(np.abs(d)))
    r, m = float(np.sqrt(np.mean(d * d))), float(np.abs(d[i]))
    return {"rms": r, "max": m, "agree": bool(r <= AGREE_RMS and m <= AGREE_MAX),
            "where": f"{obs.case[i]} {obs.bone[i]} {obs.quantity[i]} at {obs.input_deg[i]:g} deg"}


def choose_step(ev, obs: Observations, work=None, clock=time.process_time) -> StepCheck:
    """Set ev.step_deg to the cheapest step that passes the check (or leave the spec's steps).

    Cheapest, not coarsest: a coarse step costs more Newton iterations, halved substeps and
    snap-through searches per step (measured on refined.ankle, default contact sampling, CPU s for the four
    Table 12 cases at the spec's 0.5 deg steps 5.3, at 10 / 5 / 2.5 deg 4.8 / 4.1 / 2.7).  The cost is
    the run set's *work*, its force-model passes (`work()`, default `ev.force_evaluations`), not its CPU
    time: the same spec and recordings then always get the same step, however loaded the machine is
    (CPU seconds are kept for the report).  Every run set is counted from the protocols' start (the
    evaluator's shared opening phases are off here): the count of the first would include the preload
    that the others restore."""
    shared, ev.share_prefixes = getattr(ev, "share_prefixes", False), False
    try:
        return _choose_step(ev, obs, work, clock)
    finally:
        ev.share_prefixes = shared


def _choose_step(ev, obs: Observations, work, clock) -> StepCheck:
    # with workers, the run sets' protocols run side by side (each counted in the worker that ran it)
    parallel = work is None and getattr(ev, "workers", 1) > 1 and hasattr(ev, "base_runs")
    work = work or (lambda: ev.force_evaluations)
    ev.step_deg = None
    spec = spec_step_deg(ev.base, obs.protocols())
    s = recorded_spacing(ev.base, obs)
    if s is None:
        return StepCheck(None, reason="the recorded angles share no common spacing")
    if s <= spec * (1 + 1e-9):
        return StepCheck(None, reason=f"they are no finer than the recorded spacing, {s:g} deg")
    ev.force_model(ev.base)  # the contact geometry is built once, outside the counts
    steps = []
    for k in range(TRIES):
        step = s / 2 ** k
        if step <= spec * (1 + 1e-9):
            break
        steps.append(step)
    sets = iter(_run_sets(ev, obs, [None] + steps) if parallel else ())

    def run_set(step):  # (values at obs, force-model passes, CPU s) of the spec as given at `step`
        if parallel:
            return next(sets)
        ev.step_deg = step
        w0, t0 = work(), clock()
        pred = ev.predict(None, None, obs)
        return pred, work() - w0, clock() - t0

    fine, spec_work, spec_cpu = run_set(None)
    check = StepCheck(None, spec_cpu_s=spec_cpu, spec_work=spec_work)
    for step in steps:
        pred, w, cpu = run_set(step)
        ev.step_deg = step
        check.tried.append({"step_deg": step, **compare(obs, pred, fine), "work": w, "cpu_s": cpu})
    ok = [t for t in check.tried if t["agree"] and t["work"] < check.spec_work]
    if ok:  # ties (equal work) go to the coarser step, which comes first
        check.step_deg = ev.step_deg = min(ok, key=lambda t: t["work"])["step_deg"]
        return check
    ev.step_deg = None
    agree = [t for t in check.tried if t["agree"]]
    last = check.tried[-1] if check.tried else None
    if agree:
        check.reason = "every step that agrees costs more force evaluations than the spec's own"
    else:
        check.reason = ("at coarser steps the spec as given moved by more than the tolerance at the recorded "
                        "points" + (f" (at {last['step_deg']:g} deg: RMS {last['rms']:.2f}, max {last['max']:.2f} "
                                    f"SDs, {last['where']})" if last else ""))
    return check

"""The diagnosis's search step (anklelang/diagnose/search_steps.py): chosen from the recorded angles,
used only when the spec as given agrees there with its own steps (checked, not assumed)."""
from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from anklelang.diagnose import search_steps
from anklelang.diagnose.observations import Observations


def _model(*protocols):
    """protocols: (name, [(angle_deg, steps), ...]) rotate phases after a preload."""
    ps = []
    for name, rots in protocols:
        phases = [NS(kind="preload", rotation=None, steps=5)]
        phases += [NS(kind="rotate", rotation=NS(angle=math.radians(a)), steps=n) for a, n in rots]
        ps.append(NS(name=name, phases=phases))
    return NS(protocols=ps)


def _obs(case_angles: dict[str, list[float]], sd: float = 0.5) -> Observations:
    rows = [{"case": c, "input_deg": a, "bone": "talus", "quantity": "yaw", "value": 0.0, "sd": sd}
            for c, angles in case_angles.items() for a in angles]
    return Observations.from_rows(rows, {c: c for c in case_angles})


def test_spacing_is_the_common_grid_of_recorded_angles_and_last_rotations():
    m = _model(("ER30", [(30, 60)]), ("EV20_ER30", [(20, 40), (30, 60)]), ("IR25", [(-25, 50)]))
    assert search_steps.recorded_spacing(m, _obs({"ER30": [10, 20, 30], "EV20_ER30": [10, 20, 30]})) == 10.0
    # a 25 deg rotation read at 25: 5 deg steps put every recorded angle on a step
    assert search_steps.recorded_spacing(m, _obs({"ER30": [10, 20, 30], "IR25": [-25]})) == 5.0
    # only read at the end of 30 deg: not one 30 deg step, at most 10 deg
    assert search_steps.recorded_spacing(m, _obs({"ER30": [30]})) == 10.0
    assert search_steps.recorded_spacing(m, _obs({"ER30": [18.3]})) == pytest.approx(0.3)
    assert search_steps.spec_step_deg(m, ["ER30", "EV20_ER30"]) == pytest.approx(0.5)


class _Evaluator:
    """Predictions that move with the step (`error(step)` recording SDs at the last point); a run set adds
    `cost(step)` force evaluations (None: the spec's steps) and `seconds(step)` to a CPU clock."""

    def __init__(self, model, error, cost=lambda s: 600 if s is None else 400, seconds=lambda s: 1.0):
        self.base, self.error, self.cost, self.seconds = model, error, cost, seconds
        self.step_deg, self.calls, self.t, self.force_evaluations = None, [], 0.0, 0

    def force_model(self, model):
        return None

    def clock(self):
        return self.t

    def predict(self, cand, x, obs):
        self.calls.append(self.step_deg)
        self.force_evaluations += self.cost(self.step_deg)
        self.t += self.seconds(self.step_deg)
        out = np.zeros(len(obs))
        if self.step_deg is not None:
            out[-1] = self.error(self.step_deg) * obs.scale[-1]
        return out


def test_the_cheapest_step_that_agrees_with_the_spec_steps_is_used():
    m = _model(("ER30", [(30, 60)]))
    obs = _obs({"ER30": [10, 20, 30]})
    # 1.0 SD at 10 deg (RMS 0.58: too much), 0.5 at 5, 0.25 at 2.5; 5 deg is the cheapest that agrees
    ev = _Evaluator(m, lambda s: 0.1 * s, cost=lambda s: {None: 600, 10.0: 300, 5.0: 400, 2.5: 500, 1.25: 550}[s],
                    seconds=lambda s: {None: 6.0, 10.0: 3.0, 5.0: 4.0, 2.5: 5.0, 1.25: 5.5}[s])
    chk = search_steps.choose_step(ev, obs, clock=ev.clock)
    assert chk.step_deg == ev.step_deg == 5.0
    assert [t["step_deg"] for t in chk.tried] == [10.0, 5.0, 2.5, 1.25]
    assert [t["agree"] for t in chk.tried] == [False, True, True, True]
    assert chk.tried[1]["max"] == pytest.approx(0.5) and "ER30 talus yaw at 30 deg" in chk.tried[1]["where"]
    assert "5 deg steps" in chk.sentence() and "400 force evaluations per run set against 600" in chk.sentence()
    assert "4.0 against 6.0 s CPU" in chk.sentence()
    # a coarse step that agrees but costs more than the spec's own steps is not used
    ev = _Evaluator(m, lambda s: 0.0, cost=lambda s: 200 if s is None else 300)
    chk = search_steps.choose_step(ev, obs, clock=ev.clock)
    assert chk.step_deg is None and ev.step_deg is None and "costs more" in chk.reason


def test_the_choice_is_the_same_however_loaded_the_machine_is():
    """The choice compares work counts, not CPU seconds: a run set slowed down by other jobs (here 5 deg
    takes 9 s of CPU, 2.5 deg 1 s) does not change which step is used."""
    m = _model(("ER30", [(30, 60)]))
    obs = _obs({"ER30": [10, 20, 30]})
    cost = lambda s: {None: 600, 10.0: 500, 5.0: 300, 2.5: 350, 1.25: 450}[s]
    quiet = _Evaluator(m, lambda s: 0.0, cost=cost, seconds=lambda s: cost(s) / 100.0)
    busy = _Evaluator(m, lambda s: 0.0, cost=cost, seconds=lambda s: {None: 6.0, 10.0: 5.0, 5.0: 9.0, 2.5: 1.0,
                                                                       1.25: 4.5}[s])
    chosen = [search_steps.choose_step(ev, obs, clock=ev.clock).step_deg for ev in (quiet, busy)]
    assert chosen == [5.0, 5.0]


def test_no_coarse_step_agrees_so_the_search_runs_at_the_spec_steps():
    m = _model(("ER30", [(30, 60)]))
    ev = _Evaluator(m, lambda s: 3.0)  # the path matters at every coarser step (a snap-through)
    chk = search_steps.choose_step(ev, _obs({"ER30": [10, 20, 30]}), clock=ev.clock)
    assert chk.step_deg is None and ev.step_deg is None
    assert len(chk.tried) == search_steps.TRIES
    assert "spec's own steps" in chk.sentence() and "max 3.00" in chk.sentence()


def test_recordings_at_the_spec_steps_need_no_check():
    m = _model(("ER30", [(30, 60)]))
    ev = _Evaluator(m, lambda s: 0.0)
    chk = search_steps.choose_step(ev, _obs({"ER30": [0.5, 1.0]}), clock=ev.clock)
    assert chk.step_deg is None and ev.calls == [] and "no finer than" in chk.reason


def test_a_point_only_one_step_reaches_is_a_disagreement():
    obs = _obs({"ER30": [10, 20]})
    c = search_steps.compare(obs, np.array([0.0, np.nan]), np.zeros(2))
    assert not c["agree"] and "not reached" in c["where"]


def test_cli_step_option_takes_degrees_or_spec():
    import argparse

    from anklelang.commands.diagnose import _step

    assert _step("spec") == "spec" and _step("2") == 2.0
    with pytest.raises(argparse.ArgumentTypeError):
        _step("-1")


def test_run_sets_on_workers_count_and_keep_what_predict_would():
    """search_steps._run_sets (the step check's run sets as worker tasks): values per set as `predict` reads
    them, and a set whose protocol fails has no values, and neither the work nor the runs of its later
    protocols (predict stops there)."""
    from anklelang.results import SimulationError

    obs = _obs({"ER30": [10, 20, 30], "EV20_ER30": [30]})
    fail = SimulationError("no convergence")

    class Ev:
        adopted = []

        def base_runs(self, requests):
            return [(fail if (p, s) == ("ER30", 5.0) else f"{p}@{s}", 10 if s is None else 3, 0.5)
                    for p, s in requests]

        def adopt_run(self, p, s, r):
            self.adopted.append((p, s))

        def read(self, runs, obs, model):
            return np.array([len(runs)] * len(obs), float)

        base = None

    ev = Ev()
    (fine, w0, c0), (coarse, w1, _c1) = search_steps._run_sets(ev, obs, [None, 5.0])
    assert np.all(fine == 2) and w0 == 20 and c0 == 1.0
    assert np.all(np.isnan(coarse)) and w1 == 3  # ER30 (the first protocol) failed at 5 deg: EV20_ER30 not counted
    assert ev.adopted == [("ER30", None), ("EV20_ER30", None), ("ER30", 5.0)]

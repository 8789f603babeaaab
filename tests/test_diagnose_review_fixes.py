"""Three faults session 12's review left (issue 13, session 13): a tare fitted at a rotation's start was written
`zero_at PHASE at 0 deg` (the parser refuses it); the screen took min() of nothing for a candidate with
parameters of which none is screened; Evaluator.tare_runs switched the shared evaluator's search step off
while it ran (another thread's runs read it).  No simulation."""
from __future__ import annotations

import os
import threading
from types import SimpleNamespace as NS

import numpy as np
import pytest

from anklelang.diagnose import readout
from test_diagnose import FakeEvaluator, _Effect, _obs, _tiny_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REC = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n{case},10,talus,yaw,1.0,0.5,,,deg\n"


def test_a_tare_fitted_at_a_rotations_start_is_written_as_the_pose_before_and_compiles(tmp_path):
    """At its start bound (0 deg) the tare is the end of the phase before: written `zero_at preload` (the spec's
    one protocol), or `zero_at last_phase_start` where the phases before differ but the rotation is last in
    every protocol (refined.ankle's Table 12 cases); each compiles back to that pose."""
    from anklelang.compiler import compile_file, compile_text
    from anklelang.diagnose.mechanisms import reference_candidates

    rec = tmp_path / "rec.csv"
    rec.write_text(REC.format(case="P"))
    turn = "phase turn { rotate talus about (0, 0, 1) through (0, 0, 0) mm angle 20 deg rate 10 deg/s; steps 4 }"
    text = _tiny_spec(turn)
    model = compile_text(text, str(tmp_path / "t.ankle"))
    cands = {c.key: c for c in reference_candidates(model, ["P"], None, str(rec), cases={"P": "P"})}
    tare = cands["reference:turn@angle"]
    assert tare.params[0].lower == 0.0  # the start bound the fit can end on
    written = tare.spec_text(text, np.array([0.0]))
    assert "zero_at preload" in written and "at 0 deg" not in written
    back = compile_text(written, str(tmp_path / "t.ankle"))
    ds = back.datasets[-1]
    assert (ds.zero_at, ds.zero_angle, ds.zero_load) == ("preload", None, None)
    ok = tare.spec_text(text, np.array([5.0]))  # inside the phase: still the part-way tare
    assert "zero_at turn at 5 deg" in ok and compile_text(ok, str(tmp_path / "t.ankle")).datasets[-1].zero_angle

    spec = os.path.join(ROOT, "specs", "refined.ankle")
    protos = ["ER30", "DF20_ER30", "EV20_ER30"]
    rec.write_text(REC.format(case="ER30"))
    cands = {c.key: c for c in reference_candidates(compile_file(spec), protos, None, str(rec),
                                                    cases={p: p for p in protos})}
    er = cands["reference:external_rotation@angle"]
    flat = open(spec).read().replace('include "', f'include "{ROOT}/specs/')
    written = er.spec_text(flat, np.array([0.0]))
    assert "zero_at last_phase_start" in written and "at 0 deg" not in written
    assert compile_text(written, spec).datasets[-1].zero_at == "last_phase_start"


def test_a_candidate_whose_parameters_are_all_unscreened_is_read_as_it_stands():
    """None of its parameters is in the quick signature (they matter only once another is on): the screen
    reads it once at its off point (it explains nothing there) instead of failing on min() of no reads."""
    from anklelang.diagnose.mechanisms import Param
    from anklelang.diagnose.screen import screen_all

    obs = _obs()
    obs.value = FakeEvaluator().predict(None, None, obs) + 1.0
    z0 = obs.normalised(FakeEvaluator().predict(None, None, obs))
    slack = _Effect("slack_only", [Param("toe", "mm", 0, 4, 0, 1, 0.5, screened=False)],
                    lambda x, o: np.where(o.quantity == "yaw", 0.1 * x[0], 0.0))
    rc = NS(J=np.zeros((len(obs), 0)), lower=np.zeros(0), upper=np.zeros(0), x0=np.zeros(0))
    (sc,) = screen_all(FakeEvaluator(), [slack], obs, z0, rc)
    assert sc.chi2_lin == pytest.approx(float(z0 @ z0)) and sc.x_lin.tolist() == [0.0]
    assert sc.explained == pytest.approx(0.0) and sc.score < 0


def test_tare_runs_ask_for_the_spec_steps_without_switching_the_shared_search_step_off():
    """The tare pose of a rotation is read from runs at the spec's steps; the search step the evaluator holds
    stays what it is meanwhile (another stage's thread reads it for its own runs)."""
    from anklelang.diagnose.evaluate import Evaluator

    ev = object.__new__(Evaluator)
    ev.step_deg = 2.5
    seen = []

    def runs(model, protocols, key, share_prefix=True, **kw):
        # what another thread would read now, and the step these runs are made at
        other = []
        t = threading.Thread(target=lambda: other.append(ev.step_deg))
        t.start()
        t.join()
        seen.append((other[0], kw.get("step", "search step")))
        return {p: object() for p in protocols}

    ev.runs, ev.model = runs, (lambda cand, x, recal: "model")
    zero = readout.PartWay("external_rotation", angle=0.06, fractions=(("ER30", 0.1),))
    out = ev.tare_runs({"zero": (zero, ())}, None, ["ER30"], ("k",))
    assert set(out) == {"ER30"} and seen == [(2.5, None)] and ev.step_deg == 2.5
    assert ev.tare_runs({}, None, ["ER30"], ("k",)) is None  # no tare in a rotation: the search-step runs

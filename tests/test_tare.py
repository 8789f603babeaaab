"""A tare part-way through a phase (`zero_at PHASE at 50 N | 10 deg`): read, checked, written, read back, and
told apart from a marker frame's offset on evidence (issue 13 item 4).  Analytic runs (RunResult rows
written here) and the compiled reference spec; no simulation."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from scipy.optimize import least_squares

from anklelang.diagnose import readout
from anklelang.results import RunResult
from test_diagnose import _tiny_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TURN = "phase turn { rotate talus about (0, 0, 1) through (0, 0, 0) mm angle 20 deg rate 10 deg/s; steps 4 }"


def _compile(tmp_path, zero: str):
    from anklelang.compiler import compile_text

    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nP,10,talus,yaw,1.0,0.5,,,deg\n")
    return compile_text(_tiny_spec(TURN, f'data d {{ file "{rec}"; case P -> P; zero_at {zero} }}\n'),
                        str(tmp_path / "t.ankle"))


def test_a_part_way_tare_is_read_checked_and_refused_with_what_to_do(tmp_path):
    from anklelang.errors import SpecError

    m = _compile(tmp_path, "preload at 4 N")
    assert (m.datasets[0].zero_at, m.datasets[0].zero_load, m.datasets[0].zero_angle) == ("preload", 4.0, None)
    pose = readout.dataset_zero(m, m.datasets[0])
    assert pose.fraction("P") == pytest.approx(0.4)  # 4 of the preload's 10 N
    m = _compile(tmp_path, "turn at 5 deg")  # part-way through the last phase is a pose the run passes too
    assert m.datasets[0].zero_angle == pytest.approx(math.radians(5))
    assert readout.dataset_zero(m, m.datasets[0]).fraction("P") == pytest.approx(0.25)
    bad = {"preload at 20 N": ("ramps to 10 N only", "give a load up to 10 N"),
           "preload at 0 N": ("the tare load must be > 0 N", "nothing is ramped yet"),
           "turn at -5 deg": ("turns from 0 to 20 deg", "with the phase's sign"),
           "turn at 4 N": ("ramps no load", "a rotation's by angle"),
           "preload at 5 deg": ("rotates nothing", "names a rotate phase"),
           "preload at 5 mm": ("takes a load or an angle, got length", "zero_at preload at 50 N"),
           "preload at 5": ("needs a load (N) or an angle (deg) with its unit", "zero_at preload at 50 N"),
           "last_phase_start at 3 deg": ("last_phase_start is a pose, not a phase", "zero_at dorsiflex at -10 deg")}
    for zero, (message, hint) in bad.items():
        with pytest.raises(SpecError) as err:
            _compile(tmp_path, zero)
        first = err.value.errors[0]
        assert message in first.message and hint in first.hint, (zero, first.message, first.hint)
        assert first.file.endswith("t.ankle") and first.line == 18 and first.col > 1  # where, file:line:col


def test_a_tare_below_the_first_load_step_is_a_warning_that_says_what_to_do(tmp_path):
    from anklelang.compiler import check_text

    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nP,10,talus,yaw,1.0,0.5,,,deg\n")
    model, diags = check_text(_tiny_spec(TURN, f'data d {{ file "{rec}"; case P -> P; zero_at preload at 1 N }}\n'),
                              str(tmp_path / "t.ankle"))
    warn = [d for d in diags if not d.is_error and "before the first" in d.message]
    assert model is not None and warn and "raise 'steps' of phase 'preload'" in warn[0].hint


def _run(driver: str = "static") -> RunResult:
    """Protocol P: a preload in 5 steps (talus dz 0.2, 0.5, 0.7, 0.8, 0.9 mm), then a 20 deg turn in 4."""
    dz = [0.2, 0.5, 0.7, 0.8, 0.9, 0.9, 0.9, 0.9, 0.9]
    yaw = [0.0] * 5 + [4.0, 9.0, 13.0, 18.0]
    ang = [0.0] * 5 + [5.0, 10.0, 15.0, 20.0]
    kin = [{"step": s + 1, "bone": "talus", "input_deg": ang[s], "yaw_deg": yaw[s], "pitch_deg": 0.0,
            "roll_deg": 0.0, "dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": dz[s]} for s in range(9)]
    loads = [{"step": s + 1, "phase": "preload" if s < 5 else "turn", "input_deg": ang[s]} for s in range(9)]
    return RunResult("P", driver, kinematics=kin, loads=loads)


def test_the_tare_pose_is_the_step_it_lands_on_or_the_line_between_two():
    run = _run()
    on_step = readout.PartWay("preload", load=4.0, fractions=(("P", 0.4),))
    assert readout.zero_steps(run, on_step) == [(2, 1.0)]
    assert readout.as_recorded(run, "talus", "dz", 20.0, zero=on_step) == pytest.approx(0.9 - 0.5)
    between = readout.PartWay("preload", load=5.0, fractions=(("P", 0.5),))  # half-way from step 2 to 3
    assert readout.as_recorded(run, "talus", "dz", 20.0, zero=between) == pytest.approx(0.9 - 0.6)
    first = readout.PartWay("preload", load=1.0, fractions=(("P", 0.1),))  # from the neutral start (0) to step 1
    (s0, w0), (s1, w1) = readout.zero_steps(run, first)
    assert (s0, s1) == (0, 1) and (w0, w1) == pytest.approx((0.5, 0.5))
    turn = readout.PartWay("turn", angle=math.radians(7.5), fractions=(("P", 0.375),))  # by the steps' angles
    (s6, w6), (s7, w7) = readout.zero_steps(run, turn)
    assert (s6, s7) == (6, 7) and (w6, w7) == pytest.approx((0.5, 0.5))
    assert readout.as_recorded(run, "talus", "yaw", 20.0, zero=turn) == pytest.approx(18.0 - 6.5)
    assert readout.as_recorded(run, "talus", "yaw", 20.0, zero="preload") == pytest.approx(18.0)
    fine = RunResult("P", "static", kinematics=[dict(r, yaw_deg=r["yaw_deg"] + 1.0) for r in run.kinematics],
                     loads=run.loads)  # the same pose read from another run (the spec's steps, evaluate.predict)
    assert readout.in_rotation(turn) and not readout.in_rotation(between)
    assert readout.as_recorded(run, "talus", "yaw", 20.0, zero=turn, zero_run=fine) == pytest.approx(18.0 - 7.5)
    with pytest.raises(KeyError, match="records no load per sample"):  # the dynamic driver ramps over part of it
        readout.zero_steps(_run("dynamic"), between)
    with pytest.raises(KeyError, match="has no phase 'evert'"):
        readout.zero_steps(run, readout.PartWay("evert", angle=0.1, fractions=(("P", 0.5),)))


def _cases():
    """Three analytic runs sharing one preload (the talus seats 0.2..0.9 mm in z, 0.1..0.4 mm in x), then
    turning 30 deg about z at three other rates (a larger rotation of the bone in each case)."""
    dz = [0.2, 0.5, 0.7, 0.8, 0.9]
    dx = [0.1, 0.25, 0.32, 0.37, 0.4]
    runs = {}
    for name, rate in (("A", 0.4), ("B", 0.7), ("C", 1.0)):
        kin, loads = [], []
        for s in range(5 + 6):
            a = 0.0 if s < 5 else 5.0 * (s - 4)
            kin.append({"step": s + 1, "bone": "talus", "input_deg": a, "yaw_deg": rate * a,
                        "pitch_deg": 0.1 * rate * a, "roll_deg": 0.05 * a, "dx_mm": dx[min(s, 4)] + 0.02 * a,
                        "dy_mm": 0.03 * a * rate, "dz_mm": dz[min(s, 4)]})
            loads.append({"step": s + 1, "phase": "preload" if s < 5 else "external_rotation", "input_deg": a})
        runs[name] = RunResult(name, "static", kinematics=kin, loads=loads)
    return runs


def _recorded(runs, marker=None, zero=None):
    return np.array([readout.as_recorded(r, "talus", q, a, marker, zero) for r in runs.values()
                     for a in (10.0, 20.0, 30.0) for q in readout.KIN])


def _tare(load):
    return readout.PartWay("preload", load=float(load), fractions=tuple((c, float(load) / 100.0) for c in "ABC"))


def _best_tare(runs, z):
    """The tare's load fitted continuously (a scan, then bounded least squares), as the screen and refit do."""
    scan = np.linspace(20.0, 100.0, 12)
    x0 = min(scan, key=lambda v: float(np.sum((_recorded(runs, zero=_tare(v)) - z) ** 2)))
    sol = least_squares(lambda x: _recorded(runs, zero=_tare(x[0])) - z, [x0], bounds=([20.0], [100.0]),
                        diff_step=1e-3)
    return float(sol.x[0]), float(np.sum(sol.fun ** 2))


def _best_marker(runs, z):
    sol = least_squares(lambda x: _recorded(runs, marker=(x[:3], x[3:])) - z, np.zeros(6),
                        bounds=([-20] * 3 + [-15] * 3, [20] * 3 + [15] * 3))
    return sol.x, float(np.sum(sol.fun ** 2))


def test_a_tare_and_a_marker_offset_are_told_apart_by_how_they_change_the_readings():
    """A tare makes every channel 0 at the tare pose in every case: the shift is the pose there, constant along
    each case; a marker frame's offset moves values with the bone's rotation.  Each fits its own truth
    exactly and not the other's (the data decide; in units of 0.1 deg / 0.1 mm the misfit would be 100x
    this chi-square)."""
    runs = _cases()
    tared = _recorded(runs, zero=_tare(57.0))  # between the 2nd (40 N) and 3rd (60 N) of the preload's steps
    load, chi_tare = _best_tare(runs, tared)
    assert load == pytest.approx(57.0, abs=0.05) and chi_tare < 1e-6
    _x, chi_marker = _best_marker(runs, tared)
    assert chi_marker > 1e4 * max(chi_tare, 1e-9) and chi_marker > 0.05  # 0.05 = (0.2 mm)^2 summed: not noise
    offset = (np.array([2.0, -1.0, 3.0]), np.array([4.0, 1.5, -2.0]))
    marked = _recorded(runs, marker=offset)
    x, chi_marker = _best_marker(runs, marked)
    assert chi_marker < 1e-6 and np.allclose(x[3:], offset[1], atol=0.05)
    _load, chi_tare = _best_tare(runs, marked)
    assert chi_tare > 1.0


def test_the_reference_family_has_a_continuous_tare_that_writes_and_reads_back(tmp_path):
    """On the reference spec: the preload's tare by load from its first step to its end, screened over a scan
    of its range, written as `zero_at preload at ... N` and read back as the same pose."""
    from anklelang.compiler import compile_file, compile_text
    from anklelang.diagnose.mechanisms import reference_candidates

    spec = os.path.join(ROOT, "specs", "refined.ankle")
    model = compile_file(spec)
    protos = ["ER30", "DF20_ER30", "EV20_ER30"]
    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nER30,10,talus,yaw,1.0,0.5,,,deg\n")
    cands = {c.key: c for c in reference_candidates(model, protos, None, str(rec), cases={p: p for p in protos})}
    assert {"reference:preload", "reference:preload@load", "reference:external_rotation@angle"} <= set(cands)
    tare = cands["reference:preload@load"]
    p = tare.params[0]
    assert (p.lower, p.upper) == pytest.approx((136.1 / 5, 136.1))  # the first load step .. the ramp's end
    assert len(tare.scan_points()) > 5 and tare.scan_points()[0][0] == p.lower and tare.scan_points()[-1][0] == p.upper
    text = tare.spec_text(open(spec).read().replace('include "', f'include "{ROOT}/specs/'), np.array([54.44]))
    assert "zero_at preload at 54.44 N" in text
    back = compile_text(text, spec)
    pose = readout.dataset_zero(back, back.datasets[-1])
    assert isinstance(pose, readout.PartWay) and all(pose.fraction(q) == pytest.approx(0.4) for q in protos)
    assert pose == tare.view(np.array([54.44]))["zero"][0]
    assert tare.on_bounds(np.array([136.1])) and "end of phase 'preload'" in tare.on_bounds(np.array([136.1]))[0]
    assert tare.on_bounds(np.array([54.44])) == []
    ang = cands["reference:external_rotation@angle"].params[0]
    assert (ang.lower, ang.upper) == pytest.approx((0.0, 30.0))


def test_the_screen_reads_a_scanned_candidate_at_its_best_pose():
    from types import SimpleNamespace as NS

    from anklelang.diagnose.mechanisms import Candidate, Param
    from anklelang.diagnose.screen import _screen_from

    cand = Candidate("reference:x@load", "reference", "x", [], [Param("tare_load", "N", 10, 50, 0, 30, 1)], "",
                     changes_physics=False)
    pts = [np.array([v]) for v in (10.0, 20.0, 30.0, 40.0, 50.0)]
    zs = [np.full(4, abs(v[0] - 40.0) / 10.0) for v in pts]  # the recordings fit best at 40 N
    rc = NS(J=np.zeros((4, 0)), lower=np.zeros(0), upper=np.zeros(0), x0=np.zeros(0))
    sc = _screen_from(cand, [], pts, zs, np.full(4, 3.0), rc)
    assert sc.x_lin[0] == 40.0 and sc.chi2_lin == 0.0 and sc.explained == 1.0


def test_anklec_run_compares_the_data_zeroed_at_the_part_way_pose_and_says_where_it_read_it(tmp_path):
    """run_vs_data (the run's "Against the published data" table and its notes) reads the tare as the
    diagnosis does: 5 N of the tiny preload's 10 N is half-way between its 2nd and 3rd load steps."""
    from anklelang.compiler import compile_text
    from anklelang.run_vs_data import compare

    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nP,20,talus,dz,0.3,0.2,,,mm\n")
    model = compile_text(_tiny_spec(TURN, f'data d {{ file "{rec}"; case P -> P; zero_at preload at 5 N }}\n'),
                         str(tmp_path / "t.ankle"))
    rows, notes = compare(model, {"P": _run()})
    assert [round(c.model, 9) for c in rows] == [0.3]  # 0.9 mm at 20 deg less the tare pose's 0.6 mm
    assert any("zeroed at 5 N of phase preload" in n and "P: 0.5 of the way from step 2 to step 3" in n
               for n in notes), notes
    rows, notes = compare(model, {"P": _run("dynamic")})  # no load per sample: said, not guessed
    assert not rows and any("records no load per sample" in n for n in notes), notes


def test_a_tare_in_a_rotation_is_read_at_the_spec_steps_while_the_search_runs_coarser():
    """Evaluator.predict: the recorded angle from the search-step run, the tare pose from the spec-step run
    (the same model: the line between coarse steps is off by up to 4 SDs on refined.ankle)."""
    from anklelang.diagnose.evaluate import SEARCH_STEP, Evaluator
    from anklelang.diagnose.mechanisms.reference import PartWayTare
    from anklelang.diagnose.mechanisms import Param
    from anklelang.diagnose.observations import Observations

    def run(step_deg):  # talus yaw = 0.1 a^2 (curved: a line between coarse steps misses it)
        n = int(round(20 / step_deg))
        ang = [0.0] * 5 + [step_deg * k for k in range(1, n + 1)]
        kin = [{"step": s + 1, "bone": "talus", "input_deg": a, "yaw_deg": 0.1 * a * a, "pitch_deg": 0.0,
                "roll_deg": 0.0, "dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": 0.0} for s, a in enumerate(ang)]
        loads = [{"step": s + 1, "phase": "preload" if s < 5 else "turn", "input_deg": a} for s, a in enumerate(ang)]
        return RunResult("P", "static", kinematics=kin, loads=loads)

    ev = Evaluator.__new__(Evaluator)
    ev.step_deg, ev.base, ev.data_path = 10.0, None, None
    ev.model = lambda cand, x, recal: "the spec"
    # (the step a run is made at is passed: Evaluator.runs' `step`, the evaluator's search step by default)
    ev.runs = lambda model, protos, key, share_prefix=True, step=SEARCH_STEP: {
        "P": run((ev.step_deg if step is SEARCH_STEP else step) or 0.5)}
    tare = PartWayTare("reference:turn@angle", "reference", "t", [], [Param("tare_angle", "deg", 0, 20, 0, 10, 1)], "",
                       changes_physics=False, struct={"phase": "turn", "by": "angle", "full": {"P": math.radians(20)}})
    obs = Observations.from_rows([{"case": "P", "input_deg": 20.0, "bone": "talus", "quantity": "yaw", "value": 0.0,
                                   "sd": 0.5}], {"P": "P"})
    got = ev.predict(tare, np.array([3.5]), obs)
    assert got[0] == pytest.approx(40.0 - 0.1 * 3.5 ** 2, abs=0.02)  # the fine steps' pose (coarse: 40 - 3.5)
    ev.step_deg = None  # at the spec's steps themselves nothing else is read
    assert ev.predict(tare, np.array([3.5]), obs)[0] == pytest.approx(40.0 - 0.1 * 3.5 ** 2, abs=0.02)


def test_a_tare_on_a_bound_of_a_negative_rotation_names_the_phase_end_and_start():
    """A rotation of -20 deg: its tare angle runs from -20 (the phase's end, the lower bound) to 0 (its start):
    a fit on -20 is 'zero_at turn' without a parameter, one on 0 the end of the phase before."""
    from anklelang.compiler import compile_text
    from anklelang.diagnose.mechanisms.reference import part_way_candidates

    model = compile_text(_tiny_spec(TURN.replace("angle 20 deg", "angle -20 deg")), "t.ankle")
    tare = next(c for c in part_way_candidates(model, ["P"], {}) if c.struct["by"] == "angle")
    assert (tare.params[0].lower, tare.params[0].upper) == pytest.approx((-20.0, 0.0))
    (at_end,) = tare.on_bounds(np.array([-20.0]))
    assert "lower bound, the end of phase 'turn'" in at_end and "'zero_at turn' says the same" in at_end
    (at_start,) = tare.on_bounds(np.array([0.0]))
    assert "upper bound, the start of phase 'turn'" in at_start
    assert tare.on_bounds(np.array([-7.0])) == []


def test_a_tare_by_load_in_a_phase_that_only_states_the_load_again_is_refused(tmp_path):
    """A phase that writes the preload again carries it (nothing ramps there, the driver holds it on): a tare
    by load in it is an error at the spec line, not a data set whose every value goes uncompared."""
    from anklelang.compiler import check_text

    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nP,10,talus,yaw,1.0,0.5,,,deg\n")
    seat = "phase seat { load talus 10 N direction (0, 0, -1); steps 4 }\n" + TURN
    zero = f'data d {{ file "{rec}"; case P -> P; zero_at seat at 5 N }}\n'
    model, diags = check_text(_tiny_spec(seat, zero), str(tmp_path / "t.ankle"))
    assert model is None and readout.ramped_load(check_text(_tiny_spec(seat), "t.ankle")[0].protocols[0], "seat") is None
    err = [d for d in diags if d.is_error]
    assert err and "phase 'seat' of protocol 'P' (case P) ramps no load" in err[0].message and err[0].line == 19
    more = seat.replace("10 N", "30 N")  # a larger load: it ramps in the phase (0 -> 30 N)
    model, diags = check_text(_tiny_spec(more, zero), str(tmp_path / "t.ankle"))
    assert model is not None and readout.dataset_zero(model, model.datasets[0]).fraction("P") == pytest.approx(5 / 30)


def test_the_first_load_step_a_tare_is_warned_below_is_the_drivers(tmp_path):
    """The load steps a tare by load is compared with are those the static driver takes: a rotation that
    ramps a load has one per degree when it gives no 'steps' (not a ramp's 5), a hold one whatever its
    'steps' (the warning and the diagnosis's lower bound of the tare)."""
    from anklelang.compiler import check_text
    from anklelang.diagnose.mechanisms.reference import part_way_candidates

    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nP,10,talus,yaw,1.0,0.5,,,deg\n")
    turn = TURN.replace("phase turn {", "phase turn { load talus 30 N direction (0, 0, -1);").replace("; steps 4", "")

    def warned(phases, zero):
        data = f'data d {{ file "{rec}"; case P -> P; zero_at {zero} }}\n'
        model, diags = check_text(_tiny_spec(phases, data), str(tmp_path / "t.ankle"))
        assert model is not None
        return [d.message for d in diags if "before the first" in d.message]

    assert warned(turn, "turn at 3 N") == []  # 20 steps of 1.5 N: 3 N is the second
    (msg,) = warned(turn, "turn at 1 N")
    assert "the phase's 20 load steps (1.5 N)" in msg
    hold = "phase seat { load talus 30 N direction (0, 0, -1); hold 1 s; steps 4 }\n" + TURN
    (msg,) = warned(hold, "seat at 20 N")  # one step of 30 N: 20 N is interpolated from the start
    assert "the phase's 1 load steps (30 N)" in msg
    model = check_text(_tiny_spec(hold), "t.ankle")[0]
    keys = {c.key for c in part_way_candidates(model, ["P"], {})}
    assert "reference:turn@angle" in keys and "reference:seat@load" not in keys  # one step: no pose part-way


def test_a_tare_fitted_at_the_end_of_a_phase_writes_a_spec_that_compiles(tmp_path):
    """A fit on the phase's end (a 0.5 rad turn: 28.6478... deg) rounded to 5 digits was 28.648 deg, past the
    turn, and the diagnosed spec failed its own check; rounded past a bound the value is written in full."""
    from anklelang.compiler import check_text, compile_text
    from anklelang.diagnose.mechanisms.reference import part_way_candidates

    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nP,10,talus,yaw,1.0,0.5,,,deg\n")
    text = _tiny_spec(TURN.replace("angle 20 deg", "angle 0.5 rad"))
    model = compile_text(text, str(tmp_path / "t.ankle"))
    struct = {"dataset": None, "data_file": str(rec), "cases": {"P": "P"}}
    tare = next(c for c in part_way_candidates(model, ["P"], struct) if c.struct["by"] == "angle")
    for v, written in ((tare.params[0].upper, None), (12.3456789, "zero_at turn at 12.346 deg")):
        new = tare.spec_text(text, np.array([v]))
        back, diags = check_text(new, str(tmp_path / "t.ankle"))
        assert back is not None, [d.message for d in diags if d.is_error]
        assert written is None or written in new
        pose = readout.dataset_zero(back, back.datasets[0])
        assert math.degrees(pose.angle) == pytest.approx(v, abs=1e-3) and pose.fraction("P") <= 1.0 + 1e-9

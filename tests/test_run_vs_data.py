"""A run read against the spec's published data (anklelang.run_vs_data) and the case's peak moment."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from anklelang.model import DataSet
from anklelang.results import RunResult, peak_moment
from anklelang.run_vs_data import compare, comparison_figure, distinct, summary_line


def _two_phase_run() -> RunResult:
    """EV 0->10 deg (moment about X rising to 30 Nm), then ER 0->20 deg (moment about Z rising to 12 Nm);
    talus yaw = 0.5 x the ER angle."""
    loads, kin = [], []
    step = 0
    for k in range(1, 6):
        step += 1
        loads.append({"step": step, "phase": "evert", "input_deg": 2.0 * k, "moment_Nm": 6.0 * k})
        kin.append({"step": step, "bone": "talus", "input_deg": 2.0 * k, "yaw_deg": 0.0, "pitch_deg": 0.0,
                    "roll_deg": 0.0, "dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": 0.0})
    for k in range(1, 11):
        step += 1
        loads.append({"step": step, "phase": "er", "input_deg": 2.0 * k, "moment_Nm": 1.2 * k})
        kin.append({"step": step, "bone": "talus", "input_deg": 2.0 * k, "yaw_deg": 1.0 * k, "pitch_deg": 0.0,
                    "roll_deg": 0.0, "dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": 0.0})
    return RunResult("EV_ER", "static", kinematics=kin, loads=loads)


def test_peak_moment_is_the_last_rotations_not_the_pre_rotations():
    """The eversion moment (30 Nm, about X) is larger than the ER torque (12 Nm) but is another axis."""
    assert peak_moment(_two_phase_run()) == pytest.approx(12.0)


def test_peak_moment_keeps_its_sign():
    run = _two_phase_run()
    for r in run.loads:
        r["moment_Nm"] = -r["moment_Nm"]
    assert peak_moment(run) == pytest.approx(-12.0)


def _model(tmp_path, rows: str):
    csv = tmp_path / "rec.csv"
    csv.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit,source\n" + rows)
    ds = DataSet(name="lab", file=str(csv), cases={"EVER": "EV_ER", "OTHER": "NOT_RUN"})
    return SimpleNamespace(name="m", datasets=[ds])


def test_compare_reads_each_record_as_the_studies_do(tmp_path):
    model = _model(tmp_path, "EVER,12,talus,yaw,5,1.5,,,deg,x\n"     # model 6.0: inside [3.5, 6.5]
                             "EVER,20,talus,yaw,14,1,,,deg,x\n"      # model 10.0: 3.0 below 13
                             "EVER,20,calcaneus,moment,20,,,,Nm,x\n"  # peak 12.0: 8 below
                             "OTHER,20,talus,yaw,1,,,,deg,x\n")       # protocol not run: skipped
    rows, notes = compare(model, {"EV_ER": _two_phase_run()})
    assert notes == []
    got = [(c.record.response, c.model, c.deviation, c.inside) for c in rows]
    assert got == [("talus.yaw", pytest.approx(6.0), 0.0, True), ("talus.yaw", pytest.approx(10.0), pytest.approx(3.0), False),
                   ("calcaneus.moment", pytest.approx(12.0), pytest.approx(8.0), False)]
    line = summary_line(rows)
    # two values with a range (one met) and one without: the latter is a deviation, not a missed range
    assert line.startswith("published data: 1 of 2 values with a range inside it; 1 point value without a "
                           "range, median deviation 40 %"), line
    assert "calcaneus.moment" in line  # the farthest relative to its value (8/20 > 3/14)


def test_a_value_two_data_sets_quote_is_counted_once(tmp_path):
    """The reference spec quotes Button's talus yaw in its calibration targets and in its Table 13 data:
    the same measurement, which the line counted twice ('4 of 29')."""
    rec = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit,source\n"
    for name, rows in (("a", "EVER,12,talus,yaw,5,1.5,,,deg,x\nEVER,20,talus,yaw,14,1,,,deg,x\n"),
                       ("b", "EVER,12,talus,yaw,5,1.5,,,deg,y\n")):
        (tmp_path / f"{name}.csv").write_text(rec + rows)
    model = SimpleNamespace(name="m", datasets=[
        DataSet(name=n, file=str(tmp_path / f"{n}.csv"), cases={"EVER": "EV_ER"}) for n in ("a", "b")])
    rows, _ = compare(model, {"EV_ER": _two_phase_run()})
    assert len(rows) == 3  # every record is still compared (the report's table lists each data set's)
    assert [names for _, names in distinct(rows)] == [("a", "b"), ("a",)]
    assert summary_line(rows).startswith("published data: 1 of 2 values with a range inside it; farthest")


def test_a_response_the_run_lacks_is_a_note_not_a_crash(tmp_path):
    model = _model(tmp_path, "EVER,20,fibula,yaw,1,,,,deg,x\n")
    rows, notes = compare(model, {"EV_ER": _two_phase_run()})
    assert rows == [] and len(notes) == 1 and "fibula" in notes[0]


def test_a_missing_data_file_is_a_note(tmp_path):
    ds = DataSet(name="lab", file=str(tmp_path / "absent.csv"), cases={"EVER": "EV_ER"})
    rows, notes = compare(SimpleNamespace(name="m", datasets=[ds]), {"EV_ER": _two_phase_run()})
    assert rows == [] and "absent.csv" in notes[0]


def test_the_figure_is_written(tmp_path):
    model = _model(tmp_path, "EVER,20,talus,yaw,14,1,,,deg,x\nEVER,20,calcaneus,moment,20,,,,Nm,x\n")
    rows, _ = compare(model, {"EV_ER": _two_phase_run()})
    path = comparison_figure(tmp_path, model.name, {"EV_ER": _two_phase_run()}, rows)
    assert path.exists() and path.stat().st_size > 10_000


def test_a_published_zero_is_left_out_of_the_median_deviation(tmp_path):
    """A point value of 0 has no relative deviation (it gave ~1e11 %)."""
    model = _model(tmp_path, "EVER,20,talus,pitch,0,,,,deg,x\n")
    rows, _ = compare(model, {"EV_ER": _two_phase_run()})
    line = summary_line(rows)
    assert line.startswith("published data: 1 point value without a range") and "median" not in line, line

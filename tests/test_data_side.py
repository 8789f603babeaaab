"""Recordings of the other foot (`data ... { side left }` on a right model): read in the model's convention.

The mirror S = diag(-1, 1, 1) of frames built from the same landmarks negates yaw, pitch and dx and keeps roll,
dy, dz (thesis Table 13: external rotation is negative yaw in its left foot); a moment maps as (Mx, -My, -Mz);
forces and input angles do not change.  Cheap: parse/check and CSV reading only."""
from __future__ import annotations

import math

import pytest

from anklelang.compiler import compile_text
from anklelang.data import Record, load_recordings
from anklelang.data_side import MirrorError, dataset_records, mirror_records, moment_sign
from test_language_errors import HERE, MINI, diags, pos, sub

HEADER = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit,source\n"
RIGHT = [("ER", 30, "talus", "yaw", 17.0, 1.8), ("ER", 30, "talus", "pitch", 4.0, ""), ("ER", 30, "talus", "roll", -2.0, ""),
         ("ER", 30, "talus", "dx", 0.6, 0.2), ("ER", 30, "talus", "dy", -0.3, ""), ("ER", 30, "talus", "dz", 0.4, ""),
         ("ER", 30, "ATiF", "force", 1321.0, ""), ("ER", 30, "calcaneus", "moment", 30.0, 3.0)]
FLIP = {"yaw", "pitch", "dx", "moment"}  # the moment: ER30 turns about Z


def _csv(path, rows, mirrored: bool):
    unit = {"yaw": "deg", "pitch": "deg", "roll": "deg", "dx": "mm", "dy": "mm", "dz": "mm", "force": "N", "moment": "Nm"}
    lines = [HEADER]
    for case, a, bone, q, v, sd in rows:
        v = -v if mirrored and q in FLIP else v
        lines.append(f"{case},{a},{bone},{q},{v:g},{sd},,,{unit[q]},\n")
    path.write_text("".join(lines))
    return path


def _spec(csv, side_line=""):
    return MINI + f'\ndata lab {{\n  file "{csv}"\n  case ER -> ER30\n{side_line}}}\n'


def test_the_mirror_negates_yaw_pitch_and_dx_only():
    recs = [Record("C", 30, "talus", q, 2.0, 0.5, 1.0, 4.0, "deg") for q in ("yaw", "pitch", "roll", "dx", "dy", "dz")]
    out = {r.quantity: (r.value, r.lower, r.upper, r.sd) for r in mirror_records(recs, {})}
    for q in ("yaw", "pitch", "dx"):
        assert out[q] == (-2.0, -4.0, -1.0, 0.5)  # the range flips with the value
    for q in ("roll", "dy", "dz"):
        assert out[q] == (2.0, 1.0, 4.0, 0.5)


def test_a_moment_mirrors_as_a_pseudovector():
    assert moment_sign((0, 0, 1)) == -1 and moment_sign((0, 1, 0)) == -1 and moment_sign((0, 0.6, -0.8)) == -1
    assert moment_sign((1, 0, 0)) == 1 and moment_sign((-1, 0, 0)) == 1
    assert moment_sign((0.5, 0, 1)) is None
    m = Record("C", 30, "calcaneus", "moment", 30.0, None, 30.0, 30.0, "Nm")
    assert mirror_records([m], {"C": (0, 0, 1)})[0].value == -30.0
    assert mirror_records([m], {"C": (1, 0, 0)})[0].value == 30.0
    with pytest.raises(MirrorError):
        mirror_records([m], {"C": (0.5, 0, 1)})


def test_left_foot_recordings_read_as_the_right_foots(tmp_path):
    right = load_recordings(_csv(tmp_path / "right.csv", RIGHT, mirrored=False))
    left_csv = _csv(tmp_path / "left.csv", RIGHT, mirrored=True)
    model = compile_text(_spec(left_csv, "  side left\n"), HERE)
    (ds,) = model.datasets
    assert ds.side == "left"
    got = dataset_records(model, ds)
    key = lambda r: (r.quantity, r.value, r.lower, r.upper, r.sd)  # noqa: E731
    assert [key(r) for r in got] == [key(r) for r in right]
    as_written = dataset_records(compile_text(_spec(left_csv), HERE), ds.model_copy(update={"side": None}))
    assert [r.value for r in as_written if r.quantity == "yaw"] == [-17.0]  # no side: read as written


def test_side_of_the_models_own_foot_changes_nothing(tmp_path):
    csv = _csv(tmp_path / "right.csv", RIGHT, mirrored=False)
    model = compile_text(_spec(csv, "  side right\n"), HERE)
    assert [r.value for r in dataset_records(model, model.datasets[0])] == [r.value for r in load_recordings(csv)]


def test_a_side_that_is_not_a_foot_is_an_error_at_the_word(tmp_path):
    t = _spec(_csv(tmp_path / "r.csv", RIGHT, mirrored=False), "  side up\n")
    errs = [d for d in diags(t) if d.is_error]
    assert errs and "expects one of right, left; got 'up'" in errs[0].message
    assert (errs[0].line, errs[0].col) == pos(t, "side up", shift=len("side "))


def test_a_moment_about_a_mixed_axis_of_the_other_foot_is_an_error_at_its_csv_row(tmp_path):
    csv = _csv(tmp_path / "left.csv", RIGHT, mirrored=True)
    t = sub("rotate calcaneus about (0, 0, 1)", "rotate calcaneus about (0.5, 0, 1)", _spec(csv, "  side left\n"))
    errs = [d for d in diags(t) if d.is_error and "has no mirror image" in d.message]
    assert errs, [d.message for d in diags(t)]
    assert errs[0].file.endswith("left.csv") and errs[0].line == 9  # the moment row (header + 7 rows before it)
    assert "side left (the model is right)" in errs[0].hint
    assert math.isfinite(errs[0].col)


def test_the_diagnosis_reads_the_other_foot_mirrored_too(tmp_path):
    from anklelang.diagnose.pipeline import _in_model_convention

    left_csv = _csv(tmp_path / "left.csv", RIGHT, mirrored=True)
    model = compile_text(_spec(left_csv, "  side left\n"), HERE)
    got = _in_model_convention(model, "lab", load_recordings(left_csv))
    assert [r.value for r in got] == [r[4] for r in RIGHT]


def test_the_run_comparison_says_the_recordings_were_mirrored(tmp_path):
    from anklelang.run_vs_data import compare

    left_csv = _csv(tmp_path / "left.csv", RIGHT, mirrored=True)
    model = compile_text(_spec(left_csv, "  side left\n"), HERE)
    _rows, notes = compare(model, {})  # no protocol run: nothing compared, the data set not read
    assert not [n for n in notes if "mirrored" in n]
    class NoResponses:  # a run that lacks every response: each record becomes a note, the data set is read
        protocol = "ER30"

        def __getattr__(self, name):
            raise KeyError(name)

    _rows, notes = compare(model, {"ER30": NoResponses()})
    assert [n for n in notes if "recordings of the left foot, read mirrored into this right model" in n], notes

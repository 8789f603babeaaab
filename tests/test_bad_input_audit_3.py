"""Third audit of bad input (session 8): a rejected protocol statement must be the one error a user reads
(not four follow-on errors from the recordings that protocol can no longer reach), and a `units` line that
names units the outputs are not written in must say it changes nothing.  Parse/check only."""
from __future__ import annotations

import pytest

from test_bad_input_audit_2 import HEADER, SENS
from test_language_errors import MINI, at_new, diags, errors, sub

ROTATION = "rotate calcaneus about (0, 0, 1) through landmark talus.centroid angle 30 deg rate 10 deg/s frame tibia"


def _with_recordings(tmp_path, text: str) -> str:
    """MINI plus a data block whose recordings sit at 20 and 30 deg of ER30's rotation."""
    p = tmp_path / "rec.csv"
    p.write_text(HEADER + "ER,20,talus,yaw,12,1,,,deg\nER,30,talus,yaw,18,1,,,deg\n")
    return text.replace(SENS, "") + f'data D {{\n  file "{p}"\n  case ER -> ER30\n}}\n'


@pytest.mark.parametrize("new,needle,message", [
    (ROTATION.replace("angle 30 deg", "angle 300 deg"), "300 deg", "rotation angle 300 deg is more than half a turn"),
    (ROTATION.replace("(0, 0, 1)", "(0, 0, 0)"), "(0, 0, 0)", "'rotate' direction has zero length"),
    (ROTATION.replace("rate 10 deg/s", "rate 0 deg/s"), "0 deg/s", "rotation rate must be > 0"),
])
def test_a_rejected_rotation_is_the_only_error(tmp_path, new, needle, message):
    """The recordings at 20 and 30 deg were also reported, each as 'never reaches that input angle (it
    rotates nothing)': true only of the protocol as read after its rotate line was thrown away."""
    t = _with_recordings(tmp_path, sub(ROTATION, new))
    d = at_new(t, new, needle, message)
    assert [x.message for x in errors(t)] == [d.message]


def test_a_protocol_that_really_rotates_too_little_still_names_the_recordings(tmp_path):
    """The suppression is for rejected statements only: a valid 10-deg rotation cannot reach 20 and 30."""
    t = _with_recordings(tmp_path, sub(ROTATION, ROTATION.replace("angle 30 deg", "angle 10 deg")))
    found = [x.message for x in errors(t)]
    assert len(found) == 2 and all("never reaches that input angle" in m and "0 to 10 deg" in m for m in found)


@pytest.mark.parametrize("units,named", [("m N s deg", ["m"]), ("mm kN s rad", ["kN", "rad"])])
def test_units_the_outputs_are_not_written_in_warn(units, named):
    """`units` converts nothing (every value carries its own unit, tables are in mm N s deg): `units m`
    passed without a word, as if the results would come out in metres."""
    t = sub("units mm N s deg", f"units {units}")
    for u in named:
        at_new(t, f"units {units}", u if u != "m" else "m N", f"units '{u}': tables, figures and reports are "
               "written in mm, N, s, deg", severity="warning", hint="write 'units mm N s deg'")
    assert errors(t) == []
    assert not [d for d in diags(MINI) if d.message.startswith("units ")]


@pytest.mark.parametrize("argv,why", [
    (["export", "S.ankle", "--protocol", "ER30", "--protocol", "DF20_ER30", "-o", "x.k"], "a deck holds one protocol"),
    (["view", "S.ankle", "--protocol", "ER30", "--protocol", "EV20", "--results", "r", "-o", "v.html"],
     "the viewer animates one protocol"),
])
def test_a_one_value_option_given_twice_is_a_usage_error(capsys, argv, why):
    """`export --protocol ER30 --protocol DF20_ER30` wrote one deck of DF20_ER30, as if ER30 had not been asked
    for (`run -p` takes several, so the habit carries over)."""
    from anklelang.cli import main

    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "argument --protocol: given twice" in err and why in err
    from anklelang.cli import build_parser

    same = argv[:3] + [argv[3], argv[2], argv[3]] + argv[6:]  # the same value twice is harmless
    assert build_parser().parse_args(same).protocol == argv[3]


@pytest.mark.parametrize("second", ["ER,30,talus,yaw,9,1,,,deg", "ER,30.0,talus,yaw,18,1,,,deg"])
def test_a_measurement_recorded_twice_is_an_error_at_the_second_line(tmp_path, second):
    """Two rows of one measurement were both fitted: an exact copy doubled its weight, another value pulled
    the fit to the mean of the two; neither was said."""
    from anklelang.data import RecordingError, load_recordings

    p = tmp_path / "rec.csv"
    p.write_text(HEADER + "ER,30,talus,yaw,18,1,,,deg\nER,30,talus,pitch,2,1,,,deg\n" + second + "\n")
    with pytest.raises(RecordingError) as bad:
        load_recordings(p)
    assert bad.value.line == 4 and "talus yaw of case ER at 30 deg is also on line 2" in str(bad.value)
    assert "one row per case, input angle, bone and quantity" in str(bad.value)
    p.write_text(HEADER + "ER,30,talus,yaw,18,1,,,deg\nER,20,talus,yaw,12,1,,,deg\nIR,30,talus,yaw,-9,1,,,deg\n")
    assert len(load_recordings(p)) == 3  # other angles, other cases: distinct measurements


def test_a_second_ground_bone_is_one_error_with_what_to_do():
    """It came with 'needs frame tibia' and two 'is a landmark of the fibula; cannot be found on fibula'
    errors: each true only because the second 'ground' was taken at its word."""
    t = sub("  exclude_above 179 mm\n}\n\nbone talus", "  exclude_above 179 mm\n  ground\n}\n\nbone talus")
    d = at_new(t, "bone fibula", "fibula {", "more than one ground bone ('tibia' and 'fibula')",
               hint="remove 'ground' from 'fibula'")
    assert [x.message for x in errors(t)] == [d.message]


def test_no_ground_bone_points_at_the_bone_with_the_tibia_frame():
    t = sub("  exclude_above 179 mm\n  ground\n", "  exclude_above 179 mm\n")
    d = at_new(t, "", "tibia {", "no bone is marked 'ground'", hint="add 'ground' to bone 'tibia'")
    assert [x.message for x in errors(t)] == [d.message]  # not also "'frame tibia' is only for the ground bone"


def test_a_landmark_far_off_its_bone_warns_where_it_is_declared():
    """Accepted without a word unless a site used it (then only the site's error named the distance)."""
    t = sub("bone talus {\n  mesh \"../../meshes/talus.stl\"\n  frame centroid\n",
            "bone talus {\n  mesh \"../../meshes/talus.stl\"\n  frame centroid\n  landmark pivot (0, 0, 500) mm\n")
    d = at_new(t, "landmark pivot", "pivot", "bone 'talus': landmark 'pivot' is", severity="warning",
               geometry=True, hint="landmark points are mesh coordinates (mm)")
    assert "mm from the bone's surface" in d.message and errors(t, geometry=True) == []


def test_a_sensitivity_study_with_too_few_samples_is_an_error_at_its_samples_line():
    """`anklec check` passed it and `anklec study` refused it only after building the model: the regression
    needs more samples than design variables + 1."""
    new = SENS.replace("samples 20", "samples 3")
    t = sub(SENS, new)
    d = at_new(t, new, "samples 3", "3 samples cannot fit its", geometry=True)
    assert "design variables and the intercept" in d.message and "samples" in d.hint
    assert not [x for x in errors(MINI, geometry=True) if "cannot fit" in x.message]  # 20 samples are enough


@pytest.mark.parametrize("between", ["between talus, fibulaX", "between talus, talus", "between talus, fibula, tibia"])
def test_a_rejected_contact_is_one_error_not_followed_by_unused_cartilage_warnings(between):
    """The layer facing the bone the contact meant was also reported as 'used by no contact': true only
    of the spec after the bad contact was thrown away."""
    from test_bad_input_audit import CONTACT, MAT
    layer = MAT + "cartilage c1 {\n  bone talus\n  facing fibula\n  material m\n}\n"
    t = sub(CONTACT, layer + f"contact tf {{\n  {between}\n}}\n" + CONTACT)
    assert len(errors(t)) == 1
    assert not [d for d in diags(t) if "used by no contact" in d.message]
    lone = sub(CONTACT, layer + CONTACT)  # without the rejected contact the warning stays
    assert [d for d in diags(lone) if "used by no contact" in d.message]


def test_a_recording_error_points_at_its_field_and_a_negative_ligament_force_is_one(tmp_path):
    """Errors in a recordings CSV were all at column 1; a spreadsheet user needs the field (a quoted comma
    in an earlier field is not a separator).  A ligament force of -1321 N was accepted: the model's force
    is a tension, so the fit could never reach it."""
    from anklelang.data import RecordingError, load_recordings
    p = tmp_path / "rec.csv"
    head = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit,source\n"
    for row, field, message in [('ER,30,talus,yaw,abc,1,,,deg,"a, b"', "abc", "'abc' is not a number"),
                                ('ER,30,ATiF,force,-1321,,,,N,"thesis, Table 13"', "-1321", "force -1321 N is negative"),
                                ('ER,30,talus,yaw,18,-1,,,deg,x', "-1", "sd -1 is negative")]:
        p.write_text(head + row + "\n")
        with pytest.raises(RecordingError) as e:
            load_recordings(p)
        assert message in e.value.detail and (e.value.line, e.value.col) == (2, row.index(field) + 1)
    p.write_text(head + '"a, b",30,talus,yawn,18,1,,,deg,x\n')
    with pytest.raises(RecordingError) as e:
        load_recordings(p)
    assert e.value.col == len('"a, b",30,talus,') + 1 and str(e.value).startswith(f"{p}:2:{e.value.col}: ")


def test_a_data_case_mapped_twice_is_an_error_at_the_second_mapping(tmp_path):
    """`case ER -> ER30` then `case ER -> IR`: the comparison kept one protocol per case, and the recordings
    were checked against the other, so the user read four follow-on errors and never the cause."""
    t = _with_recordings(tmp_path, MINI)
    t = t.replace("  case ER -> ER30\n", "  case ER -> ER30\n  case ER -> ER30b\n")
    d = at_new(t, "case ER -> ER30b", "case ER -> ER30b", "case 'ER' is already mapped to protocol 'ER30'")
    assert "second data block" in d.hint


def test_an_attribute_overridden_twice_in_one_file_warns_at_the_second():
    """The second override replaced the first silently; across files (a variant over its base) it is layering."""
    twice = "override ligament ATiF {\n  toe 2 mm\n}\noverride ligament ATiF {\n  toe 3 mm\n}\n"
    d = at_new(MINI + twice, "override ligament ATiF {\n  toe 3", "toe 3", "'toe' is overridden again (first at line",
               severity="warning")
    assert d.message.startswith("ligament 'ATiF'")
    once = "override ligament ATiF {\n  toe 2 mm\n}\noverride ligament ATiF {\n  fibers 4\n}\n"
    assert not [x for x in diags(MINI + once) if "overridden again" in x.message]


@pytest.mark.parametrize("value", [0.0, -0.0, 21.2737])
def test_a_response_that_never_varies_is_constant_not_significant(value):
    """A sensitivity response the protocol prescribes (the driven calcaneus's pitch in ER30) printed
    'mR2 nan' with every zero coefficient starred significant (|0| >= 0/2), and a constant of 21.27 got
    round-off coefficients with p values of noise."""
    import numpy as np
    from anklelang.studies.regression import fit_response
    from anklelang.studies.sensitivity import tables_markdown
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (30, 3))
    f = fit_response(x, np.full(30, value), ["a", "b", "c"], np.ones(3), response="calcaneus.pitch")
    assert f.constant and not any(c.significant for c in f.coefficients)
    assert all(c.b == 0 and c.p_value == 1 for c in f.coefficients)
    varied = fit_response(x, x @ [1.0, 0.0, 0.0] + rng.normal(0, 0.01, 30), ["a", "b", "c"], np.ones(3), "talus.yaw")
    assert not varied.constant and varied.coefficient("a").significant and 0.99 < varied.mr2 <= 1
    md = tables_markdown({"calcaneus.pitch": f, "talus.yaw": varied}, ["calcaneus.pitch", "talus.yaw"], 30, 30)
    assert "| calcaneus.pitch | constant |" in md and "nothing to regress" in md
    assert f"Mean mR² = {varied.mr2:.3f}" in md  # the constant response does not make the mean nan

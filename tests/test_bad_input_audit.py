"""Adversarial audit of bad input (session 6): each case a new researcher could write gets a located
error (file:line:col, or the spec object) saying what is wrong and what to do, or a warning when it is
legal but suspicious; never a traceback, never silent acceptance.  Cheap: parse/check only."""
from __future__ import annotations

import pytest

from test_language_errors import HERE, MINI, at_new, diags, errors, sub

HEADER = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n"


# ---- syntax --------------------------------------------------------------------------------------
def test_blocks_nested_thousands_deep_are_an_error_not_a_recursion_crash():
    t = MINI + "\nbone z " + "{ a " * 500 + "}" * 500 + "\n"
    d = at_new(t, "bone z", "{ a", "blocks nested more than 32 deep", shift=4 * 31 + 2)  # the 33rd block's name
    assert "check the '{' and '}'" in d.hint


# ---- recordings: rows that name nothing the spec has, rows nothing reads ---------------------------
def _with_data(tmp_path, rows: str, cases: str = "  case ER -> ER30\n") -> tuple[str, str]:
    p = tmp_path / "rec.csv"
    p.write_text(HEADER + rows)
    return MINI + f'\ndata D {{\n  file "{p}"\n{cases}}}\n', str(p)


@pytest.mark.parametrize("rows,line,message,hint", [
    ("ER,30,talus,yaw,18,1,,,deg\nER,30,talsu,yaw,18,1,,,deg\n", 3,
     "unknown bone 'talsu' in column 'bone' (yaw of case ER)", "did you mean 'talus'?"),
    ("ER,30,ATIF,force,100,,,,N\n", 2, "unknown ligament or iom 'ATIF' in column 'bone' (force of case ER)",
     "did you mean 'ATiF'?"),
])
def test_recordings_naming_an_unknown_bone_or_ligament(tmp_path, rows, line, message, hint):
    t, p = _with_data(tmp_path, rows)
    (d,) = [d for d in errors(t) if message in d.message]
    assert (d.file, d.line, d.col) == (p, line, 7) and hint in d.hint and "data 'D'" in d.hint  # the bone field


def test_a_ligament_force_recording_is_known(tmp_path):
    t, _ = _with_data(tmp_path, "ER,30,ATiF,force,100,,,,N\nER,30,talus,yaw,18,1,,,deg\n")
    assert diags(t) == []


@pytest.mark.parametrize("rows,cases,needle,message", [
    ("", "  case ER -> ER30\n", '"', "has a header but no recordings"),
    ("ER,30,talus,yaw,18,1,,,deg\n", "", "D {", "maps no case to a protocol; its recordings are not used"),
    ("ER,30,talus,yaw,18,1,,,deg\nIR,25,talus,yaw,-9,1,,,deg\n", "  case ER -> ER30\n", "D {",
     "recorded case(s) IR in rec.csv have no `case` line, so nothing reads them"),
])
def test_recordings_nothing_reads_are_warnings(tmp_path, rows, cases, needle, message):
    t, _ = _with_data(tmp_path, rows, cases)
    at_new(t, "data D", needle, message, severity="warning")
    assert errors(t) == []


def test_a_recording_of_the_ground_bone_is_an_error(tmp_path):
    """The results have no rows of the ground bone: an evaluation study ended in an internal KeyError."""
    t, p = _with_data(tmp_path, "ER,30,tibia,yaw,0,1,,,deg\n")
    (d,) = diags(t)
    assert d.is_error and (d.file, d.line) == (p, 2) and "'tibia' is the ground bone; the results have no motion" \
        in d.message


@pytest.mark.parametrize("rows,line,message", [
    ("ER,30,talus,yaw,18,1,,,deg\nER,90,talus,yaw,18,1,,,deg\n", 3,
     "case ER at 90 deg: protocol 'ER30' never reaches that input angle (its rotate phases run 0 to 30 deg)"),
    ("ER,-10,talus,yaw,18,1,,,deg\n", 2, "case ER at -10 deg: protocol 'ER30' never reaches"),
])
def test_a_recording_at_an_angle_the_protocol_never_reaches(tmp_path, rows, line, message):
    """An evaluation study ended in an internal KeyError, a diagnosis in a nan % report."""
    t, p = _with_data(tmp_path, rows)
    (d,) = errors(t)
    assert (d.file, d.line, d.col) == (p, line, 4) and message in d.message and "its sign" in d.hint  # the angle


# ---- the command line: options that would be ignored or crash -------------------------------------
@pytest.fixture(scope="module")
def tiny(tmp_path_factory, tiny_spec_files):
    d = tmp_path_factory.mktemp("audit")
    (d / "rec.csv").write_text(HEADER + "PULL,0,talus,dz,1.0,0.1,,,mm\n")
    return tiny_spec_files(d, extra='data rec {\n  file "rec.csv"\n  case PULL -> pull\n}\n'
                                     'study sens {\n  kind sensitivity\n  protocol pull\n'
                                     '  vary ligament.A.toe [0, 2] mm\n  responses talus.z\n  samples 4\n}\n')


def _cli(capsys, *argv) -> tuple[int, str]:
    from anklelang.cli import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err and "internal error" not in err, err
    return rc, err


def test_study_negative_seed_is_a_user_error_not_an_internal_one(capsys, tiny, tmp_path):
    rc, err = _cli(capsys, "study", tiny, "sens", "-o", tmp_path / "s", "--seed", "-1")
    assert rc == 1 and "--seed must be an integer >= 0, got -1" in err
    assert not (tmp_path / "s").exists()


class _Stop(Exception):
    pass


@pytest.mark.parametrize("extra,message", [
    (["--method", "lm"], "--method applies to optimization studies; study 'sens' is a sensitivity study"),
    (["--population", "3"], "--population applies to optimization studies"),
    (["--start", "spec"], "--start applies to optimization studies"),
    (["--resume"], "holds no stored results of a study (no samples.jsonl or evaluations.jsonl); starting afresh"),
])
def test_study_options_that_do_nothing_are_warned_before_the_run(capsys, tiny, tmp_path, monkeypatch, extra, message):
    import anklelang.commands.study as study_cmd

    def stop(*a, **k):
        raise _Stop
    monkeypatch.setattr(study_cmd, "_sensitivity", stop)
    (tmp_path / "notastudy").mkdir()
    (tmp_path / "notastudy" / "notes.txt").write_text("x")
    with pytest.raises(_Stop):
        study_cmd.run(study_cmd_args(tiny, tmp_path / "notastudy", extra))
    assert message in capsys.readouterr().err


def study_cmd_args(spec, out, extra):
    import argparse

    from anklelang.commands import study as study_cmd
    p = argparse.ArgumentParser()
    study_cmd.add_arguments(p)
    return p.parse_args([str(spec), "sens", "-o", str(out), "--workers", "0", *extra])


@pytest.mark.parametrize("extra,message", [
    (["--workers", "-2"], "--workers must be an integer >= 1, got -2"),
    (["--refit", "-1"], "--refit must be an integer >= 0, got -1"),
    (["--sites", "0"], "--sites must be an integer >= 1, got 0"),
    (["--recalibrate", "deltoid,nogroup"], "no ligament of"),
    (["--holdout", "NOPE"], "--holdout names case(s) not in the recordings: NOPE (cases: PULL)"),
])
def test_diagnose_bad_options_fail_before_any_simulation(capsys, tiny, tmp_path, monkeypatch, extra, message):
    import anklelang.diagnose.pipeline as pipeline

    monkeypatch.setattr(pipeline, "_diagnose", lambda *a, **k: pytest.fail("diagnosed with a bad option"))
    rc, err = _cli(capsys, "diagnose", tiny, "--data", tiny.parent / "rec.csv", "-o", tmp_path / "d", *extra)
    assert rc == 1 and message in err
    if "recalibrate" in extra:
        assert "group(s) deltoid, nogroup (its groups: other; or 'all', 'none')" in err


def test_diagnose_recordings_at_an_angle_the_protocol_never_reaches(capsys, tiny, tmp_path, monkeypatch):
    import anklelang.diagnose.pipeline as pipeline

    monkeypatch.setattr(pipeline, "_diagnose", lambda *a, **k: pytest.fail("diagnosed unreachable recordings"))
    rec = tmp_path / "rec5.csv"
    rec.write_text(HEADER + "PULL,0,talus,dz,1.0,0.1,,,mm\nPULL,5,talus,dz,1.0,0.1,,,mm\n")
    rc, err = _cli(capsys, "diagnose", tiny, "--data", rec, "-o", tmp_path / "d")
    assert rc == 1 and f"{rec}:3:6: case PULL at 5 deg: protocol 'pull' never reaches that input angle" in err


def test_diagnose_data_or_spec_that_is_a_directory(capsys, tiny, tmp_path):
    rc, err = _cli(capsys, "diagnose", tiny, "--data", tmp_path, "-o", tmp_path / "d")
    assert rc == 1 and f"{tmp_path} is a directory; give the recordings file itself" in err
    rc, err = _cli(capsys, "diagnose", tmp_path, "--data", tiny.parent / "rec.csv", "-o", tmp_path / "d")
    assert rc == 1 and "is a directory; give the spec file itself" in err


@pytest.mark.parametrize("fmt,name,message", [
    ("lsdyna", "deck.inp", "'.inp' is the extension of a CalculiX deck, but this writes an LS-DYNA keyword deck"),
    ("calculix", "deck.k", "'.k' is the extension of an LS-DYNA keyword deck, but this writes a CalculiX deck"),
])
def test_export_to_the_other_formats_extension_warns(capsys, tiny, tmp_path, fmt, name, message):
    rc, err = _cli(capsys, "export", tiny, "--format", fmt, "-o", tmp_path / name)
    assert rc == 0 and message in err and (tmp_path / name).is_file()
    rc, err = _cli(capsys, "export", tiny, "--format", fmt, "-o", tmp_path / ("ok.inp" if fmt == "calculix" else "ok.k"))
    assert rc == 0 and "extension" not in err


def test_fmt_write_refuses_a_file_that_is_not_a_spec(capsys, tmp_path):
    csv = tmp_path / "rec.csv"
    csv.write_text(HEADER + "ER,30,talus,yaw,18,1,,,deg\n")
    rc, err = _cli(capsys, "fmt", "-w", csv)
    assert rc == 1 and "is not a .ankle file; fmt rewrites specs only" in err
    assert csv.read_text() == HEADER + "ER,30,talus,yaw,18,1,,,deg\n"


# ---- studies: what a runner would ignore or sample badly ------------------------------------------
VARY = "vary all ligaments.toe, ligament.ATiF.fibers, iom.skewness, contact.talocrural.friction [0, 0.2]"


@pytest.mark.parametrize("old,new,needle,message,hint", [
    ("seed 1", "seed 1\n  sampels 10", "sampels", "unknown option 'sampels' in study 'sens': nothing reads it",
     "did you mean 'samples'?"),
    ("seed 1", "seed 1\n  population 8", "population", "option 'population' is read by optimization studies "
     "only; study 'sens' is a sensitivity study, so it is ignored", None),
    ("responses talus.yaw", "responses tibia.yaw", "tibia.yaw", "response 'tibia.yaw' is of the ground bone "
     "'tibia', which never moves", "name a bone that moves"),
])
def test_study_lines_nothing_honours_are_warnings(old, new, needle, message, hint):
    t = sub(old, new)
    at_new(t, new, needle, message, severity="warning", hint=hint)
    assert errors(t) == []


def test_fiber_count_bounds_of_a_study_obey_the_fiber_limit():
    t = sub(VARY, "vary ligament.ATiF.fibers [1, 100000]")
    at_new(t, "vary", "[1, 100000]", "fiber count 100000 is too large (at most 10000)", geometry=True)


@pytest.mark.parametrize("vary,bound", [
    ("ligament.ATiF.toe [0 mm, 200 mm]", "200 mm"),
    ("all ligaments.toe relative [0, 5]", "109.715 mm"),
])
def test_toe_bounds_past_the_shortest_fiber_warn(vary, bound):
    t = sub(VARY, "vary " + vary)
    d = at_new(t, "vary", vary.split(" [")[0].split(" relative")[0], f"the upper bound {bound} of 'ligament.ATiF.toe'"
               " is not shorter than its shortest fiber (20.25 mm)", geometry=True, severity="warning")
    assert "relative [0, 0.2]" in d.hint
    assert not [x for x in diags(sub(VARY, "vary all ligaments.toe relative [0, 0.2]"), geometry=True)
                if "shortest fiber" in x.message]


# ---- anatomy and protocols: legal-looking specs that would compute something else -----------------
MAT = "material m {\n  kind cartilage\n  strain [0, 0.1]\n  stress [0, 1] MPa\n}\n"
CONTACT = "contact talocrural {"


@pytest.mark.parametrize("old,new,needle,message,hint", [
    ("protocol ER30 {\n", "protocol ER30 {\n  driven talus\n", "talus", "the driven bone 'talus' is not rotated by any "
     "phase (the protocol rotates calcaneus)", "write 'driven calcaneus'"),
    (CONTACT, MAT + "material pc {\n  kind cartilage\n  strain [0, 5, 10]\n  stress [0, 1, 2] MPa\n}\n" + CONTACT,
     "[0, 5, 10]", "strain 10 is not below 1: a compressive strain is a fraction", "strain [0, 0.05, 0.1, ...]"),
    ("  landmark plafond auto\n", "  landmark plafond auto\n  landmark centroid (0, 0, 0) mm\n", "centroid (0",
     "bone 'tibia': 'centroid' is computed (the mesh's volume centroid)", "landmark my_centroid"),
    ("  landmark plafond auto\n", "  landmark plafond auto\n  landmark origin (0, 0, 0) mm\n", "origin (0",
     "'origin' is computed (the frame origin)", "frame centroid of my_origin"),
])
def test_spec_lines_that_would_mean_something_else_are_errors(old, new, needle, message, hint):
    at_new(sub(old, new), new, needle, message, hint=hint)


@pytest.mark.parametrize("old,new,needle,message", [
    ("between talus, tibia", "between calcaneus, tibia", "tibia", "contact 'talocrural': bones 'calcaneus' and 'tibia' "
     "are 17.9 mm apart at their closest"),
    ('talus {\n  mesh "../../meshes/talus.stl"', 'talus {\n  mesh "../../meshes/fibula.stl"', '"../../meshes/fibula.stl"',
     "bone 'talus' uses the same mesh file as bone 'fibula'"),
    (CONTACT, MAT + "cartilage c1 {\n  bone talus\n  facing fibula\n  material m\n}\n" + CONTACT, "c1 {",
     "cartilage 'c1' on 'talus' facing 'fibula' is used by no contact"),
])
def test_suspicious_anatomy_is_a_warning(old, new, needle, message):
    t = sub(old, new)
    at_new(t, new, needle, message, geometry=True, severity="warning")


def test_a_negative_rate_is_reported_in_the_unit_written():
    t = sub("rate 10 deg/s", "rate -10 deg/s")
    at_new(t, "rate -10", "-10 deg/s", "rotation rate must be > 0, got -10 deg/s")  # was 'got -0.174533' (rad/s)


@pytest.mark.parametrize("old,new,needle,message", [
    ("ligament ATiF {", "ligament A.b {", "A.b", "ligament name 'A.b' contains '.'"),  # was a KeyError traceback
    ("iom IOM {", "iom I.x {", "I.x", "iom name 'I.x' contains '.'"),  # the same
    ("protocol ER30 {", "protocol E.R {", "E.R", "protocol name 'E.R' contains '.'"),
])
def test_a_block_name_with_a_dot_is_an_error_not_a_crash(old, new, needle, message):
    d = at_new(sub(old, new), new, needle, message)
    assert d.hint.startswith("'.' separates the parts of paths")


@pytest.mark.parametrize("old,new,needle,message,hint", [
    ("load calcaneus 136.1", "load tibia 136.1", "tibia 136.1", "phase 'preload' loads tibia, which is the ground "
     "bone: the load moves nothing", "the ground never does"),
    ("load calcaneus 136.1 N direction (0, 0, -1)", "load talus 136.1 N direction (0, 0, -1)\n    fix talus",
     "talus 136.1", "loads talus, which is fixed in all six DOFs from here to the end", "free talus's DOFs"),
    ("contact subtalar {\n  between calcaneus, talus\n}\n", "", "bone calcaneus", "bone 'calcaneus' is joined to no "
     "other bone (no ligament, IOM or contact names it)", "'fix calcaneus'"),
])
def test_protocols_that_would_hold_or_load_nothing_warn(old, new, needle, message, hint):
    t = sub(old, new)
    at_new(t, "", needle, message, severity="warning", hint=hint, shift=5 if needle == "bone calcaneus" else 0)
    assert errors(t) == []


@pytest.mark.parametrize("argv,message", [
    (["study", "{spec}", "sens", "-o", "{file}"], "-o {file}: exists and is not a directory"),  # was 'File exists'
    (["diagnose", "{spec}", "--data", "{rec}", "-o", "{file}"], "-o {file}: exists and is not a directory"),
    (["diagnose", "{spec}", "--data", "{rec}", "-o", "{dir}", "--only", ""], "--only needs one or more families"),
])
def test_output_that_is_a_file_and_empty_lists_are_refused_up_front(capsys, tiny, tmp_path, argv, message):
    afile = tmp_path / "afile"
    afile.write_text("x")
    fill = {"spec": tiny, "file": afile, "rec": tiny.parent / "rec.csv", "dir": tmp_path / "d"}
    rc, err = _cli(capsys, *[a.format(**fill) for a in argv])
    assert rc == 1 and message.format(**fill) in err and afile.read_text() == "x"


def test_view_to_a_file_that_is_not_html_warns(capsys, tiny, tmp_path):
    rc, err = _cli(capsys, "view", tiny, "-o", tmp_path / "v.png")
    assert rc == 0 and "the viewer is an HTML page; name it .html" in err


def test_two_loads_on_one_bone_in_a_phase_are_an_error():
    """The second replaced the first without a word (the drivers keep one load per bone)."""
    t = sub("load calcaneus 136.1 N direction (0, 0, -1)",
            "load calcaneus 136.1 N direction (0, 0, -1)\n    load calcaneus 50 N direction (1, 0, 0)")
    at_new(t, "load calcaneus 50", "calcaneus 50", "phase 'preload' loads calcaneus twice", hint="the vector sum")


def test_a_load_point_far_from_its_bone_warns():
    t = sub("direction (0, 0, -1)", "direction (0, 0, -1) at (0, 0, 9999) mm")
    at_new(t, "at (0", "(0, 0, 9999)", "the point of the load on calcaneus is 9976 mm from bone 'calcaneus'",
           geometry=True, severity="warning")


@pytest.mark.parametrize("extra,needle,message,severity", [
    ("  marker_offset tibia rotation (1, 0, 0) deg\n", "tibia rotation", "marker_offset of the ground bone 'tibia' is "
     "never applied", "error"),
    ("  marker_offset talus rotation (1, 0, 0) deg\n  marker_offset talus translation (0, 1, 0) mm\n",
     "talus translation", "a second marker_offset for 'talus' replaces the one at line", "warning"),
])
def test_marker_offsets_that_would_not_apply(tmp_path, extra, needle, message, severity):
    t, _ = _with_data(tmp_path, "ER,30,talus,yaw,18,1,,,deg\n", "  case ER -> ER30\n" + extra)
    at_new(t, "data D", needle, message, severity=severity)


def test_run_step_deg_on_a_protocol_without_rotation_warns(capsys, tiny, tmp_path, monkeypatch):
    import anklelang.commands.run as run_cmd
    from anklelang.cli import UserError

    def stop(*a, **k):
        raise UserError("stopped before simulating")
    monkeypatch.setattr(run_cmd, "simulate_all", stop)
    rc, err = _cli(capsys, "run", tiny, "-p", "pull", "--step-deg", "2", "-o", tmp_path / "o")
    assert rc == 1 and "protocol(s) pull rotate nothing, so it changes nothing there" in err


@pytest.mark.parametrize("old,new,needle,message", [
    ("width 15 mm", "width 15 m", "15 m", "width 15000 mm is implausibly large (above 100 mm)"),
    ("offset (0, 0, 1.15) mm", "offset (0, 0, 1.15) mm\n  density 1900 g/cm^3", "1900",
     "density 1.9e+06 kg/m^3 is implausibly large (above 10000 kg/m^3)"),
    ("duration 1 s", "duration 1e6 s", "1e6", "duration 1e+06 s is implausibly large (above 600 s)"),
    ("hold 0.5 s", "hold 2 h", "2 h", "unknown unit"),  # 'h' is not a unit: an error, named
    ("contact talocrural {", "material g {\n  kind cartilage\n  strain [0, 0.1]\n  stress [0, 1] GPa\n}\n"
     "contact talocrural {", "[0, 1] GPa", "stress 1000 MPa is implausibly large (above 100 MPa)"),
])
def test_unit_slips_by_a_thousand_are_named(old, new, needle, message):
    t = sub(old, new)
    sev = "error" if message == "unknown unit" else "warning"
    d = at_new(t, new, needle, message, severity=sev, shift=2 if needle == "2 h" else 0)
    assert sev == "error" or ("check the value and its unit" in d.hint and " to " in d.hint)


def test_a_bad_rotate_line_is_reported_once_not_again_as_an_undriven_prescription():
    t = sub("rate 10 deg/s", "rate 0 deg/s")
    assert [d.message for d in diags(t)] == ["rotation rate must be > 0, got 0 deg/s"]  # was + 'nothing drives it'

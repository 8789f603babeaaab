"""Second adversarial audit of bad input (session 7): specs and command lines a new researcher could write
that were accepted silently, or whose error came with a misleading second one.  Each case gets one located
diagnostic saying what is wrong and what to do.  Cheap: parse/check only (no geometry unless marked)."""
from __future__ import annotations

import pytest

from test_language_errors import FIX as HERE_DIR
from test_language_errors import MINI, at_new, diags, errors, sub

ROTATE = "    rotate calcaneus about (0, 0, 1) through landmark talus.centroid angle 30 deg rate 10 deg/s frame tibia\n"
HOLD_END = "  phase hold_end {\n    hold 0.5 s\n  }"
MAT = "material m {\n  kind cartilage\n  strain [0, 0.1]\n  stress [0, 1] MPa\n}\n"
CONTACT = "contact talocrural {"
VARY = "vary all ligaments.toe, ligament.ATiF.fibers, iom.skewness, contact.talocrural.friction [0, 0.2]"


# ---- protocols ------------------------------------------------------------------------------------
def test_a_protocol_that_rotates_two_bones_is_an_error():
    """The static driver read the moment on the first rotated bone about the second's axis, the dynamic
    driver on the second: one protocol, two answers.  A protocol rotates one bone."""
    t = sub(HOLD_END, "  phase turn_talus {\n    rotate talus about (0, 0, 1) angle 5 deg rate 10 deg/s\n  }\n" + HOLD_END)
    d = at_new(t, "phase turn_talus", "talus about", "protocol 'ER30' rotates talus in phase 'turn_talus' after "
               "calcaneus in phase 'rotate': a protocol rotates one bone", hint="split it into two protocols")
    assert [x.message for x in errors(t)] == [d.message]
    # the same bone about a second axis stays legal (a dorsiflexion then an external rotation)
    assert errors(sub(HOLD_END, "  phase df {\n    rotate calcaneus about (0, 1, 0) angle 5 deg rate 10 deg/s\n"
                                "  }\n" + HOLD_END)) == []


@pytest.mark.parametrize("body", ["", "    steps 3\n"])
def test_an_empty_phase_warns(body):
    t = sub(HOLD_END, "  phase hold_end {\n" + body + "  }")
    at_new(t, "phase hold_end", "hold_end {", "phase 'hold_end' is empty: it changes no DOF, load or rotation",
           severity="warning", hint="'hold T s' for a pause")
    assert errors(t) == [] and not [d for d in diags(MINI) if "is empty" in d.message]


@pytest.mark.parametrize("old,new,phase", [
    ("protocol ER30 {\n", "protocol ER30 {\n  phase settle {\n    hold 1 s\n  }\n", "settle"),  # before the first fix
    ("    hold 0.5 s\n", "    hold 0.5 s\n    free tibia\n", "hold_end"),  # the ground let go
])
def test_a_phase_where_no_bone_is_fixed_is_an_error(old, new, phase):
    """The model floats there: the static driver stopped with 'line search failed ... relative residual 0,
    largest at tibia tx'; check said nothing (some other phase fixed a bone)."""
    t = sub(old, new)
    d = at_new(t, f"phase {phase}", f"{phase} {{", f"no bone is fixed in all six DOFs in phase '{phase}'",
               hint="'fix tibia'")
    assert [x.message for x in errors(t)] == [d.message]


def test_free_after_fix_is_one_error_naming_every_dof():
    """`fix tibia` then `free tibia` gave six errors (one per DOF) and a misleading 'no fixed bone'."""
    t = sub("    fix tibia\n", "    fix tibia\n    free tibia\n")
    (d,) = errors(t)
    assert d.message == "tibia tx ty tz rx ry rz are both fixed and free in phase 'preload'"


# ---- cartilage ------------------------------------------------------------------------------------
def _layer(lines: str) -> str:
    return sub(CONTACT, MAT + "cartilage c1 {\n  bone talus\n  facing tibia\n  material m\n" + lines + "}\n" + CONTACT)


@pytest.mark.parametrize("lines,needle,message,severity", [
    ("  thickness auto\n  max_thickness 2 mm\n  residual 3 mm\n", "3 mm",
     "cartilage 'c1': residual 3 mm is not below max_thickness 2 mm", "error"),
    ("  thickness auto\n  residual 0.3 cm\n", "0.3 cm", "residual 3 mm is not below max_thickness 2.5 mm", "error"),
    ("  thickness 0.8 mm\n  residual 0.5 mm\n", "0.5 mm", "cartilage 'c1': 'residual' is read only with 'thickness "
     "auto'; this layer is 0.8 mm thick everywhere, so the residual is ignored", "warning"),
    ("  thickness auto\n  max_thickness 0.1 mm\n", "0.1 mm", "max_thickness 0.1 mm is below the thinnest automatic "
     "layer (0.3 mm)", "error"),  # was a ValueError text at the block name, naming an internal min_thickness
])
def test_cartilage_sizes_a_layer_cannot_honour(lines, needle, message, severity):
    t = _layer(lines)
    at_new(t, "cartilage c1", needle, message, severity=severity)
    assert len(errors(t)) == (severity == "error")


def test_a_small_residual_on_an_automatic_layer_is_quiet():
    assert errors(_layer("  thickness auto\n  residual 0.1 mm\n")) == []


# ---- one mistake, one message ---------------------------------------------------------------------
@pytest.mark.parametrize("old,new,message", [
    ("fibers 8 design [4, 16]", "fibers 0 design [4, 16]", "value 0 of 'fibers' is outside its design bounds"),
    ("fibers 8 design [4, 16]", "fibers 8 design [16, 4]", "lower bound 16 must be less than upper bound 4"),
    ("toe 1.3 mm design [0 mm, 8.3 mm]", "toe 1.3 mm design [0 N, 8.3 N]", "expected a length"),
    ("toe 1.3 mm design", "toe nan mm design", "expected a length, got 'nan'"),
])
def test_a_bad_design_line_is_not_reported_again_by_the_study(old, new, message):
    """The study that varies the attribute added "'ligament.ATiF.fibers' has no design range to vary over",
    though the range is written: it was the line that failed."""
    (d,) = diags(sub(old, new))
    assert message in d.message


def test_a_value_without_a_design_range_still_needs_one_to_vary():
    t = sub("toe 1.3 mm design [0 mm, 8.3 mm]", "toe 1.3 mm")
    (d,) = diags(t)
    assert d.message == "'ligament.ATiF.toe' has no design range to vary over"


@pytest.mark.parametrize("old,new,message", [
    ("kind sensitivity", "kind bogus", "'kind' expects one of sensitivity"),
    ("  kind sensitivity\n", "", "study 'sens' is missing 'kind'"),
])
def test_a_bad_study_kind_is_not_followed_by_option_warnings(old, new, message):
    """'option samples is read by sensitivity studies only; study 'sens' is an evaluation study': the kind
    had failed to read and fallen back to evaluation."""
    (d,) = diags(sub(old, new))
    assert message in d.message


# ---- the command line -----------------------------------------------------------------------------
def test_ctrl_c_inside_a_compiled_kernel_is_an_interruption_not_a_bug(capsys, monkeypatch, tmp_path):
    """A SIGINT that lands inside a numba kernel surfaces as 'SystemError: CPUDispatcher(...) returned a result
    with an exception set' (its cause the KeyboardInterrupt): it was reported as an internal error, exit 3."""
    import anklelang.commands.check as check_cmd
    from anklelang.cli import main

    def interrupted_kernel(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("CPUDispatcher(<function move_poses>) returned a result with an exception set") from exc
    monkeypatch.setattr(check_cmd, "run", interrupted_kernel)
    assert main(["check", str(tmp_path / "x.ankle")]) == 130
    assert capsys.readouterr().err == "anklec: interrupted\n"


# ---- includes, overrides, numbers, studies ---------------------------------------------------------
def test_a_file_included_twice_is_one_error_at_the_second_include(tmp_path):
    """Each of its blocks was a 'duplicate bone' error pointing into the included file, 'first defined at' the
    same line of that same file: nothing there is wrong."""
    from anklelang.compiler import check_text

    (tmp_path / "extra.ankle").write_text("material m2 {\n  kind cartilage\n  strain [0, 0.1]\n  stress [0, 1] MPa\n}\n")
    t = MINI.replace('"../../meshes/', '"' + str(HERE_DIR / ".." / ".." / "meshes") + "/") + \
        'include "extra.ankle"\ninclude "extra.ankle"\n'
    spec = str(tmp_path / "case.ankle")
    _, ds = check_text(t, spec, geometry=False)
    (d,) = [d for d in ds if d.is_error]
    assert d.message == "extra.ankle is included twice: its blocks would be defined twice"
    assert (d.file, d.line) == (spec, t.count("\n")) and "already included at case.ankle:" in d.hint


def test_an_empty_override_warns():
    t = MINI + "override ligament ATiF {\n}\n"
    at_new(t, "override ligament", "ATiF {", "override of ligament 'ATiF' changes nothing: its body is empty",
           severity="warning")


@pytest.mark.parametrize("old,new,needle,example", [
    ("toe 1.3 mm design", "toe 1,3 mm design", "1,3", "1.3 mm"),
    ("load calcaneus 136.1 N", "load calcaneus 136,1 N", "136,1", "136.1 N"),
])
def test_a_decimal_comma_is_named(old, new, needle, example):
    d = at_new(sub(old, new), new, needle, f"'{needle}' reads as {needle.split(',')[0]} followed by a list")
    assert d.hint == f"write decimals with '.', e.g. '{example}'"


@pytest.mark.parametrize("path", ["bone.talus.density [1, 2] g/cm^3", "all bones.density [1, 2] g/cm^3"])
def test_varying_a_bone_density_in_a_study_warns_it_changes_nothing(path):
    """Studies run the static driver, which has no inertia: every sensitivity to a density was zero."""
    t = sub(VARY, "vary " + path)
    at_new(t, "vary " + path, path.split(" [")[0], "a bone density changes no study result", severity="warning")
    assert errors(t) == []


# ---- meshes ---------------------------------------------------------------------------------------
def _tiny_with_mesh(tmp_path, tiny_spec_files, edit) -> tuple[str, list]:
    import trimesh

    from anklelang.compiler import check_file

    spec = tiny_spec_files(tmp_path)
    m = trimesh.load(tmp_path / "lower.stl")
    edit(m).export(tmp_path / "odd.stl")
    spec.write_text(spec.read_text().replace('mesh "lower.stl"', 'mesh "odd.stl"'))
    _, ds = check_file(str(spec), geometry=True)
    return str(spec), ds


def test_a_mesh_in_metres_warns_at_its_mesh_line(tmp_path, tiny_spec_files):
    """It was read 1000 x too small; only 'site ... is 21 mm from the surface' errors hinted at it."""
    def metres(m):
        m.apply_scale(0.001)
        return m
    spec, ds = _tiny_with_mesh(tmp_path, tiny_spec_files, metres)
    (d,) = [d for d in ds if "across" in d.message]
    assert d.severity == "warning" and d.file == spec and "mesh of bone 'talus' is 0.02 mm across" in d.message
    assert "if the mesh is in metres, scale it by 1000" in d.hint


def test_a_mesh_of_degenerate_triangles_is_one_error(tmp_path, tiny_spec_files):
    """Was numpy 'invalid value' RuntimeWarnings and a qhull 'QH6214 ... initial simplex' error."""
    import trimesh

    def flat(m):
        return trimesh.Trimesh(m.vertices * [1, 1, 0] * 0, m.faces, process=False)
    _, ds = _tiny_with_mesh(tmp_path, tiny_spec_files, flat)
    errs = [d.message for d in ds if d.is_error]
    assert errs[0].endswith("odd.stl: the mesh has no surface area (every triangle is degenerate)"), errs
    assert not [m for m in errs if "qhull" in m or "QH" in m]


# ---- studies that would compare nothing -----------------------------------------------------------
HEADER = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n"
SENS = ("study sens {\n  kind sensitivity\n  protocol ER30\n  vary all ligaments.toe, ligament.ATiF.fibers, iom.skewness, "
        "contact.talocrural.friction [0, 0.2]\n  responses talus.yaw, calcaneus.pitch\n  samples 20\n  seed 1\n}\n")


def _eval_spec(tmp_path, study: str, extra_data: str = "") -> str:
    p = tmp_path / "rec.csv"
    p.write_text(HEADER + "ER,30,talus,yaw,18,1,,,deg\n")
    return MINI.replace(SENS, "") + f'data D {{\n  file "{p}"\n  case ER -> ER30\n}}\n' + extra_data + study


@pytest.mark.parametrize("body,needle,message", [
    ("  kind evaluation\n", "ev {", "evaluation study 'ev' needs 'data' to compare with"),
    ("  kind evaluation\n  data D\n", "ev {", "evaluation study 'ev' names no 'protocols' to compare with data 'D'"),
    ("  kind optimization\n  data D\n  vary ligament.ATiF.toe relative [0, 0.2]\n", "ev {",
     "optimization study 'ev' names no 'protocols' to fit against data 'D'"),
    ("  kind evaluation\n  data D\n  protocols ER30, ER30b\n", "ER30b", "data 'D' has no case for protocol 'ER30b'"),
])
def test_an_evaluation_or_fit_that_compares_nothing_is_an_error(tmp_path, body, needle, message):
    """An evaluation without protocols wrote empty tables and exited 0; one naming a protocol the data does
    not map (the shipped potted_fibula.ankle's potted_vs_free) stopped at run time."""
    er30b = "protocol ER30b {\n  phase p {\n    fix tibia\n    hold 1 s\n  }\n}\n"
    t = _eval_spec(tmp_path, er30b + "study ev {\n" + body + "}\n")
    d = at_new(t, "study ev", needle, message)
    assert [x.message for x in errors(t)] == [d.message]


def test_a_second_data_block_on_the_same_file_reads_its_cases(tmp_path):
    """The potted-fibula variant maps the Wei recordings to its own protocols: 'nothing reads them' was false."""
    t = _eval_spec(tmp_path, "")
    (tmp_path / "rec.csv").write_text(HEADER + "ER,30,talus,yaw,18,1,,,deg\nIR,30,talus,yaw,-9,1,,,deg\n")
    (d,) = [d for d in diags(t) if "nothing reads them" in d.message]
    assert "recorded case(s) IR" in d.message
    t2 = t + f'data D2 {{\n  file "{tmp_path / "rec.csv"}"\n  case IR -> ER30\n}}\n'
    assert not [d for d in diags(t2) if "nothing reads them" in d.message]


def test_a_sensitivity_study_with_two_protocols_warns_the_second_is_never_run():
    """The runner reads every response from the first protocol: the second was silently not run."""
    t = sub("  protocol ER30\n  vary", "  protocols ER30, ER30b\n  vary").replace(
        "study sens {", "protocol ER30b {\n  phase p {\n    fix tibia\n    hold 1 s\n  }\n}\nstudy sens {")
    at_new(t, "protocols ER30", "ER30b\n", "sensitivity study 'sens' reads its responses from its first protocol, "
               "'ER30'; protocol 'ER30b' is never run", severity="warning", hint="a second study block")
    assert errors(t) == []


def test_an_export_warning_from_the_ir_audit_says_warning_once(capsys, tmp_path, tiny_spec_files):
    """It printed 'anklec: warning: FILE:LINE:COL: warning: protocol turn ...'."""
    from anklelang.cli import main

    spec = tiny_spec_files(tmp_path, extra="protocol turn {\n  phase p {\n    fix tibia\n    free talus\n    steps 1\n"
                                           "  }\n  phase twist {\n    rotate talus about (0, 0, 1) angle 5 deg rate 10 "
                                           "deg/s frame body\n    steps 2\n  }\n}\n")
    assert main(["export", str(spec), "--protocol", "turn", "-o", str(tmp_path / "d.k")]) == 0
    (line,) = [x for x in capsys.readouterr().err.splitlines() if "`frame` ('body')" in x]
    assert line.startswith(f"{spec}:") and line.count("warning:") == 1


@pytest.mark.parametrize("row,message", [
    ("pull,0,talsu,dz,1.0,0.1,,,mm", "rec.csv:2:8: unknown bone 'talsu' in column 'bone' (dz of case pull); did you mean "
     "'talus'?"),
    ("pull,0,tibia,dz,1.0,0.1,,,mm", "rec.csv:2:8: tibia dz of case pull: 'tibia' is the ground bone"),
])
def test_diagnose_data_naming_a_bone_the_spec_lacks_fails_before_any_simulation(capsys, tmp_path, monkeypatch,
                                                                                tiny_spec_files, row, message):
    """The diagnosis ran and reported 'nan % of the misfit is talsu dz', RMS None -> None (exit 0)."""
    import anklelang.diagnose.pipeline as pipeline
    from anklelang.cli import main

    monkeypatch.setattr(pipeline, "_diagnose", lambda *a, **k: pytest.fail("diagnosed a row of no bone"))
    spec = tiny_spec_files(tmp_path, extra="")
    (tmp_path / "rec.csv").write_text(HEADER + row + "\n")
    rc = main(["diagnose", str(spec), "--data", str(tmp_path / "rec.csv"), "-o", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert rc == 1 and message in err and "Traceback" not in err


@pytest.mark.parametrize("old,new,needle,message", [
    ("stiffness 20 N/mm\n  source", "stiffness 20 N/m\n  source", "20 N/m",
     "fiber stiffness 0.02 N/mm is implausibly small (below 0.1 N/mm)"),
    ("bone_density 1.9e-6 kg/mm^3", "bone_density 1.9e-6 kg/m^3", "1.9e-6",
     "bone_density 1.9e-06 kg/m^3 is implausibly small (below 100 kg/m^3)"),
])
def test_unit_slips_by_a_thousand_downwards_are_named(old, new, needle, message):
    """Only the upward slips warned: 'stiffness 20 N/m' made every fiber 1000 x softer without a word."""
    d = at_new(sub(old, new), new, needle, message, severity="warning")
    assert "check the value and its unit" in d.hint


SITE_END = "  width 15 mm\n  along (0, 0, 1)\n}\n\nsite ATiF_fib"


def test_a_site_along2_parallel_to_along_is_an_error_at_along2():
    """It surfaced while spreading the fibers, at the ligament's 'origin' line."""
    t = sub(SITE_END, "  width 15 mm\n  along (0, 0, 1)\n  width2 3 mm\n  along2 (0, 0, -2)\n}\n\nsite ATiF_fib")
    d = at_new(t, "along2", "(0, 0, -2)", "site 'ATiF_tib': along2 is parallel to along", hint="across along")
    assert [x.message for x in errors(t)] == [d.message]


def test_a_zero_along_is_one_error_not_also_a_missing_along():
    (d,) = diags(sub(SITE_END, "  width 15 mm\n  along (0, 0, 0)\n}\n\nsite ATiF_fib"))
    assert d.message == "'along' direction has zero length"  # was + "site 'ATiF_tib' has a width but no 'along'"


def test_responses_of_an_evaluation_study_are_warned_ignored(tmp_path):
    """An evaluation (or a fit) compares every recorded row: its 'responses' line did nothing, silently."""
    t = _eval_spec(tmp_path, "study ev {\n  kind evaluation\n  data D\n  protocols ER30\n  responses talus.pitch\n}\n")
    at_new(t, "study ev", "talus.pitch", "study 'ev' is an evaluation study: 'responses' is read by sensitivity "
           "studies only", severity="warning", hint="drop the line")
    assert errors(t) == []


@pytest.mark.parametrize("old,needle,message", [
    ("  fibers 8 design [4, 16]\n", "ATiF {", "ligament 'ATiF' has no 'fibers' line: it is modelled as one fiber"),
    ("  fibers 10 design [5, 20]\n", "IOM {", "iom 'IOM' has no 'fibers' line: it is modelled as one fiber"),
])
def test_a_bundle_without_a_fiber_count_warns_it_is_one_fiber(old, needle, message):
    t = sub(old, "").replace("ligament.ATiF.fibers, ", "")
    at_new(t, "", needle, message, severity="warning", hint="fibers 10")
    assert errors(t) == []

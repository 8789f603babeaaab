"""Every class of user error: a clean diagnostic at the exact line:col, all collected, GCC-style."""
from pathlib import Path

import numpy as np
import pytest
import trimesh

from anklelang.compiler import check_file, check_text, compile_text
from anklelang.errors import Diagnostic, SpecError
from anklelang.units import LENGTH, UnitError, parse_unit, to_ir

FIX = Path(__file__).resolve().parent / "fixtures"
MINI = (FIX / "mini.ankle").read_text()
HERE = str(FIX / "case.ankle")  # relative mesh paths in MINI resolve from tests/fixtures


def pos(text: str, needle: str, nth: int = 0, shift: int = 0) -> tuple[int, int]:
    """1-based (line, col) of the nth occurrence of needle (+shift characters)."""
    i = -1
    for _ in range(nth + 1):
        i = text.index(needle, i + 1)
    i += shift
    line = text.count("\n", 0, i) + 1
    col = i - (text.rfind("\n", 0, i) + 1) + 1
    return line, col


def diags(text: str, geometry: bool = False, path: str = HERE) -> list[Diagnostic]:
    model, ds = check_text(text, path, geometry=geometry)
    return ds


def errors(text: str, **kw) -> list[Diagnostic]:
    return [d for d in diags(text, **kw) if d.is_error]


def assert_error_at(text, needle, message, nth=0, shift=0, hint=None, geometry=False, severity="error"):
    line, col = pos(text, needle, nth, shift)
    found = [d for d in diags(text, geometry=geometry) if d.severity == severity]
    hits = [d for d in found if message in d.message]
    assert hits, f"no {severity} containing {message!r}; got {[d.message for d in found]}"
    d = hits[0]
    assert (d.line, d.col) == (line, col), (d.message, d.line, d.col, (line, col))
    if hint is not None:
        assert hint in d.hint
    return d


def sub(old: str, new: str, text: str = MINI) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def test_mini_fixture_is_clean():
    assert errors(MINI, geometry=True) == []


# ---- units ---------------------------------------------------------------------------------
def test_unit_conversion_and_dimensions():
    assert to_ir(1000, "kg/m^3", (-3, 1, 0, 0)) == pytest.approx(1e-9)
    assert to_ir(1, "g/cm^3", (-3, 1, 0, 0)) == pytest.approx(1e-9)
    assert to_ir(2, "kN", (1, 1, -2, 0)) == 2000
    assert to_ir(1, "Nm", (2, 1, -2, 0)) == 1000 and to_ir(5, "N*mm", (2, 1, -2, 0)) == 5
    assert to_ir(180, "deg", (0, 0, 0, 1)) == pytest.approx(np.pi)
    assert to_ir(20, "N/m", (0, 1, -2, 0)) == pytest.approx(0.02)
    assert to_ir(1, "kPa", (-1, 1, -2, 0)) == pytest.approx(1e-3)
    assert to_ir(2, "cm", LENGTH) == 20 and to_ir(5, "ms", (0, 0, 1, 0)) == pytest.approx(5e-3)
    with pytest.raises(UnitError, match="expected a length.*got 'N' \\(force\\)"):
        to_ir(15, "N", LENGTH)
    with pytest.raises(UnitError, match="unknown unit"):
        parse_unit("furlong")


def test_width_with_force_unit_names_expected_and_given():
    t = sub("width 15 mm", "width 15 N")
    d = assert_error_at(t, "N\n", "expected a length")
    assert "got 'N' (force)" in d.message


def test_missing_unit():
    t = sub("toe 1.3 mm design", "toe 1.3 design")
    assert_error_at(t, "1.3 design", "missing unit: expected a length")


def test_unknown_unit_and_wrong_dimension_in_vector():
    t = sub("offset (0, 0, 1.15) mm", "offset (0, 0, 1.15) deg")
    assert_error_at(t, "1.15) deg", "expected a length", shift=6)
    t = sub("at (-80.0, -72.0, 68.0) mm", "at (-80.0, -72.0, 68.0) furlong")
    assert_error_at(t, "furlong", "unknown unit 'furlong'")


# ---- syntax ----------------------------------------------------------------------------------
def test_syntax_error_location_and_render():
    t = sub("  width 15 mm\n  along (0, 0, 1)\n}", "  width 15 mm\n  along (0, 0, 1\n}")
    ds = diags(t)
    assert len(ds) == 1 and "unexpected '}'" in ds[0].message
    line = t[: t.index("along (0, 0, 1\n")].count("\n") + 2
    assert (ds[0].line, ds[0].col) == (line, 1)


def test_render_has_source_line_caret_and_hint():
    t = sub("origin ATiF_tib", "origin ATiF_tb")
    with pytest.raises(SpecError) as ei:
        compile_text(t, HERE)
    out = ei.value.render()
    line, col = pos(t, "ATiF_tb")
    lines = out.splitlines()
    assert lines[0] == f"{HERE}:{line}:{col}: error: unknown site 'ATiF_tb'"
    assert lines[1] == "  origin ATiF_tb"
    assert lines[2] == " " * (col - 1) + "^"
    assert lines[3] == "  hint: did you mean 'ATiF_tib'?"
    assert lines[-1] == "1 error"


def test_warning_renders_with_warning_word():
    d = Diagnostic("warning", "mesh is open", "x.ankle", 3, 5, "")
    assert d.render({"x.ankle": ["a", "b", "bone talus {"]}).splitlines() == [
        "x.ankle:3:5: warning: mesh is open", "bone talus {", "    ^"]


# ---- names -------------------------------------------------------------------------------------
def test_unknown_bone_did_you_mean():
    t = sub("  bone tibia\n  at (-80.0", "  bone tibai\n  at (-80.0")
    assert_error_at(t, "tibai", "unknown bone 'tibai'", hint="did you mean 'tibia'?")


def test_duplicate_block_and_attribute():
    t = MINI + "\nsite ATiF_tib {\n  bone tibia\n  at (0, 0, 0) mm\n}\n"
    assert_error_at(t, "ATiF_tib", "duplicate site 'ATiF_tib'", nth=2)
    t = sub("  toe 1.3 mm design [0 mm, 8.3 mm]\n", "  toe 1.3 mm design [0 mm, 8.3 mm]\n  toe 2 mm\n")
    assert_error_at(t, "toe 2 mm", "duplicate attribute 'toe'")


def test_unknown_attribute_and_block_kind():
    t = sub("stiffness 20 N/mm\n  source", "stifness 20 N/mm\n  source")
    assert_error_at(t, "stifness", "unknown attribute 'stifness'", hint="did you mean 'stiffness'?")
    t = MINI + "\nligamnet X {\n}\n"
    assert_error_at(t, "ligamnet", "unknown block kind 'ligamnet'", hint="did you mean 'ligament'?")


def test_unknown_keyword_value():
    t = sub("side right", "side rihgt")
    assert_error_at(t, "rihgt", "expects one of right, left", hint="did you mean 'right'?")


# ---- values outside physical meaning -------------------------------------------------------------
@pytest.mark.parametrize("old,new,needle,message", [
    ("toe 1.3 mm design [0 mm, 8.3 mm]", "toe -1.3 mm", "-1.3", "toe length must be >= 0"),
    ("fibers 8 design [4, 16]", "fibers 0", "0\n", "fiber count must be a positive integer"),
    ("fibers 8 design [4, 16]", "fibers -3", "-3", "fiber count must be a positive integer"),
    ("fibers 8 design [4, 16]", "fibers 7.5", "7.5", "must be an integer"),
    ("toe 1.3 mm design [0 mm, 8.3 mm]", "toe 1.3 mm design [8 mm, 2 mm]", "[8 mm", "lower bound 8 must be less"),
    ("toe 1.3 mm design [0 mm, 8.3 mm]", "toe 1.3 mm design [2 mm, 8 mm]", "1.3 mm", "outside its design bounds"),
    ("bone_density 1.9e-6 kg/mm^3", "bone_density 0 kg/mm^3", "0 kg", "bone density must be > 0"),
    ("friction 0.05\n  bone", "friction -0.05\n  bone", "-0.05", "friction must be >= 0"),
    ("steps 60", "steps 0", "0\n", "steps must be >= 1"),
])
def test_value_ranges(old, new, needle, message):
    t = sub(old, new)
    assert_error_at(t, needle, message, nth=0 if needle not in t[: t.index(new)] else t[: t.index(new)].count(needle))


def test_skewness_must_be_positive():
    t = MINI + ('\niom M {\n  tibia tibia\n  fibula fibula\n  distal_tibia (0, 0, 0) mm\n  distal_fibula (0, 0, 0) mm\n'
                '  proximal (0, 0, 1)\n  skewness 0\n}\n')
    assert_error_at(t, "0\n}", "skewness must be > 0")


def test_zero_length_directions():
    t = sub("along (0, 0, 1)", "along (0, 0, 0)")
    assert_error_at(t, "(0, 0, 0)", "direction has zero length")
    t = sub("about (0, 0, 1)", "about (0, 0, 0.0)")
    assert_error_at(t, "(0, 0, 0.0)", "direction has zero length")


# ---- protocols ------------------------------------------------------------------------------------
def test_protocol_without_fixed_bone():
    t = sub("    fix tibia\n", "")
    assert_error_at(t, "ER30", "protocol 'ER30' has no fixed bone")


def test_dof_free_and_prescribed_in_one_phase():
    t = sub("    prescribe calcaneus rz\n", "    prescribe calcaneus rz\n    free calcaneus rz\n")
    assert_error_at(t, "free calcaneus rz", "calcaneus rz is both prescribed and free in phase 'rotate'")


def test_rotation_dof_fixed():
    t = sub("    prescribe calcaneus rz\n", "    fix calcaneus rz\n")
    assert_error_at(t, "fix calcaneus rz", "needs rz prescribed, but rz is fixed")


def test_unknown_dof():
    t = sub("free calcaneus tx ty tz", "free calcaneus tx ty tzz")
    assert_error_at(t, "tzz", "unknown degree of freedom 'tzz'", hint="did you mean 'tz'?")


def test_unknown_landmark():
    t = sub("landmark talus.centroid", "landmark talus.centriod")
    assert_error_at(t, "talus.centriod", "unknown landmark 'centriod'", hint="did you mean 'centroid'?")


# ---- files and includes ------------------------------------------------------------------------------
def test_missing_mesh_file():
    t = sub('"../../meshes/talus.stl"', '"../../meshes/taluss.stl"')
    assert_error_at(t, '"../../meshes/taluss.stl"', "mesh file not found")


def test_unreadable_mesh_is_an_error(tmp_path):
    bad = tmp_path / "junk.stl"
    bad.write_text("this is not an STL file")
    t = sub('"../../meshes/talus.stl"', f'"{bad}"')
    assert_error_at(t, f'"{bad}"', "cannot load mesh", geometry=True)


def test_open_mesh_is_a_warning(tmp_path):
    m = trimesh.load(FIX.parents[1] / "meshes" / "talus.stl")
    open_mesh = trimesh.Trimesh(m.vertices, m.faces[:-20], process=False)
    p = tmp_path / "open_talus.stl"
    open_mesh.export(p)
    t = sub('"../../meshes/talus.stl"', f'"{p}"')
    d = assert_error_at(t, f'"{p}"', "not watertight", geometry=True, severity="warning")
    assert d.severity == "warning"


def test_include_missing_and_cycle(tmp_path):
    a, b = tmp_path / "a.ankle", tmp_path / "b.ankle"
    a.write_text('include "b.ankle"\ninclude "nothere.ankle"\n')
    b.write_text('include "a.ankle"\n')
    model, ds = check_file(a, geometry=False)
    msgs = {(d.file, d.line, d.col, d.message.split(":")[0]) for d in ds}
    assert (str(a), 2, 9, "included file not found") in msgs
    assert (str(b), 1, 9, "include cycle") in msgs


def test_include_brings_blocks(tmp_path):
    inc = tmp_path / "bones.ankle"
    head, rest = MINI.split("site ATiF_tib", 1)
    inc.write_text(head.replace("../../meshes", str(FIX.parents[1] / "meshes")))
    main = tmp_path / "main.ankle"
    main.write_text('include "bones.ankle"\nsite ATiF_tib' + rest)
    model, ds = check_file(main)
    assert [d for d in ds if d.is_error] == []
    assert [b.name for b in model.bones] == ["tibia", "fibula", "talus", "calcaneus"]


def test_data_file_and_protocol_names(tmp_path):
    csv = tmp_path / "d.csv"
    csv.write_text("case,input_angle_deg,bone,quantity,value,sd\n")
    t = MINI + f'\ndata D {{\n  file "{csv}"\n  case ER -> ER30\n  case IR -> IR25\n}}\n'
    assert_error_at(t, "IR25", "unknown protocol 'IR25'")
    t = MINI + '\ndata D {\n  file "nothere.csv"\n  case ER -> ER30\n}\n'
    assert_error_at(t, '"nothere.csv"', "data file not found")


# ---- geometry-dependent checks -----------------------------------------------------------------------
def test_site_far_from_surface():
    t = sub("at (-80.0, -72.0, 68.0) mm", "at (-80.0, -82.0, 68.0) mm")
    d = assert_error_at(t, "(-80.0, -82.0", "from the surface of bone 'tibia' (tolerance 3 mm)", geometry=True)
    t2 = sub("defaults {\n", "defaults {\n  site_tolerance 20 mm\n", t)
    assert not [x for x in errors(t2, geometry=True) if "from the surface" in x.message]
    del d


def test_toe_longer_than_fibers():
    t = sub("toe 1.3 mm design [0 mm, 8.3 mm]", "toe 40 mm design [0 mm, 50 mm]")
    assert_error_at(t, "40 mm", "toe 40 mm is not shorter than its shortest fiber", geometry=True)


# ---- studies ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("path,message", [
    ("ligament.ATiF.group", "is not numeric"),
    ("ligament.ATIF.toe", "unknown ligament 'ATIF'"),
    ("ligament.ATiF.toes", "ligament has no field 'toes'"),
    ("iom.NOPE.fibers", "unknown iom 'NOPE'"),
    ("iom.IOM.tibia", "is not numeric"),
    ("contact.nope.friction", "unknown contact 'nope'"),
    ("cartilage.talar_dome.thickness", "unknown cartilage 'talar_dome'"),
    ("protocol.ER30.preload.forse", "must be protocol.NAME.PHASE.force"),
    ("all ligaments.group", "is not numeric"),
    ("ligament.ATiF.stiffness", "has no design range"),
])
def test_study_variable_paths(path, message):
    t = sub("vary all ligaments.toe, ", f"vary {path}, ")
    assert_error_at(t, path, message)


def test_unknown_response():
    t = sub("responses talus.yaw", "responses talus.yawn")
    assert_error_at(t, "talus.yawn", "unknown response quantity 'yawn'", hint="did you mean 'yaw'?")


def test_many_errors_are_all_reported():
    t = sub("side right", "side rihgt")
    t = sub("width 15 mm", "width 15 N", t)
    t = sub("origin ATiF_tib", "origin nowhere", t)
    t = sub("    fix tibia\n", "", t)
    msgs = [d.message for d in errors(t)]
    assert len(msgs) >= 4
    assert any("rihgt" in m for m in msgs) and any("got 'N'" in m for m in msgs)
    assert any("nowhere" in m for m in msgs) and any("no fixed bone" in m for m in msgs)


def test_cli_exit_codes(tmp_path, capsys):
    from anklelang.cli import main

    good = FIX / "mini.ankle"
    assert main(["check", "--no-gaps", str(good)]) == 0
    bad = tmp_path / "bad.ankle"
    bad.write_text(sub('"../../meshes/', f'"{FIX.parents[1]}/meshes/', MINI).replace("side right", "side up"))
    assert main(["check", str(bad)]) == 1
    err = capsys.readouterr().err
    line, col = pos(bad.read_text(), "up\n")
    assert f"{bad}:{line}:{col}: error: 'side' expects one of right, left; got 'up'" in err
    assert main(["compile", str(bad)]) == 1


def test_check_prints_the_joint_gap_table(capsys):
    from anklelang.cli import main

    assert main(["check", str(FIX / "mini_cartilage.ankle")]) == 0
    out = capsys.readouterr().out
    assert "ok (4 bones, 1 ligaments, 1 IOM, 2 cartilage layers, 1 contacts" in out
    row = next(l for l in out.splitlines() if l.startswith("talocrural"))
    assert "talus-tibia" in row and "tibial_plafond, talar_dome" in row
    before, after = [float(x) for x in row.split()[2:5:2]]
    assert -0.5 < before < 1.0 and after < before


def test_degenerate_meshes_give_diagnostics_not_tracebacks(tmp_path):
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).export(tmp_path / "flat.stl")
    trimesh.creation.box((10, 10, 10)).export(tmp_path / "box.stl")
    tibia = FIX.parents[1] / "meshes" / "tibia.stl"
    for talus in ("flat.stl", "box.stl"):
        spec = tmp_path / "deg.ankle"
        spec.write_text(
            f'bone tibia {{ mesh "{tibia}"; frame tibia; ground }}\n'
            f'bone talus {{ mesh "{talus}"; frame centroid; landmark plafond auto }}\n'
            'site a { bone tibia; at (-80.0, -72.0, 68.0) mm; width 2 mm; along (1, 0, 0) }\n'
            'site b { bone talus; at (0, 0, 0.5) mm; width 2 mm; along (1, 0, 0) }\n'
            'ligament L { origin a; insertion b; fibers 3 }\n'
            'protocol P { phase p { fix tibia; hold 1 s } }\n')
        model, ds = check_file(spec)
        assert model is None and any(d.is_error and d.line in (2, 4) for d in ds)
        for d in ds:
            d.render()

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
    """Where no contact needs the bone closed (the mini spec's fibula); test_bad_input_audit_8: where one does."""
    m = trimesh.load(FIX.parents[1] / "meshes" / "fibula.stl")
    open_mesh = trimesh.Trimesh(m.vertices, m.faces[:-20], process=False)
    p = tmp_path / "open_fibula.stl"
    open_mesh.export(p)
    t = sub('"../../meshes/fibula.stl"', f'"{p}"')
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
    csv.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n")
    t = MINI + f'\ndata D {{\n  file "{csv}"\n  case ER -> ER30\n  case IR -> IR25\n}}\n'
    assert_error_at(t, "IR25", "unknown protocol 'IR25'")
    assert [d.message for d in errors(t)] == ["unknown protocol 'IR25'"]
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


def _without_iom(text: str) -> str:
    """MINI without its iom block (and the study path that varies it)."""
    text = text[:text.index("iom IOM {")] + text[text.index("contact talocrural {"):]
    return sub("iom.skewness, ", "", text)


def test_lateral_malleolus_auto_only_on_the_fibula_the_iom_names():
    t = sub("bone talus {\n  mesh \"../../meshes/talus.stl\"\n  frame centroid\n",
            "bone talus {\n  mesh \"../../meshes/talus.stl\"\n  frame centroid\n  landmark lateral_malleolus auto\n")
    d = assert_error_at(t, "lateral_malleolus auto", "bone 'talus': 'lateral_malleolus' is a landmark of the fibula",
                        nth=1, hint="put `landmark lateral_malleolus auto` on bone 'fibula'")
    assert "iom 'IOM'" in d.message
    # the fibula itself (named by the iom) is fine, and so is a given point on another bone
    assert errors(sub("  frame centroid\n}\n\nbone calcaneus",
                      "  frame centroid\n  landmark lateral_malleolus (-90, -60, 60) mm\n}\n\nbone calcaneus"),
                  geometry=True) == []


def test_lateral_malleolus_auto_without_an_iom_needs_a_fibula_shaped_bone():
    t = _without_iom(MINI)
    assert errors(t, geometry=True) == []  # the real fibula: long, thin, lateral of the tibia
    bad = sub("bone calcaneus {\n  mesh \"../../meshes/calcaneus.stl\"\n  frame centroid\n",
              "bone calcaneus {\n  mesh \"../../meshes/calcaneus.stl\"\n  frame centroid\n"
              "  landmark lateral_malleolus_apex auto\n", t)
    d = assert_error_at(bad, "lateral_malleolus_apex auto", "bone 'calcaneus': 'lateral_malleolus_apex' is a landmark "
                        "of the fibula, and 'calcaneus' does not look like one", geometry=True,
                        hint="landmark lateral_malleolus_apex (x, y, z) mm")
    assert "times as long as wide" in d.message
    bad = sub("  frame centroid\n}\n\nbone calcaneus",
              "  frame centroid\n  landmark lateral_malleolus auto\n}\n\nbone calcaneus", t)
    d = assert_error_at(bad, "lateral_malleolus auto", "'talus' does not look like one", nth=1, geometry=True)
    assert "lateral (-Y)" in d.message


@pytest.mark.parametrize("old,new,needle,message", [
    ("136.1 N", "20 kN", "20 kN", "load 20000 N is implausibly large (above 10000 N)"),
    ("rate 10 deg/s", "rate 100 rad/s", "100 rad/s", "rotation rate 5729.58 deg/s is implausibly large (above 2000"),
    ("friction 0.05", "friction 3", "3\n", "friction 3 is implausibly large (above 2)"),
    ("between talus, tibia", "between talus, tibia\n  friction 2.5", "2.5", "friction 2.5 is implausibly large"),
    ("stiffness 20 N/mm\n  source", "stiffness 2 kN/mm\n  source", "2 kN/mm",
     "fiber stiffness 2000 N/mm is implausibly large (above 1000 N/mm)"),
    ("fiber_stiffness 20 N/mm", "fiber_stiffness 1500 N/mm", "1500", "fiber_stiffness 1500 N/mm is implausibly large"),
    ("  toe 0 mm\n", "  toe 0 mm\n  stiffness 5000 N/mm\n", "5000", "fiber stiffness 5000 N/mm is implausibly"),
    ("steps 60", "steps 20000", "20000", "steps 20000 is implausibly large (above 10000)"),
])
def test_absurd_magnitudes_are_warnings_naming_value_and_range(old, new, needle, message):
    t = sub(old, new)
    d = at_new(t, new, needle, message, geometry=True, severity="warning")
    assert "check the value and its unit" in d.hint and " to " in d.hint  # the plausible range
    model, ds = check_text(t, HERE)
    assert model is not None and not [x for x in ds if x.is_error]  # a warning never stops compilation
    compile_text(t, HERE)


def test_plausible_magnitudes_at_the_limits_do_not_warn():
    t = sub("136.1 N", "10 kN", sub("steps 60", "steps 10000", sub("rate 10 deg/s", "rate 2000 deg/s")))
    assert [d for d in diags(t) if "implausibly" in d.message] == []
    # the fixture's one warning: its wide ATiF sites (15 mm) send 3 of 8 straight fibers 2.3 mm through the talus
    # (test_bad_input_audit_8: the through-bone check); nothing about magnitudes
    warned = [d.message for d in diags(MINI, geometry=True) if d.severity == "warning"]
    assert [m for m in warned if "inside bone 'talus'" not in m] == [] and len(warned) == 1, warned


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
    assert "ok (4 bones, 1 ligaments, 1 IOM, 2 cartilage layers, 2 contacts" in out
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


# ---- adversarial hardening: malformed specs give a located diagnostic, never a traceback -----------
def at_new(text: str, new: str, needle: str, message: str, shift: int = 0, geometry: bool = False,
           severity: str = "error", hint: str | None = None, path: str = HERE) -> Diagnostic:
    """The diagnostic containing `message` is at `needle`, searched from where `new` was put in."""
    start = text.index(new) if new else 0
    i = text.index(needle, start) + shift
    line, col = text.count("\n", 0, i) + 1, i - (text.rfind("\n", 0, i) + 1) + 1
    found = [d for d in diags(text, geometry=geometry, path=path) if d.severity == severity]
    hits = [d for d in found if message in d.message]
    assert hits, f"no {severity} containing {message!r}; got {[d.message for d in found]}"
    assert (hits[0].line, hits[0].col) == (line, col), (hits[0].message, hits[0].line, hits[0].col, (line, col))
    if hint is not None:
        assert hint in hits[0].hint, hits[0].hint
    return hits[0]


TALUS = 'bone talus {\n  mesh "../../meshes/talus.stl"\n  frame centroid\n'
CONTACT = "contact talocrural {\n  between talus, tibia\n}"
ALL_VARY = "vary all ligaments.toe, ligament.ATiF.fibers, iom.skewness, contact.talocrural.friction [0, 0.2]"
MAT = "material soft {\n  kind cartilage\n  strain [0, 0.1, 0.2]\n  stress [0, 0.15, 0.7] MPa\n}\n"
LAYER = "cartilage {name} {{\n  bone talus\n  facing tibia\n  material soft\n}}\n"


@pytest.mark.parametrize("old,new,needle,message,shift,hint", [
    # units: a power that overflows, deg vs rad, a rate without /s
    ("width 15 mm", "width 15 m^400", "m^400", "is out of range", 0, None),
    ("angle 30 deg", "angle 30 rad", "30 rad", "more than half a turn", 0, "did you mean 'deg'?"),
    ("angle 30 deg", "angle 400 deg", "400", "more than half a turn", 0, None),
    ("angle 30 deg", "angle 0 deg", "0 deg", "rotation angle is 0", 0, "hold"),
    ("rate 10 deg/s", "rate 10 deg", "deg", "expected an angular velocity", 0, None),
    ("skewness 1.1 design [1, 1.2]", "skewness 1.1 mm", "mm", "expected a plain number (no unit)", 0, None),
    # design bounds a study would sample must be valid values themselves
    ("skewness 1.1 design [1, 1.2]", "skewness 1.1 design [0, 1.2]", "1.1", "lower bound of skewness must be > 0",
     0, None),
    ("stiffness 20 N/mm\n  source", "stiffness 20 N/mm design [0 N/mm, 40 N/mm]\n  source", "20 N/mm",
     "lower bound of fiber stiffness must be > 0", 0, None),
    ("fibers 8 design [4, 16]", "fibers 8 design [4, 1000000]", "8 design", "is too large (at most 10000)", 0, None),
    ("fibers 10 design [5, 20]", "fibers 20000", "20000", "is too large", 0, None),
    # study options the runners read as integers / keywords
    ("samples 20", "samples 0", "0", "option 'samples' must be an integer >= 1", 0, None),
    ("samples 20", "samples 2.5", "2.5", "option 'samples' must be an integer >= 1", 0, None),
    ("samples 20", "samples many", "many", "option 'samples' must be an integer >= 1", 0, None),
    ("seed 1", "seed -1", "-1", "option 'seed' must be an integer >= 0", 0, None),
    ("seed 1", "seed 1\n  method gaa", "gaa", "option 'method' expects one of ga, lm, both", 0, "did you mean 'ga'?"),
    ("vary all ligaments.toe,", "vary all ligaments.toe relative [-0.1, 0.2],", "[-0.1", "'relative' lower bound",
     0, None),
    (ALL_VARY, "vary", "vary", "'vary' needs parameter paths", 0, None),
    ("responses talus.yaw", "responses talus", "talus", "response 'talus' needs a quantity", 0, "talus.yaw"),
    # parts of one statement given twice (the second would silently win)
    ("direction (0, 0, -1)", "direction (0, 0, -1) direction (1, 0, 0)", "direction (1", "'direction' is given twice",
     0, None),
    ("angle 30 deg", "angle 30 deg angle 40 deg", "angle 40", "'angle' is given twice", 0, None),
    # contradictory protocol timing; the ground bone as the driven bone
    ("    steps 60\n", "    steps 60\n    duration 1 s\n", "1 s", "duration 1 s contradicts the rotation", 0,
     "drop 'duration'"),
    ("protocol ER30 {\n", "protocol ER30 {\n  driven tibia\n", "tibia", "the driven bone 'tibia' is the ground bone",
     0, None),
    # the same pair twice, a bone joined to itself, automatic landmarks on the wrong bone
    (CONTACT, CONTACT + "\ncontact tc2 {\n  between tibia, talus\n}", "tibia, talus",
     "contact 'tc2' is between the same bones as contact 'talocrural'", 0, None),
    ("  fibula fibula\n  distal_tibia", "  fibula tibia\n  distal_tibia", "tibia", "iom 'IOM' joins bone 'tibia' to itself",
     0, None),
    (TALUS, TALUS + "  landmark plafond auto\n", "plafond auto", "'plafond' is a landmark of the tibia", 0,
     "landmark plafond (x, y, z) mm"),
    (TALUS, TALUS + "  landmark medial_malleolus_apex auto\n", "medial_malleolus_apex auto",
     "is a landmark of the tibia", 0, None),
    ("  landmark plafond auto\n", "  landmark plafond auto\n  landmark lateral_malleolus auto\n",
     "lateral_malleolus auto", "'lateral_malleolus' is a landmark of the fibula", 0, None),
    (CONTACT, MAT + LAYER.format(name="c1") + LAYER.format(name="c2") + CONTACT, "c2",
     "cartilage 'c2' is a second layer on 'talus' facing 'tibia'", 0, None),
    # empty paths and directories where a file belongs
    ('"../../meshes/talus.stl"', '""', '""', "'mesh' needs a file path, got an empty string", 0, None),
    ('"../../meshes/talus.stl"', '"../../meshes"', '"../../meshes"', "mesh path is a directory", 0, None),
    # statements in the wrong place
    (CONTACT, CONTACT + "\nmodel other\n", "model other", "unexpected attribute 'model' at top level", 0,
     "'model' is a block: model NAME { ... }"),
    (CONTACT, CONTACT + '\ninclude "x.ankle" {\n}\n', "include", "unknown block kind 'include'", 0,
     "is a statement, not a block"),
])
def test_malformed_values_and_structure(old, new, needle, message, shift, hint):
    at_new(sub(old, new), new, needle, message, shift=shift, hint=hint)


def test_study_without_protocol_and_no_cascade_from_a_bad_vary():
    t = sub("  protocol ER30\n", "")
    at_new(t, "", "sens {", "sensitivity study 'sens' needs 'protocol'")
    t = sub("vary all ligaments.toe,", "vary all ligaments.toe relative [-0.1, 0.2],")
    assert not [d for d in errors(t) if "needs 'vary'" in d.message]  # the vary line is written, just wrong


@pytest.mark.parametrize("old,new,needle,message,severity", [
    ("contact.talocrural.friction [0, 0.2]", "contact.talocrural.friction [-0.1, 0.2]", "[-0.1",
     "the lower bound of 'contact.talocrural.friction' must be >= 0", "error"),
    ("contact.talocrural.friction [0, 0.2]", "ligament.ATiF.stiffness [0 N/mm, 40 N/mm]", "[0 N/mm",
     "the lower bound of 'ligament.ATiF.stiffness' must be > 0", "error"),
    ("contact.talocrural.friction [0, 0.2]", "bone.talus.density [-1 kg/mm^3, 1 kg/mm^3]", "[-1",
     "the lower bound of 'bone.talus.density' must be > 0", "error"),
    ("proximal (0, 0, 1)", "proximal (0, 0, -1)", "(0, 0, -1)", "'proximal' does not point up the leg", "error"),
    ("through landmark talus.centroid", "through (1e6, 0, 0) mm", "(1e6", "the rotation centre is", "warning"),
    ("  bone fibula\n  at (-96.0, -58.0, 66.0) mm\n", "  bone fibula\n  at (-85.0, -62.0, 70.0) mm\n  tolerance 20 mm\n",
     "fibula", "site 'ATiF_fib' is on bone 'fibula' but its point is nearer bone 'tibia'", "warning"),
])
def test_malformed_geometry_dependent(old, new, needle, message, severity):
    at_new(sub(old, new), new, needle, message, geometry=True, severity=severity)


# ---- adversarial: syntax, characters, encodings ----------------------------------------------------
@pytest.mark.parametrize("old,new,needle,message,hint,shift", [
    ('title "mini ankle"', 'title "mini ankle', '"mini', "unterminated string", "on the line where it starts", 0),
    ('title "mini ankle"', "title \u201cmini ankle\u201d", "\u201c", "unexpected character '\u201c' (U+201C",
     "straight double quotes", 0),
    ("width 15 mm", "width\u00a015 mm", "\u00a0", "(U+00A0, NO-BREAK SPACE)", "plain space", 0),
    ("width 15 mm", "width 15\u200b mm", "\u200b", "U+200B", "plain space", 0),
    ("bone_density 1.9e-6 kg/mm^3", "bone_density 1.9e-6 kg/mm\u00b3", "\u00b3", "SUPERSCRIPT THREE", "kg/mm^3", 0),
    ("angle 30 deg", "angle 30\u00b0", "\u00b0", "DEGREE SIGN", "30 deg", 0),
    ("width 15 mm", "width 15\x00 mm", "\x00", "U+0000", "control character", 0),
    ('title "mini ankle"', r'title "mini\N ankle"', "\\N", "unknown escape '\\N' in a string", "write file paths", 0),
    ('title "mini ankle"', r'title "mini\u12 ankle"', "\\u", "unknown escape '\\u'", None, 0),
    ('"../../meshes/talus.stl"', r'"..\..\meshes\talus.stl"', "\\.", "unknown escape '\\.'", "with '/'", 0),
    ("design [4, 16]", "design " + "[" * 300 + "]" * 300, "[" * 33, "brackets nested more than 32 deep", None, 32),
    ("}\n\nsite ATiF_fib", "} site ATiF_fib", "site ATiF_fib", "unexpected 'site'", "one statement per line", 0),
    ("contact talocrural {\n  between talus, tibia\n}", "contact talocrural {\n  between talus, tibia\n}\n}",
     "}\n}", "unexpected '}'", "closes no block", 2),
])
def test_malformed_syntax_and_characters(old, new, needle, message, hint, shift):
    t = sub(old, new)
    d = at_new(t, new, needle, message, shift=shift, hint=hint)
    d.render({HERE: t.splitlines()})


def test_unclosed_block_hint_names_its_line():
    t = sub("site ATiF_fib {", "site forgot {\n  bone fibula\n\nsite ATiF_fib {")
    (d,) = diags(t)
    assert d.message == "unexpected end of file"
    line, col = pos(t, "{", t[: t.index("site forgot")].count("{"))
    assert f"the '{{' at line {line}, column {col} (site forgot) is never closed" in d.hint


def test_empty_and_comment_only_specs_are_errors():
    for text in ("", "# nothing here\n", ";;\n", 'model m { title "x" }\n'):
        (d,) = errors(text)
        assert (d.line, d.col, d.message) == (1, 1, "the spec defines no bones")


def test_line_endings_bom_and_tabs_still_compile(tmp_path):
    flat = MINI.replace('"../../meshes/', f'"{FIX.parents[1]}/meshes/')
    want = [b.name for b in compile_text(MINI, HERE).bones]
    variants = {"crlf": flat.replace("\n", "\r\n"), "cr": flat.replace("\n", "\r"), "bom": "\ufeff" + flat,
                "tabs": flat.replace("  ", "\t"), "all": "\ufeff" + flat.replace("  ", "\t").replace("\n", "\r\n")}
    for name, text in variants.items():
        p = tmp_path / f"{name}.ankle"
        p.write_bytes(text.encode())
        model, ds = check_file(p)
        assert model is not None and not [d for d in ds if d.is_error], (name, ds)
        assert [b.name for b in model.bones] == want
    # a lone CR must not hide the spec inside the first comment line (check_text does not translate newlines)
    assert [b.name for b in compile_text(MINI.replace("\n", "\r"), HERE).bones] == want
    # an included file with a BOM, and a diagnostic on a tab-indented line keeps its column
    (tmp_path / "inc.ankle").write_bytes("\ufeff# included\r\n".encode())
    main = tmp_path / "main.ankle"
    main.write_text('include "inc.ankle"\n' + flat.replace("  width 15 mm", "\twidth 15 N", 1))
    model, ds = check_file(main)
    (d,) = [d for d in ds if d.is_error]
    line, col = pos(main.read_text(), "N\n")
    assert (d.file, d.line, d.col) == (str(main), line, col) and "got 'N' (force)" in d.message


@pytest.mark.parametrize("data,message,where", [
    ("caf\u00e9".encode("latin-1"), "cannot read spec file: not UTF-8 text (byte 0xe9)", (1, 4)),
    ("bone x {}\n".encode("utf-16"), "cannot read spec file: UTF-16 text", (0, 0)),
])
def test_spec_file_in_another_encoding(tmp_path, data, message, where):
    p = tmp_path / "enc.ankle"
    p.write_bytes(data)
    model, ds = check_file(p)
    (d,) = ds
    assert model is None and message in d.message and (d.line, d.col) == where and "UTF-8" in d.hint
    d.render()


# ---- adversarial: includes, meshes, recordings -------------------------------------------------------
def test_include_directory_non_ankle_binary_and_empty(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "notes.txt").write_text("bone x {\n}\n")
    (tmp_path / "utf16.ankle").write_bytes("bone x {}\n".encode("utf-16"))
    stl = FIX.parents[1] / "meshes" / "talus.stl"
    lines = ['include "sub"', 'include "notes.txt"', f'include "{stl}"', 'include "utf16.ankle"', 'include ""']
    main = tmp_path / "main.ankle"
    main.write_text("\n".join(lines) + "\n")
    model, ds = check_file(main)
    got = {(d.line, d.col): d.message for d in ds if d.file == str(main)}
    assert got[(1, 9)].startswith("included path is a directory")
    assert got[(2, 9)].startswith("included file is not a .ankle spec")
    assert got[(3, 9)].startswith("included file is not a .ankle spec")
    assert got[(4, 9)].startswith("cannot read included file: UTF-16 text")
    assert got[(5, 9)] == "'include' needs a file path, got an empty string"
    assert all(d.file == str(main) for d in ds)


@pytest.mark.parametrize("name,content,message", [
    ("garbage.obj", "v 1 2\nf 1 2 3\nnonsense\n", "not a readable OBJ mesh"),
    ("mesh.txt", "hello\n", "unsupported mesh format 'txt'"),
    ("noext", "hello\n", "unsupported mesh format '(no extension)'"),
    ("empty.stl", "", "not a triangle mesh (or empty)"),
])
def test_unloadable_mesh_files(tmp_path, name, content, message):
    p = tmp_path / name
    p.write_text(content)
    t = sub('"../../meshes/talus.stl"', f'"{p}"')
    d = at_new(t, f'"{p}"', f'"{p}"', message, geometry=True)
    assert d.message.startswith("bone 'talus': cannot load mesh:")


HEADER = "case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n"


@pytest.mark.parametrize("content,line,col,message", [  # col: where the offending field starts
    ("case,angle,bone,quantity,value\nER,30,talus,yaw,18\n", 1, 1, "header lacks column(s) input_angle_deg"),
    (HEADER + "ER,30,talus,yaw,18,1,,,deg\nER,30,talus,yaw,18,1,,,rad\n", 3, 24, "yaw is measured in deg, not 'rad'"),
    (HEADER + "# a comment\nER,30,talus,yaw,eighteen,1,,,deg\n", 3, 17, "column 'value': 'eighteen' is not a number"),
    (HEADER + "ER,30,talus,yaw,nan,1,,,deg\n", 2, 17, "is not finite"),
    (HEADER + "ER,30,talus\n", 2, 1, "3 fields, the header has 9"),
])
def test_bad_recordings_are_reported_at_the_csv_line(tmp_path, content, line, col, message):
    p = tmp_path / "rec.csv"
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    t = MINI + f'\ndata D {{\n  file "{p}"\n  case ER -> ER30\n}}\n'
    hits = [d for d in errors(t) if message in d.message]
    assert hits and (hits[0].file, hits[0].line, hits[0].col) == (str(p), line, col)
    assert "data 'D'" in hits[0].hint
    assert hits[0].render().startswith(f"{p}:{line}:{col}: error: ")


def test_recordings_edge_cases(tmp_path):
    p = tmp_path / "rec.csv"
    t = MINI + f'\ndata D {{\n  file "{p}"\n  case ER -> ER30\n}}\n'
    p.write_bytes(("\ufeff" + HEADER + "ER,30,talus,yaw,18,1,,,deg\n").replace("\n", "\r\n").encode())
    assert errors(t) == []  # a spreadsheet's BOM and CRLF are fine
    p.write_text("")
    at_new(t, "", f'"{p}"', "empty recordings file")
    p.write_bytes(HEADER.encode() + b"ER,30,talus,yaw,\xff\xfe,1,,,deg\n")  # binary: no CSV line to show
    at_new(t, "", f'"{p}"', "not UTF-8 text (byte 0xff on line 2)")
    t = MINI + f'\ndata D {{\n  file "{tmp_path}"\n  case ER -> ER30\n}}\n'
    at_new(t, "", f'"{tmp_path}"', "data path is a directory")


def test_many_errors_stay_fast():
    t = MINI + "".join(f"bogus{i} x\n" for i in range(5000))
    import time
    t0 = time.perf_counter()
    assert len(errors(t)) == 5000
    assert time.perf_counter() - t0 < 30  # was quadratic: about a minute for 20000


def test_cli_check_on_malformed_files_exits_1_without_traceback(tmp_path, capsys):
    from anklelang.cli import main

    flat = MINI.replace('"../../meshes/', f'"{FIX.parents[1]}/meshes/')
    (tmp_path / "junk.obj").write_text("v 1 2\nf 1 2 3\n")
    cases = {
        "rad.ankle": flat.replace("angle 30 deg", "angle 30 rad"),
        "escape.ankle": flat.replace('title "mini ankle"', r'title "a\N b"'),
        "nest.ankle": flat.replace("design [4, 16]", "design " + "[" * 2000 + "]" * 2000),
        "obj.ankle": flat.replace(f'"{FIX.parents[1]}/meshes/talus.stl"', '"junk.obj"'),
        "unit.ankle": flat.replace("width 15 mm", "width 15 m^999"),
        "empty.ankle": "",
        "latin1.ankle": "caf\u00e9",
    }
    for name, text in cases.items():
        p = tmp_path / name
        p.write_bytes(text.encode("latin-1") if name == "latin1.ankle" else text.encode())
        assert main(["check", "--no-gaps", str(p)]) == 1, name
        err = capsys.readouterr().err
        assert f"{p}:" in err and ": error: " in err, (name, err)
        assert "Traceback" not in err and "internal error" not in err, (name, err)


def test_refused_remove_gives_one_error_not_a_cascade():
    t = MINI + "\nremove site ATiF_tib\nremove bone talus\n"
    msgs = [d.message for d in errors(t)]  # the refused blocks stay: their users raise no "unknown ..."
    assert len(msgs) == 2 and all(m.startswith("cannot remove ") for m in msgs), msgs

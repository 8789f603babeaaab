"""Eighth audit of bad input (session 13): numbers of the shipped spec tree set to 0, negated or 1e9, one at a
time (609 mutations, `check` with geometry), and the command lines of every command.  One finding: a rotate
phase in steps coarser than 5 deg (`steps 1` for a 30 deg turn, or `run --step-deg 1e9`) ran without a word,
and the static driver's answer depends on steps that coarse (refined.ankle's EV11 in one step: the moment
40 % above its 0.5-deg answer; ER30 in one step: 13 % below, a 34 N ligament slack).  Now a warning at the
`steps` line, and from `run --step-deg`.  A second: a wrong value in a line an `override` replaces (`fibers -20`
in common/subtalar.ankle under optimized.ankle's override) passed check; now an error at that line.  A third
(line deletions, 2495 mutations with misspellings): an override phase whose `rotate` line was deleted ran the
protocol without that rotation, check ok; now a warning."""
from __future__ import annotations

import math

import pytest

from anklelang.compiler import compile_text
from anklelang.commands.run import _check_step_count
from anklelang.resolve.protocol_checks import COARSE_STEP_DEG
from test_language_errors import HERE, MINI, at_new, diags, errors, sub

ROTATE_STEPS = "    prescribe calcaneus rz\n    steps 60\n"


def _coarse(ds):
    return [d for d in ds if "depends on steps this coarse" in d.message]


@pytest.mark.parametrize("steps", [1, 2, 5])
def test_a_rotate_phase_in_steps_coarser_than_5_deg_warns_at_its_steps_line(steps):
    t = sub(ROTATE_STEPS, f"    prescribe calcaneus rz\n    steps {steps}\n")
    d = at_new(t, "prescribe calcaneus rz\n    steps", f"steps {steps}", "depends on steps", shift=len("steps "),
               severity="warning", hint=f"'steps {math.ceil(30 / COARSE_STEP_DEG)}'")
    assert f"turns 30 deg in {steps} step" in d.message and f"({30 / steps:.3g} deg a step)" in d.message
    assert errors(t) == []


@pytest.mark.parametrize("steps", [6, 10, 60])
def test_a_rotate_phase_in_steps_of_5_deg_or_finer_says_nothing(steps):
    t = sub(ROTATE_STEPS, f"    prescribe calcaneus rz\n    steps {steps}\n")
    assert _coarse(diags(t)) == []


def test_a_rotate_phase_without_steps_takes_one_a_degree_and_says_nothing():
    assert _coarse(diags(sub(ROTATE_STEPS, "    prescribe calcaneus rz\n"))) == []


@pytest.fixture(scope="module")
def mini_model():
    return compile_text(MINI, HERE)


def _step_warnings(capsys, model, step_deg, driver="static"):
    _check_step_count(model, ["ER30"], step_deg, driver)
    return [l for l in capsys.readouterr().err.splitlines() if "depends on steps coarser" in l]


def test_run_step_deg_coarser_than_5_deg_warns(capsys, mini_model):
    (w,) = _step_warnings(capsys, mini_model, 1e9)
    assert "--step-deg 1e+09 turns phase 'rotate' of protocol 'ER30' (30 deg) in 1 step" in w
    # --step-deg overrides the phase's `steps`: the advice is a smaller --step-deg, not a 'steps' line
    # (review 13: it said "here 'steps 6' or more", which changes nothing in a run with --step-deg)
    assert "use --step-deg 5 or less" in w and "'steps 6'" not in w


@pytest.mark.parametrize("step_deg", [0.5, 3, 5])
def test_run_step_deg_of_5_deg_or_finer_says_nothing(capsys, mini_model, step_deg):
    assert _step_warnings(capsys, mini_model, step_deg) == []


def test_run_step_deg_warning_is_for_the_static_driver_only(capsys, mini_model):
    """The dynamic driver integrates in time: --step-deg only samples its output."""
    assert _step_warnings(capsys, mini_model, 30, driver="dynamic") == []


# ---- a value an override replaces is still read as written ----------------------------------------------
def _layered(tmp_path, base_line: str, override: str):
    base = MINI.replace("  fibers 8 design [4, 16]\n", f"  {base_line}\n", 1)
    assert base != MINI
    (tmp_path / "base.ankle").write_text(base.replace('"../../meshes/', f'"{HERE_MESHES}/'))
    variant = f'include "base.ankle"\noverride ligament ATiF {{\n  {override}\n}}\n'
    path = tmp_path / "variant.ankle"
    path.write_text(variant)
    return path, variant


HERE_MESHES = str(__import__("pathlib").Path(HERE).resolve().parents[2] / "meshes")


def test_a_wrong_value_that_an_override_replaces_is_an_error_at_its_line(tmp_path):
    """Audit: `fibers -20` in common/subtalar.ankle, overridden by optimized.ankle, passed check (the base's
    line is never used, but it is wrong in the file a reader opens, and wrong for every spec that includes
    it without the override)."""
    from anklelang.compiler import check_file
    path, _ = _layered(tmp_path, "fibers -20 design [4, 16]", "fibers 8 design [4, 16]")
    ds = [d for d in check_file(path, geometry=False)[1] if d.is_error]
    assert len(ds) == 1, [d.message for d in ds]
    (d,) = ds
    assert d.file.endswith("base.ankle") and d.line == MINI[:MINI.index("  fibers 8 design")].count("\n") + 1
    assert "(a line the override at variant.ankle:3 replaces)" in d.message


def test_a_valid_value_that_an_override_replaces_says_nothing(tmp_path):
    from anklelang.compiler import check_file
    path, _ = _layered(tmp_path, "fibers 12 design [4, 16]", "fibers 8 design [4, 16]")
    assert [d for d in check_file(path, geometry=False)[1] if d.is_error] == []


# ---- an override phase that drops the phase's rotation or loads ---------------------------------------------
from test_language_overrides import HEAD, HERE as EDIT_HERE  # noqa: E402
from anklelang.compiler import check_text  # noqa: E402


def _edit_diags(text):
    return check_text(text, EDIT_HERE, geometry=False)[1]


def test_an_override_phase_without_the_rotate_line_warns_that_the_rotation_is_gone():
    """Audit: deleting the `rotate` line of a nested override phase (common/mait_jig.ankle's DF20_ER30 dorsiflex)
    ran the protocol without its dorsiflexion, and check said ok: a nested phase replaces the phase whole."""
    text = HEAD + "override protocol ER30 {\n  phase rotate {\n    prescribe calcaneus rz\n    steps 30\n  }\n}\n"
    ws = [d for d in _edit_diags(text) if "no longer happens" in d.message]
    assert len(ws) == 1 and ws[0].severity == "warning", [d.message for d in _edit_diags(text)]
    w = ws[0]
    assert "override of phase 'rotate' of protocol 'ER30' has no 'rotate' line" in w.message
    assert "its rotation (at mini.ankle:" in w.message and "repeat the phase's 'rotate' line" in w.hint
    i = text.index("phase rotate {\n    prescribe") + len("phase ")
    assert (w.line, w.col) == (text.count("\n", 0, i) + 1, i - text.rfind("\n", 0, i))


def test_an_override_phase_that_keeps_its_rotation_or_holds_says_nothing():
    keep = ("override protocol ER30 {\n  phase rotate {\n    rotate calcaneus about (0, 0, 1) through landmark "
            "talus.centroid angle 20 deg rate 10 deg/s frame tibia\n    prescribe calcaneus rz\n    steps 40\n  }\n}\n")
    hold = "override protocol ER30 {\n  phase rotate {\n    hold 1 s\n  }\n}\n"
    for text in (HEAD + keep, HEAD + hold):
        assert not [d for d in _edit_diags(text) if "no longer happen" in d.message]


def test_an_override_preload_phase_without_its_load_warns():
    text = HEAD + "override protocol ER30 {\n  phase preload {\n    fix tibia\n    free calcaneus tx ty tz\n" \
                  "    fix calcaneus rx ry rz\n    steps 5\n  }\n}\n"
    (w,) = [d for d in _edit_diags(text) if "no longer happen" in d.message]
    assert "has no 'load' line" in w.message and "its loads (at mini.ankle:" in w.message


TWO_LOADS = """protocol P {
  phase seat {
    fix tibia
    free calcaneus tx ty tz
    fix calcaneus rx ry rz
    load calcaneus 100 N direction (0, 0, -1)
    steps 2
  }
  phase again {
    load calcaneus LOAD N direction (0, 0, -1)
    steps 2
  }
}
override protocol P {
  phase again {
    steps 3
  }
}
"""


def test_an_override_phase_dropping_a_load_that_only_restates_an_earlier_one_says_nothing():
    """Review 13: a load stays on in later phases, so a phase's load line that restates the load an earlier phase
    put on is not lost with the line; one that changes it is."""
    restated = HEAD + TWO_LOADS.replace("LOAD", "100")
    assert not [d for d in _edit_diags(restated) if "no longer happen" in d.message], _edit_diags(restated)
    changed = HEAD + TWO_LOADS.replace("LOAD", "300")
    assert [d for d in _edit_diags(changed) if "has no 'load' line" in d.message]


def test_run_with_step_deg_drops_checks_coarse_steps_warning(tmp_path):
    """Review 13: with --step-deg the phases' `steps` are not run, so check's warning about them is moot."""
    import io

    from rich.console import Console

    from anklelang.commands.run import _print_spec_warnings

    t = sub(ROTATE_STEPS, "    prescribe calcaneus rz\n    steps 1\n")
    texts = [d.message for d in diags(t) if d.severity == "warning"]
    assert any("depends on steps this coarse" in w for w in texts)
    for step_deg, shown in ((None, True), (0.5, False)):
        out = io.StringIO()
        _print_spec_warnings(Console(file=out, width=200), texts, step_deg)
        assert ("depends on steps this coarse" in out.getvalue()) is shown

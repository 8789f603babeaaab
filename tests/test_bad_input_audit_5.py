"""Sixth audit of bad input (session 11): a site's `along2` without a `width2` was dropped without a word,
and a data block's `marker_offset` accepted any rotation and shift (400 deg passed check).  Check only."""
from __future__ import annotations

import pytest

from test_bad_input_audit_4 import _with_cases
from test_language_errors import MINI, at_new, diags, errors, sub

SITE = "  width 15 mm\n  along (0, 0, 1)\n"


def test_along2_without_width2_warns_that_it_has_no_effect():
    """along2 spreads the fibers over width2; with width2 0 (or absent) the direction changed nothing."""
    t = sub(SITE, SITE + "  along2 (1, 0, 0)\n", MINI)
    at_new(t, "along2 (1", "(1, 0, 0)", "along2 has no effect without a width2 > 0", severity="warning",
           hint="width2 W mm")
    assert errors(t) == []


def test_along2_with_width2_says_nothing():
    t = sub(SITE, SITE + "  width2 6 mm\n  along2 (1, 0, 0)\n", MINI)
    assert errors(t) == []
    assert not [d for d in diags(t) if "along2" in d.message]


def _marker(tmp_path, line: str) -> str:
    return _with_cases(tmp_path, f"  case ER -> ER30\n  {line}\n")


def test_a_marker_rotation_longer_than_half_a_turn_is_an_error(tmp_path):
    """A rotation vector of 400 deg is the rotation of 40 deg the other way: almost surely a unit or sign slip."""
    t = _marker(tmp_path, "marker_offset talus rotation (400, 0, 0) deg")
    d = at_new(t, "marker_offset talus", "talus", "rotation turns 400 deg", hint="at most 180 deg")
    assert "a rotation vector turns at most 180 deg" in d.message


@pytest.mark.parametrize("line,message", [
    ("marker_offset talus rotation (0, 60, 0) deg", "rotation turns 60 deg, more than a misregistered"),
    ("marker_offset talus translation (0, 0, 500) mm", "translation is 500 mm from the bone's origin"),
])
def test_an_implausible_marker_offset_warns(tmp_path, line, message):
    t = _marker(tmp_path, line)
    at_new(t, "marker_offset talus", "talus", message, severity="warning")
    assert errors(t) == []


def test_a_plausible_marker_offset_is_quiet(tmp_path):
    """What `anklec diagnose` writes (within its 20 deg / 15 mm bounds) must not warn."""
    t = _marker(tmp_path, "marker_offset talus rotation (-20, 20, 20) deg translation (15, -15, 15) mm")
    assert not [d for d in diags(t) if "marker_offset" in d.message]


def test_a_marker_rotation_of_exactly_half_a_turn_is_accepted(tmp_path):
    t = _marker(tmp_path, "marker_offset talus rotation (180, 0, 0) deg")
    assert not [d for d in errors(t) if "marker_offset" in d.message]

"""Straight fibers that run deep inside a bone (lower/fibers._warn_through_bone): a warning at the ligament.

A fiber is a straight line between its two sites; a real ligament wraps around bone, so where the line runs
deep inside one its line of action is not the ligament's.  Found by this check in the shipped reference model:
the ATiF's fibers cut up to 3.6 mm through the tibia, the MTCL's up to 5.3 mm through the talus; session 15 moved
those sites to where the bands leave the bone (docs/validation.md "Session 15 (model)"; the shipped specs are held
clear by tests/test_reference_ankle.py).  Geometry only, no simulation."""
from __future__ import annotations

import re

from test_language_errors import MINI, diags, pos, sub

THROUGH = """
site X_tib {
  bone tibia
  at landmark medial_malleolus_apex
  width 2 mm
  along (0, 0, 1)
}
site X_fib {
  bone fibula
  at landmark lateral_malleolus
  width 2 mm
  along (0, 0, 1)
  tolerance 10 mm
}
ligament X {
  origin X_tib
  insertion X_fib
  fibers 3
  toe 0 mm design [0 mm, 1 mm]
  stiffness 20 N/mm
}
"""


def _through(t):
    return [d for d in diags(t, geometry=True) if "inside bone" in d.message]


def test_a_ligament_from_malleolus_to_malleolus_runs_through_the_talus():
    t = MINI + THROUGH
    (d,) = [d for d in _through(t) if "ligament 'X'" in d.message]
    assert d.severity == "warning" and "3 of 3 fibers" in d.message and "inside bone 'talus'" in d.message
    depth = float(re.search(r"up to ([\d.]+) mm", d.message).group(1))
    assert depth > 8.0  # the talus's width between the malleoli, not a graze
    assert (d.line, d.col) == pos(t, "origin X_tib", shift=len("origin "))  # at the ligament's origin line
    assert "move the sites" in d.hint


def test_narrow_sites_that_clear_the_bone_say_nothing():
    wide = [d for d in _through(MINI) if "ligament 'ATiF'" in d.message]
    assert wide and "3 of 8 fibers" in wide[0].message  # the fixture's 15 mm wide sites: the lowest fibers dip
    t = sub("  width 15 mm\n  along (0, 0, 1)\n}\n\nsite ATiF_fib", "  width 2 mm\n  along (0, 0, 1)\n}\n\nsite ATiF_fib")
    t = sub("  width 15 mm\n  along (0, 0, 1)\n}\n\nligament", "  width 2 mm\n  along (0, 0, 1)\n}\n\nligament", t)
    assert _through(t) == []

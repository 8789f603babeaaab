"""What friction carries in a ccx run, per contact: read back from ccx's contact tractions (CSTR).

    python benchmarks/calculix_friction.py DIR/calculix/ER30.inp            # the last increment
    python benchmarks/calculix_friction.py DECK --time 2.5 --axis 0,0,1     # another increment / axis

The deck must have been written with `export_deck(..., contact_print=True)` (or
`run_calculix(..., contact_print=True)`); backends/calculix/tractions.py rebuilds ccx's local
tangent directions and each node's friction force.  Per contact and bone: the normal force, the
friction force magnitude, the friction moment about the axis (through the driven bone's reference
node), the resultant friction force, and how much of the Coulomb cone the loaded nodes use
(|tau| / (mu p)).  The same table for the static driver: benchmarks/static_friction.py.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from backends.calculix.results import read_contact_stress, read_dat  # noqa: E402
from backends.calculix.tractions import friction_by_contact, parse_deck, report  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("deck", type=Path)
    ap.add_argument("--time", type=float, help="ccx total time of the increment (default: the last one)")
    ap.add_argument("--axis", default="0,0,1")
    ap.add_argument("--driven", default="calcaneus", help="the bone whose reference node the axis goes through")
    a = ap.parse_args(argv)
    deck = parse_deck(a.deck)
    dat = a.deck.with_suffix(".dat")
    stresses = read_contact_stress(dat)
    incs = {round(i.time, 9): i for i in read_dat(dat)}
    t = a.time if a.time is not None else max(stresses)
    t = min(stresses, key=lambda s: abs(s - t))
    driven = a.driven if a.driven in deck.bones else list(deck.bones)[-1]
    point = deck.xyz[deck.bones[driven][0]]
    axis = np.array([float(x) for x in a.axis.split(",")])
    print(f"ccx time {t:g}; axis {axis} through {driven}'s reference node {np.round(point, 3)}")
    report(friction_by_contact(deck, incs[round(t, 9)], stresses[t], axis / np.linalg.norm(axis), point))


if __name__ == "__main__":
    main()

"""Which loaded slave nodes ccx actually gave a contact element, on a run with the contact print.

    python benchmarks/calculix_contact_coverage.py DIR/calculix/ER30.inp [--increment K]

The deck must have been written with contact_print (export_deck / run_calculix(..., contact_print=True)):
ccx then prints one CSTR row per contact element (slave node, pressure, tangential tractions).  This
replays the pairing on the converged increment K (0-based, default the last; bone poses from the pose
markers): a slave node of a pair is *loaded* if it projects inside a face of the pair's master and its
overclosure is past the table's onset.  Per master shell it prints the loaded nodes, those with a ccx
contact element, and the normal force the replay gives the ones without (table pressure x the node's share of
its slave faces).  It is how the shared-master loss was found (docs/validation.md, "Session 11"): with the 8
thickness classes of a side on one master surface, ccx's neighbour table of master triangles is built over
all pairs by node ids (trianeighbor), its search walks off the pair's own triangles, and 25-36 % of the
loaded nodes had no element.
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from backends.calculix.results import read_contact_stress, read_dat  # noqa: E402
from calculix_pairing import faces, parse_deck, projected, rigid_motion  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("deck", type=Path)
    ap.add_argument("--increment", type=int, default=-1)
    args = ap.parse_args(argv)
    text = args.deck.read_text()
    d = parse_deck(text)
    lead = 1 if "** settle:" in text else 0
    incs = read_dat(args.deck.with_suffix(".dat"), lead)
    inc = incs[args.increment]
    stress = read_contact_stress(args.deck.with_suffix(".dat"))
    if not stress:
        raise SystemExit(f"{args.deck.with_suffix('.dat')} has no contact print (CSTR): export with contact_print")
    rows = stress[min(stress, key=lambda t: abs(t - (inc.time + lead)))]
    has_element = {int(r[0]) for r in rows}
    pose = d["nsets"]["POSE"]
    markers = {s: pose[3 * i:3 * i + 3] for i, s in enumerate(d["rigid"])}
    bone_of = {n: s for s in d["rigid"] for n in d["nsets"][s]}
    motion = {s: rigid_motion(d, markers[s], inc) for s in d["rigid"]}
    shells: dict[str, dict] = {}
    for slave, master, inter in d["pairs"]:
        tab, onset = d["tables"][inter], d["onset"][inter]
        mt = faces(d, master)
        Rm, pm = motion[bone_of[int(mt[0, 0])]]
        tri = np.array([d["nodes"][k] for k in mt.ravel()]).reshape(-1, 3, 3) @ Rm.T + pm
        tree = cKDTree(tri.mean(axis=1))
        sf = faces(d, slave)
        Rs, ps = motion[bone_of[int(sf[0, 0])]]
        area: dict[int, float] = {}
        for t in sf:
            a, b, c = (d["nodes"][int(k)] for k in t)
            for k in t:
                area[int(k)] = area.get(int(k), 0.0) + np.linalg.norm(np.cross(b - a, c - a)) / 6.0
        out = shells.setdefault(re.sub(r"M\d+$", "M", master), {"loaded": set(), "missing": set(), "N": 0.0})
        for n, A in area.items():
            p = d["nodes"][n] @ Rs.T + ps
            t, over = projected(p, tri, tree)
            if t is not None and over > onset:
                out["loaded"].add(n)
                if n not in has_element:
                    out["missing"].add(n)
                    out["N"] += float(np.interp(over, tab[0], tab[1])) * A
    print(f"increment {args.increment} (ccx time {inc.time + lead:.4f}): {len(rows)} contact elements")
    print("| master shell | loaded slave nodes | with a ccx contact element | without | replay force of those without (N) |")
    print("|---|---|---|---|---|")
    for name, o in shells.items():
        if o["loaded"]:
            k, m = len(o["loaded"]), len(o["missing"])
            print(f"| {name} | {k} | {k - m} | {m} ({100 * m / k:.0f} %) | {o['N']:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

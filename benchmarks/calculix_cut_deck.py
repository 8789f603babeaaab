"""A cut deck: a CalculiX run replayed from one of its converged increments, in minutes instead of an hour.

    python benchmarks/calculix_cut_deck.py DIR/calculix/ER30.inp --time 2.685417 -o CUT/ER30.inp
        [--frictionless] [--new-step-at DEG] [--step-deg 2] [--large-sliding] [--end-deg DEG]
    python benchmarks/calculix_cut_deck.py DECK.inp --from-static STATIC_DIR --at-deg 22.5 -o CUT/ER30.inp
    cd CUT && OMP_NUM_THREADS=1 ccx -i ER30

The deck's model is kept; its protocol steps are replaced by: every bone's reference and rotation node
prescribed to their values at ccx total time TIME (the run's .dat prints them, set REFROT) in a few
increments, one increment held there (ccx pairs the contacts at the pose), then the deck's last
rotation released from the angle it had reached to its end, the seating springs' temperature the
share of the rotation as in the deck.  The friction history up to TIME is not replayed (the held
increment starts it afresh); --frictionless drops every *FRICTION card.  --new-step-at DEG ends
the released rotation at DEG and turns the rest in a ccx step of its own.  How the refined ER30's
stop at 22.56 deg was reproduced and located with it: docs/validation.md, "Session 12".

--from-static DIR --at-deg A takes the start pose from a static run folder (its kinematics.csv at input
angle A) instead of a ccx .dat: no ccx run is needed to reach the start, and every increment size of an
increment study (docs/validation.md, "Session 14") starts from the same pose.  The deck is then only
`anklec export`'s.  That pose is the static driver's equilibrium, not ccx's: a step with the bones released
at the start angle lets them find ccx's first (started as the turn's first increment, the jump was
extrapolated into its second: 1.3e5 N*mm on the fibula's rotation node, diverging).  --large-sliding drops SMALL SLIDING from every *CONTACT PAIR (ccx 2.20
pairs the nodes anew in every Newton iteration up to the 8th, then freezes them; with it, once per
increment); --end-deg ends the released rotation there (one or a few increments of a costly variant).
"""
from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from backends.calculix.writer import real  # noqa: E402

PRINTS = ["*NODE PRINT, NSET=POSE", "U", "*NODE PRINT, NSET=REFROT", "U, RF", "*NODE PRINT, NSET=FIBERENDS", "U",
          "*END STEP"]


def refrot_at(dat: Path, time: float) -> dict[int, list[float]]:
    """Node -> U of the REFROT print at ccx total time `time`."""
    lines = dat.read_text(errors="replace").splitlines()
    for i, ln in enumerate(lines):
        m = re.match(r"\s*displacements \(vx,vy,vz\) for set REFROT and time\s+(\S+)", ln)
        if m and abs(float(m.group(1)) - time) < 1e-6:
            out = {}
            for row in lines[i + 2:]:
                parts = row.split()
                if len(parts) != 4:
                    break
                out[int(parts[0])] = [float(x) for x in parts[1:]]
            return out
    raise SystemExit(f"{dat}: no REFROT print at time {time}")


def deck_bones(deck_text: str) -> list[tuple[str, int, int, int]]:
    """(bone, reference node, rotation node, first pose marker = frame origin) from the deck's comments."""
    return [(b, int(ref), int(rot), int(m0)) for b, ref, rot, m0 in re.findall(
        r"\*\* bone (\w+) \(part \d+\): reference node (\d+) at .*rotation node (\d+), pose markers (\d+)-",
        deck_text)]


def node_xyz(deck_text: str, nodes) -> dict[int, np.ndarray]:
    """Coordinates of `nodes` from the deck's *NODE blocks."""
    want, out, in_nodes = set(nodes), {}, False
    for line in deck_text.splitlines():
        if line.startswith("**"):
            continue
        if line.startswith("*"):
            in_nodes = line.split(",")[0].strip().upper() == "*NODE"
            continue
        if in_nodes:
            n, *x = line.split(",")
            if int(n) in want:
                out[int(n)] = np.array([float(v) for v in x])
    missing = want - out.keys()
    if missing:
        raise SystemExit(f"deck: no *NODE line for node(s) {sorted(missing)}")
    return out


def refrot_from_static(deck_text: str, folder: Path, at_deg: float, protocol: str | None = None
                       ) -> dict[int, list[float]]:
    """Node -> U of every bone's reference and rotation node at the static run's pose at input angle
    `at_deg` (kinematics.csv: R_rel = Rz Ry Rx of yaw/pitch/roll, the frame origin moved by dx/dy/dz).
    ccx's rotation node holds the rotation vector (nonlinmpc.f, RIGID: Rodrigues), the reference node
    the motion of its own point: R_rel (ref - origin) + origin + d - ref."""
    from anklelang.physics.kinematics import matrix_to_rotvec, zyx_matrix

    rows = [r for r in csv.DictReader(open(folder / "kinematics.csv"))
            if (protocol is None or r["protocol"] == protocol) and abs(float(r["input_deg"]) - at_deg) < 1e-6]
    if not rows:
        raise SystemExit(f"{folder}/kinematics.csv: no step at input angle {at_deg:g} deg")
    step = max(int(r["step"]) for r in rows)
    kin = {r["bone"]: r for r in rows if int(r["step"]) == step}
    bones = deck_bones(deck_text)
    xyz = node_xyz(deck_text, [n for _, ref, _, m0 in bones for n in (ref, m0)])
    out = {}
    for name, ref, rot, m0 in bones:
        r = kin.get(name)
        angles = np.radians([float(r[q]) for q in ("yaw_deg", "pitch_deg", "roll_deg")]) if r else np.zeros(3)
        d = np.array([float(r[q]) for q in ("dx_mm", "dy_mm", "dz_mm")]) if r else np.zeros(3)
        R = zyx_matrix(*angles)
        o = xyz[m0]
        out[ref] = list(R @ (xyz[ref] - o) + o + d - xyz[ref])
        out[rot] = list(matrix_to_rotvec(R))
    return out


def cut(deck_text: str, u: dict[int, list[float]], frictionless: bool, step_deg: float,
        new_step_at: float | None, jump: int = 4, large_sliding: bool = False, end_at: float | None = None,
        settle_free: bool = False) -> str:
    bones = re.findall(r"\*\* bone (\w+) \(part \d+\): reference node (\d+) at .*rotation node (\d+)", deck_text)
    first_phase = deck_text.index("** phase ")
    model = deck_text[:first_phase]
    if frictionless:
        model = re.sub(r"\*FRICTION\n[^\n]*\n", "", model)
    if large_sliding:
        model = model.replace(", SMALL SLIDING\n", "\n")
    steps = deck_text[first_phase:].split("*STEP, NLGEOM, INC=100000\n")[1:]
    rot_nodes = {int(rot) for _, _, rot in bones}
    targets = [{int(n): v for n, d, v in re.findall(r"^(\d+), (\d), \2, ([-\d.e]+)$", st, re.M) if int(n) in rot_nodes}
               for st in steps]
    turning = [k for k in range(len(steps)) if any(v != (targets[k - 1] if k else {}).get(n, "0.")
                                                  for n, v in targets[k].items() if float(v) != 0.0)]
    if not turning:
        raise SystemExit("no step of the deck changes a prescribed rotation")
    turn = steps[turning[-1]]
    rot_node, end_rad = next((n, float(v)) for n, v in reversed(list(targets[turning[-1]].items())) if float(v) != 0.0)
    start_rad = u[rot_node][2]
    end_deg, start_deg = math.degrees(end_rad), math.degrees(start_rad)
    in_turn = "*TEMPERATURE" in turn  # the seating springs go inside this rotation: temperature = its share
    released_before = any("*TEMPERATURE" in st for st in steps[:turning[-1]])

    def seat(deg: float) -> str:
        return f"SEAT, {deg / end_deg:.9g}" if in_turn else f"SEAT, {1.0 if released_before else 0.0:g}"
    controls = re.search(r"(\*CONTROLS, PARAMETERS=TIME INCREMENTATION\n.*?)\*STATIC", steps[0], re.S).group(1)
    cload = re.search(r"\*CLOAD, OP=NEW\n(?:[^*][^\n]*\n)+", deck_text[first_phase:]).group(0)
    boundary = "*BOUNDARY, OP=NEW" + re.split(r"\n\*\*|\n\*TEMPERATURE|\n\*CLOAD|\n\*NODE PRINT",
                                             turn.split("*BOUNDARY, OP=NEW")[1])[0] + "\n"
    out = [model.rstrip("\n"), f"** prescribe: every bone to its pose at {start_deg:.4f} deg",
           "*STEP, NLGEOM, INC=100000", controls.rstrip("\n"), "*STATIC", f"{1 / jump:g}, 1., 1e-09, {1 / jump:g}",
           "*BOUNDARY, OP=NEW", "SEATANCHOR, 1, 3, 0."]
    for _, ref, rot in bones:
        for node in (int(ref), int(rot)):
            out += [f"{node}, {d + 1}, {d + 1}, {u.get(node, [0.0] * 3)[d]:.9g}" for d in range(3)]
    out += [cload.rstrip("\n"), "*TEMPERATURE", seat(start_deg), *PRINTS]
    out += ["** hold there one increment (ccx pairs the contacts at the pose)", "*STEP, NLGEOM, INC=100000",
            controls.rstrip("\n"), "*STATIC", "1., 1., 1e-09, 1.", "*NODE PRINT, NSET=POSE", "U", "*END STEP"]
    if settle_free:
        part = boundary.replace(f"{rot_node}, 3, 3, {_number(turn, rot_node)}", f"{rot_node}, 3, 3, {start_rad:.10g}")
        out += [f"** released at {start_deg:.4f} deg: the bones find ccx's equilibrium there (a step of its own, so the "
                "turn's second increment does not extrapolate that jump)", "*STEP, NLGEOM, INC=100000",
                controls.rstrip("\n"), "*STATIC", "1., 1., 1e-09, 1.", part.rstrip("\n"),
                "*TEMPERATURE", seat(start_deg), *PRINTS]
    last = end_deg if end_at is None else end_at
    ends = [new_step_at, last] if new_step_at is not None else [last]
    at = start_deg
    for stop in ends:
        n = round((stop - at) / step_deg)  # a whole number of increments when the span allows it
        inc = 1.0 / n if n >= 1 and abs(n * step_deg - (stop - at)) < 1e-6 else min(1.0, step_deg / (stop - at))
        part = boundary.replace(f"{rot_node}, 3, 3, {_number(turn, rot_node)}", f"{rot_node}, 3, 3, "
                                f"{math.radians(stop):.10g}")
        out += [f"** released: the rotation from {at:.4f} to {stop:g} deg", "*STEP, NLGEOM, INC=100000",
                controls.rstrip("\n"), "*STATIC", f"{real(inc)}, 1., 1e-09, {real(inc)}", part.rstrip("\n"),
                "*TEMPERATURE", seat(stop), *PRINTS]
        at = stop
    return "\n".join(out) + "\n"


def _number(step_text: str, node: int) -> str:
    return re.search(rf"^{node}, 3, 3, ([-\d.e]+)$", step_text, re.M).group(1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("deck", type=Path)
    start = ap.add_mutually_exclusive_group(required=True)
    start.add_argument("--time", type=float, help="ccx total time of a converged increment (the deck's .dat)")
    start.add_argument("--from-static", type=Path, help="a static run folder: start at its pose at --at-deg")
    ap.add_argument("--at-deg", type=float, help="with --from-static: the input angle of the start pose")
    ap.add_argument("--protocol", help="with --from-static: the protocol's rows of kinematics.csv (default: all)")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--frictionless", action="store_true")
    ap.add_argument("--step-deg", type=float, default=2.0)
    ap.add_argument("--new-step-at", type=float, help="deg: the released rotation continues in a new ccx step there")
    ap.add_argument("--large-sliding", action="store_true", help="pair the contacts in every iteration (<= 8)")
    ap.add_argument("--end-deg", type=float, help="end the released rotation at this angle (default: the deck's)")
    args = ap.parse_args(argv)
    text = args.deck.read_text()
    if args.from_static is not None:
        if args.at_deg is None:
            ap.error("--from-static needs --at-deg")
        u = refrot_from_static(text, args.from_static, args.at_deg, args.protocol)
    else:
        u = refrot_at(args.deck.with_suffix(".dat"), args.time)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(cut(text, u, args.frictionless, args.step_deg, args.new_step_at,
                            large_sliding=args.large_sliding, end_at=args.end_deg,
                            settle_free=args.from_static is not None))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

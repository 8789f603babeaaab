"""A cut deck: a CalculiX run replayed from one of its converged increments, in minutes instead of an hour.

    python benchmarks/calculix_cut_deck.py DIR/calculix/ER30.inp --time 2.685417 -o CUT/ER30.inp
        [--frictionless] [--new-step-at DEG] [--step-deg 2]
    cd CUT && OMP_NUM_THREADS=1 ccx -i ER30

The deck's model is kept; its protocol steps are replaced by: every bone's reference and rotation node
prescribed to their values at ccx total time TIME (the run's .dat prints them, set REFROT) in a few
increments, one increment held there (ccx pairs the contacts at the pose), then the deck's last
rotation released from the angle it had reached to its end, the seating springs' temperature the
share of the rotation as in the deck.  The friction history up to TIME is not replayed (the held
increment starts it afresh); --frictionless drops every *FRICTION card.  --new-step-at DEG ends
the released rotation at DEG and turns the rest in a ccx step of its own.  How the refined ER30's
stop at 22.56 deg was reproduced and located with it: docs/validation.md, "Session 12".
"""
from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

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


def cut(deck_text: str, u: dict[int, list[float]], frictionless: bool, step_deg: float,
        new_step_at: float | None, jump: int = 4) -> str:
    bones = re.findall(r"\*\* bone (\w+) \(part \d+\): reference node (\d+) at .*rotation node (\d+)", deck_text)
    first_phase = deck_text.index("** phase ")
    model = deck_text[:first_phase]
    if frictionless:
        model = re.sub(r"\*FRICTION\n[^\n]*\n", "", model)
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
    ends = [new_step_at, end_deg] if new_step_at is not None else [end_deg]
    at = start_deg
    for stop in ends:
        inc = min(1.0, step_deg / (stop - at))
        part = boundary.replace(f"{rot_node}, 3, 3, {_number(turn, rot_node)}", f"{rot_node}, 3, 3, "
                                f"{math.radians(stop):.10g}")
        out += [f"** released: the rotation from {at:.4f} to {stop:g} deg", "*STEP, NLGEOM, INC=100000",
                controls.rstrip("\n"), "*STATIC", f"{inc:.6g}, 1., 1e-09, {inc:.6g}", part.rstrip("\n"),
                "*TEMPERATURE", seat(stop), *PRINTS]
        at = stop
    return "\n".join(out) + "\n"


def _number(step_text: str, node: int) -> str:
    return re.search(rf"^{node}, 3, 3, ([-\d.e]+)$", step_text, re.M).group(1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("deck", type=Path)
    ap.add_argument("--time", type=float, required=True, help="ccx total time of a converged increment (its .dat)")
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--frictionless", action="store_true")
    ap.add_argument("--step-deg", type=float, default=2.0)
    ap.add_argument("--new-step-at", type=float, help="deg: the released rotation continues in a new ccx step there")
    args = ap.parse_args(argv)
    text = args.deck.read_text()
    u = refrot_at(args.deck.with_suffix(".dat"), args.time)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(cut(text, u, args.frictionless, args.step_deg, args.new_step_at))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

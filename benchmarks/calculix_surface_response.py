"""How far ccx's contact discretisation moves the static driver's equilibrium, to first order (seconds, not a run).

    python benchmarks/calculix_surface_response.py STATIC_DIR DECK.inp [DECK2.inp ...] [--ccx CUT/ER30.dat]

At the static run's end pose (kinematics.csv's last step; the every-sample run of
calculix_static_variants.py), every cartilage contact is evaluated as the static driver samples it and as
ccx's deck does (benchmarks/calculix_surface_fields.py: the deck's slave nodes, node areas and class
thicknesses, its raised shells read as ccx reads them, nodes that project into no face unpaired), and in
between (the static samples on the deck's shells; the deck's nodes on the static field).  The difference of
the generalized contact forces dQ on the free bones, through the static driver's frictionless tangent K
(fibers + contact, the protocol's last phase's free DOFs), is the pose change dq = K^-1 dQ the deck's
discretisation asks for, and the fiber law at the moved pose the ligament forces it makes.  Friction holds
part of that motion (the tangent here has none), so the numbers are an upper bound on the response and a
direction; a full static run with the deck's surfaces needs a continuous field (the deck's unpaired shadows
make the energy jump, and the static driver's line search stops: session 15).
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def pose_from_table(model, fm, rows):
    """(R, p) of every bone from kinematics.csv rows (yaw/pitch/roll deg of R R0^T, dx/dy/dz of the origin)."""
    from anklelang.physics.kinematics import zyx_matrix

    R, p = fm.neutral()
    for r in rows:
        i = fm.index[r["bone"]]
        a = np.radians([float(r["yaw_deg"]), float(r["pitch_deg"]), float(r["roll_deg"])])
        R[i] = zyx_matrix(*a) @ R[i]
        p[i] = p[i] + np.array([float(r["dx_mm"]), float(r["dy_mm"]), float(r["dz_mm"])])
    return R, p


def free_dofs(model, fm, protocol: str) -> np.ndarray:
    from backends.dart.static import _free_indices

    proto = model.protocol(protocol)
    return _free_indices(fm, proto.phases[-1])


def response(fm_ref, fm_var, R, p, free):
    """(dq (m,6) of the free DOFs, dQ) from the two models' generalized forces at (R, p)."""
    ev = fm_ref.evaluate(R, p, tangent=True)
    Qv = fm_var.evaluate(R, p, tangent=False).Q
    dQ = (Qv - ev.Q).ravel()
    K = ev.H[np.ix_(free, free)]
    dq = np.zeros(len(dQ))
    dq[free] = np.linalg.solve(K, dQ[free])
    return dq.reshape(-1, 6), dQ.reshape(-1, 6)


def moved(R, p, dq):
    from anklelang.physics.kinematics import rotvec_to_matrix

    R2, p2 = R.copy(), p.copy()
    for i in range(len(R)):
        R2[i] = rotvec_to_matrix(dq[i, 3:]) @ R[i]
        p2[i] = p[i] + dq[i, :3]
    return R2, p2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("static", type=Path)
    ap.add_argument("decks", type=Path, nargs="+")
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--ccx", type=Path, help="a ccx .dat (cut deck or run): its end's ligament forces beside")
    args = ap.parse_args(argv)
    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel
    from calculix_surface_fields import with_deck

    model = compile_file(args.spec)
    fm = ForceModel(model, contact_resolution=None)
    rows = list(csv.DictReader(open(args.static / "kinematics.csv")))
    last = max(float(r["input_deg"]) for r in rows)
    R, p = pose_from_table(model, fm, [r for r in rows if float(r["input_deg"]) == last and r["bone"] in fm.index])
    free = free_dofs(model, fm, args.protocol)
    base = fm.ligament_state(R, p)
    cols = {}
    for deck in args.decks:
        for kind in ("static", "deck"):
            var = with_deck(ForceModel(model, contact_resolution=None), model, deck, kind)
            dq, dQ = response(fm, var, R, p, free)
            R2, p2 = moved(R, p, dq)
            label = f"{deck.parent.name}:{'static samples on its shells' if kind == 'static' else 'its nodes on its shells'}"
            cols[label] = (dq, dQ, fm.ligament_state(R2, p2))
    if args.ccx:
        from calculix_end_values import ccx_end
        c = ccx_end(args.ccx, args.spec, args.protocol, model=model)
    print("| ligament | static (N) | " + " | ".join(cols) + (" | ccx − static |" if args.ccx else " |"))
    print("|---|---|" + "---|" * (len(cols) + bool(args.ccx)))
    for name, (f, _e) in base.items():
        if f < 5.0:
            continue
        cells = [f"{st[name][0] - f:+.1f}" for _dq, _dQ, st in cols.values()]
        extra = f" | {c['ligaments'][name] - f:+.1f}" if args.ccx else ""
        print(f"| {name} | {f:.1f} | " + " | ".join(cells) + extra + " |")
    print()
    print("| bone: dq (mm, deg) / dQ (N, N·m) | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for i, b in enumerate(fm.bones):
        if not any(6 * i + j in free for j in range(6)):
            continue
        cells = []
        for dq, dQ, _st in cols.values():
            cells.append("t " + "/".join(f"{v:+.3f}" for v in dq[i, :3]) + ", w " + "/".join(f"{np.degrees(v):+.2f}" for v in dq[i, 3:])
                         + "; F " + "/".join(f"{v:+.1f}" for v in dQ[i, :3]) + ", M " + "/".join(f"{v / 1000:+.2f}" for v in dQ[i, 3:]))
        print(f"| {b} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Static vs dynamic end agreement for every free bone, with and without the bones' weight.

    .venv/bin/python benchmarks/gravity_agreement.py --spec specs/optimized.ankle \\
        [--protocols ER30,DF20_ER30,EV20_ER30,DF20_EV20_ER30,EV11_ER21] [--gravity spec|on|off|both] \\
        [--drivers static,dynamic] [--json out.json]
    .venv/bin/python benchmarks/gravity_agreement.py --table out.json [more.json ...]   # markdown of saved runs

For each protocol and gravity setting (spec: as the spec says; on: `gravity 9.81 m/s^2 direction
(0, 0, 1)`, a leg hanging foot-down; off: none) both drivers run the protocol; the end values
(yaw, pitch, roll deg, dx, dy, dz mm, as `anklec run` reports them) of every bone with a free DOF
in the last phase are compared, and the worst rotation / translation difference is printed with
its bone, both moments, the CPU seconds of each driver and the flat-valley warnings
(docs/validation.md, "Bone weight").  --drivers static: the static ends only (what gravity moves).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)

ANGLES, SHIFTS = ("yaw", "pitch", "roll"), ("dx", "dy", "dz")
PROTOCOLS = "ER30,DF20_ER30,EV20_ER30,DF20_EV20_ER30,EV11_ER21"
DOWN = (0.0, 0.0, 9810.0)  # mm/s^2: +Z distal


def with_gravity(model, setting: str):
    from anklelang.model import Gravity

    if setting == "spec":
        return model
    return model.model_copy(update={"gravity": Gravity(acceleration=DOWN) if setting == "on" else None})


def free_bones(model, protocol: str) -> dict[str, tuple[bool, bool]]:
    """bone -> (rotations free, translations free) in the last phase (prescribed and fixed: not)."""
    last = model.protocol(protocol).phases[-1]
    out = {}
    for b in model.bones:
        st = last.dofs.get(b.name, ("free",) * 6)
        rot, tr = any(s == "free" for s in st[3:]), any(s == "free" for s in st[:3])
        if (rot or tr) and b.name != model.ground:
            out[b.name] = (rot, tr)
    return out


def ends(run, bones) -> dict[str, dict[str, float]]:
    return {b: {q: float(run.value(b, q)) for q in ANGLES + SHIFTS} for b in bones}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="specs/optimized.ankle")
    ap.add_argument("--protocols", default=PROTOCOLS)
    ap.add_argument("--gravity", default="spec", choices=("spec", "on", "off", "both"))
    ap.add_argument("--drivers", default="static,dynamic")
    ap.add_argument("--step-deg", type=float, default=None, help="static load steps (deg) instead of the spec's")
    ap.add_argument("--json", default=None, help="write every end value here")
    ap.add_argument("--table", nargs="+", default=None, help="print the markdown table of saved --json runs")
    args = ap.parse_args(argv)
    if args.table:
        rows = [r for f in args.table for r in json.loads(Path(f).read_text())]
        print(markdown(rows))
        return 0
    from anklelang.physics.forces import ForceModel
    from backends.dart import simulate

    s = _timing.build(args.spec)
    print(_timing.machine_line(load=True), flush=True)
    settings = ("off", "on") if args.gravity == "both" else (args.gravity,)
    drivers = args.drivers.split(",")
    out = []
    for setting in settings:
        model = with_gravity(s.model, setting)
        fm = s.force_model if model is s.model else ForceModel(model)
        g = "on" if model.gravity is not None else "off"
        for proto in args.protocols.split(","):
            bones = free_bones(model, proto)
            row = {"spec": args.spec, "protocol": proto, "gravity": g, "ends": {}, "moment": {}, "cpu": {},
                   "valleys": {}, "load": os.getloadavg()[0]}
            for drv in drivers:
                opts = {"step_deg": args.step_deg} if (args.step_deg and drv == "static") else {}
                c0 = time.process_time()
                try:
                    run = simulate(model, proto, drv, force_model=fm, **opts)
                except Exception as exc:  # noqa: BLE001 - a failed run is a row, not the end of the table
                    row["ends"][drv] = None
                    row["valleys"][drv] = [f"FAILED: {exc}"]
                    print(f"{proto} gravity {g} {drv}: FAILED {str(exc)[:300]}", flush=True)
                    continue
                row["cpu"][drv] = time.process_time() - c0
                row["ends"][drv] = ends(run, bones)
                row["moment"][drv] = float(run.value("", "moment"))
                row["valleys"][drv] = [n for n in run.notes if "flat valley" in n]
            out.append(row)
            print(report(row, bones), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


def worst(row) -> tuple[tuple[float, str], tuple[float, str]] | None:
    """((deg, bone), (mm, bone)): the worst static - dynamic end difference over the free bones."""
    e = row["ends"]
    if not (e.get("static") and e.get("dynamic")):
        return None
    wd, wm = (0.0, ""), (0.0, "")
    for b in e["static"]:
        st, dy = e["static"][b], e["dynamic"][b]
        rot = b != "calcaneus"  # the calcaneus turns as prescribed (its rotations are inputs)
        if rot:
            wd = max(wd, (max(abs(dy[q] - st[q]) for q in ANGLES), b))
        wm = max(wm, (max(abs(dy[q] - st[q]) for q in SHIFTS), b))
    return wd, wm


def markdown(rows) -> str:
    """One line per (spec, protocol): worst static - dynamic without and with gravity, the moments."""
    by = {}
    for r in rows:
        by.setdefault((Path(r["spec"]).name, r["protocol"]), {})[r["gravity"]] = r
    out = ["| spec | protocol | static - dynamic, gravity off (deg / mm, bone) | gravity on | moment static / dynamic, off -> on (N*m) |",
           "|---|---|---|---|---|"]
    for (spec, proto), pair in by.items():
        cells = []
        for g in ("off", "on"):
            r = pair.get(g)
            w = worst(r) if r else None
            cells.append("—" if w is None else (f"{w[0][0]:.2f} / {w[1][0]:.2f} ({w[0][1]}"
                                                + (f"; {w[1][1]}" if w[1][1] != w[0][1] else "") + ")"))
        mom = " -> ".join(f"{pair[g]['moment'].get('static', float('nan')):.2f} / "
                          f"{pair[g]['moment'].get('dynamic', float('nan')):.2f}" for g in ("off", "on") if g in pair)
        out.append(f"| {spec} | {proto} | {cells[0]} | {cells[1]} | {mom} |")
    return "\n".join(out)


def report(row, bones) -> str:
    e = row["ends"]
    head = (f"{row['protocol']} gravity {row['gravity']}: moment "
            + " / ".join(f"{d} {m:.2f}" for d, m in row["moment"].items()) + " N*m; CPU "
            + " / ".join(f"{d} {c:.1f} s" for d, c in row["cpu"].items()))
    lines = [head]
    if e.get("static") and e.get("dynamic"):
        worst_deg, worst_mm, per = (0.0, ""), (0.0, ""), []
        for b, (rot, tr) in bones.items():
            dd = max(abs(e["dynamic"][b][q] - e["static"][b][q]) for q in ANGLES) if rot else 0.0
            dm = max(abs(e["dynamic"][b][q] - e["static"][b][q]) for q in SHIFTS) if tr else 0.0
            per.append(f"{b} {dd:.2f}/{dm:.2f}")
            worst_deg = max(worst_deg, (dd, b))
            worst_mm = max(worst_mm, (dm, b))
        lines.append(f"  static-dynamic worst {worst_deg[0]:.2f} deg ({worst_deg[1]}) / {worst_mm[0]:.2f} mm "
                     f"({worst_mm[1]}); " + ", ".join(per))
    for drv, ends_ in e.items():
        if ends_:
            lines.append(f"  {drv}: " + "; ".join(f"{b} " + " ".join(f"{v:+.2f}" for v in vals.values())
                                                for b, vals in ends_.items()))
    for drv, notes in row["valleys"].items():
        for n in notes:
            lines.append(f"  {drv}: {n[:260]}")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())

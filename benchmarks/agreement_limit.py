"""Static vs dynamic as the dynamic rig slows down: is a disagreement inertia (it vanishes as the
rate -> 0 and the end hold grows) or physics (a second equilibrium, a flat valley)?

    .venv/bin/python benchmarks/agreement_limit.py --spec specs/optimized.ankle --protocol EV11_ER21 \\
        [--rates 1,0.5,0.25] [--holds 1] [--relax-max 3] [--path]

For every (rate factor, minimum end hold) the dynamic driver runs the protocol with its rotate
phases `rate` times the spec's rate (durations / rate), and the end of every free bone is
compared with the static driver's (worst rotation component, deg / worst translation, mm), with
the run's max KE/IE, its end hold and CPU seconds.  --path prints, per bone, the worst
dynamic - static difference per phase and where it is (mid-path vs end).
(docs/validation.md "Static vs dynamic", session 7.)
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)


def slowed(proto, rate: float):
    """The protocol with every rotate phase `rate` times as fast (its loads ramp in the same share)."""
    phases = [ph.model_copy(update={"duration": ph.duration / rate,
                                    "rotation": ph.rotation.model_copy(update={"rate": ph.rotation.rate * rate})})
              if ph.rotation is not None else ph.model_copy(update={"duration": ph.duration / rate})
              for ph in proto.phases]
    return proto.model_copy(update={"phases": phases})


def end_gap(fm, a, b):
    """{bone: (deg, mm)}: worst component of b's end pose relative to a's, free bones."""
    import numpy as np
    from backends.dart.rows import poses_of_step
    from backends.dart.snap_through import pose_increment

    d = pose_increment(*poses_of_step(fm, a), *poses_of_step(fm, b))
    return {bone: (float(np.degrees(np.abs(d[i, 3:]).max())), float(np.abs(d[i, :3]).max()))
            for i, bone in enumerate(fm.bones) if bone != fm.model.ground}


def path_by_phase(model, a, b) -> list[str]:
    """Per bone and phase: worst |b - a| (deg; mm) over the phase's rows and its input angle."""
    keys = ("yaw_deg", "pitch_deg", "roll_deg", "dx_mm", "dy_mm", "dz_mm")
    phase_of = {r["step"]: r["phase"] for r in a.loads}
    lines = []
    for bone in (x.name for x in model.bones if x.name != model.ground):
        ra = {r["step"]: r for r in a.kinematics if r["bone"] == bone}
        rb = {r["step"]: r for r in b.kinematics if r["bone"] == bone}
        worst: dict[str, list] = {}
        for s in sorted(set(ra) & set(rb)):
            w = worst.setdefault(phase_of.get(s, "?"), [0.0, "", 0.0, ""])
            for k in keys:
                d = abs(rb[s][k] - ra[s][k])
                j = 0 if k.endswith("deg") else 2
                if d > w[j]:
                    w[j], w[j + 1] = d, f"{k[:-4] if j == 0 else k[:-3]} @ {ra[s]['input_deg']:g}"
        lines.append(f"  {bone:<10} " + "; ".join(f"{ph}: {w[0]:.2f} deg ({w[1]}), {w[2]:.2f} mm ({w[3]})"
                                                    for ph, w in worst.items()))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="specs/optimized.ankle")
    ap.add_argument("--protocol", default="EV11_ER21")
    ap.add_argument("--rates", default="1", help="rate factors of the dynamic runs, comma-separated")
    ap.add_argument("--holds", default="1", help="minimum end holds (s) of the dynamic runs, comma-separated")
    ap.add_argument("--relax-max", type=float, default=None, help="longest end hold (s); default the driver's")
    ap.add_argument("--relax-tol", type=float, default=None, help="end-hold settling tolerance (mm per chunk)")
    ap.add_argument("--damping", type=float, default=None, help="the dynamic driver's alpha (1/s)")
    ap.add_argument("--path", action="store_true", help="worst difference per phase and bone")
    args = ap.parse_args(argv)
    from backends.dart.dynamic import run_dynamic
    from backends.dart.static import run_static

    s = _timing.build(args.spec)
    model, fm = s.model, s.force_model
    proto = model.protocol(args.protocol)
    print(_timing.machine_line(load=True))
    c0 = time.process_time()
    st = run_static(model, args.protocol, force_model=fm)
    print(f"static: {time.process_time() - c0:.1f} s CPU; {st.notes[-1] if st.notes else ''}")
    for rate in (float(x) for x in args.rates.split(",")):
        for hold in (float(x) for x in args.holds.split(",")):
            opts = {"relax": hold}
            if args.relax_max is not None or hold > 3.0:
                opts["relax_max"] = max(hold, args.relax_max or 0.0)
            if args.relax_tol is not None:
                opts["relax_tol"] = args.relax_tol
            c0 = time.process_time()
            dy = run_dynamic(model, slowed(proto, rate), force_model=fm, damping=args.damping, **opts)
            cpu = time.process_time() - c0
            gap = end_gap(fm, st, dy)
            worst = max(gap.items(), key=lambda kv: kv[1][0])
            print(f"rate x{rate:g}, hold >= {hold:g} s (held {dy_hold(dy)}): max KE/IE "
                  f"{100 * dy.energy_ratio_max:.2f} %, {cpu:.1f} s CPU, load {_load()}; end - static: "
                  + ", ".join(f"{b} {d:.2f} deg / {m:.2f} mm" for b, (d, m) in gap.items())
                  + f"  [worst {worst[0]}]", flush=True)
            if args.path:
                print("\n".join(path_by_phase(model, st, dy)), flush=True)
    return 0


def dy_hold(res) -> str:
    note = next((n for n in reversed(res.notes) if "hold" in n), "")
    return note.rsplit("after a ", 1)[-1].split(" hold")[0] if "after a " in note else "?"


def _load() -> str:
    import os
    return f"{os.getloadavg()[0]:.1f}"


if __name__ == "__main__":
    raise SystemExit(main())

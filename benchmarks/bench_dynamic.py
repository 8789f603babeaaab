"""Benchmark: the dynamic driver on one protocol of a spec (default: ER30 of specs/refined.ankle).

    .venv/bin/python benchmarks/bench_dynamic.py [--spec S] [--protocol P] [--dt 0.002]
                                                  [--friction 0] [--repeats 3] [--profile]
                                                  [--compare] [--mass-scaling selective|dof]
                                                  [--damping-model capped|rayleigh]

Runs on one core (BLAS threads = 1, CPU affinity pinned).  The force model
(distance fields, cached on disk) is built once and not timed; the timed part is
`run_dynamic`'s own clock (RunResult.driver_seconds), plus its CPU time.
--compare also runs the static driver once with the same friction and prints, per bone,
the dynamic - static differences at the end of the protocol and the worst along the path
(docs/validation.md "Static vs dynamic": `--compare --friction 0.05 --protocol P`).
The harness (options, pinning, timed runs, profile) is benchmarks/_timing.py.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)

QUANTITIES = ("yaw", "pitch", "roll", "dx", "dy", "dz")


def _differences(model, a, b) -> list[str]:
    lines = [f"{'bone':<10} " + " ".join(f"{q:>8}" for q in QUANTITIES) + "   (deg, mm: second - first)"]
    for bone in (x.name for x in model.bones if x.name != model.ground):
        d = [b.value(bone, q) - a.value(bone, q) for q in QUANTITIES]
        lines.append(f"{bone:<10} " + " ".join(f"{v:8.3f}" for v in d))
    return lines


def _path_worst(model, a, b) -> list[str]:
    """Worst |dynamic - static| along the path per bone: (deg, mm) at the sample where it occurs."""
    key = {q: q + ("_deg" if q in QUANTITIES[:3] else "_mm") for q in QUANTITIES}
    lines = []
    for bone in (x.name for x in model.bones if x.name != model.ground):
        ra = [r for r in a.kinematics if r["bone"] == bone]
        rb = {r["step"]: r for r in b.kinematics if r["bone"] == bone}
        worst = {"deg": (0.0, None), "mm": (0.0, None)}
        for r in ra:
            if r["step"] not in rb:
                continue
            for q in QUANTITIES:
                unit = "deg" if q in QUANTITIES[:3] else "mm"
                d = abs(rb[r["step"]][key[q]] - r[key[q]])
                if d > worst[unit][0]:
                    worst[unit] = (d, f"{q} at step {r['step']} ({r['input_deg']:g} deg)")
        lines.append(f"{bone:<10} worst {worst['deg'][0]:.3f} deg ({worst['deg'][1]}), "
                     f"{worst['mm'][0]:.3f} mm ({worst['mm'][1]})")
    return lines


def main(argv=None) -> int:
    ap = _timing.parser(__doc__, repeats=3)
    ap.add_argument("--dt", type=float, default=None, help="time step (s); default the driver's")
    ap.add_argument("--friction", type=float, default=0.0, help="friction for every contact (default 0)")
    ap.add_argument("--compare", action="store_true", help="static vs dynamic at the same friction")
    ap.add_argument("--damping-model", default="capped", choices=("capped", "rayleigh"),
                    help="selective mode: Rayleigh capped at critical per mode (default) or plain Rayleigh")
    ap.add_argument("--mass-scaling", default="selective", choices=("selective", "dof"),
                    help="the dynamic driver's mass scaling (default selective)")
    args = ap.parse_args(argv)
    _timing.pin_one_core()

    from backends.dart.dynamic import run_dynamic

    s = _timing.build(args.spec)
    model = s.model
    print(_timing.machine_line(load=True))
    print(f"compile {s.compile_seconds:.2f} s, force model {s.build_seconds:.2f} s "
          f"({s.n_fibers} fibers, {s.n_samples} contact samples in {s.n_sides} sides)")

    def once(friction=args.friction):
        return run_dynamic(model, args.protocol, friction=friction, dt=args.dt, force_model=s.force_model,
                           mass_scaling=args.mass_scaling, damping_model=args.damping_model)

    t = _timing.time_runs(once, args.repeats)
    res = t.last
    print(f"{args.protocol}, friction {args.friction:g}: {res.notes[-1]}")
    print(f"driver seconds: median {t.wall_median:.2f} wall, {t.cpu_median:.2f} cpu "
          f"(wall min {min(t.wall):.2f}, max {max(t.wall):.2f}) over {t.runs} runs")
    print(f"  max KE/IE {res.energy_ratio_max:.4f}")
    print("\n".join(_timing.end_values(res)))
    if args.profile:
        print(_timing.profile(once))
    if args.compare:
        from backends.dart.static import run_static

        static = run_static(model, args.protocol, force_model=s.force_model, friction=args.friction)
        print(f"static driver: {static.driver_seconds:.1f} s")
        print(f"dynamic - static, friction {args.friction:g}, end of protocol:")
        print("\n".join(_differences(model, static, res)))
        print("along the path:")
        print("\n".join(_path_worst(model, static, res)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

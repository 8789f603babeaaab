"""Benchmark: the dynamic driver on one protocol of a spec (default: ER30 of specs/refined.ankle).

    .venv/bin/python benchmarks/bench_dynamic.py [--spec S] [--protocol P] [--dt 0.002]
                                                  [--friction 0] [--repeats 3] [--profile]
                                                  [--compare] [--mass-scaling selective|dof]

Runs on one core (BLAS threads = 1, CPU affinity pinned).  The force model
(distance fields, cached on disk) is built once and not timed; the timed part is
`run_dynamic`'s own clock (RunResult.driver_seconds), plus its CPU time.
--compare also runs the static driver once and the dynamic driver with friction
0.05, and prints the end-of-protocol differences per bone (docs/validation.md).
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import platform  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
QUANTITIES = ("yaw", "pitch", "roll", "dx", "dy", "dz")


def _differences(model, a, b) -> list[str]:
    lines = [f"{'bone':<10} " + " ".join(f"{q:>8}" for q in QUANTITIES) + "   (deg, mm: second - first)"]
    for bone in (x.name for x in model.bones if x.name != model.ground):
        d = [b.value(bone, q) - a.value(bone, q) for q in QUANTITIES]
        lines.append(f"{bone:<10} " + " ".join(f"{v:8.3f}" for v in d))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--dt", type=float, default=None, help="time step (s); default the driver's")
    ap.add_argument("--friction", type=float, default=0.0, help="friction for every contact (default 0)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="print the top functions of one run")
    ap.add_argument("--compare", action="store_true", help="static vs dynamic, friction 0.05 vs 0")
    ap.add_argument("--mass-scaling", default="selective", choices=("selective", "dof"),
                    help="the dynamic driver's mass scaling (default selective)")
    args = ap.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    except (AttributeError, OSError):
        pass

    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel
    from backends.dart.dynamic import run_dynamic

    t0 = time.perf_counter()
    model = compile_file(args.spec)
    t1 = time.perf_counter()
    fm = ForceModel(model)
    t2 = time.perf_counter()
    n_samples = sum(len(s.local_points) for s in fm.sides)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, load average {os.getloadavg()[0]:.1f}")
    print(f"compile {t1 - t0:.2f} s, force model {t2 - t1:.2f} s "
          f"({len(fm.f_L0)} fibers, {n_samples} contact samples in {len(fm.sides)} sides)")

    def once(friction=args.friction):
        c0 = time.process_time()
        res = run_dynamic(model, args.protocol, friction=friction, dt=args.dt, force_model=fm,
                          mass_scaling=args.mass_scaling)
        return res, time.process_time() - c0

    walls, cpus = [], []
    res = None
    for _ in range(args.repeats):
        res, cpu = once()
        walls.append(res.driver_seconds)
        cpus.append(cpu)
    print(f"{args.protocol}, friction {args.friction:g}: {res.notes[-1]}")
    print(f"driver seconds: median {statistics.median(walls):.2f} wall, {statistics.median(cpus):.2f} cpu "
          f"(wall min {min(walls):.2f}, max {max(walls):.2f}) over {len(walls)} runs")
    print(f"  max KE/IE {res.energy_ratio_max:.4f}")
    for bone in ("talus", "fibula"):
        print(f"  {bone} yaw at end: {res.value(bone, 'yaw'):.2f} deg")
    print(f"  moment at end: {res.value(None, 'moment'):.2f} Nm")
    if args.profile:
        pr = cProfile.Profile()
        pr.enable()
        once()
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(15)
        print(s.getvalue())
    if args.compare:
        from backends.dart.static import run_static

        static = run_static(model, args.protocol, force_model=fm)
        print(f"static driver: {static.driver_seconds:.1f} s")
        print("dynamic (friction 0) - static, end of protocol:")
        print("\n".join(_differences(model, static, res if args.friction == 0 else once(0.0)[0])))
        rough, cpu = once(0.05)
        print(f"dynamic friction 0.05 - friction 0, end of protocol (max KE/IE {rough.energy_ratio_max:.4f}, "
              f"{cpu:.1f} s cpu, {rough.driver_seconds:.1f} s wall):")
        print("\n".join(_differences(model, res, rough)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

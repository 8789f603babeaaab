"""Benchmark: the static driver on one protocol of a spec (default: ER30 of specs/refined.ankle).

    .venv/bin/python benchmarks/bench_static.py [--spec S] [--protocol P] [--step-deg 0.5]
                                                 [--repeats 7] [--profile]

Runs on one core (BLAS threads = 1, CPU affinity pinned).  The force model
(distance fields, cached on disk) and the DART world are built once and not
timed; the timed part is `run_static`'s own clock (RunResult.driver_seconds).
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--step-deg", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--profile", action="store_true", help="print the top functions of one run")
    args = ap.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    except (AttributeError, OSError):
        pass

    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel
    from backends.dart.static import run_static
    from backends.dart.world import build_world

    t0 = time.perf_counter()
    model = compile_file(args.spec)
    t1 = time.perf_counter()
    fm = ForceModel(model)
    dm = build_world(model, meshes=False)
    t2 = time.perf_counter()
    n_fibers = len(fm.f_L0)
    n_samples = sum(len(s.local_points) for s in fm.sides)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}")
    print(f"compile {t1 - t0:.2f} s, force model + world {t2 - t1:.2f} s "
          f"({n_fibers} fibers, {n_samples} contact samples in {len(fm.sides)} sides)")

    def once():
        return run_static(model, args.protocol, force_model=fm, dart_model=dm, step_deg=args.step_deg)

    res = once()  # warm-up (imports, caches)
    times, cpu = [], []
    for _ in range(args.repeats):
        c0 = time.process_time()
        times.append(once().driver_seconds)
        cpu.append(time.process_time() - c0)
    steps = len(res.loads)
    iters = sum(r["iterations"] for r in res.loads)
    print(f"{args.protocol} at {args.step_deg} deg steps: {steps} load steps, {iters} Newton iterations, "
          f"max residual {max(r['residual'] for r in res.loads):.2e}")
    print(f"driver seconds: median {statistics.median(times):.3f}, min {min(times):.3f}, "
          f"max {max(times):.3f} over {len(times)} runs; CPU seconds median {statistics.median(cpu):.3f} "
          f"(load average {os.getloadavg()[0]:.1f})")
    for bone in ("talus", "fibula"):
        try:
            print(f"  {bone} yaw at end: {res.value(bone, 'yaw'):.2f} deg")
        except KeyError:
            pass
    for lig in ("ATiF",):
        try:
            print(f"  {lig} force at end: {res.value(lig, 'force'):.1f} N")
        except KeyError:
            pass
    print(f"  moment at end: {res.value(None, 'moment'):.2f} Nm")
    if args.profile:
        pr = cProfile.Profile()
        pr.enable()
        once()
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(15)
        print(s.getvalue())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: the static driver on one protocol of a spec (default: ER30 of specs/refined.ankle).

    .venv/bin/python benchmarks/bench_static.py [--spec S] [--protocol P] [--step-deg 0.5]
                                                 [--friction MU] [--repeats 7] [--profile]

Runs on one core (BLAS threads = 1, CPU affinity pinned).  The force model
(distance fields, cached on disk) and the DART world are built once and not
timed; the timed part is `run_static`'s own clock (RunResult.driver_seconds).
The harness (options, pinning, timed runs, profile) is benchmarks/_timing.py.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)


def main(argv=None) -> int:
    ap = _timing.parser(__doc__, repeats=7)
    ap.add_argument("--step-deg", type=float, default=0.5)
    ap.add_argument("--friction", type=float, default=None,
                    help="friction for every contact (default: each contact's own, as anklec run)")
    args = ap.parse_args(argv)
    _timing.pin_one_core()

    from backends.dart.static import run_static

    s = _timing.build(args.spec, world=True)
    print(_timing.machine_line())
    print(f"compile {s.compile_seconds:.2f} s, force model + world {s.build_seconds:.2f} s "
          f"({s.n_fibers} fibers, {s.n_samples} contact samples in {s.n_sides} sides)")

    def once():
        return run_static(s.model, args.protocol, force_model=s.force_model, dart_model=s.dart_model,
                          step_deg=args.step_deg, friction=args.friction)

    once()  # warm-up (imports, caches)
    t = _timing.time_runs(once, args.repeats)
    res = t.last
    steps = len(res.loads)
    iters = sum(r["iterations"] for r in res.loads)
    print(f"{args.protocol} at {args.step_deg} deg steps: {steps} load steps, {iters} Newton iterations, "
          f"max residual {max(r['residual'] for r in res.loads):.2e}")
    print(f"driver seconds: median {t.wall_median:.3f}, min {min(t.wall):.3f}, "
          f"max {max(t.wall):.3f} over {t.runs} runs; CPU seconds median {t.cpu_median:.3f} "
          f"(load average {os.getloadavg()[0]:.1f})")
    print("\n".join(_timing.end_values(res, ligaments=("ATiF",))))
    if args.profile:
        print(_timing.profile(once))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

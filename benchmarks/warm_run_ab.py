"""Benchmark: the warm `anklec run` of this tree against another checkout, interleaved (A/B on a busy machine).

    .venv/bin/python benchmarks/warm_run_ab.py --base DIR [--pairs 5] [--spec specs/refined.ankle]
                                               [--pin 0] [--no-figures]

DIR is another checkout of the project (e.g. `git archive COMMIT | tar -x -C DIR`), run with this venv
through PYTHONPATH. Copy this tree's compiled kernels (anklelang/physics/__pycache__/*.nb[ic]) into it
when the kernel files are the same, or it compiles them first. One untimed run each fills the caches.
Then the two alternate (ABBA...). Each run prints the wall, the CPU of the command and its children,
the parent's parts from summary.json "time", and bench_targets' quiet 2-core estimate. At the end every
CSV and PNG of the last pair is compared byte for byte (report.html differs by its time stamp and the
driver seconds).

On a loaded machine the wall says little; the CPU seconds and the estimate are the measure.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)

import argparse  # noqa: E402
import filecmp  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from bench_targets import quiet_estimate  # noqa: E402

ROOT = _timing.ROOT
ANKLEC = Path(sys.executable).parent / "anklec"


def one_run(env_extra: dict, args, out: Path) -> tuple[float, float, dict]:
    """(wall s, CPU s of the command and its children, summary.json "time") of one warm run."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = ([] if args.pin is None else ["taskset", "-c", args.pin]) + \
        [str(ANKLEC), "run", args.spec, "-p", args.protocol, "-o", str(out)] + (["--no-figures"] * args.no_figures)
    r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, **env_extra), capture_output=True, text=True)
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    cpu = r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime
    return wall, cpu, json.loads((out / "summary.json").read_text()).get("time", {})


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the other checkout (put first on PYTHONPATH)")
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--spec", default="specs/refined.ankle")
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--pin", default=None, help="taskset CPU list for every run (e.g. 0)")
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
    sides = {"base": {"PYTHONPATH": str(Path(args.base).resolve())}, "this": {}}
    tmp = Path(tempfile.mkdtemp(prefix="warm-ab-"))
    runs: dict[str, list] = {k: [] for k in sides}
    load0 = os.getloadavg()[0]
    for name, env in sides.items():
        one_run(env, args, tmp / name)  # fills the IR, contact-geometry and symbol caches
    for i in range(args.pairs):
        for name in (list(sides) if i % 2 == 0 else list(sides)[::-1]):
            runs[name].append(one_run(sides[name], args, tmp / name))
    load1 = os.getloadavg()[0]
    med = statistics.median
    for name, rs in runs.items():
        parts = {k: med([r[2][k]["cpu_s"] for r in rs if k in r[2]]) for k in rs[0][2]}
        split = ", ".join(f"{k} {v:.3f}" for k, v in parts.items())
        est = [quiet_estimate(r[2]) for r in rs]
        est_text = f"; quiet 2-core estimate {med(est):.2f}" if None not in est else ""
        print(f"{name}: wall {med([r[0] for r in rs]):.2f} s, CPU {med([r[1] for r in rs]):.2f} s "
              f"(medians of {len(rs)}); parent CPU {med([sum(v['cpu_s'] for v in r[2].values()) for r in rs]):.3f}: "
              f"{split}{est_text}")
    files = sorted(p.name for p in (tmp / "base").iterdir() if p.suffix in (".csv", ".png"))
    differ = [f for f in files if not filecmp.cmp(tmp / "base" / f, tmp / "this" / f, shallow=False)]
    print(f"{len(files)} CSV/PNG files compared: " + (f"DIFFER: {', '.join(differ)}" if differ else "all identical"))
    print(f"load {load0:.1f} -> {load1:.1f}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())

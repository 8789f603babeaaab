"""The timing harness shared by benchmarks/bench_static.py and bench_dynamic.py.

Import this module before numpy (it limits BLAS to one thread through the
environment).  It provides the common command-line options, CPU pinning, the
machine line, compiling the spec and building its force model (untimed), the
repeated timed runs (the driver's own wall clock plus the process's CPU time),
the end-of-protocol values and the `--profile` table.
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
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Callable  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SPEC = ROOT / "specs" / "refined.ankle"


def parser(doc: str, *, repeats: int) -> argparse.ArgumentParser:
    """--spec, --protocol, --repeats, --profile; the benchmark adds its own options."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--spec", default=str(DEFAULT_SPEC))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--repeats", type=int, default=repeats)
    ap.add_argument("--profile", action="store_true", help="print the top functions of one run")
    return ap


def pin_one_core() -> None:
    """Run on the last core this process may use (no-op where affinity is not available)."""
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    except (AttributeError, OSError):
        pass


def machine_line(*, load: bool = False) -> str:
    line = (f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
            f"python {platform.python_version()}")
    return line + (f", load average {os.getloadavg()[0]:.1f}" if load else "")


@dataclass
class Setup:
    """The compiled model and its force model (and DART world, if asked for), with build times."""
    model: Any
    force_model: Any
    dart_model: Any = None
    compile_seconds: float = 0.0
    build_seconds: float = 0.0

    @property
    def n_fibers(self) -> int:
        return len(self.force_model.f_L0)

    @property
    def n_samples(self) -> int:
        return sum(len(s.local_points) for s in self.force_model.sides)

    @property
    def n_sides(self) -> int:
        return len(self.force_model.sides)


def build(spec: str, *, world: bool = False) -> Setup:
    """Compile `spec` and build its force model (+ the DART world without meshes); not timed."""
    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel

    t0 = time.perf_counter()
    model = compile_file(spec)
    t1 = time.perf_counter()
    fm = ForceModel(model)
    dm = None
    if world:
        from backends.dart.world import build_world

        dm = build_world(model, meshes=False)
    t2 = time.perf_counter()
    return Setup(model, fm, dm, t1 - t0, t2 - t1)


def cpu_timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """fn() and the CPU seconds this process spent in it."""
    c0 = time.process_time()
    res = fn()
    return res, time.process_time() - c0


@dataclass
class Timings:
    """Driver wall seconds (RunResult.driver_seconds) and process CPU seconds per run."""
    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    last: Any = None  # the RunResult of the last run

    @property
    def runs(self) -> int:
        return len(self.wall)

    @property
    def wall_median(self) -> float:
        return statistics.median(self.wall)

    @property
    def cpu_median(self) -> float:
        return statistics.median(self.cpu)


def time_runs(once: Callable[[], Any], repeats: int) -> Timings:
    """Call `once()` (returning a RunResult) `repeats` times; its driver seconds and CPU seconds."""
    t = Timings()
    for _ in range(repeats):
        res, cpu = cpu_timed(once)
        t.wall.append(res.driver_seconds)
        t.cpu.append(cpu)
        t.last = res
    return t


def count_solves() -> dict:
    """Count the static solves and their Newton iterations from here on (StaticSolver.solve wrapped):
    the returned dict's "solves" and "iterations" grow; reset them between runs."""
    import backends.dart.static_solver as ss

    counts = {"solves": 0, "iterations": 0}
    solve = ss.StaticSolver.solve

    def counted(self, R, p, free):
        out = solve(self, R, p, free)
        counts["solves"] += 1
        counts["iterations"] += out[3]
        return out

    ss.StaticSolver.solve = counted
    return counts


def end_values(res, bones=("talus", "fibula"), ligaments=()) -> list[str]:
    """'  talus yaw at end: ... deg' etc. for the bones/ligaments the model has, then the moment."""
    lines = []
    for bone in bones:
        try:
            lines.append(f"  {bone} yaw at end: {res.value(bone, 'yaw'):.2f} deg")
        except KeyError:
            pass
    for lig in ligaments:
        try:
            lines.append(f"  {lig} force at end: {res.value(lig, 'force'):.1f} N")
        except KeyError:
            pass
    lines.append(f"  moment at end: {res.value(None, 'moment'):.2f} Nm")
    return lines


def profile(fn: Callable[[], Any], top: int = 15) -> str:
    """The `top` functions by own time of one call of fn()."""
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(top)
    return s.getvalue()

"""Benchmark: the targets of issue 16, each measured now beside its baseline, in one run.

    .venv/bin/python benchmarks/bench_targets.py [--samples 6] [--skip-compile] [--rows run,static,...]

Rows (baseline = the issue's measurement before the work, 2-core machine):

  run      warm `anklec run SPEC -p ER30` (SPEC: --run-spec, default specs/optimized.ankle; a subprocess, after one untimed run that
           fills the caches); where the time went, from the run's summary.json (the parent's parts,
           the figure workers' drawing CPU), and the wall on two idle cores estimated from them
           (`quiet_estimate`: the CPU on the critical path, for a loaded machine)
  check    warm `anklec check specs/refined.ankle` (IR and joint-gap caches filled by an untimed run)
  compile  the first run's kernel compilation: `python -m anklelang.kernel_cache --force` into an
           empty NUMBA_CACHE_DIR (what `make install` now does, with a message)
  static   the static driver on ER30 (in this process, force model built once), median CPU of 3
  sample   sensitivity samples of specs/refined.ankle's `sensitivity` study (--samples rows drawn at
           random from its 1000-row design, one process, warm), CPU per sample beside one solve of its
           protocol (ER30_sens; benchmarks/sample_cost.py separates a sample's parts); the
           1000-sample wall on 2 idle cores is projected from its CPU (not run: ~20 min)
  dynamic  the dynamic driver on ER30 with friction 0.05 (in this process, force model built once), one run
  diagnose benchmarks/concealed_effects.py case `none` (the refined spec's truth recorded with noise, the
           four chapter-4 cases, one held out, 10 deg steps, 3 mm contact samples), then one `anklec
           diagnose` of those recordings alone with the same options (the row's value); minutes of CPU:
           only with --rows diagnose or all
  suite    `make test` in a fresh clone of this repository's HEAD (venv, install with the kernel
           compile, pytest); ~8 min on 2 idle cores: only with --rows suite or all

Wall seconds depend on the other processes on the machine; CPU seconds (this process and its
waited children) much less: the load average is printed with every row (at its end).  The row
`run` also times the command pinned to one core (`taskset -c 0`: the figure processes then share
the parent's core, the wall of a 1-core machine).  docs/performance.md lists every row's command.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

ROOT = _timing.ROOT
SPEC = str(ROOT / "specs" / "refined.ankle")
RUN_SPEC = str(ROOT / "specs" / "optimized.ankle")  # the warm-run row's spec since session 6
BIN = Path(sys.executable).parent

# (what, baseline text, baseline seconds, target seconds, unit) from the issue
BASELINES = {
    "run": ("warm `anklec run SPEC -p ER30`", 6.0, 2.5, "s wall"),
    "check": ("warm `anklec check SPEC`", 11.4, None, "s CPU (baseline: session 4, before the gap cache)"),
    "compile": ("first run's kernel compilation", 45.0, 10.0, "s CPU (or at install)"),
    "static": ("static ER30 driver", 0.36, 0.15, "s CPU (moonshot)"),
    "sample": ("CPU per sensitivity sample", 2.37, None, "s CPU (target <= 1.5 x one solve)"),
    "dynamic": ("dynamic ER30 with friction 0.05", 25.0, 10.0, "s CPU (baseline: issue 15)"),
    "diagnose": ("one `anklec diagnose`, 4 cases, one held out", 250.0, 120.0, "s wall (baseline: 250-370)"),
    "suite": ("`make test` from a fresh clone", 618.0, 480.0, "s wall (baseline: 10.3 min quiet)"),
}
DEFAULT_ROWS = ("run", "check", "compile", "static", "sample", "dynamic")  # the long rows only when named


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed_subprocess(cmd: list[str], env=None) -> tuple[float, float, subprocess.CompletedProcess]:
    c0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return wall, cpu, proc


def row_run(args) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench-run-"))
    cmd = [str(BIN / "anklec"), "run", args.run_spec, "-p", "ER30", "-o", str(out)]
    _timed_subprocess(cmd)  # fills the IR, distance-field and kernel caches
    walls, cpus, parts, to_table, quiet, after, drawing = [], [], None, [], [], [], []
    for _ in range(args.repeats):
        wall, cpu, _p = _timed_subprocess(cmd)
        walls.append(wall)
        cpus.append(cpu)
        parts = json.loads((out / "summary.json").read_text()).get("time", {})
        quiet.append(quiet_estimate(parts))
        # the table and the summary are printed before the figures are waited for and the report written
        after.append(sum(parts.get(k, {}).get("wall_s", 0.0) for k in ("figures", "report")))
        to_table.append(wall - after[-1])
        drawing.append(parts.get("figures", {}).get("workers_cpu_s") or [0.0])
    split = ", ".join(f"{k} {v['wall_s']:.2f}/{v['cpu_s']:.2f}" for k, v in parts.items())
    parent = sum(v["cpu_s"] for v in parts.values())
    quiet = statistics.median(quiet) if None not in quiet else None
    pinned = []
    if hasattr(os, "sched_setaffinity"):  # the same command on one core (figure processes included)
        for _ in range(args.repeats):
            pinned.append(_timed_subprocess(["taskset", "-c", "0"] + cmd)[0])
    one_core = f"; pinned to one core: {statistics.median(pinned):.2f} s wall" if pinned else ""
    return {"wall": statistics.median(walls), "cpu": statistics.median(cpus),
            "note": (f"median of {args.repeats} (walls {', '.join(f'{w:.2f}' for w in walls)}); the table printed after "
                     f"{statistics.median(to_table):.2f} s wall, then figures and report {statistics.median(after):.2f} s "
                     f"wall (the figure workers' drawing CPU, busier / both: {statistics.median(max(d) for d in drawing):.2f}"
                     f" / {statistics.median(sum(d) for d in drawing):.2f} s); "
                     f"last run's parts wall/CPU s: {split}; parent CPU in the parts {parent:.2f}"
                     + (f"; quiet 2-core estimate (CPU on the critical path, median) {quiet:.2f} s" if quiet else "")
                     + one_core)}


def quiet_estimate(parts: dict) -> float | None:
    """The wall of the warm run on two idle cores, from its CPU seconds (summary.json "time"): the parent's
    CPU up to the driver's end (its parts are sequential), then the figures: the busier worker, or the
    workers' and the parent's CPU of that stretch (tables, report) over two cores if that is more."""
    workers = parts.get("figures", {}).get("workers_cpu_s")
    if not workers or "interpreter" not in parts:
        return None
    serial = ("interpreter", "start-up", "spec", "kernel compile", "setup", "driver")
    beside = ("tables", "report", "figures")
    before = sum(parts[k]["cpu_s"] for k in serial if k in parts)
    after = sum(parts[k]["cpu_s"] for k in beside if k in parts)
    return before + max(max(workers), (sum(workers) + after) / 2)


def row_check(args) -> dict:
    cmd = [str(BIN / "anklec"), "check", SPEC]
    _timed_subprocess(cmd)  # fills the IR and joint-gap caches
    walls, cpus = [], []
    for _ in range(args.repeats):
        wall, cpu, _p = _timed_subprocess(cmd)
        walls.append(wall)
        cpus.append(cpu)
    cpu = statistics.median(cpus)
    return {"wall": statistics.median(walls), "cpu": cpu, "value": cpu, "note": f"median of {args.repeats}"}


def row_compile(args) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        wall, cpu, proc = _timed_subprocess([sys.executable, "-m", "anklelang.kernel_cache", "--force"], env)
    last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
    return {"wall": wall, "cpu": cpu, "value": cpu, "note": f"at install / `make kernels`; {last}"}


def row_static(args) -> dict:
    from backends.dart.static import run_static

    s = _timing.build(SPEC, world=True)

    def once():
        return run_static(s.model, "ER30", force_model=s.force_model, dart_model=s.dart_model)

    once()
    t = _timing.time_runs(once, 3)
    return {"wall": t.wall_median, "cpu": t.cpu_median, "value": t.cpu_median,
            "note": f"{len(t.last.loads)} load steps, {sum(r['iterations'] for r in t.last.loads)} Newton iterations"}


def row_sample(args) -> dict:
    from anklelang.compiler import compile_file
    from anklelang.studies.doe import maximin_lhs
    from anklelang.studies.evaluator import EvaluatorRef
    from anklelang.studies.execute import Task, evaluate_task
    from anklelang.studies.sensitivity import SAMPLE_STATIC_OPTIONS, study_variables
    from backends.dart import simulate

    model = compile_file(SPEC)
    study = model.study("sensitivity")
    proto = study.protocols[0]
    ref = EvaluatorRef("anklelang.studies.model_eval:model_evaluator",
                       {"model_json": model.to_json(), "responses": list(study.responses),
                        "protocols": list(study.protocols), "driver": "static",
                        "static_options": SAMPLE_STATIC_OPTIONS})  # as `anklec study` runs it
    # --samples rows drawn at random from the design the study runs (1000 samples, the study's seed
    # and annealing budget; sample_cost.py draws them the same way), not a design of --samples rows
    from sample_cost import pick_rows

    n = int(study.options.get("samples", 1000))
    design = maximin_lhs(n, study_variables(study), int(study.options.get("seed", 0)))
    picked = pick_rows(n, args.samples, 0)
    rows = [design.rows()[i] for i in picked]
    spare = next(i for i in range(n) if i not in picked)
    evaluate_task(ref, Task(spare, design.rows()[spare]))  # warm: evaluator built, kernels and meshes loaded
    walls, cpus, failed, parts = [], [], 0, {}
    for i, p in zip(picked, rows):
        rec, cpu = _timing.cpu_timed(lambda: evaluate_task(ref, Task(i, p)))
        walls.append(rec.seconds)
        cpus.append(cpu)
        failed += rec.status != "ok"
        for k in ("simulate", "variant", "responses"):
            parts[k] = parts.get(k, 0.0) + rec.cpu.get(k, 0.0) / args.samples
    simulate(model, proto)  # warm
    solve_cpu = statistics.median(_timing.cpu_timed(lambda: simulate(model, proto))[1] for _ in range(3))
    per = statistics.mean(cpus)
    # a few rows cannot decide the 1.5x line: a sample's solve path varies 0.3-0.8 s (1-4 snap-throughs, one of
    # the 1000 took 10.7 s), so the mean of 6 has a standard error of ~0.1 s (session 14's quiet study: 6-row
    # means of its own samples range 0.33-0.54 s, 5-95 %), and here the geometry memo starts cold (0.06 s a
    # variant against 0.016 after a worker's first ~300 samples).  The measure is the whole study's
    # CPU over its samples (docs/performance.md, "Session 15 (diagspeed)"); this row says where a sample goes.
    se = statistics.stdev(cpus) / len(cpus) ** 0.5 if len(cpus) > 1 else float("nan")
    return {"wall": statistics.mean(walls), "cpu": per, "value": per,
            "note": (f"{args.samples} random rows of the {n}-sample design ({failed} failed; per sample "
                     + ", ".join(f"{k} {v:.2f}" for k, v in parts.items()) + f"; mean {per:.3f} +- {se:.3f} s (1 SE)); "
                     f"one {proto} solve of the spec itself (median of 3): {solve_cpu:.2f} s CPU -> ratio "
                     f"{per / solve_cpu:.2f} +- {se / solve_cpu:.2f} (a few rows, cold memo: the 1000-sample study's "
                     f"CPU over its samples is the measure); 1000 samples on 2 idle cores "
                     f"~{1000 * per / 2:.0f} s projected from the CPU")}


def row_dynamic(args) -> dict:
    from backends.dart.dynamic import run_dynamic

    s = _timing.build(SPEC)

    def once():
        return run_dynamic(s.model, "ER30", friction=0.05, force_model=s.force_model)

    t = _timing.time_runs(once, 1)
    res = t.last
    return {"wall": t.wall_median, "cpu": t.cpu_median, "value": t.cpu_median,
            "note": f"max KE/IE {res.energy_ratio_max:.4f}; {res.notes[-1] if res.notes else ''}"}


def diagnose_command(rec: Path, out: Path) -> list[str]:
    """`anklec diagnose` with the harness's options, read from tests/concealed_cases.py (the proof tier's set-up,
    which the harness uses: its step, contact sampling, held-out case, one site per pair, the options' 2
    workers), so the row times the diagnosis the harness made and not another one when that set-up changes."""
    sys.path.insert(0, str(ROOT / "tests"))
    import concealed_cases as T

    return [str(BIN / "anklec"), "diagnose", T.REFINED, "--data", str(rec), "--holdout", ",".join(T.HOLDOUT), "-o", str(out), "--step-deg", f"{T.STEP_DEG:g}", "--contact-resolution",
            f"{T.CONTACT_RES:g}", "--sites", "1", "--workers", "2"]


def row_diagnose(args) -> dict:
    """The harness as sessions 3-14 timed it (benchmarks/concealed_effects.py none: the truth compiled and
    recorded, then the diagnosis and its report), then `anklec diagnose` alone on the recordings it wrote,
    with the harness's options: the command the issue's row names.  The two diagnosis.json must agree (but
    for their timings and paths): else the row fails."""
    out = Path(tempfile.mkdtemp(prefix="bench-diagnose-"))
    wall_h, cpu_h, proc = _timed_subprocess([sys.executable, "benchmarks/concealed_effects.py", "--out", str(out),
                                             "none"])
    last = [ln for ln in proc.stdout.strip().splitlines() if ln.strip()][-1:] or [""]
    rec, cli = out / "none" / "recordings.csv", out / "cli"
    wall, cpu, _p = _timed_subprocess(diagnose_command(rec, cli))
    a, b = (json.loads((d / "diagnosis.json").read_text()) for d in (out / "none" / "out", cli))
    skip = {"seconds", "spec", "data", "search_steps"}
    same = {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}
    if not same:
        raise SystemExit(f"bench diagnose: `anklec diagnose` and the harness disagree ({out})")
    return {"wall": wall, "cpu": cpu, "value": wall,
            "note": (f"`anklec diagnose` alone {wall:.1f} s wall, {cpu:.1f} s CPU, {b['verdict']}, {b['runs']} runs, "
                     f"diagnosis.json = the harness's; the harness (case `none`, truth recorded first, as sessions "
                     f"3-14 timed it) {wall_h:.1f} s wall, {cpu_h:.1f} s CPU; {last[0][:120]}")}


def row_suite(args) -> dict:
    """`make test` in a fresh clone of HEAD (a temporary folder; the pip cache of the machine is used)."""
    with tempfile.TemporaryDirectory(prefix="bench-suite-") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        c0, t0 = _children_cpu(), time.perf_counter()
        proc = subprocess.run(["make", "test"], cwd=clone, capture_output=True, text=True)
        wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    tail = [ln for ln in proc.stdout.strip().splitlines() if ln.strip()][-1:] or [""]
    compiled = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "kernels compiled" in ln][-1:] or [""]
    return {"wall": wall, "cpu": cpu, "value": wall,
            "note": f"exit {proc.returncode}; {tail[0][:160]}; {compiled[0][:120]}"}


ROWS = {"run": row_run, "check": row_check, "compile": row_compile, "static": row_static, "sample": row_sample,
        "dynamic": row_dynamic, "diagnose": row_diagnose, "suite": row_suite}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=",".join(DEFAULT_ROWS),
                    help=f"comma-separated subset of {', '.join(ROWS)}, or `all` (default: {', '.join(DEFAULT_ROWS)})")
    ap.add_argument("--samples", type=int, default=6, help="sensitivity samples timed (row 'sample')")
    ap.add_argument("--repeats", type=int, default=3, help="timed warm runs (rows 'run', 'check')")
    ap.add_argument("--skip-compile", action="store_true", help="leave out the ~1 min compile row")
    ap.add_argument("--run-spec", default=RUN_SPEC, help="the spec of row 'run' (default specs/optimized.ankle, "
                                                          "as in docs/performance.md since session 6)")
    args = ap.parse_args(argv)
    names = list(ROWS) if args.rows.strip() == "all" else [r.strip() for r in args.rows.split(",") if r.strip()]
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        ap.error(f"unknown row(s) {', '.join(unknown)}; rows: {', '.join(ROWS)}")
    if args.skip_compile and "compile" in names:
        names.remove("compile")
    print(_timing.machine_line())
    print(f"{'row':8} {'baseline':>9} {'target':>7} {'now wall':>9} {'now CPU':>8} {'ratio':>6} {'load':>5}  what")
    for name in names:
        what, base, target, unit = BASELINES[name]
        load0 = os.getloadavg()[0]
        r = ROWS[name](args)
        value = r.get("value", r["wall"])
        ratio = base / value if value else float("nan")
        tgt = f"{target:g}" if target is not None else "-"
        print(f"{name:8} {base:9.2f} {tgt:>7} {r['wall']:9.2f} {r['cpu']:8.2f} {ratio:5.1f}x "
              f"{max(load0, os.getloadavg()[0]):5.1f}  {what} [{unit}]; {r['note']}; load {load0:.1f} -> "
              f"{os.getloadavg()[0]:.1f}", flush=True)
    print("ratio = baseline / now (now = wall for 'run', 'diagnose' and 'suite', CPU for the others); "
          "load = the larger 1-min load average at the row's start and end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

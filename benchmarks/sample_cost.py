"""Where a study sample's CPU goes: in a study worker, vs the same variant solved alone, vs one solve.

    .venv/bin/python benchmarks/sample_cost.py                       # 48 random rows of the 1000-sample design
    .venv/bin/python benchmarks/sample_cost.py --rows 60 --pick-seed 1 --json out.json
    taskset -c 0 nice -n 10 .venv/bin/python benchmarks/sample_cost.py --rows 48

Why: issue 16 asks that a sensitivity sample cost at most 1.5x one solve of its protocol; the
1000-sample study (`anklec study specs/refined.ankle sensitivity --samples 1000`) measured 1.58x
(docs/performance.md, session 11) and earlier sessions put the excess on the variants' own solve
paths, never separated cleanly.  This settles it for a random subset of the study's own design
(`maximin_lhs(N)` with the study's seed and default annealing budget, the rows `anklec study
--samples N` runs):

  (a) each row evaluated by a real study worker (the study's `Runner`, one spawned worker
      process, `evaluate_task` as a study runs it): the sample's CPU as the worker books it,
      and the whole worker process's CPU (its rusage once joined: set-up, IPC, pickling);
  (b) the same variant in this process, warm kernels: building the variant (`with_params`),
      its force model and world, and the static driver alone (`rows="last"`, what a sample reads,
      with the study's `SAMPLE_STATIC_OPTIONS`),
      with its Newton iterations and snap-throughs;
  the baseline: the spec itself, its protocol's driver alone (`rows="last"`; default options and the
      study's, median of --repeats) and the full `simulate` (set-up and all rows: `anklec run`'s solve).

Prints one line per row, then means and medians of (a), (b) and (a)-(b) (the per-sample overhead),
and the ratios: (a) vs the baseline solve, and (a) vs each sample's own solve alone.  The answers
of (a) and (b) are compared (the same path: difference 0).  Pin it (`taskset -c 0`) and give the
load average; the worker inherits the pinning.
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
import time  # noqa: E402


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _proc_cpu(pid: int) -> float:
    """CPU seconds (user + system) a live process has used so far (Linux /proc; clock ticks)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _worker_cpu(runner) -> float:
    """The CPU so far of the runner's (one) pool worker."""
    return sum(_proc_cpu(pid) for pid in runner._pool._processes)


def _stats(xs: list[float]) -> str:
    return f"mean {statistics.mean(xs):.3f}, median {statistics.median(xs):.3f}"


def pick_rows(n: int, k: int, seed: int) -> list[int]:
    """k distinct design rows of n, chosen by a seeded generator (sorted)."""
    import numpy as np

    return sorted(int(i) for i in np.random.default_rng(seed).choice(n, size=min(k, n), replace=False))


def alone(model, proto: str, counts: dict, **options) -> dict:
    """A model's force model, world and static driver (rows 'last', `options`) in this process, each timed."""
    from anklelang.physics.forces import ForceModel
    from backends.dart.static import run_static
    from backends.dart.world import build_world

    c0 = time.process_time()
    fm = ForceModel(model)
    dm = build_world(model, meshes=False)
    c1 = time.process_time()
    counts.update(solves=0, iterations=0)
    res = run_static(model, proto, force_model=fm, dart_model=dm, rows="last", **options)
    c2 = time.process_time()
    return {"setup": c1 - c0, "driver": c2 - c1, "iterations": counts["iterations"],
            "snaps": sum(n.startswith("snap-through") for n in res.notes), "result": res}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(_timing.DEFAULT_SPEC))
    ap.add_argument("--study", default="sensitivity")
    ap.add_argument("--samples", type=int, default=1000, help="design size N (the study's --samples)")
    ap.add_argument("--rows", type=int, default=48, help="how many design rows to measure (random subset)")
    ap.add_argument("--pick-seed", type=int, default=0, help="seed of the subset's choice")
    ap.add_argument("--only", default="", help="these rows instead (comma-separated)")
    ap.add_argument("--repeats", type=int, default=5, help="runs of the baseline solve (median)")
    ap.add_argument("--json", help="write every number here")
    args = ap.parse_args(argv)

    from anklelang.compiler import compile_file
    from anklelang.studies.doe import maximin_lhs
    from anklelang.studies.evaluator import EvaluatorRef
    from anklelang.studies.execute import Task
    from anklelang.studies.sensitivity import SAMPLE_STATIC_OPTIONS, study_variables
    from backends.dart import simulate

    load0 = os.getloadavg()
    model = compile_file(args.spec)
    study = model.study(args.study)
    proto = study.protocols[0]
    design = maximin_lhs(args.samples, study_variables(study), int(study.options.get("seed", 0)))
    rows = design.rows()
    idx = [int(x) for x in args.only.split(",")] if args.only else pick_rows(args.samples, args.rows, args.pick_seed)
    ref = EvaluatorRef("anklelang.studies.model_eval:model_evaluator",
                       {"model_json": model.to_json(), "responses": list(study.responses),
                        "protocols": list(study.protocols), "driver": "static",
                        "static_options": SAMPLE_STATIC_OPTIONS})  # as `anklec study` runs it
    print(_timing.machine_line(load=True), f"; {args.spec} study {args.study}, N = {args.samples}, "
          f"{len(idx)} rows: {','.join(map(str, idx))}", flush=True)

    # (b)'s solve counter and the baseline, in this process
    counts = _timing.count_solves()
    alone(model, proto, counts)  # warm: kernels loaded, geometry caches read
    base = [alone(model, proto, counts) for _ in range(args.repeats)]
    base_all = []
    for _ in range(args.repeats):
        _, c = _timing.cpu_timed(lambda: simulate(model, proto))
        base_all.append(c)
    b_driver = statistics.median(b["driver"] for b in base)
    b_study = statistics.median(alone(model, proto, counts, **SAMPLE_STATIC_OPTIONS)["driver"]
                                for _ in range(args.repeats))
    b_full = statistics.median(base_all)
    print(f"baseline {proto} of the spec: driver alone (rows 'last') {b_driver:.3f} s CPU, "
          f"{base[0]['iterations']} iterations, {base[0]['snaps']} snap-throughs; "
          f"full simulate (set-up, rows 'all') {b_full:.3f} s CPU; the driver with the study's options "
          f"{SAMPLE_STATIC_OPTIONS} {b_study:.3f} s (medians of {args.repeats})", flush=True)

    # (a) one study worker, warmed by a design row not measured (its set-up, mesh loads and first
    # variant are booked apart, as a study worker's first sample);
    # the rows alternate between it and (b) so that both see the same load and the same memo history
    from anklelang.studies.execute import Runner

    ch0, p0 = _children_cpu(), time.process_time()
    runner = Runner(ref, workers=1)
    got: list = []
    spare = next(i for i in range(len(rows)) if i not in idx)
    runner.run([Task(spare, rows[spare])], got.append)
    parent_cpu = time.process_time() - p0
    alone(model.with_params(rows[spare]), proto, counts, **SAMPLE_STATIC_OPTIONS)  # the same warm-up here
    warm_rec = got.pop()
    w0 = _worker_cpu(runner)  # after its imports, set-up and warm-up sample
    table, worst = [], 0.0
    for i in idx:
        p0 = time.process_time()
        runner.run([Task(i, rows[i])], got.append)
        parent_cpu += time.process_time() - p0
        rec = got.pop()
        c0 = time.process_time()
        variant = model.with_params(rows[rec.index])
        var_cpu = time.process_time() - c0
        b = alone(variant, proto, counts, **SAMPLE_STATIC_OPTIONS)  # the study's options
        res = b.pop("result")
        diff = max(abs(res.value(*_key(k)) - v) for k, v in rec.responses.items()) if rec.status == "ok" else float("nan")
        worst = max(worst, diff)
        a = rec.cpu.get("total", float("nan"))
        own = var_cpu + b["setup"] + b["driver"]
        row = {"index": rec.index, "status": rec.status, "reason": rec.reason, "a_total": a, "a_simulate": rec.cpu.get("simulate"), "a_variant": rec.cpu.get("variant"),
               "b_variant": var_cpu, **b, "b_own": own, "overhead": a - own, "response_diff": diff}
        table.append(row)
        print(f"row {rec.index}: (a) {a:.3f} s | (b) variant {var_cpu:.3f} + set-up {b['setup']:.3f} + driver "
              f"{b['driver']:.3f} = {own:.3f} s ({b['iterations']} iterations, {b['snaps']} snap-throughs) | "
              f"(a)-(b) {a - own:+.3f} | driver/baseline {b['driver'] / b_driver:.2f} | answers differ by {diff:.3g}",
              flush=True)
    w1 = _worker_cpu(runner)
    runner.close()
    worker_cpu = _children_cpu() - ch0
    bad = [r for r in table if r["status"] != "ok"]
    if bad:
        print(f"{len(bad)} failed samples: " + "; ".join(f"{r['index']}: {r['reason']}" for r in bad))
    A = [r["a_total"] for r in table if r["status"] == "ok"]
    beyond = (w1 - w0 - sum(r["a_total"] for r in table if r["status"] == "ok")) / len(A)
    table = [r for r in table if r["status"] == "ok"]
    own = [r["b_own"] for r in table]
    drv = [r["driver"] for r in table]
    over = [r["overhead"] for r in table]
    load1 = os.getloadavg()
    lines = [
        f"{len(table)} rows; load average {load0[0]:.1f} -> {load1[0]:.1f}; largest answer difference (a) vs (b) {worst:.3g}",
        f"(a) sample CPU in the worker: {_stats(A)} s (variant {_stats([r['a_variant'] for r in table])}); "
        f"the worker process beyond its samples' own CPU: {beyond:+.4f} s a sample (IPC, pickling, the pool's "
        f"threads; /proc, 10 ms ticks: {w1 - w0:.2f} s over the rows); worker CPU {worker_cpu:.2f} s in all, {w0:.2f} s of it start-up "
        f"(imports, set-up {warm_rec.cpu.get('setup', 0):.2f} s, warm-up sample); the parent {parent_cpu / len(A):.4f} s a sample",
        f"(b) alone: variant {_stats([r['b_variant'] for r in table])}, set-up {_stats([r['setup'] for r in table])}, "
        f"driver {_stats(drv)}, all {_stats(own)} s",
        f"(a)-(b) per-sample overhead in the worker: {_stats(over)} s",
        f"baseline driver {b_driver:.3f} s, full simulate {b_full:.3f} s, driver with the study's options {b_study:.3f} s",
        f"ratios: (a) mean / baseline full simulate {statistics.mean(A) / b_full:.2f}, / baseline driver "
        f"{statistics.mean(A) / b_driver:.2f}, / baseline driver with the study's options {statistics.mean(A) / b_study:.2f}; (b) driver mean / baseline driver {statistics.mean(drv) / b_driver:.2f} "
        f"(median {statistics.median(drv) / b_driver:.2f}); (a) / own solve alone: mean of ratios "
        f"{statistics.mean(a / o for a, o in zip(A, own)):.3f}, ratio of means {sum(A) / sum(own):.3f}",
    ]
    print("\n".join(lines))
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": table, "baseline_driver": b_driver, "baseline_full": b_full,
                                               "baseline_driver_runs": [b["driver"] for b in base],
                                               "baseline_full_runs": base_all, "worker_cpu": worker_cpu,
                                               "parent_cpu": parent_cpu, "load": [load0[0], load1[0]],
                                               "summary": lines}, indent=1, default=float))
    return 0


def _key(text: str):
    """A response name as RunResult.value's (bone, quantity, input angle) arguments."""
    from anklelang.studies.responses import ResponseKey

    k = ResponseKey.parse(text)
    return k.bone, k.quantity, k.input_deg


if __name__ == "__main__":
    raise SystemExit(main())

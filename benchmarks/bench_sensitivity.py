"""Benchmark the sensitivity study: samples/s and scaling with the number of workers.

    python benchmarks/bench_sensitivity.py                       # refined spec, 1000 samples, 1 and 2 workers
    python benchmarks/bench_sensitivity.py --samples 40 --workers 1,2
    python benchmarks/bench_sensitivity.py --evaluator anklelang.studies.synthetic:study_linear --sleep 0.2
        (the study machinery alone, with a stand-in that takes 0.2 s per sample)

Each worker count runs the study from scratch in a fresh directory (no resume) and
the table printed at the end is what docs/performance.md ("Studies") quotes.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--study", default="sensitivity")
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--evaluator", help="module:factory instead of the simulator (machinery only)")
    ap.add_argument("--sleep", type=float, default=0.0, help="seconds per sample for the stand-in evaluator")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)

    from anklelang.compiler import check_file
    from anklelang.studies.evaluator import EvaluatorRef
    from anklelang.studies.sensitivity import SAMPLE_STATIC_OPTIONS, run_sensitivity

    t0 = time.perf_counter()
    model, diags = check_file(args.spec)
    if model is None:
        print("\n".join(d.render() for d in diags), file=sys.stderr)
        return 1
    compile_s = time.perf_counter() - t0
    study = model.study(args.study)
    if args.evaluator:
        ref = EvaluatorRef(args.evaluator, {"responses": list(study.responses),
                                            "variables": [v.path for v in study.variables],
                                            **({"sleep": args.sleep} if args.sleep else {})})
        what = f"{args.evaluator} (sleep {args.sleep:g} s)"
    else:
        ref = EvaluatorRef("anklelang.studies.model_eval:model_evaluator",
                           {"model_json": model.to_json(), "responses": list(study.responses),
                            "protocols": list(study.protocols), "driver": "static",
                            "static_options": SAMPLE_STATIC_OPTIONS})  # as `anklec study` runs it
        what = "static driver"
    rows = []
    for w in [int(x) for x in args.workers.split(",")]:
        out = Path(tempfile.mkdtemp(prefix=f"bench_sens_w{w}_"))
        t = time.perf_counter()
        res = run_sensitivity(study, ref, out, samples=args.samples, workers=w, progress=sys.stderr.isatty(),
                              figures=False)
        wall = time.perf_counter() - t
        rows.append({"workers": w, "samples": res.n, "ok": res.ok, "failed": res.failed, "wall_s": round(wall, 2),
                     "samples_per_s": round(res.n / wall, 3)})
        print(f"workers {w}: {res.n} samples ({res.failed} failed) in {wall:.1f} s = {res.n / wall:.3f} samples/s",
              file=sys.stderr)
        shutil.rmtree(out, ignore_errors=True)
    base = rows[0]["wall_s"]
    print(f"\n{args.spec} study {args.study}, evaluator: {what}; compile {compile_s:.1f} s\n")
    print("| workers | samples | failed | wall (s) | samples/s | speed-up |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['workers']} | {r['samples']} | {r['failed']} | {r['wall_s']:.1f} | {r['samples_per_s']:.3f} | "
              f"{base / r['wall_s']:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"spec": args.spec, "evaluator": what, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

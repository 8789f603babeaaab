"""Sensitivity samples in one process: CPU per sample, driver counts, answers saved or compared.

    .venv/bin/python benchmarks/sensitivity_samples.py --samples 24 --save before.json
    .venv/bin/python benchmarks/sensitivity_samples.py --samples 24 --only 0-7 --compare before.json
    .venv/bin/python benchmarks/sensitivity_samples.py --samples 24 --option snap_stall_pace=0 --save off.json

Why: a change of the solver must leave a study's answers as they were (docs/performance.md,
"Session 8 (perf)"), and the CPU of a study sample is noisy on a shared machine.  This evaluates
the design rows of the spec's sensitivity study (`maximin_lhs(N, ...)` with the study's seed, the
rows `anklec study --samples N` runs) exactly as a study worker does (`model_evaluator`), pinned to
one core, and prints per sample the CPU, the static solves and Newton iterations, and with
`--compare` the largest response difference from a saved run and whether the iteration counts are
the same (an exact change keeps both).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402  (first: BLAS threads = 1 before numpy is imported)


def _rows(text: str, n: int) -> list[int]:
    if not text:
        return list(range(n))
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def _static_defaults(pairs: list[str]) -> None:
    """Make NAME=VALUE the static driver's default for NAME (StaticOptions subclassed with it)."""
    if not pairs:
        return
    import dataclasses

    import backends.dart.static as static

    base = static.StaticOptions
    fields = []
    for pair in pairs:
        name, _, value = pair.partition("=")
        if name not in base.__dataclass_fields__:
            raise SystemExit(f"--option: no static driver option {name!r}")
        default = base.__dataclass_fields__[name].default
        if isinstance(default, bool):
            parsed = value == "True"
        elif isinstance(default, (int, float)):
            parsed = type(default)(float(value))
        else:
            parsed = value
        fields.append((name, type(default), dataclasses.field(default=parsed)))
    static.StaticOptions = dataclasses.make_dataclass("StaticOptions", fields, bases=(base,))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(_timing.DEFAULT_SPEC))
    ap.add_argument("--study", default="sensitivity")
    ap.add_argument("--samples", type=int, default=24, help="design size N (the rows of a study of N samples)")
    ap.add_argument("--only", default="", help="rows to run, e.g. 0-7,12 (default all)")
    ap.add_argument("--save", help="write the answers, CPU and counts here (JSON)")
    ap.add_argument("--compare", help="a --save file of the same rows to compare with")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="a static driver option's default for this run (an arm of an A/B, e.g. "
                         "snap_stall_pace=0: descents run to their last pseudo step)")
    args = ap.parse_args(argv)
    _timing.pin_one_core()
    _static_defaults(args.option)

    from anklelang.compiler import compile_file
    from anklelang.studies.doe import maximin_lhs
    from anklelang.studies.model_eval import model_evaluator
    from anklelang.studies.sensitivity import SAMPLE_STATIC_OPTIONS, study_variables

    model = compile_file(args.spec)
    study = model.study(args.study)
    rows = maximin_lhs(args.samples, study_variables(study), int(study.options.get("seed", 0))).rows()
    counts = _timing.count_solves()
    # the study's static options, but for those an --option arm sets (explicit options would override it)
    named = {pair.partition("=")[0] for pair in args.option}
    evaluate = model_evaluator(model.to_json(), list(study.responses), list(study.protocols), "static",
                               {k: v for k, v in SAMPLE_STATIC_OPTIONS.items() if k not in named})
    evaluate(rows[-1])  # warm: kernels loaded, caches read
    old = json.loads(Path(args.compare).read_text()) if args.compare else {}
    print(_timing.machine_line(load=True))
    out, worst = {}, 0.0
    for i in _rows(args.only, args.samples):
        counts.update(solves=0, iterations=0)
        c0 = time.process_time()
        answers = evaluate(rows[i])
        cpu = time.process_time() - c0
        out[str(i)] = {"responses": answers, "cpu": cpu, **counts}
        line = f"sample {i}: {cpu:.3f} s CPU, {counts['solves']} solves, {counts['iterations']} Newton iterations"
        if str(i) in old:
            o = old[str(i)]
            diff = max(abs(answers[k] - o["responses"][k]) for k in answers)
            worst = max(worst, diff)
            line += (f"; saved {o['cpu']:.3f} s, {o['solves']} solves, {o['iterations']} iterations; "
                     f"largest response difference {diff:.3g}")
        print(line, flush=True)
    cpus = sorted(v["cpu"] for v in out.values())
    print(f"{len(cpus)} samples: mean {sum(cpus) / len(cpus):.3f} s CPU, median {cpus[len(cpus) // 2]:.3f} "
          f"(load average {os.getloadavg()[0]:.1f})" + (f"; largest response difference {worst:.3g}" if old else ""))
    if args.save:
        Path(args.save).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The `sensitivity` study (section 3.2): maximin LHS -> simulations -> linear regression.

Writes, in the output directory:
  samples.jsonl    the durable store (one line per finished sample; used by --resume)
  design.json      the design (variables, bounds, seed, values)
  samples.csv      one row per sample: design variables, responses, status, reason
  sensitivity.csv  response, variable, coefficient, ci_low, ci_high, p_value, significant
  mr2.csv          response, mr2 (Table 6)
  tables.md        Appendix-1 style top-6 tables per response + Table 6
  figure26.png     top-6 coefficients per response, '*' = significant
  qq.png           QQ plots of the residuals per response
Tables are sorted and formatted deterministically, so a resumed run writes the same
files as an uninterrupted one.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from anklelang.model import Study
from anklelang.studies.doe import Design, Variable, maximin_lhs
from anklelang.studies.errors import StudyError
from anklelang.studies.evaluator import EvaluatorRef
from anklelang.studies.execute import Runner, Task
from anklelang.studies.labels import fmt, label
from anklelang.studies.regression import Fit, fit_response
from anklelang.studies.store import ResultStore, SampleRecord, definition_hash, write_json_atomic


# The static driver's options of every sample of a sensitivity study (model_eval.model_evaluator): the
# driver's defaults.  Leaving out a rotate phase's step-2 branch test against its first step's secant
# (StaticOptions.branch_from_first_step=False) cut a sample's CPU by ~20 % and left 998 of the 1000 samples
# of refined's study within 2e-3 deg, but sample 813 then ended in another equilibrium (fibula yaw 12.94
# deg instead of 6.96), one that the same sample at 4x finer steps does not reach (6.95 deg with the test and
# without it): the test follows a fold there, and without it the coefficients moved in their printed
# digits (c(ATiF) on fibula yaw 11.00 -> 11.03).  A speed-up that loses a sample's path is not one
# (docs/performance.md, "Session 12, the lead").  The option stays for A/B measurements.
SAMPLE_STATIC_OPTIONS: dict = {}


@dataclass
class SensitivityOutcome:
    out_dir: Path
    n: int
    ok: int
    failed: int
    fits: dict[str, Fit]
    ran_now: int  # samples evaluated by this call (0 when everything was already stored)
    cpu_line: str | None = None  # where the workers' CPU went (None: no sample timed)


def study_variables(study: Study) -> list[Variable]:
    if not study.variables:
        raise StudyError(f"study {study.name!r} varies no design variables")
    return [Variable(v.path, float(v.lower), float(v.upper), bool(v.integer)) for v in study.variables]


def study_definition(study: Study, n: int, seed: int, ref: EvaluatorRef, extra: dict | None = None) -> dict:
    """What identifies a run (its hash keys the store): study, N, seed, evaluator."""
    d = study.model_dump(mode="json", exclude={"span"})
    return {"study": d, "n": n, "seed": seed, "evaluator": ref.key, **(extra or {})}


def run_sensitivity(study: Study, ref: EvaluatorRef, out_dir: Path, *, samples: int | None = None,
                    seed: int | None = None, workers: int | None = None, scheduler: str | None = None,
                    resume: bool = False, progress: bool = False,
                    doe_iterations: int | None = None, figures: bool = True,
                    report_only: bool = False) -> SensitivityOutcome:
    """Run (or continue, with `resume`) the study and write its tables.

    `report_only` writes the tables from the samples finished so far (the store is only
    read, so this is safe while another process is still running the study).
    """
    out_dir = Path(out_dir)
    n = int(samples if samples is not None else study.options.get("samples", 100))
    seed = int(seed if seed is not None else study.options.get("seed", 0))
    variables = study_variables(study)
    if not study.responses:
        raise StudyError(f"study {study.name!r} names no responses")
    if n <= len(variables) + 1:
        raise StudyError(f"study {study.name!r}: {n} samples cannot fit {len(variables)} variables; "
                         f"use more than {len(variables) + 1}")
    definition = study_definition(study, n, seed, ref, {"doe_iterations": doe_iterations})
    h = definition_hash(definition)
    if report_only:
        store = ResultStore(out_dir, h, read_only=True)
        records = store.sorted_records()
        fits = write_outputs(out_dir, variables, list(study.responses), records, figures=figures)
        ok = sum(r.status == "ok" for r in records)
        return SensitivityOutcome(out_dir, n, ok, len(records) - ok, fits, 0)
    out_dir.mkdir(parents=True, exist_ok=True)
    design = _design(out_dir, h, n, variables, seed, doe_iterations, resume)
    store = ResultStore(out_dir, h, {"study": study.name, "n": n, "seed": seed}, resume=resume)
    try:
        done = store.done()
        tasks = [Task(i, p) for i, p in enumerate(design.rows()) if i not in done]
        with Runner(ref, workers=workers, scheduler=scheduler, progress=progress,
                    description=f"{study.name}") as runner:
            runner.run(tasks, lambda rec: store.add(_checked(rec, study.responses)))
        records = store.sorted_records()
    finally:
        store.close()
    fits = write_outputs(out_dir, variables, list(study.responses), records, figures=figures)
    ok = sum(r.status == "ok" for r in records)
    return SensitivityOutcome(out_dir, n, ok, len(records) - ok, fits, len(tasks), cpu_line(records))


def cpu_line(records: list[SampleRecord]) -> str | None:
    """Mean CPU seconds per sample in the workers and its parts (the simulations, building the
    variant, reading the responses), and the one-off set-up of each worker process (imports, the
    model, the first load of the kernels), from the stored records."""
    timed = [r.cpu for r in records if "total" in r.cpu]  # a fast sample rounds to 0.0 s and still counts
    if not timed:
        return None
    n = len(timed)
    setup = sum(c.get("setup", 0.0) for c in timed)
    mean = (sum(c["total"] for c in timed) - setup) / n
    parts = ", ".join(f"{k} {sum(c.get(k, 0.0) for c in timed) / n:.2f}"
                      for k in ("simulate", "variant", "responses") if any(k in c for c in timed))
    return (f"CPU per sample in the workers: {mean:.2f} s" + (f" ({parts})" if parts else "")
            + f" over {n} samples; worker set-up {setup:.1f} s in all")


def _checked(rec: SampleRecord, responses) -> SampleRecord:
    """A sample that lacks a response is a failed sample (named), not a hole in the table."""
    if rec.status == "ok":
        missing = [r for r in responses if r not in rec.responses]
        if missing:
            return SampleRecord(rec.index, "failed", rec.params, {},
                                f"evaluator returned no value for {', '.join(missing)}", rec.seconds, rec.driver, rec.cpu)
        if any(not np.isfinite(rec.responses[r]) for r in responses):
            bad = [r for r in responses if not np.isfinite(rec.responses[r])]
            return SampleRecord(rec.index, "failed", rec.params, {},
                                f"non-finite response {', '.join(bad)}", rec.seconds, rec.driver, rec.cpu)
    return rec


def _design(out_dir: Path, h: str, n: int, variables, seed: int, iterations, resume: bool) -> Design:
    path = out_dir / "design.json"
    if resume and path.exists():
        d = json.loads(path.read_text())
        if d.get("study_hash") == h:
            unit = np.asarray(d["unit"], float)
            values = np.asarray(d["values"], float)
            return Design(tuple(variables), unit, values, seed)
    design = maximin_lhs(n, variables, seed, iterations=iterations)
    write_json_atomic(path, {"study_hash": h, "seed": seed,
                             "variables": [v.__dict__ for v in variables],
                             "unit": design.unit.tolist(), "values": design.values.tolist()})
    return design


# -- outputs -------------------------------------------------------------------------------
def write_outputs(out_dir: Path, variables: list[Variable], responses: list[str],
                  records: list[SampleRecord], *, figures: bool = True) -> dict[str, Fit]:
    names = [v.name for v in variables]
    with open(out_dir / "samples.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["index", *names, *responses, "status", "reason"])
        for r in records:
            w.writerow([r.index, *(fmt(float(r.params[v])) for v in names),
                        *(fmt(r.responses[x]) if x in r.responses else "" for x in responses),
                        r.status, r.reason])
    ok = [r for r in records if r.status == "ok"]
    fits: dict[str, Fit] = {}
    if len(ok) > len(variables) + 1:
        x = np.array([[float(r.params[v]) for v in names] for r in ok])
        spans = np.array([v.span for v in variables])
        for resp in responses:
            y = np.array([r.responses[resp] for r in ok])
            fits[resp] = fit_response(x, y, names, spans, response=resp)
    with open(out_dir / "sensitivity.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["response", "variable", "coefficient", "ci_low", "ci_high", "p_value", "significant"])
        for resp in responses:
            if resp not in fits:
                continue
            for c in fits[resp].coefficients:
                w.writerow([resp, c.variable, fmt(c.b), fmt(c.ci_low), fmt(c.ci_high), f"{c.p_value:.4g}",
                            "yes" if c.significant else "no"])
    with open(out_dir / "mr2.csv", "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["response", "mr2"])
        for resp in responses:
            if resp in fits:
                w.writerow([resp, f"{fits[resp].mr2:.6f}"])
    (out_dir / "tables.md").write_text(tables_markdown(fits, responses, len(records), len(ok)))
    if figures and fits:
        from anklelang.studies.plots import figure26, qq_plots

        figure26(fits, responses, out_dir / "figure26.png")
        qq_plots(fits, responses, out_dir / "qq.png")
    return fits


CONSTANT_NOTE = ("constant across the samples ({v:.4g}): nothing to regress (a DOF the protocol prescribes, "
             "or a response no design variable reaches)")


def tables_markdown(fits: dict[str, Fit], responses: list[str], n: int, ok: int) -> str:
    lines = ["# Sensitivity study", "", f"{ok} of {n} samples finished normally"
             + (f"; {n - ok} failed (see samples.csv)" if n != ok else "") + ".", ""]
    for resp in responses:
        if resp not in fits:
            continue
        f = fits[resp]
        if f.constant:
            lines += [f"## Response: {resp}", "", f"{CONSTANT_NOTE.format(v=f.intercept)}", ""]
            continue
        lines += [f"## Response: {resp}", "",
                  "| Variable | Coefficient | CI lower | CI upper | CI width | p value | significant |",
                  "|---|---:|---:|---:|---:|---:|:---:|"]
        for c in f.top(6):
            lines.append(f"| {label(c.variable)} | {c.b:.2f} | {c.ci_low:.2f} | {c.ci_high:.2f} | "
                         f"{c.delta_b:.2f} | {c.p_value:.2E} | {'*' if c.significant else ''} |")
        lines.append("")
    lines += ["## Table 6: accuracy of the regression models", "", "| Response | mR² |", "|---|---:|"]
    for resp in responses:
        if resp in fits:
            lines.append(f"| {resp} | {'constant' if fits[resp].constant else f'{fits[resp].mr2:.3f}'} |")
    vals = [fits[r].mr2 for r in responses if r in fits and not fits[r].constant]
    if vals:
        lines += ["", f"Mean mR² = {np.mean(vals):.3f}"]
    return "\n".join(lines) + "\n"

"""`anklec run SPEC`: simulate protocols with the DART backend; CSVs, summary and figures.

Writes to DIR: kinematics.csv, ligaments.csv, loads.csv, contacts.csv (all
protocols, tidy rows), summary.json (end-of-protocol values, driver, time inside
the driver per protocol, spec hash, versions) and the thesis figures.  With
`--compare BASELINE_SPEC` the baseline model runs the same protocols, its CSVs go
to DIR/baseline/ and the figures overlay both models.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path


COARSE_STEPS_WARNING = "depends on steps this coarse"  # check's warning at a coarse `steps` line (protocol_checks)
MAX_STEPS = 100_000  # load steps of one run: more is a typo in --step-deg, not a simulation


def add_arguments(p) -> None:
    from anklelang.cli import positive_float

    p.add_argument("spec", metavar="SPEC", help=".ankle model to simulate")
    p.add_argument("--protocol", "-p", action="append", default=None, metavar="NAME",
                   help="protocol to run (repeatable; default: every protocol of the spec)")
    p.add_argument("--driver", choices=("static", "dynamic", "calculix"), default="static",
                   help="static equilibrium per load step (default), explicit dynamics, or the CalculiX "
                        "deck solved by ccx (deck and ccx files in DIR/calculix/)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--compare", metavar="BASELINE_SPEC", help="also run this (baseline) model and overlay it")
    p.add_argument("--step-deg", type=positive_float, default=None, metavar="DEG",
                   help="rotation step size (overrides the spec's rotate-phase steps)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")


def _versions() -> dict:
    import importlib.metadata as md

    out = {}
    for pkg in ("anklelang", "dartpy", "numpy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def _select(model, wanted, what) -> list[str]:
    from anklelang.cli import UserError
    from anklelang.errors import did_you_mean

    names = [p.name for p in model.protocols]
    if not names:
        raise UserError(f"{what} defines no protocol to run; add a `protocol NAME {{ phase ... }}` block "
                        "(docs/language.md)")
    if not wanted:
        return names
    for w in wanted:
        if w not in names:
            hint = did_you_mean(w, names)
            raise UserError(f"{what} has no protocol {w!r}" + (f" ({hint})" if hint else "")
                            + f"; protocols: {', '.join(names)}")
    return list(dict.fromkeys(wanted))


def _check_step_count(model, protocols, step_deg, driver: str = "static") -> None:
    """--step-deg so small that a rotation would take millions of load steps is a mistake; one so large
    that the static driver's answer depends on it is a warning."""
    if not step_deg:
        return
    from anklelang.cli import UserError
    from anklelang.resolve.protocol_checks import COARSE_STEP_DEG, coarse_step_advice
    from backends.dart.rows import phase_steps

    for name in protocols:
        for ph in model.protocol(name).phases:
            if ph.kind == "rotate" and ph.rotation is not None:
                n = abs(math.degrees(ph.rotation.angle)) / step_deg
                if n > MAX_STEPS:
                    raise UserError(f"--step-deg {step_deg:g} would turn phase {ph.name!r} of protocol {name!r} "
                                    f"({abs(math.degrees(ph.rotation.angle)):g} deg) in {n:.3g} steps "
                                    f"(limit {MAX_STEPS}); use a larger step, e.g. --step-deg 1")
    coarse = [(name, ph) for name in protocols for ph in model.protocol(name).phases
              if ph.kind == "rotate" and ph.rotation is not None
              and abs(math.degrees(ph.rotation.angle)) / phase_steps(ph, step_deg) > COARSE_STEP_DEG]
    if coarse and driver == "static":
        name, ph = coarse[0]
        angle = abs(math.degrees(ph.rotation.angle))
        n = phase_steps(ph, step_deg)
        others = f" (and {len(coarse) - 1} more phase{'s' if len(coarse) > 2 else ''})" if len(coarse) > 1 else ""
        print(f"anklec: warning: --step-deg {step_deg:g} turns phase {ph.name!r} of protocol {name!r} ({angle:g} deg) "
              f"in {n} step{'s' if n > 1 else ''}{others}: the static driver's answer depends on steps coarser than "
              f"{COARSE_STEP_DEG:g} deg; {coarse_step_advice(angle, n, step_option=True)}", file=sys.stderr)
    still = [n for n in protocols if not any(ph.rotation is not None for ph in model.protocol(n).phases)]
    if still:
        print(f"anklec: warning: --step-deg sets the step of rotate phases; protocol(s) {', '.join(still)} rotate "
              "nothing, so it changes nothing there (their steps are the spec's)", file=sys.stderr)


def simulate_all(model, protocols, driver, step_deg, progress, task, label, workdir=None, clock=None) -> dict:
    """Run the protocols of one model, sharing its force model (distance fields).

    driver "calculix" writes each protocol's deck and ccx's files to `workdir`."""
    if driver == "calculix":
        from backends.calculix.solve import run_calculix

        results = {}
        for name in protocols:
            progress.update(task, description=f"{label} {name} (ccx)", completed=0, total=None)
            results[name] = run_calculix(model, name, workdir=workdir, step_deg=step_deg)
            progress.update(task, completed=1, total=1)
        if clock is not None:
            clock.lap("driver")
        return results
    from anklelang.cli import check_interrupt
    from anklelang.physics.forces import ForceModel
    from backends.dart import simulate

    fm = ForceModel(model)
    if clock is not None:
        clock.lap("setup")  # imports of the drivers, force model (distance fields, contact samples)
    results = {}
    for name in protocols:
        opts = {"force_model": fm}
        if step_deg:
            opts["step_deg"] = step_deg
        progress.update(task, description=f"{label} {name}", completed=0, total=None)
        opts["progress"] = lambda done, total: (check_interrupt(), progress.update(task, completed=done, total=total))
        results[name] = simulate(model, name, driver=driver, **opts)
        if clock is not None:
            clock.lap("driver")  # the driver's own clock is RunResult.driver_seconds (wall, a part of this)
    return results


def end_values(res) -> dict:
    """End-of-protocol values of one RunResult (the last step)."""
    last = res.last_step()
    kin = {r["bone"]: {k: r[k] for k in ("yaw_deg", "pitch_deg", "roll_deg", "dx_mm", "dy_mm", "dz_mm")}
           for r in res.kinematics if r["step"] == last}
    lig = {r["ligament"]: {"force_N": r["force_N"], "elongation_mm": r["elongation_mm"]}
           for r in res.ligaments if r["step"] == last}
    con = {r["contact"]: {"force_N": r["force_N"], "min_gap_mm": r["min_gap_mm"]}
           for r in res.contacts if r["step"] == last}
    load = [r for r in res.loads if r["step"] == last]
    return {"input_deg": load[0]["input_deg"] if load else None,
            "moment_Nm": load[0]["moment_Nm"] if load else None,
            "max_residual": max((r["residual"] for r in res.loads), default=None),
            "kinematics": kin, "ligaments": lig, "contacts": con}


def _process_age() -> float | None:
    """Wall seconds since this process started (Linux /proc; None elsewhere): the interpreter's start and
    the imports before `run()`, which the run's own clock does not see."""
    import os

    try:
        with open("/proc/self/stat") as fh:
            start = int(fh.read().rsplit(")", 1)[1].split()[19])  # field 22, starttime, in clock ticks
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return None


class _Clock:
    """Where a run's time went: wall and CPU seconds of named parts, in order, from the process's start
    ("interpreter": Python and the imports before the command ran, when `anklec` is the process).  Numba compilation
    (`anklelang.kernel_cache` counter, once watched) is booked apart from the part it happened in; the
    figure workers' CPU beside the part it overlapped (`workers`)."""

    def __init__(self):
        self.parts: dict[str, tuple[float, float]] = {}
        self._t, self._c = time.perf_counter(), time.process_time()
        self._compile, self._seen = None, (0.0, 0.0)
        self._workers: dict[str, list[float]] = {}
        from anklelang.cli import OWN_PROCESS

        age = _process_age() if OWN_PROCESS else None  # main() called in a longer process: not its start
        if age is not None:
            self.parts["interpreter"] = (age, self._c)

    def workers(self, name: str, cpu_by_worker: dict) -> None:
        """The CPU seconds other processes spent for part `name` (the figure workers' drawing)."""
        if cpu_by_worker:
            self._workers[name] = sorted(cpu_by_worker.values(), reverse=True)

    def watch(self, counter) -> None:
        self._compile, self._seen = counter, (counter.seconds, counter.cpu_seconds)

    def _add(self, name: str, wall: float, cpu: float) -> None:
        w0, c0 = self.parts.get(name, (0.0, 0.0))
        self.parts[name] = (w0 + wall, c0 + cpu)

    def lap(self, name: str) -> None:
        t, c = time.perf_counter(), time.process_time()
        wall, cpu = t - self._t, c - self._c
        if self._compile is not None:
            now = (self._compile.seconds, self._compile.cpu_seconds)
            cw, cc = now[0] - self._seen[0], now[1] - self._seen[1]
            self._seen = now
            if cw > 0:
                self._add("kernel compile", cw, cc)
                wall, cpu = wall - cw, cpu - cc
        self._add(name, wall, cpu)
        self._t, self._c = t, c

    def as_dict(self) -> dict:
        out = {k: {"wall_s": round(w, 3), "cpu_s": round(c, 3)} for k, (w, c) in self.parts.items()}
        for k, cpus in self._workers.items():
            out[k]["workers_cpu_s"] = [round(c, 3) for c in cpus]
        return out

    def _item(self, name: str, wall: float) -> str:
        cpus = self._workers.get(name)
        beside = f" ({sum(cpus):.1f} s CPU in {len(cpus)} worker{'s' * (len(cpus) > 1)})" if cpus else ""
        return f"{name} {wall:.1f}{beside}"

    def line(self) -> str:
        total = sum(w for w, _ in self.parts.values())
        items = ", ".join(self._item(k, w) for k, (w, _c) in self.parts.items() if w >= 0.05 or k == "driver")
        return f"time {total:.1f} s: {items} (wall s; CPU in summary.json)"


def _summary(model, spec, driver, results, setup_seconds) -> dict:
    return {"spec": str(Path(spec).resolve()), "model": model.name, "spec_sha256": model.source_hash,
            "driver": driver, "versions": _versions(), "setup_seconds": setup_seconds,
            "protocols": {n: {"driver_seconds": r.driver_seconds, "converged": r.converged,
                              "steps": r.last_step(), "notes": r.notes,
                              "energy_ratio_max": r.energy_ratio_max, **end_values(r)}
                          for n, r in results.items()}}


def _finite(obj):
    """JSON has no NaN/Infinity: non-finite numbers (e.g. the gap of a never-engaged contact) become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def summary_columns(model) -> list[tuple[str | None, str]]:
    """(bone or ligament, quantity) columns of the end-of-run table, from the spec itself: its
    study responses (BONE.QUANTITY, first appearance; protocol/angle qualifiers dropped, the
    table shows end values), else yaw and pitch of every bone but the ground."""
    from anklelang.studies.responses import ResponseKey

    cols: list[tuple[str | None, str]] = []
    for st in model.studies:
        for text in st.responses:
            try:
                k = ResponseKey.parse(text)
            except ValueError:
                continue
            if k.quantity != "moment" and (k.bone, k.quantity) not in cols:
                cols.append((k.bone, k.quantity))
    if not cols:
        cols = [(b.name, q) for b in model.bones if b.name != model.ground for q in ("yaw", "pitch")]
    return cols


def _strongest_ligament(runs) -> str | None:
    """The ligament (or IOM) with the largest end-of-protocol force over all runs."""
    best, name = -math.inf, None
    for r in runs:
        last = r.last_step()
        for row in r.ligaments:
            if row["step"] == last and row["force_N"] > best:
                best, name = row["force_N"], row["ligament"]
    return name


def _table(model, results, baseline, console) -> None:
    """End values, one row per run.  Laid out to be read whole in a log at 112 columns: protocol
    names never cut (DF20_ER30 and DF20_EV20_ER30 differ at the end), a bone named once over its
    columns, forces to the newton, the units in the title; a model column only beside a baseline."""
    from rich import box
    from rich.table import Table

    cols = summary_columns(model)
    runs = list(results.values()) + list((baseline or {}).values())
    lig = _strongest_ligament(runs)
    t = Table(title="end of protocol (angles deg, displacements mm, force N, moment Nm, driver s)",
              box=box.SIMPLE_HEAD, padding=(0, 1), collapse_padding=True, pad_edge=False)
    if baseline:
        t.add_column("model", no_wrap=True)
    t.add_column("protocol", no_wrap=True)
    quantities = list(cols) + ([(lig, "force")] if lig else []) + [(None, "moment")]
    for i, (b, q) in enumerate(quantities):  # a bone's name heads only the first of its columns
        first = i == 0 or quantities[i - 1][0] != b
        t.add_column(f"{b if first and b else ''}\n{q}", justify="right", no_wrap=True)
    t.add_column("\ndriver", justify="right", no_wrap=True)

    def cell(res, bone, q):
        try:
            v = res.value(bone, q)
        except KeyError:
            return "-"
        return f"{v:.0f}" if q == "force" else f"{v:.2f}"
    for label, group in ((model.name, results), ("baseline", baseline or {})):
        for name, r in group.items():
            t.add_row(*([label] if baseline else []), name, *(cell(r, b, q) for b, q in quantities),
                      f"{r.driver_seconds:.2f}")
    console.print(t)


def _print_notes(console, model, results, baseline, out) -> None:
    """Every driver note to OUT/notes.txt; on screen one line per kind of note (anklelang/note_digest.py)."""
    from rich.markup import escape

    from anklelang.note_digest import digest, lines

    by_protocol = {r.protocol: list(r.notes) for r in results.values() if r.notes}
    by_protocol.update({f"{r.protocol} (baseline)": list(r.notes) for r in (baseline or {}).values() if r.notes})
    total = sum(map(len, by_protocol.values()))
    if not total:
        (out / "notes.txt").unlink(missing_ok=True)  # an earlier run's notes in the same folder are not this run's
        return
    (out / "notes.txt").write_text("".join(f"{p}: {n}\n" for p, notes in by_protocol.items() for n in notes))
    names = {b.name for b in model.bones} | {c.name for c in model.contacts} | {x.name for x in model.ligaments}
    for label, text in lines(digest(by_protocol, names), str(out / "notes.txt"), total):
        console.print(f"[yellow]{escape(label)}:[/] {escape(text)}")


def _print_spec_warnings(console, warnings: list[str], step_deg: float | None = None) -> None:
    """The spec's own warnings (what `anklec check` says), before the run: never a silent run of a spec
    the compiler has doubts about.  With --step-deg the phases' own steps are not run, so check's warning
    about coarse `steps` lines does not apply (the run's own step check speaks for --step-deg)."""
    from rich.markup import escape

    for text in warnings:
        if step_deg and COARSE_STEPS_WARNING in text:
            continue
        console.print(f"[yellow]warning:[/] {escape(text)}", soft_wrap=True)  # one line each: grep finds them


def run(args) -> int:
    clock = _Clock()  # from here: start-up (before it: "interpreter", Python and the imports of anklec)
    from rich.console import Console

    from anklelang.compiler import compile_file  # noqa: F401  (numpy, pydantic: the figure workers inherit them)

    console = Console(stderr=True)
    console.width = max(console.width, 112)  # the summary table's columns stay readable in logs
    from anklelang.cli import check_output_dir

    check_output_dir(args.output)  # before any work: not after minutes of simulation
    if args.driver == "calculix":
        from backends.calculix.solve import INSTALL_HINT, ccx_path

        if ccx_path() is None:
            from anklelang.cli import UserError

            raise UserError(f"--driver calculix needs the CalculiX solver ccx, which is not installed; {INSTALL_HINT}")
    workers = None
    if not args.no_figures:  # forked now, they import matplotlib while the model is compiled and simulated
        from anklelang.figures import start_workers

        workers = start_workers()
    clock.lap("start-up")
    try:
        return _run(args, clock, console, workers)
    finally:
        if workers is not None:
            workers.close()


def _run(args, clock, console, workers) -> int:
    from anklelang.compiler import compile_file_warned

    out = Path(args.output)
    model, warnings = compile_file_warned(args.spec)
    _print_spec_warnings(console, warnings, args.step_deg)
    protocols = _select(model, args.protocol, f"spec {args.spec}")
    _check_step_count(model, protocols, args.step_deg, args.driver)
    if workers is not None and any(p in protocols for ds in model.datasets for p in ds.cases.values()):
        workers.expect_data_figure()  # the data comparison's modules are imported while the driver runs
    baseline_model = None
    if args.compare:
        baseline_model, warnings = compile_file_warned(args.compare)
        _print_spec_warnings(console, warnings, args.step_deg)
    base_protocols = []
    if baseline_model is not None:
        have = {p.name for p in baseline_model.protocols}
        base_protocols = [p for p in protocols if p in have]
        missing = [p for p in protocols if p not in have]
        if missing:
            console.print(f"[yellow]warning:[/] baseline {args.compare} lacks protocol(s) {', '.join(missing)}")
    clock.lap("spec")  # parse, resolve, lower (geometry: sites, cartilage layers)
    from anklelang.kernel_cache import announce_compilation

    clock.watch(announce_compilation())  # a first run says so when the numba kernels compile
    from anklelang.progress import bars

    # no bar when stderr is not a terminal (logs, pipes): it would only leave a blank line
    with bars(console) as progress:
        task = progress.add_task("setup", total=None)
        t0 = time.perf_counter()
        results = simulate_all(model, protocols, args.driver, args.step_deg, progress, task, model.name,
                               workdir=out / "calculix", clock=clock)
        setup = time.perf_counter() - t0 - sum(r.driver_seconds for r in results.values())
        baseline = None
        if baseline_model is not None and base_protocols:
            baseline = simulate_all(baseline_model, base_protocols, args.driver, args.step_deg, progress,
                                    task, baseline_model.name, workdir=out / "baseline" / "calculix",
                                    clock=clock)
    from anklelang.run_vs_data import compare, summary_line

    vs_data, data_notes = compare(model, results)  # the spec's published data, for the protocols run
    figures = None
    if not args.no_figures:  # drawn by the workers while the tables below are written
        from anklelang.figures import start_figures
        from anklelang.run_vs_data import comparison_figure

        extra = [(comparison_figure, (out, model.name, results, vs_data))] if vs_data else []
        labels = (model.name, baseline_model.name if baseline_model is not None else "baseline")
        figures = start_figures(out, results, baseline, extra=extra, workers=workers, labels=labels)
    for i, r in enumerate(results.values()):
        r.write_csv(out, append=i > 0)
    summary = _summary(model, args.spec, args.driver, results, setup)
    if baseline:
        for i, r in enumerate(baseline.values()):
            r.write_csv(out / "baseline", append=i > 0)
        summary["baseline"] = _summary(baseline_model, args.compare, args.driver, baseline, None)
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=1, default=float))
    _print_notes(console, model, results, baseline, out)
    _table(model, results, baseline, console)
    summary["data"] = [c.as_dict() for c in vs_data]
    for note in data_notes:
        console.print(f"[yellow]warning:[/] {note}")
    if vs_data:
        console.print(summary_line(vs_data))
    clock.lap("tables")
    write_report = None
    try:  # report.html (engineer H): a convenience, so a failure here never hides the results above
        from anklelang.run_report import prepare_run_report

        write_report = prepare_run_report(out, model, results, baseline, baseline_model)  # while figures draw
    except Exception as exc:  # noqa: BLE001
        console.print(f"[yellow]warning:[/] report.html not written: {exc}")
    clock.lap("report")
    if figures is not None:
        try:
            paths = figures.paths()
        except RuntimeError as exc:  # a figure worker died (OOM killer): the tables, report and summary stand
            console.print(f"[yellow]warning:[/] figures not drawn: {exc}")
        else:
            console.print(f"{len(paths)} figure(s) in {out}")
        clock.lap("figures")
        clock.workers("figures", figures.worker_cpu)
    if write_report is not None:
        try:
            write_report()  # lists the figures now there
        except Exception as exc:  # noqa: BLE001
            console.print(f"[yellow]warning:[/] report.html not written: {exc}")
    clock.lap("report")
    summary["time"] = clock.as_dict()
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=1, default=float))
    console.print(clock.line())
    print(f"results written to {out}", file=sys.stdout)
    return 0

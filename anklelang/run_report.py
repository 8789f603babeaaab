"""report.html of `anklec run`: what was simulated, what came out, and how well it converged.

One page next to the CSVs and figures, so a run can be read (and judged) without
opening a notebook: the comparison with the spec's published data and the figures first,
then one table set per protocol (end-of-protocol kinematics, ligament forces, moment, the
driver's notes), the model summary (bones, ligaments, cartilage, contacts), the
convergence statistics from loads.csv, and links.
"""
from __future__ import annotations

import math
from pathlib import Path

from anklelang.report import Section, Table, csv_links, figures_in, fmt, write_report

KINEMATIC_COLUMNS = (("yaw_deg", "yaw (deg)"), ("pitch_deg", "pitch (deg)"), ("roll_deg", "roll (deg)"),
                     ("dx_mm", "dx (mm)"), ("dy_mm", "dy (mm)"), ("dz_mm", "dz (mm)"))


def _num(v, nd: int = 2) -> str:
    """fmt() for numbers that may be NaN/inf (a never-engaged contact has an infinite gap)."""
    if isinstance(v, float) and not math.isfinite(v):
        return "—"
    return fmt(float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v, nd)


def _mean(xs) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


# -- model summary -----------------------------------------------------------
def model_sections(model) -> list[Section]:
    """Bones, ligaments (fiber counts, toe, l0), IOM, cartilage layers and contacts of the IR."""
    bones = Table(["bone", "mass (g)", "watertight", "offset (mm)", "landmarks"],
                  [[b.name + (" (ground)" if b.name == model.ground else ""), _num(b.mass * 1e6, 1),
                    "yes" if b.watertight else "no",
                    ", ".join(f"{c:.2f}" for c in b.offset), len(b.landmarks)] for b in model.bones])
    ligs = Table(["ligament", "group", "origin → insertion", "fibers", "toe (mm)", "k per fiber (N/mm)",
                  "l0 mean (min–max) mm"],
                 [[l.name, l.group, f"{l.fibers.origin_bone} → {l.fibers.insertion_bone}", l.n_fibers,
                   _num(l.toe), _num(l.stiffness, 1),
                   f"{_mean(l.fibers.rest_length):.1f} ({min(l.fibers.rest_length):.1f}–"
                   f"{max(l.fibers.rest_length):.1f})" if l.fibers.rest_length else "—"]
                  for l in model.ligaments])
    tables = [bones, ligs]
    if model.iom:
        tables.append(Table(["membrane", "fibers", "skewness", "first spacing (mm)", "toe (mm)",
                             "k per fiber (N/mm)", "span (mm)", "l0 range (mm)"],
                            [[m.name, m.n_fibers, _num(m.skewness, 3), _num(m.first_spacing), _num(m.toe),
                              _num(m.stiffness, 1), _num(max(m.positions, default=0.0), 1),
                              f"{min(m.fibers.rest_length):.1f}–{max(m.fibers.rest_length):.1f}"
                              if m.fibers.rest_length else "—"] for m in model.iom], caption="IOM"))
    secs = [Section("Model", text=f"{model.title or model.name} ({model.side} ankle), "
                                  f"{sum(l.n_fibers for l in model.ligaments)} ligament fibers in "
                                  f"{len(model.ligaments)} ligaments, {len(model.cartilage)} cartilage layers, "
                                  f"{len(model.contacts)} contact pairs.", tables=tables)]
    if model.cartilage:
        secs.append(Section("Cartilage", text="Gaps are bone-to-bone minima over the layer's region "
                                              "(before) and between the two layers once in place (after); "
                                              "the thesis target is < 0.2 mm after.",
                            tables=[Table(["layer", "bone", "opposing", "material", "area (mm²)",
                                           "thickness mean / max (mm)", "gap before (mm)", "gap after (mm)"],
                                          [[c.name, c.bone, c.opposing, c.material, _num(sum(c.areas), 0),
                                            f"{_mean(c.thickness):.2f} / {max(c.thickness, default=0):.2f}",
                                            _num(c.gap_before), _num(c.gap_after)] for c in model.cartilage])]))
    secs.append(Section("Contacts", tables=[Table(
        ["contact", "bones", "layers", "friction", "bony stiffness (N/mm³)"],
        [[c.name, f"{c.bone_a}–{c.bone_b}", ", ".join(c.layers) or "bony", _num(c.friction),
          _num(c.bony_stiffness, 0)] for c in model.contacts])]))
    return secs


# -- results -----------------------------------------------------------------
def convergence(res) -> dict:
    """Steps, Newton iterations and residuals of one protocol, read from its loads rows."""
    its = [int(r["iterations"]) for r in res.loads if r.get("iterations") not in (None, "")]
    resid = [float(r["residual"]) for r in res.loads if r.get("residual") not in (None, "")]
    return {"steps": len(res.loads), "iterations_total": sum(its), "iterations_mean": _mean(its),
            "iterations_max": max(its, default=0), "residual_max": max(resid, default=float("nan")),
            "converged": res.converged, "driver_seconds": res.driver_seconds}


def _last_rows(rows, last):
    return [r for r in rows if r["step"] == last]


def protocol_section(name: str, res, label: str = "") -> Section:
    """End-of-protocol kinematics, ligament forces and moment of one RunResult."""
    last = res.last_step()
    kin = _last_rows(res.kinematics, last)
    kin_t = Table(["bone"] + [h for _, h in KINEMATIC_COLUMNS],
                  [[r["bone"]] + [_num(r[c]) for c, _ in KINEMATIC_COLUMNS] for r in kin],
                  caption="kinematics (tibia frame, relative to neutral)")
    lig_t = Table(["ligament", "force (N)", "elongation (mm)"],
                  [[r["ligament"], _num(r["force_N"], 1), _num(r["elongation_mm"])]
                   for r in sorted(_last_rows(res.ligaments, last), key=lambda r: -r["force_N"])],
                  caption="ligament forces")
    load = _last_rows(res.loads, last)
    text = (f"driver {res.driver}; end of protocol at step {last}"
            + (f", input {load[0]['input_deg']:.2f}° of phase {load[0]['phase']!r}, "
               f"moment {load[0]['moment_Nm']:.3f} Nm" if load else ""))
    tables = [kin_t, lig_t]
    con = _last_rows(res.contacts, last)
    if con:
        tables.append(Table(["contact", "force (N)", "min gap (mm)"],
                            [[r["contact"], _num(r["force_N"], 1), _num(r["min_gap_mm"], 3)] for r in con],
                            caption="contacts"))
    return Section(f"{label}{name}", text=text, tables=tables,
                   notes=([] if res.converged else ["did not converge"]) + list(res.notes))


def convergence_section(runs: dict[str, dict]) -> Section:
    """One row per (model, protocol): steps, Newton iterations, max residual, driver time."""
    rows = []
    for label, results in runs.items():
        for name, res in results.items():
            c = convergence(res)
            rows.append([label, name, "yes" if c["converged"] else "NO", c["steps"], c["iterations_total"],
                         _num(c["iterations_mean"], 1), c["iterations_max"], f"{c['residual_max']:.2e}",
                         _num(c["driver_seconds"], 1), len(res.notes)])
    return Section("Convergence", text="Per load step the static driver reports its Newton iterations and "
                                       "the final relative residual (loads.csv); the dynamic driver reports "
                                       "its output frames.  A protocol's notes (warnings, friction, "
                                       "snap-throughs) are listed in its own section above.",
                   tables=[Table(["model", "protocol", "converged", "steps", "iterations", "mean it/step",
                                  "max it/step", "max residual", "driver s", "notes"], rows)])


def data_section(model, results: dict) -> Section | None:
    """The spec's published values beside the model's (anklelang.run_vs_data), when any case was run."""
    from anklelang.run_vs_data import compare, summary_line

    rows, notes = compare(model, results)
    if not rows and not notes:
        return None
    table = Table(["data", "case → protocol", "response", "at (deg)", "published", "range", "model",
                   "deviation", "inside"],
                  [[c.dataset, f"{c.case} → {c.protocol}", c.record.response,
                    "peak" if c.record.quantity == "moment" else _num(c.record.input_angle_deg, 1),
                    f"{_num(c.record.value)} {c.record.unit}", f"[{_num(c.record.lower)}, {_num(c.record.upper)}]",
                    _num(c.model), _num(c.deviation), "yes" if c.inside else "NO"] for c in rows],
                  caption="deviation = distance from the experimental range (thesis Table 11's measure); "
                          "a moment is compared with the peak |moment| of the case's last rotation (thesis 3.3.3)")
    return Section("Against the published data", text=summary_line(rows) or "nothing compared",
                   tables=[table], notes=notes)


def prepare_run_report(out_dir, model, results: dict, baseline: dict | None = None, baseline_model=None):
    """out_dir/report.html for the results of `anklec run` (and its --compare baseline), prepared but for
    the figures and file links (the tables, the compiled template): returns the function that lists those
    and writes the page, so `anklec run` prepares the report while its figures are drawn and writes it
    once they are there."""
    from anklelang.report import template

    out = Path(out_dir)
    label = model.name
    runs = {label: results}
    blabel = f"{baseline_model.name if baseline_model is not None else 'baseline'} (baseline)"
    if baseline:
        runs[blabel] = baseline
    # what a reader came for first (the published data, the figures), then each protocol's end state, the
    # model's description and the solver's bookkeeping; a driver note is said once, in its protocol's section
    data = data_section(model, results)
    first = [data] if data is not None else []
    rest = [protocol_section(n, r) for n, r in results.items()]
    if baseline:
        rest += [protocol_section(n, r, label=f"{blabel}: ") for n, r in baseline.items()]
    rest += model_sections(model) + [convergence_section(runs)]
    meta = f"{Path(model.source_file).name if model.source_file else model.name} · sha256 {model.source_hash[:12]}"
    template()

    def write() -> Path:
        figs = figures_in(out)
        done = first + ([Section("Figures", figures=figs)] if figs else []) + rest
        links = csv_links(out)
        base_dir = out / "baseline"
        if base_dir.is_dir():
            links += [f"baseline/{n}" for n in csv_links(base_dir)]
        done.append(Section("Files", links=links))
        return write_report(out, f"anklec run: {model.name}", done, meta=meta)
    return write

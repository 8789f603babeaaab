"""A run against the spec's published data: which recorded values the model meets, and by how much.

`anklec run` simulates protocols; the spec's `data` blocks say which of them a
laboratory (or the thesis) measured.  This module reads every record whose case maps
to a protocol that was run, the way the studies compare them (a recorded moment
against the peak |moment| of the case's last rotation, thesis 3.3.3; any other quantity at the record's
input angle) and the way the laboratory recorded them (the data set's marker frames
and zero pose, anklelang.diagnose.readout), and returns one row per record with its
deviation from the experimental range (0 inside it; Table 11's measure).  The rows
feed the figure `fig_vs_data.png`, the report's "Against the published data" table,
summary.json and the line the run prints.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from anklelang.data import Record, RecordingError
from anklelang.data_side import dataset_records, needs_mirror
from anklelang.results import peak_moment


@dataclass(frozen=True)
class Comparison:
    """One published value beside the model's."""

    dataset: str
    case: str
    protocol: str
    record: Record
    model: float
    marker: tuple | None = None  # the data set's marker frame of the record's bone (deg, mm)
    zero: object = None  # the data set's zero pose (a phase name, or readout.PartWay)

    @property
    def deviation(self) -> float:
        return self.record.deviation(self.model)

    @property
    def inside(self) -> bool:
        return self.deviation == 0.0

    def as_dict(self) -> dict:
        r = self.record
        return {"dataset": self.dataset, "case": self.case, "protocol": self.protocol,
                "response": r.response, "input_deg": r.input_angle_deg, "unit": r.unit,
                "value": r.value, "lower": r.lower, "upper": r.upper, "model": self.model,
                "deviation": self.deviation, "inside": self.inside}


def model_value(res, record: Record, marker=None, zero=None) -> float:
    """The run read as `record` was recorded (KeyError when the run lacks that response)."""
    from anklelang.diagnose.readout import as_recorded

    if record.quantity == "moment":
        return peak_moment(res)
    return as_recorded(res, record.bone, record.quantity, record.input_angle_deg, marker, zero)


def compare(model, results: dict) -> tuple[list[Comparison], list[str]]:
    """(one Comparison per record of a protocol in `results`, notes on what could not be compared)."""
    import numpy as np

    from anklelang.diagnose.readout import dataset_zero

    rows: list[Comparison] = []
    notes: list[str] = []
    for ds in model.datasets:
        run_cases = {c: p for c, p in ds.cases.items() if p in results}
        if not run_cases:
            continue
        try:
            records = dataset_records(model, ds)  # mirrored into the model's side if `side` says so
        except RecordingError as exc:
            notes.append(f"data {ds.name}: not compared ({exc})")
            continue
        markers = {m.bone: (np.degrees(m.rotation), np.asarray(m.translation, float)) for m in ds.marker_offsets}
        zero = dataset_zero(model, ds)  # a phase's end, or a PartWay pose with its fraction per protocol
        notes += zero_notes(ds.name, zero, {p: results[p] for p in run_cases.values()})
        if needs_mirror(getattr(model, "side", "right"), getattr(ds, "side", None)):
            notes.append(f"data {ds.name}: recordings of the {ds.side} foot, read mirrored into this {model.side} "
                         "model's convention (yaw, pitch, dx and moments about Y or Z negated)")
        for case, proto in run_cases.items():
            for r in records:
                if r.case != case:
                    continue
                try:
                    v = model_value(results[proto], r, markers.get(r.bone), zero)
                except KeyError as exc:
                    notes.append(f"data {ds.name}: {case} {r.response} at {r.input_angle_deg:g} not compared "
                                 f"({exc.args[0] if exc.args else exc})")
                    continue
                rows.append(Comparison(ds.name, case, proto, r, float(v), markers.get(r.bone), zero))
    return rows, notes


def zero_notes(name: str, zero, runs: dict) -> list[str]:
    """Where a part-way tare was read in each run: 'data d: channels zeroed at 54.4 N of phase preload
    (ER30: step 2 of the run)' or '... (ER30: 0.35 of the way from step 1 to step 2)'."""
    from anklelang.diagnose.readout import PartWay, zero_steps

    if not isinstance(zero, PartWay):
        return []
    where = []
    for proto, res in runs.items():
        try:
            at = zero_steps(res, zero)
        except KeyError as exc:
            where.append(f"{proto}: not read ({exc.args[0] if exc.args else exc})")
            continue
        where.append(f"{proto}: step {at[0][0]}" if len(at) == 1 else
                     f"{proto}: {at[1][1]:.3g} of the way from step {at[0][0]} to step {at[1][0]}")
    return [f"data {name}: kinematic channels zeroed at {zero.words()}, read between the run's steps "
            f"by linear interpolation where none lands on it ({'; '.join(where)})"]


def distinct(rows: list[Comparison]) -> list[tuple[Comparison, tuple[str, ...]]]:
    """Each published value once, with the data sets that quote it: the reference spec maps Button's two
    talus-yaw values in both its calibration targets and its Table 13 data, which counted them twice."""
    seen: dict[tuple, list] = {}
    for c in rows:
        r = c.record
        key = (c.protocol, r.response, round(r.input_angle_deg, 6), r.value, r.lower, r.upper, r.unit)
        seen.setdefault(key, [c, []])[1].append(c.dataset)
    return [(c, tuple(dict.fromkeys(names))) for c, names in seen.values()]


def _ranged(c: Comparison) -> bool:
    return c.record.upper > c.record.lower


def tally(rows: list[Comparison]) -> str:
    """'k of n ranged values inside their ranges; m point values (no range), median deviation p %'.
    A value given without a range (a single specimen, another model's output) has no 'inside': it is
    reported by its deviation, not counted as a miss of an experimental range."""
    items = [c for c, _ in distinct(rows)]
    ranged = [c for c in items if _ranged(c)]
    points = [c for c in items if not _ranged(c)]
    parts = []
    if ranged:
        parts.append(f"{sum(c.inside for c in ranged)} of {len(ranged)} values with a range inside it")
    if points:
        # relative to the value: a published 0 has no relative deviation and is left out of the median
        rel = sorted(abs(c.model - c.record.value) / abs(c.record.value) for c in points if c.record.value != 0.0)
        text = f"{len(points)} point value{'s' if len(points) != 1 else ''} without a range"
        if rel:
            mid = len(rel) // 2
            median = rel[mid] if len(rel) % 2 else 0.5 * (rel[mid - 1] + rel[mid])
            text += f", median deviation {100 * median:.0f} %"
        parts.append(text)
    return "; ".join(parts)


def summary_line(rows: list[Comparison]) -> str:
    """'published data: k of n values with a range inside it; ...; farthest (relative): ...' for the end
    of a run."""
    if not rows:
        return ""
    worst = max(rows, key=lambda c: c.deviation / max(abs(c.record.value), 1e-9))
    text = f"published data: {tally(rows)}"
    if worst.deviation > 0.0:
        r = worst.record
        rng = f" [{r.lower:g}, {r.upper:g}]" if _ranged(worst) else ""
        text += (f"; farthest (relative): {worst.dataset} {worst.case} {r.response}"
                 f"{'' if r.quantity == 'moment' else f' at {r.input_angle_deg:g}'}"
                 f" {worst.model:.3g} vs {r.value:g}{rng} {r.unit}")
    return text


DATASET_MARKERS = "osD^vP*Xph"  # one shape per data set in a panel


def comparison_figure(out: Path, model_name: str, results: dict, rows: list[Comparison]) -> Path | None:
    """fig_vs_data.png: per recorded response, the model's curve of each compared protocol (as recorded)
    and the published values with their ranges; a moment is the run's peak.  Colour is the protocol
    (one legend for the figure: a curve and the values it is compared with share it), the marker's
    shape the data set (a small legend per panel), and a ranged value is filled when the model is
    inside its range.  Legends this small do not cover the curves (one legend of every protocol and
    data set per panel hid the DF20 curve in `make demo`'s figure).
    The model's name, not the model: the task is pickled to a figure process (the IR is ~3 MB)."""
    if not rows:
        return None
    from matplotlib.lines import Line2D

    from anklelang.figures import curve, plt, save_figure

    responses = list(dict.fromkeys(c.record.response for c in rows))
    protocols = list(dict.fromkeys(c.protocol for c in rows))
    colour = {p: f"C{k % 10}" for k, p in enumerate(protocols)}
    cols = min(3, len(responses))
    nrows = -(-len(responses) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.5 * nrows + 0.8), squeeze=False)
    for ax, resp in zip(axes.flat, responses):
        sel = [c for c in rows if c.record.response == resp]
        bone, quantity = resp.split(".", 1)
        for proto in dict.fromkeys(c.protocol for c in sel):
            res = results[proto]
            first = next(c for c in sel if c.protocol == proto)
            try:
                if quantity == "moment":
                    x, y = curve(res, None, "moment", include_start=False)
                else:  # the curve as the laboratory recorded it (marker frames, zero pose)
                    x, _ = curve(res, bone, quantity)
                    y = [model_value(res, _at(first.record, a), first.marker, first.zero)
                         for a in x]
            except KeyError:
                continue
            ax.plot(x, y, color=colour[proto], lw=1.6)
        shapes: dict[str, str] = {}
        for c, names in distinct(sel):
            r = c.record
            source = " + ".join(names)
            shape = shapes.setdefault(source, DATASET_MARKERS[len(shapes) % len(DATASET_MARKERS)])
            ranged = _ranged(c)
            ax.errorbar([r.input_angle_deg], [r.value], yerr=[[r.value - r.lower], [r.upper - r.value]],
                        fmt=shape, color=colour[c.protocol], mfc=colour[c.protocol] if ranged and c.inside
                        else "white", capsize=4 if ranged else 0, ms=6, zorder=3)
            if quantity == "moment":
                ax.axhline(c.model, color=colour[c.protocol], lw=0.8, ls=":")
        ax.legend([Line2D([], [], ls="", marker=m, color="0.25", mfc="white") for m in shapes.values()],
                  list(shapes), fontsize=6, loc="best")
        unit = sel[0].record.unit
        ax.set_title(resp + (" (peak vs published)" if quantity == "moment" else ""), fontsize=9)
        ax.set_xlabel("input rotation of the last phase (deg)")
        ax.set_ylabel(unit)
    for ax in list(axes.flat)[len(responses):]:
        ax.set_visible(False)
    fig.legend([Line2D([], [], color=colour[p], lw=2.0) for p in protocols], protocols, loc="lower center",
               ncol=min(len(protocols), 8), fontsize=8, frameon=False,
               title="protocol: the model's curve and the published values it is compared with", title_fontsize=8)
    fig.suptitle(f"{model_name} against the published data: {tally(rows)}\n(marker: data set; bar: the "
                 "published range, the marker filled when the model is inside it; no bar: a value given "
                 "without a range)", fontsize=10)
    return save_figure(fig, out / "fig_vs_data.png", rect=(0, 0.8 / (3.5 * nrows + 0.8), 1, 1))


def _at(record: Record, angle: float) -> Record:
    from dataclasses import replace

    return replace(record, input_angle_deg=float(angle))

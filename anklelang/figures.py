"""The thesis's result figures from RunResults (matplotlib, Agg backend, PNG files).

Each function takes {protocol: RunResult} for the refined model and optionally for
the baseline, and writes one PNG; `write_figures` writes every figure the given
protocols support and returns the paths.  Numbers refer to the thesis figures.
"""
from __future__ import annotations

import re
import warnings
from pathlib import Path

from anklelang.results import RunResult, last_rotation_steps  # noqa: F401

REFINED_STYLE = dict(lw=1.8)  # colours follow the protocol; the baseline is dashed
BASELINE_STYLE = dict(lw=1.3, ls="--")


def pyplot():
    """matplotlib.pyplot on the Agg backend, imported on first use (~0.5 s: not at start-up, and in
    `FigureWorkers` while the simulation runs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot

    return matplotlib.pyplot


def __getattr__(name):  # `from anklelang.figures import plt` still works, importing it then
    if name == "plt":
        return pyplot()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def curve(result: RunResult, name, quantity, include_start: bool = True) -> tuple[list[float], list[float]]:
    """(input_deg, value) over the last rotation of the protocol.

    include_start=False leaves out the moment of the step before the rotation: it is the moment about
    the previous phase's axis (e.g. the eversion moment before ER), not a point of this rotation's curve.
    """
    keep, start = last_rotation_steps(result)
    if quantity == "moment":
        rows = [r for r in result.loads if r["step"] in keep and (include_start or r["step"] != start)]
        col = "moment_Nm"
    elif quantity in ("force", "elongation"):
        rows = [r for r in result.ligaments if r["ligament"] == name and r["step"] in keep]
        col = "force_N" if quantity == "force" else "elongation_mm"
    else:
        rows = [r for r in result.kinematics if r["bone"] == name and r["step"] in keep]
        col = f"{quantity}_deg" if quantity in ("yaw", "pitch", "roll") else f"{quantity}_mm"
    rows = sorted(rows, key=lambda r: r["step"])
    return [0.0 if r["step"] == start else r["input_deg"] for r in rows], [r[col] for r in rows]


LABELS = ("refined", "baseline")  # the thesis's two models (figs. 21-24); a run passes its models' names


def _pairs(refined, baseline, labels=LABELS):
    out = [(labels[0], refined, REFINED_STYLE)]
    if baseline:
        out.append((labels[1], baseline, BASELINE_STYLE))
    return out


# the layouts (subplots arguments) of the figures every one-model run draws: a figure worker builds
# their empty frames while the simulation runs (`build_frames`)
MOMENT_LAYOUT = (1, 1, dict(figsize=(5.5, 4)))
BONE_LAYOUT = (1, 3, dict(figsize=(12, 3.8)))
STIFFNESS_LAYOUT = (1, 1, dict(figsize=(6, 4.5)))


def ligament_layout(panels: int) -> tuple:
    """Fig. 24's layout: one panel per model (refined | baseline)."""
    return 1, panels, dict(figsize=(6 * panels, 4.2), squeeze=False, sharey=True)


RUN_FRAMES = (MOMENT_LAYOUT, BONE_LAYOUT, BONE_LAYOUT, ligament_layout(1), STIFFNESS_LAYOUT)
FRAME_TICKS = 10  # ticks made ahead on each axis of a frame (the figures draw 5-9; more are made when needed)
_FRAMES: dict[tuple, list] = {}  # empty frames built ahead, by layout (in a figure worker)


def _layout_key(nrows: int, ncols: int, kwargs: dict) -> tuple:
    return nrows, ncols, tuple(sorted(kwargs.items()))


def subplots(nrows: int = 1, ncols: int = 1, **kwargs):
    """pyplot's subplots(), or the empty frame of the same layout a figure worker built ahead (figure, axes,
    their ticks: ~15 % of a figure's CPU, done while the simulation runs instead of after it); the PNG is
    byte-identical either way (tests/test_startup.py)."""
    frames = _FRAMES.get(_layout_key(nrows, ncols, kwargs))
    if frames:
        return frames.pop()
    return pyplot().subplots(nrows, ncols, **kwargs)


def build_frames(layouts=RUN_FRAMES, ticks: int = FRAME_TICKS) -> None:
    """Build empty frames of `layouts` ((nrows, ncols, subplots kwargs)) for `subplots` to hand out:
    the figure, its axes and `ticks` major ticks on each axis (the ticks a draw makes otherwise, each a
    copy of the first: a fifth of a figure's CPU)."""
    for nrows, ncols, kwargs in layouts:
        fig, axes = pyplot().subplots(nrows, ncols, **kwargs)
        for ax in fig.axes:
            ax.xaxis.get_major_ticks(ticks)
            ax.yaxis.get_major_ticks(ticks)
        _FRAMES.setdefault(_layout_key(nrows, ncols, kwargs), []).append((fig, axes))


def _legend(ax, **kw) -> None:
    """A legend only when something is labelled (no-load runs draw no ligament curves); more than
    OUTSIDE_LEGEND entries go beside the axes, not over the curves (tight_layout makes room: 14
    protocols' legend inside fig. 23's first panel hid half its curves)."""
    n = len(ax.get_legend_handles_labels()[0])
    if n > OUTSIDE_LEGEND:
        kw = {**kw, "loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0,
              "ncol": 1 if n <= 18 else 2}
    if n:
        ax.legend(**kw)


OUTSIDE_LEGEND = 5


def protocol_colour(k: int) -> dict:
    """Colour and line style of the k-th curve of a kind (a run's protocols, in every figure; a panel's
    ligaments): ten colours, then the ten again dash-dotted (C{k % 10} alone gave ER21 and
    DF20_EV20_ER30 one blue in a 14-protocol run, ATaT and bifurcate_CN one in fig. 32).  The
    baseline's dashes are its own style."""
    return {"color": f"C{k % 10}", "ls": "-" if k < 10 else "-."}


def save_figure(fig, path: Path, rect=None) -> Path:
    """Lay out once and render once.  bbox_inches="tight" would draw the figure a second time, and so
    does the placeholder layout engine `tight_layout` leaves behind (savefig then draws once without
    rendering "for the layout"): dropping it saves ~20 % of a figure's CPU, the PNG byte-identical."""
    with warnings.catch_warnings():  # crowded legends (many protocols): a warning, not an error
        warnings.simplefilter("ignore", UserWarning)
        fig.tight_layout(rect=rect)  # rect: the part of the figure the axes fill (room for a figure legend)
    fig.set_layout_engine(None)
    fig.savefig(path, dpi=120, metadata={"Software": None})
    pyplot().close(fig)
    return path


def moment_figure(out: Path, refined: dict, baseline: dict | None = None, labels=LABELS) -> Path:
    """Fig. 21: reaction moment about the driven axis vs the input rotation."""
    nrows, ncols, kw = MOMENT_LAYOUT
    fig, ax = subplots(nrows, ncols, **kw)
    for label, runs, style in _pairs(refined, baseline, labels):
        for k, (proto, res) in enumerate(runs.items()):
            x, y = curve(res, None, "moment", include_start=False)
            ax.plot(x, y, label=f"{label} {proto}", **{**protocol_colour(k), **style})
    ax.set_xlabel("calcaneus rotation (deg)")
    ax.set_ylabel("moment (Nm)")
    _legend(ax, fontsize=7)
    ax.set_title("Moment vs. input rotation (fig. 21)")
    return save_figure(fig, out / "fig21_moment.png")


def bone_figure(out: Path, refined: dict, baseline: dict | None, bone: str, kind: str, labels=LABELS) -> Path:
    """Fig. 22 (kind='displacement': dx, dy, dz) and fig. 23 (kind='orientation': yaw, pitch, roll)."""
    qs = ("dx", "dy", "dz") if kind == "displacement" else ("yaw", "pitch", "roll")
    unit = "mm" if kind == "displacement" else "deg"
    nrows, ncols, kw = BONE_LAYOUT
    fig, axes = subplots(nrows, ncols, **kw)
    for ax, q in zip(axes, qs):
        for label, runs, style in _pairs(refined, baseline, labels):
            for k, (proto, res) in enumerate(runs.items()):
                x, y = curve(res, bone, q)
                ax.plot(x, y, label=f"{label} {proto}", **{**protocol_colour(k), **style})
        ax.set_title(f"{bone} {q}")
        ax.set_xlabel("calcaneus rotation (deg)")
        ax.set_ylabel(unit)
    many = len(axes[0].get_legend_handles_labels()[0]) > OUTSIDE_LEGEND
    _legend(axes[-1] if many else axes[0], fontsize=7)  # beside the last panel, or inside the first
    number = 22 if kind == "displacement" else 23
    return save_figure(fig, out / f"fig{number}_{bone}_{kind}.png")


def ligament_force_figure(out: Path, refined: dict, baseline: dict | None = None, labels=LABELS) -> Path:
    """Fig. 24: total force of each ligament vs the input rotation (refined | baseline panels); a run of
    several protocols gets one panel per ligament instead (17 ligaments x 14 protocols in one panel
    were 238 curves under a legend larger than the plot)."""
    if baseline is None and len(refined) > 1:
        return _per_ligament_figure(out / "fig24_ligament_forces.png", refined, labels[0], "rotation")
    pairs = _pairs(refined, baseline, labels)
    nrows, ncols, kw = ligament_layout(len(pairs))
    fig, axes = subplots(nrows, ncols, **kw)
    for ax, (label, runs, _style) in zip(axes[0], pairs):
        k = 0
        for proto, res in runs.items():
            names = list(dict.fromkeys(r["ligament"] for r in res.ligaments))
            for n in names:
                x, y = curve(res, n, "force")
                if max(y, default=0.0) > 0.0:
                    ax.plot(x, y, label=f"{n} ({proto})" if len(runs) > 1 else n, **protocol_colour(k))
                    k += 1
        ax.set_title(f"{label}: ligament forces (fig. 24)")
        ax.set_xlabel("calcaneus rotation (deg)")
        ax.set_ylabel("force (N)")
        _legend(ax, fontsize=6, ncol=2)
    return save_figure(fig, out / "fig24_ligament_forces.png")


def stiffness_figure(out: Path, refined: dict, labels=LABELS) -> Path:
    """Fig. 32: in-situ ligament stiffness, total force vs mean fiber elongation (every step); one panel
    per ligament for a run of several protocols."""
    if len(refined) > 1:
        return _per_ligament_figure(out / "fig32_ligament_stiffness.png", refined, labels[0], "elongation")
    nrows, ncols, kw = STIFFNESS_LAYOUT
    fig, ax = subplots(nrows, ncols, **kw)
    k = 0
    for proto, res in refined.items():
        names = list(dict.fromkeys(r["ligament"] for r in res.ligaments))
        for n in names:
            rows = _ligament_rows(res, n)
            if max((r["force_N"] for r in rows), default=0.0) <= 0.0:
                continue
            ax.plot([r["elongation_mm"] for r in rows], [r["force_N"] for r in rows], marker=".", ms=3,
                    label=f"{n} ({proto})" if len(refined) > 1 else n, **protocol_colour(k))
            k += 1
    ax.set_xlabel("mean fiber elongation L - L0 (mm)")
    ax.set_ylabel("total force (N)")
    ax.set_title("In-situ ligament stiffness (fig. 32)")
    _legend(ax, fontsize=6, ncol=2)
    return save_figure(fig, out / "fig32_ligament_stiffness.png")


def _ligament_rows(res: RunResult, name: str) -> list[dict]:
    return sorted((r for r in res.ligaments if r["ligament"] == name), key=lambda r: r["step"])


def _per_ligament_figure(path: Path, runs: dict, label: str, x: str) -> Path:
    """One panel per ligament that carries force in any protocol, a colour per protocol (the colours of
    figs. 21-23), one legend in the last panel; x = 'rotation' (fig. 24) or 'elongation' (fig. 32)."""
    import math

    names = list(dict.fromkeys(r["ligament"] for res in runs.values() for r in res.ligaments))
    names = [n for n in names if any(r["force_N"] > 0.0 for res in runs.values() for r in _ligament_rows(res, n))]
    cols = 5 if len(names) + 1 > 12 else 4
    rows = max(1, math.ceil((len(names) + 1) / cols))
    fig, axes = subplots(rows, cols, figsize=(3.1 * cols, 2.4 * rows), squeeze=False)
    flat = list(axes.flat)
    handles = {}
    for ax, n in zip(flat, names):
        for k, (proto, res) in enumerate(runs.items()):
            if x == "rotation":
                xs, ys = curve(res, n, "force")
            else:
                rs = _ligament_rows(res, n)
                xs, ys = [r["elongation_mm"] for r in rs], [r["force_N"] for r in rs]
            if max(ys, default=0.0) > 0.0:
                (line,) = ax.plot(xs, ys, lw=1.2, **protocol_colour(k))
                handles.setdefault(proto, line)
        ax.set_title(n, fontsize=8)
        ax.tick_params(labelsize=6)
    for ax in flat[len(names):]:
        ax.axis("off")
    if handles and len(flat) > len(names):
        order = [p for p in runs if p in handles]  # the run's order, as in figs. 21-23
        flat[len(names)].legend([handles[p] for p in order], [f"{label} {p}" for p in order], loc="center",
                                fontsize=6, ncol=1 if len(handles) <= 8 else 2, frameon=False)
    xlabel = "calcaneus rotation (deg)" if x == "rotation" else "mean fiber elongation L - L0 (mm)"
    fig.supxlabel(xlabel, fontsize=8)
    fig.supylabel("total force (N)", fontsize=8)
    fig.suptitle("Ligament forces (fig. 24)" if x == "rotation" else "In-situ ligament stiffness (fig. 32)",
                 fontsize=10)
    return save_figure(fig, path)


CHAPTER4 = re.compile(r"^(DF20|EV20|DF20[_+\-]?EV20)[_+\-]?ER30$|^ER30$", re.IGNORECASE)


def chapter4_figures(out: Path, refined: dict) -> list[Path]:
    """Figs. 37-38: ATiF force, talus pitch/yaw, fibula yaw/dz vs calcaneus yaw, per case.

    Fig. 37: ER30 and DF20+ER30; fig. 38: EV20+ER30 and DF20+EV20+ER30.
    """
    cases = {p: r for p, r in refined.items() if CHAPTER4.match(p)}
    if not any(re.search(r"DF20|EV20", p, re.IGNORECASE) for p in cases):
        return []
    groups = {37: [p for p in cases if not re.search("EV20", p, re.IGNORECASE)],
              38: [p for p in cases if re.search("EV20", p, re.IGNORECASE)]}
    panels = (("ATiF", "force", "ATiF force (N)"), ("talus", "pitch", "talus pitch (deg)"),
              ("talus", "yaw", "talus yaw (deg)"), ("fibula", "yaw", "fibula yaw (deg)"),
              ("fibula", "dz", "fibula dz (mm)"))
    paths = []
    for number, protos in groups.items():
        if not protos:
            continue
        fig, axes = subplots(1, len(panels), figsize=(17, 3.6))
        for ax, (name, q, title) in zip(axes, panels):
            for proto in protos:
                try:
                    x, y = curve(cases[proto], name, q)
                except KeyError:
                    continue
                ax.plot(x, y, label=proto)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("calcaneus yaw (deg)")
        _legend(axes[0], fontsize=7)
        paths.append(save_figure(fig, out / f"fig{number}_chapter4.png"))
    return paths


def figure_tasks(out: Path, refined: dict[str, RunResult],
                 baseline: dict[str, RunResult] | None = None, labels=LABELS) -> list[tuple]:
    """(function, args) of every figure the results support, in the order they are listed."""
    driven = {p: r for p, r in refined.items() if any(row["moment_Nm"] != 0.0 for row in r.loads)}
    base = {p: r for p, r in (baseline or {}).items() if p in refined} or None
    tasks: list[tuple] = []
    if driven:
        tasks.append((moment_figure, (out, driven, base, labels)))
    bones = {r["bone"] for res in refined.values() for r in res.kinematics}
    if "talus" in bones:
        tasks.append((bone_figure, (out, refined, base, "talus", "displacement", labels)))
        tasks.append((bone_figure, (out, refined, base, "talus", "orientation", labels)))
    if any(res.ligaments for res in refined.values()):
        tasks.append((ligament_force_figure, (out, refined, base, labels)))
        tasks.append((stiffness_figure, (out, refined, labels)))
    tasks.append((chapter4_figures, (out, refined)))
    return tasks


def _draw(task) -> list[Path]:
    func, args = task
    got = func(*args)
    return got if isinstance(got, list) else [got]


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _processes(processes: int | None) -> int:
    if processes is not None:
        return processes
    return min(_cores(), 4)


# CPU of one figure, relative (measured in a warm worker, optimized.ankle ER30: the data comparison
# 0.54 s, a bone's three panels 0.42, ligament forces 0.31, stiffness 0.32, the moment 0.15; the
# chapter-4 pair has five panels each); unknown drawers count as one panel
_PANELS = {"comparison_figure": 4, "chapter4_figures": 8, "bone_figure": 3, "ligament_force_figure": 2,
           "stiffness_figure": 2, "moment_figure": 1}


def _cost(task) -> int:
    return _PANELS.get(getattr(task[0], "__name__", ""), 1)


class FigureWorkers:
    """Processes that draw the figures, started *before* the simulation: the first imports matplotlib,
    draws a throw-away figure (fonts, the Agg canvas) and builds the frames of a run's figures while the
    parent computes, then forks the others from itself, so matplotlib is imported and warmed once (~0.85 s
    of CPU) instead of once per worker and the figures start at once when the results are there.  The
    tasks and results travel through two pipes, pickled.  A context manager: the processes end with it,
    also on an error (they ignore Ctrl-C; the parent handles it)."""

    def __init__(self, processes: int):
        import multiprocessing as mp

        self.processes = processes
        ctx = mp.get_context("fork")
        # tasks through a Queue (its feeder thread writes the ~100 kB tasks while the parent goes on), the
        # small results through a SimpleQueue the parent reads at the end
        self._tasks, self._results = ctx.Queue(), ctx.SimpleQueue()
        self._data_figure = ctx.Event()  # set by the parent once it knows the data comparison will be drawn
        self._first = ctx.Process(target=_first_worker, args=(processes, self._tasks, self._results,
                                                              self._data_figure),
                                  name="anklec-figures", daemon=True)
        self._first.start()
        self._batches = 0
        self._waiting: dict[int, dict] = {}  # batch -> {task index: result} received ahead of its turn

    def expect_data_figure(self) -> None:
        """The run will draw the data comparison: the first worker imports its modules (DRAWING_MODULES) after
        its warm-up, while the simulation runs, if this comes before the warm-up ends (else the figure
        imports them itself, as without the call)."""
        self._data_figure.set()

    def draw(self, tasks: list[tuple]) -> list[list[Path]]:
        """The figures of `tasks`, drawn dearest first (the last one started decides when all are done),
        returned in the order of `tasks`."""
        return self.start(tasks).result()

    def start(self, tasks: list[tuple]) -> "PendingFigures":
        """Hand `tasks` to the workers (dearest first) and return at once: the caller writes its tables
        while they draw, then asks the result."""
        import pickle

        order = sorted(range(len(tasks)), key=lambda i: -_cost(tasks[i]))
        # pickled here, every task before any is sent: the Queue's feeder thread would pickle them later, and
        # one that does not pickle it drops with a printed traceback, leaving the caller waiting for ever
        payloads = []
        for i in order:
            try:
                payloads.append(pickle.dumps(tasks[i], protocol=pickle.HIGHEST_PROTOCOL))
            except Exception as exc:  # noqa: BLE001  (PicklingError, or AttributeError/TypeError from pickle)
                name = getattr(tasks[i][0], "__name__", repr(tasks[i][0]))
                raise RuntimeError(f"figure task {name} cannot be pickled for the figure workers: {exc}") from exc
        self._batches += 1
        batch = self._batches
        self._waiting[batch] = {}
        for k, payload in enumerate(payloads):
            self._tasks.put((batch, k, payload))
        return PendingFigures(order, _Batch(self, batch, len(order)))

    def _collect(self, batch: int, n: int) -> list:
        """The n results of `batch` in dispatch order (results of other batches are kept for them)."""
        got = self._waiting[batch]
        while len(got) < n:
            if not self._results._reader.poll(1.0):
                if not self._first.is_alive():
                    raise RuntimeError("the figure worker process ended before drawing every figure")
                continue
            b, k, ok, value = self._results.get()
            if b is None:  # a sibling worker died (`_watch_siblings`): its task will not be drawn
                raise value
            self._waiting.setdefault(b, {})[k] = (ok, value)
        del self._waiting[batch]
        out = []
        for k in range(n):
            ok, value = got[k]
            if not ok:
                raise value
            out.append(value)
        return out

    def close(self) -> None:
        """End every worker now (mid-figure too: an error in the run stops the drawing) and wait for them."""
        if self._first.is_alive():
            self._first.terminate()  # it kills and reaps the workers it forked before it exits
        self._first.join()
        self._tasks.cancel_join_thread()  # tasks no one took: the parent's exit does not wait to feed them
        self._tasks.close()

    def __enter__(self) -> "FigureWorkers":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Batch:
    """The pending results of one `FigureWorkers.start` call (what PendingFigures waits for)."""

    def __init__(self, workers: FigureWorkers, batch: int, n: int):
        self._workers, self._batch, self._n = workers, batch, n

    def get(self) -> list:
        return self._workers._collect(self._batch, self._n)


def _first_worker(processes: int, tasks, results, data_figure) -> None:
    """The first figure process: warm up, build the frames and import the drawing modules, fork the other workers from this warm state,
    then draw like them.  On SIGTERM (FigureWorkers.close) it kills and reaps the others, then exits."""
    import os
    import signal

    from anklelang.studies.orphans import exit_with_parent

    exit_with_parent()  # a run killed with SIGKILL mid-figure left its worker drawing on as an orphan
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    children: list[int] = []

    def stop(signum, frame) -> None:
        for pid in list(children):  # the live ones: _watch_siblings drops each it reaps
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
        os._exit(0)

    signal.signal(signal.SIGTERM, stop)
    _warm_up()
    build_frames()
    if data_figure.is_set():  # the run said it will draw the data comparison (FigureWorkers.expect_data_figure)
        import_drawing_modules()
    for _ in range(processes - 1):
        pid = os.fork()
        if pid == 0:  # a sibling: matplotlib's own fork handler drops the fonts it opened (own file handles)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            exit_with_parent()  # (its parent is this first worker, which exits with the run)
            _serve(tasks, results)
            os._exit(0)
        children.append(pid)
    if children:
        _watch_siblings(children, results)
    _serve(tasks, results)


def _watch_siblings(children: list[int], results) -> None:
    """In the first worker: a thread that reaps the siblings it forked and tells the parent when one dies
    before the run ends (the OOM killer, a signal).  Its figure would never come, and the parent, which
    watches only the first worker, waited for ever (review of session 11)."""
    import os
    import threading

    def reap() -> None:
        left = set(children)
        while left:
            try:
                pid, status = os.wait()
            except ChildProcessError:
                return
            left.discard(pid)
            if pid in children:  # reaped, its pid is free for the system to reuse: the SIGTERM handler must
                children.remove(pid)  # not kill it (that would be another process's)
            if os.WIFSIGNALED(status) or (os.WIFEXITED(status) and os.WEXITSTATUS(status) != 0):
                how = (f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
                       else f"exit status {os.WEXITSTATUS(status)}")
                results.put((None, pid, False, RuntimeError(
                    f"a figure worker (pid {pid}) ended by {how} before drawing every figure "
                    "(out of memory?); the tables are written, run again with --no-figures or more memory")))

    threading.Thread(target=reap, name="figure-siblings", daemon=True).start()


def _serve(tasks, results) -> None:
    """Draw tasks (pickled by FigureWorkers.start) from the `tasks` pipe until it says stop (None): (batch,
    index, ok, (paths, pid, CPU s) or the exception) on `results`."""
    import pickle

    while True:
        item = tasks.get()
        if item is None:
            return
        batch, k, payload = item
        try:
            value, ok = _draw_timed(pickle.loads(payload)), True
        except Exception as exc:  # noqa: BLE001  (raised again in the parent, as Pool did)
            value, ok = exc, False
        try:
            results.put((batch, k, ok, value))
        except Exception as exc:  # noqa: BLE001  (an exception that cannot be pickled)
            results.put((batch, k, False, RuntimeError(f"figure task failed: {exc!r}")))


def _draw_timed(task) -> tuple[list[Path], int, float]:
    """_draw in a worker: (its paths, the worker's pid, the CPU seconds of the drawing)."""
    import os
    import time

    cpu = time.process_time()
    paths = _draw(task)
    return paths, os.getpid(), time.process_time() - cpu


class PendingFigures:
    """Figures being drawn: `result()` waits for them and gives each task's paths in task order;
    `worker_cpu` then says how much CPU each worker spent drawing them (the summary's "figures")."""

    def __init__(self, order: list[int], pending=None, drawn: list[list[Path]] | None = None):
        self._order, self._pending, self._drawn = order, pending, drawn
        self.worker_cpu: dict[int, float] = {}  # pid -> CPU seconds drawing (figures drawn by workers)

    def result(self) -> list[list[Path]]:
        if self._drawn is None:
            drawn = self._pending.get()
            self._drawn = [[] for _ in drawn]
            for i, (paths, pid, cpu) in zip(self._order, drawn):
                self._drawn[i] = paths
                self.worker_cpu[pid] = self.worker_cpu.get(pid, 0.0) + cpu
        return self._drawn

    def paths(self) -> list[Path]:
        """Every written figure, in task order."""
        return [p for ps in self.result() for p in ps if p is not None]


def start_workers(processes: int | None = None) -> FigureWorkers | None:
    """FigureWorkers on the available cores (at most 4), or None where figures are drawn in-process
    (one core, no fork)."""
    import multiprocessing as mp

    n = _processes(processes)
    return FigureWorkers(n) if n > 1 and "fork" in mp.get_all_start_methods() else None


# modules the data comparison (fig_vs_data.png) imports when it draws: it reads the run as recorded through
# the marker frames of `anklelang.diagnose.readout`, whose package imports numba (~0.3 s of CPU), and the
# workers are forked before the run imports numba, so that figure paid the import after the driver, on the
# critical path.  The first worker imports them while the simulation runs when the run expects that figure
# (not for every run: most draw no data comparison).
DRAWING_MODULES = ("anklelang.run_vs_data", "anklelang.diagnose.readout")


def import_drawing_modules(names=None) -> None:
    """Import `names` (default DRAWING_MODULES) now: in the first figure worker, before it forks the others,
    which inherit them."""
    import importlib

    for name in names or DRAWING_MODULES:
        importlib.import_module(name)


def _warm_up() -> None:
    """Import matplotlib and draw a throw-away figure (fonts, the Agg canvas)."""
    import io

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0.0, 1.0], [0.0, 1.0], label="warm-up")
    ax.set_title("warm-up")
    ax.set_xlabel("x")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(io.BytesIO(), format="png", dpi=50)
    plt.close(fig)


def write_figures(out: Path, refined: dict[str, RunResult],
                  baseline: dict[str, RunResult] | None = None, extra: list[tuple] = (),
                  processes: int | None = None, workers: FigureWorkers | None = None,
                  labels=LABELS) -> list[Path]:
    """Every figure the results support (and `extra` (function, args) tasks); returns the written paths."""
    return start_figures(out, refined, baseline, extra, processes, workers, labels).paths()


def start_figures(out: Path, refined: dict[str, RunResult],
                  baseline: dict[str, RunResult] | None = None, extra: list[tuple] = (),
                  processes: int | None = None, workers: FigureWorkers | None = None,
                  labels=LABELS) -> PendingFigures:
    """The figures of `write_figures`, started: with `workers` it returns while they draw.

    Matplotlib's text layout makes each figure ~0.2-0.3 s of CPU, so they are drawn side by side by
    `workers` (started before the simulation, see FigureWorkers) or, without them, by processes forked
    now (the results reach those by fork, but each pays the matplotlib import first; drawn before this
    returns); `processes=1`, one core, or a platform without fork draws them here.
    """
    import multiprocessing as mp

    out.mkdir(parents=True, exist_ok=True)
    tasks = figure_tasks(out, refined, baseline, labels) + list(extra)
    n = _processes(processes)
    if workers is not None and len(tasks) > 1:
        return workers.start(tasks)
    if n > 1 and len(tasks) > 2 and "fork" in mp.get_all_start_methods():
        global _TASKS
        _TASKS = tasks
        try:
            with mp.get_context("fork").Pool(min(n, len(tasks))) as pool:
                drawn = pool.map(_draw_index, range(len(tasks)), chunksize=1)
        finally:
            _TASKS = []
    else:
        drawn = [_draw(t) for t in tasks]
    return PendingFigures(list(range(len(tasks))), drawn=drawn)


_TASKS: list[tuple] = []  # the tasks of the figures being drawn, inherited by the forked processes


def _draw_index(i: int) -> list[Path]:
    return _draw(_TASKS[i])

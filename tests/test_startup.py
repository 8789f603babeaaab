"""The warm run's start-up pieces: numba's BLAS without scipy.linalg, the figure workers' order."""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from anklelang import figures
from conftest import kill_leftovers

ROOT = Path(__file__).resolve().parents[1]

BLAS_CHECK = """
import sys
import numpy as np
import anklelang.physics  # preloads scipy.linalg.cython_blas alone
from numba import njit

@njit
def product(a, b):
    return a @ b  # numba calls BLAS dgemm through cython_blas

x = np.arange(9.0).reshape(3, 3)
assert np.array_equal(product(x, x), x @ x)
print("scipy.linalg imported:", "scipy.linalg" in sys.modules)
import scipy.linalg  # the whole package still imports afterwards
print("dgemm:", scipy.linalg.blas.dgemm(1.0, x, x).sum() == (x @ x).sum())
"""


def test_numba_gets_its_blas_without_importing_scipy_linalg():
    proc = subprocess.run([sys.executable, "-c", BLAS_CHECK], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "scipy.linalg imported: False" in proc.stdout
    assert "dgemm: True" in proc.stdout


def moment_figure(out, tag):  # named like the cheap drawer: drawn last
    return [time.monotonic(), tag]


def comparison_figure(out, tag):  # named like the dearest drawer: drawn first
    return [time.monotonic(), tag]


def test_figure_workers_draw_the_dearest_first_and_return_in_task_order(tmp_path):
    tasks = [(moment_figure, (tmp_path, "a")), (moment_figure, (tmp_path, "b")),
             (comparison_figure, (tmp_path, "c"))]
    with figures.FigureWorkers(1) as workers:  # one process: the drawing order is the dispatch order
        drawn = workers.draw(tasks)
    assert [d[1] for d in drawn] == ["a", "b", "c"]  # results in the order of the tasks
    started = {d[1]: d[0] for d in drawn}
    assert started["c"] < started["a"] < started["b"]  # the dearest first, the others in their order


def test_a_figure_is_drawn_once_when_saved(tmp_path, monkeypatch):
    """save_figure lays out with tight_layout, then renders once: the layout engine tight_layout leaves
    behind would make savefig draw the whole figure once more (without rendering) before the real draw."""
    plt = figures.pyplot()
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0.0, 1.0], [0.0, 2.0], label="x")
    ax.set_xlabel("deg")
    ax.legend()
    draws = []
    real = type(fig).draw
    monkeypatch.setattr(type(fig), "draw", lambda self, renderer: (draws.append(1), real(self, renderer))[1])
    path = figures.save_figure(fig, tmp_path / "f.png")
    assert path.is_file() and path.stat().st_size > 1000
    assert len(draws) == 1


def waits_for_go(out, tag):  # a drawer that finishes only once the caller has got control back
    go = Path(out) / "go"
    deadline = time.monotonic() + 60
    while not go.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return [go.exists(), tag]


def test_started_figures_are_drawn_while_the_caller_goes_on(tmp_path):
    """`anklec run` writes its CSVs and tables while the figure workers draw: start() hands the tasks
    over and returns; result() waits and gives each task's result in task order."""
    tasks = [(waits_for_go, (tmp_path, "a")), (waits_for_go, (tmp_path, "b"))]
    with figures.FigureWorkers(2) as workers:
        pending = workers.start(tasks)
        (tmp_path / "go").write_text("")  # a start() that waited for the drawing would never get here
        drawn = pending.result()
    assert drawn == [[True, "a"], [True, "b"]]


KILLED_MID_DRAW = """
import time
from anklelang import figures
workers = figures.FigureWorkers(2)
workers.start([(time.sleep, (120,)), (time.sleep, (120,))])  # figures that take two minutes
time.sleep(3.0)  # the first worker has warmed up, forked the second, and both have taken a task
print("drawing", flush=True)
time.sleep(120)
"""


def _descendants(pid: int) -> list[int]:
    """Children, grandchildren, ... of `pid` (the figure workers the first one forked are its children)."""
    out, todo = [], [pid]
    while todo:
        kids = [int(p) for p in subprocess.run(["pgrep", "-P", str(todo.pop())], capture_output=True,
                                                text=True).stdout.split()]
        out += kids
        todo += kids
    return out


def test_figure_workers_exit_when_the_run_is_killed():
    """`anklec run` killed with SIGKILL (a timeout, the OOM killer) mid-figure: its figure workers must not
    draw on for minutes as orphans (found after a tutorial command's timeout: a worker still running
    25 min later) — neither the first nor the one it forked."""
    import os
    import signal

    proc = subprocess.Popen([sys.executable, "-c", KILLED_MID_DRAW], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    workers: list[int] = []
    try:
        assert proc.stdout.readline().strip() == "drawing"
        deadline = time.monotonic() + 60
        while len(workers) < 2 and time.monotonic() < deadline:  # (the first forks the second after its warm-up)
            workers = _descendants(proc.pid)
            time.sleep(0.1)
        assert len(workers) == 2, f"the run should have two figure workers, found {workers}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5  # a worker checks its parent every 0.5 s; allow for a loaded machine
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), "a figure worker outlived its killed run by 5 s"
    finally:
        kill_leftovers(workers, proc)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def fails(message):  # a figure that raises
    raise ValueError(message)


def test_closed_figure_workers_end_mid_figure_and_a_figures_error_reaches_the_caller():
    """close() (the run's end, also after an error) ends both workers at once, the one the first forked
    too, even mid-figure: nothing is drawn after the command returns.  A figure's exception is raised by
    result(), as the pool did."""
    with figures.FigureWorkers(2) as workers:
        with pytest.raises(ValueError, match="no such bone"):
            workers.draw([(fails, ("no such bone",)), (time.sleep, (0.0,))])
        workers.start([(time.sleep, (120,)), (time.sleep, (120,))])
        pids = [workers._first.pid] + _descendants(workers._first.pid)
        assert len(pids) == 2
        t0 = time.monotonic()
    assert time.monotonic() - t0 < 10 and not any(_alive(p) for p in pids)


CONSOLE = """
import atexit
import sys
from pathlib import Path

marker = Path(sys.argv[1])
atexit.register(lambda: marker.write_text("atexit ran"))
sys.argv = ["anklec", "compile", sys.argv[2]]
from anklelang.cli import console_main

console_main()
"""


def test_the_console_script_exits_fast_but_flushes_and_runs_atexit_handlers(tmp_path, tiny_spec_files):
    """`anklec` ends with os._exit (the interpreter's teardown of the loaded kernels cost more than the
    report): its output into a pipe (block-buffered) must still arrive whole, atexit handlers must run
    and the exit status must be the command's."""
    import json

    spec = tiny_spec_files(tmp_path)
    marker = tmp_path / "marker"
    proc = subprocess.run([sys.executable, "-c", CONSOLE, str(marker), str(spec)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["name"]  # the whole model JSON (~100 kB) got out before the exit
    assert marker.read_text() == "atexit ran"
    marker.unlink()
    proc = subprocess.run([sys.executable, "-c", CONSOLE, str(marker), str(tmp_path / "absent.ankle")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1 and "absent.ankle" in proc.stderr
    assert marker.read_text() == "atexit ran"


def test_a_ctrl_c_dropped_in_a_ctypes_callback_is_raised_again_at_the_next_check(capsys, monkeypatch):
    """A SIGINT landing while numba loads a kernel from its cache is raised in llvmlite's ctypes callback,
    where ctypes reports it as unraisable and drops it: the run went on to its end (a flaky
    test_sigint_during_run_exits_130_with_one_line).  anklec's hook keeps it quiet and remembers it;
    check_interrupt() (per load step) raises it again.  Other unraisable errors still reach the old hook."""
    import ctypes

    from anklelang import cli

    seen = []
    monkeypatch.setattr(cli, "_INTERRUPTED", False)
    monkeypatch.setattr(sys, "unraisablehook", cli._unraisable(lambda info: seen.append(type(info.exc_value))))

    def raising(exc):
        def callback():
            raise exc
        return ctypes.CFUNCTYPE(None)(callback)

    raising(KeyboardInterrupt())()  # returns: ctypes drops the exception
    assert seen == [] and capsys.readouterr().err == ""
    with pytest.raises(KeyboardInterrupt):
        cli.check_interrupt()
    raising(ValueError("x"))()
    assert seen == [ValueError]


def _synthetic_run(protocol: str = "ER30"):
    """A RunResult with a preload and a 30 deg turn: talus curves of mixed magnitudes (one with an offset
    on its axis), two ligaments, a moment."""
    import math

    from anklelang.results import RunResult

    res = RunResult(protocol=protocol, driver="static")
    for step in range(33):
        phase, deg = ("preload", 0.0) if step < 3 else ("turn", (step - 2) * 1.0)
        res.loads.append({"step": step, "phase": phase, "input_deg": deg, "moment_Nm": -0.08 * deg ** 1.3})
        s = math.sin(deg / 9.0)
        res.kinematics.append({"step": step, "input_deg": deg, "bone": "talus", "yaw_deg": -0.7 * deg, "pitch_deg": 2.0 * s,
                               "roll_deg": 1e-3 * s, "dx_mm": 0.3 * s, "dy_mm": -0.05 * deg,
                               "dz_mm": 1000.0 + 1e-4 * deg})
        for name, k in (("ATiF", 9.0), ("CF", 4.0)):
            e = max(0.0, 0.04 * deg - 0.2)
            res.ligaments.append({"step": step, "input_deg": deg, "ligament": name, "force_N": k * e * e, "elongation_mm": e})
    return res


def test_figures_drawn_in_frames_built_ahead_are_byte_identical(tmp_path, monkeypatch):
    """A figure worker builds the empty frames (figure, axes, ticks) of a run's figures while the
    simulation runs; a figure drawn in such a frame must be the same PNG, byte for byte, as one drawn
    from scratch, and every frame of a one-model run must be taken (a layout that stopped matching its
    figure would silently give the saving up)."""
    runs = {"ER30": _synthetic_run()}
    monkeypatch.setattr(figures, "_FRAMES", {})
    fresh, framed = tmp_path / "fresh", tmp_path / "framed"
    for out in (fresh, framed):
        out.mkdir()
        if out is framed:
            figures.build_frames()
            assert sum(len(v) for v in figures._FRAMES.values()) == len(figures.RUN_FRAMES)
        for task in figures.figure_tasks(out, runs):
            figures._draw(task)
    assert not any(figures._FRAMES.values()), "a frame built ahead was not used by its figure"
    names = sorted(p.name for p in fresh.glob("*.png"))
    assert len(names) == 5
    for name in names:
        assert (fresh / name).read_bytes() == (framed / name).read_bytes(), name


ONE_COMMAND = """
import sys
from anklelang.cli import main

code = main(["compile", sys.argv[1], "-o", sys.argv[2]])
print(code, sorted(m for m in sys.modules if m.startswith("anklelang.commands.")))
"""


def test_a_command_imports_its_own_module_only(tmp_path, tiny_spec_files):
    """`anklec COMMAND` builds the options of COMMAND alone: the other commands' modules (and what they
    import) are not loaded at every start; `anklec --help` still lists them all."""
    spec = tiny_spec_files(tmp_path)
    proc = subprocess.run([sys.executable, "-c", ONE_COMMAND, str(spec), str(tmp_path / "m.json")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split(" ", 1) == ["0", "['anklelang.commands.compile']\n"]
    from anklelang.cli import COMMANDS, build_parser

    helptext = build_parser(only="compile").format_help()
    assert all(name in helptext for name in COMMANDS)


def test_the_run_summary_counts_from_the_process_start_when_anklec_is_the_process(tmp_path, tiny_spec_files):
    """summary.json "time" of `anklec run` begins with "interpreter": Python's start and the imports before
    the command (the run's own clock starts later); main() called inside a longer process leaves it out
    (its age would be that process's, e.g. pytest's)."""
    import json

    spec = tiny_spec_files(tmp_path)
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "anklelang.cli", "run", str(spec), "-p", "push", "--no-figures",
                           "-o", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    parts = json.loads((out / "summary.json").read_text())["time"]
    assert list(parts)[:3] == ["interpreter", "start-up", "spec"]
    assert 0.0 < parts["interpreter"]["cpu_s"] <= parts["interpreter"]["wall_s"] + 0.05 < 60.0


def test_a_run_of_several_protocols_draws_one_ligament_panel_each_with_the_models_name(tmp_path, monkeypatch):
    """Figs. 24 and 32 of `make demo` (17 ligaments x 14 protocols) were one panel of 238 curves under a
    legend larger than the plot, labelled 'refined' for the optimized model: several protocols now get a
    panel per loaded ligament, one legend naming the model, and a ligament that never carries force none."""
    runs = {"ER30": _synthetic_run("ER30"), "EV20_ER30": _synthetic_run("EV20_ER30")}
    for r in runs["EV20_ER30"].ligaments:
        if r["ligament"] == "CF":
            r["force_N"] = 0.0
    for res in runs.values():  # a third ligament slack throughout: no panel
        res.ligaments += [dict(r, ligament="PTiF", force_N=0.0) for r in res.ligaments if r["ligament"] == "ATiF"]
    drawn = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, path: drawn.append((fig, path)) or path)
    figures.ligament_force_figure(tmp_path, runs, None, ("optimized", "baseline"))
    figures.stiffness_figure(tmp_path, runs, ("optimized", "baseline"))
    for fig, path in drawn:
        titled = [ax.get_title() for ax in fig.axes if ax.get_title()]
        assert titled == ["ATiF", "CF"], (path.name, titled)
        (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
        assert [t.get_text() for t in legend.get_texts()] == ["optimized ER30", "optimized EV20_ER30"]
        cf = next(ax for ax in fig.axes if ax.get_title() == "CF")
        assert len(cf.get_lines()) == 1  # EV20_ER30's CF carries nothing: not drawn
    assert [p.name for _, p in drawn] == ["fig24_ligament_forces.png", "fig32_ligament_stiffness.png"]


CACHED_KERNELS = """
import sys

import numpy as np

import anklelang.physics  # noqa: F401  (numba_load installed, unless ANKLELANG_NUMBA_REFRESH=1)
from anklelang.physics.newton_kernels import move_poses, pose_increments
from numba import njit
from numba.core import caching

rng = np.random.default_rng(7)
R, p, full = np.repeat(np.eye(3)[None], 3, 0), rng.normal(size=(3, 3)), 0.1 * rng.normal(size=(3, 6))
R1, p1 = move_poses(R, p, full)  # two kernels read from the disk cache (compiled at install)
out = R1.tobytes() + p1.tobytes() + pose_increments(R, p, R1, p1).tobytes()
print("patched:", getattr(caching.Cache.load_overload, "_anklelang", False))
print("compiled:", sum(move_poses.stats.cache_misses.values()) + sum(pose_increments.stats.cache_misses.values()))
print("registries loaded:", "numba.typed.typeddict" in sys.modules)
print("results:", out.hex())
engine = move_poses.targetctx.codegen()._engine
print("symbols:", repr(sorted(engine._defined_symbols)))
if sys.argv[1] == "compile":
    @njit
    def solve(a, b):  # compiled now: numba's compile path loads the registries it needs (numba.np.linalg)
        return np.linalg.solve(a, b)

    a = np.array([[4.0, 1.0], [2.0, 3.0]])
    ok = np.allclose(solve(a, np.ones(2)), np.linalg.solve(a, np.ones(2)))
    (sig,) = move_poses.signatures  # a function compiled now that calls a cached kernel links its bitcode
    moved = njit(sig)(lambda R, p, full: move_poses(R, p, full))
    same = all(np.array_equal(x, y) for x, y in zip(moved(R, p, full), (R1, p1)))
    print("compiled after:", ok and same)
"""


def test_cached_kernels_are_read_without_the_compile_time_work_and_give_the_same_results(tmp_path):
    """anklelang.physics makes numba read a cached kernel without refreshing every typing and lowering
    registry and without parsing the library's bitcode (its defined symbols read from their own cache):
    the same results to the bit as numba's own load (ANKLELANG_NUMBA_REFRESH=1), the JIT engine knowing the
    same symbols, the registries not loaded; a function compiled afterwards still gets the registries it
    needs and links a cached kernel's bitcode."""
    import ast
    import os

    got = []
    for refresh, then in (("1", "-"), ("0", "-"), ("0", "compile")):  # numba's own; this (writes the symbol
        env = dict(os.environ, ANKLELANG_NUMBA_REFRESH=refresh,  # files); this again (reads them)
                   ANKLELANG_CACHE=str(tmp_path / "cache"))
        proc = subprocess.run([sys.executable, "-c", CACHED_KERNELS, then], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        got.append(dict(ln.split(": ", 1) for ln in proc.stdout.splitlines() if ": " in ln))
    numba_own, first, warm = got
    assert [g["compiled"] for g in got] == ["0", "0", "0"]  # (the kernel cache is warm: `make install`)
    assert numba_own["patched"] == "False" and first["patched"] == warm["patched"] == "True"
    assert numba_own["registries loaded"] == "True" and warm["registries loaded"] == "False"
    assert numba_own["results"] == first["results"] == warm["results"]
    assert warm["compiled after"] == "True"
    assert list((tmp_path / "cache" / "numba-symbols").glob("*.pkl"))
    # the names read from their files are those numba's walk of the bitcode gives; numba's own load knows
    # those too, and more (the modules its registry refresh compiles)
    own, first, warm = (set(ast.literal_eval(g["symbols"])) for g in got)
    assert first == warm and len(warm) > 50 and warm <= own


def test_a_figure_task_that_cannot_be_sent_is_an_error_not_a_wait_forever():
    """A task the workers cannot be sent (an argument that does not pickle) is raised to the caller, as the
    pool did; sent through the Queue's feeder thread it was dropped with a printed traceback and the
    caller waited for its result for ever."""
    import threading

    with figures.FigureWorkers(2) as workers:
        got = {}

        def draw():
            try:
                got["value"] = workers.draw([(time.sleep, (0.0,)), (time.sleep, (lambda: 0.0,))])
            except Exception as exc:  # noqa: BLE001
                got["error"] = exc

        t = threading.Thread(target=draw, daemon=True)
        t.start()
        t.join(30)
        waited = t.is_alive()
    t.join(10)
    assert not waited, "the caller was still waiting for a task that never reached a worker"
    assert "error" in got and "pickle" in f"{type(got['error']).__name__} {got['error']}".lower()


def dies_unless_first(first_parent: int) -> list:
    """A figure task that the first worker (a child of the test process) draws in 2 s and that kills any
    other worker (its parent is the first worker): a sibling ended by the OOM killer mid-figure."""
    import os
    import signal

    if os.getppid() != first_parent:
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(2.0)
    return []


def test_a_sibling_figure_worker_killed_mid_figure_is_an_error_not_a_wait():
    """The parent watched only the first worker: a sibling's death left `anklec run` waiting for its figure
    for ever.  Now the first worker reaps its siblings and says which one died and how, at once."""
    import os
    import threading

    tasks = [(dies_unless_first, (os.getpid(),)) for _ in range(3)]
    raised = []
    with figures.FigureWorkers(2) as workers:
        pending = workers.start(tasks)
        t = threading.Thread(target=lambda: raised.append(_raises(pending.result)), daemon=True)
        t.start()
        t.join(60.0)
    assert raised, "the parent still waits for the dead worker's figure after 60 s"
    assert isinstance(raised[0], RuntimeError) and "ended by signal 9" in str(raised[0])


def _raises(fn):
    try:
        fn()
    except Exception as exc:  # noqa: BLE001
        return exc
    return None


def test_the_sibling_reaper_forgets_each_worker_it_reaps():
    """A reaped sibling's pid is free for the system to reuse: the first worker's SIGTERM handler (which
    SIGKILLs its `children`) must not hold it any longer, or closing the figures kills another process.
    Run in a forked process whose only child is the sibling (os.wait reaps any child)."""
    import os
    import queue

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.close(r)
            sibling = os.fork()
            if sibling == 0:
                os._exit(3)  # a sibling that ends early (the OOM killer)
            children, results = [sibling], queue.Queue()
            figures._watch_siblings(children, results)
            said = results.get(timeout=30)[3]
            os.write(w, (f"{sibling in children} " + str(said)).encode())
        finally:
            os._exit(0)
    os.close(w)
    got = os.read(r, 4096).decode()
    os.close(r)
    os.waitpid(pid, 0)
    assert got.startswith("False ") and "exit status 3" in got, got


def modules_seen(names: tuple, pause: float) -> list:
    """A figure task: (this worker's pid, which of `names` it has imported when it draws)."""
    import os

    time.sleep(pause)  # long enough that both workers take one
    return [os.getpid(), [n in sys.modules for n in names]]


@pytest.mark.parametrize("expected", [True, False])
def test_a_run_that_expects_the_data_comparison_has_its_modules_imported_before_it_draws(monkeypatch, expected):
    """The data comparison imports anklelang.diagnose.readout (and with it numba, ~0.3 s of CPU) when it draws,
    after the driver, in workers forked before the run imported numba.  A run with recorded data says so
    once its spec is compiled and the first worker imports those modules while the simulation runs, before it
    forks the others; a run without data does not pay for them.  (A stdlib module stands in for them here:
    this test process may have imported the real ones already.)"""
    stand_in = ("wave",)
    assert not any(n in sys.modules for n in stand_in)
    monkeypatch.setattr(figures, "DRAWING_MODULES", stand_in)
    with figures.FigureWorkers(2) as workers:
        if expected:
            workers.expect_data_figure()  # as `anklec run` does after compiling (the warm-up takes longer)
        drawn = workers.draw([(modules_seen, (stand_in, 0.5)), (modules_seen, (stand_in, 0.5))])
    assert len({pid for pid, _ in drawn}) == 2  # both workers drew: the forked one inherited the imports
    assert all(seen == [expected] for _pid, seen in drawn)

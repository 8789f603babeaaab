"""The diagnosis's stages side by side on the worker pool (lanes.py, parallel.py) give the serial answers.

The ranking is run twice on the analytic stand-in of tests/test_diagnose.py, through the evaluator's real
batches: once with one worker (the loops, one step after the other) and once with two forked workers
(the refits and leave-one-outs side by side, speculative ones cancelled); every fit, decision, count and
the choice must be the same.  The dispatcher's order and cancellation are checked on their own.
"""
from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from anklelang.diagnose import lanes
from anklelang.diagnose.evaluate import Evaluator
from anklelang.diagnose.mechanisms import Param
from anklelang.diagnose.rank import rank

from test_diagnose import FakeEvaluator, _Effect, _eversion_lock, _library, _recordings


class _Analytic(Evaluator):
    """The evaluator's batches, pool and lanes; its runs replaced by the analytic responses (a few ms each,
    so the threads interleave)."""

    def __init__(self, workers: int):
        self._init_work(workers)
        self.step_deg = None
        self.fake = FakeEvaluator()

    def recal_parameters(self):
        return self.fake.recal_parameters()

    def predict(self, cand, x, obs, recal=None, **kw):
        time.sleep(0.003)
        return self.fake.predict(cand, x, obs, recal)


def _summary(rk, ev):
    fits = sorted(rk.fits, key=lambda f: f.cand.key)
    return {"fits": [(f.cand.key, f.x.tolist(), f.chi2_fit, f.chi2_mech_recal, f.evaluations, f.note,
                      None if f.cv is None else f.cv["chi2"], f.cv_skipped,
                      None if f.z_hold_after is None else f.z_hold_after.tolist()) for f in fits],
            "screens": [(s.cand.key, s.score) for s in rk.screens],
            "chosen": None if rk.chosen is None else (rk.chosen.cand.key, rk.chosen.x.tolist()),
            "runs": ev.n_runs}


@pytest.mark.parametrize("truth", [12.0, None])  # a found lock (the others dominated, one cv skipped); noise
def test_the_ranking_side_by_side_is_the_serial_ranking(truth):
    obs = _recordings(_eversion_lock, [truth]) if truth is not None else _recordings(seed=2)
    fit, hold = obs.split(["DF_ER"])
    weak = _Effect("weak_lock", [Param("k", "N/mm", 0, 6.0, 0, 1, 1)], _eversion_lock)  # passes far behind
    weak.family = "synthetic_weak"
    lib = [*_library(), weak]
    out = {}
    for name, workers, side_by_side in (("serial", 1, False), ("pool", 2, False), ("lanes", 2, True)):
        ev = _Analytic(workers)
        if not side_by_side:
            ev.side_by_side = False  # the pool, with the loops one step after the other (the code before lanes)
        calls = []
        try:
            rk = rank(ev, lib, fit, hold, n_refit=4, progress=lambda *a: calls.append(a))
        finally:
            ev.close()
        out[name] = {**_summary(rk, ev), "progress": calls}  # the progress bar's calls, in the same order
    assert out["lanes"] == out["pool"]  # the run count too: speculative runs are booked as discarded
    out["serial"].pop("runs"), out["pool"].pop("runs")  # (one worker counts runs differently: no pool)
    assert out["pool"] == out["serial"]
    if truth is not None:
        assert out["serial"]["chosen"][0] == "lock"
        dominated = [f for f in out["serial"]["fits"] if f[5].startswith("not refitted")]
        assert dominated, "the case must exercise the DOMINATED rule (cancelled speculative fits)"
        assert any(f[7] for f in out["serial"]["fits"]), "and a skipped leave-one-out"


def _tagged(args):
    tag, delay = args
    t = time.time()
    time.sleep(delay)
    return tag, t, os.getpid()


def test_the_dispatcher_serves_the_most_urgent_lane_first_and_drops_a_cancelled_one():
    import multiprocessing as mp

    pool = mp.get_context("fork").Pool(1)
    try:
        d = lanes.Dispatcher(pool, 1, _tagged)
        late, urgent, doomed = lanes.Lane(5), lanes.Lane(1), lanes.Lane(9)
        got = {}

        def submit(name, lane, parts):
            try:
                got[name] = list(d.imap(parts, lane))
            except lanes.Cancelled:
                got[name] = "cancelled"

        a = threading.Thread(target=submit, args=("late", late, [(f"L{i}", 0.15) for i in range(3)]))
        a.start()
        time.sleep(0.05)  # L0 is running, L1 and L2 wait
        c = threading.Thread(target=submit, args=("doomed", doomed, [("D0", 0.01)]))
        b = threading.Thread(target=submit, args=("urgent", urgent, [("U0", 0.01), ("U1", 0.01)]))
        c.start(), b.start()
        time.sleep(0.02)
        d.cancel(doomed)
        for t in (a, b, c):
            t.join(10)
        assert got["doomed"] == "cancelled"
        order = [tag for tag, _t, _pid in sorted(got["late"] + got["urgent"], key=lambda r: r[1])]
        assert order == ["L0", "U0", "U1", "L1", "L2"]  # the urgent lane overtakes what waits, in its order
        assert [r[0] for r in got["late"]] == ["L0", "L1", "L2"]  # results in submission order
        with pytest.raises(lanes.Cancelled):
            list(d.imap([("X", 0.0)], doomed))
    finally:
        pool.terminate()
        pool.join()


def test_a_lane_cancelled_while_waiting_stops_its_thread():
    ev = _Analytic(2)
    try:
        lane = lanes.Lane(3, booked=True)
        obs = _recordings(seed=1)
        ev.z_batch([(None, None, obs, None)])  # the pool forks
        errors = []

        def fit():
            with ev.in_lane(lane):
                try:
                    for _ in range(200):
                        ev.z_batch([(None, None, obs, None)] * 4)
                except lanes.Cancelled:
                    errors.append("cancelled")

        t = threading.Thread(target=fit)
        t.start()
        time.sleep(0.2)
        ev.cancel(lane)
        t.join(10)
        assert not t.is_alive() and errors == ["cancelled"]
        ev.discard(lane)
        assert ev.n_discarded > 0 and lane.runs == 0
        assert ev.n_runs == 3  # the main lane's batch only: the booked lane's runs are not the diagnosis's
        assert np.all(np.isfinite(ev.z_batch([(None, None, obs, None)])[0]))  # the pool still serves
    finally:
        ev.close()


def test_a_step_that_finished_before_it_was_found_unneeded_has_its_runs_discarded():
    """parallel.in_order: a step started ahead may finish before the loop reaches it and finds it unneeded;
    its runs are then neither the diagnosis's (n_runs) nor lost: n_discarded counts them (they were
    counted nowhere when only a thread still running booked its runs as discarded)."""
    from anklelang.diagnose import parallel

    ev = _Analytic(2)  # concurrent; the steps book runs without the pool
    step1_done = threading.Event()

    def work(i):
        ev._book(ev.lane(), 3)  # three protocol runs, in the step's (booked) lane
        if i == 1:
            step1_done.set()
        if i == 0:
            step1_done.wait(10)  # the step started ahead finishes first
        return i

    def needed(i):
        if i == 1:  # decided once its thread has ended
            for t in threading.enumerate():
                if isinstance(t, parallel._Worker) and t.lane.priority == 2:
                    t.join(10)
            return False
        return True

    applied = []
    try:
        parallel.in_order(ev, 3, work, needed, lambda i, v: applied.append((i, v)))
    finally:
        ev.close()
    assert applied == [(0, 0), (2, 2)]
    assert (ev.n_runs, ev.n_discarded) == (6, 3)


def test_a_run_made_in_a_booked_lane_is_booked_to_it(monkeypatch):
    """Evaluator.runs counts through the lock and into the calling thread's lane: a stage thread's own run
    (not a worker's) waits for its lane's commit like its batches do, and a main-thread run counts at once."""
    import backends.dart as dart

    monkeypatch.setattr(dart, "simulate", lambda model, proto, **kw: f"{proto} of {model}")
    ev = Evaluator.__new__(Evaluator)
    ev._init_work(2)
    ev.step_deg, ev.share_prefixes, ev._runs = None, False, {}
    ev.force_model = lambda model: None
    lane = lanes.Lane(2, booked=True)
    with ev.in_lane(lane):
        got = ev.runs("m", ["ER30", "EV20"], key="k")
    assert got == {"ER30": "ER30 of m", "EV20": "EV20 of m"}
    assert (lane.runs, ev.n_runs) == (2, 0)
    ev.cancel(lane)  # found unneeded: discarded with the lane
    assert (lane.runs, ev.n_runs, ev.n_discarded) == (0, 0, 2)
    ev.runs("m", ["DF20"], key="k")
    assert ev.n_runs == 1


class _Locking(_Analytic):
    """A worker's runs count under the evaluator's lock (Evaluator.runs, the force-model pass counter)."""

    def predict(self, cand, x, obs, recal=None, **kw):
        with self._count_lock:
            pass
        return super().predict(cand, x, obs, recal)


def test_forked_workers_count_under_a_lock_the_pool_was_forked_holding():
    """The pool forks inside `_dispatcher`'s hold of the counters' lock: a worker that counts a run must get
    the lock anew (evaluate._forked), or its first run waits forever on a lock no thread of it holds."""
    ev = _Locking(2)
    out = []
    try:
        t = threading.Thread(target=lambda: out.append(ev.z_batch([(None, None, _recordings(seed=1), None)] * 2)),
                             daemon=True)
        t.start()
        t.join(60)
        assert not t.is_alive(), "a forked worker blocked on the counters' lock"
    finally:
        ev.close()
    assert len(out[0]) == 2 and all(np.all(np.isfinite(z)) for z in out[0])


def test_the_report_figures_drawn_side_by_side_are_the_files_drawn_one_after_the_other(tmp_path):
    from types import SimpleNamespace

    from anklelang.diagnose.report import draw_figures

    from test_diagnose import _obs

    obs = _obs(cases=("ER", "EV_ER"), angles=(10, 30), channels=(("talus", "yaw"),))  # 3 small figures
    before = FakeEvaluator().predict(None, None, obs)
    obs.value = before + 0.3
    d = SimpleNamespace(obs=obs, pred_before=before, pred_after=None, holdout_cases=["EV_ER"])
    names = {}
    for processes in (1, 2):
        out = tmp_path / f"p{processes}"
        out.mkdir()
        names[processes] = draw_figures(d, out, processes=processes)
    assert names[1] == names[2] == ["residuals_before.png", "fit_ER.png", "fit_EV_ER.png"]
    for n in names[1]:
        assert (tmp_path / "p1" / n).read_bytes() == (tmp_path / "p2" / n).read_bytes(), n

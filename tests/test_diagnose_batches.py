"""How a batch of a diagnosis's jobs goes to the workers (Evaluator.z_batch, split_jobs) and the alternates of a
refit run side by side (refit.other_places): the same answers as one after the other, the dearest parts first.

Session 15 (diagspeed): a job that would leave a worker idle is split by protocol (a refit's line-search point,
and now the last job of an odd batch: 3 or 9 jobs on 2 workers), its dearest protocol first, so the cheap ones
share the other worker (and its preload); the alternates of a band in contention are fitted side by side.
"""
from __future__ import annotations

import pickle
import types

import numpy as np

from anklelang.diagnose import evaluate
from anklelang.diagnose.mechanisms import Param
from anklelang.diagnose.refit import LocalFit, _Problem, other_places

from test_diagnose import _Effect, _eversion_lock, _recordings
from test_diagnose_lanes import _Analytic


class _InProcess:
    """A dispatcher that records the parts it is given (in the order the workers would take them) and runs
    them here, as a worker would (Evaluator.z)."""

    def __init__(self, ev):
        self.ev, self.parts = ev, []

    def busy_without(self, lane):
        return False

    def imap(self, tasks, lane):
        for fn, blob in tasks:
            cand, x, obs, recal, _step, _share = pickle.loads(blob)  # (the stand-in inherits nothing by reference)
            self.parts.append((None if x is None else float(np.atleast_1d(x)[0]), tuple(obs.protocols())))
            active, evaluate._ACTIVE = evaluate._ACTIVE, self.ev
            try:
                yield fn(blob)  # a whole job's z, or a split part's (z, its run failed)
            finally:
                evaluate._ACTIVE = active


def _lock():
    return _Effect("lock", [Param("k", "N/mm", 0, 50, 0, 1, 1)], _eversion_lock)


def test_split_jobs_leaves_no_worker_idle_that_a_job_could_take():
    ev = _Analytic(2)
    assert [ev.split_jobs(n, busy=False) for n in (1, 2, 3, 6, 9)] == [1, 0, 1, 0, 1]
    assert ev.split_jobs(3, busy=True) == 0  # other lanes keep the workers busy: every job whole
    assert _Analytic(1).split_jobs(1, busy=False) == 0


def test_a_batch_splits_its_last_job_dearest_protocol_first_with_the_answers_of_one_worker():
    obs = _recordings(_eversion_lock, [12.0])
    fit, _hold = obs.split(["DF_ER"])
    protos = fit.protocols()
    assert len(protos) >= 2
    cand = _lock()
    jobs = [(cand, np.array([v]), fit, None) for v in (1.0, 2.0, 3.0)]
    one = _Analytic(1)
    expect = one.z_batch(jobs)
    ev = _Analytic(2)
    ev.protocol_seconds = {protos[0]: 0.1, protos[-1]: 0.9}  # the last protocol measured the dearest
    disp = _InProcess(ev)
    ev._dispatcher = lambda: disp
    got = ev.z_batch(jobs)
    for a, b in zip(got, expect):
        np.testing.assert_array_equal(a, b)
    # the first two jobs whole, the third split: its dearest protocol first (obs order otherwise)
    assert disp.parts[:2] == [(1.0, tuple(protos)), (2.0, tuple(protos))]
    rest = [p[1][0] for p in disp.parts[2:]]
    assert all(p[0] == 3.0 and len(p[1]) == 1 for p in disp.parts[2:])
    assert rest[0] == protos[-1] and sorted(rest) == sorted(protos)


def test_the_alternates_fitted_side_by_side_give_the_fit_of_one_after_the_other():
    obs = _recordings(_eversion_lock, [12.0])
    fit, _hold = obs.split(["DF_ER"])
    out = []
    for workers in (1, 2):
        ev = _Analytic(workers)
        try:
            cand, sib1, sib2 = _lock(), _lock(), _lock()
            sib1.key, sib2.key = "lock:2", "lock:3"
            x0 = np.array([1.0])
            pb = _Problem(ev, cand, fit, [1])
            z0 = ev.z(cand, x0, fit)
            pb.store(x0.tobytes(), z0)
            alternates = [(c, np.array([v]), ev.z(c, np.array([v]), fit)) for c, v in ((sib1, 30.0), (sib2, 6.0))]
            lf = LocalFit(cand, x0, z0, pb.count, pb, alternates=alternates)
            done = other_places(ev, lf)
            out.append((done.cand.key, done.x.tolist(), float(done.z @ done.z), done.count[0], dict(done.stages),
                        ev.n_runs))
        finally:
            ev.close()
    assert out[0][:5] == out[1][:5]
    assert out[0][3] > 1  # the alternates were fitted (more than the start's one run set)



def test_a_job_sends_what_the_workers_inherited_by_reference_and_the_rest_by_value(monkeypatch):
    big = {"meshes": np.arange(200_000, dtype=float)}  # stands in for the compiled model a restraint carries
    later = {"made": "after the fork"}
    job = ({"_model": big, "other": later}, np.array([1.5]), "obs", None, 10.0, True)
    blob = evaluate.pack_job(job, {id(big): "base"})
    assert len(blob) < 10_000 < len(pickle.dumps(job))  # the inherited object is not in the bytes
    worker_copy = {"meshes": np.arange(200_000, dtype=float)}  # what the fork gave the worker
    monkeypatch.setattr(evaluate, "_ACTIVE", types.SimpleNamespace(_inherited_objects={"base": worker_copy}))
    monkeypatch.setattr(evaluate, "_job", lambda args: args)  # what the worker's job would be given
    got = evaluate._packed_job(blob)
    assert got[0]["_model"] is worker_copy  # resolved to the worker's own object
    assert got[0]["other"] == later and got[0]["other"] is not later  # made later: sent by value
    np.testing.assert_array_equal(got[1], job[1])
    assert got[2:] == job[2:]

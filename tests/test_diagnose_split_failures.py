"""A job whose protocols are split over the workers (Evaluator.z_batch) scores a failed run as one worker does.

On one worker (and for a job sent whole) a candidate whose model fails one protocol's run has no runs at all
(Evaluator.runs returns None when any fails): every recorded point of the job is NaN, so every z is PENALTY.
Split by protocol (a refit's line-search point on 2 workers), each part knew only its own protocol's failure, so
the job scored PENALTY on the failed protocol's points and real residuals on the others: a different objective
with --workers 2 than with --workers 1.  The real predict and z_batch here; only the runs are stood in for.
"""
from __future__ import annotations

import numpy as np

from anklelang.diagnose import evaluate
from anklelang.diagnose.evaluate import PENALTY, Evaluator
from anklelang.diagnose.mechanisms import Param

from test_diagnose import _Effect, _eversion_lock, _recordings


class _FailsOneProtocol(Evaluator):
    """The evaluator's predict and batches; a run fails for the `bad` protocol when the candidate's x > 2."""

    def __init__(self, workers: int, bad: str):
        self._init_work(workers)
        self.step_deg, self.data_path, self.base, self.bad = None, None, None, bad

    def model(self, cand, x=None, recal=None):
        return (None if cand is None else cand.key, tuple(np.atleast_1d([] if x is None else x)))

    def runs(self, model, protocols, key, share_prefix=True, step=evaluate.SEARCH_STEP, prefixes=None):
        _key, x = model
        if self.bad in protocols and x and x[0] > 2.0:
            return None  # as the real runs: any failed protocol and the model has no runs
        return {p: x for p in protocols}

    def read(self, runs, obs, model, change=None, tare_runs=None):
        x = next(iter(runs.values()))
        return -0.6 * obs.input_deg + (x[0] if x else 0.0)


class _InProcess:
    """A dispatcher that runs the tasks here, as a worker would (the worker's evaluator: `ev`)."""

    def __init__(self, ev):
        self.ev = ev

    def busy_without(self, lane):
        return False

    def imap(self, tasks, lane):
        for t in tasks:
            yield evaluate._task(t)


def test_a_split_job_with_a_failed_run_scores_as_on_one_worker(monkeypatch):
    fit = _recordings(_eversion_lock, [12.0])
    protos = fit.protocols()
    assert len(protos) >= 2
    cand = _Effect("lock", [Param("k", "N/mm", 0, 50, 0, 1, 1)], _eversion_lock)
    jobs = [(cand, np.array([3.0]), fit, None)]  # one job on two workers: split by protocol
    one = _FailsOneProtocol(1, protos[0])
    expect = one.z_batch(jobs)
    assert np.all(expect[0] == PENALTY)  # one worker: the failed run takes the whole job
    two = _FailsOneProtocol(2, protos[0])
    monkeypatch.setattr(evaluate, "_ACTIVE", two)
    two._dispatcher = lambda: _InProcess(two)
    got = two.z_batch(jobs)
    np.testing.assert_array_equal(got[0], expect[0])
    batch = [(cand, np.array([v]), fit, None) for v in (1.0, 1.5, 3.0)]  # 3 on 2 workers: the last split
    for a, b in zip(two.z_batch(batch), one.z_batch(batch)):
        np.testing.assert_array_equal(a, b)
    ok = [(cand, np.array([1.0]), fit, None)]  # and a job without a failure is split as before
    np.testing.assert_array_equal(two.z_batch(ok)[0], one.z_batch(ok)[0])
    assert not np.any(two.z_batch(ok)[0] == PENALTY)


def test_on_forked_workers_too():
    """The same through the real pool (the part's flag set and read in the worker)."""
    fit = _recordings(_eversion_lock, [12.0])
    protos = fit.protocols()
    cand = _Effect("lock", [Param("k", "N/mm", 0, 50, 0, 1, 1)], _eversion_lock)
    jobs = [(cand, np.array([3.0]), fit, None)]
    expect = _FailsOneProtocol(1, protos[0]).z_batch(jobs)
    two = _FailsOneProtocol(2, protos[0])
    try:
        got = two.z_batch(jobs)
    finally:
        two.close()
    np.testing.assert_array_equal(got[0], expect[0])

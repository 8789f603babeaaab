"""Run many evaluations on a local process pool or a Dask cluster, results as they complete.

`Runner.run(tasks, on_result)` calls ``on_result(record)`` in the main process the
moment each evaluation finishes (the caller writes it to the store right away), so
a kill loses only what was in flight.  Tasks are submitted in chunks (a bounded
number in flight) so 1000 samples do not sit pickled in the queue at once.

Failures: an exception inside an evaluation becomes a ``failed`` record with the
reason.  If a local worker process dies (segfault, os._exit, OOM kill) the pool
breaks; the samples that were in flight are re-run one at a time in a fresh pool,
and the one that kills its worker again is recorded as failed ("worker process
died").  On Dask the scheduler itself reschedules tasks of a dead worker; a task
that kills workers repeatedly raises KilledWorker and is recorded as failed.

Stopping: inside `stop_on_signals()` (what `anklec study` runs under) SIGINT and
SIGTERM raise `StudyInterrupted`.  While the local pool runs, the signal is only
noted and acted on at a safe point (never in the middle of writing a result):
the results already finished are handed to ``on_result`` first, then the runner
raises, and leaving the `Runner` terminates its worker processes instead of
waiting for the samples in flight.  Pool workers ignore SIGINT (a Ctrl-C reaches
the whole process group; the main process stops them).  A parent killed outright
(SIGKILL) cannot stop them: each worker watches its parent and exits within
half a second of its death (`anklelang.studies.orphans`).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

from anklelang.progress import bar as progress_bar
from anklelang.studies.evaluator import EvaluatorRef
from anklelang.studies.orphans import exit_with_parent
from anklelang.studies.store import SampleRecord

_REFS: dict[str, EvaluatorRef] = {}
_POLL_S = 0.2  # how often a waiting runner looks for a stop signal


# -- stop signals ----------------------------------------------------------------------------
class StudyInterrupted(BaseException):
    """SIGINT or SIGTERM stopped the study (a BaseException: no `except Exception` swallows it)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def signal_name(self) -> str:
        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        return 128 + self.signum  # 130 for SIGINT, 143 for SIGTERM (the shell's convention)

    def __str__(self) -> str:
        return f"stopped by {self.signal_name}"


class _StopState:
    signum: int | None = None  # the first stop signal received
    defer = 0  # > 0: only note the signal; the runner raises at its next safe point


_STOP = _StopState()


def _on_stop_signal(signum, frame) -> None:
    if _STOP.signum is not None:  # already stopping: let the clean-up finish
        return
    _STOP.signum = signum
    if not _STOP.defer:
        raise StudyInterrupted(signum)


@contextmanager
def stop_on_signals(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """SIGINT/SIGTERM raise StudyInterrupted inside the block (also a SIGINT that was ignored,
    as for a background job).  Outside the main thread this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _STOP.signum = None
    previous = {s: signal.signal(s, _on_stop_signal) for s in signals}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _STOP.signum = None


def _check_stop() -> None:
    if _STOP.signum is not None:
        raise StudyInterrupted(_STOP.signum)


@contextmanager
def _deferred_stop() -> Iterator[None]:
    """A stop signal arriving in here is only noted (the caller checks with _check_stop)."""
    _STOP.defer += 1
    try:
        yield
    finally:
        _STOP.defer -= 1


@dataclass(frozen=True)
class Task:
    index: int
    params: dict[str, float]
    ref_key: str = ""  # which registered evaluator; "" = the runner's first


def evaluate_task(ref: EvaluatorRef, task: Task) -> SampleRecord:
    """Run one evaluation; any exception becomes a failed record (never raises)."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        evaluate = ref.resolve()  # the first call in a process builds the evaluator: booked as "setup"
        c1 = time.process_time()
        responses = evaluate(dict(task.params))
        out = {str(k): float(v) for k, v in responses.items()}
        c2 = time.process_time()
        cpu = {"total": c2 - c0, **({"setup": c1 - c0} if c1 - c0 > 0.01 else {}),
               **(getattr(evaluate, "last_cpu", None) or {})}
        return SampleRecord(task.index, "ok", dict(task.params), out, "", time.perf_counter() - t0,
                            dict(getattr(evaluate, "last_driver", None) or {}),
                            {k: round(v, 4) for k, v in cpu.items()})  # as stored
    except Exception as exc:  # a failed simulation is a result, not a crash of the study
        reason = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        return SampleRecord(task.index, "failed", dict(task.params), {}, reason, time.perf_counter() - t0)


def _pool_init(refs: dict[str, EvaluatorRef]) -> None:
    # a Ctrl-C goes to the whole process group: the main process stops the workers (no traceback here)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with_parent()  # a parent killed with SIGKILL leaves no worker computing or sleeping on
    _REFS.update(refs)


def _pool_run(task: Task) -> SampleRecord:
    return evaluate_task(_REFS[task.ref_key], task)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class Runner:
    """Evaluates tasks with `workers` local processes (0 = in this process) or on `scheduler`."""

    def __init__(self, refs: EvaluatorRef | Iterable[EvaluatorRef], *, workers: int | None = None,
                 scheduler: str | None = None, progress: bool = False, description: str = "samples"):
        refs = [refs] if isinstance(refs, EvaluatorRef) else list(refs)
        self.refs = {r.key: r for r in refs}
        self.default_key = refs[0].key
        self.workers = default_workers() if workers is None else int(workers)
        self.scheduler = scheduler
        self.progress = progress
        self.description = description
        self._pool: ProcessPoolExecutor | None = None
        self._solo: ProcessPoolExecutor | None = None
        self._client = None

    # -- lifecycle -------------------------------------------------------------------------
    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # stopped (signal) or failed: the samples in flight are abandoned, do not wait for them
            self.terminate()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None

    def terminate(self) -> None:
        """Stop now: kill the local worker processes (SIGTERM, then SIGKILL), drop the Dask client."""
        with _deferred_stop():  # a second signal must not cut the clean-up short
            for attr in ("_solo", "_pool"):
                pool = getattr(self, attr)
                setattr(self, attr, None)
                if pool is not None:
                    _terminate_pool(pool)
            if self._client is not None:
                client, self._client = self._client, None
                try:
                    client.close(timeout=5)
                except Exception:  # the scheduler may already be gone
                    pass

    def _new_pool(self, workers: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                   initializer=_pool_init, initargs=(self.refs,))

    # -- running ---------------------------------------------------------------------------
    def map(self, params_list: list[dict[str, float]], ref: EvaluatorRef | None = None) -> list[SampleRecord]:
        """Evaluate a batch; records in the order of `params_list`."""
        key = (ref or self.refs[self.default_key]).key
        if key not in self.refs:
            raise KeyError("evaluator not registered with this Runner")
        out: dict[int, SampleRecord] = {}
        self.run([Task(i, p, key) for i, p in enumerate(params_list)], lambda r: out.__setitem__(r.index, r))
        return [out[i] for i in range(len(params_list))]

    def run(self, tasks: list[Task], on_result: Callable[[SampleRecord], None]) -> None:
        tasks = [t if t.ref_key else Task(t.index, t.params, self.default_key) for t in tasks]
        if not tasks:
            return
        with progress_bar(self.description, len(tasks), enabled=self.progress) as advance:
            def done(rec: SampleRecord) -> None:
                on_result(rec)
                advance()

            def record(rec: SampleRecord) -> None:
                with _deferred_stop():  # a result is written whole before a stop takes effect
                    done(rec)
                _check_stop()

            if self.scheduler:
                self._run_dask(tasks, record)
            elif self.workers <= 0:
                for t in tasks:
                    record(evaluate_task(self.refs[t.ref_key], t))
            else:
                with _deferred_stop():
                    self._run_local(tasks, done)

    def _run_local(self, tasks: list[Task], done: Callable[[SampleRecord], None]) -> None:
        """Runs with stop signals deferred: it checks for one while waiting and between results."""
        in_flight_max = max(2, 2 * self.workers)
        queue = list(reversed(tasks))
        suspects: list[Task] = []
        while queue:
            _check_stop()
            if self._pool is None:
                self._pool = self._new_pool(self.workers)
            pending = {}
            try:
                while queue or pending:
                    while queue and len(pending) < in_flight_max:
                        t = queue.pop()
                        pending[self._pool.submit(_pool_run, t)] = t
                    wait(list(pending), timeout=_POLL_S, return_when=FIRST_COMPLETED)
                    # hand over every finished result before acting on a stop: none is lost
                    for fut in [f for f in pending if f.done()]:
                        rec = fut.result()  # raises BrokenProcessPool if its worker died
                        pending.pop(fut)
                        done(rec)
                    _check_stop()
            except BrokenProcessPool:
                for fut, t in pending.items():
                    if fut.done() and not fut.cancelled() and fut.exception() is None:
                        done(fut.result())
                    else:
                        suspects.append(t)
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
                _check_stop()  # workers killed by the stop signal itself (e.g. sent to the group)
            # re-run the in-flight samples of a broken pool alone, to find the one that kills workers
            while suspects:
                t = suspects.pop(0)
                self._solo = self._new_pool(1)  # on a stop, terminate() kills it (no waiting)
                fut = self._solo.submit(_pool_run, t)
                while not fut.done():
                    wait([fut], timeout=_POLL_S)
                    _check_stop()
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    _check_stop()
                    rec = SampleRecord(t.index, "failed", dict(t.params), {},
                                       "worker process died while evaluating this sample "
                                       "(crash, os._exit or out of memory)")
                solo, self._solo = self._solo, None
                solo.shutdown(wait=True)
                done(rec)

    def _run_dask(self, tasks: list[Task], done: Callable[[SampleRecord], None]) -> None:
        from distributed import Client, as_completed

        if self._client is None:
            try:
                self._client = Client(self.scheduler, timeout="20s")
            except (OSError, ValueError, TimeoutError) as exc:
                from anklelang.studies.errors import StudyError

                raise StudyError(f"cannot reach the Dask scheduler {self.scheduler!r}: {exc}") from None
            # every worker (also one restarted after a crash) gets the evaluators from a plugin,
            # so a task carries only its parameters and survives the loss of any worker
            from anklelang.studies.dask_plugin import InstallEvaluators

            self._client.register_plugin(InstallEvaluators(self.refs))
        client = self._client
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        in_flight_max = max(4, 4 * n_workers)
        queue = list(reversed(tasks))
        by_future = {}

        def submit(t: Task):
            fut = client.submit(_pool_run, t, pure=False)
            by_future[fut.key] = t
            return fut

        first = [submit(queue.pop()) for _ in range(min(in_flight_max, len(queue)))]
        ac = as_completed(first)
        for fut in ac:
            t = by_future.pop(fut.key)
            try:
                done(fut.result())
            except Exception as exc:  # KilledWorker and friends: the sample could not be run
                done(SampleRecord(t.index, "failed", dict(t.params), {},
                                  f"{type(exc).__name__}: {exc}".replace("\n", " ")))
            fut.release()
            if queue:
                ac.add(submit(queue.pop()))


def _terminate_pool(pool: ProcessPoolExecutor, grace_s: float = 5.0) -> None:
    """Kill the pool's worker processes and shut it down without waiting for their samples."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)
    pool.shutdown(wait=False, cancel_futures=True)

"""Stages of the ranking run side by side on the evaluator's workers, with the serial stages' answers.

Why: the refits were a loop of one candidate at a time, each a chain of small batches (a line-search
point is three protocol runs for two workers), so the pool idled for much of them.  Two shapes occur:

- `side_by_side`: independent pieces of work (each candidate's continuation and scoring) run in threads
  at once; every piece computes exactly what it computed alone.
- `in_order`: a loop whose step i is needed only if the steps before it say so (a candidate is not fitted
  when its start is DOMINATED times worse than the best fit before it; a leave-one-out is not run for a
  fit too far behind the leader).  The step waited for and the AHEAD steps after it run on private state,
  each in a lane of its own (lanes.py: step i yields the workers to every step before it), and the
  decisions are made in order, on the main thread, from the committed results only, exactly as the loop made them: a step
  found unneeded is cancelled and its work thrown away (booked in `Evaluator.n_discarded`, not in the
  diagnosis's run count, whether it was still running or had finished), a needed one is committed.  So the answers, the run count and the order of
  the progress calls are those of the loop; only idle workers do the speculative work.

With one worker (or an evaluator without lanes: the analytic stand-in of the tests) both run the loop
itself, one step after the other.
"""
from __future__ import annotations

import threading
from typing import Callable, Sequence

from anklelang.diagnose import lanes

AHEAD = 1  # steps started beyond the one waited for: enough to keep two workers busy (each step is a chain of
# batches), few enough that work thrown away stays small (all at once: a concealed fibula pull's nine
# dominated fits took 35 s of CPU on the idle slots before they were cancelled)
POLL_S = 0.2  # how often the main thread re-checks `unneeded_early` while it waits for a step


def _concurrent(ev) -> bool:
    return bool(getattr(ev, "concurrent", False))


class _Worker(threading.Thread):
    """fn() in a thread whose batches go to `lane`; its result, or the exception it raised."""

    def __init__(self, ev, lane: lanes.Lane, fn: Callable):
        super().__init__(daemon=True)  # an interrupted diagnosis must not wait for speculative work
        self.ev, self.lane, self.fn = ev, lane, fn
        self.value, self.error = None, None

    def run(self):
        with self.ev.in_lane(self.lane):
            try:
                self.value = self.fn()
            except BaseException as exc:  # re-raised in the main thread (Cancelled is expected there)
                self.error = exc
            finally:
                if self.lane.cancelled:  # its work was not needed: its runs are booked as discarded
                    self.ev.discard(self.lane)


def side_by_side(ev, fns: Sequence[Callable], progress: Callable[[int], None] | None = None) -> list:
    """[fn() for fn in fns], the calls running at once on the workers; `progress(done)` as each finishes,
    in order."""
    if not _concurrent(ev) or len(fns) <= 1:
        out = []
        for i, fn in enumerate(fns):
            out.append(fn())
            if progress:
                progress(i + 1)
        return out
    threads = [_Worker(ev, lanes.Lane(0), fn) for fn in fns]
    for t in threads:
        t.start()
    out = []
    for i, t in enumerate(threads):
        t.join()
        if t.error is not None:
            for other in threads:
                ev.cancel(other.lane)
            raise t.error
        out.append(t.value)
        if progress:
            progress(i + 1)
    return out


def in_order(ev, n: int, work: Callable[[int], object], needed: Callable[[int], bool],
             apply: Callable[[int, object], None], unneeded_early: Callable[[int], bool] | None = None) -> None:
    """The loop `for i in range(n): if needed(i): apply(i, work(i))`, with every work(i) started at once.

    work(i) must not change shared state (it returns what apply(i, ...) commits); needed(i) and apply run
    on the calling thread in order, and needed(i) may read only what apply committed for the steps before
    i.  unneeded_early(k), if given, may say sooner that step k will not be needed (it must never say so
    of a step that needed(k) would keep); it is asked about the steps after the one being waited for."""
    if not _concurrent(ev) or n <= 1:
        for i in range(n):
            if needed(i):
                apply(i, work(i))
        return
    threads = [_Worker(ev, lanes.Lane(i + 1, booked=True), lambda i=i: work(i)) for i in range(n)]
    started = [False] * n
    committed = [False] * n

    def start_ahead(i):  # the step waited for and AHEAD after it (not one already known to be unneeded)
        for k in range(i, min(n, i + 1 + AHEAD)):
            if not started[k] and not threads[k].lane.cancelled:
                if k > i and unneeded_early is not None and unneeded_early(k):
                    ev.cancel(threads[k].lane)
                    continue
                started[k] = True
                threads[k].start()

    try:
        for i in range(n):
            t = threads[i]
            if not needed(i):  # (always asked: it records why, e.g. Fit.dominated)
                ev.cancel(t.lane)
                continue
            if t.lane.cancelled:
                raise RuntimeError(f"parallel.in_order: step {i} was cancelled early but is needed "
                                   "(unneeded_early broke its contract)")
            start_ahead(i)
            while t.is_alive():
                t.join(POLL_S)
                if unneeded_early is not None:
                    for k in range(i + 1, n):
                        if not threads[k].lane.cancelled and unneeded_early(k):
                            ev.cancel(threads[k].lane)
            if t.error is not None:
                raise t.error
            ev.commit(t.lane)
            committed[i] = True
            apply(i, t.value)
    finally:
        for t, used in zip(threads, committed):
            if not used:  # (an error above) what it ran is discarded: now, and by its thread as it ends
                ev.cancel(t.lane)

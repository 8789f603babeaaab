"""Several stages of one diagnosis feeding one worker pool, the most urgent work first.

Why: a refit is a chain of small batches (a line-search point is one run set, three protocol runs for two
workers), so on its own it leaves a worker idle much of the time.  Independent fits therefore run side by
side, each in a thread of the parent that submits its runs here through `Evaluator.z_batch`.  Each thread
works in a `Lane`: the pool always takes the pending task of the most urgent lane (the lowest number,
first come first served within a lane), so a lane doing work ahead of its turn (a fit that may turn out
not to be needed, parallel.py) uses only what would otherwise idle, and a lane whose work is no longer
needed is cancelled: its pending tasks are dropped and its thread stops at its next batch.

A task's result never depends on which lane, thread or worker ran it: each is a deterministic run set of
one model (tests/test_diagnose_lanes.py).
"""
from __future__ import annotations

import heapq
import itertools
import threading


class Cancelled(Exception):
    """The lane's work is no longer needed (raised in its thread at its next batch)."""


class Lane:
    """The urgency of one thread's work (lower first) and whether it is still wanted.  `runs` counts the
    protocol runs it asked for, booked by its owner as used or discarded (Evaluator.commit / discard)."""

    def __init__(self, priority: int = 0, booked: bool = False, filler: bool = False):
        self.priority = priority
        self.booked = booked  # runs held here until committed (else counted at once by the evaluator)
        self.filler = filler  # background work that only fills idle workers (not counted by busy_without)
        self.cancelled = False
        self.runs = 0


MAIN = Lane(0)  # the lane of work not started in one (the main thread's stages)


class _Task:
    __slots__ = ("part", "lane", "event", "value", "error", "dropped")

    def __init__(self, part, lane: Lane):
        self.part, self.lane = part, lane
        self.event = threading.Event()
        self.value = self.error = None
        self.dropped = False


class Dispatcher:
    """`fn(part)` on a multiprocessing pool of `slots` workers, at most `slots` tasks in flight, the next
    task chosen by lane priority when a worker frees (a pool's own queue would be first come first served
    across every thread)."""

    def __init__(self, pool, slots: int, fn):
        self.pool, self.slots, self.fn = pool, max(1, int(slots)), fn
        self._lock = threading.Lock()
        self._heap: list = []
        self._seq = itertools.count()
        self._busy = 0
        self._running: set = set()
        self._closed = False

    def imap(self, parts: list, lane: Lane):
        """Yield fn(part) for every part, in order, as each is ready; Cancelled once the lane is."""
        tasks = [_Task(p, lane) for p in parts]
        with self._lock:
            if lane.cancelled or self._closed:
                raise Cancelled()
            for t in tasks:
                heapq.heappush(self._heap, (lane.priority, next(self._seq), t))
            self._fill()
        for t in tasks:
            t.event.wait()
            if t.dropped or lane.cancelled:
                raise Cancelled()
            if t.error is not None:
                raise t.error
            yield t.value

    def busy_without(self, lane: Lane) -> bool:
        """Whether other lanes' tasks (not fillers) would keep every worker busy for now (pending or running)."""
        with self._lock:
            others = sum(1 for t in self._running if t.lane is not lane and not t.lane.filler) + \
                sum(1 for item in self._heap if item[2].lane is not lane and not item[2].lane.filler)
        return others >= self.slots

    def cancel(self, lane: Lane) -> None:
        """Drop the lane's pending tasks (those running finish and are thrown away)."""
        with self._lock:
            lane.cancelled = True
            keep = []
            for item in self._heap:
                if item[2].lane is lane:
                    item[2].dropped = True
                    item[2].event.set()
                else:
                    keep.append(item)
            heapq.heapify(keep)
            self._heap = keep

    def _fill(self) -> None:  # under the lock
        while self._busy < self.slots and self._heap:
            _prio, _seq, t = heapq.heappop(self._heap)
            self._busy += 1
            self._running.add(t)
            self.pool.apply_async(self.fn, (t.part,), callback=lambda v, t=t: self._done(t, v, None),
                                  error_callback=lambda e, t=t: self._done(t, None, e))

    def _done(self, t: _Task, value, error) -> None:  # the pool's result thread
        with self._lock:
            if self._closed:
                return
            self._busy -= 1
            self._running.discard(t)
            t.value, t.error = value, error
            self._fill()
        t.event.set()

    def close(self) -> None:
        """Before the pool is terminated: every waiting thread is released (its lane's work is Cancelled)."""
        with self._lock:
            self._closed = True
            for t in list(self._running) + [item[2] for item in self._heap]:
                t.dropped = True
                t.event.set()
            self._heap, self._running = [], set()

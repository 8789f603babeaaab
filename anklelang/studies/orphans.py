"""Worker processes that exit when their parent dies (no orphans after a SIGKILL).

A pool worker blocks on its task queue; when the parent is killed outright
(SIGKILL, the OOM killer, a batch scheduler) nothing tells it so: the queue's
pipe stays open in the sibling workers, and the orphans would finish their
sample and then sleep forever.  `exit_with_parent()`, called once in each
worker, starts a daemon thread that polls the parent pid and ends the process
as soon as it changes (the orphan is re-parented to init or a subreaper).

(multiprocessing.Pool's forked workers need none of this: each closes its copy of the task
pipe's write end, so the parent's death ends their read; ProcessPoolExecutor's do not.)

Polling rather than Linux's PR_SET_PDEATHSIG: that signal fires when the
*thread* that started the worker exits, which for a pool used from a helper
thread is not the parent's death; a getppid() poll is exact and portable.
"""
from __future__ import annotations

import os
import threading

POLL_S = 0.5  # how often a worker checks its parent (a dead parent is noticed within this)

_watching_in: int | None = None  # pid of the process whose watcher runs (a forked child has none)


def exit_with_parent(poll_s: float = POLL_S) -> None:
    """In a child process: exit (status 1) within `poll_s` s of the parent's death."""
    global _watching_in
    if _watching_in == os.getpid():
        return
    parent = os.getppid()
    if parent == 1:  # already orphaned before we looked
        os._exit(1)
    _watching_in = os.getpid()

    def watch() -> None:
        ev = threading.Event()
        while not ev.wait(poll_s):
            if os.getppid() != parent:
                os._exit(1)  # no clean-up: the parent that would take the result is gone

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()

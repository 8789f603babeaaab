"""Progress bars for long work (runs over protocols, studies, calibrations, diagnosis stages).

One look for every command: rich bars with the count and the elapsed time (and an ETA where
the total is known up front), on stderr, shown only on a terminal: in a log, a pipe or a
test they stay silent (a bar redrawn into a file is only noise).
"""
from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import Callable, Iterator


def on_terminal(stream=None) -> bool:
    """True when `stream` (default stderr) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def bars(console=None, *, eta: bool = False, enabled: bool | None = None, transient: bool = True):
    """A rich Progress (a context manager) with this project's columns.  `enabled` None: on a
    terminal only (`console.is_terminal` when a console is given, else stderr)."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                               TimeRemainingColumn)

    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
    if eta:
        columns += [TextColumn("ETA"), TimeRemainingColumn()]
    if enabled is None:
        enabled = console.is_terminal if console is not None else on_terminal()
    kw = {"console": console} if console is not None else {}
    return Progress(*columns, transient=transient, disable=not enabled, **kw)


@contextmanager
def bar(description: str, total: int | None, *, enabled: bool | None = None,
        eta: bool = True) -> Iterator[Callable[[], None]]:
    """One bar of `total` items; yields `advance()` (a no-op when the bar is not shown)."""
    if enabled is None:
        enabled = on_terminal()
    if not enabled:
        yield lambda: None
        return
    with bars(eta=eta, enabled=True) as progress:
        task = progress.add_task(description, total=total)
        yield lambda: progress.advance(task)


class Stages:
    """Bars for a sequence of named stages, fed `update(stage, done, total)` (one bar per stage,
    made at its first update); silent when not on a terminal."""

    def __init__(self, enabled: bool | None = None):
        self.enabled = on_terminal() if enabled is None else enabled
        self._progress = None
        self._tasks: dict[str, int] = {}

    def __enter__(self) -> "Stages":
        if self.enabled:
            self._progress = bars(eta=True, enabled=True, transient=False)
            self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)
            self._progress = None

    def update(self, stage: str, done: int, total: int | None) -> None:
        if self._progress is None:
            return
        if stage not in self._tasks:
            self._tasks[stage] = self._progress.add_task(stage, total=total)
        self._progress.update(self._tasks[stage], completed=done, total=total)

    __call__ = update

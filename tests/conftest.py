"""Shared test fixtures."""
from __future__ import annotations

import pytest

from anklelang.tiny_model import TINY_SPEC_TEMPLATE, tiny_spec_text, tiny_study_block, write_tiny_spec  # noqa: F401


@pytest.fixture(scope="session")
def tiny_spec_files():
    """`write_tiny_spec(directory, b_fibers=4, b_toe=0.5, extra="") -> Path` of the written spec."""
    return write_tiny_spec


# The suite's long pole, first (docs/performance.md "Session 8"): its diagnosis is most of its CPU.
LONGEST_FIRST = ("tests/test_tutorial.py",)


def pytest_collection_modifyitems(config, items):
    """Long work first for `make test`'s two processes (pytest-xdist, one file per process at a
    time, `--no-loadscope-reorder`): LONGEST_FIRST, then the other files with `slow` tests, then the
    rest in file order, and in those files the slow tests first.  xdist would otherwise deal out the
    files with the most tests first (hundreds of quick language tests) and start the tutorial near
    the end; and it queues a process's next file once fewer than three of its tests are left, which
    with the long test last would leave that file waiting behind it."""
    def file_of(item) -> str:
        return item.nodeid.split("::")[0]

    def slow(item) -> bool:
        return item.get_closest_marker("slow") is not None

    slow_files = {file_of(i) for i in items if slow(i)}
    position = {}  # first appearance of each file: the files stay contiguous (module fixtures built once)
    for i in items:
        position.setdefault(file_of(i), len(position))

    def rank(item) -> tuple[int, int, bool]:
        f = file_of(item)
        group = LONGEST_FIRST.index(f) if f in LONGEST_FIRST else len(LONGEST_FIRST) + (f not in slow_files)
        return group, position[f], not slow(item)

    items.sort(key=rank)  # stable: the test order within a file kept, but its slow tests first


def kill_leftovers(pids, proc) -> None:
    """After a test that killed a parent process: SIGKILL whatever of `pids` is left (also when the test
    failed) and reap `proc`, so no worker outlives the test run."""
    import os
    import signal

    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    if proc.poll() is None:
        proc.kill()
        proc.wait()

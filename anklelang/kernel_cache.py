"""The numba force kernels' disk cache: say when they compile, and compile them once up front.

The kernels of `anklelang.physics.*_kernels` are compiled on their first call and
cached on disk (``cache=True``, in ``anklelang/physics/__pycache__`` or
$NUMBA_CACHE_DIR); later processes load them in well under a second.  The
compilation itself takes 1-2 min of CPU (106-125 s in session 7 with the compiled
Newton loop; session 8: 183 -> 107-115 s at a load average of 9-10 once the Newton loop
stopped passing literal True/False flags, each of which compiled a kernel once more, and its glue
was inlined into it; docs/performance.md "Session 8"), so:

* `announce_compilation()` prints one line when a compilation starts (otherwise a
  first run sits silent for most of a minute) and counts its seconds;
* `warm()` compiles every kernel the drivers use by running a tiny generated
  model (a cylinder and a block, one ligament, one contact) through the static and the
  dynamic driver; `make install` runs it (``python -m anklelang.kernel_cache``),
  and `anklec study` runs it in the parent before starting workers, so two
  workers never compile the same kernels side by side.
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

# entry points the drivers call from Python, by module (the other kernels are compiled into these)
ENTRY_POINTS = {
    "anklelang.physics.contact_kernels": ("all_contacts", "all_force_gaps", "side_force_gap"),
    "anklelang.physics.field_kernels": ("field_evaluate", "side_gaps", "corner_motion"),
    "anklelang.physics.fiber_kernels": ("fibers", "dead_loads"),
    "anklelang.physics.friction_kernel": ("friction", "commit", "lag"),
    "anklelang.physics.newton_kernels": ("regularised_newton_step", "move_poses", "pose_increments",
                                        "sufficient_decrease", "raised_damping", "damping_after_step"),
    "anklelang.physics.newton_loop_kernel": ("newton",),
}

MESSAGE = ("compiling the numba force kernels (once after installation or a change of "
           "anklelang/physics/*kernel*.py; 1-2 min of CPU, cached on disk afterwards) ...")


class _Counter:
    """State of the compile announcer: one line at the first compilation, seconds at depth 0."""

    def __init__(self, stream):
        self.stream, self.depth, self.announced = stream, 0, False
        self.seconds = self.cpu_seconds = 0.0  # wall and CPU (this process) spent compiling
        self._t0 = self._c0 = 0.0

    def start(self) -> None:
        if self.depth == 0:
            if not self.announced:
                self.announced = True
                print(MESSAGE, file=self.stream or sys.stderr, flush=True)  # stderr as it is now
            self._t0, self._c0 = time.perf_counter(), time.process_time()
        self.depth += 1

    def end(self) -> None:
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self._t0
            self.cpu_seconds += time.process_time() - self._c0


_ANNOUNCER: _Counter | None = None


def announce_compilation(stream=None) -> _Counter:
    """From now on, say on `stream` (default: stderr) when numba starts compiling; once per process."""
    global _ANNOUNCER
    if _ANNOUNCER is None:
        from numba.core import event

        counter = _Counter(stream)

        class Listener(event.Listener):
            def on_start(self, ev):
                counter.start()

            def on_end(self, ev):
                counter.end()

        event.register("numba:compile", Listener())
        _ANNOUNCER = counter
    return _ANNOUNCER


def compile_seconds() -> float:
    """Wall seconds this process spent compiling numba functions since `announce_compilation`."""
    return _ANNOUNCER.seconds if _ANNOUNCER is not None else 0.0


def is_warm() -> bool:
    """True if every entry point has a fresh on-disk cache entry (no compilation on first call)."""
    import importlib

    for module, names in ENTRY_POINTS.items():
        try:
            mod = importlib.import_module(module)
        except ImportError:  # renamed or removed: nothing to check
            continue
        for name in names:
            disp = getattr(mod, name, None)
            if disp is None:
                continue
            try:
                if not disp._cache._cache_file._load_index():  # numba internals: {} = missing or stale
                    return False
            except (AttributeError, OSError, EOFError, ValueError):
                return False
    return True


def warm(stream=None, force: bool = False) -> float:
    """Compile the kernels now (unless cached and not `force`); returns the seconds spent compiling."""
    stream = stream or sys.stderr
    if not force and is_warm():
        return 0.0
    from anklelang.compiler import compile_file
    from anklelang.tiny_model import write_tiny_spec
    from backends.dart import simulate

    ann = announce_compilation(stream)
    before, cpu_before = ann.seconds, ann.cpu_seconds
    with tempfile.TemporaryDirectory(prefix="anklelang-warmup-") as tmp:
        model = compile_file(write_tiny_spec(Path(tmp)))
        for driver in ("static", "dynamic"):
            simulate(model, "push", driver=driver)
    spent = ann.seconds - before
    if spent:
        print(f"numba force kernels compiled in {spent:.0f} s ({ann.cpu_seconds - cpu_before:.0f} s CPU) "
              "and cached", file=stream, flush=True)
    return spent


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    force = "--force" in args
    if not force and is_warm():
        print("numba force kernels: already compiled and cached", file=sys.stderr)
        return 0
    warm(force=force)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

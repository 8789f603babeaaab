"""Read the kernels' cached machine code without first loading numba's compiler registries.

Before numba reads a function from its disk cache (`Cache.load_overload`), it refreshes the CPU
target: it imports and installs every typing and lowering registry it has (numba.np.linalg,
the random generators, polynomials, typed dict/list/set, jitclass, ...: ~250 nested refreshes).
Only *compiling* needs them, and numba's compile path refreshes on its own
(`numba.core.compiler.compile_extra`), so a kernel that is compiled later still gets them.  Running
cached machine code needs numba's runtime (NRT) symbols, which the refresh also sets up:
`rtsys.initialize` alone.  A warm `anklec run` reads ten kernels from the cache and compiles none;
the refresh was 0.15-0.2 s of its CPU (docs/performance.md, "Session 11").

The machine code read is the same either way (the same cache entry), so every result is the same
to the bit (tests/test_startup.py).  numba's own `load_overload` is used unchanged for numba
versions other than the one this was checked on, and when ANKLELANG_NUMBA_REFRESH=1.
"""
from __future__ import annotations

import os

CHECKED_ON = "0.68."  # numba versions whose Cache.load_overload is refresh + _load_overload, as replaced here


def install() -> bool:
    """Make numba's cache read without the registry refresh; True if installed (now or before)."""
    import numba
    from numba.core import caching

    if getattr(caching.Cache.load_overload, "_anklelang", False):
        return True
    if not numba.__version__.startswith(CHECKED_ON) or os.environ.get("ANKLELANG_NUMBA_REFRESH") == "1":
        return False

    def load_overload(self, sig, target_context):
        """numba's Cache.load_overload with `rtsys.initialize` in place of `target_context.refresh()`."""
        from numba.core.runtime import rtsys

        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload._anklelang = True
    caching.Cache.load_overload = load_overload
    return True

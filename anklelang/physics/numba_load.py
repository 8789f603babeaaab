"""Read the kernels' cached machine code without the work only compiling needs (~0.35 s of a warm run).

numba reads a cached function (`Cache.load_overload`) in three steps a warm `anklec run`, which reads
ten kernels and compiles none, does not need in full:

* It refreshes the CPU target first: it imports and installs every typing and lowering registry it
  has (numba.np.linalg, the random generators, polynomials, typed dict/list/set, jitclass, ...:
  ~250 nested refreshes).  Only compiling needs them, and numba's compile path refreshes on its own
  (`numba.core.compiler.compile_extra`), so a kernel compiled later still gets them.  Running
  cached machine code needs numba's runtime (NRT) symbols: `rtsys.initialize`, done here instead.
* It parses the library's LLVM bitcode (kept beside the machine code so that a function compiled
  later can inline it; ~1 MB for the Newton loop) and walks every function and global of it to
  record which symbols the JIT engine now defines.  Here the set of names is read from a small
  content-keyed file ($ANKLELANG_CACHE/numba-symbols, written by the first load that parses) and
  the bitcode is parsed only when a library being compiled links this one.

The machine code is the same cache entry and the engine's set of defined symbols the same set, so
every result is the same to the bit (tests/test_startup.py).  numba's own code is used unchanged for
numba versions other than the one this was checked on, and when ANKLELANG_NUMBA_REFRESH=1.
Measured in docs/performance.md, "Session 11".
"""
from __future__ import annotations

import hashlib
import os

CHECKED_ON = "0.68."  # numba versions whose Cache.load_overload and CPUCodeLibrary._unserialize are as replaced
FORMAT = 1
MAX_ENTRIES = 256  # symbol sets kept (one per cached library: ~40 a kernel build)


def install() -> bool:
    """Make numba read cached kernels as above; True if installed (now or before)."""
    import numba
    from numba.core import caching, codegen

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

    library = codegen.JITCodeLibrary
    numba_unserialize = library._unserialize.__func__
    numba_module_for_linking = library._get_module_for_linking

    def _unserialize(cls, codegen_, state):
        """numba's, with the symbol names of an object-code library read from their file when there is one
        (else numba's parse and walk, the names then written for the next process)."""
        name, kind, data = state
        if kind != "object":
            return numba_unserialize(cls, codegen_, state)
        object_code, shared_bitcode = data
        key = _key(shared_bitcode)
        names = _read_names(key)
        if names is None:
            self = numba_unserialize(cls, codegen_, state)
            _write_names(key, _defined_names(self._shared_module))
            return self
        self = codegen_.create_library(name)
        assert isinstance(self, cls)
        self.enable_object_caching()
        self._set_compiled_object(object_code)
        self._anklelang_bitcode = shared_bitcode  # parsed by _get_module_for_linking, when linked
        self._finalize_final_module()
        codegen_._engine._defined_symbols |= names
        return self

    def _get_module_for_linking(self):
        """numba's, parsing a cached library's bitcode first if `_unserialize` left it unparsed."""
        bitcode = getattr(self, "_anklelang_bitcode", None)
        if bitcode is not None and self._shared_module is None:
            import llvmlite.binding as ll

            self._shared_module = ll.parse_bitcode(bitcode)
            self._anklelang_bitcode = None
        return numba_module_for_linking(self)

    load_overload._anklelang = True
    caching.Cache.load_overload = load_overload
    library._unserialize = classmethod(_unserialize)
    library._get_module_for_linking = _get_module_for_linking
    return True


def _defined_names(module) -> frozenset:
    """What numba's JitEngine._load_defined_symbols adds for `module`: its defined functions and globals."""
    return frozenset(gv.name for gsets in (module.functions, module.global_variables) for gv in gsets
                     if not gv.is_declaration)


def _cache_dir():
    from anklelang import ir_cache

    return ir_cache.cache_root() / "numba-symbols"


def _key(bitcode: bytes) -> str:
    import llvmlite
    import numba

    h = hashlib.blake2b(f"{FORMAT} {numba.__version__} {llvmlite.__version__} ".encode(), digest_size=20)
    h.update(bitcode)
    return h.hexdigest()


def _read_names(key: str) -> frozenset | None:
    from anklelang import ir_cache

    entry = ir_cache.read_entry(_cache_dir(), key, FORMAT)
    names = entry.get("names") if entry else None
    return names if isinstance(names, frozenset) and names else None


def _write_names(key: str, names: frozenset) -> None:
    from anklelang import ir_cache

    if names:
        ir_cache.write_entry(_cache_dir(), key, {"format": FORMAT, "names": names}, MAX_ENTRIES)

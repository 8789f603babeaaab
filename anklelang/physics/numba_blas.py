"""Give numba scipy's BLAS table without importing the rest of scipy.linalg (0.15-0.2 s per process).

When numba sets up its CPU target (at the first call of any compiled kernel, even one read from
the disk cache) it checks for BLAS with ``import scipy.linalg.cython_blas``, and the compiled
matrix products call BLAS through that module's function table.  Importing it runs
``scipy/linalg/__init__.py`` first, which loads LAPACK, the array-API layer and, through it,
numpy.f2py and numpy.testing: 0.15-0.2 s of CPU that every `anklec run`, study worker and
diagnosis pays before its first solve, for one extension module.

`preload_cython_blas()` loads that extension module by itself under its full name, so numba's
import finds it in ``sys.modules``.  It is the very module scipy would load (the same file, one
copy per process), so the BLAS routines are the same; a later ``import scipy.linalg`` still
imports the whole package normally.  If the file is not where scipy keeps it, nothing is done and
numba imports it the usual way.
"""
from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path

NAME = "scipy.linalg.cython_blas"


def preload_cython_blas() -> bool:
    """Load scipy.linalg.cython_blas alone (see the module docstring); True if it is loaded now."""
    if NAME in sys.modules:
        return True
    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        return False
    for folder in spec.submodule_search_locations:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = Path(folder) / "linalg" / f"cython_blas{suffix}"
            if path.is_file():
                return _load(path)
    return False


def _load(path: Path) -> bool:
    spec = importlib.util.spec_from_file_location(NAME, path)
    if spec is None or spec.loader is None:
        return False
    module = importlib.util.module_from_spec(spec)
    sys.modules[NAME] = module
    try:
        spec.loader.exec_module(module)
    except Exception:  # noqa: BLE001  (anything odd: let numba import it the usual way)
        del sys.modules[NAME]
        return False
    return True

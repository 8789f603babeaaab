"""Semantic checking: generic AST -> typed declarations (IR units), all errors collected.

Each block kind has a schema: the attributes it accepts and how their terms are read
(see `schema.Terms`).  This stage checks everything that needs no geometry: names,
references, units, value ranges, DOF logic, include-free structure, file existence
and study variable paths.  Geometry-dependent checks happen in `lower.py`.

One job per module: `decls` (the output dataclasses), `readers` (the readers' toolkit),
`anatomy_readers` / `protocol_readers` (per-kind attribute readers), `schemas` (which
attributes each kind accepts), `driver` (`resolve`), `checks` / `protocol_checks` / `lookup`
(cross-reference checks).
"""
from anklelang.resolve.decls import *  # noqa: F403 (the declaration types are this package's API)
from anklelang.resolve.decls import FIBULA_LANDMARKS, PointRef, Resolved

__all__ = ["resolve", "Resolved", "PointRef", "FIBULA_LANDMARKS", "rotation_dofs"]

_LAZY = {"resolve": "anklelang.resolve.driver", "rotation_dofs": "anklelang.resolve.protocol_checks"}


def __getattr__(name):
    """`resolve` and `rotation_dofs` on first use: the IR classes import this package for its
    declarations, and a warm run (IR from the cache) never resolves a spec (~0.05 s of imports)."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

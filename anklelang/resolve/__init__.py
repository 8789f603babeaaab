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
from anklelang.resolve.driver import resolve
from anklelang.resolve.protocol_checks import rotation_dofs

__all__ = ["resolve", "Resolved", "PointRef", "FIBULA_LANDMARKS", "rotation_dofs"]

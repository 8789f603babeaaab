"""Short labels for design-variable paths, as the thesis writes them: c(ATiF), n(PTaF).

These are display labels only, matching the thesis's Appendix-1 tables (its symbol for the toe
region is c); in the code the toe region is `toe` and a fiber count is `n_fibers` (the spec
keyword and the parameter path say `fibers`).  The diagnosis's rate candidate reports its
stiffening (`stiffening` in the spec and the code) as c, its symbol in 1 + c ln(r / r_slowest).
"""
from __future__ import annotations

_KIND = {"toe": "c", "fibers": "n", "skewness": "skew", "stiffness": "k", "first_spacing": "d1"}


def label(path: str) -> str:
    parts = path.split(".")
    if len(parts) == 3 and parts[2] in _KIND:
        return f"{_KIND[parts[2]]}({parts[1]})"
    return path


def fmt(x: float) -> str:
    """Fixed float formatting for tables (identical text for identical numbers)."""
    if x != x:
        return "nan"
    return f"{x:.10g}"

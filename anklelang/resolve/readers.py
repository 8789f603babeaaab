"""The attribute readers' toolkit: names, points, directions, checked quantities, plausibility."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Callable

import numpy as np

from anklelang import ast as A
from anklelang import units as U
from anklelang.errors import DiagnosticSink
from anklelang.resolve.decls import MAX_FIBERS, PointRef, Resolved
from anklelang.schema import Bad, Design, Terms

Reader = Callable[["_Ctx", object, Terms, A.Attr], None]


@dataclass
class _Ctx:
    sink: DiagnosticSink
    res: Resolved
    base_dir: str  # directory of the file the current block came from


def _dir_of(span: A.Span) -> str:
    return os.path.dirname(span.file) if os.path.isabs(span.file) else os.getcwd()


def _path(ctx: _Ctx, s: A.String) -> str:
    p = s.value
    return os.path.normpath(p if os.path.isabs(p) else os.path.join(_dir_of(s.span), p))


def _file(ctx: _Ctx, t: Terms, key: str, what: str, needs: str) -> tuple[str, A.Span]:
    """A file path in double quotes (relative to the spec that names it) and its span;
    `what`/`needs` name it in the messages ("a mesh file path", "'mesh' needs a file path")."""
    s = t.string(f"a {what} path in double quotes")
    if not s.value.strip():
        raise Bad(f"'{key}' needs a {needs} path, got an empty string", s.span)
    return _path(ctx, s), s.span


def _name(t: Terms, what: str) -> tuple[str, A.Span]:
    w = t.word(what)
    return w.text, w.span


def _point_ref(t: Terms) -> PointRef:
    """`(x, y, z) mm` or `landmark NAME [+ (dx, dy, dz) mm]`."""
    first = t.peek()
    if isinstance(first, A.Word) and first.text == "landmark":
        t.word()
        w = t.word("a landmark name")
        ref = PointRef(w.span, landmark=w.text)
        if t.peek_symbol("+"):
            t.symbol("+")
            ref.offset, _ = t.vector(U.LENGTH, "an offset (dx, dy, dz) mm")
        return ref
    v, sp = t.vector(U.LENGTH, "a point (x, y, z) mm or 'landmark NAME'")
    return PointRef(sp, point=v)


def _direction(t: Terms, what: str = "a direction (x, y, z)") -> tuple[np.ndarray, A.Span]:
    v, sp = t.vector(U.DIMENSIONLESS, what)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-12:
        raise Bad(f"'{t.key}' direction has zero length", sp)
    return v / n, sp


# physically plausible upper limits (IR units): above them a value is almost surely a unit slip or a
# typo, so it is a warning (the spec still compiles)
PLAUSIBLE_MAX = {
    "load": (10000.0, "N", "an ankle load is at most a few body weights (0 to 10 kN)"),
    "rate": (math.radians(2000.0), "deg/s", "ankle rotation rates are 0 to 2000 deg/s (sprains reach ~1000)"),
    "friction": (2.0, "", "joint and bone friction coefficients are 0 to 2 (cartilage ~0.01)"),
    "stiffness": (1000.0, "N/mm", "a ligament fiber is 0 to 1000 N/mm (the reference specs use 3 to 320)"),
    "steps": (10000.0, "", "a phase needs 1 to 10000 steps (about one per degree)"),
    "width": (100.0, "mm", "an insertion site is 0 to 100 mm wide (the reference specs use 15 mm at most)"),
    "density": (1.0e-8, "kg/m^3", "bone is about 1000 to 2000 kg/m^3 (1.9e-6 kg/mm^3), cartilage about 1000"),
    "duration": (600.0, "s", "a protocol phase lasts 0 to 600 s (the reference specs use 1 s)"),
    "stress": (100.0, "MPa", "cartilage carries 0 to a few tens of MPa in compression"),
    "gravity": (100000.0, "m/s^2", "gravity on Earth is 9.81 m/s^2 (a centrifuge rig at most a few g)"),
}
# and below these (but > 0): a value a thousand or more times too small, e.g. 'stiffness 20 N/m' for N/mm
PLAUSIBLE_MIN = {
    "stiffness": 0.1,  # N/mm; the reference specs use 3 to 320
    "density": 1.0e-10,  # t/mm^3 = 100 kg/m^3; '1.9e-6 kg/m^3' (for kg/mm^3) is 1.9e-18
    "gravity": 1000.0,  # mm/s^2 = 1 m/s^2: '9.81 mm/s^2' (for m/s^2) is 1000 times too small
}
_SHOWN = {"rate": math.degrees, "density": lambda v: v * 1e12, "gravity": lambda v: v / 1000.0}  # IR unit -> the unit PLAUSIBLE_MAX names


def _plausible(c, value: float, span: A.Span, what: str, key: str) -> None:
    """A warning naming `value` and the plausible range when it is above PLAUSIBLE_MAX[key] (or, > 0, below
    PLAUSIBLE_MIN[key])."""
    limit, unit, why = PLAUSIBLE_MAX[key]
    low = PLAUSIBLE_MIN.get(key)
    large = math.isfinite(value) and value > limit
    small = low is not None and math.isfinite(value) and 0 < value < low
    if not (large or small):
        return
    to = _SHOWN.get(key, lambda v: v)
    shown, lim = to(value), to(limit if large else low)
    u = f" {unit}" if unit else ""
    c.sink.warning(f"{what} {shown:g}{u} is implausibly {'large (above' if large else 'small (below'} {lim:g}{u})", span,
                   f"{why}; check the value and its unit")


def _positive(value: float, span: A.Span, what: str, allow_zero: bool = False, unit: str = "",
              shown: float | None = None) -> None:
    """`shown` (in `unit`) is the value as the message gives it when the IR unit is not the written one."""
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise Bad(f"{what} must be {'>= 0' if allow_zero else '> 0'}, got {value if shown is None else shown:g}{unit}",
                  span)


def _design_pos(t: Terms, dim: U.Dim, what: str, allow_zero: bool) -> Design:
    d = t.design(dim)
    _positive(d.value, d.span, what, allow_zero)
    if d.has_bounds:  # a study may sample the bound itself: it must be a valid value too
        _positive(d.lower, d.span, f"lower bound of {what}", allow_zero)
    return d


def _fibers(t: Terms) -> Design:
    d = t.design(U.DIMENSIONLESS, integer=True)
    if d.value < 1:
        raise Bad(f"fiber count must be a positive integer, got {d.value:g}", d.span)
    if d.has_bounds and d.lower < 1:
        raise Bad(f"lower bound of the fiber count must be >= 1, got {d.lower:g}", d.span)
    if max(d.value, d.upper or 0) > MAX_FIBERS:
        raise Bad(f"fiber count {max(d.value, d.upper or 0):g} is too large (at most {MAX_FIBERS})", d.span,
                  "a fiber bundle has tens of fibers (the thesis uses 4 to 152)")
    return d


# defaults
def _q(dim, what, allow_zero=False):
    def r(t: Terms) -> float:
        v, sp = t.quantity(dim)
        _positive(v, sp, what, allow_zero)
        return v
    return r


def _once(kw: A.Word, given: set[str], key: str) -> None:
    """`load ... direction A direction B`: a second value would silently win."""
    if kw.text in given:
        raise Bad(f"'{kw.text}' is given twice in one '{key}'", kw.span, f"give each part of '{key}' once")
    given.add(kw.text)

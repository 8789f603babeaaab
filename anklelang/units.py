"""Units and dimensions of the .ankle language, and conversion to the IR system.

IR system: mm, tonne, s, N (= t*mm/s^2), rad, MPa (= N/mm^2).  A dimension is a
vector of exponents over (length, mass, time, angle); a unit string such as
`kg/mm^3` or `N*mm` is parsed into a factor (to IR units) and a dimension.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

Dim = tuple[int, int, int, int]  # length, mass, time, angle exponents

DIMENSIONLESS: Dim = (0, 0, 0, 0)
LENGTH: Dim = (1, 0, 0, 0)
MASS: Dim = (0, 1, 0, 0)
TIME: Dim = (0, 0, 1, 0)
ANGLE: Dim = (0, 0, 0, 1)
FORCE: Dim = (1, 1, -2, 0)
STIFFNESS: Dim = (0, 1, -2, 0)  # N/mm
PRESSURE: Dim = (-1, 1, -2, 0)  # MPa
DENSITY: Dim = (-3, 1, 0, 0)
ANGULAR_VELOCITY: Dim = (0, 0, -1, 1)
MOMENT: Dim = (2, 1, -2, 0)
PENALTY: Dim = (-2, 1, -2, 0)  # pressure per length, N/mm^3
ACCELERATION: Dim = (1, 0, -2, 0)  # mm/s^2 (gravity)

DIM_NAMES: dict[Dim, str] = {
    DIMENSIONLESS: "dimensionless", LENGTH: "length", MASS: "mass", TIME: "time",
    ANGLE: "angle", FORCE: "force", STIFFNESS: "stiffness (force/length)",
    PRESSURE: "pressure", DENSITY: "density (mass/volume)",
    ANGULAR_VELOCITY: "angular velocity", MOMENT: "moment", PENALTY: "pressure per length",
    ACCELERATION: "acceleration",
    (0, 0, -1, 0): "frequency",
}

DIM_EXAMPLE: dict[Dim, str] = {
    LENGTH: "mm", MASS: "kg", TIME: "s", ANGLE: "deg", FORCE: "N", STIFFNESS: "N/mm",
    PRESSURE: "MPa", DENSITY: "kg/m^3", ANGULAR_VELOCITY: "deg/s", MOMENT: "N*mm",
    PENALTY: "N/mm^3", ACCELERATION: "m/s^2",
}

# base units: name -> (factor to IR units, dimension)
_BASE: dict[str, tuple[float, Dim]] = {
    "mm": (1.0, LENGTH), "cm": (10.0, LENGTH), "m": (1000.0, LENGTH),
    "t": (1.0, MASS), "kg": (1e-3, MASS), "g": (1e-6, MASS),
    "s": (1.0, TIME), "ms": (1e-3, TIME),
    "rad": (1.0, ANGLE), "deg": (math.pi / 180.0, ANGLE),
    "N": (1.0, FORCE), "kN": (1000.0, FORCE),
    "Nm": (1000.0, MOMENT), "Nmm": (1.0, MOMENT),
    "MPa": (1.0, PRESSURE), "kPa": (1e-3, PRESSURE), "Pa": (1e-6, PRESSURE), "GPa": (1e3, PRESSURE),
}

UNIT_NAMES = frozenset(_BASE)
_FACTOR_RE = re.compile(r"^([A-Za-z]+)(?:\^(-?\d+))?$")


class UnitError(ValueError):
    """A unit string that is not understood."""


@dataclass(frozen=True)
class Unit:
    text: str
    factor: float
    dim: Dim


def _mul(a: Dim, b: Dim, k: int = 1) -> Dim:
    return tuple(x + k * y for x, y in zip(a, b))  # type: ignore[return-value]


def parse_unit(text: str) -> Unit:
    """Parse `kg/mm^3`, `N*mm`, `deg/s`, ... into factor and dimension."""
    if not text:
        return Unit("", 1.0, DIMENSIONLESS)
    parts = re.split(r"([*/])", text)
    factor, dim, sign = 1.0, DIMENSIONLESS, 1
    for i, part in enumerate(parts):
        if i % 2 == 1:
            sign = 1 if part == "*" else -1
            continue
        m = _FACTOR_RE.match(part)
        if not m or m.group(1) not in _BASE:
            raise UnitError(f"unknown unit '{part or text}'")
        f, d = _BASE[m.group(1)]
        p = int(m.group(2) or 1) * sign
        if abs(p) > 12:
            raise UnitError(f"unit power '{part}' is out of range (at most ^12)")
        factor *= f ** p
        dim = _mul(dim, d, p)
    return Unit(text, factor, dim)


def is_unit(text: str) -> bool:
    try:
        parse_unit(text)
        return True
    except UnitError:
        return False


def dim_name(dim: Dim) -> str:
    if dim in DIM_NAMES:
        return DIM_NAMES[dim]
    names = ("length", "mass", "time", "angle")
    return " ".join(f"{n}^{e}" for n, e in zip(names, dim) if e) or "dimensionless"


def to_ir(value: float, unit_text: str, expected: Dim) -> float:
    """Convert `value unit` to IR units, checking the dimension."""
    u = parse_unit(unit_text)
    if u.dim != expected:
        raise UnitError(dimension_message(expected, u))
    return value * u.factor


def a_dim(dim: Dim) -> str:
    """'a length', 'an angle', 'a plain number (no unit)'."""
    if dim == DIMENSIONLESS:
        return "a plain number (no unit)"
    name = dim_name(dim)
    return ("an " if name[0] in "aeiou" else "a ") + name


def dimension_message(expected: Dim, got: Unit) -> str:
    given = f"'{got.text}' ({dim_name(got.dim)})" if got.text else "no unit (dimensionless)"
    ex = DIM_EXAMPLE.get(expected)
    ex_s = f", e.g. '{ex}'" if ex else ""
    return f"expected {a_dim(expected)}{ex_s}, got {given}"

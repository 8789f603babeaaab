"""Load curves of the deck: fiber force laws, load ramps, angular-velocity pulses.

Each function returns (abscissa, ordinate) lists so the tests can integrate or
interpolate exactly what the deck contains.
"""
from __future__ import annotations

COMPRESSION_REACH = 20.0  # mm of shortening covered by the tension-only curve (force 0)
TENSION_REACH = 50.0  # mm of stretch past the toe covered by the linear branch


def fiber_force_curve(toe: float, stiffness: float) -> tuple[list[float], list[float]]:
    """Force (N) vs elongation (mm) of one fiber: 0 for compression and the toe, then k per mm.

    Negative points come first and the curve passes through (0, 0), as
    *MAT_SPRING_NONLINEAR_ELASTIC requires.
    """
    if toe < 0:
        raise ValueError(f"negative toe region {toe} mm")
    xs = [-COMPRESSION_REACH, 0.0]
    ys = [0.0, 0.0]
    if toe > 0:
        xs.append(toe)
        ys.append(0.0)
    xs.append(toe + TENSION_REACH)
    ys.append(stiffness * TENSION_REACH)
    return xs, ys


def ramp_hold(t_start: float, t_ramp_end: float, t_end: float) -> tuple[list[float], list[float]]:
    """0 until t_start, linear to 1 at t_ramp_end, 1 until t_end (a load's time scale)."""
    xs, ys = [0.0], [0.0]
    if t_start > 0:
        xs.append(t_start)
        ys.append(0.0)
    xs += [t_ramp_end, max(t_end, t_ramp_end * (1 + 1e-9) + 1e-9)]
    ys += [1.0, 1.0]
    return xs, ys


def velocity_pulse(angle: float, t0: float, t1: float, t_end: float,
                   ramp_fraction: float = 0.1) -> tuple[list[float], list[float]]:
    """Angular velocity (rad/s) that is 0 outside [t0, t1] and integrates to `angle`.

    Trapezoid with ramps of ramp_fraction*(t1-t0) at both ends so the rigid
    body is not jerked; the plateau is angle / (duration - ramp).
    """
    duration = t1 - t0
    if duration <= 0:
        raise ValueError("rotation phase with non-positive duration")
    tr = ramp_fraction * duration
    omega = angle / (duration - tr)
    xs = [0.0] if t0 > 0 else []
    ys = [0.0] if t0 > 0 else []
    xs += [t0, t0 + tr, t1 - tr, t1]
    ys += [0.0, omega, omega, 0.0]
    if t_end > t1:
        xs.append(t_end)
        ys.append(0.0)
    return xs, ys


def constant_zero(t_end: float) -> tuple[list[float], list[float]]:
    """The zero curve used to hold a DOF still during a window."""
    return [0.0, t_end], [0.0, 0.0]


def integrate(xs: list[float], ys: list[float]) -> float:
    """Trapezoidal integral of a piecewise-linear curve (exact for it)."""
    return sum(0.5 * (ys[i] + ys[i + 1]) * (xs[i + 1] - xs[i]) for i in range(len(xs) - 1))

"""Load curves of the deck: fiber force laws, load ramps, angular-velocity pulses.

Each function returns (abscissa, ordinate) lists so the tests can integrate or
interpolate exactly what the deck contains.
"""
from __future__ import annotations

COMPRESSION_REACH = 20.0  # mm of shortening covered by the tension-only curve (force 0)
TENSION_REACH = 50.0  # mm of stretch past the toe covered by the linear branch


def fiber_force_curve(toe: float, stiffness: float, compression_reach: float = COMPRESSION_REACH,
                      tension_reach: float = TENSION_REACH) -> tuple[list[float], list[float]]:
    """Force (N) vs elongation (mm) of one fiber: 0 for compression and the toe, then k per mm.

    Negative points come first and the curve passes through (0, 0), as
    *MAT_SPRING_NONLINEAR_ELASTIC requires.  The reaches set how far the curve
    extends (CalculiX holds a curve constant past its ends, so its deck asks for more).
    """
    if toe < 0:
        raise ValueError(f"negative toe region {toe} mm")
    xs = [-compression_reach, 0.0]
    ys = [0.0, 0.0]
    if toe > 0:
        xs.append(toe)
        ys.append(0.0)
    xs.append(toe + tension_reach)
    ys.append(stiffness * tension_reach)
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


def arc_velocity(pulse: tuple[list[float], list[float]], axis, point, start, t0: float, t1: float,
                 t_end: float, samples: int = 200):
    """Velocity curves (vx, vy, vz) of a point carried around `axis` through `point` by `pulse`.

    LS-DYNA turns a rigid body about its centre of mass; prescribing these
    centre-of-mass velocities as well makes the motion a rotation about
    `point`.  Returns (times, [vx, vy, vz], end position).
    """
    import numpy as np

    a = np.asarray(axis, float) / np.linalg.norm(axis)
    r0 = np.asarray(start, float) - np.asarray(point, float)
    t = np.unique(np.concatenate([np.linspace(t0, t1, samples), [x for x in pulse[0] if t0 <= x <= t1]]))
    omega = np.interp(t, pulse[0], pulse[1])
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * np.diff(t))])
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    r = r0 * c + np.cross(a, r0) * s + np.outer(1 - c[:, 0], a) * (a @ r0)  # Rodrigues
    v = omega[:, None] * np.cross(a, r)
    times = ([0.0] if t0 > 0 else []) + t.tolist() + ([t_end] if t_end > t1 else [])
    comps = []
    for k in range(3):
        comps.append(([0.0] if t0 > 0 else []) + v[:, k].tolist() + ([0.0] if t_end > t1 else []))
    return times, comps, np.asarray(point, float) + r[-1]

"""Restarts in direction for a fitted vector parameter (a force; a marker frame's rotation or offset).

A local trust-region fit of a vector moves its direction only as far as its forward differences see a
way downhill, and the response of the ankle to a force is not smooth in its direction (a contact that
engages, a bone that seats elsewhere).  Measured on a concealed 130 N push on the navicular: the local
fit and the continuation along its own ray (continuation.py, which only scales the vector) stopped 16 deg
and 18 % off the truth, at chi-square 147.5, where the truth's own vector scores 75.0.  So the fitted
direction is also probed turned: at the fitted magnitude, on cones of RING_DEG around it (AZIMUTHS
directions on each, the rings staggered), and the local fit resumes from a probe that gains much.  This
is a multi-start on the sphere around the fit, for any bone and any direction: nothing here knows which
way a force should point.
"""
from __future__ import annotations

import math

import numpy as np

RING_DEG = (12.0, 30.0)  # cone half-angles around the fitted direction
AZIMUTHS = 6  # directions per cone (the second cone turned by half the spacing)


def _frame(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit vector d and to each other."""
    e1 = np.cross(d, np.eye(3)[int(np.argmin(np.abs(d)))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def turned(d: np.ndarray, angle_deg: float, azimuth_deg: float) -> np.ndarray:
    """The unit vector d turned by angle_deg toward the azimuth azimuth_deg (about d, from _frame's e1)."""
    e1, e2 = _frame(d)
    a, phi = math.radians(angle_deg), math.radians(azimuth_deg)
    return math.cos(a) * d + math.sin(a) * (math.cos(phi) * e1 + math.sin(phi) * e2)


def direction_points(cand, x: np.ndarray) -> list[np.ndarray]:
    """The fit with each of its vector parameters (Candidate.vector_groups, offsets from `off`) turned on
    the RING_DEG cones at its fitted length, clipped to the bounds; [] for a candidate without a vector or
    a vector fitted to nothing."""
    lo, hi = cand.bounds()
    off = cand.x_off()
    out: list[np.ndarray] = []
    for group in cand.vector_groups():
        idx = np.asarray(group, int)
        v = x[idx] - off[idx]
        m = float(np.linalg.norm(v))
        if m <= 1e-3 * float(np.min((hi - lo)[idx])):
            continue  # switched off: no direction to turn
        d = v / m
        for ring, angle in enumerate(RING_DEG):
            for i in range(AZIMUTHS):
                az = (i + 0.5 * ring) * 360.0 / AZIMUTHS
                xp = x.copy()
                xp[idx] = np.clip(off[idx] + m * turned(d, angle, az), lo[idx], hi[idx])
                if not np.allclose(xp, x) and not any(np.allclose(xp, q) for q in out):
                    out.append(xp)
    return out

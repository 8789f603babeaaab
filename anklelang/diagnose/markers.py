"""What a misregistered marker frame does to recorded kinematics.

A marker cube is screwed to the bone and its pose is registered to the bone's
anatomical frame once.  If that registration is off by a constant rotation Q
(rotation vector, body-fixed) and an origin offset t (mm, tibia frame at
neutral), the laboratory decomposes the bone's true relative rotation R_rel in
the wrong axes, Q^T R_rel Q (axis "crosstalk": a large yaw leaks into pitch
and roll), and tracks a point t away from the true origin, whose displacement
is d + (R_rel - I) t.  Neither changes the simulation; both change what is
compared with it.
"""
from __future__ import annotations

import numpy as np

from anklelang.physics.kinematics import rotvec_to_matrix, zyx_angles, zyx_matrix

KINEMATIC_ORDER = ("yaw", "pitch", "roll", "dx", "dy", "dz")


def as_recorded(kin: dict[str, float], rotation_deg, translation_mm) -> dict[str, float]:
    """Simulated yaw/pitch/roll (deg) and dx/dy/dz (mm) as a misregistered frame records them."""
    R = zyx_matrix(*np.radians([kin["yaw"], kin["pitch"], kin["roll"]]))
    Q = rotvec_to_matrix(np.radians(np.asarray(rotation_deg, float)))
    yaw, pitch, roll = np.degrees(zyx_angles(Q.T @ R @ Q))
    t = np.asarray(translation_mm, float)
    d = np.array([kin["dx"], kin["dy"], kin["dz"]]) + (R @ t - t)
    return {"yaw": float(yaw), "pitch": float(pitch), "roll": float(roll),
            "dx": float(d[0]), "dy": float(d[1]), "dz": float(d[2])}

"""Rotations and the thesis's kinematic read-out (intrinsic yaw-pitch-roll).

Bone motion is reported relative to the bone's unloaded neutral pose, in the
tibia (world) frame: with R0 and R the neutral and current orientations of the
bone's anatomical frame, the relative rotation is R_rel = R @ R0.T (the rotation
that carries the neutral bone into the current one, expressed in world axes).
R_rel = Rz(yaw) @ Ry(pitch) @ Rx(roll): yaw about Z, then pitch about the
rotated Y, then roll about the twice-rotated X (Shabana's intrinsic Z-Y-X).
"""
from __future__ import annotations

import numpy as np


def skew(v) -> np.ndarray:
    """[v]x, so that skew(v) @ w == cross(v, w); works on (..., 3) arrays."""
    v = np.asarray(v, float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotvec_to_matrix(w) -> np.ndarray:
    """Rodrigues: the rotation exp([w]x) for a rotation vector w (rad)."""
    w = np.asarray(w, float)
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / th**2 * K @ K


def matrix_to_rotvec(R) -> np.ndarray:
    """Inverse of rotvec_to_matrix (angle in [0, pi])."""
    R = np.asarray(R, float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-8:
        return 0.5 * v
    if np.pi - th < 1e-6:  # near pi: axis from the symmetric part
        B = (R + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(B)))
        axis = B[:, i] / np.sqrt(max(B[i, i], 1e-300))
        return axis * th
    return th / (2.0 * np.sin(th)) * v


def axis_angle(axis, angle) -> np.ndarray:
    a = np.asarray(axis, float)
    return rotvec_to_matrix(a / np.linalg.norm(a) * float(angle))


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], float)


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], float)


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)


def zyx_matrix(yaw, pitch, roll) -> np.ndarray:
    """Rz(yaw) @ Ry(pitch) @ Rx(roll): intrinsic Z, then Y', then X''."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def zyx_angles(R) -> tuple[float, float, float]:
    """(yaw, pitch, roll) in rad with R = Rz(yaw) Ry(pitch) Rx(roll); pitch in [-pi/2, pi/2]."""
    R = np.asarray(R, float)
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
    else:  # gimbal lock: put everything in yaw
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
        roll = 0.0
    return yaw, pitch, roll


def relative_motion(R, p, R0, p0) -> tuple[float, float, float, np.ndarray]:
    """Yaw, pitch, roll (rad) of R @ R0.T and the origin displacement p - p0 (world)."""
    yaw, pitch, roll = zyx_angles(np.asarray(R) @ np.asarray(R0).T)
    return yaw, pitch, roll, np.asarray(p, float) - np.asarray(p0, float)

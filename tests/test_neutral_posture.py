"""The posture angles of benchmarks/neutral_posture.py on synthetic feet with known angles.

A foot whose sole is perpendicular to the tibia reads 0 deg; turned by a known dorsiflexion (-Y,
the protocols' sign) or inversion (-X) it reads that angle back, and a calcaneus whose inferior
border rises at a known angle gives that calcaneal pitch.  Geometry only (milliseconds).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from neutral_posture import Foot, calcaneal_pitch  # noqa: E402

# Right foot below the tibia (world +Z distal, +Y medial, -X anterior): tuber and five metatarsal heads
# on the plane z = 70 mm, MT1 medial, the 2nd head straight anterior of the tuber (the foot axis is -X).
TUBER = np.array([20.0, 0.0, 70.0])
HEADS = np.array([[-150.0, 25.0, 70.0], [-160.0, 0.0, 70.0], [-155.0, -5.0, 70.0],
                  [-148.0, -18.0, 70.0], [-135.0, -30.0, 70.0]])


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])}[axis]


def _foot(R: np.ndarray) -> Foot:
    pivot = np.array([0.0, 0.0, 20.0])  # the ankle
    move = lambda p: (p - pivot) @ R.T + pivot  # noqa: E731
    return Foot(move(TUBER), move(HEADS), medial=np.array([0.0, 1.0, 0.0]))


def test_the_90_deg_foot_reads_zero():
    df, inv = _foot(np.eye(3)).tibia_angles(np.array([0.0, 0.0, -1.0]))
    assert df == pytest.approx(0.0, abs=1e-9) and inv == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("deg", [-12.0, 7.5])
def test_dorsiflexion_is_read_back(deg):
    # a dorsiflexion of +deg is a rotation of -deg about tibia Y (common/mait_jig.ankle's DF sign)
    df, inv = _foot(_rot("y", -deg)).tibia_angles(np.array([0.0, 0.0, -1.0]))
    assert df == pytest.approx(deg, abs=1e-6)
    assert inv == pytest.approx(0.0, abs=1e-6)


def test_inversion_is_read_back_about_the_foot_axis():
    # the foot's long axis (heel -> 2nd head) is tibia -X here, so inversion is a rotation about -X
    df, inv = _foot(_rot("x", -6.0)).tibia_angles(np.array([0.0, 0.0, -1.0]))
    assert inv == pytest.approx(6.0, abs=1e-6)
    assert df == pytest.approx(0.0, abs=1e-6)


def test_a_tilted_tibial_axis_reads_as_the_foot_tilted_the_other_way():
    axis = _rot("y", -5.0) @ np.array([0.0, 0.0, -1.0])  # the proximal tibia leaning posteriorly (+X)
    df, _ = _foot(np.eye(3)).tibia_angles(axis)
    assert df == pytest.approx(-5.0, abs=1e-6)  # the shank leaning back over the heel = plantarflexion


def test_calcaneal_pitch_of_a_known_wedge():
    foot = _foot(np.eye(3))
    pitch = np.radians(20.0)
    # a calcaneus: its inferior border rises anteriorly at 20 deg from the tuber (posterior end), the
    # body above the border; the long axis of the foot is -X
    u = np.linspace(0.0, 80.0, 41)
    border = np.column_stack([TUBER[0] - u, np.zeros_like(u), TUBER[2] - u * np.tan(pitch)])
    body = border + np.array([0.0, 0.0, -15.0])
    pts = np.vstack([border, body])
    assert calcaneal_pitch(pts, foot, foot.up) == pytest.approx(20.0, abs=0.01)

"""A bone's rotation offset (`turn angle A about AXIS through POINT`, tibia frame): its mesh, centroid
and sites are the un-turned ones rigidly rotated, and wrong input is a located error."""
from __future__ import annotations

import numpy as np
import pytest

from anklelang.compiler import check_file, compile_file


def _compiled(tmp_path, tiny_spec_files, extra=""):
    spec = tiny_spec_files(tmp_path, extra=extra)
    return compile_file(spec)


def _rot_z(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_turn_rotates_mesh_centroid_and_fibers_rigidly(tmp_path, tiny_spec_files):
    (tmp_path / "a").mkdir()
    plain = _compiled(tmp_path / "a", tiny_spec_files)
    point = np.array([3.0, -2.0, 5.0])
    extra = "override bone talus {\n  turn angle 10 deg about (0, 0, 1) through (3, -2, 5) mm\n}\n"
    (tmp_path / "b").mkdir()
    turned = _compiled(tmp_path / "b", tiny_spec_files, extra)
    R = _rot_z(10.0)
    b0 = next(b for b in plain.bones if b.name == "talus")
    b1 = next(b for b in turned.bones if b.name == "talus")
    T0, T1 = np.array(b0.mesh_to_world), np.array(b1.mesh_to_world)
    np.testing.assert_allclose(T1[:3, :3], R @ T0[:3, :3], atol=1e-12)
    np.testing.assert_allclose(T1[:3, 3], R @ (T0[:3, 3] - point) + point, atol=1e-9)
    np.testing.assert_allclose(b1.com, R @ (np.array(b0.com) - point) + point, atol=1e-6)
    assert b1.turn is not None and b1.turn.angle == pytest.approx(np.deg2rad(10.0))
    # fiber ends on the turned bone move with it (sites are re-projected onto the same mesh points)
    f0 = next(l for l in plain.ligaments if l.name == "A").fibers
    f1 = next(l for l in turned.ligaments if l.name == "A").fibers
    ins0, ins1 = np.array(f0.insertion), np.array(f1.insertion)
    np.testing.assert_allclose(ins1, (ins0 - point) @ R.T + point, atol=1e-6)
    np.testing.assert_allclose(np.array(f1.origin), np.array(f0.origin), atol=1e-9)  # on the tibia


@pytest.mark.parametrize("line, message", [
    ("turn angle 0 deg about (0, 0, 1) through (0, 0, 0) mm", "non-zero angle"),
    ("turn angle 45 deg about (0, 0, 1) through (0, 0, 0) mm", "at most 30 deg"),
    ("turn angle 5 deg about (0, 0, 1)", "'through (x, y, z) mm'"),
    ("turn angle 5 deg about (0, 0, 1) through (0, 0, 0) mm angle 3 deg", "'angle' once"),
    ("turn angle 5 mm about (0, 0, 1) through (0, 0, 0) mm", "angle"),
])
def test_turn_errors_are_located(tmp_path, tiny_spec_files, line, message):
    spec = tiny_spec_files(tmp_path, extra=f"override bone talus {{\n  {line}\n}}\n")
    model, diags = check_file(spec)
    errs = [d for d in diags if d.is_error]
    assert model is None and errs, [d.render() for d in diags]
    hit = next((d for d in errs if message in d.message), None)
    assert hit is not None, [d.message for d in errs]
    assert hit.line == spec.read_text().splitlines().index(f"  {line}") + 1


def test_ground_bone_cannot_turn(tmp_path, tiny_spec_files):
    spec = tiny_spec_files(tmp_path, extra="override bone tibia {\n  turn angle 5 deg about (0, 0, 1) through (0, 0, 0) mm\n}\n")
    model, diags = check_file(spec)
    assert model is None
    assert any("cannot have a turn" in d.message for d in diags if d.is_error)

"""Geometry from the real BodyParts3D meshes: frames, sites, IOM, cartilage, gaps, SDF."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from anklelang.geometry.frames import auto_landmark, mass_properties, tibia_frame
from anklelang.geometry.meshes import is_watertight, load_mesh, mesh_sha256, transformed
from anklelang.geometry.sites import grid_layout, project_to_surface, spread_site

MESHES = Path(__file__).resolve().parents[1] / "meshes"
CAP_Z = 179.0  # just below the crop cap at z = 179.5


@pytest.fixture(scope="module")
def tibia():
    return load_mesh(MESHES / "tibia.stl")


@pytest.fixture(scope="module")
def frame(tibia):
    return tibia_frame(tibia, exclude_above_z=CAP_Z)


def test_load_mesh_is_cached_by_content(tmp_path, tibia):
    copy = tmp_path / "t.stl"
    copy.write_bytes((MESHES / "tibia.stl").read_bytes())
    assert load_mesh(copy) is tibia
    assert mesh_sha256(copy) == "00129dc6a8628a24a079cf19e5e6f18a180e8e55e386b62df43e9f22f3319ec0"
    assert is_watertight(tibia)
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    moved = transformed(tibia, T)
    assert moved is transformed(tibia, T)
    assert np.allclose(moved.vertices - tibia.vertices, [1.0, 2.0, 3.0])
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "missing.stl")


def test_tibia_frame_axes(frame):
    origin, R, lm = frame
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    assert np.allclose(np.cross(R[:, 0], R[:, 1]), R[:, 2], atol=1e-9)
    talus = load_mesh(MESHES / "talus.stl")
    talus_local = R.T @ (talus.center_mass - origin)
    assert talus_local[2] > 5.0  # Z points distally, toward the talus
    apex_local = R.T @ (lm["medial_malleolus_apex"] - origin)
    assert apex_local[1] > 10.0 and abs(apex_local[0]) < 1e-9
    assert R[2, 2] < -0.95  # Z is close to -Z_mesh (inferior)
    assert R[0, 1] > 0.8  # Y leans toward +X_mesh (medial)
    # the origin is on the distal tibial surface, over the talar dome
    closest, dist, normal = project_to_surface(load_mesh(MESHES / "tibia.stl"), origin)
    assert dist < 1e-6 and normal[2] < -0.5


def test_landmarks(tibia, frame):
    origin, R, lm = frame
    fib = load_mesh(MESHES / "fibula.stl")
    lat = auto_landmark(fib, "lateral_malleolus", R, exclude_above_z=CAP_Z)
    apex = auto_landmark(fib, "lateral_malleolus_apex", R, exclude_above_z=CAP_Z)
    assert apex[2] == pytest.approx(fib.vertices[:, 2].min(), abs=0.5)
    assert 5.0 < R[:, 2] @ (apex - lat) < 15.0  # centroid of the distal 20 mm
    assert fib.contains(lat[None])[0]
    assert np.allclose(auto_landmark(tibia, "plafond", R), origin)
    with pytest.raises(ValueError, match="unknown landmark"):
        auto_landmark(tibia, "knee", R)


def test_mass_properties_match_trimesh():
    talus = load_mesh(MESHES / "talus.stl")
    rho = 1.9e-9
    mass, com, inertia = mass_properties(talus, rho)
    assert mass == pytest.approx(talus.volume * rho)
    assert np.allclose(com, talus.center_mass)
    assert np.allclose(inertia, inertia.T)
    assert np.all(np.linalg.eigvalsh(inertia) > 0)
    # solid-sphere check of the formula: I = 2/5 m r^2
    s = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    m, c, I = mass_properties(s, 1.0)
    assert np.allclose(np.diag(I), 0.4 * m * 100.0, rtol=2e-3)


def test_grid_layout_orders_fibers_consistently():
    assert grid_layout(1, 5, 0) == [(0.0, 0.0)]
    line = grid_layout(5, 10, 0)
    assert [t for t, _ in line] == [-0.5, -0.25, 0.0, 0.25, 0.5]
    patch = grid_layout(7, 10, 6)
    assert len(patch) == 7 and len(set(patch)) == 7
    assert min(t for t, _ in patch) == -0.5 and max(s for _, s in patch) == 0.5


def test_spread_site_on_surface_and_spans_width(tibia, frame):
    _, _, lm = frame
    center = lm["medial_malleolus_apex"] + [0.0, 0.0, 4.0]
    for n, width in ((5, 10.0), (9, 6.0)):
        pts = spread_site(tibia, center, width, [0.0, 1.0, 0.0], n)
        _, dist, _ = trimesh.proximity.closest_point(tibia, pts)
        assert dist.max() < 0.1
        span = np.linalg.norm(pts[-1] - pts[0])
        assert 0.85 * width < span < 1.05 * width
    one = spread_site(tibia, center, 10.0, [0.0, 1.0, 0.0], 1)
    c, _, _ = project_to_surface(tibia, center)
    assert np.allclose(one[0], c)
    patch = spread_site(tibia, center, 8.0, [0.0, 1.0, 0.0], 6, width2=4.0)
    assert patch.shape == (6, 3)
    assert trimesh.proximity.closest_point(tibia, patch)[1].max() < 0.1
    with pytest.raises(ValueError, match="normal to the surface"):
        _, _, nrm = project_to_surface(tibia, center)
        spread_site(tibia, center, 5.0, nrm, 3)

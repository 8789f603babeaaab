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


# ---------------------------------------------------------------- closest points
def test_surface_index_matches_trimesh_exact():
    from anklelang.geometry.closest import SurfaceIndex

    talus = load_mesh(MESHES / "talus.stl")
    rng = np.random.default_rng(3)
    pts = talus.vertices[rng.integers(0, len(talus.vertices), 600)] + rng.normal(0, 2.0, (600, 3))
    _, d, _, _ = SurfaceIndex.of(talus).nearest(pts)
    _, du, _ = trimesh.proximity.closest_point(talus, pts)
    assert np.abs(np.abs(d) - du).max() < 1e-3
    far = du > 0.05
    assert np.array_equal(d[far] < 0, talus.contains(pts[far]))


def test_winding_counts_overlapping_forefoot_shells():
    from anklelang.geometry.winding import ColumnIndex

    fore = load_mesh(MESHES / "forefoot.stl")
    rng = np.random.default_rng(4)
    pts = fore.vertices[rng.integers(0, len(fore.vertices), 3000)] + rng.normal(0, 1.5, (3000, 3))
    w = ColumnIndex(fore.triangles).winding(pts)
    assert np.allclose(w, np.round(w)) and set(np.round(w)) <= {0.0, 1.0, 2.0}
    assert (np.round(w) == 2).any()  # some points sit where two shells overlap
    parity = np.round(w) % 2 == 1
    assert np.array_equal(parity[:200], fore.contains(pts[:200]))


# ---------------------------------------------------------------- IOM
def test_iom_spacing_follows_geometric_series(tibia):
    from anklelang.geometry.iom import iom_positions, place_iom

    fib = load_mesh(MESHES / "fibula.stl")
    level = np.array([-93.9, -43.5, 80.0])  # near the distal syndesmosis
    t0, _, _ = project_to_surface(tibia, level)
    f0, _, _ = project_to_surface(fib, level)
    up = np.array([0.0, 0.0, 1.0])
    tib, fibp, pos = place_iom(tibia, fib, t0, f0, up, 10, 1.2, 1.0)
    d = np.diff(pos)
    assert d[0] == pytest.approx(1.0)
    assert np.allclose(d[1:] / d[:-1], 1.2)
    assert np.allclose((tib - t0) @ up, pos, atol=1e-6)
    assert np.allclose((fibp - f0) @ up, pos, atol=1e-6)
    assert trimesh.proximity.closest_point(tibia, tib)[1].max() < 1e-6
    assert trimesh.proximity.closest_point(fib, fibp)[1].max() < 1e-6
    assert np.allclose(iom_positions(4, 1.0, 2.0), [0, 2, 4, 6])
    with pytest.raises(ValueError, match="runs past the end of the tibia"):
        place_iom(tibia, fib, t0, f0, up, 30, 1.2, 1.0)
    with pytest.raises(ValueError, match="skewness"):
        place_iom(tibia, fib, t0, f0, up, 5, 0.0, 1.0)


# ---------------------------------------------------------------- cartilage
def test_cartilage_between_spheres_closes_gap():
    from anklelang.geometry.cartilage import build_layer

    a = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    b = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    b.apply_translation([0.0, 0.0, 21.5])  # 1.5 mm gap along z
    A = build_layer(a, b, within=3.0)
    B = build_layer(b, a, within=3.0)
    k = int(np.argmax(A["points"][:, 2]))
    j = int(np.argmin(B["points"][:, 2]))
    assert A["gap_before"] == pytest.approx(1.5, abs=0.05)  # faceted spheres
    assert A["thickness"][k] == pytest.approx((A["gap"][k] - 0.1) / 2)
    # the two layer tops meet with the residual gap left
    top_a = A["points"][k] + A["normals"][k] * A["thickness"][k]
    top_b = B["points"][j] + B["normals"][j] * B["thickness"][j]
    assert 0.0 < top_b[2] - top_a[2] <= 0.2
    assert A["gap_after"] == pytest.approx(0.1, abs=1e-9)
    alone = build_layer(a, b, within=3.0, opposing_thickness=0.0)  # bare bone opposite
    assert alone["thickness"][k] == pytest.approx(A["gap"][k] - 0.1)
    assert alone["gap_after"] == pytest.approx(0.1, abs=1e-9)
    everything = build_layer(a, b, within=1e3, facing_cos=-1.0)
    assert everything["areas"].sum() == pytest.approx(a.area, rel=1e-9)
    with pytest.raises(ValueError, match="within"):
        build_layer(a, b, within=0.5)


def test_cartilage_plafond_on_real_meshes(tibia, frame):
    from anklelang.geometry.cartilage import build_layer

    origin, R, _ = frame
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ origin
    tib_w = transformed(tibia, T)
    tal_w = transformed(load_mesh(MESHES / "talus.stl"), T)
    L = build_layer(tib_w, tal_w, within=5.0)
    g, t = L["gap"], L["thickness"]
    assert np.all(g < 5.0) and np.all((t >= 0.3 - 1e-12) & (t <= 3.0 + 1e-12))
    assert np.all(L["normals"][:, 2] > 0.0)  # facing distally toward the talus (world +Z)
    assert 900.0 < L["areas"].sum() < 1300.0  # plafond + medial facet (SOURCE.md: 1016 + 164)
    assert L["gap_before"] == pytest.approx(-0.10, abs=0.05)
    allow = (g > 2 * 0.3 + 0.1) & (g < 2 * 3.0)
    residual = g - 2 * t  # both layers follow the same rule
    assert allow.sum() > 1000 and np.all(residual[allow] <= 0.2 + 1e-9)
    fixed = build_layer(tib_w, tal_w, within=5.0, thickness=1.0)
    assert np.all(fixed["thickness"] == 1.0)


# ---------------------------------------------------------------- gaps
def test_joint_gaps_reproduce_source_table():
    from anklelang.geometry.gaps import joint_gap

    talus = load_mesh(MESHES / "talus.stl")
    r = joint_gap(talus, load_mesh(MESHES / "calcaneus.stl"))
    assert r["min_gap"] == pytest.approx(-1.05, abs=0.15)
    assert r["max_penetration"] == pytest.approx(-r["min_gap"])
    assert r["area_within_1mm"] == pytest.approx(672.0, rel=0.1)
    assert np.allclose(r["closest_point"], [-87.2, -44.9, 46.3], atol=1.5)
    r = joint_gap(load_mesh(MESHES / "fibula.stl"), talus, samples=3000)
    assert r["min_gap"] == pytest.approx(2.28, abs=0.15) and r["max_penetration"] == 0.0


# ---------------------------------------------------------------- SDF
def test_sdf_accuracy_speed_and_cache(tmp_path, monkeypatch):
    import time

    from anklelang.geometry.closest import SurfaceIndex
    from anklelang.geometry.sdf import SignedDistanceGrid, cache_dir

    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path))
    nav = load_mesh(MESHES / "navicular.stl")
    grid = SignedDistanceGrid.build(nav, spacing=0.5, margin=4.0)
    assert list(cache_dir().glob("*.npz"))
    # nodes within 2 mm of the surface are exact
    rng = np.random.default_rng(5)
    idx = np.column_stack([rng.integers(0, s, 30000) for s in grid.shape])
    v = grid.values[tuple(idx.T)]
    node_pts = grid.lo + idx * grid.spacing
    sel = np.abs(v) < 2.0
    _, du, _ = trimesh.proximity.closest_point(nav, node_pts[sel][:800])
    assert np.abs(np.abs(v[sel][:800]) - du).max() < 0.02
    # interpolated queries in the band
    pts = nav.vertices[rng.integers(0, len(nav.vertices), 1000)] + rng.uniform(-1.5, 1.5, (1000, 3))
    d, grad = grid.query(pts)
    _, du, _ = trimesh.proximity.closest_point(nav, pts)
    ref = np.where(nav.contains(pts), -du, du)
    err = np.abs(d - ref)
    assert np.percentile(err, 99) < 0.1 and err.max() < 0.3
    clear = np.abs(ref) > 0.3
    assert np.array_equal(d[clear] < 0, ref[clear] < 0)
    # gradient ~ outward unit normal near the surface
    _, _, _, nrm = SurfaceIndex.of(nav).nearest(pts)
    ok = np.abs(ref) < 1.0
    assert np.median(np.einsum("ij,ij->i", grad[ok], nrm[ok])) > 0.95
    # outside the grid: +margin, zero gradient
    d_out, g_out = grid.query(np.array([[1e4, 0.0, 0.0]]))
    assert d_out[0] == 4.0 and not g_out.any()
    # speed sanity: 5,000 points
    q = pts[rng.integers(0, len(pts), 5000)]
    grid.query(q)
    t0 = time.perf_counter()
    for _ in range(10):
        grid.query(q)
    assert (time.perf_counter() - t0) / 10 < 0.02
    # second build comes from the disk cache and matches
    t0 = time.perf_counter()
    again = SignedDistanceGrid.build(nav, spacing=0.5, margin=4.0)
    assert time.perf_counter() - t0 < 1.0
    assert np.allclose(again.values, grid.values, atol=1e-5)

"""IR content of a compiled spec: frames, fibers on the surfaces, protocols, parameters."""
from pathlib import Path

import numpy as np
import pytest

from anklelang.compiler import compile_file, compile_text
from anklelang.geometry.meshes import load_mesh, transformed
from anklelang.geometry.sites import project_points

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures"


@pytest.fixture(scope="module")
def model():
    return compile_file(FIX / "mini.ankle")


def world_mesh(model, name):
    b = model.bone(name)
    return transformed(load_mesh(b.mesh_file), b.T)


def test_world_is_the_tibia_frame(model):
    tib = model.bone("tibia")
    assert model.ground == "tibia"
    assert np.allclose(tib.frame.origin, 0) and np.allclose(tib.frame.R, np.eye(3))
    T = tib.T
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9) and np.linalg.det(T[:3, :3]) > 0
    # +Z distal: the talus is distal to the plafond origin, the tibia shaft proximal
    talus_c = np.asarray(model.bone("talus").landmarks["centroid"])
    assert talus_c[2] > 5.0
    assert np.asarray(tib.landmarks["centroid"])[2] < -20.0
    # +Y toward the medial malleolus apex; the fibula is lateral (-Y)
    apex = np.asarray(tib.landmarks["medial_malleolus_apex"])
    assert apex[1] > 10.0 and abs(apex[0]) < 1e-6
    assert np.asarray(model.bone("fibula").landmarks["lateral_malleolus"])[1] < -20.0
    # mesh +X (BodyParts3D medial) maps mostly onto world +Y
    assert (T[:3, :3] @ np.array([1.0, 0, 0]))[1] > 0.8


def test_offset_is_applied_in_the_tibia_frame(model):
    calc, tal = model.bone("calcaneus"), model.bone("talus")
    assert np.allclose(calc.offset, (0, 0, 1.15))
    assert np.allclose(calc.T[:3, 3] - tal.T[:3, 3], (0, 0, 1.15))
    assert np.allclose(calc.T[:3, :3], tal.T[:3, :3])


def test_mass_properties_in_world(model):
    tal = model.bone("talus")
    assert tal.density == pytest.approx(1.9e-9)
    assert tal.mass == pytest.approx(30290 * 1.9e-9, rel=0.01)  # volume from meshes/SOURCE.md
    assert np.allclose(tal.com, tal.landmarks["centroid"], atol=0.5)
    I = np.asarray(tal.inertia)
    assert np.allclose(I, I.T) and np.all(np.linalg.eigvalsh(I) > 0)


def test_fibers_count_and_on_surfaces(model):
    lig = model.ligament("ATiF")
    assert lig.n_fibers == lig.fibers.n == 8
    o, i, rest = lig.fibers.arrays()
    for pts, bone in ((o, "tibia"), (i, "fibula")):
        _, dist, _ = project_points(world_mesh(model, bone), pts)
        assert dist.max() < 0.1
    assert np.allclose(rest, np.linalg.norm(i - o, axis=1))
    assert lig.l0 == pytest.approx(rest.mean())
    assert (lig.toe, lig.stiffness, lig.fibers.toe) == (1.3, 20.0, 1.3)
    # the site spreads 15 mm along the surface
    assert 12.0 < np.linalg.norm(o[-1] - o[0]) < 16.0


def test_sites_are_on_the_surface_and_tangent(model):
    for s in model.sites:
        _, dist, normals = project_points(world_mesh(model, s.bone), np.asarray([s.center]))
        assert dist[0] < 1e-6
        assert abs(np.dot(s.direction, normals[0])) < 1e-6 and np.linalg.norm(s.direction) == pytest.approx(1)


def test_protocol_states_loads_and_rotation(model):
    p = model.protocol("ER30")
    pre, rot, hold = p.phases
    assert [ph.kind for ph in p.phases] == ["preload", "rotate", "hold"]
    assert pre.dofs["tibia"] == ("fixed",) * 6
    assert pre.dofs["calcaneus"] == ("free", "free", "free", "fixed", "fixed", "fixed")
    assert pre.dofs["talus"] == ("free",) * 6
    assert rot.dofs["calcaneus"] == ("free", "free", "free", "fixed", "fixed", "prescribed")
    assert hold.dofs == rot.dofs  # inherited
    assert [ld.force for ld in rot.loads] == [136.1] and hold.loads == rot.loads  # loads persist
    r = rot.rotation
    assert r.angle == pytest.approx(np.radians(30)) and r.rate == pytest.approx(np.radians(10))
    assert rot.duration == pytest.approx(3.0) and rot.steps == 60 and hold.duration == 0.5
    assert np.allclose(r.point, model.bone("talus").landmarks["centroid"])
    assert p.driven_bone == "calcaneus"


def test_parameters_and_study_variables(model):
    p = model.parameters
    assert p["ligament.ATiF.toe"] == 1.3 and p["ligament.ATiF.fibers"] == 8
    assert p["contact.talocrural.friction"] == 0.05 and p["protocol.ER30.preload.force"] == 136.1
    vs = {v.path: v for v in model.study("sens").variables}
    assert (vs["ligament.ATiF.toe"].lower, vs["ligament.ATiF.toe"].upper) == (0.0, 8.3)
    assert vs["ligament.ATiF.fibers"].integer and vs["ligament.ATiF.fibers"].upper == 16
    assert (vs["iom.IOM.skewness"].lower, vs["iom.IOM.skewness"].upper) == (1.0, 1.2)
    assert (vs["contact.talocrural.friction"].lower, vs["contact.talocrural.friction"].upper) == (0.0, 0.2)
    st = model.study("sens")
    assert st.options == {"samples": 20, "seed": 1} and st.responses == ["talus.yaw", "calcaneus.pitch"]


def test_relative_bounds_scale_with_l0():
    text = (FIX / "mini.ankle").read_text().replace(
        "vary all ligaments.toe, ", "vary all ligaments.toe relative [0, 0.2], ")
    m = compile_text(text, str(FIX / "rel.ankle"))
    v = m.study("sens").variables[0]
    assert v.lower == 0 and v.upper == pytest.approx(0.2 * m.ligament("ATiF").l0)


def test_with_params_updates_and_respreads(model):
    m2 = model.with_params({"ligament.ATiF.toe": 2.5, "contact.talocrural.friction": 0.1})
    assert m2.ligament("ATiF").toe == 2.5 and m2.ligament("ATiF").fibers.toe == 2.5
    assert m2.contacts[0].friction == 0.1 and model.ligament("ATiF").toe == 1.3
    m3 = model.with_params({"ligament.ATiF.fibers": 12})
    lig = m3.ligament("ATiF")
    assert lig.n_fibers == lig.fibers.n == 12 and m3.parameters["ligament.ATiF.fibers"] == 12
    o, i, _ = lig.fibers.arrays()
    _, dist, _ = project_points(world_mesh(model, "tibia"), o)
    assert dist.max() < 0.1
    m4 = model.with_params({"protocol.ER30.preload.force": 50.0})
    assert all(ld.force == 50.0 for ph in m4.protocol("ER30").phases for ld in ph.loads)
    with pytest.raises(KeyError, match="ligament.ATIF.toe"):
        model.with_params({"ligament.ATIF.toe": 1.0})
    with pytest.raises(ValueError):
        model.with_params({"ligament.ATiF.fibers": 2.5})


def test_model_json_round_trip(model):
    from anklelang.model import Model

    again = Model.model_validate_json(model.to_json())
    assert again == model


@pytest.fixture(scope="module")
def cart_model():
    return compile_file(FIX / "mini_cartilage.ankle")


def test_cartilage_layers_and_contact(cart_model):
    m = cart_model
    plaf, dome = m.layer("tibial_plafond"), m.layer("talar_dome")
    assert plaf.auto_thickness and not dome.auto_thickness
    assert set(dome.thickness) == {0.8} and max(plaf.thickness) <= 2.0 + 1e-9
    assert (plaf.bone, plaf.opposing, plaf.material) == ("tibia", "talus", "soft")
    pts, normals, areas, th = plaf.arrays()
    assert len(pts) == len(normals) == len(areas) == len(th) > 50 and np.all(areas > 0)
    _, dist, _ = project_points(world_mesh(m, "tibia"), pts[:200])
    assert dist.max() < 0.05
    c = m.contacts[0]
    assert sorted(c.layers) == ["talar_dome", "tibial_plafond"]
    assert m.material("soft").stress[-1] == 2.0 and m.material("soft").density == pytest.approx(1e-9)
    assert m.parameters["cartilage.talar_dome.thickness"] == pytest.approx(0.8)


def test_cartilage_thickness_parameter_rebuilds(cart_model):
    m2 = cart_model.with_params({"cartilage.talar_dome.thickness": 0.5})
    dome = m2.layer("talar_dome")
    assert set(dome.thickness) == {0.5}
    # the auto layer on the other side is rebuilt against the new thickness: it thickens
    old_p, new_p = cart_model.layer("tibial_plafond"), m2.layer("tibial_plafond")
    assert np.mean(new_p.thickness) >= np.mean(old_p.thickness) - 1e-9
    assert new_p.gap_after == pytest.approx(dome.gap_after, abs=0.3)


def test_left_side_uses_the_mirrored_medial_direction(tmp_path):
    import trimesh

    for name in ("tibia", "talus"):
        m = trimesh.load(ROOT / "meshes" / f"{name}.stl")
        mirrored = trimesh.Trimesh(m.vertices * [-1.0, 1.0, 1.0], m.faces[:, ::-1], process=False)
        mirrored.export(tmp_path / f"{name}.stl")
    spec = tmp_path / "left.ankle"
    spec.write_text('model left { side left }\n'
                    'bone tibia { mesh "tibia.stl"; frame tibia; landmark medial_malleolus_apex auto\n'
                    '  exclude_above 179 mm; ground }\n'
                    'bone talus { mesh "talus.stl"; frame centroid }\n')
    m = compile_file(spec)
    apex = np.asarray(m.bone("tibia").landmarks["medial_malleolus_apex"])
    assert apex[1] > 10.0 and m.side == "left"
    assert (m.bone("tibia").T[:3, :3] @ np.array([-1.0, 0, 0]))[1] > 0.8  # mesh -X = medial on a left leg
    assert np.asarray(m.bone("talus").landmarks["centroid"])[2] > 5.0


def test_iom_geometric_spacing(model):
    iom = model.iom[0]
    assert iom.n_fibers == iom.fibers.n == 10 and iom.skewness == 1.1 and iom.first_spacing == 1.0
    pos = np.asarray(iom.positions)
    gaps = np.diff(pos)
    assert pos[0] == pytest.approx(0.0)
    assert np.allclose(gaps, 1.0 * 1.1 ** np.arange(9), rtol=1e-6)  # d_j = first_spacing * alpha^(j-1)
    o, i, rest = iom.fibers.arrays()
    for pts, bone in ((o, "tibia"), (i, "fibula")):
        _, dist, _ = project_points(world_mesh(model, bone), pts)
        assert dist.max() < 0.1
    # stacked proximally: world -Z is proximal
    assert o[-1][2] < o[0][2] - 10
    assert model.parameters["iom.IOM.skewness"] == 1.1 and model.parameters["iom.IOM.fibers"] == 10


def test_iom_with_params_replaces_fibers(model):
    m2 = model.with_params({"iom.skewness": 1.0, "iom.IOM.fibers": 6})
    iom = m2.iom[0]
    assert iom.n_fibers == iom.fibers.n == 6 and iom.skewness == 1.0
    assert np.allclose(np.diff(iom.positions), 1.0)
    assert np.allclose(iom.fibers.origin[0], model.iom[0].fibers.origin[0], atol=1e-6)

"""LS-DYNA export and deck checker, on the refined spec or (until it compiles) a hand-built IR."""
from __future__ import annotations

import hashlib
import math
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import trimesh

from anklelang.model import (Bone, CartilageLayer, Contact, FiberSet, Frame, Ligament, Load,
                             MaterialCurve, Model, Phase, Protocol, Rotation)
from backends.fe import curves
from backends.fe.cartilage_mesh import hexa_volumes
from backends.lsdyna.check import check_deck, parse_blocks
from backends.lsdyna.export import export_deck

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT / "meshes"
DEG = math.pi / 180

# mesh (LPS, +X medial for this right ankle) -> tibia frame: X_w = +Y_mesh, Y_w = +X_mesh, Z_w = -Z_mesh
R_MESH = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
ORIGIN_MESH = np.array([-75.0, -60.0, 62.0])


def _bone(name: str, offset=(0.0, 0.0, 0.0), path: Path | None = None) -> tuple[Bone, trimesh.Trimesh]:
    path = path or MESHES / f"{name}.stl"
    T = np.eye(4)
    T[:3, :3] = R_MESH
    T[:3, 3] = -R_MESH @ ORIGIN_MESH + np.asarray(offset)
    mesh = trimesh.load(path, force="mesh")
    mesh.apply_transform(T)
    density = 1.9e-9
    mesh.density = density
    bone = Bone(name=name, mesh_file=str(path), mesh_sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
                mesh_to_world=tuple(map(tuple, T)), watertight=bool(mesh.is_watertight),
                density=density, mass=float(mesh.mass), com=tuple(mesh.center_mass),
                inertia=tuple(map(tuple, mesh.moment_inertia)),
                frame=Frame(origin=tuple(mesh.center_mass), axes=((1, 0, 0), (0, 1, 0), (0, 0, 1))),
                offset=tuple(offset))
    return bone, mesh


def _fiber_set(mesh_a, mesh_b, name_a, name_b, near_a, n, toe):
    """n fibers from the mesh_a vertices nearest `near_a` to the nearest points of mesh_b."""
    va = mesh_a.vertices[np.argsort(np.linalg.norm(mesh_a.vertices - near_a, axis=1))[:n]]
    vb, _, _ = trimesh.proximity.closest_point(mesh_b, va)
    vb = vb + 0.5 * (vb - va) / np.linalg.norm(vb - va, axis=1, keepdims=True)
    rest = np.linalg.norm(vb - va, axis=1)
    return FiberSet(origin_bone=name_a, insertion_bone=name_b, origin=[tuple(p) for p in va],
                    insertion=[tuple(p) for p in vb], rest_length=list(rest), toe=toe, stiffness=20.0)


def _layer(name, bone, mesh, other, opposing, thickness, reach):
    d = np.abs(trimesh.proximity.signed_distance(other, mesh.vertices))
    sel = d < reach
    pts = mesh.vertices[sel]
    nrm = mesh.vertex_normals[sel]
    vertex_area = np.zeros(len(mesh.vertices))
    np.add.at(vertex_area, mesh.faces.ravel(), np.repeat(mesh.area_faces / 3.0, 3))
    return CartilageLayer(name=name, bone=bone, opposing=opposing, material="mow_mansour",
                          points=[tuple(p) for p in pts], normals=[tuple(v) for v in nrm],
                          areas=list(vertex_area[sel]), thickness=[thickness] * len(pts),
                          auto_thickness=False, gap_before=float(d[sel].min()), gap_after=0.1)


def _dofs(calc):
    return {"tibia": ("fixed",) * 6, "talus": ("free",) * 6, "calcaneus": calc}


def _protocols(talus_c, com_calc):
    load = Load(bone="calcaneus", force=136.1, direction=(0.0, 0.0, -1.0))
    pre = Phase(name="preload", kind="preload", duration=1.0, steps=5, loads=[load],
                dofs=_dofs(("free",) * 3 + ("fixed",) * 3))

    def rot(name, axis, angle):
        axis = tuple(np.asarray(axis) / np.linalg.norm(axis))
        k = int(np.argmax(np.abs(axis)))
        st = ["free"] * 3 + ["fixed"] * 3
        st[3 + k] = "prescribed"
        return Phase(name=name, kind="rotate", duration=abs(angle) / (10 * DEG), steps=20, loads=[load],
                     rotation=Rotation(bone="calcaneus", axis=axis, point=talus_c, angle=angle,
                                       rate=10 * DEG), dofs=_dofs(tuple(st)))

    hold = Phase(name="hold_end", kind="hold", duration=0.5, steps=1, loads=[load],
                 dofs=_dofs(("free",) * 3 + ("fixed",) * 3))
    er = Protocol(name="ER30", phases=[pre, rot("rotate", (0, 0, 1), 30 * DEG), hold],
                  driven_bone="calcaneus")
    seq = Protocol(name="DF20_EV20_ER30",
                   phases=[pre, rot("dorsiflex", (0, 1, 0), -20 * DEG),
                           rot("evert", (1, 0, 0.15), 20 * DEG), rot("rotate", (0, 0, 1), 30 * DEG), hold],
                   driven_bone="calcaneus")
    return [er, seq]


@lru_cache(maxsize=2)
def hand_model(small_meshes_in: Path | None = None) -> Model:
    """Tibia, talus, calcaneus from the real meshes; two ligaments; talocrural cartilage.

    With `small_meshes_in`, the bones are coarse spheres at the bones' places
    (a deck of a few hundred lines, for the many broken-deck checks).
    """
    paths = {}
    if small_meshes_in is not None:
        for name, centre, radius in (("tibia", (-75, -62, 90), 20), ("talus", (-77, -62, 52), 14),
                                     ("calcaneus", (-80, -50, 22), 16)):
            sphere = trimesh.creation.icosphere(subdivisions=2, radius=radius)
            sphere.apply_translation(centre)
            paths[name] = small_meshes_in / f"{name}.stl"
            sphere.export(paths[name])
    tib, tib_m = _bone("tibia", path=paths.get("tibia"))
    tal, tal_m = _bone("talus", path=paths.get("talus"))
    cal, cal_m = _bone("calcaneus", offset=(0.0, 0.0, 1.15), path=paths.get("calcaneus"))
    medial_tip = tib_m.vertices[np.argmax(tib_m.vertices[:, 1])]
    ligs = []
    for name, mesh_b, bname, n, toe in (("ATTL", tal_m, "talus", 12, 1.3), ("TCL", cal_m, "calcaneus", 8, 0.6)):
        fs = _fiber_set(tib_m, mesh_b, "tibia", bname, medial_tip, n, toe)
        ligs.append(Ligament(name=name, group="deltoid", origin_site=f"{name}_o", insertion_site=f"{name}_i",
                             n_fibers=n, toe=toe, stiffness=20.0, l0=float(np.mean(fs.rest_length)),
                             fibers=fs))
    mat = MaterialCurve(name="mow_mansour", strain=[0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.30],
                        stress=[0, 0.05, 0.15, 0.35, 0.70, 1.25, 2.0])
    reach = 3.0 if small_meshes_in is None else 12.0
    layers = [_layer("talar_dome", "talus", tal_m, tib_m, "tibia", 1.0, reach),
              _layer("tibial_plafond", "tibia", tib_m, tal_m, "talus", 0.8, reach)]
    contacts = [Contact(name="talocrural", bone_a="talus", bone_b="tibia", layers=[l.name for l in layers]),
                Contact(name="subtalar", bone_a="talus", bone_b="calcaneus")]
    params = {f"ligament.{l.name}.{f}": float(getattr(l, f)) for l in ligs for f in ("toe", "stiffness")}
    return Model(name="hand", title="hand-built IR for the LS-DYNA tests", bones=[tib, tal, cal],
                 ligaments=ligs, materials=[mat], cartilage=layers, contacts=contacts,
                 protocols=_protocols(tal.com, cal.com), parameters=params)


PROTOCOLS = ("ER30", "DF20_EV20_ER30")
REFINED = ROOT / "specs" / "refined.ankle"


@pytest.fixture(scope="module")
def model() -> Model:
    """The refined spec when it compiles with both protocols, else the hand-built IR."""
    if REFINED.is_file():
        from anklelang.compiler import compile_file
        from anklelang.errors import SpecError

        try:
            m = compile_file(REFINED)
        except (SpecError, ImportError) as exc:  # spec and compiler land in parallel
            warnings.warn(f"specs/refined.ankle does not compile yet ({type(exc).__name__}: {exc}); "
                          "using the hand-built IR")
        else:
            if all(p in [q.name for q in m.protocols] for p in PROTOCOLS):
                return m
            warnings.warn("specs/refined.ankle lacks ER30/DF20_EV20_ER30; using the hand-built IR")
    return hand_model()


@pytest.fixture(scope="module")
def decks(model, tmp_path_factory):
    out = tmp_path_factory.mktemp("decks")
    return {p: export_deck(model, p, out / f"{p}.k") for p in PROTOCOLS}


def _load(path):
    from ansys.dyna.core import Deck
    from ansys.dyna.core.lib.import_handler import ImportContext

    deck = Deck()
    deck.loads(Path(path).read_text(), context=ImportContext(strict=True))
    return [k for k in deck.keywords if not isinstance(k, str)]


def _of(keywords, cls_name):
    return [k for k in keywords if type(k).__name__ == cls_name]


def _curve(keywords, lcid):
    (c,) = [k for k in _of(keywords, "DefineCurve") if k.lcid == lcid]
    return np.asarray(c.curves["a1"], float), np.asarray(c.curves["o1"], float)


@pytest.fixture(scope="module")
def small_deck(tmp_path_factory) -> Path:
    """A few-hundred-line deck (sphere bones) for the broken-deck and CLI checks."""
    out = tmp_path_factory.mktemp("small")
    info = export_deck(hand_model(out), "ER30", out / "small.k")
    assert info.n_solids > 0 and info.n_discrete > 0
    assert check_deck(info.path) == []  # so every problem below comes from the breakage
    return info.path


@pytest.fixture(scope="module")
def parsed(decks):
    return {p: _load(info.path) for p, info in decks.items()}


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_exported_deck_passes_the_checker(decks, protocol):
    problems = check_deck(decks[protocol].path)
    assert problems == [], [p.render() for p in problems]


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_one_discrete_element_per_fiber(model, parsed, decks, protocol):
    kws = parsed[protocol]
    elements = pd_concat([k.elements for k in _of(kws, "ElementDiscrete")])
    assert len(elements) == sum(fs.n for _, fs in model.fiber_sets()) == decks[protocol].n_discrete
    for owner, fs in model.fiber_sets():
        first, last = decks[protocol].fiber_elements[owner]
        mine = elements[(elements["eid"] >= first) & (elements["eid"] <= last)]
        assert len(mine) == fs.n and (mine["pid"] == decks[protocol].part_ids[owner]).all()


def pd_concat(frames):
    import pandas as pd

    return pd.concat(frames, ignore_index=True)


def test_fiber_curves_are_zero_through_the_toe_then_slope_k(model, parsed, decks):
    kws = parsed["ER30"]
    nodes = pd_concat([k.nodes for k in _of(kws, "Node")]).set_index("nid")
    elements = pd_concat([k.elements for k in _of(kws, "ElementDiscrete")])
    springs = {int(m.mid): int(m.lcd) for m in _of(kws, "MatSpringNonlinearElastic")}
    extra = {int(s.sid): set(s.nodes.data) for s in _of(kws, "SetNodeList")}
    tied = {int(c.nsid): int(c.pid) for c in _of(kws, "ConstrainedExtraNodesSet")}
    assert all(sid == pid for sid, pid in tied.items())  # set p ties to bone part p
    for owner, fs in model.fiber_sets():
        pid = decks["ER30"].part_ids[owner]
        lcid = springs[pid]
        assert lcid == decks["ER30"].fiber_curves[owner]
        x, y = _curve(kws, lcid)
        probe = np.array([-5.0, -0.5, 0.0, 0.5 * fs.toe, fs.toe])
        assert np.allclose(np.interp(probe, x, y), 0.0)
        beyond = fs.toe + np.array([0.1, 1.0, 7.5])
        assert np.allclose(np.interp(beyond, x, y), fs.stiffness * (beyond - fs.toe))
        # elongation is measured from the neutral (rest) length: initial length - offset = rest length
        mine = elements[elements["pid"] == pid].sort_values("eid")
        p1 = nodes.loc[mine["n1"], ["x", "y", "z"]].to_numpy()
        p2 = nodes.loc[mine["n2"], ["x", "y", "z"]].to_numpy()
        length = np.linalg.norm(p2 - p1, axis=1)
        assert np.allclose(length - mine["offset"].to_numpy(), fs.rest_length, atol=1e-4)
        # each end is an extra node of its own bone's rigid body
        assert set(mine["n1"]) <= extra[decks["ER30"].part_ids[fs.origin_bone]]
        assert set(mine["n2"]) <= extra[decks["ER30"].part_ids[fs.insertion_bone]]


def _global_sign(motion, axis):
    if motion.dof in (5, 6, 7):
        return float(np.sign(axis[motion.dof - 5]))
    return 1.0


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_rotation_curves_integrate_to_the_protocol_angles_in_order(model, parsed, decks, protocol):
    kws = parsed[protocol]
    proto = model.protocol(protocol)
    rotations = [ph for ph in proto.phases if ph.rotation is not None]
    info = decks[protocol]
    assert [name for name, _, _ in info.rotation_curves] == [ph.name for ph in rotations]
    all_motions = _of(kws, "BoundaryPrescribedMotionRigid")
    motions = {int(m.lcid): m for m in all_motions if int(m.lcid) in {c for _, _, c in info.rotation_curves}}
    previous_end = 0.0
    for ph, (_, bone, lcid) in zip(rotations, info.rotation_curves):
        m = motions[lcid]
        assert m.pid == info.part_ids[ph.rotation.bone] and m.vad == 0
        x, y = _curve(kws, lcid)
        angle = curves.integrate(list(x), list(y)) * _global_sign(m, ph.rotation.axis)
        assert angle == pytest.approx(ph.rotation.angle, rel=1e-9, abs=1e-12)
        active = x[np.abs(y) > 0]
        assert m.birth >= previous_end - 1e-12 and active.min() > m.birth and active.max() < m.death
        previous_end = m.death
        # nothing else drives or holds that DOF of that bone while it rotates
        rivals = [o for o in all_motions if o is not m and o.pid == m.pid and o.dof == m.dof
                  and o.birth < m.death and o.death > m.birth]
        assert not rivals, [(o.id, o.dof, o.birth, o.death) for o in rivals]
    assert previous_end <= info.end_time


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_preload_magnitude_direction_and_ramp(model, parsed, decks, protocol):
    kws = parsed[protocol]
    load = model.protocol(protocol).phases[0].loads[0]
    pid = decks[protocol].part_ids[load.bone]
    force = np.zeros(3)
    for card in _of(kws, "LoadRigidBody"):
        assert card.pid == pid
        if card.dof in (1, 2, 3):
            force[card.dof - 1] += card.sf
            x, y = _curve(kws, card.lcid)
            assert y[0] == 0 and y[-1] == 1.0 and x[-1] >= decks[protocol].end_time
    assert np.linalg.norm(force) == pytest.approx(load.force)
    assert np.allclose(force / np.linalg.norm(force), load.direction)


def test_cartilage_solids_have_positive_volume_close_to_area_times_thickness(model, parsed, decks):
    kws = parsed["ER30"]
    nodes = pd_concat([k.nodes for k in _of(kws, "Node")]).set_index("nid")
    solids = pd_concat([k.elements for k in _of(kws, "ElementSolid")])
    assert len(solids) == decks["ER30"].n_solids > 0
    segs = {int(s.sid): s.segments for s in _of(kws, "SetSegment")}
    extra = {int(s.sid): set(s.nodes.data) for s in _of(kws, "SetNodeList")}
    for layer in model.cartilage:
        pid = decks["ER30"].part_ids[layer.name]
        mine = solids[solids["pid"] == pid]
        assert len(mine) == len(segs[pid]) > 0  # one contact segment per wedge
        assert (mine["n5"] == mine["n6"]).all() and (mine["n7"] == mine["n8"]).all()
        cols = [f"n{i}" for i in range(1, 9)]
        xyz = nodes.loc[mine[cols].to_numpy().ravel(), ["x", "y", "z"]].to_numpy().reshape(-1, 8, 3)
        vols = hexa_volumes(xyz)
        assert (vols > 0).all()
        expected = float(np.dot(layer.areas, layer.thickness))
        assert vols.sum() == pytest.approx(expected, rel=0.15), layer.name
        # the bone-side nodes (N1, N2, N5) are tied to the bone's rigid body
        bone_pid = decks["ER30"].part_ids[layer.bone]
        assert set(mine[["n1", "n2", "n5"]].to_numpy().ravel()) <= extra[bone_pid]
        assert not set(mine[["n3", "n4", "n7"]].to_numpy().ravel()) & extra[bone_pid]


def _break(text: str, how: str) -> tuple[str, int]:
    """The deck text with one fault, and the 1-based line the fault is on."""
    lines = text.splitlines()
    if how == "missing curve":
        start = next(i for i, l in enumerate(lines) if l.startswith("*DEFINE_CURVE_TITLE")
                     and "fiber force" in lines[i + 1])
        end = next(i for i in range(start + 1, len(lines)) if lines[i].startswith("*"))
        del lines[start:end]
        i = next(i for i, l in enumerate(lines) if l.startswith("*MAT_SPRING_NONLINEAR_ELASTIC"))
    elif how == "dangling node":
        i = next(i for i, l in enumerate(lines) if l.startswith("*ELEMENT_DISCRETE")) + 3
        lines[i] = lines[i][:16] + "99999999" + lines[i][24:]
    elif how == "duplicate id":
        i = next(i for i, l in enumerate(lines) if l.startswith("*NODE")) + 2
        lines.insert(i + 1, lines[i])
        i += 1
    elif how == "inverted wedge":
        i = next(i for i, l in enumerate(lines) if l.startswith("*ELEMENT_SOLID")) + 4
        f = [lines[i][k:k + 8] for k in range(0, 80, 8)]
        f[2], f[3], f[4], f[5] = f[3], f[2], f[5], f[4]  # N1<->N2, N3<->N4 mirrors the wedge
        lines[i] = "".join(f)
    elif how == "malformed field":
        i = next(i for i, l in enumerate(lines) if l.startswith("*CONTROL_TERMINATION"))
        lines[i + 2] = "      x.y5" + lines[i + 2][10:]
    elif how == "unknown keyword":
        i = next(i for i, l in enumerate(lines) if l.startswith("*CONTROL_ENERGY"))
        lines[i:i] = ["*CONTROL_WARP_DRIVE", "         1"]
    elif how == "spring on a shell part":
        i = next(i for i, l in enumerate(lines) if l.startswith("*MAT_SPRING_NONLINEAR_ELASTIC"))
        lines[i + 2] = "         1" + lines[i + 2][10:]  # now defines material 1 again (the tibia's)
    elif how == "tab":
        i = next(i for i, l in enumerate(lines) if l.startswith("*CONTROL_TERMINATION")) + 2
        lines[i] = "\t" + lines[i].lstrip()
    return "\n".join(lines) + "\n", i + 1


@pytest.mark.parametrize("how, keyword, words", [
    ("missing curve", "*MAT_SPRING_NONLINEAR_ELASTIC", "curve"),
    ("dangling node", "*ELEMENT_DISCRETE", "not defined"),
    ("duplicate id", "*NODE", "duplicate node ID"),
    ("tab", "*CONTROL_TERMINATION", "tab"),
    ("inverted wedge", "*ELEMENT_SOLID", "is not positive"),
    ("malformed field", "*CONTROL_TERMINATION", "does not parse"),
    ("unknown keyword", "*CONTROL_WARP_DRIVE", "not understood"),
    ("spring on a shell part", "*MAT_SPRING_NONLINEAR_ELASTIC", "duplicate material ID 1"),
])
def test_broken_decks_fail_the_checker_at_the_right_line(small_deck, tmp_path, how, keyword, words):
    bad = tmp_path / "bad.k"
    text, line = _break(small_deck.read_text(), how)
    bad.write_text(text)
    problems = check_deck(bad)
    hits = [p for p in problems if p.keyword.startswith(keyword) and words in p.message]
    assert hits, [p.render() for p in problems]
    assert hits[0].line == line, (hits[0].render(), text.splitlines()[line - 1])


def test_check_deck_cli_exit_codes(small_deck, tmp_path, capsys):
    from anklelang.cli import main

    assert main(["check-deck", str(small_deck)]) == 0  # the fixture's deck is clean
    bad = tmp_path / "bad.k"
    bad.write_text(_break(small_deck.read_text(), "dangling node")[0])
    assert main(["check-deck", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "*ELEMENT_DISCRETE" in err and f"{bad}:" in err


def test_export_cli_from_compiled_json(small_deck, tmp_path, capsys):
    from anklelang.cli import main

    spec = tmp_path / "model.json"
    spec.write_text(hand_model(small_deck.parent).to_json())
    deck = tmp_path / "er30.k"
    assert main(["export", str(spec), "--format", "lsdyna", "--protocol", "ER30", "-o", str(deck)]) == 0
    assert check_deck(deck) == []
    assert main(["export", str(spec), "--protocol", "ER3O", "-o", str(deck)]) == 1
    assert "did you mean 'ER30'" in capsys.readouterr().err


def test_changing_one_toe_changes_only_that_ligament_curve(model, decks, tmp_path):
    lig = model.ligaments[0]
    other = model.with_params({f"ligament.{lig.name}.toe": lig.toe + 1.7})
    a = decks["ER30"].path.read_text().splitlines()
    b = export_deck(other, "ER30", tmp_path / "b.k").path.read_text().splitlines()
    assert len(a) == len(b)
    changed = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
    assert changed
    blocks = parse_blocks("\n".join(a))
    pid = ids_fiber_part(model, lig.name)
    curve_block = [blk for blk in blocks if blk.keyword == "*DEFINE_CURVE_TITLE"
                   and int(a[blk.line + 2][:10]) == pid]
    assert len(curve_block) == 1
    lo = curve_block[0].line
    hi = min(blk.line for blk in blocks if blk.line > lo)
    data_changes = [i + 1 for i in changed if not a[i].startswith("$")]
    assert data_changes and all(lo < n < hi for n in data_changes), data_changes
    assert all(lig.name in a[i] or "toe" in a[i] for i in changed if a[i].startswith("$"))


def ids_fiber_part(model, owner):
    from backends.fe.ids import fiber_part

    return fiber_part(model, owner)


def test_fields_fit_their_columns_or_raise():
    from backends.lsdyna import fmt

    for value in (0.0, 1.0, -101.123456789, 1e-9, 136.1, -1e20, 0.5235987755982988, 26.300899505615):
        for width in (10, 16, 20):
            text = fmt.real(value, width)
            assert len(text) == width and text[0] == " "
            assert float(text) == pytest.approx(value, rel=10 ** -(width - 8))
    assert fmt.integer(20100005, 8) == "20100005"
    with pytest.raises(ValueError):
        fmt.integer(123456789, 8)
    with pytest.raises(ValueError):
        fmt.real(float("nan"))


def test_wedge_in_lsdyna_order_has_its_true_volume():
    from backends.fe.cartilage_mesh import wedge_nodes

    tri = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0]])
    nodes = np.vstack([tri, tri + [0, 0, 0.5]])
    order = wedge_nodes(np.array([0, 1, 2]), 3)
    assert order[4] == order[5] and order[6] == order[7]
    assert hexa_volumes(nodes[order][None])[0] == pytest.approx(1.0 * 0.5)
    mirrored = [order[1], order[0], order[3], order[2]] + order[4:]
    assert hexa_volumes(nodes[mirrored][None])[0] == pytest.approx(-0.5)


def test_rotation_about_an_off_centre_axis_with_held_translations_moves_the_centre_on_the_arc(
        small_deck, tmp_path):
    base = hand_model(small_deck.parent)
    er = base.protocol("ER30")
    held = ("fixed",) * 3 + ("fixed", "fixed", "prescribed")
    phases = [ph.model_copy(update={"dofs": {**ph.dofs, "calcaneus": held if ph.rotation else ("fixed",) * 6}})
              for ph in er.phases]
    model = base.model_copy(update={"protocols": [er.model_copy(update={"name": "ER30_held", "phases": phases})]})
    info = export_deck(model, "ER30_held", tmp_path / "held.k")
    assert check_deck(info.path) == []
    kws = _load(info.path)
    pid = info.part_ids["calcaneus"]
    motions = [m for m in _of(kws, "BoundaryPrescribedMotionRigid") if m.pid == pid]
    rot = next(ph for ph in phases if ph.rotation).rotation
    window = next(m for m in motions if m.lcid == info.rotation_curves[0][2])
    during = [m for m in motions if m.birth < window.death and m.death > window.birth]
    translation_cards = [m for m in during if m.dof in (1, 2, 3)]
    assert sorted(m.dof for m in translation_cards) == [1, 2, 3]
    assert all(m.lcid != 3001 for m in translation_cards)  # not simply held at zero
    moved = np.array([curves.integrate(*map(list, _curve(kws, m.lcid)))
                      for m in sorted(translation_cards, key=lambda m: m.dof)])
    c0, p = np.asarray(model.bone("calcaneus").com), np.asarray(rot.point)
    a, th = np.asarray(rot.axis), rot.angle
    r = c0 - p
    expected = p + r * np.cos(th) + np.cross(a, r) * np.sin(th) + a * (a @ r) * (1 - np.cos(th)) - c0
    assert np.linalg.norm(expected) > 1.0  # the axis really is off the centre of mass
    assert np.allclose(moved, expected, atol=1e-3)


def test_checker_reports_text_before_keyword_instead_of_raising(tmp_path):
    from backends.lsdyna.check import check_deck

    deck = tmp_path / "bad.k"
    deck.write_text("this is not a deck\n*KEYWORD\n*END\n")
    problems = check_deck(deck)
    assert len(problems) == 1 and problems[0].line == 1
    assert "text before *KEYWORD" in problems[0].message

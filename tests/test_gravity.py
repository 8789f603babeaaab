"""Bone weight (`model { gravity G m/s^2 direction (x, y, z) }`): the language, the IR, both DART
drivers through the shared force model (closed-form answers), the decks and the IR audit."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from anklelang import ir_audit
from anklelang.model import Gravity, Model, Phase, Protocol, Rotation
from anklelang.physics.forces import ForceModel
from backends.dart import simulate
from test_dynamic_driver import FIXED, TZ_ONLY, synthetic_ankle
from test_language_errors import MINI, assert_error_at, diags, errors, sub
from test_physics import make_bone, make_ligament

G = 9810.0  # mm/s^2
DOWN = Gravity(acceleration=(0.0, 0.0, G))  # tibia +Z is distal: a leg hanging foot-down


def hanging_model(mass=1e-4, n_fibers=1, toe=0.0, k=2.0, gravity=DOWN):
    """Bone b below fixed bone a on `n_fibers` vertical fibers, only tz free, nothing but its weight."""
    xs = np.linspace(-2.0, 2.0, n_fibers) if n_fibers > 1 else np.zeros(1)
    lig = make_ligament("L", "a", "b", [(x, 0.0, 5.0) for x in xs], [(x, 0.0, 15.0) for x in xs], toe=toe, k=k)
    dofs = {"a": FIXED, "b": TZ_ONLY}
    phases = [Phase(name="hang", kind="hold", duration=1.0, steps=4, dofs=dofs)]
    return Model(name="hang", ground="a", bones=[make_bone("a"), make_bone("b", origin=(0.0, 0.0, 20.0), mass=mass)],
                 ligaments=[lig], protocols=[Protocol(name="P", phases=phases)], gravity=gravity)


# -- language --------------------------------------------------------------------------------
def test_gravity_in_the_model_block_lowers_to_the_ir():
    from anklelang.compiler import compile_text
    from test_language_errors import HERE

    model = compile_text(sub("side right", "side right\n  gravity 9.81 m/s^2 direction (0, 0, 2)"), HERE)
    assert model.gravity.acceleration == pytest.approx((0.0, 0.0, 9810.0))
    assert model.gravity.span is not None and model.gravity.span.line == 6
    assert compile_text(MINI, HERE).gravity is None  # not written: off
    off = compile_text(sub("side right", "side right\n  gravity off"), HERE)
    assert off.gravity is None
    talus = next(w for w in model.weights() if w.bone == "talus")
    assert talus.force == pytest.approx(model.bone("talus").mass * 9810.0)
    assert talus.point == model.bone("talus").com and talus.direction == pytest.approx((0.0, 0.0, 1.0))
    assert model.ground not in {w.bone for w in model.weights()}


@pytest.mark.parametrize("written, message, needle", [
    ("gravity 9.81 m/s^2 direction (0, 0, 0)", "direction has zero length", "(0, 0, 0)"),
    ("gravity (0, 0, 9.81) m/s^2", "expected an acceleration", "(0, 0, 9.81)"),
    ("gravity 9.81 N direction (0, 0, 1)", "expected an acceleration", "N direction"),
    ("gravity 9.81 m/s^2", "'gravity' needs 'direction (x, y, z)'", None),
    ("gravity 0 m/s^2 direction (0, 0, 1)", "gravity must be > 0", "0 m/s^2"),
    ("gravity 9.81 m/s^2 direction (0, 0, 1) extra", "unexpected 'extra'", "extra"),
    ("gravity down", "expected an acceleration", "down"),
])
def test_bad_gravity_is_an_error_at_its_line_and_column(written, message, needle):
    text = sub("side right", "side right\n  " + written)
    if needle is None:  # points at the end of the attribute
        hits = [d for d in errors(text) if message in d.message]
        assert hits and hits[0].line == 6, [d.message for d in errors(text)]
    else:
        assert_error_at(text, needle, message)


def test_gravity_in_the_wrong_unit_scale_is_a_warning():
    text = sub("side right", "side right\n  gravity 9.81 mm/s^2 direction (0, 0, 1)")
    assert_error_at(text, "9.81 mm/s^2", "gravity 0.00981 m/s^2 is implausibly small", severity="warning")
    assert not errors(text)


def test_density_study_warning_depends_on_gravity():
    """Without gravity a bone density changes no study result (the static driver has no inertia);
    with it, it sets the bones' weights, and the warning must not claim otherwise."""
    study = "\nstudy dens {\n  kind sensitivity\n  protocol ER30\n  vary bone.talus.density [1e-9 t/mm^3, 2e-9 t/mm^3]\n" \
            "  responses talus.yaw\n  samples 4\n}\n"
    plain = [d.message for d in diags(MINI + study) if "density changes no study result" in d.message]
    weighed = [d.message for d in diags(sub("side right", "side right\n  gravity 9.81 m/s^2 direction (0, 0, 1)")
                                        + study) if "density changes no study result" in d.message]
    assert plain and not weighed


# -- physics: closed forms ---------------------------------------------------------------------
@pytest.mark.parametrize("driver", ["static", "dynamic"])
def test_a_bone_on_one_fiber_hangs_at_its_weight_over_the_stiffness(driver):
    m, k = 1e-4, 2.0  # 100 g on a 2 N/mm fiber: m g / k = 0.4905 mm
    run = simulate(hanging_model(mass=m, k=k), "P", driver)
    assert run.value("b", "dz") == pytest.approx(m * G / k, rel=2e-3 if driver == "dynamic" else 1e-6)
    # without gravity nothing moves it
    assert simulate(hanging_model(gravity=None), "P", driver).value("b", "dz") == pytest.approx(0.0, abs=1e-6)


def test_a_rig_that_turns_from_the_start_turns_a_specimen_already_hanging_at_its_weight():
    """The dynamic driver lets the specimen hang in the rig under its weight before a first phase
    that turns the rig (as in the lab, and as the static driver's first step lands it): a 10 g
    bone on one 0.01 N/mm fiber along the turn's axis hangs m g / k = 9.81 mm below its start at
    every row of the turn, the first one 0.05 s in; without the hang it is still falling there."""
    model = hanging_model(mass=1e-5, k=0.01)
    turn = {"a": FIXED, "b": ("fixed", "fixed", "free", "fixed", "fixed", "prescribed")}
    rot = Rotation(bone="b", axis=(0.0, 0.0, 1.0), point=(0.0, 0.0, 20.0), angle=np.deg2rad(10.0),
                   rate=np.deg2rad(10.0))
    phases = [Phase(name="turn", kind="rotate", duration=1.0, steps=20, rotation=rot, dofs=turn)]
    model = model.model_copy(update={"protocols": [Protocol(name="P", phases=phases, driven_bone="b")]})
    sag = 1e-5 * G / 0.01
    hung = simulate(model, "P", "dynamic")
    rows = [r["dz_mm"] for r in hung.kinematics if r["bone"] == "b"]
    assert rows == pytest.approx([sag] * len(rows), rel=0.01)
    assert any("under its weight first" in n for n in hung.notes)
    falling = simulate(model, "P", "dynamic", hang_max=0.0)
    first = next(r["dz_mm"] for r in falling.kinematics if r["bone"] == "b")
    assert abs(first - sag) > 0.1 * sag
    static = simulate(model, "P", "static")
    assert static.value("b", "dz") == pytest.approx(sag, rel=1e-3)


@pytest.mark.parametrize("driver", ["static", "dynamic"])
def test_a_bone_in_the_toe_region_falls_to_its_end_and_stretches_by_its_weight(driver):
    """Slack fibers (a 1 mm toe) hold nothing: the weight alone carries the bone through the flat
    valley to where they engage, then stretches the three fibers by m g / (3 k)."""
    m, k, toe = 1e-4, 20.0, 1.0
    run = simulate(hanging_model(mass=m, n_fibers=3, toe=toe, k=k), "P", driver)
    expected = toe + m * G / (3 * k)  # the outer fibers are longer by the same amount as the middle one: equal stretch
    assert run.value("b", "dz") == pytest.approx(expected, abs=2e-3 if driver == "dynamic" else 1e-5)


def test_the_weight_at_an_offset_centre_of_mass_turns_the_bone_as_its_energy_says():
    """A bone pinned at its origin (only ry free), its centre of mass 20 mm out along X, held by a
    fiber from above its tip: the static driver ends at the 1-D energy minimum over the angle."""
    L, d, k, m = 20.0, 10.0, 2.0, 1e-4
    tip = (L, 0.0, 0.0)
    b = make_bone("b", mass=m).model_copy(update={"com": tip})
    lig = make_ligament("L", "a", "b", [(L, 0.0, -d)], [tip], k=k)
    ry = ("fixed", "fixed", "fixed", "fixed", "free", "fixed")
    phases = [Phase(name="hang", kind="hold", duration=1.0, steps=4, dofs={"a": FIXED, "b": ry})]
    model = Model(name="arm", ground="a", bones=[make_bone("a", origin=(0.0, 0.0, -30.0)), b], ligaments=[lig],
                  protocols=[Protocol(name="P", phases=phases)], gravity=DOWN)
    W = m * G

    def energy(th):  # rotation th about Y: the tip goes to (L cos th, 0, -L sin th)
        x, z = L * np.cos(th), -L * np.sin(th)
        stretch = max(0.0, np.hypot(x - L, z + d) - d)
        return 0.5 * k * stretch ** 2 - W * z

    th = minimize_scalar(energy, bounds=(-0.5, 0.5), method="bounded", options={"xatol": 1e-12}).x
    run = simulate(model, "P", "static")
    assert th < -0.01  # the weight turns it measurably (tip down, +Z)
    assert run.value("b", "pitch") == pytest.approx(np.degrees(th), abs=1e-4)


def test_the_weights_tangent_is_the_hessian_of_their_energy():
    """The rotation stiffness of a constant world force at a body-fixed centre of mass (what the
    static driver's Newton step uses) is the Hessian of the energy in the drivers' chart
    (exp([w]) R, p + t) at a turned pose, by central differences of the energy, in the compiled
    kernels and in the numpy reference; the forces are its gradient."""
    b = make_bone("b", origin=(0.0, 0.0, 20.0), mass=1e-4).model_copy(update={"com": (7.0, -3.0, 26.0)})
    model = Model(name="w", ground="a", bones=[make_bone("a"), b], protocols=[],
                  gravity=Gravity(acceleration=(300.0, -2000.0, 9500.0)))
    for kernels in (True, False):
        fm = ForceModel(model, contacts=False, kernels=kernels)
        assert len(fm.load_F) == 1  # the weight of b (the ground carries none)
        R, p = fm.neutral()
        R[1] = _rot(np.array([0.2, -0.1, 0.3])) @ R[1]
        ev = fm.evaluate(R, p)
        E = lambda dq: fm.evaluate(*_moved(R, p, dq), tangent=False).E  # noqa: E731
        h = 1e-4
        for j in range(6, 12):
            ej = np.eye(12)[j] * h
            assert -(E(ej) - E(-ej)) / (2 * h) == pytest.approx(ev.Q.ravel()[j], abs=1e-6), (kernels, j)
            for k in range(6, 12):
                ek = np.eye(12)[k] * h
                fd = (E(ej + ek) - E(ej - ek) - E(-ej + ek) + E(-ej - ek)) / (4 * h * h)
                assert fd == pytest.approx(ev.H[j, k], abs=1e-5), (kernels, j, k)
        assert np.abs(ev.H[9:12, 9:12]).max() > 1.0  # N*mm/rad: the weight's own rotation stiffness is there


def _rot(w):
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / th
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _moved(R, p, dq):
    R, p = R.copy(), p.copy()
    for i in range(len(R)):
        p[i] = p[i] + dq[6 * i:6 * i + 3]
        w = dq[6 * i + 3:6 * i + 6]
        if np.linalg.norm(w) > 0:
            R[i] = _rot(w) @ R[i]
    return R, p


# -- both drivers agree with gravity on a small model ----------------------------------------------
def test_synthetic_ankle_under_gravity_static_and_dynamic_agree():
    """The three-bone synthetic ankle, leg vertical, under 5 g (so that the weights, 2.9 N on the
    talus and 4.9 N on the calcaneus against its 50 N preload, move the bones more than the
    drivers' tolerance): both drivers end within 0.5 deg / 0.2 mm, and gravity moved them.
    (At 10 g, weights above the ramping preload at the start, the dynamic driver diverges in the
    preload: docs/validation.md, "Bone weight".)"""
    model, factory = synthetic_ankle()
    heavy = model.model_copy(update={"gravity": Gravity(acceleration=(0.0, 0.0, 5 * G))})
    runs = {drv: simulate(heavy, "ER", drv, friction=0.0, force_model=ForceModel(heavy, sdf_factory=factory))
            for drv in ("static", "dynamic")}
    plain = simulate(model, "ER", "static", friction=0.0, force_model=ForceModel(model, sdf_factory=factory))
    moved = 0.0
    for bone in ("talus", "calcaneus"):
        for q in ("yaw", "pitch", "roll", "dx", "dy", "dz"):
            tol = 0.5 if q in ("yaw", "pitch", "roll") else 0.2
            assert runs["dynamic"].value(bone, q) == pytest.approx(runs["static"].value(bone, q), abs=tol), (bone, q)
            if q in ("dx", "dy", "dz"):
                moved = max(moved, abs(runs["static"].value(bone, q) - plain.value(bone, q)))
    assert moved > 0.25  # mm: gravity changed the answer by more than the agreement tolerance
    assert runs["dynamic"].value("", "moment") == pytest.approx(runs["static"].value("", "moment"), rel=0.02)


# -- decks and the audit -------------------------------------------------------------------------
def test_lsdyna_deck_writes_the_weights_as_a_body_load_on_the_bones(tmp_path):
    from backends.lsdyna.check import check_deck
    from backends.lsdyna.export import export_deck
    from test_lsdyna import hand_model

    model = hand_model(tmp_path)  # sphere bones: a small deck
    heavy = model.model_copy(update={"gravity": DOWN})
    info = export_deck(heavy, "ER30", tmp_path / "g.k")
    lines = info.path.read_text().splitlines()
    assert "*LOAD_BODY_PARTS" in lines and "*LOAD_BODY_Z" in lines and "*LOAD_BODY_X" not in lines
    z = lines[lines.index("*LOAD_BODY_Z") + 2]
    assert float(z[10:20]) == pytest.approx(-G)  # LS-DYNA: the force acts opposite the body acceleration
    parts = [int(x) for x in lines[lines.index("*SET_PART_LIST") + 3].split()]
    assert parts == [2, 3]  # talus and calcaneus (bone parts), not the tibia (the ground) or cartilage
    assert check_deck(info.path) == []  # PyDyna reads it and every reference resolves
    assert not [w for w in info.warnings if "gravity" in w or "acceleration" in w]
    export_deck(model, "ER30", tmp_path / "p.k")
    assert "*LOAD_BODY_PARTS" not in (tmp_path / "p.k").read_text()


def test_the_audit_declares_gravity_for_every_solver():
    from anklelang.model import Span

    for consumer in ("static", "dynamic", "lsdyna", "calculix"):
        assert ir_audit.handling("Gravity.acceleration", consumer) == "U"
        assert ir_audit.handling("Bone.mass", consumer) == "U"
    model = hanging_model(gravity=Gravity(acceleration=(0.0, 0.0, G), span=Span(file="rig.ankle", line=4, col=3)))
    for consumer in ("static", "dynamic", "calculix"):  # the CalculiX deck loads a centre-of-mass node
        assert not ir_audit.unhonoured(model, consumer)

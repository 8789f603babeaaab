"""The dynamic (explicit, damped, mass-scaled) DART driver.

Closed-form answers on tiny models (analytic contact planes, no meshes), the
quasi-static energy check, friction stick/slip, blow-up reporting, and the
static/dynamic agreement on a synthetic three-bone ankle and on ER30 of
specs/refined.ankle (slow).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from anklelang.model import (CartilageLayer, Contact, Load, MaterialCurve, Model, Phase, Protocol,
                             Rotation)
from anklelang.physics.forces import ForceModel
from anklelang.physics.friction import DEFAULT_SLIP
from anklelang.results import SimulationError
from backends.dart import simulate
from backends.dart.dynamic import run_dynamic
from backends.dart.world import build_world
from test_physics import PlaneSDF, make_bone, make_ligament

FIXED = ("fixed",) * 6
FREE = ("free",) * 6
TZ_ONLY = ("fixed", "fixed", "free", "fixed", "fixed", "fixed")
TRANSLATE = ("free", "free", "free", "fixed", "fixed", "fixed")
REFINED = Path(__file__).resolve().parents[1] / "specs" / "refined.ankle"
QUANTITIES = ("yaw", "pitch", "roll", "dx", "dy", "dz")


# -- models ----------------------------------------------------------------------------
def pull_model(n_fibers=3, toe=1.0, force=30.0, k=20.0):
    """Bone b pulled away from fixed bone a along +Z by `force`, held by parallel fibers."""
    xs = np.linspace(-2.0, 2.0, n_fibers) if n_fibers > 1 else np.zeros(1)
    lig = make_ligament("L", "a", "b", [(x, 0.0, 5.0) for x in xs], [(x, 0.0, 15.0) for x in xs],
                        toe=toe, k=k)
    load = Load(bone="b", force=force, direction=(0.0, 0.0, 1.0))
    dofs = {"a": FIXED, "b": TZ_ONLY}
    phases = [Phase(name="preload", kind="preload", duration=1.0, steps=5, loads=[load], dofs=dofs),
              Phase(name="hold", kind="hold", duration=0.5, steps=1, loads=[load], dofs=dofs)]
    return Model(name="pull", ground="a", bones=[make_bone("a"), make_bone("b", origin=(0.0, 0.0, 20.0))],
                 ligaments=[lig], protocols=[Protocol(name="P", phases=phases)])


def _ring(r, z, n, phase=0.0):
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) + phase
    return [(r * np.cos(t), r * np.sin(t), z) for t in a]


def _layer(name, bone, opposing, z, half=6.0, n=5):
    xs = np.linspace(-half, half, n)
    pts = [(x, y, z) for x in xs for y in xs]
    area = (2.0 * half / (n - 1)) ** 2
    return CartilageLayer(name=name, bone=bone, opposing=opposing, material="m", points=pts,
                          normals=[(0.0, 0.0, -1.0)] * len(pts), areas=[area] * len(pts),
                          thickness=[1.0] * len(pts), auto_thickness=False, gap_before=1.5, gap_after=0.5)


def synthetic_ankle(preload=50.0, angle_deg=30.0, friction=0.05):
    """Tibia (fixed) / talus (free) / calcaneus (translations free, turned about tibia Z).

    Cartilage planes between the bones, ring ligaments tibia-talus (taut under the
    preload), talus-calcaneus and tibia-calcaneus (taut under the rotation): during the
    rotation the talocrural contact opens, so the talus ends on ligaments and the
    subtalar contact only (a path with a soft direction: a demanding quasi-static test).
    Returns (model, sdf_factory)."""
    bones = [make_bone("tibia", mass=2e-4), make_bone("talus", origin=(0.0, 0.0, 10.0), mass=6e-5),
             make_bone("calcaneus", origin=(0.0, 0.0, 25.0), mass=1e-4)]
    ligs = [make_ligament("TT", "tibia", "talus", _ring(14, 12, 6), _ring(8, 8, 6, 0.3), toe=0.0),
            make_ligament("TC", "talus", "calcaneus", _ring(9, 14, 6), _ring(11, 19, 6, 0.3), toe=0.2),
            make_ligament("CF", "tibia", "calcaneus", _ring(14, 12, 4, 0.2), _ring(14, 28, 4, -0.4), toe=0.5)]
    mat = MaterialCurve(name="m", strain=[0, 0.05, 0.1, 0.2, 0.3], stress=[0, 0.05, 0.15, 0.7, 2.0])
    layers = [_layer("dome", "talus", "tibia", 1.5), _layer("post", "calcaneus", "talus", 19.5)]
    contacts = [Contact(name="talocrural", bone_a="talus", bone_b="tibia", layers=["dome"], friction=friction),
                Contact(name="subtalar", bone_a="calcaneus", bone_b="talus", layers=["post"], friction=friction)]
    load = Load(bone="calcaneus", force=preload, direction=(0.0, 0.0, -1.0))
    rot = Rotation(bone="calcaneus", axis=(0.0, 0.0, 1.0), point=(0.0, 0.0, 10.0),
                   angle=np.deg2rad(angle_deg), rate=np.deg2rad(10.0))
    pre = {"tibia": FIXED, "talus": FREE, "calcaneus": TRANSLATE}
    turn = {"tibia": FIXED, "talus": FREE, "calcaneus": TRANSLATE[:5] + ("prescribed",)}
    phases = [Phase(name="preload", kind="preload", duration=1.0, steps=5, loads=[load], dofs=pre),
              Phase(name="rotate", kind="rotate", duration=angle_deg / 10.0, steps=int(2 * angle_deg),
                    loads=[load], rotation=rot, dofs=turn),
              Phase(name="hold_end", kind="hold", duration=0.5, steps=1, loads=[load], dofs=turn)]
    model = Model(name="synth", bones=bones, ligaments=ligs, materials=[mat], cartilage=layers,
                  contacts=contacts, protocols=[Protocol(name="ER", phases=phases, driven_bone="calcaneus")])
    sdfs = {"tibia": PlaneSDF((0, 0, 1), 0.0), "talus": PlaneSDF((0, 0, 1), 8.0)}
    return model, (lambda bone, body_from_mesh, **_: sdfs[bone.name])


def sliding_model(normal, tangential, friction):
    """A talus pressed on a tibia plane by `normal` N, pushed along X by `tangential` N,
    held back along X by one soft fiber (2 N/mm) so that a slide stays bounded."""
    model, factory = synthetic_ankle(friction=friction)
    leash = make_ligament("leash", "tibia", "talus", [(-30.0, 0.0, 10.0)], [(-10.0, 0.0, 10.0)], k=2.0)
    press = Load(bone="talus", force=normal, direction=(0.0, 0.0, -1.0))
    push = Load(bone="talus", force=tangential, direction=(1.0, 0.0, 0.0))
    dofs = {"tibia": FIXED, "talus": TRANSLATE, "calcaneus": FIXED}
    phases = [Phase(name="press", kind="preload", duration=0.5, steps=2, loads=[press], dofs=dofs),
              Phase(name="push", kind="preload", duration=1.0, steps=4, loads=[press, push], dofs=dofs)]
    model = model.model_copy(update={"ligaments": [leash], "cartilage": model.cartilage[:1],
                                     "contacts": model.contacts[:1],
                                     "protocols": [Protocol(name="S", phases=phases)]})
    return model, factory


# -- closed-form answers -------------------------------------------------------------------
@pytest.mark.parametrize("n_fibers", [1, 3])
def test_preloaded_fiber_settles_at_the_bilinear_displacement(n_fibers):
    F, c, k = 30.0, 1.0, 20.0
    model = pull_model(n_fibers, c, F, k)
    res = run_dynamic(model, "P", force_model=ForceModel(model, contacts=False))
    assert res.driver == "dart-dynamic"
    assert res.value("b", "dz") == pytest.approx(c + F / (n_fibers * k), abs=1e-4)
    assert res.value("L", "force") == pytest.approx(F, rel=1e-4)
    # rows at the static driver's load steps: 5 preload steps + 1 hold
    assert [r["step"] for r in res.kinematics] == [1, 2, 3, 4, 5, 6]
    assert {r["bone"] for r in res.kinematics} == {"b"}  # the ground is not reported


def test_locked_dofs_stay_locked_and_a_relock_holds_against_a_new_load():
    model = pull_model(3, 0.5, 20.0)
    press = model.protocols[0].phases[0].loads[0]
    sideways = Load(bone="b", force=50.0, direction=(0.6, 0.8, 0.0), point=(3.0, 0.0, 20.0))
    locked_all = {"a": FIXED, "b": FIXED}
    phases = list(model.protocols[0].phases[:1]) + [
        Phase(name="lock", kind="preload", duration=0.5, steps=2, loads=[press, sideways], dofs=locked_all)]
    model = model.model_copy(update={"protocols": [Protocol(name="P", phases=phases)]})
    res = run_dynamic(model, "P", force_model=ForceModel(model, contacts=False))
    dz_end_of_first = res.kinematics[4]["dz_mm"]
    for row in res.kinematics:
        for q in ("yaw_deg", "pitch_deg", "roll_deg", "dx_mm", "dy_mm"):
            assert row[q] == 0.0, (row["step"], q)
    # the second phase locks tz too: the sideways load and its moment move nothing
    assert res.kinematics[-1]["dz_mm"] == pytest.approx(dz_end_of_first, abs=1e-12)


def test_world_pose_round_trip_and_dof_states():
    model = pull_model()
    dm = build_world(model, model.protocols[0], meshes=False)
    assert dm.bodies["b"].states == TZ_ONLY
    q = np.array([0.3, -0.2, 0.5, 0.05, -0.1, 0.4])
    dm.set_dofs("b", q)
    R, p = dm.pose("b")
    np.testing.assert_allclose(dm.pose_to_dofs("b", R, p), q, atol=1e-12)
    _q, _qd, Rs, ps, _tw = dm.state()
    np.testing.assert_allclose(Rs[1], R, atol=1e-12)
    np.testing.assert_allclose(ps[1], p, atol=1e-12)
    with pytest.raises(ValueError, match="'b'"):
        dm.apply_dof_states("b", ("free",) * 5)


# -- friction -----------------------------------------------------------------------------------
def test_coulomb_friction_sticks_below_mu_n_and_slides_above():
    """The static driver's friction law, integrated in time: a stuck block creeps only inside the
    regularisation slip (the velocity-regularised law this replaced crept 0.012 mm here, and
    without bound over a longer hold), a pushed one slides to the static driver's equilibrium."""
    mu, N = 0.2, 40.0

    def slide(T, driver, friction=None):
        model, factory = sliding_model(N, T, mu)
        res = simulate(model, "S", driver, friction=friction, force_model=ForceModel(model, sdf_factory=factory))
        return res.value("talus", "dx")

    stick, slip = abs(slide(0.5 * mu * N, "dynamic")), slide(2.0 * mu * N, "dynamic")
    assert stick < DEFAULT_SLIP
    assert slip == pytest.approx(slide(2.0 * mu * N, "static"), abs=0.02)  # (T - mu N) / k = 4 mm
    assert slip > 100 * stick
    assert abs(slide(0.5 * mu * N, "dynamic", friction=0.0)) > 100 * stick  # without friction it slides


# -- quasi-static quality and failure reports ------------------------------------------------------
@pytest.fixture(scope="module")
def synthetic_runs():
    model, factory = synthetic_ankle()
    static = simulate(model, "ER", "static", friction=0.0, force_model=ForceModel(model, sdf_factory=factory))
    dynamic = simulate(model, "ER", "dynamic", friction=0.0, force_model=ForceModel(model, sdf_factory=factory))
    return model, factory, static, dynamic


def test_synthetic_ankle_static_and_dynamic_agree(synthetic_runs):
    _model, _f, static, dynamic = synthetic_runs
    assert [r["step"] for r in static.loads] == [r["step"] for r in dynamic.loads]
    assert [r["input_deg"] for r in static.loads] == pytest.approx([r["input_deg"] for r in dynamic.loads])
    for bone in ("talus", "calcaneus"):
        for q in QUANTITIES:
            tol = 0.5 if q in ("yaw", "pitch", "roll") else 0.2
            assert dynamic.value(bone, q) == pytest.approx(static.value(bone, q), abs=tol), (bone, q)
            # and along the way (at 15 deg, no hold to catch up): a quarter of the tolerance
            assert dynamic.value(bone, q, 15.0) == pytest.approx(static.value(bone, q, 15.0), abs=tol / 4)
    assert dynamic.value("calcaneus", "yaw") == pytest.approx(30.0, abs=1e-9)
    assert dynamic.value("", "moment") == pytest.approx(static.value("", "moment"), rel=0.02)


def test_energy_ratio_is_reported_and_quasi_static(synthetic_runs):
    _model, _f, _static, dynamic = synthetic_runs
    assert dynamic.energy_ratio_max is not None
    assert 0.0 < dynamic.energy_ratio_max < 0.025
    assert any("KE/IE" in n for n in dynamic.notes)


def test_friction_changes_the_synthetic_ankle_result(synthetic_runs):
    model, factory, _static, frictionless = synthetic_runs
    rough = simulate(model, "ER", "dynamic", force_model=ForceModel(model, sdf_factory=factory))
    diff = max(abs(rough.value("talus", q) - frictionless.value("talus", q)) for q in QUANTITIES)
    assert diff > 1e-3  # friction acts on the sliding talus ...
    assert abs(rough.value("talus", "yaw") - frictionless.value("talus", "yaw")) < 5.0  # ... but mu is small


def test_unstable_time_step_raises_simulation_error_naming_phase_and_bodies():
    model, factory = synthetic_ankle()
    with pytest.raises(SimulationError) as exc:
        run_dynamic(model, "ER", friction=0.0, omega_dt=3.0, stiffness_every=10 ** 9,
                    force_model=ForceModel(model, sdf_factory=factory))
    err = exc.value
    assert err.protocol == "ER" and err.phase and err.step > 0
    assert set(err.bodies) & {"talus", "calcaneus"}


# -- the refined model --------------------------------------------------------------------------------
def _refined_er30(friction):
    """(model, static, dynamic) of ER30 of specs/refined.ankle; friction None = the spec's own."""
    if not REFINED.exists():
        pytest.skip("specs/refined.ankle is not in the tree")
    from anklelang.compiler import compile_file

    model = compile_file(REFINED)
    fm = ForceModel(model)
    return (model, simulate(model, "ER30", "static", friction=friction, force_model=fm),
            simulate(model, "ER30", "dynamic", friction=friction, force_model=fm))


@pytest.fixture(scope="module")
def refined_er30():
    return _refined_er30(0.0)


@pytest.mark.slow
def test_refined_er30_static_and_dynamic_agree_at_the_end(refined_er30):
    """The issue's target: every bone within 0.5 deg / 0.2 mm of the static driver at the end
    of ER30 (no hold), quasi-static.  Per-DOF mass scaling missed it by 2.5 deg / 2.4 mm
    (soft-mode lag); selective mass scaling meets it (docs/validation.md)."""
    model, static, dynamic = refined_er30
    bones = [b.name for b in model.bones if b.name != model.ground]
    for bone in bones:
        for q in QUANTITIES:
            tol = 0.5 if q in ("yaw", "pitch", "roll") else 0.2
            assert dynamic.value(bone, q) == pytest.approx(static.value(bone, q), abs=tol), (bone, q)
    assert dynamic.energy_ratio_max < 0.025
    assert any("selective" in n for n in dynamic.notes)


@pytest.fixture(scope="module")
def refined_er30_friction():
    """ER30 of the shipped spec as shipped (friction 0.05 at every contact), both drivers."""
    return _refined_er30(None)


def _end_gaps(model, static, dynamic):
    bones = [b.name for b in model.bones if b.name != model.ground]
    return {(b, q): abs(dynamic.value(b, q) - static.value(b, q)) for b in bones for q in QUANTITIES}


@pytest.mark.slow
def test_refined_er30_with_friction_agrees_in_every_angle(refined_er30_friction):
    """One answer per spec: with the spec's friction both drivers end ER30 within 0.5 deg for every
    bone and within 0.2 mm for fibula and talus."""
    model, static, dynamic = refined_er30_friction
    assert any(n.startswith("friction: Coulomb mu 0.05") for n in static.notes)
    gaps = _end_gaps(model, static, dynamic)
    for (bone, q), gap in gaps.items():
        if q in ("yaw", "pitch", "roll"):
            assert gap < 0.5, (bone, q, gap)
        elif bone in ("fibula", "talus"):
            assert gap < 0.2, (bone, q, gap)
    assert dynamic.energy_ratio_max < 0.025


@pytest.mark.slow
def test_refined_er30_with_friction_agrees_in_every_translation(refined_er30_friction):
    """The static path slips at 29.8 deg (the calcaneus slides 0.4 mm on the talus); the dynamic
    run lags that release and slides into it during the `relax` hold before its last row
    (calcaneus dy 0.19 mm short after 0.3 s, 0.05 mm after 1 s, with the standing mass prior at
    0.001).  Without the hold, or with the friction stick springs in the beta K damping (0.36 mm),
    this fails (docs/validation.md)."""
    model, static, dynamic = refined_er30_friction
    gaps = _end_gaps(model, static, dynamic)
    assert max(g for (b, q), g in gaps.items() if q in ("dx", "dy", "dz")) < 0.2
    assert any(re.search(r"last row after a [0-9.]+ s hold", n) for n in dynamic.notes)


@pytest.mark.slow
def test_refined_ev20_er30_with_friction_agrees_for_every_bone():
    """EV20_ER30 as shipped: the static fibula is released by friction at 26.5 deg of external
    rotation and turns 2.4 deg by 30 deg; with a standing mass prior of 0.1 of every contact
    sample's stiffness the dynamic fibula was too heavy to follow and friction kept it 2.17 deg
    away.  At 0.001 (the default) both drivers end within 0.5 deg / 0.2 mm for every bone."""
    if not REFINED.exists():
        pytest.skip("specs/refined.ankle is not in the tree")
    from anklelang.compiler import compile_file

    model = compile_file(REFINED)
    fm = ForceModel(model)
    static = simulate(model, "EV20_ER30", "static", force_model=fm)
    dynamic = simulate(model, "EV20_ER30", "dynamic", force_model=fm)
    for (bone, q), gap in _end_gaps(model, static, dynamic).items():
        assert gap < (0.5 if q in ("yaw", "pitch", "roll") else 0.2), (bone, q, gap)


@pytest.mark.slow
def test_refined_ev11_er21_drivers_agree_where_the_tissue_and_the_weight_locate_the_bones():
    """EV11_ER21 as shipped (no preload, gravity on: the leg hangs foot-down): every free bone
    (fibula, talus, navicular; the calcaneus's translations) ends within 0.5 deg / 0.2 mm in both
    drivers (issue 15).  Without gravity the navicular (0.003 N of tissue force) sat in a flat
    valley and both drivers warned that friction and their paths set its end (0.85 deg / 0.39 mm
    apart); its weight (0.145 N) now locates it: neither run warns, and relaxed alone without
    friction (weight on) the static navicular moves less than the drivers' target.  The dynamic
    run needs the specimen hung under its weight before the rig turns and no mode damped beyond
    critical: with Rayleigh damping (soft modes overdamped, lags of seconds) and the rig turning
    while the bones still fall, the navicular ended 0.58 deg / 0.24 mm and the calcaneus 0.24 mm
    away (docs/validation.md, "Issue 15, session 9").  Static at 1 deg steps: its end equals the
    0.5 deg one to 0.03 deg (step-converged)."""
    if not REFINED.exists():
        pytest.skip("specs/refined.ankle is not in the tree")
    from anklelang.compiler import compile_file
    from backends.dart.determinacy import bone_valley
    from backends.dart.rows import poses_of_step

    model = compile_file(REFINED)
    assert model.gravity is not None
    fm = ForceModel(model)
    static = simulate(model, "EV11_ER21", "static", force_model=fm, step_deg=1.0)
    dynamic = simulate(model, "EV11_ER21", "dynamic", force_model=fm)
    gaps = _end_gaps(model, static, dynamic)
    for (bone, q), gap in gaps.items():
        assert gap < (0.5 if q in ("yaw", "pitch", "roll") else 0.2), (bone, q, gap)
    assert dynamic.energy_ratio_max < 0.025
    assert any("under its weight first" in n for n in dynamic.notes)
    Rs, ps = poses_of_step(fm, static)
    at_static = bone_valley(fm, Rs, ps, "navicular")
    # friction holds 0.05 N of it on the slope its weight tilts the valley into; without friction
    # it would slide 0.27 deg / 0.11 mm (spec steps): within the drivers' target, so no warning
    assert at_static.force < 0.5 * 0.145 and at_static.moved_deg < 0.5 and at_static.moved_mm < 0.2
    for res in (static, dynamic):
        assert not [n for n in res.notes if "flat valley" in n], res.notes
    # what the weight did: the static navicular sank distally (tibia +Z) by about a millimetre
    weightless = model.model_copy(update={"gravity": None})
    off = simulate(weightless, "EV11_ER21", "static", force_model=ForceModel(weightless), step_deg=1.0)
    assert 0.5 < static.value("navicular", "dz") - off.value("navicular", "dz") < 2.0
    assert [n for n in off.notes if "flat valley" in n and "'navicular'" in n]  # without it: the warning


# -- selective mass scaling -------------------------------------------------------------------
def test_selective_mass_bounds_every_mode_and_leaves_soft_modes_light():
    """K q = lambda (M + A) q has lambda <= (omega_dt/dt)^2 for every mode, and a mode 1e6
    times softer than the stiff one gets (relatively) 1e6 times less added mass."""
    from backends.dart.dynamic import DynamicOptions
    from backends.dart.selective_mass import SelectiveMass
    import scipy.linalg

    model = pull_model()
    model = model.model_copy(update={"bones": [model.bones[0], model.bones[1]]})
    dm = build_world(model, meshes=False)
    dm.apply_dof_states("a", FIXED)
    o = DynamicOptions()
    lim = (o.omega_dt / o.dt) ** 2
    rng = np.random.default_rng(3)
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    k = np.array([1e6, 1e4, 1e2, 1.0, 1.0, 1.0])  # N/mm-ish: one stiff mode, the rest soft
    H = np.zeros((12, 12))
    H[6:, 6:] = (V * k) @ V.T
    sm = SelectiveMass.build(dm, ["a", "b"], H, np.zeros((2, 6)), o, alpha=0.0, beta=0.0)
    M = dm.mass_matrix("b")
    J = dm.rate_jacobian("b")
    Kq = J.T @ H[6:, 6:] @ J
    lam = scipy.linalg.eigh(Kq, M + sm.A, eigvals_only=True)
    assert lam.max() <= lim * (1 + 1e-9)
    # the added mass along each eigenvector is k / lim
    w, U = np.linalg.eigh(Kq)
    added = np.einsum("ij,ik,kj->j", U, sm.A, U)
    np.testing.assert_allclose(added, np.maximum(w, 0) / lim, rtol=1e-6, atol=1e-12)
    assert added[-1] > 1e5 * added[0]
    # with nothing in the tangent the step matrix is the identity (DART's own masses)
    light = SelectiveMass.build(dm, ["a", "b"], np.zeros((12, 12)), np.zeros((2, 6)), o, 0.0, 0.0)
    np.testing.assert_allclose(light.T, np.eye(6), atol=1e-12)


def test_capped_damping_is_rayleigh_below_critical_and_critical_above_it():
    """In every held mode of (K, M + A) (omega >= held) the capped damping is min(Rayleigh,
    critical); softer modes (a bone in flight) keep Rayleigh's: an overdamped mode lags a moving
    equilibrium by alpha / omega^2 times its rate, a critically damped one by 2 / omega
    (docs/validation.md, "Issue 15, session 9")."""
    import scipy.linalg

    from backends.dart.selective_mass import capped_rayleigh

    rng = np.random.default_rng(5)
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    Ms = (V * np.array([1e-4, 2e-4, 1e-3, 1e-2, 5e-4, 3e-4])) @ V.T
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    K = (U * np.array([0.0, 1e-4, 1e-2, 1.0, 1e2, 1e4])) @ U.T
    alpha, beta, held = 25.0, 0.0056, 2.0
    C = capped_rayleigh(K, Ms, alpha, beta, held)
    lam, Phi = scipy.linalg.eigh(K, Ms)
    lam = np.maximum(lam, 0.0)
    modal = Phi.T @ C @ Phi
    c = np.diag(modal)  # modal damping rates (1/s)
    np.testing.assert_allclose(modal, np.diag(c), atol=1e-9 * np.abs(c).max())  # still modal
    w = np.sqrt(lam)
    rayleigh, critical = alpha + beta * lam, 2.0 * w
    capped = (w >= held) & (critical < rayleigh)
    flight = w < held
    assert capped.sum() >= 2 and flight.sum() >= 1 and (~capped & ~flight).sum() >= 1  # all regimes
    np.testing.assert_allclose(c[capped], critical[capped], rtol=1e-8)
    np.testing.assert_allclose(c[~capped], rayleigh[~capped], rtol=1e-8)
    assert np.abs(capped_rayleigh(K, Ms, 0.0, 0.0, held)).max() < 1e-15  # undamped stays so


def test_a_soft_mode_follows_a_ramped_load_instead_of_lagging_it():
    """A bone on one fiber of 0.001 N/mm (omega 3.2 rad/s) pulled by a load ramped over 0.6 s,
    then held 0.5 s, no end hold: the capped damping ends within 15 % of F/k; Rayleigh damping
    at alpha = 25/s (damping ratio 4 in this mode) leaves it at less than half of it."""
    F, k = 0.005, 0.001
    model = pull_model(1, 0.0, F, k)
    ends = {dm: run_dynamic(model, "P", force_model=ForceModel(model, contacts=False), relax=0.0,
                            damping_model=dm).value("b", "dz") for dm in ("capped", "rayleigh")}
    assert ends["capped"] == pytest.approx(F / k, rel=0.15), ends
    assert ends["rayleigh"] < 0.5 * F / k, ends


def test_unknown_mass_scaling_is_a_clear_error():
    model = pull_model()
    with pytest.raises(SimulationError, match="mass_scaling"):
        run_dynamic(model, "P", mass_scaling="modal", force_model=ForceModel(model, contacts=False))
    with pytest.raises(SimulationError, match="damping_model"):
        run_dynamic(model, "P", damping_model="modal", force_model=ForceModel(model, contacts=False))


def test_per_dof_mass_scaling_is_still_available():
    """The previous scheme (mass_scaling='dof') still runs; on the preloaded fiber both settle
    to the bilinear answer."""
    model = pull_model(3, 1.0, 30.0, 20.0)
    for mode in ("selective", "dof"):
        res = run_dynamic(model, "P", mass_scaling=mode, force_model=ForceModel(model, contacts=False))
        assert res.value("b", "dz") == pytest.approx(1.0 + 30.0 / 60.0, abs=1e-3), mode


def test_world_attaches_each_mesh_where_the_ir_places_it(tmp_path):
    import trimesh

    from anklelang.physics.kinematics import zyx_matrix

    stl = tmp_path / "box.stl"
    trimesh.creation.box(extents=(10.0, 20.0, 5.0)).export(stl)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = zyx_matrix(0.3, -0.2, 0.1), (5.0, -7.0, 12.0)
    bone = make_bone("b", origin=(1.0, 2.0, 3.0)).model_copy(
        update={"mesh_file": str(stl), "mesh_to_world": tuple(map(tuple, T))})
    model = Model(name="m", ground="b", bones=[bone])
    dm = build_world(model, meshes=True)
    node = dm.bodies["b"].body.getShapeNode(0)
    np.testing.assert_allclose(node.getWorldTransform().matrix(), T, atol=1e-12)


def rig_slide_model(slide_force=10.0, k=5.0, angle_deg=20.0):
    """Bone b on a rig slide (tx, ty free, tz fixed) pulled along +Y by `slide_force` against a
    leash of stiffness k inserted 10 mm below its origin (a second holds X), then turned about X
    through its neutral origin: the turn swings the leash's insertion, so the bone slides on
    along Y while it turns."""
    leash_y = make_ligament("Ly", "a", "b", [(0.0, -20.0, 30.0)], [(0.0, 0.0, 30.0)], k=k)
    leash_x = make_ligament("Lx", "a", "b", [(-20.0, 0.0, 20.0)], [(0.0, 0.0, 20.0)], k=k)
    load = Load(bone="b", force=slide_force, direction=(0.0, 1.0, 0.0))
    slide = ("free", "free", "fixed", "fixed", "fixed", "fixed")
    turn = ("free", "free", "fixed", "prescribed", "fixed", "fixed")
    rot = Rotation(bone="b", axis=(1.0, 0.0, 0.0), point=(0.0, 0.0, 20.0), angle=np.deg2rad(angle_deg),
                   rate=np.deg2rad(10.0))
    phases = [Phase(name="preload", kind="preload", duration=1.0, steps=4, loads=[load],
                    dofs={"a": FIXED, "b": slide}),
              Phase(name="turn", kind="rotate", duration=angle_deg / 10.0, steps=8, loads=[load], rotation=rot,
                    dofs={"a": FIXED, "b": turn})]
    return Model(name="rig", ground="a", bones=[make_bone("a"), make_bone("b", origin=(0.0, 0.0, 20.0))],
                 ligaments=[leash_y, leash_x], protocols=[Protocol(name="R", driven_bone="b", phases=phases)])


def test_the_turn_carries_the_slide_into_the_fixed_translations_in_both_drivers():
    """The rig turns the driven bone about a fixed axis point, and its free translations slide
    on the rig: the turn carries the slide's offset from the point into the translations it
    leaves fixed (about X, a Y slide into Z).  The static driver turns the whole pose about the
    point every step; the dynamic driver commanded tz from the phase-start pose, so a slide made
    during the turn never reached Z (the optimized spec's EV11_ER21 calcaneus ended 0.32 mm,
    and the bones on it 0.5-0.8 deg, from the static end).  The static driver turns a step's
    predicted slide by half its own step (`_Drive.slide_carry`; the turn's first step, which has
    no prediction, its solved slide): dz 1.2962 / 1.2965 / 1.2965 mm at 2.5 / 0.5 / 0.125 deg
    steps (turned from the next step on, as before: 1.219 / 1.281 / 1.293, first order,
    extrapolating to 1.2965); the dynamic driver's 2 ms steps give 1.292."""
    model = rig_slide_model()
    fm = ForceModel(model, contacts=False)
    static = simulate(model, "R", "static", force_model=fm, step_deg=0.125)
    coarse = simulate(model, "R", "static", force_model=fm, step_deg=2.5)
    assert coarse.value("b", "dz") == pytest.approx(static.value("b", "dz"), abs=2e-3)  # first order: 0.074
    dynamic = simulate(model, "R", "dynamic", force_model=fm)
    slid = [r["dy_mm"] for r in static.kinematics if r["bone"] == "b"]
    assert slid[3] == pytest.approx(2.0, rel=0.02)  # the preload: 10 N on a 5 N/mm leash
    assert slid[-1] - slid[3] > 2.0  # and on along Y during the turn
    # the slide of the preload alone, turned 20 deg, gives 0.68 mm; the one during the turn adds
    assert static.value("b", "dz") - slid[3] * np.sin(np.deg2rad(20.0)) > 0.2
    for q in ("dx", "dy", "dz"):
        assert dynamic.value("b", q) == pytest.approx(static.value("b", q), abs=0.02), q

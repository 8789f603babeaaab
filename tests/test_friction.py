"""Coulomb friction (anklelang.physics.friction) against physics.

The law's shape, its exact tangent (finite differences), and the static driver on a
block pressed on a plane and pushed along it: sticks below mu N (regularisation creep
only), slides to the closed-form equilibrium above it, keeps its slip history when the
push is released (path dependence), and only ever dissipates energy.
"""
from __future__ import annotations

import numpy as np
import pytest

from anklelang.model import Load, Phase, Protocol
from anklelang.physics.forces import ForceModel
from anklelang.physics.friction import DEFAULT_SLIP, Friction, slip_law
from backends.dart.static import run_static
from test_physics import QuadraticSDF, cartilage_model, check_tangent, make_ligament, random_pose

FIXED = ("fixed",) * 6
TRANSLATE = ("free", "free", "free", "fixed", "fixed", "fixed")
MU, NORMAL, K_LEASH = 0.2, 40.0, 2.0


def test_slip_law_is_a_smoothed_coulomb_cone():
    eps = 0.01
    x = np.linspace(0.0, 3 * eps, 601)
    f0, f1 = slip_law(x, eps)
    assert f1[0] == 0.0 and np.all(np.diff(f1) >= -1e-15)  # monotone from 0 ...
    assert np.all(f1[x >= eps] == 1.0) and np.all(f1 <= 1.0)  # ... to the cone at eps, never beyond
    assert np.allclose(np.gradient(f0, x)[1:-1], f1[1:-1], atol=2e-3)  # f0' = f1 (energy consistent)
    df1 = np.gradient(f1, x)
    assert abs(df1[x < eps][-1] - df1[x > eps][0]) < 0.05 / eps  # C1 force: no kink at the cone


def lagged_state(fm, R, p, shift):
    """A friction state lagged at (R, p) whose anchors sit `shift` (B frame) behind the samples."""
    fr = Friction(fm, {"tc": 0.3}, slip=0.02)
    fr.reset(R, p)
    fr.anchor -= np.asarray(shift, float)
    fr.lag(R, p)
    return fr


@pytest.mark.parametrize("shift", [(0.004, -0.003, 0.0), (0.05, 0.02, 0.01)])  # stick / slip
def test_friction_tangent_matches_finite_differences(shift):
    model, _ = cartilage_model(both_sides=False)
    field = QuadraticSDF(k=0.05, c=0.02)
    fm = ForceModel(model, sdf_factory=lambda bone, body_from_mesh, **_: field)
    R, p = fm.neutral()
    rng = np.random.default_rng(11)
    dR, dp = random_pose(rng, 2, scale_t=0.05, scale_w=0.01)
    R = np.einsum("nij,njk->nik", dR, R)
    p = p + dp + np.array([[0, 0, 0], [0.0, 0.0, -8.9]])
    fr = lagged_state(fm, R, p, shift)
    assert fr.n_engaged > 5
    ev_plain = fm.evaluate(R, p, tangent=False)
    ev = check_tangent(fm, R, p, h=1e-7, friction=fr)
    assert ev.E > ev_plain.E  # the friction energy is there


def block_model(pushes):
    """A talus (translations free) pressed on a tibia plane by NORMAL N, then pushed along X by
    each of `pushes` (N) in turn, held back along X by one soft leash (K_LEASH N/mm)."""
    from test_dynamic_driver import synthetic_ankle

    model, factory = synthetic_ankle(friction=MU)
    leash = make_ligament("leash", "tibia", "talus", [(-30.0, 0.0, 10.0)], [(-10.0, 0.0, 10.0)], k=K_LEASH)
    press = Load(bone="talus", force=NORMAL, direction=(0.0, 0.0, -1.0))
    dofs = {"tibia": FIXED, "talus": TRANSLATE, "calcaneus": FIXED}
    phases = [Phase(name="press", kind="preload", duration=0.5, steps=2, loads=[press], dofs=dofs)]
    for k, T in enumerate(pushes):
        loads = [press] + ([Load(bone="talus", force=T, direction=(1.0, 0.0, 0.0))] if T else [])
        phases.append(Phase(name=f"push{k}", kind="preload", duration=1.0, steps=4, loads=loads, dofs=dofs))
    model = model.model_copy(update={"ligaments": [leash], "cartilage": model.cartilage[:1],
                                     "contacts": model.contacts[:1],
                                     "protocols": [Protocol(name="S", phases=phases)]})
    return model, factory


def run_block(pushes, friction=None):
    model, factory = block_model(pushes)
    fm = ForceModel(model, sdf_factory=factory)
    res = run_static(model, "S", force_model=fm, friction=friction)
    normal = res.contacts[-1]["force_N"]  # the contact's resultant (normal) force at the end
    return res, res.value("talus", "dx"), normal


def dissipated_of(res):
    """The work friction dissipated over a run (N*mm), from the run's friction note."""
    note = next(n for n in res.notes if n.startswith("friction:"))
    return float(note.split(",")[-1].split("N*mm")[0])


def dx_at(res, step):
    return next(r["dx_mm"] for r in res.kinematics if r["bone"] == "talus" and r["step"] == step)


def leash_force_x(dx):
    """X-force of the leash (20 mm long, along X) when the talus has moved dx (the talus's dz is small)."""
    return K_LEASH * dx


def test_block_sticks_below_mu_n_with_only_the_regularisation_creep():
    """The push's slip, from where the press left the block (its flight to the plane, a damped
    descent, lands it 3 um off along X, where it sticks)."""
    res, dx, normal = run_block([0.5 * MU * NORMAL])
    dx -= dx_at(res, 2)  # the end of the press
    # f1(|s|) = T / (mu N): the slip inside the regularisation, in closed form
    r = 1.0 - np.sqrt(1.0 - 0.5 * MU * NORMAL / (MU * normal))
    assert 0.0 < dx < DEFAULT_SLIP
    assert dx == pytest.approx(r * DEFAULT_SLIP, rel=0.05)
    frictionless = run_block([0.5 * MU * NORMAL], friction=0.0)[1]
    assert frictionless == pytest.approx(0.5 * MU * NORMAL / K_LEASH, rel=0.02)  # slides to the leash


def test_block_slides_above_mu_n_to_the_coulomb_equilibrium():
    T = 2.0 * MU * NORMAL
    res, dx, normal = run_block([T])
    # T = leash + mu N (N: the contact's normal force, the leash tilts it a little)
    assert leash_force_x(dx) == pytest.approx(T - MU * normal, rel=2e-3)
    assert dx > 50 * DEFAULT_SLIP


def test_released_block_keeps_its_slip_history():
    """Push to 24 N, release: the leash (16 N) beats friction (8 N) and pulls the block back
    until the leash is down to mu N: it stops at mu N / k, not at 0 (the path matters)."""
    T = 3.0 * MU * NORMAL
    res, dx, normal = run_block([T, 0.0])
    pushed = dx_at(res, 6)
    assert leash_force_x(pushed) == pytest.approx(T - MU * normal, rel=2e-3)
    assert leash_force_x(dx) == pytest.approx(MU * normal, rel=2e-3)
    assert dx > 50 * DEFAULT_SLIP  # without friction the leash (slack below 0) would pull it to 0


def test_friction_only_dissipates_and_the_work_balances():
    """Dissipation >= 0 at every commit, and the work the slide dissipates is mu N times the
    plastic slip path (out and back)."""
    T = 3.0 * MU * NORMAL
    res, dx, normal = run_block([T, 0.0])
    dissipated = dissipated_of(res)
    pushed = dx_at(res, 6)
    path = (pushed - DEFAULT_SLIP) + (pushed - dx - 2 * DEFAULT_SLIP)
    assert dissipated > 0
    assert dissipated == pytest.approx(MU * normal * path, rel=0.02)


def bony_bowl_block(force_models: list | None = None):
    """A talus block of 3 x 3 samples (all DOFs free) pressed obliquely (46 deg off the normal)
    into a stiff bony bowl on the tibia in one load step, held back by two soft leashes: it
    slides several mm down the bowl before it settles, so every sample that touches is far
    from its anchor and carries the full Coulomb force the moment it engages (as the few
    mesh-vertex samples of baseline.ankle's bony contacts do).  Returns the run (its force model
    appended to `force_models` when given)."""
    import dataclasses

    from test_dynamic_driver import _layer, synthetic_ankle

    model, _ = synthetic_ankle(friction=MU)
    leashes = [make_ligament("lx", "tibia", "talus", [(-30.0, 0.0, 10.0)], [(-10.0, 0.0, 10.0)], k=K_LEASH),
               make_ligament("ly", "tibia", "talus", [(0.0, -30.0, 10.0)], [(0.0, -10.0, 10.0)], k=K_LEASH)]
    th = 0.8
    press = Load(bone="talus", force=NORMAL, direction=(np.sin(th), 0.0, -np.cos(th)), point=(1.0, 1.0, 12.0))
    dofs = {"tibia": FIXED, "talus": ("free",) * 6, "calcaneus": FIXED}
    phase = Phase(name="press", kind="preload", duration=0.5, steps=1, loads=[press], dofs=dofs)
    model = model.model_copy(update={"ligaments": leashes, "cartilage": [_layer("dome", "talus", "tibia", 1.5, n=3)],
                                     "contacts": model.contacts[:1], "protocols": [Protocol(name="S", phases=[phase])]})
    bowl = QuadraticSDF(k=-0.2, c=0.0)
    fm = ForceModel(model, sdf_factory=lambda bone, body_from_mesh, **_: bowl)
    side = fm.sides[0]
    fm.sides[0] = dataclasses.replace(side, law=None, thickness=np.zeros(len(side.areas)))  # bone on bone
    if force_models is not None:
        force_models.append(fm)
    return run_static(model, "S", force_model=fm)


@pytest.fixture(scope="module")
def bowl_run():
    """One run of the bony bowl block for the tests that read it (its force model beside it): the run is
    deterministic, and each took ~15 s of CPU (the suite's time, issue 16)."""
    held: list = []
    res = bony_bowl_block(held)
    return res, held[0]


def test_bony_contact_with_friction_converges_in_its_first_load_step(bowl_run):
    """Regression: with the friction normal forces re-taken after every Newton step, the few
    stiff bony samples engaging and leaving between iterates changed the friction law by
    ~mu N of a sample each step, Newton never settled and the step failed after 8 halvings
    (at 0.4 % of the load).  It converges now, in equilibrium, the block having slid into the
    bowl (turning in it) with its samples sliding."""
    res, _fm = bowl_run
    assert res.loads[-1]["residual"] <= 1e-6
    dx = res.value("talus", "dx")
    dissipated = dissipated_of(res)
    normal = res.contacts[-1]["force_N"]
    assert dx > 4.0 and normal > 0.5 * NORMAL
    assert dissipated > 0.0  # it slid on the bone: friction did work


def test_an_undone_flight_leaves_the_loads_of_the_answer_it_kept(bowl_run):
    """Regression: the bowl block's flight to contact is undone (the rest of the step finds no path from
    its landing) and the plain Newton answer of the whole step kept; the force model's loads were left at
    the last failed substep's fraction, so the step's record (the reaction moment about an earlier
    rotation's axis, a prefix's dead-load share) read loads the kept answer was not solved with."""
    res, fm = bowl_run
    assert any("undone" in n for n in res.notes)  # the path under test was taken
    th = 0.8
    press = NORMAL * np.array([np.sin(th), 0.0, -np.cos(th)])
    assert np.allclose(fm.load_F[0], press, rtol=1e-12, atol=1e-9)


def test_under_relaxed_lag_moves_the_normal_forces_half_way():
    """The static driver's fallback for a cycling friction fixed point (bony contacts whose few
    samples engage and leave between lags; baseline.ankle DF20_ER30 stalled at 1e-5 without
    it): lag(weight=0.5) takes mu N half way from the last lag to this pose's, and says so."""
    model, _ = cartilage_model(both_sides=False)
    field = QuadraticSDF(k=0.05, c=0.02)
    fm = ForceModel(model, sdf_factory=lambda bone, body_from_mesh, **_: field)
    R, p = fm.neutral()
    p = p + np.array([[0, 0, 0], [0.0, 0.0, -8.9]])
    fr = lagged_state(fm, R, p, (0.0, 0.0, 0.0))
    full = fr.muN.copy()
    assert fr.n_engaged > 5
    p2 = p + np.array([[0, 0, 0], [0.0, 0.0, -0.02]])  # pressed further: every mu N grows
    fresh = lagged_state(fm, R, p2, (0.0, 0.0, 0.0)).muN
    change = fr.lag(R, p2, weight=0.5)
    assert np.allclose(fr.muN, 0.5 * (full + fresh))
    assert change == pytest.approx(0.5 * np.abs(fresh - full).sum())
    assert change > 0


def test_lag_accelerator_solves_a_lag_map_that_plain_and_damped_lagging_cycle_on():
    """friction.LagAccelerator (the static solve's lags after the damped ones): on a lag map whose
    bounds feed back with gain -1.2 and -3.5 (two modes) plain lagging diverges, lagging damped by
    half still diverges on the second mode (1 + 0.5 (-3.5 - 1) = -1.25), and the Anderson mix lands
    on the fixed point; samples the plain lag leaves unengaged stay at zero, normals unit."""
    from types import SimpleNamespace

    from anklelang.physics.friction import LagAccelerator

    rng = np.random.default_rng(3)
    n = 5
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    J = Q @ np.diag([-1.2, -3.5, 0.3, 0.1, 0.0]) @ Q.T
    star = np.array([2.0, 1.5, 0.8, 0.0, 1.1])  # sample 3 not engaged
    n_star = np.tile([0.0, 0.0, 1.0], (n, 1))

    def lag(state):
        """The plain lag of a state: the bounds from the pose its solve reaches, and the normals."""
        muN = np.where(star > 0, star + J @ (state.muN - star), 0.0)
        change = float(np.abs(muN - state.muN).sum())
        state.muN[:] = np.maximum(muN, 0.0)
        state.nrm[:] = n_star
        return change

    start = star + 0.05 * np.r_[1.0, -1.0, 1.0, 0.0, 1.0]
    plain = SimpleNamespace(muN=start.copy(), nrm=n_star.copy())
    damped = SimpleNamespace(muN=start.copy(), nrm=n_star.copy())
    for _ in range(12):
        lag(plain)
        old = damped.muN.copy()
        lag(damped)
        damped.muN[:] = old + 0.5 * (damped.muN - old)
    assert np.abs(plain.muN - star).max() > 0.05 and np.abs(damped.muN - star).max() > 0.05
    mixed = SimpleNamespace(muN=start.copy(), nrm=n_star.copy())
    mixer = LagAccelerator(mixed)
    for _ in range(10):
        before = mixer.state()
        change = lag(mixed)
        mixer.step(before)
    assert change < 1e-8 and np.abs(mixed.muN - star).max() < 1e-8
    assert mixed.muN[3] == 0.0 and np.allclose(np.linalg.norm(mixed.nrm, axis=1), 1.0)


def test_baseline_dorsiflexion_with_friction_is_solved_where_the_lag_cycled():
    """baseline.ankle DF20_ER30 at friction_slip 0.049 (the default is 0.05): at dorsiflex step 23
    (-8.93 deg) the friction lag cycled with period 3-4 whatever its damping and the step failed after
    8 halvings (residual 1.2e-5); the mixed lags (LagAccelerator) solve it and the run ends in
    equilibrium."""
    from pathlib import Path

    from anklelang.compiler import compile_file

    model = compile_file(Path(__file__).resolve().parents[1] / "specs" / "baseline.ankle")
    res = run_static(model, "DF20_ER30", friction_slip=0.049, rows="last")
    assert res.loads[-1]["input_deg"] == pytest.approx(30.0)
    assert res.loads[-1]["residual"] <= 1e-6


def test_a_solve_the_mixed_lags_stall_on_goes_on_with_the_damped_lags():
    """refined.ankle with every joint's friction 0.25 (the concealed case joint_friction), DF20_EV20_ER30 at
    10 deg steps and 3 mm contact sampling (the proof tier's set-up): at 15.67 deg the mixed lags
    (LagAccelerator) stalled on a residual floor (2.5e-5 after the whole budget, every one of 8 halvings),
    where the half-damped lags contract to 6e-7 in 17 lags; the run failed, and with it the proof test's
    recordings.  A solve the mixed lags leave unconverged goes on with the damped lags alone: it ends."""
    from anklelang.compiler import compile_text
    from concealed_cases import _truth_model

    model = _truth_model("joint_friction", compile_text)
    fm = ForceModel(model, contact_resolution=3.0)
    res = run_static(model, "DF20_EV20_ER30", force_model=fm, step_deg=10.0, rows="last")
    assert res.loads[-1]["input_deg"] == pytest.approx(30.0)
    assert res.loads[-1]["residual"] <= 1e-6

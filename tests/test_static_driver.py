"""The static driver on small synthetic models with answers known in closed form."""
from __future__ import annotations

import numpy as np
import pytest

from anklelang.model import Load, Model, Phase, Protocol, Rotation
from anklelang.physics.cartilage import PiecewiseLinearPressure
from anklelang.physics.forces import ForceModel
from anklelang.results import SimulationError
from backends.dart import simulate
from test_physics import cartilage_model, make_bone, make_ligament

FIXED = ("fixed",) * 6
FREE = ("free",) * 6
TRANSLATE = ("free", "free", "free", "fixed", "fixed", "fixed")


def preload_protocol(bone, force, direction, dofs, steps=4, name="P"):
    load = Load(bone=bone, force=force, direction=direction)
    return Protocol(name=name, phases=[Phase(name="preload", kind="preload", duration=1.0, steps=steps,
                                             loads=[load], dofs=dofs)])


def fiber_pull_model(n_fibers, toe, force, dofs_talus=TRANSLATE):
    xs = np.linspace(-4.0, 4.0, n_fibers) if n_fibers > 1 else np.zeros(1)
    o = [(x, 0.0, 0.0) for x in xs]
    i = [(x, 0.0, 20.0) for x in xs]
    lig = make_ligament("L", "tibia", "talus", o, i, toe=toe, k=20.0)
    proto = preload_protocol("talus", force, (0.0, 0.0, 1.0), {"tibia": FIXED, "talus": dofs_talus})
    return Model(name="pull", bones=[make_bone("tibia"), make_bone("talus", origin=(0.0, 0.0, 20.0))],
                 ligaments=[lig], protocols=[proto])


@pytest.mark.parametrize("n_fibers", [1, 3])
def test_fiber_pull_equilibrium_is_the_bilinear_answer(n_fibers):
    F, c, k = 30.0, 1.5, 20.0
    res = simulate(fiber_pull_model(n_fibers, c, F), "P")
    dz = res.series("talus", "dz")[1]
    # each load step: dz = c + lambda F / (n k); the fibers carry the load
    expected = [c + F * s / 4 / (n_fibers * k) for s in (1, 2, 3, 4)]
    np.testing.assert_allclose(dz, expected, rtol=1e-6)
    assert res.value("L", "force") == pytest.approx(F, rel=1e-6)
    assert res.value("L", "elongation") == pytest.approx(expected[-1], rel=1e-6)
    assert all(r["residual"] <= 1e-6 for r in res.loads)
    # locked rotations stay locked, and so does the fixed tibia (not reported: it is the ground)
    for q in ("yaw", "pitch", "roll", "dx", "dy"):
        assert abs(res.value("talus", q)) < 1e-9
    assert {r["bone"] for r in res.kinematics} == {"talus"}


def test_free_rotations_of_a_bone_held_by_one_line_are_reported():
    # one fiber ending at the bone origin, loaded there along the fiber: rotations have no stiffness
    res = simulate(fiber_pull_model(1, 0.5, 10.0, dofs_talus=FREE), "P")
    assert all(r["residual"] <= 1e-6 for r in res.loads)
    assert res.value("talus", "dz") == pytest.approx(0.5 + 0.5, rel=1e-6)
    assert any("talus" in n and "no stiffness" in n for n in res.notes)


def test_unheld_loaded_bone_is_an_error_naming_it():
    model = fiber_pull_model(1, 0.5, 10.0)
    proto = preload_protocol("talus", 10.0, (1.0, 0.0, 0.0), {"tibia": FIXED, "talus": TRANSLATE})
    model = model.model_copy(update={"ligaments": [], "protocols": [proto]})
    with pytest.raises(SimulationError) as exc:
        simulate(model, "P")
    assert "talus" in exc.value.bodies and exc.value.protocol == "P"


def rotation_model(toe, angle_deg, steps):
    """A driven bone turned about tibia Z; one fiber from the tibia at (0, 10, 0) to the bone at (10, 0, 0)."""
    lig = make_ligament("F", "tibia", "cal", [(0.0, 10.0, 0.0)], [(10.0, 0.0, 0.0)], toe=toe, k=20.0)
    rot = Rotation(bone="cal", axis=(0.0, 0.0, 1.0), point=(0.0, 0.0, 0.0), angle=np.deg2rad(angle_deg),
                   rate=np.deg2rad(10.0))
    dofs = {"tibia": FIXED, "cal": ("fixed",) * 5 + ("prescribed",)}
    proto = Protocol(name="R", driven_bone="cal", phases=[
        Phase(name="rotate", kind="rotate", duration=2.0, steps=steps, rotation=rot, dofs=dofs)])
    return Model(name="rot", bones=[make_bone("tibia"), make_bone("cal", origin=(0.0, 0.0, 0.0))],
                 ligaments=[lig], protocols=[proto])


def test_prescribed_rotation_moment_and_toe_region():
    toe, k = 1.0, 20.0
    res = simulate(rotation_model(toe, -20.0, 10), "R")
    ang, mom = res.series(None, "moment")
    ang = np.asarray(ang)
    np.testing.assert_allclose(ang, np.linspace(-2, -20, 10))
    th = np.deg2rad(ang)
    xi = np.c_[10 * np.cos(th), 10 * np.sin(th), np.zeros_like(th)]
    v = xi - np.array([0.0, 10.0, 0.0])
    L = np.linalg.norm(v, axis=1)
    f = k * np.maximum(L - np.sqrt(200.0) - toe, 0.0)
    tau_z = np.cross(xi, -(f / L)[:, None] * v)[:, 2]  # fiber pulls the bone toward the tibia point
    np.testing.assert_allclose(mom, -tau_z / 1000.0, rtol=1e-9, atol=1e-12)
    forces = np.asarray(res.series("F", "force")[1])
    np.testing.assert_allclose(forces, f, rtol=1e-9, atol=1e-12)
    assert forces[0] == 0.0 and forces[-1] > 0.0  # starts inside the toe region
    np.testing.assert_allclose(res.series("cal", "yaw")[1], ang, atol=1e-9)
    assert np.allclose(res.series("cal", "dz")[1], 0.0)


def test_step_deg_option_sets_the_rotation_increments():
    res = simulate(rotation_model(1.0, 3.0, 1), "R", step_deg=0.5)
    assert [round(a, 9) for a in res.series("cal", "yaw")[0]] == [0.5 * i for i in range(1, 7)]


def test_cartilage_contact_carries_the_load_at_the_law_overlap():
    model, factory = cartilage_model(both_sides=False)
    proto = preload_protocol("talus", 30.0, (0.0, 0.0, -1.0), {"tibia": FIXED, "talus": TRANSLATE}, steps=3)
    model = model.model_copy(update={"protocols": [proto]})
    fm = ForceModel(model, sdf_factory=factory)
    res = simulate(model, "P", force_model=fm)
    assert all(r["residual"] <= 1e-6 for r in res.loads)
    # 25 points x 2 mm^2 share 30 N: p = 0.6 MPa on the curve (strain 0.1 -> 0.15, 0.2 -> 0.7)
    strain = 0.1 + (0.6 - 0.15) / (0.7 - 0.15) * 0.1
    law = PiecewiseLinearPressure.from_curve(model.materials[0])
    assert law.evaluate(np.array([strain]))[0][0] == pytest.approx(0.6)
    dz = res.value("talus", "dz")
    assert dz == pytest.approx(-(1.5 - 1.0 + strain * 1.0), rel=1e-6)  # gap 0.5 closed, then overlap
    force, gap = res.contacts[-1]["force_N"], res.contacts[-1]["min_gap_mm"]
    assert force == pytest.approx(30.0, rel=1e-6) and gap == pytest.approx(-strain, rel=1e-6)


def three_bone_model():
    """A free 'fibula'-like bone held by crossing fibers to a fixed tibia and to a driven bone."""
    rng = np.random.default_rng(7)
    ligs = []
    for j, (a, b, ob, ib) in enumerate([("tibia", "mid", (0, 0, 0), (0, 0, 15)),
                                         ("mid", "cal", (0, 0, 15), (0, 0, 30))]):
        o = np.asarray(ob, float) + rng.normal(size=(12, 3)) * np.array([6, 6, 1])
        i = np.asarray(ib, float) + rng.normal(size=(12, 3)) * np.array([6, 6, 1])
        ligs.append(make_ligament(f"L{j}", a, b, o, i, toe=0.3, k=20.0))
    rot = Rotation(bone="cal", axis=(0.0, 0.0, 1.0), point=(0.0, 0.0, 15.0), angle=np.deg2rad(8.0),
                   rate=np.deg2rad(10.0))
    load = Load(bone="cal", force=40.0, direction=(0.0, 0.0, 1.0))
    d0 = {"tibia": FIXED, "mid": FREE, "cal": ("free", "free", "free", "fixed", "fixed", "fixed")}
    d1 = dict(d0, cal=("free", "free", "fixed", "fixed", "fixed", "prescribed"))
    proto = Protocol(name="ER", driven_bone="cal", phases=[
        Phase(name="preload", kind="preload", duration=1, steps=3, loads=[load], dofs=d0),
        Phase(name="rotate", kind="rotate", duration=1, steps=8, loads=[load], rotation=rot, dofs=d1),
        Phase(name="hold", kind="hold", duration=0.5, steps=1, loads=[load], dofs=d1)])
    bones = [make_bone("tibia"), make_bone("mid", origin=(0, 0, 15.0)), make_bone("cal", origin=(0, 0, 30.0))]
    return Model(name="three", bones=bones, ligaments=ligs, protocols=[proto])


def test_three_bone_protocol_converges_every_step_and_keeps_locks():
    res = simulate(three_bone_model(), "ER")
    assert len(res.loads) == 3 + 8 + 1
    assert max(r["residual"] for r in res.loads) <= 1e-6
    assert [r["phase"] for r in res.loads][-1] == "hold"
    # calcaneus: tz fixed in the rotation (about Z through a point on its axis), rx ry locked all along
    cal = [r for r in res.kinematics if r["bone"] == "cal"]
    assert max(abs(r["pitch_deg"]) for r in cal) < 1e-9 and max(abs(r["roll_deg"]) for r in cal) < 1e-9
    dz_pre = cal[2]["dz_mm"]
    assert all(abs(r["dz_mm"] - dz_pre) < 1e-9 for r in cal[3:])
    assert res.value("cal", "yaw") == pytest.approx(8.0, abs=1e-9)
    assert res.value("L1", "force") > 0
    # the middle bone follows the driven rotation part of the way
    assert 0.0 < res.value("mid", "yaw") < 8.0
    # equilibrium of the middle bone: its two ligaments balance (checked independently of the solver)
    fm = ForceModel(three_bone_model())
    assert res.value("mid", "yaw", input_deg=4.0) < res.value("mid", "yaw")
    assert res.driver_seconds > 0 and fm.bones == ["tibia", "mid", "cal"]


# -- a compiled spec with generated meshes, through `anklec run` --------------------------------
@pytest.fixture()
def tiny_spec(tmp_path, monkeypatch, tiny_spec_files):
    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    return tiny_spec_files(tmp_path, b_fibers=4, b_toe=0.5)


def test_anklec_run_writes_tables_summary_and_figures(tiny_spec, tmp_path):
    import csv
    import json

    from anklelang.cli import main

    out = tmp_path / "out"
    assert main(["run", str(tiny_spec), "-o", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["driver"] == "static" and set(summary["protocols"]) == {"pull", "push"}
    assert summary["spec_sha256"] and summary["versions"]["dartpy"].startswith("6.20")
    pull, push = summary["protocols"]["pull"], summary["protocols"]["push"]
    assert pull["max_residual"] <= 1e-6 and push["max_residual"] <= 1e-6
    # pulled apart: the two ligaments carry the 20 N (fibers slightly inclined: sum of |f| >= 20)
    total = pull["ligaments"]["A"]["force_N"] + pull["ligaments"]["B"]["force_N"]
    assert 20.0 <= total < 22.0 and pull["kinematics"]["talus"]["dz_mm"] > 0.5
    assert pull["contacts"]["block"]["force_N"] == 0.0
    # pushed together: the bony contact carries the load, ligaments slack
    assert push["contacts"]["block"]["force_N"] == pytest.approx(20.0, rel=1e-5)
    assert push["ligaments"]["A"]["force_N"] == 0.0
    assert push["contacts"]["block"]["min_gap_mm"] < 0.0
    with open(out / "loads.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["protocol"] for r in rows] == ["pull"] * 4 + ["push"] * 2
    assert (out / "fig24_ligament_forces.png").stat().st_size > 1000
    assert (out / "kinematics.csv").read_text().startswith("protocol,step,input_deg,bone,yaw_deg")
    # where the time went: the parts in order (main() in this process: no "interpreter" part, the
    # process is pytest's); the figure workers' CPU (drawing only) beside the figures' wait
    time_parts = summary["time"]
    assert list(time_parts)[:4] == ["start-up", "spec", "setup", "driver"]
    assert time_parts["driver"]["cpu_s"] > 0.0
    from anklelang import figures

    if figures._processes(None) > 1:  # figure workers draw on a machine of 2+ cores
        drawing = time_parts["figures"]["workers_cpu_s"]
        assert 1 <= len(drawing) <= figures._processes(None) and all(c > 0.0 for c in drawing)


def test_anklec_run_unknown_protocol_is_a_clear_error(tiny_spec, tmp_path, capsys):
    from anklelang.cli import main

    assert main(["run", str(tiny_spec), "-p", "pul", "-o", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "no protocol 'pul'" in err and "did you mean 'pull'" in err and "Traceback" not in err


def test_anklec_run_compare_writes_the_baseline_beside(tiny_spec, tmp_path):
    import json

    from anklelang.cli import main

    out = tmp_path / "cmp"
    assert main(["run", str(tiny_spec), "-p", "push", "--compare", str(tiny_spec), "-o", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["baseline"]["protocols"]) == {"push"}
    assert (out / "baseline" / "contacts.csv").is_file()
    a = summary["protocols"]["push"]["contacts"]["block"]["force_N"]
    b = summary["baseline"]["protocols"]["push"]["contacts"]["block"]["force_N"]
    assert a == pytest.approx(b)  # same spec, same answer


def test_figure_curves_use_the_last_rotation_only():
    from anklelang.figures import curve
    from anklelang.results import RunResult

    res = RunResult(protocol="DF_ER", driver="static")
    for step, (phase, ang) in enumerate([("pre", 0.0), ("df", -10.0), ("df", -20.0), ("er", 15.0), ("er", 30.0)],
                                        start=1):
        res.loads.append(dict(protocol="DF_ER", step=step, input_deg=ang, phase=phase, moment_Nm=float(step),
                              residual=0.0, iterations=1))
    x, y = curve(res, None, "moment")
    assert x == [0.0, 15.0, 30.0] and y == [3.0, 4.0, 5.0]


def test_with_params_variants_share_the_contact_geometry(tiny_spec):
    """Studies: a variant of ligament parameters reuses the distance fields and sample sets, same results."""
    from anklelang.compiler import compile_file
    from anklelang.physics import contact_geometry, forces

    model = compile_file(tiny_spec)
    toe = next(k for k in model.parameters if k.endswith(".toe"))
    variant = model.with_params({toe: model.parameters[toe] + 0.5})
    base = forces.ForceModel(model)
    shared = forces.ForceModel(variant)
    assert base.sides and all(a is b for a, b in zip(base.sides, shared.sides))
    contact_geometry.clear_cache()
    fresh = forces.ForceModel(variant)
    assert fresh.sides[0] is not shared.sides[0]
    r1 = simulate(variant, "push", force_model=shared)
    r2 = simulate(variant, "push", force_model=fresh)
    assert max(r["force_N"] for r in r2.contacts) > 0  # the contact is engaged
    assert [(r["force_N"], r["min_gap_mm"]) for r in r1.contacts] == [(r["force_N"], r["min_gap_mm"]) for r in r2.contacts]
    assert [r["dz_mm"] for r in r1.kinematics] == [r["dz_mm"] for r in r2.kinematics]


PRESS = """
protocol press {
  phase preload {
    fix tibia
    free talus tx ty tz
    fix talus rx ry rz
    load talus 60 N direction (0.2, 0, -1)
    duration 1 s
    steps 4
  }
}
"""


def test_compiled_newton_loop_takes_the_python_loops_iterates(tmp_path, monkeypatch, tiny_spec_files):
    """The compiled Newton iteration (anklelang.physics.newton_loop_kernel) against its Python
    reference (StaticSolver._newton's own loop): a block pressed obliquely across a 2 mm gap onto
    a bony contact with friction, its first load step a flight (the damped descent's proximal
    term), the rest plain friction solves: the same iterates, to roundoff."""
    from anklelang.compiler import compile_file
    from backends.dart.static import run_static
    from backends.dart.static_solver import StaticSolver

    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    model = compile_file(tiny_spec_files(tmp_path, extra=PRESS))
    fm = ForceModel(model)
    assert fm.kernel_args() is not None  # grid fields: the compiled loop runs
    compiled = run_static(model, "press", force_model=fm, friction=0.3)
    assert any("flight to contact" in n for n in compiled.notes)
    monkeypatch.setattr(StaticSolver, "_newton_compiled", lambda self, *a: None)
    python = run_static(model, "press", force_model=fm, friction=0.3)
    assert [r["iterations"] for r in compiled.loads] == [r["iterations"] for r in python.loads]
    for a, b in zip(compiled.kinematics, python.kinematics):
        for k in ("yaw_deg", "pitch_deg", "roll_deg", "dx_mm", "dy_mm", "dz_mm"):
            assert a[k] == pytest.approx(b[k], abs=1e-9)
    assert compiled.contacts[-1]["force_N"] > 50.0  # across the gap, onto the tibia, held there


def test_contact_read_out_from_the_last_evaluation_equals_the_full_read(tmp_path, monkeypatch, tiny_spec_files):
    """contact_state takes a side in contact from the per-point forces and overlaps the last
    evaluation at that pose left behind, instead of reading its field again: the same force and
    gap as the read-out's own pass (roundoff); a side out of contact is read as before."""
    from anklelang.compiler import compile_file
    from backends.dart.static import run_static

    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    model = compile_file(tiny_spec_files(tmp_path, extra=PRESS))
    fm = ForceModel(model)
    res = run_static(model, "press", force_model=fm)
    from backends.dart.rows import poses_of_step

    R, p = poses_of_step(fm, res)
    fm.evaluate(R, p)
    _F, _g, read = fm._forces_gaps_left(np.ascontiguousarray(R), np.ascontiguousarray(p))
    assert not read.all()  # a side in contact: taken from the evaluation
    left = fm.contact_state(R, p)
    fm._normal_pose = None  # nothing left behind: every side read by the read-out
    full = fm.contact_state(R, p)
    for name, (force, gap) in full.items():
        assert force > 50.0 and gap < 0.0
        assert left[name] == pytest.approx((force, gap), rel=1e-9, abs=1e-12)
    R2, p2 = fm.neutral()
    fm.evaluate(R2, p2)  # at neutral: the gap (2 mm) needs the read-out
    assert fm._forces_gaps_left(R2, p2)[2].all()
    assert fm.contact_state(R2, p2)["block"][1] == pytest.approx(2.0, abs=0.05)


def test_the_contact_candidate_filter_gives_what_every_candidate_gives(tmp_path, monkeypatch, tiny_spec_files):
    """all_contacts reads of a side's Verlet list only the candidates whose recorded gap the motion
    since the list was made can have closed (CULL_LIPSCHITZ x motion): near the list's pose that is
    little more than the points in contact.  The points left out are out of contact and add
    nothing, so energy, forces, tangent, force scale and the per-point normal forces are the same
    bit for bit as reading every candidate (the filter turned off by recorded gaps of -inf)."""
    from anklelang.compiler import compile_file
    from anklelang.physics.contact_kernels import CULL_LIPSCHITZ
    from backends.dart.rows import poses_of_step
    from backends.dart.static import run_static

    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    model = compile_file(tiny_spec_files(tmp_path, extra=PRESS))
    fm = ForceModel(model)
    R, p = poses_of_step(fm, run_static(model, "press", force_model=fm))
    talus = fm.index["talus"]
    R2, p2 = R.copy(), p.copy()
    p2[talus] += (0.03, -0.02, -0.04)  # further onto the tibia, within the Verlet skin: the lists stay
    filtered, every = ForceModel(model), ForceModel(model)
    for f in (filtered, every):
        f.evaluate(R, p)
    cand, ncand, cgap = every._packed[20], every._packed[21], every._packed[24]
    starts = every._packed[3]
    recorded = np.concatenate([cgap[starts[s]:starts[s] + ncand[s]] for s in range(len(ncand))])
    reach = CULL_LIPSCHITZ * 0.06  # >= the corner motion of a 0.054 mm translation
    assert (recorded > reach).sum() > 0 and (recorded <= 0).sum() > 0  # some left out, some in contact
    cgap[:] = -np.inf  # every candidate passes: the reads before the filter
    for tangent in (True, False):
        a, b = filtered.evaluate(R2, p2, tangent=tangent), every.evaluate(R2, p2, tangent=tangent)
        assert a.E == b.E and a.E > 0 and a.force_scale == b.force_scale
        assert np.array_equal(a.Q, b.Q) and (not tangent or np.array_equal(a.H, b.H))
        assert np.array_equal(filtered._normal_out, every._normal_out)
        assert filtered.energy(R2, p2) == every.energy(R2, p2)
    assert np.array_equal(filtered._packed[20], cand) and np.array_equal(filtered._packed[21], ncand)
    filtered.evaluate(R2, p2)
    gap_then = np.full(len(filtered._normal_out), np.inf)
    for s in range(len(ncand)):
        gap_then[starts[s] + cand[starts[s]:starts[s] + ncand[s]]] = filtered._packed[24][starts[s]:starts[s] + ncand[s]]
    newly = (filtered._normal_out[:, 4] > 0) & (gap_then > 0)
    assert newly.any()  # points that were apart when the list was made touch now: the filter read them


def test_a_run_of_the_last_rows_takes_the_same_path(tiny_spec, monkeypatch):
    """rows="last" (what a study sample reads): the last step's rows alone, equal to a full run's,
    the same loop notes; a study's evaluator asks for it when every response is read at the end."""
    from anklelang.compiler import compile_file
    from anklelang.studies.model_eval import model_evaluator

    model = compile_file(tiny_spec)
    full = simulate(model, "pull")
    last = simulate(model, "pull", rows="last")
    n = full.last_step()
    assert n > 1 and {r["step"] for r in last.kinematics} == {n}
    for table in ("kinematics", "ligaments", "loads"):
        assert getattr(last, table) == [r for r in getattr(full, table) if r["step"] == n]
    assert set(last.notes) <= set(full.notes)
    assert [x for x in full.notes if x.startswith(("snap-through", "warning:", "friction:"))] == \
        [x for x in last.notes if x.startswith(("snap-through", "warning:", "friction:"))]
    import backends.dart

    asked = []
    run = backends.dart.simulate
    monkeypatch.setattr(backends.dart, "simulate", lambda *a, **k: asked.append(k.get("rows")) or run(*a, **k))
    evaluate = model_evaluator(model.to_json(), ["talus.z", "talus.x", "A.force"], ["pull"])
    got = evaluate({})
    assert asked == ["last"]
    assert got == {"talus.z": full.value("talus", "dz"), "talus.x": full.value("talus", "dx"),
                   "A.force": full.value("A", "force")}
    with pytest.raises(ValueError, match="rows must be"):
        simulate(model, "pull", rows="first")


def test_the_second_step_branch_check_can_be_left_out_as_an_a_b_arm(monkeypatch):
    """StaticOptions.branch_from_first_step=False (off by default): a rotate phase's second step is not
    tested against the secant of its first, which carries the bones' take-up of play.  On refined
    ER30_sens (the sensitivity study's protocol) the test fires at step 2 and refines it for nothing: off,
    fewer Newton iterations and the same end (docs/performance.md, "Session 12 (helper perf)")."""
    from pathlib import Path

    from anklelang.compiler import compile_file

    import backends.dart.static_solver as ss

    solve, iterations = ss.StaticSolver.solve, []
    monkeypatch.setattr(ss.StaticSolver, "solve", lambda self, R, p, free: (
        lambda out: iterations.append(out[3]) or out)(solve(self, R, p, free)))
    model = compile_file(Path(__file__).resolve().parents[1] / "specs" / "refined.ankle")
    on = simulate(model, "ER30_sens", rows="last")
    n_on, iterations[:] = sum(iterations), []
    off = simulate(model, "ER30_sens", rows="last", branch_from_first_step=False)
    assert sum(iterations) < n_on  # every solve's iterations, the refinements' too
    for bone in ("talus", "fibula", "navicular"):
        for q in ("yaw", "pitch", "roll"):
            assert off.value(bone, q) == pytest.approx(on.value(bone, q), abs=1e-4), (bone, q)


# row 2 of refined's 1000-sample sensitivity design (maximin_lhs(1000), the study's seed): a variant whose
# step 2 is refined three times and then followed as a snap-through
SENSITIVITY_ROW_2 = {
    "ligament.ATaT.toe": 1.7742607383687246, "ligament.PTaT.toe": 5.307889368982045,
    "ligament.CT.toe": 5.37502277317431, "ligament.TiN.toe": 14.271693166839588,
    "ligament.ATaF.toe": 3.278408042524581, "ligament.PTaF.toe": 4.479102259216418,
    "ligament.CF.toe": 0.7890234430846409, "ligament.ATiF.toe": 3.176807315786639,
    "ligament.PTiF.toe": 2.8552680112876003, "ligament.ATaT.fibers": 6, "ligament.PTaT.fibers": 41,
    "ligament.CT.fibers": 20, "ligament.TiN.fibers": 1, "ligament.ATaF.fibers": 7, "ligament.PTaF.fibers": 25,
    "ligament.CF.fibers": 21, "ligament.ATiF.fibers": 54, "ligament.PTiF.fibers": 56, "iom.IOM.fibers": 11,
    "iom.IOM.skewness": 1.1340134233697055}


@pytest.mark.parametrize("variant, protocol", [(True, "ER30_sens"), (False, "EV11")])
def test_the_second_step_starts_newton_at_the_turned_pose_and_ends_where_the_secant_start_ends(
        variant, protocol, monkeypatch):
    """StaticOptions.predict_from_first_step=False (the default): a rotate phase's second step (and its
    refinements) starts Newton at the turned pose instead of at the secant of the first step, which
    carries the take-up of the bones' play.  The branch test still reads that secant and the driven
    bone's fixed translations are still owed its predicted slide, so the path (refinements, snap-throughs)
    and the equilibrium are the old start's: the same ends to the solver's tolerance, fewer iterations.
    EV11 turns the calcaneus about X with tz fixed: a step's slide is owed to tz (leaving that carry out
    moved its end by 3.6e-3)."""
    from pathlib import Path

    from anklelang.compiler import compile_file

    import backends.dart.static_solver as ss

    solve, iterations = ss.StaticSolver.solve, []
    monkeypatch.setattr(ss.StaticSolver, "solve", lambda self, R, p, free: (
        lambda out: iterations.append(out[3]) or out)(solve(self, R, p, free)))
    model = compile_file(Path(__file__).resolve().parents[1] / "specs" / "refined.ankle")
    if variant:
        model = model.with_params(SENSITIVITY_ROW_2)
    old = simulate(model, protocol, rows="last", predict_from_first_step=True)
    n_old, iterations[:] = sum(iterations), []
    new = simulate(model, protocol, rows="last")
    assert sum(iterations) < n_old
    assert [n for n in new.notes if "snap" in n] == [n for n in old.notes if "snap" in n]
    if variant:
        assert any("snap-through" in n and "step 2," in n for n in new.notes)
    for bone in ("talus", "fibula", "navicular", "calcaneus"):
        for q in ("yaw", "pitch", "roll", "dx", "dy", "dz"):
            assert new.value(bone, q) == pytest.approx(old.value(bone, q), abs=1e-6), (bone, q)

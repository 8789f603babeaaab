"""The static driver: quasi-static equilibrium at every load step of a protocol.

For each phase and load step the prescribed motion is applied (the driven bone
turns about the phase's axis and point by the step's angle increment, new loads
ramp up), then the free DOFs are moved to equilibrium by the Newton solver of
`backends.dart.static_solver` (fibers, contact, loads and Coulomb friction at every
contact with its spec coefficient, the slip history carried from step to step), with

* a secant predictor from the last converged substep,
* load-step halving when a step does not converge,
* branch control: a substep whose Newton correction is far from the prediction is
  redone in halves, and one still off its branch is followed as a snap-through (a damped
  descent, `backends.dart.snap_through`),
* the flight to contact: the first step of a phase that adds loads and moves the free bones
  further than `branch_abs` (nothing held them yet) is redone as that damped descent at a
  small part of the step (a ramp meets contact at a vanishing load, the bones flying along
  the load with no friction until they touch), then the rest of the step as usual (a descent
  paced at its target motion per pseudo step; undone, the plain Newton answer kept, when the rest
  of the step finds no equilibrium from where it landed),
* the slip history committed after every converged substep.

The final poses go through the dartpy World of `backends.dart.world`, and every
table row is read from it (`backends.dart.rows`, shared with the dynamic driver).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from anklelang.ir_audit import unhonoured
from anklelang.model import Model, Phase, Protocol, Rotation
from anklelang.physics.forces import ForceModel
from anklelang.physics.friction import Friction, friction_coefficients
from anklelang.physics.kinematics import axis_angle
from anklelang.results import RunResult, SimulationError
from backends.dart.determinacy import flat_valley_notes
from backends.dart.uncovered import uncovered_overlap_notes
from backends.dart.prefix import Snapshot, StepRecord, friction_state, restore_friction
from backends.dart.rows import phase_steps, protocol_steps, record_step
from backends.dart.snap_through import SnapOptions, follow_snap, mass_metric, pose_increment
from backends.dart.static_solver import StaticOptions, StaticSolver, _move, _NoConvergence

__all__ = ["StaticOptions", "StaticSolver", "rate_note", "run_static"]


@dataclass
class _Drive:
    """The prescribed rotation of one phase, applied in increments."""

    bone: int
    rot: Rotation
    R_start: np.ndarray
    p_start: np.ndarray

    def axis_point(self, R, p):
        if self.rot.frame == "body":
            D = R[self.bone] @ self.R_start.T
            P_local = self.R_start.T @ (np.asarray(self.rot.point) - self.p_start)
            return D @ np.asarray(self.rot.axis, float), R[self.bone] @ P_local + p[self.bone]
        return np.asarray(self.rot.axis, float), np.asarray(self.rot.point, float)

    def turn(self, R, p, dtheta):
        a, P = self.axis_point(R, p)
        Q = axis_angle(a, dtheta)
        R, p = R.copy(), p.copy()
        b = self.bone
        R[b] = Q @ R[b]
        p[b] = P + Q @ (p[b] - P)
        return R, p

    def slide_carry(self, Rs, ps, R, p, dtheta, free):
        """What the turn owes the translations it fixes for the slide made during its own step.

        `turn` turns a step's start pose, so the driven bone's free translations slide at the
        step's end angle and the turn carries that slide (EV about X turns a y slide into z)
        only from the next step on: a lag of a step, first order in the step (optimized
        DF20_EV20_ER30: calcaneus dz at the end of the eversion 0.361 mm at the jig's 2.86 deg
        steps, 0.235 at 0.5 deg, dynamic 0.139).  A slide spread over the step is turned by half
        of it on average (the trapezoid rule, second order): Q(dtheta/2) ds - ds in the fixed
        translations, ds = the slide from the turned start (Rs, ps) to (R, p), the secant
        prediction of the step's end; zero in the free ones (None when nothing is owed)."""
        b = self.bone
        fixed_t = [j for j in range(3) if 6 * b + j not in free]
        if not fixed_t or len(fixed_t) == 3:
            return None
        ds = p[b] - ps[b]
        c = axis_angle(self.axis_point(R, p)[0], 0.5 * dtheta) @ ds - ds
        owed = np.zeros(3)
        owed[fixed_t] = c[fixed_t]
        return owed if np.abs(owed).max() > 1e-12 else None


def _free_indices(fm: ForceModel, phase: Phase) -> np.ndarray:
    idx = []
    for i, name in enumerate(fm.bones):
        states = phase.dofs.get(name, ("free",) * 6)
        idx += [6 * i + j for j, s in enumerate(states) if s == "free"]
    return np.array(idx, int)


def run_static(model: Model, protocol: str, *, force_model: ForceModel | None = None,
               dart_model=None, progress=None, friction: float | None = None, rows: str = "all",
               prefix_store=None, **options) -> RunResult:
    """Run one protocol with the static driver; rows as in anklelang.results.

    `force_model`/`dart_model` may be shared between protocols of one model (the
    distance fields are the expensive part).  `progress(done, total)` is called
    after every load step.  friction: None = each contact's Contact.friction, a
    number = that for every contact (0 = frictionless), as the dynamic driver.
    rows: "all" (every load step's rows, and the end state's flat-valley and uncovered-overlap
    notes) or "last" (the last step's rows alone, without those two end-of-run diagnoses: what a
    study sample reads; the path and every other note are the same).
    prefix_store: a `backends.dart.prefix.PrefixStore` shared by the runs of ONE model and force model:
    opening phases another of its protocols already ran are restored instead of run again.
    Options: the fields of StaticOptions.
    """
    if rows not in ("all", "last"):
        raise ValueError(f"rows must be 'all' or 'last', got {rows!r}")
    unknown = set(options) - set(StaticOptions.__dataclass_fields__)
    if unknown:
        raise TypeError(f"unknown static driver option(s): {', '.join(sorted(unknown))}")
    opts = StaticOptions(**options)
    proto: Protocol = model.protocol(protocol)
    fm = force_model or ForceModel(model)
    if dart_model is None:
        from backends.dart.world import build_world

        dart_model = build_world(model, meshes=False)
    fm.set_stiffness_scale(model.stiffness_factor(proto.name))  # rate dependence: this protocol's factor
    try:
        result = _run(model, proto, fm, dart_model, opts, progress, friction_coefficients(model, friction),
                      rows == "all", prefix_store)
    finally:
        fm.set_stiffness_scale(1.0)  # a shared ForceModel never keeps one protocol's factor
    note = rate_note(model, proto.name)
    if note:
        result.notes.append(note)
    result.notes += unhonoured(model, "static")
    return result


def rate_note(model: Model, protocol: str) -> str | None:
    """What the rate dependence does to this protocol's run (None without a rate_dependence block)."""
    rd = model.rate_dependence
    if rd is None:
        return None
    rate = model.protocol_rate(protocol)
    at = f"{np.rad2deg(rate):g} deg/s" if rate is not None else "no rotation"
    return (f"rate dependence: fiber stiffness x {model.stiffness_factor(protocol):.6g} ({at}; reference "
            f"{np.rad2deg(rd.reference_rate):g} deg/s, stiffening {rd.stiffening:g})")


def _run(model: Model, proto: Protocol, fm: ForceModel, dart_model, opts: StaticOptions, progress,
         mu: dict[str, float], every_row: bool = True, store=None) -> RunResult:
    t0 = time.perf_counter()
    solver = StaticSolver(fm, opts)
    solver.snap_metric = mass_metric(model, fm) if opts.snap_through else None
    result = RunResult(protocol=proto.name, driver="static")
    R, p = fm.neutral()
    fr = Friction(fm, mu, opts.friction_slip)
    if fr.active:
        fr.reset(R, p)
        solver.friction = fr
    driven = proto.driven_bone
    rotations = [ph.rotation for ph in proto.phases if ph.rotation is not None]
    # the moment is read about the axis of the current (else the last, else the first) rotation
    moment_drive = _Drive(fm.index[rotations[0].bone], rotations[0], *[a[fm.index[rotations[0].bone]].copy()
                                                                      for a in (R, p)]) if rotations else None
    total = protocol_steps(proto, opts.step_deg)
    done, step, input_deg = 0, 0, 0.0
    ref = (fm.R0.copy(), fm.p0.copy())  # neutral, carried along by the prescribed rotations (drift check)
    prev_loads: list = []
    warned: set[str] = set()
    keys = store.keys(proto, opts, mu, fm.stiffness_scale) if store is not None else []
    skip, snap = store.longest(keys) if store is not None else (0, None)
    if snap is not None:  # the opening phases as another protocol of this model ran them
        R, p, step, done, input_deg, ref, prev_loads, warned, driven, moment_drive = _restore(
            snap, result, fr, proto, skip, total, every_row, fm, driven, moment_drive)
        if progress is not None:
            progress(done, total)
    saved = [] if store is not None else None  # this run's own steps, while they may be a prefix
    memory_drives: dict = {}
    for pi, phase in enumerate(proto.phases):
        if pi < skip:
            continue
        free = _free_indices(fm, phase)
        n_steps = phase_steps(phase, opts.step_deg)
        new = [l not in prev_loads for l in phase.loads]
        memory: dict = {"snaps": []}
        drive = None
        if phase.rotation is not None:
            bi = fm.index[phase.rotation.bone]
            drive = _Drive(bi, phase.rotation, R[bi].copy(), p[bi].copy())
            moment_drive = drive
            driven = driven or phase.rotation.bone
        angle = phase.rotation.angle if phase.rotation is not None else 0.0
        for k in range(1, n_steps + 1):
            R_before, p_before = R, p
            R, p, res, iters, ev = _advance(solver, fm, phase, free, drive, new, angle, n_steps, k,
                                            R, p, opts, proto.name, step + 1, memory)
            step += 1
            for kind, at, n_pseudo, jump in memory["snaps"]:
                result.notes.append(f"{kind} in phase {phase.name!r} (step {step}, at {100 * at:.3g}% of the "
                                    f"phase): followed by a damped descent, {n_pseudo} pseudo steps, "
                                    f"the free bones moved up to {jump:.2f} mm (rotations at {opts.rot_length:g} mm)")
            memory["snaps"].clear()
            if drive is not None:
                input_deg = round(float(np.rad2deg(angle)) * k / n_steps, 9)
                ref = _carry(ref, drive, R_before, p_before, angle / n_steps)
            for bone, direction in solver.unconstrained(ev, free):
                if bone not in warned:
                    warned.add(bone)
                    result.notes.append(
                        f"warning: bone {bone!r} has no stiffness along {direction} in phase "
                        f"{phase.name!r} (step {step}); it is held only by regularisation")
            _drift_check(fm, R, p, free, opts, proto.name, phase.name, step, res, ref,
                         input_deg if drive is not None else None)
            if saved is not None and pi < len(proto.phases) - 1:  # a step of a prefix another protocol may share
                saved.append(_step_record(fm, dart_model, R, p, step, input_deg, phase, res, iters, driven,
                                          moment_drive, ev, pi, result.protocol))
                if every_row or step == total:
                    _append_rows(result, saved[-1])
            elif every_row or step == total:
                _record(result, fm, dart_model, R, p, step, input_deg, phase, res, iters,
                        driven, moment_drive, ev)
            done += 1
            if progress is not None:
                progress(done, total)
        prev_loads = list(phase.loads)
        if drive is not None and saved is not None:
            memory_drives[pi] = drive
        if saved is not None and pi < len(proto.phases) - 1:
            prior = snap.steps if snap is not None else []
            store.save(keys[pi], Snapshot(R.copy(), p.copy(), friction_state(solver.friction), step, input_deg,
                                          (ref[0].copy(), ref[1].copy()), list(prev_loads),
                                          {**(snap.drives if snap is not None else {}), **memory_drives},
                                          prior + saved, list(result.notes), set(warned)))
    if proto.phases and every_row:
        result.notes += flat_valley_notes(model, fm, R, p, free, "static")
        result.notes += uncovered_overlap_notes(model, fm, R, p, "static")
    if fr.active:
        used = sorted({f"{v:g}" for k, v in mu.items() if v > 0})
        result.notes.append(f"friction: Coulomb mu {'/'.join(used)} at {int((fr.side_mu > 0).sum())} contact sides "
                            f"(stick up to {opts.friction_slip:g} mm slip), {fr.dissipated:.4g} N*mm dissipated")
    result.driver_seconds = time.perf_counter() - t0
    return result


def _increment(R0, p0, R1, p1) -> np.ndarray:
    """Per-bone (translation, rotation vector) from pose 0 to pose 1, flat (6m,)."""
    return pose_increment(R0, p0, R1, p1).ravel()


def _advance(solver, fm, phase, free, drive, new, angle, n_steps, k, R, p, opts, proto_name, step,
             memory):
    """Solve load step k of a phase, halving the increment when a substep fails.

    `memory["rate"]` (free-DOF motion per unit phase fraction at the last
    converged substep of this phase) predicts the start of the next substep:
    a secant predictor, so Newton starts close to the new equilibrium; except the secant of a
    rotate phase's unpredicted first step (`memory["take_up"]`: the bones' play taken up), which
    only the branch test reads (StaticOptions.predict_from_first_step).
    """
    frac_done, frac_goal = (k - 1) / n_steps, k / n_steps
    h = frac_goal - frac_done
    halvings = refinements = 0
    # a load phase's first step from rest may start with bones that nothing holds yet
    float_start = (drive is None and k == 1 and any(new) and opts.load_descent and opts.snap_through
                   and solver.friction is not None)
    flight = None  # a flight taken in this step: what undoes it (see the halvings' end below)
    while frac_done < frac_goal - 1e-12:
        h = min(h, frac_goal - frac_done)
        f_new = frac_done + h
        factors = [f_new if is_new else 1.0 for is_new in new]
        fm.set_loads(phase.loads, factors)
        Rt, pt = (drive.turn(R, p, angle * h) if drive is not None else (R, p))
        Rs, ps = Rt, pt
        predicted = memory.get("rate") is not None and halvings == 0
        if predicted:
            Rp, pp = _move(Rt, pt, free, memory["rate"] * h)
            owed = drive.slide_carry(Rs, ps, Rp, pp, angle * h, free) if drive is not None else None
            if not memory.get("take_up") or opts.predict_from_first_step:
                Rt, pt = Rp, pp
            # else: the phase's first secant carries the take-up of play; Newton starts from the turned
            # pose (the free DOFs), the fixed translations owed the predicted slide all the same
            if owed is not None:  # the predicted slide of this step, turned by half of it
                pt = pt.copy()
                pt[drive.bone] += owed
        try:
            Rt, pt, res, iters, ev = solver.solve(Rt, pt, free)
            first = drive is not None and k == 1 and frac_done < 1e-12 and halvings == 0
            owed = drive.slide_carry(Rs, ps, Rt, pt, angle * h, free) if first else None
            if owed is not None:  # a phase's first step has no prediction: the solved slide's carry
                pt = pt.copy()
                pt[drive.bone] += owed
                Rt, pt, res, it, ev = solver.solve(Rt, pt, free)
                iters += it
        except _NoConvergence as exc:
            halvings += 1
            if halvings > opts.max_halvings and flight is not None:
                # the flight landed where the rest of the step finds no equilibrium path (a block seated
                # on a few stiff bony samples at a sliver of its load, then the load ramping on): undo
                # it and keep the plain Newton answer of the whole increment, the slip history as it
                # stood there (what a descent that does not land leaves)
                R, p, frac_done, saved, (Rt, pt, res, iters, ev, moved, h, f_new), at, halvings, refinements = flight
                flight = None
                fm.set_loads(phase.loads, [f_new if is_new else 1.0 for is_new in new])  # the plain answer's
                restore_friction(solver.friction, saved)
                kind, f_at, n_pseudo, jump = memory["snaps"][at]
                memory["snaps"][at] = (f"flight to contact (undone: no equilibrium path from its landing; the "
                                       f"plain Newton answer of the step kept)", f_at, n_pseudo, jump)
                memory["rate"] = moved / h
                solver.friction.commit(Rt, pt)
                R, p, frac_done = Rt, pt, f_new
                continue
            if halvings > opts.max_halvings:
                at = last = None
                if drive is not None:
                    at, last = (float(np.rad2deg(angle)) * f for f in (f_new, frac_done))
                ramped = [l for l, is_new in zip(phase.loads, new) if is_new]
                loads = (f" (new loads at {100 * f_new:.3g}% of full: "
                         + ", ".join(f"{l.bone} {l.force * f_new:.3g} N" for l in ramped) + ")") if ramped else ""
                raise SimulationError(f"static equilibrium not found ({exc.why}) after "
                                      f"{opts.max_halvings} load-step halvings{loads}",
                                      protocol=proto_name, phase=phase.name, step=step,
                                      residual=exc.residual, bodies=exc.bodies, angle_deg=at, last_deg=last,
                                      dof=exc.dof, residual_name="relative residual", tolerance=opts.tol,
                                      hint=f"check the loads and the fix/free DOFs of phase {phase.name!r}: a load "
                                           "larger than the ligaments and contacts can carry, or a direction "
                                           "nothing holds, has no equilibrium; a rotate phase may need "
                                           "smaller steps (--step-deg)") from None
            h *= 0.5
            memory["rate"] = None
            continue
        moved = _increment(Rs, ps, Rt, pt)[free]
        if float_start and _moved_mm(moved, free, opts) > opts.branch_abs:
            # floating bones: a load first met by nothing moves them to contact whatever its size
            # (no stiffness yet), so a ramp reaches contact at a vanishing load; take that flight
            # as the damped descent at a small part of the increment, then the rest as usual
            float_start = False
            h_flight = h / 2 ** opts.flight_halvings
            fm.set_loads(phase.loads, [frac_done + h_flight if is_new else 1.0 for is_new in new])
            plain = (Rt, pt, res, iters, ev, moved, h, f_new)
            saved = friction_state(solver.friction)  # at the plain answer's lag, nothing committed
            snapped = _snap(solver, R, p, free, opts, paced=True)
            if snapped is not None:
                flight = (R, p, frac_done, saved, plain, len(memory["snaps"]), halvings, refinements)
                Rt, pt, res, iters, ev, n_pseudo = snapped
                memory["snaps"].append(("flight to contact", frac_done + h_flight, n_pseudo,
                                        _moved_mm(_increment(R, p, Rt, pt)[free], free, opts)))
                solver.friction.commit(Rt, pt)
                R, p, frac_done = Rt, pt, frac_done + h_flight
                continue
            fm.set_loads(phase.loads, factors)
        if (memory.get("rate") is not None and halvings == 0
                and (opts.branch_from_first_step or drive is None or k > 2)
                and _left_the_branch(moved, memory["rate"] * h, free, opts)):
            if refinements < opts.branch_refinements:
                refinements += 1
                h *= 0.5
                continue
            snapped = _snap(solver, Rs, ps, free, opts)
            if snapped is not None:
                Rt, pt, res, iters, ev, n_pseudo = snapped
                memory["snaps"].append(("snap-through", f_new, n_pseudo,
                                        _moved_mm(_increment(Rs, ps, Rt, pt)[free], free, opts)))
                memory["rate"] = None
                if solver.friction is not None:
                    solver.friction.commit(Rt, pt)
                R, p, frac_done = Rt, pt, f_new
                continue
        memory["rate"] = moved / h
        memory["take_up"] = drive is not None and frac_done < 1e-12 and not predicted
        if solver.friction is not None:
            solver.friction.commit(Rt, pt)
        R, p, frac_done = Rt, pt, f_new
    return R, p, res, iters, ev


def _snap(solver, Rs, ps, free, opts, paced: bool = False):
    """The damped descent through an instability from the step's start (`Rs`, `ps`: new loads and
    prescribed poses, free bones where they were), then a plain solve there: (R, p, residual,
    iterations, evaluation, pseudo steps), or None when it is off or did not settle.  `paced`: the
    flight's descent (SnapOptions.paced, at `flight_step`); a snap-through keeps the unpaced rule and
    the `snap_step` its outcomes were measured with."""
    if not opts.snap_through or solver.snap_metric is None:
        return None
    saved = friction_state(solver.friction)
    out = follow_snap(solver, solver.snap_metric, Rs, ps, free,
                      SnapOptions(step_mm=opts.flight_step if paced else opts.snap_step,
                                  stall_pace=opts.snap_stall_pace, paced=paced))
    if out is not None:
        return (*out[0], out[1])
    restore_friction(solver.friction, saved)  # the plain Newton answer stands: the slip history as before
    return None


def _moved_mm(moved: np.ndarray, free: np.ndarray, opts: StaticOptions) -> float:
    """Largest motion of a free DOF in an increment (mm; rotations as mm at rot_length)."""
    return float(np.max(np.abs(moved) * np.where(free % 6 < 3, 1.0, opts.rot_length))) if len(free) else 0.0


def _left_the_branch(moved: np.ndarray, predicted: np.ndarray, free: np.ndarray, opts: StaticOptions) -> bool:
    """True when Newton ended far from the secant prediction: the step may have jumped branches."""
    scale = np.where(free % 6 < 3, 1.0, opts.rot_length)  # rotations as mm at rot_length
    corr = np.abs(moved - predicted) * scale
    return bool(np.any(corr > opts.branch_rel * np.abs(predicted) * scale + opts.branch_abs))


def _carry(ref, drive, R, p, dtheta):
    """Turn the reference poses `ref` of the driven bone as this step's prescribed rotation turned it
    (axis and point taken at the step's start pose (R, p)); only the drift check reads them."""
    a, P = drive.axis_point(R, p)
    Q = axis_angle(a, dtheta)
    Rr, pr = ref[0].copy(), ref[1].copy()
    b = drive.bone
    Rr[b] = Q @ Rr[b]
    pr[b] = P + Q @ (pr[b] - P)
    return Rr, pr


def _drift_check(fm, R, p, free, opts, proto, phase, step, res, ref=None, angle_deg=None):
    """A free bone far from neutral has drifted away.  `ref`: the neutral poses carried along by
    the prescribed rotations so far (a prescribed turn is not drift); default: neutral."""
    R0, p0 = ref if ref is not None else (fm.R0, fm.p0)
    bones = sorted({int(i) // 6 for i in free})
    for b in bones:
        d = float(np.linalg.norm(p[b] - p0[b]))
        ang = float(np.arccos(np.clip((np.trace(R[b] @ R0[b].T) - 1) / 2, -1, 1)))
        if d > opts.drift_limit or ang * opts.rot_length > opts.drift_limit:
            raise SimulationError(
                f"bone {fm.bones[b]!r} drifted {d:.1f} mm / {np.rad2deg(ang):.0f} deg from neutral "
                f"(limit {opts.drift_limit:g} mm, rotations at {opts.rot_length:g} mm): it is not held by "
                "ligaments or contact in some direction (unconstrained)",
                protocol=proto, phase=phase, step=step, residual=res, bodies=(fm.bones[b],),
                angle_deg=angle_deg, residual_name="relative residual",
                hint=f"hold {fm.bones[b]!r} in phase {phase!r} (fix its DOFs, or add ligaments/contact that "
                     "restrain it), or reduce the load that pushes it away")


def _step_record(fm, dm, R, p, step, input_deg, phase, res, iters, driven, drive, ev, pi, protocol):
    """The rows of a step of a phase other protocols may open with, kept for them (prefix.py)."""
    tmp = RunResult(protocol=protocol, driver="static")
    Q_loads = fm.load_forces(R, p)
    _record(tmp, fm, dm, R, p, step, input_deg, phase, res, iters, driven, drive, ev, Q_loads)
    return StepRecord(tmp.kinematics, tmp.ligaments, tmp.contacts, tmp.loads[0], R.copy(), p.copy(),
                      ev.Q.copy(), Q_loads, pi, step)


def _append_rows(result, rec: StepRecord, moment: float | None = None) -> None:
    """A kept step's rows into `result` (its protocol's name; the reaction moment about its own axis)."""
    name = result.protocol
    result.kinematics += [{**r, "protocol": name} for r in rec.kinematics]
    result.ligaments += [{**r, "protocol": name} for r in rec.ligaments]
    result.contacts += [{**r, "protocol": name} for r in rec.contacts]
    row = {**rec.load_row, "protocol": name}
    if moment is not None:
        row["moment_Nm"] = moment
    result.loads.append(row)


class _Forces:
    """A kept step's converged forces where `_reaction_moment` reads an evaluation."""

    def __init__(self, Q):
        self.Q = Q


def _drives_at(proto: Protocol, upto: int, drives: dict, driven, moment_drive):
    """(driven bone, moment drive) per phase index < upto, as a fresh run of `proto` has them."""
    out = []
    for j, ph in enumerate(proto.phases[:upto]):
        if ph.rotation is not None:
            moment_drive = drives[j]
            driven = driven or ph.rotation.bone
        out.append((driven, moment_drive))
    return out


def _restore(snap: Snapshot, result, fr, proto, skip, total, every_row, fm, driven, moment_drive):
    """Start `proto` from a kept prefix of `skip` phases: its rows and notes, the friction slip history,
    the poses and counters; (R, p, step, done, input_deg, ref, prev_loads, warned, driven, moment_drive),
    the last two as they stand after the restored phases."""
    if fr is not None and fr.active:
        restore_friction(fr, snap.friction)
    at = _drives_at(proto, skip, snap.drives, driven, moment_drive)
    for rec in snap.steps:
        if every_row or rec.step == total:
            d_bone, d = at[rec.phase_index]
            _append_rows(result, rec, _reaction_moment(fm, rec.R, rec.p, d_bone, d, _Forces(rec.Q), rec.Q_loads))
    result.notes += snap.notes
    ref = (snap.ref[0].copy(), snap.ref[1].copy())
    driven, moment_drive = at[-1] if at else (driven, moment_drive)
    return (snap.R.copy(), snap.p.copy(), snap.step, snap.step, snap.input_deg, ref, list(snap.prev_loads),
            set(snap.warned), driven, moment_drive)


def _record(result, fm, dm, R, p, step, input_deg, phase, res, iters, driven, drive, ev, Q_loads=None):
    """Append the rows of one converged step, the bone poses read back from the DART World."""
    ground = fm.model.ground
    for i, name in enumerate(fm.bones):
        dm.set_pose(name, R[i], p[i])
    Rw, pw = R.copy(), p.copy()
    for i, name in enumerate(fm.bones):
        if name != ground:
            Rw[i], pw[i] = dm.pose(name)
    record_step(result, fm, R, p, step=step, input_deg=input_deg, phase=phase.name,
                moment_Nm=_reaction_moment(fm, R, p, driven, drive, ev, Q_loads), residual=res, iterations=iters,
                bone_poses=(Rw, pw))


def _reaction_moment(fm, R, p, driven, drive, ev, Q_loads=None) -> float:
    """Moment (Nm) needed to hold the driven bone: minus the ligament/contact moment about the axis.

    `ev` is the converged evaluation (loads included); the loads' share (`Q_loads`, else the force
    model's loads as set now) is taken out."""
    if driven is None or drive is None:
        return 0.0
    b = fm.index[driven]
    Q_loads = fm.load_forces(R, p) if Q_loads is None else Q_loads
    F, tau_o = ev.Q[b, :3] - Q_loads[b, :3], ev.Q[b, 3:] - Q_loads[b, 3:]
    axis, P = drive.axis_point(R, p)
    r = p[b] - P
    tau_P = tau_o + np.array([r[1] * F[2] - r[2] * F[1], r[2] * F[0] - r[0] * F[2], r[0] * F[1] - r[1] * F[0]])
    return float(-(axis @ tau_P) / 1000.0)  # the cross product written out: np.cross's own arithmetic

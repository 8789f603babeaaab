"""The static driver: quasi-static equilibrium at every load step of a protocol.

For each phase and load step the prescribed motion is applied (the driven bone
turns about the phase's axis and point by the step's angle increment, new loads
ramp up), then the free DOFs are moved to the minimum of the potential energy
(fibers + contact - work of the loads + the incremental friction potential of
`anklelang.physics.friction`: Coulomb friction at every contact with its spec
coefficient, the slip history carried from step to step).  Newton with the analytic Hessian of
`ForceModel`, in a local chart per bone (translation + rotation vector, world
axes, re-centred every iteration), with

* Levenberg-Marquardt regularisation when the tangent is not positive definite
  (slack tension-only fibers give zero stiffness at neutral),
* a trust cap on the step and a backtracking line search on the energy
  (trials evaluate forces and energy only, not the tangent),
* load-step halving when a step does not converge,
* friction normal forces lagged: taken at the start pose, held while Newton solves that
  fixed law (an energy) until it converges or has made `friction_relag` iterations, then
  re-taken at its pose; converged when the residual and the change of the friction bounds
  are both small (`friction_tol`); then the slip history is committed.

Convergence: ||Q_free|| / (force scale + 1 N) <= tol, where Q_free are the
residual generalized forces of the free DOFs (torques divided by `rot_length`
so they are in N) and the force scale is the sum of the magnitudes of every
fiber, contact and load force at that pose.  The final poses go through the
dartpy World of `backends.dart.world`, and every table row is read from it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from anklelang.ir_audit import unhonoured
from anklelang.model import DOF_NAMES, Model, Phase, Protocol, Rotation
from anklelang.physics.forces import ForceModel
from anklelang.physics.friction import DEFAULT_SLIP, Friction, friction_coefficients
from anklelang.physics.kinematics import axis_angle, relative_motion, rotvec_to_matrix
from anklelang.results import RunResult, SimulationError


@dataclass
class StaticOptions:
    tol: float = 1e-6  # relative residual
    max_iter: int = 80  # Newton iterations per (sub)step
    max_halvings: int = 8  # load-step halvings before giving up
    rot_length: float = 30.0  # mm: characteristic length that makes rotations comparable to translations
    max_step: float = 2.0  # mm (rotations: mm at rot_length) per Newton iteration
    drift_limit: float = 40.0  # mm (or rot_length-scaled rad): a free bone beyond this has drifted away
    step_deg: float | None = None  # override the rotate phases' step count by a step size (deg)
    null_ratio: float = 1e-9  # eigenvalue / largest below which a direction counts as unconstrained
    # branch control: a substep whose Newton correction (converged minus predicted pose) exceeds
    # branch_rel x the predicted motion + branch_abs (mm, or rad at rot_length) is redone in halves,
    # at most branch_refinements times; a large step can otherwise land on another equilibrium
    branch_rel: float = 0.5
    branch_abs: float = 0.25
    branch_refinements: int = 3
    # friction: the slip (mm) at which a sticking sample reaches the Coulomb cone, and the change of
    # the lagged friction bounds (sum |mu dN| over the last Newton step, relative to the force
    # scale) below which the normal forces count as settled
    friction_slip: float = DEFAULT_SLIP
    friction_tol: float = 1e-5
    # Newton iterations at one lag of the friction normal forces before they are re-taken, and in
    # all per (sub)step with friction
    friction_relag: int = 10
    friction_max_iter: int = 160


class _NoConvergence(Exception):
    def __init__(self, residual: float, bodies: tuple[str, ...], why: str, dof: str = ""):
        super().__init__(why)
        self.residual, self.bodies, self.why, self.dof = residual, bodies, why, dof


class StaticSolver:
    """Equilibrium of the free DOFs of a ForceModel (arrays R (m,3,3), p (m,3))."""

    def __init__(self, fm: ForceModel, opts: StaticOptions):
        self.fm, self.opts = fm, opts
        self.trace: list | None = None  # set to a list to record (iteration, residual, mu, alpha, energy)
        self.friction: Friction | None = None  # the run's friction state (None: frictionless)
        m = len(fm.bones)
        self.scale = np.tile(np.r_[np.ones(3), np.full(3, 1.0 / opts.rot_length)], m)  # dq = scale * y

    def residual(self, ev, free) -> float:
        return float(np.linalg.norm((ev.Q.ravel() * self.scale)[free]) / (ev.force_scale + 1.0))

    def solve(self, R, p, free: np.ndarray):
        """Move the DOFs `free` (flat indices into 6m) to equilibrium: (R, p, residual, iterations).

        With friction, the normal forces are lagged and Newton solves that fixed law (an energy)
        until it converges or has made `friction_relag` iterations; then they are re-taken at
        its pose, until they stop changing (`friction_tol`) at a converged pose.  Re-taking them
        after every Newton step instead changes the law under Newton at every iterate: with a
        stiff (bony) penalty the samples' normal forces jump between iterates and Newton
        stagnates; re-taking them only after a converged solve would leave a sample that
        engages during the step frictionless for the whole solve (no equilibrium where only
        friction can hold a bone)."""
        o = self.opts
        fr = self.friction
        if fr is None:
            return self._newton(R, p, free, o.max_iter)[:5]
        fr.lag(R, p)
        ev = None
        iters = 0
        budget = o.friction_max_iter
        while True:
            R, p, res, it, ev, _ = self._newton(R, p, free, min(o.friction_relag, budget - iters), ev)
            iters += it
            change = fr.lag(R, p)
            ev = self.fm.with_friction(ev, R, p, fr)
            res = self.residual(ev, free)
            if change <= o.friction_tol * (ev.force_scale + 1.0) and res <= o.tol:
                return R, p, res, iters, ev
            if iters >= budget:
                break
        S = self.scale[free]
        g = -(ev.Q.ravel()[free]) * S
        raise _NoConvergence(res, self._bodies_of(free, g), f"no convergence in {iters} iterations",
                             self._dof_of(free, g))

    def _newton(self, R, p, free: np.ndarray, max_iter: int, ev=None):
        """Newton on the energy at the friction state's current lag (held fixed), at most
        `max_iter` iterations from (R, p) (`ev`: its evaluation at that lag, if at hand):
        (R, p, residual, iterations, evaluation, converged); without friction, no convergence
        raises."""
        o = self.opts
        fm = self.fm
        fr = self.friction
        if ev is None or ev.H is None:
            ev = fm.evaluate(R, p, friction=fr)
        if len(free) == 0:
            return R, p, 0.0, 0, ev, True
        S = self.scale[free]
        mu = 0.0
        for it in range(1, max_iter + 1):
            res = self.residual(ev, free)
            if self.trace is not None:
                self.trace.append((it, res, mu, ev.E, self._bodies_of(free, ev.Q.ravel()[free] * S)))
            if res <= o.tol:
                return R, p, res, it - 1, ev, True
            g = -(ev.Q.ravel()[free]) * S  # energy gradient in scaled coordinates
            Hs = ev.H[np.ix_(free, free)] * S[:, None] * S[None, :]
            hmax = max(float(np.abs(np.diag(Hs)).max()), 1e-12)
            accepted = False
            for _attempt in range(12):
                y = _regularised_newton_step(Hs, g, mu, hmax)
                n_inf = float(np.abs(y).max())
                if n_inf > o.max_step:
                    y *= o.max_step / n_inf
                slope = float(g @ y)
                if slope >= 0:  # not a descent direction: regularise more
                    mu = max(mu * 10.0, 1e-6 * hmax, 1e-6)
                    continue
                alpha = 1.0
                for _ls in range(10):
                    Rt, pt = _move(R, p, free, alpha * y * S)
                    et = fm.evaluate(Rt, pt, tangent=alpha == 1.0, friction=fr)  # full steps are usually kept
                    roundoff = 1e-11 * (abs(ev.E) + ev.force_scale + 1.0)
                    if et.E <= ev.E + 1e-4 * alpha * slope + roundoff:
                        accepted = True
                        break
                    alpha *= 0.5
                if accepted:
                    break
                mu = max(mu * 10.0, 1e-6 * hmax, 1e-6)
            if not accepted:
                raise _NoConvergence(res, self._bodies_of(free, g), "line search failed", self._dof_of(free, g))
            R, p = Rt, pt
            mu = mu * 0.1 if alpha == 1.0 else mu
            if mu < 1e-12 * hmax:
                mu = 0.0
            ev = et if et.H is not None else fm.evaluate(R, p, friction=fr)
        res = self.residual(ev, free)
        if res <= o.tol:
            return R, p, res, max_iter, ev, True
        if fr is not None:
            return R, p, res, max_iter, ev, False
        g = -(ev.Q.ravel()[free]) * S
        raise _NoConvergence(res, self._bodies_of(free, g), f"no convergence in {max_iter} iterations",
                             self._dof_of(free, g))

    def _dof_of(self, free, vec) -> str:
        """'bone dof' of the largest component of a residual vector over the free DOFs (for messages)."""
        if len(free) == 0 or not np.all(np.isfinite(vec)):
            return ""
        i = int(free[int(np.argmax(np.abs(vec)))])
        return f"{self.fm.bones[i // 6]} {DOF_NAMES[i % 6]}"

    def _bodies_of(self, free, vec) -> tuple[str, ...]:
        """Bones carrying the largest part of a residual vector over the free DOFs."""
        per = {}
        for idx, v in zip(free, vec):
            b = self.fm.bones[idx // 6]
            per[b] = per.get(b, 0.0) + float(v) ** 2
        if not per:
            return ()
        top = max(per.values())
        return tuple(b for b, v in per.items() if v >= 0.01 * top)

    def unconstrained(self, ev, free) -> list[tuple[str, str]]:
        """(bone, direction) pairs of the tangent's (near-)null space over the free DOFs."""
        if len(free) == 0:
            return []
        S = self.scale[free]
        Hs = ev.H[np.ix_(free, free)] * S[:, None] * S[None, :]
        w, V = np.linalg.eigh(Hs)
        top = max(float(np.abs(w).max()), 1e-12)
        out = []
        for j in np.nonzero(w <= self.opts.null_ratio * top)[0]:
            k = int(np.argmax(np.abs(V[:, j])))
            out.append((self.fm.bones[free[k] // 6], DOF_NAMES[free[k] % 6]))
        return out


def _regularised_newton_step(Hs, g, mu, hmax):
    """Solve (H + mu' I) y = -g with the smallest mu' >= mu that makes the matrix positive definite."""
    n = len(g)
    mu_try = max(mu, 1e-10 * hmax)
    for _ in range(30):
        try:
            L = np.linalg.cholesky(Hs + mu_try * np.eye(n))
            z = np.linalg.solve(L, -g)
            return np.linalg.solve(L.T, z)
        except np.linalg.LinAlgError:
            mu_try = max(mu_try * 10.0, 1e-6 * hmax, 1e-6)
    return -g / mu_try


def _move(R, p, free, dq):
    """Apply increments dq (for the flat DOF indices `free`) in the local chart."""
    m = len(p)
    full = np.zeros(6 * m)
    full[free] = dq
    full = full.reshape(m, 6)
    R2 = R.copy()
    for b in np.nonzero(np.abs(full[:, 3:]).sum(1))[0]:
        R2[b] = rotvec_to_matrix(full[b, 3:]) @ R[b]
    return R2, p + full[:, :3]


# -- protocol driver -----------------------------------------------------------------------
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


def _free_indices(fm: ForceModel, phase: Phase) -> np.ndarray:
    idx = []
    for i, name in enumerate(fm.bones):
        states = phase.dofs.get(name, ("free",) * 6)
        idx += [6 * i + j for j, s in enumerate(states) if s == "free"]
    return np.array(idx, int)


def _phase_steps(phase: Phase, opts: StaticOptions) -> int:
    if phase.kind == "rotate" and phase.rotation is not None and opts.step_deg:
        return max(1, int(np.ceil(abs(np.rad2deg(phase.rotation.angle)) / opts.step_deg - 1e-9)))
    if phase.kind == "hold":
        return 1
    return max(1, int(phase.steps))


def run_static(model: Model, protocol: str, *, force_model: ForceModel | None = None,
               dart_model=None, progress=None, friction: float | None = None, **options) -> RunResult:
    """Run one protocol with the static driver; rows as in anklelang.results.

    `force_model`/`dart_model` may be shared between protocols of one model (the
    distance fields are the expensive part).  `progress(done, total)` is called
    after every load step.  friction: None = each contact's Contact.friction, a
    number = that for every contact (0 = frictionless), as the dynamic driver.
    Options: the fields of StaticOptions.
    """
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
        result = _run(model, proto, fm, dart_model, opts, progress, friction_coefficients(model, friction))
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
         mu: dict[str, float]) -> RunResult:
    t0 = time.perf_counter()
    solver = StaticSolver(fm, opts)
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
    total = sum(_phase_steps(ph, opts) for ph in proto.phases)
    done, step, input_deg = 0, 0, 0.0
    ref = (fm.R0.copy(), fm.p0.copy())  # neutral, carried along by the prescribed rotations (drift check)
    prev_loads: list = []
    warned: set[str] = set()
    for phase in proto.phases:
        free = _free_indices(fm, phase)
        n_steps = _phase_steps(phase, opts)
        new = [l not in prev_loads for l in phase.loads]
        memory: dict = {}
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
            _record(result, fm, dart_model, R, p, step, input_deg, phase, res, iters,
                    driven, moment_drive, ev)
            done += 1
            if progress is not None:
                progress(done, total)
        prev_loads = list(phase.loads)
    if fr.active:
        used = sorted({f"{v:g}" for k, v in mu.items() if v > 0})
        result.notes.append(f"friction: Coulomb mu {'/'.join(used)} at {int((fr.side_mu > 0).sum())} contact sides "
                            f"(stick up to {opts.friction_slip:g} mm slip), {fr.dissipated:.4g} N*mm dissipated")
    result.driver_seconds = time.perf_counter() - t0
    return result


def _increment(R0, p0, R1, p1) -> np.ndarray:
    """Per-bone (translation, rotation vector) from pose 0 to pose 1, flat (6m,)."""
    from anklelang.physics.kinematics import matrix_to_rotvec

    w = np.array([matrix_to_rotvec(a @ b.T) for a, b in zip(R1, R0)])
    return np.column_stack([p1 - p0, w]).ravel()


def _advance(solver, fm, phase, free, drive, new, angle, n_steps, k, R, p, opts, proto_name, step,
             memory):
    """Solve load step k of a phase, halving the increment when a substep fails.

    `memory["rate"]` (free-DOF motion per unit phase fraction at the last
    converged substep of this phase) predicts the start of the next substep:
    a secant predictor, so Newton starts close to the new equilibrium.
    """
    frac_done, frac_goal = (k - 1) / n_steps, k / n_steps
    h = frac_goal - frac_done
    halvings = refinements = 0
    while frac_done < frac_goal - 1e-12:
        h = min(h, frac_goal - frac_done)
        f_new = frac_done + h
        factors = [f_new if is_new else 1.0 for is_new in new]
        fm.set_loads(phase.loads, factors)
        Rt, pt = (drive.turn(R, p, angle * h) if drive is not None else (R, p))
        Rs, ps = Rt, pt
        if memory.get("rate") is not None and halvings == 0:
            Rt, pt = _move(Rt, pt, free, memory["rate"] * h)
        try:
            Rt, pt, res, iters, ev = solver.solve(Rt, pt, free)
        except _NoConvergence as exc:
            halvings += 1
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
        if (memory.get("rate") is not None and halvings == 0 and refinements < opts.branch_refinements
                and _left_the_branch(moved, memory["rate"] * h, free, opts)):
            refinements += 1
            h *= 0.5
            continue
        memory["rate"] = moved / h
        if solver.friction is not None:
            solver.friction.commit(Rt, pt)
        R, p, frac_done = Rt, pt, f_new
    return R, p, res, iters, ev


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


def _record(result, fm, dm, R, p, step, input_deg, phase, res, iters, driven, drive, ev):
    """Append the rows of one converged step, reading the poses back from the DART World."""
    ground = fm.model.ground
    for i, name in enumerate(fm.bones):
        dm.set_pose(name, R[i], p[i])
    for i, name in enumerate(fm.bones):
        if name == ground:
            continue
        Rw, pw = dm.pose(name)
        yaw, pitch, roll, d = relative_motion(Rw, pw, fm.R0[i], fm.p0[i])
        result.kinematics.append(dict(protocol=result.protocol, step=step, input_deg=input_deg, bone=name,
                                      yaw_deg=float(np.rad2deg(yaw)), pitch_deg=float(np.rad2deg(pitch)),
                                      roll_deg=float(np.rad2deg(roll)), dx_mm=float(d[0]),
                                      dy_mm=float(d[1]), dz_mm=float(d[2])))
    for name, (force, elong) in fm.ligament_state(R, p).items():
        result.ligaments.append(dict(protocol=result.protocol, step=step, input_deg=input_deg,
                                     ligament=name, force_N=force, elongation_mm=elong))
    for name, (force, gap) in fm.contact_state(R, p).items():
        result.contacts.append(dict(protocol=result.protocol, step=step, input_deg=input_deg,
                                    contact=name, force_N=force, min_gap_mm=gap))
    result.loads.append(dict(protocol=result.protocol, step=step, input_deg=input_deg, phase=phase.name,
                             moment_Nm=_reaction_moment(fm, R, p, driven, drive, ev), residual=res,
                             iterations=iters))


def _reaction_moment(fm, R, p, driven, drive, ev) -> float:
    """Moment (Nm) needed to hold the driven bone: minus the ligament/contact moment about the axis.

    `ev` is the converged evaluation (loads included); the loads' share is taken out."""
    if driven is None or drive is None:
        return 0.0
    b = fm.index[driven]
    Q_loads = fm.load_forces(R, p)
    F, tau_o = ev.Q[b, :3] - Q_loads[b, :3], ev.Q[b, 3:] - Q_loads[b, 3:]
    axis, P = drive.axis_point(R, p)
    tau_P = tau_o + np.cross(p[b] - P, F)
    return float(-(axis @ tau_P) / 1000.0)

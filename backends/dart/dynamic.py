"""Explicit, damped, mass-scaled DART time stepping of a protocol (the dynamic driver).

What it is for: the thesis ran LS-DYNA explicitly and called a run quasi-static when
kinetic energy stayed below 2.5 % of internal energy.  This driver does the same in
DART, so it can check the static driver (inertia, rate, path), with the same
forces: the same ForceModel and the same friction law.

How it stays fast and quasi-static (all in protocol time, mm-t-s-N; DART's gravity off, the bones'
weights are dead loads of the force model):

* Mass scaling (`backends.dart.mass_scaling`), as in explicit FE, but selective
  (`mass_scaling="selective"`, the default; `backends.dart.selective_mass`): an added mass matrix ``A = K+ / lim``,
  ``lim = (omega_dt/dt)^2``, from the positive part of the force model's tangent in the
  free joint rates (coupled across bones), rebuilt every `stiffness_every` steps.  Every
  mode then obeys ``omega * dt <= omega_dt`` (semi-implicit Euler is stable up to 2),
  while a soft mode gets only its own k / lim: it keeps its physical inertia and follows
  the quasi-static path (per-DOF scaling made the fibula yaw or the calcaneus slide as
  heavy as the stiffest direction of the same DOF, and they lagged the static answer by
  up to 2.5 deg / 2.4 mm on refined ER30).  A look-ahead prior joins the tangent: a
  small standing share of every contact sample's stiffness, and the full stiffness of
  samples that are engaged or could engage within a step (re-checked every step), so a
  light bone cannot cross the cartilage in one step.  The old per-DOF diagonal scheme
  (`mass_scaling="dof"`: a-priori from the all-engaged stiffness, then from the tangent,
  never lowered) is kept for comparison.
* Damping: Rayleigh ``alpha (M + A) + beta K+``; alpha critically damps modes at
  `soft_fraction` of the stiffest frequency, beta damps the stiffest at
  `stiffness_zeta`; K+ here leaves out the friction stick springs (`friction_damping`: as
  damping they dragged every sliding contact, a rate effect the static answer has not).  In selective mode it is taken linearly implicit in the step (see
  selective_mass) and capped at critical in every held mode of (K+, M + A) (`damping_model=
  "capped"`, modes of at least `held_omega`): a mode softer than alpha/2 is otherwise
  overdamped and lags the quasi-static path by alpha/omega^2 times its rate; in per-DOF mode alpha*M is DART's implicit joint
  damping and beta*K an explicit wrench.
* With gravity, a protocol whose first phase turns the rig starts with the specimen hanging
  in the rig under its weight (`hang_max`), as in the lab and as the static driver's first
  load step does; a first phase that ramps loads is that hang itself.
* The driven bone's free translations are carried along its turn about the axis point
  (a slide on the turning rig), as the static driver's turn-then-equilibrate does.
* The end pose is held `relax` s before the protocol's last row is taken: with friction a
  lag of the mass-scaled model freezes in unless it can relax.
* Loads new in a phase ramp linearly over `ramp_fraction` of it, then hold; prescribed
  rotations run at the protocol's rate; DART actuator types switch per phase
  (fixed = LOCKED, prescribed = VELOCITY, free = FORCE).

Forces: `anklelang.physics.forces.ForceModel` (fibers, normal contact, loads) and the
incremental Coulomb friction of `anklelang.physics.friction` (the static driver's law):
every step the normal forces are taken at the pose, each engaged sample's friction is its
stick spring (stiffness 2 mu N / `friction_slip`) capped at mu N, and the anchors are
committed (the explicit return map).  Its stick stiffness is part of the tangent that
sets the selective mass, so it never limits the step.  (Before, friction here was
``-mu N v_t / sqrt(|v_t|^2 + v_eps^2)``, regularised by a velocity: a stuck contact crept
at up to v_eps under any tangential load below mu N, so the answer depended on the
protocol's duration; docs/validation.md "Static vs dynamic".)

Energies: internal = fiber + contact strain energy from the force model; kinetic from
DART with the scaled masses plus 1/2 v^T A v of the selective added mass (what was
simulated).  The reported ratio is the maximum
of KE/IE over steps whose IE is at least `energy_floor` of the run's peak IE (before
that the ratio of two near-zero numbers says nothing).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from anklelang.ir_audit import unhonoured
from anklelang.model import DOF_NAMES, Load, Model, Phase, Protocol
from anklelang.physics.friction import DEFAULT_SLIP, Friction, friction_coefficients
from anklelang.physics.kinematics import axis_angle
from anklelang.results import RunResult, SimulationError
from backends.dart.rows import phase_steps, protocol_steps, record_step
from backends.dart.mass_scaling import MassScaling
from backends.dart.world import DartModel, build_world

DRIVER = "dart-dynamic"


@dataclass
class DynamicOptions:
    dt: float = 2e-3  # s, protocol time
    damping: float | None = None  # 1/s, mass-proportional rate alpha; None = 2*soft_fraction*omega_dt/dt
    soft_fraction: float = 0.05  # modes at this fraction of the stiffest frequency are critically damped
    stiffness_zeta: float = 0.7  # damping ratio of the stiffest mode from the beta*K term
    prior_strain: float = 0.15  # cartilage slope for the a-priori masses: the law's at this strain
    prior_fraction: float = 1.0  # scale of the a-priori masses (the tangent checks raise them as needed)
    omega_dt: float = 0.5  # target omega_max * dt after mass scaling
    stiffness_every: int = 10  # steps between tangent-stiffness checks
    ramp_fraction: float = 0.6  # of a phase, for loads new in that phase
    friction_slip: float = DEFAULT_SLIP  # mm: slip at which a sticking sample reaches mu N (as static)
    friction_damping: bool = False  # selective mode: the beta K damping includes the friction stick springs
    energy_floor: float = 0.05  # IE fraction of the peak below which KE/IE is not judged
    max_energy_ratio: float = 10.0  # KE above this x (peak IE, load work) at a sample = blow-up
    max_translation: float = 50.0  # mm from neutral: blow-up
    max_penetration: float = 1.0  # mm bone into bone (sample points): blow-up
    step_deg: float | None = None  # sample rotate phases every step_deg (as the static option)
    settle: float = 0.0  # s: extra hold after the last phase, one more row (0 = none)
    # s: the end pose is held this long before the protocol's last row is taken (same step, phase
    # and angle; 0 = none): the mass-scaled, damped model lags the quasi-static path, and with
    # friction a lag freezes in unless it can relax (refined ER30: calcaneus dy 0.24 mm short of
    # the static answer at the last rotation step, 0.06 mm after 0.3 s; docs/validation.md)
    relax: float = 1.0
    relax_chunk: float = 0.1  # s: after `relax`, the hold goes on in chunks of this ...
    relax_tol: float = 0.005  # ... until no free bone moves more than this (mm, rotations at 30 mm) in one
    relax_max: float = 3.0  # s: the longest end hold
    prior_margin: float = 0.5  # mm: selective mode, contact samples this near their layer are in the prior
    near_prior: float = 1.0  # selective mode: share of a near contact sample's stiffness in the prior
    standing_prior: float = 0.001  # selective mode: share of every contact sample's stiffness in the prior
    mass_scaling: str = "selective"  # "selective": M + K+/lim (stiff modes only); "dof": per-DOF diagonal
    # selective mode: "capped": Rayleigh damping with no mode beyond critical (selective_mass.capped_rayleigh);
    # "rayleigh": alpha (M + A) + beta K+ as it was (every mode softer than ~alpha/2 overdamped)
    damping_model: str = "capped"
    held_omega: float = 2.0  # rad/s, "capped": modes at least this stiff are capped; softer ones (a flight) keep alpha
    # s: with gravity, a protocol whose first phase turns the rig starts with the specimen hanging
    # under its weight, at most this long (until no free bone moves more than relax_tol in relax_chunk)
    hang_max: float = 3.0


def run_dynamic(model: Model, protocol: Protocol | str, friction: float | None = None,
                damping: float | None = None, dt: float | None = None, *, force_model=None,
                progress=None, **opts) -> RunResult:
    """Run `protocol` on `model`; rows sampled where the static driver has its load steps.

    friction: None = each contact's Contact.friction, a number = that for every contact
    (0 = frictionless), as the static driver.
    force_model: a ready `ForceModel(model)` (tests inject analytic contact fields).
    progress(done, total) is called after every sample (as the static driver's load steps).
    Other keywords: fields of `DynamicOptions`.
    """
    proto = model.protocol(protocol) if isinstance(protocol, str) else protocol
    o = DynamicOptions(**opts)
    if dt is not None:
        o.dt = float(dt)
    if damping is not None:
        o.damping = float(damping)
    if o.dt <= 0 or (o.damping is not None and o.damping < 0):
        raise SimulationError(f"dt ({o.dt}) must be > 0 and damping ({o.damping}) >= 0", protocol=proto.name)
    if force_model is None:
        from anklelang.physics.forces import ForceModel

        force_model = ForceModel(model)
    t0 = time.perf_counter()
    force_model.set_stiffness_scale(model.stiffness_factor(proto.name))  # rate dependence (reset below)
    try:
        run = _DynamicRun(model, proto, force_model, o, friction)
        run.progress = progress
        result = run.execute()
        if proto.phases:
            from backends.dart.determinacy import flat_valley_notes
            from backends.dart.static import _free_indices
            from backends.dart.uncovered import uncovered_overlap_notes

            _q, _qd, R, p, _tw = run.dm.state()
            result.notes += flat_valley_notes(model, force_model, R, p,
                                              _free_indices(force_model, proto.phases[-1]), "dynamic")
            result.notes += uncovered_overlap_notes(model, force_model, R, p, "dynamic")
    finally:
        force_model.set_stiffness_scale(1.0)
    from backends.dart.static import rate_note

    note = rate_note(model, proto.name)
    if note:
        result.notes.append(note)
    result.notes += unhonoured(model, "dynamic")
    result.driver_seconds = time.perf_counter() - t0
    return result


class _DynamicRun(MassScaling):
    def __init__(self, model: Model, proto: Protocol, fm, o: DynamicOptions, friction):
        self.model, self.proto, self.fm, self.o = model, proto, fm, o
        self.names = list(fm.bones)
        self.R0, self.p0 = fm.neutral()
        self.K_engaged = self.engaged_stiffness()
        self.axis_need = np.sum(np.abs(self.K_engaged[:, :3, :3]), axis=2)  # Gershgorin, per axis
        order = {n: tuple(DOF_NAMES[j] for j in np.argsort(-self.axis_need[i], kind="stable"))
                 for i, n in enumerate(self.names)}
        self.dm: DartModel = build_world(model, proto, dt=o.dt, meshes=False, translation_order=order)
        if self.dm.names != self.names:
            raise SimulationError("force model and DART world disagree on the bones", protocol=proto.name)
        self.mu = friction_coefficients(model, friction)
        self.friction = Friction(fm, self.mu, o.friction_slip)
        self.friction.reset(self.R0, self.p0)
        self._no_visc = np.zeros((len(self.names), 6))  # the selective step's friction viscosity: none
        self._stiff_built = 0.0  # friction stiffness (Friction.stiffness) the mass scaling last saw
        self.ever_free = {n: np.zeros(6, bool) for n in self.names}  # DOFs free in some phase
        for ph in proto.phases:
            for n in self.names:
                self.ever_free[n] |= np.array([s == "free" for s in ph.dofs.get(n, ("free",) * 6)])
        w_max = o.omega_dt / o.dt
        self.alpha = o.damping if o.damping is not None else 2.0 * o.soft_fraction * w_max
        self.beta = 2.0 * o.stiffness_zeta / w_max
        self.C_stiff = np.zeros((6 * len(self.names), 6 * len(self.names)))
        if o.damping_model not in ("capped", "rayleigh"):
            raise SimulationError(f"damping_model must be 'capped' or 'rayleigh', got {o.damping_model!r}",
                                  protocol=proto.name)
        if o.mass_scaling not in ("selective", "dof"):
            raise SimulationError(f"mass_scaling must be 'selective' or 'dof', got {o.mass_scaling!r}",
                                  protocol=proto.name)
        self.selective = o.mass_scaling == "selective"
        self.sel = None  # SelectiveMass of the current DOF states (selective mode)
        self._standing, self._prior_K, self._H, self._H_damped = None, None, None, None
        self._near: dict[int, tuple] = {}  # contact side -> (near mask, its prior (2, 6, 6), Rrel, prel)
        self.result = RunResult(protocol=proto.name, driver=DRIVER)
        self.ke, self.ie = [], []
        self.step_global = 0
        self.load_work = 0.0
        self.sample_index = 0
        self.progress = None  # progress(done, total) after every sample
        self.n_samples = protocol_steps(proto, o.step_deg) + (1 if o.settle > 0 and proto.phases else 0)
        self.input_deg = 0.0

    # -- forces -------------------------------------------------------------------------
    def friction_grew(self) -> bool:
        """The friction stiffness grew by a quarter since the mass scaling last saw it (a bone
        landing on cartilage, sliding samples sticking again): it must be in the mass before
        the next regular check, or the stick spring could outrun the step."""
        fr = self.friction
        return fr.active and fr.stiffness > 1.25 * self._stiff_built + 1e-9

    def friction_wrenches(self, R, p, commit: bool = True) -> np.ndarray:
        """(m, 6) friction force and torque about each bone origin (world) at this pose: the
        normal forces taken here (free: the step's evaluation just computed them), each
        engaged sample's trial stick force capped at mu N; `commit` then moves the anchors
        (the explicit return map), so the next step starts from the capped slip."""
        fr = self.friction
        W = np.zeros((len(self.names), 6))
        if not fr.active:
            return W
        R = np.ascontiguousarray(R, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        fr.lag(R, p)
        fr.add(R, p, W, None)
        if commit:
            fr.commit(R, p)
        return W

    def _load_point_velocities(self, R, tw) -> np.ndarray:
        fm = self.fm
        r = np.einsum("nij,nj->ni", R[fm.load_bone], fm.load_local)
        return tw[fm.load_bone, :3] + np.cross(tw[fm.load_bone, 3:], r)

    def load_wrenches(self, R, p) -> np.ndarray:
        W = np.zeros((len(self.names), 6))
        fm = self.fm
        if len(fm.load_F) == 0:
            return W
        r = np.einsum("nij,nj->ni", R[fm.load_bone], fm.load_local)
        np.add.at(W[:, :3], fm.load_bone, fm.load_F)
        np.add.at(W[:, 3:], fm.load_bone, np.cross(r, fm.load_F))
        return W

    # -- the run ------------------------------------------------------------------------
    def execute(self, prev_loads: list[Load] | None = None) -> RunResult:
        """Run every phase, the end hold, finish.  prev_loads: loads already on before the first
        phase (a run continuing another's state), which then do not ramp again."""
        if not self.selective:
            self.prior_mass_scaling()
        prev_loads = list(prev_loads or [])
        if self.o.hang_max > 0 and self.fm.weights and self.proto.phases and self.proto.phases[0].rotation is not None:
            self._hang(self.proto.phases[0], prev_loads)
        for k, phase in enumerate(self.proto.phases):
            self.dm.apply_phase(phase)
            self._prescribe_the_turn(phase)
            _q, _qd, R, p, tw = self.dm.state()
            self.update_mass_scaling(R, p, tw)
            for n in self.names:
                self.set_damping(n)
            self.run_phase(phase, prev_loads)
            prev_loads = list(phase.loads)
        if self.o.relax > 0 and self.proto.phases:
            self._relax_last_row(prev_loads)
        if self.o.settle > 0 and self.proto.phases:
            # an extra hold: lets the lag of soft, heavily mass-scaled modes relax before the
            # last row (reported as one more step in a phase named "settle")
            last = self.proto.phases[-1]
            self.run_phase(last.model_copy(update={"name": "settle", "kind": "hold", "rotation": None,
                                                   "duration": self.o.settle, "steps": 1}), prev_loads)
        self.finish()
        return self.result

    def _hang(self, first: Phase, prev_loads: list[Load]) -> None:
        """Let the specimen hang in the rig under its weight before the jig moves: the first
        phase's DOF states, no protocol load, prescribed DOFs still, in chunks of `relax_chunk` s
        until no free bone moves more than `relax_tol` over a chunk or `hang_max` s have passed.
        No rows and no energies are recorded (it is before the protocol).  The static driver's
        first load step starts from the same state: its Newton step (or the flight) lands the
        bones where their weights put them before the first increment does anything else; the
        dynamic rig started turning while the mass-scaled bones were still falling (refined
        EV11_ER21: the calcaneus slid 1 mm behind the static one through the first 4 deg of
        eversion at any rate, and its fixed tz kept the turn's carry of that lag to the end)."""
        hold = first.model_copy(update={"name": "hang", "kind": "hold", "rotation": None, "loads": list(prev_loads),
                                        "duration": self.o.relax_chunk, "steps": 1})
        self.dm.apply_phase(hold)
        _q, _qd, R, p, tw = self.dm.state()
        self.update_mass_scaling(R, p, tw)
        for n in self.names:
            self.set_damping(n)
        hung = 0.0
        while hung < self.o.hang_max - 1e-9:
            _q, _qd, R0, p0, _tw = self.dm.state()
            self.run_phase(hold, prev_loads, record=False)
            hung += self.o.relax_chunk
            _q, _qd, R, p, _tw = self.dm.state()
            if _moved(R0, p0, R, p) <= self.o.relax_tol:
                break
        self.hung = hung

    def _relax_last_row(self, prev_loads: list[Load]) -> None:
        """Hold the end pose (the last phase's DOFs and loads, prescribed DOFs still) at least
        `relax` s and then, in chunks of `relax_chunk` s, until no free bone moves more than
        `relax_tol` mm (rotations at 30 mm) over a chunk or `relax_max` s have passed, and take
        the protocol's last row again after it, under the same step, phase and angle: the static
        driver's last row is the equilibrium there, and this row should be too (a fixed 0.3 s
        hold left refined ER30's calcaneus 0.19 mm short of a friction release it was still
        sliding into)."""
        last = self.proto.phases[-1]
        res = self.result
        held, chunk = 0.0, self.o.relax
        while True:
            for rows in (res.kinematics, res.ligaments, res.contacts, res.loads):
                rows[:] = [r for r in rows if r["step"] != self.sample_index]
            self.sample_index -= 1
            _q, _qd, R0, p0, _tw = self.dm.state()
            self.run_phase(last.model_copy(update={"kind": "hold", "rotation": None, "duration": chunk,
                                                   "steps": 1}), prev_loads)
            held += chunk
            _q, _qd, R, p, _tw = self.dm.state()
            moved = _moved(R0, p0, R, p)
            if (held >= self.o.relax - 1e-9 and moved <= self.o.relax_tol) or held >= self.o.relax_max - 1e-9:
                break
            chunk = min(self.o.relax_chunk, self.o.relax_max - held)
        self.held = held

    def _prescribe_the_turn(self, phase: Phase) -> None:
        """The driven bone of a rotate phase follows the exact turn in every DOF it does not leave
        free: its fixed DOFs become prescribed (commanded to the turned pose).  A turn about a
        tibia axis changes all three joint angles (R = Rz Ry Rx R0) once the bone has turned about
        another axis (evert after dorsiflex), and the static driver applies the exact rotation;
        commanding only the rotation's own joint turned the calcaneus 7 deg elsewhere on
        DF20_EV20_ER30."""
        rot = phase.rotation
        if rot is None:
            return
        b = self.dm.bodies[rot.bone]
        states = tuple("prescribed" if s == "fixed" else s for s in b.states)
        if states != b.states:
            self.dm.apply_dof_states(rot.bone, states)

    def run_phase(self, phase: Phase, prev_loads: list[Load], record: bool = True) -> None:
        """Step through `phase`; record=False: no rows, no energies (the hang before the protocol)."""
        o, fm = self.o, self.fm
        n_steps = max(1, int(math.ceil(phase.duration / o.dt - 1e-9)))
        n_samples = phase_steps(phase, o.step_deg)
        sample_at = {min(n_steps, int(round(n_steps * (j + 1) / n_samples))) for j in range(n_samples)}
        new = np.array([not any(l == q for q in prev_loads) for l in phase.loads], bool)
        q, qd, R, p, tw = self.dm.state()
        start_q, start_R, start_p = q.copy(), R.copy(), p.copy()
        rot = phase.rotation
        i_rot = None if rot is None else self.names.index(rot.bone)
        rot_time = 0.0 if rot is None else abs(rot.angle) / rot.rate
        presc = [(i, [j for j in range(6) if self.dm.bodies[n].states[j] == "prescribed"])
                 for i, n in enumerate(self.names)]
        presc = [(i, js) for i, js in presc if js]
        last_sample_step = 0
        theta_prev = 0.0
        for s in range(1, n_steps + 1):
            t_end = min(s * o.dt, phase.duration) if s < n_steps else phase.duration
            ramp = min(1.0, t_end / max(o.ramp_fraction * phase.duration, 1e-300))
            fm.set_loads(phase.loads, np.where(new, ramp, 1.0))
            # prescribed DOFs: command the velocity that lands on the target at the step's end
            theta = 0.0 if rot is None else rot.angle * min(1.0, t_end / max(rot_time, 1e-300))
            for i, js in presc:
                n = self.names[i]
                target = start_q[i]
                if i == i_rot:
                    target = self._rotated_dofs(n, (start_R[i], start_p[i]), rot, theta,
                                                (R[i], p[i]), theta - theta_prev)
                joints = self.dm.bodies[n].joints
                for j in js:
                    joints[DOF_NAMES[j]].setCommand(0, (target[j] - q[i, j]) / o.dt)
            if s % o.stiffness_every == 0 or self.friction_grew():
                self.update_mass_scaling(R, p, tw)
            elif self.selective:
                self.refresh_selective_prior(R, p, tw)
            ev = fm.evaluate(R, p, tangent=False, loads=False)
            W = ev.Q + self.load_wrenches(R, p) + self.friction_wrenches(R, p)
            if self.selective:
                self.sel.apply(W, qd)
            else:
                W = W + self.damping_wrenches(tw)
                for i, n in enumerate(self.names):
                    self.dm.set_wrench(n, W[i, :3], W[i, 3:])
            self.dm.world.step()
            self.step_global += 1
            if i_rot is not None:
                self._drag_free_translations(i_rot, rot, R, p, start_R[i_rot], start_p[i_rot],
                                             theta - theta_prev)
                theta_prev = theta
            q, qd, R, p, tw = self.dm.state()
            self.check_divergence(phase, q)
            if not record:
                continue
            if len(fm.load_F):
                self.load_work += float(np.sum(fm.load_F * self._load_point_velocities(R, tw))) * o.dt
            ke = self.dm.kinetic_energy() + (self.sel.added_kinetic_energy(qd) if self.selective else 0.0)
            self.ke.append(ke)
            self.ie.append(ev.E)
            if rot is not None:  # as the static driver: the angle reached within this phase
                self.input_deg = math.degrees(theta)
            if s in sample_at:
                self.check_energy(phase, ke, qd)
                ev = fm.evaluate(R, p, tangent=False, loads=False)
                tissue = ev.Q + self.friction_wrenches(R, p, commit=False)
                self.sample(phase, R, p, tissue, s - last_sample_step, ke, ev.E)
                last_sample_step = s

    def _drag_free_translations(self, i, rot, R, p, R_s, p_s, dtheta) -> None:
        """Carry the driven bone's free translations along the turn about the axis point.

        The rig turns the bone about an axis through `rot.point`; translations it leaves
        free are a slide on the turning rig, so the turn moves the origin by
        Q(dtheta)(p - P) - (p - P) and the slide then settles dynamically: the same
        increments as the static driver's turn-then-equilibrate."""
        n = self.names[i]
        b = self.dm.bodies[n]
        free_t = [j for j in range(3) if b.states[j] == "free"]
        if not free_t or dtheta == 0.0:
            return
        shift = _rig_shift(rot, R[i], p[i], R_s, p_s, dtheta)
        for j in free_t:
            jt = b.joints[DOF_NAMES[j]]
            jt.setPosition(0, jt.getPosition(0) + float(shift[j]))

    def _rotated_dofs(self, name, start_pose, rot, theta, pose, dtheta) -> np.ndarray:
        """DOFs of the bone turned by theta about the rotation axis from its phase-start pose.

        Orientation: the start's turned by theta.  Origin: the current pose's (`pose`) carried
        by this step's turn `dtheta` about the axis point, as the static driver turns it: once
        the bone has slid on the rig (its free translations), the turn carries the slide's
        offset from the axis point, also into the translations it leaves fixed (EV about X
        turns a y slide into z).  Taken from the start pose alone, those stayed put: the
        optimized spec's EV11_ER21 calcaneus ended 0.32 mm lower in z than the static one's,
        and fibula, talus and navicular 0.5-0.8 deg apart with it.  For frame='body' the axis
        is the bone-fixed axis that had `rot.axis` at the phase start; as the prescribed bone
        carries only this rotation the two frames give the same orientation."""
        R_s, p_s = start_pose
        Q = axis_angle(rot.axis, theta)
        R_now, p_now = pose
        return self.dm.pose_to_dofs(name, Q @ R_s, p_now + _rig_shift(rot, R_now, p_now, R_s, p_s, dtheta))

    # -- checks and output ------------------------------------------------------------------
    def check_divergence(self, phase: Phase, q: np.ndarray) -> None:
        bad = [n for n, qi in zip(self.names, q)
               if not np.all(np.isfinite(qi)) or np.linalg.norm(qi[:3]) > self.o.max_translation]
        if bad:
            moved = [float(np.linalg.norm(qi[:3])) for n, qi in zip(self.names, q) if n in bad]
            how = ", ".join(f"{n} {m:.3g} mm" if math.isfinite(m) else f"{n} non-finite"
                            for n, m in zip(bad, moved))
            raise SimulationError(f"bones diverged (non-finite or moved > {self.o.max_translation} mm: {how}; "
                                  f"try a smaller dt or more damping)", protocol=self.proto.name,
                                  phase=phase.name, step=self.step_global, bodies=tuple(bad),
                                  **self._where(phase),
                                  hint=f"a load of phase {phase.name!r} larger than the ligaments and contacts "
                                       "can carry, or a bone nothing holds, also diverges: check the loads "
                                       "and fix/free DOFs (the static driver names the DOF)")

    def check_energy(self, phase: Phase, ke: float, qd: np.ndarray) -> None:
        """Blow-up: kinetic energy beyond `max_energy_ratio` times all the energy the run has
        been given (peak internal energy, work of the loads) can only be made by the
        integrator.  (The quasi-static ratio itself is judged over the whole run in finish.)"""
        budget = max(max(self.ie) if self.ie else 0.0, self.load_work)
        if ke > self.o.max_energy_ratio * budget and ke > 0:
            moving = [self.names[i] for i in np.argsort(-np.sum(qd ** 2, axis=1))[:2]]
            raise SimulationError(f"kinetic energy {ke:.3g} N*mm exceeds {self.o.max_energy_ratio:g} x the "
                                  f"energy put in ({budget:.3g} N*mm): the integration is unstable "
                                  "(try a smaller dt)", protocol=self.proto.name, phase=phase.name,
                                  step=self.step_global, residual=ke / max(budget, 1e-300),
                                  bodies=tuple(moving), residual_name="KE / energy put in",
                                  **self._where(phase))

    def sample(self, phase, R, p, tissue, iterations, ke, ie) -> None:
        """Rows of one sample; `tissue` = fiber, contact and friction wrenches (m, 6)."""
        self.sample_index += 1
        contacts = record_step(self.result, self.fm, R, p, step=self.sample_index, input_deg=self.input_deg,
                               phase=phase.name, moment_Nm=self._driving_moment(phase, R, p, tissue),
                               residual=(ke / ie if ie > 0 else 0.0), iterations=iterations)
        for c, (_f, gap) in contacts.items():
            if gap < -self.o.max_penetration - self._layer_thickness(c):
                raise SimulationError(f"contact {c!r}: bones interpenetrate by {-gap:.2f} mm",
                                      protocol=self.proto.name, phase=phase.name,
                                      step=self.step_global, bodies=self._contact_bones(c),
                                      **self._where(phase))
        if self.progress is not None:
            self.progress(self.sample_index, self.n_samples)

    def _where(self, phase: Phase) -> dict:
        """Angle (rotate phases) and time of the current integration step, for error messages."""
        return {"angle_deg": self.input_deg if phase.rotation is not None else None,
                "time_s": self.step_global * self.o.dt}

    def _layer_thickness(self, contact: str) -> float:
        """Combined cartilage thickness of a contact (gap below -T = bone in bone)."""
        t = [float(np.max(s.thickness)) for s in self.fm.sides if s.contact == contact]
        return max(t) if t else 0.0

    def _contact_bones(self, contact: str) -> tuple[str, ...]:
        c = next(c for c in self.model.contacts if c.name == contact)
        return (c.bone_a, c.bone_b)

    def _driving_moment(self, phase, R, p, W) -> float:
        """Moment (N*m) the rig applies about the rotation axis: minus the tissue moment
        (fibers, contact, friction), as the static driver reads it."""
        rot = phase.rotation or self._last_rotation(phase)
        if rot is None:
            return 0.0
        i = self.names.index(rot.bone)
        P = np.asarray(rot.point, float)
        torque_P = W[i, 3:] + np.cross(p[i] - P, W[i, :3])
        return float(-np.dot(np.asarray(rot.axis, float), torque_P) / 1000.0)

    def _last_rotation(self, phase):
        """The latest rotation up to `phase`, else the protocol's first (as the static driver)."""
        rots = [ph.rotation for ph in self.proto.phases if ph.rotation is not None]
        rot = rots[0] if rots else None
        for ph in self.proto.phases:
            if ph.rotation is not None:
                rot = ph.rotation
            if ph is phase:
                break
        return rot

    def finish(self) -> None:
        ie = np.asarray(self.ie)
        ke = np.asarray(self.ke)
        peak = float(ie.max()) if len(ie) else 0.0
        judged = ie >= self.o.energy_floor * peak if peak > 0 else np.zeros(len(ie), bool)
        self.result.energy_ratio_max = float((ke[judged] / ie[judged]).max()) if judged.any() else 0.0
        scales = ", ".join(f"{n} x{self.dm.bodies[n].mass_scale:.3g}" for n in self.names
                           if self.dm.bodies[n].mass_scale > 1.0)
        if self.selective:
            scales = f"selective M + K+/{(self.o.omega_dt / self.o.dt) ** 2:.3g}"
        damping = (f"{self.alpha:.3g}/s * M + {self.beta:.3g} s * K" if self.o.damping_model == "rayleigh"
                   else f"{self.alpha:.3g}/s * M + {self.beta:.3g} s * K, capped at critical in every mode "
                        f"of at least {self.o.held_omega:g} rad/s")
        self.result.notes.append(f"dynamic: dt {self.o.dt:g} s, {self.step_global} steps, damping "
                                 f"{damping}, max KE/IE {self.result.energy_ratio_max:.3g}"
                                 + (f", hung {self.hung:.3g} s under its weight first" if getattr(self, "hung", 0.0) else "")
                                 + (f", last row after a {getattr(self, 'held', self.o.relax):.3g} s hold" if self.o.relax > 0 else "")
                                 + (f", mass scaling {scales}" if scales else ""))


def _moved(R0, p0, R, p) -> float:
    """Largest motion of a bone between two poses (mm; rotations as mm at 30 mm)."""
    ang = np.array([np.arccos(np.clip(0.5 * (np.trace(a @ b.T) - 1.0), -1.0, 1.0)) for a, b in zip(R, R0)])
    return float(np.max(np.maximum(np.linalg.norm(p - p0, axis=1), 30.0 * ang)))


def _rig_shift(rot, R, p, R_s, p_s, dtheta) -> np.ndarray:
    """How a turn by dtheta about the rotation's axis point moves the bone's origin from (R, p)
    (R_s, p_s: the bone's pose at the phase start, which places a frame='body' axis)."""
    axis, P = np.asarray(rot.axis, float), np.asarray(rot.point, float)
    if rot.frame == "body":
        D = R @ R_s.T
        axis, P = D @ axis, p + D @ (P - p_s)
    return axis_angle(axis, dtheta) @ (p - P) - (p - P)

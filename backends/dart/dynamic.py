"""Explicit, damped, mass-scaled DART time stepping of a protocol (the dynamic driver).

What it is for: the thesis ran LS-DYNA explicitly and called a run quasi-static when
kinetic energy stayed below 2.5 % of internal energy.  This driver does the same in
DART, so it can check the static driver and carry what a static solve cannot:
cartilage friction (regularised Coulomb) and path dependence.

How it stays fast and quasi-static (all in protocol time, mm-t-s-N, gravity off):

* Mass scaling, as in explicit FE: every `stiffness_every` steps the tangent stiffness
  of the force model (fibers + contact) is evaluated and each bone's mass and inertia
  are raised (never lowered) until ``omega_max * dt <= omega_dt`` for that bone's free
  DOFs (semi-implicit Euler is stable up to 2).  Bones whose rotations are never free
  keep their physical inertia, so a prescribed rotation adds no spurious kinetic energy.
* Mass-proportional joint damping ``c = damping * M`` on every DOF (DART integrates
  joint damping implicitly); it removes the ringing that explicit loading excites.
* Loads new in a phase ramp linearly over `ramp_fraction` of it, then hold; prescribed
  rotations run at the protocol's rate; DART actuator types switch per phase
  (fixed = LOCKED, prescribed = VELOCITY, free = FORCE).

Forces: `anklelang.physics.forces.ForceModel` (fibers, normal contact, loads) and,
here only, friction mu*N at every active contact point against the sliding velocity,
``-mu N v_t / sqrt(|v_t|^2 + v_eps^2)``.

Energies: internal = fiber + contact strain energy from the force model; kinetic from
DART with the scaled masses (what was simulated).  The reported ratio is the maximum
of KE/IE over steps whose IE is at least `energy_floor` of the run's peak IE (before
that the ratio of two near-zero numbers says nothing).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from anklelang.model import DOF_NAMES, Load, Model, Phase, Protocol
from anklelang.physics.kinematics import axis_angle, relative_motion
from anklelang.results import RunResult, SimulationError
from backends.dart.world import DartModel, build_world

DRIVER = "dart-dynamic"


@dataclass
class DynamicOptions:
    dt: float = 2e-3  # s, protocol time
    damping: float | None = None  # 1/s, mass-proportional; None = 2*zeta*omega_dt/dt
    zeta: float = 3.0  # damping ratio of the stiffest (mass-scaled) mode when damping is None
    omega_dt: float = 0.5  # target omega_max * dt after mass scaling
    stiffness_every: int = 10  # steps between tangent-stiffness checks
    ramp_fraction: float = 0.6  # of a phase, for loads new in that phase
    friction_velocity: float = 0.05  # mm/s, regularisation of Coulomb friction
    energy_floor: float = 0.05  # IE fraction of the peak below which KE/IE is not judged
    max_energy_ratio: float = 1.0  # KE/IE above this at a sample (IE judged) = blow-up
    max_translation: float = 50.0  # mm from neutral: blow-up
    max_penetration: float = 1.0  # mm bone into bone (sample points): blow-up


def run_dynamic(model: Model, protocol: Protocol | str, friction: float | None = None,
                damping: float | None = None, dt: float | None = None, *, force_model=None,
                **opts) -> RunResult:
    """Run `protocol` on `model`; rows sampled where the static driver has its load steps.

    friction: None = each contact's Contact.friction, a number = that for every contact
    (0 = frictionless, the setting to compare with the static driver).
    force_model: a ready `ForceModel(model)` (tests inject analytic contact fields).
    Other keywords: fields of `DynamicOptions`.
    """
    proto = model.protocol(protocol) if isinstance(protocol, str) else protocol
    o = DynamicOptions(**opts)
    if dt is not None:
        o.dt = float(dt)
    if damping is not None:
        o.damping = float(damping)
    if o.damping is None:
        o.damping = 2.0 * o.zeta * o.omega_dt / o.dt
    if o.dt <= 0 or o.damping < 0:
        raise SimulationError(f"dt ({o.dt}) must be > 0 and damping ({o.damping}) >= 0", protocol=proto.name)
    if force_model is None:
        from anklelang.physics.forces import ForceModel

        force_model = ForceModel(model)
    t0 = time.perf_counter()
    run = _DynamicRun(model, proto, force_model, o, friction)
    result = run.execute()
    result.driver_seconds = time.perf_counter() - t0
    return result


class _DynamicRun:
    def __init__(self, model: Model, proto: Protocol, fm, o: DynamicOptions, friction):
        self.model, self.proto, self.fm, self.o = model, proto, fm, o
        self.names = list(fm.bones)
        self.dm: DartModel = build_world(model, proto, dt=o.dt, meshes=False)
        mu = {c.name: (c.friction if friction is None else float(friction)) for c in model.contacts}
        self.side_mu = np.array([mu.get(s.contact, 0.0) for s in fm.sides], float)
        self.R0, self.p0 = fm.neutral()
        self.ever_free_rot = {n: False for n in self.names}
        for ph in proto.phases:
            for n in self.names:
                st = ph.dofs.get(n, ("free",) * 6)
                self.ever_free_rot[n] |= any(s == "free" for s in st[3:])
        self.stiff_scale = {n: 1.0 for n in self.names}
        self.result = RunResult(protocol=proto.name, driver=DRIVER)
        self.ke, self.ie = [], []
        self.step_global = 0
        self.sample_index = 0
        self.input_deg = 0.0

    # -- state ---------------------------------------------------------------------
    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        R, p = self.R0.copy(), self.p0.copy()
        for i, n in enumerate(self.names):
            R[i], p[i] = self.dm.pose(n)
        return R, p

    # -- mass scaling and damping --------------------------------------------------------
    def _dof_masses(self, name: str) -> np.ndarray:
        b = self.dm.bodies[name]
        m = b.mass * b.mass_scale
        I = np.diag(b.inertia_origin) * b.mass_scale * b.inertia_scale
        return np.r_[np.full(3, m), I]

    def prior_mass_scaling(self) -> None:
        """Masses for the stiffest state any bone can reach: every fiber taut and every
        contact sample point engaged at the material's steepest slope (a per-DOF bound).
        Without it a bone inside a toe region or short of contact would be light, then
        meet the full stiffness within a step."""
        m = len(self.names)
        Kt, Kr = np.zeros(m), np.zeros((m, 3))
        fm = self.fm

        def add(bone_idx, r, k):
            np.add.at(Kt, bone_idx, k)
            np.add.at(Kr, bone_idx, k[:, None] * (np.einsum("ij,ij->i", r, r)[:, None] - r * r))

        if len(fm.f_k):
            add(fm.fb_o, np.einsum("nij,nj->ni", self.R0[fm.fb_o], fm.fl_o), fm.f_k)
            add(fm.fb_i, np.einsum("nij,nj->ni", self.R0[fm.fb_i], fm.fl_i), fm.f_k)
        for side in fm.sides:
            ia, ib = side.bone_a, side.bone_b
            if side.law is None:
                k = side.areas * side.bony_stiffness
            else:
                slope = np.max(np.diff(side.law.stress) / np.diff(side.law.strain))
                k = side.areas * slope / side.thickness
            x = side.local_points @ self.R0[ia].T + self.p0[ia]
            add(np.full(len(k), ia), x - self.p0[ia], k)
            add(np.full(len(k), ib), x - self.p0[ib], k)
        c = (self.o.dt / self.o.omega_dt) ** 2
        for i, n in enumerate(self.names):
            b = self.dm.bodies[n]
            ms = max(1.0, c * Kt[i] / max(b.mass, 1e-300))
            I = np.diag(b.inertia_origin)
            total_is = max(1.0, float(np.max(c * Kr[i] / np.maximum(I, 1e-300))))
            if not self.ever_free_rot[n]:
                total_is = 1.0
            self.dm.set_inertia_scaling(n, ms, total_is / ms)

    def update_mass_scaling(self, R, p) -> None:
        """Raise masses so the stiffest free mode of each bone meets omega*dt <= omega_dt."""
        H = self.fm.evaluate(R, p, tangent=True, loads=True).H
        lim = (self.o.omega_dt / self.o.dt) ** 2
        for i, n in enumerate(self.names):
            b = self.dm.bodies[n]
            free = np.array([s == "free" for s in b.states])
            if not free.any():
                continue
            K = H[6 * i:6 * i + 6, 6 * i:6 * i + 6][np.ix_(free, free)]
            M = self._dof_masses(n)[free]
            s = 1.0 / np.sqrt(M)
            lam = float(np.linalg.eigvalsh(0.5 * (K + K.T) * s[:, None] * s[None, :]).max())
            if lam > lim:
                factor = lam / lim
                self.dm.set_inertia_scaling(n, b.mass_scale * factor,
                                            b.inertia_scale if self.ever_free_rot[n] else 1.0 / (b.mass_scale * factor))
                self.set_damping(n)

    def set_damping(self, name: str) -> None:
        self.dm.set_joint_damping(name, self.o.damping * self._dof_masses(name))

    # -- forces -------------------------------------------------------------------------
    def friction_wrenches(self, R, p) -> np.ndarray:
        """(m, 6) friction force and torque about each bone origin, world."""
        W = np.zeros((len(self.names), 6))
        if not np.any(self.side_mu > 0):
            return W
        vel = np.array([np.r_[self.dm.twist(n)] for n in self.names])  # (m, 6): v, w
        for side, mu in zip(self.fm.sides, self.side_mu):
            if mu <= 0:
                continue
            x, d, g = self.fm._side_geometry(side, R, p)
            delta = side.thickness - d
            act = delta > 0.0
            if not act.any():
                continue
            ia, ib = side.bone_a, side.bone_b
            pr = side.pressure(delta[act], side.thickness[act])[0]
            N = side.areas[act] * pr
            n = g[act] @ R[ib].T
            n /= np.maximum(np.linalg.norm(n, axis=1), 1e-12)[:, None]
            xa = x[act]
            va = vel[ia, :3] + np.cross(vel[ia, 3:], xa - p[ia])
            vb = vel[ib, :3] + np.cross(vel[ib, 3:], xa - p[ib])
            vr = va - vb
            vt = vr - np.einsum("ij,ij->i", vr, n)[:, None] * n
            veps = self._friction_velocity(mu * N.sum(), ia, ib)
            F = -(mu * N / np.sqrt(np.einsum("ij,ij->i", vt, vt) + veps ** 2))[:, None] * vt
            W[ia, :3] += F.sum(0)
            W[ia, 3:] += np.cross(xa - p[ia], F).sum(0)
            W[ib, :3] -= F.sum(0)
            W[ib, 3:] -= np.cross(xa - p[ib], F).sum(0)
        return W

    def _friction_velocity(self, mu_n: float, ia: int, ib: int) -> float:
        """Regularisation speed: the option, or larger if the explicit friction 'viscosity'
        mu*N/v_eps would exceed the stable rate for the lighter bone."""
        m = min(self._dof_masses(self.names[ia])[0], self._dof_masses(self.names[ib])[0])
        return max(self.o.friction_velocity, 2.0 * mu_n * self.o.dt / max(m, 1e-300))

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
    def execute(self) -> RunResult:
        self.prior_mass_scaling()
        prev_loads: list[Load] = []
        for k, phase in enumerate(self.proto.phases):
            self.dm.apply_phase(phase)
            R, p = self.arrays()
            self.update_mass_scaling(R, p)
            for n in self.names:
                self.set_damping(n)
            self.run_phase(phase, prev_loads)
            prev_loads = list(phase.loads)
        self.finish()
        return self.result

    def run_phase(self, phase: Phase, prev_loads: list[Load]) -> None:
        o, fm = self.o, self.fm
        n_steps = max(1, int(math.ceil(phase.duration / o.dt - 1e-9)))
        n_samples = max(1, phase.steps)
        sample_at = {min(n_steps, int(round(n_steps * (j + 1) / n_samples))): j for j in range(n_samples)}
        new = np.array([not any(l == q for q in prev_loads) for l in phase.loads], bool)
        start = {n: self.dm.pose(n) for n in self.names}
        start_q = {n: self.dm.dofs(n) for n in self.names}
        rot = phase.rotation
        rot_total = 0.0 if rot is None else rot.angle
        rot_time = 0.0 if rot is None else abs(rot.angle) / rot.rate
        input_start = self.input_deg
        last_sample_step = 0
        for s in range(1, n_steps + 1):
            t_end = min(s * o.dt, phase.duration) if s < n_steps else phase.duration
            ramp = min(1.0, t_end / max(o.ramp_fraction * phase.duration, 1e-300))
            fm.set_loads(phase.loads, np.where(new, ramp, 1.0))
            # prescribed DOFs: command the velocity that lands on the target at the step's end
            theta = 0.0 if rot is None else rot_total * min(1.0, t_end / max(rot_time, 1e-300))
            for n in self.names:
                b = self.dm.bodies[n]
                if "prescribed" not in b.states:
                    continue
                target = start_q[n]
                if rot is not None and rot.bone == n:
                    target = self._rotated_dofs(n, start[n], rot, theta)
                q = self.dm.dofs(n)
                for j, d in enumerate(DOF_NAMES):
                    if b.states[j] == "prescribed":
                        b.joints[d].setCommand(0, (target[j] - q[j]) / o.dt)
            R, p = self.arrays()
            if s % o.stiffness_every == 0:
                self.update_mass_scaling(R, p)
            ev = fm.evaluate(R, p, tangent=False, loads=False)
            W = ev.Q + self.load_wrenches(R, p) + self.friction_wrenches(R, p)
            for i, n in enumerate(self.names):
                self.dm.set_wrench(n, W[i, :3], W[i, 3:])
            self.dm.world.step()
            self.step_global += 1
            ke = self.dm.kinetic_energy()
            self.ke.append(ke)
            self.ie.append(ev.E)
            self.check_divergence(phase)
            if rot is not None:
                self.input_deg = input_start + math.degrees(theta)
            if s in sample_at:
                self.check_energy(phase, ke, ev.E)
                R, p = self.arrays()
                self.sample(phase, R, p, W, s - last_sample_step, ke, ev.E)
                last_sample_step = s

    def _rotated_dofs(self, name, start_pose, rot, theta) -> np.ndarray:
        """DOFs of the bone turned by theta about the rotation axis from its phase-start pose.

        For frame='body' the axis is the bone-fixed axis that had `rot.axis` at the
        phase start; as the prescribed bone carries only this rotation the two frames
        give the same target."""
        R_s, p_s = start_pose
        Q = axis_angle(rot.axis, theta)
        P = np.asarray(rot.point, float)
        return self.dm.pose_to_dofs(name, Q @ R_s, P + Q @ (p_s - P))

    # -- checks and output ------------------------------------------------------------------
    def check_divergence(self, phase: Phase) -> None:
        bad = []
        for n in self.names:
            q = self.dm.dofs(n)
            if not np.all(np.isfinite(q)) or np.linalg.norm(q[:3]) > self.o.max_translation:
                bad.append(n)
        if bad:
            raise SimulationError(f"bones diverged (non-finite or moved > {self.o.max_translation} mm; "
                                  f"try a smaller dt or more damping)", protocol=self.proto.name,
                                  phase=phase.name, step=self.step_global, bodies=tuple(bad))

    def check_energy(self, phase: Phase, ke: float, ie: float) -> None:
        peak = max(self.ie) if self.ie else 0.0
        if ie > self.o.energy_floor * peak and peak > 0 and ke > self.o.max_energy_ratio * ie:
            moving = sorted(self.names, key=lambda n: -float(np.sum(self.dm.dof_velocities(n) ** 2)))[:2]
            raise SimulationError(f"kinetic energy {ke:.3g} N*mm exceeds {self.o.max_energy_ratio:g} of "
                                  f"internal energy {ie:.3g} N*mm: the run is not quasi-static",
                                  protocol=self.proto.name, phase=phase.name, step=self.step_global,
                                  residual=ke / ie, bodies=tuple(moving))

    def sample(self, phase, R, p, W, iterations, ke, ie) -> None:
        self.sample_index += 1
        step, x = self.sample_index, self.input_deg
        res = self.result
        for i, n in enumerate(self.names):
            yaw, pitch, roll, d = relative_motion(R[i], p[i], self.R0[i], self.p0[i])
            res.kinematics.append(dict(protocol=self.proto.name, step=step, input_deg=x, bone=n,
                                       yaw_deg=math.degrees(yaw), pitch_deg=math.degrees(pitch),
                                       roll_deg=math.degrees(roll), dx_mm=float(d[0]),
                                       dy_mm=float(d[1]), dz_mm=float(d[2])))
        for lig, (f, e) in self.fm.ligament_state(R, p).items():
            res.ligaments.append(dict(protocol=self.proto.name, step=step, input_deg=x, ligament=lig,
                                      force_N=f, elongation_mm=e))
        for c, (f, gap) in self.fm.contact_state(R, p).items():
            res.contacts.append(dict(protocol=self.proto.name, step=step, input_deg=x, contact=c,
                                     force_N=f, min_gap_mm=gap))
            if gap < -self.o.max_penetration - self._layer_thickness(c):
                raise SimulationError(f"contact {c!r}: bones interpenetrate by {-gap:.2f} mm",
                                      protocol=self.proto.name, phase=phase.name,
                                      step=self.step_global, bodies=self._contact_bones(c))
        res.loads.append(dict(protocol=self.proto.name, step=step, input_deg=x, phase=phase.name,
                              moment_Nm=self._driving_moment(phase, R, p, W),
                              residual=(ke / ie if ie > 0 else 0.0), iterations=iterations))

    def _layer_thickness(self, contact: str) -> float:
        """Combined cartilage thickness of a contact (gap below -T = bone in bone)."""
        t = [float(np.max(s.thickness)) for s in self.fm.sides if s.contact == contact]
        return max(t) if t else 0.0

    def _contact_bones(self, contact: str) -> tuple[str, ...]:
        c = next(c for c in self.model.contacts if c.name == contact)
        return (c.bone_a, c.bone_b)

    def _driving_moment(self, phase, R, p, W) -> float:
        """Moment (N*m) the rig applies about the rotation axis: minus the tissue moment."""
        rot = phase.rotation or self._last_rotation(phase)
        if rot is None:
            return 0.0
        i = self.names.index(rot.bone)
        P = np.asarray(rot.point, float)
        torque_P = W[i, 3:] + np.cross(p[i] - P, W[i, :3])
        return float(-np.dot(np.asarray(rot.axis, float), torque_P) / 1000.0)

    def _last_rotation(self, phase):
        rot = None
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
        self.result.notes.append(f"dynamic: dt {self.o.dt:g} s, {self.step_global} steps, damping "
                                 f"{self.o.damping:g}/s, max KE/IE {self.result.energy_ratio_max:.3g}"
                                 + (f", mass scaling {scales}" if scales else ""))

"""Newton on the potential energy of a ForceModel: the static driver's equilibrium solver.

One call of `StaticSolver.solve` moves the free DOFs of the bones to the minimum of the
potential energy (fibers + contact - work of the loads + the incremental friction potential
of `anklelang.physics.friction`).  Newton with the analytic Hessian of `ForceModel`, in a
local chart per bone (translation + rotation vector, world axes, re-centred every
iteration), with

* a regularised (Levenberg-Marquardt) Newton step when the tangent is not positive definite
  (slack tension-only fibers give zero stiffness at neutral),
* a trust cap on the step and a backtracking line search on the energy
  (a full step is evaluated with its tangent, a shortened one for its energy alone),
* friction normal forces lagged: taken at each accepted Newton iterate (a by-product of its
  contact pass), each line search comparing energies of one lag; where they do not settle in
  `friction_follow` iterations, held while Newton solves that fixed law (an energy) for up to
  `friction_relag` iterations, then re-taken (the bounds under-relaxed after a few lags, and
  lags that still do not settle Anderson-mixed, normals included: `friction.LagAccelerator`);
  converged when the residual and the change of the friction bounds are both small
  (`friction_tol`), at a plain lag.

Convergence: ||Q_free|| / (force scale + 1 N) <= tol, where Q_free are the
residual generalized forces of the free DOFs (torques divided by `rot_length`
so they are in N) and the force scale is the sum of the magnitudes of every
fiber, contact and load force at that pose.  The protocol (load steps, halvings,
rows) is `backends.dart.static`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from anklelang.model import DOF_NAMES
from anklelang.physics.forces import CULL_GAP, CULL_SKIN, Evaluation, ForceModel
from anklelang.physics.friction import DEFAULT_SLIP, Friction, LagAccelerator
from anklelang.physics.newton_kernels import damping_after_step, move_poses, raised_damping, sufficient_decrease
from anklelang.physics.newton_kernels import regularised_newton_step as _regularised_newton_step


# a friction solve the mixed lags leave unconverged goes on with the damped lags only this near equilibrium
# (residual <= NEAR * tol): farther out the failure stands, and the driver halves the step as before
NEAR = 1000.0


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
    # whether Newton starts a rotate phase's second step (and its refinements) at the secant of the
    # phase's first step.  That step has no prediction and carries the take-up of the bones' play, so its
    # secant overshoots: refined sensitivity sample 813 started step 2 at 2.3e5 N*mm, the fibula pushed
    # into the talus, and Newton took 30-40 iterations per solve to come back.  Off (the default), those
    # solves start at the turned pose; the branch test still compares with the secant (its verdicts, the
    # refinements and the snap-throughs are unchanged).  docs/performance.md "Session 13 (perf)"
    predict_from_first_step: bool = False
    # whether a rotate phase's second step is branch-checked against the secant of its first (off: only
    # from the third on).  The first step from rest carries the take-up of the bones' play (no prediction
    # starts it), so its secant overshoots and flags most study variants at step 2; off, 8 refined
    # sensitivity samples cost 29 % less CPU, their responses within 7e-5 deg, but 24 of the 38 protocols
    # of the shipped specs take another path (docs/performance.md, "Session 12 (helper perf)"): an A/B
    # arm (benchmarks/sensitivity_samples.py --option branch_from_first_step=False), not the default
    branch_from_first_step: bool = True
    # friction: the slip (mm) at which a sticking sample reaches the Coulomb cone, and the change of
    # the lagged friction bounds (sum |mu dN| over the last Newton step, relative to the force
    # scale) below which the normal forces count as settled
    friction_slip: float = DEFAULT_SLIP
    friction_tol: float = 1e-5
    # Newton iterations with the friction normal forces re-taken at every iterate before falling
    # back to lagging them; then iterations at one lag before they are re-taken, and in all per
    # (sub)step with friction
    friction_follow: int = 12
    friction_relag: int = 10
    friction_plain_lags: int = 4  # held lags taken as they are; the later ones are under-relaxed by half
    # ... for this many lags; the lags after them are Anderson-mixed (friction.LagAccelerator, normals
    # included: a cycle the damping does not break)
    friction_relaxed_lags: int = 4
    friction_max_iter: int = 160
    # snap-through: a substep still off the branch after the branch refinements is an instability;
    # it is followed by a damped descent (backends.dart.snap_through) moving ~snap_step mm per
    # pseudo step, so where the bones land does not depend on the load step or on roundoff
    snap_through: bool = True
    # the flight to contact (backends.dart.static): the first step of a phase that adds loads and
    # moves a free bone more than branch_abs is redone as that damped descent at
    # 1 / 2**flight_halvings of the step (optimized DF20_EV20_ER30: 5 and 20 preload steps then
    # end 0.05 deg apart; without it 5/10/20/40/80 steps ended up to 1.7 deg apart)
    load_descent: bool = True
    flight_halvings: int = 6
    snap_step: float = 0.05
    # the flight's descent moves ~flight_step mm a pseudo step (paced).  Refined ER30: 90 pseudo steps
    # at 0.05 mm, 45 at 0.1 (every end of refined/optimized within 6e-5 deg / mm of 0.05's), but at 0.1
    # the bony bowl block of tests/test_friction.py lands its flight with 8.6e5 N*mm dissipated (the
    # stiff bony samples carry the descent's proximal force, up to 4e5 N, into the friction bounds)
    flight_step: float = 0.05
    # a descent stalled after a failed basin check gives up as soon as it could not settle before
    # its last pseudo step even at this multiple of its pace (snap_through._stalled; 0: never)
    snap_stall_pace: float = 4.0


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
        r = (ev.Q.ravel() * self.scale)[free]
        return math.sqrt(float(r.dot(r))) / (ev.force_scale + 1.0)  # as np.linalg.norm sums it: bit for bit

    def solve(self, R, p, free: np.ndarray):
        """Move the DOFs `free` (flat indices into 6m) to equilibrium: (R, p, residual, iterations).

        With friction, the normal forces are first re-taken after every Newton step, at the
        accepted iterate (free: the contact pass of that evaluation leaves them behind), for up
        to `friction_follow` iterations; converged when the residual and the change of the
        friction bounds over the last step are both small (`friction_tol`).  Where that does
        not settle (a stiff bony penalty whose few samples engage and leave between iterates
        makes the normal forces jump), they are lagged instead: Newton solves that fixed law
        (an energy) until it converges or has made `friction_relag` iterations, then they are
        re-taken at its pose, until they stop changing at a converged pose.  Re-taking them
        only after a converged solve would leave a sample that engages during the step
        frictionless for the whole solve (no equilibrium where only friction can hold a bone)."""
        o = self.opts
        fr = self.friction
        if fr is None:
            return self._newton(R, p, free, o.max_iter)[:5]
        ev = self.fm.evaluate(R, p)  # frictionless, with the normal forces of this pose left behind
        fr.lag(R, p)
        ev = self.fm.with_friction(ev, R, p, fr)
        R, p, res, iters, ev, ok = self._newton(R, p, free, o.friction_follow, ev, follow=True)
        if ok:
            return R, p, res, iters, ev
        budget = o.friction_max_iter
        lags = 0
        mixer = None
        damped = o.friction_plain_lags + o.friction_relaxed_lags
        mixing = True
        while iters < budget:
            R, p, res, it, ev, _ = self._newton(R, p, free, min(o.friction_relag, budget - iters), ev)
            iters += it
            lags += 1
            before = mixer.state() if mixer is not None else None
            plain = lags <= o.friction_plain_lags or (lags > damped and mixing)
            change = fr.lag(R, p, 1.0 if plain else 0.5)
            ev = self.fm.with_friction(ev, R, p, fr)
            res = self.residual(ev, free)
            if change <= o.friction_tol * (ev.force_scale + 1.0) and res <= o.tol:
                return R, p, res, iters, ev  # at the plain lag: the Coulomb answer at these normal forces
            if lags >= damped and mixing:  # the damped lags did not settle: mix the lags from here on
                if mixer is None:
                    mixer = LagAccelerator(fr)
                else:
                    mixer.step(before)
                    ev = self.fm.with_friction(ev, R, p, fr)
            if iters >= budget and mixer is not None and mixing and res <= NEAR * o.tol:
                # the mixed lags did not settle either, near equilibrium: they can stall on a residual
                # floor where the half-damped lags contract (refined + every joint's friction 0.25,
                # DF20_EV20_ER30 at 10 deg steps: mixed ~1e-5 after the budget; damped alone 6e-7 in 17
                # lags), so go on from here with the half-damped lags alone for one more budget.  Only a
                # solve that would have failed takes this path (every converged solve is as before), and
                # only near equilibrium (NEAR): farther out (the bony bowl block, residual 1.3) the
                # continued lags let Newton carry a bone off (13 mm / 130 deg), where halving the step finds it.
                mixing = False
                budget += o.friction_max_iter
        S = self.scale[free]
        g = -(ev.Q.ravel()[free]) * S
        raise _NoConvergence(res, self._bodies_of(free, g), f"no convergence in {iters} iterations",
                             self._dof_of(free, g))

    def _newton(self, R, p, free: np.ndarray, max_iter: int, ev=None, follow: bool = False):
        """Newton on the energy at the friction state's current lag, at most `max_iter`
        iterations from (R, p) (`ev`: its evaluation at that lag, if at hand): (R, p, residual,
        iterations, evaluation, converged).  The lag is held fixed, or with `follow` re-taken
        at every accepted iterate (each line search still compares energies of one lag), and
        then converged also needs the bounds' change over the last step below `friction_tol`.
        Without friction, no convergence raises."""
        o = self.opts
        fm = self.fm
        fr = self.friction
        if ev is None or ev.H is None:
            ev = fm.evaluate(R, p, friction=fr)
        if len(free) == 0:
            return R, p, 0.0, 0, ev, True
        S = self.scale[free]
        if self.trace is None:
            compiled = self._newton_compiled(R, p, free, max_iter, ev, follow)
            if compiled is not None:
                return compiled
        block = np.ix_(free, free)
        mu = 0.0
        change = np.inf if follow else 0.0  # follow: the bounds' change over the last step (N)
        for it in range(1, max_iter + 1):
            res = self.residual(ev, free)
            if self.trace is not None:
                self.trace.append((it, res, mu, ev.E, self._bodies_of(free, ev.Q.ravel()[free] * S)))
            if res <= o.tol and change <= o.friction_tol * (ev.force_scale + 1.0):
                return R, p, res, it - 1, ev, True
            g = -(ev.Q.ravel()[free]) * S  # energy gradient in scaled coordinates
            Hs = ev.H[block] * S[:, None] * S[None, :]
            hmax = max(float(np.abs(np.diag(Hs)).max()), 1e-12)
            accepted = False
            for _attempt in range(12):
                y = _regularised_newton_step(Hs, g, mu, hmax)
                n_inf = float(np.abs(y).max())
                if n_inf > o.max_step:
                    y *= o.max_step / n_inf
                slope = float(g @ y)
                if slope >= 0:  # not a descent direction: regularise more
                    mu = raised_damping(mu, hmax)
                    continue
                alpha = 1.0
                for _ls in range(10):
                    Rt, pt = _move(R, p, free, alpha * y * S)
                    if alpha < 1.0:  # a shortened step: its energy alone (evaluated in full if kept)
                        et = None
                        Et = _trial_energy(fm, Rt, pt, fr)
                    elif follow:  # the trial's friction energy at this lag; its tangent follows the re-lag
                        et = fm.with_friction(fm.evaluate(Rt, pt), Rt, pt, fr, tangent=False)
                        Et = et.E
                    else:  # full steps are usually kept: with the tangent
                        et = fm.evaluate(Rt, pt, friction=fr)
                        Et = et.E
                    if sufficient_decrease(Et, ev.E, alpha, slope, ev.force_scale):
                        accepted = True
                        break
                    alpha *= 0.5
                if accepted:
                    break
                mu = raised_damping(mu, hmax)
            if not accepted:
                raise _NoConvergence(res, self._bodies_of(free, g), "line search failed", self._dof_of(free, g))
            R, p = Rt, pt
            mu = damping_after_step(mu, alpha, hmax)
            if follow:
                ev = et if et is not None else fm.evaluate(R, p)
                change = fr.lag(R, p)  # free: the evaluation at this pose left its normal forces
                ev = fm.with_friction(ev, R, p, fr)
            else:
                ev = et if et is not None else fm.evaluate(R, p, friction=fr)
        res = self.residual(ev, free)
        if res <= o.tol and change <= o.friction_tol * (ev.force_scale + 1.0):
            return R, p, res, max_iter, ev, True
        if fr is not None:
            return R, p, res, max_iter, ev, False
        g = -(ev.Q.ravel()[free]) * S
        raise _NoConvergence(res, self._bodies_of(free, g), f"no convergence in {max_iter} iterations",
                             self._dof_of(free, g))

    def _newton_compiled(self, R, p, free, max_iter, ev, follow):
        """`_newton`'s loop in one compiled call (anklelang.physics.newton_loop_kernel), the same
        iterates to roundoff; None where the force model has no compiled evaluation."""
        fm, fr, o = self.fm, self.friction, self.opts
        args = getattr(fm, "kernel_args", lambda: None)()
        if args is None:
            return None
        from anklelang.physics.newton_loop_kernel import newton

        fib, has_fib, packed, normal_out, loads, has_loads = args
        proximal = getattr(fm, "proximal_args", None)
        m = len(fm.bones)
        prox = proximal() if proximal is not None else _NO_PROX.get(m) or _NO_PROX.setdefault(
            m, (np.zeros((m, 6, 6)), np.zeros((m, 3, 3)), np.zeros((m, 3)), np.zeros((6 * m, 6 * m))))
        fric = fr.kernel_args() if fr is not None else _NO_FRICTION
        Q0, E0, H0, s0 = ev.base if ev.base is not None else (ev.Q, ev.E, ev.H, ev.force_scale)
        if H0 is None:  # a base kept without its tangent: the Python loop re-evaluates it
            return None
        c = (lambda a: np.ascontiguousarray(a, dtype=float))
        (status, R, p, res, it, Q, E, H, sc, Q0, E0, H0, s0, normal_here) = newton(
            c(R), c(p), np.ascontiguousarray(free, dtype=np.int64), int(max_iter), bool(follow),
            c(ev.Q), float(ev.E), c(ev.H), float(ev.force_scale), c(Q0), float(E0), c(H0), float(s0),
            self.scale, float(o.tol), float(o.friction_tol), float(o.max_step),
            fib, has_fib, packed, CULL_SKIN, CULL_GAP, normal_out, loads, has_loads, prox, proximal is not None,
            fric, fr is not None)
        if it > 0 or status == 2:  # where the contact pass last left its normal forces
            owner = getattr(fm, "fm", fm)
            owner._normal_pose = (R.copy(), p.copy()) if normal_here else None
        base = (Q0, float(E0), H0, float(s0)) if fr is not None else None
        ev = Evaluation(Q, float(E), H, float(sc), base=base)
        if status == 2:
            S = self.scale[free]
            g = -(ev.Q.ravel()[free]) * S
            raise _NoConvergence(res, self._bodies_of(free, g), "line search failed", self._dof_of(free, g))
        if status == 0:
            return R, p, float(res), int(it), ev, True
        if fr is not None:
            return R, p, float(res), int(it), ev, False
        S = self.scale[free]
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


_NO_PROX: dict[int, tuple] = {}  # per bone count: the proximal-term arguments of a plain solve
_NO_FRICTION = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                np.zeros(0), 0.05, np.zeros(0))  # friction_kernel's arguments of a frictionless solve


def _trial_energy(fm, R, p, friction) -> float:
    """A shortened line-search trial's energy: `ForceModel.energy` (no gradients read) where the
    force model has one, else its evaluation without tangent."""
    energy = getattr(fm, "energy", None)
    if energy is not None:
        return energy(R, p, friction=friction)
    return fm.evaluate(R, p, tangent=False, friction=friction).E


def _move(R, p, free, dq):
    """Apply increments dq (for the flat DOF indices `free`) in the local chart."""
    full = np.zeros(6 * len(p))
    full[free] = dq
    return move_poses(np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(p, dtype=float),
                      full.reshape(-1, 6))

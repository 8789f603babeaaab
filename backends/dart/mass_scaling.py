"""Mass scaling and damping of the dynamic driver (`backends.dart.dynamic`).

Explicit time stepping is stable only while omega * dt stays below 2 for every mode, so the
bones' masses are raised where the force model is stiff: selectively (`mass_scaling=
"selective"`, an added mass matrix K+/lim from the tangent plus a look-ahead prior of
the contact samples that could engage within a step; `backends.dart.selective_mass`),
or per DOF (`"dof"`, a-priori from the all-engaged stiffness, then from the tangent,
never lowered).  The damping (Rayleigh alpha M + beta K+) is set with the masses.

`MassScaling` is the part of the run that does this; the run (`_DynamicRun`) provides
fm, dm, o, names, R0, p0, ever_free, K_engaged, alpha, beta, friction, selective and the
state it sets up in its constructor.
"""
from __future__ import annotations

import math

import numpy as np

from anklelang.model import DOF_NAMES
from backends.dart.selective_mass import SelectiveMass


class MassScaling:
    """Masses and damping of a dynamic run, raised to keep the explicit step stable."""

    def _dof_masses(self, name: str) -> np.ndarray:
        """Diagonal of the bone's generalized mass (IR DOF order), for damping and friction."""
        return np.diag(self.dm.mass_matrix(name)).copy()

    def engaged_stiffness(self, fibers: bool = True, contacts: bool = True) -> np.ndarray:
        """(m, 6, 6) stiffness in (translation, rotation vector) of every bone with every
        fiber taut and every contact sample point engaged at the steepest slope of its
        law, directions at neutral: sum of k [u; r x u][u; r x u]^T.  A bound on what a
        bone can meet during a run (geometric terms aside)."""
        fm = self.fm
        K = np.zeros((len(self.names), 6, 6))

        def add(bone_idx, r, u, k):
            j = np.concatenate([u, np.cross(r, u)], axis=1)
            np.add.at(K, bone_idx, k[:, None, None] * j[:, :, None] * j[:, None, :])

        if len(fm.f_k) and fibers:
            xo, xi, v, L = fm.fiber_lengths(self.R0, self.p0)
            u = v / np.maximum(L, 1e-12)[:, None]
            add(fm.fb_o, xo - self.p0[fm.fb_o], u, fm.f_k)
            add(fm.fb_i, xi - self.p0[fm.fb_i], u, fm.f_k)
        for side in (fm.sides if contacts else []):
            ia, ib = side.bone_a, side.bone_b
            if side.law is None:
                k = side.areas * side.bony_stiffness
            else:
                k = side.areas * side.law.evaluate(np.array([self.o.prior_strain]))[1][0] / side.thickness
            x, _d, g = fm.side_geometry(side, self.R0, self.p0)
            n = g @ self.R0[ib].T
            n /= np.maximum(np.linalg.norm(n, axis=1), 1e-12)[:, None]
            add(np.full(len(k), ia), x - self.p0[ia], n, k)
            add(np.full(len(k), ib), x - self.p0[ib], n, k)
        return K

    def prior_mass_scaling(self) -> None:
        """Masses for the stiffest state a bone can reach (`engaged_stiffness`, scaled by
        `prior_fraction`), per DOF.

        Without it a bone inside a toe region or short of contact would stay light and
        then meet the full stiffness within a step."""
        for i, n in enumerate(self.names):
            if self.ever_free[n].any():
                self._enforce_stability(n, self.o.prior_fraction * self.K_engaged[i], self.ever_free[n],
                                        rotated=False)

    def selective_prior(self, R, p, tw, only_moved: bool = False) -> bool:
        """Update `self._prior_K` (m, 6, 6), the a-priori stiffness of the selective mass;
        True if it changed.

        Two parts, both at the cartilage slope of `prior_strain` (bony contacts: their
        backstop stiffness): every contact sample with directions at neutral, times
        `standing_prior` (a small standing share: a light bone pushed from rest must not
        cross a cartilage layer within a step), and, in full (`near_prior`), each sample
        that is engaged or could engage within the next step (gap to its layer below
        `prior_margin` plus twice the distance it moves in a step at its present speed).
        Samples far from contact add only the standing share, so the soft directions of a
        bone short of a contact stay light.  Fibers are not in it: a fiber going taut
        reaches the tangent within `stiffness_every` steps, inside the stability margin
        (omega_dt 0.5 of 2).  only_moved: re-check only the sides whose relative motion
        since their last check (plus two steps at the present speed) could bring a sample
        from outside the criterion to half the margin (cheap enough for every step)."""
        if self._standing is None:
            self._standing = self.o.standing_prior * self.engaged_stiffness(fibers=False)
            self._side_r = [float(np.max(np.linalg.norm(sd.local_points, axis=1))) for sd in self.fm.sides]
        changed = False
        for si, side in enumerate(self.fm.sides):
            ia, ib = side.bone_a, side.bone_b
            Rrel, prel = R[ib].T @ R[ia], R[ib].T @ (p[ia] - p[ib])
            old = self._near.get(si)
            if only_moved and old is not None:
                _mask, _Kb, R0, p0 = old
                ang = math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(Rrel @ R0.T) - 1.0))))
                moved = np.linalg.norm(prel - p0) + ang * self._side_r[si]
                w = np.linalg.norm(tw[ia, 3:] - tw[ib, 3:])
                speed = np.linalg.norm(tw[ia, :3] - tw[ib, :3]) + w * (self._side_r[si] + np.linalg.norm(p[ia] - p[ib]))
                if moved + 2.0 * self.o.dt * speed < 0.5 * self.o.prior_margin:
                    continue
            x, d, g = self.fm.side_geometry(side, R, p)
            va = tw[ia, :3] + np.cross(tw[ia, 3:], x - p[ia])
            vb = tw[ib, :3] + np.cross(tw[ib, 3:], x - p[ib])
            near = d - side.thickness < self.o.prior_margin + 2.0 * self.o.dt * np.linalg.norm(va - vb, axis=1)
            Kb = np.zeros((2, 6, 6))
            if near.any() and self.o.near_prior > 0:
                if side.law is None:
                    k = side.areas[near] * side.bony_stiffness
                else:
                    slope = side.law.evaluate(np.array([self.o.prior_strain]))[1][0]
                    k = side.areas[near] * slope / side.thickness[near]
                n = g[near] @ R[ib].T
                n /= np.maximum(np.linalg.norm(n, axis=1), 1e-12)[:, None]
                for t, b in enumerate((ia, ib)):
                    j = np.concatenate([n, np.cross(x[near] - p[b], n)], axis=1)
                    Kb[t] = self.o.near_prior * np.einsum("i,ij,ik->jk", k, j, j)
            if old is None or not np.array_equal(old[0], near):
                changed = True
                self._near[si] = (near, Kb, Rrel, prel)
            else:
                self._near[si] = (near, old[1], Rrel, prel)
        if changed or self._prior_K is None:
            K = self._standing.copy()
            for si, (_m, Kb, _R, _p) in self._near.items():
                K[self.fm.sides[si].bone_a] += Kb[0]
                K[self.fm.sides[si].bone_b] += Kb[1]
            self._prior_K = K
            return True
        return False

    def refresh_selective_prior(self, R, p, tw) -> None:
        """Every step: rebuild the selective mass (same tangent) if contact samples came near."""
        if self.selective_prior(R, p, tw, only_moved=True):
            self.sel = SelectiveMass.build(self.dm, self.names, self._H, self._no_visc, self.o, self.alpha,
                                           self.beta, K_prior=self._prior_K, H_damped=self._H_damped)

    def update_mass_scaling(self, R, p, tw) -> None:
        """Raise masses (never lower) so every free DOF of each bone, under the force
        model's tangent at this pose, meets omega*dt <= omega_dt."""
        fr = self.friction if self.friction.active else None
        ev = self.fm.evaluate(R, p, tangent=True, loads=True, friction=fr)  # friction: its present state
        H = ev.H
        self._stiff_built = self.friction.stiffness
        if self.selective:
            self.selective_prior(R, p, tw)
            self._H = H
            # beta K damps the tissue's stiff modes; the friction stick springs only set the mass:
            # damped as stiffness they drag every sliding contact by ~beta 2 mu N / slip x its
            # speed (refined ER30 at 10 deg/s: +1.2 N m of moment), a rate effect the static
            # answer does not have
            self._H_damped = H if self.o.friction_damping or ev.base is None else ev.base[2]
            self.sel = SelectiveMass.build(self.dm, self.names, H, self._no_visc, self.o, self.alpha,
                                           self.beta, K_prior=self._prior_K, H_damped=self._H_damped)
            return
        self.set_stiffness_damping(H)
        for i, n in enumerate(self.names):
            free = np.array([s == "free" for s in self.dm.bodies[n].states])
            K = H[6 * i:6 * i + 6, 6 * i:6 * i + 6]
            if free.any():
                self._enforce_stability(n, K, free, rotated=True)

    def _enforce_stability(self, name: str, K_tw: np.ndarray, free: np.ndarray, rotated: bool,
                           ) -> None:
        """Raise the generalized masses D_i of the free DOFs, each only as far as it needs.

        First per DOF, D_i >= K_ii / lim (lim = (omega_dt/dt)^2), so a DOF that meets no
        stiffness stays light (one scale factor for the whole bone would make the soft
        directions of a bone with one stiff direction, e.g. the fibula, needlessly slow);
        then, if the coupled problem K q = lambda M q (DART's mass matrix) still has
        lambda > lim, all by lambda / lim.  Translations are realised as per-axis masses,
        rotations as added inertia about world axes."""
        import scipy.linalg

        J = self.dm.rate_jacobian(name) if rotated else np.eye(6)
        K = (J.T @ (0.5 * (K_tw + K_tw.T)) @ J)[np.ix_(free, free)]
        lim = (self.o.omega_dt / self.o.dt) ** 2
        D0 = np.diag(self.dm.mass_matrix(name))[free]
        D = np.maximum(D0, np.maximum(np.diag(K), 0.0) / lim)
        changed = np.any(D > D0 * (1.0 + 1e-9))
        if changed:
            self._raise_dof_masses(name, free, D - D0)
        M = self.dm.mass_matrix(name)[np.ix_(free, free)]
        lam = float(scipy.linalg.eigh(K, M, eigvals_only=True).max())
        if lam > lim:
            self._raise_dof_masses(name, free, np.diag(M) * (lam / lim - 1.0))
            changed = True
        if changed:
            self.set_damping(name)

    def _raise_dof_masses(self, name: str, free: np.ndarray, increments: np.ndarray) -> None:
        full = np.zeros(6)
        full[free] = increments
        masses, I_s = self.dm.simulated_inertia(name)
        masses = {d: masses[d] + full[j] for j, d in enumerate(DOF_NAMES[:3])}
        self.dm.set_simulated_inertia(name, masses, I_s + np.diag(full[3:]))

    def set_damping(self, name: str) -> None:
        """Mass-proportional joint damping alpha*M_ii (implicit in DART); selective mode: none
        (its damping is part of the step, see SelectiveMass)."""
        self.dm.set_joint_damping(name, np.zeros(6) if self.selective else self.alpha * self._dof_masses(name))

    def set_stiffness_damping(self, H: np.ndarray) -> None:
        """beta*K damping from the tangent (its positive part): it damps the stiff relative
        motions (a bone on cartilage) without slowing the soft ones, which mass-proportional
        damping strong enough for the stiff modes would overdamp."""
        w, V = np.linalg.eigh(0.5 * (H + H.T))
        self.C_stiff = (V * (self.beta * np.maximum(w, 0.0))) @ V.T

    def damping_wrenches(self, tw) -> np.ndarray:
        return -(self.C_stiff @ tw.ravel()).reshape(-1, 6)

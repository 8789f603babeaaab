"""Selective mass scaling for the dynamic driver: added mass in the stiff modes only.

Why: explicit stepping is stable for omega * dt <= 2.  Raising whole DOF masses (the
classic per-DOF mass scaling) until the stiffest direction obeys that also makes the
soft directions of the same DOF heavy, and those then lag the quasi-static answer (the
fibula yaw behind the IOM, the calcaneus sliding on the talus).  Selective mass scaling
(explicit-FE practice, e.g. Olovsson, Simonsson & Unosson 2005) adds a mass matrix
proportional to the stiffness instead, ``A = K+ / lim`` with ``lim = (omega_dt/dt)^2``
and ``K+`` the positive part of the force model's tangent in the free joint rates: then
every mode of K q = lambda (M + A) q has lambda <= lim, while a mode of stiffness k gets
only k / lim of added mass: the soft modes keep (almost) their physical inertia.

A is a full (coupled, across bones) matrix, which DART's per-body inertia cannot hold.
It is realised exactly in DART's own step: for the free joints DART integrates
``M qdd = tau'``; giving it ``tau' = M (M + A + dt C)^-1 tau`` makes that step the one of
``(M + A) qdd = tau`` with the viscous terms C (Rayleigh ``alpha (M + A) + beta K+``, K+
without the friction stick springs unless asked) taken linearly implicit (their force
at the old rate is in tau, their rate derivative in the step matrix), so damping and
sticking friction never limit the step.  Rebuilt from the tangent every
`stiffness_every` steps and at every phase start.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from anklelang.model import DOF_NAMES


@dataclass
class SelectiveMass:
    """The step matrix of the free joints of all bones (stacked in bone order, IR DOF order)."""

    joints: list  # dartpy joints of the free DOFs, stacked order
    Jf: np.ndarray  # (6m, nf): twists of all bones = Jf @ free joint rates
    free_rows: np.ndarray  # (nf,) index into the (m, 6) flattened joint rates
    A: np.ndarray  # (nf, nf) added mass
    C: np.ndarray  # (nf, nf) Rayleigh damping alpha (M + A) + beta K+ (not friction: its force is explicit)
    T: np.ndarray  # (nf, nf) M (M + A + dt (C + C_friction))^-1
    M: np.ndarray  # (nf, nf) DART's mass matrix of the free joints
    dt: float

    @classmethod
    def build(cls, dm, names, H, viscosity, o, alpha, beta, K_prior=None, H_damped=None) -> "SelectiveMass":
        """From the tangent H (6m x 6m, twist coordinates), the friction viscosity (m, 6) and
        K_prior (m, 6, 6): per-bone stiffness every fiber and contact sample could reach,
        which is added to the tangent's positive part (a bone short
        of a contact or in a toe region must not be feather-light in the direction where the
        stiffness will arrive, or one step could carry it through the cartilage).
        H_damped: the tangent whose positive part the beta K term damps (default H)."""
        m = len(names)
        blocks, joints, rows, masses = [], [], [], []
        for i, n in enumerate(names):
            b = dm.bodies[n]
            free = np.array([s == "free" for s in b.states])
            if not free.any():
                continue
            J = np.zeros((6 * m, int(free.sum())))
            J[6 * i:6 * i + 6] = dm.rate_jacobian(n)[:, free]
            blocks.append(J)
            masses.append(dm.mass_matrix(n)[np.ix_(free, free)])
            joints += [b.joints[DOF_NAMES[j]] for j in np.flatnonzero(free)]
            rows += [6 * i + j for j in np.flatnonzero(free)]
        if not blocks:
            z = np.zeros((0, 0))
            return cls([], np.zeros((6 * m, 0)), np.zeros(0, int), z, z, z, z, o.dt)
        Jf = np.concatenate(blocks, axis=1)
        nf = Jf.shape[1]
        M = np.zeros((nf, nf))
        k = 0
        for Mb in masses:
            M[k:k + len(Mb), k:k + len(Mb)] = Mb
            k += len(Mb)
        w, V = np.linalg.eigh(0.5 * (H + H.T))
        K = Jf.T @ ((V * np.maximum(w, 0.0)) @ V.T) @ Jf
        lim = (o.omega_dt / o.dt) ** 2
        A = K / lim
        if K_prior is not None:
            P = np.zeros((6 * m, 6 * m))
            for i in range(m):
                P[6 * i:6 * i + 6, 6 * i:6 * i + 6] = K_prior[i]
            A = A + (Jf.T @ P @ Jf) / lim
        if H_damped is not None and H_damped is not H:
            w, V = np.linalg.eigh(0.5 * (H_damped + H_damped.T))
            K = Jf.T @ ((V * np.maximum(w, 0.0)) @ V.T) @ Jf
        if o.damping_model == "capped":
            C = capped_rayleigh(K, M + A, alpha, beta, o.held_omega)
        else:
            C = alpha * (M + A) + beta * K
        sm = cls(joints, Jf, np.asarray(rows, int), A, C, M, M, o.dt)
        sm.T = sm.step_matrix(viscosity)
        return sm

    def step_matrix(self, viscosity) -> np.ndarray:
        """M (M + A + dt (C + C_friction))^-1, C_friction from the viscosity (m, 6)."""
        C_fric = self.Jf.T @ (np.asarray(viscosity, float).ravel()[:, None] * self.Jf)
        return self.M @ np.linalg.inv(self.M + self.A + self.dt * (self.C + C_fric))

    def apply(self, W: np.ndarray, qd: np.ndarray, viscosity=None) -> None:
        """Set the free joints' generalized forces for the next DART step from the
        wrenches W (m, 6: force at the origin and torque, world) and the rates qd (m, 6);
        a friction viscosity (m, 6) of this pose, if any, is taken into the step."""
        if not self.joints:
            return
        if viscosity is not None and np.any(viscosity):
            self.T = self.step_matrix(viscosity)
        v = qd.ravel()[self.free_rows]
        tau = self.T @ (self.Jf.T @ W.ravel() - self.C @ v)
        for jt, f in zip(self.joints, tau):
            jt.setForce(0, float(f))

    def added_kinetic_energy(self, qd: np.ndarray) -> float:
        """1/2 v^T A v: the kinetic energy of the added mass (part of what is simulated)."""
        if not self.joints:
            return 0.0
        v = qd.ravel()[self.free_rows]
        return 0.5 * float(v @ self.A @ v)


def capped_rayleigh(K: np.ndarray, Ms: np.ndarray, alpha: float, beta: float, held: float) -> np.ndarray:
    """Rayleigh damping alpha Ms + beta K with no held mode damped beyond critical.

    In the modes of (K, Ms) (Ms = M + A) Rayleigh damping is diagonal, c_i = alpha + beta w_i^2,
    and every mode softer than about alpha / 2 is overdamped: it follows a moving equilibrium
    with a lag of c_i / w_i^2 (-> alpha / w_i^2) times its rate, where at critical damping the lag
    is 2 / w_i and nothing rings.  The quasi-static answer is the lag -> 0, so every mode the
    tissue holds (w_i >= `held`, rad/s) gets min(alpha + beta w_i^2, 2 w_i).  Modes softer than
    that are a bone in flight (nothing holds it yet: a load or its weight carries it to contact)
    or slower than a protocol's phase: they keep alpha, the terminal speed that keeps the flight
    quasi-static (with the critical rate of a near-zero mode, the synthetic ankle's preload flight
    reached KE/IE 65 %).  (Refined EV11_ER21: bones held by their weights and slack fibers have
    w of 1-10 rad/s, Rayleigh lags of seconds at alpha = 25/s; docs/validation.md "Issue 15,
    session 9".)"""
    import scipy.linalg

    lam, Phi = scipy.linalg.eigh(0.5 * (K + K.T), 0.5 * (Ms + Ms.T))
    lam = np.maximum(lam, 0.0)
    w = np.sqrt(lam)
    c = np.where(w >= held, np.minimum(alpha + beta * lam, 2.0 * w), alpha + beta * lam)
    B = Ms @ Phi
    return (B * c) @ B.T

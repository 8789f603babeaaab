"""How firmly the tissue locates a bone at a state: is a static/dynamic difference a real one?

Why: with friction, a bone that the ligaments and cartilage barely load (slack toe regions, no
preload) can be held anywhere along a flat valley of the energy.  Where it sits is then set by
friction and by forces far below any the spec describes (a driver's inertia and damping, the
bone's own weight, which the model leaves out), and two correct drivers may leave it apart.
`bone_valley` measures that at one state: the bone's net tissue force (fibers, normal
contact, loads; friction is what holds the rest), and the frictionless relaxation of that bone
alone with every other bone held: how far it moves and how much energy that releases.  A bone
that moves far for next to no energy is not located by the mechanics to better than that
distance (docs/validation.md, "Static vs dynamic": EV11_ER21's navicular).

With `gravity` in the spec (Model.gravity) the weight is part of the loads: it tilts the valley,
and a bone still warned about is one friction holds up the slope, away from where its weight and
the tissue alone would put it (the frictionless relaxation, weight included, moves it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends.dart.snap_through import pose_increment
from backends.dart.static_solver import StaticOptions, StaticSolver, _NoConvergence


@dataclass
class Valley:
    """A bone's valley at a state (see the module docstring)."""

    bone: str
    force: float  # N: |net tissue force| on the bone at the state
    torque: float  # N*mm: |net tissue torque| about its origin
    moved_deg: float  # largest rotation-vector component of the relaxation (deg)
    moved_mm: float  # largest translation component of the relaxation (mm)
    released: float  # N*mm: energy the relaxation releases (>= 0)
    R: np.ndarray  # poses of all bones after the relaxation (m, 3, 3)
    p: np.ndarray  # (m, 3)


GRAVITY = 9810.0  # mm/s^2: a bone's weight (N) is its mass (t) times this (the scale of the test without gravity)
ROT_LENGTH = 30.0  # mm: torques compared with forces at this lever (the static solver's rot_length)


def bone_valley(fm, R, p, bone: str, tol: float = 1e-10, free=None) -> Valley:
    """Relax `bone` alone, frictionless, from the poses (R, p), the loads set on `fm` as at
    that state; every other bone (and the bone's DOFs not in `free`, flat indices; default all
    six) stays where it is."""
    i = fm.index[bone]
    R = np.ascontiguousarray(R, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    ev = fm.evaluate(R, p, tangent=False)
    free = np.arange(6 * i, 6 * i + 6) if free is None else np.asarray(free, int)
    R2, p2, _res, _it, ev2 = StaticSolver(fm, StaticOptions(tol=tol, max_iter=300)).solve(R, p, free)
    d = pose_increment(R, p, R2, p2)[i]
    return Valley(bone, float(np.linalg.norm(ev.Q[i, :3])), float(np.linalg.norm(ev.Q[i, 3:])),
                  float(np.rad2deg(np.abs(d[3:]).max())), float(np.abs(d[:3]).max()),
                  max(0.0, float(ev.E - ev2.E)), R2, p2)


def weight_push(fm, model, R, p, bone: str, free) -> tuple[float, float]:
    """How far the bone's own weight would move it from (R, p) without friction: (deg, mm), the
    larger of the frictionless relaxations with its weight at its centre of mass along +u and -u,
    u the direction its tangent there is softest to (a force at the centre of mass; rotations
    measured at ROT_LENGTH); inf when it then finds no equilibrium.  The model leaves the weight
    out, so a bone that it moves further than the drivers' agreement is not located by the modelled
    mechanics to better than that."""
    i = fm.index[bone]
    b = next(x for x in model.bones if x.name == bone)
    weight = float(b.mass) * GRAVITY
    mine = np.asarray(free, int)
    loc = mine % 6
    H = fm.evaluate(R, p).H[np.ix_(mine, mine)]
    S = np.where(loc < 3, 1.0, 1.0 / ROT_LENGTH)  # scaled: rotations as mm at ROT_LENGTH
    c = R[i] @ (fm.R0[i].T @ (np.asarray(b.com, float) - fm.p0[i]))  # the centre of mass now
    G = np.vstack([np.eye(3), np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])])[loc]
    Hs = H * S[:, None] * S[None, :]
    A = np.linalg.pinv(Hs + 1e-9 * max(float(np.abs(np.diag(Hs)).max()), 1e-12) * np.eye(len(mine)))
    Y = A @ (S[:, None] * G)  # scaled response to a unit force at the centre of mass
    w, V = np.linalg.eigh(Y.T @ Y)
    u = V[:, int(np.argmax(w))]
    saved = (fm.load_bone, fm.load_F, fm.load_local)
    worst_deg = worst_mm = 0.0
    try:
        for sign in (1.0, -1.0):
            local = fm.R0[i].T @ (np.asarray(b.com, float) - fm.p0[i])
            fm.load_bone = np.r_[saved[0], i].astype(int)
            fm.load_F = np.vstack([saved[1], sign * weight * u])
            fm.load_local = np.vstack([saved[2], local])
            try:
                v = bone_valley(fm, R, p, bone, free=mine)
            except _NoConvergence:
                return float("inf"), float("inf")
            worst_deg, worst_mm = max(worst_deg, v.moved_deg), max(worst_mm, v.moved_mm)
    finally:
        fm.load_bone, fm.load_F, fm.load_local = saved
    return worst_deg, worst_mm


def flat_valley_notes(model, fm, R, p, free, driver: str, *, deg: float = 0.5, mm: float = 0.2) -> list[str]:
    """Warnings naming the free bones that the mechanics does not locate at this end state.

    A bone qualifies when its net tissue force (fibers, normal contact, loads; friction holds
    the rest) is below its own weight, which the model leaves out, in force and in torque at
    `ROT_LENGTH`, and either relaxing it alone without friction (`bone_valley`: how far it sits
    from the bottom of its valley) or its weight along its softest direction (`weight_push`: how
    flat the valley is) moves it more than `deg` / `mm` (the drivers' agreement target): then
    where it ends is set by friction and by the driver's path (inertia, damping, step), to no
    better than that distance, and another driver may leave it elsewhere on the valley.  Forces
    and relaxations along the bone's free DOFs (`free`, flat indices) only: fixed and prescribed
    ones carry reactions.  Cheap for located bones: one evaluation, and relaxations only for
    bones under their weight."""
    free = np.asarray(free, int)
    if len(free) == 0:
        return []
    R = np.ascontiguousarray(R, dtype=float)
    p = np.ascontiguousarray(p, dtype=float)
    Q = fm.evaluate(R, p, tangent=False).Q
    by_name = {b.name: b for b in model.bones}
    weighed = model.gravity is not None  # the weight is in the loads: no hypothetical one to push with
    notes = []
    for i in sorted({int(k) // 6 for k in free}):
        name = fm.bones[i]
        weight = float(by_name[name].mass) * GRAVITY
        mine = free[free // 6 == i]
        loc = mine % 6
        force = float(np.linalg.norm(Q[i, loc[loc < 3]]))
        torque = float(np.linalg.norm(Q[i, loc[loc >= 3]]))
        if force >= weight or torque >= weight * ROT_LENGTH:
            continue
        try:
            v = bone_valley(fm, R, p, name, free=mine)
            w_deg, w_mm = (0.0, 0.0) if weighed else weight_push(fm, model, v.R, v.p, name, mine)
        except _NoConvergence:
            v, w_deg, w_mm = None, float("inf"), float("inf")
        off = v is not None and (v.moved_deg > deg or v.moved_mm > mm)
        if not off and w_deg <= deg and w_mm <= mm:
            continue
        held = (f"the tissue and its weight leave {force:.3g} N / {torque:.3g} N*mm net for friction to hold, "
                f"below its weight ({weight:.3g} N, in the model)") if weighed else (
            f"the tissue holds it with {force:.3g} N / {torque:.3g} N*mm net, below its weight ({weight:.3g} N, "
            "which the model leaves out)")
        if v is None:
            how = "it finds no frictionless equilibrium on its own"
        else:
            how = (f"relaxed alone without friction it moves {v.moved_deg:.2f} deg / {v.moved_mm:.2f} mm (for "
                   f"{v.released:.2g} N*mm)" + ("" if weighed else ", and its own weight along its softest direction "
                   "would move it " + ("off any equilibrium" if not np.isfinite(w_mm) else
                                       f"{w_deg:.2f} deg / {w_mm:.2f} mm")))
        notes.append(f"warning: bone {name!r} ends in a flat valley ({driver} run): {held}; {how}.  Its end "
                     "pose is set by friction and by this driver's path (inertia, damping, step), not located by "
                     "the mechanics to better than that: another driver may leave it elsewhere along the valley "
                     + ("(a preload or a taut restraint would locate it)" if weighed else
                        "(a preload, a taut restraint or the rig's `gravity` (model block) would locate it)"))
    return notes

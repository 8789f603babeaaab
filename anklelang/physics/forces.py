"""All the forces of a model at a set of bone poses: fibers, contact and applied loads.

Build, then evaluate.  The pose-independent contact geometry (sample sets, distance
fields, the compiled kernel's packed arrays) is built by
`anklelang.physics.contact_geometry` and kept in one cache keyed on its content;
`ForceModel` adds the fibers' body-fixed arrays and the loads, and evaluates poses
with the compiled kernels (or the numpy reference of `forces_reference`, `kernels=False`).

Its public API, what the drivers, the diagnosis and the benchmarks use:
`evaluate` (generalized forces, energy, analytic Hessian; `friction=` a
`anklelang.physics.friction.Friction` state), `with_friction`, `normal_forces`,
`set_loads` / `load_forces`, `set_stiffness_scale`, the read-outs `fiber_lengths`,
`ligament_state`, `contact_state`, the contact queries
`side_candidates` / `side_geometry` / `sdf`, and `neutral`, `bones`, `index`,
`sides`, `R0`, `p0`.  Everything with a leading underscore is internal.

Poses: ``R`` (m, 3, 3) orientations of the bones' anatomical frames and ``p``
(m, 3) positions of their origins, world, in ``ForceModel.bones`` order.  The
neutral pose is (Bone.frame.R, Bone.frame.origin).

Generalized coordinates (the local chart used by Newton, per bone, IR DOF order):
small translation t of the origin and rotation vector w (world axes, through the
origin), pose -> (exp([w]) R, p + t).  Generalized force = -dE/d(t, w) = the
resultant force (world) and the torque about the bone origin (world); the
stiffness is the Hessian d2E/d(t, w)2 at (t, w) = 0, symmetric.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from anklelang.model import Load, Model
from anklelang.physics import forces_reference as reference
from anklelang.physics.cartilage import ContactSide, distance_hessian
from anklelang.physics.contact_geometry import (CONTACT_RESOLUTION, DEFAULT_SDF_SPACING, contact_geometry,
                                               is_grid_field, pack_sides)
from anklelang.physics.fiber import fiber_force

CULL_SKIN = 0.5  # mm: relative motion allowed before a side's candidate list is rebuilt
CULL_GAP = float(np.sqrt(3.0) * CULL_SKIN)  # mm: recorded gaps up to this are candidates (field sqrt(3)-Lipschitz)


@dataclass
class Evaluation:
    """Forces of one pose.  Q (m, 6) generalized forces, E energy (N*mm), H (6m, 6m) or None."""

    Q: np.ndarray
    E: float
    H: np.ndarray | None
    force_scale: float  # sum of |force| of every fiber, contact point and load (N): residual scale
    base: tuple | None = None  # (Q, E, H, scale) without friction, when friction was added (re-lagging)


class ForceModel:
    """Body-fixed fiber, contact and load data of a Model, evaluated at poses.

    `sdf_factory(bone, body_from_mesh, region=(lo, hi), margin=m)` builds bone B's
    signed-distance field in its body frame (body_from_mesh: 4x4, mesh coords ->
    body frame; region: the box the samples can reach); by default
    `anklelang.geometry.sdf.SignedDistanceGrid.build` on the transformed mesh.
    Its `query(points) -> (d, grad)` must return the exact gradient of d (the
    force is area * p * grad d, consistent with the energy), not a normalised one.
    """

    def __init__(self, model: Model, *, sdf_factory=None, sdf_spacing: float = DEFAULT_SDF_SPACING,
                 contacts: bool = True, contact_resolution: float | None = CONTACT_RESOLUTION,
                 kernels: bool = True):
        self.model = model
        self.kernels = kernels  # compiled kernels (anklelang.physics.*_kernels); False: numpy reference
        self.contact_resolution = contact_resolution
        self.bones = [b.name for b in model.bones]
        self.index = {n: i for i, n in enumerate(self.bones)}
        self.R0 = np.array([b.frame.R for b in model.bones]).reshape(-1, 3, 3)
        self.p0 = np.array([b.frame.origin for b in model.bones], float).reshape(-1, 3)
        self._build_fibers()
        geo = contact_geometry(model, sdf_factory=sdf_factory, sdf_spacing=sdf_spacing,
                               contact_resolution=contact_resolution) if contacts else None
        self.sides: list[ContactSide] = list(geo.sides) if geo else []
        self._sdfs: dict[str, object] = dict(geo.fields) if geo else {}
        self._packed_static = geo.packed if geo else None
        self._geometry_key = tuple(map(id, self.sides))
        self._cull: dict[int, tuple] = {}  # id(side) -> (R_rel, p_rel, candidate indices)
        self.contact_names = [c.name for c in model.contacts] if contacts else []
        self.weights = model.weights()  # the bones' weights (Model.gravity): dead loads in every evaluation
        self.set_loads([])

    # -- construction --------------------------------------------------------------
    def _local(self, bone_idx: np.ndarray, x_world: np.ndarray) -> np.ndarray:
        """Body-frame coordinates of world points (neutral pose) on the given bones."""
        return np.einsum("nji,nj->ni", self.R0[bone_idx], x_world - self.p0[bone_idx])

    def _build_fibers(self) -> None:
        owners, bo, bi, xo, xi, L0, toe, k = [], [], [], [], [], [], [], []
        for owner, fs in self.model.fiber_sets():
            o, ins, rest = fs.arrays()
            n = len(rest)
            owners += [owner] * n
            bo += [self.index[fs.origin_bone]] * n
            bi += [self.index[fs.insertion_bone]] * n
            xo.append(o), xi.append(ins), L0.append(rest)
            toe.append(np.full(n, fs.toe)), k.append(np.full(n, fs.stiffness))
        self.fiber_owner = np.array(owners, dtype=object)
        self.owner_names = list(dict.fromkeys(owners))
        self.fiber_owner_idx = np.array([self.owner_names.index(o) for o in owners], int)
        self.fb_o = np.array(bo, int)
        self.fb_i = np.array(bi, int)
        cat = (lambda a: np.concatenate(a) if a else np.zeros((0, 3)))
        self.fl_o = self._local(self.fb_o, cat(xo)) if bo else np.zeros((0, 3))
        self.fl_i = self._local(self.fb_i, cat(xi)) if bi else np.zeros((0, 3))
        self.f_L0 = np.concatenate(L0) if L0 else np.zeros(0)
        self.f_toe = np.concatenate(toe) if toe else np.zeros(0)
        self.f_k = np.concatenate(k) if k else np.zeros(0)
        # sort by bone pair so the Hessian blocks of active fibers reduce per pair
        m = len(self.bones)
        pair = self.fb_o * m + self.fb_i
        order = np.argsort(pair, kind="stable")
        self._fiber_order = order
        for name in ("fb_o", "fb_i", "fl_o", "fl_i", "f_L0", "f_toe", "f_k", "fiber_owner_idx"):
            setattr(self, name, getattr(self, name)[order])
        self.fiber_owner = self.fiber_owner[order]
        self.f_pair = pair[order]
        self._f_k_ref = self.f_k  # stiffness at the reference rate; f_k = _f_k_ref * stiffness_scale
        self.stiffness_scale = 1.0

    def set_stiffness_scale(self, factor: float) -> None:
        """Scale every fiber stiffness (ligaments and IOM) by `factor` for the next evaluations.

        The drivers set a protocol's rate-dependence factor (Model.stiffness_factor) at the start
        of its run and reset it to 1 at the end, so a ForceModel shared between protocols never
        keeps one protocol's factor.  1 restores the model's own stiffness exactly.
        """
        factor = float(factor)
        if not np.isfinite(factor) or factor <= 0:
            raise ValueError(f"fiber stiffness scale must be finite and > 0, got {factor}")
        self.stiffness_scale = factor
        self.f_k = self._f_k_ref if factor == 1.0 else self._f_k_ref * factor

    def sdf(self, bone: str):
        """Bone's signed-distance field in its body frame (built by anklelang.physics.contact_geometry)."""
        return self._sdfs[bone]

    # -- loads -----------------------------------------------------------------------
    def set_loads(self, loads: list[Load], factors=None) -> None:
        """Dead loads (world direction) for the next evaluations; factors scale each (ramps).

        The bones' weights (`weights`, from Model.gravity) follow them, unscaled: gravity is on
        from the start of a run, whatever a phase ramps (a constant force at each centre of mass,
        world direction: its energy, forces and rotation stiffness are the dead loads' own)."""
        factors = np.ones(len(loads)) if factors is None else np.asarray(factors, float)
        if self.weights:
            loads = list(loads) + self.weights
            factors = np.r_[factors, np.ones(len(self.weights))]
        self.load_bone = np.array([self.index[l.bone] for l in loads], int)
        self.load_F = np.array([f * l.force * np.asarray(l.direction, float) for l, f in zip(loads, factors)],
                               float).reshape(-1, 3)
        pts = np.array([l.point if l.point is not None else self.p0[self.index[l.bone]] for l in loads],
                       float).reshape(-1, 3)
        self.load_local = self._local(self.load_bone, pts) if len(loads) else np.zeros((0, 3))

    # -- evaluation --------------------------------------------------------------------
    def neutral(self) -> tuple[np.ndarray, np.ndarray]:
        return self.R0.copy(), self.p0.copy()

    def fiber_lengths(self, R, p) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(world origin points, world insertion points, vector o->i, length) per fiber."""
        xo = np.einsum("nij,nj->ni", R[self.fb_o], self.fl_o) + p[self.fb_o]
        xi = np.einsum("nij,nj->ni", R[self.fb_i], self.fl_i) + p[self.fb_i]
        v = xi - xo
        return xo, xi, v, np.sqrt(np.einsum("ij,ij->i", v, v))

    def evaluate(self, R, p, tangent: bool = True, loads: bool = True, friction=None) -> Evaluation:
        """Generalized forces, potential energy and (if `tangent`) the analytic Hessian.

        `friction`: a `anklelang.physics.friction.Friction` state of the run (None: frictionless);
        its incremental energy, forces and tangent are added.
        """
        R = np.ascontiguousarray(R, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        m = len(self.bones)
        Q = np.zeros((m, 6))
        H = np.zeros((6 * m, 6 * m)) if tangent else None
        E, scale = self._fibers_kernel(R, p, Q, H) if self.kernels else reference.fibers_numpy(self, R, p, Q, H)
        packed = self._packed_sides() if self.kernels else None
        if packed is not None:
            from anklelang.physics.contact_kernels import all_contacts

            e, s = all_contacts(*packed, CULL_SKIN, CULL_GAP, R, p, Q,
                                H if H is not None else _NO_H, H is not None, self._normal_out, False)
            self._normal_pose = (R.copy(), p.copy())
            E += e
            scale += s
        else:
            for side in self.sides:
                if self.kernels and is_grid_field(side.sdf):
                    e, s = self._side_kernel(side, R, p, Q, H)
                else:
                    e, s = reference.side_numpy(self, side, R, p, Q, H)
                E += e
                scale += s
        if loads and len(self.load_F):
            e, s = self._loads(R, p, Q, H)
            E += e
            scale += s
        ev = Evaluation(Q, float(E), H, float(scale))
        return self.with_friction(ev, R, p, friction) if friction is not None else ev

    def energy(self, R, p, friction=None) -> float:
        """evaluate(R, p, friction=friction).E alone, bit for bit, without forces or tangent: what
        a line-search trial needs (the contact pass reads field values only, no gradients)."""
        packed = self._packed_sides() if self.kernels else None
        if packed is None:
            return self.evaluate(R, p, tangent=False, friction=friction).E
        from anklelang.physics.contact_kernels import all_contacts

        R = np.ascontiguousarray(R, dtype=float)
        p = np.ascontiguousarray(p, dtype=float)
        Q = np.zeros((len(self.bones), 6))
        E, _s = self._fibers_kernel(R, p, Q, None)
        e, _s = all_contacts(*packed, CULL_SKIN, CULL_GAP, R, p, Q, _NO_H, False,
                             self._normal_out, True)
        self._normal_pose = None  # normal_out holds no normal forces now
        E += e
        if len(self.load_F):
            E += self._loads(R, p, Q, None)[0]
        E = float(E)
        if friction is not None:
            E += friction.add(R, p, Q, None)[0]
        return E

    def normal_forces(self, R, p):
        """(n, 5): per contact sample (sides in order) area * pressure, grad d in B's frame, overlap
        (0 where not in contact) at this pose, or None if only the numpy path can say.

        Free when the last evaluation was at this pose (the contact kernel leaves them behind)."""
        packed = self._packed_sides() if self.kernels else None
        if packed is None:
            return None
        pose = self._normal_pose
        if pose is None or not ((pose[0] == R).all() and (pose[1] == p).all()):  # same shapes: array_equal
            self.evaluate(R, p, tangent=False, loads=False)
        return self._normal_out

    def with_friction(self, ev: Evaluation, R, p, friction, tangent: bool = True) -> Evaluation:
        """`ev` (this pose's evaluation) with the friction of `friction`'s current lag added; the
        frictionless part is kept, so re-lagging only re-adds the friction term.  `tangent`
        False: no tangent (H None; the frictionless one stays in `base`), e.g. a line-search
        trial whose friction is re-taken at a new lag if it is accepted."""
        Q0, E0, H0, s0 = ev.base if ev.base is not None else (ev.Q, ev.E, ev.H, ev.force_scale)
        Q = Q0.copy()
        H = H0.copy() if H0 is not None and tangent else None
        e, s = friction.add(np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(p, dtype=float), Q, H)
        return Evaluation(Q, E0 + e, H, s0 + s, base=(Q0, E0, H0, s0))

    def kernel_args(self):
        """The arrays `anklelang.physics.newton_loop_kernel.newton` evaluates this model from
        (fibers, has fibers, packed sides with their Verlet lists, per-point normal-force output,
        loads, has loads), or None where only the Python evaluation can (no packed grid fields,
        the numpy reference).  Current: loads and the stiffness scale as set now."""
        packed = self._packed_sides() if self.kernels else None
        if packed is None:
            return None
        fib = (self.fb_o, self.fb_i, self.fl_o, self.fl_i, self.f_L0, self.f_toe, self.f_k)
        loads = (self.load_bone, np.ascontiguousarray(self.load_local, dtype=float),
                 np.ascontiguousarray(self.load_F, dtype=float))
        return fib, len(self.f_L0) > 0, packed, self._normal_out, loads, len(self.load_F) > 0

    def _packed_sides(self):
        """kernels.all_contacts' arguments: the packed side arrays plus this model's Verlet lists
        (separate from `_cull`, same rule); None when a side's field is not a grid.  The geometry's
        packing is used while `sides` is the geometry's own; a changed list is packed anew."""
        key = tuple(map(id, self.sides))
        if getattr(self, "_packed_key", None) == key:
            return self._packed
        self._packed_key, self._packed = key, None
        static = self._packed_static if key == self._geometry_key else (
            pack_sides(self.sides) if self.sides and all(is_grid_field(s.sdf) for s in self.sides) else None)
        if static is None:
            return None
        n, k = len(static[1]), len(self.sides)
        self._packed = static + (np.zeros(n, np.int64), np.full(k, -1, np.int64), np.zeros((k, 3, 3)),
                                 np.zeros((k, 3)), np.zeros(n))
        self._normal_out = np.zeros((n, 5))  # per point (a p, grad d, overlap) of the last packed evaluation
        self._normal_pose = None
        # contact_state's own Verlet lists (the read-outs' history stays apart from the solver's)
        self._readout = static + (np.zeros(n, np.int64), np.full(k, -1, np.int64), np.zeros((k, 3, 3)),
                                  np.zeros((k, 3)), np.zeros(n))
        return self._packed

    def _fibers_kernel(self, R, p, Q, H):
        from anklelang.physics.fiber_kernels import fibers

        if len(self.f_L0) == 0:
            return 0.0, 0.0
        E, s = fibers(R, p, self.fb_o, self.fb_i,
                              self.fl_o, self.fl_i, self.f_L0, self.f_toe, self.f_k, Q,
                              H if H is not None else _NO_H, H is not None)
        return float(E), float(s)

    def _side_kernel(self, side: ContactSide, R, p, Q, H):
        """`_side` through the compiled kernel (same candidates, forces, energy and tangent)."""
        from anklelang.physics import contact_kernels as kernels

        f = side.sdf
        e, st, segE = side.law_knots
        cache = self._cull.get(id(side))
        Hk = H if H is not None else _NO_H
        if cache is not None:  # the common case: the candidate list is still valid, one compiled call
            E, s, ok = kernels.contact_side_culled(
                side.local_points, cache[2], side.areas, side.thickness, R, p, side.bone_a, side.bone_b,
                cache[0], cache[1], side.box_corners, CULL_SKIN, f.values, f.lo, f.h, f.margin,
                side.law is None, e, st, segE, float(side.bony_stiffness), Q, Hk, H is not None)
            if ok:
                return float(E), float(s)
        idx, Rrel, prel = self._candidate_indices(side, R, p)
        if len(idx) == 0:
            return 0.0, 0.0
        E, s = kernels.contact_side(side.local_points, idx, side.areas, side.thickness, Rrel, prel,
                                    np.ascontiguousarray(R[side.bone_b]), side.bone_a, side.bone_b,
                                    f.values, f.lo, f.h, f.margin, side.law is None, e, st, segE,
                                    float(side.bony_stiffness), Q, H if H is not None else _NO_H,
                                    H is not None, _NO_OUT, False)
        return float(E), float(s)

    def _side_force_gap(self, side: ContactSide, R, p):
        """contact_state's (force on A, world; min gap) of one side through the kernel."""
        from anklelang.physics import contact_kernels as kernels

        idx, Rrel, prel = self._candidate_indices(side, R, p)
        if len(idx) == 0:  # nothing near: the exact minimum needs every point
            idx = np.arange(len(side.areas))
        f = side.sdf
        e, st, segE = side.law_knots
        Fb, gap = kernels.side_force_gap(side.local_points, idx, side.areas, side.thickness, Rrel, prel,
                                         f.values, f.lo, f.h, f.margin, side.law is None, e, st, segE,
                                         float(side.bony_stiffness))
        return R[side.bone_b] @ Fb, float(gap)

    def side_geometry(self, side: ContactSide, R, p):
        ia, ib = side.bone_a, side.bone_b
        x = side.local_points @ R[ia].T + p[ia]
        q = (x - p[ib]) @ R[ib]
        d, g = side.sdf.query(q)
        return x, np.asarray(d, float), np.asarray(g, float)

    def side_candidates(self, side: ContactSide, R, p):
        """(indices, world points, d, grad) of the points of a side that may be in contact.

        Used by the dynamic driver too; see `_side_candidates_full` for the rules.
        """
        return self._side_candidates_full(side, R, p)[:4]

    def _candidate_indices(self, side: ContactSide, R, p):
        """(candidate indices, R_rel, p_rel: A's pose in B's frame) with Verlet culling (see below)."""
        ia, ib = side.bone_a, side.bone_b
        Rrel = np.ascontiguousarray(R[ib].T @ R[ia])
        prel = np.ascontiguousarray(R[ib].T @ (p[ia] - p[ib]))
        cache = self._cull.get(id(side))
        fast = self.kernels and is_grid_field(side.sdf)
        if cache is not None:
            c = side.box_corners
            if fast:
                from anklelang.physics.field_kernels import corner_motion

                moved = corner_motion(c, Rrel - cache[0], prel - cache[1])
            else:
                moved = float(np.max(np.linalg.norm(c @ (Rrel - cache[0]).T + (prel - cache[1]), axis=1)))
            if moved > CULL_SKIN:
                cache = None
        if cache is None:
            if fast:
                from anklelang.physics.field_kernels import side_gaps

                f = side.sdf
                gap = side_gaps(side.local_points, Rrel, prel, side.thickness, f.values, f.lo, f.h, f.margin)
            else:
                _x, d, _g = self.side_geometry(side, R, p)
                gap = d - side.thickness
            idx = np.nonzero(gap <= CULL_GAP)[0]
            self._cull[id(side)] = (Rrel, prel, idx)
        else:
            idx = cache[2]
        return idx, Rrel, prel

    def _side_candidates_full(self, side: ContactSide, R, p, hessian: bool = False):
        """(indices, world points, d, grad, body-frame Hessian of d or None) of the candidates.

        Verlet-list culling: a full query records every point's gap d - T and the
        relative pose of A in B; while A has moved less than SKIN relative to B
        (bounded at the corners of the points' box, exact for a rigid motion),
        only points whose recorded gap was below sqrt(3) * SKIN (the trilinear
        field is at most sqrt(3)-Lipschitz) are queried.  The others cannot be
        in contact, so energy and forces are unchanged by the culling.
        """
        ib = side.bone_b
        idx, Rrel, prel = self._candidate_indices(side, R, p)
        q = side.local_points[idx] @ Rrel.T + prel
        if hasattr(side.sdf, "evaluate"):
            read = side.sdf.evaluate if self.kernels else getattr(side.sdf, "evaluate_numpy", side.sdf.evaluate)
            d, g, Hl = read(q, hessian=hessian)
        else:
            d, g = side.sdf.query(q)
            Hl = distance_hessian(side.sdf, q) if hessian else None
        return idx, q @ R[ib].T + p[ib], np.asarray(d, float), np.asarray(g, float), Hl

    def load_forces(self, R, p) -> np.ndarray:
        """(m, 6) generalized forces of the dead loads alone at this pose (world, about each origin)."""
        Q = np.zeros((len(self.bones), 6))
        if len(self.load_F):
            self._loads(np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(p, dtype=float), Q, None)
        return Q

    def _loads(self, R, p, Q, H):
        if self.kernels:
            from anklelang.physics.fiber_kernels import dead_loads

            E, s = dead_loads(np.ascontiguousarray(R, dtype=float), np.ascontiguousarray(p, dtype=float),
                              self.load_bone, self.load_local, self.load_F, Q,
                              H if H is not None else _NO_H, H is not None)
            return float(E), float(s)
        return reference.loads_numpy(self, R, p, Q, H)

    # -- read-outs ---------------------------------------------------------------------
    def ligament_state(self, R, p) -> dict[str, tuple[float, float]]:
        """Per ligament/IOM: (total fiber force N, mean fiber elongation L - L0 mm)."""
        if len(self.f_L0) == 0:
            return {}
        _, _, _, L = self.fiber_lengths(R, p)
        f = fiber_force(L, self.f_L0, self.f_toe, self.f_k)
        n = len(self.owner_names)
        tot = np.bincount(self.fiber_owner_idx, weights=f, minlength=n)
        elong = np.bincount(self.fiber_owner_idx, weights=L - self.f_L0, minlength=n)
        cnt = np.bincount(self.fiber_owner_idx, minlength=n)
        return {o: (float(tot[j]), float(elong[j] / max(cnt[j], 1))) for j, o in enumerate(self.owner_names)}

    def _contact_groups(self) -> list[tuple[str, list[tuple[int, float]]]]:
        """Per contact name: its sides (index into `sides`, +1 if the side's A is the contact's
        bone_a, else -1), made once per list of sides."""
        key = tuple(map(id, self.sides))
        if getattr(self, "_groups_key", None) != key:
            groups = []
            for name in self.contact_names:
                first = self.model.contacts[self.contact_names.index(name)].bone_a
                groups.append((name, [(si, 1.0 if self.bones[side.bone_a] == first else -1.0)
                                      for si, side in enumerate(self.sides) if side.contact == name]))
            self._groups_key, self._groups = key, groups
        return self._groups

    def _forces_gaps_left(self, R, p):
        """(force on A, world; min gap; sides still to read) per side from the per-point normal
        forces and overlaps the last evaluation left behind, if it was at this pose: a side in
        contact there has its force (the same value and gradient reads as the read-out's, summed
        in another order: roundoff) and its gap (minus its largest overlap); a side out of contact
        (or every side, at another pose) is left to the read-out, which reads its candidates."""
        k = len(self.sides)
        F, gaps = np.zeros((k, 3)), np.full(k, np.inf)
        pose = self._normal_pose
        if pose is None or not ((pose[0] == R).all() and (pose[1] == p).all()):
            return F, gaps, np.ones(k, bool)
        out = self._normal_out
        starts = self._packed[3]
        if (np.diff(starts) == 0).any():
            return F, gaps, np.ones(k, bool)
        overlap = np.maximum.reduceat(out[:, 4], starts[:-1])
        touching = overlap > 0.0
        Fb = np.add.reduceat(out[:, 0:1] * out[:, 1:4], starts[:-1], axis=0)
        F[touching] = np.einsum("sij,sj->si", R[self._packed[5][touching]], Fb[touching])
        gaps[touching] = -overlap[touching]
        return F, gaps, ~touching

    def contact_state(self, R, p) -> dict[str, tuple[float, float]]:
        """Per contact: (|resultant force on bone A| N, min residual gap mm, < 0 = overlap)."""
        out = {}
        packed = self._packed_sides() if self.kernels else None
        if packed is not None:  # every side in one compiled call, the ones in contact from the last evaluation
            from anklelang.physics.contact_kernels import all_force_gaps

            R = np.ascontiguousarray(R, dtype=float)
            p = np.ascontiguousarray(p, dtype=float)
            F_all, gap_all, read = self._forces_gaps_left(R, p)
            if read.any():
                F_read, gap_read = all_force_gaps(*self._readout, CULL_SKIN, CULL_GAP, R, p, read)
                F_all[read], gap_all[read] = F_read[read], gap_read[read]
            for name, members in self._contact_groups():
                F = None
                gap = np.inf
                for si, sign in members:
                    gap = min(gap, float(gap_all[si]))
                    F = sign * F_all[si] + (0.0 if F is None else F)
                out[name] = (float(np.linalg.norm(F)) if F is not None else 0.0,
                             gap if np.isfinite(gap) else float("nan"))
            return out
        for name in self.contact_names:
            F = None
            gap = np.inf
            for si, side in enumerate(self.sides):
                if side.contact != name:
                    continue
                first = self.model.contacts[self.contact_names.index(name)].bone_a
                sign = 1.0 if self.bones[side.bone_a] == first else -1.0
                if packed is not None:
                    gap = min(gap, float(gap_all[si]))
                    F = sign * F_all[si] + (0.0 if F is None else F)
                    continue
                if self.kernels and is_grid_field(side.sdf):
                    Fs, g_min = self._side_force_gap(side, R, p)
                    gap = min(gap, g_min)
                    F = sign * Fs + (0.0 if F is None else F)
                    continue
                idx, x, d, g = self.side_candidates(side, R, p)
                if len(idx) == 0:  # nothing near: the exact minimum needs every point
                    x, d, g = self.side_geometry(side, R, p)
                    idx = np.arange(len(d))
                T = side.thickness[idx]
                gap = min(gap, float(np.min(d - T)))
                delta = T - d
                act = delta > 0
                if not act.any():
                    F = np.zeros(3) if F is None else F
                    continue
                pr = side.pressure(delta[act], T[act])[0]
                n = g[act] @ R[side.bone_b].T
                Fs = ((side.areas[idx][act] * pr)[:, None] * n).sum(0)
                F = sign * Fs + (0.0 if F is None else F)
            # a contact with no sample near the other bone at neutral: never engaged, gap unknown (nan)
            out[name] = (float(np.linalg.norm(F)) if F is not None else 0.0,
                         gap if np.isfinite(gap) else float("nan"))
        return out


_NO_H = np.zeros((0, 0))  # the kernels' H argument when no tangent is wanted
_NO_OUT = np.zeros((0, 5))  # contact_side's normal_out when the per-point normal forces are not kept

"""A protocol as LS-DYNA time-dependent cards: load ramps, prescribed rotations, DOF windows.

LS-DYNA has no phases, so each phase becomes a time window [t0, t1] and
every phase-dependent state becomes a card active in that window
(birth/death times) driven by a curve that is zero outside it.  A DOF fixed
in every phase is fixed once, in *MAT_RIGID.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from anklelang.model import DOF_NAMES, Model, Protocol
from backends.fe import curves, ids
from backends.fe.phases import dof_states, phase_windows

AXIS_TOL = 1e-9  # |axis . e_i| above 1 - AXIS_TOL counts as the global axis e_i
OFF_AXIS_TOL = 1e-6  # mm: a rotation axis this close to the centre of mass passes through it


@dataclass
class Curve:
    id: int
    title: str
    xs: list[float]
    ys: list[float]
    lcint: int = 0


@dataclass
class RigidLoad:
    pid: int
    dof: int  # 1-3 force along x/y/z, 5-7 moment about x/y/z
    curve: int
    sf: float


@dataclass
class Motion:
    id: int
    title: str
    pid: int
    dof: int
    curve: int
    vid: int = 0
    birth: float = 0.0
    death: float = 1.0e28


@dataclass
class Vector:
    id: int
    tail: tuple[float, float, float]
    head: tuple[float, float, float]


@dataclass
class Schedule:
    end_time: float
    windows: list[tuple[str, float, float]]  # phase name, t0, t1
    curves: list[Curve] = field(default_factory=list)
    loads: list[RigidLoad] = field(default_factory=list)
    motions: list[Motion] = field(default_factory=list)
    vectors: list[Vector] = field(default_factory=list)
    rigid_fixed: dict[str, tuple[bool, ...]] = field(default_factory=dict)  # bone -> 6 flags
    rotation_curves: list[tuple[str, str, int]] = field(default_factory=list)  # phase, bone, curve id
    arc_curves: list[tuple[str, str, int, int]] = field(default_factory=list)  # phase, bone, axis, curve
    warnings: list[str] = field(default_factory=list)


def build_schedule(model: Model, protocol: Protocol) -> Schedule:
    """Time windows and cards for `protocol` on `model` (bone part IDs from ids.bone_part)."""
    windows = phase_windows(protocol)
    sched = Schedule(end_time=windows[-1][2] if windows else 0.0, windows=windows)
    states = dof_states(model, protocol)
    for bone in model.bones:
        always = tuple(all(states[bone.name][k][d] == "fixed" for k in range(len(windows)))
                       for d in range(6))
        if any(ph.rotation is not None and ph.rotation.bone == bone.name
               and _off_axis(bone.com, ph.rotation) > OFF_AXIS_TOL for ph in protocol.phases):
            always = (False,) * 3 + always[3:]  # its centre of mass must move on the arc
        sched.rigid_fixed[bone.name] = (True,) * 6 if bone.name == model.ground else always
    _add_loads(model, protocol, sched)
    _add_rotations_and_holds(model, protocol, states, sched)
    return sched


def _add_loads(model, protocol, sched):
    seen: dict[tuple, int] = {}
    for k, ph in enumerate(protocol.phases):
        _, t0, t1 = sched.windows[k]
        for load in ph.loads:
            key = (load.bone, load.force, tuple(load.direction), load.point)
            if key in seen:
                continue
            curve_id = ids.LOAD_CURVE_BASE + len(seen) + 1
            seen[key] = curve_id
            xs, ys = curves.ramp_hold(t0, t1 if t1 > t0 else t0 + 1e-3, sched.end_time)
            sched.curves.append(Curve(curve_id, f"preload {load.bone} ramp-hold", xs, ys))
            bone = model.bone(load.bone)
            pid = ids.bone_part(model, load.bone)
            force = load.force * np.asarray(load.direction, float)
            for axis in range(3):
                if abs(force[axis]) > 0:
                    sched.loads.append(RigidLoad(pid, axis + 1, curve_id, float(force[axis])))
            if load.point is not None:
                moment = np.cross(np.asarray(load.point) - np.asarray(bone.com), force)
                for axis in range(3):
                    if abs(moment[axis]) > 1e-9:
                        sched.loads.append(RigidLoad(pid, axis + 5, curve_id, float(moment[axis])))


def _off_axis(com, rot) -> float:
    axis = np.asarray(rot.axis, float) / np.linalg.norm(rot.axis)
    return float(np.linalg.norm(np.cross(np.asarray(com) - np.asarray(rot.point), axis)))


def _add_rotations_and_holds(model, protocol, states, sched):
    zero_id = ids.ZERO_CURVE
    needs_zero = False
    com_now = {b.name: np.asarray(b.com, float) for b in model.bones}  # None once it may have moved freely
    for k, ph in enumerate(protocol.phases):
        name, t0, t1 = sched.windows[k]
        rot = ph.rotation
        skew_bone = None
        arc_bone = None
        if rot is not None:
            axis = np.asarray(rot.axis, float)
            axis /= np.linalg.norm(axis)
            curve_id = ids.ROTATION_CURVE_BASE + len(sched.rotation_curves) + 1
            pid = ids.bone_part(model, rot.bone)
            global_axis = int(np.argmax(np.abs(axis)))
            if abs(axis[global_axis]) > 1 - AXIS_TOL:
                dof, vid, angle = 5 + global_axis, 0, rot.angle * np.sign(axis[global_axis])
                pulse_axis = np.eye(3)[global_axis]  # the pulse turns about +e_i
            else:
                vid = len(sched.vectors) + 1
                tail = tuple(model.bone(rot.bone).com)
                sched.vectors.append(Vector(vid, tail, tuple(np.asarray(tail) + axis)))
                dof, angle, skew_bone = 8, rot.angle, rot.bone
                pulse_axis = axis
                sched.warnings.append(
                    f"phase {name}: rotation axis ({axis[0]:.4f}, {axis[1]:.4f}, {axis[2]:.4f}) is not a global axis; "
                    "DOF 8 leaves rotations about the normal axes free during the phase")
            xs, ys = curves.velocity_pulse(float(angle), t0, t1, sched.end_time)
            sched.curves.append(Curve(curve_id, f"{name}: {rot.bone} angular velocity", xs, ys))
            sched.rotation_curves.append((name, rot.bone, curve_id))
            sched.motions.append(Motion(ids.MOTION_BASE + len(sched.motions) + 1,
                                        f"{name} rotate {rot.bone}", pid, dof, curve_id, vid, t0, t1))
            translations = states[rot.bone][k][:3]
            com = com_now[rot.bone]
            if "fixed" in translations and _off_axis(model.bone(rot.bone).com, rot) > OFF_AXIS_TOL:
                if all(st == "fixed" for st in translations) and com is not None:
                    arc_bone = rot.bone
                    times, comps, com_now[rot.bone] = curves.arc_velocity(
                        (xs, ys), pulse_axis, rot.point,
                        com, t0, t1, sched.end_time)
                    for d, comp in enumerate(comps):
                        cid = ids.ARC_CURVE_BASE + len(sched.arc_curves) + 1
                        sched.arc_curves.append((name, rot.bone, d, cid))
                        sched.curves.append(Curve(cid, f"{name}: {rot.bone} centre-of-mass "
                                                       f"v{'xyz'[d]} on the arc", times, comp))
                        sched.motions.append(Motion(ids.MOTION_BASE + len(sched.motions) + 1,
                                                    f"{name} arc {rot.bone} {DOF_NAMES[d]}",
                                                    pid, d + 1, cid, 0, t0, t1))
                else:
                    ref = com if com is not None else np.asarray(model.bone(rot.bone).com, float)
                    _, comps, _ = curves.arc_velocity((xs, ys), pulse_axis, rot.point, ref, t0, t1,
                                                      sched.end_time)
                    held = [d for d in range(3) if translations[d] == "fixed"
                            and np.max(np.abs(comps[d])) > 1e-6 * max(abs(rot.rate), 1e-12)]
                    if held:
                        sched.warnings.append(
                            f"phase {name}: {rot.bone} turns about its centre of mass in LS-DYNA; the "
                            f"protocol's axis is {_off_axis(ref, rot):.2f} mm away and its arc would move "
                            f"the held {', '.join(DOF_NAMES[d] for d in held)}, which stay held")
        for bone in model.bones:
            if all(sched.rigid_fixed[bone.name]):
                continue
            pid = ids.bone_part(model, bone.name)
            for d, state in enumerate(states[bone.name][k]):
                if sched.rigid_fixed[bone.name][d] or state == "free":
                    continue
                if rot is not None and rot.bone == bone.name and d >= 3:
                    if _dof_code(d) == dof or bone.name == skew_bone:
                        continue  # driven by the rotation card of this phase
                if bone.name == arc_bone and d < 3:
                    continue  # moved along the arc by this phase's centre-of-mass velocity cards
                needs_zero = True
                sched.motions.append(Motion(ids.MOTION_BASE + len(sched.motions) + 1,
                                            f"{name} hold {bone.name} {DOF_NAMES[d]}",
                                            pid, _dof_code(d), zero_id, 0, t0, t1))
        for bone in model.bones:
            if "free" in states[bone.name][k][:3] or (rot is not None and rot.bone == bone.name
                                                       and bone.name != arc_bone
                                                       and _off_axis(bone.com, rot) > OFF_AXIS_TOL):
                com_now[bone.name] = None
    if needs_zero:
        xs, ys = curves.constant_zero(sched.end_time)
        sched.curves.append(Curve(zero_id, "zero velocity (held DOF)", xs, ys))


def _dof_code(d: int) -> int:
    """IR DOF index (tx..rz) -> *BOUNDARY_PRESCRIBED_MOTION DOF code (1-3, 5-7)."""
    return d + 1 if d < 3 else d + 2


def mat_rigid_constraints(fixed: tuple[bool, ...]) -> tuple[int, int, int]:
    """(CMO, CON1, CON2) of *MAT_RIGID for DOFs fixed throughout the run."""
    con1 = _constraint_code(fixed[:3])
    con2 = _constraint_code(fixed[3:])
    return (1 if (con1 or con2) else 0), con1, con2


_CODES = {(): 0, (0,): 1, (1,): 2, (2,): 3, (0, 1): 4, (1, 2): 5, (0, 2): 6, (0, 1, 2): 7}


def _constraint_code(flags) -> int:
    return _CODES[tuple(i for i, f in enumerate(flags) if f)]

"""Protocol checks: phases, DOF states, rotations, loads and their landmarks."""
from __future__ import annotations

import math

import numpy as np

from anklelang import ast as A
from anklelang.dofs import DOF_NAMES
from anklelang.resolve.decls import PhaseDecl, ProtocolDecl, Resolved
from anklelang.resolve.lookup import _check_landmark, _ref

# Rotate steps coarser than this change the static driver's answer: each step is predicted from the one
# before and checked against that prediction for a jump to another equilibrium, and a phase's first step
# has nothing to be checked against.  Measured on refined.ankle (session 13 audit, docs/validation.md
# "Step size of a rotate phase"): EV11 in one 11-deg step ends with a moment 40 % above the 0.5-deg
# answer, in two 5.5-deg steps 9.5 %, in three 1.6 %; ER30 in one 30-deg step 13 % below and a ligament
# that carries 34 N slack.  The shipped specs use 0.5-3 deg.
COARSE_STEP_DEG = 5.0


def coarse_step_advice(angle_deg: float, steps: int, step_option: bool = False) -> str:
    """What to write instead of a rotate phase's too coarse steps (shared by check and `run --step-deg`).
    `step_option`: the steps came from `--step-deg`, which overrides the phase's `steps` line, so the advice
    is a smaller --step-deg (writing 'steps N' in the spec would change nothing in that run)."""
    fix = (f"use --step-deg {COARSE_STEP_DEG:g} or less (it overrides the phases' 'steps')" if step_option else
           f"use steps of at most {COARSE_STEP_DEG:g} deg (here 'steps {math.ceil(angle_deg / COARSE_STEP_DEG)}' "
           "or more)")
    return (fix + "; refined.ankle's EV11 in one 11-deg step gives a moment 40 % above its 0.5-deg answer, "
            "in two steps 9.5 %, in three 1.6 %")


def _check_protocol(res: Resolved, sink, p: ProtocolDecl) -> None:
    if not p.phases:
        sink.error(f"protocol '{p.name}' has no phases", p.span)
        return
    if p.driven is not None and _ref(sink, res.bones, p.driven, p.driven_span, "bone") \
            and res.ground is not None and p.driven == res.ground.name:
        sink.error(f"protocol '{p.name}': the driven bone '{p.driven}' is the ground bone", p.driven_span,
                   "'driven' names the bone whose rotation is the input (e.g. calcaneus); the ground never moves")
    states: dict[str, list[str]] = {}
    snapshots: list[dict[str, tuple[str, ...]]] = []  # every bone's DOF states after each phase
    any_fixed = clashed = False
    for ph in p.phases:
        _empty_phase(sink, ph)
        if ph.hold is not None and ph.duration is not None:
            sink.error(f"phase '{ph.name}': give either 'hold' or 'duration', not both", ph.span)
        if ph.hold is not None and ph.rotation is not None:
            sink.error(f"phase '{ph.name}': a 'hold' phase cannot rotate", ph.rotation.span)
        rot = ph.rotation
        if rot is not None and ph.duration is not None and rot.rate > 0 and \
                not math.isclose(ph.duration, abs(rot.angle) / rot.rate, rel_tol=1e-6):
            sink.error(f"phase '{ph.name}': duration {ph.duration:g} s contradicts the rotation, which takes "
                       f"|angle|/rate = {abs(rot.angle) / rot.rate:g} s", ph.duration_span,
                       "drop 'duration' (a rotate phase lasts |angle|/rate) or change 'rate'")
        written: dict[tuple[str, int], tuple[str, A.Span]] = {}
        for op in ph.ops:
            if not _ref(sink, res.bones, op.bone, op.bone_span, "bone"):
                continue
            clash = []  # one error per line, naming every DOF it contradicts (`free tibia` after `fix tibia`: six)
            for dof in op.dofs:
                prev = written.get((op.bone, dof))
                if prev and prev[0] != op.state:
                    clash.append((dof, prev))
                written[(op.bone, dof)] = (op.state, op.span)
                states.setdefault(op.bone, ["free"] * 6)[dof] = op.state
            if clash:
                clashed = True
                (_, (was, where)), names = clash[0], " ".join(DOF_NAMES[d] for d, _ in clash)
                sink.error(f"{op.bone} {names} {'is' if len(clash) == 1 else 'are'} both {was} and {op.state} in "
                           f"phase '{ph.name}'", op.span, f"the first is at line {where.line}")
        loaded: dict[str, A.Span] = {}
        for ld in ph.loads:
            if _ref(sink, res.bones, ld.bone, ld.bone_span, "bone") and ld.at is not None and ld.at.landmark:
                _check_landmark(res, sink, ld.at, ld.bone)
            if ld.bone in loaded:  # the drivers keep one load per bone: the second would replace the first
                sink.error(f"phase '{ph.name}' loads {ld.bone} twice; a bone carries one load (the second would "
                           "replace the first)", ld.bone_span, f"combine them into one load (the vector sum), the "
                           f"first is at line {loaded[ld.bone].line}")
            loaded.setdefault(ld.bone, ld.span)
        rot = ph.rotation
        if rot is not None and _ref(sink, res.bones, rot.bone, rot.bone_span, "bone"):
            if rot.through is not None and rot.through.landmark:
                _check_landmark(res, sink, rot.through, rot.bone)
            for dof in rotation_dofs(rot.axis):
                w = written.get((rot.bone, dof))
                if w and w[0] != "prescribed":
                    sink.error(f"phase '{ph.name}' rotates {rot.bone} about an axis that needs "
                               f"{DOF_NAMES[dof]} prescribed, but {DOF_NAMES[dof]} is {w[0]} here", w[1])
                states.setdefault(rot.bone, ["free"] * 6)[dof] = "prescribed"
            if res.ground is not None and rot.bone == res.ground.name:
                sink.error(f"phase '{ph.name}' rotates the ground bone '{rot.bone}'", rot.bone_span)
            _warn_coarse_steps(sink, ph, rot)
        elif not ph.rotate_written:
            for (bone, dof), (state, sp) in written.items():
                if state == "prescribed" and ph.hold is None and not _was_rotated(p, ph, bone):
                    sink.warning(f"{bone} {DOF_NAMES[dof]} is prescribed but nothing drives it in phase "
                                 f"'{ph.name}'; it is held at its current value", sp)
        if any(all(s == "fixed" for s in st) for st in states.values()):
            any_fixed = True
        snapshots.append({b: tuple(st) for b, st in states.items()})
    _warn_loads_on_held_bones(res, sink, p, snapshots)
    if not any_fixed and not clashed:  # after a fix/free clash the states are not what was meant: no news
        sink.error(f"protocol '{p.name}' has no fixed bone", p.span, "add e.g. 'fix tibia' to the first phase")
    elif not clashed:  # a phase before the first `fix` (or after a `free`) floats: the static solve found no
        # equilibrium, blaming 'tibia tx' at residual 0
        floating = next((ph for ph, snap in zip(p.phases, snapshots)
                         if not any(all(s == "fixed" for s in st) for st in snap.values())), None)
        if floating is not None:
            sink.error(f"protocol '{p.name}': no bone is fixed in all six DOFs in phase '{floating.name}', so the "
                       "model floats there (no equilibrium)", floating.span,
                       "fix the ground bone (e.g. 'fix tibia') in the first phase; DOF states carry over to later "
                       "phases")
    rotated = list(dict.fromkeys(ph.rotation.bone for ph in p.phases if ph.rotation is not None))
    _one_rotated_bone(sink, p)
    if p.driven is not None and p.driven in res.bones and p.driven not in rotated and \
            (res.ground is None or p.driven != res.ground.name):
        # the static driver would read the moment on this bone, the dynamic one and the decks on the rotated one
        sink.error(f"protocol '{p.name}': the driven bone '{p.driven}' is not rotated by any phase"
                   + (f" (the protocol rotates {', '.join(rotated)})" if rotated else ""), p.driven_span,
                   "'driven' names the rotated bone whose moment is the input's reaction: "
                   + (f"write 'driven {rotated[0]}' or drop the line" if rotated else "drop the line"))


def _warn_coarse_steps(sink, ph: PhaseDecl, rot) -> None:
    """A rotate phase in steps coarser than COARSE_STEP_DEG: legal, but the static answer depends on them."""
    angle = abs(math.degrees(rot.angle))
    steps = ph.steps or max(1, math.ceil(angle))  # lower/protocols.py's default: one step per degree
    if angle / steps > COARSE_STEP_DEG:
        where = getattr(ph, "written", {}).get("steps", rot.span)
        sink.warning(f"phase '{ph.name}' turns {angle:g} deg in {steps} step{'s' if steps > 1 else ''} "
                     f"({angle / steps:.3g} deg a step): the static driver's answer depends on steps this coarse "
                     "(each step is checked against a prediction from the one before, and the first has none)",
                     where, coarse_step_advice(angle, steps))


def _one_rotated_bone(sink, p: ProtocolDecl) -> None:
    """The input angle and the reaction moment belong to one rotated bone: with two, the static driver read
    the moment on the first about the second's axis, the dynamic driver on the second (session 7 audit)."""
    first = None
    for ph in p.phases:
        rot = ph.rotation
        if rot is None:
            continue
        if first is None:
            first = (rot.bone, ph.name)
        elif rot.bone != first[0]:
            sink.error(f"protocol '{p.name}' rotates {rot.bone} in phase '{ph.name}' after {first[0]} in phase "
                       f"'{first[1]}': a protocol rotates one bone (its input angle and reaction moment are that "
                       "bone's)", rot.bone_span, f"split it into two protocols, or hold {rot.bone} with fix/prescribe; "
                       "a fixed pose correction of a bone is `turn` in its bone block")
            return


def _empty_phase(sink, ph: PhaseDecl) -> None:
    """A phase that names nothing (no DOF, load, rotation, hold or duration) only repeats the pose for 1 s:
    most likely its lines were forgotten or went into another phase."""
    if not set(getattr(ph, "written", {})) - {"steps"}:  # every line it has, read or not
        sink.warning(f"phase '{ph.name}' is empty: it changes no DOF, load or rotation and holds the pose "
                     "for 1 s", ph.span, "write its statements, 'hold T s' for a pause, or delete it")


def _warn_loads_on_held_bones(res: Resolved, sink, p: ProtocolDecl, snapshots) -> None:
    """A load on a bone that stays fixed in all six DOFs (or on the ground) from its phase to the end moves
    nothing: most likely the wrong bone, or a DOF left fixed."""
    ground = res.ground.name if res.ground is not None else None
    for i, ph in enumerate(p.phases):
        for ld in ph.loads:
            if ld.bone not in res.bones:
                continue
            held = ld.bone == ground or all(all(s == "fixed" for s in snap.get(ld.bone, ("free",)))
                                            for snap in snapshots[i:])
            if held:
                why = "the ground bone" if ld.bone == ground else "fixed in all six DOFs from here to the end"
                hint = ("load a bone that moves (the ground never does)" if ld.bone == ground else
                        f"load a bone the protocol leaves free, or free {ld.bone}'s DOFs (e.g. 'free {ld.bone} tx ty tz')")
                sink.warning(f"phase '{ph.name}' loads {ld.bone}, which is {why}: the load moves nothing",
                             ld.bone_span, hint)


def _was_rotated(p: ProtocolDecl, upto: PhaseDecl, bone: str) -> bool:
    for ph in p.phases:
        if ph is upto:
            return False
        if ph.rotation is not None and ph.rotation.bone == bone:
            return True
    return False


def rotation_dofs(axis: np.ndarray) -> list[int]:
    """Rotational DOFs (3..5) an axis of rotation involves (its non-zero world components)."""
    return [3 + i for i in range(3) if abs(axis[i]) > 1e-9]

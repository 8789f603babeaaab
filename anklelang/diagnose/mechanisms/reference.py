"""Recordings zeroed at another pose than the model's (after the preload, after a pre-rotation, part-way).

Laboratories tare their channels once the specimen is set up: after the
axial preload has seated the joints, or after the pre-rotation of a combined
case, or part-way through the preload ("tared at 50 N") or a rotation.  The
model reports motion from its neutral pose, so every recorded channel then
differs by the pose at the tare, a constant per case that grows with the
preload or the pre-rotation.  The physics is unchanged; written as
`zero_at POSE [at LOAD | ANGLE]` in the data block (readout.py reads it).

A tare and a marker frame's offset both shift recorded values, but
differently: a tare makes every channel read 0 at the tare pose in every case
(the shift is the pose there, the same for every bone's channels of a case
alike), a marker frame's offset moves a bone's values by its rotation since
neutral (growing along each case's rotation).  Both are screened and refitted
side by side; when the data cannot tell them apart the choice lists the other
with the unrecorded channel that separates them (choose.py).
"""
from __future__ import annotations

import math

import numpy as np

from anklelang.diagnose import readout, spec_text as S
from anklelang.diagnose.mechanisms.base import Candidate, Param
from anklelang.diagnose.mechanisms.marker import data_block_edit
from anklelang.diagnose.readout import LAST_PHASE_START
from anklelang.model import Model

SCAN = 12  # tare poses a part-way candidate is screened at (reads of the shared runs: no simulation)


class ReferencePose(Candidate):
    def view(self, x):
        return {"zero": (self.struct["pose"], ())}

    def spec_text(self, text, x):
        return data_block_edit(text, self.struct, S.text(S.attr("zero_at", self.struct["pose"])), self.label)


class PartWayTare(Candidate):
    """A tare part-way through a phase every recorded protocol passes: one parameter, the load its ramp had
    reached (N) or the angle its rotation had turned (deg), fitted continuously."""

    def pose(self, x) -> readout.PartWay:
        v = float(np.atleast_1d(x)[0])
        st = self.struct
        if st["by"] == "load":
            return readout.PartWay(st["phase"], load=v, fractions=tuple((p, v / f) for p, f in st["full"].items()))
        a = math.radians(v)
        return readout.PartWay(st["phase"], angle=a, fractions=tuple((p, a / f) for p, f in st["full"].items()))

    def view(self, x):
        return {"zero": (self.pose(x), ())}

    def scan_points(self) -> list[np.ndarray]:
        """The poses the screen reads (readings of the shared runs, no simulation): the whole range."""
        p = self.params[0]
        return [np.array([v]) for v in np.linspace(p.lower, p.upper, SCAN)]

    def spec_text(self, text, x):
        v = float(np.atleast_1d(x)[0])
        p = self.params[0]
        num = S.number(v, 5)
        if not p.lower <= num.value <= p.upper:  # rounded past the phase's end (its ramp's load, its angle):
            num = S.number(min(max(v, p.lower), p.upper), 15)  # checks.py would refuse the written spec
        if num.value == 0:  # 0 deg into a rotation (its start bound) is refused: it is the phase before's end
            return self._at_phase_start(text)
        line = S.text(S.attr("zero_at", self.struct["phase"], "at", num,
                             "N" if self.struct["by"] == "load" else "deg"))
        return data_block_edit(text, self.struct, line, self.label)

    def _at_phase_start(self, text):
        """The tare at the start of the phase (`at 0 deg` is refused), written as the zero-parameter pose that
        is the same (_phase_start_pose): `zero_at BEFORE` / `zero_at last_phase_start`, no zero_at when the
        phase opens every protocol (the model's own neutral pose: the spec unchanged), else the smallest angle
        into the phase that is written (1e-6 of its rotation: no recorded value moves by it)."""
        pose = self.struct.get("before", False)
        if pose is None:
            return text
        if pose is False:
            p = self.params[0]
            tiny = 1e-6 * (p.upper if abs(p.upper) > abs(p.lower) else p.lower)
            line = S.text(S.attr("zero_at", self.struct["phase"], "at", S.number(tiny, 3), "deg"))
        else:
            line = S.text(S.attr("zero_at", pose))
        return data_block_edit(text, self.struct, line, self.label)

    def interpret(self, x) -> str:
        return f"the recordings were zeroed at {self.pose(x).words()}"

    def on_bounds(self, x, rel: float = 1e-3) -> list[str]:
        p = self.params[0]
        v = float(np.atleast_1d(x)[0])
        tol = rel * (p.upper - p.lower)
        phase = self.struct["phase"]
        # the phase's end is the bound farther from its start: a negative rotation's is the lower bound
        end, start = ((p.lower, p.upper) if self.struct["by"] == "angle" and abs(p.lower) > abs(p.upper)
                      else (p.upper, p.lower))
        side = {p.upper: "upper", p.lower: "lower"}
        if abs(v - end) <= tol:
            return [f"{p.name} = {v:.4g} {p.unit} is on its {side[end]} bound, the end of phase {phase!r}: "
                    f"'zero_at {phase}' says the same with no parameter"]
        if abs(v - start) <= tol:
            if self.struct["by"] == "load":
                return [f"{p.name} = {v:.4g} {p.unit} is on its lower bound, the phase's first load step ({p.lower:.4g} "
                        f"N): below it the pose is not simulated (more steps in phase {phase!r} would reach lower)"]
            return [f"{p.name} = {v:.4g} {p.unit} is on its {side[start]} bound, the start of phase {phase!r} (the end "
                    "of the phase before it)"]
        return []


def _common_phases(model: Model, protocols: list[str]) -> list[str]:
    lists = [[ph.name for ph in p.phases] for p in model.protocols if p.name in protocols]
    if not lists:
        return []
    common = set.intersection(*(set(names) for names in lists))
    return [n for n in lists[0] if n in common]


def _phase_start_pose(protos, phase: str):
    """The zero-parameter pose that is `phase`'s start in every protocol: the phase just before it when that is
    the same in all, `last_phase_start` when it is the last phase of all, None when it opens them all (the
    model's neutral pose); False when none is (other phases before it, and not last everywhere)."""
    names, last = set(), True
    for p in protos:
        order = [ph.name for ph in p.phases]
        i = order.index(phase)
        names.add(order[i - 1] if i else None)
        last = last and i == len(order) - 1
    if len(names) == 1:
        return names.pop()
    return LAST_PHASE_START if last else False


def part_way_candidates(model: Model, protocols: list[str], struct: dict) -> list[Candidate]:
    """One continuous tare per phase every recorded protocol passes that ramps a load (by the load reached,
    from its first load step: below it the bones have not seated and the pose is not simulated) or turns a
    rotation of one sign (by the angle turned)."""
    protos = [p for p in model.protocols if p.name in protocols]
    out = []
    for phase in _common_phases(model, protocols):
        loads = {p.name: readout.ramped_load(p, phase) for p in protos}
        angles = {p.name: readout.turned_angle(p, phase) for p in protos}
        if all(loads.values()):
            steps = {p.name: next(1 if ph.kind == "hold" else ph.steps for ph in p.phases if ph.name == phase)
                     for p in protos}  # the static driver solves a hold in one step (rows.phase_steps)
            lo = max(loads[p] / max(steps[p], 1) for p in loads)
            hi = min(loads.values())
            param = Param("tare_load", "N", lo, hi, 0.0, 0.5 * (lo + hi), 0.05 * hi,
                          limit="the end of the phase's ramp")
            by, full, what = "load", loads, f"part-way through the load of phase '{phase}'"
        elif all(angles.values()) and len({math.copysign(1, a) for a in angles.values()}) == 1:
            end = min(angles.values(), key=abs)
            lo, hi = sorted((0.0, math.degrees(end)))
            param = Param("tare_angle", "deg", lo, hi, 0.0, 0.5 * (lo + hi), 0.05 * (hi - lo),
                          limit="the phase's rotation")
            by, full, what = "angle", angles, f"part-way through the rotation of phase '{phase}'"
        else:
            continue
        if not hi > lo:
            continue
        start = {"before": _phase_start_pose(protos, phase)} if by == "angle" else {}
        out.append(PartWayTare(
            key=f"reference:{phase}@{by}", family="reference", label=f"recordings zeroed {what}", bones=[],
            params=[param], changes_physics=False,
            struct={**struct, "phase": phase, "by": by, "full": full, **start},
            explanation=(f"The laboratory may have zeroed (tared) its channels {what}, before the phase ended "
                         "(e.g. once a seating load was on), so every recorded value is motion from that pose "
                         "while the model reports motion from its neutral pose. Nothing physical is missing; the "
                         "comparison is offset by the pose at the tare, read between the run's steps of that phase.")))
    return out


def reference_candidates(model: Model, protocols: list[str], dataset: str | None, data_file: str = "",
                         current=None, cases: dict | None = None) -> list[Candidate]:
    """One candidate per pose every recorded protocol passes through (a named phase before its last, the
    last phase's start), and one continuous tare per phase they all pass (part_way_candidates)."""
    if current is not None:  # the spec already says where the recordings were zeroed
        return []
    phase_lists = [[ph.name for ph in p.phases] for p in model.protocols if p.name in protocols]
    if not phase_lists:
        return []
    poses = []
    common = set.intersection(*(set(names[:-1]) for names in phase_lists))
    poses += [n for n in phase_lists[0][:-1] if n in common]
    if any(len(names) > 2 for names in phase_lists) and any(len(names) >= 2 for names in phase_lists):
        poses.append(LAST_PHASE_START)
    struct = {"dataset": dataset, "data_file": data_file, "cases": cases or {}}
    out = []
    for pose in poses:
        what = ("the start of the last phase (after the preload and any pre-rotation)" if pose == LAST_PHASE_START
                else f"the end of phase '{pose}'")
        out.append(ReferencePose(
            key=f"reference:{pose}", family="reference", label=f"recordings zeroed at {what}", bones=[],
            params=[], changes_physics=False, struct={**struct, "pose": pose},
            explanation=(f"The laboratory may have zeroed (tared) its channels at {what}, so every recorded "
                         "value is motion from that pose while the model reports motion from its neutral "
                         "pose. Nothing physical is missing; the comparison is offset by the pose at the tare.")))
    return out + part_way_candidates(model, protocols, struct)

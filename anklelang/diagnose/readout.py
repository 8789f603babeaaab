"""Reading a simulated run the way a laboratory recorded it.

A recorded value is the simulation read at the recorded input angle, seen
through the data set's marker frames (`marker_offset`, see markers.py) and
relative to the pose at which the laboratory zeroed its channels
(`zero_at PHASE`: the end of that phase, e.g. after the preload;
`zero_at last_phase_start`: after the preload and any pre-rotation;
`zero_at PHASE at 50 N` / `at 10 deg`: part-way through the phase, where its
ramped load reaches 50 N or its rotation has turned 10 deg, a `PartWay` pose).
Zeroing subtracts the channel's value at that pose, as a lab's tare does.

A part-way pose is read between the run's steps of that phase, by the phase
fraction each step reached (the static driver's load steps are k/n of the
phase; a rotation's steps carry their angle), linearly, and exactly at a step
the pose lands on: the run passes the pose anyway, so no extra solve.
docs/diagnosis.md (session 12) measures the interpolation against runs whose
steps land on the pose.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from anklelang.diagnose import markers
from anklelang.results import RunResult

KIN = ("yaw", "pitch", "roll", "dx", "dy", "dz")
LAST_PHASE_START = "last_phase_start"
ON_STEP = 1e-9  # a pose within this fraction of a step's is that step's (no interpolation)


@dataclass(frozen=True)
class PartWay:
    """A tare part-way through phase `phase`: where the load it ramps reaches `load` N, or where its
    rotation has turned `angle` rad; `fractions` = ((protocol, fraction of the phase), ...)."""

    phase: str
    load: float | None = None
    angle: float | None = None
    fractions: tuple[tuple[str, float], ...] = ()

    def fraction(self, protocol: str) -> float:
        for p, f in self.fractions:
            if p == protocol:
                return f
        raise KeyError(f"protocol {protocol!r} has no phase {self.phase!r} that "
                       f"{'ramps a load' if self.load is not None else 'rotates'} to zero the recordings at")

    def words(self) -> str:
        """'54.4 N of phase preload' (how a laboratory says where it tared)."""
        what = f"{self.load:.4g} N" if self.load is not None else f"{math.degrees(self.angle):.4g} deg"
        return f"{what} of phase {self.phase}"


def ramped_load(protocol, phase_name: str) -> float | None:
    """The largest load new in phase `phase_name` of `protocol` (the static driver ramps new loads over the
    phase's steps, loads of the phase before stay on), or None (no such phase, or it ramps none)."""
    names = [ph.name for ph in protocol.phases]
    if phase_name not in names:
        return None
    i = names.index(phase_name)
    before = protocol.phases[i - 1].loads if i > 0 else []
    new = [l.force for l in protocol.phases[i].loads if l not in before]
    return max(new) if new else None


def turned_angle(protocol, phase_name: str) -> float | None:
    """The angle (rad, signed) phase `phase_name` of `protocol` rotates through, or None."""
    for ph in protocol.phases:
        if ph.name == phase_name:
            return ph.rotation.angle if ph.rotation is not None else None
    return None


def part_way(model, phase: str, load: float | None = None, angle: float | None = None,
             protocols: list[str] | None = None) -> PartWay:
    """The PartWay pose with its phase fraction in every protocol of `model` (or of `protocols`) that has
    the phase and ramps a load (load) or rotates (angle) in it."""
    out = []
    for p in model.protocols:
        if protocols is not None and p.name not in protocols:
            continue
        full = ramped_load(p, phase) if load is not None else turned_angle(p, phase)
        if full:
            out.append((p.name, (load if load is not None else angle) / full))
    return PartWay(phase, load, angle, tuple(out))


def read(run: RunResult, bone: str, quantity: str, input_deg) -> float:
    return run.value(bone, quantity, input_deg)


def zero_step(run: RunResult, pose) -> int:
    """Step at which the channels were zeroed: the last step of phase `pose` (0 = initial pose), or, for a
    (phase, k) pair, the k-th step of that phase (a tare part-way through it: synthetic truths only)."""
    phases = [(r["step"], r["phase"]) for r in run.loads]
    if isinstance(pose, tuple):
        name, k = pose
        steps = sorted(s for s, p in phases if p == name)
        if not 1 <= k <= len(steps):
            raise KeyError(f"protocol {run.protocol!r} has no step {k} in phase {name!r} to zero the recordings at")
        return steps[k - 1]
    if pose == LAST_PHASE_START:
        names = list(dict.fromkeys(p for _, p in sorted(phases)))
        if len(names) < 2:
            return 0
        pose = names[-2]
    steps = [s for s, p in phases if p == pose]
    if not steps:
        raise KeyError(f"protocol {run.protocol!r} has no phase {pose!r} to zero the recordings at")
    return max(steps)


def part_way_steps(run: RunResult, pose: PartWay) -> list[tuple[int, float]]:
    """[(step, weight)]: the recorded steps whose weighted sum is the pose (one step when it lands on one).

    The phase's start is the step before its first (0: the neutral pose).  A rotation's progress is read
    from its steps' input angles (every driver records them); a load's from the static driver's steps,
    which are k/n of the phase (the dynamic driver ramps over part of a phase and records no load)."""
    rows = sorted((r["step"], r["input_deg"]) for r in run.loads if r["phase"] == pose.phase)
    if not rows:
        raise KeyError(f"protocol {run.protocol!r} has no phase {pose.phase!r} to zero the recordings at")
    first = rows[0][0]
    start = max((r["step"] for r in run.loads if r["step"] < first), default=0)
    if pose.angle is not None:
        target = math.degrees(pose.angle)
        xs = [0.0] + [a for _, a in rows]
    else:
        if run.driver != "static":
            raise KeyError(f"a tare part-way through the load of phase {pose.phase!r} is read at the static "
                           f"driver's load steps; the {run.driver} driver records no load per sample")
        target = pose.fraction(run.protocol)
        xs = [k / len(rows) for k in range(len(rows) + 1)]
    steps = [start] + [s for s, _ in rows]
    scale = max(abs(xs[-1]), 1e-12)
    for i in range(1, len(xs)):
        a, b = xs[i - 1], xs[i]
        if min(a, b) - ON_STEP * scale <= target <= max(a, b) + ON_STEP * scale and a != b:
            t = (target - a) / (b - a)
            if t <= ON_STEP:
                return [(steps[i - 1], 1.0)]
            if t >= 1.0 - ON_STEP:
                return [(steps[i], 1.0)]
            return [(steps[i - 1], 1.0 - t), (steps[i], t)]
    raise KeyError(f"protocol {run.protocol!r}: phase {pose.phase!r} does not reach the tare at {pose.words()}")


def value_at_step(run: RunResult, bone: str, quantity: str, step: int) -> float:
    if step == 0:
        return 0.0
    col = f"{quantity}_deg" if quantity in ("yaw", "pitch", "roll") else f"{quantity}_mm"
    for r in run.kinematics:
        if r["bone"] == bone and r["step"] == step:
            return float(r[col])
    raise KeyError(f"no kinematics of {bone!r} at step {step} of protocol {run.protocol!r}")


def zero_steps(run: RunResult, zero) -> list[tuple[int, float]]:
    """[(step, weight)] of the zero pose (see zero_step and part_way_steps)."""
    if isinstance(zero, PartWay):
        return part_way_steps(run, zero)
    return [(zero_step(run, zero), 1.0)]


def in_rotation(zero) -> bool:
    """Is `zero` a tare part-way through a rotation (read better at the spec's steps than a coarse search's)?"""
    return isinstance(zero, PartWay) and zero.angle is not None


def as_recorded(run: RunResult, bone: str, quantity: str, input_deg, marker=None, zero=None,
                reader=read, zero_run: RunResult | None = None) -> float:
    """One recorded value: marker frame (rotation deg, translation mm) first, then the zero pose
    (a phase name, last_phase_start, a PartWay, or a synthetic truth's (phase, k)), read from `zero_run`
    when given (the same model at other steps), else from `run`."""
    if quantity not in KIN or (marker is None and zero is None):
        return reader(run, bone, quantity, input_deg)

    def seen(kin):
        return markers.as_recorded(kin, marker[0], marker[1]) if marker is not None else kin

    v = seen({q: reader(run, bone, q, input_deg) for q in KIN})[quantity]
    if zero is not None:  # the tare pose (between two steps: the bone's pose there, then seen)
        at_run = zero_run or run
        at = zero_steps(at_run, zero)
        v -= seen({q: sum(w * value_at_step(at_run, bone, q, s) for s, w in at) for q in KIN})[quantity]
    return float(v)


def dataset_zero(model, ds):
    """The data set's zero pose as as_recorded reads it: None, a phase name / last_phase_start, or a
    PartWay (`zero_at PHASE at 50 N | 10 deg`) with its fraction in every mapped protocol."""
    if ds.zero_at is None or (ds.zero_load is None and ds.zero_angle is None):
        return ds.zero_at
    return part_way(model, ds.zero_at, ds.zero_load, ds.zero_angle, list(ds.cases.values()))


def dataset_view(model, data_path: str | None):
    """(marker offsets by bone (deg, mm), zero pose) of the data set that reads `data_path`."""
    import os

    if data_path is None:
        return {}, None
    target = os.path.abspath(data_path)
    for ds in model.datasets:
        if os.path.abspath(ds.file) == target:
            mk = {mo.bone: (np.degrees(mo.rotation), np.asarray(mo.translation, float)) for mo in ds.marker_offsets}
            return mk, dataset_zero(model, ds)
    return {}, None

"""Reading a simulated run the way a laboratory recorded it.

A recorded value is the simulation read at the recorded input angle, seen
through the data set's marker frames (`marker_offset`, see markers.py) and
relative to the pose at which the laboratory zeroed its channels
(`zero_at PHASE`: the end of that phase, e.g. after the preload;
`zero_at last_phase_start`: after the preload and any pre-rotation).  Zeroing
subtracts the channel's value at that pose, as a lab's tare does.
"""
from __future__ import annotations

import numpy as np

from anklelang.diagnose import markers
from anklelang.results import RunResult

KIN = ("yaw", "pitch", "roll", "dx", "dy", "dz")
LAST_PHASE_START = "last_phase_start"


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


def value_at_step(run: RunResult, bone: str, quantity: str, step: int) -> float:
    if step == 0:
        return 0.0
    col = f"{quantity}_deg" if quantity in ("yaw", "pitch", "roll") else f"{quantity}_mm"
    for r in run.kinematics:
        if r["bone"] == bone and r["step"] == step:
            return float(r[col])
    raise KeyError(f"no kinematics of {bone!r} at step {step} of protocol {run.protocol!r}")


def as_recorded(run: RunResult, bone: str, quantity: str, input_deg, marker=None, zero: str | None = None,
                reader=read) -> float:
    """One recorded value: marker frame (rotation deg, translation mm) first, then the zero pose."""
    if quantity not in KIN or (marker is None and zero is None):
        return reader(run, bone, quantity, input_deg)

    def pose(at_step: int | None):
        if at_step is None:
            kin = {q: reader(run, bone, q, input_deg) for q in KIN}
        else:
            kin = {q: value_at_step(run, bone, q, at_step) for q in KIN}
        return markers.as_recorded(kin, marker[0], marker[1]) if marker is not None else kin

    v = pose(None)[quantity]
    if zero is not None:
        v -= pose(zero_step(run, zero))[quantity]
    return float(v)


def dataset_view(model, data_path: str | None):
    """(marker offsets by bone (deg, mm), zero pose) of the data set that reads `data_path`."""
    import os

    if data_path is None:
        return {}, None
    target = os.path.abspath(data_path)
    for ds in model.datasets:
        if os.path.abspath(ds.file) == target:
            mk = {mo.bone: (np.degrees(mo.rotation), np.asarray(mo.translation, float)) for mo in ds.marker_offsets}
            return mk, ds.zero_at
    return {}, None

"""Recordings of the other foot, read in the model's convention (a data block's `side`).

Why: cadaver data come from left and right feet alike (the thesis's Table 13 is a left foot), and a frame built
from the same landmarks on the mirrored foot (Z distal, Y through the medial malleolus, X = Y x Z) is the
mirror image S = diag(-1, 1, 1) of the other side's.  A point's coordinates then map as (x, y, z) -> (-x, y, z),
a rotation R as S R S, so yaw (about Z) and pitch (about Y) change sign and roll (about X) does not, and a
moment, a pseudovector, maps as (Mx, My, Mz) -> (Mx, -My, -Mz).  External rotation is +yaw in a right ankle's
frame and -yaw in a left one's (thesis Table 13).  Forces are magnitudes and input angles are the protocol's
own, so neither changes.  Until this existed the shipped data files were flipped by hand (their `source`
column says so); a researcher who forgot compared every yaw with its negative.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

FLIPPED = frozenset({"yaw", "pitch", "dx"})  # what the mirror S negates; roll, dy, dz and force it keeps
AXIS_TOL = 1e-9


class MirrorError(ValueError):
    """A recorded value that has no mirror image in the model's convention (a moment about a mixed axis)."""

    def __init__(self, record, message: str):
        super().__init__(message)
        self.record = record


def moment_sign(axis) -> int | None:
    """The factor a moment about `axis` (the model's frame) takes under the mirror: +1 about X, -1 about an
    axis in the Y-Z plane, None for an axis with both (its mirror is a moment about another axis)."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    if abs(a[1]) < AXIS_TOL and abs(a[2]) < AXIS_TOL:
        return 1
    if abs(a[0]) < AXIS_TOL:
        return -1
    return None


def mirror_records(records, moment_axes: dict[str, object]):
    """`records` of the other side in the model's convention.  `moment_axes` maps a case to the axis about which
    its protocol's last rotation turns (the axis its `moment` rows are about; None where it has none).  A moment
    row of a case not in it (no `case` line maps it, so nothing compares it) stays as written."""
    out = []
    for r in records:
        if r.quantity in FLIPPED:
            s = -1
        elif r.quantity == "moment" and r.case not in moment_axes:
            s = 1
        elif r.quantity == "moment":
            axis = moment_axes.get(r.case)
            s = None if axis is None else moment_sign(axis)
            if s is None:
                about = "no rotation" if axis is None else "the axis ({:.3g}, {:.3g}, {:.3g})".format(*axis)
                raise MirrorError(r, f"the moment of case {r.case} (about {about}) has no mirror image about the same "
                                     "axis: only moments about X (kept) or an axis in the Y-Z plane (negated) do")
        else:
            s = 1
        if s == 1:
            out.append(r)
            continue
        out.append(replace(r, value=-r.value, lower=-r.upper, upper=-r.lower))
    return out


def needs_mirror(model_side: str, data_side: str | None) -> bool:
    """Whether recordings declared `data_side` are of the other foot than a model of `model_side`."""
    return data_side is not None and data_side != model_side


def dataset_records(model, ds):
    """The recordings of data set `ds` (IR) in the model's convention: read, then mirrored if `ds.side` is the
    other foot (RecordingError at the row for one that cannot be)."""
    from anklelang.data import load_recordings

    return in_model_convention(model, ds, load_recordings(ds.file))


def in_model_convention(model, ds, records, cases: dict[str, str] | None = None):
    """`records` read from data set `ds`'s file, mirrored if they are of the other foot (else as they are).
    `cases`: the case -> protocol map the reader compares by (default: the data block's `case` lines)."""
    if ds is None or not needs_mirror(getattr(model, "side", "right"), getattr(ds, "side", None)):
        return records
    axes = {case: last_rotation_axis(model, proto) for case, proto in (ds.cases if cases is None else cases).items()}
    return mirrored_or_error(records, axes, ds.file)


def mirrored_or_error(records, moment_axes, path):
    """mirror_records, its refusal a RecordingError at the row's file:line:col (the recordings' own errors)."""
    from anklelang.data import RecordingError

    try:
        return mirror_records(records, moment_axes)
    except MirrorError as exc:
        r = exc.record
        raise RecordingError(f"{path}:{r.line}:{r.col('quantity')}: {exc}", path, r.line, str(exc),
                             r.col("quantity")) from None


def last_rotation_axis(model, protocol_name: str):
    """Axis of the last rotating phase of the IR protocol (None if it has none or is unknown)."""
    proto = next((p for p in model.protocols if p.name == protocol_name), None)
    if proto is None:
        return None
    rots = [ph.rotation for ph in proto.phases if ph.rotation is not None]
    return None if not rots else tuple(rots[-1].axis)

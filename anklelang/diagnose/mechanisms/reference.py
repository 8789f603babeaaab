"""Recordings zeroed at another pose than the model's (after the preload, after a pre-rotation).

Laboratories tare their channels once the specimen is set up: after the
axial preload has seated the joints, or after the pre-rotation of a combined
case.  The model reports motion from its neutral pose, so every recorded
channel then differs by the pose at the tare, a constant per case that grows
with the preload or the pre-rotation.  The physics is unchanged; written as
`zero_at POSE` in the data block (readout.py reads it).
"""
from __future__ import annotations

from anklelang.diagnose.mechanisms.base import Candidate
from anklelang.diagnose.mechanisms.marker import data_block_edit
from anklelang.diagnose.readout import LAST_PHASE_START
from anklelang.diagnose import spec_text as S
from anklelang.model import Model


class ReferencePose(Candidate):
    def view(self, x):
        return {"zero": (self.struct["pose"], ())}

    def spec_text(self, text, x):
        return data_block_edit(text, self.struct, S.text(S.attr("zero_at", self.struct["pose"])), self.label)


def reference_candidates(model: Model, protocols: list[str], dataset: str | None, data_file: str = "",
                         current: str | None = None, cases: dict | None = None) -> list[Candidate]:
    """One candidate per pose every recorded protocol passes through (a named phase before its last)."""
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
    out = []
    for pose in poses:
        what = ("the start of the last phase (after the preload and any pre-rotation)" if pose == LAST_PHASE_START
                else f"the end of phase '{pose}'")
        out.append(ReferencePose(
            key=f"reference:{pose}", family="reference", label=f"recordings zeroed at {what}", bones=[],
            params=[], changes_physics=False,
            struct={"pose": pose, "dataset": dataset, "data_file": data_file, "cases": cases or {}},
            explanation=(f"The laboratory may have zeroed (tared) its channels at {what}, so every recorded "
                         "value is motion from that pose while the model reports motion from its neutral "
                         "pose. Nothing physical is missing; the comparison is offset by the pose at the tare.")))
    return out

"""Name look-ups shared by the checks: a named block, a landmark on a bone."""
from __future__ import annotations

from anklelang.errors import did_you_mean
from anklelang.resolve.decls import PointRef, Resolved


def _ref(sink, table: dict, name: str, span, what: str) -> bool:
    if name in table:
        return True
    sink.error(f"unknown {what} '{name}'", span, did_you_mean(name, table))
    return False


def _check_landmark(res: Resolved, sink, ref: PointRef, owner: str | None) -> None:
    name = ref.landmark
    bone, _, lm = name.rpartition(".")
    if not bone:
        if owner is None:
            sink.error(f"landmark '{name}' needs its bone: BONE.{name}", ref.span)
            return
        bone, lm = owner, name
    if not _ref(sink, res.bones, bone, ref.span, "bone"):
        return
    if lm not in res.bones[bone].landmarks and lm != "centroid" and lm != "origin":
        sink.error(f"unknown landmark '{lm}' on bone '{bone}'", ref.span,
                   did_you_mean(lm, list(res.bones[bone].landmarks) + ["centroid", "origin"]))

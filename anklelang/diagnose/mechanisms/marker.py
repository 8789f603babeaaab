"""A misregistered marker frame of one recorded bone (what is observed changes, not the physics)."""
from __future__ import annotations

import numpy as np

from anklelang.diagnose import spec_edit, spec_text as S
from anklelang.diagnose.mechanisms.base import Candidate, Param


class MarkerOffset(Candidate):
    def vector_groups(self):  # the frame's rotation vector and its origin's offset
        return ((0, 1, 2), (3, 4, 5))

    def view(self, x):
        x = np.asarray(x, float)
        return {"markers": {self.struct["bone"]: (x[:3], x[3:6])}}

    def spec_text(self, text, x):
        r, t = x[:3], x[3:6]
        line = S.text(S.attr("marker_offset", self.struct["bone"], "rotation", tuple(float(v) for v in r), "deg",
                             "translation", tuple(float(v) for v in t), "mm"))
        return data_block_edit(text, self.struct, line, self.label)


def data_block_edit(text: str, struct: dict, line: str, label: str) -> str:
    """Add `line` to the data block that reads the recordings (a new one if the spec has none)."""
    if struct.get("dataset"):
        return spec_edit.add_to_block(text, "data", struct["dataset"], [line])
    from anklelang.printer import parse_block

    cases = [S.attr("case", c, S.symbol("->"), p) for c, p in struct.get("cases", {}).items()]
    block = S.block("data", "recordings_frames", [S.attr("file", S.Quoted(struct["data_file"])), *cases,
                                                 *parse_block("x {\n" + line + "\n}").attrs()])
    return spec_edit.append_blocks(text, S.text(block), label)


def marker_candidates(bones: list[str], dataset: str | None, data_file: str = "",
                      cases: dict | None = None) -> list[Candidate]:
    out = []
    for b in bones:
        params = [Param(f"rot_{a}", "deg", -20.0, 20.0, 0.0, 0.0, 2.0) for a in "xyz"]
        params += [Param(f"trans_{a}", "mm", -15.0, 15.0, 0.0, 0.0, 2.0) for a in "xyz"]
        out.append(MarkerOffset(
            key=f"marker:{b}", family="marker", label=f"misregistered {b} marker frame", bones=[b],
            params=params, struct={"bone": b, "dataset": dataset, "data_file": data_file, "cases": cases or {}},
            changes_physics=False,
            explanation=(f"The {b}'s anatomical frame is registered to its marker cube once; a registration "
                         "error (a constant rotation of the axes and an offset of the origin) mixes yaw into "
                         "pitch and roll and adds a lever-arm term to the displacements. The physics is "
                         "unchanged; only what the recordings measure differs.")))
    return out

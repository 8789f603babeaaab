"""Lowering of protocols (phase DOF states, loads, rotations) and data sets."""
from __future__ import annotations

import math

import numpy as np

from anklelang import model as M
from anklelang.lower.convert import _span, _v
from anklelang.lower.errors import GEOMETRY_ERRORS
from anklelang.resolve import rotation_dofs

MAX_PIVOT_DISTANCE = 200.0  # mm: a rotation centre farther than this from the rotated bone is a typo



class _ProtocolsMixin:
    # -- protocols ----------------------------------------------------------------------------
    def lower_protocols(self) -> list[M.Protocol]:
        out = []
        names = list(self.res.bones)
        for p in self.res.protocols.values():
            try:
                states = {b: ["free"] * 6 for b in names}
                loads: list[M.Load] = []
                phases = []
                driven = p.driven
                ok = True
                for ph in p.phases:
                    for op in ph.ops:
                        if op.bone in states:
                            for dof in op.dofs:
                                states[op.bone][dof] = op.state
                    rotation = None
                    if ph.rotation is not None:
                        r = ph.rotation
                        for dof in rotation_dofs(r.axis):
                            states[r.bone][dof] = "prescribed"
                        if r.through is None:
                            point = self.geo[r.bone].origin_world if r.bone in self.geo else np.zeros(3)
                        else:
                            point = self.point_world(r.through, r.bone, world_coords=r.through_world)
                        if point is None:
                            ok = False
                            continue
                        self._warn_far(point, r.bone, f"phase '{ph.name}': the rotation centre",
                                       r.through.span if r.through is not None else r.span, "through")
                        rotation = M.Rotation(bone=r.bone, axis=_v(r.axis), point=_v(point), angle=r.angle,
                                              rate=r.rate, frame=r.frame)
                        driven = driven or r.bone
                    for ld in ph.loads:
                        pt = None
                        if ld.at is not None:
                            pt = self.point_world(ld.at, ld.bone)
                            if pt is None:
                                ok = False
                                continue
                            self._warn_far(pt, ld.bone, f"phase '{ph.name}': the point of the load on {ld.bone}",
                                           ld.at.span, "at")
                            pt = _v(pt)
                        loads = [x for x in loads if x.bone != ld.bone]
                        loads.append(M.Load(bone=ld.bone, force=ld.force, direction=_v(ld.direction), point=pt))
                    if rotation is not None:
                        kind = "rotate"
                        duration = ph.duration if ph.duration is not None else abs(rotation.angle) / rotation.rate
                        steps = ph.steps or max(1, math.ceil(abs(math.degrees(rotation.angle))))
                    elif ph.hold is not None:
                        kind, duration, steps = "hold", ph.hold, ph.steps or 1
                    else:
                        kind, duration, steps = "preload", ph.duration if ph.duration is not None else 1.0, ph.steps or 5
                    phases.append(M.Phase(name=ph.name, kind=kind, duration=duration, steps=steps, loads=list(loads),
                                          rotation=rotation, dofs={b: tuple(s) for b, s in states.items()},
                                          span=_span(ph.span)))
                if ok:
                    out.append(M.Protocol(name=p.name, phases=phases, driven_bone=driven, span=_span(p.span)))
            except GEOMETRY_ERRORS as exc:  # degenerate input; anything else is a bug and propagates
                self._failed("protocol", p, exc)
        return out

    def _warn_far(self, point, bone: str, what: str, span, keyword: str) -> None:
        """A rotation centre or load point hundreds of mm from its bone is a unit or frame slip."""
        far = float(np.linalg.norm(point - self.geo[bone].origin_world)) if bone in self.geo else 0.0
        if far > MAX_PIVOT_DISTANCE:
            self.sink.warning(f"{what} is {far:.0f} mm from bone '{bone}'", span,
                              f"'{keyword} (x, y, z) mm' is in the tibia frame (mm), e.g. a landmark")

    # -- data & studies -----------------------------------------------------------------------
    def lower_datasets(self) -> list[M.DataSet]:
        out = []
        for ds in self.res.datasets.values():
            cases = {}
            for case, proto, sp in ds.cases:
                if case in cases:
                    self.sink.error(f"data '{ds.name}': duplicate case '{case}'", sp)
                cases[case] = proto
            markers = [M.MarkerOffset(bone=b, rotation=_v(r), translation=_v(t)) for b, _sp, r, t in ds.marker_offsets]
            out.append(M.DataSet(name=ds.name, file=ds.file, cases=cases, span=_span(ds.span), marker_offsets=markers,
                                  zero_at=ds.zero_at, zero_load=ds.zero_load, zero_angle=ds.zero_angle,
                                  side=ds.side))
        return out

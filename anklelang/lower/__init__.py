"""Lowering: checked declarations -> the frozen IR (`anklelang.model.Model`), geometry resolved.

World frame = the ground bone's tibia frame.  All bone meshes share one file frame
(BodyParts3D), so every bone's mesh_to_world is the tibia transform followed by the
bone's own `offset` (given in the tibia frame).  Geometry problems found here (points
off the surface, toe longer than the fibers, open meshes) are reported as diagnostics
on the spec object that caused them.

One job per module: `bones`, `fibers` (sites, ligaments, IOM), `joints` (cartilage,
contacts), `protocols` (and data sets), `studies` (design variables, parameter table),
`blame` (errors at the override that caused them), `cache` (content-keyed geometry memo),
`convert` (IR value conversion).
"""
from __future__ import annotations

import math

import numpy as np

from anklelang import model as M
from anklelang.errors import DiagnosticSink
from anklelang.lower.blame import _BlameSink
from anklelang.lower.bones import _BoneGeo, _BonesMixin
from anklelang.lower.convert import _span
from anklelang.lower.fibers import _FibersMixin
from anklelang.lower.joints import _JointsMixin
from anklelang.lower.protocols import _ProtocolsMixin
from anklelang.lower.studies import _StudiesMixin, parameters_of
from anklelang.resolve import Resolved

__all__ = ["lower", "parameters_of"]


class _Lowering(_BonesMixin, _FibersMixin, _JointsMixin, _ProtocolsMixin, _StudiesMixin):
    def __init__(self, res: Resolved, sink: DiagnosticSink):
        self.res, self.sink = res, _BlameSink(sink, res)
        self.geo: dict[str, _BoneGeo] = {}
        self.bones: list[M.Bone] = []
        self.sites: dict[str, M.Site] = {}
        self.R0 = np.eye(3)


def lower(res: Resolved, sink: DiagnosticSink, source_file: str = "", source_hash: str = "") -> M.Model | None:
    """Build the Model; returns None if any error was reported (before or during lowering)."""
    if sink.has_errors:
        return None
    lw = _Lowering(res, sink)
    if not lw.lower_bones():
        return None
    lw.lower_sites()
    ligaments = lw.lower_ligaments()
    ioms = lw.lower_iom() if res.ioms else []
    layers = lw.lower_cartilage() if res.cartilage else []
    contacts = lw.lower_contacts(layers)
    protocols = lw.lower_protocols()
    datasets = lw.lower_datasets()
    params = parameters_of(res, {"ligament": ligaments, "iom": ioms, "cartilage": layers, "contact": contacts,
                                  "bone": lw.bones}, protocols)
    l0 = {f"ligament.{l.name}": l.l0 for l in ligaments}
    l0.update({f"iom.{m.name}": float(np.mean(m.fibers.rest_length)) for m in ioms})
    lw.shortest_fiber = {f"ligament.{l.name}": float(np.min(l.fibers.rest_length)) for l in ligaments}
    lw.shortest_fiber.update({f"iom.{m.name}": float(np.min(m.fibers.rest_length)) for m in ioms})
    studies = lw.lower_studies(params, l0)
    if sink.has_errors:
        return None
    materials = [M.MaterialCurve(name=m.name, strain=m.strain, stress=m.stress, density=m.density,
                                 span=_span(m.span))
                 for m in res.materials.values()]
    rate = _rate_dependence(res, protocols, lw.sink)
    gravity = None if res.model.gravity is None else M.Gravity(
        acceleration=tuple(float(x) for x in res.model.gravity), span=_span(res.model.gravity_span))
    return M.Model(rate_dependence=rate, gravity=gravity, name=res.model.name, title=res.model.title, side=res.model.side, source_file=source_file,
                   source_hash=source_hash, bones=lw.bones, ground=res.ground.name, sites=list(lw.sites.values()),
                   ligaments=ligaments, iom=ioms, materials=materials, cartilage=layers, contacts=contacts,
                   protocols=protocols, datasets=datasets, studies=studies, parameters=params)


def _rate_dependence(res: Resolved, protocols: list[M.Protocol], sink: DiagnosticSink) -> M.RateDependence | None:
    """The IR of the (single) rate_dependence block; a warning where a protocol's factor is floored."""
    decl = next(iter(res.rate_dependence.values()), None)
    if decl is None:
        return None
    rd = M.RateDependence(name=decl.name, reference_rate=decl.reference_rate, stiffening=decl.stiffening,
                          source=decl.source, span=_span(decl.span))
    for pr in protocols:
        rates = [ph.rotation.rate for ph in pr.phases if ph.rotation is not None]
        if rates and 1.0 + rd.stiffening * math.log(rates[-1] / rd.reference_rate) < M.RATE_FACTOR_FLOOR:
            sink.warning(f"protocol '{pr.name}' at {math.degrees(rates[-1]):g} deg/s: the rate_dependence "
                         f"stiffness factor 1 + {rd.stiffening:g} ln(rate / reference_rate) is below "
                         f"{M.RATE_FACTOR_FLOOR:g} and is floored there", decl.span)
    return rd

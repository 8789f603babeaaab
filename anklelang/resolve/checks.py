"""Cross-reference checks after reading: names, grounds, layers, contacts, data files, study paths."""
from __future__ import annotations

import math
import os

import numpy as np

from anklelang import ast as A
from anklelang.errors import DiagnosticSink, did_you_mean
from anklelang.resolve.decls import (FIBULA_LANDMARKS, RATE_TARGETS, RESPONSE_QUANTITIES, STUDY_OPTIONS, TIBIA_LANDMARKS,
                                     DataDecl, Resolved)
from anklelang.resolve.lookup import _check_landmark, _ref
from anklelang.resolve.protocol_checks import _check_protocol
from anklelang.resolve.schemas import table_of


MARKER_TURN_PLAUSIBLE_DEG = 45.0  # a misregistered cluster is off by degrees; diagnosis fits within 20
MARKER_SHIFT_PLAUSIBLE_MM = 200.0  # bone-pin marker arrays stand 50-150 mm off the bone

def _check_references(res: Resolved, sink: DiagnosticSink) -> None:
    d = res.defaults
    for r in res.rate_dependence.values():
        if r.name not in RATE_TARGETS:
            sink.error(f"unknown rate_dependence target '{r.name}'", r.span,
                       did_you_mean(r.name, RATE_TARGETS) or
                       "write `rate_dependence ligaments { ... }`: it applies to every ligament and IOM fiber")
    if d.cartilage_material is not None:
        _ref(sink, res.materials, d.cartilage_material, d.cartilage_material_span, "material")
    for m in res.materials.values():
        if m.strain and m.stress and len(m.strain) != len(m.stress):
            sink.error(f"material '{m.name}': strain has {len(m.strain)} values but stress has {len(m.stress)}", m.span)
        elif m.strain and len(m.strain) < 2:
            sink.error(f"material '{m.name}' needs at least two curve points", m.span)
    grounds = [b for b in res.bones.values() if b.ground]
    meant = [b for b in res.bones.values() if b.frame == "tibia"] if not grounds else []
    if res.bones and not grounds:
        first = meant[0] if len(meant) == 1 else next(iter(res.bones.values()))
        sink.error("no bone is marked 'ground' (the bone whose frame is the world)", first.span,
                   f"add 'ground' to bone '{first.name}' (it has 'frame tibia')" if len(meant) == 1 else
                   "add 'ground' and 'frame tibia' to the tibia block")
    for extra in grounds[1:]:
        sink.error(f"more than one ground bone ('{grounds[0].name}' and '{extra.name}')", extra.span,
                   f"one bone is the world frame (the tibia); remove 'ground' from '{extra.name}' and hold it in "
                   f"the protocols instead ('fix {extra.name}' in a phase)")
    for b in res.bones.values():
        if b.frame == "tibia" and not b.ground and not (len(meant) == 1 and b is meant[0]):
            sink.error(f"bone '{b.name}': 'frame tibia' is only for the ground bone", b.frame_span)
        if b.ground and b.frame != "tibia" and b is grounds[0]:  # an extra ground: its own error says it all
            sink.error(f"ground bone '{b.name}' needs 'frame tibia' (its frame is the world frame)", b.span)
        if b.ground and np.any(b.offset != 0):
            sink.error(f"ground bone '{b.name}' cannot have an offset", b.span)
        if b.ground and b.turn is not None:
            sink.error(f"ground bone '{b.name}' cannot have a turn (it defines the world frame)", b.turn.span)
        if b.frame == "landmark" and b.frame_landmark not in b.landmarks:
            sink.error(f"bone '{b.name}': frame uses unknown landmark '{b.frame_landmark}'", b.frame_span,
                       did_you_mean(b.frame_landmark, b.landmarks) or f"declare 'landmark {b.frame_landmark} auto'")
        if b.mesh and os.path.isdir(b.mesh):
            sink.error(f"mesh path is a directory, not a file: {b.mesh}", b.mesh_span, "name the mesh file itself")
        elif b.mesh and not os.path.isfile(b.mesh):
            sink.error(f"mesh file not found: {b.mesh}", b.mesh_span)
        elif b.mesh and not os.access(b.mesh, os.R_OK):
            sink.error(f"mesh file is not readable: {b.mesh}", b.mesh_span)
    _warn_shared_meshes(res, sink)
    for s in res.sites.values():
        if s.bone and _ref(sink, res.bones, s.bone, s.bone_span, "bone") and s.at and s.at.landmark:
            _check_landmark(res, sink, s.at, s.bone)
        bad = getattr(s, "unread", ())  # an along line that failed is reported at itself already
        if s.width > 0 and s.along is None and "along" not in bad:
            sink.error(f"site '{s.name}' has a width but no 'along' direction", s.span)
        if s.width2 > 0 and s.along2 is None and "along2" not in bad:
            sink.error(f"site '{s.name}' has width2 but no 'along2' direction", s.span)
        if s.along2 is not None and not s.width2 > 0 and "width2" not in bad:
            sink.warning(f"site '{s.name}': along2 has no effect without a width2 > 0 (the site spreads its fibers "
                         "along along2 over width2)", s.along2_span, "give 'width2 W mm' beside along2, or drop along2")
        if s.along is not None and s.along2 is not None and \
                float(np.linalg.norm(np.cross(s.along, s.along2))) < 1e-6 * float(np.linalg.norm(s.along)):
            sink.error(f"site '{s.name}': along2 is parallel to along, so the site has no second direction",
                       s.along2_span, "give along2 across along (e.g. perpendicular to it), or drop width2/along2")
    for l in res.ligaments.values():
        if l.origin:
            _ref(sink, res.sites, l.origin, l.origin_span, "site")
        if l.insertion:
            _ref(sink, res.sites, l.insertion, l.insertion_span, "site")
        if l.origin in res.sites and l.insertion in res.sites and \
                res.sites[l.origin].bone == res.sites[l.insertion].bone and res.sites[l.origin].bone:
            sink.error(f"ligament '{l.name}' joins bone '{res.sites[l.origin].bone}' to itself", l.span)
    for obj, kind in [(l, "ligament") for l in res.ligaments.values()] + [(m, "iom") for m in res.ioms.values()]:
        if "fibers" not in getattr(obj, "written", {"fibers": None}):  # the table default, 1, stood in silently
            sink.warning(f"{kind} '{obj.name}' has no 'fibers' line: it is modelled as one fiber", obj.span,
                         "write the fiber count, e.g. 'fibers 10' (the thesis uses 4 to 152 per bundle)")
    for m in res.ioms.values():
        for bone, sp in ((m.tibia, m.tibia_span), (m.fibula, m.fibula_span)):
            if bone:
                _ref(sink, res.bones, bone, sp, "bone")
        if m.tibia and m.tibia == m.fibula:
            sink.error(f"iom '{m.name}' joins bone '{m.tibia}' to itself", m.fibula_span,
                       "'tibia' and 'fibula' name the two bones the membrane connects")
    _check_auto_landmarks(res, sink)
    layers: dict[tuple[str, str], str] = {}
    for c in res.cartilage.values():
        if c.bone and c.opposing and (c.bone, c.opposing) in layers:
            sink.error(f"cartilage '{c.name}' is a second layer on '{c.bone}' facing '{c.opposing}' "
                       f"(the first is '{layers[(c.bone, c.opposing)]}')", c.span,
                       "one layer per bone and facing bone: the contact would stack both")
        layers.setdefault((c.bone, c.opposing), c.name)
        if c.bone:
            _ref(sink, res.bones, c.bone, c.bone_span, "bone")
        if c.opposing:
            _ref(sink, res.bones, c.opposing, c.opposing_span, "bone")
        if c.bone and c.bone == c.opposing:
            sink.error(f"cartilage '{c.name}' faces its own bone", c.opposing_span)
        if c.material is not None:
            _ref(sink, res.materials, c.material, c.material_span, "material")
        elif d.cartilage_material is None:
            sink.error(f"cartilage '{c.name}' has no material and defaults.cartilage_material is not set", c.span)
        if c.thickness is not None and c.thickness.value > c.max_thickness:
            sink.error(f"cartilage '{c.name}': thickness {c.thickness.value:g} mm exceeds max_thickness "
                       f"{c.max_thickness:g} mm", c.thickness.span)
        _check_layer_sizes(c, sink)
    pairs: dict[frozenset, str] = {}
    broken_near: set[str] = set()  # bones a rejected contact names (every bone if it names none)
    for c in res.contacts.values():
        for bone, sp in c.bones:
            _ref(sink, res.bones, bone, sp, "bone")
        known = {b for b, _ in c.bones if b in res.bones}
        if len(c.bones) != 2 or len(known) != 2:
            broken_near |= known or set(res.bones)
        if len(c.bones) == 2 and c.bones[0][0] == c.bones[1][0]:
            sink.error(f"contact '{c.name}' is between a bone and itself", c.bones[1][1])
        elif len(c.bones) == 2:
            pair = frozenset(b for b, _ in c.bones)
            if pair in pairs:
                sink.error(f"contact '{c.name}' is between the same bones as contact '{pairs[pair]}'", c.bones[0][1],
                           "one contact per pair of bones (a second one would double the contact forces)")
            pairs.setdefault(pair, c.name)
    for c in res.cartilage.values():
        follow_on = c.bone in broken_near or c.opposing in broken_near  # the rejected contact was meant for it
        if c.bone in res.bones and c.opposing in res.bones and c.bone != c.opposing and not follow_on and \
                frozenset((c.bone, c.opposing)) not in pairs:
            sink.warning(f"cartilage '{c.name}' on '{c.bone}' facing '{c.opposing}' is used by no contact: no contact "
                         f"is between {c.bone} and {c.opposing}", c.span,
                         f"add `contact NAME {{ between {c.bone}, {c.opposing} }}` or remove the layer")
    _warn_unattached(res, sink)
    for p in res.protocols.values():
        _check_protocol(res, sink, p)
    for ds in res.datasets.values():
        if ds.file and os.path.isdir(ds.file):
            sink.error(f"data path is a directory, not a file: {ds.file}", ds.file_span, "name the CSV file itself")
        elif ds.file and not os.path.isfile(ds.file):
            sink.error(f"data file not found: {ds.file}", ds.file_span)
        elif ds.file:
            _check_recordings(res, ds, sink)
        for case, proto, sp in ds.cases:
            _ref(sink, res.protocols, proto, sp, "protocol")
        _check_marker_offsets(res, ds, sink)
        if ds.zero_at is not None and ds.zero_at != "last_phase_start":
            _check_zero_at(res, ds, sink)
    for st in res.studies.values():
        for name, sp in st.protocols:
            _ref(sink, res.protocols, name, sp, "protocol")
        if st.data is not None:
            _ref(sink, res.datasets, st.data[0], st.data[1], "data set")
        for r, sp in st.responses:
            bone, _, q = r.partition(".")
            if not q:
                sink.error(f"response '{r}' needs a quantity: BONE.QUANTITY", sp,
                           f"e.g. '{r}.yaw'; quantities: {', '.join(RESPONSE_QUANTITIES)}")
                continue
            if _ref(sink, res.bones, bone, sp, "bone") and q not in RESPONSE_QUANTITIES:
                sink.error(f"unknown response quantity '{q}' in '{r}'", sp,
                           did_you_mean(q, RESPONSE_QUANTITIES) or f"quantities: {', '.join(RESPONSE_QUANTITIES)}")
            elif res.ground is not None and bone == res.ground.name:
                sink.warning(f"response '{r}' is of the ground bone '{bone}', which never moves: it is 0 in every "
                             "sample", sp, "responses are motions relative to the ground; name a bone that moves")
        _check_study_options(st, sink)
        from anklelang.params import check_vary
        for item in st.vary:
            local = DiagnosticSink()
            check_vary(res, item, local)
            for d in local.items:
                _vary_diagnostic(res, st, item, d, sink)
        kind_read = "kind" not in getattr(st, "unread", ())  # else st.kind is the table default, not the user's
        if kind_read and st.kind in ("optimization", "evaluation"):
            _check_compared_protocols(res, st, sink)
        if st.kind in ("sensitivity", "optimization") and not st.vary and not st.vary_written:
            sink.error(f"{st.kind} study '{st.name}' needs 'vary'", st.span)
        if kind_read and st.kind in ("evaluation", "diagnosis") and st.vary:
            sink.warning(f"study '{st.name}' is {'an' if st.kind[0] in 'aeio' else 'a'} {st.kind} study: 'vary' is "
                         "read by sensitivity and optimization studies only, so it is ignored", st.vary[0].span,
                         "drop the line, or make the study `kind optimization` to fit those parameters")
        if kind_read and st.kind in ("optimization", "evaluation") and st.responses:  # they compare every recorded row
            sink.warning(f"study '{st.name}' is {'an' if st.kind[0] in 'aeio' else 'a'} {st.kind} study: 'responses' "
                         "is read by sensitivity studies only (this one compares every row its data records), so it "
                         "is ignored", st.responses[0][1], "drop the line; to compare fewer channels, give a data "
                         "file with only those rows")
        if st.kind == "sensitivity" and len(st.protocols) > 1:  # the runner reads responses from the first only
            first, (name, sp) = st.protocols[0][0], st.protocols[1]
            sink.warning(f"sensitivity study '{st.name}' reads its responses from its first protocol, '{first}'; "
                         f"protocol '{name}' is never run", sp,
                         f"write one sensitivity study per protocol (a second study block for '{name}')")
        if st.kind == "sensitivity" and st.responses and not st.protocols:
            sink.error(f"sensitivity study '{st.name}' needs 'protocol' (the protocol its responses are read from)",
                       st.span, "add e.g. 'protocol ER30'")


def _check_compared_protocols(res: Resolved, st, sink) -> None:
    """An optimization or evaluation compares the runs of its `protocols` with the data's cases mapped to them:
    without data it cannot run, and without protocols (or with one no case maps to) it compared nothing
    (an evaluation wrote empty tables, exit 0)."""
    verb = "fit against" if st.kind == "optimization" else "compare with"
    if st.data is None:
        sink.error(f"{st.kind} study '{st.name}' needs 'data' to {verb}", st.span, "add e.g. 'data NAME' (a data block)")
        return
    ds = res.datasets.get(st.data[0])
    mapped = {proto: case for case, proto, _sp in ds.cases} if ds is not None else None
    if not st.protocols:
        some = f" (data '{ds.name}' maps {', '.join(mapped)})" if mapped else ""
        sink.error(f"{st.kind} study '{st.name}' names no 'protocols' to {verb} data '{st.data[0]}'", st.span,
                   f"add 'protocols P1, P2' naming protocols the data's `case` lines map to{some}")
        return
    for name, sp in st.protocols:
        if mapped is not None and name in res.protocols and name not in mapped:
            sink.error(f"{st.kind} study '{st.name}': data '{ds.name}' has no case for protocol '{name}'", sp,
                       f"add `case CASE -> {name}` to data '{ds.name}', or drop the protocol"
                       + (f" (its cases map to {', '.join(mapped)})" if mapped else ""))


def _check_layer_sizes(c, sink) -> None:
    """`residual` (the gap an automatic layer pair leaves) and `max_thickness` that the layer cannot honour."""
    from anklelang.geometry.cartilage import MIN_THICKNESS

    at = getattr(c, "written", {})
    if "max_thickness" in at and c.max_thickness < MIN_THICKNESS:
        sink.error(f"cartilage '{c.name}': max_thickness {c.max_thickness:g} mm is below the thinnest automatic "
                   f"layer ({MIN_THICKNESS:g} mm)", at["max_thickness"],
                   f"give at least {MIN_THICKNESS:g} mm (articular cartilage is about 1 to 2.5 mm), or remove the layer")
    if "residual" not in at:
        return
    if c.thickness is not None:
        sink.warning(f"cartilage '{c.name}': 'residual' is read only with 'thickness auto'; this layer is "
                     f"{c.thickness.value:g} mm thick everywhere, so the residual is ignored", at["residual"],
                     "drop the residual line, or write 'thickness auto' to close the gap to it")
    elif c.residual >= c.max_thickness:
        sink.error(f"cartilage '{c.name}': residual {c.residual:g} mm is not below max_thickness "
                   f"{c.max_thickness:g} mm", at["residual"],
                   "the residual is the gap the layers leave once they close the joint (the thesis closes gaps to "
                   "< 0.2 mm, e.g. 'residual 0.1 mm'); check the value and its unit")


def _check_reached(res: Resolved, ds: DataDecl, records, sink) -> None:
    """A recording at an input angle its protocol never reaches cannot be compared (the read-out fails)."""
    import math

    from anklelang.data import angle_reached

    protocol = {case: proto for case, proto, _sp in ds.cases}
    for r in records:
        p = res.protocols.get(protocol.get(r.case, ""))
        if p is None or p.read_errors:  # its rejected statement is the error to fix, not every recording
            continue
        turns = [math.degrees(ph.rotation.angle) for ph in p.phases if ph.rotation is not None]
        if not angle_reached(turns, r.input_angle_deg):
            reach = (f"its rotate phases run {', '.join(f'0 to {a:g}' for a in turns)} deg" if turns
                     else "it rotates nothing: its input angle is 0")
            sink.error(f"case {r.case} at {r.input_angle_deg:g} deg: protocol '{p.name}' never reaches that input "
                       f"angle ({reach})", A.Span(ds.file, r.line, r.col("input_angle_deg")),
                       "input_angle_deg is the rotation of the protocol's rotate phase at which the value was "
                       "measured; check the angle, its sign, or the case's protocol")


def _check_marker_offsets(res: Resolved, ds: DataDecl, sink) -> None:
    """A marker frame applies to a recorded moving bone; of two for one bone the last applies (readout)."""
    seen: dict[str, A.Span] = {}
    for bone, bsp, rot, tr in ds.marker_offsets:
        if not _ref(sink, res.bones, bone, bsp, "bone"):
            continue
        turn = float(np.degrees(np.linalg.norm(rot)))
        if turn > 180.0 + 1e-9:  # exactly half a turn survives the degree-radian round trip
            sink.error(f"data '{ds.name}': marker_offset {bone} rotation turns {turn:g} deg; a rotation vector "
                       "turns at most 180 deg (a longer one is the same rotation the other way)", bsp,
                       "give the rotation vector (rx, ry, rz) deg whose length is the turn, at most 180 deg")
        elif turn > MARKER_TURN_PLAUSIBLE_DEG:
            sink.warning(f"data '{ds.name}': marker_offset {bone} rotation turns {turn:g} deg, more than a "
                         f"misregistered marker frame does (above {MARKER_TURN_PLAUSIBLE_DEG:g} deg)", bsp,
                         "check the units and that the recorded frame is this bone's")
        shift = float(np.linalg.norm(tr))
        if shift > MARKER_SHIFT_PLAUSIBLE_MM:
            sink.warning(f"data '{ds.name}': marker_offset {bone} translation is {shift:g} mm from the bone's "
                         f"origin, farther than a marker mount stands (above {MARKER_SHIFT_PLAUSIBLE_MM:g} mm)", bsp,
                         "check the units (mm) and the frame (the bone's, in the tibia frame)")
        if res.ground is not None and bone == res.ground.name:
            sink.error(f"data '{ds.name}': marker_offset of the ground bone '{bone}' is never applied: the "
                       "recordings are motions relative to it", bsp, "give the marker frame of the bone whose "
                       "recorded motion is off")
        elif bone in seen:  # readout keeps the last (an appended diagnosis result replaces an older line)
            sink.warning(f"data '{ds.name}': a second marker_offset for '{bone}' replaces the one at line "
                         f"{seen[bone].line}; only this one applies", bsp, "delete the older line (or combine them)")
        seen[bone] = bsp


def _warn_unattached(res: Resolved, sink) -> None:
    """A moving bone no ligament, IOM or contact names has no stiffness at all: a protocol that leaves it
    free cannot hold it (the static driver only regularises it, the dynamic one lets it fall)."""
    joined = {res.sites[x].bone for l in res.ligaments.values() for x in (l.origin, l.insertion) if x in res.sites}
    joined |= {b for m in res.ioms.values() for b in (m.tibia, m.fibula)}
    joined |= {b for c in res.contacts.values() for b, _sp in c.bones}
    for b in res.bones.values():
        if b.ground or b.name in joined or not res.protocols:
            continue
        first = [{d for op in p.phases[0].ops if op.bone == b.name and op.state == "fixed" for d in op.dofs}
                 for p in res.protocols.values() if p.phases]
        if any(len(f) < 6 for f in first):
            sink.warning(f"bone '{b.name}' is joined to no other bone (no ligament, IOM or contact names it): "
                         "a protocol that leaves it free has nothing to hold it", b.span,
                         f"add its ligaments or a contact, or 'fix {b.name}' in the protocols")


def _warn_shared_meshes(res: Resolved, sink) -> None:
    """Two bones from one mesh file (a copy-paste slip) sit inside each other."""
    first: dict[str, str] = {}
    for b in res.bones.values():
        if not b.mesh or not os.path.isfile(b.mesh):
            continue
        key = os.path.realpath(b.mesh)
        if key in first:
            sink.warning(f"bone '{b.name}' uses the same mesh file as bone '{first[key]}': {b.mesh}", b.mesh_span,
                         "each bone needs its own mesh; two bones from one mesh overlap entirely")
        first.setdefault(key, b.name)


def _check_study_options(st, sink) -> None:
    """An option the study's runner does not read (a typo, or another kind's option) would be ignored."""
    if "kind" in getattr(st, "unread", ()):  # the kind is wrong or missing (an error already): no kind to judge by
        return
    read = STUDY_OPTIONS.get(st.kind, ())
    for key, sp in st.option_spans.items():
        if key in read:
            continue
        kinds = [k for k, opts in STUDY_OPTIONS.items() if key in opts]
        if kinds:
            sink.warning(f"option '{key}' is read by {' and '.join(kinds)} studies only; study '{st.name}' is "
                         f"{'an' if st.kind[0] in 'aeio' else 'a'} {st.kind} study, so it is ignored", sp)
        else:
            every = sorted({o for opts in STUDY_OPTIONS.values() for o in opts})
            sink.warning(f"unknown option '{key}' in study '{st.name}': nothing reads it", sp,
                         did_you_mean(key, every) or f"the {st.kind} study reads: {', '.join(read) or 'no options'}")


def _vary_diagnostic(res: Resolved, st, item, d, sink) -> None:
    """Pass on a `vary` diagnostic; "no design range" for a value an override set (which drops the
    old `design` range) is put at that override, naming the study."""
    import re
    m = re.match(r"'(\w+)\.(\w+)\.(\w+)' has no design range to vary over$", d.message)
    table = table_of(m.group(1)) if m else None
    decl = getattr(res, table, {}).get(m.group(2)) if table else None
    lines = (getattr(decl, "overridden", None) or {}).get(m.group(3)) if decl is not None else None
    if not lines:
        sink._add(d.severity, d.message, A.Span(d.file, d.line, d.col) if d.line else None, d.hint)
        return
    a = lines[0]
    at = getattr(decl, "defined_at", None)
    where = f"{os.path.basename(at.file)}:{at.line}" if at is not None else "?"
    sink.error(f"{d.message}: the override of {m.group(1)} '{m.group(2)}' (defined at {where}) sets "
               f"'{m.group(3)}' without a design range, and study '{st.name}' varies it at "
               f"{os.path.basename(item.span.file)}:{item.span.line}", a.terms[0].span if a.terms else a.span,
               f"repeat the range in the override ('{m.group(3)} VALUE design [lo, hi]') or write bounds "
               "after the path in the study")


def _check_auto_landmarks(res: Resolved, sink) -> None:
    """`landmark NAME auto` only where its rule means something (it would find *a* point on any mesh)."""
    if res.ground is None:
        return  # reported already; every bone would be "not the tibia"
    # the fibula is the bone an `iom` block names as its fibula; without an iom, lower.py checks the
    # mesh instead (a long, thin bone lateral of the tibia: _fibula_shape)
    fibulas = {m.fibula: m.name for m in res.ioms.values() if m.fibula in res.bones}
    for b in res.bones.values():
        for name, lm in b.landmarks.items():
            if lm.point is not None:
                continue
            hint = f"give its point in mesh coordinates: landmark {name} (x, y, z) mm"
            is_ground = b.name == res.ground.name  # a second 'ground' is reported by itself
            if name in TIBIA_LANDMARKS and not is_ground:
                where = f"the tibia (the ground bone, '{res.ground.name}')"
            elif name in FIBULA_LANDMARKS and is_ground:
                where = "the fibula"
            elif name in FIBULA_LANDMARKS and fibulas and b.name not in fibulas:
                fib, iom = next(iter(fibulas.items()))
                where = f"the fibula (the bone iom '{iom}' names as its fibula, '{fib}')"
                hint = f"put `landmark {name} auto` on bone '{fib}', or {hint}"
            else:
                continue
            sink.error(f"bone '{b.name}': '{name}' is a landmark of {where}; it cannot be found automatically "
                       f"on '{b.name}'", lm.span, hint)


def _check_recordings(res: Resolved, ds: DataDecl, sink) -> None:
    """A malformed recordings CSV is reported now, at its file:line, not when a study reads it; so are
    rows naming a bone (or, for `force`, a ligament) the spec does not have, and rows no case reads."""
    from anklelang.data import RecordingError, load_recordings

    fix = (f"fix this line of the recordings that data '{ds.name}' reads "
           f"({os.path.basename(ds.file_span.file)}:{ds.file_span.line}); the format is in docs/studies.md")
    try:
        records = load_recordings(ds.file)
    except RecordingError as exc:
        if exc.line:
            sink.error(exc.detail, A.Span(str(exc.path), exc.line, exc.col), fix)
        else:
            sink.error(f"data '{ds.name}': {exc}", ds.file_span)
        return
    for r in records:
        names, what = ((res.ligaments.keys() | res.ioms.keys(), "ligament or iom") if r.quantity == "force"
                       else (res.bones.keys(), "bone"))
        if names and r.bone not in names:
            sink.error(f"unknown {what} '{r.bone}' in column 'bone' ({r.quantity} of case {r.case})",
                       A.Span(ds.file, r.line, r.col("bone")), " ".join(filter(None, (did_you_mean(r.bone, names), fix))))
        elif res.ground is not None and r.bone == res.ground.name and r.quantity != "moment":
            sink.error(f"{r.bone} {r.quantity} of case {r.case}: '{r.bone}' is the ground bone; the results have no "
                       "motion of it to compare", A.Span(ds.file, r.line, r.col("bone")), "kinematics are of each bone relative "
                       "to the ground (tibia) frame; record the bone that moves")
    _check_mirror(res, ds, records, sink)
    mapped = {case for case, _p, _sp in ds.cases}
    # a case another data block maps from the same file is read (e.g. the same recordings against a variant's protocol)
    same_file = [o for o in res.datasets.values() if o is not ds and o.file
                 and os.path.realpath(o.file) == os.path.realpath(ds.file)]
    read_elsewhere = {case for o in same_file for case, _p, _sp in o.cases}
    _check_reached(res, ds, records, sink)
    if not records:
        sink.warning(f"data '{ds.name}': {ds.file} has a header but no recordings", ds.file_span,
                     "a study or diagnosis fitting this data set has nothing to fit")
    elif not ds.cases:
        sink.warning(f"data '{ds.name}' maps no case to a protocol; its recordings are not used", ds.span,
                     f"add e.g. `case {records[0].case} -> PROTOCOL`")
    else:
        recorded = {r.case for r in records}
        for case, _proto, sp in ds.cases:
            # a case the file does not record yet is allowed (a template for recordings to be supplied, like
            # mait743L's); one that is a near-miss of a recorded case is a typo that would compare nothing
            typo = did_you_mean(case, sorted(recorded - mapped)) if case not in recorded else ""
            if typo:
                sink.warning(f"data '{ds.name}': case '{case}' has no recordings in {os.path.basename(ds.file)}, "
                           "so its protocol would be compared with nothing", ds.case_spans.get(case, sp), typo)
        unread = sorted(recorded - mapped - read_elsewhere)
        if unread:
            sink.warning(f"data '{ds.name}': recorded case(s) {', '.join(unread)} in {os.path.basename(ds.file)} "
                         "have no `case` line, so nothing reads them", ds.span,
                         f"add `case {unread[0]} -> PROTOCOL` (or drop the rows)")


def _check_mirror(res, ds, records, sink) -> None:
    """Recordings of the other foot (`side`) are mirrored when read; a moment row about an axis with no
    mirror image is an error at its CSV line now, not when a study reads it."""
    from anklelang.data_side import MirrorError, mirror_records, needs_mirror

    model_side = res.model.side if res.model is not None else "right"
    if not needs_mirror(model_side, ds.side):
        return
    axes = {}
    for case, proto, _sp in ds.cases:
        p = res.protocols.get(proto)
        rots = [ph.rotation for ph in (p.phases if p is not None else []) if ph.rotation is not None]
        axes[case] = tuple(rots[-1].axis) if rots else None
    try:
        mirror_records(records, axes)
    except MirrorError as exc:
        r = exc.record
        sink.error(str(exc), A.Span(ds.file, r.line, r.col("quantity")),
                   f"data '{ds.name}' says side {ds.side} (the model is {model_side}); record that case's moment "
                   "about X or an axis in the Y-Z plane, or compare it on a model of that side")


def _check_zero_at(res, ds, sink) -> None:
    """`zero_at PHASE [at LOAD | ANGLE]`: every mapped protocol passes the pose (a phase before its last, or
    for a part-way tare any phase that ramps that load or turns through that angle)."""
    part = ds.zero_load is not None or ds.zero_angle is not None
    for case, proto, _sp in ds.cases:
        p = res.protocols.get(proto)
        if p is None:
            continue
        names = [ph.name for ph in p.phases]
        if ds.zero_at not in (names if part else names[:-1]):
            sink.error(f"zero_at {ds.zero_at}: protocol {proto!r} (case {case}) has no phase {ds.zero_at!r}"
                       + ("" if part else " before its last"), ds.zero_span,
                       "name a phase every mapped protocol passes through, or use last_phase_start")
            continue
        if not part:
            continue
        i = names.index(ds.zero_at)
        ph = p.phases[i]
        if ds.zero_load is not None:
            new = _ramped_loads(p, i)
            steps = _load_steps(ph)
            if not new:
                sink.error(f"zero_at {ds.zero_at} at {ds.zero_load:g} N: phase {ds.zero_at!r} of protocol {proto!r} "
                           f"(case {case}) ramps no load", ds.zero_value_span,
                           "a tare by load names the phase whose load ramps (the preload); a rotation's by angle")
            elif ds.zero_load > max(new) * (1 + 1e-9):
                sink.error(f"zero_at {ds.zero_at} at {ds.zero_load:g} N: the load of phase {ds.zero_at!r} of protocol "
                           f"{proto!r} (case {case}) ramps to {max(new):g} N only", ds.zero_value_span,
                           f"give a load up to {max(new):g} N (at {max(new):g} N write 'zero_at {ds.zero_at}')")
            elif ds.zero_load < max(new) / steps * (1 - 1e-9):
                sink.warning(f"zero_at {ds.zero_at} at {ds.zero_load:g} N is before the first of the phase's "
                             f"{steps} load steps ({max(new) / steps:.4g} N) in protocol {proto!r}: the "
                             "pose is interpolated from the unloaded start, where the bones have not seated yet",
                             ds.zero_value_span, f"raise 'steps' of phase {ds.zero_at!r} so a step lands at or "
                             f"below {ds.zero_load:g} N")
        else:
            ang = ph.rotation.angle if ph.rotation is not None else None
            deg = math.degrees(ds.zero_angle)
            if ang is None:
                sink.error(f"zero_at {ds.zero_at} at {deg:g} deg: phase {ds.zero_at!r} of protocol {proto!r} "
                           f"(case {case}) rotates nothing", ds.zero_value_span,
                           "a tare by angle names a rotate phase; one by load the phase whose load ramps")
            elif ds.zero_angle * ang < 0 or abs(ds.zero_angle) > abs(ang) * (1 + 1e-9):
                sink.error(f"zero_at {ds.zero_at} at {deg:g} deg: phase {ds.zero_at!r} of protocol {proto!r} "
                           f"(case {case}) turns from 0 to {math.degrees(ang):g} deg", ds.zero_value_span,
                           f"give an angle between 0 and {math.degrees(ang):g} deg, with the phase's sign")


def _ramped_loads(p, i: int) -> list[float]:
    """The forces of the loads that ramp in phase i of protocol `p`: its own loads, less one that states again
    the load its bone already carries (lower/protocols.py carries a bone's last load on, and the static driver
    and readout.ramped_load ramp only a load that differs from the one before)."""
    def same(a, b) -> bool:
        return (a is not None and a.force == b.force and np.array_equal(a.direction, b.direction)
                and _point_key(a.at) == _point_key(b.at))

    on = {}
    for ph in p.phases[:i]:
        for ld in ph.loads:
            on[ld.bone] = ld
    return [ld.force for ld in p.phases[i].loads if not same(on.get(ld.bone), ld)]


def _point_key(at) -> tuple | None:
    if at is None:
        return None
    return (None if at.point is None else tuple(np.asarray(at.point, float)), at.landmark, tuple(np.asarray(at.offset, float)))


def _load_steps(ph) -> int:
    """The static driver's load steps of a phase: lower/protocols.py's defaults (a rotation one per degree, a
    ramp 5) and backends/dart/rows.phase_steps (a hold in one step, whatever its 'steps')."""
    if ph.rotation is not None:
        return ph.steps or max(1, math.ceil(abs(math.degrees(ph.rotation.angle))))
    if ph.hold is not None:
        return 1
    return ph.steps or 5

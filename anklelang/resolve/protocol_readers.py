"""Attribute readers of the protocol, phase, data, rate_dependence and study blocks."""
from __future__ import annotations

import math

import numpy as np

from anklelang import ast as A
from anklelang import units as U
from anklelang.errors import did_you_mean
from anklelang.dofs import DOF_NAMES
from anklelang.resolve.decls import (MAX_ROTATION_DEG, OPTIMIZATION_METHODS, STIFFENING_RANGE, STUDY_INT_OPTIONS,
                                     STUDY_KINDS, DofOp, LoadDecl, PointRef, RotationDecl, VaryItem)
from anklelang.resolve.readers import _direction, _file, _name, _once, _plausible, _point_ref, _positive, _q
from anklelang.schema import Bad, Terms


# protocol / phase
def _dof_list(t: Terms, required: bool) -> list[int]:
    dofs: list[int] = []
    while t.peek_word():
        w = t.word()
        if w.text == "all":
            dofs.extend(range(6))
        elif w.text in DOF_NAMES:
            dofs.append(DOF_NAMES.index(w.text))
        else:
            raise Bad(f"unknown degree of freedom '{w.text}'", w.span,
                      did_you_mean(w.text, DOF_NAMES + ("all",)) or "DOFs are tx ty tz rx ry rz or all")
    if not dofs:
        if required:
            raise Bad(f"'{t.key}' needs the DOFs to prescribe (tx ty tz rx ry rz)", t._end_span())
        dofs = list(range(6))
    return dofs


def _dof_op(state: str, required: bool):
    def f(c, o, t, a):
        bone, bsp = _name(t, "a bone name")
        o.ops.append(DofOp(state, bone, bsp, _dof_list(t, required), a.span))
    return f


def _phase_load(c, o, t, a):
    bone, bsp = _name(t, "a bone name")
    force, fsp = t.quantity(U.FORCE, "a force, e.g. 136.1 N")
    _positive(force, fsp, "load magnitude", True)
    _plausible(c, force, fsp, "load", "load")
    direction, at = None, None
    given: set[str] = set()
    while not t.done():
        kw = t.keyword(("direction", "at"))
        _once(kw, given, "load")
        if kw.text == "direction":
            direction, _ = _direction(t)
        else:
            at = _point_ref(t)
    if direction is None:
        raise Bad("'load' needs 'direction (x, y, z)'", t._end_span())
    o.loads.append(LoadDecl(bone, bsp, force, direction, a.span, at))


def _phase_rotate(c, o, t, a):
    o.rotate_written = True  # a bad rotate line is reported once, not again as 'nothing drives it'
    if o.rotation is not None:
        raise Bad("a phase can have only one 'rotate'", a.span)
    bone, bsp = _name(t, "a bone name")
    axis = axis_span = through = angle = rate = None
    through_world, frame = True, "tibia"
    given: set[str] = set()
    while not t.done():
        kw = t.keyword(("about", "through", "angle", "rate", "frame"))
        _once(kw, given, "rotate")
        if kw.text == "about":
            axis, axis_span = _direction(t, "an axis (x, y, z)")
        elif kw.text == "through":
            if t.peek_word("landmark"):
                through, through_world = _point_ref(t), False
            else:
                v, sp = t.vector(U.LENGTH, "a point (x, y, z) mm (tibia frame) or 'landmark BONE.NAME'")
                through, through_world = PointRef(sp, point=v), True
        elif kw.text == "angle":
            angle, asp = t.quantity(U.ANGLE, "an angle, e.g. 30 deg")
            _rotation_angle(t, angle, asp)
        elif kw.text == "rate":
            rate, rsp = t.quantity(U.ANGULAR_VELOCITY, "a rate, e.g. 10 deg/s")
            _positive(rate, rsp, "rotation rate", False, " deg/s", math.degrees(rate))
            _plausible(c, rate, rsp, "rotation rate", "rate")
        else:
            frame = t.keyword(("tibia", "body")).text
    for val, word in ((axis, "about (x, y, z)"), (angle, "angle A deg"), (rate, "rate R deg/s")):
        if val is None:
            raise Bad(f"'rotate' needs '{word}'", t._end_span())
    o.rotation = RotationDecl(bone, bsp, axis, axis_span, through, through_world, angle, rate, frame, a.span)


def _rotation_angle(t: Terms, angle: float, span: A.Span) -> None:
    if angle == 0:
        raise Bad("rotation angle is 0: the phase would rotate nothing", span,
                  "give the angle to rotate through, e.g. 'angle 30 deg' (a phase without motion: 'hold T s')")
    if abs(math.degrees(angle)) > MAX_ROTATION_DEG:
        unit = t.terms[t.i - 1].text if isinstance(t.terms[t.i - 1], A.Word) else ""
        raise Bad(f"rotation angle {math.degrees(angle):g} deg is more than half a turn", span,
                  "did you mean 'deg'? (the value is in radians)" if unit == "rad" else
                  f"an ankle rotation is at most {MAX_ROTATION_DEG:g} deg")


def _phase_duration(c, o, t, a):
    o.duration, o.duration_span = _q(U.TIME, "duration")(t), t.terms[0].span
    _plausible(c, o.duration, o.duration_span, "duration", "duration")
def _phase_hold(c, o, t, a):
    sp = t.terms[0].span if t.terms else a.span
    o.hold = _q(U.TIME, "hold time")(t)
    _plausible(c, o.hold, sp, "hold time", "duration")
def _phase_steps(c, o, t, a):
    n, sp = t.integer("a step count")
    if n < 1:
        raise Bad(f"steps must be >= 1, got {n}", sp)
    _plausible(c, n, sp, "steps", "steps")
    o.steps = n


# data
def _data_file(c, o, t, a): o.file, o.file_span = _file(c, t, "file", "CSV file", "CSV file")
def _data_case(c, o, t, a):
    case, csp = _name(t, "a data case name")
    t.symbol("->")
    proto, psp = _name(t, "a protocol name")
    for earlier, to, esp in o.cases:
        if earlier == case:  # the comparison reads one protocol per case: the first mapping would be dropped
            raise Bad(f"case '{case}' is already mapped to protocol '{to}' (line {esp.line})", a.span,
                      "one protocol per recorded case in a data block; to compare the same recordings with "
                      "another protocol, write a second data block with the same file")
    o.cases.append((case, proto, psp))
    o.case_spans[case] = csp


def _data_marker(c, o, t, a):
    """`marker_offset BONE rotation (rx, ry, rz) deg [translation (x, y, z) mm]`."""
    bone, bsp = _name(t, "a bone name")
    rot, tr = np.zeros(3), np.zeros(3)
    seen = False
    while not t.done():
        kw = t.keyword(("rotation", "translation"))
        seen = True
        if kw.text == "rotation":
            rot, _ = t.vector(U.ANGLE)
        else:
            tr, _ = t.vector(U.LENGTH)
    if not seen:
        raise Bad("'marker_offset' needs 'rotation (rx, ry, rz) deg' and/or 'translation (x, y, z) mm'",
                  t._end_span())
    o.marker_offsets.append((bone, bsp, rot, tr))


def _data_side(c, o, t, a):
    """`side left | right`: the foot the recordings are of (mirrored into the model's side: data_side.py)."""
    kw = t.keyword(("right", "left"))
    o.side, o.side_span = kw.text, kw.span


ZERO_AT_HINT = ("e.g. 'zero_at preload at 50 N' (tared where the preload's ramp reached 50 N) or "
                "'zero_at dorsiflex at -10 deg' (tared 10 deg into a -20 deg dorsiflexion)")


def _data_zero(c, o, t, a):
    """`zero_at PHASE | last_phase_start [at LOAD N | at ANGLE deg]`: the pose at which the laboratory
    zeroed its channels: the end of the phase, or part-way through it (checks.py: the phase reaches it)."""
    o.zero_at, o.zero_span = _name(t, "a phase name (the recordings were zeroed at its end) or last_phase_start")
    if t.done():
        return
    t.keyword(("at",), "'at' and a load or an angle")
    n = t.peek()
    u = t.peek(1)
    if not isinstance(n, A.Number) or not (isinstance(u, A.Word) and U.is_unit(u.text)):
        raise Bad("'zero_at PHASE at' needs a load (N) or an angle (deg) with its unit", n.span if n else t._end_span(),
                  ZERO_AT_HINT)
    dim = U.parse_unit(u.text).dim
    if dim not in (U.FORCE, U.ANGLE):
        raise Bad(f"'zero_at PHASE at' takes a load or an angle, got {U.dim_name(dim)} ('{u.text}')", u.span,
                  ZERO_AT_HINT)
    if o.zero_at == "last_phase_start":
        raise Bad("last_phase_start is a pose, not a phase: 'at' needs the name of the phase the tare is in",
                  n.span, ZERO_AT_HINT)
    v, sp = t.quantity(dim)
    if dim == U.FORCE and not v > 0:
        raise Bad(f"the tare load must be > 0 N, got {n.text} {u.text}", sp,
                  "at 0 N nothing is ramped yet: zero at the end of the phase before, or leave zero_at out")
    if dim == U.ANGLE and v == 0:
        raise Bad(f"the tare angle must not be 0, got {n.text} {u.text}", sp,
                  "0 deg into a rotation is the end of the phase before it: write 'zero_at PHASE_BEFORE'")
    if dim == U.FORCE:
        o.zero_load = v
    else:
        o.zero_angle = v
    o.zero_value_span = sp


# rate_dependence
def _rate_reference(c, o, t, a):
    v, sp = t.quantity(U.ANGULAR_VELOCITY, "a rate, e.g. 10 deg/s")
    if not math.isfinite(v) or v <= 0:
        raise Bad(f"reference_rate must be > 0, got {math.degrees(v):g} deg/s", sp)
    o.reference_rate = v
def _rate_stiffening(c, o, t, a):
    n = t.number("a number, e.g. 0.12")
    u = t.peek()
    if isinstance(u, A.Word):
        raise Bad(f"'stiffening' is a plain number and takes no unit, got '{u.text}'", u.span,
                  "fiber stiffness x (1 + stiffening * ln(rate / reference_rate)), e.g. 'stiffening 0.12'")
    lo, hi = STIFFENING_RANGE
    if not lo <= n.value <= hi:
        raise Bad(f"stiffening {n.text} is outside the sane range [{lo:g}, {hi:g}]", n.span,
                  "ligaments stiffen by a few to ~30 % per e-fold of the rate (stiffening 0.02-0.3)")
    o.stiffening = float(n.value)
def _rate_source(c, o, t, a): o.source = t.string().value


# study
def _study_kind(c, o, t, a): o.kind = t.keyword(STUDY_KINDS).text
def _study_protocols(c, o, t, a):
    for part in t.rest_split():
        if len(part) != 1 or not isinstance(part[0], A.Word):
            raise Bad("expected protocol names separated by ','", part[0].span)
        o.protocols.append((part[0].text, part[0].span))
def _study_data(c, o, t, a): o.data = _name(t, "a data set name")
def _study_vary(c, o, t, a):
    o.vary_written = True
    if t.done():
        raise Bad("'vary' needs parameter paths, e.g. 'vary ligament.ATiF.toe, all ligaments.fibers'", a.span)
    for part in t.rest_split():
        sub = Terms(part, a.span, "vary")
        words = []
        while sub.peek_word() and sub.peek().text not in ("relative",):
            words.append(sub.word())
        if not words:
            raise Bad("expected a parameter path such as 'ligament.ATiF.toe'", part[0].span)
        if len(words) > 2 or (len(words) == 2 and words[0].text != "all"):
            raise Bad(f"unexpected '{words[-1].text}' in a parameter path", words[-1].span,
                      "write 'all ligaments.toe' or 'ligament.NAME.toe'")
        item = VaryItem(" ".join(w.text for w in words), words[0].span)
        if sub.peek_word("relative"):
            sub.word()
            (lo, hi), gsp = sub.values(U.DIMENSIONLESS, "fractions [lower, upper] of l0", count=2)
            if lo < 0:
                raise Bad(f"'relative' lower bound must be >= 0 (a toe length cannot be negative), got {lo:g}", gsp)
            if lo >= hi:
                raise Bad(f"lower bound {lo:g} must be less than upper bound {hi:g}", gsp)
            item.relative = (lo, hi)
        elif isinstance(sub.peek(), A.Group):
            item.bounds_terms = sub.terms[sub.i:]
            sub.i = len(sub.terms)
        sub.end()
        o.vary.append(item)
def _study_responses(c, o, t, a):
    for part in t.rest_split():
        if len(part) != 1 or not isinstance(part[0], A.Word):
            raise Bad("expected responses such as 'talus.yaw' separated by ','", part[0].span)
        o.responses.append((part[0].text, part[0].span))


def _study_option(c, o, t, a):
    parts = t.rest_split()
    vals = []
    for p in parts:
        if len(p) != 1:
            raise Bad(f"option '{a.key}' takes a number, a name or a string", p[-1].span)
        x = p[0]
        if isinstance(x, A.Number):
            vals.append(int(x.value) if x.is_int else x.value)
        elif isinstance(x, A.Word):
            vals.append({"true": True, "false": False}.get(x.text, x.text))
        elif isinstance(x, A.String):
            vals.append(x.value)
        else:
            raise Bad(f"option '{a.key}' takes a number, a name or a string", x.span)
    if not vals:
        raise Bad(f"option '{a.key}' needs a value", a.span)
    if a.key in STUDY_INT_OPTIONS:
        least = STUDY_INT_OPTIONS[a.key]
        if len(vals) != 1 or isinstance(vals[0], bool) or not isinstance(vals[0], int) or vals[0] < least:
            raise Bad(f"option '{a.key}' must be an integer >= {least}", parts[0][0].span,
                      f"e.g. '{a.key} {max(least, 1) * (100 if a.key == 'samples' else 1)}'")
    if a.key == "method" and (len(vals) != 1 or vals[0] not in OPTIMIZATION_METHODS):
        raise Bad(f"option 'method' expects one of {', '.join(OPTIMIZATION_METHODS)}", parts[0][0].span,
                  did_you_mean(str(vals[0]), OPTIMIZATION_METHODS))
    o.option_spans[a.key] = a.span
    if len(vals) == 1:
        o.options[a.key] = vals[0]
    elif all(isinstance(v, str) for v in vals):
        o.options[a.key] = vals
    else:
        raise Bad(f"option '{a.key}': a list option must be names", a.span)

"""Attribute readers of the model, defaults, material, bone, site, ligament, iom, cartilage and contact blocks."""
from __future__ import annotations

from anklelang import ast as A
from anklelang import units as U
from anklelang.errors import did_you_mean
from anklelang.resolve.decls import AUTO_LANDMARKS, LandmarkDecl
from anklelang.resolve.readers import (_design_pos, _direction, _fibers, _file, _name, _plausible, _point_ref,
                                       _positive)
from anklelang.schema import Bad


# model
def _model_title(c, o, t, a): o.title = t.string().value
def _model_side(c, o, t, a):
    kw = t.keyword(("right", "left"))
    o.side, o.side_span = kw.text, kw.span
def _model_gravity(c, o, t, a):
    """`gravity 9.81 m/s^2 direction (0, 0, 1)` (the rig's gravity in the tibia frame) or `gravity off`."""
    if t.peek_word("off"):
        t.word()
        t.end()
        o.gravity, o.gravity_span = None, a.span
        return
    g, sp = t.quantity(U.ACCELERATION, "an acceleration, e.g. 9.81 m/s^2 (or 'off')")
    _positive(g, sp, "gravity", unit=" m/s^2", shown=g / 1000.0)
    _plausible(c, g, sp, "gravity", "gravity")
    if not t.peek_word("direction"):
        raise Bad("'gravity' needs 'direction (x, y, z)': where down is in the tibia frame (+Z distal)",
                  t._end_span() if t.done() else t.peek().span,
                  "e.g. 'gravity 9.81 m/s^2 direction (0, 0, 1)' for a leg hanging foot-down")
    t.word()
    d, _ = _direction(t)
    t.end()
    o.gravity, o.gravity_span = g * d, a.span
# the units every table, figure and report is written in, whatever `units` says
OUTPUT_UNITS = ("mm", "N", "s", "deg", "Nm")


def _model_units(c, o, t, a):
    """`units` documents the spec; it converts nothing (each value carries its unit), so a unit the
    outputs are not written in is a warning, not a silent no-op."""
    while not t.done():
        w = t.word("a unit")
        if not U.is_unit(w.text):
            raise Bad(f"unknown unit '{w.text}'", w.span, did_you_mean(w.text, U.UNIT_NAMES))
        if w.text not in OUTPUT_UNITS:
            c.sink.warning(f"units '{w.text}': tables, figures and reports are written in mm, N, s, deg (moments "
                           "in Nm) whatever 'units' says, and every value in the spec carries its own unit, so "
                           "this changes nothing", w.span, "write 'units mm N s deg', or convert the results "
                           "afterwards")
        o.units.append(w.text)


# material
def _mat_kind(c, o, t, a): o.kind = t.keyword(("cartilage",)).text
def _mat_source(c, o, t, a): o.source = t.string().value
def _mat_strain(c, o, t, a):
    vals, sp = t.values(U.DIMENSIONLESS, "a strain list [0, 0.05, ...]")
    _monotone(vals, sp, "strain")
    if vals[-1] >= 1:  # a compressive strain of 1 squeezes the layer to nothing: these are percent
        raise Bad(f"strain {vals[-1]:g} is not below 1: a compressive strain is a fraction of the layer's "
                  "thickness (0.1 = 10 %), and 1 would squeeze it to nothing", sp,
                  f"write percent as fractions, e.g. strain [{', '.join(f'{v / 100:g}' for v in vals[:3])}, ...]")
    o.strain = vals
def _mat_stress(c, o, t, a):
    vals, sp = t.values(U.PRESSURE, "a stress list [0, 0.05, ...] MPa")
    _monotone(vals, sp, "stress")
    _plausible(c, vals[-1], sp, "stress", "stress")
    o.stress = vals


def _monotone(vals, sp, what):
    if vals[0] != 0:
        raise Bad(f"the {what} curve must start at 0", sp)
    if any(b <= a for a, b in zip(vals, vals[1:])):
        raise Bad(f"the {what} values must increase strictly", sp)


# bone
def _bone_mesh(c, o, t, a): o.mesh, o.mesh_span = _file(c, t, "mesh", "mesh file", "file")
def _bone_frame(c, o, t, a):
    w = t.keyword(("tibia", "centroid"))
    o.frame_span = w.span
    if w.text == "tibia":
        o.frame = "tibia"
    elif t.peek_word("of"):
        t.word()
        o.frame, (o.frame_landmark, o.frame_span) = "landmark", _name(t, "a landmark name")
    else:
        o.frame = "centroid"
def _bone_landmark(c, o, t, a):
    name, sp = _name(t, "a landmark name")
    if name in o.landmarks:
        raise Bad(f"duplicate landmark '{name}' on bone '{o.name}'", sp)
    if name == "origin" or (name == "centroid" and not t.peek_word("auto")):
        # a written point would stand in for the computed one in some places and not in others
        what = "the frame origin" if name == "origin" else "the mesh's volume centroid"
        raise Bad(f"bone '{o.name}': '{name}' is computed ({what}) and every bone has it; it cannot be given "
                  "as a point", sp, f"name your point differently (e.g. 'landmark my_{name} (x, y, z) mm'); to put "
                  f"the frame origin there write 'frame centroid of my_{name}'")
    if t.peek_word("auto"):
        w = t.word()
        if name not in AUTO_LANDMARKS:
            raise Bad(f"no automatic rule for landmark '{name}'", sp,
                      did_you_mean(name, AUTO_LANDMARKS) or f"automatic landmarks: {', '.join(AUTO_LANDMARKS)}")
        o.landmarks[name] = LandmarkDecl(name, sp, None)
        del w
    else:
        v, _ = t.vector(U.LENGTH, "'auto' or a point (x, y, z) mm")
        o.landmarks[name] = LandmarkDecl(name, sp, v)
def _bone_ground(c, o, t, a): o.ground = True
def _bone_offset(c, o, t, a): o.offset = t.vector(U.LENGTH)[0]


MAX_TURN_DEG = 30.0  # a rotation offset corrects a bone's pose; a larger one is a different joint position


def _bone_turn(c, o, t, a):
    """turn angle A deg about (x, y, z) through (x, y, z) mm  (tibia frame; all three required)."""
    import math

    import numpy as np

    from anklelang.resolve.decls import TurnDecl

    got: dict[str, object] = {}
    while not t.done():
        kw = t.keyword(("angle", "about", "through"))
        if kw.text in got:
            raise Bad(f"'turn' takes '{kw.text}' once", kw.span)
        if kw.text == "angle":
            ang, sp = t.quantity(U.ANGLE, "an angle, e.g. -5 deg")
            if ang == 0 or abs(math.degrees(ang)) > MAX_TURN_DEG:
                raise Bad(f"turn angle {math.degrees(ang):g} deg: expected a non-zero angle of at most "
                          f"{MAX_TURN_DEG:g} deg (a rotation offset of the neutral pose)", sp)
            got["angle"] = ang
        elif kw.text == "about":
            got["about"] = _direction(t, "an axis (x, y, z)")[0]
        else:
            got["through"] = t.vector(U.LENGTH, "a point (x, y, z) mm (tibia frame)")[0]
    missing = [w for w in ("angle", "about", "through") if w not in got]
    if missing:
        raise Bad("'turn' needs " + ", ".join({"angle": "'angle A deg'", "about": "'about (x, y, z)'",
                                               "through": "'through (x, y, z) mm'"}[m] for m in missing), a.span)
    axis = np.asarray(got["about"], float)
    o.turn = TurnDecl(float(got["angle"]), axis / np.linalg.norm(axis), np.asarray(got["through"], float), a.span)


# site
def _site_at(c, o, t, a): o.at = _point_ref(t)
def _site_along(c, o, t, a): o.along, o.along_span = _direction(t)
def _site_along2(c, o, t, a): o.along2, o.along2_span = _direction(t)


# ligament
def _lig_group(c, o, t, a): o.group = t.word("a group name").text
def _lig_fibers(c, o, t, a): o.n_fibers = _fibers(t)
def _lig_source(c, o, t, a): o.source = t.string().value


# iom
def _iom_dt(c, o, t, a): o.distal_tibia, o.distal_tibia_span = t.vector(U.LENGTH)
def _iom_df(c, o, t, a): o.distal_fibula, o.distal_fibula_span = t.vector(U.LENGTH)
def _iom_prox(c, o, t, a): o.proximal, o.proximal_span = _direction(t)


# cartilage
def _cart_thickness(c, o, t, a):
    if t.peek_word("auto"):
        t.word()
        o.thickness = None
    else:
        o.thickness = _design_pos(t, U.LENGTH, "cartilage thickness", False)


# contact
def _contact_between(c, o, t, a):
    parts = t.rest_split()
    if len(parts) != 2 or any(len(p) != 1 or not isinstance(p[0], A.Word) for p in parts):
        raise Bad("'between' takes two bone names: between A, B", a.span)
    o.bones = [(p[0].text, p[0].span) for p in parts]
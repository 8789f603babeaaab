"""Semantic checking: generic AST -> typed declarations (IR units), all errors collected.

Each block kind has a schema: the attributes it accepts and how their terms are read
(see `schema.Terms`).  This stage checks everything that needs no geometry: names,
references, units, value ranges, DOF logic, include-free structure, file existence
and study variable paths.  Geometry-dependent checks happen in `lower.py`.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from anklelang import ast as A
from anklelang import units as U
from anklelang.errors import DiagnosticSink, did_you_mean
from anklelang.model import DOF_NAMES
from anklelang.schema import Bad, Design, Terms

DEFAULT_SITE_TOLERANCE = 3.0  # mm: insertion points must lie this close to their bone
AUTO_LANDMARKS = ("medial_malleolus_apex", "plafond", "lateral_malleolus", "lateral_malleolus_apex", "centroid")
RESPONSE_QUANTITIES = ("yaw", "pitch", "roll", "x", "y", "z", "tx", "ty", "tz", "rx", "ry", "rz")
STUDY_KINDS = ("sensitivity", "optimization", "evaluation", "diagnosis")
MAX_FIBERS = 10000  # per ligament / IOM: the thesis uses at most 152; more only exhausts memory and time
MAX_ROTATION_DEG = 180.0  # no ankle rotation comes near half a turn: larger is a deg/rad mix-up
TIBIA_LANDMARKS = ("medial_malleolus_apex", "plafond")  # automatic rules of the ground bone (tibia)
FIBULA_LANDMARKS = ("lateral_malleolus", "lateral_malleolus_apex")  # automatic rules of the fibula (not the tibia)
# study options the study runners read as integers (option -> smallest allowed value)
STUDY_INT_OPTIONS = {"samples": 1, "seed": 0, "population": 1, "generations": 1, "outer": 1, "evaluations": 1}
OPTIMIZATION_METHODS = ("ga", "lm", "both")
RATE_TARGETS = ("ligaments",)  # what a rate_dependence block applies to (every ligament and IOM fiber)
STIFFENING_RANGE = (-0.5, 5.0)  # sane log-rate stiffening coefficients (ligaments: ~0.02-0.3)


# ---- declarations (the resolver's output) ------------------------------------------------
@dataclass
class ModelDecl:
    name: str = "model"
    title: str = ""
    side: str = "right"
    units: list[str] = field(default_factory=list)
    span: A.Span | None = None


@dataclass
class Defaults:
    fiber_stiffness: float = 20.0
    fiber_toe: float = 0.0
    cartilage_material: str | None = None
    cartilage_material_span: A.Span | None = None
    friction: float = 0.05
    bone_density: float = 1.9e-9
    site_tolerance: float = DEFAULT_SITE_TOLERANCE
    bony_stiffness: float = 2000.0


@dataclass
class MaterialDecl:
    name: str
    span: A.Span
    kind: str = "cartilage"
    source: str = ""
    strain: list[float] = field(default_factory=list)
    stress: list[float] = field(default_factory=list)
    density: float = 1.0e-9


@dataclass
class LandmarkDecl:
    name: str
    span: A.Span
    point: np.ndarray | None = None  # mesh coords; None = auto


@dataclass
class BoneDecl:
    name: str
    span: A.Span
    mesh: str = ""
    mesh_span: A.Span | None = None
    density: float | None = None
    frame: str = "centroid"  # tibia | centroid | landmark
    frame_landmark: str | None = None
    frame_span: A.Span | None = None
    landmarks: dict[str, LandmarkDecl] = field(default_factory=dict)
    exclude_above: float | None = None
    ground: bool = False
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class PointRef:
    """A point on a bone: mesh coordinates, or a landmark plus an offset (mesh coords)."""

    span: A.Span
    point: np.ndarray | None = None
    landmark: str | None = None  # "name" (of the owning bone) or "bone.name"
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class SiteDecl:
    name: str
    span: A.Span
    bone: str = ""
    bone_span: A.Span | None = None
    at: PointRef | None = None
    width: float = 0.0
    along: np.ndarray | None = None
    along_span: A.Span | None = None
    width2: float = 0.0
    along2: np.ndarray | None = None
    along2_span: A.Span | None = None
    tolerance: float | None = None


@dataclass
class LigamentDecl:
    name: str
    span: A.Span
    group: str = "other"
    origin: str = ""
    origin_span: A.Span | None = None
    insertion: str = ""
    insertion_span: A.Span | None = None
    fibers: Design = Design(1, integer=True)
    toe: Design | None = None
    stiffness: Design | None = None
    source: str = ""


@dataclass
class IomDecl:
    name: str
    span: A.Span
    tibia: str = ""
    tibia_span: A.Span | None = None
    fibula: str = ""
    fibula_span: A.Span | None = None
    distal_tibia: np.ndarray | None = None
    distal_tibia_span: A.Span | None = None
    distal_fibula: np.ndarray | None = None
    distal_fibula_span: A.Span | None = None
    proximal: np.ndarray | None = None
    proximal_span: A.Span | None = None
    fibers: Design = Design(1, integer=True)
    skewness: Design = Design(1.0)
    first_spacing: Design = Design(1.0)
    toe: Design | None = None
    stiffness: Design | None = None


@dataclass
class CartilageDecl:
    name: str
    span: A.Span
    bone: str = ""
    bone_span: A.Span | None = None
    facing: str = ""
    facing_span: A.Span | None = None
    within: float = 3.0
    thickness: Design | None = None  # None = auto
    max_thickness: float = 2.5
    material: str | None = None
    material_span: A.Span | None = None
    residual: float = 0.1


@dataclass
class ContactDecl:
    name: str
    span: A.Span
    bones: list[tuple[str, A.Span]] = field(default_factory=list)
    friction: Design | None = None
    bony_stiffness: float | None = None


@dataclass
class LoadDecl:
    bone: str
    bone_span: A.Span
    force: float
    direction: np.ndarray
    span: A.Span
    at: PointRef | None = None


@dataclass
class RotationDecl:
    bone: str
    bone_span: A.Span
    axis: np.ndarray
    axis_span: A.Span
    through: PointRef | None
    through_world: bool
    angle: float
    rate: float
    frame: str
    span: A.Span


@dataclass
class DofOp:
    state: str  # fixed | free | prescribed
    bone: str
    bone_span: A.Span
    dofs: list[int]
    span: A.Span


@dataclass
class PhaseDecl:
    name: str
    span: A.Span
    ops: list[DofOp] = field(default_factory=list)
    loads: list[LoadDecl] = field(default_factory=list)
    rotation: RotationDecl | None = None
    duration: float | None = None
    duration_span: A.Span | None = None
    hold: float | None = None
    steps: int | None = None


@dataclass
class ProtocolDecl:
    name: str
    span: A.Span
    phases: list[PhaseDecl] = field(default_factory=list)
    driven: str | None = None
    driven_span: A.Span | None = None


@dataclass
class DataDecl:
    name: str
    span: A.Span
    file: str = ""
    file_span: A.Span | None = None
    cases: list[tuple[str, str, A.Span]] = field(default_factory=list)
    marker_offsets: list[tuple] = field(default_factory=list)  # (bone, span, rotation rad, translation mm)


@dataclass
class VaryItem:
    path: str  # as written, "all ligaments.toe" or "ligament.ATiF.toe"
    span: A.Span
    relative: tuple[float, float] | None = None
    bounds: tuple[float, float] | None = None  # in the unit given (converted later per target)
    bounds_terms: list[A.Term] = field(default_factory=list)


@dataclass
class StudyDecl:
    name: str
    span: A.Span
    kind: str = "evaluation"
    protocols: list[tuple[str, A.Span]] = field(default_factory=list)
    data: tuple[str, A.Span] | None = None
    vary: list[VaryItem] = field(default_factory=list)
    vary_written: bool = False  # a 'vary' line exists (even if it had errors)
    responses: list[tuple[str, A.Span]] = field(default_factory=list)
    options: dict = field(default_factory=dict)


@dataclass
class RateDecl:
    name: str
    span: A.Span
    reference_rate: float | None = None  # rad/s
    stiffening: float | None = None
    source: str = ""


@dataclass
class Resolved:
    model: ModelDecl
    defaults: Defaults
    materials: dict[str, MaterialDecl] = field(default_factory=dict)
    bones: dict[str, BoneDecl] = field(default_factory=dict)
    sites: dict[str, SiteDecl] = field(default_factory=dict)
    ligaments: dict[str, LigamentDecl] = field(default_factory=dict)
    ioms: dict[str, IomDecl] = field(default_factory=dict)
    cartilage: dict[str, CartilageDecl] = field(default_factory=dict)
    contacts: dict[str, ContactDecl] = field(default_factory=dict)
    protocols: dict[str, ProtocolDecl] = field(default_factory=dict)
    datasets: dict[str, DataDecl] = field(default_factory=dict)
    studies: dict[str, StudyDecl] = field(default_factory=dict)
    rate_dependence: dict[str, RateDecl] = field(default_factory=dict)  # at most one

    @property
    def ground(self) -> BoneDecl | None:
        return next((b for b in self.bones.values() if b.ground), None)


# ---- attribute readers per block kind --------------------------------------------------
Reader = Callable[["_Ctx", object, Terms, A.Attr], None]


@dataclass
class _Ctx:
    sink: DiagnosticSink
    res: Resolved
    base_dir: str  # directory of the file the current block came from


def _dir_of(span: A.Span) -> str:
    return os.path.dirname(span.file) if os.path.isabs(span.file) else os.getcwd()


def _path(ctx: _Ctx, s: A.String) -> str:
    p = s.value
    return os.path.normpath(p if os.path.isabs(p) else os.path.join(_dir_of(s.span), p))


def _name(t: Terms, what: str) -> tuple[str, A.Span]:
    w = t.word(what)
    return w.text, w.span


def _point_ref(t: Terms) -> PointRef:
    """`(x, y, z) mm` or `landmark NAME [+ (dx, dy, dz) mm]`."""
    first = t.peek()
    if isinstance(first, A.Word) and first.text == "landmark":
        t.word()
        w = t.word("a landmark name")
        ref = PointRef(w.span, landmark=w.text)
        if t.peek_symbol("+"):
            t.symbol("+")
            ref.offset, _ = t.vector(U.LENGTH, "an offset (dx, dy, dz) mm")
        return ref
    v, sp = t.vector(U.LENGTH, "a point (x, y, z) mm or 'landmark NAME'")
    return PointRef(sp, point=v)


def _direction(t: Terms, what: str = "a direction (x, y, z)") -> tuple[np.ndarray, A.Span]:
    v, sp = t.vector(U.DIMENSIONLESS, what)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-12:
        raise Bad(f"'{t.key}' direction has zero length", sp)
    return v / n, sp


# physically plausible upper limits (IR units): above them a value is almost surely a unit slip or a
# typo, so it is a warning (the spec still compiles)
PLAUSIBLE_MAX = {
    "load": (10000.0, "N", "an ankle load is at most a few body weights (0 to 10 kN)"),
    "rate": (math.radians(2000.0), "deg/s", "ankle rotation rates are 0 to 2000 deg/s (sprains reach ~1000)"),
    "friction": (2.0, "", "joint and bone friction coefficients are 0 to 2 (cartilage ~0.01)"),
    "stiffness": (1000.0, "N/mm", "a ligament fiber is 0 to 1000 N/mm (the reference specs use 3 to 320)"),
    "steps": (10000.0, "", "a phase needs 1 to 10000 steps (about one per degree)"),
}


def _plausible(c, value: float, span: A.Span, what: str, key: str) -> None:
    """A warning naming `value` and the plausible range when it is above PLAUSIBLE_MAX[key]."""
    limit, unit, why = PLAUSIBLE_MAX[key]
    if not (math.isfinite(value) and value > limit):
        return
    shown, lim = (math.degrees(value), math.degrees(limit)) if key == "rate" else (value, limit)
    u = f" {unit}" if unit else ""
    c.sink.warning(f"{what} {shown:g}{u} is implausibly large (above {lim:g}{u})", span,
                   f"{why}; check the value and its unit")


def _positive(value: float, span: A.Span, what: str, allow_zero: bool = False) -> None:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise Bad(f"{what} must be {'>= 0' if allow_zero else '> 0'}, got {value:g}", span)


def _design_pos(t: Terms, dim: U.Dim, what: str, allow_zero: bool) -> Design:
    d = t.design(dim)
    _positive(d.value, d.span, what, allow_zero)
    if d.has_bounds:  # a study may sample the bound itself: it must be a valid value too
        _positive(d.lower, d.span, f"lower bound of {what}", allow_zero)
    return d


def _fibers(t: Terms) -> Design:
    d = t.design(U.DIMENSIONLESS, integer=True)
    if d.value < 1:
        raise Bad(f"fiber count must be a positive integer, got {d.value:g}", d.span)
    if d.has_bounds and d.lower < 1:
        raise Bad(f"lower bound of the fiber count must be >= 1, got {d.lower:g}", d.span)
    if max(d.value, d.upper or 0) > MAX_FIBERS:
        raise Bad(f"fiber count {max(d.value, d.upper or 0):g} is too large (at most {MAX_FIBERS})", d.span,
                  "a fiber bundle has tens of fibers (the thesis uses 4 to 152)")
    return d


# model
def _model_title(c, o, t, a): o.title = t.string().value
def _model_side(c, o, t, a): o.side = t.keyword(("right", "left")).text
def _model_units(c, o, t, a):
    while not t.done():
        w = t.word("a unit")
        if not U.is_unit(w.text):
            raise Bad(f"unknown unit '{w.text}'", w.span, did_you_mean(w.text, U.UNIT_NAMES))
        o.units.append(w.text)


# defaults
def _set(attr: str, reader: Callable[[Terms], float], plausible: str | None = None):
    def f(c, o, t, a):
        setattr(o, attr, reader(t))
        if plausible is not None and t.terms:
            _plausible(c, getattr(o, attr), t.terms[0].span, attr, plausible)
    return f


def _q(dim, what, allow_zero=False):
    def r(t: Terms) -> float:
        v, sp = t.quantity(dim)
        _positive(v, sp, what, allow_zero)
        return v
    return r


def _defaults_material(c, o, t, a):
    o.cartilage_material, o.cartilage_material_span = _name(t, "a material name")


# material
def _mat_kind(c, o, t, a): o.kind = t.keyword(("cartilage",)).text
def _mat_source(c, o, t, a): o.source = t.string().value
def _mat_strain(c, o, t, a):
    vals, sp = t.values(U.DIMENSIONLESS, "a strain list [0, 0.05, ...]")
    _monotone(vals, sp, "strain")
    o.strain = vals
def _mat_stress(c, o, t, a):
    vals, sp = t.values(U.PRESSURE, "a stress list [0, 0.05, ...] MPa")
    _monotone(vals, sp, "stress")
    o.stress = vals


def _monotone(vals, sp, what):
    if vals[0] != 0:
        raise Bad(f"the {what} curve must start at 0", sp)
    if any(b <= a for a, b in zip(vals, vals[1:])):
        raise Bad(f"the {what} values must increase strictly", sp)


# bone
def _bone_mesh(c, o, t, a):
    s = t.string("a mesh file path in double quotes")
    if not s.value.strip():
        raise Bad("'mesh' needs a file path, got an empty string", s.span)
    o.mesh, o.mesh_span = _path(c, s), s.span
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
def _bone_exclude(c, o, t, a): o.exclude_above = t.quantity(U.LENGTH)[0]
def _bone_ground(c, o, t, a): o.ground = True
def _bone_offset(c, o, t, a): o.offset = t.vector(U.LENGTH)[0]


# site
def _site_bone(c, o, t, a): o.bone, o.bone_span = _name(t, "a bone name")
def _site_at(c, o, t, a): o.at = _point_ref(t)
def _site_along(c, o, t, a): o.along, o.along_span = _direction(t)
def _site_along2(c, o, t, a): o.along2, o.along2_span = _direction(t)


# ligament
def _lig_group(c, o, t, a): o.group = t.word("a group name").text
def _lig_origin(c, o, t, a): o.origin, o.origin_span = _name(t, "a site name")
def _lig_insertion(c, o, t, a): o.insertion, o.insertion_span = _name(t, "a site name")
def _lig_fibers(c, o, t, a): o.fibers = _fibers(t)
def _lig_toe(c, o, t, a): o.toe = _design_pos(t, U.LENGTH, "toe length", True)
def _lig_stiff(c, o, t, a):
    o.stiffness = _design_pos(t, U.STIFFNESS, "fiber stiffness", False)
    _plausible(c, o.stiffness.value, o.stiffness.span, "fiber stiffness", "stiffness")
def _lig_source(c, o, t, a): o.source = t.string().value


# iom
def _iom_tibia(c, o, t, a): o.tibia, o.tibia_span = _name(t, "a bone name")
def _iom_fibula(c, o, t, a): o.fibula, o.fibula_span = _name(t, "a bone name")
def _iom_dt(c, o, t, a): o.distal_tibia, o.distal_tibia_span = t.vector(U.LENGTH)
def _iom_df(c, o, t, a): o.distal_fibula, o.distal_fibula_span = t.vector(U.LENGTH)
def _iom_prox(c, o, t, a): o.proximal, o.proximal_span = _direction(t)
def _iom_skew(c, o, t, a): o.skewness = _design_pos(t, U.DIMENSIONLESS, "skewness", False)
def _iom_spacing(c, o, t, a): o.first_spacing = _design_pos(t, U.LENGTH, "first_spacing", False)


# cartilage
def _cart_bone(c, o, t, a): o.bone, o.bone_span = _name(t, "a bone name")
def _cart_facing(c, o, t, a): o.facing, o.facing_span = _name(t, "a bone name")
def _cart_thickness(c, o, t, a):
    if t.peek_word("auto"):
        t.word()
        o.thickness = None
    else:
        o.thickness = _design_pos(t, U.LENGTH, "cartilage thickness", False)
def _cart_material(c, o, t, a): o.material, o.material_span = _name(t, "a material name")


# contact
def _contact_between(c, o, t, a):
    parts = t.rest_split()
    if len(parts) != 2 or any(len(p) != 1 or not isinstance(p[0], A.Word) for p in parts):
        raise Bad("'between' takes two bone names: between A, B", a.span)
    o.bones = [(p[0].text, p[0].span) for p in parts]
def _contact_friction(c, o, t, a):
    o.friction = _design_pos(t, U.DIMENSIONLESS, "friction", True)
    _plausible(c, o.friction.value, o.friction.span, "friction", "friction")
def _contact_bony(c, o, t, a): o.bony_stiffness = _q(U.PENALTY, "bony_stiffness")(t)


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
            _positive(rate, rsp, "rotation rate", False)
            _plausible(c, rate, rsp, "rotation rate", "rate")
        else:
            frame = t.keyword(("tibia", "body")).text
    for val, word in ((axis, "about (x, y, z)"), (angle, "angle A deg"), (rate, "rate R deg/s")):
        if val is None:
            raise Bad(f"'rotate' needs '{word}'", t._end_span())
    o.rotation = RotationDecl(bone, bsp, axis, axis_span, through, through_world, angle, rate, frame, a.span)


def _once(kw: A.Word, given: set[str], key: str) -> None:
    """`load ... direction A direction B`: a second value would silently win."""
    if kw.text in given:
        raise Bad(f"'{kw.text}' is given twice in one '{key}'", kw.span, f"give each part of '{key}' once")
    given.add(kw.text)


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
def _phase_hold(c, o, t, a): o.hold = _q(U.TIME, "hold time")(t)
def _phase_steps(c, o, t, a):
    n, sp = t.integer("a step count")
    if n < 1:
        raise Bad(f"steps must be >= 1, got {n}", sp)
    _plausible(c, n, sp, "steps", "steps")
    o.steps = n


def _protocol_driven(c, o, t, a): o.driven, o.driven_span = _name(t, "a bone name")


# data
def _data_file(c, o, t, a):
    s = t.string("a CSV file path in double quotes")
    if not s.value.strip():
        raise Bad("'file' needs a CSV file path, got an empty string", s.span)
    o.file, o.file_span = _path(c, s), s.span
def _data_case(c, o, t, a):
    case, _ = _name(t, "a data case name")
    t.symbol("->")
    proto, psp = _name(t, "a protocol name")
    o.cases.append((case, proto, psp))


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
    if len(vals) == 1:
        o.options[a.key] = vals[0]
    elif all(isinstance(v, str) for v in vals):
        o.options[a.key] = vals
    else:
        raise Bad(f"option '{a.key}': a list option must be names", a.span)


SCHEMAS: dict[str, dict[str, Reader]] = {
    "model": {"title": _model_title, "side": _model_side, "units": _model_units},
    "defaults": {
        "fiber_stiffness": _set("fiber_stiffness", _q(U.STIFFNESS, "fiber_stiffness"), "stiffness"),
        "fiber_toe": _set("fiber_toe", _q(U.LENGTH, "fiber_toe", True)),
        "cartilage_material": _defaults_material,
        "friction": _set("friction", _q(U.DIMENSIONLESS, "friction", True), "friction"),
        "bone_density": _set("bone_density", _q(U.DENSITY, "bone density")),
        "site_tolerance": _set("site_tolerance", _q(U.LENGTH, "site_tolerance")),
        "bony_stiffness": _set("bony_stiffness", _q(U.PENALTY, "bony_stiffness")),
    },
    "material": {"kind": _mat_kind, "source": _mat_source, "strain": _mat_strain, "stress": _mat_stress,
                 "density": _set("density", _q(U.DENSITY, "density"))},
    "bone": {"mesh": _bone_mesh, "density": _set("density", _q(U.DENSITY, "density")),
             "frame": _bone_frame, "landmark": _bone_landmark, "exclude_above": _bone_exclude,
             "ground": _bone_ground, "offset": _bone_offset},
    "site": {"bone": _site_bone, "at": _site_at, "width": _set("width", _q(U.LENGTH, "width", True)),
             "along": _site_along, "width2": _set("width2", _q(U.LENGTH, "width2", True)),
             "along2": _site_along2, "tolerance": _set("tolerance", _q(U.LENGTH, "tolerance"))},
    "ligament": {"group": _lig_group, "origin": _lig_origin, "insertion": _lig_insertion,
                 "fibers": _lig_fibers, "toe": _lig_toe, "stiffness": _lig_stiff, "source": _lig_source},
    "iom": {"tibia": _iom_tibia, "fibula": _iom_fibula, "distal_tibia": _iom_dt, "distal_fibula": _iom_df,
            "proximal": _iom_prox, "fibers": _lig_fibers, "skewness": _iom_skew,
            "first_spacing": _iom_spacing, "toe": _lig_toe, "stiffness": _lig_stiff},
    "cartilage": {"bone": _cart_bone, "facing": _cart_facing,
                  "within": _set("within", _q(U.LENGTH, "within")), "thickness": _cart_thickness,
                  "max_thickness": _set("max_thickness", _q(U.LENGTH, "max_thickness")),
                  "material": _cart_material, "residual": _set("residual", _q(U.LENGTH, "residual", True))},
    "contact": {"between": _contact_between, "friction": _contact_friction, "bony_stiffness": _contact_bony},
    "protocol": {"driven": _protocol_driven},
    "phase": {"fix": _dof_op("fixed", False), "free": _dof_op("free", False),
              "prescribe": _dof_op("prescribed", True), "load": _phase_load, "rotate": _phase_rotate,
              "duration": _phase_duration, "hold": _phase_hold, "steps": _phase_steps},
    "data": {"file": _data_file, "case": _data_case, "marker_offset": _data_marker},
    "rate_dependence": {"reference_rate": _rate_reference, "stiffening": _rate_stiffening,
                        "source": _rate_source},
    "study": {"kind": _study_kind, "protocol": _study_protocols, "protocols": _study_protocols,
              "data": _study_data, "vary": _study_vary, "responses": _study_responses},
}
REPEATABLE = {("bone", "landmark"), ("phase", "fix"), ("phase", "free"), ("phase", "prescribe"),
              ("phase", "load"), ("data", "case"), ("data", "marker_offset"), ("study", "vary"), ("study", "responses"),
              ("model", "units")}
REQUIRED = {
    "bone": ("mesh",), "site": ("bone", "at"), "ligament": ("origin", "insertion"),
    "iom": ("tibia", "fibula", "distal_tibia", "distal_fibula", "proximal"),
    "cartilage": ("bone", "facing"), "contact": ("between",), "data": ("file",), "study": ("kind",),
    "material": ("strain", "stress"), "rate_dependence": ("reference_rate", "stiffening"),
}
NAMED = {"material": MaterialDecl, "bone": BoneDecl, "site": SiteDecl, "ligament": LigamentDecl,
         "iom": IomDecl, "cartilage": CartilageDecl, "contact": ContactDecl, "protocol": ProtocolDecl,
         "data": DataDecl, "study": StudyDecl, "rate_dependence": RateDecl}
_TABLE = {"material": "materials", "bone": "bones", "site": "sites", "ligament": "ligaments", "iom": "ioms",
          "cartilage": "cartilage", "contact": "contacts", "protocol": "protocols", "data": "datasets",
          "study": "studies", "rate_dependence": "rate_dependence"}
TOP_KINDS = ("model", "defaults", "include", "remove", "override") + tuple(NAMED)


# ---- driver -------------------------------------------------------------------------------
def resolve(items: list[A.Item], sink: DiagnosticSink) -> Resolved:
    """Read every block through its schema, then check cross-references."""
    res = Resolved(ModelDecl(), Defaults())
    ctx = _Ctx(sink, res, os.getcwd())
    seen_model = None
    for item in items:
        if isinstance(item, A.Attr):
            if item.key == "include":
                continue  # expanded by the compiler before resolution
            form = {"defaults": "defaults { ... }", "override": "override KIND NAME { ... }"}.get(
                item.key, f"{item.key} NAME {{ ... }}")
            hint = (f"'{item.key}' is a block: {form}" if item.key in TOP_KINDS else
                    did_you_mean(item.key, TOP_KINDS) or "top-level statements are blocks: bone NAME { ... }")
            sink.error(f"unexpected attribute '{item.key}' at top level", item.span, hint)
            continue
        kind = item.kind
        if kind == "model":
            if seen_model is not None:  # overrides.apply_edits reports this first; kept as a guard
                sink.error("duplicate 'model' block", item.span,
                           f"first defined at line {seen_model.line}; a spec has one model: change an included "
                           "one with `override model NAME [as NEW_NAME] { ... }`")
                continue
            seen_model = item.span
            res.model.name, res.model.span = item.name or "model", item.span
            _read_block(ctx, item, res.model, "model", needs_name=False)
        elif kind == "defaults":
            _read_block(ctx, item, res.defaults, "defaults", needs_name=False, no_name=True)
        elif kind in NAMED:
            if not item.name:
                sink.error(f"'{kind}' block needs a name: {kind} NAME {{ ... }}", item.span)
                continue
            table = getattr(res, _TABLE[kind])
            if kind == "rate_dependence" and table:
                first = next(iter(table.values())).span
                sink.error("a spec has at most one 'rate_dependence' block", item.span,
                           f"the first is at {os.path.basename(first.file)}:{first.line}; change it with "
                           f"`override rate_dependence {next(iter(table))} {{ ... }}`")
                continue
            if item.name in table:
                first = table[item.name].span
                sink.error(f"duplicate {kind} '{item.name}'", item.name_span,
                           f"first defined at {os.path.basename(first.file)}:{first.line}")
                continue
            obj = NAMED[kind](item.name, item.name_span)
            obj.overridden = getattr(item, "overridden", {}) or {}  # set by overrides.merge_block
            obj.defined_at = getattr(item, "defined_at", None)
            table[item.name] = obj
            _read_block(ctx, item, obj, kind)
        else:
            hint = "a phase goes inside a protocol block" if kind == "phase" else did_you_mean(kind, TOP_KINDS)
            if kind in ("include", "remove"):
                hint = f"'{kind}' is a statement, not a block: write it without '{{ }}'"
            sink.error(f"unknown block kind '{kind}'" if kind != "phase" else "a 'phase' outside a protocol",
                       item.span, hint)
    _check_references(res, sink)
    return res


def _read_block(ctx: _Ctx, block: A.Block, obj, kind: str, needs_name=True, no_name=False) -> None:
    sink = ctx.sink
    if block.header:
        sink.error(f"unexpected {_describe(block.header[0])} in the '{kind}' header", block.header[0].span,
                   f"a block header is `{kind} NAME {{`")
    if no_name and block.name:
        sink.error(f"'{kind}' takes no name", block.name_span)
    schema = SCHEMAS[kind]
    seen: dict[str, A.Span] = {}
    for item in block.items:
        if isinstance(item, A.Block):
            if kind == "protocol" and item.kind == "phase":
                _read_phase(ctx, obj, item)
            else:
                sink.error(f"a '{item.kind}' block cannot appear inside '{kind}'", item.span,
                           "phases go inside protocols" if item.kind != "phase" else "")
            continue
        reader = schema.get(item.key)
        if reader is None:
            allowed = tuple(schema)
            if kind == "study":
                reader = _study_option
            else:
                hint = did_you_mean(item.key, allowed) or f"allowed: {', '.join(allowed)}"
                if kind == "protocol" and item.key in SCHEMAS["phase"]:
                    hint = f"'{item.key}' goes inside a phase: phase NAME {{ {item.key} ... }}"
                sink.error(f"unknown attribute '{item.key}' in {kind}" + (f" '{block.name}'" if block.name else ""),
                           item.span, hint)
                continue
        if item.key in seen and (kind, item.key) not in REPEATABLE:
            sink.error(f"duplicate attribute '{item.key}' in {kind}" + (f" '{block.name}'" if block.name else ""),
                       item.span, f"first given at line {seen[item.key].line}")
            continue
        seen[item.key] = item.span
        t = Terms(item.terms, item.span, item.key)
        try:
            reader(ctx, obj, t, item)
            t.end()
        except Bad as b:
            sink.error(b.message, b.span, b.hint)
    for req in REQUIRED.get(kind, ()):
        if req not in seen:
            sink.error(f"{kind} '{block.name}' is missing '{req}'", block.name_span or block.span)


def _read_phase(ctx: _Ctx, proto: ProtocolDecl, block: A.Block) -> None:
    if not block.name:
        ctx.sink.error("'phase' needs a name: phase NAME { ... }", block.span)
        return
    if any(p.name == block.name for p in proto.phases):
        ctx.sink.error(f"duplicate phase '{block.name}' in protocol '{proto.name}'", block.name_span)
        return
    ph = PhaseDecl(block.name, block.name_span)
    proto.phases.append(ph)
    _read_block(ctx, block, ph, "phase")


def _describe(t: A.Term) -> str:
    from anklelang.schema import describe
    return describe(t)


# ---- cross-reference checks ----------------------------------------------------------------
def _ref(sink, table: dict, name: str, span, what: str) -> bool:
    if name in table:
        return True
    sink.error(f"unknown {what} '{name}'", span, did_you_mean(name, table))
    return False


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
    if res.bones and not grounds:
        first = next(iter(res.bones.values()))
        sink.error("no bone is marked 'ground' (the bone whose frame is the world)", first.span,
                   "add 'ground' and 'frame tibia' to the tibia block")
    for extra in grounds[1:]:
        sink.error(f"more than one ground bone ('{grounds[0].name}' and '{extra.name}')", extra.span)
    for b in res.bones.values():
        if b.frame == "tibia" and not b.ground:
            sink.error(f"bone '{b.name}': 'frame tibia' is only for the ground bone", b.frame_span)
        if b.ground and b.frame != "tibia":
            sink.error(f"ground bone '{b.name}' needs 'frame tibia' (its frame is the world frame)", b.span)
        if b.ground and np.any(b.offset != 0):
            sink.error(f"ground bone '{b.name}' cannot have an offset", b.span)
        if b.frame == "landmark" and b.frame_landmark not in b.landmarks:
            sink.error(f"bone '{b.name}': frame uses unknown landmark '{b.frame_landmark}'", b.frame_span,
                       did_you_mean(b.frame_landmark, b.landmarks) or f"declare 'landmark {b.frame_landmark} auto'")
        if b.mesh and os.path.isdir(b.mesh):
            sink.error(f"mesh path is a directory, not a file: {b.mesh}", b.mesh_span, "name the mesh file itself")
        elif b.mesh and not os.path.isfile(b.mesh):
            sink.error(f"mesh file not found: {b.mesh}", b.mesh_span)
        elif b.mesh and not os.access(b.mesh, os.R_OK):
            sink.error(f"mesh file is not readable: {b.mesh}", b.mesh_span)
    for s in res.sites.values():
        if s.bone and _ref(sink, res.bones, s.bone, s.bone_span, "bone") and s.at and s.at.landmark:
            _check_landmark(res, sink, s.at, s.bone)
        if s.width > 0 and s.along is None:
            sink.error(f"site '{s.name}' has a width but no 'along' direction", s.span)
        if s.width2 > 0 and s.along2 is None:
            sink.error(f"site '{s.name}' has width2 but no 'along2' direction", s.span)
    for l in res.ligaments.values():
        if l.origin:
            _ref(sink, res.sites, l.origin, l.origin_span, "site")
        if l.insertion:
            _ref(sink, res.sites, l.insertion, l.insertion_span, "site")
        if l.origin in res.sites and l.insertion in res.sites and \
                res.sites[l.origin].bone == res.sites[l.insertion].bone and res.sites[l.origin].bone:
            sink.error(f"ligament '{l.name}' joins bone '{res.sites[l.origin].bone}' to itself", l.span)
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
        if c.bone and c.facing and (c.bone, c.facing) in layers:
            sink.error(f"cartilage '{c.name}' is a second layer on '{c.bone}' facing '{c.facing}' "
                       f"(the first is '{layers[(c.bone, c.facing)]}')", c.span,
                       "one layer per bone and facing bone: the contact would stack both")
        layers.setdefault((c.bone, c.facing), c.name)
        if c.bone:
            _ref(sink, res.bones, c.bone, c.bone_span, "bone")
        if c.facing:
            _ref(sink, res.bones, c.facing, c.facing_span, "bone")
        if c.bone and c.bone == c.facing:
            sink.error(f"cartilage '{c.name}' faces its own bone", c.facing_span)
        if c.material is not None:
            _ref(sink, res.materials, c.material, c.material_span, "material")
        elif d.cartilage_material is None:
            sink.error(f"cartilage '{c.name}' has no material and defaults.cartilage_material is not set", c.span)
        if c.thickness is not None and c.thickness.value > c.max_thickness:
            sink.error(f"cartilage '{c.name}': thickness {c.thickness.value:g} mm exceeds max_thickness "
                       f"{c.max_thickness:g} mm", c.thickness.span)
    pairs: dict[frozenset, str] = {}
    for c in res.contacts.values():
        for bone, sp in c.bones:
            _ref(sink, res.bones, bone, sp, "bone")
        if len(c.bones) == 2 and c.bones[0][0] == c.bones[1][0]:
            sink.error(f"contact '{c.name}' is between a bone and itself", c.bones[1][1])
        elif len(c.bones) == 2:
            pair = frozenset(b for b, _ in c.bones)
            if pair in pairs:
                sink.error(f"contact '{c.name}' is between the same bones as contact '{pairs[pair]}'", c.bones[0][1],
                           "one contact per pair of bones (a second one would double the contact forces)")
            pairs.setdefault(pair, c.name)
    for p in res.protocols.values():
        _check_protocol(res, sink, p)
    for ds in res.datasets.values():
        if ds.file and os.path.isdir(ds.file):
            sink.error(f"data path is a directory, not a file: {ds.file}", ds.file_span, "name the CSV file itself")
        elif ds.file and not os.path.isfile(ds.file):
            sink.error(f"data file not found: {ds.file}", ds.file_span)
        elif ds.file:
            _check_recordings(ds, sink)
        for case, proto, sp in ds.cases:
            _ref(sink, res.protocols, proto, sp, "protocol")
        for bone, bsp, _r, _t in ds.marker_offsets:
            _ref(sink, res.bones, bone, bsp, "bone")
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
        from anklelang.params import check_vary
        for item in st.vary:
            local = DiagnosticSink()
            check_vary(res, item, local)
            for d in local.items:
                _vary_diagnostic(res, st, item, d, sink)
        if st.kind == "optimization" and st.data is None:
            sink.error(f"optimization study '{st.name}' needs 'data' to fit against", st.span)
        if st.kind in ("sensitivity", "optimization") and not st.vary and not st.vary_written:
            sink.error(f"{st.kind} study '{st.name}' needs 'vary'", st.span)
        if st.kind == "sensitivity" and st.responses and not st.protocols:
            sink.error(f"sensitivity study '{st.name}' needs 'protocol' (the protocol its responses are read from)",
                       st.span, "add e.g. 'protocol ER30'")


def _vary_diagnostic(res: Resolved, st, item, d, sink) -> None:
    """Pass on a `vary` diagnostic; "no design range" for a value an override set (which drops the
    old `design` range) is put at that override, naming the study."""
    import re
    m = re.match(r"'(\w+)\.(\w+)\.(\w+)' has no design range to vary over$", d.message)
    table = _TABLE.get(m.group(1)) if m else None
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
            if name in TIBIA_LANDMARKS and not b.ground:
                where = f"the tibia (the ground bone, '{res.ground.name}')"
            elif name in FIBULA_LANDMARKS and b.ground:
                where = "the fibula"
            elif name in FIBULA_LANDMARKS and fibulas and b.name not in fibulas:
                fib, iom = next(iter(fibulas.items()))
                where = f"the fibula (the bone iom '{iom}' names as its fibula, '{fib}')"
                hint = f"put `landmark {name} auto` on bone '{fib}', or {hint}"
            else:
                continue
            sink.error(f"bone '{b.name}': '{name}' is a landmark of {where}; it cannot be found automatically "
                       f"on '{b.name}'", lm.span, hint)


def _check_recordings(ds: DataDecl, sink) -> None:
    """A malformed recordings CSV is reported now, at its file:line, not when a study reads it."""
    from anklelang.data import RecordingError, load_recordings

    try:
        load_recordings(ds.file)
    except RecordingError as exc:
        if exc.line:
            sink.error(exc.detail, A.Span(str(exc.path), exc.line, 1),
                       f"fix this line of the recordings that data '{ds.name}' reads "
                       f"({os.path.basename(ds.file_span.file)}:{ds.file_span.line}); the format is in docs/studies.md")
        else:
            sink.error(f"data '{ds.name}': {exc}", ds.file_span)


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


def _check_protocol(res: Resolved, sink, p: ProtocolDecl) -> None:
    if not p.phases:
        sink.error(f"protocol '{p.name}' has no phases", p.span)
        return
    if p.driven is not None and _ref(sink, res.bones, p.driven, p.driven_span, "bone") \
            and res.ground is not None and p.driven == res.ground.name:
        sink.error(f"protocol '{p.name}': the driven bone '{p.driven}' is the ground bone", p.driven_span,
                   "'driven' names the bone whose rotation is the input (e.g. calcaneus); the ground never moves")
    states: dict[str, list[str]] = {}
    any_fixed = False
    for ph in p.phases:
        if ph.hold is not None and ph.duration is not None:
            sink.error(f"phase '{ph.name}': give either 'hold' or 'duration', not both", ph.span)
        if ph.hold is not None and ph.rotation is not None:
            sink.error(f"phase '{ph.name}': a 'hold' phase cannot rotate", ph.rotation.span)
        rot = ph.rotation
        if rot is not None and ph.duration is not None and rot.rate > 0 and \
                not math.isclose(ph.duration, abs(rot.angle) / rot.rate, rel_tol=1e-6):
            sink.error(f"phase '{ph.name}': duration {ph.duration:g} s contradicts the rotation, which takes "
                       f"|angle|/rate = {abs(rot.angle) / rot.rate:g} s", ph.duration_span,
                       "drop 'duration' (a rotate phase lasts |angle|/rate) or change 'rate'")
        written: dict[tuple[str, int], tuple[str, A.Span]] = {}
        for op in ph.ops:
            if not _ref(sink, res.bones, op.bone, op.bone_span, "bone"):
                continue
            for dof in op.dofs:
                prev = written.get((op.bone, dof))
                if prev and prev[0] != op.state:
                    sink.error(f"{op.bone} {DOF_NAMES[dof]} is both {prev[0]} and {op.state} in phase '{ph.name}'",
                               op.span, f"the first is at line {prev[1].line}")
                written[(op.bone, dof)] = (op.state, op.span)
                states.setdefault(op.bone, ["free"] * 6)[dof] = op.state
        for ld in ph.loads:
            if _ref(sink, res.bones, ld.bone, ld.bone_span, "bone") and ld.at is not None and ld.at.landmark:
                _check_landmark(res, sink, ld.at, ld.bone)
        rot = ph.rotation
        if rot is not None and _ref(sink, res.bones, rot.bone, rot.bone_span, "bone"):
            if rot.through is not None and rot.through.landmark:
                _check_landmark(res, sink, rot.through, rot.bone)
            for dof in rotation_dofs(rot.axis):
                w = written.get((rot.bone, dof))
                if w and w[0] != "prescribed":
                    sink.error(f"phase '{ph.name}' rotates {rot.bone} about an axis that needs "
                               f"{DOF_NAMES[dof]} prescribed, but {DOF_NAMES[dof]} is {w[0]} here", w[1])
                states.setdefault(rot.bone, ["free"] * 6)[dof] = "prescribed"
            if res.ground is not None and rot.bone == res.ground.name:
                sink.error(f"phase '{ph.name}' rotates the ground bone '{rot.bone}'", rot.bone_span)
        else:
            for (bone, dof), (state, sp) in written.items():
                if state == "prescribed" and ph.hold is None and not _was_rotated(p, ph, bone):
                    sink.warning(f"{bone} {DOF_NAMES[dof]} is prescribed but nothing drives it in phase "
                                 f"'{ph.name}'; it is held at its current value", sp)
        if any(all(s == "fixed" for s in st) for st in states.values()):
            any_fixed = True
    if not any_fixed:
        sink.error(f"protocol '{p.name}' has no fixed bone", p.span, "add e.g. 'fix tibia' to the first phase")


def _was_rotated(p: ProtocolDecl, upto: PhaseDecl, bone: str) -> bool:
    for ph in p.phases:
        if ph is upto:
            return False
        if ph.rotation is not None and ph.rotation.bone == bone:
            return True
    return False


def rotation_dofs(axis: np.ndarray) -> list[int]:
    """Rotational DOFs (3..5) an axis of rotation involves (its non-zero world components)."""
    return [3 + i for i in range(3) if abs(axis[i]) > 1e-9]

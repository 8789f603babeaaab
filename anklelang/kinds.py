"""The language's one table: every block kind and every attribute it accepts.

Each `Attr` says how the attribute is read (a reader, or a number with a dimension and a sign
rule, or the name of another block), whether it repeats or is required, whether a study can
vary it (a parameter path `KIND.NAME.ATTR`), which IR field(s) it lowers to, its default,
and whether changing it changes the block's geometry.  The resolver's schemas
(`resolve.schemas`), the remove check's references (`references.py`), the parameter paths
(`params.py`) and the lowering's parameter table and blame order (`lower/`) are all derived
from it, so adding a numeric attribute is one `Attr` entry plus the physics that reads it
(docs/architecture.md has a worked example).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from anklelang import units as U
from anklelang.resolve import anatomy_readers as AR
from anklelang.resolve import decls as D
from anklelang.resolve import protocol_readers as PR
from anklelang.schema import Design


@dataclass(frozen=True)
class Attr:
    """One attribute of a block kind."""

    name: str  # the keyword
    read: Callable | None = None  # reader(ctx, decl, terms, attr); None: built from `dim` or `refers`
    dim: U.Dim | None = None  # a number with this dimension (IR units)
    sign: str = ""  # ">" the value must be > 0, ">=" must be >= 0, "" any
    what: str = ""  # the value's name in messages ("fiber stiffness")
    design: bool = False  # accepts `VALUE design [lo, hi]` (the declaration holds a schema.Design)
    param: bool = False  # a parameter path KIND.NAME.ATTR of Model.parameters (a study can vary it)
    integer: bool = False
    plausible: str | None = None  # key of resolve.readers.PLAUSIBLE_MAX (a warning above it)
    refers: str | None = None  # the kind of block its first word names ("bone", "site", ...)
    every: bool = False  # with `refers`: every word of a comma list names one
    spanned: bool = False  # its reader keeps the value's span beside it as NAME_span (None until written)
    repeat: bool = False
    required: bool = False
    default: object = None  # the declaration's value when the attribute is not written
    fallback: str | None = None  # the `defaults` attribute used when it is not written
    ir: tuple[str, ...] = ()  # IR fields it lowers to (parameters read the first; a variant sets all)
    geometry: bool = False  # a new value re-builds the lowered geometry (fibers, layers, mass)
    blame: int = 0  # rank among the attributes that shape the block's lowering (1 = likeliest culprit)
    field: str | None = None  # the declaration's attribute when the keyword names it badly (default: name)
    # An attribute with `handling` declares its own IR field (no line in model.py, none in ir_audit.py):
    # its anklelang.ir_audit letters, one per consumer (static, dynamic, lsdyna, viewer, diagnosis,
    # calculix), and for each W or X letter (consumer, why).  Only on kinds lowered by `lowered`.
    handling: str = ""
    notes: tuple[tuple[str, str], ...] = ()

    @property
    def ir_fields(self) -> tuple[str, ...]:
        return self.ir or (self.name,)

    @property
    def decl_field(self) -> str:
        """The declaration attribute holding the value (its span, for a reference: DECL_FIELD_span)."""
        return self.field or self.name


@dataclass(frozen=True)
class Kind:
    """A block kind: its attributes, its declaration class and where its objects live."""

    name: str
    attrs: tuple[Attr, ...]
    decl: type  # declaration class
    table: str | None = None  # the resolve.Resolved attribute holding a named block kind's declarations
    ir: str | None = None  # the Model attribute holding its lowered objects
    all_words: tuple[str, ...] = ()  # spellings of `all WORD.FIELD` in a study's vary

    def attr(self, name: str) -> Attr | None:
        return next((a for a in self.attrs if a.name == name), None)

    @property
    def params(self) -> tuple[Attr, ...]:
        return tuple(a for a in self.attrs if a.param)


# kinds whose lowering builds the IR object with `lowered`, so a table-declared IR field is filled
TABLE_LOWERED = ("ligament", "iom", "cartilage", "contact")


def _ref(name: str, kind: str, default: object = "", **kw) -> Attr:
    """An attribute naming another block (read as one word; its span kept as NAME_span)."""
    return Attr(name, refers=kind, what=f"a {kind} name", default=default, **kw)


_FIBERS = Attr("fibers", read=AR._lig_fibers, dim=U.DIMENSIONLESS, sign=">", design=True, param=True, integer=True,
               default=Design(1, integer=True), ir=("n_fibers",), geometry=True, blame=1, field="n_fibers")
_TOE = Attr("toe", dim=U.LENGTH, sign=">=", what="toe length", design=True, param=True, fallback="fiber_toe",
            ir=("toe", "fibers.toe"))
_STIFFNESS = Attr("stiffness", dim=U.STIFFNESS, sign=">", what="fiber stiffness", design=True, param=True,
                  plausible="stiffness", fallback="fiber_stiffness", ir=("stiffness", "fibers.stiffness"))

KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("model", (Attr("title", read=AR._model_title), Attr("side", read=AR._model_side),
                   Attr("units", read=AR._model_units, repeat=True), Attr("gravity", read=AR._model_gravity)),
         D.ModelDecl),
    Kind("defaults", (
        Attr("fiber_stiffness", dim=U.STIFFNESS, sign=">", what="fiber_stiffness", plausible="stiffness", default=20.0),
        Attr("fiber_toe", dim=U.LENGTH, sign=">=", what="fiber_toe", default=0.0),
        _ref("cartilage_material", "material", None),
        Attr("friction", dim=U.DIMENSIONLESS, sign=">=", what="friction", plausible="friction", default=0.05),
        Attr("bone_density", dim=U.DENSITY, sign=">", what="bone density", plausible="density", default=1.9e-9),
        Attr("site_tolerance", dim=U.LENGTH, sign=">", what="site_tolerance", default=D.DEFAULT_SITE_TOLERANCE),
        Attr("bony_stiffness", dim=U.PENALTY, sign=">", what="bony_stiffness", default=2000.0)), D.Defaults),
    Kind("material", (Attr("kind", read=AR._mat_kind), Attr("source", read=AR._mat_source),
                      Attr("strain", read=AR._mat_strain, required=True),
                      Attr("stress", read=AR._mat_stress, required=True),
                      Attr("density", dim=U.DENSITY, sign=">", what="density", plausible="density", default=1.0e-9)),
         D.MaterialDecl, "materials", "materials"),
    Kind("bone", (Attr("mesh", read=AR._bone_mesh, required=True, spanned=True, default="", blame=1),
                  Attr("density", dim=U.DENSITY, sign=">", what="density", param=True, fallback="bone_density",
                       plausible="density",
                       geometry=True, blame=6),
                  Attr("frame", read=AR._bone_frame, blame=5),
                  Attr("landmark", read=AR._bone_landmark, repeat=True, blame=3),
                  Attr("exclude_above", dim=U.LENGTH, blame=4), Attr("ground", read=AR._bone_ground),
                  Attr("offset", read=AR._bone_offset, blame=2), Attr("turn", read=AR._bone_turn, blame=2)),
         D.BoneDecl, "bones", "bones", ("bones",)),
    Kind("site", (_ref("bone", "bone", required=True, blame=7), Attr("at", read=AR._site_at, required=True, blame=1),
                  Attr("width", dim=U.LENGTH, sign=">=", what="width", plausible="width", default=0.0, blame=2),
                  Attr("along", read=AR._site_along, spanned=True, blame=3),
                  Attr("width2", dim=U.LENGTH, sign=">=", what="width2", plausible="width", default=0.0, blame=4),
                  Attr("along2", read=AR._site_along2, spanned=True, blame=5),
                  Attr("tolerance", dim=U.LENGTH, sign=">", what="tolerance", blame=6)),
         D.SiteDecl, "sites", "sites"),
    Kind("ligament", (Attr("group", read=AR._lig_group), _ref("origin", "site", required=True, blame=3),
                      _ref("insertion", "site", required=True, blame=4), _FIBERS,
                      replace(_TOE, blame=2), _STIFFNESS, Attr("source", read=AR._lig_source)),
         D.LigamentDecl, "ligaments", "ligaments", ("ligaments", "ligament")),
    Kind("iom", (_ref("tibia", "bone", required=True, blame=7), _ref("fibula", "bone", required=True, blame=8),
                 Attr("distal_tibia", read=AR._iom_dt, spanned=True, required=True, blame=4),
                 Attr("distal_fibula", read=AR._iom_df, spanned=True, required=True, blame=5),
                 Attr("proximal", read=AR._iom_prox, spanned=True, required=True, blame=6), _FIBERS,
                 Attr("skewness", dim=U.DIMENSIONLESS, sign=">", what="skewness", design=True, param=True,
                      default=Design(1.0), geometry=True, blame=2),
                 Attr("first_spacing", dim=U.LENGTH, sign=">", what="first_spacing", design=True, param=True,
                      default=Design(1.0), geometry=True, blame=3),
                 replace(_TOE, blame=9), _STIFFNESS),
         D.IomDecl, "ioms", "iom", ("iom", "ioms")),
    Kind("cartilage", (_ref("bone", "bone", required=True, blame=5), _ref("facing", "bone", required=True, blame=6, field="opposing"),
                       Attr("within", dim=U.LENGTH, sign=">", what="within", default=3.0, blame=1),
                       Attr("thickness", read=AR._cart_thickness, dim=U.LENGTH, sign=">", design=True, param=True,
                            geometry=True, blame=2),
                       Attr("max_thickness", dim=U.LENGTH, sign=">", what="max_thickness", default=2.5, blame=3),
                       _ref("material", "material", None),
                       Attr("residual", dim=U.LENGTH, sign=">=", what="residual", default=0.1, blame=4)),
         D.CartilageDecl, "cartilage", "cartilage", ("cartilage", "cartilages")),
    Kind("contact", (Attr("between", read=AR._contact_between, refers="bone", every=True, required=True),
                     Attr("friction", dim=U.DIMENSIONLESS, sign=">=", what="friction", design=True, param=True,
                          plausible="friction", fallback="friction"),
                     Attr("bony_stiffness", dim=U.PENALTY, sign=">", what="bony_stiffness", param=True,
                          fallback="bony_stiffness")),
         D.ContactDecl, "contacts", "contacts", ("contacts", "contact")),
    Kind("protocol", (_ref("driven", "bone", None),), D.ProtocolDecl, "protocols", "protocols"),
    Kind("phase", (Attr("fix", read=PR._dof_op("fixed", False), refers="bone", repeat=True),
                   Attr("free", read=PR._dof_op("free", False), refers="bone", repeat=True),
                   Attr("prescribe", read=PR._dof_op("prescribed", True), refers="bone", repeat=True),
                   Attr("load", read=PR._phase_load, refers="bone", repeat=True),
                   Attr("rotate", read=PR._phase_rotate, refers="bone"), Attr("duration", read=PR._phase_duration),
                   Attr("hold", read=PR._phase_hold), Attr("steps", read=PR._phase_steps)), D.PhaseDecl),
    Kind("data", (Attr("file", read=PR._data_file, required=True, spanned=True, default=""), Attr("case", read=PR._data_case, repeat=True),
                  Attr("marker_offset", read=PR._data_marker, refers="bone", repeat=True),
                  Attr("zero_at", read=PR._data_zero), Attr("side", read=PR._data_side)),
         D.DataDecl, "datasets", "datasets"),
    Kind("study", (Attr("kind", read=PR._study_kind, required=True),
                   Attr("protocol", read=PR._study_protocols, refers="protocol", every=True),
                   Attr("protocols", read=PR._study_protocols, refers="protocol", every=True),
                   Attr("data", read=PR._study_data, refers="data"), Attr("vary", read=PR._study_vary, repeat=True),
                   Attr("responses", read=PR._study_responses, repeat=True)),
         D.StudyDecl, "studies", "studies"),
    Kind("rate_dependence", (Attr("reference_rate", read=PR._rate_reference, required=True, blame=2),
                             Attr("stiffening", read=PR._rate_stiffening, required=True, blame=1),
                             Attr("source", read=PR._rate_source)),
         D.RateDecl, "rate_dependence", "rate_dependence"),
)}

# the parameter `protocol.NAME.PHASE.force`: the magnitude of a phase's one load
LOAD_FORCE = Attr("force", dim=U.FORCE, sign=">=", what="load magnitude", param=True)
NAMED = {k.name: k for k in KINDS.values() if k.table is not None}  # blocks written `KIND NAME { ... }`
PARAM_KINDS = {k.name: k for k in NAMED.values() if k.params}  # kinds with parameter paths


def param_attr(kind: str, field: str) -> Attr | None:
    """The Attr behind parameter path `kind.NAME.field` (`protocol...force`: LOAD_FORCE), None if none."""
    if kind == "protocol":
        return LOAD_FORCE if field == "force" else None
    a = KINDS[kind].attr(field) if kind in KINDS else None
    return a if a is not None and a.param else None


def new_decl(kind: str, *args):
    """A declaration of `kind` with every table attribute it does not define itself at its default."""
    k = KINDS[kind]
    obj = k.decl(*args)
    fill_defaults(kind, obj)
    return obj


def fill_defaults(kind: str, obj) -> None:
    """Table attributes the declaration class does not define start at their table default."""
    for a in KINDS[kind].attrs:
        if (a.read is None or a.dim is not None or a.spanned) and not hasattr(obj, a.decl_field):
            setattr(obj, a.decl_field, a.default)
            if (a.refers and a.read is None) or a.spanned:
                setattr(obj, f"{a.decl_field}_span", None)


def value_of(decl, kind: str, name: str, defaults) -> float | None:
    """A numeric attribute's lowered value: as written, else the `defaults` block's, else the table default."""
    a = KINDS[kind].attr(name)
    v = getattr(decl, a.decl_field, None)
    if v is None and a.fallback is not None:
        return getattr(defaults, a.fallback)
    v = a.default if v is None else v
    return v.value if isinstance(v, Design) else v


def ir_value(obj, attr: Attr) -> float:
    """A parameter's current value on a lowered IR object (a per-point list: its mean)."""
    v = getattr(obj, attr.ir_fields[0])
    return float(np.mean(v)) if isinstance(v, (list, tuple)) else float(v)


def lowered(ir_class, decl, kind: str, defaults, **given):
    """The IR object of a declaration: the fields the lowering computed (`given`) plus every
    numeric table attribute whose IR field `ir_class` has and `given` does not set (value_of)."""
    for a in KINDS[kind].attrs:
        f = a.ir_fields[0]
        if a.dim is not None and f not in given and f in ir_class.model_fields:
            given[f] = value_of(decl, kind, a.name, defaults)
    return ir_class(**given)


def _ir_default(a: Attr):
    """The default of a table-declared IR field: the table default, else the `defaults` block's."""
    d = a.default
    if d is None and a.fallback is not None:
        d = KINDS["defaults"].attr(a.fallback).default
    if d is None:
        raise TypeError(f"kinds.py: attribute `{a.name}` declares an IR field (handling) but has no default")
    return d.value if isinstance(d, Design) else d


def declared_ir(kind: str) -> tuple[Attr, ...]:
    """The attributes of `kind` whose IR field the table declares (those with `handling`)."""
    out = tuple(a for a in KINDS[kind].attrs if a.handling)
    for a in out:
        if kind not in TABLE_LOWERED or a.dim is None or len(a.handling) != 6:
            raise TypeError(f"kinds.py: `{kind}.{a.name}` declares an IR field: it must be numeric (dim), on a kind "
                            f"lowered by `lowered` {TABLE_LOWERED}, with one handling letter per consumer (6)")
    return out


def table_fields(kind: str, base: type) -> type:
    """The IR base class of `kind`: `base` plus one field per table-declared attribute (model.py
    derives Ligament, IOM, CartilageLayer and Contact from it; `base` itself when there are none)."""
    attrs = declared_ir(kind)
    if not attrs:
        return base
    from pydantic import create_model

    fields = {a.ir_fields[0]: (int if a.integer else float, _ir_default(a)) for a in attrs}
    return create_model(f"_{kind.title()}TableFields", __base__=base, __module__=base.__module__, **fields)

"""What each consumer of the IR does with every IR field, and the warnings for what it cannot honour.

Every field of every anklelang.model class has one letter per consumer (CONSUMERS order):

    U  used: the consumer honours it
    I  identity or provenance (names, spans, sources, hashes): nothing physical to honour
    C  compiled away: the compiler lowered it into other IR fields, which the consumer reads
    N  outside the consumer's job (inertia in a quasi-static solve, studies in a driver, ...)
    W  cannot be honoured: `unhonoured(model, consumer)` warns, naming the attribute and its
       spec line, when the IR carries a value other than the field's default
    X  cannot be fully honoured; the consumer itself warns, more specifically (see NOTES)

A numeric attribute whose IR field kinds.py declares (`Attr.handling`) brings its letters and
notes with it (`_table_declared`): it needs no line here.
tests/test_ir_audit.py walks the IR classes and fails on a field without a declaration, so a
new IR field cannot reach a backend unnoticed.  The drivers put `unhonoured` into their run
notes, the LS-DYNA and CalculiX exports into their warnings.
"""
from __future__ import annotations

import math

from anklelang import kinds as K
from anklelang.kinds import KINDS

CONSUMERS = ("static", "dynamic", "lsdyna", "viewer", "diagnosis", "calculix")

_ID = "IIIIII"
_PHYS = "UUUNUU"  # forces and kinematics: both drivers, the deck and the diagnosis (through the static driver)
_ALL = "UUUUUU"
_COMPILED = "CCCCCC"
_INERTIA = "NUUNNN"  # quasi-static solves have no inertia (the diagnosis runs the static driver)
_TIME = "NUUNNN"  # durations and rates: only rate_dependence makes a quasi-static answer depend on them
_STUDY = "NNNNUN"  # read by studies and the diagnosis, not by a driver, the deck or the viewer

HANDLING: dict[str, str] = {
    # Span, Frame
    "Span.file": _ID, "Span.line": _ID, "Span.col": _ID,
    "Frame.origin": _ALL, "Frame.axes": _ALL,
    # Bone
    "Bone.name": _ID, "Bone.mesh_file": "UUUUUU", "Bone.mesh_sha256": _ID, "Bone.mesh_to_world": "UUUUUU",
    # mass and centre of mass: the weight under Model.gravity (both drivers, the deck's *LOAD_BODY, the
    # CalculiX deck's load on a centre-of-mass node), and the dynamic driver's inertia
    "Bone.watertight": _COMPILED, "Bone.density": "CCUNCN", "Bone.mass": "UUUNUU", "Bone.com": "UUUNUU",
    "Bone.inertia": _INERTIA, "Bone.frame": _ALL, "Bone.landmarks": "CCCUCC", "Bone.offset": _COMPILED, "Bone.turn": _COMPILED,
    "Turn.angle": _COMPILED, "Turn.axis": _COMPILED, "Turn.point": _COMPILED,
    "Bone.span": _ID,
    # Site (fiber geometry is lowered into FiberSet)
    "Site.name": _ID, "Site.bone": "CCCUCC", "Site.center": "CCCUCC", "Site.width": "CCCUCC",
    "Site.direction": "CCCUCC", "Site.width2": "CCCUCC", "Site.direction2": "CCCUCC", "Site.span": _ID,
    # FiberSet: what the force model reads
    "FiberSet.origin_bone": _ALL, "FiberSet.insertion_bone": _ALL, "FiberSet.origin": _ALL,
    "FiberSet.insertion": _ALL, "FiberSet.rest_length": _PHYS, "FiberSet.toe": _PHYS,
    "FiberSet.stiffness": _PHYS,
    # Ligament / IOM: the declared values (the physics reads the FiberSet built from them)
    "Ligament.name": _ID, "Ligament.group": "NNNUUN", "Ligament.origin_site": "CCCUUC",
    "Ligament.insertion_site": "CCCUUC", "Ligament.n_fibers": "CCCCUC", "Ligament.toe": "CCCCUC",
    "Ligament.stiffness": "CCCCUC", "Ligament.l0": "CCCCUC", "Ligament.fibers": _ALL, "Ligament.source": _ID,
    "Ligament.span": _ID,
    "IOM.name": _ID, "IOM.tibia": "CCCUUC", "IOM.fibula": "CCCUUC", "IOM.n_fibers": "CCCCUC",
    "IOM.skewness": "CCCCUC", "IOM.first_spacing": "CCCCUC", "IOM.toe": "CCCCUC", "IOM.stiffness": "CCCCUC",
    "IOM.positions": "CCCUCC", "IOM.fibers": _ALL, "IOM.distal_tibia": "CCCUCC", "IOM.distal_fibula": "CCCUCC",
    "IOM.proximal": "CCCUUC", "IOM.span": _ID,
    # materials, cartilage, contacts
    "MaterialCurve.name": _ID, "MaterialCurve.strain": _PHYS, "MaterialCurve.stress": _PHYS,
    "MaterialCurve.density": "NWUNNN", "MaterialCurve.span": _ID,
    "CartilageLayer.name": _ID, "CartilageLayer.bone": _ALL, "CartilageLayer.opposing": "CCUUCC",
    "CartilageLayer.material": _PHYS, "CartilageLayer.points": _ALL, "CartilageLayer.normals": "CCUUCU",
    "CartilageLayer.areas": "UUUNUC", "CartilageLayer.thickness": _ALL, "CartilageLayer.auto_thickness": _COMPILED,
    "CartilageLayer.gap_before": "IIIIII", "CartilageLayer.gap_after": "IIIIII",  # compiler's read-outs
    "CartilageLayer.within": _COMPILED, "CartilageLayer.max_thickness": _COMPILED,
    "CartilageLayer.residual": _COMPILED, "CartilageLayer.span": _ID,
    "Contact.name": _ID, "Contact.bone_a": _PHYS, "Contact.bone_b": _PHYS, "Contact.layers": _PHYS,
    "Contact.friction": _PHYS, "Contact.bony_stiffness": _PHYS, "Contact.span": _ID,
    # protocols
    "Load.bone": _PHYS, "Load.force": _PHYS, "Load.direction": _PHYS, "Load.point": "UUUNUX",
    "Rotation.bone": _PHYS, "Rotation.axis": _PHYS, "Rotation.point": _PHYS, "Rotation.angle": _PHYS,
    "Rotation.rate": "UUUNUU",  # static: through rate_dependence only (a quasi-static answer has no time)
    "Rotation.frame": "UUWNUX",  # the deck turns about a fixed (global or VID) axis
    "Phase.name": _ID, "Phase.kind": _PHYS, "Phase.duration": _TIME, "Phase.steps": "UUNNUU",
    "Phase.loads": _PHYS, "Phase.rotation": _PHYS, "Phase.dofs": _PHYS, "Phase.span": _ID,
    "Protocol.name": _ID, "Protocol.phases": _PHYS, "Protocol.driven_bone": _PHYS, "Protocol.span": _ID,
    # data, studies
    "MarkerOffset.bone": _STUDY, "MarkerOffset.rotation": _STUDY, "MarkerOffset.translation": _STUDY,
    "DataSet.name": _ID, "DataSet.file": _STUDY, "DataSet.cases": _STUDY, "DataSet.span": _ID,
    "DataSet.marker_offsets": _STUDY, "DataSet.zero_at": _STUDY,
    "DataSet.zero_load": _STUDY, "DataSet.zero_angle": _STUDY, "DataSet.side": _STUDY,
    "DesignVariable.path": _STUDY, "DesignVariable.lower": _STUDY, "DesignVariable.upper": _STUDY,
    "DesignVariable.default": _STUDY, "DesignVariable.integer": _STUDY,
    "Study.name": _ID, "Study.kind": _STUDY, "Study.variables": _STUDY, "Study.protocols": _STUDY,
    "Study.data": _STUDY, "Study.responses": _STUDY, "Study.options": _STUDY, "Study.span": _ID,
    "RateDependence.name": _ID, "RateDependence.reference_rate": "UUXNUU", "RateDependence.stiffening": "UUXNUU",
    "RateDependence.source": _ID, "RateDependence.span": _ID,
    # the model
    "Model.name": _ID, "Model.title": _ID, "Model.side": _COMPILED, "Model.source_file": _ID,
    "Model.source_hash": _ID, "Model.bones": _ALL, "Model.ground": _ALL, "Model.sites": "CCCUCC",
    "Model.ligaments": _ALL, "Model.iom": _ALL, "Model.materials": _PHYS, "Model.cartilage": _ALL,
    "Model.contacts": _PHYS, "Model.protocols": _PHYS, "Model.datasets": _STUDY, "Model.studies": _STUDY,
    "Model.parameters": "NNNNUN", "Model.rate_dependence": "UUXNUU",
    "Model.gravity": "UUUNUU", "Gravity.acceleration": "UUUNUU", "Gravity.span": _ID,
}

# why a W or X field cannot be honoured (the W text is the warning)
NOTES = {
    ("MaterialCurve.density", "dynamic"): "cartilage layers are massless in the dynamic driver (bone masses "
                                          "come from the meshes); the density is used by the LS-DYNA deck only",
    ("Rotation.frame", "lsdyna"): "the deck turns the bone about a fixed axis (a global axis or a *DEFINE_VECTOR); "
                                  "a body-fixed axis is followed only while the bone carries no other rotation",
    ("RateDependence.reference_rate", "lsdyna"): "backends.lsdyna.export._rate_dependence warns with the factor",
    ("RateDependence.stiffening", "lsdyna"): "backends.lsdyna.export._rate_dependence warns with the factor",
    ("Model.rate_dependence", "lsdyna"): "backends.lsdyna.export._rate_dependence warns with the factor",
    ("Load.point", "calculix"): "a load at a point is a force plus a fixed moment on the rotation node; "
                                "backends.calculix.deck._unsupported warns",
    ("Rotation.frame", "calculix"): "the rotation node turns about a world axis; backends.calculix.deck "
                                    "warns for a body-frame rotation",
}


def _table_declared() -> None:
    """Add the handling and notes of the IR fields kinds.py declares (attributes with `handling`)."""
    for kind in KINDS.values():
        if kind.ir is None or not any(a.handling for a in kind.attrs):
            continue
        cls = _ir_class(kind)
        for a in K.declared_ir(kind.name):
            field = f"{cls}.{a.ir_fields[0]}"
            HANDLING[field] = a.handling
            NOTES.update({(field, who): why for who, why in a.notes})


def handling(field: str, consumer: str) -> str:
    """The letter of `field` ("Class.field") for `consumer`."""
    return HANDLING[field][CONSUMERS.index(consumer)]


def _where(span) -> str:
    return f"{span.file}:{span.line}:{span.col}: " if span is not None else ""


def unhonoured(model, consumer: str) -> list[str]:
    """Warnings for the W fields of `consumer` that this model sets to something other than the
    default: 'FILE:LINE:COL: warning: <object> <name>: attribute `x` ... (why)'."""
    out = []
    for (field, who), why in NOTES.items():
        if who != consumer or handling(field, consumer) != "W":
            continue
        cls, attr = field.split(".")
        for obj, span, label in _instances(model, cls):
            if not _is_default(getattr(obj, attr), type(obj).model_fields[attr].default):
                out.append(f"{_where(span)}warning: {label}: attribute `{attr}` "
                           f"({getattr(obj, attr)!r}) is not honoured by the {consumer} backend: {why}")
    return out


def _is_default(value, default) -> bool:
    """Equal to the default (numbers to rounding: 1000 kg/m^3 in a spec is the default 1e-9 t/mm^3)."""
    if isinstance(value, float) and isinstance(default, float):
        return math.isclose(value, default, rel_tol=1e-9, abs_tol=0.0)
    return value == default


def _instances(model, cls: str):
    """(object, span, label) of every IR object of class `cls` in the model (spans: its own, else its phase's)."""
    if cls == "MaterialCurve":
        return [(m, getattr(m, "span", None), f"material {m.name}") for m in model.materials]
    if cls == "Gravity":
        return [(model.gravity, model.gravity.span, "model gravity")] if model.gravity is not None else []
    if cls == "Model":  # its own fields: reported through their classes (Model.gravity through Gravity)
        return []
    if cls == "Rotation":
        return [(ph.rotation, ph.span, f"protocol {p.name} phase {ph.name} rotation")
                for p in model.protocols for ph in p.phases if ph.rotation is not None]
    for kind in KINDS.values():  # a named block kind's objects: the Model field its table entry names
        objs = getattr(model, kind.ir, None) if kind.ir else None
        if objs is None or _ir_class(kind) != cls:
            continue
        objs = objs if isinstance(objs, list) else [objs]
        return [(o, getattr(o, "span", None), f"{kind.name} {o.name}") for o in objs]
    raise KeyError(f"no instance reader for IR class {cls} (add one to anklelang.ir_audit._instances)")


def _ir_class(kind) -> str:
    """The IR class name of a kind's Model field (list[Ligament] -> Ligament)."""
    from anklelang.model import Model

    ann = Model.model_fields[kind.ir].annotation
    while getattr(ann, "__args__", None):  # list[X], X | None
        ann = ann.__args__[0]
    return getattr(ann, "__name__", "")


_table_declared()

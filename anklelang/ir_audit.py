"""What each consumer of the IR does with every IR field, and the warnings for what it cannot honour.

Every field of every anklelang.model class has one letter per consumer (CONSUMERS order):

    U  used: the consumer honours it
    I  identity or provenance (names, spans, sources, hashes): nothing physical to honour
    C  compiled away: the compiler lowered it into other IR fields, which the consumer reads
    N  outside the consumer's job (inertia in a quasi-static solve, studies in a driver, ...)
    W  cannot be honoured: `unhonoured(model, consumer)` warns, naming the attribute and its
       spec line, when the IR carries a value other than the field's default
    X  cannot be fully honoured; the consumer itself warns, more specifically (see NOTES)

tests/test_ir_audit.py walks the IR classes and fails on a field without a declaration, so a
new IR field cannot reach a backend unnoticed.  The drivers put `unhonoured` into their run
notes, the LS-DYNA export into its warnings.
"""
from __future__ import annotations

import math

CONSUMERS = ("static", "dynamic", "lsdyna", "viewer", "diagnosis")

_ID = "IIIII"
_PHYS = "UUUNU"  # forces and kinematics: both drivers, the deck and the diagnosis (through the static driver)
_ALL = "UUUUU"
_COMPILED = "CCCCC"
_INERTIA = "NUUNN"  # quasi-static solves have no inertia (the diagnosis runs the static driver)
_TIME = "NUUNN"  # durations and rates: only rate_dependence makes a quasi-static answer depend on them
_STUDY = "NNNNU"  # read by studies and the diagnosis, not by a driver, the deck or the viewer

HANDLING: dict[str, str] = {
    # Span, Frame
    "Span.file": _ID, "Span.line": _ID, "Span.column": _ID,
    "Frame.origin": _ALL, "Frame.axes": _ALL,
    # Bone
    "Bone.name": _ID, "Bone.mesh_file": _ALL, "Bone.mesh_sha256": _ID, "Bone.mesh_to_world": _ALL,
    "Bone.watertight": _COMPILED, "Bone.density": "NCUNN", "Bone.mass": _INERTIA, "Bone.com": "NUUNN",
    "Bone.inertia": _INERTIA, "Bone.frame": _ALL, "Bone.landmarks": "CCCUC", "Bone.offset": _COMPILED,
    "Bone.span": _ID,
    # Site (fiber geometry is lowered into FiberSet)
    "Site.name": _ID, "Site.bone": "CCCUC", "Site.center": "CCCUC", "Site.width": "CCCUC",
    "Site.direction": "CCCUC", "Site.width2": "CCCUC", "Site.direction2": "CCCUC", "Site.span": _ID,
    # FiberSet: what the force model reads
    "FiberSet.origin_bone": _ALL, "FiberSet.insertion_bone": _ALL, "FiberSet.origin": _ALL,
    "FiberSet.insertion": _ALL, "FiberSet.rest_length": _PHYS, "FiberSet.toe": _PHYS,
    "FiberSet.stiffness": _PHYS,
    # Ligament / IOM: the declared values (the physics reads the FiberSet built from them)
    "Ligament.name": _ID, "Ligament.group": "NNNUU", "Ligament.origin_site": "CCCUU",
    "Ligament.insertion_site": "CCCUU", "Ligament.n_fibers": "CCCCU", "Ligament.toe": "CCCCU",
    "Ligament.stiffness": "CCCCU", "Ligament.l0": "CCCCU", "Ligament.fibers": _ALL, "Ligament.source": _ID,
    "Ligament.span": _ID,
    "IOM.name": _ID, "IOM.tibia": "CCCUU", "IOM.fibula": "CCCUU", "IOM.n_fibers": "CCCCU",
    "IOM.skewness": "CCCCU", "IOM.first_spacing": "CCCCU", "IOM.toe": "CCCCU", "IOM.stiffness": "CCCCU",
    "IOM.positions": "CCCUC", "IOM.fibers": _ALL, "IOM.distal_tibia": "CCCUC", "IOM.distal_fibula": "CCCUC",
    "IOM.proximal": "CCCUU", "IOM.span": _ID,
    # materials, cartilage, contacts
    "MaterialCurve.name": _ID, "MaterialCurve.strain": _PHYS, "MaterialCurve.stress": _PHYS,
    "MaterialCurve.density": "NWUNN", "MaterialCurve.span": _ID,
    "CartilageLayer.name": _ID, "CartilageLayer.bone": _ALL, "CartilageLayer.opposing": "CCUUC",
    "CartilageLayer.material": _PHYS, "CartilageLayer.points": _ALL, "CartilageLayer.normals": "CCUUC",
    "CartilageLayer.areas": _PHYS, "CartilageLayer.thickness": _ALL, "CartilageLayer.auto_thickness": _COMPILED,
    "CartilageLayer.gap_before": "IIIII", "CartilageLayer.gap_after": "IIIII",  # compiler's read-outs
    "CartilageLayer.within": _COMPILED, "CartilageLayer.max_thickness": _COMPILED,
    "CartilageLayer.residual": _COMPILED, "CartilageLayer.span": _ID,
    "Contact.name": _ID, "Contact.bone_a": _PHYS, "Contact.bone_b": _PHYS, "Contact.layers": _PHYS,
    "Contact.friction": _PHYS, "Contact.bony_stiffness": _PHYS, "Contact.span": _ID,
    # protocols
    "Load.bone": _PHYS, "Load.force": _PHYS, "Load.direction": _PHYS, "Load.point": _PHYS,
    "Rotation.bone": _PHYS, "Rotation.axis": _PHYS, "Rotation.point": _PHYS, "Rotation.angle": _PHYS,
    "Rotation.rate": "UUUNU",  # static: through rate_dependence only (a quasi-static answer has no time)
    "Rotation.frame": "UUWNU",  # the deck turns about a fixed (global or VID) axis
    "Phase.name": _ID, "Phase.kind": _PHYS, "Phase.duration": _TIME, "Phase.steps": "UUNNU",
    "Phase.loads": _PHYS, "Phase.rotation": _PHYS, "Phase.dofs": _PHYS, "Phase.span": _ID,
    "Protocol.name": _ID, "Protocol.phases": _PHYS, "Protocol.driven_bone": _PHYS, "Protocol.span": _ID,
    # data, studies
    "MarkerOffset.bone": _STUDY, "MarkerOffset.rotation": _STUDY, "MarkerOffset.translation": _STUDY,
    "DataSet.name": _ID, "DataSet.file": _STUDY, "DataSet.cases": _STUDY, "DataSet.span": _ID,
    "DataSet.marker_offsets": _STUDY,
    "DesignVariable.path": _STUDY, "DesignVariable.lower": _STUDY, "DesignVariable.upper": _STUDY,
    "DesignVariable.default": _STUDY, "DesignVariable.integer": _STUDY,
    "Study.name": _ID, "Study.kind": _STUDY, "Study.variables": _STUDY, "Study.protocols": _STUDY,
    "Study.data": _STUDY, "Study.responses": _STUDY, "Study.options": _STUDY, "Study.span": _ID,
    "RateDependence.name": _ID, "RateDependence.reference_rate": "UUXNU", "RateDependence.stiffening": "UUXNU",
    "RateDependence.source": _ID, "RateDependence.span": _ID,
    # the model
    "Model.name": _ID, "Model.title": _ID, "Model.side": _COMPILED, "Model.source_file": _ID,
    "Model.source_hash": _ID, "Model.bones": _ALL, "Model.ground": _ALL, "Model.sites": "CCCUC",
    "Model.ligaments": _ALL, "Model.iom": _ALL, "Model.materials": _PHYS, "Model.cartilage": _ALL,
    "Model.contacts": _PHYS, "Model.protocols": _PHYS, "Model.datasets": _STUDY, "Model.studies": _STUDY,
    "Model.parameters": "NNNNU", "Model.rate_dependence": "UUXNU",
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
}


def handling(field: str, consumer: str) -> str:
    """The letter of `field` ("Class.field") for `consumer`."""
    return HANDLING[field][CONSUMERS.index(consumer)]


def _where(span) -> str:
    return f"{span.file}:{span.line}:{span.column}: " if span is not None else ""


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
    if cls == "Rotation":
        return [(ph.rotation, ph.span, f"protocol {p.name} phase {ph.name} rotation")
                for p in model.protocols for ph in p.phases if ph.rotation is not None]
    raise KeyError(f"no instance reader for IR class {cls} (add one to anklelang.ir_audit._instances)")

"""The resolver's output: typed declarations in IR units, one dataclass per block kind.

The fields here are the ones a kind's own readers fill.  Numbers and references to other
blocks are not repeated here: `kinds.new_decl` sets every attribute of the kind's table
(`anklelang.kinds.KINDS`) to its table default, and the generic readers overwrite it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from anklelang import ast as A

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
# the options each study kind's runner reads (anklec study / diagnose); any other is reported, not ignored
STUDY_OPTIONS = {"sensitivity": ("samples", "seed"),
                 "optimization": ("method", "seed", "population", "generations", "outer", "evaluations"),
                 "evaluation": (), "diagnosis": ()}
RATE_TARGETS = ("ligaments",)  # what a rate_dependence block applies to (every ligament and IOM fiber)
STIFFENING_RANGE = (-0.5, 5.0)  # sane log-rate stiffening coefficients (ligaments: ~0.02-0.3)


@dataclass
class ModelDecl:
    name: str = "model"
    title: str = ""
    side: str = "right"
    side_span: A.Span | None = None
    units: list[str] = field(default_factory=list)
    gravity: np.ndarray | None = None  # mm/s^2, tibia frame (`gravity G m/s^2 direction (x, y, z)`); None: off
    gravity_span: A.Span | None = None
    span: A.Span | None = None


class Defaults:
    """The `defaults` block: every attribute and its default are in kinds.KINDS["defaults"]."""


@dataclass
class MaterialDecl:
    name: str
    span: A.Span
    kind: str = "cartilage"
    source: str = ""
    strain: list[float] = field(default_factory=list)
    stress: list[float] = field(default_factory=list)


@dataclass
class LandmarkDecl:
    name: str
    span: A.Span
    point: np.ndarray | None = None  # mesh coords; None = auto


@dataclass
class BoneDecl:
    name: str
    span: A.Span
    frame: str = "centroid"  # tibia | centroid | landmark
    frame_landmark: str | None = None
    frame_span: A.Span | None = None
    landmarks: dict[str, LandmarkDecl] = field(default_factory=dict)
    ground: bool = False
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    turn: "TurnDecl | None" = None  # rigid rotation offset (after `offset`), tibia frame


@dataclass
class TurnDecl:
    """`turn angle A deg about (x, y, z) through (x, y, z) mm`: the bone's neutral pose turned
    rigidly about an axis through a point, both in the tibia frame (a rotation offset)."""
    angle: float  # rad
    axis: np.ndarray  # unit vector, tibia frame
    point: np.ndarray  # mm, tibia frame (after the translation offset)
    span: A.Span | None = None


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
    at: PointRef | None = None


@dataclass
class LigamentDecl:
    name: str
    span: A.Span
    group: str = "other"
    source: str = ""


@dataclass
class IomDecl:
    name: str
    span: A.Span


@dataclass
class CartilageDecl:
    name: str
    span: A.Span


@dataclass
class ContactDecl:
    name: str
    span: A.Span
    bones: list[tuple[str, A.Span]] = field(default_factory=list)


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
    rotate_written: bool = False  # a 'rotate' line exists (even if it had errors)


@dataclass
class ProtocolDecl:
    name: str
    span: A.Span
    phases: list[PhaseDecl] = field(default_factory=list)
    read_errors: bool = False  # one of its statements was rejected: checks of what it reaches would mislead


@dataclass
class DataDecl:
    name: str
    span: A.Span
    cases: list[tuple[str, str, A.Span]] = field(default_factory=list)
    case_spans: dict[str, A.Span] = field(default_factory=dict)  # case -> the span of its name on the `case` line
    marker_offsets: list[tuple] = field(default_factory=list)  # (bone, span, rotation rad, translation mm)
    zero_at: str | None = None  # phase at whose end the recordings were zeroed (or last_phase_start)
    zero_span: A.Span | None = None
    zero_load: float | None = None  # `zero_at PHASE at 50 N`: part-way, where the phase's ramped load is 50 N
    zero_angle: float | None = None  # `zero_at PHASE at 10 deg`: where its rotation has turned 10 deg (rad)
    zero_value_span: A.Span | None = None
    side: str | None = None  # `side left`: recordings of the other foot than the model's (mirrored on reading)
    side_span: A.Span | None = None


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
    option_spans: dict = field(default_factory=dict)  # option -> the span of its line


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

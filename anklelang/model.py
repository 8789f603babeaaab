"""The compiled, backend-neutral ankle model (IR).

Backends (DART, LS-DYNA), studies and the diagnosis read only this module's
objects, never the AST.  Everything geometric is resolved here once, by the
compiler.

Conventions (fixed, documented in docs/architecture.md):

* Units: length mm, force N, time s, mass tonne (t = 1000 kg), so that
  N = t*mm/s^2 is consistent (the LS-DYNA mm-t-s system).  Stiffness N/mm,
  moment N*mm, pressure/stress MPa (N/mm^2), density t/mm^3.  Angles are in
  **radians** inside the IR; the spec and the result tables use degrees.
* World frame = the tibia anatomical frame in the neutral, unloaded pose:
  +Z distal (inferior), +Y toward the medial malleolus apex, X = Y x Z.
  Every position in the IR is in this frame.  ``Bone.mesh_to_world`` maps the
  mesh file's coordinates (mm) to it (it includes the bone's rigid offset).
* DOF order for per-bone states: tx, ty, tz (translation of the bone origin
  along world X/Y/Z) then rx, ry, rz (rotation about world X/Y/Z axes through
  the bone origin).
* Ligament, IOM, CartilageLayer and Contact also carry the IR fields their
  kinds.py entries declare (`Attr.handling`, see kinds.table_fields): a new
  numeric attribute needs no line here.
"""
from __future__ import annotations

import math
from functools import cached_property
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from anklelang.dofs import DOF_NAMES  # noqa: F401 (re-exported: the IR's DOF order)
from anklelang.kinds import table_fields

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Mat4 = tuple[tuple[float, float, float, float], ...]

DofState = Literal["fixed", "free", "prescribed"]


class Frozen(BaseModel):
    """Base for IR objects: immutable, JSON-serialisable, arrays via properties."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=False, defer_build=True)


class Span(Frozen):
    """Where an IR object came from in the spec (for messages from backends)."""

    file: str
    line: int
    col: int


class Frame(Frozen):
    """A right-handed frame: origin and axes (columns of R) in world coordinates."""

    origin: Vec3
    axes: Mat3  # rows are the X, Y, Z axis unit vectors in world coordinates

    @property
    def R(self) -> np.ndarray:
        """3x3 rotation whose columns are the frame axes in world coordinates."""
        return np.asarray(self.axes, dtype=float).T


class Turn(Frozen):
    """A bone's rotation offset (spec `turn`): `angle` rad about `axis` through `point`, tibia frame."""

    angle: float
    axis: Vec3
    point: Vec3


class Bone(Frozen):
    name: str
    mesh_file: str  # absolute path of the mesh used
    mesh_sha256: str
    mesh_to_world: Mat4  # 4x4 homogeneous, mesh coords (mm) -> world (tibia frame)
    watertight: bool
    density: float  # t/mm^3
    mass: float  # t
    com: Vec3  # centre of mass, world
    inertia: Mat3  # about com, world axes, t*mm^2
    frame: Frame  # anatomical frame of the bone at neutral, world coords
    landmarks: dict[str, Vec3] = Field(default_factory=dict)  # world coords
    offset: Vec3 = (0.0, 0.0, 0.0)  # rigid offset applied (world mm)
    turn: Turn | None = None  # rotation offset applied after `offset` (in mesh_to_world)
    span: Span | None = None

    @property
    def T(self) -> np.ndarray:
        return np.asarray(self.mesh_to_world, dtype=float)


class Site(Frozen):
    """An insertion site as resolved on its bone (world coordinates)."""

    name: str
    bone: str
    center: Vec3  # on the bone surface
    width: float  # mm, spread along `direction`
    direction: Vec3  # unit
    width2: float = 0.0  # optional second width, along `direction2`
    direction2: Vec3 | None = None
    span: Span | None = None


class FiberSet(Frozen):
    """Fibers between two bones; fiber j joins origin[j] to insertion[j].

    Force law per fiber (tension-only bilinear):
        f = stiffness * max(0, L - rest_length - toe)
    where rest_length is the fiber length in the neutral unloaded pose.
    """

    origin_bone: str
    insertion_bone: str
    origin: list[Vec3]  # world, on the origin bone surface
    insertion: list[Vec3]  # world, on the insertion bone surface
    rest_length: list[float]  # mm, per fiber, neutral pose
    toe: float  # mm, same for all fibers of the set
    stiffness: float  # N/mm per fiber

    @property
    def n(self) -> int:
        return len(self.origin)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.asarray(self.origin, float).reshape(-1, 3),
                np.asarray(self.insertion, float).reshape(-1, 3),
                np.asarray(self.rest_length, float))


class Ligament(table_fields("ligament", Frozen)):
    name: str
    group: str  # deltoid | lateral | syndesmotic | midfoot | ... (free text, used for toggles)
    origin_site: str
    insertion_site: str
    n_fibers: int
    toe: float  # mm
    stiffness: float  # N/mm per fiber
    l0: float  # mm, mean fiber rest length (the thesis's initial ligament length)
    fibers: FiberSet
    source: str = ""  # literature source of the values (free text)
    span: Span | None = None


class IOM(table_fields("iom", Frozen)):
    """Interosseous membrane: fibers tibia->fibula placed by a geometric series.

    Distal-most fibers are `first_spacing` apart; spacing j (proximally) is
    first_spacing * skewness**(j-1).
    """

    name: str
    tibia: str
    fibula: str
    n_fibers: int
    skewness: float
    first_spacing: float  # mm
    toe: float
    stiffness: float
    positions: list[float]  # mm from the distal-most fiber, proximally, per fiber
    fibers: FiberSet
    # placement inputs (world), kept so a fiber-count/skewness change can re-place the fibers
    distal_tibia: Vec3 | None = None
    distal_fibula: Vec3 | None = None
    proximal: Vec3 | None = None  # unit
    span: Span | None = None


class MaterialCurve(Frozen):
    """Compressive stress-strain curve (strain >= 0, stress MPa), monotone."""

    name: str
    strain: list[float]
    stress: list[float]  # MPa
    density: float = 1.0e-9  # t/mm^3 (1000 kg/m^3)
    span: Span | None = None

    def pressure(self, strain: np.ndarray) -> np.ndarray:
        """Piecewise-linear interpolation, linear extrapolation of the last segment."""
        e = np.asarray(self.strain)
        s = np.asarray(self.stress)
        x = np.asarray(strain, float)
        p = np.interp(x, e, s)
        slope = (s[-1] - s[-2]) / (e[-1] - e[-2])
        return np.where(x > e[-1], s[-1] + slope * (x - e[-1]), np.where(x > 0, p, 0.0))


class CartilageLayer(table_fields("cartilage", Frozen)):
    """Cartilage on an articular region of `bone`, facing `opposing` bone.

    Sampled as surface points of the bone (world coords) with outward normals,
    areas (mm^2) and the layer thickness at each point (mm).
    """

    name: str
    bone: str
    opposing: str
    material: str
    points: list[Vec3]
    normals: list[Vec3]
    areas: list[float]
    thickness: list[float]
    auto_thickness: bool
    gap_before: float  # min gap (mm) bone-to-bone over the region (negative = overlap)
    gap_after: float  # min residual gap once both layers are in place
    within: float = 3.0  # mm: region = bone surface within this distance of `opposing`
    max_thickness: float = 2.5  # mm: cap on auto thickness
    residual: float = 0.1  # mm: gap the auto thickness leaves between the two layers
    span: Span | None = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (np.asarray(self.points, float).reshape(-1, 3),
                np.asarray(self.normals, float).reshape(-1, 3),
                np.asarray(self.areas, float), np.asarray(self.thickness, float))


class Contact(table_fields("contact", Frozen)):
    """A contact pair between two bones (through their cartilage layers if any).

    If `layers` is empty the contact is bony: a stiff penalty on the bone
    surfaces (the baseline model).
    """

    name: str
    bone_a: str
    bone_b: str
    layers: list[str] = Field(default_factory=list)  # CartilageLayer names
    friction: float = 0.05
    bony_stiffness: float = 2000.0  # N/mm^3 penalty (pressure per mm overlap) for bony contact
    span: Span | None = None


class Load(Frozen):
    """A constant force on a bone (applied at `point`, default the bone origin)."""

    bone: str
    force: float  # N, magnitude
    direction: Vec3  # unit, world
    point: Vec3 | None = None  # world; None = bone frame origin


class Rotation(Frozen):
    """A prescribed rotation of `bone` about `axis` through `point`.

    frame='tibia': axis fixed in the world (tibia) frame.
    frame='body': axis fixed in the bone, i.e. moves with the bone.
    `angle` (rad, signed) is reached at `rate` (rad/s, > 0).
    """

    bone: str
    axis: Vec3  # unit, world (at the start of the phase if frame='body')
    point: Vec3  # world
    angle: float  # rad
    rate: float  # rad/s
    frame: Literal["tibia", "body"] = "tibia"


class Phase(Frozen):
    name: str
    kind: Literal["preload", "rotate", "hold"]
    duration: float  # s
    steps: int  # static driver load steps
    loads: list[Load] = Field(default_factory=list)  # active loads (persist from earlier phases)
    rotation: Rotation | None = None
    dofs: dict[str, tuple[DofState, ...]]  # bone -> 6 states (DOF_NAMES order)
    span: Span | None = None


class Protocol(Frozen):
    name: str
    phases: list[Phase]
    driven_bone: str | None = None  # bone whose rotation is the input angle
    span: Span | None = None


class MarkerOffset(Frozen):
    """A misregistered marker frame of `bone` in a data set (see anklelang.diagnose.markers).

    The recorded frame is off by a constant rotation (rotation vector, rad, body-fixed) and an origin
    offset (mm, tibia frame at neutral); only the comparison with the recordings changes.
    """

    bone: str
    rotation: Vec3 = (0.0, 0.0, 0.0)
    translation: Vec3 = (0.0, 0.0, 0.0)


class DataSet(Frozen):
    name: str
    file: str  # absolute path of the tidy CSV
    cases: dict[str, str]  # data case -> protocol name
    span: Span | None = None
    marker_offsets: list[MarkerOffset] = Field(default_factory=list)  # additive (diagnosis)
    zero_at: str | None = None  # recordings zeroed at the end of this phase (or "last_phase_start") ...
    zero_load: float | None = None  # ... or part-way through it: where its ramped load reaches this (N)
    zero_angle: float | None = None  # ... or where its rotation has turned this (rad, signed)
    side: Literal["right", "left"] | None = None  # the recorded foot; the other one than Model.side is mirrored


class DesignVariable(Frozen):
    path: str  # e.g. "ligament.ATiF.toe"
    lower: float
    upper: float
    default: float
    integer: bool = False


class Study(Frozen):
    name: str
    kind: Literal["sensitivity", "optimization", "evaluation", "diagnosis"]
    variables: list[DesignVariable] = Field(default_factory=list)
    protocols: list[str] = Field(default_factory=list)
    data: str | None = None
    responses: list[str] = Field(default_factory=list)  # e.g. "talus.yaw"
    options: dict[str, float | int | str | bool | list[str]] = Field(default_factory=dict)
    span: Span | None = None


RATE_FACTOR_FLOOR = 0.05  # a rate-dependent stiffness factor never falls below this


class RateDependence(Frozen):
    """Rate-dependent (viscoelastic) stiffness of every fiber: ligaments and the IOM.

    A protocol loaded at `rate` (the rate of its last rotate phase) scales every fiber's
    stiffness by  max(RATE_FACTOR_FLOOR, 1 + stiffening * ln(rate / reference_rate));
    a protocol without a rotation uses the factor 1.  The fiber arrays of the IR keep the
    stiffness at the reference rate; the drivers apply the factor per run.
    """

    name: str = "ligaments"  # what it applies to: every ligament and IOM fiber
    reference_rate: float  # rad/s, > 0
    stiffening: float  # dimensionless
    source: str = ""
    span: Span | None = None

    def factor(self, rate: float | None) -> float:
        """Stiffness factor at `rate` (rad/s); None (no rotation) -> 1."""
        if rate is None:
            return 1.0
        return max(RATE_FACTOR_FLOOR, 1.0 + self.stiffening * math.log(rate / self.reference_rate))


class Gravity(Frozen):
    """The rig's gravity (spec `model { gravity G m/s^2 direction (x, y, z) }`): every bone's weight,
    its mass (Bone.mass) times `acceleration`, acts at its centre of mass (Bone.com) along it.

    A cadaver ankle in a rig has weight; in a flat valley of the tissue's energy it is what decides
    where a barely loaded bone rests (docs/validation.md, "Bone weight").  The weight of a bone
    with fixed or prescribed DOFs is carried by the rig there; the reaction moment reported is the
    tissue's, the driven bone's own loads and weight taken out.
    """

    acceleration: Vec3  # mm/s^2, world (tibia frame): +Z distal, so a leg hanging foot-down has (0, 0, 9810)
    span: Span | None = None


class Model(Frozen):
    name: str
    title: str = ""
    side: Literal["right", "left"] = "right"
    source_file: str = ""
    source_hash: str = ""  # sha256 of the spec text (with includes)
    bones: list[Bone]
    ground: str = "tibia"  # the bone whose frame is the world
    sites: list[Site] = Field(default_factory=list)
    ligaments: list[Ligament] = Field(default_factory=list)
    iom: list[IOM] = Field(default_factory=list)
    materials: list[MaterialCurve] = Field(default_factory=list)
    cartilage: list[CartilageLayer] = Field(default_factory=list)
    contacts: list[Contact] = Field(default_factory=list)
    protocols: list[Protocol] = Field(default_factory=list)
    datasets: list[DataSet] = Field(default_factory=list)
    studies: list[Study] = Field(default_factory=list)
    parameters: dict[str, float] = Field(default_factory=dict)  # every addressable numeric path -> value
    rate_dependence: RateDependence | None = None  # None: fiber stiffness does not depend on the rate
    gravity: Gravity | None = None  # None: no bone weight (the default: the spec says where down is)

    # -- lookup helpers -------------------------------------------------
    def bone(self, name: str) -> Bone:
        return _by_name(self.bones, name, "bone")

    def ligament(self, name: str) -> Ligament:
        return _by_name(self.ligaments, name, "ligament")

    def protocol(self, name: str) -> Protocol:
        return _by_name(self.protocols, name, "protocol")

    def study(self, name: str) -> Study:
        return _by_name(self.studies, name, "study")

    def material(self, name: str) -> MaterialCurve:
        return _by_name(self.materials, name, "material")

    def layer(self, name: str) -> CartilageLayer:
        return _by_name(self.cartilage, name, "cartilage layer")

    def protocol_rate(self, protocol_name: str) -> float | None:
        """Loading rate of a protocol (rad/s): the rate of its last rotate phase; None without one."""
        rates = [ph.rotation.rate for ph in self.protocol(protocol_name).phases if ph.rotation is not None]
        return rates[-1] if rates else None

    def stiffness_factor(self, protocol_name: str) -> float:
        """Factor on every fiber stiffness (ligaments and IOM) while `protocol_name` runs (1 without
        rate dependence or without a rotation)."""
        if self.rate_dependence is None:
            return 1.0
        return self.rate_dependence.factor(self.protocol_rate(protocol_name))

    def weights(self) -> list[Load]:
        """Every bone's weight as a dead load at its centre of mass (none without gravity; the
        ground bone's weight is the rig's)."""
        if self.gravity is None:
            return []
        g = np.asarray(self.gravity.acceleration, float)
        n = float(np.linalg.norm(g))
        return [Load(bone=b.name, force=float(b.mass) * n, direction=tuple(float(x) for x in g / n), point=b.com)
                for b in self.bones if b.name != self.ground and b.mass > 0]

    def fiber_sets(self) -> list[tuple[str, FiberSet]]:
        """All fiber sets (ligaments then IOM sheets) with their owner names."""
        return [(l.name, l.fibers) for l in self.ligaments] + [(m.name, m.fibers) for m in self.iom]

    def with_params(self, values: dict[str, float]) -> "Model":
        """A new Model with design-variable paths set (see anklelang.lower.variant)."""
        from anklelang.lower.variant import apply_parameters

        return apply_parameters(self, values)

    def to_json(self) -> str:
        return self.model_dump_json(indent=1)


def _by_name(items, name, what):
    for it in items:
        if it.name == name:
            return it
    raise KeyError(f"no {what} named {name!r}")

"""The IR model as a dartpy World: one skeleton per bone, every DOF its own joint.

Why a 6-joint chain per bone (prismatic X, Y, Z then revolute Z, Y', X'' at the
bone origin) rather than a FreeJoint: each protocol phase fixes, frees or
prescribes single DOFs, and DART switches kinematic/dynamic behaviour per joint
(actuator type LOCKED / VELOCITY / FORCE).  The revolute order makes the joint
angles exactly the read-out of anklelang.physics.kinematics: R = Rz(yaw) Ry(pitch)
Rx(roll) R0, so ``rz, ry, rx`` are yaw, pitch and roll and a bone with rx, ry fixed
at zero rotates about the world Z axis.  (For a bone with several rotations free
the "rotation about world X/Y/Z" of the IR is read as these Euler angles; they
coincide to first order.)

Units: DART runs in the IR's mm-t-s-N system unchanged (so forces, moments and
positions need no conversion); gravity is off because every load of a protocol
is explicit.  The meshes are attached as visual shapes only, so DART's own
collision pipeline never runs: contact forces come from the force model.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import dartpy as dart
import numpy as np

from anklelang.model import DOF_NAMES, Bone, Model, Phase, Protocol
from anklelang.physics.kinematics import zyx_angles, zyx_matrix

# (IR DOF name, joint kind, axis) in chain order from the world to the bone.
CHAIN = (("tx", "prismatic", (1.0, 0.0, 0.0)), ("ty", "prismatic", (0.0, 1.0, 0.0)),
         ("tz", "prismatic", (0.0, 0.0, 1.0)), ("rz", "revolute", (0.0, 0.0, 1.0)),
         ("ry", "revolute", (0.0, 1.0, 0.0)), ("rx", "revolute", (1.0, 0.0, 0.0)))
ACTUATOR = {"fixed": dart.dynamics.ActuatorType.LOCKED,
            "prescribed": dart.dynamics.ActuatorType.VELOCITY,
            "free": dart.dynamics.ActuatorType.FORCE}
CHAIN_INDEX = {d: i for i, (d, _k, _a) in enumerate(CHAIN)}
_LINK_MASS_FRACTION = 1e-9  # intermediate chain links: numerically present, physically nothing


def _isometry(R=None, p=None) -> dart.math.Isometry3:
    T = dart.math.Isometry3()
    T.set_identity()
    if R is not None:
        T.set_rotation(np.asarray(R, float))
    if p is not None:
        T.set_translation(np.asarray(p, float))
    return T


@dataclass
class BoneBody:
    """One bone in DART: its chain joints (by IR DOF name) and the bone's body node.

    The body node's frame is the bone's anatomical frame (origin ``origin0`` and
    axes ``R0`` at neutral), so its world transform is the bone pose."""

    bone: Bone
    skeleton: dart.dynamics.Skeleton
    joints: dict[str, dart.dynamics.Joint]
    body: dart.dynamics.BodyNode
    links: list[dart.dynamics.BodyNode]
    origin0: np.ndarray
    R0: np.ndarray
    mass: float  # physical mass (t)
    inertia_com: np.ndarray  # physical inertia about the COM, world axes at neutral (t*mm^2)
    chain_index: dict[str, int] = field(default_factory=lambda: dict(CHAIN_INDEX))  # IR DOF -> joint index
    sim_mass: float = 0.0  # simulated (possibly scaled) mass of the bone body; 0 = physical
    axis_masses: np.ndarray | None = None  # simulated mass along each chain translation (chain order)
    sim_inertia_com: np.ndarray | None = None  # simulated inertia about the COM; None = physical
    states: tuple[str, ...] = field(default=("free",) * 6)

    @property
    def mass_scale(self) -> float:
        m = float(np.max(self.axis_masses)) if self.axis_masses is not None else (self.sim_mass or self.mass)
        return m / self.mass if self.mass > 0 else 1.0


class DartModel:
    """A dartpy World built from an IR Model, with pose and DOF-state helpers."""

    def __init__(self, model: Model, world: dart.simulation.World, bodies: dict[str, BoneBody]):
        self.model, self.world, self.bodies = model, world, bodies

    @property
    def names(self) -> list[str]:
        return list(self.bodies)

    # -- poses -------------------------------------------------------------------
    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(R, p): orientation of the bone frame and position of its origin, world."""
        M = self.bodies[name].body.getWorldTransform().matrix()
        return np.array(M[:3, :3]), np.array(M[:3, 3])

    def poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {n: self.pose(n) for n in self.bodies}

    def set_pose(self, name: str, R, p) -> None:
        self.set_dofs(name, self.pose_to_dofs(name, R, p))

    def set_poses(self, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        for n, (R, p) in poses.items():
            self.set_pose(n, R, p)

    def pose_to_dofs(self, name: str, R, p) -> np.ndarray:
        """IR-ordered coordinates (tx, ty, tz, rx, ry, rz) of a bone pose."""
        b = self.bodies[name]
        yaw, pitch, roll = zyx_angles(np.asarray(R, float) @ b.R0.T)
        t = np.asarray(p, float) - b.origin0
        return np.array([t[0], t[1], t[2], roll, pitch, yaw])

    def dofs_to_pose(self, name: str, q) -> tuple[np.ndarray, np.ndarray]:
        b = self.bodies[name]
        q = np.asarray(q, float)
        return zyx_matrix(q[5], q[4], q[3]) @ b.R0, b.origin0 + q[:3]

    def dofs(self, name: str) -> np.ndarray:
        j = self.bodies[name].joints
        return np.array([j[d].getPosition(0) for d in DOF_NAMES])

    def dof_velocities(self, name: str) -> np.ndarray:
        j = self.bodies[name].joints
        return np.array([j[d].getVelocity(0) for d in DOF_NAMES])

    def set_dofs(self, name: str, q) -> None:
        j = self.bodies[name].joints
        for d, v in zip(DOF_NAMES, q):
            j[d].setPosition(0, float(v))

    def set_dof_velocities(self, name: str, qd) -> None:
        j = self.bodies[name].joints
        for d, v in zip(DOF_NAMES, qd):
            j[d].setVelocity(0, float(v))

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All bones at once (one DART call per skeleton and quantity, for time stepping):
        q, qd (m, 6) IR-ordered joint coordinates and rates, R (m, 3, 3), p (m, 3) poses and
        twists (m, 6) = (origin velocity, angular velocity), world."""
        bodies = list(self.bodies.values())
        orders = [[b.chain_index[d] for d in DOF_NAMES] for b in bodies]
        q = np.array([np.asarray(b.skeleton.getPositions())[o] for b, o in zip(bodies, orders)]).reshape(-1, 6)
        qd = np.array([np.asarray(b.skeleton.getVelocities())[o] for b, o in zip(bodies, orders)]).reshape(-1, 6)
        m = len(bodies)
        R, p, tw = np.empty((m, 3, 3)), np.empty((m, 3)), np.empty((m, 6))
        for i, b in enumerate(bodies):
            Rz = zyx_matrix(q[i, 5], 0.0, 0.0)
            Rzy = zyx_matrix(q[i, 5], q[i, 4], 0.0)
            Rrel = zyx_matrix(q[i, 5], q[i, 4], q[i, 3])
            R[i], p[i] = Rrel @ b.R0, b.origin0 + q[i, :3]
            tw[i, :3] = qd[i, :3]
            tw[i, 3:] = qd[i, 3] * Rzy[:, 0] + qd[i, 4] * Rz[:, 1] + np.array([0.0, 0.0, qd[i, 5]])
        return q, qd, R, p, tw

    def twist(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(v, w): world velocity of the bone origin and world angular velocity."""
        bn = self.bodies[name].body
        return (np.array(bn.getLinearVelocity(np.zeros(3))), np.array(bn.getAngularVelocity()))

    # -- DOF states ----------------------------------------------------------------
    def apply_dof_states(self, name: str, states) -> None:
        """fixed -> LOCKED, prescribed -> VELOCITY (command = joint velocity), free -> FORCE."""
        b = self.bodies[name]
        if len(states) != 6 or any(s not in ACTUATOR for s in states):
            raise ValueError(f"bone {name!r}: DOF states must be 6 of {sorted(ACTUATOR)}, got {states}")
        for d, s in zip(DOF_NAMES, states):
            b.joints[d].setActuatorType(ACTUATOR[s])
            b.joints[d].setCommand(0, 0.0)
        b.states = tuple(states)

    def apply_phase(self, phase: Phase) -> None:
        """DOF states of a phase; bones the phase does not list are free."""
        for n in self.bodies:
            self.apply_dof_states(n, phase.dofs.get(n, ("free",) * 6))

    # -- inertia, damping, forces ---------------------------------------------------
    def set_simulated_inertia(self, name: str, axis_masses, inertia_com) -> None:
        """Mass scaling (explicit-dynamics practice): simulated masses along the bone's
        translation DOFs (dict tx/ty/tz -> t, or one number for all) and inertia about the
        COM (world axes at neutral).  Per-axis masses are realised with the chain links:
        the chain's translations are ordered heaviest first (build_world's
        translation_order), and a link carries the difference to the next axis."""
        b = self.bodies[name]
        if np.isscalar(axis_masses):
            axis_masses = {d: float(axis_masses) for d in DOF_NAMES[:3]}
        chain_t = sorted(DOF_NAMES[:3], key=lambda d: b.chain_index[d])
        m = np.array([max(float(axis_masses[d]), b.mass) for d in chain_t])
        m = np.maximum.accumulate(m[::-1])[::-1]  # the chain can only carry non-increasing masses
        b.axis_masses, b.sim_mass = m, float(m[-1])
        b.sim_inertia_com = np.array(inertia_com, float)
        _set_body_inertia(b)

    def simulated_inertia(self, name: str) -> tuple[dict[str, float], np.ndarray]:
        b = self.bodies[name]
        chain_t = sorted(DOF_NAMES[:3], key=lambda d: b.chain_index[d])
        m = b.axis_masses if b.axis_masses is not None else np.full(3, b.mass)
        return ({d: float(v) for d, v in zip(chain_t, m)},
                b.inertia_com.copy() if b.sim_inertia_com is None else b.sim_inertia_com.copy())

    def mass_matrix(self, name: str) -> np.ndarray:
        """6x6 generalized mass in IR DOF order (DART's, chain links included)."""
        b = self.bodies[name]
        M = np.array(b.skeleton.getMassMatrix())
        order = [b.chain_index[d] for d in DOF_NAMES]
        return M[np.ix_(order, order)]

    def rate_jacobian(self, name: str) -> np.ndarray:
        """J (6x6): (origin velocity, angular velocity), world = J @ IR-ordered joint rates."""
        q = self.dofs(name)
        Rz = zyx_matrix(q[5], 0.0, 0.0)
        Rzy = zyx_matrix(q[5], q[4], 0.0)
        J = np.zeros((6, 6))
        J[:3, :3] = np.eye(3)
        J[3:, 3] = Rzy[:, 0]  # roll about the twice-rotated X
        J[3:, 4] = Rz[:, 1]  # pitch about the rotated Y
        J[3:, 5] = (0.0, 0.0, 1.0)  # yaw about world Z
        return J

    def set_joint_damping(self, name: str, coefficients) -> None:
        """Viscous damping per IR DOF (N*s/mm, N*mm*s/rad); DART integrates it implicitly."""
        j = self.bodies[name].joints
        for d, c in zip(DOF_NAMES, coefficients):
            j[d].setDampingCoefficient(0, float(c))

    def set_wrench(self, name: str, force, torque) -> None:
        """External force at the bone origin and torque, both world, for the next step."""
        bn = self.bodies[name].body
        bn.setExtForce(np.asarray(force, float), np.zeros(3), False, True)
        bn.setExtTorque(np.asarray(torque, float), False)

    def kinetic_energy(self) -> float:
        """Kinetic energy of the simulated (possibly mass-scaled) bones, N*mm."""
        return float(sum(b.skeleton.computeKineticEnergy() for b in self.bodies.values()))


def _set_body_inertia(b: BoneBody) -> None:
    """Physical mass at the COM; scaled (added) mass sits at the bone origin, so that a
    heavy fictitious mass does not couple translation and rotation through a COM offset
    (e.g. the fibula, whose origin is the lateral malleolus)."""
    m = b.sim_mass or b.mass
    com_local = b.R0.T @ (np.asarray(b.bone.com, float) - b.origin0) * (b.mass / m if m > 0 else 1.0)
    I_com_world = b.inertia_com if b.sim_inertia_com is None else b.sim_inertia_com
    I_local = b.R0.T @ I_com_world @ b.R0
    b.body.setInertia(dart.dynamics.Inertia(m, com_local, I_local))
    tiny = max(m, 1e-12) * _LINK_MASS_FRACTION
    extra = np.zeros(len(b.links))
    if b.axis_masses is not None:  # links after the 1st and 2nd translation carry the differences
        extra[0], extra[1] = b.axis_masses[0] - b.axis_masses[1], b.axis_masses[1] - b.axis_masses[2]
    for link, e in zip(b.links, extra):
        link.setInertia(dart.dynamics.Inertia(tiny + e, np.zeros(3), np.eye(3) * tiny))


def _attach_mesh(body: dart.dynamics.BodyNode, bone: Bone, R0: np.ndarray, origin0: np.ndarray) -> None:
    """Visual mesh placed so that mesh coords map to world by Bone.mesh_to_world at neutral.

    dartpy 6.20 exposes no mesh loader, so the STL goes through a one-link URDF."""
    urdf = ('<robot name="m"><link name="l"><visual><geometry><mesh filename="file://'
            f'{bone.mesh_file}" scale="1 1 1"/></geometry></visual></link></robot>')
    sk = dart.utils.DartLoader().parseSkeletonString(urdf, "file:///")
    if sk is None or sk.getNumBodyNodes() == 0 or sk.getBodyNode(0).getNumShapeNodes() == 0:
        raise RuntimeError(f"bone {bone.name!r}: DART could not load mesh {bone.mesh_file}")
    shape = sk.getBodyNode(0).getShapeNode(0).getShape()
    node = body.createShapeNode(shape, f"{bone.name}_mesh")
    node.createVisualAspect()
    body_to_world = np.eye(4)
    body_to_world[:3, :3], body_to_world[:3, 3] = R0, origin0
    node.setRelativeTransform(_isometry_from_matrix(np.linalg.inv(body_to_world) @ bone.T))


def _isometry_from_matrix(M) -> dart.math.Isometry3:
    return _isometry(np.asarray(M)[:3, :3], np.asarray(M)[:3, 3])


def _build_bone(bone: Bone, meshes: bool, translation_order=None) -> BoneBody:
    sk = dart.dynamics.Skeleton(bone.name)
    origin0 = np.asarray(bone.frame.origin, float)
    R0 = bone.frame.R
    parent, joints, links = None, {}, []
    chain = list(CHAIN)
    if translation_order is not None:  # translations commute: any order, same kinematics
        if sorted(translation_order) != ["tx", "ty", "tz"]:
            raise ValueError(f"bone {bone.name!r}: translation order must permute tx, ty, tz")
        chain[:3] = [next(c for c in CHAIN if c[0] == d) for d in translation_order]
    for i, (dof, kind, axis) in enumerate(chain):
        if kind == "prismatic":
            joint, body = sk.createPrismaticJointAndBodyNodePair(parent)
        else:
            joint, body = sk.createRevoluteJointAndBodyNodePair(parent)
        joint.setAxis(np.asarray(axis))
        joint.setName(f"{bone.name}_{dof}")
        body.setName(f"{bone.name}_{dof}_link" if i < 5 else bone.name)
        if i == 0:
            joint.setTransformFromParentBodyNode(_isometry(p=origin0))
        if i == 5:
            joint.setTransformFromChildBodyNode(_isometry(R=R0.T))
        joint.setLimitEnforcement(False)
        joints[dof], parent = joint, body
        links.append(body)
    bone_body = links.pop()
    b = BoneBody(bone=bone, skeleton=sk, joints=joints, body=bone_body, links=links,
                 origin0=origin0, R0=R0, mass=bone.mass, inertia_com=np.asarray(bone.inertia, float),
                 chain_index={d: i for i, (d, _k, _a) in enumerate(chain)})
    _set_body_inertia(b)
    if meshes:
        _attach_mesh(bone_body, bone, R0, origin0)
    return b


def build_world(model: Model, protocol: Protocol | None = None, *, dt: float = 1e-3,
                meshes: bool = True, translation_order: dict[str, tuple[str, str, str]] | None = None
                ) -> DartModel:
    """A World with one skeleton per bone at the neutral pose, gravity off.

    With a protocol, the DOF states of its first phase are applied.  translation_order
    (bone -> a permutation of tx, ty, tz) orders a bone's prismatic joints, heaviest
    simulated axis first (see DartModel.set_simulated_inertia)."""
    world = dart.simulation.World(model.name)
    world.setGravity(np.zeros(3))
    world.setTimeStep(float(dt))
    bodies = {}
    for bone in model.bones:
        b = _build_bone(bone, meshes, (translation_order or {}).get(bone.name))
        world.addSkeleton(b.skeleton)
        bodies[bone.name] = b
    dm = DartModel(model, world, bodies)
    if protocol is not None and protocol.phases:
        dm.apply_phase(protocol.phases[0])
    return dm

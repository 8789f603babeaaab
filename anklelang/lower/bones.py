"""Lowering of bones: meshes, the tibia frame, landmarks, mass properties; points on bones."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from anklelang import model as M
from anklelang.kinds import value_of
from anklelang.lower.convert import _mat, _span, _v
from anklelang.lower.errors import GEOMETRY_ERRORS
from anklelang.resolve import FIBULA_LANDMARKS, PointRef

CAP_MARGIN = 0.5  # mm below `exclude_above` still counted as the artificial cap


@dataclass
class _BoneGeo:
    name: str
    mesh: object  # trimesh in mesh coords
    world: object  # trimesh in world coords
    T: np.ndarray
    landmarks_world: dict[str, np.ndarray] = field(default_factory=dict)
    origin_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    exclude_above: float | None = None

    @property
    def Rm(self) -> np.ndarray:
        return self.T[:3, :3]

    def to_world(self, p_mesh) -> np.ndarray:
        return self.T[:3, :3] @ np.asarray(p_mesh, float) + self.T[:3, 3]

    def to_mesh(self, p_world) -> np.ndarray:
        return self.T[:3, :3].T @ (np.asarray(p_world, float) - self.T[:3, 3])


def turn_matrix(turn) -> np.ndarray:
    """4x4 rigid transform of a `turn` (rotation offset): about `turn.axis` through `turn.point`."""
    a = np.asarray(turn.axis, float)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.eye(3) + np.sin(turn.angle) * K + (1 - np.cos(turn.angle)) * K @ K
    A = np.eye(4)
    A[:3, :3] = R
    A[:3, 3] = np.asarray(turn.point, float) - R @ np.asarray(turn.point, float)
    return A


def _check_closed(sink, res, b, mesh) -> bool:
    """Whether the bone's mesh encloses its volume; what loading repaired is a warning, and a mesh still open
    is an error where a contact's inside test relies on it (a hole lets the opposing bone through unopposed)."""
    from anklelang.geometry.mesh_repair import MAX_HOLE_EDGES, open_edges
    from anklelang.geometry.meshes import is_watertight

    repairs = mesh.metadata.get("anklelang_repairs") or []
    if repairs:
        sink.warning(f"mesh of bone '{b.name}' was repaired when loaded: {'; '.join(repairs)} (the file is "
                     f"unchanged)", b.mesh_span, "export a closed mesh with each triangle once to silence this")
    if is_watertight(mesh):
        return True
    n_open = open_edges(mesh)
    what = (f"{n_open} edges of its surface border a hole larger than {MAX_HOLE_EDGES} edges" if n_open else
            "its faces are not wound consistently, or edges are shared by more than two faces")
    users = [f"contact '{c.name}'" for c in res.contacts.values() if b.name in [n for n, _ in c.bones]]
    users += [f"cartilage '{c.name}'" for c in res.cartilage.values() if b.name in (c.bone, c.opposing)]
    if users:
        sink.error(f"mesh of bone '{b.name}' is not a closed surface ({what}); {users[0]} needs one: its inside "
                   f"test would let the opposing bone pass through the bone wherever a ray meets the defect",
                   b.mesh_span, "close the mesh (e.g. MeshLab 'Close Holes', or trimesh.repair.fill_holes and "
                   "fix_normals) and export it again")
    else:
        sink.warning(f"mesh of bone '{b.name}' is not watertight ({what}); mass properties use its convex hull",
                     b.mesh_span)
    return False


def _check_side(sink, res, geo) -> None:
    """The fibula must lie lateral of the tibia in the tibia frame (whose +Y points to the medial malleolus).

    Why: `side` decides which way the mesh's X axis is medial (BodyParts3D's LPS: +X is anatomical left).  A right
    ankle compiled as `side left` found its medial malleolus on the fibular side, turned the frame 180 deg about Z
    and placed the bones' offsets the wrong way (1-1.6 mm of layer interpenetration, the only sign): every angle
    but yaw and every displacement but Z would then be reported with the wrong sign."""
    names = {getattr(i, "fibula", "") for i in res.ioms.values()} | ({"fibula"} & set(geo))
    for name in sorted(n for n in names if n in geo and n != getattr(res.ground, "name", None)):
        y = float(np.mean(geo[name].world.vertices[:, 1]))
        if y > 0.0:
            m = res.model
            other = "left" if m.side == "right" else "right"
            span = getattr(m, "side_span", None) or m.span or res.bones[name].mesh_span
            sink.error(f"the fibula '{name}' lies medial of the tibia ({y:+.1f} mm along the tibia frame's Y, which "
                       f"points to the medial malleolus): the meshes are not of a {m.side} ankle as `side "
                       f"{m.side}` says, or their coordinates are not LPS (+X anatomical left)", span,
                       f"if the meshes are a {other} ankle, write `side {other}` in the model block")


class _BonesMixin:
    # -- bones ---------------------------------------------------------------------------
    def lower_bones(self) -> bool:
        from anklelang.geometry.frames import auto_landmark, mass_properties, tibia_frame
        from anklelang.geometry.meshes import load_mesh, mesh_sha256, transformed

        res, sink = self.res, self.sink
        meshes = {}
        for b in res.bones.values():
            try:
                meshes[b.name] = load_mesh(b.mesh)
            except (OSError, ValueError) as exc:
                sink.error(f"bone '{b.name}': cannot load mesh: {exc}", b.mesh_span)
        g = res.ground
        if g is None or g.name not in meshes:
            return False
        # BodyParts3D LPS mesh frame: +X is anatomical left, i.e. medial for a right ankle
        medial = np.array([1.0, 0.0, 0.0]) if res.model.side == "right" else np.array([-1.0, 0.0, 0.0])
        try:
            o, R, tib_lm = tibia_frame(meshes[g.name], g.exclude_above, medial=medial)
        except ValueError as exc:
            sink.error(f"bone '{g.name}': cannot compute the tibia frame: {exc}", g.frame_span or g.span)
            return False
        self.R0 = R
        T0 = np.eye(4)
        T0[:3, :3] = R.T
        T0[:3, 3] = -R.T @ o
        plafond_mesh = np.asarray(o, float)
        T_ground = T0.copy()
        T_ground[:3, 3] += g.offset
        tibia_world = transformed(meshes[g.name], T_ground)
        oversized = False
        for b in res.bones.values():
            try:
                if b.name not in meshes:
                    continue
                mesh = meshes[b.name]
                if _check_mesh_size(sink, b, mesh):  # too large: its 1 mm samples would not fit in memory
                    oversized = True
                    continue
                T = T0.copy()
                T[:3, 3] += b.offset
                if b.turn is not None:
                    T = turn_matrix(b.turn) @ T
                world = transformed(mesh, T)
                bg = _BoneGeo(b.name, mesh, world, T, exclude_above=b.exclude_above)
                self.geo[b.name] = bg
                tight = _check_closed(sink, res, b, mesh)
                lm_mesh: dict[str, np.ndarray] = {}
                if b.ground:
                    lm_mesh.update({k: np.asarray(v, float) for k, v in tib_lm.items()})
                names = dict(b.landmarks)
                for name, decl in [("centroid", None)] + list(names.items()):
                    if decl is not None and decl.point is not None:
                        lm_mesh[name] = np.asarray(decl.point, float)
                        continue
                    if name in lm_mesh:
                        continue
                    if name in FIBULA_LANDMARKS and not b.ground and not res.ioms:
                        why = _fibula_shape(world.vertices, tibia_world.vertices)
                        if why:
                            sink.error(f"bone '{b.name}': '{name}' is a landmark of the fibula, and '{b.name}' "
                                       f"does not look like one ({why}); it cannot be found automatically",
                                       decl.span if decl is not None else b.span,
                                       f"the fibula is the bone an `iom` block names, else a long, thin bone "
                                       f"lateral of the tibia; give its point in mesh coordinates: "
                                       f"landmark {name} (x, y, z) mm")
                            continue
                    try:
                        kw = {"plafond": plafond_mesh - R @ b.offset} if name == "lateral_malleolus" else {}
                        kw["medial"] = medial
                        lm_mesh[name] = np.asarray(auto_landmark(mesh, name, R, b.exclude_above, **kw), float)
                    except (ValueError, np.linalg.LinAlgError) as exc:
                        sp = decl.span if decl is not None else b.span
                        sink.error(f"bone '{b.name}': cannot compute landmark '{name}': {exc}", sp)
                bg.landmarks_world = {k: bg.to_world(v) for k, v in lm_mesh.items()}
                _warn_far_landmarks(sink, b, bg, names)
                if b.frame == "tibia":
                    origin = np.zeros(3)
                elif b.frame == "landmark":
                    origin = bg.landmarks_world.get(b.frame_landmark, np.zeros(3))
                else:
                    origin = bg.landmarks_world.get("centroid", np.zeros(3))
                bg.origin_world = origin
                bg.landmarks_world.setdefault("origin", origin)
                density = value_of(b, "bone", "density", res.defaults)
                try:
                    mass, com, inertia = mass_properties(world if tight else world.convex_hull, density)
                except GEOMETRY_ERRORS as exc:  # an open or flat mesh may have no usable hull
                    first = (str(exc).strip().splitlines() or [""])[0]
                    sink.error(f"bone '{b.name}': cannot compute mass properties: {first}", b.mesh_span,
                               "the faces' normals must point out of the bone" if "inside out" in first else
                               "the mesh must enclose a volume (a closed surface, or at least a 3-D convex hull)")
                    continue
                self.bones.append(M.Bone(
                    name=b.name, mesh_file=b.mesh, mesh_sha256=mesh_sha256(b.mesh), mesh_to_world=tuple(
                        tuple(float(x) for x in row) for row in T), watertight=tight, density=density,
                    mass=float(mass), com=_v(com), inertia=_mat(inertia),
                    frame=M.Frame(origin=_v(origin), axes=_mat(np.eye(3))),
                    landmarks={k: _v(v) for k, v in bg.landmarks_world.items()}, offset=_v(b.offset),
                    turn=None if b.turn is None else M.Turn(angle=float(b.turn.angle), axis=_v(b.turn.axis),
                                                            point=_v(b.turn.point)),
                    span=_span(b.span)))
            except GEOMETRY_ERRORS as exc:  # degenerate input; anything else is a bug and propagates
                self._failed("bone", b, exc)
        _check_side(sink, res, self.geo)
        return not oversized

    def _failed(self, what: str, decl, exc: Exception) -> None:
        first = (str(exc).strip().splitlines() or [""])[0]
        self.sink.error(f"{what} '{decl.name}': geometry failed ({type(exc).__name__}: {first})", decl.span,
                        "check the mesh and the points given for it")

    # -- points --------------------------------------------------------------------------
    def point_world(self, ref: PointRef, owner: str | None, world_coords: bool = False) -> np.ndarray | None:
        """A PointRef in world coordinates (mesh coords of `owner` unless world_coords)."""
        if ref.landmark:
            bone, _, lm = ref.landmark.rpartition(".")
            bone = bone or owner
            bg = self.geo.get(bone)
            if bg is None or lm not in bg.landmarks_world:
                return None
            return bg.landmarks_world[lm] + bg.Rm @ ref.offset
        if world_coords:
            return np.asarray(ref.point, float)
        bg = self.geo.get(owner)
        return None if bg is None else bg.to_world(ref.point)

    def _on_surface(self, bone: str, p_world, tol: float, what: str, span) -> tuple | None:
        from anklelang.geometry.sites import project_to_surface

        bg = self.geo[bone]
        c, dist, normal = project_to_surface(bg.world, p_world)
        if dist > tol:
            self.sink.error(f"{what} is {dist:.2f} mm from the surface of bone '{bone}' "
                            f"(tolerance {tol:g} mm)", span,
                            "coordinates are mesh coordinates (mm); check the point or raise 'tolerance'")
            return None
        if bg.exclude_above is not None and bg.to_mesh(c)[2] > bg.exclude_above - CAP_MARGIN:
            self.sink.error(f"{what} lies on the artificial cap of bone '{bone}' "
                            f"(mesh z above {bg.exclude_above:g} mm)", span)
            return None
        return c, normal


LANDMARK_FAR = 40.0  # mm from the bone's surface: beyond the depth of any ankle bone's interior


def _warn_far_landmarks(sink, b, bg, names) -> None:
    """A landmark given as a point far off its bone is most often a typo (mesh coordinates in another
    unit or frame); a jig pivot off the bone is legitimate, so it warns where it is declared."""
    from anklelang.geometry.sites import project_to_surface

    for name, decl in names.items():
        if decl is None or decl.point is None or name not in bg.landmarks_world:
            continue
        _c, dist, _n = project_to_surface(bg.world, bg.landmarks_world[name])
        if dist > LANDMARK_FAR:
            sink.warning(f"bone '{b.name}': landmark '{name}' is {dist:.1f} mm from the bone's surface",
                         decl.span, "landmark points are mesh coordinates (mm); check the point (a pivot "
                         "of the rig off the bone is fine)")


FIBULA_MIN_LATERAL = 10.0  # mm: the fibula's centroid lies at least this far lateral (-Y) of the tibia's
FIBULA_MIN_SLENDERNESS = 3.0  # longest / second principal extent (reference fibula 5.4, tibia 2.4, talus 1.4)
FIBULA_MAX_TILT = 30.0  # deg between its long axis and the leg (world Z)


def _fibula_shape(verts, tibia_verts) -> str:
    """'' if the mesh (world coordinates) is fibula-like, else why not.

    World +Y is medial (the tibia frame points Y at the medial malleolus) on either side, so the
    fibula lies on the -Y side of the tibia; it is long and thin and runs along the leg.
    """
    v = np.asarray(verts, float)
    c = v.mean(axis=0)
    lateral = float(np.asarray(tibia_verts, float).mean(axis=0)[1] - c[1])
    if lateral < FIBULA_MIN_LATERAL:
        return (f"its centroid is {lateral:.1f} mm lateral of the tibia's, "
                f"a fibula lies at least {FIBULA_MIN_LATERAL:g} mm lateral (-Y)")
    w, V = np.linalg.eigh(np.cov((v - c).T))
    ext = np.ptp((v - c) @ V, axis=0)
    slender = float(ext[2] / max(ext[1], 1e-9))
    tilt = math.degrees(math.acos(min(1.0, abs(float(V[2, 2])))))
    if slender < FIBULA_MIN_SLENDERNESS or tilt > FIBULA_MAX_TILT:
        return (f"it is {slender:.1f} times as long as wide and its long axis is {tilt:.0f} deg from the leg; "
                f"a fibula is at least {FIBULA_MIN_SLENDERNESS:g} times as long as wide and within "
                f"{FIBULA_MAX_TILT:g} deg of the leg")
    return ""


MESH_SIZE_MM = (2.0, 1000.0)  # a bone's largest extent: the smallest tarsal is ~20 mm, a whole tibia ~400 mm


def _check_mesh_size(sink, b, mesh) -> bool:
    """Mesh coordinates are millimetres; a mesh far off a bone's size says which unit it was written in (True:
    too large to go on).
    Too large (micrometres read as millimetres) is an error, reported before the geometry is sampled:
    sampling a 40 m surface every millimetre exhausted memory (`anklec check` was killed).  Too small
    (metres) warns: everything after it (sites off the surface, contacts far apart) says so only
    indirectly."""
    size = float(np.ptp(mesh.vertices, axis=0).max())
    lo, hi = MESH_SIZE_MM
    what = f"mesh of bone '{b.name}' is {size:.3g} mm across: mesh coordinates are read as millimetres"
    if size > hi:
        sink.error(what, b.mesh_span, f"a bone is {lo:g} to {hi:g} mm across; if the mesh is in micrometres, "
                   "scale it by 0.001 (e.g. trimesh: mesh.apply_scale(0.001)) and re-export it")
        return True
    if size < lo:
        sink.warning(what, b.mesh_span, f"a bone is {lo:g} to {hi:g} mm across; if the mesh is in metres, scale "
                     "it by 1000 (e.g. trimesh: mesh.apply_scale(1000)) and re-export it")
    return False

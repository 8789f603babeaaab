"""Lowering: checked declarations -> the frozen IR (`anklelang.model.Model`), geometry resolved.

World frame = the ground bone's tibia frame.  All bone meshes share one file frame
(BodyParts3D), so every bone's mesh_to_world is the tibia transform followed by the
bone's own `offset` (given in the tibia frame).  Geometry problems found here (points
off the surface, toe longer than the fibers, open meshes) are reported as diagnostics
on the spec object that caused them.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from anklelang import ast as A
from anklelang import model as M
from anklelang import units as U
from anklelang.errors import DiagnosticSink
from anklelang.params import NUMERIC, PathError, expand_path, field_dimension
from anklelang.resolve import FIBULA_LANDMARKS, PointRef, Resolved, rotation_dofs
from anklelang.schema import Bad, Terms

CAP_MARGIN = 0.5  # mm below `exclude_above` still counted as the artificial cap
MAX_PIVOT_DISTANCE = 200.0  # mm: a rotation centre farther than this from the rotated bone is a typo


_MEMO: "OrderedDict[tuple, object]" = OrderedDict()
_MEMO_MAX = 512


def _memo(key: tuple, compute):
    """Process-wide memo of pure geometry results (recompiling a spec variant reuses them)."""
    hit = _MEMO.get(key)
    if hit is not None:
        _MEMO.move_to_end(key)
        return hit
    value = compute()
    _MEMO[key] = value
    if len(_MEMO) > _MEMO_MAX:
        _MEMO.popitem(last=False)
    return value


def _key(*parts) -> tuple:
    from anklelang.geometry.meshes import geometry_key

    out = []
    for p in parts:
        if hasattr(p, "vertices") and hasattr(p, "faces"):
            out.append(geometry_key(p))
        elif isinstance(p, np.ndarray):
            out.append(np.round(p.astype(float), 12).tobytes())
        else:
            out.append(p)
    return tuple(out)


def _span(sp: A.Span | None) -> M.Span | None:
    return None if sp is None else M.Span(file=sp.file, line=sp.line, column=sp.col)


def _v(x) -> tuple[float, float, float]:
    a = np.asarray(x, float).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


def _vecs(a) -> list[tuple[float, float, float]]:
    return [_v(r) for r in np.asarray(a, float).reshape(-1, 3)]


def _mat(R) -> tuple:
    return tuple(_v(r) for r in np.asarray(R, float))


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


# the attributes that shape each block's geometry, most likely culprit first: an error reported at a
# block whose override set one of them is put at that override (see _BlameSink)
_GEOMETRY_KEYS = {
    "iom": ("fibers", "skewness", "first_spacing", "distal_tibia", "distal_fibula", "proximal", "tibia", "fibula",
            "toe"),
    "ligament": ("fibers", "toe", "origin", "insertion"),
    "site": ("at", "width", "along", "width2", "along2", "tolerance", "bone"),
    "cartilage": ("within", "thickness", "max_thickness", "residual", "bone", "facing"),
    "bone": ("mesh", "offset", "landmark", "exclude_above", "frame", "density"),
    "rate_dependence": ("stiffening", "reference_rate"),
}
_DECL_TABLES = (("bone", "bones"), ("site", "sites"), ("ligament", "ligaments"), ("iom", "ioms"),
                ("cartilage", "cartilage"), ("contact", "contacts"), ("protocol", "protocols"),
                ("data", "datasets"), ("study", "studies"), ("rate_dependence", "rate_dependence"),
                ("material", "materials"))


def _value_span(attr: A.Attr) -> A.Span:
    return attr.terms[0].span if attr.terms else attr.span


def _within(span, attr: A.Attr) -> bool:
    last = attr.terms[-1].span if attr.terms else attr.span
    end = max(last.end_line or last.line, last.line)
    return span.file == attr.span.file and attr.span.line <= span.line <= end and \
        (span.line, span.col) >= (attr.span.line, attr.span.col)


class _BlameSink:
    """The lowering's sink: a problem caused by a value an `override` set is reported at that override.

    Each merged block knows the attributes its overrides set (overrides.merge_block).  A diagnostic
    * at a span inside an override's line keeps that span and gains a note naming the original block;
    * at a block's own span (e.g. `iom IOM: cannot place 50 fibers`) or with `blame=[(decl, keys)]`
      moves to the value of the first of those attributes an override set (keys in order; the
      block's geometry attributes by default), with the same note.
    """

    def __init__(self, sink: DiagnosticSink, res: Resolved):
        self.inner = sink
        self.decls: list[tuple[str, object]] = []
        for kind, table in _DECL_TABLES:
            for decl in getattr(res, table, {}).values():
                if getattr(decl, "overridden", None):
                    self.decls.append((kind, decl))

    @property
    def has_errors(self) -> bool:
        return self.inner.has_errors

    @property
    def items(self):
        return self.inner.items

    def error(self, message: str, span=None, hint: str = "", blame=None) -> None:
        message, span = self._place(message, span, blame)
        self.inner.error(message, span, hint)

    def warning(self, message: str, span=None, hint: str = "", blame=None) -> None:
        message, span = self._place(message, span, blame)
        self.inner.warning(message, span, hint)

    @staticmethod
    def _kind_of(decl, kinds) -> str:
        return next((k for k, d in kinds if d is decl), "")

    def _place(self, message: str, span, blame):
        if span is None or not self.decls:
            return message, span
        for kind, decl in self.decls:  # already at an override's line: keep it, add the note
            for key, lines in decl.overridden.items():
                if any(_within(span, a) for a in lines):
                    return message + _note(kind, decl), span
        candidates = list(blame or [])
        for kind, decl in self.decls:  # at the block itself: that block's geometry attributes
            if decl.span == span:
                candidates.append((decl, _GEOMETRY_KEYS.get(kind, ())))
        for decl, keys in candidates:
            ov = getattr(decl, "overridden", None) or {}
            for key in keys:
                if ov.get(key):
                    kind = self._kind_of(decl, self.decls)
                    return message + _note(kind, decl), _value_span(ov[key][0])
        return message, span


def _note(kind: str, decl) -> str:
    import os
    at = getattr(decl, "defined_at", None)
    where = f" is defined at {os.path.basename(at.file)}:{at.line}" if at is not None else ""
    return f" (set by an override; {kind} '{decl.name}'{where})"


class _Lowering:
    def __init__(self, res: Resolved, sink: DiagnosticSink):
        self.res, self.sink = res, _BlameSink(sink, res)
        self.geo: dict[str, _BoneGeo] = {}
        self.bones: list[M.Bone] = []
        self.sites: dict[str, M.Site] = {}
        self.R0 = np.eye(3)

    # -- bones ---------------------------------------------------------------------------
    def lower_bones(self) -> bool:
        from anklelang.geometry.frames import auto_landmark, mass_properties, tibia_frame
        from anklelang.geometry.meshes import is_watertight, load_mesh, mesh_sha256, transformed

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
        for b in res.bones.values():
            try:
                if b.name not in meshes:
                    continue
                mesh = meshes[b.name]
                T = T0.copy()
                T[:3, 3] += b.offset
                world = transformed(mesh, T)
                bg = _BoneGeo(b.name, mesh, world, T, exclude_above=b.exclude_above)
                self.geo[b.name] = bg
                tight = is_watertight(mesh)
                if not tight:
                    sink.warning(f"mesh of bone '{b.name}' is not watertight; mass properties use its convex hull",
                                 b.mesh_span)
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
                if b.frame == "tibia":
                    origin = np.zeros(3)
                elif b.frame == "landmark":
                    origin = bg.landmarks_world.get(b.frame_landmark, np.zeros(3))
                else:
                    origin = bg.landmarks_world.get("centroid", np.zeros(3))
                bg.origin_world = origin
                bg.landmarks_world.setdefault("origin", origin)
                density = b.density if b.density is not None else res.defaults.bone_density
                try:
                    mass, com, inertia = mass_properties(world if tight else world.convex_hull, density)
                except Exception as exc:  # an open or flat mesh may have no usable hull
                    first = (str(exc).strip().splitlines() or [""])[0]
                    sink.error(f"bone '{b.name}': cannot compute mass properties: {first}", b.mesh_span,
                               "the mesh must enclose a volume (a closed surface, or at least a 3-D convex hull)")
                    continue
                self.bones.append(M.Bone(
                    name=b.name, mesh_file=b.mesh, mesh_sha256=mesh_sha256(b.mesh), mesh_to_world=tuple(
                        tuple(float(x) for x in row) for row in T), watertight=tight, density=density,
                    mass=float(mass), com=_v(com), inertia=_mat(inertia),
                    frame=M.Frame(origin=_v(origin), axes=_mat(np.eye(3))),
                    landmarks={k: _v(v) for k, v in bg.landmarks_world.items()}, offset=_v(b.offset),
                    span=_span(b.span)))
            except Exception as exc:  # degenerate geometry must not become a traceback
                self._failed("bone", b, exc)
        return True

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

    # -- sites & ligaments ------------------------------------------------------------------
    def lower_sites(self) -> None:
        for s in self.res.sites.values():
            try:
                if s.bone not in self.geo or s.at is None:
                    continue
                p = self.point_world(s.at, s.bone)
                if p is None:
                    continue
                tol = s.tolerance if s.tolerance is not None else self.res.defaults.site_tolerance
                hit = self._on_surface(s.bone, p, tol, f"site '{s.name}'", s.at.span)
                if hit is None:
                    continue
                c, normal = hit
                bg = self.geo[s.bone]
                self._nearer_bone(s, p)
                d1 = self._tangent(bg.Rm @ s.along if s.along is not None else None, normal, s, s.along_span)
                d2 = self._tangent(bg.Rm @ s.along2 if s.along2 is not None else None, normal, s, s.along2_span)
                if (s.along is not None and d1 is None) or (s.along2 is not None and d2 is None):
                    continue
                if d1 is None:  # a point site: any tangent direction
                    d1 = self._tangent(np.cross(normal, [1.0, 0, 0]) if abs(normal[0]) < 0.9
                                       else np.cross(normal, [0, 1.0, 0]), normal, s, s.span)
                self.sites[s.name] = M.Site(name=s.name, bone=s.bone, center=_v(c), width=s.width,
                                            direction=_v(d1), width2=s.width2,
                                            direction2=None if d2 is None else _v(d2), span=_span(s.span))
            except Exception as exc:  # degenerate geometry must not become a traceback
                self._failed("site", s, exc)

    def _nearer_bone(self, s, p_world) -> None:
        """A site point that lies nearer another bone was probably declared on the wrong bone."""
        from anklelang.geometry.sites import project_to_surface

        own = project_to_surface(self.geo[s.bone].world, p_world)[1]
        for name, og in self.geo.items():
            if name == s.bone:
                continue
            other = project_to_surface(og.world, p_world)[1]
            if other < own - 0.5:
                self.sink.warning(f"site '{s.name}' is on bone '{s.bone}' but its point is nearer bone '{name}' "
                                  f"({other:.2f} mm vs {own:.2f} mm); it is attached to '{s.bone}'", s.bone_span,
                                  f"check 'bone {s.bone}' (or the point)")
                return

    def _tangent(self, d, normal, s, span):
        if d is None:
            return None
        t = d - np.dot(d, normal) * normal
        n = np.linalg.norm(t)
        if n < 1e-6:
            self.sink.error(f"site '{s.name}': direction is normal to the bone surface at the site", span,
                            "'along' must have a component in the surface's tangent plane")
            return None
        return t / n

    def spread(self, site: M.Site, n: int, span, owner=None):
        from anklelang.geometry.sites import spread_site

        world = self.geo[site.bone].world
        c, d = np.asarray(site.center), np.asarray(site.direction)
        d2 = None if site.direction2 is None else np.asarray(site.direction2)
        try:
            return _memo(_key("spread", world, c, site.width, d, n, site.width2, d2),
                         lambda: spread_site(world, c, site.width, d, n, site.width2, d2))
        except ValueError as exc:
            blame = [(owner, ("fibers",)), (self.res.sites.get(site.name), ("width", "width2", "along", "along2", "at"))]
            self.sink.error(f"site '{site.name}': cannot spread {n} fibers: {exc}", span,
                            blame=[b for b in blame if b[0] is not None])
            return None

    def lower_ligaments(self) -> list[M.Ligament]:
        d = self.res.defaults
        out = []
        for l in self.res.ligaments.values():
            try:
                so, si = self.sites.get(l.origin), self.sites.get(l.insertion)
                if so is None or si is None:
                    continue
                n = int(l.fibers.value)
                o = self.spread(so, n, l.origin_span, l)
                i = self.spread(si, n, l.insertion_span, l)
                if o is None or i is None:
                    continue
                rest = np.linalg.norm(i - o, axis=1)
                toe = l.toe.value if l.toe is not None else d.fiber_toe
                k = l.stiffness.value if l.stiffness is not None else d.fiber_stiffness
                if toe >= rest.min():
                    self.sink.error(f"ligament '{l.name}': toe {toe:g} mm is not shorter than its shortest fiber "
                                    f"({rest.min():.2f} mm)", l.toe.span if l.toe is not None else l.span,
                                    "the toe region is a slack length; it must be smaller than the fiber length",
                                    blame=[(l, ("toe", "origin", "insertion", "fibers"))] + [
                                        (self.res.sites.get(x), ("at", "width", "along")) for x in
                                        (l.origin, l.insertion) if self.res.sites.get(x) is not None])
                    continue
                fs = M.FiberSet(origin_bone=so.bone, insertion_bone=si.bone, origin=_vecs(o), insertion=_vecs(i),
                                rest_length=[float(x) for x in rest], toe=toe, stiffness=k)
                out.append(M.Ligament(name=l.name, group=l.group, origin_site=l.origin, insertion_site=l.insertion,
                                      n_fibers=n, toe=toe, stiffness=k, l0=float(rest.mean()), fibers=fs,
                                      source=l.source, span=_span(l.span)))
            except Exception as exc:  # degenerate geometry must not become a traceback
                self._failed("ligament", l, exc)
        return out

    def lower_iom(self) -> list[M.IOM]:
        from anklelang.geometry.iom import place_iom

        d = self.res.defaults
        out = []
        for m in self.res.ioms.values():
            try:
                if m.tibia not in self.geo or m.fibula not in self.geo:
                    continue
                tol = d.site_tolerance
                ends = []
                for bone, p, sp, what in ((m.tibia, m.distal_tibia, m.distal_tibia_span, "distal_tibia"),
                                          (m.fibula, m.distal_fibula, m.distal_fibula_span, "distal_fibula")):
                    if p is None:
                        ends.append(None)
                        continue
                    hit = self._on_surface(bone, self.geo[bone].to_world(p), tol, f"iom '{m.name}' {what}", sp)
                    ends.append(None if hit is None else hit[0])
                if any(e is None for e in ends) or m.proximal is None:
                    continue
                prox = self.geo[m.tibia].Rm @ m.proximal
                if float(prox[2]) > -0.5:  # world Z = the tibia frame's distal axis
                    self.sink.error(f"iom '{m.name}': 'proximal' does not point up the leg (it is "
                                    f"{math.degrees(math.acos(max(-1.0, min(1.0, -float(prox[2]))))):.0f} deg from "
                                    "the tibia's proximal axis)", m.proximal_span,
                                    "'proximal' is in mesh coordinates and points from the ankle toward the knee")
                    continue
                n = int(m.fibers.value)
                try:
                    tib, fib, pos = place_iom(self.geo[m.tibia].world, self.geo[m.fibula].world, ends[0], ends[1],
                                              prox, n, m.skewness.value, m.first_spacing.value)
                except ValueError as exc:
                    self.sink.error(f"iom '{m.name}': cannot place {n} fibers: {exc}", m.span)
                    continue
                rest = np.linalg.norm(np.asarray(fib) - np.asarray(tib), axis=1)
                toe = m.toe.value if m.toe is not None else d.fiber_toe
                k = m.stiffness.value if m.stiffness is not None else d.fiber_stiffness
                if toe >= rest.min():
                    self.sink.error(f"iom '{m.name}': toe {toe:g} mm is not shorter than its shortest fiber "
                                    f"({rest.min():.2f} mm)", m.toe.span if m.toe is not None else m.span,
                                    blame=[(m, ("toe",) + _GEOMETRY_KEYS["iom"])])
                    continue
                fs = M.FiberSet(origin_bone=m.tibia, insertion_bone=m.fibula, origin=_vecs(tib), insertion=_vecs(fib),
                                rest_length=[float(x) for x in rest], toe=toe, stiffness=k)
                out.append(M.IOM(name=m.name, tibia=m.tibia, fibula=m.fibula, n_fibers=n, skewness=m.skewness.value,
                                 first_spacing=m.first_spacing.value, toe=toe, stiffness=k,
                                 positions=[float(x) for x in pos], fibers=fs, span=_span(m.span),
                                 **_iom_extra(ends[0], ends[1], prox)))
            except Exception as exc:  # degenerate geometry must not become a traceback
                self._failed("iom", m, exc)
        return out

    # -- cartilage & contacts ---------------------------------------------------------------
    def lower_cartilage(self) -> list[M.CartilageLayer]:
        from anklelang.geometry.cartilage import build_layer

        out = []
        for c in self.res.cartilage.values():
            try:
                if c.bone not in self.geo or c.facing not in self.geo:
                    continue
                th = None if c.thickness is None else c.thickness.value
                opposite = next((o for o in self.res.cartilage.values()
                                 if o.bone == c.facing and o.facing == c.bone), None)
                kw = {}
                if opposite is None:
                    kw["opposing_thickness"] = 0.0  # bare bone on the other side
                elif opposite.thickness is not None:
                    kw["opposing_thickness"] = opposite.thickness.value
                try:
                    a, b = self.geo[c.bone].world, self.geo[c.facing].world
                    lay = _memo(_key("layer", a, b, c.within, th, c.max_thickness, c.residual,
                                     kw.get("opposing_thickness")),
                                lambda: build_layer(a, b, c.within, th, c.max_thickness, residual=c.residual, **kw))
                except ValueError as exc:
                    self.sink.error(f"cartilage '{c.name}': {exc}", c.span)
                    continue
                if len(lay["points"]) == 0:
                    self.sink.error(f"cartilage '{c.name}': no surface of '{c.bone}' lies within {c.within:g} mm of "
                                    f"'{c.facing}'", c.span, "increase 'within'")
                    continue
                thick = np.broadcast_to(np.asarray(lay["thickness"], float), (len(lay["points"]),))
                if float(lay["gap_after"]) < -0.05:
                    self.sink.warning(f"cartilage '{c.name}': the layers interpenetrate by {-lay['gap_after']:.2f} mm "
                                      f"at the tightest point of the joint", c.span,
                                      "the bones nearly touch there; a thinner minimum thickness or an offset helps")
                out.append(M.CartilageLayer(
                    name=c.name, bone=c.bone, opposing=c.facing,
                    material=c.material or self.res.defaults.cartilage_material,
                    points=_vecs(lay["points"]), normals=_vecs(lay["normals"]),
                    areas=[float(a) for a in lay["areas"]], thickness=[float(t) for t in thick],
                    auto_thickness=c.thickness is None, gap_before=float(lay["gap_before"]),
                    gap_after=float(lay["gap_after"]), span=_span(c.span), **_layer_extra(c)))
            except Exception as exc:  # degenerate geometry must not become a traceback
                self._failed("cartilage", c, exc)
        return out

    def lower_contacts(self, layers: list[M.CartilageLayer]) -> list[M.Contact]:
        d = self.res.defaults
        out = []
        for c in self.res.contacts.values():
            if len(c.bones) != 2:
                continue
            pair = {c.bones[0][0], c.bones[1][0]}
            names = [l.name for l in layers if {l.bone, l.opposing} == pair]
            out.append(M.Contact(name=c.name, bone_a=c.bones[0][0], bone_b=c.bones[1][0], layers=names,
                                 friction=c.friction.value if c.friction is not None else d.friction,
                                 bony_stiffness=c.bony_stiffness if c.bony_stiffness is not None
                                 else d.bony_stiffness, span=_span(c.span)))
        return out

    # -- protocols ----------------------------------------------------------------------------
    def lower_protocols(self) -> list[M.Protocol]:
        out = []
        names = list(self.res.bones)
        for p in self.res.protocols.values():
            try:
                states = {b: ["free"] * 6 for b in names}
                loads: list[M.Load] = []
                phases = []
                driven = p.driven
                ok = True
                for ph in p.phases:
                    for op in ph.ops:
                        if op.bone in states:
                            for dof in op.dofs:
                                states[op.bone][dof] = op.state
                    rotation = None
                    if ph.rotation is not None:
                        r = ph.rotation
                        for dof in rotation_dofs(r.axis):
                            states[r.bone][dof] = "prescribed"
                        if r.through is None:
                            point = self.geo[r.bone].origin_world if r.bone in self.geo else np.zeros(3)
                        else:
                            point = self.point_world(r.through, r.bone, world_coords=r.through_world)
                        if point is None:
                            ok = False
                            continue
                        far = float(np.linalg.norm(point - self.geo[r.bone].origin_world)) if r.bone in self.geo else 0
                        if far > MAX_PIVOT_DISTANCE:
                            self.sink.warning(f"phase '{ph.name}': the rotation centre is {far:.0f} mm from bone "
                                              f"'{r.bone}'", r.through.span if r.through is not None else r.span,
                                              "'through (x, y, z) mm' is in the tibia frame (mm), e.g. a landmark")
                        rotation = M.Rotation(bone=r.bone, axis=_v(r.axis), point=_v(point), angle=r.angle,
                                              rate=r.rate, frame=r.frame)
                        driven = driven or r.bone
                    for ld in ph.loads:
                        pt = None
                        if ld.at is not None:
                            pt = self.point_world(ld.at, ld.bone)
                            if pt is None:
                                ok = False
                                continue
                            pt = _v(pt)
                        loads = [x for x in loads if x.bone != ld.bone]
                        loads.append(M.Load(bone=ld.bone, force=ld.force, direction=_v(ld.direction), point=pt))
                    if rotation is not None:
                        kind = "rotate"
                        duration = ph.duration if ph.duration is not None else abs(rotation.angle) / rotation.rate
                        steps = ph.steps or max(1, math.ceil(abs(math.degrees(rotation.angle))))
                    elif ph.hold is not None:
                        kind, duration, steps = "hold", ph.hold, ph.steps or 1
                    else:
                        kind, duration, steps = "preload", ph.duration if ph.duration is not None else 1.0, ph.steps or 5
                    phases.append(M.Phase(name=ph.name, kind=kind, duration=duration, steps=steps, loads=list(loads),
                                          rotation=rotation, dofs={b: tuple(s) for b, s in states.items()},
                                          span=_span(ph.span)))
                if ok:
                    out.append(M.Protocol(name=p.name, phases=phases, driven_bone=driven, span=_span(p.span)))
            except Exception as exc:  # degenerate geometry must not become a traceback
                self._failed("protocol", p, exc)
        return out

    # -- data & studies -----------------------------------------------------------------------
    def lower_datasets(self) -> list[M.DataSet]:
        out = []
        for ds in self.res.datasets.values():
            cases = {}
            for case, proto, sp in ds.cases:
                if case in cases:
                    self.sink.error(f"data '{ds.name}': duplicate case '{case}'", sp)
                cases[case] = proto
            markers = [M.MarkerOffset(bone=b, rotation=_v(r), translation=_v(t)) for b, _sp, r, t in ds.marker_offsets]
            out.append(M.DataSet(name=ds.name, file=ds.file, cases=cases, span=_span(ds.span), marker_offsets=markers))
        return out

    def lower_studies(self, params: dict[str, float], l0: dict[str, float]) -> list[M.Study]:
        out = []
        for st in self.res.studies.values():
            variables: list[M.DesignVariable] = []
            seen = set()
            for item in st.vary:
                try:
                    paths = expand_path(self.res, item.path)
                except PathError:
                    continue  # reported by the resolver
                for path in paths:
                    if path in seen:
                        self.sink.error(f"study '{st.name}' varies '{path}' twice", item.span)
                        continue
                    seen.add(path)
                    var = self._variable(st, item, path, params, l0)
                    if var is not None:
                        variables.append(var)
            out.append(M.Study(name=st.name, kind=st.kind, variables=variables,
                               protocols=[n for n, _ in st.protocols], data=st.data[0] if st.data else None,
                               responses=[r for r, _ in st.responses], options=dict(st.options),
                               span=_span(st.span)))
        return out

    def _path_blame(self, path: str) -> list:
        """[(decl, (field,))] of a canonical parameter path (for _BlameSink), [] for a protocol force."""
        kind, name, fld = path.split(".")[0], path.split(".")[1], path.split(".")[-1]
        table = dict(_DECL_TABLES).get(kind)
        decl = getattr(self.res, table, {}).get(name) if table and kind != "protocol" else None
        return [(decl, (fld,))] if decl is not None else []

    def _variable(self, st, item, path, params, l0) -> M.DesignVariable | None:
        if path not in params:
            return None  # its object failed to lower (already reported)
        default = params[path]
        kind, name, fld = path.split(".")[0], path.split(".")[1], path.split(".")[-1]
        integer = fld == "fibers"
        if item.relative is not None:
            lo, hi = item.relative[0] * l0[f"{kind}.{name}"], item.relative[1] * l0[f"{kind}.{name}"]
        elif item.bounds_terms:
            t = Terms(item.bounds_terms, item.span, "vary")
            try:
                (lo, hi), gsp = t.values(field_dimension(path), "bounds [lower, upper]", count=2)
                t.end()
                if lo >= hi:
                    raise Bad(f"lower bound {lo:g} must be less than upper bound {hi:g}", gsp)
                if integer and (lo != int(lo) or hi != int(hi) or lo < 1):
                    raise Bad("fiber-count bounds must be positive integers", gsp)
                least = _LEAST.get(fld)
                if least is not None and (lo < 0 or (lo == 0 and least == ">")):
                    raise Bad(f"the lower bound of '{path}' must be {least} 0 (as every {fld} value)", gsp,
                              "a study samples the whole range, so both bounds must be valid values")
            except Bad as b:
                self.sink.error(b.message, b.span, b.hint)
                return None
        else:
            d = _declared(self.res, path)
            if d is None:
                return None
            lo, hi = d.lower, d.upper
        if not lo <= default <= hi:
            self.sink.warning(f"study '{st.name}': current value {default:g} of '{path}' is outside "
                              f"[{lo:g}, {hi:g}]; the default is clipped into the bounds", item.span,
                              blame=self._path_blame(path))
            default = min(max(default, lo), hi)
        return M.DesignVariable(path=path, lower=float(lo), upper=float(hi), default=float(default), integer=integer)


# the sign a study bound must have (as the value itself: resolve.py / params.apply_parameters)
_LEAST = {"toe": ">=", "friction": ">=", "force": ">=", "stiffness": ">", "skewness": ">", "first_spacing": ">",
          "thickness": ">", "density": ">", "bony_stiffness": ">"}


def _declared(res, path):
    from anklelang.params import _declared_design
    return _declared_design(res, path)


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


def _iom_extra(dt, df, prox) -> dict:
    fields = M.IOM.model_fields
    extra = {"distal_tibia": _v(dt), "distal_fibula": _v(df), "proximal": _v(prox / np.linalg.norm(prox))}
    return {k: v for k, v in extra.items() if k in fields}


def _layer_extra(c) -> dict:
    fields = M.CartilageLayer.model_fields
    extra = {"within": c.within, "max_thickness": c.max_thickness, "residual": c.residual}
    return {k: v for k, v in extra.items() if k in fields}


def parameters_of(res: Resolved, ligaments, ioms, layers, contacts, bones, protocols) -> dict[str, float]:
    """Every addressable numeric path -> current value (IR units)."""
    p: dict[str, float] = {}
    for l in ligaments:
        p[f"ligament.{l.name}.toe"] = l.toe
        p[f"ligament.{l.name}.fibers"] = float(l.n_fibers)
        p[f"ligament.{l.name}.stiffness"] = l.stiffness
    for m in ioms:
        for f in NUMERIC["iom"]:
            p[f"iom.{m.name}.{f}"] = float(m.n_fibers if f == "fibers" else getattr(m, f))
    for c in layers:
        p[f"cartilage.{c.name}.thickness"] = float(np.mean(c.thickness))
    for c in contacts:
        p[f"contact.{c.name}.friction"] = c.friction
        p[f"contact.{c.name}.bony_stiffness"] = c.bony_stiffness
    for b in bones:
        p[f"bone.{b.name}.density"] = b.density
    for pr in protocols:
        decl = res.protocols[pr.name]
        for ph_decl, ph in zip(decl.phases, pr.phases):
            if len(ph_decl.loads) == 1:
                p[f"protocol.{pr.name}.{ph.name}.force"] = ph_decl.loads[0].force
    return p


def lower(res: Resolved, sink: DiagnosticSink, source_file: str = "", source_hash: str = "") -> M.Model | None:
    """Build the Model; returns None if any error was reported (before or during lowering)."""
    if sink.has_errors:
        return None
    lw = _Lowering(res, sink)
    if not lw.lower_bones():
        return None
    lw.lower_sites()
    ligaments = lw.lower_ligaments()
    ioms = lw.lower_iom() if res.ioms else []
    layers = lw.lower_cartilage() if res.cartilage else []
    contacts = lw.lower_contacts(layers)
    protocols = lw.lower_protocols()
    datasets = lw.lower_datasets()
    params = parameters_of(res, ligaments, ioms, layers, contacts, lw.bones, protocols)
    l0 = {f"ligament.{l.name}": l.l0 for l in ligaments}
    l0.update({f"iom.{m.name}": float(np.mean(m.fibers.rest_length)) for m in ioms})
    studies = lw.lower_studies(params, l0)
    if sink.has_errors:
        return None
    materials = [M.MaterialCurve(name=m.name, strain=m.strain, stress=m.stress, density=m.density)
                 for m in res.materials.values()]
    rate = _rate_dependence(res, protocols, lw.sink)
    return M.Model(rate_dependence=rate, name=res.model.name, title=res.model.title, side=res.model.side, source_file=source_file,
                   source_hash=source_hash, bones=lw.bones, ground=res.ground.name, sites=list(lw.sites.values()),
                   ligaments=ligaments, iom=ioms, materials=materials, cartilage=layers, contacts=contacts,
                   protocols=protocols, datasets=datasets, studies=studies, parameters=params)


def _rate_dependence(res: Resolved, protocols: list[M.Protocol], sink: DiagnosticSink) -> M.RateDependence | None:
    """The IR of the (single) rate_dependence block; a warning where a protocol's factor is floored."""
    decl = next(iter(res.rate_dependence.values()), None)
    if decl is None:
        return None
    rd = M.RateDependence(name=decl.name, reference_rate=decl.reference_rate, stiffening=decl.stiffening,
                          source=decl.source, span=_span(decl.span))
    for pr in protocols:
        rates = [ph.rotation.rate for ph in pr.phases if ph.rotation is not None]
        if rates and 1.0 + rd.stiffening * math.log(rates[-1] / rd.reference_rate) < M.RATE_FACTOR_FLOOR:
            sink.warning(f"protocol '{pr.name}' at {math.degrees(rates[-1]):g} deg/s: the rate_dependence "
                         f"stiffness factor 1 + {rd.stiffening:g} ln(rate / reference_rate) is below "
                         f"{M.RATE_FACTOR_FLOOR:g} and is floored there", decl.span)
    return rd

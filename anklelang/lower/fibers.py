"""Lowering of sites, ligaments and the interosseous membrane: fiber end points and rest lengths."""
from __future__ import annotations

import math

import numpy as np

from anklelang import model as M
from anklelang.lower.blame import _geometry_keys
from anklelang.kinds import lowered, value_of
from anklelang.lower.build import fiber_set, iom_fibers, spread_ends
from anklelang.lower.convert import _span, _v
from anklelang.lower.errors import GEOMETRY_ERRORS

THROUGH_BONE_MM = 2.0  # deeper than a ligament's own thickness on the bone and the mesh's faceting


class _FibersMixin:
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
            except GEOMETRY_ERRORS as exc:  # degenerate input; anything else is a bug and propagates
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
        try:
            return spread_ends(self.geo[site.bone].world, site, n)
        except ValueError as exc:
            blame = [(owner, ("fibers",)), (self.res.sites.get(site.name), ("width", "width2", "along", "along2", "at"))]
            self.sink.error(f"site '{site.name}': cannot spread {n} fibers: {exc}", span,
                            blame=[b for b in blame if b[0] is not None])
            return None

    def _warn_through_bone(self, what: str, o, i, span) -> None:
        """A fiber is a straight line between its sites; where that line runs deep inside a bone, the ligament
        would wrap around it, so the fiber's line of action is not the ligament's (the shipped MTCL ran 5.3 mm
        through the talus, found only by this check).  Grazing within THROUGH_BONE_MM is the ligament lying on
        the bone and the faceting of the mesh, not this."""
        from anklelang.geometry.closest import SurfaceIndex

        o, i = np.asarray(o, float), np.asarray(i, float)
        t = np.linspace(0.05, 0.95, 19)
        pts = (o[:, None, :] + (i - o)[:, None, :] * t[None, :, None]).reshape(-1, 3)
        worst = None
        for name, g in self.geo.items():
            lo, hi = g.world.bounds
            near = np.all((pts > lo) & (pts < hi), axis=1)
            if not near.any():
                continue
            index = SurfaceIndex.of(g.world)  # the sites' own index
            inside = np.zeros(len(pts), bool)
            inside[near] = index.columns.inside(pts[near])
            if not inside.any():
                continue
            depth = np.zeros(len(pts))
            depth[inside] = index.nearest(pts[inside], signed=False)[1]
            per_fiber = depth.reshape(len(o), -1).max(axis=1)
            deep = int((per_fiber > THROUGH_BONE_MM).sum())
            if deep and (worst is None or per_fiber.max() > worst[1]):
                worst = (name, float(per_fiber.max()), deep)
        if worst is not None:
            name, d, deep = worst
            self.sink.warning(f"{what}: {deep} of {len(o)} fibers run up to {d:.1f} mm inside bone '{name}' in the "
                              "neutral pose; a straight fiber does not wrap around bone, so its line of action there "
                              "is not the ligament's", span,
                              "move the sites (or narrow their widths) so the fibers clear the bone")

    def lower_ligaments(self) -> list[M.Ligament]:
        d = self.res.defaults
        out = []
        for l in self.res.ligaments.values():
            try:
                so, si = self.sites.get(l.origin), self.sites.get(l.insertion)
                if so is None or si is None:
                    continue
                n = int(l.n_fibers.value)
                o = self.spread(so, n, l.origin_span, l)
                i = self.spread(si, n, l.insertion_span, l)
                if o is None or i is None:
                    continue
                rest = np.linalg.norm(i - o, axis=1)
                toe, k = value_of(l, "ligament", "toe", d), value_of(l, "ligament", "stiffness", d)
                if toe >= rest.min():
                    self.sink.error(f"ligament '{l.name}': toe {toe:g} mm is not shorter than its shortest fiber "
                                    f"({rest.min():.2f} mm)", l.toe.span if l.toe is not None else l.span,
                                    "the toe region is a slack length; it must be smaller than the fiber length",
                                    blame=[(l, ("toe", "origin", "insertion", "fibers"))] + [
                                        (self.res.sites.get(x), ("at", "width", "along")) for x in
                                        (l.origin, l.insertion) if self.res.sites.get(x) is not None])
                    continue
                fs = fiber_set(so.bone, si.bone, o, i, toe, k)
                self._warn_through_bone(f"ligament '{l.name}'", o, i, l.origin_span)
                out.append(lowered(M.Ligament, l, "ligament", d, name=l.name, group=l.group, origin_site=l.origin,
                                   insertion_site=l.insertion, n_fibers=n, toe=toe, stiffness=k,
                                   l0=float(rest.mean()), fibers=fs, source=l.source, span=_span(l.span)))
            except GEOMETRY_ERRORS as exc:  # degenerate input; anything else is a bug and propagates
                self._failed("ligament", l, exc)
        return out

    def lower_iom(self) -> list[M.IOM]:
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
                n = int(m.n_fibers.value)
                try:
                    tib, fib, pos = iom_fibers(self.geo[m.tibia].world, self.geo[m.fibula].world, ends[0], ends[1],
                                               prox, n, m.skewness.value, m.first_spacing.value)
                except ValueError as exc:
                    self.sink.error(f"iom '{m.name}': cannot place {n} fibers: {exc}", m.span)
                    continue
                rest = np.linalg.norm(np.asarray(fib) - np.asarray(tib), axis=1)
                toe, k = value_of(m, "iom", "toe", d), value_of(m, "iom", "stiffness", d)
                if toe >= rest.min():
                    self.sink.error(f"iom '{m.name}': toe {toe:g} mm is not shorter than its shortest fiber "
                                    f"({rest.min():.2f} mm)", m.toe.span if m.toe is not None else m.span,
                                    blame=[(m, ("toe",) + _geometry_keys("iom"))])
                    continue
                fs = fiber_set(m.tibia, m.fibula, tib, fib, toe, k)
                out.append(lowered(M.IOM, m, "iom", d, name=m.name, tibia=m.tibia, fibula=m.fibula, n_fibers=n,
                                   skewness=m.skewness.value, first_spacing=m.first_spacing.value, toe=toe,
                                   stiffness=k, positions=[float(x) for x in pos], fibers=fs, span=_span(m.span),
                                   **_iom_extra(ends[0], ends[1], prox)))
            except GEOMETRY_ERRORS as exc:  # degenerate input; anything else is a bug and propagates
                self._failed("iom", m, exc)
        return out


def _iom_extra(dt, df, prox) -> dict:
    fields = M.IOM.model_fields
    extra = {"distal_tibia": _v(dt), "distal_fibula": _v(df), "proximal": _v(prox / np.linalg.norm(prox))}
    return {k: v for k, v in extra.items() if k in fields}

"""A missing restraint between two bones: a band of tension-only fibers, placed by the fit.

Every region of the pair's anatomical window (geometry.restraint_regions: where the two meshes are a
pair-specific distance apart, off the articular surfaces, and the pair's ligament sites of the spec) is
one candidate, so the screen sees a band wherever a ligament of that pair could sit.  The refit starts
from the best-screened region and its next best siblings (`site_group`: one mechanism at several places,
refit.start_all) and then moves the band continuously over the bone surfaces: both insertion sites are
shifted by (u, v) across the fiber direction and the second one by a further (lean_u, lean_v), so the
band can lie obliquely or bridge a narrower gap than the region's centre has, each projected onto its
bone; stiffness per fiber and toe (slack) are fitted with it.
"""
from __future__ import annotations

import numpy as np

from anklelang.diagnose import spec_edit, spec_text as S
from anklelang.diagnose.mechanisms.base import Candidate, Param
from anklelang.lower import build
from anklelang.model import Ligament, Model, Site

FIBERS = 10  # fibers of an added restraint
SITE_WIDTH = 6.0  # mm
STIFFNESS_MAX = 150.0  # N/mm per fiber: 10 x 150 N/mm is stiffer than any ankle ligament or tape

TOWARD_STEPS = 5  # corrections of a placement between two regions (Restraint.toward)
LEAN_MAX = 8.0  # mm the second site may move beyond the first one's shift (an oblique band)
REACH = (5.0, 15.0)  # mm: a region's site search reaches its radius + 3 mm, within these limits (regions overlap)

RESTRAINT_PAIRS = (  # bone_a, bone_b, gap window (mm), what it stands for (every ligament of the pair's anatomy)
    ("talus", "calcaneus", (2.0, 12.0),
     "talocalcaneal ligament: interosseous or cervical (canal, sinus), posterior, medial or lateral"),
    ("calcaneus", "navicular", (3.0, 25.0), "calcaneonavicular ligament: spring (plantar) or bifurcate (dorsal)"),
    ("calcaneus", "tibia", (15.0, 60.0), "tibiocalcaneal band: deltoid fibers or heel-lock taping"),
    ("calcaneus", "fibula", (5.0, 40.0), "calcaneofibular band: ligament or heel-lock taping"),
    ("talus", "navicular", (2.0, 12.0), "talonavicular ligament or capsule"),
    ("tibia", "fibula", (1.0, 10.0), "tibiofibular (syndesmotic) ligament or tie"),
    ("tibia", "talus", (2.0, 15.0), "tibiotalar band: deep deltoid or capsule"),
    ("fibula", "talus", (2.0, 15.0), "talofibular ligament or capsule"),
    ("tibia", "navicular", (5.0, 30.0), "tibionavicular band"),
)


class Restraint(Candidate):
    def _names(self):
        tag = self.struct["tag"]
        return f"DX_{tag}", f"DX_{tag}_a", f"DX_{tag}_b"

    # -- where the band sits for a shift (u, v) -------------------------------------------
    def _world(self, model: Model):
        if "_world" not in self.struct:
            from anklelang.geometry.meshes import load_mesh, transformed

            s = self.struct
            ba, bb = model.bone(s["bone_a"]), model.bone(s["bone_b"])
            wa = transformed(load_mesh(ba.mesh_file), ba.T)
            wb = transformed(load_mesh(bb.mesh_file), bb.T)
            pa = (ba.T @ np.append(s["point_a"], 1.0))[:3]
            pb = (bb.T @ np.append(s["point_b"], 1.0))[:3]
            f = (pb - pa) / max(np.linalg.norm(pb - pa), 1e-9)
            e1 = np.cross(f, np.eye(3)[int(np.argmin(np.abs(f)))])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(f, e1)
            s["_world"] = (ba, bb, wa, wb, pa, pb, e1, e2)
        return self.struct["_world"]

    def centres(self, model: Model, u: float, v: float, lu: float = 0.0, lv: float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
        """World centres of the two sites after shifting the band by (u, v) mm and its second site by a
        further (lu, lv) mm: each walks over its own bone's surface along the shift's tangential part
        (geometry.sites.walk_on_surface), so a site moves continuously with the parameters."""
        from anklelang.geometry.sites import walk_on_surface

        _ba, _bb, wa, wb, pa, pb, e1, e2 = self._world(model)
        shift = u * e1 + v * e2
        return (walk_on_surface(wa, pa, shift), walk_on_surface(wb, pb, shift + lu * e1 + lv * e2))

    def toward(self, other, x, t):
        """Both sites moved the fraction t of the way to `other`'s (another region of the same pair), each
        target projected onto its bone: the common shift and the lean across this band's fiber direction
        are corrected a few times by where centres() lands (a site walks over a curved surface, so the
        straight offset's part across the fibers fell 4-5 mm short on the fibula-talus window), clipped to
        the search's reach."""
        from anklelang.geometry.sites import project_to_surface

        s, o = self.struct, getattr(other, "struct", {})
        if (o.get("bone_a"), o.get("bone_b")) != (s["bone_a"], s["bone_b"]) or len(x) < 6:
            return None
        model = s["_model"]
        _ba, _bb, wa, wb, pa, pb, e1, e2 = self._world(model)
        oa, ob = other._world(model)[4:6]
        ta = project_to_surface(wa, pa + t * (oa - pa))[0]
        tb = project_to_surface(wb, pb + t * (ob - pb))[0]
        lo, hi = self.bounds()
        y = np.array(x, float)
        y[2:6] = 0.0
        best, miss = y.copy(), np.inf
        for _ in range(TOWARD_STEPS + 1):
            ca, cb = self.centres(model, *y[2:6])
            da, db = ta - ca, tb - cb
            m = float(np.linalg.norm(da) + np.linalg.norm(db))
            if m < miss:  # a correction may land further off (a fold of the surface): the best one is kept
                best, miss = y.copy(), m
            y[2:6] += (da @ e1, da @ e2, (db - da) @ e1, (db - da) @ e2)
            y = np.clip(y, lo, hi)
        return best

    @staticmethod
    def _place(x) -> tuple[float, float, float, float]:
        """(u, v, lean_u, lean_v) of a parameter vector (zeros for what it lacks)."""
        x = [float(t) for t in x[2:6]]
        return tuple(x + [0.0] * (4 - len(x)))

    def _geometry(self, model: Model, u: float, v: float, lu: float = 0.0, lv: float = 0.0):
        """Sites, fiber end points and the mesh-frame `along` of each site, as the compiler places them from
        the written spec (cached per placement).  A site's `along` is the region's spread direction in the
        tangent plane of the *interpolated* surface normal at its centre: the facet's own normal turns by
        20-25 deg from one facet to the next, and the fibers' spread with it (a short band's χ² jumped by 60
        at a facet edge); a direction tangent to the smooth normal is laid out alike on either side of an
        edge (see tests/test_restraint_smooth.py)."""
        key = (round(u, 6), round(v, 6), round(lu, 6), round(lv, 6))
        cache = self.struct.setdefault("_geo", {})
        if key not in cache:
            from anklelang.geometry.sites import project_to_surface, smooth_tangent, spread_site

            ba, bb, wa, wb, *_ = self._world(model)
            _lig, sa, sb = self._names()
            sites, ends, alongs = [], [], []
            ca, cb = self.centres(model, u, v, lu, lv)
            for name, bone, world, c in ((sa, ba, wa, ca), (sb, bb, wb, cb)):
                R = bone.T[:3, :3]
                along = smooth_tangent(world, c, R @ np.asarray(self.struct["along"], float))
                _, _, normal = project_to_surface(world, c)
                d = along - np.dot(along, normal) * normal  # what the compiler makes of it (lower/fibers.py)
                d /= np.linalg.norm(d)
                sites.append(Site(name=name, bone=bone.name, center=tuple(map(float, c)), width=SITE_WIDTH,
                                  direction=tuple(map(float, d))))
                ends.append(spread_site(world, c, SITE_WIDTH, d, FIBERS))
                alongs.append(tuple(float(t) for t in R.T @ along))
            if len(cache) > 256:
                cache.clear()
            cache[key] = (sites, ends[0], ends[1], float(np.linalg.norm(cb - ca)), alongs)
        return cache[key]

    def apply(self, model, x):
        k, toe = float(x[0]), float(x[1])
        if k <= 0:
            return model
        lig, sa, sb = self._names()
        sites, o, i, _gap, _along = self._geometry(model, *self._place(x))
        fs = build.fiber_set(self.struct["bone_a"], self.struct["bone_b"], o, i, toe, k)  # as the lowering
        new = Ligament(name=lig, group="other", origin_site=sa, insertion_site=sb, n_fibers=FIBERS, toe=toe,
                       stiffness=k, l0=float(np.mean(fs.rest_length)), fibers=fs,
                       source=f"anklec diagnose: {self.label}")
        params = dict(model.parameters)
        params.update({f"ligament.{lig}.toe": toe, f"ligament.{lig}.stiffness": k,
                       f"ligament.{lig}.fibers": float(FIBERS)})
        return model.model_copy(update={"ligaments": list(model.ligaments) + [new],
                                        "sites": list(model.sites) + sites, "parameters": params})

    # -- spec text ----------------------------------------------------------------------------
    def _mesh_point(self, bone, world_point) -> tuple[float, float, float]:
        p = np.linalg.solve(bone.T, np.append(world_point, 1.0))[:3]
        return tuple(float(v) for v in p)

    def spec_text(self, text, x):
        model = self.struct["_model"]  # the model the candidate was built on (same bones, same frames)
        ba, bb, *_ = self._world(model)
        sites, *_, alongs = self._geometry(model, *self._place(x))
        lig, sa, sb = self._names()
        items = []
        for name, bone, site, along in ((sa, ba, sites[0], alongs[0]), (sb, bb, sites[1], alongs[1])):
            items.append(S.block("site", name, [
                S.attr("bone", bone.name), S.attr("at", self._mesh_point(bone, np.asarray(site.center)), "mm"),
                S.attr("width", SITE_WIDTH, "mm"), S.attr("along", along)]))
        items.append(S.block("ligament", lig, [
            S.attr("group", "other"), S.attr("origin", sa), S.attr("insertion", sb),
            S.attr("fibers", FIBERS), S.attr("toe", float(x[1]), "mm"),
            S.attr("stiffness", float(x[0]), "N/mm"), S.attr("source", S.Quoted(f"anklec diagnose: {self.label}"))]))
        return spec_edit.append_blocks(text, S.blocks_text(items), self.label)

    def describe(self, x):
        out = super().describe(x)
        if "_model" in self.struct and len(x) > 2:
            out["gap_mm"] = self._geometry(self.struct["_model"], *self._place(x))[3]
        return out

    def interpret(self, x):
        if len(x) < 4:
            return ""
        u, v, lu, lv = self._place(x)
        return (f"{FIBERS} fibers × {x[0]:.3g} N/mm = {FIBERS * x[0]:.3g} N/mm in all, slack {x[1]:.2g} mm; "
                f"the band sits {np.hypot(u, v):.1f} mm from the screened site of {self.struct['region']}"
                + (f", its {self.struct['bone_b']} end a further {np.hypot(lu, lv):.1f} mm" if np.hypot(lu, lv) >= 0.5
                   else ""))


def _where(model: Model, site: dict, centroid: np.ndarray) -> str:
    """Words for a region's place in its window: 'posterior-medial part', or the spec sites it is."""
    if site["source"] != "window":
        return f"at {site['source']}"
    from anklelang.diagnose.geometry import posterior_world

    bone = model.bone(site["bone_a"])
    d = (bone.T @ np.append(site["point_a"], 1.0))[:3] - centroid
    post = posterior_world(model)
    med = np.array([0.0, 1.0, 0.0]) - post[1] * post  # tibia frame: +Y through the medial malleolus
    med /= np.linalg.norm(med)
    axes = ((float(d @ post), "posterior", "anterior"), (float(d @ med), "medial", "lateral"),
            (float(d[2]), "distal", "proximal"))
    words = [(abs(c), pos if c > 0 else neg) for c, pos, neg in axes if abs(c) >= 4.0]
    words = [w for _, w in sorted(words, reverse=True)[:2]]
    return ("the " + "-".join(words) + " part of the window") if words else "the middle of the window"


def restraint_candidates(model: Model, sites_per_pair: int | None = None) -> list[Candidate]:
    """One candidate per region of every bone pair's window (sites_per_pair: that many k-means regions per
    pair instead of as many as cover the window, geometry.REGION_RADIUS)."""
    from anklelang.diagnose.geometry import restraint_regions

    out = []
    names = {b.name for b in model.bones}
    for a, b, window, what in RESTRAINT_PAIRS:
        if a not in names or b not in names:
            continue
        regions = restraint_regions(model, a, b, window, sites_per_pair)
        if not regions:
            continue
        ba = model.bone(a)
        centroid = np.mean([(ba.T @ np.append(r["point_a"], 1.0))[:3] for r in regions if r["source"] == "window"]
                           or [(ba.T @ np.append(regions[0]["point_a"], 1.0))[:3]], axis=0)
        for i, site in enumerate(regions):
            tag = f"{a[:3]}{b[:3]}{i + 1}".upper()
            reach = float(np.clip(site["radius"] + 3.0, *REACH))
            where = _where(model, {**site, "bone_a": a}, centroid)
            limit = f"the reach of this region of the {a}-{b} window ({where}); another region is another candidate"
            out.append(Restraint(
                key=f"restraint:{a}-{b}:{i + 1}", family="restraint",
                label=f"restraint {a}-{b} ({what}; {where})", bones=[a, b], site_group=f"restraint:{a}-{b}",
                params=[Param("stiffness", "N/mm per fiber", 0.0, STIFFNESS_MAX, 0.0, 5.0, 5.0,
                              limit=f"{FIBERS} x {STIFFNESS_MAX:g} N/mm is stiffer than any ankle ligament"),
                        Param("toe", "mm", 0.0, round(min(4.0, 0.7 * site["gap"]), 2), 0.0, 0.0, 0.25,
                              screened=False),
                        Param("site_u", "mm", -reach, reach, 0.0, 0.0, 1.0, screened=False, limit=limit),
                        Param("site_v", "mm", -reach, reach, 0.0, 0.0, 1.0, screened=False, limit=limit),
                        Param("lean_u", "mm", -LEAN_MAX, LEAN_MAX, 0.0, 0.0, 1.0, screened=False,
                              limit=f"{LEAN_MAX:g} mm of obliquity beyond the region's own fiber direction"),
                        Param("lean_v", "mm", -LEAN_MAX, LEAN_MAX, 0.0, 0.0, 1.0, screened=False,
                              limit=f"{LEAN_MAX:g} mm of obliquity beyond the region's own fiber direction")],
                explanation=(
                    f"A band of {FIBERS} tension-only fibers from {a} to {b}, standing for a {what}, starting "
                    f"{where}. The model has no structure there, so the relative motion of the two bones is held "
                    "only by contact and distant ligaments; a real ligament or tape would couple them. Fitted: its "
                    "stiffness per fiber, its slack (toe) and where it sits on the two bone surfaces (both sites "
                    "moved across the fiber direction, the second one further for an oblique band)."),
                struct={"tag": tag, "bone_a": a, "bone_b": b, "point_a": site["point_a"],
                        "point_b": site["point_b"], "along": site["along"], "gap": site["gap"],
                        "window": window, "region": where, "source": site["source"], "_model": model}))
    return out

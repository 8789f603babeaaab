"""A missing restraint between two bones: a band of tension-only fibers, placed by the fit.

The screen starts from the k-means centres of the zone where the two meshes
are a pair-specific distance apart (the anatomical window of the pair).  The
refit then moves the band over the bone surfaces: both insertion sites are
shifted by the same (u, v) across the fiber direction and projected onto
their bone, so the fit searches the site continuously instead of choosing
from a menu; stiffness per fiber and toe (slack) are fitted with it.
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

RESTRAINT_PAIRS = (  # bone_a, bone_b, gap window (mm), what it stands for
    ("talus", "calcaneus", (2.0, 12.0), "talocalcaneal interosseous / cervical ligament"),
    ("calcaneus", "navicular", (3.0, 25.0), "spring (plantar calcaneonavicular) ligament"),
    ("calcaneus", "tibia", (15.0, 60.0), "heel-lock taping (calcaneus to tibia)"),
    ("calcaneus", "fibula", (5.0, 40.0), "heel-lock taping (calcaneus to fibula)"),
    ("talus", "navicular", (2.0, 12.0), "dorsal talonavicular ligament"),
    ("tibia", "fibula", (1.0, 10.0), "syndesmotic restraint"),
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

    def centres(self, model: Model, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
        """World centres of the two sites after shifting the band by (u, v) mm."""
        from anklelang.geometry.sites import project_to_surface

        _ba, _bb, wa, wb, pa, pb, e1, e2 = self._world(model)
        shift = u * e1 + v * e2
        ca, _, _ = project_to_surface(wa, pa + shift)
        cb, _, _ = project_to_surface(wb, pb + shift)
        return ca, cb

    def _geometry(self, model: Model, u: float, v: float):
        """Sites and fiber end points as the compiler would place them (cached per shift)."""
        key = (round(u, 6), round(v, 6))
        cache = self.struct.setdefault("_geo", {})
        if key not in cache:
            from anklelang.geometry.sites import project_to_surface, spread_site

            ba, bb, wa, wb, *_ = self._world(model)
            _lig, sa, sb = self._names()
            sites, ends = [], []
            ca, cb = self.centres(model, u, v)
            for name, bone, world, c in ((sa, ba, wa, ca), (sb, bb, wb, cb)):
                _, _, normal = project_to_surface(world, c)
                d = bone.T[:3, :3] @ np.asarray(self.struct["along"], float)
                d = d - np.dot(d, normal) * normal
                d /= np.linalg.norm(d)
                sites.append(Site(name=name, bone=bone.name, center=tuple(map(float, c)), width=SITE_WIDTH,
                                  direction=tuple(map(float, d))))
                ends.append(spread_site(world, c, SITE_WIDTH, d, FIBERS))
            if len(cache) > 256:
                cache.clear()
            cache[key] = (sites, ends[0], ends[1], float(np.linalg.norm(cb - ca)))
        return cache[key]

    def apply(self, model, x):
        k, toe = float(x[0]), float(x[1])
        u, v = (float(x[2]), float(x[3])) if len(x) > 2 else (0.0, 0.0)
        if k <= 0:
            return model
        lig, sa, sb = self._names()
        sites, o, i, _gap = self._geometry(model, u, v)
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
        u, v = (float(x[2]), float(x[3])) if len(x) > 2 else (0.0, 0.0)
        ba, bb, *_ = self._world(model)
        ca, cb = self.centres(model, u, v)
        lig, sa, sb = self._names()
        items = []
        for name, bone, c in ((sa, ba, ca), (sb, bb, cb)):
            items.append(S.block("site", name, [
                S.attr("bone", bone.name), S.attr("at", self._mesh_point(bone, c), "mm"),
                S.attr("width", SITE_WIDTH, "mm"), S.attr("along", tuple(self.struct["along"]))]))
        items.append(S.block("ligament", lig, [
            S.attr("group", "other"), S.attr("origin", sa), S.attr("insertion", sb),
            S.attr("fibers", FIBERS), S.attr("toe", float(x[1]), "mm"),
            S.attr("stiffness", float(x[0]), "N/mm"), S.attr("source", S.Quoted(f"anklec diagnose: {self.label}"))]))
        return spec_edit.append_blocks(text, S.blocks_text(items), self.label)

    def describe(self, x):
        out = super().describe(x)
        if "_model" in self.struct and len(x) > 2:
            out["gap_mm"] = self._geometry(self.struct["_model"], float(x[2]), float(x[3]))[3]
        return out

    def interpret(self, x):
        if len(x) < 4:
            return ""
        moved = float(np.hypot(x[2], x[3]))
        return (f"{FIBERS} fibers × {x[0]:.3g} N/mm = {FIBERS * x[0]:.3g} N/mm in all, slack {x[1]:.2g} mm; "
                f"the band sits {moved:.1f} mm from the screened site")


def restraint_candidates(model: Model, sites_per_pair: int = 2) -> list[Candidate]:
    from anklelang.diagnose.geometry import candidate_sites

    out = []
    names = {b.name for b in model.bones}
    for a, b, window, what in RESTRAINT_PAIRS:
        if a not in names or b not in names:
            continue
        for i, site in enumerate(candidate_sites(model, a, b, window, sites_per_pair)):
            tag = f"{a[:3]}{b[:3]}{i + 1}".upper()
            reach = float(np.clip(site["zone_radius"], 3.0, 10.0))
            limit = f"the {a}-{b} window where the bones are {window[0]:g}-{window[1]:g} mm apart"
            out.append(Restraint(
                key=f"restraint:{a}-{b}:{i + 1}", family="restraint",
                label=f"restraint {a}-{b} ({what})", bones=[a, b],
                params=[Param("stiffness", "N/mm per fiber", 0.0, STIFFNESS_MAX, 0.0, 5.0, 5.0,
                              limit=f"{FIBERS} x {STIFFNESS_MAX:g} N/mm is stiffer than any ankle ligament"),
                        Param("toe", "mm", 0.0, round(min(4.0, 0.7 * site["gap"]), 2), 0.0, 0.0, 0.25,
                              screened=False),
                        Param("site_u", "mm", -reach, reach, 0.0, 0.0, 1.0, screened=False, limit=limit),
                        Param("site_v", "mm", -reach, reach, 0.0, 0.0, 1.0, screened=False, limit=limit)],
                explanation=(
                    f"A band of {FIBERS} tension-only fibers from {a} to {b} where the two bones come close, "
                    f"standing for a {what}. The model has no structure there, so the relative motion of the "
                    "two bones is held only by contact and distant ligaments; a real ligament or tape would "
                    "couple them. Fitted: its stiffness per fiber, its slack (toe) and where it sits on the "
                    "two bone surfaces (both sites moved together across the fiber direction)."),
                struct={"tag": tag, "bone_a": a, "bone_b": b, "point_a": site["point_a"],
                        "point_b": site["point_b"], "along": site["along"], "gap": site["gap"],
                        "window": window, "_model": model}))
    return out

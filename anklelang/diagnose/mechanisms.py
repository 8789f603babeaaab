"""The library of physical mechanisms a model may have left out.

Each candidate is one concrete hypothesis ("a restraint between talus and
calcaneus at the tarsal sinus") with a few bounded parameters.  It knows how
to (a) change the compiled model for given parameter values (fast, used while
ranking and fitting), (b) change what is *observed* (a misregistered marker
frame changes no physics), and (c) write itself as ordinary spec text, which
is what `diagnosed.ankle` contains and what the final check compiles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from anklelang.diagnose import markers, spec_edit
from anklelang.model import DOF_NAMES, FiberSet, Ligament, Load, Model, RateDependence, Site

FIBERS = 10  # fibers of an added restraint
SITE_WIDTH = 6.0  # mm


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    lower: float
    upper: float
    off: float  # value at which the mechanism has no effect
    screen: float  # value around which the sensitivity signature is taken
    step: float  # finite-difference step
    screened: bool = True  # part of the quick signature


@dataclass
class Candidate:
    key: str
    family: str
    label: str
    bones: list[str]
    params: list[Param]
    explanation: str
    expressible: bool = True
    changes_physics: bool = True  # False: only what is observed changes (runs are shared)
    struct: dict = field(default_factory=dict)  # what the spec text needs beyond the parameters

    # -- behaviour (overridden by families) --------------------------------------------
    def structural_text(self, text: str) -> str | None:
        """Spec text that adds the construct at nominal values (compiled once), or None."""
        return None

    def apply(self, model: Model, x: np.ndarray) -> Model:
        return model

    def observed(self, bone: str) -> bool:
        return False

    def observe(self, bone: str, kin: dict[str, float], x: np.ndarray) -> dict[str, float]:
        return kin

    def spec_text(self, text: str, x: np.ndarray) -> str:
        raise NotImplementedError

    # -- helpers -----------------------------------------------------------------------
    @property
    def k(self) -> int:
        return len(self.params)

    def x_off(self) -> np.ndarray:
        return np.array([p.off for p in self.params], float)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([p.lower for p in self.params], float),
                np.array([p.upper for p in self.params], float))

    def describe(self, x) -> dict[str, float]:
        return {p.name: float(v) for p, v in zip(self.params, np.atleast_1d(x))}


# ---- (1) a missing restraint between two bones ------------------------------------------------
class Restraint(Candidate):
    def _names(self):
        tag = self.struct["tag"]
        return f"DX_{tag}", f"DX_{tag}_a", f"DX_{tag}_b"

    def _blocks(self, stiffness: float, toe: float) -> str:
        lig, sa, sb = self._names()
        s = self.struct
        out = []
        for name, bone, p, along in ((sa, s["bone_a"], s["point_a"], s["along"]),
                                     (sb, s["bone_b"], s["point_b"], s["along"])):
            out.append(f"site {name} {{\n  bone {bone}\n  at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) mm\n"
                       f"  width {SITE_WIDTH:g} mm\n  along ({along[0]:.3f}, {along[1]:.3f}, {along[2]:.3f})\n}}")
        out.append(f"ligament {lig} {{\n  group other\n  origin {sa}\n  insertion {sb}\n"
                   f"  fibers {FIBERS}\n  toe {toe:.3f} mm\n  stiffness {stiffness:.3f} N/mm\n"
                   f"  source \"anklec diagnose: {self.label}\"\n}}")
        return "\n\n".join(out)

    def _geometry(self, model: Model):
        """Sites and fiber end points as the compiler would place them (cached per candidate)."""
        if "_geo" not in self.struct:
            from anklelang.geometry.meshes import load_mesh, transformed
            from anklelang.geometry.sites import project_to_surface, spread_site

            lig, sa, sb = self._names()
            s = self.struct
            sites, ends = [], []
            for name, bone, p in ((sa, s["bone_a"], s["point_a"]), (sb, s["bone_b"], s["point_b"])):
                b = model.bone(bone)
                world = transformed(load_mesh(b.mesh_file), b.T)
                c, _, normal = project_to_surface(world, (b.T @ np.append(p, 1.0))[:3])
                d = b.T[:3, :3] @ np.asarray(s["along"], float)
                d = d - np.dot(d, normal) * normal
                d /= np.linalg.norm(d)
                sites.append(Site(name=name, bone=bone, center=tuple(map(float, c)), width=SITE_WIDTH,
                                  direction=tuple(map(float, d))))
                ends.append(spread_site(world, c, SITE_WIDTH, d, FIBERS))
            s["_geo"] = (sites, ends[0], ends[1])
        return self.struct["_geo"]

    def apply(self, model, x):
        k, toe = float(x[0]), float(x[1])
        if k <= 0:
            return model
        lig, sa, sb = self._names()
        sites, o, i = self._geometry(model)
        rest = np.linalg.norm(i - o, axis=1)
        fs = FiberSet(origin_bone=self.struct["bone_a"], insertion_bone=self.struct["bone_b"],
                      origin=[tuple(map(float, v)) for v in o], insertion=[tuple(map(float, v)) for v in i],
                      rest_length=[float(v) for v in rest], toe=toe, stiffness=k)
        new = Ligament(name=lig, group="other", origin_site=sa, insertion_site=sb, n_fibers=FIBERS, toe=toe,
                       stiffness=k, l0=float(rest.mean()), fibers=fs, source=f"anklec diagnose: {self.label}")
        params = dict(model.parameters)
        params.update({f"ligament.{lig}.toe": toe, f"ligament.{lig}.stiffness": k,
                       f"ligament.{lig}.fibers": float(FIBERS)})
        return model.model_copy(update={"ligaments": list(model.ligaments) + [new],
                                        "sites": list(model.sites) + sites, "parameters": params})

    def spec_text(self, text, x):
        return spec_edit.append_blocks(text, self._blocks(float(x[0]), float(x[1])), self.label)


def _without_ligament(model: Model, name: str) -> Model:
    if not any(l.name == name for l in model.ligaments):
        return model
    lig = model.ligament(name)
    keep_sites = {lig.origin_site, lig.insertion_site}
    return model.model_copy(update={
        "ligaments": [l for l in model.ligaments if l.name != name],
        "sites": [s for s in model.sites if s.name not in keep_sites],
        "parameters": {k: v for k, v in model.parameters.items() if not k.startswith(f"ligament.{name}.")}})


RESTRAINT_PAIRS = (  # bone_a, bone_b, gap window (mm), what it stands for
    ("talus", "calcaneus", (2.0, 12.0), "talocalcaneal interosseous / cervical ligament"),
    ("calcaneus", "navicular", (3.0, 25.0), "spring (plantar calcaneonavicular) ligament"),
    ("calcaneus", "tibia", (15.0, 60.0), "heel-lock taping (calcaneus to tibia)"),
    ("calcaneus", "fibula", (5.0, 40.0), "heel-lock taping (calcaneus to fibula)"),
    ("talus", "navicular", (2.0, 12.0), "dorsal talonavicular ligament"),
    ("tibia", "fibula", (1.0, 10.0), "syndesmotic restraint"),
)


def restraint_candidates(model: Model, sites_per_pair: int = 2) -> list[Candidate]:
    from anklelang.diagnose.geometry import candidate_sites

    out = []
    names = {b.name for b in model.bones}
    for a, b, window, what in RESTRAINT_PAIRS:
        if a not in names or b not in names:
            continue
        for i, site in enumerate(candidate_sites(model, a, b, window, sites_per_pair)):
            tag = f"{a[:3]}{b[:3]}{i + 1}".upper()
            out.append(Restraint(
                key=f"restraint:{a}-{b}:{i + 1}", family="restraint",
                label=f"restraint {a}-{b} site {i + 1} ({what})", bones=[a, b],
                params=[Param("stiffness", "N/mm per fiber", 0.0, 150.0, 0.0, 5.0, 5.0),
                        Param("toe", "mm", 0.0, round(min(4.0, 0.7 * site["gap"]), 2), 0.0, 0.0, 0.25,
                              screened=False)],
                explanation=(
                    f"A band of {FIBERS} tension-only fibers from {a} to {b} near where the two bones come "
                    f"closest ({site['gap']:.1f} mm apart at this site), standing for a {what}. The model "
                    "has no structure there, so the relative motion of the two bones is held only by "
                    "contact and distant ligaments; a real ligament or tape would couple them. Unknown: "
                    "its stiffness per fiber and its slack (toe) length."),
                struct={"tag": tag, "bone_a": a, "bone_b": b, "point_a": site["point_a"],
                        "point_b": site["point_b"], "along": site["along"], "gap": site["gap"]}))
    return out


# ---- (2) boundary conditions ----------------------------------------------------------------
class Boundary(Candidate):
    """Discrete: no parameter; the DOF change holds in every phase of every protocol."""

    def apply(self, model, x):
        s = self.struct
        state = "fixed" if s["state"] == "fix" else "free"
        idx = [DOF_NAMES.index(d) for d in s["dofs"]]

        def change(ph):
            dofs = dict(ph.dofs)
            cur = list(dofs.get(s["bone"], ("free",) * 6))
            for i in idx:
                if cur[i] != "prescribed":
                    cur[i] = state
            dofs[s["bone"]] = tuple(cur)
            return ph.model_copy(update={"dofs": dofs})
        return _map_phases(model, change)

    def spec_text(self, text, x):
        # the phase's own fix/free of these DOFs is taken out, then the change holds in every phase
        s = self.struct
        return spec_edit.set_dof_state(text, s["bone"], list(s["dofs"]), s["state"], s.get("protocols"))


def boundary_candidates(model: Model, protocols: list[str]) -> list[Candidate]:
    states = _first_states(model, protocols)
    out = []
    names = {b.name for b in model.bones}
    if "fibula" in names and "fibula" in states:
        if any(s != "fixed" for s in states["fibula"]):
            out.append(Boundary(
                key="boundary:fix-fibula", family="boundary", label="proximal fibula potted (fibula fixed)",
                bones=["fibula"], params=[], struct={"state": "fix", "bone": "fibula", "dofs": list(DOF_NAMES)},
                explanation=("The experiment may have potted the proximal fibula with the tibia, so the fibula "
                             "cannot translate or rotate; the model lets it move, held only by the IOM and "
                             "syndesmotic ligaments. Fixing it changes how the talus is guided by the mortise.")))
        if states["fibula"][2] != "fixed":
            out.append(Boundary(
                key="boundary:fix-fibula-tz", family="boundary", label="fibula axial translation blocked",
                bones=["fibula"], params=[], struct={"state": "fix", "bone": "fibula", "dofs": ["tz"]},
                explanation=("A fixture or the proximal tibiofibular joint may stop the fibula from sliding "
                             "along its axis (dz), which removes the dorsiflexion-driven fibula descent.")))
    if "calcaneus" in states:
        cs = states["calcaneus"]
        for dof in ("tx", "ty", "tz"):
            i = DOF_NAMES.index(dof)
            if cs[i] == "prescribed":
                continue
            new = "free" if cs[i] == "fixed" else "fix"
            out.append(Boundary(
                key=f"boundary:{new}-calcaneus-{dof}", family="boundary",
                label=f"calcaneus {dof} {'freed' if new == 'free' else 'fixed'} by the jig",
                bones=["calcaneus"], params=[], struct={"state": new, "bone": "calcaneus", "dofs": [dof]},
                explanation=(f"The calcaneus jig may have {'allowed' if new == 'free' else 'blocked'} "
                             f"translation {dof} where the model {'blocks' if new == 'free' else 'allows'} it; "
                             "the talus is then guided differently by the subtalar joint.")))
    return out


def _first_states(model: Model, protocols: list[str]) -> dict[str, tuple]:
    for p in model.protocols:
        if p.name in protocols and p.phases:
            return dict(p.phases[-1].dofs)
    return {}


# ---- (3) axial load magnitude and load path ------------------------------------------------------
class PreloadScale(Candidate):
    def apply(self, model, x):
        f = float(x[0])
        bone = self.struct["bone"]
        return _map_loads(model, lambda l: l.model_copy(update={"force": l.force * f}) if l.bone == bone else l)

    def spec_text(self, text, x):
        return spec_edit.scale_load_forces(text, self.struct["bone"], float(x[0]))

    def describe(self, x):
        f = float(np.atleast_1d(x)[0])
        return {"scale": f, "force_N": f * self.struct["force"]}


class AddedLoad(Candidate):
    """A constant force on a bone, from the first phase on (fibula share, Achilles tendon)."""

    def _load(self, force: float) -> str:
        s = self.struct
        d = s["direction"]
        at = ""
        if s.get("at") is not None:
            p = s["at"]
            at = f" at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) mm"
        return f"load {s['bone']} {force:.2f} N direction ({d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}){at}"

    def apply(self, model, x):
        f = float(x[0])
        if f <= 0:
            return model
        s = self.struct
        d = np.asarray(s["direction"], float)
        extra = f * d / np.linalg.norm(d)
        bone = s["bone"]
        if any(l.bone == bone for p in model.protocols for ph in p.phases for l in ph.loads):
            # one load per bone in the language: add the force to the existing one (as the text does)
            def summed(l):
                if l.bone != bone:
                    return l
                total = l.force * np.asarray(l.direction, float) + extra
                mag = float(np.linalg.norm(total))
                return l.model_copy(update={"force": mag, "direction": tuple(float(v) for v in total / mag)})
            return _map_loads(model, summed)
        load = Load(bone=bone, force=f, direction=tuple(extra / f), point=None)
        return _map_phases(model, lambda ph: ph.model_copy(update={"loads": list(ph.loads) + [load]}))

    def spec_text(self, text, x):
        s = self.struct
        f = float(x[0])
        if s.get("at") is not None:
            p = s["at"]
            note = (f"+ {f:.1f} N {self.label} applied at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm (mesh); the sum "
                    f"is exact while the {s['bone']}'s rotations are prescribed or fixed")
        else:
            note = f"+ {f:.1f} N {self.label}"
        new, n = spec_edit.add_force_to_loads(text, s["bone"], f, s["direction"], "", note)
        if n:
            return new
        return spec_edit.insert_in_first_phase(text, [self._load(f)])


def _map_phases(model: Model, fn) -> Model:
    return model.model_copy(update={"protocols": [
        p.model_copy(update={"phases": [fn(ph) for ph in p.phases]}) for p in model.protocols]})


def _map_loads(model: Model, fn) -> Model:
    return _map_phases(model, lambda ph: ph.model_copy(update={"loads": [fn(l) for l in ph.loads]}))


def load_candidates(model: Model, protocols: list[str]) -> list[Candidate]:
    out = []
    loads = {}
    for p in model.protocols:
        if p.name in protocols:
            for ph in p.phases:
                for l in ph.loads:
                    loads.setdefault(l.bone, l)
    for bone, l in loads.items():
        out.append(PreloadScale(
            key=f"load:scale-{bone}", family="load", label=f"axial load on the {bone} of a different magnitude",
            bones=[bone], params=[Param("scale", "x", 0.2, 12.0, 1.0, 1.3, 0.3)],
            struct={"bone": bone, "force": l.force},
            explanation=(f"The experiment's axial load on the {bone} ({l.force:.0f} N in the model) may have "
                         "been different (the thesis's Wei/Button tests used 1500 N); a larger compressive "
                         "load seats the joints deeper and stiffens the subtalar and talocrural joints.")))
    names = {b.name for b in model.bones}
    if "fibula" in names:
        out.append(AddedLoad(
            key="load:fibula-share", family="load", label="part of the axial load carried by the fibula",
            bones=["fibula"], params=[Param("force", "N", 0.0, 600.0, 0.0, 20.0, 20.0)],
            struct={"bone": "fibula", "direction": (0.0, 0.0, 1.0)},
            explanation=("When the axial load is applied from the tibia-and-fibula side, the fibula carries "
                         "a share of it (6-16 % in cadaver studies) and is pushed distally onto the talus, "
                         "closing the lateral gutter; the model loads only the calcaneus.")))
    return out


def tendon_candidates(model: Model) -> list[Candidate]:
    from anklelang.diagnose.geometry import achilles_insertion

    names = {b.name for b in model.bones}
    if "calcaneus" not in names:
        return []
    mesh_pt, world_pt = achilles_insertion(model)
    out = []
    for i, (tilt, name) in enumerate(((0.0, "along the tibia axis"), (15.0, "tilted 15° posteriorly"))):
        d = _achilles_direction(model, tilt)
        out.append(AddedLoad(
            key=f"tendon:achilles-{i + 1}", family="tendon", label=f"Achilles tendon load ({name})",
            bones=["calcaneus"], params=[Param("force", "N", 0.0, 800.0, 0.0, 20.0, 20.0)],
            struct={"bone": "calcaneus", "direction": tuple(d), "at": tuple(mesh_pt), "at_world": tuple(world_pt)},
            explanation=("Triceps surae tension (passive or from the fixture) pulls the posterior calcaneal "
                         "tuberosity proximally along the Achilles tendon; the model has no tendon load. The "
                         "force has a fixed direction and application point; its magnitude is unknown.")))
    return out


def _achilles_direction(model: Model, tilt_deg: float) -> np.ndarray:
    """Proximal (-Z of the tibia frame), tilted toward posterior by tilt_deg."""
    from anklelang.diagnose.geometry import posterior_world

    post = posterior_world(model)
    t = math.radians(tilt_deg)
    d = math.cos(t) * np.array([0.0, 0.0, -1.0]) + math.sin(t) * post
    return d / np.linalg.norm(d)


# ---- (4) cartilage / joint stiffness ---------------------------------------------------------------
class MaterialScale(Candidate):
    """Parameter: log10 of the factor on the material's stress curve."""

    def apply(self, model, x):
        s = 10.0 ** float(x[0])
        name = self.struct["material"]
        return model.model_copy(update={"materials": [
            m.model_copy(update={"stress": [v * s for v in m.stress]}) if m.name == name else m
            for m in model.materials]})

    def spec_text(self, text, x):
        return spec_edit.scale_material(text, self.struct["material"], 10.0 ** float(x[0]))

    def describe(self, x):
        return {"log10_scale": float(np.atleast_1d(x)[0]), "scale": 10.0 ** float(np.atleast_1d(x)[0])}


def cartilage_candidates(model: Model) -> list[Candidate]:
    used = {c.material for c in model.cartilage}
    return [MaterialScale(
        key=f"cartilage:scale-{m}", family="cartilage", label=f"stiffer or softer cartilage ({m})",
        bones=sorted({c.bone for c in model.cartilage if c.material == m}),
        params=[Param("log10_scale", "log10", -1.0, 1.0, 0.0, 0.15, 0.1)], struct={"material": m},
        explanation=("The specimens' cartilage may be stiffer or softer than the Mow & Mansour curve (age, "
                     "hydration, loading rate); the stress-strain curve is scaled by one factor, which changes "
                     "joint seating depth and the stiffness of every articulation."))
        for m in sorted(used)]


# ---- (7) misregistered marker frame ------------------------------------------------------------------
class MarkerOffset(Candidate):
    def observed(self, bone):
        return bone == self.struct["bone"]

    def observe(self, bone, kin, x):
        if bone != self.struct["bone"]:
            return kin
        return markers.as_recorded(kin, x[:3], x[3:6])

    def spec_text(self, text, x):
        r, t = x[:3], x[3:6]
        line = (f"marker_offset {self.struct['bone']} rotation ({r[0]:.2f}, {r[1]:.2f}, {r[2]:.2f}) deg "
                f"translation ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) mm")
        if self.struct.get("dataset"):
            return spec_edit.add_to_block(text, "data", self.struct["dataset"], [line])
        block = (f"data recordings_frames {{\n  file \"{self.struct['data_file']}\"\n  {line}\n}}")
        return spec_edit.append_blocks(text, block, self.label)


def marker_candidates(bones: list[str], dataset: str | None, data_file: str = "") -> list[Candidate]:
    out = []
    for b in bones:
        params = [Param(f"rot_{a}", "deg", -20.0, 20.0, 0.0, 0.0, 2.0) for a in "xyz"]
        params += [Param(f"trans_{a}", "mm", -15.0, 15.0, 0.0, 0.0, 2.0) for a in "xyz"]
        out.append(MarkerOffset(
            key=f"marker:{b}", family="marker", label=f"misregistered {b} marker frame", bones=[b],
            params=params, struct={"bone": b, "dataset": dataset, "data_file": data_file},
            changes_physics=False,
            explanation=(f"The {b}'s anatomical frame is registered to its marker cube once; a registration "
                         "error (a constant rotation of the axes and an offset of the origin) mixes yaw into "
                         "pitch and roll and adds a lever-arm term to the displacements. The physics is "
                         "unchanged; only what the recordings measure differs.")))
    return out


# ---- (5) rate effects ------------------------------------------------------------------------------------
def rate_status(model: Model, protocols: list[str]) -> tuple[bool, str]:
    """(testable, reason): rate effects are identifiable only from recordings at several rates."""
    rates = set()
    for p in model.protocols:
        if p.name in protocols:
            for ph in p.phases:
                if ph.rotation is not None:
                    rates.add(round(math.degrees(ph.rotation.rate), 6))
    if len(rates) <= 1:
        r = next(iter(rates)) if rates else None
        return False, ("untestable: every recorded case was loaded at the same rate"
                       + (f" ({r:g} deg/s)" if r is not None else "")
                       + ", so a rate-dependent (viscoelastic) stiffness is indistinguishable from a "
                         "rate-independent one; recordings at a second rate are needed.")
    return True, f"recordings at {len(rates)} rates: " + ", ".join(f"{r:g} deg/s" for r in sorted(rates))


class RateStiffening(Candidate):
    """Rate-dependent (viscoelastic) fiber stiffness, written as a `rate_dependence ligaments` block.

    Every fiber (ligaments and IOM) of a protocol loaded at `rate` (its last rotate phase) is
    stiffer by max(0.05, 1 + c ln(rate / reference_rate)); the reference rate is the slowest
    recorded one, so the cases at that rate keep the spec's stiffness.  The search model is the
    compiled model with that `RateDependence`, the same IR `anklec run` builds from the spec text,
    so the written spec simulates exactly what was fitted.
    """

    def _reference_text(self) -> str:
        return f"{math.degrees(self.struct['ref']):.12g}"

    def rate_dependence(self, x) -> RateDependence:
        from anklelang import units as U

        # the reference rate as the compiler reads it back from the spec text (exact equality)
        ref = float(self._reference_text()) * U.parse_unit("deg/s").factor
        return RateDependence(reference_rate=ref, stiffening=float(np.atleast_1d(x)[0]),
                              source=f"anklec diagnose: {self.label}")

    def apply(self, model: Model, x) -> Model:
        return model.model_copy(update={"rate_dependence": self.rate_dependence(x)})

    def apply_for(self, model: Model, protocol: str, x) -> Model:
        """The model `protocol` runs with (the drivers apply that protocol's factor)."""
        return self.apply(model, x)

    def spec_text(self, text, x):
        c = repr(float(np.atleast_1d(x)[0]))  # shortest text that reads back as the same float
        lines = [f"reference_rate {self._reference_text()} deg/s", f"stiffening {c}"]
        existing = self.struct.get("existing")
        if existing:  # the spec already has one: change it, do not add a second block
            return spec_edit.append_blocks(
                text, f"override rate_dependence {existing} {{\n  " + "\n  ".join(lines) + "\n}", self.label)
        return spec_edit.append_blocks(
            text, "rate_dependence ligaments {\n  " + "\n  ".join(lines)
            + f"\n  source \"anklec diagnose: {self.label}\"\n}}", self.label)

    def describe(self, x):
        c = float(np.atleast_1d(x)[0])
        out = {"c": c}
        for p, rate in sorted(self.struct["rates"].items()):
            out[f"factor_{p}"] = RateDependence(reference_rate=self.struct["ref"], stiffening=c).factor(rate)
        return out


def rate_candidates(model: Model, protocols: list[str]) -> list[Candidate]:
    testable, _ = rate_status(model, protocols)
    if not testable:
        return []
    rates = {}
    for p in model.protocols:
        if p.name in protocols:
            rates[p.name] = model.protocol_rate(p.name)
    ref = min(r for r in rates.values() if r)
    existing = model.rate_dependence.name if model.rate_dependence is not None else None
    return [RateStiffening(
        key="rate:stiffening", family="rate", label="rate-dependent ligament stiffness", bones=[],
        params=[Param("c", "1", -0.5, 2.0, 0.0, 0.1, 0.1)], struct={"rates": rates, "ref": ref, "existing": existing},
        explanation=("Ligaments are viscoelastic: loaded faster they are stiffer. With recordings at several "
                     "rates, a stiffness factor that grows with the logarithm of the rate tests it: every "
                     "ligament and IOM fiber of a case loaded at rate r is stiffer by 1 + c ln(r / r_slowest)."))]


def library(model: Model, protocols: list[str], recorded_bones: list[str], dataset: str | None,
            sites_per_pair: int = 2, data_file: str = "") -> list[Candidate]:
    """Every candidate for this model and these recordings."""
    return (restraint_candidates(model, sites_per_pair) + boundary_candidates(model, protocols)
            + load_candidates(model, protocols) + tendon_candidates(model) + cartilage_candidates(model)
            + rate_candidates(model, protocols) + marker_candidates(recorded_bones, dataset, data_file))

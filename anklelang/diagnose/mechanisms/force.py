"""A force the model left out, fitted as a vector: its magnitude *and* direction.

One candidate per bone, whatever the force is called.  On the calcaneus,
whose rotations every shipped protocol prescribes or fixes, a larger axial
load, an Achilles tendon pull and a shear from the jig change the model in
the same way (only the force vector matters, not where it acts), so they are
one candidate; the fitted direction says which reading is more plausible and
the report lists the others as indistinguishable.  On the fibula it stands
for a share of the axial load when the load is applied from the tibia+fibula
side.  Bounds are rig limits (cadaver rigs apply 1.5 kN and more).
"""
from __future__ import annotations

import math

import numpy as np

from anklelang.diagnose import spec_edit, spec_text as S
from anklelang.diagnose.mechanisms.base import Candidate, Param, map_loads, map_phases
from anklelang.model import Load, Model

FORCE_MAX = 2500.0  # N per component
RIG_LIMIT = "cadaver rigs apply up to about 1.5-2.5 kN"
AXIS_TOLERANCE_DEG = 10.0  # an added force within this of the existing load's line is "the same load, larger"


def _existing(model: Model, bone: str, protocols: list[str]) -> Load | None:
    for p in model.protocols:
        if p.name in protocols:
            for ph in p.phases:
                for l in ph.loads:
                    if l.bone == bone:
                        return l
    return None


class AddedForce(Candidate):
    """A constant force vector (world frame, N) on a bone, added to its load from the first phase on."""

    def vector_groups(self):
        return ((0, 1, 2),)

    def _vector(self, x) -> np.ndarray:
        return np.asarray(x[:3], float)

    def apply(self, model, x):
        extra = self._vector(x)
        f = float(np.linalg.norm(extra))
        if f <= 1e-9:
            return model
        bone = self.struct["bone"]
        if any(l.bone == bone for p in model.protocols for ph in p.phases for l in ph.loads):
            # one load per bone in the language: add the force to the existing one (as the text does)
            def summed(l):
                if l.bone != bone:
                    return l
                total = l.force * np.asarray(l.direction, float) + extra
                mag = float(np.linalg.norm(total))
                return l.model_copy(update={"force": mag, "direction": tuple(float(v) for v in total / mag)})
            return map_loads(model, summed)
        load = Load(bone=bone, force=f, direction=tuple(float(v) for v in extra / f), point=None)
        return map_phases(model, lambda ph: ph.model_copy(update={"loads": list(ph.loads) + [load]}))

    def spec_text(self, text, x):
        extra = self._vector(x)
        f = float(np.linalg.norm(extra))
        if f <= 1e-9:
            return text
        d = extra / f
        bone = self.struct["bone"]
        new, n = spec_edit.add_force_to_loads(text, bone, f, d, "", f"+ {f:.1f} N ({self.interpret(x)})")
        if n:
            return new
        line = S.text(S.attr("load", bone, S.number(f), "N", "direction", tuple(S.number(v, 5) for v in d)))
        return spec_edit.insert_in_first_phase(text, [line])

    def describe(self, x):
        v = self._vector(x)
        out = {"fx": float(v[0]), "fy": float(v[1]), "fz": float(v[2]), "force_N": float(np.linalg.norm(v))}
        base = self.struct.get("load")
        if base is not None:
            total = base[0] * np.asarray(base[1], float) + v
            out["total_N"] = float(np.linalg.norm(total))
            out["total_tilt_deg"] = _angle(total, base[1])
        out["tilt_deg"] = _angle(v, self.struct["axis"])
        return out

    def interpret(self, x):
        v = self._vector(x)
        f = float(np.linalg.norm(v))
        if f < 1.0:
            return "no force"
        base = self.struct.get("load")
        axis = np.asarray(self.struct["axis"], float)
        tilt = _angle(v, axis)
        if base is not None:
            total = base[0] * np.asarray(base[1], float) + v
            if _angle(total, base[1]) <= AXIS_TOLERANCE_DEG:
                return (f"the axial load is {np.linalg.norm(total):.0f} N, not {base[0]:.0f} N "
                        f"(within {_angle(total, base[1]):.0f}° of the load axis)")
        post = np.asarray(self.struct["posterior"], float)
        lateral = np.cross(axis, post)
        side = ("sideways" if abs(v @ post) < abs(v @ lateral) else
                "posteriorly" if v @ post > 0 else "anteriorly")
        reading = " (as an Achilles tendon would pull)" if self.struct["bone"] == "calcaneus" and \
            side == "posteriorly" and tilt < 60 else ""
        return f"a {f:.0f} N force tilted {tilt:.0f}° from the load axis, {side}{reading}"


def _angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9:
        return 0.0
    return math.degrees(math.acos(float(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def force_candidates(model: Model, protocols: list[str]) -> list[Candidate]:
    from anklelang.diagnose.geometry import posterior_world

    names = {b.name for b in model.bones}
    post = tuple(float(v) for v in posterior_world(model))
    params = [Param(f"f{a}", "N", -FORCE_MAX, FORCE_MAX, 0.0, 20.0 if a != "z" else -20.0, 20.0, limit=RIG_LIMIT)
              for a in "xyz"]
    out = []
    if "calcaneus" in names:
        l = _existing(model, "calcaneus", protocols)
        load = (l.force, tuple(l.direction)) if l is not None else None
        axis = tuple(l.direction) if l is not None else (0.0, 0.0, -1.0)
        out.append(AddedForce(
            key="force:calcaneus", family="force", label="a force on the calcaneus the model lacks",
            bones=["calcaneus"], params=params,
            struct={"bone": "calcaneus", "load": load, "axis": axis, "posterior": post},
            equivalents=["an axial load of another magnitude (foot plate)", "Achilles tendon tension",
                         "a shear force from the calcaneus jig"],
            separated_by=("the calcaneus's rotations are prescribed, so only the force vector matters, not "
                          "where it acts: the rig's load-cell reading, the Achilles tension, or cases with the "
                          "calcaneus free to rotate would separate these readings"),
            explanation=("The experiment may have loaded the calcaneus differently from the model: a larger "
                         "(or tilted) axial load seats the joints deeper, an Achilles tendon pulls the "
                         "posterior tuberosity proximally and posteriorly. Fitted: the three components of "
                         "the missing force (tibia frame), so its magnitude and direction.")))
    if "fibula" in names:
        l = _existing(model, "fibula", protocols)
        out.append(AddedForce(
            key="force:fibula", family="force", label="part of the axial load carried by the fibula",
            bones=["fibula"], params=[Param(p.name, p.unit, p.lower, p.upper, 0.0, -p.screen if p.name == "fz"
                                            else p.screen, p.step, limit=p.limit) for p in params],
            struct={"bone": "fibula", "load": (l.force, tuple(l.direction)) if l is not None else None,
                    "axis": (0.0, 0.0, 1.0), "posterior": post},
            equivalents=["an axial load shared by the fibula (load applied from the tibia+fibula side)",
                         "a fixture pushing the fibula"],
            separated_by="a load cell on the fibula, or the fibula's axial displacement measured",
            explanation=("When the axial load is applied from the tibia-and-fibula side, the fibula carries a "
                         "share of it (6-16 % in cadaver studies) and is pushed distally onto the talus, "
                         "closing the lateral gutter; the model loads only the calcaneus. Fitted: the force "
                         "vector on the fibula.")))
    for bone, readings, why in OTHER_BONES:
        if bone not in names:
            continue
        l = _existing(model, bone, protocols)
        out.append(AddedForce(
            key=f"force:{bone}", family="force", label=f"a force on the {bone} the model lacks", bones=[bone],
            params=params, struct={"bone": bone, "load": (l.force, tuple(l.direction)) if l is not None else None,
                                   "axis": (0.0, 0.0, -1.0), "posterior": post},
            equivalents=readings,
            separated_by=f"a load cell in the line of {readings[0].split(' (')[0]}, or the {bone}'s rotations "
                         "measured (a force at another point of the bone also turns it)",
            explanation=why + " Fitted: the force vector (its magnitude and direction)."))
    return out


OTHER_BONES = (  # bone, the physical readings of a force on it, why the model may lack it
    ("navicular", ["a tibialis posterior tendon pull (its main insertion is the navicular tuberosity)",
                   "a forefoot fixture pushing the navicular"],
     "A tendon loaded in the experiment (tibialis posterior inserts on the navicular tuberosity and pulls "
     "it proximally and medially) or a fixture on the forefoot pushes the navicular; the model leaves it "
     "free of external load, held only by its ligaments and the talonavicular joint."),
)

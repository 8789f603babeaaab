"""An existing construct with another value: a ligament group stiffer or looser, contact friction changed.

The recalibration re-fits the toe regions (slack) of the thesis's ankle ligaments
within their bounds; it cannot make a ligament group stiffer, and it never
touches the friction of the joints.  These candidates change one value of what
the spec already has, so what they write is an `override` of it:

* a ligament group's fiber stiffness scaled by one factor (log10, 0.1-10 x: from a
  specimen's looser ligaments to tape or scar tissue);
* the Coulomb coefficient of every contact, set to one fitted value (0-0.6:
  from frictionless to dry cartilage);
* the Coulomb coefficient of ONE joint's contact (one candidate per contact): one joint's cartilage
  degraded or dried while the others are not (measured: the subtalar joint at 0.3, the others at the
  spec's 0.05, was missed with the all-joints candidate alone, no_evidence at fitted RMS 2.87).
"""
from __future__ import annotations

import numpy as np

from anklelang.diagnose import spec_edit, spec_text as S
from anklelang.diagnose.mechanisms.base import Candidate, Param
from anklelang.model import Model

FRICTION_MAX = 0.6  # dry, degraded cartilage; healthy synovial joints are below 0.05


class GroupStiffness(Candidate):
    """Parameter: log10 of the factor on the fiber stiffness of every ligament of one group."""

    def _values(self, x) -> dict[str, float]:
        s = 10.0 ** float(np.atleast_1d(x)[0])
        return {f"ligament.{n}.stiffness": k * s for n, k in self.struct["stiffness"].items()}

    def apply(self, model, x):
        return model.with_params(self._values(x))

    def spec_text(self, text, x):
        lines = [S.text(S.block("override", "ligament", [S.attr("stiffness", S.number(v), "N/mm")], (n,)))
                 for n, v in ((p.split(".")[1], v) for p, v in self._values(x).items())]
        return spec_edit.append_blocks(text, "\n".join(lines), self.label)

    def describe(self, x):
        v = float(np.atleast_1d(x)[0])
        return {"log10_scale": v, "scale": 10.0 ** v}

    def refinement(self):
        return refine_group(self)

    def interpret(self, x):
        s = 10.0 ** float(np.atleast_1d(x)[0])
        return (f"the {self.struct['group']} ligaments are {s:.3g} x as stiff as specified "
                f"({', '.join(self.struct['stiffness'])})")


class EachLigamentStiffness(GroupStiffness):
    """The refinement of a named group (refine.py): one log10 factor per ligament of the group.

    One factor for the group is the library's nearest entry; a specimen's ligaments need not stiffen
    alike (measured on a concealed deltoid with CT x 4.5, ATaT x 3, the others x 1.5: the group factor
    3.0 fits the fitted cases and doubles the held-out misfit, 9.4 -> 16.0)."""

    def _values(self, x) -> dict[str, float]:
        x = np.atleast_1d(np.asarray(x, float))
        return {f"ligament.{n}.stiffness": k * 10.0 ** float(v)
                for (n, k), v in zip(self.struct["stiffness"].items(), x)}

    def describe(self, x):
        return {f"scale_{n}": 10.0 ** float(v) for n, v in zip(self.struct["stiffness"], np.atleast_1d(x))}

    def interpret(self, x):
        parts = ", ".join(f"{n} {10.0 ** float(v):.3g} x" for n, v in zip(self.struct["stiffness"], np.atleast_1d(x)))
        return f"the {self.struct['group']} ligaments stiffer or looser one by one: {parts} as specified"


def refine_group(cand: GroupStiffness):
    """The per-ligament refinement of a group-stiffness candidate, and its start from the group's fit x."""
    ligs = cand.struct["stiffness"]
    if len(ligs) < 2 or isinstance(cand, EachLigamentStiffness):
        return None
    p = cand.params[0]
    c = EachLigamentStiffness(
        key=f"{cand.key}:each", family=cand.family, label=f"{cand.struct['group']} ligaments, each its own stiffness",
        bones=cand.bones, params=[Param(f"log10_scale_{n}", "log10", p.lower, p.upper, 0.0, p.screen, p.step,
                                        limit=p.limit) for n in ligs],
        struct=cand.struct, explanation=cand.explanation + " Refined: one factor per ligament of the group.")
    return c, lambda x: np.full(len(ligs), float(np.atleast_1d(x)[0]))


class ContactFriction(Candidate):
    """Parameter: the Coulomb coefficient of every contact (one value)."""

    def _values(self, x) -> dict[str, float]:
        mu = max(0.0, float(np.atleast_1d(x)[0]))
        return {f"contact.{c}.friction": mu for c in self.struct["contacts"]}

    def apply(self, model, x):
        return model.with_params(self._values(x))

    def spec_text(self, text, x):
        lines = [S.text(S.block("override", "contact", [S.attr("friction", S.number(v))], (p.split(".")[1],)))
                 for p, v in self._values(x).items()]
        return spec_edit.append_blocks(text, "\n".join(lines), self.label)

    def interpret(self, x):
        mu = float(np.atleast_1d(x)[0])
        if self.struct.get("joint"):
            return (f"the {self.struct['joint']} joint's friction coefficient is {mu:.3g}, not "
                    f"{self.struct['current']:g} (the other joints as specified)")
        return f"every joint's friction coefficient is {mu:.3g}, not {self.struct['current']:g}"


def group_stiffness_candidates(model: Model) -> list[Candidate]:
    """One factor per ligament group, and one per ligament of a group of two or more (the others as specified)."""
    return _group_factors(model) + _one_ligament_factors(model)


def _one_ligament_factors(model: Model) -> list[Candidate]:
    """ONE ligament stiffer or looser, the rest of its group as specified (key stiffness:GROUP:LIGAMENT).

    The group's per-ligament refinement (refine.py) is fitted only once the group's one factor is significant,
    and one factor for a group cannot express one loose ligament: session 14's concealed ATaT at 0.3 x (the
    other deltoid ligaments as specified) fitted the deltoid factor 0.60 at chi-square 170.6 against the
    recalibrated model's 172.4, so nothing was refined and the diagnosis said no_evidence with the held-out
    case at RMS 4.18.  As the friction of one joint beside every joint's, each ligament is its own candidate."""
    sizes: dict[str, int] = {}
    for lig in model.ligaments:
        if lig.group and f"ligament.{lig.name}.stiffness" in model.parameters:
            sizes[lig.group] = sizes.get(lig.group, 0) + 1
    out = []
    for lig in model.ligaments:
        if not lig.group or sizes.get(lig.group, 0) < 2 or f"ligament.{lig.name}.stiffness" not in model.parameters:
            continue
        out.append(OneLigamentStiffness(
            key=f"stiffness:{lig.group}:{lig.name}", family="stiffness",
            label=f"{lig.name} stiffer or looser than specified (the other {lig.group} ligaments as specified)",
            bones=sorted({lig.fibers.origin_bone, lig.fibers.insertion_bone}),
            params=[Param("log10_scale", "log10", -1.0, 1.0, 0.0, 0.15, 0.1, limit="a factor of 10 either way")],
            struct={"group": lig.group, "stiffness": {lig.name: float(lig.stiffness)}, "ligament": lig.name},
            explanation=(f"One {lig.group} ligament, {lig.name}, may be stiffer or looser than the spec's value while "
                         "the others are not (a sprain or a tear of that ligament, scar tissue, its own literature "
                         "source). Re-fitting its slack (toe region) cannot change how stiff it is once taut; a factor "
                         "on its fiber stiffness can. Fitted: that factor.")))
    return out


class OneLigamentStiffness(GroupStiffness):
    """Parameter: log10 of the factor on one ligament's fiber stiffness (the rest of its group as specified)."""

    def refinement(self):
        return None

    def describe(self, x):
        v = float(np.atleast_1d(x)[0])
        return {"log10_scale": v, f"scale_{self.struct['ligament']}": 10.0 ** v}

    def interpret(self, x):
        s = 10.0 ** float(np.atleast_1d(x)[0])
        return (f"{self.struct['ligament']} is {s:.3g} x as stiff as specified (the other {self.struct['group']} "
                "ligaments as specified)")


def _group_factors(model: Model) -> list[Candidate]:
    groups: dict[str, dict[str, float]] = {}  # (refine.py fits each ligament of a named group)
    for lig in model.ligaments:
        if lig.group and f"ligament.{lig.name}.stiffness" in model.parameters:
            groups.setdefault(lig.group, {})[lig.name] = float(lig.stiffness)
    return [GroupStiffness(
        key=f"stiffness:{g}", family="stiffness", label=f"{g} ligaments stiffer or looser than specified",
        bones=sorted({b for lig in model.ligaments if lig.group == g
                      for b in (lig.fibers.origin_bone, lig.fibers.insertion_bone)}),
        params=[Param("log10_scale", "log10", -1.0, 1.0, 0.0, 0.15, 0.1, limit="a factor of 10 either way")],
        struct={"group": g, "stiffness": ligs},
        explanation=(f"The specimens' {g} ligaments ({', '.join(ligs)}) may be stiffer or looser than the "
                     "spec's values (age, a sprain, scar tissue, the literature source). Re-fitting their slack "
                     "(toe regions) cannot change how stiff they are once taut; one factor on the fiber "
                     "stiffness of the group can."))
        for g, ligs in sorted(groups.items())]


def friction_candidates(model: Model) -> list[Candidate]:
    """Every joint's coefficient at one value, and each joint's alone (the others as specified)."""
    names = [c.name for c in model.contacts if f"contact.{c.name}.friction" in model.parameters]
    if not names:
        return []
    current = float(np.mean([c.friction for c in model.contacts if c.name in names]))
    return _all_joints(model, names, current) + [_one_joint(c) for c in model.contacts if c.name in names]


def _one_joint(contact) -> Candidate:
    mu = float(contact.friction)
    return ContactFriction(
        key=f"friction:{contact.name}", family="friction",
        label=f"{contact.name} joint friction other than specified", bones=sorted({contact.bone_a, contact.bone_b}),
        params=[Param("mu", "-", 0.0, FRICTION_MAX, mu, mu + 0.1, 0.05, limit="dry, degraded cartilage")],
        struct={"contacts": [contact.name], "current": mu, "joint": contact.name},
        explanation=(f"The {contact.name} joint ({contact.bone_a}-{contact.bone_b}) may slide with more (or less) "
                     "friction than specified while the other joints do not: its cartilage degraded, dried or "
                     "damaged in the preparation. Friction holds the bones where the path put them, so it shows as "
                     f"motion that lags the input in the bones that joint couples. Fitted: its Coulomb coefficient."))


def _all_joints(model: Model, names: list[str], current: float) -> list[Candidate]:
    return [ContactFriction(
        key="friction:contacts", family="friction", label="joint friction other than specified",
        bones=sorted({b for c in model.contacts if c.name in names for b in (c.bone_a, c.bone_b)}),
        params=[Param("mu", "-", 0.0, FRICTION_MAX, current, current + 0.1, 0.05,
                      limit="dry, degraded cartilage")],
        struct={"contacts": names, "current": current},
        explanation=("The joints may slide with more (or less) friction than specified: degraded or dried "
                     "cartilage, a specimen thawed and tested for hours. Friction holds the bones where the "
                     "path put them, so it shows as hysteresis in the moment and as motion that lags the "
                     "input. Fitted: one Coulomb coefficient for every contact."))]

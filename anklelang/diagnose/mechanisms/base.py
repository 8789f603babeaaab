"""What every candidate mechanism is: bounded parameters plus three behaviours.

A candidate is one concrete physical hypothesis ("a band between talus and
calcaneus near the tarsal canal").  It can (a) change the compiled model for
given parameter values (used while searching, no recompilation), (b) change
what is *observed* (a marker frame, a reference pose: the physics is the
same), and (c) write itself as ordinary spec text (`diagnosed.ankle`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from anklelang.model import Model


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    lower: float
    upper: float
    off: float  # value at which the mechanism has no effect
    screen: float  # value around which the sensitivity signature is taken
    step: float  # finite-difference step of the screen
    screened: bool = True  # part of the quick signature
    limit: str = ""  # what the bound stands for ("rig loads reach 1.5 kN"), reported when it is hit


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
    # other physical readings of the same model change (merged: the data cannot tell them apart)
    equivalents: list[str] = field(default_factory=list)
    separated_by: str = ""  # the measurement that would tell the equivalents apart
    # candidates with the same site_group are one mechanism at other places (the regions of a bone pair's
    # restraint window): the refit of one starts from the best of them too (refit.start_all)
    site_group: str = ""

    # -- behaviour (overridden by families) --------------------------------------------
    def apply(self, model: Model, x: np.ndarray) -> Model:
        return model

    def view(self, x: np.ndarray) -> dict:
        """How this candidate changes what is recorded (not the physics): {"markers": {bone: (rot deg,
        trans mm)}} and/or {"zero": (pose, bones)}; {} for a physical mechanism (see readout.py)."""
        return {}

    def spec_text(self, text: str, x: np.ndarray) -> str:
        raise NotImplementedError

    def describe(self, x) -> dict[str, float]:
        """Reported (physical) values of the parameters."""
        return {p.name: float(v) for p, v in zip(self.params, np.atleast_1d(x))}

    def interpret(self, x) -> str:
        """One sentence on what the fitted values mean physically ('' when the label says it)."""
        return ""

    def vector_groups(self) -> tuple[tuple[int, ...], ...]:
        """Index tuples of parameters that are one physical vector (a force's components): the refit also
        restarts them turned in direction (directions.py), not only scaled."""
        return ()

    def toward(self, other: "Candidate", x: np.ndarray, t: float) -> np.ndarray | None:
        """x with its place moved the fraction t of the way to `other`'s place (a candidate of the same
        site_group), its other values kept; None for a candidate without place parameters.  Concealed
        effects sit between the library's places (a band midway between two regions of its window), so
        the refit also starts there (refit.start_all)."""
        return None

    def refinement(self):
        """(a finer candidate of the same physics, start(x) mapping this fit's x to its parameters), or
        None: once this candidate is named, the finer one is fitted too (refine.py)."""
        return None

    # -- helpers -----------------------------------------------------------------------
    @property
    def k(self) -> int:
        return len(self.params)

    def x_off(self) -> np.ndarray:
        return np.array([p.off for p in self.params], float)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.array([p.lower for p in self.params], float),
                np.array([p.upper for p in self.params], float))

    def on_bounds(self, x, rel: float = 1e-3) -> list[str]:
        """Sentences for every parameter that ended on its bound (never silently accepted)."""
        out = []
        for p, v in zip(self.params, np.atleast_1d(x)):
            tol = rel * (p.upper - p.lower)
            for b, side in ((p.lower, "lower"), (p.upper, "upper")):
                if abs(v - b) <= tol and b != p.off:
                    out.append(f"{p.name} = {v:.4g} {p.unit} is on its {side} bound ({b:g} {p.unit}"
                               + (f": {p.limit}" if p.limit else "") + "): the effect is larger than this "
                               "mechanism allows, or another mechanism is at work")
        return out


def map_phases(model: Model, fn) -> Model:
    return model.model_copy(update={"protocols": [
        p.model_copy(update={"phases": [fn(ph) for ph in p.phases]}) for p in model.protocols]})


def map_loads(model: Model, fn) -> Model:
    return map_phases(model, lambda ph: ph.model_copy(update={"loads": [fn(l) for l in ph.loads]}))


def last_phase_states(model: Model, protocols: list[str]) -> dict[str, tuple]:
    """Bone -> DOF states in the last phase of the first recorded protocol."""
    for p in model.protocols:
        if p.name in protocols and p.phases:
            return dict(p.phases[-1].dofs)
    return {}

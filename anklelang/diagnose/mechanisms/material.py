"""Cartilage stiffer or softer than the specified stress-strain curve (one factor)."""
from __future__ import annotations

import numpy as np

from anklelang.diagnose import spec_edit
from anklelang.diagnose.mechanisms.base import Candidate, Param
from anklelang.model import Model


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
        params=[Param("log10_scale", "log10", -1.0, 1.0, 0.0, 0.15, 0.1, limit="a factor of 10 either way")],
        struct={"material": m},
        explanation=("The specimens' cartilage may be stiffer or softer than the Mow & Mansour curve (age, "
                     "hydration, loading rate); the stress-strain curve is scaled by one factor, which changes "
                     "joint seating depth and the stiffness of every articulation."))
        for m in sorted(used)]

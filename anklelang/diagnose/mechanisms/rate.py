"""Rate-dependent (viscoelastic) ligament stiffness: testable only with recordings at several rates."""
from __future__ import annotations

import math

import numpy as np

from anklelang.diagnose import spec_edit, spec_text as S
from anklelang.diagnose.mechanisms.base import Candidate, Param
from anklelang.model import Model, RateDependence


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
        ref = S.number(math.degrees(self.struct["ref"]), 12)  # as _reference_text
        items = [S.attr("reference_rate", ref, "deg/s"), S.attr("stiffening", S.exact(np.atleast_1d(x)[0]))]
        existing = self.struct.get("existing")
        if existing:  # the spec already has one: change it, do not add a second block
            return spec_edit.append_blocks(text, S.text(S.block("override", "rate_dependence", items, (existing,))),
                                           self.label)
        items.append(S.attr("source", S.Quoted(f"anklec diagnose: {self.label}")))
        return spec_edit.append_blocks(text, S.text(S.block("rate_dependence", "ligaments", items)), self.label)

    def describe(self, x):
        stiffening = float(np.atleast_1d(x)[0])
        out = {"c": stiffening}  # reported as c, the symbol of the explanation's 1 + c ln(r / r_slowest)
        for p, rate in sorted(self.struct["rates"].items()):
            out[f"factor_{p}"] = RateDependence(reference_rate=self.struct["ref"], stiffening=stiffening).factor(rate)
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

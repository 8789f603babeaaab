"""Recordings as flat arrays, each value with the scale that normalises its residual.

The diagnosis compares simulated and recorded values point by point.  Every
recorded value carries its own uncertainty (an SD, or half the width of a
reported range), so residuals from degrees and millimetres become comparable
numbers of "recording uncertainties".
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Smallest uncertainty accepted (deg or mm); a zero SD would make one point dominate.
MIN_SCALE = {"deg": 0.1, "mm": 0.05, "N": 1.0, "Nm": 0.05}
ANGLE_QUANTITIES = ("yaw", "pitch", "roll")
TRANSLATION_QUANTITIES = ("dx", "dy", "dz")


@dataclass
class Observations:
    """One row per recorded value; `case` names the data case, `protocol` its protocol."""

    case: np.ndarray
    protocol: np.ndarray
    bone: np.ndarray
    quantity: np.ndarray
    input_deg: np.ndarray  # NaN = end of protocol
    value: np.ndarray
    scale: np.ndarray
    scale_kind: np.ndarray = field(default=None)  # "sd" | "range"

    def __post_init__(self):
        if self.scale_kind is None:
            self.scale_kind = np.array(["sd"] * len(self.value), dtype=object)

    def __len__(self) -> int:
        return len(self.value)

    @classmethod
    def from_rows(cls, rows, case_protocols: dict[str, str]) -> "Observations":
        """Rows are dicts with case, input_deg, bone, quantity, value and sd or lower/upper."""
        cols = {k: [] for k in ("case", "protocol", "bone", "quantity", "input_deg", "value",
                                "scale", "scale_kind")}
        for r in rows:
            case = str(r["case"])
            unit = unit_of(str(r["quantity"]))
            sd, lo, hi = r.get("sd"), r.get("lower"), r.get("upper")
            if sd is not None and np.isfinite(sd):
                scale, kind = float(sd), "sd"
            elif lo is not None and hi is not None and np.isfinite(lo) and np.isfinite(hi):
                scale, kind = abs(float(hi) - float(lo)) / 2.0, "range"
            else:
                scale, kind = MIN_SCALE.get(unit, 0.1) * 10, "assumed"
            x = r.get("input_deg")
            cols["case"].append(case)
            cols["protocol"].append(case_protocols.get(case, case))
            cols["bone"].append(str(r["bone"]))
            cols["quantity"].append(str(r["quantity"]))
            cols["input_deg"].append(np.nan if x is None else float(x))
            cols["value"].append(float(r["value"]))
            cols["scale"].append(max(scale, MIN_SCALE.get(unit, 0.1)))
            cols["scale_kind"].append(kind)
        return cls(**{k: np.array(v, dtype=(float if k in ("input_deg", "value", "scale") else object))
                      for k, v in cols.items()})

    @classmethod
    def from_records(cls, records, case_protocols: dict[str, str]) -> "Observations":
        """From `anklelang.data.Record`s: the SD if given, else half the range."""
        rows = []
        for r in records:
            half = (r.upper - r.lower) / 2.0
            rows.append({"case": r.case, "input_deg": r.input_angle_deg, "bone": r.bone,
                         "quantity": r.quantity, "value": r.value, "sd": r.sd,
                         "lower": r.lower if half > 0 else None, "upper": r.upper if half > 0 else None})
        return cls.from_rows(rows, case_protocols)

    def subset(self, mask) -> "Observations":
        mask = np.asarray(mask)
        return Observations(*(getattr(self, f)[mask] for f in
                              ("case", "protocol", "bone", "quantity", "input_deg", "value", "scale",
                               "scale_kind")))

    def cases(self) -> list[str]:
        return list(dict.fromkeys(self.case.tolist()))

    def protocols(self) -> list[str]:
        return list(dict.fromkeys(self.protocol.tolist()))

    def split(self, holdout: list[str]) -> tuple["Observations", "Observations"]:
        """(fitted, held-out) by case name."""
        held = np.isin(self.case, list(holdout))
        return self.subset(~held), self.subset(held)

    def channels(self) -> list[tuple[str, str]]:
        """Distinct (bone, quantity) pairs, in first-seen order."""
        return list(dict.fromkeys(zip(self.bone.tolist(), self.quantity.tolist())))

    def normalised(self, predicted: np.ndarray) -> np.ndarray:
        """(simulated - recorded) / recording uncertainty."""
        return (np.asarray(predicted, float) - self.value) / self.scale


def unit_of(quantity: str) -> str:
    if quantity in ANGLE_QUANTITIES:
        return "deg"
    if quantity in TRANSLATION_QUANTITIES:
        return "mm"
    if quantity == "moment":
        return "Nm"
    return "N"


def rms(values: np.ndarray) -> float:
    v = np.asarray(values, float)
    return float(np.sqrt(np.mean(v ** 2))) if v.size else float("nan")


def default_holdout(cases: list[str]) -> list[str]:
    """With three or more cases and no choice by the user, hold out the last one."""
    return [cases[-1]] if len(cases) >= 3 else []

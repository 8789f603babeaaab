"""The fit of model kinematics to recordings: targets, eq. [2] and the least-squares residual vector.

Opt_error (eq. [2]) for one loading case:
    RMS(angle_model - angle_exp) / mean|angle_exp| + RMS(d_model - d_exp) / mean|d_exp|
over the recorded angles (yaw/pitch/roll) and displacements (dx/dy/dz) of the case.
A recorded gross moment (quantity `moment`, Nm) adds a third term of the same form,
RMS(M_model - M_exp) / mean|M_exp| with M_model the peak |moment| (signed) of the case's last
rotation (anklelang.results.peak_moment), as thesis 3.3.3
compares peak moments: the thesis fitted kinematics only and checked the
moment afterwards (Table 11), but a calibration against a published moment needs it.
The residual vector used by the least-squares method (lm) is scaled so that, per case, its
sum of squares is (RMS_angle/mean|angle|)^2 + (RMS_d/mean|d|)^2: both methods
weigh the same errors the same way.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from anklelang.data import Record
from anklelang.studies.responses import ANGLES, DISPLACEMENTS


def record_key(protocol: str, r: Record) -> str:
    """The evaluator response a record is compared with (fits and evaluations alike).

    A recorded moment is compared with the peak |moment| of the case's last rotation (thesis 3.3.3 compares peak
    moments), every other quantity with its value at the record's input angle.
    """
    if r.quantity == "moment":
        return f"{protocol}/{r.bone}.moment"
    return f"{protocol}/{r.bone}.{r.quantity}@{r.input_angle_deg:g}"


@dataclass(frozen=True)
class Target:
    case: str
    protocol: str
    record: Record

    @property
    def key(self) -> str:
        """The evaluator response that is compared with this record."""
        return record_key(self.protocol, self.record)

    @property
    def is_angle(self) -> bool:
        return self.record.quantity in ANGLES

    @property
    def group(self) -> str:
        """Which term of eq. [2] the record belongs to: angle, displacement or moment."""
        q = self.record.quantity
        return "angle" if q in ANGLES else ("moment" if q == "moment" else "displacement")


def kinematic_targets(records: list[Record], cases: dict[str, str]) -> dict[str, list[Target]]:
    """Per case (-> protocol), the recorded angles and displacements to fit."""
    out: dict[str, list[Target]] = {}
    for case, proto in cases.items():
        sel = [Target(case, proto, r) for r in records
               if r.case == case and r.quantity in ANGLES + DISPLACEMENTS + ("moment",)]
        if not sel:
            raise ValueError(f"the recordings have no kinematics for case {case!r}")
        out[case] = sorted(sel, key=lambda t: (t.record.bone, t.record.quantity, t.record.input_angle_deg))
    return out


GROUPS = ("angle", "displacement", "moment")


def _scales(targets: list[Target]) -> dict[str, float]:
    """Mean |recorded value| of each term (1 where a term has no records or only zeros)."""
    out = {}
    for g in GROUPS:
        v = [abs(t.record.value) for t in targets if t.group == g]
        m = float(np.mean(v)) if v else 1.0
        out[g] = m if m > 0 else 1.0
    return out


def opt_error(targets: list[Target], responses: dict[str, float]) -> float:
    """Eq. [2] for one case (plus the moment term when a moment is recorded)."""
    sc = _scales(targets)
    val = 0.0
    for g in GROUPS:
        e = [responses[t.key] - t.record.value for t in targets if t.group == g]
        if e:
            val += float(np.sqrt(np.mean(np.square(e)))) / sc[g]
    return val


def residuals(targets: list[Target], responses: dict[str, float]) -> np.ndarray:
    """Scaled residuals of one case; sum of squares = squares of eq. [2]'s terms."""
    sc = _scales(targets)
    n = {g: sum(t.group == g for t in targets) or 1 for g in GROUPS}
    return np.array([(responses[t.key] - t.record.value) / (sc[t.group] * np.sqrt(n[t.group]))
                     for t in targets])

"""The fit of model kinematics to recordings: targets, eq. [2] and the least-squares residual vector.

Opt_error (eq. [2]) for one loading case:
    RMS(angle_model - angle_exp) / mean|angle_exp| + RMS(d_model - d_exp) / mean|d_exp|
over the recorded angles (yaw/pitch/roll) and displacements (dx/dy/dz) of the case.
The residual vector used by the least-squares method (lm) is scaled so that, per case, its
sum of squares is (RMS_angle/mean|angle|)^2 + (RMS_d/mean|d|)^2: both methods
weigh the same errors the same way.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from anklelang.data import Record
from anklelang.studies.responses import ANGLES, DISPLACEMENTS


@dataclass(frozen=True)
class Target:
    case: str
    protocol: str
    record: Record

    @property
    def key(self) -> str:
        """The evaluator response that is compared with this record."""
        r = self.record
        return f"{self.protocol}/{r.bone}.{r.quantity}@{r.input_angle_deg:g}"

    @property
    def is_angle(self) -> bool:
        return self.record.quantity in ANGLES


def kinematic_targets(records: list[Record], cases: dict[str, str]) -> dict[str, list[Target]]:
    """Per case (-> protocol), the recorded angles and displacements to fit."""
    out: dict[str, list[Target]] = {}
    for case, proto in cases.items():
        sel = [Target(case, proto, r) for r in records
               if r.case == case and r.quantity in ANGLES + DISPLACEMENTS]
        if not sel:
            raise ValueError(f"the recordings have no kinematics for case {case!r}")
        out[case] = sorted(sel, key=lambda t: (t.record.bone, t.record.quantity, t.record.input_angle_deg))
    return out


def _scales(targets: list[Target]) -> tuple[float, float]:
    a = [abs(t.record.value) for t in targets if t.is_angle]
    d = [abs(t.record.value) for t in targets if not t.is_angle]
    sa = float(np.mean(a)) if a else 1.0
    sd = float(np.mean(d)) if d else 1.0
    return (sa if sa > 0 else 1.0), (sd if sd > 0 else 1.0)


def opt_error(targets: list[Target], responses: dict[str, float]) -> float:
    """Eq. [2] for one case."""
    sa, sd = _scales(targets)
    ea = [responses[t.key] - t.record.value for t in targets if t.is_angle]
    ed = [responses[t.key] - t.record.value for t in targets if not t.is_angle]
    val = 0.0
    if ea:
        val += float(np.sqrt(np.mean(np.square(ea)))) / sa
    if ed:
        val += float(np.sqrt(np.mean(np.square(ed)))) / sd
    return val


def residuals(targets: list[Target], responses: dict[str, float]) -> np.ndarray:
    """Scaled residuals of one case; sum of squares = squares of eq. [2]'s two terms."""
    sa, sd = _scales(targets)
    na = sum(t.is_angle for t in targets) or 1
    nd = sum(not t.is_angle for t in targets) or 1
    return np.array([(responses[t.key] - t.record.value) / (sa * np.sqrt(na) if t.is_angle else sd * np.sqrt(nd))
                     for t in targets])

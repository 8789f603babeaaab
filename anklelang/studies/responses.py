"""Names of study responses: ``[PROTOCOL/]BONE.QUANTITY[@INPUT_DEG]``.

``talus.yaw`` is the talus yaw at the end of the study's only protocol;
``ER21/talus.dx@21`` the talus x-displacement of protocol ER21 at 21 deg of input;
``ER21/ATiF.force`` a ligament force; ``ER21/calcaneus.moment`` the gross moment.
"""
from __future__ import annotations

from dataclasses import dataclass

KINEMATIC = ("yaw", "pitch", "roll", "dx", "dy", "dz")
ANGLES = ("yaw", "pitch", "roll")
DISPLACEMENTS = ("dx", "dy", "dz")
OTHER = ("force", "elongation", "moment")
# the language's spellings (anklelang.resolve.RESPONSE_QUANTITIES) -> RunResult quantities;
# yaw-pitch-roll are intrinsic Z-Y'-X'' angles, so rz/ry/rx name yaw/pitch/roll
ALIASES = {"x": "dx", "y": "dy", "z": "dz", "tx": "dx", "ty": "dy", "tz": "dz",
           "rz": "yaw", "ry": "pitch", "rx": "roll"}


@dataclass(frozen=True)
class ResponseKey:
    protocol: str | None
    bone: str  # or ligament for force/elongation
    quantity: str
    input_deg: float | None = None

    @classmethod
    def parse(cls, text: str) -> "ResponseKey":
        body, at, deg = text.partition("@")
        proto, slash, rest = body.rpartition("/")
        name, dot, quantity = rest.rpartition(".")
        quantity = ALIASES.get(quantity, quantity)
        if not dot or not name or quantity not in KINEMATIC + OTHER:
            raise ValueError(f"response {text!r} must look like [PROTOCOL/]BONE.QUANTITY[@DEG] with "
                             f"QUANTITY one of {', '.join(KINEMATIC + OTHER)}")
        try:
            angle = float(deg) if at else None
        except ValueError:
            raise ValueError(f"response {text!r}: {deg!r} is not an input angle in degrees") from None
        return cls(proto if slash else None, name, quantity, angle)

    def text(self) -> str:
        s = f"{self.bone}.{self.quantity}"
        if self.protocol:
            s = f"{self.protocol}/{s}"
        if self.input_deg is not None:
            s += f"@{self.input_deg:g}"
        return s

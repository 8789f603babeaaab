"""Fixed-width field formatting for LS-DYNA keyword cards (used as jinja2 filters).

LS-DYNA reads fixed columns: a number must fit its field or the card is
misread, so every value goes through one of these right-aligned formatters.
"""
from __future__ import annotations

import math


def integer(value: int, width: int = 10) -> str:
    """A right-aligned integer; raises if it does not fit (an ID-scheme bug)."""
    text = str(int(value))
    if len(text) > width:
        raise ValueError(f"integer {value} does not fit a {width}-column field")
    return text.rjust(width)


def real(value: float, width: int = 10) -> str:
    """The most precise representation of `value` that fits `width` columns.

    One column is left blank so adjacent fields stay readable by eye.
    """
    x = float(value)
    room = width - 1
    if not math.isfinite(x):
        raise ValueError(f"non-finite value {value!r} in a deck field")
    if x == 0.0:
        return "0.0".rjust(width)
    if x == int(x) and abs(x) < 10 ** (room - 2):
        text = f"{x:.1f}"
        if len(text) <= room:
            return text.rjust(width)
    for digits in range(min(room, 15), 0, -1):
        for style in ("g", "e"):
            text = f"{x:.{digits}{style}}"
            if style == "g" and "e" not in text and "." not in text:
                text += "."
            text = text.replace("e+0", "e+").replace("e-0", "e-")
            if len(text) <= room:
                return text.rjust(width)
    raise ValueError(f"value {value!r} does not fit a {width}-column field")


def text(value: str, width: int = 80) -> str:
    """A left-aligned ASCII title, cut to `width` columns."""
    ascii_text = str(value).encode("ascii", "replace").decode("ascii").replace("\t", " ")
    return ascii_text[:width].ljust(width).rstrip()

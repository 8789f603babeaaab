"""Experimental recordings as tidy CSV rows (one measured value per row).

Columns: case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit
  case             the loading case (e.g. ER, IR, EV, DF, EV+ER), mapped to a protocol by a `data` block
  input_angle_deg  the input (calcaneus) rotation at which the value was measured
  bone             fibula | talus | navicular | calcaneus ... (for `moment`: the driven bone)
  quantity         yaw | pitch | roll (deg), dx | dy | dz (mm), moment (Nm), force (N)
  value            the specimen's value
  sd               standard deviation (may be empty)
  lower, upper     the experimental range (may be empty; then value -+ sd, or the value itself)
  unit             deg | mm | Nm | N (must match the quantity)
A malformed row is reported with the file and line, never as a traceback.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

COLUMNS = ("case", "input_angle_deg", "bone", "quantity", "value", "sd", "lower", "upper", "unit")
UNITS = {"yaw": "deg", "pitch": "deg", "roll": "deg", "dx": "mm", "dy": "mm", "dz": "mm",
         "moment": "Nm", "force": "N"}


class RecordingError(ValueError):
    """A malformed recordings file; the message names the file and line.

    `path`, `line` (0 = the whole file) and `detail` (the message without `path:line: `)
    let the compiler report it as a diagnostic at the CSV line.
    """

    def __init__(self, message: str, path=None, line: int = 0, detail: str = "", col: int = 1):
        super().__init__(message)
        self.path, self.line, self.detail, self.col = path, line, detail or message, col


def _err(path, lineno: int, detail: str, col: int = 1) -> RecordingError:
    return RecordingError(f"{path}:{lineno}:{col}: {detail}", path, lineno, detail, col)


def _field_columns(line: str) -> list[int]:
    """1-based column where each CSV field of `line` starts (a comma inside quotes is not a separator),
    so an error can point at the field, as a spreadsheet user sees it."""
    cols, quoted = [1], False
    for i, ch in enumerate(line):
        if ch == '"':
            quoted = not quoted
        elif ch == "," and not quoted:
            cols.append(i + 2)
    return cols


@dataclass(frozen=True)
class Record:
    case: str
    input_angle_deg: float
    bone: str
    quantity: str
    value: float
    sd: float | None
    lower: float
    upper: float
    unit: str
    line: int = 0
    columns: tuple = ()  # (column name, 1-based column of its field on `line`)

    def col(self, name: str) -> int:
        """Column of field `name` on the record's CSV line (1 if unknown)."""
        return dict(self.columns).get(name, 1)

    @property
    def response(self) -> str:
        return f"{self.bone}.{self.quantity}"

    def deviation(self, model_value: float) -> float:
        """Distance of a model value from the experimental range (0 inside it)."""
        if model_value < self.lower:
            return self.lower - model_value
        if model_value > self.upper:
            return model_value - self.upper
        return 0.0


def angle_reached(rotations_deg, x: float) -> bool:
    """Whether a protocol whose rotate phases turn by `rotations_deg` (in order) passes the input angle
    `x` (deg) the results are read at: each rotate phase's input runs from 0 to its angle, the other phases
    stay at 0 or at the angle reached (RunResult.value)."""
    return abs(x) < 1e-6 or any(min(0.0, a) - 1e-6 <= x <= max(0.0, a) + 1e-6 for a in rotations_deg)


def load_recordings(path: str | Path) -> list[Record]:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read recordings ({exc.strerror})", path) from None
    try:
        text = data.decode("utf-8-sig")  # -sig: spreadsheet programs write a byte-order mark
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1  # not a line to show: the file may be binary
        raise RecordingError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                             "is this the CSV file you meant?", path) from None
    header = None
    records: list[Record] = []
    first_line: dict[tuple, int] = {}
    for lineno, line in _skip_comments(io.StringIO(text, newline="")):
        try:
            row = next(csv.reader([line]))
        except csv.Error as exc:
            raise _err(path, lineno, f"malformed CSV line ({exc})") from None
        if header is None:
            header = [h.strip() for h in row]
            missing = [c for c in COLUMNS if c not in header and c != "sd"]
            if missing:
                raise _err(path, lineno, f"header lacks column(s) {', '.join(missing)}; "
                                         f"expected {','.join(COLUMNS)}")
            continue
        if len(row) != len(header):
            raise _err(path, lineno, f"{len(row)} fields, the header has {len(header)}")
        where = dict(zip(header, _field_columns(line)))
        r = _record(dict(zip(header, (c.strip() for c in row))), path, lineno, where)
        _refuse_repeat(first_line, r, path)
        records.append(r)
    if header is None:
        raise RecordingError(f"{path}: empty recordings file (expected a header {','.join(COLUMNS)})", path)
    return records


def _refuse_repeat(first_line: dict, r: Record, path) -> None:
    """One row per measured quantity: a second row of the same case, angle, bone and quantity would be
    fitted twice (its weight doubled) or, with another value, pull the fit to their mean unannounced."""
    key = (r.case, round(r.input_angle_deg, 6), r.bone, r.quantity)
    if key in first_line:
        raise _err(path, r.line, f"{r.bone} {r.quantity} of case {r.case} at {r.input_angle_deg:g} deg is also on "
                                 f"line {first_line[key]}: give one row per case, input angle, bone and quantity "
                                 "(several specimens: their mean in 'value' and their SD in 'sd')")
    first_line[key] = r.line


def _skip_comments(fh):
    for lineno, line in enumerate(fh, start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            yield lineno, line


def _number(d: dict, col: str, path, lineno, required: bool, where: dict) -> float | None:
    text = d.get(col, "")
    at = where.get(col, 1)
    if text == "":
        if required:
            raise _err(path, lineno, f"column {col!r} is empty", at)
        return None
    try:
        x = float(text)
    except ValueError:
        raise _err(path, lineno, f"column {col!r}: {text!r} is not a number", at) from None
    if not math.isfinite(x):
        raise _err(path, lineno, f"column {col!r}: {text!r} is not finite", at)
    return x


def _record(d: dict, path, lineno: int, where: dict) -> Record:
    for col in ("case", "bone", "quantity", "unit"):
        if not d.get(col):
            raise _err(path, lineno, f"column {col!r} is empty", where.get(col, 1))
    q = d["quantity"]
    if q not in UNITS:
        raise _err(path, lineno, f"unknown quantity {q!r} (expected one of {', '.join(UNITS)})", where["quantity"])
    if d["unit"] != UNITS[q]:
        raise _err(path, lineno, f"{q} is measured in {UNITS[q]}, not {d['unit']!r}", where["unit"])
    angle = _number(d, "input_angle_deg", path, lineno, True, where)
    value = _number(d, "value", path, lineno, True, where)
    sd = _number(d, "sd", path, lineno, False, where)
    lower = _number(d, "lower", path, lineno, False, where)
    upper = _number(d, "upper", path, lineno, False, where)
    if sd is not None and sd < 0:
        raise _err(path, lineno, f"sd {sd:g} is negative", where.get("sd", 1))
    if q == "force" and value < 0:
        raise _err(path, lineno, f"force {value:g} N is negative: a ligament's force is its tension (>= 0)",
                   where["value"])
    if lower is None:
        lower = value - (sd or 0.0)
    if upper is None:
        upper = value + (sd or 0.0)
    if lower > upper:
        raise _err(path, lineno, f"lower {lower:g} exceeds upper {upper:g}", where.get("lower", 1))
    return Record(d["case"], angle, d["bone"], q, value, sd, lower, upper, d["unit"], lineno,
                  tuple(where.items()))

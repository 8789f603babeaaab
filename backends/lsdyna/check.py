"""Check an LS-DYNA keyword deck: strict PyDyna parse, round trip, and reference checks.

PyDyna alone is lenient (unparsable cards are kept as raw text, unknown
keywords only reach an import summary, no cross-references are checked), so
this module parses strictly, fails on any summary entry or warning, and adds
the checks a solver would otherwise fail on at run time: IDs unique per ID
space, every referenced part/material/section/node/curve/set/vector present,
element type matching its part's section, motion and rigid loads on
*MAT_RIGID parts, positive shell thickness and solid volumes, plain 80-column
ASCII, and write -> re-read -> write giving identical text.
"""
from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from backends.fe.cartilage_mesh import hexa_volumes

MAX_COLUMNS = 80
OPTION_SUFFIXES = ("_ID", "_TITLE")
MAX_REPORTED = 20  # per keyword block and kind of problem
SPRING_MATERIALS = ("*MAT_SPRING_", "*MAT_DAMPER_", "*MAT_S0", "*MAT_S1")


@dataclass(frozen=True)
class Problem:
    keyword: str
    line: int
    message: str

    def render(self, path: str = "") -> str:
        where = f"{path}:{self.line}" if path else f"line {self.line}"
        return f"{where}: {self.keyword}: {self.message}"


@dataclass
class Block:
    keyword: str  # as written, e.g. *CONTACT_AUTOMATIC_SURFACE_TO_SURFACE_ID
    line: int  # 1-based line of the keyword
    data_lines: list[int] = field(default_factory=list)  # 1-based lines of its cards (no comments)

    def row_line(self, row: int, n_rows: int) -> int:
        """Line of table row `row` (one or more cards per row), else the keyword line."""
        if n_rows and len(self.data_lines) % n_rows == 0:
            per_row = len(self.data_lines) // n_rows
            return self.data_lines[row * per_row]
        return self.line

    @property
    def base(self) -> str:
        """The keyword without the _ID/_TITLE options."""
        name = self.keyword.split()[0]
        for suffix in OPTION_SUFFIXES:
            if name.endswith(suffix):
                return name[: -len(suffix)]
        return name


def parse_blocks(text: str) -> list[Block]:
    """Keyword blocks with their line numbers, in file order (*KEYWORD/*TITLE/*END excluded)."""
    out: list[Block] = []
    current = None
    for i, line in enumerate(text.splitlines(), start=1):
        if line.startswith("*"):
            name = line.strip().upper()
            current = None
            if name.split()[0] in ("*KEYWORD", "*TITLE", "*END"):
                if name.startswith("*END"):
                    break
                continue
            current = Block(name, i)
            out.append(current)
        elif current is not None and not line.startswith("$"):
            current.data_lines.append(i)
    return out


def check_deck(path) -> list[Problem]:
    """Every problem found in the deck at `path` (empty list = the deck passes)."""
    text = Path(path).read_bytes().decode("utf-8", errors="replace")
    problems = _text_problems(text)
    preamble = _before_keyword(text)
    if preamble:  # PyDyna refuses such a deck outright; nothing further can be checked
        return sorted(problems + preamble, key=lambda p: p.line)
    blocks = parse_blocks(text)
    try:
        deck, pairs, load_problems = _load(text, blocks)
    except Exception as exc:  # noqa: BLE001 - PyDyna raises plain exceptions on decks it cannot read
        return sorted(problems + [Problem("*KEYWORD", 1, f"PyDyna cannot read the deck: {exc}")],
                      key=lambda p: p.line)
    problems += load_problems
    if deck is not None:
        problems += _validate(deck)
        problems += _round_trip(deck)
        problems += ReferenceChecker(pairs).run()
    return sorted(problems, key=lambda p: p.line)


def _before_keyword(text: str) -> list[Problem]:
    """Only blank and comment ($) lines may precede *KEYWORD (PyDyna refuses the deck otherwise)."""
    for i, line in enumerate(text.splitlines(), start=1):
        if line.startswith("*KEYWORD"):
            return []
        if line.strip() and not line.startswith("$"):
            return [Problem("*KEYWORD", i, f"text before *KEYWORD ({line.strip()[:40]!r}): only comment "
                                           "lines ($) may precede it; is this an LS-DYNA keyword deck?")]
    return []  # no *KEYWORD line at all: _text_problems reports that


def _text_problems(text: str) -> list[Problem]:
    out = []
    lines = text.splitlines()
    suspicious = [i for i, line in enumerate(lines) if len(line) > MAX_COLUMNS]
    if "\t" in text or not text.isascii():
        suspicious += [i for i, line in enumerate(lines) if "\t" in line or not line.isascii()]
    for i in sorted(set(suspicious)):
        line = lines[i]
        keyword = next((l.split()[0] for l in reversed(lines[: i + 1]) if l.startswith("*") and l.split()),
                       "(header)")
        if "\t" in line:
            out.append(Problem(keyword, i + 1, "tab character (fixed-column fields need spaces)"))
        if not line.isascii():
            out.append(Problem(keyword, i + 1, "non-ASCII character"))
        if len(line) > MAX_COLUMNS:
            out.append(Problem(keyword, i + 1, f"line is {len(line)} columns (max {MAX_COLUMNS})"))
    if not any(line.startswith("*KEYWORD") for line in lines):
        out.append(Problem("*KEYWORD", 1, "deck has no *KEYWORD line"))
    return out


def _load(text: str, blocks: list[Block]):
    """Parse strictly; on failure name every keyword that does not parse, with its line.

    Returns (deck or None, [(block, keyword object)], problems).  Reference
    checks need the whole deck, so they only run when every keyword parsed.
    """
    from ansys.dyna.core import Deck
    from ansys.dyna.core.lib.import_handler import ImportContext

    problems = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        deck = Deck()
        context = ImportContext(strict=True)
        try:
            result = deck.loads(text, context=context)
        except Exception:  # PyDyna raises plain exceptions in strict mode; find them all below
            return None, [], _every_parse_failure(text, blocks)
    for entry in result.get_summary().splitlines():
        name = entry.replace("Failed to process:", "").strip()
        line = next((b.line for b in blocks if b.keyword == name.upper()), 1)
        problems.append(Problem(name, line, "keyword not understood by PyDyna (unknown or malformed)"))
    for message in list(result.warnings) + [str(w.message) for w in caught]:
        problems.append(Problem("*KEYWORD", 1, f"parser warning: {message}"))
    keywords = list(deck.all_keywords)
    if problems or len(keywords) != len(blocks) or any(isinstance(k, str) for k in keywords):
        if not problems:
            problems.append(Problem("*KEYWORD", 1, f"parsed {len(keywords)} keywords from {len(blocks)} blocks"))
        return None, [], problems
    return deck, list(zip(blocks, keywords)), problems


def _every_parse_failure(text: str, blocks: list[Block]) -> list[Problem]:
    """Lenient load (failures kept as raw text), then each failing block re-parsed strictly for its error."""
    from ansys.dyna.core import Deck
    from ansys.dyna.core.lib.import_handler import ImportContext

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        deck = Deck()
        deck.loads(text, context=ImportContext(strict=False))
    out = []
    lines = text.splitlines()
    for block, kw in zip(blocks, deck.all_keywords):
        if not isinstance(kw, str):
            continue
        end = next((b.line for b in blocks if b.line > block.line), len(lines) + 1)
        alone = "*KEYWORD\n" + "\n".join(lines[block.line - 1:end - 1]) + "\n*END\n"
        message = "keyword not understood by PyDyna"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                Deck().loads(alone, context=ImportContext(strict=True))
        except Exception as exc:
            message = f"card does not parse: {type(exc).__name__}: {exc}"
        out.append(Problem(block.keyword, block.line, message))
    return out or [Problem("*KEYWORD", 1, "strict parse failed")]


def _validate(deck) -> list[Problem]:
    result = deck.validate()
    return ([Problem("*KEYWORD", 1, f"PyDyna validate() error: {e}") for e in result.errors]
            + [Problem("*KEYWORD", 1, f"PyDyna validate() warning: {w}") for w in result.warnings])


def _round_trip(deck) -> list[Problem]:
    from ansys.dyna.core import Deck
    from ansys.dyna.core.lib.import_handler import ImportContext

    first = deck.write()
    again = Deck()
    try:
        again.loads(first, context=ImportContext(strict=True))
    except Exception as exc:
        return [Problem("*KEYWORD", 1, f"PyDyna's own output does not re-read: {exc}")]
    second = again.write()
    if first == second:
        return []
    a, b = first.splitlines(), second.splitlines()
    k = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
    return [Problem("*KEYWORD", 1, f"write -> re-read -> write differs at output line {k + 1}")]


class ReferenceChecker:
    """Cross-reference checks over (block, parsed keyword) pairs."""

    def __init__(self, pairs):
        self.pairs = pairs
        self.problems: list[Problem] = []
        self.nodes: dict[int, np.ndarray] = {}
        self.parts: dict[int, tuple[int, int, Block]] = {}  # pid -> secid, mid, block
        self.sections: dict[int, str] = {}  # secid -> SHELL | SOLID | DISCRETE
        self.materials: dict[int, str] = {}  # mid -> keyword
        self.curves: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.sets: dict[str, dict[int, Block]] = defaultdict(dict)
        self.vectors: set[int] = set()
        self.ids: dict[str, dict[int, int]] = defaultdict(dict)

    def run(self) -> list[Problem]:
        for block, kw in self.pairs:
            self._collect(block, kw)
        for block, kw in self.pairs:
            self._references(block, kw)
        return self.problems

    # -- pass 1: definitions ----------------------------------------------
    def _define(self, space: str, ident, block: Block, line: int | None = None) -> bool:
        ident = int(ident)
        if ident <= 0:
            self._bad(block, f"{space} ID {ident} must be positive", line)
            return False
        if ident in self.ids[space]:
            self._bad(block, f"duplicate {space} ID {ident} (first defined at line {self.ids[space][ident]})",
                      line)
            return False
        self.ids[space][ident] = line or block.line
        return True

    def _collect(self, block: Block, kw) -> None:
        base = block.base
        if base == "*NODE":
            df = kw.nodes
            for row, (nid, x, y, z) in enumerate(zip(df["nid"], df["x"], df["y"], df["z"])):
                if self._define("node", nid, block, block.row_line(row, len(df))):
                    self.nodes[int(nid)] = np.array([x, y, z], float)
        elif base in ("*PART", "*PART_INERTIA"):
            rows = (zip(kw.parts["pid"], kw.parts["secid"], kw.parts["mid"]) if base == "*PART"
                    else [(kw.pid, kw.secid, kw.mid)])
            for pid, secid, mid in rows:
                if self._define("part", pid, block):
                    self.parts[int(pid)] = (_int(secid), _int(mid), block)
        elif base.startswith("*SECTION_"):
            if self._define("section", kw.secid, block):
                self.sections[int(kw.secid)] = base.split("_", 1)[1]
            if base == "*SECTION_SHELL":
                for t in ("t1", "t2", "t3", "t4"):
                    if not (getattr(kw, t) or 0) > 0:
                        self._bad(block, f"shell thickness {t.upper()} = {getattr(kw, t)} must be positive")
        elif base.startswith("*MAT_"):
            if self._define("material", kw.mid, block):
                self.materials[int(kw.mid)] = base
        elif base == "*DEFINE_CURVE":
            if self._define("curve", kw.lcid, block):
                x = np.asarray(kw.curves["a1"], float)
                y = np.asarray(kw.curves["o1"], float)
                self.curves[int(kw.lcid)] = (x, y)
                if len(x) < 2 or np.any(np.diff(x) <= 0):
                    self._bad(block, f"curve {kw.lcid} needs >= 2 points with increasing abscissa")
        elif base == "*DEFINE_VECTOR":
            if self._define("vector", kw.vid, block):
                self.vectors.add(int(kw.vid))
        elif base.startswith("*SET_"):
            kind = base[len("*SET_"):].replace("_LIST", "")
            if self._define(f"{kind.lower()} set", kw.sid, block):
                self.sets[kind][int(kw.sid)] = block
        elif base.startswith("*ELEMENT_"):
            space = "element " + base[len("*ELEMENT_"):].lower()
            eids = kw.elements["eid"]
            for row, eid in enumerate(eids):
                self._define(space, eid, block, block.row_line(row, len(eids)))
        elif base.startswith("*CONTACT_") and kw.is_option_active("ID"):
            self._define("contact", kw.cid, block)
        elif base == "*BOUNDARY_PRESCRIBED_MOTION_RIGID" and kw.is_option_active("ID"):
            self._define("prescribed motion", kw.id, block)

    # -- pass 2: references -------------------------------------------------
    def _references(self, block: Block, kw) -> None:
        base = block.base
        if base in ("*PART", "*PART_INERTIA"):
            rows = kw.parts["pid"] if base == "*PART" else [kw.pid]
            for pid in rows:
                secid, mid, _ = self.parts.get(int(pid), (0, 0, None))
                if secid not in self.sections:
                    self._bad(block, f"part {pid}: section {secid} is not defined")
                if mid not in self.materials:
                    self._bad(block, f"part {pid}: material {mid} is not defined")
                elif secid in self.sections:
                    spring = self.materials[mid].startswith(SPRING_MATERIALS)
                    if spring != (self.sections[secid] == "DISCRETE"):
                        self._bad(block, f"part {pid}: material {self.materials[mid]} does not go with "
                                         f"a {self.sections[secid]} section")
        elif base.startswith("*ELEMENT_"):
            self._elements(block, kw, base[len("*ELEMENT_"):])
        elif base == "*MAT_LOW_DENSITY_FOAM":
            self._curve(block, kw.lcid, f"foam {kw.mid} stress-strain")
        elif base in ("*MAT_SPRING_NONLINEAR_ELASTIC", "*MAT_S04"):
            if self._curve(block, kw.lcd, f"spring {kw.mid} force-deflection"):
                x, y = self.curves[int(kw.lcd)]
                if not (x[0] < 0 and np.isclose(np.interp(0.0, x, y), 0.0)):
                    self._bad(block, f"spring curve {kw.lcd} must start in compression and pass through (0, 0)")
        elif base == "*LOAD_RIGID_BODY":
            self._rigid(block, kw.pid, "rigid-body load")
            self._curve(block, kw.lcid, "rigid-body load")
        elif base == "*BOUNDARY_PRESCRIBED_MOTION_RIGID":
            self._rigid(block, kw.pid, "prescribed motion")
            self._curve(block, kw.lcid, "prescribed motion")
            if int(kw.dof or 0) in (4, 8, -4) and _int(kw.vid) not in self.vectors:
                self._bad(block, f"DOF {kw.dof} needs vector {kw.vid}, which is not defined")
        elif base == "*CONSTRAINED_EXTRA_NODES_SET":
            self._rigid(block, kw.pid, "extra nodes")
            if _int(kw.nsid) not in self.sets["NODE"]:
                self._bad(block, f"node set {kw.nsid} is not defined")
        elif base.startswith("*SET_NODE"):
            self._nodes_exist(block, [int(n) for n in kw.nodes.data if n == n and n], f"node set {kw.sid}")
        elif base == "*SET_SEGMENT":
            df = kw.segments
            ids = [int(n) for col in ("n1", "n2", "n3", "n4") for n in df[col] if n == n and n]
            self._nodes_exist(block, ids, f"segment set {kw.sid}")
        elif base == "*SET_PART":
            for pid in kw.parts.data:
                if pid == pid and pid and int(pid) not in self.parts:
                    self._bad(block, f"part set {kw.sid}: part {int(pid)} is not defined")
        elif base.startswith("*CONTACT_"):
            for side in ("a", "b"):
                self._surface(block, getattr(kw, f"surf{side}"), getattr(kw, f"surf{side}typ"), side.upper())
            for name in ("fs", "fd"):
                if not 0 <= float(getattr(kw, name) or 0) <= 1:
                    self._bad(block, f"friction {name.upper()} = {getattr(kw, name)} out of [0, 1]")

    def _elements(self, block, kw, kind):
        df = kw.elements
        cols = {"SHELL": ["n1", "n2", "n3", "n4"], "SOLID": [f"n{i}" for i in range(1, 9)],
                "DISCRETE": ["n1", "n2"]}.get(kind)
        if cols is None:
            self._bad(block, f"element type {kind} is not checked by this tool")
            return
        eids = df["eid"].to_numpy(dtype=np.int64)
        pids = df["pid"].to_numpy(dtype=np.int64)
        for pid in np.unique(pids):
            part = self.parts.get(int(pid))
            first = int(eids[np.argmax(pids == pid)])
            if part is None:
                self._bad(block, f"element {first}: part {pid} is not defined")
            elif self.sections.get(part[0], kind) != kind:
                self._bad(block, f"element {first}: part {pid} has a {self.sections[part[0]]} section, "
                                 f"not {kind}")
        nodes = df[cols].fillna(0).to_numpy(dtype=np.int64)
        known = np.fromiter(self.nodes.keys(), dtype=np.int64, count=len(self.nodes))
        missing = ~np.isin(nodes, known) & (nodes != 0)
        row_of = {int(eid): row for row, eid in enumerate(eids)}

        def line(eid) -> int:
            return block.row_line(row_of[int(eid)], len(eids))

        for e in np.flatnonzero(missing.any(axis=1))[:MAX_REPORTED]:
            self._bad(block, f"element {eids[e]}: node(s) {nodes[e][missing[e]][:3].tolist()} are not defined",
                      line(eids[e]))
        ok = ~missing.any(axis=1)
        if kind == "SOLID" and ok.any():
            xyz = np.array([[self.nodes[int(n)] for n in row] for row in nodes[ok]])
            vols = hexa_volumes(xyz)
            for e, vol in list(zip(eids[ok][vols <= 0], vols[vols <= 0]))[:MAX_REPORTED]:
                self._bad(block, f"element {e}: volume {vol:.3g} mm^3 is not positive", line(e))
        elif kind == "DISCRETE":
            for e in np.flatnonzero(nodes[:, 0] == nodes[:, 1])[:MAX_REPORTED]:
                self._bad(block, f"element {eids[e]}: both ends on node {nodes[e, 0]}", line(eids[e]))

    def _curve(self, block, lcid, what) -> bool:
        if _int(lcid) not in self.curves:
            self._bad(block, f"{what} curve {lcid} is not defined")
            return False
        return True

    def _rigid(self, block, pid, what):
        part = self.parts.get(_int(pid))
        if part is None:
            self._bad(block, f"{what} on part {pid}, which is not defined")
        elif self.materials.get(part[1]) != "*MAT_RIGID":
            self._bad(block, f"{what} on part {pid}, whose material {part[1]} is not *MAT_RIGID")

    def _surface(self, block, ident, typ, side):
        ident, typ = _int(ident), _int(typ)
        table = {0: ("segment set", self.sets["SEGMENT"]), 2: ("part set", self.sets["PART"]),
                 3: ("part", self.parts), 4: ("node set", self.sets["NODE"])}
        if typ not in table:
            return
        what, defined = table[typ]
        if ident not in defined:
            self._bad(block, f"contact surface {side}: {what} {ident} is not defined")

    def _nodes_exist(self, block, node_ids, what):
        missing = [n for n in node_ids if n not in self.nodes]
        if missing:
            self._bad(block, f"{what}: node(s) {missing[:3]} are not defined")

    def _bad(self, block: Block, message: str, line: int | None = None):
        self.problems.append(Problem(block.keyword, line or block.line, message))


def _int(value) -> int:
    try:
        return int(value)
    except (TypeError, ValueError):
        return 0

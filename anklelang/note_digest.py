"""The run's notes grouped for the screen: one line per kind of note, not one per protocol.

Why: `make demo` runs 14 protocols, and each prints its friction, its flight to contact, its snap-throughs and its
penetration warnings: 90 lines of notes stood between the command and the table a researcher came for, and the
same subtalar warning appeared six times with other numbers.  Notes that differ only in their numbers (and in
quoted words that are not the model's names, such as a phase) are one kind; the screen shows a kind once, where
its first differing number is largest, names the other protocols it occurs in, and points to the file that holds
every note in full.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?%?")
_QUOTED = re.compile(r"'[^']*'")


def kind_of(note: str, names: frozenset[str] = frozenset()) -> str:
    """The note with its numbers replaced by '#', and its quoted words too unless they are in `names` (the
    model's bones, contacts and tissues: another bone is another kind; another phase is not)."""
    parts = _QUOTED.split(note)
    quoted = [q if q.strip("'") in names else "'#'" for q in _QUOTED.findall(note)]
    out = [_NUMBER.sub("#", p) for p in parts]
    return "".join(a + b for a, b in zip(out, quoted + [""]))


def numbers(note: str) -> list[str]:
    """The numbers of a note outside quoted names, as written."""
    return _NUMBER.findall(_QUOTED.sub("", note))


def _value(text: str) -> float:
    return abs(float(text.rstrip("%")))


@dataclass
class NoteKind:
    text: str  # the worst instance, in full
    protocol: str
    others: list[tuple[str, str]] = field(default_factory=list)  # (protocol, its varying number as written)


def digest(notes_by_protocol: dict[str, list[str]], names=frozenset()) -> list[NoteKind]:
    """Notes grouped by kind, in order of first appearance.  A kind's telling number is the first one that
    differs between its instances (the depth of a penetration, the work a friction dissipated); the instance
    where it is largest leads, the others are listed with theirs."""
    groups: dict[str, list[tuple[str, str]]] = {}
    for proto, notes in notes_by_protocol.items():
        for n in notes:
            groups.setdefault(kind_of(n, frozenset(names)), []).append((proto, n))
    out = []
    for members in groups.values():
        nums = [numbers(n) for _p, n in members]
        at = next((i for i in range(min(map(len, nums), default=0)) if len({v[i] for v in nums}) > 1), None)
        if at is None:
            worst = 0
        else:
            worst = max(range(len(members)), key=lambda m: _value(nums[m][at]))
        rest = [(p, "" if at is None else nums[m][at]) for m, (p, _n) in enumerate(members) if m != worst]
        out.append(NoteKind(members[worst][1], members[worst][0], rest))
    return out


def where_text(k: NoteKind, max_named: int = 8) -> str:
    """'EV20' or 'EV20 and 5 more (EV11, ...)': where a kind is shown, and the other protocols it occurs in."""
    if not k.others:
        return k.protocol
    named = [p for p, _v in k.others]
    shown = ", ".join(named[:max_named]) + (f", +{len(named) - max_named}" if len(named) > max_named else "")
    return f"{k.protocol} and {len(named)} more ({shown})"


def lines(kinds: list[NoteKind], notes_file: str, total: int, max_named: int = 8) -> list[tuple[str, str]]:
    """(label, text) screen lines: one per kind, then where every note is."""
    out = []
    for k in kinds:
        out.append((where_text(k, max_named), k.text))
    if total > len(kinds):
        out.append(("notes", f"{total} in all, each kind shown once, where its first varying number is largest; "
                             f"every note: {notes_file}"))
    return out

"""The generic syntax tree of a .ankle file.

The grammar is deliberately regular: a file is a list of statements; a statement
is either an attribute line (`KEY term...`) or a block (`KIND NAME? { ... }`).
What a term sequence *means* (a quantity, a design range, a rotation...) is decided
by the per-construct schemas in `resolve.py`, which can then point at the exact term.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Union


@dataclass(frozen=True)
class Span:
    file: str
    line: int
    col: int
    end_line: int = 0
    end_col: int = 0


@dataclass(frozen=True)
class Number:
    value: float
    text: str
    span: Span

    @property
    def is_int(self) -> bool:
        return self.text.lstrip("+-").isdigit()


@dataclass(frozen=True)
class Word:
    """An identifier, keyword, dotted path (`talus.centroid`) or unit (`kg/mm^3`)."""

    text: str
    span: Span


@dataclass(frozen=True)
class String:
    value: str
    span: Span


@dataclass(frozen=True)
class Symbol:
    """Punctuation that carries meaning inside an attribute: `,`, `->`, `+`."""

    text: str
    span: Span


@dataclass(frozen=True)
class Group:
    """`( ... )` (kind='vector') or `[ ... ]` (kind='list'): comma-separated term sequences."""

    kind: str
    elements: tuple[tuple["Term", ...], ...]
    span: Span


Term = Union[Number, Word, String, Symbol, Group]


@dataclass
class Attr:
    key: str
    terms: list[Term]
    span: Span  # of the key

    @property
    def end(self) -> Span:
        return self.terms[-1].span if self.terms else self.span


@dataclass
class Block:
    kind: str
    name: str | None
    items: list[Union["Attr", "Block"]]
    span: Span  # of the kind word
    name_span: Span | None = None
    header: list[Term] = field(default_factory=list)  # extra header terms (an error if any)

    def attrs(self) -> list[Attr]:
        return [i for i in self.items if isinstance(i, Attr)]

    def blocks(self) -> list["Block"]:
        return [i for i in self.items if isinstance(i, Block)]


Item = Union[Attr, Block]


@dataclass
class Spec:
    file: str
    items: list[Item]
    text: str = ""

"""Spec statements built as syntax trees and printed by the project's printer.

The diagnosis writes what it found as ordinary spec text.  Building the
statements as `anklelang.ast` items and printing them with `anklelang.printer`
keeps that text in the canonical form `anklec fmt` produces, and a value can
never break the syntax (a quoted string, a unit, a vector are printed by the
printer, not pasted together).
"""
from __future__ import annotations

from anklelang import ast as A
from anklelang.printer import item_lines

_SPAN = A.Span("<anklec diagnose>", 1, 1)
DIGITS = 6  # significant digits of written values (the compiler reads them back)


class Quoted(str):
    """A value printed as a "string"."""


def _term(v) -> A.Term:
    if isinstance(v, A.Number | A.Word | A.String | A.Group | A.Symbol):
        return v
    if isinstance(v, Quoted):
        return A.String(str(v), _SPAN)
    if isinstance(v, str):
        return A.Word(v, _SPAN)
    if isinstance(v, (tuple, list)):
        return A.Group("vector", tuple((_term(x),) for x in v), _SPAN)
    return number(float(v))


def number(v: float, digits: int = DIGITS) -> A.Number:
    text = f"{float(v):.{digits}g}"
    if text in ("-0", "-0.0"):
        text = "0"
    return A.Number(float(text), text, _SPAN)


def formatted(v: float, spec: str) -> A.Number:
    """A number written with the format `spec` (".2f"): edits that keep a fixed number of decimals."""
    text = format(float(v), spec)
    return A.Number(float(text), text, _SPAN)


def exact(v: float) -> A.Number:
    """The shortest text that reads back as the same float (a value the compiler must see exactly)."""
    text = repr(float(v))
    return A.Number(float(text), text, _SPAN)


def symbol(text: str) -> A.Symbol:
    return A.Symbol(text, _SPAN)


def attr(key: str, *terms) -> A.Attr:
    """`key term term ...`; a str is a word, Quoted a string, a tuple a vector, a number a number."""
    return A.Attr(key, [_term(t) for t in terms], _SPAN)


def block(kind: str, name: str | None, items: list, header: tuple = ()) -> A.Block:
    """`kind name header... { items }` (an override: `block("override", KIND, items, (NAME,))`)."""
    return A.Block(kind, name, list(items), _SPAN, _SPAN if name else None, [_term(t) for t in header])


def text(item: A.Attr | A.Block, depth: int = 0) -> str:
    """The item as canonical spec text."""
    return "\n".join(item_lines(item, depth))


def blocks_text(items: list[A.Block]) -> str:
    return "\n\n".join(text(b) for b in items)

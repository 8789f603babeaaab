"""Typed reading of an attribute's term sequence (the per-construct schemas' toolkit).

The grammar only knows "a key followed by terms".  A `Terms` cursor reads those
terms as quantities, vectors, names, keywords... and raises `Bad` pointing at the
exact offending term, so each diagnostic has a precise line:col.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from anklelang import ast as A
from anklelang import units as U


# words that may follow a value inside an attribute (never mistaken for a unit)
VALUE_KEYWORDS = frozenset({"design", "direction", "at", "about", "through", "angle", "rate", "frame",
                            "relative", "landmark", "auto", "of"})


class Bad(Exception):
    """A problem in one attribute; caught by the resolver and turned into a Diagnostic."""

    def __init__(self, message: str, span: A.Span, hint: str = ""):
        super().__init__(message)
        self.message, self.span, self.hint = message, span, hint


@dataclass(frozen=True)
class Design:
    """A value with optional design bounds (IR units)."""

    value: float
    lower: float | None = None
    upper: float | None = None
    span: A.Span | None = None
    integer: bool = False

    @property
    def has_bounds(self) -> bool:
        return self.lower is not None


def describe(term: A.Term) -> str:
    if isinstance(term, A.Number):
        return f"number {term.text}"
    if isinstance(term, A.Word):
        return f"'{term.text}'"
    if isinstance(term, A.String):
        return "a string"
    if isinstance(term, A.Symbol):
        return f"'{term.text}'"
    return "a vector '( )'" if term.kind == "vector" else "a list '[ ]'"


class Terms:
    """A cursor over the terms of one attribute (or of one list/vector element)."""

    def __init__(self, terms, anchor: A.Span, key: str):
        self.terms = list(terms)
        self.i = 0
        self.anchor = anchor  # where to point when terms are missing
        self.key = key

    # -- basic access ----------------------------------------------------
    def peek(self, k: int = 0) -> A.Term | None:
        j = self.i + k
        return self.terms[j] if j < len(self.terms) else None

    def done(self) -> bool:
        return self.i >= len(self.terms)

    def next(self, what: str) -> A.Term:
        t = self.peek()
        if t is None:
            raise Bad(f"'{self.key}' needs {what}", self._end_span())
        self.i += 1
        return t

    def _end_span(self) -> A.Span:
        last = self.terms[-1].span if self.terms else self.anchor
        return A.Span(last.file, last.end_line or last.line, last.end_col or last.col + 1)

    def end(self) -> None:
        t = self.peek()
        if t is not None:
            raise Bad(f"unexpected {describe(t)} after '{self.key}' value", t.span)

    def peek_word(self, *texts: str) -> bool:
        t = self.peek()
        return isinstance(t, A.Word) and (not texts or t.text in texts)

    def peek_symbol(self, text: str) -> bool:
        t = self.peek()
        return isinstance(t, A.Symbol) and t.text == text

    # -- typed readers ---------------------------------------------------
    def word(self, what: str = "a name") -> A.Word:
        t = self.next(what)
        if not isinstance(t, A.Word):
            raise Bad(f"expected {what}, got {describe(t)}", t.span)
        return t

    def keyword(self, options: tuple[str, ...], what: str | None = None) -> A.Word:
        from anklelang.errors import did_you_mean

        w = self.word(what or " | ".join(options))
        if w.text not in options:
            raise Bad(f"'{self.key}' expects one of {', '.join(options)}; got '{w.text}'", w.span,
                      did_you_mean(w.text, options))
        return w

    def symbol(self, text: str) -> A.Symbol:
        t = self.next(f"'{text}'")
        if not (isinstance(t, A.Symbol) and t.text == text):
            raise Bad(f"expected '{text}', got {describe(t)}", t.span)
        return t

    def string(self, what: str = "a string in double quotes") -> A.String:
        t = self.next(what)
        if not isinstance(t, A.String):
            raise Bad(f"expected {what}, got {describe(t)}", t.span)
        return t

    def number(self, what: str = "a number") -> A.Number:
        t = self.next(what)
        if not isinstance(t, A.Number):
            raise Bad(f"expected {what}, got {describe(t)}", t.span)
        if not math.isfinite(t.value) or abs(t.value) > 1e15:
            raise Bad(f"number {t.text} is out of range", t.span)
        return t

    def _unit_word(self) -> A.Word | None:
        t = self.peek()
        if isinstance(t, A.Word) and U.is_unit(t.text):
            self.i += 1
            return t
        return None

    def _unknown_unit_check(self, dim: U.Dim) -> None:
        """A word where a unit belongs that is neither a unit nor a keyword: say 'unknown unit'."""
        from anklelang.errors import did_you_mean

        t = self.peek()
        if dim != U.DIMENSIONLESS and isinstance(t, A.Word) and t.text not in VALUE_KEYWORDS:
            try:
                U.parse_unit(t.text)
            except U.UnitError as exc:
                if not str(exc).startswith("unknown unit"):  # a known unit used wrongly (e.g. m^400)
                    raise Bad(str(exc), t.span) from None
            raise Bad(f"unknown unit '{t.text}'", t.span,
                      did_you_mean(t.text, U.UNIT_NAMES) or f"expected {U.a_dim(dim)} unit such as "
                      f"'{U.DIM_EXAMPLE.get(dim, 'mm')}'")

    def quantity(self, dim: U.Dim, what: str | None = None) -> tuple[float, A.Span]:
        """NUMBER [UNIT] converted to IR units; a missing or wrong unit is an error."""
        n = self.number(what or U.a_dim(dim))
        u = self._unit_word()
        if u is None:
            self._unknown_unit_check(dim)
            after = self.peek(1)
            if dim != U.DIMENSIONLESS and n.is_int and self.peek_symbol(",") and isinstance(after, A.Number):
                example = f"{n.text}.{after.text} {U.DIM_EXAMPLE.get(dim, '')}".strip()
                raise Bad(f"missing unit: expected {U.a_dim(dim)}; '{n.text},{after.text}' reads as {n.text} "
                          "followed by a list", n.span, f"write decimals with '.', e.g. '{example}'")
        return _convert(n.value, u, dim, n.span), n.span

    def integer(self, what: str = "an integer") -> tuple[int, A.Span]:
        n = self.number(what)
        if not n.is_int:
            raise Bad(f"'{self.key}' must be an integer, got {n.text}", n.span)
        u = self._unit_word()
        if u is not None:
            raise Bad(f"'{self.key}' is a count and takes no unit, got '{u.text}'", u.span)
        return int(n.value), n.span

    def group(self, kind: str, what: str) -> A.Group:
        t = self.next(what)
        if not (isinstance(t, A.Group) and t.kind == kind):
            raise Bad(f"expected {what}, got {describe(t)}", t.span)
        return t

    def vector(self, dim: U.Dim, what: str | None = None) -> tuple[np.ndarray, A.Span]:
        """`(x, y, z) unit` or `(x unit, y unit, z unit)`; dimensionless: `(x, y, z)`."""
        label = what or ("a direction (x, y, z)" if dim == U.DIMENSIONLESS else
                         f"a vector (x, y, z) {U.DIM_EXAMPLE.get(dim, '')}".rstrip())
        g = self.group("vector", label)
        vals = self._group_values(g, dim, 3, label)
        return np.asarray(vals, float), g.span

    def values(self, dim: U.Dim, what: str = "a list [a, b, ...]", count: int | None = None) -> tuple[list[float], A.Span]:
        g = self.group("list", what)
        return self._group_values(g, dim, count, what), g.span

    def _group_values(self, g: A.Group, dim: U.Dim, count: int | None, what: str) -> list[float]:
        trailing = self._unit_word()
        if trailing is None and not any(len(el) > 1 for el in g.elements):
            self._unknown_unit_check(dim)
        if count is not None and len(g.elements) != count:
            raise Bad(f"expected {what} with {count} components, got {len(g.elements)}", g.span)
        if not g.elements and count is None:
            raise Bad(f"'{self.key}' needs a non-empty list", g.span)
        out = []
        for el in g.elements:
            sub = Terms(el, g.span, self.key)
            n = sub.number("a number")
            u = sub._unit_word()
            sub.end()
            if u is not None and trailing is not None:
                raise Bad("give the unit either on each component or after the bracket, not both", u.span)
            out.append(_convert(n.value, u or trailing, dim, n.span if u is None and trailing is None else (u or trailing).span))
        return out

    def design(self, dim: U.Dim, integer: bool = False) -> Design:
        """`VALUE [design [lo, hi]]`."""
        if integer:
            v, sp = self.integer()
        else:
            v, sp = self.quantity(dim)
        lo = hi = None
        if self.peek_word("design"):
            self.word()
            (lo, hi), gsp = self.values(dim, "bounds [lower, upper]", count=2)
            if integer and (lo != int(lo) or hi != int(hi)):
                raise Bad(f"bounds of '{self.key}' must be integers", gsp)
            if lo >= hi:
                raise Bad(f"lower bound {_fmt(lo)} must be less than upper bound {_fmt(hi)}", gsp)
            if not (lo <= v <= hi):
                raise Bad(f"value {_fmt(v)} of '{self.key}' is outside its design bounds [{_fmt(lo)}, {_fmt(hi)}]", sp)
        return Design(float(v), lo, hi, sp, integer)

    def rest_split(self, sep: str = ",") -> list[list[A.Term]]:
        """The remaining terms split at top-level `sep` symbols (for comma lists)."""
        parts: list[list[A.Term]] = [[]]
        while not self.done():
            t = self.next("")
            if isinstance(t, A.Symbol) and t.text == sep:
                if not parts[-1]:
                    raise Bad(f"empty item before '{sep}'", t.span)
                parts.append([])
            else:
                parts[-1].append(t)
        if not parts[-1]:
            if len(parts) > 1:
                raise Bad(f"'{self.key}' list ends with '{sep}'", self._end_span())
            parts.pop()
        return parts


def _fmt(x: float) -> str:
    return f"{x:g}"


def _convert(value: float, unit: A.Word | None, dim: U.Dim, span: A.Span) -> float:
    if unit is None:
        if dim != U.DIMENSIONLESS:
            ex = U.DIM_EXAMPLE.get(dim, "")
            raise Bad(f"missing unit: expected {U.a_dim(dim)}" + (f", e.g. '{value:g} {ex}'" if ex else ""), span)
        return float(value)
    try:
        u = U.parse_unit(unit.text)
    except U.UnitError as exc:
        raise Bad(str(exc), unit.span) from None
    if u.dim != dim:
        raise Bad(U.dimension_message(dim, u), unit.span)
    return float(value) * u.factor

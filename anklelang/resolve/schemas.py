"""Each block kind's schema (attribute -> reader), derived from the one table in `anklelang.kinds`.

An attribute with its own reader uses it; a number is read from its dimension and sign rule
(with a design range when the table allows one, and a plausibility warning); a reference
to another block is read as one name, its span kept beside it as NAME_span (NAME: the
declaration attribute, `Attr.decl_field`).
"""
from __future__ import annotations

from functools import cache

from anklelang import kinds as K  # a module reference: kinds imports this package's readers
from anklelang.resolve.readers import Reader, _design_pos, _name, _plausible, _q


def _number(a) -> Reader:
    if a.design:
        def read(c, o, t, attr):
            d = _design_pos(t, a.dim, a.what, a.sign == ">=")
            setattr(o, a.decl_field, d)
            if a.plausible is not None:
                _plausible(c, d.value, d.span, a.what, a.plausible)
    elif a.sign:
        get = _q(a.dim, a.what, a.sign == ">=")

        def read(c, o, t, attr):
            setattr(o, a.decl_field, get(t))
            if a.plausible is not None and t.terms:
                _plausible(c, getattr(o, a.decl_field), t.terms[0].span, a.name, a.plausible)
    else:
        def read(c, o, t, attr):
            setattr(o, a.decl_field, t.quantity(a.dim)[0])
    return read


def _reference(a) -> Reader:
    def read(c, o, t, attr):
        name, span = _name(t, a.what)
        setattr(o, a.decl_field, name)
        setattr(o, f"{a.decl_field}_span", span)
    return read


@cache
def schema(kind: str) -> dict[str, Reader]:
    """attribute -> reader of a block kind, in the table's order."""
    return {a.name: a.read or (_number(a) if a.dim is not None else _reference(a)) for a in K.KINDS[kind].attrs}


def repeatable(kind: str, key: str) -> bool:
    a = K.KINDS[kind].attr(key)
    return a is not None and a.repeat


def required(kind: str) -> tuple[str, ...]:
    return tuple(a.name for a in K.KINDS[kind].attrs if a.required)


def table_of(kind: str) -> str | None:
    """The resolve.Resolved attribute holding a named kind's declarations."""
    k = K.NAMED.get(kind)
    return None if k is None else k.table


def top_kinds() -> tuple[str, ...]:
    return ("model", "defaults", "include", "remove", "override") + tuple(K.NAMED)

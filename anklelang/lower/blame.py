"""The lowering's sink: a problem caused by a value an `override` set is reported at that override."""
from __future__ import annotations

from anklelang import ast as A
from anklelang import kinds as K
from anklelang.errors import DiagnosticSink
from anklelang.resolve import Resolved


def _geometry_keys(kind: str) -> tuple[str, ...]:
    """The attributes that shape a block's lowering, likeliest culprit first (kinds.py `blame` rank):
    an error reported at a block whose override set one of them is put at that override."""
    k = K.KINDS.get(kind)
    return () if k is None else tuple(a.name for a in sorted((a for a in k.attrs if a.blame), key=lambda a: a.blame))


def _value_span(attr: A.Attr) -> A.Span:
    return attr.terms[0].span if attr.terms else attr.span


def _within(span, attr: A.Attr) -> bool:
    last = attr.terms[-1].span if attr.terms else attr.span
    end = max(last.end_line or last.line, last.line)
    return span.file == attr.span.file and attr.span.line <= span.line <= end and \
        (span.line, span.col) >= (attr.span.line, attr.span.col)


class _BlameSink:
    """The lowering's sink: a problem caused by a value an `override` set is reported at that override.

    Each merged block knows the attributes its overrides set (overrides.merge_block).  A diagnostic
    * at a span inside an override's line keeps that span and gains a note naming the original block;
    * at a block's own span (e.g. `iom IOM: cannot place 50 fibers`) or with `blame=[(decl, keys)]`
      moves to the value of the first of those attributes an override set (keys in order; the
      block's geometry attributes by default), with the same note.
    """

    def __init__(self, sink: DiagnosticSink, res: Resolved):
        self.inner = sink
        self.decls: list[tuple[str, object]] = []
        for kind, k in K.NAMED.items():
            for decl in getattr(res, k.table, {}).values():
                if getattr(decl, "overridden", None):
                    self.decls.append((kind, decl))

    @property
    def has_errors(self) -> bool:
        return self.inner.has_errors

    @property
    def items(self):
        return self.inner.items

    def error(self, message: str, span=None, hint: str = "", blame=None) -> None:
        message, span = self._place(message, span, blame)
        self.inner.error(message, span, hint)

    def warning(self, message: str, span=None, hint: str = "", blame=None) -> None:
        message, span = self._place(message, span, blame)
        self.inner.warning(message, span, hint)

    @staticmethod
    def _kind_of(decl, kinds) -> str:
        return next((k for k, d in kinds if d is decl), "")

    def _place(self, message: str, span, blame):
        if span is None or not self.decls:
            return message, span
        for kind, decl in self.decls:  # already at an override's line: keep it, add the note
            for key, lines in decl.overridden.items():
                if any(_within(span, a) for a in lines):
                    return message + _note(kind, decl), span
        candidates = list(blame or [])
        for kind, decl in self.decls:  # at the block itself: that block's geometry attributes
            if decl.span == span:
                candidates.append((decl, _geometry_keys(kind)))
        for decl, keys in candidates:
            ov = getattr(decl, "overridden", None) or {}
            for key in keys:
                if ov.get(key):
                    kind = self._kind_of(decl, self.decls)
                    return message + _note(kind, decl), _value_span(ov[key][0])
        return message, span


def _note(kind: str, decl) -> str:
    import os
    at = getattr(decl, "defined_at", None)
    where = f" is defined at {os.path.basename(at.file)}:{at.line}" if at is not None else ""
    return f" (set by an override; {kind} '{decl.name}'{where})"

"""Which named blocks a block refers to, read from the generic AST (before resolution).

`remove` needs this to refuse removing something a remaining block still uses (a site
used by a ligament, a protocol used by a study...) at the `remove` statement itself,
instead of letting the resolver report a confusing "unknown site" at the user.
"""
from __future__ import annotations

from typing import Iterator

from anklelang import ast as A
from anklelang import kinds as K

# (block kind, attribute) -> kind named by the attribute's first word / by every word of a comma list
FIRST_WORD = {(k.name, a.name): a.refers for k in K.KINDS.values() for a in k.attrs if a.refers and not a.every}
EVERY_WORD = {(k.name, a.name): a.refers for k in K.KINDS.values() for a in k.attrs if a.refers and a.every}
# the first segment of a parameter path -> the kind it names
PATH_KINDS = {name: name for name in list(K.PARAM_KINDS) + ["protocol"]}

Ref = tuple[str, str, A.Span]  # (kind, name, where the reference is written)


def references(block: A.Block, kind: str | None = None) -> Iterator[Ref]:
    """Every (kind, name, span) that `block` (and its nested phases) refers to."""
    kind = kind or block.kind
    for item in block.items:
        if isinstance(item, A.Block):
            yield from references(item, item.kind)
            continue
        words = [t for t in item.terms if isinstance(t, A.Word)]
        target = FIRST_WORD.get((kind, item.key))
        if target and item.terms and isinstance(item.terms[0], A.Word):
            yield target, item.terms[0].text, item.terms[0].span
        target = EVERY_WORD.get((kind, item.key))
        if target:
            yield from ((target, w.text, w.span) for w in words)
        if (kind, item.key) == ("data", "case"):
            yield from _after_arrow(item.terms)
        if (kind, item.key) == ("study", "responses"):
            yield from (("bone", w.text.split(".")[0], w.span) for w in words)
        if (kind, item.key) == ("study", "vary"):
            yield from _vary_paths(words)
        yield from _dotted_landmarks(item.terms)


def _after_arrow(terms) -> Iterator[Ref]:
    for a, b in zip(terms, terms[1:]):
        if isinstance(a, A.Symbol) and a.text == "->" and isinstance(b, A.Word):
            yield "protocol", b.text, b.span


def _vary_paths(words: list[A.Word]) -> Iterator[Ref]:
    for w in words:
        head, _, rest = w.text.partition(".")
        if head in PATH_KINDS and rest:
            yield PATH_KINDS[head], rest.split(".")[0], w.span


def _dotted_landmarks(terms) -> Iterator[Ref]:
    """`landmark BONE.NAME` names a bone; a bare `landmark NAME` is the block's own bone."""
    for a, b in zip(terms, terms[1:]):
        if isinstance(a, A.Word) and a.text == "landmark" and isinstance(b, A.Word) and "." in b.text:
            yield "bone", b.text.split(".")[0], b.span

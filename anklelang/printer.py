"""AST -> canonical spec text (used by `anklec fmt` and by the diagnosis to add blocks).

Canonical form: two-space indentation, one attribute per line, `a, b` comma lists,
`(x, y, z)` vectors, a blank line between top-level blocks.  Comments are not kept.
Guarantee (tested): compile(print(parse(x))) == compile(x).
"""
from __future__ import annotations

from anklelang import ast as A
from anklelang.errors import Diagnostic, SpecError
from anklelang.parser import parse_text

INDENT = "  "


def term_text(t: A.Term) -> str:
    if isinstance(t, A.Number):
        return t.text
    if isinstance(t, A.Word):
        return t.text
    if isinstance(t, A.String):
        return '"' + t.value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(t, A.Symbol):
        return t.text
    open_, close = ("(", ")") if t.kind == "vector" else ("[", "]")
    return open_ + ", ".join(terms_text(el) for el in t.elements) + close


def terms_text(terms) -> str:
    out = ""
    for t in terms:
        s = term_text(t)
        if isinstance(t, A.Symbol) and t.text == ",":
            out += ","
        else:
            out += (" " if out else "") + s
    return out


def item_lines(item: A.Item, depth: int = 0) -> list[str]:
    pad = INDENT * depth
    if isinstance(item, A.Attr):
        rest = terms_text(item.terms)
        return [pad + item.key + (" " + rest if rest else "")]
    head = " ".join([item.kind] + ([item.name] if item.name else []) + [term_text(t) for t in item.header])
    lines = [f"{pad}{head} {{"]
    for sub in item.items:
        lines.extend(item_lines(sub, depth + 1))
    lines.append(pad + "}")
    return lines


def print_spec(spec: A.Spec | list[A.Item]) -> str:
    """Canonical text of a whole spec."""
    items = spec.items if isinstance(spec, A.Spec) else spec
    chunks: list[str] = []
    prev_attr = False
    for item in items:
        text = "\n".join(item_lines(item))
        is_attr = isinstance(item, A.Attr)
        if chunks and not (is_attr and prev_attr):
            chunks.append("")
        chunks.append(text)
        prev_attr = is_attr
    return "\n".join(chunks) + "\n"


def format_text(text: str, path: str = "<spec>") -> str:
    """Canonical form of spec text (raises SpecError on a syntax error)."""
    return print_spec(parse_text(text, path))


def parse_block(block_text: str, path: str = "<block>") -> A.Block:
    """Parse text holding exactly one block (e.g. a block the diagnosis wants to add)."""
    spec = parse_text(block_text, path)
    blocks = [i for i in spec.items if isinstance(i, A.Block)]
    if len(spec.items) != 1 or len(blocks) != 1:
        raise SpecError([Diagnostic("error", f"expected exactly one block, got {len(spec.items)} statements", path,
                                    1, 1)], {path: block_text.splitlines()})
    return blocks[0]


def add_block(spec: A.Spec, block: A.Block | str) -> A.Spec:
    """A new Spec with `block` appended (a Block or its text)."""
    b = parse_block(block) if isinstance(block, str) else block
    return A.Spec(spec.file, list(spec.items) + [b], spec.text)


def append_block(text: str, block_text: str) -> str:
    """`text` with one more block appended, keeping the original text (and comments) intact.

    The block is parsed first so a malformed block raises SpecError instead of
    producing a broken spec.
    """
    b = parse_block(block_text)
    body = text if text.endswith("\n") else text + "\n"
    return body + "\n" + "\n".join(item_lines(b)) + "\n"

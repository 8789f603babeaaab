"""AST -> canonical spec text (used by `anklec fmt` and by the diagnosis to add blocks).

Canonical form: two-space indentation, one attribute per line, `a, b` comma lists,
`(x, y, z)` vectors, a blank line between top-level blocks.  With keep_comments (what
`anklec fmt` uses) every comment of the source stays with the statement it precedes or ends:
a researcher's notes and sources are part of the model description.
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


def _outside_strings(line: str, start: int = 0):
    """(index, char) of every character of `line` from `start` that is not inside a "string"."""
    in_str, i = False, start
    while i < len(line):
        ch = line[i]
        if in_str:
            if ch == "\\":
                i += 1
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        else:
            yield i, ch
        i += 1


def source_comments(text: str) -> dict[int, tuple[str, bool]]:
    """line -> (comment text, whether it is alone on its line); '#' inside strings is not a comment."""
    out = {}
    for no, line in enumerate(text.splitlines(), start=1):
        i = next((i for i, ch in _outside_strings(line) if ch == "#"), None)
        if i is not None:
            out[no] = (line[i:].rstrip(), line[:i].strip() == "")
    return out


class _Comments:
    """Hands out the source's comments in order as the printer reaches each statement."""

    def __init__(self, spec: A.Spec):
        self.file = spec.file
        self.lines = spec.text.splitlines()
        self.left = source_comments(spec.text)

    def mine(self, item) -> bool:
        return item.span is not None and item.span.file == self.file

    def before(self, line: int, pad: str) -> list[str]:
        """Own-line comments above `line` not yet printed."""
        keys = sorted(k for k, (_, own) in self.left.items() if own and k < line)
        return [pad + self.left.pop(k)[0] for k in keys]

    def trailing(self, first: int, last: int) -> str:
        keys = sorted(k for k, (_, own) in self.left.items() if not own and first <= k <= last)
        return "".join("  " + self.left.pop(k)[0] for k in keys)

    def rest(self, pad: str = "") -> list[str]:
        return [pad + self.left.pop(k)[0] for k in sorted(self.left)]

    def closing_line(self, block: A.Block) -> int:
        """Line of the '}' that closes `block` (strings and comments skipped)."""
        depth, started = 0, False
        for no in range(block.span.line, len(self.lines) + 1):
            line = self.lines[no - 1]
            col0 = block.span.col - 1 if no == block.span.line else 0
            for _, ch in _outside_strings(line, col0):
                if ch == "#":
                    break
                if ch == "{":
                    depth, started = depth + 1, True
                elif ch == "}":
                    depth -= 1
                    if started and depth == 0:
                        return no
        return len(self.lines)


def _item_lines_with_comments(item: A.Item, cm: _Comments, depth: int = 0) -> list[str]:
    if not cm.mine(item):
        return item_lines(item, depth)
    pad = INDENT * depth
    lines = cm.before(item.span.line, pad)
    if isinstance(item, A.Attr):
        rest = terms_text(item.terms)
        end = item.end.end_line or item.end.line
        return lines + [pad + item.key + (" " + rest if rest else "") + cm.trailing(item.span.line, end)]
    head = " ".join([item.kind] + ([item.name] if item.name else []) + [term_text(t) for t in item.header])
    close = cm.closing_line(item)
    first_inner = min((sub.span.line for sub in item.items if cm.mine(sub)), default=close)
    lines.append(f"{pad}{head} {{" + cm.trailing(item.span.line, max(item.span.line, first_inner - 1)
                                               if first_inner > item.span.line else item.span.line))
    for sub in item.items:
        lines.extend(_item_lines_with_comments(sub, cm, depth + 1))
    lines.extend(cm.before(close, pad + INDENT))
    lines.append(pad + "}" + cm.trailing(close, close))
    return lines


def print_spec(spec: A.Spec | list[A.Item], keep_comments: bool = False) -> str:
    """Canonical text of a whole spec (with keep_comments: the source's comments kept in place)."""
    items = spec.items if isinstance(spec, A.Spec) else spec
    cm = _Comments(spec) if keep_comments and isinstance(spec, A.Spec) and spec.text else None
    chunks: list[str] = []
    prev_attr = False
    for item in items:
        text = "\n".join(item_lines(item) if cm is None else _item_lines_with_comments(item, cm))
        is_attr = isinstance(item, A.Attr)
        if chunks and not (is_attr and prev_attr):
            chunks.append("")
        chunks.append(text)
        prev_attr = is_attr
    if cm is not None and cm.left:
        chunks += ([""] if chunks else []) + cm.rest()
    return "\n".join(chunks) + "\n"


def format_text(text: str, path: str = "<spec>", keep_comments: bool = False) -> str:
    """Canonical form of spec text (raises SpecError on a syntax error)."""
    return print_spec(parse_text(text, path), keep_comments=keep_comments)


def parse_block(block_text: str, path: str = "<block>") -> A.Block:
    """Parse text holding exactly one block (e.g. a block the diagnosis wants to add)."""
    spec = parse_text(block_text, path)
    blocks = [i for i in spec.items if isinstance(i, A.Block)]
    if len(spec.items) != 1 or len(blocks) != 1:
        raise SpecError([Diagnostic("error", f"expected exactly one block, got {len(spec.items)} statements", path,
                                    1, 1)], {path: block_text.splitlines()})
    return blocks[0]


def append_block(text: str, block_text: str) -> str:
    """`text` with one more block appended, keeping the original text (and comments) intact.

    The block is parsed first so a malformed block raises SpecError instead of
    producing a broken spec.
    """
    b = parse_block(block_text)
    body = text if text.endswith("\n") else text + "\n"
    return body + "\n" + "\n".join(item_lines(b)) + "\n"

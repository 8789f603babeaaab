"""Parse .ankle text into the generic AST (`anklelang.ast`), keeping source spans.

Lark LALR with a tiny post-lexer that drops newlines inside `( )` and `[ ]`, so
long lists may span lines.  Syntax errors become `SpecError` with line:col.
"""
from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from anklelang import ast as A
from anklelang.errors import Diagnostic, SpecError

_TOKEN_WORDS = {
    "NUMBER": "a number", "WORD": "a name", "STRING": "a string", "ARROW": "'->'", "PLUS": "'+'",
    "COMMA": "','", "SEMI": "';'", "LBRACE": "'{'", "RBRACE": "'}'", "LPAR": "'('", "RPAR": "')'",
    "LSQB": "'['", "RSQB": "']'", "_NL": "end of line", "$END": "end of file",
}


class _BracketNewlines:
    """Post-lexer: newlines inside brackets are not statement separators."""

    always_accept = ("_NL",)

    def process(self, stream):
        depth = 0
        for tok in stream:
            if tok.type in ("LPAR", "LSQB"):
                depth += 1
            elif tok.type in ("RPAR", "RSQB"):
                depth = max(depth - 1, 0)
            elif tok.type == "_NL" and depth:
                continue
            elif tok.type in ("LBRACE", "RBRACE"):
                depth = 0  # a brace ends any unbalanced bracket: better error recovery
            yield tok


@lru_cache(maxsize=1)
def _lark() -> Lark:
    grammar = (Path(__file__).with_name("grammar.lark")).read_text()
    return Lark(grammar, parser="lalr", postlex=_BracketNewlines(), propagate_positions=True,
                maybe_placeholders=False)


def parse_text(text: str, path: str = "<spec>") -> A.Spec:
    """Parse spec text; raise SpecError (with line:col) on a syntax error."""
    if not text.endswith("\n"):
        text = text + "\n"
    try:
        tree = _lark().parse(text)
    except UnexpectedInput as exc:
        raise SpecError([_syntax_diag(exc, text, path)], {path: text.splitlines()}) from None
    body = next((c for c in tree.children if isinstance(c, Tree)), None)
    return A.Spec(file=path, items=_body(body, path) if body is not None else [], text=text)


def parse_file(path: str | os.PathLike) -> A.Spec:
    """Parse one file (no include expansion; see compiler.load_spec)."""
    p = os.path.abspath(os.fspath(path))
    try:
        text = Path(p).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError([Diagnostic("error", f"cannot read spec file: {exc.strerror or exc}", p)]) from None
    return parse_text(text, p)


def _syntax_diag(exc: UnexpectedInput, text: str, path: str) -> Diagnostic:
    line, col = getattr(exc, "line", 0) or 0, getattr(exc, "column", 0) or 0
    if isinstance(exc, UnexpectedCharacters):
        ch = text[exc.pos_in_stream] if exc.pos_in_stream < len(text) else "?"
        hint = "strings use double quotes" if ch == "'" else ""
        return Diagnostic("error", f"unexpected character {ch!r}", path, line, col, hint)
    if isinstance(exc, UnexpectedToken):
        tok = exc.token
        if tok.type == "$END":
            lines = text.splitlines()
            line, col = len(lines), len(lines[-1]) + 1 if lines else 1
            return Diagnostic("error", "unexpected end of file", path, line, col,
                              "a block is not closed with '}' or a bracket is not closed")
        got = _TOKEN_WORDS.get(tok.type, tok.type)
        shown = f"'{tok.value}'" if tok.type not in ("_NL", "$END") else got
        expected = sorted({_TOKEN_WORDS.get(t, t) for t in exc.expected if not t.startswith("__")})
        hint = ""
        if tok.type == "LBRACE":
            hint = "a block header is `KIND NAME {`"
        elif "')'" in expected or "']'" in expected:
            hint = "a '(' or '[' is not closed"
        return Diagnostic("error", f"unexpected {shown}", path, line, col, hint)
    if isinstance(exc, UnexpectedEOF):
        return Diagnostic("error", "unexpected end of file", path, line, col)
    return Diagnostic("error", str(exc).splitlines()[0], path, line, col)


def _span(node, path: str) -> A.Span:
    if isinstance(node, Token):
        return A.Span(path, node.line, node.column, node.end_line or node.line, node.end_column or node.column)
    m = node.meta
    return A.Span(path, m.line, m.column, m.end_line, m.end_column)


def _body(tree: Tree, path: str) -> list[A.Item]:
    return [_stmt(ch, path) for ch in tree.children if isinstance(ch, Tree)]


def _stmt(tree: Tree, path: str) -> A.Item:
    kids = tree.children
    head = kids[0]
    if tree.data == "attr":
        return A.Attr(head.value, [_term(t, path) for t in kids[1:]], _span(head, path))
    lb = next(i for i, k in enumerate(kids) if isinstance(k, Token) and k.type == "LBRACE")
    header = [_term(t, path) for t in kids[1:lb]]
    body = next((k for k in kids[lb:] if isinstance(k, Tree) and k.data == "body"), None)
    items = _body(body, path) if body is not None else []
    name, name_span = None, None
    if header and isinstance(header[0], A.Word):
        name, name_span = header[0].text, header[0].span
        header = header[1:]
    return A.Block(head.value, name, items, _span(head, path), name_span, header)


def _term(node, path: str) -> A.Term:
    if isinstance(node, Token):
        sp = _span(node, path)
        t = node.type
        if t == "NUMBER":
            return A.Number(float(node.value), node.value, sp)
        if t == "WORD":
            return A.Word(node.value, sp)
        if t == "STRING":
            return A.String(bytes(node.value[1:-1], "utf-8").decode("unicode_escape") if "\\" in node.value
                            else node.value[1:-1], sp)
        return A.Symbol(node.value, sp)
    if node.data in ("vector", "list"):
        seqs = tuple(tuple(_term(t, path) for t in s.children) for s in node.children
                     if isinstance(s, Tree) and s.data == "seq")
        return A.Group(str(node.data), seqs, _span(node, path))
    raise AssertionError(f"unexpected parse node {node.data}")  # grammar and AST out of sync

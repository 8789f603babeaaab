"""Printer round trip: compile(print(parse(x))) == compile(x) for every shipped spec."""
import json
import re
from pathlib import Path

import pytest

from anklelang.compiler import compile_file, compile_text
from anklelang.parser import parse_file, parse_text
from anklelang.printer import append_block, format_text, print_spec

ROOT = Path(__file__).resolve().parents[1]
SPECS = (sorted((ROOT / "specs").glob("*.ankle")) + sorted((ROOT / "specs" / "variants").glob("*.ankle"))
         + [ROOT / "tests" / "fixtures" / "mini.ankle", ROOT / "tests" / "fixtures" / "mini_cartilage.ankle"])


def _ir(model) -> dict:
    d = json.loads(model.to_json())
    d.pop("source_hash")

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k != "span"}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x
    return strip(d)


_SPAN = re.compile(r'"span":\s*(\{[^{}]*\}|null)')  # a span is a flat object (file, line, col) or null
_HASH = re.compile(r'"source_hash":\s*"[^"]*"')


def assert_same_ir(a, b) -> None:
    """`_ir(a) == _ir(b)`.  First compared as the IR's JSON text with every span and the source hash
    blanked (equal texts mean equal stripped IRs; a refined-family IR is ~8 MB of JSON, and parsing
    and stripping it was most of this file's CPU); only if the texts differ is the stripped
    structure compared, which decides and shows where they differ."""
    def canonical(m) -> str:
        return _HASH.sub('"source_hash": 0', _SPAN.sub('"span": 0', m.to_json()))

    if canonical(a) != canonical(b):
        assert _ir(a) == _ir(b)


@pytest.mark.parametrize("spec", SPECS, ids=lambda p: p.name)
def test_print_then_compile_is_identical(spec):
    text = print_spec(parse_file(spec))
    assert_same_ir(compile_text(text, str(spec)), compile_file(spec))


def test_printer_is_idempotent_and_canonical():
    text = (ROOT / "docs" / "syntax_contract.ankle").read_text()
    once = format_text(text)
    assert format_text(once) == once
    assert "#" not in once
    assert "  offset (0, 0, 1.15) mm\n" in once
    assert "  between talus, tibia\n" in once
    assert "  case ER -> ER21\n" in once


def test_printed_ast_equals_parsed_ast_modulo_spans():
    text = (ROOT / "docs" / "syntax_contract.ankle").read_text()
    a = parse_text(text)
    b = parse_text(print_spec(a))
    assert print_spec(a) == print_spec(b)
    assert len(a.items) == len(b.items)


def test_append_block_keeps_text_and_adds_a_block():
    base = (ROOT / "tests" / "fixtures" / "mini.ankle").read_text()
    block = "ligament ATiF2 {\n  origin ATiF_tib\n  insertion ATiF_fib\n  fibers 3\n  toe 0.5 mm design [0 mm, 2 mm]\n}"
    new = append_block(base, block)
    assert new.startswith(base)
    m = compile_text(new, str(ROOT / "tests" / "fixtures" / "x.ankle"))
    assert m.ligament("ATiF2").n_fibers == 3
    from anklelang.errors import SpecError
    with pytest.raises(SpecError):
        append_block(base, "ligament X {\n  origin (\n}")


ALL_SPEC_FILES = sorted((ROOT / "specs").rglob("*.ankle")) + [ROOT / "docs" / "syntax_contract.ankle"]


@pytest.mark.parametrize("spec", ALL_SPEC_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_fmt_keeps_every_comment_in_order_and_is_idempotent(spec):
    from anklelang.printer import source_comments

    text = spec.read_text()
    printed = print_spec(parse_text(text, str(spec)), keep_comments=True)
    before = [c for c, _ in (source_comments(text)[k] for k in sorted(source_comments(text)))]
    after = [c for c, _ in (source_comments(printed)[k] for k in sorted(source_comments(printed)))]
    assert after == before  # every comment, verbatim and in source order
    assert format_text(printed, str(spec), keep_comments=True) == printed
    if spec.parent.name not in ("docs", "common"):  # fragments and the contract do not compile alone
        assert_same_ir(compile_text(printed, str(spec)), compile_file(spec))


def test_fmt_places_comments_next_to_their_statements():
    text = ('# head\nmodel m { side right }  # trailing on a block line\n\nbone tibia {\n'
            '  # about the mesh\n  mesh "a.stl"   # where it is\n  ground\n  # last inside\n}  # after brace\n# tail\n')
    out = format_text(text, keep_comments=True)
    assert out == ('# head\nmodel m {  # trailing on a block line\n  side right\n}\n\nbone tibia {\n'
                   '  # about the mesh\n  mesh "a.stl"  # where it is\n  ground\n  # last inside\n}  # after brace\n\n'
                   '# tail\n')
    assert format_text('source "a # not a comment"\n', keep_comments=True) == 'source "a # not a comment"\n'

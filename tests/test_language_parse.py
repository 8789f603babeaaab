"""Parsing: the generic grammar, spans, comments, brackets across lines, syntax errors."""
from pathlib import Path

import pytest

from anklelang import ast as A
from anklelang.errors import SpecError
from anklelang.parser import parse_file, parse_text

ROOT = Path(__file__).resolve().parents[1]


def test_contract_parses_every_construct():
    spec = parse_file(ROOT / "docs" / "syntax_contract.ankle")
    kinds = [i.kind if isinstance(i, A.Block) else i.key for i in spec.items]
    for k in ("model", "include", "defaults", "material", "bone", "site", "ligament", "iom",
              "cartilage", "contact", "protocol", "data", "study", "remove", "override", "rate_dependence"):
        assert k in kinds, k
    proto = next(i for i in spec.items if isinstance(i, A.Block) and i.kind == "protocol")
    assert [b.name for b in proto.blocks()] == ["preload", "rotate", "hold_end"]


def test_spans_and_terms():
    text = 'bone tibia {\n  offset (0, 0, 1.15) mm   # comment\n  at landmark lm + (2, -6, 10) mm\n}\n'
    spec = parse_text(text, "f.ankle")
    b = spec.items[0]
    assert (b.kind, b.name, b.span.line, b.span.col, b.name_span.col) == ("bone", "tibia", 1, 1, 6)
    off, at = b.attrs()
    assert off.key == "offset" and (off.span.line, off.span.col) == (2, 3)
    g = off.terms[0]
    assert isinstance(g, A.Group) and g.kind == "vector" and len(g.elements) == 3
    assert g.elements[2][0].value == 1.15 and (g.span.line, g.span.col) == (2, 10)
    assert isinstance(off.terms[1], A.Word) and off.terms[1].text == "mm"
    assert [type(t).__name__ for t in at.terms] == ["Word", "Word", "Symbol", "Group", "Word"]
    assert at.terms[3].elements[1][0].value == -6


def test_units_dotted_paths_arrows_lists_over_lines():
    text = ('x {\n  density 1.9e-6 kg/mm^3; moment 3 N*mm\n  case ER -> ER21\n'
            '  strain [0, 0.05,\n     0.10]\n  through landmark talus.centroid\n}\n')
    b = parse_text(text).items[0]
    d, mo, case, strain, thr = b.attrs()
    assert d.terms[1].text == "kg/mm^3" and mo.terms[1].text == "N*mm"
    assert isinstance(case.terms[1], A.Symbol) and case.terms[1].text == "->"
    assert [e[0].value for e in strain.terms[0].elements] == [0, 0.05, 0.10]
    assert thr.terms[1].text == "talus.centroid"


def test_one_line_block_and_empty_block():
    spec = parse_text("protocol P { phase a { hold 1 s } }\nmodel m {}\n")
    p = spec.items[0]
    assert p.blocks()[0].attrs()[0].key == "hold"
    assert spec.items[1].items == []


def test_string_escape():
    s = parse_text('m { title "a \\"quoted\\" word" }').items[0].attrs()[0].terms[0]
    assert s.value == 'a "quoted" word'


@pytest.mark.parametrize("text,line,col,msg", [
    ("bone x {\n  a (1, 2\n}\n", 3, 1, "unexpected '}'"),
    ("bone x {\n  a 1\n", 2, 6, "unexpected end of file"),
    ("bone x { mesh 'a' }\n", 1, 15, "unexpected character"),
    ("bone x {\n  mesh @\n}\n", 2, 8, "unexpected character '@'"),
    ("a b {{\n}\n", 1, 6, "unexpected '{'"),
])
def test_syntax_errors_have_line_and_column(text, line, col, msg):
    with pytest.raises(SpecError) as ei:
        parse_text(text, "s.ankle")
    d = ei.value.diagnostics[0]
    assert (d.line, d.col) == (line, col) and msg in d.message
    assert ei.value.render().startswith(f"s.ankle:{line}:{col}: error:")

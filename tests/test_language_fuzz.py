"""Fuzzing: mutated specs produce clean diagnostics, never another exception.

An internal error must surface as an exception (a bug report), never as a user diagnostic: the
lowering reports only degenerate-geometry exceptions (lower/errors.py) as "geometry failed".
"""
import re
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from anklelang.compiler import check_text
from anklelang.errors import Diagnostic

FIX = Path(__file__).resolve().parent / "fixtures"
BASE = (FIX / "mini.ankle").read_text()
HERE = str(FIX / "fuzz.ankle")
TOKEN = re.compile(r'"[^"\n]*"|#[^\n]*|[A-Za-z_][\w.^/*]*|[+-]?\d+\.?\d*(?:[eE][+-]?\d+)?|->|\s+|.')
TOKENS = TOKEN.findall(BASE)
SOLID = [i for i, t in enumerate(TOKENS) if not t.isspace()]
NUMBERS = [i for i, t in enumerate(TOKENS) if re.fullmatch(r"[+-]?\d+\.?\d*(?:[eE][+-]?\d+)?", t)]
UNITS = ["mm", "m", "N", "N/mm", "deg", "deg/s", "s", "kg/mm^3", "MPa", "rad", "kg", "", "furlong", "N*mm"]
DISGUISED = re.compile(r"geometry failed \((?!ValueError|LinAlgError|QhullError)")
UNIT_POS = [i for i, t in enumerate(TOKENS) if t in {"mm", "N", "N/mm", "deg", "deg/s", "s", "kg/mm^3"}]

mutation = st.one_of(
    st.tuples(st.just("delete"), st.sampled_from(SOLID)),
    st.tuples(st.just("duplicate"), st.sampled_from(SOLID)),
    st.tuples(st.just("swap"), st.sampled_from(SOLID)),
    st.tuples(st.just("number"), st.sampled_from(NUMBERS),
              st.sampled_from(["0", "-1", "1e309", "-0.0", "3.5", "1000000", "7", "-80"])),
    st.tuples(st.just("unit"), st.sampled_from(UNIT_POS), st.sampled_from(UNITS)),
)


def mutate(muts) -> str:
    toks = list(TOKENS)
    for m in muts:
        kind, i = m[0], m[1]
        if kind == "delete":
            toks[i] = ""
        elif kind == "duplicate":
            toks[i] = toks[i] + " " + toks[i]
        elif kind == "swap":
            j = SOLID[(SOLID.index(i) + 1) % len(SOLID)]
            toks[i], toks[j] = toks[j], toks[i]
        else:
            toks[i] = m[2]
    return "".join(toks)


def _assert_clean(text: str, geometry: bool) -> None:
    model, diags = check_text(text, HERE, geometry=geometry)
    assert all(isinstance(d, Diagnostic) for d in diags)
    for d in diags:
        assert d.message and d.severity in ("error", "warning")
        assert not DISGUISED.search(d.message), f"an internal error passed as a diagnostic: {d.message}"
        if d.file == HERE:
            assert d.line >= 1 and d.col >= 1
        d.render({HERE: text.splitlines()})
    if model is None:
        assert geometry is False or any(d.is_error for d in diags)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(mutation, min_size=1, max_size=3))
def test_mutations_give_only_diagnostics(muts):
    _assert_clean(mutate(muts), geometry=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(mutation, min_size=1, max_size=2))
def test_mutations_through_geometry_give_only_diagnostics(muts):
    _assert_clean(mutate(muts), geometry=True)


@settings(max_examples=40, deadline=None)
@given(st.text(alphabet='bone{}()[],;->+"#\n 0123456789.eE-mmN/deg', max_size=80))
def test_random_text_never_crashes(text):
    _assert_clean(text, geometry=False)

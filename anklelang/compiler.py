"""Public API of the compiler: spec file -> checked, lowered `Model`.

Pipeline: parse (parser.py) -> expand includes (includes.py) -> `remove`/`override`
(overrides.py) -> resolve (resolve.py:
schemas, names, units, ranges) -> lower (lower.py: geometry) -> Model.
Every stage adds to one list of diagnostics; errors raise a single SpecError.
"""
from __future__ import annotations

import hashlib
import os

from anklelang import ast as A
from anklelang.errors import Diagnostic, DiagnosticSink, SpecError
from anklelang.model import Model

__all__ = ["compile_file", "compile_text", "parse_file", "check_file", "check_text", "load_items"]


def parse_file(path: str | os.PathLike) -> A.Spec:
    """Parse one spec file into the generic AST (includes are not expanded)."""
    return _parse_one(path)


def _parse_one(path):
    from anklelang.parser import parse_file as parse  # lark only when a spec is parsed (not on a cache hit)

    return parse(path)


def parse_text(text: str, path: str = "<spec>") -> A.Spec:
    from anklelang.parser import parse_text as parse

    return parse(text, path)


def load_items(spec, sink, sources, stack=()):
    """anklelang.includes.load_items (re-exported)."""
    from anklelang.includes import load_items as load

    return load(spec, sink, sources, stack)


def _cached(path) -> tuple[Model, list[Diagnostic]] | None:
    """The cached compilation of the spec file at `path` if it and every file it read are unchanged."""
    from anklelang import ir_cache

    return ir_cache.find_by_files(os.fspath(path))


def _check_spec(spec: A.Spec, *, geometry: bool = True,
                from_file: bool = False) -> tuple[Model | None, list[Diagnostic], dict]:
    """`from_file`: `spec` was parsed from the file spec.file (its cache entry is then also found
    by that file's bytes, without parsing: `ir_cache.find_by_files`)."""
    from anklelang import ir_cache

    sink = DiagnosticSink()
    sources: dict[str, list[str]] = {}
    items, texts = load_items(spec, sink, sources)
    if sink.has_errors:  # an included file that did not parse or could not be read: stop here, since every
        # reference to its blocks would be reported again as "unknown protocol ..." (one U+2212 minus sign in
        # an included protocols file gave 20 such errors, the cause 12th among them)
        return None, sorted(sink.items, key=lambda d: (d.file != spec.file, d.file, d.line, d.col)), sources
    cache_key = ir_cache.key(spec.file, texts) if geometry and not sink.has_errors else None
    hit = ir_cache.load(cache_key) if cache_key else None
    if hit is not None:  # the same texts, compiler and meshes/data compiled before: its IR and warnings
        if from_file:
            ir_cache.store_index(spec.file, cache_key, sources)
        return hit[0], hit[1], sources
    from anklelang.lower import lower
    from anklelang.overrides import apply_edits
    from anklelang.resolve import resolve

    items = apply_edits(items, sink)
    res = resolve(items, sink)
    if not res.bones and not sink.has_errors:
        sink.error("the spec defines no bones", A.Span(spec.file, 1, 1),
                   "a model needs `bone NAME { mesh \"...\" }` blocks, one of them 'ground' "
                   "(is the file empty, or did you mean to include another one?)")
    model = None
    if geometry and not sink.has_errors:
        digest = hashlib.sha256("\0".join(texts).encode()).hexdigest()
        model = lower(res, sink, source_file=spec.file, source_hash=digest)
    diags = sorted(sink.items, key=lambda d: (d.file != spec.file, d.file, d.line, d.col))
    if cache_key and model is not None and not any(d.is_error for d in diags):
        ir_cache.store(cache_key, model, diags)
        if from_file:
            ir_cache.store_index(spec.file, cache_key, sources)
    return model, diags, sources


def check_text(text: str, path: str = "<spec>", *, geometry: bool = True) -> tuple[Model | None, list[Diagnostic]]:
    """(Model or None, diagnostics) without raising for spec mistakes."""
    try:
        spec = parse_text(text, path)
    except SpecError as exc:
        return None, exc.diagnostics
    model, diags, _ = _check_spec(spec, geometry=geometry)
    return (model if not any(d.is_error for d in diags) else None), diags


def check_file(path: str | os.PathLike, *, geometry: bool = True) -> tuple[Model | None, list[Diagnostic]]:
    """(Model or None, diagnostics): errors and warnings, without raising for spec mistakes."""
    hit = _cached(path) if geometry else None
    if hit is not None:
        return hit[0], list(hit[1])
    try:
        spec = _parse_one(path)
    except SpecError as exc:
        return None, exc.diagnostics
    model, diags, _ = _check_spec(spec, geometry=geometry, from_file=True)
    return (model if not any(d.is_error for d in diags) else None), diags


def _compile(spec: A.Spec, from_file: bool = False) -> Model:
    model, diags, sources = _check_spec(spec, from_file=from_file)
    if model is None or any(d.is_error for d in diags):
        raise SpecError(diags, sources)
    return model


def compile_text(text: str, path: str = "<spec>") -> Model:
    """Compile spec text (relative paths resolve against `path`'s directory); raise SpecError."""
    spec = parse_text(text, os.path.abspath(path) if path != "<spec>" else path)
    return _compile(spec)


def compile_file(path: str | os.PathLike) -> Model:
    """Compile a spec file to the IR; raise SpecError listing every problem."""
    return compile_file_warned(path)[0]


def compile_file_warned(path: str | os.PathLike) -> tuple[Model, list[str]]:
    """compile_file, and the spec's warnings one line each (`FILE:LINE:COL: MESSAGE (hint: ...)`) for the
    commands that compile and then simulate: `anklec check` printed them, `anklec run` did not, so a spec
    whose recordings no case reads (or an attribute that changes nothing) ran without a word.  One
    compilation (or cache lookup) gives both."""
    hit = _cached(path)
    if hit is not None:  # cached only without errors
        model, diags = hit
    else:
        model, diags, sources = _check_spec(_parse_one(path), from_file=True)
        if model is None or any(d.is_error for d in diags):
            raise SpecError(diags, sources)
    return model, [f"{f'{d.file}:{d.line}:{d.col}' if d.line else d.file}: {d.message}"
                   + (f" (hint: {d.hint})" if d.hint else "") for d in diags if not d.is_error]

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
from anklelang.includes import load_items
from anklelang.model import Model
from anklelang.parser import parse_file as _parse_one
from anklelang.parser import parse_text

__all__ = ["compile_file", "compile_text", "parse_file", "check_file", "check_text", "load_items"]


def parse_file(path: str | os.PathLike) -> A.Spec:
    """Parse one spec file into the generic AST (includes are not expanded)."""
    return _parse_one(path)


def _check_spec(spec: A.Spec, *, geometry: bool = True) -> tuple[Model | None, list[Diagnostic], dict]:
    from anklelang import ir_cache

    sink = DiagnosticSink()
    sources: dict[str, list[str]] = {}
    items, texts = load_items(spec, sink, sources)
    cache_key = ir_cache.key(spec.file, texts) if geometry and not sink.has_errors else None
    hit = ir_cache.load(cache_key) if cache_key else None
    if hit is not None:  # the same texts, compiler and meshes/data compiled before: its IR and warnings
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
    try:
        spec = _parse_one(path)
    except SpecError as exc:
        return None, exc.diagnostics
    model, diags, _ = _check_spec(spec, geometry=geometry)
    return (model if not any(d.is_error for d in diags) else None), diags


def _compile(spec: A.Spec) -> Model:
    model, diags, sources = _check_spec(spec)
    if model is None or any(d.is_error for d in diags):
        raise SpecError(diags, sources)
    return model


def compile_text(text: str, path: str = "<spec>") -> Model:
    """Compile spec text (relative paths resolve against `path`'s directory); raise SpecError."""
    spec = parse_text(text, os.path.abspath(path) if path != "<spec>" else path)
    return _compile(spec)


def compile_file(path: str | os.PathLike) -> Model:
    """Compile a spec file to the IR; raise SpecError listing every problem."""
    return _compile(_parse_one(path))

"""Public API of the compiler: spec file -> checked, lowered `Model`.

Pipeline: parse (parser.py) -> expand includes (here) -> `remove`/`override`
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
from anklelang.parser import parse_file as _parse_one
from anklelang.parser import parse_text

__all__ = ["compile_file", "compile_text", "parse_file", "check_file", "check_text", "load_items"]


def parse_file(path: str | os.PathLike) -> A.Spec:
    """Parse one spec file into the generic AST (includes are not expanded)."""
    return _parse_one(path)


def load_items(spec: A.Spec, sink: DiagnosticSink, sources: dict[str, list[str]],
               stack: tuple[str, ...] = ()) -> tuple[list[A.Item], list[str]]:
    """The spec's items with `include "file"` replaced by that file's items (recursively).

    Returns (items, texts-in-order) for the source hash.  Missing files and cycles are errors.
    """
    sources.setdefault(spec.file, spec.text.splitlines())
    items: list[A.Item] = []
    texts = [spec.text]
    here = os.path.abspath(spec.file) if os.path.isabs(spec.file) else spec.file
    for item in spec.items:
        if not (isinstance(item, A.Attr) and item.key == "include"):
            items.append(item)
            continue
        if len(item.terms) != 1 or not isinstance(item.terms[0], A.String):
            sink.error("'include' takes one file path in double quotes", item.span)
            continue
        rel = item.terms[0].value
        base = os.path.dirname(here) if os.path.isabs(here) else os.getcwd()
        target = os.path.normpath(rel if os.path.isabs(rel) else os.path.join(base, rel))
        if target in stack + (here,):
            chain = " -> ".join(os.path.basename(p) for p in stack + (here, target))
            sink.error(f"include cycle: {chain}", item.terms[0].span)
            continue
        if not rel:
            sink.error("'include' needs a file path, got an empty string", item.terms[0].span)
            continue
        if os.path.isdir(target):
            sink.error(f"included path is a directory, not a spec file: {target}", item.terms[0].span,
                       "include each .ankle file by name")
            continue
        if not os.path.isfile(target):
            sink.error(f"included file not found: {target}", item.terms[0].span)
            continue
        if not target.endswith(".ankle"):
            sink.error(f"included file is not a .ankle spec: {target}", item.terms[0].span,
                       "only .ankle files can be included; meshes go in `bone NAME { mesh \"...\" }` "
                       "and recordings in `data NAME { file \"...\" }`")
            continue
        try:
            sub = _parse_one(target)
        except SpecError as exc:
            for d in exc.diagnostics:
                if d.line == 0 and d.file == target:  # unreadable file: say so at the include statement
                    d = Diagnostic(d.severity, f"{d.message.replace('spec file', 'included file')}: {target}",
                                   spec.file, item.terms[0].span.line, item.terms[0].span.col, d.hint)
                sink.items.append(d)
            sources.update(exc.sources)
            continue
        sub_items, sub_texts = load_items(sub, sink, sources, stack + (here,))
        items.extend(sub_items)
        texts.extend(sub_texts)
    return items, texts


def _check_spec(spec: A.Spec, *, geometry: bool = True) -> tuple[Model | None, list[Diagnostic], dict]:
    from anklelang.lower import lower
    from anklelang.overrides import apply_edits
    from anklelang.resolve import resolve

    sink = DiagnosticSink()
    sources: dict[str, list[str]] = {}
    items, texts = load_items(spec, sink, sources)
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

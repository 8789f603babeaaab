"""`include "file"`: the one place an include statement is resolved and expanded.

`include_target` finds and checks the file one include statement names (relative to the
including file; missing, directory, not .ankle, empty, cycle: a diagnostic).  On top of it,
`load_items` expands includes into AST items (what the compiler resolves) and
`inline_text` expands them as text, keeping every comment and the layout, with relative
file paths rewritten for the folder the text will be written to (what the diagnosis
writes as a new spec).  Both therefore accept exactly the same includes.
"""
from __future__ import annotations

import os
from pathlib import Path

from anklelang import ast as A
from anklelang.errors import Diagnostic, DiagnosticSink, SpecError
from anklelang.parser import parse_file as _parse_one
from anklelang.parser import parse_text

PATH_KEYS = ("mesh", "file")  # attributes whose string is a file path relative to its spec file


def _here(spec_file: str) -> str:
    return os.path.abspath(spec_file) if os.path.isabs(spec_file) else spec_file


def include_target(item: A.Attr, spec_file: str, stack: tuple[str, ...], sink: DiagnosticSink,
                   included: dict[str, A.Span] | None = None) -> str | None:
    """The spec file an `include` statement names (absolute, normalised), or None after a diagnostic.

    `included` (target -> the include statement that brought it in) spans the whole expansion: a file
    included twice would define each of its blocks twice (the second, "duplicate bone", pointed at the
    included file itself, where nothing is wrong)."""
    if len(item.terms) != 1 or not isinstance(item.terms[0], A.String):
        sink.error("'include' takes one file path in double quotes", item.span)
        return None
    here = _here(spec_file)
    rel = item.terms[0].value
    base = os.path.dirname(here) if os.path.isabs(here) else os.getcwd()
    target = os.path.normpath(rel if os.path.isabs(rel) else os.path.join(base, rel))
    sp = item.terms[0].span
    if target in stack + (here,):
        chain = " -> ".join(os.path.basename(p) for p in stack + (here, target))
        sink.error(f"include cycle: {chain}", sp)
    elif not rel:
        sink.error("'include' needs a file path, got an empty string", sp)
    elif os.path.isdir(target):
        sink.error(f"included path is a directory, not a spec file: {target}", sp, "include each .ankle file by name")
    elif not os.path.isfile(target):
        sink.error(f"included file not found: {target}", sp)
    elif not target.endswith(".ankle"):
        sink.error(f"included file is not a .ankle spec: {target}", sp,
                   "only .ankle files can be included; meshes go in `bone NAME { mesh \"...\" }` "
                   "and recordings in `data NAME { file \"...\" }`")
    elif included is not None and target in included:
        first = included[target]
        sink.error(f"{os.path.basename(target)} is included twice: its blocks would be defined twice", sp,
                   f"it is already included at {os.path.basename(first.file)}:{first.line}; drop this include")
    else:
        if included is not None:
            included[target] = sp
        return target
    return None


def _parse_included(target: str, item: A.Attr, spec_file: str, sink: DiagnosticSink,
                    sources: dict[str, list[str]]) -> A.Spec | None:
    try:
        return _parse_one(target)
    except SpecError as exc:
        for d in exc.diagnostics:
            if d.line == 0 and d.file == target:  # unreadable file: say so at the include statement
                d = Diagnostic(d.severity, f"{d.message.replace('spec file', 'included file')}: {target}",
                               spec_file, item.terms[0].span.line, item.terms[0].span.col, d.hint)
            sink.items.append(d)
        sources.update(exc.sources)
        return None


def load_items(spec: A.Spec, sink: DiagnosticSink, sources: dict[str, list[str]],
               stack: tuple[str, ...] = (), included: dict[str, A.Span] | None = None
               ) -> tuple[list[A.Item], list[str]]:
    """The spec's items with `include "file"` replaced by that file's items (recursively).

    Returns (items, texts-in-order) for the source hash.  Missing files and cycles are errors.
    """
    sources.setdefault(spec.file, spec.text.splitlines())
    included = {} if included is None else included
    items: list[A.Item] = []
    texts = [spec.text]
    for item in spec.items:
        if not (isinstance(item, A.Attr) and item.key == "include"):
            items.append(item)
            continue
        target = include_target(item, spec.file, stack, sink, included)
        sub = None if target is None else _parse_included(target, item, spec.file, sink, sources)
        if sub is None:
            continue
        sub_items, sub_texts = load_items(sub, sink, sources, stack + (_here(spec.file),), included)
        items.extend(sub_items)
        texts.extend(sub_texts)
    return items, texts


def inline_text(path: str | os.PathLike, target_dir: str | os.PathLike, _stack: tuple[str, ...] = (),
                _included: dict[str, A.Span] | None = None) -> str:
    """The spec at `path` as text with every include inlined (between `# ---- begin/end include`
    comments) and `mesh`/`file` paths relative to `target_dir`; SpecError for a bad include."""
    path = os.path.abspath(os.fspath(path))
    text = Path(path).read_text(encoding="utf-8")
    if not text.endswith("\n"):
        text += "\n"
    spec = parse_text(text, path)
    starts = [0]
    for line in text.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))

    def at(span_line: int, col: int) -> int:
        return starts[span_line - 1] + col - 1

    edits: list[tuple[int, int, str]] = []
    sink = DiagnosticSink()
    included = {} if _included is None else _included

    def visit(items):
        for it in items:
            if isinstance(it, A.Block):
                visit(it.items)
                continue
            if not it.terms or not isinstance(it.terms[0], A.String):
                continue
            s = it.terms[0]
            end = at(s.span.end_line, s.span.end_col)
            if it.key == "include":
                target = include_target(it, path, _stack, sink, included)
                if target is not None:
                    inner = inline_text(target, target_dir, _stack + (path,), included)
                    edits.append((at(it.span.line, it.span.col), end, f"# ---- begin include {s.value} ----\n"
                                                                      f"{inner}# ---- end include {s.value} ----"))
            elif it.key in PATH_KEYS:
                full = os.path.normpath(os.path.join(os.path.dirname(path), s.value))
                rel = os.path.relpath(full, os.path.abspath(os.fspath(target_dir)))
                edits.append((at(s.span.line, s.span.col), end, '"' + rel.replace(os.sep, "/") + '"'))

    visit(spec.items)
    if sink.has_errors:
        raise SpecError(sink.items, {path: text.splitlines()})
    for start, end, new in sorted(edits, key=lambda e: -e[0]):
        text = text[:start] + new + text[end:]
    return text

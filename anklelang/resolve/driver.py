"""The resolver's driver: read every block through its schema, then run the cross-reference checks."""
from __future__ import annotations

import os

from anklelang import ast as A
from anklelang.errors import DiagnosticSink, did_you_mean
from anklelang.resolve.checks import _check_references
from anklelang import kinds as K
from anklelang.resolve.decls import ProtocolDecl, Resolved
from anklelang.resolve.protocol_readers import _study_option
from anklelang.resolve.readers import _Ctx
from anklelang.resolve.schemas import repeatable, required, schema, table_of, top_kinds
from anklelang.schema import Bad, Terms


def resolve(items: list[A.Item], sink: DiagnosticSink) -> Resolved:
    """Read every block through its schema, then check cross-references."""
    res = Resolved(K.new_decl("model"), K.new_decl("defaults"))
    ctx = _Ctx(sink, res, os.getcwd())
    seen_model = None
    for item in items:
        if isinstance(item, A.Attr):
            if item.key == "include":
                continue  # expanded by the compiler before resolution
            form = {"defaults": "defaults { ... }", "override": "override KIND NAME { ... }"}.get(
                item.key, f"{item.key} NAME {{ ... }}")
            hint = (f"'{item.key}' is a block: {form}" if item.key in top_kinds() else
                    did_you_mean(item.key, top_kinds()) or "top-level statements are blocks: bone NAME { ... }")
            sink.error(f"unexpected attribute '{item.key}' at top level", item.span, hint)
            continue
        kind = item.kind
        if kind == "model":
            if seen_model is not None:  # overrides.apply_edits reports this first; kept as a guard
                sink.error("duplicate 'model' block", item.span,
                           f"first defined at line {seen_model.line}; a spec has one model: change an included "
                           "one with `override model NAME [as NEW_NAME] { ... }`")
                continue
            seen_model = item.span
            res.model.name, res.model.span = item.name or "model", item.span
            _read_block(ctx, item, res.model, "model", needs_name=False)
        elif kind == "defaults":
            _read_block(ctx, item, res.defaults, "defaults", needs_name=False, no_name=True)
        elif kind in K.NAMED:
            if not item.name:
                sink.error(f"'{kind}' block needs a name: {kind} NAME {{ ... }}", item.span)
                continue
            if "." in item.name:  # `all ligaments.toe` would expand to ligament.A.b.toe, a path of 4 parts
                sink.error(f"{kind} name '{item.name}' contains '.'", item.name_span,
                           f"'.' separates the parts of paths such as {kind}.NAME.FIELD and BONE.LANDMARK; "
                           f"write e.g. '{item.name.replace('.', '_')}'")
                continue
            table = getattr(res, table_of(kind))
            if kind == "rate_dependence" and table:
                first = next(iter(table.values())).span
                sink.error("a spec has at most one 'rate_dependence' block", item.span,
                           f"the first is at {os.path.basename(first.file)}:{first.line}; change it with "
                           f"`override rate_dependence {next(iter(table))} {{ ... }}`")
                continue
            if item.name in table:
                first = table[item.name].span
                sink.error(f"duplicate {kind} '{item.name}'", item.name_span,
                           f"first defined at {os.path.basename(first.file)}:{first.line}")
                continue
            obj = K.new_decl(kind, item.name, item.name_span)
            obj.overridden = getattr(item, "overridden", {}) or {}  # set by overrides.merge_block
            obj.defined_at = getattr(item, "defined_at", None)
            table[item.name] = obj
            n_before = len(sink.items)
            _read_block(ctx, item, obj, kind)
            if kind == "protocol":  # a statement that failed to read leaves the protocol incomplete
                obj.read_errors = any(d.is_error for d in sink.items[n_before:])
        else:
            hint = "a phase goes inside a protocol block" if kind == "phase" else did_you_mean(kind, top_kinds())
            if kind in ("include", "remove"):
                hint = f"'{kind}' is a statement, not a block: write it without '{{ }}'"
            sink.error(f"unknown block kind '{kind}'" if kind != "phase" else "a 'phase' outside a protocol",
                       item.span, hint)
    _check_references(res, sink)
    return res


def _read_block(ctx: _Ctx, block: A.Block, obj, kind: str, needs_name=True, no_name=False) -> None:
    sink = ctx.sink
    if block.header:
        sink.error(f"unexpected {_describe(block.header[0])} in the '{kind}' header", block.header[0].span,
                   f"a block header is `{kind} NAME {{`")
    if no_name and block.name:
        sink.error(f"'{kind}' takes no name", block.name_span)
    readers = schema(kind)
    seen: dict[str, A.Span] = {}
    # what the checks between attributes need: where each value is written, and which attributes could not be
    # read (reported at their line already: a check that depends on one says nothing more)
    written: dict[str, A.Span] = obj.__dict__.setdefault("written", {})
    unread: set[str] = obj.__dict__.setdefault("unread", set())
    for item in block.items:
        if isinstance(item, A.Block):
            if kind == "protocol" and item.kind == "phase":
                _read_phase(ctx, obj, item)
            else:
                sink.error(f"a '{item.kind}' block cannot appear inside '{kind}'", item.span,
                           "phases go inside protocols" if item.kind != "phase" else "")
            continue
        reader = readers.get(item.key)
        if reader is None:
            allowed = tuple(readers)
            if kind == "study":
                reader = _study_option
            else:
                hint = did_you_mean(item.key, allowed) or f"allowed: {', '.join(allowed)}"
                if kind == "protocol" and item.key in schema("phase"):
                    hint = f"'{item.key}' goes inside a phase: phase NAME {{ {item.key} ... }}"
                sink.error(f"unknown attribute '{item.key}' in {kind}" + (f" '{block.name}'" if block.name else ""),
                           item.span, hint)
                continue
        if item.key in seen and not repeatable(kind, item.key):
            sink.error(f"duplicate attribute '{item.key}' in {kind}" + (f" '{block.name}'" if block.name else ""),
                       item.span, f"first given at line {seen[item.key].line}")
            continue
        seen[item.key] = item.span
        written.setdefault(item.key, item.terms[0].span if item.terms else item.span)
        t = Terms(item.terms, item.span, item.key)
        try:
            reader(ctx, obj, t, item)
            t.end()
        except Bad as b:
            unread.add(item.key)
            sink.error(b.message, b.span, b.hint)
    for req in required(kind):
        if req not in seen:
            unread.add(req)
            sink.error(f"{kind} '{block.name}' is missing '{req}'", block.name_span or block.span)
    _check_replaced_lines(ctx, block, kind, readers)


def _check_replaced_lines(ctx: _Ctx, block: A.Block, kind: str, readers) -> None:
    """A line an `override` replaced is never used, but a value that is wrong as written (`fibers -20` in a base
    file whose variant overrides it) is still a mistake in that file: the reader's own error is reported at
    the line, saying which override replaces it.  Warnings and checks between attributes are the used
    values' business, so only the reader's errors are kept."""
    for key, lines in (getattr(block, "replaced", {}) or {}).items():
        reader = readers.get(key)
        over = (getattr(block, "overridden", {}) or {}).get(key) or []
        if reader is None or not over:
            continue
        where = f"{os.path.basename(over[-1].span.file)}:{over[-1].span.line}"
        for item in lines:
            scratch = DiagnosticSink()
            t = Terms(item.terms, item.span, item.key)
            try:
                reader(_Ctx(scratch, ctx.res, ctx.base_dir), K.new_decl(kind, block.name, block.name_span), t, item)
                t.end()
            except Bad as b:
                ctx.sink.error(f"{b.message} (a line the override at {where} replaces)", b.span,
                               b.hint or "correct the value or delete the line: the override's value is the one used")
                continue
            for d in scratch.items:
                if d.is_error:
                    ctx.sink.error(f"{d.message} (a line the override at {where} replaces)",
                                   A.Span(d.file, d.line, d.col), d.hint)


def _read_phase(ctx: _Ctx, proto: ProtocolDecl, block: A.Block) -> None:
    if not block.name:
        ctx.sink.error("'phase' needs a name: phase NAME { ... }", block.span)
        return
    if any(p.name == block.name for p in proto.phases):
        ctx.sink.error(f"duplicate phase '{block.name}' in protocol '{proto.name}'", block.name_span)
        return
    ph = K.new_decl("phase", block.name, block.name_span)
    proto.phases.append(ph)
    _read_block(ctx, block, ph, "phase")


def _describe(t: A.Term) -> str:
    from anklelang.schema import describe
    return describe(t)

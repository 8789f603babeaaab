"""`remove` and `override`: edit included blocks instead of copying them.

Runs on the include-expanded item list, before resolution, so the resolver sees one
ordinary spec.  Statements:

* `remove KIND NAME`, `remove KIND A, B`, `remove KIND *` — drop named blocks.  Refused
  (at the statement) when a block that stays still refers to a removed one.
* `override KIND NAME { ATTR ...; phase P { ... } }` — the attributes it names replace
  every line of that attribute in the block (others are kept); a nested `phase P`
  replaces that phase whole.  Works for `override model NAME { title "..." }` too.
* A `model` block in the top file takes precedence over the one of an included file:
  its name replaces the included name and the attributes it names replace those lines.
"""
from __future__ import annotations

import os
from dataclasses import replace

from anklelang import ast as A
from anklelang.errors import DiagnosticSink, did_you_mean
from anklelang.references import references

EDITABLE = ("material", "bone", "site", "ligament", "iom", "cartilage", "contact", "protocol", "data", "study")
USAGE_REMOVE = "write `remove KIND NAME`, `remove KIND A, B` or `remove KIND *`"
USAGE_OVERRIDE = "write `override KIND NAME { ATTRIBUTE ... }`"


def _where(span: A.Span) -> str:
    return f"{os.path.basename(span.file)}:{span.line}"


def apply_edits(items: list[A.Item], sink: DiagnosticSink, top_file: str) -> list[A.Item]:
    """`items` with the model precedence, every `override` and every `remove` applied."""
    items = _merge_models(items, sink, top_file)
    edits = [i for i in items if _is_remove(i) or _is_override(i)]
    if not edits:
        return items
    blocks = [i for i in items if not (_is_remove(i) or _is_override(i))]
    removed: dict[tuple[str, str], A.Span] = {}
    for edit in edits:
        if _is_override(edit):
            blocks = _override(edit, blocks, removed, sink)
        else:
            _remove(edit, blocks, removed, sink)
    kept = [b for b in blocks if not (isinstance(b, A.Block) and (b.kind, b.name) in removed)]
    _check_still_used(kept, removed, sink)
    return kept


def _is_remove(item: A.Item) -> bool:
    return isinstance(item, A.Attr) and item.key == "remove"


def _is_override(item: A.Item) -> bool:
    return isinstance(item, A.Block) and item.kind == "override"


def _named(blocks: list[A.Item], kind: str) -> dict[str, A.Block]:
    out: dict[str, A.Block] = {}
    for b in blocks:
        if isinstance(b, A.Block) and b.kind == kind and b.name and b.name not in out:
            out[b.name] = b
    return out


def _kind_word(term, span: A.Span, sink: DiagnosticSink, usage: str, allow_model: bool) -> str | None:
    if not isinstance(term, A.Word):
        sink.error("expected a block kind (cartilage, site, ligament, ...)", getattr(term, "span", span), usage)
        return None
    kinds = EDITABLE + (("model",) if allow_model else ())
    if term.text not in kinds:
        plural = term.text.rstrip("s") if term.text.rstrip("s") in kinds else None
        hint = (f"the kind is singular: '{plural}'" if plural else did_you_mean(term.text, kinds)
                or f"kinds: {', '.join(kinds)}")
        if term.text in ("model", "defaults"):
            hint = "a spec always has its model and defaults; change them with `override model NAME { ... }`" \
                if term.text == "model" else "a later 'defaults' block sets the values it names"
        sink.error(f"cannot {'override' if allow_model else 'remove'} '{term.text}' blocks", term.span, hint)
        return None
    return term.text


# ---- remove ---------------------------------------------------------------------------
def _remove(stmt: A.Attr, blocks, removed, sink: DiagnosticSink) -> None:
    if not stmt.terms:
        sink.error("'remove' needs a block kind and a name", stmt.span, USAGE_REMOVE)
        return
    kind = _kind_word(stmt.terms[0], stmt.span, sink, USAGE_REMOVE, allow_model=False)
    if kind is None:
        return
    names = stmt.terms[1:]
    if not names:
        sink.error(f"'remove {kind}' needs a name or '*'", stmt.terms[0].span, USAGE_REMOVE)
        return
    table = _named(blocks, kind)
    if len(names) == 1 and isinstance(names[0], A.Symbol) and names[0].text == "*":
        live = [n for n in table if (kind, n) not in removed]
        if not live:
            sink.warning(f"'remove {kind} *': there is no {kind} block left to remove", names[0].span)
        for n in live:
            removed[(kind, n)] = names[0].span
        return
    for i, term in enumerate(names):
        if isinstance(term, A.Symbol) and term.text == "," and 0 < i < len(names) - 1:
            continue
        if not isinstance(term, A.Word) or (i % 2 == 1):
            sink.error(f"unexpected {_describe(term)} in 'remove'", term.span, USAGE_REMOVE)
            return
        if term.text not in table:
            sink.error(f"no {kind} '{term.text}' to remove", term.span,
                       did_you_mean(term.text, table) or (f"{kind} blocks: {', '.join(table)}" if table
                                                          else f"the spec has no {kind} block"))
        elif (kind, term.text) in removed:
            sink.error(f"{kind} '{term.text}' is already removed", term.span,
                       f"removed at {_where(removed[(kind, term.text)])}")
        else:
            removed[(kind, term.text)] = term.span


def _describe(t) -> str:
    from anklelang.schema import describe
    return describe(t)


def _check_still_used(kept: list[A.Item], removed, sink: DiagnosticSink) -> None:
    """A removed block that a kept block refers to: an error at the `remove` statement."""
    users: dict[tuple[str, str], list[tuple[A.Block, A.Span]]] = {}
    for b in kept:
        if isinstance(b, A.Block):
            for kind, name, span in references(b):
                if (kind, name) in removed:
                    users.setdefault((kind, name), []).append((b, span))
    for (kind, name), who in users.items():
        block, span = who[0]
        owner = f"{block.kind} '{block.name}'" if block.name else f"'{block.kind}'"
        more = f" (and {len(who) - 1} more)" if len(who) > 1 else ""
        sink.error(f"cannot remove {kind} '{name}': {owner} still uses it at {_where(span)}{more}",
                   removed[(kind, name)], f"remove or override {owner} too")


# ---- override -------------------------------------------------------------------------
def _override(ov: A.Block, blocks: list[A.Item], removed, sink: DiagnosticSink) -> list[A.Item]:
    if ov.name is None:
        sink.error("'override' needs a block kind and a name", ov.span, USAGE_OVERRIDE)
        return blocks
    kind = _kind_word(A.Word(ov.name, ov.name_span), ov.span, sink, USAGE_OVERRIDE, allow_model=True)
    if kind is None:
        return blocks
    if not ov.header or not isinstance(ov.header[0], A.Word):
        sink.error(f"'override {kind}' needs the name of the {kind} to change", ov.name_span, USAGE_OVERRIDE)
        return blocks
    name_word = ov.header[0]
    if len(ov.header) > 1:
        sink.error(f"unexpected {_describe(ov.header[1])} in the 'override' header", ov.header[1].span,
                   USAGE_OVERRIDE)
        return blocks
    table = _named(blocks, kind)
    if kind == "model":
        table = {b.name or "model": b for b in blocks if isinstance(b, A.Block) and b.kind == "model"}
    target = table.get(name_word.text)
    if target is None:
        sink.error(f"no {kind} '{name_word.text}' to override", name_word.span,
                   did_you_mean(name_word.text, table) or (f"{kind} blocks: {', '.join(table)}" if table
                                                           else f"the spec has no {kind} block"))
        return blocks
    if (kind, name_word.text) in removed:
        sink.error(f"{kind} '{name_word.text}' is removed; it cannot be overridden", name_word.span,
                   f"removed at {_where(removed[(kind, name_word.text)])}")
        return blocks
    merged = merge_block(target, ov.items, sink)
    return [merged if b is target else b for b in blocks]


def merge_block(target: A.Block, edits: list[A.Item], sink: DiagnosticSink | None = None,
                name: str | None = None, name_span: A.Span | None = None) -> A.Block:
    """`target` with each attribute key in `edits` replaced (in place) and nested blocks swapped."""
    items = list(target.items)
    by_key: dict[str, list[A.Attr]] = {}
    for e in edits:
        if isinstance(e, A.Attr):
            by_key.setdefault(e.key, []).append(e)
    for key, new in by_key.items():
        at = next((i for i, x in enumerate(items) if isinstance(x, A.Attr) and x.key == key), len(items))
        items = [x for x in items if not (isinstance(x, A.Attr) and x.key == key)]
        items[at:at] = new
    for e in edits:
        if not isinstance(e, A.Block):
            continue
        same = [i for i, x in enumerate(items) if isinstance(x, A.Block) and x.kind == e.kind and x.name == e.name]
        if same:
            items[same[0]] = e
        elif sink is not None:
            names = [x.name for x in items if isinstance(x, A.Block) and x.kind == e.kind and x.name]
            sink.error(f"{target.kind} '{target.name}' has no {e.kind} '{e.name}' to override",
                       e.name_span or e.span, did_you_mean(e.name or "", names)
                       or (f"its {e.kind}s: {', '.join(names)}" if names else ""))
    return replace(target, items=items, name=name if name is not None else target.name,
                   name_span=name_span if name_span is not None else target.name_span)


# ---- model precedence -----------------------------------------------------------------
def _merge_models(items: list[A.Item], sink: DiagnosticSink, top_file: str) -> list[A.Item]:
    models = [i for i in items if isinstance(i, A.Block) and i.kind == "model"]
    if len(models) < 2:
        return items
    top = [m for m in models if m.span.file == top_file]
    included = [m for m in models if m.span.file != top_file]
    hint = ("a spec has one model; to change an included model write `override model NAME { title \"...\" }`, "
            "or give the top file its own `model` block (it takes precedence over the included one)")
    drop: set[int] = set()
    for extra in included[1:] + top[1:]:
        first = included[0] if extra in included else top[0]
        sink.error(f"second 'model' block '{extra.name or 'model'}' (the first, '{first.name or 'model'}', "
                   f"is at {_where(first.span)})", extra.span, hint)
        drop.add(id(extra))
    if top and included:
        mine, base = top[0], included[0]
        merged = merge_block(base, mine.items, None, name=mine.name or base.name, name_span=mine.name_span)
        merged = replace(merged, span=mine.span, header=mine.header)
        out = []
        for i in items:
            if i is base or id(i) in drop:
                continue
            out.append(merged if i is mine else i)
        return out
    return [i for i in items if id(i) not in drop]

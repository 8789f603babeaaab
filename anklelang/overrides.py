"""`remove` and `override`: edit included blocks instead of copying them.

Runs on the include-expanded item list, before resolution, so the resolver sees one
ordinary spec.  Statements:

* `remove KIND NAME`, `remove KIND A, B`, `remove KIND *` — drop named blocks;
  `remove cartilage of contact NAME` drops the layers that contact uses (it becomes bony).  Refused
  (at the statement) when a block that stays still refers to a removed one.
* `override KIND NAME { ATTR ...; phase P { ... } }` — the attributes it names replace
  every line of that attribute in the block (others are kept); a nested `phase P`
  replaces that phase whole.
* `override model NAME [as NEW_NAME] { title "..." }` retitles (and renames) the model;
  a second `model` block is an error whose hint says so.  Edits do not depend on which
  file they are written in, so a flattened spec (diagnose/spec_edit.flatten) means the same.
"""
from __future__ import annotations

import os
from dataclasses import replace

from anklelang import ast as A
from anklelang import kinds as K
from anklelang.errors import DiagnosticSink, did_you_mean
from anklelang.printer import terms_text
from anklelang.references import references

EDITABLE = tuple(K.NAMED)  # every named block kind (kinds.py)
USAGE_REMOVE = ("write `remove KIND NAME`, `remove KIND A, B`, `remove KIND *` "
                "or `remove cartilage of contact NAME`")
USAGE_OVERRIDE = "write `override KIND NAME { ATTRIBUTE ... }`"


def _where(span: A.Span) -> str:
    return f"{os.path.basename(span.file)}:{span.line}"


def apply_edits(items: list[A.Item], sink: DiagnosticSink) -> list[A.Item]:
    """`items` with every `override` and `remove` applied, in the order written."""
    items = _one_model(items, sink)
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
    refused = _check_still_used(kept, removed, sink)
    if refused:  # keep what could not be removed: its users would only add "unknown ..." errors
        kept = [b for b in blocks if not (isinstance(b, A.Block) and (b.kind, b.name) in removed
                                          and (b.kind, b.name) not in refused)]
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
    if kind == "cartilage" and isinstance(names[0], A.Word) and names[0].text == "of":
        _remove_contact_layers(stmt, names, blocks, table, removed, sink)
        return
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


def _first_word(block: A.Block, key: str) -> str | None:
    a = next((x for x in block.attrs() if x.key == key), None)
    return a.terms[0].text if a is not None and a.terms and isinstance(a.terms[0], A.Word) else None


def _remove_contact_layers(stmt: A.Attr, names, blocks, layers: dict[str, A.Block], removed, sink) -> None:
    """`remove cartilage of contact NAME`: the layers that contact uses (its bones facing each other)."""
    usage = "write `remove cartilage of contact NAME`"
    if len(names) != 3 or not all(isinstance(t, A.Word) for t in names[1:]) or names[1].text != "contact":
        sink.error("expected `of contact NAME` after 'remove cartilage'", names[-1].span, usage)
        return
    word = names[2]
    contacts = _named(blocks, "contact")
    contact = contacts.get(word.text)
    if contact is None:
        sink.error(f"no contact '{word.text}'", word.span,
                   did_you_mean(word.text, contacts) or f"contacts: {', '.join(contacts) or 'none'}")
        return
    between = next((a for a in contact.attrs() if a.key == "between"), None)
    pair = {t.text for t in between.terms if isinstance(t, A.Word)} if between is not None else set()
    mine = [n for n, b in layers.items() if {_first_word(b, "bone"), _first_word(b, "facing")} == pair
            and (("cartilage", n) not in removed)]
    if not mine:
        sink.warning(f"contact '{word.text}' uses no cartilage layer (it is already bony)", word.span)
    for n in mine:
        removed[("cartilage", n)] = word.span


def _describe(t) -> str:
    from anklelang.schema import describe
    return describe(t)


def _check_still_used(kept: list[A.Item], removed, sink: DiagnosticSink) -> set[tuple[str, str]]:
    """A removed block that a kept block refers to: an error at the `remove` statement (returns those)."""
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
    return set(users)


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
    name_word, new_name = ov.header[0], None
    rest = ov.header[1:]
    if kind == "model" and len(rest) == 2 and isinstance(rest[0], A.Word) and rest[0].text == "as" \
            and isinstance(rest[1], A.Word):
        new_name = rest[1]
    elif rest:
        if kind == "model":
            as_hint = "write `override model NAME as NEW_NAME { ... }`"
        elif isinstance(rest[0], A.Word) and rest[0].text == "as":
            as_hint = "only the model can be renamed (blocks refer to each other by name)"
        else:
            as_hint = USAGE_OVERRIDE
        sink.error(f"unexpected {_describe(rest[0])} in the 'override' header", rest[0].span, as_hint)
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
    if not ov.items and new_name is None:
        sink.warning(f"override of {kind} '{name_word.text}' changes nothing: its body is empty", name_word.span,
                     "write the attributes to change inside '{ }', or delete the override")
    _warn_overridden_again(target, kind, ov.items, sink)
    merged = merge_block(target, ov.items, sink, name=new_name.text if new_name else None,
                         name_span=new_name.span if new_name else None)
    return [merged if b is target else b for b in blocks]


def _warn_overridden_again(target: A.Block, kind: str, edits: list[A.Item], sink: DiagnosticSink) -> None:
    """An attribute overridden twice in one file: the first value is silently replaced (across files it is
    layering -- a variant over a base -- and stays quiet)."""
    earlier = getattr(target, "overridden", {}) or {}
    for e in edits:
        if not isinstance(e, A.Attr) or e.key not in earlier:
            continue
        same_file = [x for x in earlier[e.key] if x.span.file == e.span.file]
        if same_file:
            sink.warning(f"{kind} '{target.name}': '{e.key}' is overridden again (first at line "
                         f"{same_file[0].span.line}); the earlier value has no effect", e.span,
                         "keep one override of it, or merge the two override blocks")


def merge_block(target: A.Block, edits: list[A.Item], sink: DiagnosticSink,
                name: str | None = None, name_span: A.Span | None = None) -> A.Block:
    """`target` with each attribute key in `edits` replaced (in place) and nested blocks swapped."""
    items = list(target.items)
    by_key: dict[str, list[A.Attr]] = {}
    for e in edits:
        if isinstance(e, A.Attr):
            by_key.setdefault(e.key, []).append(e)
    replaced: dict[str, list[A.Attr]] = {k: list(v) for k, v in (getattr(target, "replaced", {}) or {}).items()}
    for key, new in by_key.items():
        at = next((i for i, x in enumerate(items) if isinstance(x, A.Attr) and x.key == key), len(items))
        replaced.setdefault(key, []).extend(x for x in items if isinstance(x, A.Attr) and x.key == key)
        items = [x for x in items if not (isinstance(x, A.Attr) and x.key == key)]
        items[at:at] = new
    for e in edits:
        if not isinstance(e, A.Block):
            continue
        same = [i for i, x in enumerate(items) if isinstance(x, A.Block) and x.kind == e.kind and x.name == e.name]
        if same:
            earlier = [x for x in items[:same[0]] if isinstance(x, A.Block) and x.kind == e.kind]
            _warn_lost_motion(target, items[same[0]], e, sink, earlier)
            items[same[0]] = e
        else:
            names = [x.name for x in items if isinstance(x, A.Block) and x.kind == e.kind and x.name]
            sink.error(f"{target.kind} '{target.name}' has no {e.kind} '{e.name}' to override",
                       e.name_span or e.span, did_you_mean(e.name or "", names)
                       or (f"its {e.kind}s: {', '.join(names)}" if names else ""))
    merged = replace(target, items=items, name=name if name is not None else target.name,
                     name_span=name_span if name_span is not None else target.name_span)
    _mark_overridden(merged, target, by_key)
    merged.replaced = replaced  # the lines the override replaced: still checked as written (resolve.driver)
    return merged


def _warn_lost_motion(target: A.Block, old: A.Block, new: A.Block, sink: DiagnosticSink,
                      earlier: list[A.Block] = ()) -> None:
    """A nested phase replaces the phase whole, so an override phase written to change one line (a DOF state,
    the steps) silently drops the rotation or the loads the phase had: the protocol then no longer turns or
    loads there (audit, session 13: `override protocol DF20_ER30 { phase dorsiflex { fix calcaneus tz; steps 7 } }`
    ran DF20_ER30 without its dorsiflexion, and check said ok)."""
    if old.kind != "phase":
        return
    def keys(b):
        return {x.key for x in b.items if isinstance(x, A.Attr)}
    had, has = keys(old), keys(new)
    # a load stays on in later phases (a later load on the bone replaces it): a phase's load line that only
    # restates the load an earlier phase put on is not lost with the line (review, session 13)
    on_before = {terms_text(x.terms) for b in earlier for x in b.items if isinstance(x, A.Attr) and x.key == "load"}
    restated_only = all(terms_text(x.terms) in on_before for x in old.items if isinstance(x, A.Attr) and x.key == "load")
    lost = [k for k in ("rotate", "load") if k in had and k not in has and not (k == "rotate" and "hold" in has)
            and not (k == "load" and restated_only)]
    if not lost:
        return
    first = next(x for x in old.items if isinstance(x, A.Attr) and x.key == lost[0])
    what = " and ".join({"rotate": "rotation", "load": "loads"}[k] for k in lost)
    sink.warning(f"override of phase '{new.name}' of {target.kind} '{target.name}' has no "
                 f"{' or '.join(repr(k) for k in lost)} line: a nested phase replaces the phase whole, so its "
                 f"{what} (at {_where(first.span)}) no longer happen{'s' if len(lost) == 1 else ''}",
                 new.name_span or new.span,
                 f"repeat the phase's {' and '.join(repr(k) for k in lost)} line(s) in the override, or write "
                 "`hold T s` if a phase without motion is meant")


def _mark_overridden(merged: A.Block, target: A.Block, by_key: dict[str, list[A.Attr]]) -> None:
    """Record on `merged` which attributes an override set (their lines) and where the block is defined.

    `merged.overridden` maps an attribute key to the override's lines for it (the newest edit wins);
    `merged.defined_at` is the span of the original block.  Later stages (lower.py) use them to put a
    problem caused by an overridden value at the override, with a note naming the original block.
    """
    marks = dict(getattr(target, "overridden", {}) or {})
    marks.update({key: list(lines) for key, lines in by_key.items()})
    merged.overridden = marks
    merged.defined_at = getattr(target, "defined_at", None) or target.name_span or target.span


# ---- one model ------------------------------------------------------------------------
def _one_model(items: list[A.Item], sink: DiagnosticSink) -> list[A.Item]:
    """A second `model` block is an error that explains `override model` (the first is kept)."""
    models = [i for i in items if isinstance(i, A.Block) and i.kind == "model"]
    if len(models) < 2:
        return items
    first = models[0]
    hint = (f"a spec has one model; to rename or retitle an included model write "
            f"`override model {first.name or 'NAME'} as NEW_NAME {{ title \"...\" }}`")
    for extra in models[1:]:
        sink.error(f"second 'model' block '{extra.name or 'model'}' (the first, '{first.name or 'model'}', "
                   f"is at {_where(first.span)})", extra.span, hint)
    drop = {id(m) for m in models[1:]}
    return [i for i in items if id(i) not in drop]

"""Addressable numeric parameters: the path syntax and the study-variable checks.

Which attributes are parameters, their dimensions and sign rules come from `anklelang.kinds`;
setting values on a compiled model is `lower.variant.apply_parameters` (`Model.with_params`).

Paths: `ligament.NAME.toe|fibers|stiffness`, `iom.NAME.fibers|skewness|first_spacing|toe|stiffness`
(`iom.FIELD` when there is one IOM), `cartilage.NAME.thickness`, `contact.NAME.friction|bony_stiffness`,
`bone.NAME.density`, `protocol.NAME.PHASE.force` (a phase with one load).  `all ligaments.FIELD`
(and `all iom.FIELD`, `all cartilage.FIELD`, `all contacts.FIELD`) expands to every object.
Values are in IR units (mm, N, t, s).
"""
from __future__ import annotations

from anklelang import kinds as K
from anklelang.errors import DiagnosticSink, did_you_mean

ALL_WORDS = {w: k.name for k in K.PARAM_KINDS.values() for w in k.all_words}  # `all WORD.FIELD`


def _numeric(kind: str) -> tuple[str, ...]:
    return tuple(a.name for a in K.PARAM_KINDS[kind].params)


def _table(kind: str) -> str:
    return K.PARAM_KINDS[kind].table


class PathError(Exception):
    """A parameter path that does not exist or is not numeric."""

    def __init__(self, message: str, hint: str = ""):
        super().__init__(message)
        self.message, self.hint = message, hint


def expand_path(res, path: str) -> list[str]:
    """Canonical paths (`kind.NAME.field` / `protocol.P.PHASE.force`) a written path stands for.

    `res` is a resolve.Resolved (declarations); raises PathError.
    """
    if path.startswith("all "):
        rest = path[4:]
        group, _, fld = rest.partition(".")
        kind = ALL_WORDS.get(group)
        if kind is None or not fld or "." in fld:
            raise PathError(f"cannot expand '{path}'", "write e.g. 'all ligaments.toe'")
        _check_field(kind, fld, path)
        names = list(getattr(res, _table(kind)))
        if not names:
            raise PathError(f"'{path}': the model has no {kind}s")
        return [f"{kind}.{n}.{fld}" for n in names]
    parts = path.split(".")
    kind = parts[0]
    if kind == "protocol":
        return [_protocol_path(res, parts, path)]
    if kind not in K.PARAM_KINDS:
        raise PathError(f"unknown parameter path '{path}'",
                        did_you_mean(kind, list(K.PARAM_KINDS) + ["protocol"]) or
                        "paths start with ligament, iom, cartilage, contact, bone or protocol")
    table = getattr(res, _table(kind))
    if kind == "iom" and len(parts) == 2:
        if not table:
            raise PathError(f"'{path}': the model has no iom block")
        if len(table) != 1:
            raise PathError(f"'{path}' is ambiguous: the model has {len(table)} IOMs",
                            "name it: iom.NAME." + parts[1])
        parts = ["iom", next(iter(table)), parts[1]]
    if len(parts) != 3:
        raise PathError(f"parameter path '{path}' must be {kind}.NAME.FIELD")
    _, name, fld = parts
    if name not in table:
        raise PathError(f"unknown {kind} '{name}' in '{path}'", did_you_mean(name, table))
    _check_field(kind, fld, path)
    return [f"{kind}.{name}.{fld}"]


def _check_field(kind: str, fld: str, path: str) -> None:
    numeric = _numeric(kind)
    if fld in numeric:
        return
    if K.KINDS[kind].attr(fld) is not None:
        raise PathError(f"'{path}' is not numeric: {kind} '{fld}' cannot be varied",
                        f"numeric {kind} fields: {', '.join(numeric)}")
    raise PathError(f"{kind} has no field '{fld}' (in '{path}')",
                    did_you_mean(fld, numeric) or f"numeric fields: {', '.join(numeric)}")


def _protocol_path(res, parts: list[str], path: str) -> str:
    if len(parts) != 4 or parts[3] != "force":
        raise PathError(f"protocol parameter '{path}' must be protocol.NAME.PHASE.force")
    _, pname, phname, _ = parts
    if pname not in res.protocols:
        raise PathError(f"unknown protocol '{pname}' in '{path}'", did_you_mean(pname, res.protocols))
    phases = {ph.name: ph for ph in res.protocols[pname].phases}
    if phname not in phases:
        raise PathError(f"unknown phase '{phname}' in '{path}'", did_you_mean(phname, phases))
    if len(phases[phname].loads) != 1:
        raise PathError(f"'{path}': phase '{phname}' has {len(phases[phname].loads)} loads; "
                        "a force parameter needs exactly one")
    return path


def check_vary(res, item, sink: DiagnosticSink) -> None:
    """Resolver hook: report a study `vary` item whose path does not exist or is not numeric."""
    try:
        paths = expand_path(res, item.path)
    except PathError as exc:
        sink.error(exc.message, item.span, exc.hint)
        return
    if any(p.startswith("bone.") and p.endswith(".density") for p in paths) and res.model.gravity is None:
        # studies run the static driver, which is quasi-static: a density only matters there through the weight
        sink.warning(f"'{item.path}': a bone density changes no study result: studies run the static driver, "
                     "which is quasi-static (no inertia), and the model has no `gravity` (no bone weight)", item.span,
                     "drop the path, or give the model block a `gravity`; without it the density matters only to "
                     "`anklec run --driver dynamic` and the decks")
    if item.relative is not None:
        bad = [p for p in paths if not p.endswith(".toe")]
        if bad:
            sink.error(f"'relative' bounds are fractions of l0 and only apply to toe lengths, not '{bad[0]}'",
                       item.span)
    elif not item.bounds_terms:
        missing = [p for p in paths if declared_design(res, p) is None and not _unread(res, p)]
        if missing:
            sink.error(f"'{missing[0]}' has no design range to vary over", item.span,
                       "declare one (e.g. 'toe 1 mm design [0 mm, 5 mm]') or write bounds after the path")


def _unread(res, path: str) -> bool:
    """Whether the attribute behind a path failed to read (its line has an error already, so a missing design
    range there is no news: e.g. `fibers 0 design [4, 16]`)."""
    kind, name, fld = path.split(".")[:3]
    a = K.param_attr(kind, fld)
    obj = getattr(res, _table(kind)).get(name) if kind != "protocol" else None
    return a is not None and obj is not None and a.name in getattr(obj, "unread", ())


def declared_design(res, path: str):
    """The Design (value and bounds) declared for a canonical path, or None without bounds."""
    kind, name, fld = path.split(".")[:3]
    if kind == "protocol":
        return None
    obj = getattr(res, _table(kind))[name]
    a = K.param_attr(kind, fld)
    d = getattr(obj, a.decl_field if a is not None else fld, None)
    return d if d is not None and getattr(d, "has_bounds", False) else None


def param_attr(path: str) -> K.Attr:
    """The table entry (kinds.py) of a canonical parameter path."""
    parts = path.split(".")
    return K.param_attr(parts[0], parts[-1])

"""Addressable numeric parameters: the path syntax, study-variable checks, and
`apply_parameters` (what `Model.with_params` calls).

Paths: `ligament.NAME.toe|fibers|stiffness`, `iom.NAME.fibers|skewness|first_spacing|toe|stiffness`
(`iom.FIELD` when there is one IOM), `cartilage.NAME.thickness`, `contact.NAME.friction|bony_stiffness`,
`bone.NAME.density`, `protocol.NAME.PHASE.force` (a phase with one load).  `all ligaments.FIELD`
(and `all iom.FIELD`, `all cartilage.FIELD`, `all contacts.FIELD`) expands to every object.
Values are in IR units (mm, N, t, s).
"""
from __future__ import annotations

import math

import numpy as np

from anklelang.errors import DiagnosticSink, did_you_mean

# kind -> numeric fields; kind -> non-numeric attribute names (for a clear message)
NUMERIC = {
    "ligament": ("toe", "fibers", "stiffness"),
    "iom": ("fibers", "skewness", "first_spacing", "toe", "stiffness"),
    "cartilage": ("thickness",),
    "contact": ("friction", "bony_stiffness"),
    "bone": ("density",),
}
NON_NUMERIC = {
    "ligament": ("group", "origin", "insertion", "source"),
    "iom": ("tibia", "fibula", "distal_tibia", "distal_fibula", "proximal"),
    "cartilage": ("bone", "facing", "material", "within", "max_thickness", "residual"),
    "contact": ("between",),
    "bone": ("mesh", "frame", "landmark", "offset", "exclude_above", "ground"),
}
INTEGER_FIELDS = {("ligament", "fibers"), ("iom", "fibers")}
ALL_WORDS = {"ligaments": "ligament", "ligament": "ligament", "iom": "iom", "ioms": "iom",
             "cartilage": "cartilage", "cartilages": "cartilage", "contacts": "contact", "contact": "contact",
             "bones": "bone"}
_TABLES = {"ligament": "ligaments", "iom": "ioms", "cartilage": "cartilage", "contact": "contacts",
           "bone": "bones"}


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
        names = list(getattr(res, _TABLES[kind]))
        if not names:
            raise PathError(f"'{path}': the model has no {kind}s")
        return [f"{kind}.{n}.{fld}" for n in names]
    parts = path.split(".")
    kind = parts[0]
    if kind == "protocol":
        return [_protocol_path(res, parts, path)]
    if kind not in NUMERIC:
        raise PathError(f"unknown parameter path '{path}'",
                        did_you_mean(kind, list(NUMERIC) + ["protocol"]) or
                        "paths start with ligament, iom, cartilage, contact, bone or protocol")
    table = getattr(res, _TABLES[kind])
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
    if fld in NUMERIC[kind]:
        return
    if fld in NON_NUMERIC.get(kind, ()):
        raise PathError(f"'{path}' is not numeric: {kind} '{fld}' cannot be varied",
                        f"numeric {kind} fields: {', '.join(NUMERIC[kind])}")
    raise PathError(f"{kind} has no field '{fld}' (in '{path}')",
                    did_you_mean(fld, NUMERIC[kind]) or f"numeric fields: {', '.join(NUMERIC[kind])}")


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
    if item.relative is not None:
        bad = [p for p in paths if not p.endswith(".toe")]
        if bad:
            sink.error(f"'relative' bounds are fractions of l0 and only apply to toe lengths, not '{bad[0]}'",
                       item.span)
    elif not item.bounds_terms:
        missing = [p for p in paths if _declared_design(res, p) is None]
        if missing:
            sink.error(f"'{missing[0]}' has no design range to vary over", item.span,
                       "declare one (e.g. 'toe 1 mm design [0 mm, 5 mm]') or write bounds after the path")


def _declared_design(res, path: str):
    """The Design (value and bounds) declared for a canonical path, or None without bounds."""
    kind, name, fld = path.split(".")[:3]
    if kind == "protocol":
        return None
    obj = getattr(res, _TABLES[kind])[name]
    d = getattr(obj, fld if kind != "contact" else fld, None)
    return d if d is not None and getattr(d, "has_bounds", False) else None


def field_dimension(path: str):
    from anklelang import units as U

    fld = path.rsplit(".", 1)[-1]
    return {"toe": U.LENGTH, "stiffness": U.STIFFNESS, "fibers": U.DIMENSIONLESS,
            "skewness": U.DIMENSIONLESS, "first_spacing": U.LENGTH, "thickness": U.LENGTH,
            "friction": U.DIMENSIONLESS, "bony_stiffness": U.PENALTY, "density": U.DENSITY,
            "force": U.FORCE}[fld]


# ---- applying values to a compiled model ---------------------------------------------------
def apply_parameters(model, values: dict[str, float]):
    """A new Model with the given parameter paths set (IR units).

    Toe/stiffness/friction/force just update fields; a fiber count or IOM skewness/spacing
    re-spreads the fibers with the geometry functions (meshes come from the cache).
    Unknown path -> KeyError naming the path and the closest known one.
    """
    if not values:
        return model
    known = model.parameters
    lig_upd: dict[str, dict] = {}
    iom_upd: dict[str, dict] = {}
    other: dict[tuple[str, str], dict] = {}
    new_params = dict(known)
    for raw_path, value in values.items():
        path = _canonical(model, raw_path)
        if path not in known:
            hint = did_you_mean(path, known)
            raise KeyError(f"unknown parameter path '{raw_path}'" + (f" ({hint})" if hint else "")
                           + "; see Model.parameters for the valid paths")
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"parameter '{raw_path}' must be finite, got {value!r}")
        parts = path.split(".")
        kind, name, fld = parts[0], parts[1], parts[-1]
        if fld == "fibers":
            if v != round(v) or v < 1:
                raise ValueError(f"'{raw_path}' is a fiber count: a positive integer, got {value!r}")
            v = int(round(v))
        elif fld in ("toe", "friction") and v < 0:
            raise ValueError(f"'{raw_path}' must be >= 0, got {value!r}")
        elif fld in ("stiffness", "skewness", "first_spacing", "thickness", "density", "bony_stiffness") and v <= 0:
            raise ValueError(f"'{raw_path}' must be > 0, got {value!r}")
        new_params[path] = float(v)
        if kind == "ligament":
            lig_upd.setdefault(name, {})[fld] = v
        elif kind == "iom":
            iom_upd.setdefault(name, {})[fld] = v
        else:
            other.setdefault((kind, name if kind != "protocol" else f"{parts[1]}.{parts[2]}"), {})[fld] = v
    out: dict = {"parameters": new_params}
    if lig_upd:
        out["ligaments"] = [_update_ligament(model, l, lig_upd[l.name]) if l.name in lig_upd else l
                            for l in model.ligaments]
    if iom_upd:
        out["iom"] = [_update_iom(model, m, iom_upd[m.name]) if m.name in iom_upd else m for m in model.iom]
    if any(k == "contact" for k, _ in other):
        out["contacts"] = [c.model_copy(update=other[("contact", c.name)]) if ("contact", c.name) in other else c
                           for c in model.contacts]
    if any(k == "cartilage" for k, _ in other):
        out["cartilage"] = _update_layers(model, {name: upd["thickness"] for (k, name), upd in other.items()
                                                  if k == "cartilage"})
    if any(k == "bone" for k, _ in other):
        out["bones"] = [_update_bone(b, other[("bone", b.name)]["density"]) if ("bone", b.name) in other else b
                        for b in model.bones]
    if any(k == "protocol" for k, _ in other):
        out["protocols"] = [_update_protocol(p, other) for p in model.protocols]
    return model.model_copy(update=out)


def _canonical(model, path: str) -> str:
    parts = path.split(".")
    if parts[0] == "iom" and len(parts) == 2 and len(model.iom) == 1:
        return f"iom.{model.iom[0].name}.{parts[1]}"
    return path


def _world_mesh(model, bone_name: str):
    from anklelang.geometry.meshes import load_mesh, transformed

    b = model.bone(bone_name)
    return transformed(load_mesh(b.mesh_file), b.T)


def _update_ligament(model, lig, upd: dict):
    from anklelang.geometry.sites import spread_site

    fs = lig.fibers
    n = int(upd.get("fibers", lig.n_fibers))
    toe = upd.get("toe", lig.toe)
    k = upd.get("stiffness", lig.stiffness)
    if n != lig.n_fibers:
        sites = {s.name: s for s in model.sites}
        ends = []
        for sname in (lig.origin_site, lig.insertion_site):
            s = sites[sname]
            ends.append(spread_site(_world_mesh(model, s.bone), np.asarray(s.center), s.width,
                                    np.asarray(s.direction), n, s.width2,
                                    None if s.direction2 is None else np.asarray(s.direction2)))
        o, i = ends
        rest = np.linalg.norm(i - o, axis=1)
        fs = fs.model_copy(update={"origin": _vecs(o), "insertion": _vecs(i), "rest_length": rest.tolist()})
        l0 = float(rest.mean())
    else:
        l0 = lig.l0
    fs = fs.model_copy(update={"toe": toe, "stiffness": k})
    return lig.model_copy(update={"n_fibers": n, "toe": toe, "stiffness": k, "fibers": fs, "l0": l0})


def _update_iom(model, m, upd: dict):
    from anklelang.geometry.iom import place_iom

    n = int(upd.get("fibers", m.n_fibers))
    skew = upd.get("skewness", m.skewness)
    sp = upd.get("first_spacing", m.first_spacing)
    toe = upd.get("toe", m.toe)
    k = upd.get("stiffness", m.stiffness)
    fs = m.fibers
    positions = m.positions
    if (n, skew, sp) != (m.n_fibers, m.skewness, m.first_spacing):
        tib, fib, pos = place_iom(_world_mesh(model, m.tibia), _world_mesh(model, m.fibula),
                                  np.asarray(m.distal_tibia), np.asarray(m.distal_fibula),
                                  np.asarray(m.proximal), n, skew, sp)
        rest = np.linalg.norm(np.asarray(fib) - np.asarray(tib), axis=1)
        fs = fs.model_copy(update={"origin": _vecs(tib), "insertion": _vecs(fib), "rest_length": rest.tolist()})
        positions = [float(x) for x in pos]
    fs = fs.model_copy(update={"toe": toe, "stiffness": k})
    return m.model_copy(update={"n_fibers": n, "skewness": skew, "first_spacing": sp, "toe": toe,
                                "stiffness": k, "fibers": fs, "positions": positions})


def _rebuild_layer(model, layer, thickness: float | None, opposing_thickness: float | None):
    from anklelang.geometry.cartilage import build_layer

    kw = {} if opposing_thickness is None else {"opposing_thickness": opposing_thickness}
    lay = build_layer(_world_mesh(model, layer.bone), _world_mesh(model, layer.opposing), layer.within,
                      thickness, layer.max_thickness, residual=layer.residual, **kw)
    th = np.broadcast_to(np.asarray(lay["thickness"], float), (len(lay["points"]),))
    return layer.model_copy(update={
        "points": _vecs(lay["points"]), "normals": _vecs(lay["normals"]),
        "areas": [float(a) for a in lay["areas"]], "thickness": [float(t) for t in th],
        "auto_thickness": thickness is None, "gap_before": float(lay["gap_before"]),
        "gap_after": float(lay["gap_after"])})


def _update_layers(model, changed: dict[str, float]) -> list:
    """Rebuild the layers whose thickness changed, and the auto layers facing them."""
    by_name = {c.name: c for c in model.cartilage}
    fixed = {n: v for n, v in changed.items()}
    for c in model.cartilage:
        if not c.auto_thickness and c.name not in fixed:
            fixed[c.name] = float(np.mean(c.thickness))
    out = []
    for c in model.cartilage:
        opp = next((o for o in by_name.values() if o.bone == c.opposing and o.opposing == c.bone), None)
        opp_th = 0.0 if opp is None else fixed.get(opp.name)
        touched = c.name in changed or (opp is not None and opp.name in changed)
        if not touched:
            out.append(c)
            continue
        out.append(_rebuild_layer(model, c, changed.get(c.name, None if c.auto_thickness else fixed[c.name]),
                                  opp_th))
    return out


def _update_bone(bone, density: float):
    f = density / bone.density
    inertia = tuple(tuple(x * f for x in row) for row in bone.inertia)
    return bone.model_copy(update={"density": density, "mass": bone.mass * f, "inertia": inertia})


def _update_protocol(p, other: dict):
    phases = []
    changed = {key.split(".", 1)[1]: upd["force"] for (kind, key), upd in other.items()
               if kind == "protocol" and key.split(".", 1)[0] == p.name}
    if not changed:
        return p
    # a load persists into later phases: update every phase that carries the changed load
    for ph in p.phases:
        phases.append(ph)
    src = {ph.name: ph for ph in p.phases}
    for phname, force in changed.items():
        target = src[phname].loads[-1]
        phases = [ph.model_copy(update={"loads": [ld.model_copy(update={"force": force}) if ld == target else ld
                                                  for ld in ph.loads]}) for ph in phases]
    return p.model_copy(update={"phases": phases})


def _vecs(a) -> list[tuple[float, float, float]]:
    return [tuple(float(x) for x in row) for row in np.asarray(a, float).reshape(-1, 3)]

"""Parameter variants of a compiled model: what `Model.with_params` calls.

A study sample (or a diagnosis refit) sets parameter paths on the IR it was given (workers
get the model's JSON, never the spec).  Each path's entry in `anklelang.kinds` says which IR
fields hold it and whether a new value changes the geometry; geometry is rebuilt by the same
builders as the lowering (`build.py`, memoised by content), so a variant equals the model
compiled from a spec with those values written in.
"""
from __future__ import annotations

import math

import numpy as np

from anklelang import kinds as K
from anklelang.errors import did_you_mean
from anklelang.lower import build
from anklelang.params import param_attr


def apply_parameters(model, values: dict[str, float]):
    """A new Model with the given parameter paths set (IR units).

    Unknown path -> KeyError naming the path and the closest known one; a value outside the
    attribute's range (kinds.py sign rule, integer counts) -> ValueError.
    """
    if not values:
        return model
    known = model.parameters
    changes: dict[tuple[str, str], dict[str, float]] = {}  # (kind, object or protocol.phase) -> {attr: value}
    new_params = dict(known)
    for raw_path, value in values.items():
        path = _canonical(model, raw_path)
        if path not in known:
            hint = did_you_mean(path, known)
            raise KeyError(f"unknown parameter path '{raw_path}'" + (f" ({hint})" if hint else "")
                           + "; see Model.parameters for the valid paths")
        v = _checked(raw_path, value, param_attr(path))
        new_params[path] = float(v)
        parts = path.split(".")
        changes.setdefault((parts[0], ".".join(parts[1:-1])), {})[parts[-1]] = v
    out: dict = {"parameters": new_params}
    for kind, k in K.PARAM_KINDS.items():
        upd = {name: c for (kd, name), c in changes.items() if kd == kind}
        if upd:
            out[k.ir] = _REBUILD.get(kind, _rebuild_each)(model, kind, upd)
    forces = {name: c["force"] for (kd, name), c in changes.items() if kd == "protocol"}
    if forces:
        out["protocols"] = [_update_protocol(p, forces) for p in model.protocols]
    return model.model_copy(update=out)


def _checked(raw_path: str, value, attr: K.Attr):
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"parameter '{raw_path}' must be finite, got {value!r}")
    if attr.integer:
        if v != round(v) or v < 1:
            raise ValueError(f"'{raw_path}' is a fiber count: a positive integer, got {value!r}")
        return int(round(v))
    if attr.sign == ">=" and v < 0:
        raise ValueError(f"'{raw_path}' must be >= 0, got {value!r}")
    if attr.sign == ">" and v <= 0:
        raise ValueError(f"'{raw_path}' must be > 0, got {value!r}")
    return v


def _canonical(model, path: str) -> str:
    parts = path.split(".")
    if parts[0] == "iom" and len(parts) == 2 and len(model.iom) == 1:
        return f"iom.{model.iom[0].name}.{parts[1]}"
    return path


def _set_fields(obj, kind: str, upd: dict[str, float]):
    """`obj` with the non-geometry attributes of `upd` written to their IR fields ("fibers.toe": nested)."""
    flat, nested = {}, {}
    for name, v in upd.items():
        a = K.KINDS[kind].attr(name)
        if a.geometry:
            continue
        for f in a.ir_fields:
            head, _, sub = f.partition(".")
            (nested.setdefault(head, {}).__setitem__(sub, v) if sub else flat.__setitem__(head, v))
    flat.update({head: getattr(obj, head).model_copy(update=sub) for head, sub in nested.items()})
    return obj.model_copy(update=flat) if flat else obj


def _geometry_changed(obj, kind: str, upd: dict[str, float]) -> bool:
    return any(K.KINDS[kind].attr(n).geometry and K.ir_value(obj, K.KINDS[kind].attr(n)) != v for n, v in upd.items())


def _rebuild_each(model, kind: str, upd: dict[str, dict]) -> list:
    """Every object of `kind` with its fields set and, where a geometry attribute changed, rebuilt."""
    rebuild = _GEOMETRY.get(kind)
    out = []
    for obj in getattr(model, K.KINDS[kind].ir):
        if obj.name in upd:
            changed = _geometry_changed(obj, kind, upd[obj.name])
            obj = _set_fields(obj, kind, upd[obj.name])
            if changed:
                obj = rebuild(model, obj, upd[obj.name])
        out.append(obj)
    return out


def _respread_ligament(model, lig, upd):
    n = int(upd["fibers"])
    sites = {s.name: s for s in model.sites}
    so, si = sites[lig.origin_site], sites[lig.insertion_site]
    fs = build.ligament_fibers(build.world_mesh(model, so.bone), so, build.world_mesh(model, si.bone), si, n,
                               lig.toe, lig.stiffness)
    return lig.model_copy(update={"n_fibers": n, "fibers": fs, "l0": float(np.mean(fs.rest_length))})


def _replace_iom(model, m, upd):
    n = int(upd.get("fibers", m.n_fibers))
    skew, sp = upd.get("skewness", m.skewness), upd.get("first_spacing", m.first_spacing)
    tib, fib, pos = build.iom_fibers(build.world_mesh(model, m.tibia), build.world_mesh(model, m.fibula),
                                     m.distal_tibia, m.distal_fibula, m.proximal, n, skew, sp)
    fs = build.fiber_set(m.tibia, m.fibula, tib, fib, m.toe, m.stiffness)
    return m.model_copy(update={"n_fibers": n, "skewness": skew, "first_spacing": sp, "fibers": fs,
                                "positions": [float(x) for x in pos]})


def _rescale_bone(model, bone, upd):
    """Mass and inertia scale with the density (same mesh volume)."""
    density = upd["density"]
    f = density / bone.density
    inertia = tuple(tuple(x * f for x in row) for row in bone.inertia)
    return bone.model_copy(update={"density": density, "mass": bone.mass * f, "inertia": inertia})


def _rebuild_layers(model, kind: str, upd: dict[str, dict]) -> list:
    """Rebuild the layers whose thickness changed, and the auto layers facing them."""
    changed = {name: c["thickness"] for name, c in upd.items()}
    fixed = dict(changed)
    for c in model.cartilage:
        if not c.auto_thickness and c.name not in fixed:
            fixed[c.name] = float(np.mean(c.thickness))
    out = []
    for c in model.cartilage:
        opp = next((o for o in model.cartilage if o.bone == c.opposing and o.opposing == c.bone), None)
        if c.name not in changed and (opp is None or opp.name not in changed):
            out.append(c)
            continue
        thickness = changed.get(c.name, None if c.auto_thickness else fixed[c.name])
        lay = build.cartilage_layer(build.world_mesh(model, c.bone), build.world_mesh(model, c.opposing), c.within,
                                    thickness, c.max_thickness, c.residual,
                                    0.0 if opp is None else fixed.get(opp.name))
        out.append(c.model_copy(update=build.layer_fields(lay, thickness is None)))
    return out


def _update_protocol(p, forces: dict[str, float]):
    """A phase's one load gets the new force, in that phase and every later phase it persists into."""
    changed = {key.split(".", 1)[1]: f for key, f in forces.items() if key.split(".", 1)[0] == p.name}
    if not changed:
        return p
    phases = list(p.phases)
    src = {ph.name: ph for ph in p.phases}
    for phname, force in changed.items():
        target = src[phname].loads[-1]
        phases = [ph.model_copy(update={"loads": [ld.model_copy(update={"force": force}) if ld == target else ld
                                                  for ld in ph.loads]}) for ph in phases]
    return p.model_copy(update={"phases": phases})


_GEOMETRY = {"ligament": _respread_ligament, "iom": _replace_iom, "bone": _rescale_bone}  # per object
_REBUILD = {"cartilage": _rebuild_layers}  # kinds whose objects are rebuilt together (facing layers)

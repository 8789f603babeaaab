"""Bone inside bone outside the cartilage layers: the one overlap the contact model does not see.

A contact with cartilage samples only its layers (anklelang/physics/contact_geometry.py), so where
the surface of a bone outside them moves into the other bone nothing pushes back, and the run ends
without that contact force.  Issue 11, session 7: at the end of EV20 on specs/optimized.ankle the
talar head is 1.76 mm inside the calcaneus's anterior facet, which lies 3-7 mm from the talus at
neutral and so carries no `within 3 mm` layer.  At a run's end pose this tests, for every contact
with layers, the mesh vertices of each layered bone that lie farther than COVER from all of that
bone's layer points of the contact (and outside the other bone at neutral) against the other
bone's distance field, and warns when one is deeper than DEPTH inside.  The vertex sets (0.9 s to
build in a process that has not loaded the meshes, as a warm `anklec run` has not) are kept per
contact geometry in memory (studies' variants share it) and on disk by content ($ANKLELANG_CACHE/
uncovered; key: the contact geometry's digest, the fields' grids, the mesh files' sha256, the
compiler fingerprint and this module's constants; ANKLELANG_GEOMETRY_CACHE=0 turns it off), so a run
pays a few ms (a warm `anklec run -p ER30`: 4 ms, docs/performance.md).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

COVER = 1.0  # mm: a vertex this close to one of its bone's layer points is under the layer
DEPTH = 0.3  # mm inside the other bone: what is worth a warning (the layers' residual gap is 0.1)
NEAR = 6.0  # mm: only vertices this close to the other bone at neutral can reach it
FORMAT = 2  # bump when the stored sets or the rule that picks them change
_SETS: "OrderedDict[tuple, tuple]" = OrderedDict()  # contact geometry key -> (its sides, kept alive; sets)
_KEEP = 4
MAX_ENTRIES = 16  # overlap-set files kept on disk (most recently written), a few hundred kB each


def _distance(field, q) -> np.ndarray:
    """Signed distance by the grid's trilinear reading (numpy): the smooth field's compiled kernel would
    cost a warm run ~0.6 s to load for a warning whose threshold is 0.3 mm (they differ by ~1e-3 mm)."""
    return np.asarray(getattr(field, "grid", field).query(q)[0], float)


def _uncovered_vertices(model, fm) -> list[tuple[str, str, str, np.ndarray]]:
    """(contact, bone, other bone, body-frame vertices outside the bone's layers of that contact)."""
    from scipy.spatial import cKDTree

    from anklelang.geometry.meshes import load_mesh

    R0, p0 = fm.neutral()
    fields = getattr(fm, "_sdfs", None) or {}
    out = []
    for c in model.contacts:
        layers = [model.layer(n) for n in c.layers]
        for a, b in ((c.bone_a, c.bone_b), (c.bone_b, c.bone_a)):
            own = [l.points for l in layers if l.bone == a and len(l.points)]
            if not own or b not in fields or a not in fm.index:
                continue
            ia, ib = fm.index[a], fm.index[b]
            try:  # a model built in code may carry layers and fields without a mesh file: nothing to test
                raw = np.asarray(load_mesh(model.bone(a).mesh_file).vertices, float)
            except (FileNotFoundError, ValueError):
                continue
            T = np.asarray(model.bone(a).T, float)
            verts = raw @ T[:3, :3].T + T[:3, 3]
            d0 = _distance(fields[b], (verts - p0[ib]) @ R0[ib])
            verts = verts[(d0 > 0.0) & (d0 < NEAR)]  # the contact's neighbourhood first: the KD query is the cost
            if len(verts) == 0:
                continue
            pts = np.concatenate([np.asarray(p, float).reshape(-1, 3)[:, :3] for p in own])
            verts = verts[cKDTree(pts).query(verts, distance_upper_bound=COVER + 1e-9)[0] > COVER]
            if len(verts):
                out.append((c.name, a, b, (verts - p0[ia]) @ R0[ia]))
    return out


def _disk_path(model, fm):
    """The cache file of this model's sets (None: caching off)."""
    import hashlib

    from anklelang import ir_cache
    from anklelang.physics.contact_geometry import DEFAULT_SDF_SPACING, geometry_digest

    if not ir_cache.geometry_cache_enabled():
        return None
    h = hashlib.sha256(f"uncovered {FORMAT} {COVER!r} {NEAR!r} {ir_cache.code_fingerprint()} "
                       f"{geometry_digest(model, DEFAULT_SDF_SPACING, fm.contact_resolution)}".encode())
    for name in sorted(fm._sdfs):  # the fields the sets were filtered with (a custom sdf_factory differs)
        f = fm._sdfs[name]
        if not all(hasattr(f, a) for a in ("lo", "margin", "values")):
            return None  # an analytic field built in code: nothing worth storing
        h.update(repr((name, np.asarray(f.lo).tolist(), getattr(f, "h", getattr(f, "spacing", None)),
                       float(f.margin), np.shape(f.values))).encode())
    for b in model.bones:
        h.update(f"{b.name} {ir_cache.file_sha256(b.mesh_file) if b.mesh_file else None}".encode())
    return ir_cache.cache_root() / "uncovered" / f"{h.hexdigest()}.npz"


def _cached_sets(model, fm):
    import json

    from anklelang import ir_cache

    path = _disk_path(model, fm)
    if path is not None:
        try:
            with np.load(path, allow_pickle=False) as z:
                names = json.loads(str(z["names"]))
                return [(c, a, b, z[f"v{i}"]) for i, (c, a, b) in enumerate(names)]
        except Exception:  # missing or unreadable: built afresh
            pass
    sets = _uncovered_vertices(model, fm)
    if path is not None:
        ir_cache.write_npz(path, MAX_ENTRIES, names=json.dumps([s[:3] for s in sets]),
                           **{f"v{i}": s[3] for i, s in enumerate(sets)})
    return sets


def uncovered_overlap_notes(model, fm, R, p, driver: str) -> list[str]:
    """Warnings for bone surface outside the cartilage layers that ends more than DEPTH mm inside
    the other bone of its contact (no force acts there: the end state lacks that contact)."""
    key = getattr(fm, "_geometry_key", None)
    if key is None or not fm.sides:
        return []
    if key in _SETS:
        _SETS.move_to_end(key)
    else:  # the sides are kept with the entry, so their ids (the key) cannot be reused meanwhile
        _SETS[key] = (tuple(fm.sides), _cached_sets(model, fm))
        while len(_SETS) > _KEEP:
            _SETS.popitem(last=False)
    sets = _SETS[key][1]
    notes = []
    for contact, a, b, local in sets:
        ia, ib = fm.index[a], fm.index[b]
        x = local @ R[ia].T + p[ia]
        d = _distance(fm.sdf(b), (x - p[ib]) @ R[ib])
        deep = d < -DEPTH
        if not deep.any():
            continue
        k = int(np.argmin(d))
        where = x[k] - p[ia]
        notes.append(f"warning: bone {a!r} ends {-d[k]:.2f} mm inside {b!r} outside the cartilage layers of contact "
                     f"{contact!r} ({driver} run; {int(deep.sum())} surface points deeper than {DEPTH:g} mm, the "
                     f"deepest at ({where[0]:+.1f}, {where[1]:+.1f}, {where[2]:+.1f}) mm from its origin, tibia frame): "
                     "a contact with cartilage samples only its layers, so no force acts there and this end state "
                     "lacks it; a wider layer (`within`) on that surface would carry it")
    return notes

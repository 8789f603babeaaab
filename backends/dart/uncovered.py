"""Bone inside bone outside the cartilage layers: the one overlap the contact model does not see.

A contact with cartilage samples only its layers (anklelang/physics/contact_geometry.py), so where
the surface of a bone outside them moves into the other bone nothing pushes back, and the run ends
without that contact force.  Issue 11, session 7: at the end of EV20 on specs/optimized.ankle the
talar head is 1.76 mm inside the calcaneus's anterior facet, which lies 3-7 mm from the talus at
neutral and so carries no `within 3 mm` layer.  At a run's end pose this tests, for every contact
with layers, the mesh vertices of each layered bone that lie farther than COVER from all of that
bone's layer points of the contact (and outside the other bone at neutral) against the other
bone's distance field, and warns when one is deeper than DEPTH inside.  The vertex sets (0.2-1 s
to build) are kept per contact geometry, which studies' variants share, so a run pays ~2 ms.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

COVER = 1.0  # mm: a vertex this close to one of its bone's layer points is under the layer
DEPTH = 0.3  # mm inside the other bone: what is worth a warning (the layers' residual gap is 0.1)
NEAR = 6.0  # mm: only vertices this close to the other bone at neutral can reach it
_SETS: "OrderedDict[tuple, tuple]" = OrderedDict()  # contact geometry key -> (its sides, kept alive; sets)
_KEEP = 4


def _uncovered_vertices(model, fm) -> list[tuple[str, str, str, np.ndarray]]:
    """(contact, bone, other bone, body-frame vertices outside the bone's layers of that contact)."""
    from scipy.spatial import cKDTree

    from anklelang.geometry.meshes import load_mesh, transformed

    R0, p0 = fm.neutral()
    fields = getattr(fm, "_sdfs", None) or {}
    out = []
    for c in model.contacts:
        layers = [model.layer(n) for n in c.layers]
        for a, b in ((c.bone_a, c.bone_b), (c.bone_b, c.bone_a)):
            own = [l.arrays()[0] for l in layers if l.bone == a and len(l.points)]
            if not own or b not in fields or a not in fm.index:
                continue
            ia, ib = fm.index[a], fm.index[b]
            try:  # a model built in code may carry layers and fields without a mesh file: nothing to test
                verts = np.asarray(transformed(load_mesh(model.bone(a).mesh_file), model.bone(a).T).vertices, float)
            except (FileNotFoundError, ValueError):
                continue
            d0 = np.asarray(fields[b].query((verts - p0[ib]) @ R0[ib])[0], float)
            keep = (d0 > 0.0) & (d0 < NEAR) & (cKDTree(np.concatenate(own)).query(verts)[0] > COVER)
            if keep.any():
                out.append((c.name, a, b, (verts[keep] - p0[ia]) @ R0[ia]))
    return out


def uncovered_overlap_notes(model, fm, R, p, driver: str) -> list[str]:
    """Warnings for bone surface outside the cartilage layers that ends more than DEPTH mm inside
    the other bone of its contact (no force acts there: the end state lacks that contact)."""
    key = getattr(fm, "_geometry_key", None)
    if key is None or not fm.sides:
        return []
    if key in _SETS:
        _SETS.move_to_end(key)
    else:  # the sides are kept with the entry, so their ids (the key) cannot be reused meanwhile
        _SETS[key] = (tuple(fm.sides), _uncovered_vertices(model, fm))
        while len(_SETS) > _KEEP:
            _SETS.popitem(last=False)
    sets = _SETS[key][1]
    notes = []
    for contact, a, b, local in sets:
        ia, ib = fm.index[a], fm.index[b]
        x = local @ R[ia].T + p[ia]
        d = np.asarray(fm.sdf(b).query((x - p[ib]) @ R[ib])[0], float)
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

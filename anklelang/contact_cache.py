"""On-disk cache of a model's contact geometry, so a warm `anklec run` reads no mesh and builds no field.

Building the contact geometry (`anklelang.physics.contact_geometry`) from the distance-field cache
still loads every mesh (trimesh, scipy.spatial: ~1 s of imports), decompresses the grids, builds
KD-trees for the cartilage thickness lookup and reads the fields at the bony contacts' vertices:
~1 s of CPU per process.  Its result is pose-independent and a function of the model's content, so
it is stored once and read back (~0.1 s).

Key: the geometry's content digest (`geometry_digest`: bones, layers, contacts, materials, field
spacing, sample merging) and the compiler fingerprint (every anklelang source file and the
geometry libraries' versions, as `anklelang.ir_cache`).  The digest names the mesh files, not their
bytes, so an entry records each bone mesh's sha256 and is used only while they are unchanged.

What is stored is what the kernels read, once: per field its grid (lo, spacing, margin, and the
values as float32 — the precision of the distance-field cache they were read from, so a field read
back is bit-identical — with the cells clamped at +-margin, ~60 % of them, stored as bit masks), per
side its merged samples and law.  A geometry whose fields were just computed (not read from the
distance-field cache, so not float32-exact) is not stored: the next process, reading the fields
from that cache, stores it, and every warm run sees the same numbers to the bit.

$ANKLELANG_CACHE/contact (default ~/.cache/anklelang/contact), the MAX_ENTRIES most recently used;
ANKLELANG_GEOMETRY_CACHE=0 turns it off.
"""
from __future__ import annotations

import hashlib
import os

import numpy as np

from anklelang import ir_cache

FORMAT = 1  # bump when the entry layout changes
MAX_ENTRIES = 16  # most recently used entries kept (refined.ankle: ~13 MB each)


def enabled() -> bool:
    return ir_cache.geometry_cache_enabled()


def cache_dir():
    return ir_cache.cache_root() / "contact"


def entry_key(digest: str) -> str:
    """The file name of a geometry: its content digest and the compiler fingerprint."""
    return hashlib.sha256(f"{digest} {ir_cache.code_fingerprint()}".encode()).hexdigest()


def _meshes(model) -> dict[str, str | None]:
    paths = {os.path.abspath(b.mesh_file) for b in model.bones if b.mesh_file}
    return {p: ir_cache.file_sha256(p) for p in sorted(paths)}


# -- fields: float32 grid values with the clamped cells as bit masks ---------------------------------

def _pack_field(f) -> dict | None:
    v32 = np.ascontiguousarray(f.values, dtype=np.float32)
    if not np.array_equal(v32.astype(np.float64), f.values):
        return None  # computed in this process, not read from the distance-field cache: not stored
    m32 = np.float32(f.margin)
    pos, neg = v32 == m32, v32 == -m32
    return {"lo": np.asarray(f.lo, float), "h": float(f.h), "margin": float(f.margin), "shape": v32.shape,
            "pos": np.packbits(pos.ravel()), "neg": np.packbits(neg.ravel()), "rest": v32[~(pos | neg)],
            "m32": m32}


def _unpack_field(e: dict, out: np.ndarray | None = None):
    """The field of entry `e`, its float64 values written into `out` (a 1-d slice of the right size) when
    given: the values are the float32 ones widened, bit for bit what `astype(np.float64)` gives."""
    from anklelang.geometry.sdf import SignedDistanceGrid
    from anklelang.physics.field import SmoothDistanceField

    n = int(np.prod(e["shape"]))
    pos = np.unpackbits(e["pos"], count=n).view(bool)
    neg = np.unpackbits(e["neg"], count=n).view(bool)
    v = np.empty(n, np.float64) if out is None else out
    v[pos], v[neg] = e["m32"], -e["m32"]
    v[~(pos | neg)] = e["rest"]
    grid = SignedDistanceGrid(e["lo"].copy(), e["h"], v.reshape(e["shape"]), e["margin"])
    return SmoothDistanceField(grid)


# -- the geometry ------------------------------------------------------------------------------------

def _entry(model, geo) -> dict | None:
    names = {id(f): b for b, f in geo.fields.items()}
    fields = []
    for b, f in geo.fields.items():
        packed = _pack_field(f)
        if packed is None:
            return None
        fields.append((b, packed))
    sides = [{"contact": s.contact, "bone_a": s.bone_a, "bone_b": s.bone_b, "local_points": s.local_points,
              "areas": s.areas, "thickness": s.thickness, "field": names[id(s.sdf)],
              "law": None if s.law is None else (s.law.strain, s.law.stress),
              "bony_stiffness": s.bony_stiffness} for s in geo.sides]
    return {"format": FORMAT, "files": _meshes(model), "fields": fields, "sides": sides,
            "packed": geo.packed is not None}


def _first_use(entry: dict) -> list[str]:
    """The entry's field names in the order its sides first use them (then any unused): `pack_sides`'s."""
    names = list(dict.fromkeys(s["field"] for s in entry["sides"]))
    return names + [b for b, _e in entry["fields"] if b not in names]


def _geometry(entry: dict):
    """The ContactGeometry of an entry.  The fields are unpacked into one float64 buffer, back to back in
    the order the kernel's packing concatenates them, so the packing takes that buffer instead of copying
    every field's values once more (~60 MB for refined.ankle)."""
    from anklelang.physics.cartilage import ContactSide, PiecewiseLinearPressure
    from anklelang.physics.contact_geometry import ContactGeometry, pack_sides

    cells = {b: int(np.prod(e["shape"])) for b, e in entry["fields"]}
    values = np.empty(sum(cells.values()), np.float64)
    start, at = 0, {}
    for b in _first_use(entry):
        at[b], start = start, start + cells[b]
    fields = {b: _unpack_field(e, values[at[b]:at[b] + cells[b]]) for b, e in entry["fields"]}
    sides = tuple(ContactSide(contact=s["contact"], bone_a=s["bone_a"], bone_b=s["bone_b"],
                              local_points=s["local_points"], areas=s["areas"], thickness=s["thickness"],
                              sdf=fields[s["field"]],
                              law=None if s["law"] is None else PiecewiseLinearPressure(*s["law"]),
                              bony_stiffness=s["bony_stiffness"]) for s in entry["sides"])
    return ContactGeometry(sides, fields, pack_sides(sides, values) if entry["packed"] else None)


def load(model, digest: str):
    """The ContactGeometry stored for `digest` if its meshes are unchanged, else None."""
    if not enabled():
        return None
    name = entry_key(digest)
    entry = ir_cache.read_entry(cache_dir(), name, FORMAT)
    try:
        if entry is None or entry["files"] != _meshes(model):
            return None
        geo = _geometry(entry)
    except Exception:  # from another version: build afresh
        return None
    ir_cache.touch(cache_dir(), name)
    return geo


def store(model, digest: str, geo) -> bool:
    """Write the entry (atomically) if its fields are float32-exact; True if written."""
    if not enabled():
        return False
    entry = _entry(model, geo)
    if entry is None or any(v is None for v in entry["files"].values()):
        return False
    return ir_cache.write_entry(cache_dir(), entry_key(digest), entry, MAX_ENTRIES)

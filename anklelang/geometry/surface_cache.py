"""On-disk cache of the closest-point indexes of bone meshes (`closest.SurfaceIndex`).

Every process that lowers a spec (sites, cartilage layers, the nearer-bone check) or respreads a
study variant's fibers builds one index per bone mesh: ~1.6 s of CPU for the seven bones of the
ankle (subdividing each mesh to 1 mm samples, the vertex and edge pseudo-normals, the face
adjacency), the same arrays every time for the same mesh.  They are stored once per mesh content
and read back (~0.2 s, of it the KD-tree and the column index rebuilt from the stored arrays, so
every query gives the same answer to the bit).

Key: the mesh's geometry key (sha256 of its vertices and faces), the sample spacing and the
compiler fingerprint (`anklelang.ir_cache`: every anklelang source file, the geometry libraries'
versions).  $ANKLELANG_CACHE/surface, the MAX_ENTRIES most recently used; ANKLELANG_GEOMETRY_CACHE=0
turns it off (as the contact geometry's cache).
"""
from __future__ import annotations

import hashlib
import os

import numpy as np

FORMAT = 1  # bump when the stored arrays change
MAX_ENTRIES = 64  # a tibia index is ~5 MB on disk
ARRAYS = ("vertices", "faces", "face_normals", "sample_points", "sample_face", "vertex_normals",
          "edge_normals", "face_edges", "face_neighbors")


def enabled() -> bool:
    from anklelang.ir_cache import geometry_cache_enabled

    return geometry_cache_enabled()


def _path(geometry_key: str, spacing: float):
    from anklelang import ir_cache

    h = hashlib.sha256(f"surface {FORMAT} {geometry_key} {spacing!r} {ir_cache.code_fingerprint()}".encode())
    return ir_cache.cache_root() / "surface" / f"{h.hexdigest()}.npz"


def load(geometry_key: str, spacing: float) -> dict | None:
    """The stored arrays of an index (and 'multi_shell'), or None (missing, unreadable, off)."""
    if not enabled():
        return None
    path = _path(geometry_key, spacing)
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {name: z[name] for name in ARRAYS}
            out["multi_shell"] = bool(z["multi_shell"])
    except Exception:  # missing, truncated or from another layout: built afresh
        return None
    try:
        os.utime(path)  # recently used: kept by the pruning
    except OSError:
        pass
    return out


def store(geometry_key: str, spacing: float, index) -> None:
    """Write an index's arrays atomically; a cache that cannot be written is not an error."""
    if not enabled():
        return
    from anklelang import ir_cache

    ir_cache.write_npz(_path(geometry_key, spacing), MAX_ENTRIES, multi_shell=np.array(index.multi_shell),
                       **{n: getattr(index, n) for n in ARRAYS})

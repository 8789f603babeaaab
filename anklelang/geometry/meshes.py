"""Loading bone meshes once per process, keyed by content.

Meshes are cached by the sha256 of the file bytes, so two paths to the same
file (or a file re-read after a no-op save) share one object.  The returned
``trimesh.Trimesh`` objects are SHARED: callers must treat them as read-only
(do not call ``apply_transform``, ``fix_normals``, ... on them).  Use
:func:`transformed` to get a moved copy (also cached) and ``mesh.copy()`` if
you really need to mutate.
"""
from __future__ import annotations

import hashlib
import os
from collections import OrderedDict

import numpy as np
import trimesh

_MESHES: dict[str, trimesh.Trimesh] = {}
_TRANSFORMED: "OrderedDict[tuple[str, bytes], trimesh.Trimesh]" = OrderedDict()
_TRANSFORMED_MAX = 256
_HASHES: dict[tuple[str, int, int], str] = {}  # (path, size, mtime_ns) -> sha256
MESH_FORMATS = ("stl", "obj", "ply", "off", "glb", "gltf")  # what trimesh reads as one triangle mesh


def mesh_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of the mesh file's bytes (memoised on path, size, mtime)."""
    p = os.path.abspath(os.fspath(path))
    st = os.stat(p)
    key = (p, st.st_size, st.st_mtime_ns)
    digest = _HASHES.get(key)
    if digest is None:
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        digest = h.hexdigest()
        _HASHES[key] = digest
    return digest


def load_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """The mesh at `path` (mm), loaded once per content hash.

    The object is shared process-wide: do not mutate it.  A mesh that is not closed is repaired where that
    is safe (repeated faces removed, small holes closed: geometry/mesh_repair.py); what was done is listed in
    ``mesh.metadata["anklelang_repairs"]``.  Raises
    FileNotFoundError for a missing file and ValueError if the file holds no
    triangle mesh.
    """
    p = os.path.abspath(os.fspath(path))
    if not os.path.isfile(p):
        raise FileNotFoundError(f"mesh file not found: {p}")
    digest = mesh_sha256(p)
    mesh = _MESHES.get(digest)
    if mesh is None:
        ext = os.path.splitext(p)[1].lower().lstrip(".")
        if ext not in MESH_FORMATS:
            raise ValueError(f"{p}: unsupported mesh format '{ext or '(no extension)'}' "
                             f"(use one of {', '.join('.' + e for e in MESH_FORMATS)})")
        try:
            loaded = trimesh.load(p, force="mesh", process=True)
        except Exception as exc:  # a malformed file makes the format readers fail in many ways
            first = (str(exc).strip().splitlines() or [""])[0]
            raise ValueError(f"{p}: not a readable {ext.upper()} mesh ({type(exc).__name__}: {first})") from None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise ValueError(f"{p}: not a triangle mesh (or empty)")
        if not np.isfinite(loaded.vertices).all():
            raise ValueError(f"{p}: the mesh has non-finite (NaN or infinite) vertex coordinates")
        if not loaded.area > 0.0:  # every triangle degenerate: no surface to find sites, frames or a hull on
            raise ValueError(f"{p}: the mesh has no surface area (every triangle is degenerate)")
        if not is_watertight(loaded):  # repeated faces or small holes would corrupt the contact's inside test
            from anklelang.geometry.mesh_repair import repair

            loaded, notes = repair(loaded)
            loaded.metadata["anklelang_repairs"] = notes
        loaded.metadata["anklelang_sha256"] = digest
        loaded.metadata["anklelang_path"] = p
        mesh = loaded
        _MESHES[digest] = mesh
    return mesh


def is_watertight(mesh: trimesh.Trimesh) -> bool:
    """True if every edge is shared by exactly two consistently wound faces."""
    return bool(mesh.is_watertight and mesh.is_winding_consistent)


def geometry_key(mesh: trimesh.Trimesh) -> str:
    """A content hash of the vertices and faces (used for caches)."""
    key = mesh.metadata.get("anklelang_geometry_key")
    if key is None:
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
        key = h.hexdigest()
        mesh.metadata["anklelang_geometry_key"] = key
    return key


def transformed(mesh: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    """A copy of `mesh` moved by the 4x4 homogeneous transform `T` (cached).

    The result is shared like :func:`load_mesh` results: do not mutate it.
    """
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"transform must be 4x4, got shape {T.shape}")
    key = (geometry_key(mesh), np.round(T, 12).tobytes())
    out = _TRANSFORMED.get(key)
    if out is None:
        out = mesh.copy()
        out.apply_transform(T)
        out.metadata.pop("anklelang_geometry_key", None)
        _TRANSFORMED[key] = out
        if len(_TRANSFORMED) > _TRANSFORMED_MAX:
            _TRANSFORMED.popitem(last=False)
    else:
        _TRANSFORMED.move_to_end(key)
    return out

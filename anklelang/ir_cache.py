"""On-disk cache of compiled models, so a warm `anklec run` does not redo the geometry of lowering.

Lowering the refined spec (site projection, cartilage layers on the meshes) costs
~4 s of CPU; loading its pickled IR costs ~0.03 s.  An entry is found by the spec
path, the text of the spec and its includes, and a fingerprint of the compiler
(every anklelang source file, and the versions of the libraries the geometry
uses); it is valid only while every other file the compilation read (meshes,
data files) still has the content it had, checked by sha256 on each load.  Only
successful compilations are stored, with their warnings.

The other files are the model's meshes and data files (`inputs`: a new kind of
input file must be added there).

A warm lookup does not parse: `find_by_files` keys a small index entry on the spec file's
bytes (and its absolute path and the compiler fingerprint) that names the full key and
the sha256 of every spec file the compilation read (the spec and its includes); if all of
them are unchanged, the expansion of the includes, and so the full key, is the same, and
the lark grammar is never built (~0.15 s of CPU per command).  $ANKLELANG_CACHE/ir (default
~/.cache/anklelang/ir), the 64 most recently used entries; ANKLELANG_IR_CACHE=0 turns the
cache off.
"""
from __future__ import annotations

import hashlib
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

FORMAT = 1  # bump when the entry layout changes
MAX_ENTRIES = 64  # most recently used entries kept (a refined-spec entry is ~3 MB; tests write many)
_LIBRARIES = ("numpy", "scipy", "trimesh", "rtree", "pydantic", "lark")

_fingerprint: str | None = None


def enabled() -> bool:
    return os.environ.get("ANKLELANG_IR_CACHE", "1") not in ("0", "", "no", "off")


def cache_root() -> Path:
    """$ANKLELANG_CACHE or ~/.cache/anklelang: the base of anklelang.geometry.sdf.cache_dir too."""
    root = os.environ.get("ANKLELANG_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "anklelang"


def cache_dir() -> Path:
    return cache_root() / "ir"


def code_fingerprint() -> str:
    """sha256 of every anklelang source file and the versions of the geometry libraries."""
    global _fingerprint
    if _fingerprint is None:
        import importlib.metadata as md

        h = hashlib.sha256(f"format {FORMAT} python {sys.version}".encode())
        root = Path(__file__).resolve().parent
        for p in sorted(root.rglob("*")):
            if p.suffix in (".py", ".lark") and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
        for lib in _LIBRARIES:
            try:
                h.update(f"{lib} {md.version(lib)}".encode())
            except md.PackageNotFoundError:
                h.update(f"{lib} -".encode())
        _fingerprint = h.hexdigest()
    return _fingerprint


def inputs(model) -> set[str]:
    """The files besides the spec texts that a compiled model depends on: meshes and data files."""
    files = {b.mesh_file for b in model.bones} | {d.file for d in model.datasets}
    return {os.path.abspath(f) for f in files if f}


def key(spec_file: str, texts: list[str]) -> str:
    h = hashlib.sha256(code_fingerprint().encode())
    h.update(os.path.abspath(spec_file).encode() + b"\0")
    for t in texts:
        h.update(t.encode() + b"\0")
    return h.hexdigest()


def _index_name(spec_file: str, data: bytes) -> str:
    h = hashlib.sha256(f"index {code_fingerprint()}\0{os.path.abspath(spec_file)}\0".encode())
    h.update(data)
    return h.hexdigest()


def find_by_files(spec_file: str):
    """(model, diagnostics) of the spec at `spec_file` from the cache without parsing it, or None
    (no entry, a spec or include file changed, a mesh/data file changed: the caller compiles)."""
    if not enabled():
        return None
    try:
        with open(spec_file, "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    index = read_entry(cache_dir() / "index", _index_name(spec_file, data), FORMAT)
    try:
        if index is None or any(file_sha256(p) != d for p, d in index["specs"].items()):
            return None
        return load(index["key"])
    except Exception:  # from another version: compile afresh
        return None


def store_index(spec_file: str, k: str, sources: dict[str, list[str]]) -> None:
    """Remember which full key the spec at `spec_file` compiled to, with the sha256 of every spec file
    it read (`sources`: path -> the lines compiled); nothing if a file no longer holds those lines."""
    if not enabled():
        return
    digests = {}
    for path, lines in sorted(sources.items()):
        try:
            with open(path, "rb") as fh:
                data = fh.read()
            text = data.decode("utf-8-sig").replace("\r\n", "\n").replace("\r", "\n")
        except (OSError, UnicodeDecodeError):
            return
        if text.splitlines() != lines:  # changed since it was parsed
            return
        digests[os.path.abspath(path)] = hashlib.sha256(data).hexdigest()
    try:
        with open(spec_file, "rb") as fh:
            name = _index_name(spec_file, fh.read())
    except OSError:
        return
    write_entry(cache_dir() / "index", name, {"format": FORMAT, "key": k, "specs": digests}, MAX_ENTRIES)


def file_sha256(path: str) -> str | None:
    try:
        with open(path, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except OSError:
        return None


def load(k: str):
    """(model, diagnostics) stored under `k` if every file it read is unchanged, else None."""
    if not enabled():
        return None
    entry = read_entry(cache_dir(), k, FORMAT)
    try:
        if entry is None or any(file_sha256(p) != digest for p, digest in entry["files"].items()):
            return None
        touch(cache_dir(), k)
        return entry["model"], entry["diagnostics"]
    except Exception:  # from another version: compile afresh
        return None


def read_entry(d: Path, name: str, fmt: int):
    """The entry pickled at d/name.pkl if it can be read and has format `fmt`, else None
    (missing, truncated, written by another version: the caller builds afresh)."""
    try:
        with open(d / f"{name}.pkl", "rb") as fh:
            entry = pickle.load(fh)
    except Exception:
        return None
    return entry if isinstance(entry, dict) and entry.get("format") == fmt else None


def touch(d: Path, name: str) -> None:
    """Mark d/name.pkl recently used, so `prune` keeps it."""
    try:
        os.utime(d / f"{name}.pkl")
    except OSError:
        pass


def store(k: str, model, diagnostics) -> None:
    """Write an entry (atomically); a cache that cannot be written is not an error."""
    if not enabled():
        return
    digests = {}
    for p in sorted(inputs(model)):
        digests[p] = file_sha256(p)
        if digests[p] is None:  # not a readable file: do not cache what cannot be checked
            return
    entry = {"format": FORMAT, "files": digests, "model": model, "diagnostics": list(diagnostics)}
    write_entry(cache_dir(), k, entry, MAX_ENTRIES)


def write_entry(d: Path, name: str, entry, keep: int) -> bool:
    """Pickle `entry` to d/name.pkl atomically and prune d to `keep` entries; False if it cannot be written."""
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            pickle.dump(entry, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, d / f"{name}.pkl")
        prune(d, keep)
        return True
    except OSError:
        return False


def geometry_cache_enabled() -> bool:
    """The geometry caches' switch (contact geometry, surface indexes, overlap sets):
    ANKLELANG_GEOMETRY_CACHE=0 turns them all off."""
    return os.environ.get("ANKLELANG_GEOMETRY_CACHE", "1") not in ("0", "", "no", "off")


def write_npz(path: Path, keep: int, **arrays) -> None:
    """Write numpy arrays to `path` atomically and prune its directory to `keep` .npz entries; a
    cache that cannot be written is not an error."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            import numpy as np

            np.savez(fh, **arrays)
        os.replace(tmp, path)
        prune(path.parent, keep, suffix=".npz")
    except OSError:
        pass


def prune(d: Path, keep: int, suffix: str = ".pkl") -> None:
    """Delete all but the `keep` most recently used entries (files ending in `suffix`) of a cache
    directory (and stale temporary files)."""
    entries = []
    for p in d.iterdir():
        try:
            entries.append((p.stat().st_mtime, p))
        except OSError:  # removed meanwhile by another process
            continue
    entries.sort(reverse=True)
    old = [p for _t, p in entries if p.suffix == suffix][keep:]
    old += [p for t, p in entries if p.suffix == ".tmp" and t < time.time() - 3600]
    for p in old:
        try:
            p.unlink()
        except OSError:
            pass

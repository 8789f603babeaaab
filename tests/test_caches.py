"""The caches behind a fast warm start: compiled models (IR) on disk, numba kernels compiled once."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from anklelang import ir_cache
from anklelang.compiler import check_file, compile_file


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("ANKLELANG_IR_CACHE", "1")
    return tmp_path / "cache" / "ir"


NEAR_SITE = "site s5 { bone talus; at (0, 0, 19.5) mm; width 4 mm; along (1, 0, 0) }\n"


def _lowering_must_not_run(monkeypatch):
    import anklelang.lower

    def fail(*a, **k):
        raise AssertionError("lowered again although the cache holds this model")

    monkeypatch.setattr(anklelang.lower, "lower", fail)


def test_a_second_compile_reads_the_cached_model_with_its_warnings(cache, tmp_path, tiny_spec_files,
                                                                   monkeypatch):
    (tmp_path / "spec").mkdir()
    # a site nearer the other bone: a lowering warning, which the cache must give back as well
    spec = tiny_spec_files(tmp_path / "spec", extra=NEAR_SITE)
    first, diags = check_file(spec)
    assert first is not None and len(list(cache.glob("*.pkl"))) == 1
    assert [d.severity for d in diags] == ["warning"] and "nearer bone 'tibia'" in diags[0].message
    with monkeypatch.context() as m:
        _lowering_must_not_run(m)
        again, diags2 = check_file(spec)
        assert compile_file(spec) == first
    assert again == first and diags2 == diags


def test_a_changed_mesh_or_spec_text_is_compiled_afresh(cache, tmp_path, tiny_spec_files, monkeypatch):
    import trimesh

    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec")
    first = compile_file(spec)
    block = trimesh.creation.box(extents=(20, 20, 24))  # the talus block 4 mm longer downwards
    block.apply_translation((0, 0, 6))
    block.export(tmp_path / "spec" / "lower.stl")
    moved = compile_file(spec)
    assert moved != first and moved.bone("talus").frame.origin != first.bone("talus").frame.origin
    spec.write_text(spec.read_text().replace("stiffness 20 N/mm", "stiffness 25 N/mm", 1))
    stiffer = compile_file(spec)
    assert stiffer.ligaments[0].stiffness != moved.ligaments[0].stiffness
    assert len(list(cache.glob("*.pkl"))) == 2  # one per spec text; the new mesh replaced the stale entry


def _parsing_must_not_run(monkeypatch):
    import anklelang.parser

    def fail(*a, **k):
        raise AssertionError("parsed although the cache holds this spec and every file it includes")

    monkeypatch.setattr(anklelang.parser, "parse_file", fail)
    monkeypatch.setattr(anklelang.parser, "parse_text", fail)


def test_a_warm_compile_does_not_parse_and_an_edited_include_is_seen(cache, tmp_path, tiny_spec_files,
                                                                    monkeypatch):
    """The cache is found by the spec file's bytes (no lark parse); an include changed since is not
    missed: every spec file the compilation read is checked."""
    (tmp_path / "spec").mkdir()
    inner = tiny_spec_files(tmp_path / "spec")
    outer = tmp_path / "spec" / "outer.ankle"
    outer.write_text(f'include "{inner.name}"\n')
    first, diags = check_file(outer)
    assert first is not None and len(list((cache / "index").glob("*.pkl"))) == 1
    with monkeypatch.context() as m:
        _parsing_must_not_run(m)
        _lowering_must_not_run(m)
        again, diags2 = check_file(outer)
        assert compile_file(outer) == first and again == first and diags2 == diags
    inner.write_text(inner.read_text().replace("stiffness 20 N/mm", "stiffness 25 N/mm", 1))
    stiffer = compile_file(outer)
    assert stiffer.ligaments[0].stiffness != first.ligaments[0].stiffness
    with monkeypatch.context() as m:  # and the new texts are found without parsing again
        _parsing_must_not_run(m)
        assert compile_file(outer) == stiffer


def test_the_cache_can_be_turned_off(cache, tmp_path, tiny_spec_files, monkeypatch):
    monkeypatch.setenv("ANKLELANG_IR_CACHE", "0")
    (tmp_path / "spec").mkdir()
    compile_file(tiny_spec_files(tmp_path / "spec"))
    assert not cache.exists()


def test_a_damaged_cache_entry_is_ignored(cache, tmp_path, tiny_spec_files):
    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec")
    first = compile_file(spec)
    entry, = cache.glob("*.pkl")
    entry.write_bytes(entry.read_bytes()[:100])
    assert compile_file(spec) == first


def test_compilation_is_announced_and_timed():
    code = """
import io
from numba import njit
from anklelang.kernel_cache import MESSAGE, announce_compilation
buf = io.StringIO()
counter = announce_compilation(buf)
@njit
def f(x):
    return x + 1
f(1); f(2.0)
print(buf.getvalue().count(MESSAGE), counter.seconds > 0, counter.depth)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1", "True", "0"]  # one line for two compilations, both timed


def test_an_empty_kernel_cache_is_not_warm(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    code = "from anklelang.kernel_cache import is_warm; print(is_warm())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_an_edit_of_any_kernel_file_invalidates_every_kernel(tmp_path, monkeypatch):
    """numba stamps a cache entry with its own file only; contact_kernels inlines field_kernels'
    reads, so the stamp must cover every kernel file (an edited read was silently not used)."""
    from anklelang.physics import kernel_stamp
    from anklelang.physics.contact_kernels import all_contacts

    assert all_contacts._cache._impl.locator.get_source_stamp() == kernel_stamp.tree_stamp()
    for name in ("field_kernels.py", "contact_kernels.py", "forces.py"):
        (tmp_path / name).write_text("x = 1\n")
    monkeypatch.setattr(kernel_stamp, "_DIR", tmp_path)
    before = kernel_stamp.tree_stamp()
    (tmp_path / "forces.py").write_text("x = 2\n")  # not a kernel file
    assert kernel_stamp.tree_stamp() == before
    (tmp_path / "field_kernels.py").write_text("x = 2\n")  # inlined into contact_kernels
    assert kernel_stamp.tree_stamp() != before


def test_the_cache_keeps_only_the_most_recently_used_entries(cache, tmp_path, tiny_spec_files, monkeypatch):
    import os

    monkeypatch.setattr(ir_cache, "MAX_ENTRIES", 2)
    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec")
    text = spec.read_text()
    paths = []
    for i in range(3):  # three spec texts, three entries written one after the other
        spec.write_text(text + f"\n# variant {i}\n")
        compile_file(spec)
        newest = max(cache.glob("*.pkl"), key=lambda p: p.stat().st_mtime)
        os.utime(newest, (1000.0 * (i + 1), 1000.0 * (i + 1)))  # distinct ages, oldest first
        paths.append(newest)
    assert sorted(cache.glob("*.pkl")) == sorted(paths[1:])  # the oldest went


# -- the contact geometry on disk (anklelang.contact_cache) -------------------------------------------

def _geometry(spec):
    from anklelang.physics import contact_geometry as cg

    cg.clear_cache()  # in memory: every call below is a new process's first build
    return cg.contact_geometry(compile_file(spec))


def _same_geometry(a, b) -> bool:
    import numpy as np

    return (len(a.packed) == len(b.packed) and list(a.fields) == list(b.fields)
            and all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(a.packed, b.packed))
            and [(s.contact, s.bone_a, s.bone_b, s.law is None) for s in a.sides]
            == [(s.contact, s.bone_a, s.bone_b, s.law is None) for s in b.sides])


def test_a_warm_process_reads_the_contact_geometry_bit_identical(cache, tmp_path, tiny_spec_files, monkeypatch):
    from anklelang import contact_cache
    from anklelang.physics import contact_geometry as cg

    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec")
    _geometry(spec)  # fields computed here (float64): not stored, the next process reads them rounded
    assert not list(contact_cache.cache_dir().glob("*.pkl"))
    built = _geometry(spec)  # fields from the distance-field cache: stored
    assert len(list(contact_cache.cache_dir().glob("*.pkl"))) == 1
    with monkeypatch.context() as m:
        m.setattr(cg, "_build", lambda *a, **k: pytest.fail("built again although the cache holds it"))
        again = _geometry(spec)
    assert _same_geometry(again, built) and again is not built
    import numpy as np

    values = again.packed[14]  # the kernel's fields, concatenated: the read-back fields are views of it
    assert all(np.shares_memory(values, f.values) for f in again.fields.values())
    assert not any(np.shares_memory(built.packed[14], f.values) for f in built.fields.values())  # built: a copy
    monkeypatch.setenv("ANKLELANG_GEOMETRY_CACHE", "0")
    assert _same_geometry(_geometry(spec), again)


def test_a_changed_mesh_or_a_damaged_entry_builds_the_contact_geometry_afresh(cache, tmp_path, tiny_spec_files):
    from anklelang import contact_cache

    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec")
    _geometry(spec), _geometry(spec)
    model = compile_file(spec)
    from anklelang.physics.contact_geometry import CONTACT_RESOLUTION, DEFAULT_SDF_SPACING, geometry_digest

    digest = geometry_digest(model, DEFAULT_SDF_SPACING, CONTACT_RESOLUTION)
    assert contact_cache.load(model, digest) is not None
    mesh = model.bones[1].mesh_file
    data = open(mesh, "rb").read()
    with open(mesh, "ab") as fh:  # same path, other bytes: the digest cannot see it, the sha256 does
        fh.write(b"\0")
    assert contact_cache.load(model, digest) is None
    open(mesh, "wb").write(data)
    entry, = contact_cache.cache_dir().glob("*.pkl")
    entry.write_bytes(entry.read_bytes()[:1000])
    assert contact_cache.load(model, digest) is None


def test_a_warm_force_model_imports_no_mesh_library(cache, tmp_path, tiny_spec_files):
    (tmp_path / "spec").mkdir()
    spec = tiny_spec_files(tmp_path / "spec")
    _geometry(spec), _geometry(spec)  # computed, then stored
    code = f"""
import sys
from anklelang.compiler import compile_file
from anklelang.physics.forces import ForceModel
fm = ForceModel(compile_file({str(spec)!r}))
print(len(fm.sides) > 0, [m for m in ("trimesh", "scipy.spatial", "scipy.ndimage") if m in sys.modules])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "[]"]


def test_the_joint_gap_table_is_computed_once(cache, tmp_path, tiny_spec_files, monkeypatch):
    import anklelang.geometry.gaps as gaps
    from anklelang.commands.check import joint_rows

    (tmp_path / "spec").mkdir()
    model = compile_file(tiny_spec_files(tmp_path / "spec"))
    first = joint_rows(model)
    assert len(list((cache.parent / "gaps").glob("*.json"))) == len(model.contacts)
    with monkeypatch.context() as m:
        m.setattr(gaps, "joint_gap", lambda *a, **k: pytest.fail("computed again although cached"))
        assert joint_rows(model) == first
    talus = model.bone("talus")
    lower = [list(r) for r in talus.mesh_to_world]
    lower[2][3] -= 1.0  # the same mesh moved 1 mm along the joint's axis: another key, another gap
    moved = model.model_copy(update={"bones": [b if b.name != "talus" else talus.model_copy(
        update={"mesh_to_world": lower}) for b in model.bones]})
    assert abs(joint_rows(moved)[0]["gap_before"] - first[0]["gap_before"]) == pytest.approx(1.0, abs=0.05)


def test_a_surface_index_read_back_from_disk_answers_bit_for_bit(tmp_path, monkeypatch):
    """The closest-point index of a mesh is stored once (geometry.surface_cache) and a later process
    (here: an emptied in-process cache) reads it back with the same answers; another mesh misses."""
    import numpy as np
    import trimesh

    from anklelang.geometry.closest import SurfaceIndex

    monkeypatch.setenv("ANKLELANG_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(SurfaceIndex, "_cache", type(SurfaceIndex._cache)())
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    built = SurfaceIndex.of(mesh)
    assert len(list((tmp_path / "cache" / "surface").glob("*.npz"))) == 1
    SurfaceIndex._cache.clear()
    monkeypatch.setattr(SurfaceIndex, "__init__", lambda *a, **k: (_ for _ in ()).throw(
        AssertionError("built again although the disk cache holds this mesh's index")))
    read = SurfaceIndex.of(mesh)
    assert read is not built
    points = np.random.default_rng(1).uniform(-15, 15, (500, 3))
    for a, b in zip(built.nearest(points), read.nearest(points)):
        assert np.array_equal(a, b)
    with pytest.raises(AssertionError, match="built again"):  # another mesh is not found there
        SurfaceIndex.of(trimesh.creation.icosphere(subdivisions=3, radius=11.0))


def test_the_kernel_packing_takes_the_fields_buffer_only_when_they_lie_in_it_in_order():
    """pack_sides uses a given buffer of the fields' values only when each field's array is the view of its
    slice in the order the sides first use them; otherwise it concatenates copies, as without one."""
    import numpy as np
    from types import SimpleNamespace

    from anklelang.physics.contact_geometry import _laid_out

    buf = np.arange(10.0)
    a, b = SimpleNamespace(values=buf[:4].reshape(2, 2)), SimpleNamespace(values=buf[4:].reshape(3, 2))
    assert _laid_out(buf, [a, b], [4, 6])
    assert not _laid_out(buf, [b, a], [6, 4])  # the other order
    assert not _laid_out(buf.copy(), [a, b], [4, 6])  # equal values, another buffer
    assert not _laid_out(buf, [a, SimpleNamespace(values=buf[4:9])], [4, 5])  # a buffer with more in it
    assert not _laid_out(None, [a, b], [4, 6])

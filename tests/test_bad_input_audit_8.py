"""Ninth audit of bad input (session 14): the bone mesh files.  A talus stored in metres, mirrored, swapped for
the calcaneus, shifted 40 mm, empty or garbage was already refused at the mesh or the sites; three were not:
a talus with holes (every 10th face lost) ran refined.ankle's ER30 with a mass-properties warning only, its
talus yaw at 20 deg -1.8 instead of +5.6 deg and bones 4-6 mm inside it (the contact's inside test counts ray crossings, so a hole opens a column of the bone to the
opposing one); the same talus stored twice ran silently 10 % off in ATiF (every cartilage sample doubled); a
talus wound inside out said "needs a closed, outward-wound mesh" with a hint to close it.  Now repeated faces
are removed and small holes closed on loading (a warning says so), a bone that a contact or cartilage needs
closed is an error if it is still open, and an inside-out mesh says so.  And the right meshes compiled as `side
left` passed check with layer-interpenetration warnings only (the tibia frame turned 180 deg about Z): now an error
at the `side` word when the fibula lies medial of the tibia."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from anklelang.geometry.mesh_repair import MAX_HOLE_EDGES, boundary_loops, repair
from anklelang.geometry.meshes import is_watertight, load_mesh
from test_language_errors import FIX, MINI, diags, pos, sub

TALUS = FIX.parents[1] / "meshes" / "talus.stl"
FIBULA = FIX.parents[1] / "meshes" / "fibula.stl"


def _talus():
    return trimesh.load(TALUS, force="mesh", process=True)


def _isolated_faces(mesh, n):
    """n faces no two of which share a vertex (each removal leaves a 3-edge hole of its own)."""
    taken, out = set(), []
    for i, f in enumerate(mesh.faces):
        if not taken.intersection(f.tolist()):
            out.append(i)
            taken.update(mesh.faces[mesh.vertex_faces[f].ravel()].ravel().tolist())
        if len(out) == n:
            break
    return np.asarray(out)


def test_single_triangle_holes_are_closed_exactly():
    m = _talus()
    drop = _isolated_faces(m, 25)
    holed = trimesh.Trimesh(m.vertices, np.delete(m.faces, drop, axis=0), process=False)
    assert not is_watertight(holed)
    fixed, notes = repair(holed)
    assert is_watertight(fixed), notes
    assert "closed 25 small holes" in notes[0]
    assert fixed.volume == pytest.approx(m.volume, rel=1e-9)  # a fan over a lost triangle is that triangle's plane
    pts = m.sample(200, return_index=False) * 0.97 + m.centroid * 0.03  # just inside the surface
    assert fixed.contains(pts).tolist() == m.contains(pts).tolist()


def test_a_surface_stored_twice_loads_once():
    m = _talus()
    both = trimesh.util.concatenate([m, m.copy()])
    fixed, notes = repair(trimesh.Trimesh(both.vertices, both.faces, process=True))
    assert notes == [f"removed {len(m.faces)} repeated faces (the same triangle stored twice)"]
    assert is_watertight(fixed) and len(fixed.faces) == len(m.faces)
    assert fixed.volume == pytest.approx(m.volume, rel=1e-12)


def test_a_large_hole_is_left_open():
    m = _talus()
    z = m.triangles_center[:, 2]
    cap = trimesh.Trimesh(m.vertices, m.faces[z < np.percentile(z, 97)], process=True)
    loops, _ = boundary_loops(cap.faces)
    assert max(len(lp) for lp in loops) > MAX_HOLE_EDGES
    fixed, _ = repair(cap)
    assert not is_watertight(fixed)


def _with_mesh(tmp_path, bone_mesh, mesh):
    p = tmp_path / f"{bone_mesh}_edited.stl"
    mesh.export(p)
    return sub(f'"../../meshes/{bone_mesh}.stl"', f'"{p}"'), f'"{p}"'


def _capless(path):
    m = trimesh.load(path, force="mesh", process=True)
    z = m.triangles_center[:, 2]
    return trimesh.Trimesh(m.vertices, m.faces[z < np.percentile(z, 97)], process=True)


def test_an_open_mesh_of_a_bone_in_a_contact_is_an_error_at_its_mesh_line(tmp_path):
    t, needle = _with_mesh(tmp_path, "talus", _capless(TALUS))
    errs = [d for d in diags(t, geometry=True) if d.is_error]
    hits = [d for d in errs if "is not a closed surface" in d.message]
    assert hits, [d.message for d in errs]
    assert (hits[0].line, hits[0].col) == pos(t, needle)
    assert "contact 'talocrural' needs one" in hits[0].message and "Close Holes" in hits[0].hint


def test_an_open_mesh_of_a_bone_in_no_contact_stays_a_warning(tmp_path):
    t, needle = _with_mesh(tmp_path, "fibula", _capless(FIBULA))  # the mini spec's fibula is in no contact
    ds = diags(t, geometry=True)
    assert not [d for d in ds if d.is_error and "closed surface" in d.message]
    (w,) = [d for d in ds if "not watertight" in d.message]
    assert w.severity == "warning" and (w.line, w.col) == pos(t, needle)


def test_a_repaired_mesh_warns_and_checks_clean(tmp_path):
    m = _talus()
    both = trimesh.util.concatenate([m, m.copy()])
    t, needle = _with_mesh(tmp_path, "talus", both)
    ds = diags(t, geometry=True)
    assert [d for d in ds if d.is_error] == []
    (w,) = [d for d in ds if "was repaired when loaded" in d.message]
    assert "removed 5962 repeated faces" in w.message and (w.line, w.col) == pos(t, needle)
    assert is_watertight(load_mesh(tmp_path / "talus_edited.stl"))


def test_an_inside_out_mesh_says_so(tmp_path):
    m = _talus()
    m.invert()
    t, needle = _with_mesh(tmp_path, "talus", m)
    hits = [d for d in diags(t, geometry=True) if d.is_error and "inside out" in d.message]
    assert hits and (hits[0].line, hits[0].col) == pos(t, needle)
    assert "normals must point out" in hits[0].hint


def test_a_right_ankle_compiled_as_side_left_is_an_error_at_the_side_word():
    """The right meshes under `side left` passed check with layer-interpenetration warnings only (the frame
    turned 180 deg about Z, the fibula at +18.5 mm on the 'medial' side)."""
    t = sub("  side right", "  side left")
    errs = [d for d in diags(t, geometry=True) if d.is_error]
    hits = [d for d in errs if "lies medial of the tibia" in d.message]
    assert hits, [d.message for d in errs]
    assert (hits[0].line, hits[0].col) == pos(t, "side left", shift=len("side "))
    assert "write `side right`" in hits[0].hint


def test_a_mirrored_leg_compiled_as_side_left_has_its_fibula_lateral(tmp_path):
    t = sub("  side right", "  side left")
    for name in ("tibia", "fibula", "talus", "calcaneus"):
        m = trimesh.load(FIX.parents[1] / "meshes" / f"{name}.stl")
        trimesh.Trimesh(m.vertices * [-1.0, 1.0, 1.0], m.faces[:, ::-1], process=False).export(tmp_path / f"{name}.stl")
        t = t.replace(f'"../../meshes/{name}.stl"', f'"{tmp_path / (name + ".stl")}"')
    assert not [d for d in diags(t, geometry=True) if "lies medial of the tibia" in d.message]

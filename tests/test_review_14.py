"""Bugs found by reading the code (session 14's review); each test fails on the code before its fix."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from anklelang.geometry.mesh_repair import boundary_loops, repair
from anklelang.geometry.meshes import is_watertight

TALUS = Path(__file__).resolve().parents[1] / "meshes" / "talus.stl"


def _talus():
    return trimesh.load(TALUS, force="mesh", process=True)


def test_holes_that_share_a_vertex_are_closed_each():
    """Every 10th face of the talus lost (the 9th audit's case): many lost triangles touch at a corner, and the
    boundary walk stopped at such a vertex, left both holes open and the bone was refused as having 'a hole
    larger than 12 edges' (572 open edges left; every hole is at most 5 edges)."""
    m = _talus()
    keep = np.ones(len(m.faces), bool)
    keep[::10] = False
    holed = trimesh.Trimesh(m.vertices, m.faces[keep], process=True)
    loops, stray = boundary_loops(holed.faces)
    assert stray == 0 and max(len(lp) for lp in loops) <= 5
    fixed, notes = repair(holed)
    assert is_watertight(fixed), notes
    assert fixed.volume == pytest.approx(m.volume, rel=1e-3)
    pts = m.sample(300, return_index=False)
    for s in (0.97, 1.03):  # just inside and just outside the surface
        p = pts * s + m.centroid * (1 - s)
        assert fixed.contains(p).tolist() == m.contains(p).tolist()


def test_two_triangles_touching_at_a_corner_whichever_vertex_the_walk_starts_at():
    """An octahedron without two faces that meet only at its top vertex: two 3-edge holes sharing that vertex.
    The walk starts at the first open edge in the face list; from anywhere but the top it stopped there."""
    top, bottom, ring = 0, 5, [1, 2, 3, 4]
    faces = [(top, ring[i], ring[(i + 1) % 4]) for i in range(4)] + \
            [(bottom, ring[(i + 1) % 4], ring[i]) for i in range(4)]
    faces = np.asarray([f for j, f in enumerate(faces) if j not in (0, 2)])  # T-1-2 and T-3-4 lost
    for shift in range(len(faces)):
        loops, stray = boundary_loops(np.roll(faces, shift, axis=0))
        assert stray == 0 and sorted(sorted(lp) for lp in loops) == [[0, 1, 2], [0, 3, 4]], shift
    verts = np.array([(0, 0, 1), (1, 0, 0), (0, 1, 0), (-1, 0, 0), (0, -1, 0), (0, 0, -1)], float)
    fixed, _ = repair(trimesh.Trimesh(verts, faces, process=False))
    assert is_watertight(fixed) and fixed.volume == pytest.approx(4 / 3)  # the fills wound as the mesh is


def test_a_world_mesh_of_the_fe_decks_is_indexed_by_its_own_geometry(monkeypatch):
    """backends/fe/cartilage_mesh.world_mesh moved a copy of the loaded mesh, and the copy kept the loaded mesh's
    geometry key (set by any earlier `transformed`, as lowering does): the CalculiX bony patch's
    SurfaceIndex.of(world mesh) then found the index of the same file at another placement (another spec's, in
    this process or on disk) and measured the patch's distances against a bone somewhere else."""
    from types import SimpleNamespace

    from anklelang.geometry.closest import SurfaceIndex
    from anklelang.geometry.meshes import load_mesh, transformed
    from backends.fe.cartilage_mesh import world_mesh

    monkeypatch.setenv("ANKLELANG_GEOMETRY_CACHE", "0")
    transformed(load_mesh(TALUS), np.eye(4))  # what lowering does first: the loaded mesh gets its key
    moved = np.eye(4)
    moved[:3, 3] = (0.0, 0.0, 25.0)
    first, second = (world_mesh(SimpleNamespace(mesh_file=str(TALUS), T=T)) for T in (np.eye(4), moved))
    SurfaceIndex.of(first)
    d = SurfaceIndex.of(second).nearest(np.asarray(second.vertices)[:100], signed=False)[1]
    assert float(np.max(d)) < 1e-9  # its own vertices lie on its surface (25 mm off with the stale key)


def _left_csv(path, extra_rows):
    rows = ["case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n",
            "ER,30,talus,yaw,-17,1.8,,,deg\n", "ER,30,calcaneus,moment,-30,3,,,Nm\n"] + extra_rows
    path.write_text("".join(rows))
    return path


def test_a_moment_row_no_case_line_reads_does_not_stop_the_other_foots_data(tmp_path):
    """`side left` mirrors a moment by the axis of the protocol its case maps to; a moment row of a case no `case`
    line of the block maps (the same file read by another block, or rows not yet used: a warning) has no such axis
    and was refused as 'about no rotation': an error at check, and `anklec run` dropped the whole data set."""
    from anklelang.compiler import compile_text
    from anklelang.data_side import dataset_records
    from test_language_errors import HERE, MINI, diags

    csv = _left_csv(tmp_path / "left.csv", ["EV,20,calcaneus,moment,12,1,,,Nm\n"])
    spec = MINI + f'\ndata lab {{\n  file "{csv}"\n  case ER -> ER30\n  side left\n}}\n'
    errs = [d.message for d in diags(spec) if d.is_error]
    assert errs == [], errs
    model = compile_text(spec, HERE)
    got = {(r.case, r.quantity): r.value for r in dataset_records(model, model.datasets[0])}
    assert got == {("ER", "yaw"): 17.0, ("ER", "moment"): 30.0, ("EV", "moment"): 12.0}  # EV: read by nothing


def test_the_diagnosis_mirrors_a_moment_of_a_case_named_like_its_protocol(tmp_path):
    """`anklec diagnose` maps a recorded case with no `case` line to the protocol of its name; its moment row was
    refused as 'about no rotation' though the protocol turns about Z."""
    from anklelang.compiler import compile_text
    from anklelang.data import load_recordings
    from anklelang.diagnose.pipeline import _in_model_convention, case_protocols
    from test_language_errors import HERE, MINI

    csv = _left_csv(tmp_path / "left.csv", ["ER30,30,calcaneus,moment,-25,1,,,Nm\n"])
    model = compile_text(MINI + f'\ndata lab {{\n  file "{csv}"\n  case ER -> ER30\n  side left\n}}\n', HERE)
    records = load_recordings(csv)
    mapping, dataset = case_protocols(model, str(csv), ["ER", "ER30"])
    assert mapping == {"ER": "ER30", "ER30": "ER30"} and dataset == "lab"
    got = {r.case: r.value for r in _in_model_convention(model, dataset, records, mapping) if r.quantity == "moment"}
    assert got == {"ER": 30.0, "ER30": 25.0}


def test_the_diagnosis_of_another_file_is_not_mirrored_by_a_block_that_reads_its_cases(tmp_path):
    """`anklec diagnose --data FILE` with FILE in no data block takes its case map from a block whose cases it
    covers (the concealed-effect cases diagnose synthetic recordings, in the model's convention, this way); that
    block's `side` is of its own file, as its marker_offset and zero_at are (not applied to FILE either), so FILE is
    read as written: mirrored, every yaw of the synthetic recordings was compared with its negative."""
    from anklelang.compiler import compile_text
    from anklelang.data import load_recordings
    from anklelang.diagnose.pipeline import _in_model_convention, case_protocols
    from test_language_errors import HERE, MINI

    lab = _left_csv(tmp_path / "left.csv", [])
    model = compile_text(MINI + f'\ndata lab {{\n  file "{lab}"\n  case ER -> ER30\n  side left\n}}\n', HERE)
    other = tmp_path / "synthetic.csv"
    other.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\nER,30,talus,yaw,17,1.8,,,deg\n")
    mapping, dataset = case_protocols(model, str(other), ["ER"])
    assert mapping == {"ER": "ER30"}  # the block's case map is used
    got = _in_model_convention(model, dataset, load_recordings(other), mapping, str(other))
    assert [r.value for r in got] == [17.0]
    mirrored = _in_model_convention(model, dataset, load_recordings(lab), mapping, str(lab))
    assert [r.value for r in mirrored if r.quantity == "yaw"] == [17.0]  # its own file: mirrored


def test_a_toe_step_whose_run_fails_is_left_out_of_the_recalibration():
    """recalibrate.recalibration took (z1 - z0) / h for every toe step, and Evaluator.z_batch gives None for a run
    that fails (a response not reached: KeyError/ValueError): the diagnosis ended in a TypeError traceback."""
    from anklelang.diagnose.recalibrate import recalibration

    z0 = np.array([1.0, -2.0, 0.5])

    class Ev:
        def recal_parameters(self):
            return [("ligament.A.toe", 1.0, 0.0, 2.0), ("ligament.B.toe", 1.0, 0.0, 2.0)]

        def z_batch(self, jobs):
            return [None, z0 + np.array([0.3, 0.0, -0.3])]

    rc = recalibration(Ev(), None, z0)
    assert rc.paths == ["ligament.B.toe"] and rc.J.shape == (3, 1)
    assert rc.J[:, 0] == pytest.approx([1.0, 0.0, -1.0])

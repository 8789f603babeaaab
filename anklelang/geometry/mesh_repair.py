"""Closing the two mesh defects that silently change a simulation: repeated faces and small holes.

Why: the contact's inside test counts signed ray crossings (geometry/winding.py).  A hole lets every ray
through it miss a crossing, so a whole column of the bone reads as outside and the opposing bone sinks into it
unopposed (refined.ankle's talus with 10 % of its faces missing: yaw at ER20 -1.8 instead of +5.6 deg, the tibia
4 mm inside it, with only a mass-properties warning).  A surface stored twice (two copies of the bone in one file) doubles the cartilage
samples' area and stiffness.  Repeated faces are removed and holes of at most `MAX_HOLE_EDGES` boundary edges
are closed by a fan around the hole's centroid; what is left open is the caller's to reject where it matters.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np
import trimesh

MAX_HOLE_EDGES = 12  # a hole this small is a lost triangle or two of a segmentation, not missing anatomy


def repeated_faces(faces: np.ndarray) -> np.ndarray:
    """Indices of faces that repeat an earlier face's three vertices (in any order or winding)."""
    key = np.sort(np.asarray(faces), axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    keep = np.zeros(len(key), bool)
    keep[first] = True
    return np.nonzero(~keep)[0]


def boundary_loops(faces: np.ndarray) -> tuple[list[list[int]], int]:
    """Closed loops of edges used by exactly one face, each in the direction opposite to its face's winding
    (the order a face closing the hole must use), and the number of open edges on no closed loop.

    A vertex two holes share (two lost triangles that touch at a corner) has two open edges out of it: the
    walk takes either and cuts the loop off where it comes back to a vertex already on its path, so each
    hole is its own loop (a walk that stopped there left both holes open and called them large)."""
    count: dict[tuple[int, int], int] = defaultdict(int)
    directed: dict[tuple[int, int], tuple[int, int]] = {}
    for f in np.asarray(faces):
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            k = (min(a, b), max(a, b))
            count[k] += 1
            directed[k] = (int(b), int(a))  # reversed: the filling face runs the other way
    nxt: dict[int, list[int]] = defaultdict(list)
    for k, c in count.items():
        if c == 1:
            a, b = directed[k]
            nxt[a].append(b)
    loops, stray = [], 0
    for start in list(nxt):
        while nxt[start]:
            path, at, v = [start], {start: 0}, start
            while nxt.get(v):
                w = nxt[v].pop()
                if w in at:  # back on the path: what lies between is one closed loop
                    i = at[w]
                    loops.append(path[i:])
                    for u in path[i + 1:]:
                        del at[u]
                    del path[i + 1:]
                else:
                    at[w] = len(path)
                    path.append(w)
                v = w
            stray += len(path) - 1  # open edges that lead nowhere (faces wound against their neighbours)
    return loops, stray


def repair(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, list[str]]:
    """A copy of `mesh` without repeated faces and with its small holes closed, and what was done (empty if
    nothing was).  Larger holes are left open."""
    notes: list[str] = []
    vertices = np.asarray(mesh.vertices, float)
    faces = np.asarray(mesh.faces)
    rep = repeated_faces(faces)
    if len(rep):
        faces = np.delete(faces, rep, axis=0)
        notes.append(f"removed {len(rep)} repeated faces (the same triangle stored twice)")
    loops, _ = boundary_loops(faces)
    small = [lp for lp in loops if 3 <= len(lp) <= MAX_HOLE_EDGES]
    if small:
        new_v, new_f = [], []
        for lp in small:
            c = len(vertices) + len(new_v)
            new_v.append(vertices[lp].mean(axis=0))
            new_f += [(lp[i], lp[(i + 1) % len(lp)], c) for i in range(len(lp))]
        vertices = np.vstack([vertices, np.asarray(new_v)])
        faces = np.vstack([faces, np.asarray(new_f, dtype=faces.dtype)])
        wide = max(float(np.ptp(vertices[lp], axis=0).max()) for lp in small)
        notes.append(f"closed {len(small)} small holes (at most {MAX_HOLE_EDGES} edges each, the widest "
                     f"{wide:.1f} mm across; a fill is flat, so one in a joint surface leaves a dent there)")
    if not notes:
        return mesh, notes
    out = trimesh.Trimesh(vertices, faces, process=True)
    out.metadata.update(mesh.metadata)
    return out, notes


def open_edges(mesh: trimesh.Trimesh) -> int:
    """Edges used by one face only (0 for a closed surface)."""
    e = np.sort(np.asarray(mesh.edges), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int((counts == 1).sum())

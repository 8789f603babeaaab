"""Distance fields of the CalculiX deck's contact surfaces, for the static driver (a benchmark, not the model).

The static driver measures each contact sample's bone-to-bone distance d with a cubic B-spline
field of bone B's mesh (0.5 mm grid: smooth, its gradient turns continuously over a facet edge);
ccx measures it to faceted rigid shells, B's faces raised by H (offset_contact.write_shell), d =
H - (distance below the shell), normal = the facet's.  These fields let the static driver solve
with ccx's surfaces, so a static run says how much of a ccx - static difference is the surface
representation:

* `FacetField`  -- exact signed distance to B's own faceted mesh (no smoothing);
* `ShellField`  -- H minus the signed distance to the deck's raised shell of B facing the side's
                   samples (the same `shell_faces` / `offset_vertices` as the deck), i.e. what ccx
                   measures.

Both answer `query(q) -> (d, grad d)` in B's body frame (the exact gradient: the unit vector from
the closest point), which `ForceModel` evaluates through its numpy path; no Hessian (flat: Newton
takes the rigid-body terms only).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import trimesh


class FacetField:
    """Exact signed distance (outside > 0) to a closed triangle mesh given in B's body frame."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from anklelang.geometry.closest import SurfaceIndex

        self.index = SurfaceIndex(trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False))

    def query(self, q):
        q = np.asarray(q, float).reshape(-1, 3)
        closest, d, _face, normal = self.index.nearest(q, signed=True)
        return d, _unit_gradient(q, closest, d, normal)


class ShellField:
    """d = H + (signed distance to the raised open shell, < 0 below it): the deck's overclosure read as a
    bone-to-bone distance.  Points beyond the shell's edge get the distance to the edge (ccx pairs none
    there; the shell reaches OFFSET_REACH past the layer, farther than a 30 deg turn slides)."""

    def __init__(self, top: np.ndarray, tris: np.ndarray, raise_by: float):
        from anklelang.geometry.closest import SurfaceIndex

        self.H = float(raise_by)
        self.index = SurfaceIndex(trimesh.Trimesh(np.asarray(top, float), np.asarray(tris), process=False))

    def query(self, q):
        q = np.asarray(q, float).reshape(-1, 3)
        closest, dist, _face, normal = self.index.nearest(q, signed=False)
        side = np.where(np.einsum("ij,ij->i", q - closest, normal) < 0.0, -1.0, 1.0)
        s = side * dist
        return self.H + s, _unit_gradient(q, closest, s, normal)


def _unit_gradient(q, closest, s, normal):
    """grad of a signed distance s: (q - closest) / s, the feature's normal where s is ~0."""
    n = np.asarray(normal, float)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    far = np.abs(s) > 1e-9
    g = n.copy()
    g[far] = (q[far] - closest[far]) / s[far, None]
    return g


def _world_to_body(model, bone: str, x):
    b = model.bone(bone)
    R, p = np.asarray(b.frame.R, float).reshape(3, 3), np.asarray(b.frame.origin, float)
    return (np.asarray(x, float) - p) @ R


def with_deck_surfaces(fm, model, kind: str, clearance: float | None = None):
    """`fm` with every cartilage side's field replaced by ccx's surface of its bone B (`kind` "facets" or
    "shells"); bony sides keep the B-spline field (the deck's bony patches are B's own faces, raised only
    by the clearance that its table starts after)."""
    from backends.calculix.contact_cards import CONTACT_CLEARANCE
    from backends.calculix.offset_contact import offset_vertices, shell_faces
    from backends.fe.cartilage_mesh import world_mesh

    clearance = CONTACT_CLEARANCE if clearance is None else clearance
    meshes, facets, sides = {}, {}, []
    for s in fm.sides:
        if s.law is None:
            sides.append(s)
            continue
        a, b = fm.bones[s.bone_a], fm.bones[s.bone_b]
        mesh = meshes.setdefault(b, world_mesh(model.bone(b)))
        if kind == "facets":
            if b not in facets:
                facets[b] = FacetField(_world_to_body(model, b, mesh.vertices), np.asarray(mesh.faces))
            sides.append(dataclasses.replace(s, sdf=facets[b]))
            continue
        toward = s.local_points @ fm.R0[s.bone_a].T + fm.p0[s.bone_a]  # the side's samples, world, neutral
        v, tris, n = shell_faces(mesh, toward)
        H = float(s.thickness.max()) + clearance
        top = offset_vertices(v, tris, n, H)
        sides.append(dataclasses.replace(s, sdf=ShellField(_world_to_body(model, b, top), tris, H)))
    fm.sides = sides
    fm._cull.clear()
    return fm


class DeckShellField:
    """What ccx measures on one raised shell of an exported deck: the first of the 10 nearest faces (by
    centre) whose prism holds the point, d = H - overclosure = H + (q - a) . n along that face's normal
    (so grad d = n, piecewise constant), and no contact (d = H + FAR) where no face holds it."""

    FAR = 10.0  # mm

    def __init__(self, tri_body: np.ndarray, raise_by: float):
        from scipy.spatial import cKDTree

        self.H = float(raise_by)
        self.a = tri_body[:, 0]
        self.e1, self.e2 = tri_body[:, 1] - self.a, tri_body[:, 2] - self.a
        n = np.cross(self.e1, self.e2)
        self.n = n / np.linalg.norm(n, axis=1, keepdims=True)
        self.tree = cKDTree(tri_body.mean(axis=1))
        self.k = min(10, len(tri_body))

    def query(self, q):
        q = np.asarray(q, float).reshape(-1, 3)
        _, cand = self.tree.query(q, k=self.k)
        cand = cand.reshape(len(q), self.k)
        w = q[:, None, :] - self.a[cand]
        n, e1, e2 = self.n[cand], self.e1[cand], self.e2[cand]
        den = np.einsum("ijk,ijk->ij", np.cross(e1, e2), n)
        u = np.einsum("ijk,ijk->ij", np.cross(w, e2), n) / den
        v = np.einsum("ijk,ijk->ij", np.cross(e1, w), n) / den
        inside = (u >= -1e-6) & (v >= -1e-6) & (u + v <= 1 + 1e-6)
        first = np.argmax(inside, axis=1)
        rows = np.arange(len(q))
        hit = inside[rows, first]
        nn = n[rows, first]
        d = self.H + np.einsum("ij,ij->i", w[rows, first], nn)
        return np.where(hit, d, self.H + self.FAR), nn


def deck_contacts(deck_path):
    """Per thickness class of every cartilage contact side of an exported deck: (contact, slave bone, master
    bone, H of its shell copy, that copy's triangles (world, neutral), slave node xyz (n,3), node areas (n,),
    T, weight)."""
    import re
    from pathlib import Path

    from calculix_pairing import faces, parse_deck

    text = Path(deck_path).read_text()
    d = parse_deck(text)
    out = []
    heads = re.finditer(r"\*\* contact (\w+): (\w+) \(.*\) inner nodes against (\w+)'s shell raised [\d.-]+ mm, "
                        r"weight ([\d.]+).*\n\*\* contact shell (\w+) of \w+: .*?raised ([\d., ]+) mm", text)
    for m in heads:
        contact, slave, master, weight, shell = m.group(1), m.group(2), m.group(3), float(m.group(4)), m.group(5)
        raises = [float(x) for x in m.group(6).split(",")]
        for s, mname, inter in d["pairs"]:
            if not mname.startswith(shell):
                continue
            copy = int(mname[len(shell):])
            H = raises[copy - 1] if len(raises) > 1 else raises[0]
            tri = np.array([d["nodes"][k] for k in faces(d, mname).ravel()]).reshape(-1, 3, 3)
            area: dict[int, float] = {}
            for t in faces(d, s):
                a, b, c = (d["nodes"][int(k)] for k in t)
                for k in t:
                    area[int(k)] = area.get(int(k), 0.0) + np.linalg.norm(np.cross(b - a, c - a)) / 6.0
            ids = np.array(sorted(area))
            out.append((contact, slave, master, H, tri, np.array([d["nodes"][k] for k in ids]),
                        np.array([area[k] for k in ids]), H - d["onset"][inter], weight))
    return out


def with_deck(fm, model, deck_path, slaves: str = "deck"):
    """`fm` with every cartilage side replaced by the deck's: its raised shells as ccx measures them
    (`DeckShellField`), and (slaves "deck") its slave nodes, node areas x weight and class thicknesses,
    or (slaves "static") the static driver's own samples against those shells; or the deck's slaves on the
    static driver's own field (its B-spline: the compiled kernel), with their class T ("nodes") or each
    node the static driver's T at it ("nodes_own_T")."""
    from anklelang.physics.cartilage import ContactSide

    sides = [s for s in fm.sides if s.law is None]
    law_of = {(s.contact, fm.bones[s.bone_a]): s for s in fm.sides if s.law is not None}
    done = set()
    for contact, slave, master, H, tri, xyz, area, T, weight in deck_contacts(deck_path):
        ia, ib = fm.index[slave], fm.index[master]
        proto = law_of[(contact, slave)]
        field = DeckShellField(_world_to_body(model, master, tri.reshape(-1, 3)).reshape(-1, 3, 3), H)
        if slaves == "static":  # the static samples against the side's first copy (the copies agree but in H)
            if (contact, slave) not in done:
                done.add((contact, slave))
                sides.append(dataclasses.replace(proto, sdf=field))
            continue
        local = _world_to_body(model, slave, xyz)
        thick = np.full(len(area), T)
        if slaves == "nodes_own_T":  # each node the static driver's T there (its nearest sample's), no classes
            from scipy.spatial import cKDTree

            thick = proto.thickness[cKDTree(proto.local_points).query(local)[1]]
        sides.append(ContactSide(contact=contact, bone_a=ia, bone_b=ib, local_points=local, areas=area * weight,
                                 thickness=thick, sdf=field if slaves == "deck" else proto.sdf, law=proto.law,
                                 bony_stiffness=proto.bony_stiffness))
    fm.sides = sides
    fm._cull.clear()
    return fm

"""Fast exact closest points and signed distances to a closed triangle mesh.

trimesh's closest_point/contains run at a few thousand points per second
without embree; contact grids and cartilage regions need hundreds of
thousands.  Here a KD-tree over dense surface samples proposes candidate
faces, the exact point-triangle distance (Ericson, *Real-Time Collision
Detection* 5.1.5) picks the closest, and the sign comes from the
angle-weighted pseudo-normal of the closest feature (Baerentzen & Aanaes
2005), which is exact for one closed, consistently wound shell.  Meshes with
several shells (the merged forefoot, whose shells overlap) take the sign from
the winding number instead (anklelang.geometry.winding).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from anklelang.geometry import surface_cache
from anklelang.geometry.meshes import geometry_key
from anklelang.geometry.winding import ColumnIndex

# region codes returned by closest_on_triangles
FACE, VA, VB, VC, EAB, EBC, ECA = range(7)


def closest_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to points p, all (N, 3).

    Returns (closest (N,3), region (N,) int) with region one of FACE, VA, VB,
    VC, EAB, EBC, ECA: the triangle feature the closest point lies on.
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        out = a + ab * v[:, None] + ac * w[:, None]
        region = np.full(len(p), FACE)

        # conditions in reverse priority: later assignments win
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out = np.where(e_bc[:, None], b + (c - b) * np.nan_to_num(t_bc)[:, None], out)
        region[e_bc] = EBC
        e_ca = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t_ca = d2 / (d2 - d6)
        out = np.where(e_ca[:, None], a + ac * np.nan_to_num(t_ca)[:, None], out)
        region[e_ca] = ECA
        v_c = (d6 >= 0) & (d5 <= d6)
        out = np.where(v_c[:, None], c, out)
        region[v_c] = VC
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t_ab = d1 / (d1 - d3)
        out = np.where(e_ab[:, None], a + ab * np.nan_to_num(t_ab)[:, None], out)
        region[e_ab] = EAB
        v_b = (d3 >= 0) & (d4 <= d3)
        out = np.where(v_b[:, None], b, out)
        region[v_b] = VB
        v_a = (d1 <= 0) & (d2 <= 0)
        out = np.where(v_a[:, None], a, out)
        region[v_a] = VA
    return out, region


class SurfaceIndex:
    """Closest-point queries on one mesh (in the mesh's own coordinates)."""

    _cache: "OrderedDict[tuple[str, float], SurfaceIndex]" = OrderedDict()
    _cache_max = 32  # a tibia index is ~10 MB

    def __init__(self, mesh: trimesh.Trimesh, sample_spacing: float = 1.0):
        self.vertices = np.asarray(mesh.vertices, dtype=float)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        self.face_normals = np.asarray(mesh.face_normals, dtype=float)
        self.tri = self.vertices[self.faces]
        sv, sf, idx = trimesh.remesh.subdivide_to_size(self.vertices, self.faces,
                                                       max_edge=sample_spacing, return_index=True)
        centers = sv[sf].mean(axis=1)
        # samples: subdivided-face centres (owning original face) + original vertices
        vert_face = np.full(len(self.vertices), -1, dtype=np.int64)
        vert_face[self.faces[:, 0]] = np.arange(len(self.faces))
        vert_face[self.faces[:, 1]] = np.arange(len(self.faces))
        vert_face[self.faces[:, 2]] = np.arange(len(self.faces))
        used = vert_face >= 0
        self.sample_points = np.vstack([centers, self.vertices[used]])
        self.sample_face = np.concatenate([np.asarray(idx, np.int64), vert_face[used]])
        self.tree = cKDTree(self.sample_points)
        self._pseudo_normals(mesh)
        self.columns = ColumnIndex(self.tri)
        # edge-adjacent faces (F,3), -1 where an edge is open
        self.face_neighbors = np.full((len(self.faces), 3), -1, dtype=np.int64)
        fill = np.zeros(len(self.faces), dtype=np.int64)
        for f1, f2 in np.asarray(mesh.face_adjacency, dtype=np.int64):
            if fill[f1] < 3:
                self.face_neighbors[f1, fill[f1]] = f2
                fill[f1] += 1
            if fill[f2] < 3:
                self.face_neighbors[f2, fill[f2]] = f1
                fill[f2] += 1
        self.multi_shell = int(mesh.body_count) > 1

    @classmethod
    def of(cls, mesh: trimesh.Trimesh, sample_spacing: float = 1.0) -> "SurfaceIndex":
        """A cached index for `mesh` (keyed by its geometry; kept in this process and on disk,
        `anklelang.geometry.surface_cache`)."""
        key = (geometry_key(mesh), float(sample_spacing))
        idx = cls._cache.get(key)
        if idx is None:
            stored = surface_cache.load(*key)
            if stored is not None:
                idx = cls._from_arrays(stored)
            else:
                idx = cls(mesh, sample_spacing)
                surface_cache.store(*key, idx)
            cls._cache[key] = idx
            if len(cls._cache) > cls._cache_max:
                cls._cache.popitem(last=False)
        else:
            cls._cache.move_to_end(key)
        return idx

    @classmethod
    def _from_arrays(cls, a: dict) -> "SurfaceIndex":
        """An index from the arrays `__init__` computed (surface_cache); the KD-tree and the column
        index are rebuilt from them, so every query answers as the index built from the mesh."""
        idx = cls.__new__(cls)
        for name in surface_cache.ARRAYS:
            setattr(idx, name, a[name])
        idx.tri = idx.vertices[idx.faces]
        idx.tree = cKDTree(idx.sample_points)
        idx.columns = ColumnIndex(idx.tri)
        idx.multi_shell = bool(a["multi_shell"])
        return idx

    def _pseudo_normals(self, mesh: trimesh.Trimesh) -> None:
        fn = self.face_normals
        # vertices: angle-weighted face normals
        ang = np.asarray(mesh.face_angles, dtype=float)  # (F,3)
        vn = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(vn, self.faces[:, k], fn * ang[:, k:k + 1])
        # edges: sum of the two adjacent face normals
        fue = np.asarray(mesh.faces_unique_edges, dtype=np.int64)  # (F,3): ab, bc, ca
        en = np.zeros((len(mesh.edges_unique), 3))
        for k in range(3):
            np.add.at(en, fue[:, k], fn)
        self.vertex_normals = vn
        self.edge_normals = en
        self.face_edges = fue

    def nearest(self, points, k: int = 6, chunk: int = 50000, signed: bool = True):
        """(closest (m,3), signed distance (m,), face (m,), pseudo-normal (m,3)).

        Signed distance is negative inside the mesh (signed=False: unsigned,
        skipping the multi-shell inside test).  The pseudo-normal is the
        outward normal of the feature (face, edge or vertex) hit.
        """
        P = np.asarray(points, dtype=float).reshape(-1, 3)
        m = len(P)
        closest = np.empty((m, 3))
        dist = np.empty(m)
        face = np.empty(m, dtype=np.int64)
        normal = np.empty((m, 3))
        k = max(1, min(k, len(self.sample_points)))
        for s in range(0, m, chunk):
            p = P[s:s + chunk]
            _, nn = self.tree.query(p, k=k)
            nn = nn.reshape(len(p), k)
            cand = np.sort(self.sample_face[nn], axis=1)  # (n,k) candidate faces
            fresh = np.ones(cand.shape, dtype=bool)  # evaluate each distinct face once
            fresh[:, 1:] = cand[:, 1:] != cand[:, :-1]
            rows, cols = np.nonzero(fresh)
            cf = cand[rows, cols]
            t = self.tri[cf]
            q, reg = closest_on_triangles(p[rows], t[:, 0], t[:, 1], t[:, 2])
            diff_all = p[rows] - q
            d2 = np.full(cand.shape, np.inf)
            d2[rows, cols] = np.einsum("ij,ij->i", diff_all, diff_all)
            best = np.argmin(d2, axis=1)
            slot = np.full(cand.shape, -1, dtype=np.int64)
            slot[rows, cols] = np.arange(len(rows))
            sel = slot[np.arange(len(p)), best]
            qb, rb, fb = q[sel], reg[sel], cf[sel]
            nb = self._feature_normal(fb, rb)
            diff = p - qb
            dd = np.sqrt(d2[np.arange(len(p)), best])
            sign = np.where(np.einsum("ij,ij->i", diff, nb) < 0, -1.0, 1.0)
            if not signed:
                sign = np.ones(len(p))
            elif self.multi_shell:
                sign = np.where(self.columns.inside(p), -1.0, 1.0)
            closest[s:s + chunk] = qb
            dist[s:s + chunk] = sign * dd
            face[s:s + chunk] = fb
            normal[s:s + chunk] = nb / np.linalg.norm(nb, axis=1, keepdims=True)
        return closest, dist, face, normal

    def _feature_normal(self, f: np.ndarray, region: np.ndarray) -> np.ndarray:
        n = self.face_normals[f].copy()
        for code, corner in ((VA, 0), (VB, 1), (VC, 2)):
            sel = region == code
            n[sel] = self.vertex_normals[self.faces[f[sel], corner]]
        for code, edge in ((EAB, 0), (EBC, 1), (ECA, 2)):
            sel = region == code
            n[sel] = self.edge_normals[self.face_edges[f[sel], edge]]
        return n

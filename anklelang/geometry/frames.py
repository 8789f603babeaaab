"""Anatomical frames and landmarks from bone meshes (thesis section 2.1).

Tibia: Z = axis of the minimum principal moment of inertia, pointing distally;
origin = where that axis (through the centroid) meets the plafond; Y passes
through the apex of the medial malleolus (orthogonalised against Z); X = Y x Z.

Caveat: the tibia mesh is a cropped distal tibia (about 120 mm, capped), so
the inertia axis is that of the cropped segment, not of the whole bone.  On
BodyParts3D it is 6.3 deg from the whole tibia's inertia axis and 3.5 deg from
the distal shaft's (benchmarks/neutral_posture.py).  The thesis's cadavers
were legs disarticulated at the knee (3.3.1) and its model had a whole tibia,
so their axis was the whole bone's: results that depend on the ER axis differ
(docs/validation.md, "Session 7").

All inputs and outputs are in the mesh's own coordinates (mm).  `medial` is
the mesh direction that points medially (+X for the BodyParts3D right leg),
`distal` the one that points distally (-Z for BodyParts3D).
"""
from __future__ import annotations

import numpy as np
import trimesh

MESH_MEDIAL = np.array([1.0, 0.0, 0.0])  # BodyParts3D LPS, right leg: +X = left = medial
MESH_DISTAL = np.array([0.0, 0.0, -1.0])  # -Z = inferior

LANDMARKS = ("medial_malleolus_apex", "plafond", "lateral_malleolus",
             "lateral_malleolus_apex", "centroid")


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError("zero-length direction")
    return v / n


def _kept_vertices(mesh: trimesh.Trimesh, exclude_above_z: float | None) -> np.ndarray:
    v = np.asarray(mesh.vertices, dtype=float)
    if exclude_above_z is not None:
        v = v[v[:, 2] <= exclude_above_z]
    if len(v) == 0:
        raise ValueError(f"no mesh vertices at or below z = {exclude_above_z}")
    return v


def long_axis(mesh: trimesh.Trimesh, distal=MESH_DISTAL) -> np.ndarray:
    """Unit axis of the minimum principal moment of inertia, oriented distally."""
    comps = np.asarray(mesh.principal_inertia_components, dtype=float)
    vecs = np.asarray(mesh.principal_inertia_vectors, dtype=float)  # rows
    z = _unit(vecs[int(np.argmin(comps))])
    if np.dot(z, distal) < 0:
        z = -z
    return z


def _centroid(mesh: trimesh.Trimesh) -> np.ndarray:
    if mesh.is_watertight and mesh.volume > 0:
        return np.asarray(mesh.center_mass, dtype=float)
    return np.asarray(mesh.triangles_center.T @ mesh.area_faces / mesh.area, dtype=float)


def plafond_point(mesh: trimesh.Trimesh, z_axis: np.ndarray) -> np.ndarray:
    """First surface point hit going distally from the centroid along `z_axis`."""
    c = _centroid(mesh)
    z = _unit(z_axis)
    locs, _, _ = mesh.ray.intersects_location(c[None, :], z[None, :], multiple_hits=True)
    if len(locs) == 0:
        raise ValueError("the long axis through the centroid does not hit the distal surface")
    t = (locs - c) @ z
    ahead = t > 1e-9
    if not ahead.any():
        raise ValueError("the long axis through the centroid does not hit the distal surface")
    return np.asarray(locs[ahead][np.argmin(t[ahead])], dtype=float)


def medial_malleolus_apex(mesh: trimesh.Trimesh, z_axis: np.ndarray, medial=MESH_MEDIAL,
                          exclude_above_z: float | None = None) -> np.ndarray:
    """Most distal vertex (along `z_axis`) on the medial side of the long axis."""
    z = _unit(z_axis)
    m = np.asarray(medial, float)
    m = _unit(m - np.dot(m, z) * z)
    v = _kept_vertices(mesh, exclude_above_z)
    c = _centroid(mesh)
    side = (v - c) @ m
    cand = v[side > 0]
    if len(cand) == 0:
        raise ValueError("no vertices on the medial side of the long axis")
    return cand[np.argmax((cand - c) @ z)].astype(float)


def _clip_below(tris: np.ndarray, p0: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Parts of triangles (k,3,3) with (x - p0).n >= 0, as triangles (m,3,3)."""
    s = (tris - p0) @ n  # (k,3)
    keep = s >= 0
    cnt = keep.sum(axis=1)
    out = [tris[cnt == 3]]
    for want in (1, 2):
        sel = np.nonzero(cnt == want)[0]
        for i in sel:  # few straddling triangles; clarity over vectorisation
            a = tris[i]
            d = s[i]
            poly = []
            for k in range(3):
                j = (k + 1) % 3
                if d[k] >= 0:
                    poly.append(a[k])
                if (d[k] >= 0) != (d[j] >= 0):
                    t = d[k] / (d[k] - d[j])
                    poly.append(a[k] + t * (a[j] - a[k]))
            for q in range(1, len(poly) - 1):
                out.append(np.array([[poly[0], poly[q], poly[q + 1]]]))
    return np.concatenate(out, axis=0) if out else np.zeros((0, 3, 3))


def centroid_beyond_plane(mesh: trimesh.Trimesh, p0, direction) -> np.ndarray:
    """Volume centroid of the part of a closed mesh on the `direction` side of a plane.

    Tetrahedra are fanned from a point on the cutting plane, so the (missing)
    flat cap contributes nothing and need not be built.
    """
    n = _unit(direction)
    p0 = np.asarray(p0, float)
    tris = _clip_below(np.asarray(mesh.triangles, float), p0, n)
    if len(tris) == 0:
        raise ValueError("no part of the mesh lies beyond the cutting plane")
    a, b, c = tris[:, 0] - p0, tris[:, 1] - p0, tris[:, 2] - p0
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    V = vol.sum()
    if abs(V) < 1e-9:
        raise ValueError("the part of the mesh beyond the cutting plane has no volume")
    cen = (vol[:, None] * (a + b + c) / 4.0).sum(axis=0) / V
    return cen + p0


def auto_landmark(mesh: trimesh.Trimesh, name: str, tibia_R: np.ndarray,
                  exclude_above_z: float | None = None, *, medial=MESH_MEDIAL,
                  plafond=None, distal_length: float = 20.0) -> np.ndarray:
    """A named landmark on `mesh` (mesh coords), using the tibia axes `tibia_R`.

    tibia_R: 3x3, columns = tibia X, Y, Z axes in mesh coordinates (Z distal).
    - medial_malleolus_apex: most distal point of the medial side (tibia).
    - plafond: long axis of this mesh through its centroid meets the distal surface.
    - lateral_malleolus: volume centroid of the distal `distal_length` mm of the
      fibula, or of the part distal to the `plafond` point's level if given.
    - lateral_malleolus_apex: most distal point (fibula).
    - centroid: volume centroid (area centroid if the mesh is not closed).
    exclude_above_z drops vertices with mesh z above it (e.g. a crop cap).
    """
    R = np.asarray(tibia_R, float)
    z = _unit(R[:, 2])
    if name == "medial_malleolus_apex":
        return medial_malleolus_apex(mesh, z, medial, exclude_above_z)
    if name == "plafond":
        return plafond_point(mesh, long_axis(mesh, distal=z))
    if name == "lateral_malleolus_apex":
        v = _kept_vertices(mesh, exclude_above_z)
        return v[np.argmax(v @ z)].astype(float)
    if name == "lateral_malleolus":
        v = _kept_vertices(mesh, exclude_above_z)
        tip = v[np.argmax(v @ z)]
        if plafond is not None:
            level = np.asarray(plafond, float)
            if np.dot(tip - level, z) <= 0:
                raise ValueError("the fibula does not extend distal to the plafond level")
        else:
            level = tip - distal_length * z
        return centroid_beyond_plane(mesh, level, z)
    if name == "centroid":
        if exclude_above_z is not None and mesh.is_watertight:
            cut = np.array([0.0, 0.0, exclude_above_z])
            return centroid_beyond_plane(mesh, cut, np.array([0.0, 0.0, -1.0]))
        return _centroid(mesh)
    raise ValueError(f"unknown landmark {name!r}; known: {', '.join(LANDMARKS)}")


def tibia_frame(mesh: trimesh.Trimesh, exclude_above_z: float | None = None, *,
                medial=MESH_MEDIAL, distal=MESH_DISTAL):
    """(origin (3,), R (3x3, columns = X, Y, Z in mesh coords), landmarks).

    landmarks: {"plafond": origin, "medial_malleolus_apex": apex}.
    exclude_above_z only restricts the landmark search (e.g. to skip the crop
    cap); the inertia axis uses the whole closed mesh.
    """
    if not mesh.is_watertight:
        raise ValueError("tibia mesh is not watertight: its inertia axis is undefined")
    z = long_axis(mesh, distal=distal)
    origin = plafond_point(mesh, z)
    apex = medial_malleolus_apex(mesh, z, medial, exclude_above_z)
    y = apex - origin
    y = _unit(y - np.dot(y, z) * z)
    x = np.cross(y, z)
    R = np.column_stack([x, y, z])
    return origin, R, {"plafond": origin.copy(), "medial_malleolus_apex": apex}


def mass_properties(mesh: trimesh.Trimesh, density: float):
    """(mass, com (3,), inertia (3x3) about com), in the mesh's coordinates.

    Uses the closed-surface volume integrals, so multi-shell meshes (e.g. the
    merged forefoot) are fine as long as each shell is closed and outward.
    """
    if density <= 0:
        raise ValueError(f"density must be > 0, got {density}")
    vol = float(mesh.volume)
    if mesh.is_watertight and vol < 0:
        raise ValueError(f"the mesh is wound inside out (its enclosed volume is {vol:.4g} mm^3, negative): "
                         "flip its faces (e.g. trimesh: mesh.invert()) and export it again")
    if not mesh.is_watertight or vol <= 0:
        raise ValueError("mass properties need a closed, outward-wound mesh")
    inertia_unit = np.asarray(mesh.moment_inertia, float) / float(mesh.density)
    return vol * density, np.asarray(mesh.center_mass, float), inertia_unit * density

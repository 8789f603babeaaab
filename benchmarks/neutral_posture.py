"""Is the BodyParts3D foot at the experiments' neutral?  Posture of the spec's bones against anatomy.

    .venv/bin/python benchmarks/neutral_posture.py [--spec specs/optimized.ankle]
        [--whole-tibia PATH]     # BodyParts3D FMA24477.stl, the uncropped right tibia (meshes/SOURCE.md)

The thesis's tests start from "the foot positioned in a neutral orientation" (3.3.1): the 90-deg foot,
sole perpendicular to the tibia.  BodyParts3D is one standing adult male, so its foot stands on its
floor (mesh z = 0) under a shank leaning as that model stood.  Printed, each from the spec's bone
poses (offsets and turns applied) in the spec's tibia frame (+X posterior, +Y medial, +Z distal):

* plantar plane (lowest calcaneal tuber point, lowest points of the 1st and 5th metatarsal heads,
  meshes/forefoot.stl at its BodyParts3D place) against the tibial axis: dorsiflexion (+) of the foot
  from 90 deg in the foot's sagittal plane and inversion (+) about the foot's long axis (heel to 2nd
  metatarsal head); for the spec's axis (cropped 120 mm tibia) and, with --whole-tibia, for the
  minimum-inertia axis of the whole tibia (thesis 2.1's definition; the cadavers and the thesis's
  GHBMC-based model had whole tibiae);
* calcaneal pitch (tangent from the tuber to the inferior anterior calcaneus, against the plantar
  plane), talar declination and first-metatarsal declination, and Meary's angle;
* the talus in the mortise: the trochlear arc (circle fitted about tibia Y to the dome) and the part
  of it under the plafond (tibial articular arc), as angles about the fitted centre, and the dome's
  width along its arc; the fitted centre's offset from each tibial axis (lateral talar station);
* heel alignment: the tuber's midline against the tibial axis in the coronal plane (+ = valgus) and
  the lowest tuber point's lateral offset from the tibial axis (hindfoot moment arm).

Rigid geometry only (nothing is simulated); a few seconds CPU.  docs/validation.md "Session 7".
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _deg(x):
    return float(np.degrees(x))


def world_vertices(bone) -> np.ndarray:
    mesh = trimesh.load(bone.mesh_file)
    return trimesh.transform_points(mesh.vertices, bone.T)


def min_inertia_axis(mesh: trimesh.Trimesh) -> np.ndarray:
    return _unit(mesh.principal_inertia_vectors[int(np.argmin(mesh.principal_inertia_components))])


class Foot:
    """Plantar plane and foot axes (world coordinates) from the lowest tuber point and the five
    metatarsal heads' lowest points (MT1 first); `medial` is any vector pointing medially."""

    def __init__(self, tuber, heads, medial):
        self.tuber = np.asarray(tuber, float)
        self.heads = [np.asarray(h, float) for h in heads]
        H, M1, M2, M5 = self.tuber, self.heads[0], self.heads[1], self.heads[4]
        n = _unit(np.cross(M1 - H, M5 - H))
        self.up = n if n @ np.array([0.0, 0.0, -1.0]) > 0 else -n  # dorsal normal (world -Z is proximal)
        L = M2 - H
        self.long = _unit(L - (L @ self.up) * self.up)  # heel -> 2nd metatarsal head, in the plane
        t = np.cross(self.up, self.long)
        self.medial = t if t @ np.asarray(medial, float) > 0 else -t

    @classmethod
    def from_meshes(cls, calc: np.ndarray, forefoot: trimesh.Trimesh, tibia_T: np.ndarray) -> "Foot":
        """From the calcaneus (world vertices) and meshes/forefoot.stl at its BodyParts3D place."""
        R = tibia_T[:3, :3]
        shells = sorted(forefoot.split(only_watertight=False), key=lambda s: -np.ptp(s.vertices[:, 1]))
        metas = sorted(shells[:5], key=lambda s: -s.center_mass[0])  # mesh +x = medial: MT1 first
        down = R @ np.array([0.0, 0.0, -1.0])  # the BodyParts3D floor normal (down)
        mt, axes, heads = [], [], []
        for raw in metas:
            w = trimesh.transform_points(raw.vertices, tibia_T)
            ax = R @ min_inertia_axis(raw)
            ax = ax if ax @ (R @ np.array([0, -1.0, 0])) > 0 else -ax  # anteriorly (mesh -y)
            s = (w - w.mean(0)) @ ax
            head = w[s > s.max() - 0.2 * np.ptp(s)]
            mt.append(w), axes.append(ax), heads.append(head[np.argmax(head @ down)])
        s = calc @ (R @ np.array([0, 1.0, 0]))  # mesh +y = posterior
        tuber = calc[s > s.max() - np.ptp(s) / 3]
        foot = cls(tuber[np.argmax(tuber @ down)], heads, R @ np.array([1.0, 0, 0]))
        foot.mt, foot.mt_axis, foot.floor_down = mt, axes, down
        return foot

    def on_plane(self, up: np.ndarray) -> "Foot":
        """The same foot with another plantar plane (e.g. the BodyParts3D floor), axes re-projected."""
        other = Foot.__new__(Foot)
        other.__dict__.update(self.__dict__)
        other.up = _unit(up)
        L = self.heads[1] - self.tuber
        other.long = _unit(L - (L @ other.up) * other.up)
        t = np.cross(other.up, other.long)
        other.medial = t if t @ self.medial > 0 else -t
        return other

    def tibia_angles(self, prox: np.ndarray) -> tuple[float, float]:
        """(dorsiflexion, inversion) of the foot from the 90-deg foot, deg, for a proximal tibial axis."""
        a = _unit(prox)
        df = _deg(np.arctan2(a @ self.long, a @ self.up))  # shank leaning over the forefoot = DF
        inv = _deg(np.arctan2(a @ self.medial, a @ self.up))  # shank leaning medially: sole faces medially
        return df, inv

    def declination(self, axis: np.ndarray) -> float:
        """Angle (deg) of an anteriorly pointing axis below the plantar plane, in the foot's sagittal plane."""
        a = _unit(axis)
        if a @ self.long < 0:
            a = -a
        return _deg(np.arctan2(-(a @ self.up), a @ self.long))


def calcaneal_pitch(calc: np.ndarray, foot: Foot, up: np.ndarray) -> float:
    """Tangent from the lowest tuber point to the inferior border of the anterior calcaneus (deg)."""
    u, v = calc @ foot.long, calc @ up
    i = np.argmin(np.where(u < u.min() + np.ptp(u) / 3, v, np.inf))
    ant = u > u[i] + 0.6 * (u.max() - u[i])
    return _deg(np.min(np.arctan2(v[ant] - v[i], u[ant] - u[i])))


def midline_declination(pts: np.ndarray, foot: Foot, start: float = 0.6) -> float:
    """Declination (deg) of the line through the mid-heights of the sagittal outline over the anterior
    part of a bone (from `start` of its length): the radiographic mid-talar axis through neck and head."""
    u, v = pts @ foot.long, pts @ foot.up
    mids = []
    for lo in np.arange(u.min() + start * np.ptp(u), u.max() - 2.0, 3.0):
        s = (u >= lo) & (u < lo + 3.0)
        if s.sum() > 5:
            mids.append((lo + 1.5, 0.5 * (v[s].min() + v[s].max())))
    m = np.array(mids)
    return _deg(np.arctan(-np.polyfit(m[:, 0], m[:, 1], 1)[0]))


def fit_sphere(p: np.ndarray) -> tuple[np.ndarray, float]:
    A = np.column_stack([2 * p, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(A, (p ** 2).sum(1), rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(sol[3] + c @ c))


def fit_circle_xz(p: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Circle in the tibia X-Z plane (cylinder about tibia Y): centre (x, z), radius, rms."""
    x, z = p[:, 0], p[:, 2]
    A = np.column_stack([2 * x, 2 * z, np.ones(len(p))])
    sol, *_ = np.linalg.lstsq(A, x ** 2 + z ** 2, rcond=None)
    c = sol[:2]
    r = float(np.sqrt(sol[2] + c @ c))
    rms = float(np.sqrt(np.mean((np.hypot(x - c[0], z - c[1]) - r) ** 2)))
    return c, r, rms


def facing(mesh_w: trimesh.Trimesh, direction, cos_min: float) -> np.ndarray:
    return mesh_w.vertex_normals @ _unit(direction) > cos_min


def mortise(bones) -> dict:
    """Trochlear arc and the plafond's arc about the fitted trochlear centre (tibia frame)."""
    tal = trimesh.load(bones["talus"].mesh_file)
    tal.apply_transform(bones["talus"].T)
    tib = trimesh.load(bones["tibia"].mesh_file)
    tib.apply_transform(bones["tibia"].T)
    pq_tib = trimesh.proximity.ProximityQuery(tib)
    pq_tal = trimesh.proximity.ProximityQuery(tal)
    # superior dome: proximally facing talus vertices within 4 mm of the tibia (the plafond side)
    up = facing(tal, (0, 0, -1), np.cos(np.radians(60)))
    d_tal = pq_tib.signed_distance(tal.vertices)  # trimesh: positive inside, so gap = -d
    dome = tal.vertices[up & (-d_tal < 4.0)]
    c, r, rms = fit_circle_xz(dome)

    def ang(p):  # deg from proximal (-Z) about the centre, + toward posterior (+X)
        return np.degrees(np.arctan2(p[:, 0] - c[0], -(p[:, 2] - c[1])))

    # the trochlear arc: along the mid-sagittal band (+-3 mm), the angles over which the talus's outline
    # stays within 1 mm of the fitted circle, walking out from the apex (the head and the posterior
    # process lie outside it)
    band = tal.vertices[np.abs(tal.vertices[:, 1] - np.median(dome[:, 1])) < 3.0]
    a_b, r_b = ang(band), np.hypot(band[:, 0] - c[0], band[:, 2] - c[1])
    ends = []
    for sign in (-1, 1):
        last = 0.0
        for lo in np.arange(0.0, 120.0, 5.0):
            sel = (sign * a_b >= lo) & (sign * a_b < lo + 5.0)
            if not sel.any():
                continue
            if abs(r_b[sel].max() - r) > 1.0:
                break
            last = lo + 5.0
        ends.append(sign * last)
    d_tib = pq_tal.signed_distance(tib.vertices)
    # lateral-radiograph view of the plafond: its most anterior and posterior articular points in the
    # mid-sagittal band (distally facing within 60 deg, within 5 mm of the talus), and its circle
    mid_y = np.median(dome[:, 1])
    art = tib.vertices[facing(tib, (0, 0, 1), 0.5) & (-d_tib < 5.0) & (np.abs(tib.vertices[:, 1] - mid_y) < 3.0)]
    lips = (art[np.argmin(art[:, 0])], art[np.argmax(art[:, 0])])  # anterior (-X), posterior (+X)
    pc, pr, _ = fit_circle_xz(art)
    ta, tp = ends
    pa, pp = ang(np.array(lips))
    # dome width along the arc, 10-deg bins: medio-lateral extent of the talus points within 1.5 mm of
    # the fitted circle (the crests bound it)
    widths = []
    v = tal.vertices
    all_up = v[(np.abs(np.hypot(v[:, 0] - c[0], v[:, 2] - c[1]) - r) < 1.5) & (v[:, 2] < c[1])]
    a_all = ang(all_up)
    for lo in np.arange(np.floor(ta / 10) * 10, tp, 10.0):
        sel = all_up[(a_all >= lo) & (a_all < lo + 10)]
        if len(sel) > 5:
            widths.append((lo + 5, float(np.ptp(sel[:, 1]))))
    return {"centre_xz": c, "radius": r, "rms": rms, "troch": (ta, tp), "plafond": (pa, pp), "widths": widths,
            "n_dome": len(dome),
            "lips": lips, "plafond_radius": pr}


def heel(calc: np.ndarray, foot: Foot, prox: np.ndarray, origin: np.ndarray) -> tuple[float, float]:
    """(tuber midline valgus deg, lowest tuber point lateral of the tibial axis mm) in the coronal plane."""
    a = _unit(prox)
    lat = -_unit(foot.medial - (foot.medial @ a) * a)  # lateral, perpendicular to the tibial axis
    u = calc @ foot.long
    tub = calc[u < u.min() + 0.25 * np.ptp(u)]  # posterior quarter: the tuber
    h = tub @ foot.up
    h0 = h.min()
    mids = []
    for lo in np.arange(h0 + 3.0, h0 + 27.0, 3.0):
        sl = tub[(h >= lo) & (h < lo + 3.0)]
        if len(sl) > 8:
            x = sl @ lat
            mids.append((float(sl @ a @ np.ones(len(sl)) / len(sl)), 0.5 * (x.min() + x.max())))
    m = np.array(mids)
    slope = np.polyfit(m[:, 0], m[:, 1], 1)[0]  # lateral shift per mm toward proximal
    valgus = _deg(np.arctan(-slope))  # the inferior end lateral of the superior end = valgus
    H = foot.tuber
    off = (H - origin) - ((H - origin) @ a) * a
    return valgus, float(off @ lat)


def shaft_axis(mesh_w: trimesh.Trimesh, lo: float, hi: float, step: float = 10.0):
    """(proximal axis, point) through the surface-area centroids of slabs lo..hi mm above the plafond."""
    fc, fa = mesh_w.triangles_center, mesh_w.area_faces
    h = -fc[:, 2]  # height above the tibia-frame origin (the plafond point), proximal = -Z
    pts = []
    for a in np.arange(lo, hi, step):
        s = (h >= a) & (h < a + step)
        pts.append((fc[s] * fa[s, None]).sum(0) / fa[s].sum())
    P = np.array(pts)
    c = P.mean(0)
    u = np.linalg.svd(P - c)[2][0]
    return (u if u[2] < 0 else -u), c


def whole_tibia_axes(path: str, tibia_T: np.ndarray) -> dict:
    """Axes of the uncropped tibia in the spec's tibia frame: {name: (proximal axis, point on it)}."""
    m = trimesh.load(path)
    if not m.is_watertight:
        raise SystemExit(f"{path}: not watertight, its inertia axis is undefined")
    ax = tibia_T[:3, :3] @ min_inertia_axis(m)
    cen = trimesh.transform_points(m.center_mass[None, :], tibia_T)[0]
    m.apply_transform(tibia_T)
    return {"whole-tibia minimum-inertia axis (thesis 2.1 on the whole bone)": ((ax if ax[2] < 0 else -ax), cen),
            "whole-tibia diaphysis (slab centroids 40-300 mm)": shaft_axis(m, 40.0, 300.0),
            "distal shaft (slab centroids 50-150 mm above the plafond)": shaft_axis(m, 50.0, 150.0)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "optimized.ankle"))
    ap.add_argument("--forefoot", default=str(ROOT / "meshes" / "forefoot.stl"))
    ap.add_argument("--whole-tibia", help="BodyParts3D FMA24477.stl (uncropped right tibia, same frame)")
    args = ap.parse_args()
    from anklelang.compiler import compile_file

    model = compile_file(args.spec)
    bones = {b.name: b for b in model.bones}
    T = bones["tibia"].T
    calc = world_vertices(bones["calcaneus"])
    foot = Foot.from_meshes(calc, trimesh.load(args.forefoot), T)
    axes = {"spec tibia frame Z (cropped 120 mm tibia)": (np.array([0.0, 0.0, -1.0]), np.zeros(3))}
    if args.whole_tibia:
        axes.update(whole_tibia_axes(args.whole_tibia, T))
    for name, (w_ax, _) in axes.items():
        tilt = _deg(np.arccos(np.clip(w_ax @ [0, 0, -1.0], -1, 1)))
        print(f"{name}: ({w_ax[0]:+.4f}, {w_ax[1]:+.4f}, {w_ax[2]:+.4f}) (proximal) in the spec frame, "
              f"{tilt:.2f} deg from its Z; about Y {_deg(np.arctan2(-w_ax[0], -w_ax[2])):+.2f}, "
              f"about X {_deg(np.arctan2(w_ax[1], -w_ax[2])):+.2f} deg")
    fl = -foot.floor_down
    print(f"BodyParts3D floor normal (up) in the spec frame: ({fl[0]:+.4f}, {fl[1]:+.4f}, {fl[2]:+.4f}); "
          f"plantar plane {_deg(np.arccos(fl @ foot.up)):.2f} deg from the floor")
    print(f"foot long axis {_deg(np.arctan2(foot.long[1], -foot.long[0])):+.1f} deg medial of tibia -X (anterior)")
    floor = foot.on_plane(-foot.floor_down)
    print("\n| tibial axis | foot dorsiflexion from 90 deg (+ DF): tuber-MT1-MT5 plane / BodyParts3D floor | "
          "foot inversion (+): same | hindfoot valgus (+) | lowest tuber point lateral of the axis |")
    print("|---|---|---|---|---|")
    for name, (a, origin) in axes.items():
        df, inv = foot.tibia_angles(a)
        df_f, inv_f = floor.tibia_angles(a)
        val, lat = heel(calc, foot, a, origin)
        print(f"| {name} | {df:+.2f} / {df_f:+.2f} deg | {inv:+.2f} / {inv_f:+.2f} deg | {val:+.2f} deg | {lat:+.1f} mm |")
    print("| published (neutral) | 0 (the 90-deg foot of the jig) | 0 | 2-6 valgus (subtalar, healthy legs) | "
          "within 8 mm in 80 % (Saltzman & el-Khoury 1995) |")

    tal = trimesh.load(bones["talus"].mesh_file)
    tal.apply_transform(bones["talus"].T)
    nav = trimesh.load(bones["navicular"].mesh_file)
    nav.apply_transform(bones["navicular"].T)
    gap = -trimesh.proximity.ProximityQuery(nav).signed_distance(tal.vertices)
    head_c, head_r = fit_sphere(tal.vertices[gap < 2.5])
    mo = mortise(bones)
    body_c = np.array([mo["centre_xz"][0], tal.vertices[:, 1].mean(), mo["centre_xz"][1]])
    tal_ax = head_c - body_c
    tal_inertia = min_inertia_axis(tal)
    print("\n| angle | this foot | published normal (weight-bearing lateral radiograph) |")
    print("|---|---|---|")
    print(f"| calcaneal pitch vs plantar plane / vs BodyParts3D floor | {calcaneal_pitch(calc, foot, foot.up):.1f} / "
          f"{calcaneal_pitch(calc, foot, -foot.floor_down):.1f} deg | 18 +- 5 to 20.5 +- 1 (medians), 10-30 normal |")
    dmid, dt, dti = midline_declination(tal.vertices, foot), foot.declination(tal_ax), foot.declination(tal_inertia)
    dm, dmm = foot.declination(foot.mt_axis[0]), midline_declination(foot.mt[0], foot, 0.0)
    print(f"| talar declination (neck-head midline; trochlear centre -> head centre; inertia axis) | "
          f"{dmid:.1f}; {dt:.1f}; {dti:.1f} deg | ~21 |")
    print(f"| first-metatarsal declination (inertia axis; shaft midline) | {dm:.1f}; {dmm:.1f} deg | 20-21 |")
    print(f"| Meary's angle (talar minus metatarsal declination, + = apex plantar), same talar axes, MT1 inertia axis | "
          f"{dmid - dm:+.1f}; {dt - dm:+.1f}; {dti - dm:+.1f} deg | 0 (abnormal beyond about 4) |")
    print(f"| lateral talocalcaneal angle (talar declination + calcaneal pitch), same talar axes | "
          f"{dmid + calcaneal_pitch(calc, foot, foot.up):.1f}; {dt + calcaneal_pitch(calc, foot, foot.up):.1f}; "
          f"{dti + calcaneal_pitch(calc, foot, foot.up):.1f} deg | (no normal quoted here) |")
    print(f"  talar head sphere r = {head_r:.1f} mm; trochlear circle r = {mo['radius']:.2f} mm "
          f"(rms {mo['rms']:.2f}, {mo['n_dome']} dome vertices), centre x {mo['centre_xz'][0]:+.2f}, z {mo['centre_xz'][1]:+.2f} mm")

    ta, tp = mo["troch"]
    pa, pp = mo["plafond"]
    print("\nTalus in the mortise (angles about the trochlear centre, from proximal, + = posterior):")
    print(f"  trochlear arc (mid-sagittal outline within 1 mm of the circle, 5-deg bins) {ta:+.0f} .. {tp:+.0f} deg ({tp - ta:.0f} deg); plafond lip to lip {pa:+.1f} .. {pp:+.1f} deg "
          f"({pp - pa:.1f} deg)")
    mid = 0.5 * (pa + pp)
    print(f"  plafond centre at {mid:+.1f} deg, trochlear arc centre {0.5 * (ta + tp):+.1f} deg; trochlea beyond the "
          f"plafond's lips: anterior {pa - ta:.1f} deg, posterior {tp - pp:.1f} deg")
    print("  dome width (medio-lateral extent within 1.5 mm of the circle) per 10 deg of arc: "
          + ", ".join(f"{a:+.0f}: {w:.1f}" for a, w in mo["widths"]) + " mm")
    ant, post = mo["lips"]
    print(f"  plafond lips (mid-sagittal): anterior ({ant[0]:+.1f}, {ant[2]:+.1f}), posterior ({post[0]:+.1f}, "
          f"{post[2]:+.1f}) mm (x, z); plafond circle r = {mo['plafond_radius']:.1f} mm (published 20.4 +- 4.0)")
    for name, (a, point) in axes.items():
        chord = (ant - post) * np.array([1.0, 0.0, 1.0])
        ax2 = a * np.array([1.0, 0.0, 1.0])
        adta = _deg(np.arccos(chord @ ax2 / np.linalg.norm(chord) / np.linalg.norm(ax2)))
        print(f"  anterior distal tibial angle against the {name}: {adta:.1f} deg (published 84.0 +- 3.0, 76-92)")
    for name, (a, point) in axes.items():
        rel = np.array([mo["centre_xz"][0], 0.0, mo["centre_xz"][1]]) - point
        off = rel - (rel @ a) * a
        print(f"  trochlear centre from the {name}: {-off[0]:+.2f} mm anterior (+)")
    print("  published: lateral talar station 1.17 +- 0.99 mm (82 ankles, weight-bearing lateral radiographs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

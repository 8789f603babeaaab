"""The model's own subtalar axis, and what it asks of the talus in the jig's eversion (docs/validation.md, session 7).

    .venv/bin/python benchmarks/subtalar_axis.py [--spec specs/optimized.ankle] [--angle 10]
        [--congruence]     # also the rigid least-squares axis of the seated facets (no simulation)
        [--uncovered]      # also: bone inside bone outside every contact sample, at EV11 / EV20

Loaded axis: the talus held, the calcaneus free in five DOFs under the 136.1 N preload (thesis 4.2) and
turned only about tibia X (eversion +, inversion -), so its ligaments and facets choose the rest of its
motion (open chain).  The rotation from the preloaded pose gives the helical axis (elevation of its
anterior end above the horizontal, deviation medial of anterior; Inman 1976, 46 cadaver feet: 42 +- 9
deg up, 23 +- 11 deg medial).  In the jig (calcaneus ry, rz held, talus free) the same relative motion
can only come from the talus: per degree of eversion it would plantarflex by the calcaneus's
dorsiflexion and turn internally by its abduction (the closed-chain coupling of pronation).

`--congruence`: the line about which a rigid turn of the calcaneus (talus fixed, +-8 deg) changes the gaps
of the seated cartilage points least (rms), against Inman's mean axis and the jig's tibia X.
`--uncovered`: a contact samples only its cartilage layers, so bone outside them may pass through the
other bone without force; this counts such vertices at the EV11 (743L) and EV20 end poses.
About 3 s CPU for the loaded axis, 20 s for --congruence, 5 s for --uncovered.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

INMAN = (42.0, 23.0)  # deg: elevation, medial deviation (Inman 1976)

_PROTOCOL = """
protocol STJ_{name} {{
  phase preload {{
    fix tibia
    fix talus
    free calcaneus
    load calcaneus 136.1 N direction (0, 0, -1)
    steps 5
  }}
  phase turn {{
    rotate calcaneus about (1, 0, 0) through landmark calcaneus.centroid angle {deg:g} deg rate 10 deg/s frame tibia
    steps 4
  }}
}}
"""


def axis_angles(v: np.ndarray) -> tuple[float, float]:
    """(elevation, medial deviation) in deg of a direction, taken at its anterior end (tibia frame: -X anterior)."""
    v = -v if v[0] > 0 else v
    v = v / np.linalg.norm(v)
    return float(np.degrees(np.arcsin(-v[2]))), float(np.degrees(np.arctan2(v[1], -v[0])))


def inman_direction(elev: float, med: float) -> np.ndarray:
    e, m = np.radians(elev), np.radians(med)
    return np.array([-np.cos(e) * np.cos(m), np.cos(e) * np.sin(m), -np.sin(e)])


def loaded_axis(spec: str, angle: float) -> None:
    from scipy.spatial.transform import Rotation

    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel
    from eversion_load_path import capture_poses

    text = _PROTOCOL.format(name="EV", deg=angle) + _PROTOCOL.format(name="IN", deg=-angle)
    with tempfile.TemporaryDirectory(dir=ROOT / "specs") as tmp:
        path = Path(tmp) / "stj.ankle"
        path.write_text(f'include "{Path(spec).resolve()}"\n{text}')
        model = compile_file(str(path))
    fm = ForceModel(model)
    ci = fm.index["calcaneus"]
    print("| case (talus held) | calcaneus rotation X / Y / Z (deg) | helical axis: elevation / medial (deg) | "
          "in the jig the talus would: plantarflex / turn (deg per deg of eversion) | converged |")
    print("|---|---|---|---|---|")
    for name in ("EV", "IN"):
        res, seen = capture_poses(model, f"STJ_{name}", fm)
        R_pre = [s[2] for s in seen if s[1] == "preload"][-1]
        deg, _, R, *_ = seen[-1]
        rv = np.degrees(Rotation.from_matrix(R[ci] @ R_pre[ci].T).as_rotvec())
        elev, med = axis_angles(rv)
        print(f"| {'eversion' if name == 'EV' else 'inversion'} {abs(deg):g} | {rv[0]:+.2f} / {rv[1]:+.2f} / {rv[2]:+.2f} | "
              f"{elev:.1f} / {med:.1f} | {-rv[1] / rv[0]:+.2f} / {-rv[2] / rv[0]:+.2f} | {'yes' if res.converged else 'no'} |")
    u = inman_direction(*INMAN)
    print(f"| Inman's mean axis ({INMAN[0]:g} up, {INMAN[1]:g} medial) | | | {-u[1] / u[0]:+.2f} / {-u[2] / u[0]:+.2f} | |")
    print("(+ plantarflexion; turn - = internal)")


def congruence_axis(spec: str) -> None:
    from scipy.optimize import minimize

    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel
    from anklelang.physics.kinematics import axis_angle

    model = compile_file(spec)
    fm = ForceModel(model)
    R0, p0 = fm.neutral()
    ti, ci = fm.index["talus"], fm.index["calcaneus"]
    seated = []
    for s in (s for s in fm.sides if s.contact == "subtalar"):
        _, d, _ = fm.side_geometry(s, R0, p0)
        sel = d - s.thickness < 0.5
        seated.append((s, sel, d[sel]))

    def rms(u, P, ang=8.0):
        tot = w = 0.0
        for a in (ang, -ang):
            Q = axis_angle(u, np.radians(a))
            R, p = R0.copy(), p0.copy()
            R[ci], p[ci] = Q @ R0[ci], Q @ (p0[ci] - P) + P
            for s, sel, d0 in seated:
                _, d, _ = fm.side_geometry(s, R, p)
                tot += float((s.areas[sel] * (d[sel] - d0) ** 2).sum())
                w += float(s.areas[sel].sum())
        return np.sqrt(tot / w)

    x0 = p0[ti][0]  # the axis is placed by where it crosses the frontal plane through the talus origin
    cost = lambda q: rms(inman_direction(q[0], q[1]), np.array([x0, q[2], q[3]])) ** 2
    best = min((minimize(cost, st, method="Nelder-Mead", options=dict(maxiter=600, xatol=0.05, fatol=1e-6))
                for st in ((42, 23, p0[ti][1], 30.0), (20, 40, 0.0, 30.0), (60, 30, 0.0, 25.0))), key=lambda r: r.fun)
    e, m, y, z = best.x
    P = np.array([x0, y, z])
    print(f"\nrigid congruence axis: elevation {e:.1f}, {m:.1f} deg medial, through ({x0:.1f}, {y:.1f}, {z:.1f}) mm: "
          f"rms gap change {np.sqrt(best.fun):.3f} mm at +-8 deg; Inman's mean direction through that point "
          f"{rms(inman_direction(*INMAN), P):.3f} mm; tibia X (the jig's eversion) {rms(np.array([-1.0, 0, 0]), P):.3f} mm")


def uncovered(spec: str) -> None:
    from scipy.spatial import cKDTree

    from anklelang.compiler import compile_file
    from anklelang.geometry.meshes import load_mesh, transformed
    from anklelang.physics.forces import ForceModel
    from eversion_load_path import capture_poses

    model = compile_file(spec)
    fm = ForceModel(model)
    R0, p0 = fm.neutral()
    ti = fm.index["talus"]
    print("\n| pose | bone inside bone | vertices inside | of them outside every layer | deepest of those (mm) | "
          "where (mm from the talus origin) |")
    print("|---|---|---|---|---|---|")
    for protocol, phase in (("EV11_ER21", "evert"), ("EV20", "evert")):
        _, seen = capture_poses(model, protocol, fm)
        deg, _, R, p, *_ = [s for s in seen if s[1] == phase][-1]
        for c in model.contacts:
            layers = [model.layer(n) for n in c.layers]
            for a, b in ((c.bone_a, c.bone_b), (c.bone_b, c.bone_a)):
                if b not in fm.index or not layers:
                    continue
                own = [l.arrays()[0] for l in layers if l.bone == a and len(l.points)]
                ia, ib = fm.index[a], fm.index[b]
                verts = np.asarray(transformed(load_mesh(model.bone(a).mesh_file), model.bone(a).T).vertices, float)
                x = (verts - p0[ia]) @ R0[ia] @ R[ia].T + p[ia]
                d = np.asarray(fm.sdf(b).query((x - p[ib]) @ R[ib])[0], float)
                inside = d < 0.0
                free = inside & (cKDTree(np.concatenate(own)).query(verts)[0] > 1.0 if own else inside)
                if inside.any():
                    where = np.round((x[free] - p[ti]).mean(0), 1) if free.any() else "-"
                    print(f"| {protocol} {phase} {deg:g} | {a} in {b} | {inside.sum()} | {free.sum()} | "
                          f"{(-d[free]).max() if free.any() else 0.0:.2f} | {where} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "optimized.ankle"))
    ap.add_argument("--angle", type=float, default=10.0)
    ap.add_argument("--congruence", action="store_true")
    ap.add_argument("--uncovered", action="store_true")
    args = ap.parse_args()
    loaded_axis(args.spec, args.angle)
    if args.congruence:
        congruence_axis(args.spec)
    if args.uncovered:
        uncovered(args.spec)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where the talocalcaneal ligament sites of specs/common/subtalar.ankle come from.

    .venv/bin/python benchmarks/subtalar_sites.py            # prints the four picks
    .venv/bin/python benchmarks/subtalar_sites.py --figure docs/figures/subtalar_canal.png

The tarsal canal and sinus are the non-articular strip between the talus and calcaneus: talus
underside (vertex normal pointing down) and calcaneus top (normal up) 3-9 mm from the other bone,
with the rigid offsets of common/anatomy.ankle applied (the articular facets are < 1.5 mm apart).
Each site is the vertex of that strip nearest an (x, y) aim in mesh coordinates (+x medial,
+y posterior for this right ankle): the ITCL in the medial canal (sulcus tali over sulcus
calcanei, the calcaneal end 4.5 mm more lateral, so the fibers run inferolaterally), the cervical
ligament in the sinus tarsi (dorsal calcaneus anterior to the posterior facet, to the inferolateral
talar neck).  The printed points are raw mesh coordinates, as the spec's `at` expects.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from anklelang.geometry.meshes import load_mesh  # noqa: E402

# tibia frame axes in mesh coordinates (rows: world X, Y, Z), from `anklec compile specs/refined.ankle`
MESH_TO_WORLD = np.array([[0.376355889668146, 0.9169446583755692, 0.13254711535378327],
                          [0.9230695108963479, -0.3833707798475369, 0.031137167704661694],
                          [0.07936575058345503, 0.11063154448710441, -0.9906875082480463]])
OFFSETS = {"talus": (-0.30, -0.65, 0.36), "calcaneus": (0.53, -0.23, 1.96)}  # tibia frame, mm
AIMS = {"ITCL_tal": ("talus", (-73, -62)), "ITCL_cal": ("calcaneus", (-77, -62)),
        "CL_tal": ("talus", (-83, -76)), "CL_cal": ("calcaneus", (-91, -70))}
GAP = (3.0, 9.0)  # mm: canal/sinus, not facet


def _bones():
    out = {}
    for name in ("talus", "calcaneus"):
        raw = load_mesh(ROOT / "meshes" / f"{name}.stl")
        moved = raw.copy()
        moved.apply_translation(MESH_TO_WORLD.T @ np.array(OFFSETS[name]))
        out[name] = (raw, moved)
    return out


def picks():
    bones = _bones()
    other = {"talus": "calcaneus", "calcaneus": "talus"}
    gaps = {n: trimesh.proximity.ProximityQuery(bones[other[n]][1]).on_surface(bones[n][1].vertices)[1]
            for n in bones}
    out = {}
    for site, (bone, aim) in AIMS.items():
        raw, _ = bones[bone]
        facing = raw.vertex_normals[:, 2] * (-1.0 if bone == "talus" else 1.0) > 0.2
        idx = np.nonzero(facing & (gaps[bone] > GAP[0]) & (gaps[bone] < GAP[1]))[0]
        j = idx[np.argmin(np.linalg.norm(raw.vertices[idx, :2] - np.array(aim), axis=1))]
        out[site] = (raw.vertices[j], float(gaps[bone][j]))
    return out, bones, gaps


def figure(path: Path, bones, gaps) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, name, sign in ((axes[0], "talus", -1.0), (axes[1], "calcaneus", 1.0)):
        V, N = bones[name][0].vertices, bones[name][0].vertex_normals
        m = sign * N[:, 2] > 0.2
        sc = ax.scatter(V[m, 0], V[m, 1], c=np.clip(gaps[name][m], 0, 8), s=3, cmap="jet")
        ax.set_title(f"{name}: distance to the other bone (mm)")
        ax.set_xlabel("mesh x (medial ->)"), ax.set_ylabel("mesh y (posterior ->)"), ax.set_aspect("equal")
        fig.colorbar(sc, ax=ax)
    res, _, _ = picks()
    for site, (p, _) in res.items():
        ax = axes[0] if site.endswith("_tal") else axes[1]
        ax.plot(p[0], p[1], "k*", ms=12), ax.annotate(site, p[:2])
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figure", type=Path)
    args = ap.parse_args()
    res, bones, gaps = picks()
    for site, (p, gap) in res.items():
        print(f"{site:9s} at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm   gap to the other bone {gap:.1f} mm")
    if args.figure:
        figure(args.figure, bones, gaps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How far the CalculiX deck's raised contact shells put each slave node from the other bone, against the mesh.

    python benchmarks/calculix_shell_gaps.py                    # exports the refined ER30 deck to a temp dir
    python benchmarks/calculix_shell_gaps.py DECK.inp           # an exported deck (refined spec)

A cartilage contact in the deck (backends/calculix/offset_contact.py) is each side's layer nodes (on the
bone) against the other bone's faces raised by H; ccx's overclosure is H minus the node's distance to the
plane of the raised face it projects on, so H - overclosure is the bone-to-bone distance ccx uses.  For
every slave node of every shell that projects inside a face (nearest face centres first, as ccx walks), at
neutral, this prints per shell the difference between that distance and the exact distance to the bone's
mesh (trimesh), over the nodes within 0.3 mm of pressure (distance < T + 0.3 mm), area-weighted, and the
static driver's distance field at the same nodes (its B-spline of the same mesh) for comparison.  A
positive difference is a contact that engages later (softer) than the static driver's.
"""
from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from anklelang.compiler import compile_file  # noqa: E402
from anklelang.physics.contact_geometry import _frames, contact_geometry  # noqa: E402
from backends.calculix.deck import export_deck  # noqa: E402
from backends.fe import cartilage_mesh  # noqa: E402
from calculix_pairing import faces, parse_deck, projected  # noqa: E402


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    model = compile_file(str(ROOT / "specs" / "refined.ankle"))
    if argv:
        text = Path(argv[0]).read_text()
    else:
        with tempfile.TemporaryDirectory() as tmp:
            export_deck(model, "ER30", Path(tmp) / "d.inp")
            text = (Path(tmp) / "d.inp").read_text()
    d = parse_deck(text)
    H = {m.group(1): float(m.group(2)) for m in re.finditer(r"contact shell (\w+) of \w+: .*raised ([\d.]+) mm", text)}
    shell_bone = {m.group(1): m.group(2) for m in re.finditer(r"contact shell (\w+) of (\w+):", text)}
    geo = contact_geometry(model)
    index, R0, p0 = _frames(model)
    pairs: dict[str, list] = {}
    for slave, master, inter in d["pairs"]:
        pairs.setdefault(master, []).append((slave, d["onset"][inter]))
    print("| shell (master bone) | raised H (mm) | nodes near pressure | ccx distance − mesh distance: area mean / p10 / p90 (mm) | static field − mesh (mm) |")
    print("|---|---|---|---|---|")
    for master, slaves in pairs.items():
        if master not in H:
            continue
        bone = shell_bone[master]
        mesh = cartilage_mesh.world_mesh(model.bone(bone))
        tri = np.array([d["nodes"][k] for k in faces(d, master).ravel()]).reshape(-1, 3, 3)
        tree = cKDTree(tri.mean(axis=1))
        pts, dccx, T, A = [], [], [], []
        for slave, onset in slaves:
            area: dict[int, float] = {}
            for t in faces(d, slave):
                a, b, c = (d["nodes"][int(k)] for k in t)
                for k in t:
                    area[int(k)] = area.get(int(k), 0.0) + np.linalg.norm(np.cross(b - a, c - a)) / 6.0
            for n, a in area.items():
                f, over = projected(d["nodes"][n], tri, tree)
                if f is not None:
                    pts.append(d["nodes"][n]), dccx.append(H[master] - over), T.append(H[master] - onset), A.append(a)
        pts, dccx, T, A = map(np.asarray, (pts, dccx, T, A))
        _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
        dtrue = np.where(mesh.contains(pts), -dist, dist) if mesh.is_watertight else dist
        dsdf = geo.fields[bone].query((pts - p0[index[bone]]) @ R0[index[bone]])[0]
        near = dtrue < T + 0.3
        err, es = (dccx - dtrue)[near], (dsdf - dtrue)[near]
        print(f"| {master} ({bone}) | {H[master]:.2f} | {int(near.sum())} | {np.average(err, weights=A[near]):+.4f} / "
              f"{np.percentile(err, 10):+.4f} / {np.percentile(err, 90):+.4f} | {np.average(es, weights=A[near]):+.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

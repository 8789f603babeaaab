"""Draw the compiled ligament fibers on the bones: docs/figures/fibers_on_bones.png.

Reads only the compiled model (IR), so the figure shows exactly what the backends
get: bone meshes placed by `mesh_to_world` (offsets included), every fiber of every
ligament and of the IOM from its origin to its insertion point, and the cartilage
sample points.  Four orthographic views in the tibia (world) frame.

    python benchmarks/make_anatomy_figure.py [SPEC] [-o PNG]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from anklelang.compiler import compile_file  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BONE_COLOURS = {"tibia": "wheat", "fibula": "lightblue", "talus": "palegreen",
                "calcaneus": "lightsalmon", "navicular": "plum"}
GROUP_COLOURS = {"deltoid": "tab:red", "lateral": "tab:blue", "syndesmotic": "tab:orange",
                 "midfoot": "tab:purple", "other": "black", "iom": "dimgray"}
UP = np.array([0.0, 0.0, -1.0])  # world +Z is distal, so "up" on the page is -Z
# view name -> direction from the bones toward the viewer (world: +X posterior, +Y medial)
VIEWS = {"anterior": (-1.0, 0.0, 0.0), "lateral": (0.0, -1.0, 0.0),
         "posterior": (1.0, 0.0, 0.0), "medial": (0.0, 1.0, 0.0)}


def world_meshes(model) -> dict[str, trimesh.Trimesh]:
    """Each bone's mesh moved into the world (tibia) frame."""
    out = {}
    for b in model.bones:
        m = trimesh.load(b.mesh_file, force="mesh")
        m.apply_transform(b.T)
        out[b.name] = m
    return out


def fiber_segments(model) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(owner, group, origins (n,3), insertions (n,3)) for every ligament and IOM."""
    segs = []
    for lig in model.ligaments:
        o, i, _ = lig.fibers.arrays()
        segs.append((lig.name, lig.group, o, i))
    for m in model.iom:
        o, i, _ = m.fibers.arrays()
        segs.append((m.name, "iom", o, i))
    return segs


def draw_view(ax, meshes, segs, cartilage, view: str, z_cut: float) -> None:
    """Painter's-algorithm shading of the bones, fibers on top (dashed if hidden)."""
    t = np.asarray(VIEWS[view])
    r = np.cross(UP, t)
    light = 0.7 * t + 0.3 * UP + 0.2 * r
    light /= np.linalg.norm(light)
    polys, colours, depth = [], [], []
    for name, m in meshes.items():
        tri = np.asarray(m.triangles)
        keep = (np.asarray(m.face_normals) @ t > 0) & (tri[:, :, 2].max(axis=1) > z_cut)
        tri = tri[keep]
        shade = 0.35 + 0.65 * np.clip(np.asarray(m.face_normals)[keep] @ light, 0, 1)
        base = np.array(mcolors.to_rgb(BONE_COLOURS.get(name, "lightgrey")))
        polys.append(np.stack([tri @ r, tri @ UP], axis=-1))
        colours.append(np.clip(base * shade[:, None], 0, 1))
        depth.append(tri.mean(axis=1) @ t)
    P, C, D = np.concatenate(polys), np.concatenate(colours), np.concatenate(depth)
    order = np.argsort(D)
    ax.add_collection(PolyCollection(P[order], facecolors=C[order], edgecolors="none"))
    for layer in cartilage:
        p = layer[layer @ t > np.median(layer @ t)]  # the half facing the viewer
        ax.scatter(p @ r, p @ UP, s=0.15, c="teal", alpha=0.12, linewidths=0)
    centre = np.mean([m.centroid for m in meshes.values()], axis=0)
    for _, group, o, i in segs:
        mid_depth = 0.5 * (o + i) @ t
        front = mid_depth >= centre @ t
        for sel, style in ((front, "-"), (~front, ":")):
            if sel.any():
                lines = np.stack([np.stack([o[sel] @ r, o[sel] @ UP], -1),
                                  np.stack([i[sel] @ r, i[sel] @ UP], -1)], axis=1)
                ax.add_collection(LineCollection(lines, colors=GROUP_COLOURS.get(group, "black"),
                                                 linewidths=0.8, linestyles=style))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(f"{view} view")
    ax.set_xticks([])
    ax.set_yticks([])


def make_figure(spec: Path, out: Path, z_cut: float = -200.0) -> Path:
    model = compile_file(spec)
    meshes = world_meshes(model)
    segs = fiber_segments(model)
    cartilage = [np.asarray(c.points, float) for c in model.cartilage]
    fig, axes = plt.subplots(1, 4, figsize=(17, 9))
    for ax, view in zip(axes.ravel(), VIEWS):
        draw_view(ax, meshes, segs, cartilage, view, z_cut)
    handles = [Line2D([], [], color=c, label=g) for g, c in GROUP_COLOURS.items()
               if any(s[1] == g for s in segs)]
    handles.append(Line2D([], [], color="k", linestyle=":", label="fiber behind the bones"))
    handles.append(Line2D([], [], color="teal", marker=".", linestyle="", label="cartilage samples"))
    fig.legend(handles=handles, loc="lower center", ncol=8, frameon=False)
    n = sum(len(s[2]) for s in segs)
    fig.suptitle(f"{model.name}: {len(segs)} fiber sets, {n} fibers, {len(cartilage)} cartilage layers "
                 f"(orthographic views in the tibia frame)")
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("-o", "--output", default=str(ROOT / "docs" / "figures" / "fibers_on_bones.png"))
    args = ap.parse_args()
    print(make_figure(Path(args.spec), Path(args.output)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

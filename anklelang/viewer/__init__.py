"""Self-contained HTML viewer of a compiled model and, optionally, a run's results.

The page embeds its data as JSON and a small Canvas-2D renderer (viewer.js),
so it opens offline and needs no WebGL.
"""
from __future__ import annotations

import csv
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np
from jinja2 import Template

from anklelang.model import Model

BONE_COLORS = {"tibia": (221, 208, 180), "fibula": (204, 190, 160), "talus": (230, 214, 170),
               "calcaneus": (214, 200, 168), "navicular": (226, 205, 160)}


def _round(a, nd=2):
    return np.round(np.asarray(a, float), nd).tolist()


def _bone_payload(model: Model) -> list[dict]:
    from anklelang.geometry.meshes import load_mesh

    out = []
    for b in model.bones:
        mesh = load_mesh(b.mesh_file)
        V = np.c_[mesh.vertices, np.ones(len(mesh.vertices))] @ b.T.T
        out.append({"name": b.name, "vertices": _round(V[:, :3], 2), "faces": mesh.faces.tolist(),
                    "color": list(BONE_COLORS.get(b.name, (210, 200, 180)))})
    return out


def _steps_from_results(results_dir: Path, protocol: str) -> list[dict]:
    path = results_dir / "kinematics.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no kinematics.csv (run `anklec run` with -o {results_dir} first)")
    steps: dict[int, dict] = {}
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            if r["protocol"] != protocol:
                continue
            s = steps.setdefault(int(r["step"]), {"input": float(r["input_deg"]), "bones": {}})
            s["bones"][r["bone"]] = [math.radians(float(r["yaw_deg"])), math.radians(float(r["pitch_deg"])),
                                     math.radians(float(r["roll_deg"])), float(r["dx_mm"]),
                                     float(r["dy_mm"]), float(r["dz_mm"])]
    if not steps:
        raise ValueError(f"{path}: no rows for protocol {protocol!r}")
    return [steps[k] for k in sorted(steps)]


def build_payload(model: Model, protocol: str | None = None, results_dir: Path | None = None) -> dict:
    bones = _bone_payload(model)
    allv = np.concatenate([np.asarray(b["vertices"]) for b in bones])
    fibers, groups = [], []
    for lig in model.ligaments:
        fs = lig.fibers
        fibers.append({"name": lig.name, "group": lig.group, "origin_bone": fs.origin_bone,
                       "insertion_bone": fs.insertion_bone, "origin": _round(fs.origin),
                       "insertion": _round(fs.insertion), "rest": _round(fs.rest_length, 3),
                       "toe": fs.toe, "k": fs.stiffness})
        groups.append(lig.group)
    for m in model.iom:
        fs = m.fibers
        fibers.append({"name": m.name, "group": "IOM", "origin_bone": fs.origin_bone,
                       "insertion_bone": fs.insertion_bone, "origin": _round(fs.origin),
                       "insertion": _round(fs.insertion), "rest": _round(fs.rest_length, 3),
                       "toe": fs.toe, "k": fs.stiffness})
        groups.append("IOM")
    sites = []
    for s in model.sites:
        c, d = np.asarray(s.center), np.asarray(s.direction)
        sites.append({"bone": s.bone, "a": _round(c - 0.5 * s.width * d), "b": _round(c + 0.5 * s.width * d)})
    cart = [{"bone": L.bone, "points": _round(L.points, 2), "thickness": _round(L.thickness, 3)}
            for L in model.cartilage]
    tmax = max([max(L.thickness) for L in model.cartilage if L.thickness] or [1.0])
    steps = _steps_from_results(results_dir, protocol) if (results_dir and protocol) else []
    return {"bones": bones, "fibers": fibers, "groups": list(dict.fromkeys(groups)), "sites": sites,
            "cartilage": cart, "tmax": round(float(tmax), 2),
            "frames": [{"bone": b.name, "origin": list(b.frame.origin), "axes": [list(a) for a in b.frame.axes]}
                       for b in model.bones],
            "origins": {b.name: list(b.frame.origin) for b in model.bones},
            "center": _round(allv.mean(axis=0)), "extent": float(np.ptp(allv, axis=0).max() * 1.15),
            "steps": steps}


def write_viewer(model: Model, out: Path, protocol: str | None = None, results_dir: Path | None = None,
                 width: int = 1000, height: int = 760) -> Path:
    payload = build_payload(model, protocol, results_dir)
    pkg = resources.files("anklelang.viewer")
    page = Template(pkg.joinpath("page.html.j2").read_text()).render(
        title=f"anklelang — {model.title or model.name}",
        subtitle=(f"protocol {protocol}, results from {results_dir}" if payload["steps"] else "model at neutral"),
        data_json=json.dumps(payload, separators=(",", ":")).replace("</", "<\\/"),
        viewer_js=pkg.joinpath("viewer.js").read_text(), width=width, height=height, tmax=payload["tmax"])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    return out

"""`anklec check SPEC...`: report every error and warning, then a per-joint gap table.

Exit 0 when every spec compiles, 1 when any has an error.  The table shows, for each
contact, the initial bone-to-bone gap (negative = overlap) and the residual gap once
the cartilage layers of that joint are in place (a bony contact: the same gap).
"""
from __future__ import annotations

import os
import sys


def add_arguments(p) -> None:
    p.add_argument("specs", nargs="+", metavar="SPEC", help=".ankle files to check")
    p.add_argument("--no-gaps", action="store_true", help="skip the joint gap table")


def bone_gap(a, b) -> dict:
    """min_gap and max_penetration (mm) of two bones as placed: `joint_gap`, ~1.5 s of CPU per pair, so
    kept on disk ($ANKLELANG_CACHE/gaps) by the meshes' sha256, their placements and the code fingerprint."""
    import hashlib
    import json

    import numpy as np

    from anklelang import ir_cache

    h = hashlib.sha256(ir_cache.code_fingerprint().encode())
    for bone in (a, b):
        sha = ir_cache.file_sha256(bone.mesh_file)
        if sha is None:  # not readable: let joint_gap say so
            h = None
            break
        h.update(sha.encode() + np.asarray(bone.T, float).tobytes())
    path = ir_cache.cache_root() / "gaps" / f"{h.hexdigest()}.json" if h is not None else None
    if path is not None:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            pass
    from anklelang.geometry.gaps import joint_gap
    from anklelang.geometry.meshes import load_mesh, transformed

    gap = joint_gap(transformed(load_mesh(a.mesh_file), a.T), transformed(load_mesh(b.mesh_file), b.T))
    got = {"min_gap": float(gap["min_gap"]), "max_penetration": float(gap.get("max_penetration", 0.0))}
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(got))
            os.replace(tmp, path)
        except OSError:
            pass
    return got


def joint_rows(model) -> list[dict]:
    """One row per contact: bones, gap before/after cartilage, layer names."""
    rows = []
    for c in model.contacts:
        gap = bone_gap(model.bone(c.bone_a), model.bone(c.bone_b))
        layers = [model.layer(n) for n in c.layers]
        # a bony contact (no layers) keeps its gap: after = before
        after = min((l.gap_after for l in layers), default=float(gap["min_gap"]))
        rows.append({"joint": c.name, "bones": f"{c.bone_a}-{c.bone_b}", "gap_before": float(gap["min_gap"]),
                     "penetration": gap["max_penetration"], "gap_after": after,
                     "layers": ", ".join(c.layers) or "none (bony)"})
    return rows


def format_rows(rows: list[dict]) -> str:
    head = f"{'joint':<18} {'bones':<22} {'gap before':>11} {'gap after':>10}  layers"
    lines = [head, "-" * len(head)]
    for r in rows:
        after = "-" if r["gap_after"] is None else f"{r['gap_after']:+.2f} mm"
        lines.append(f"{r['joint']:<18} {r['bones']:<22} {r['gap_before']:+8.2f} mm {after:>10}  {r['layers']}")
    return "\n".join(lines)


def run(args) -> int:
    from anklelang.compiler import check_file

    status = 0
    for path in args.specs:
        model, diags = check_file(path)
        for d in diags:
            print(d.render(), file=sys.stderr)
        n_err = sum(d.is_error for d in diags)
        n_warn = len(diags) - n_err
        if model is None:
            status = 1
            print(f"{path}: {n_err} error{'s' if n_err != 1 else ''}, {n_warn} warning{'s' if n_warn != 1 else ''}",
                  file=sys.stderr)
            continue
        print(f"{path}: ok ({len(model.bones)} bones, {len(model.ligaments)} ligaments, {len(model.iom)} IOM, "
              f"{len(model.cartilage)} cartilage layers, {len(model.contacts)} contacts, "
              f"{len(model.protocols)} protocols, {len(model.studies)} studies; {n_warn} warning{'s' if n_warn != 1 else ''})")
        if model.contacts and not args.no_gaps:
            print(format_rows(joint_rows(model)))
    return status

"""How deep each ligament's straight fibers run inside bone during the protocols, not only in the neutral pose.

    nice .venv/bin/python benchmarks/fibers_in_motion.py [--spec specs/optimized.ankle] [-p ER30 -p EV20_ER30 ...]

The compiler's check (lower/fibers._warn_through_bone) looks at the neutral pose only.  A real band wraps
around a bone that moves into its path; a straight fiber then cuts through it and its line of action is
not the ligament's.  This runs each protocol with the static driver (the spec's friction, 3 deg steps),
and at every recorded step puts every fiber's straight line (19 points between its ends) into each bone's
neutral frame and measures how far inside the bone it runs (the same index and depth as the check).
Prints, per ligament, the deepest fiber over all steps, where (protocol, phase, input angle) and how many
fibers exceed the check's 2 mm there.  Nothing is fitted or changed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

THROUGH_MM = 2.0  # the compiler check's threshold (lower/fibers.THROUGH_BONE_MM)
PROTOCOLS = ("ER30", "EV20_ER30", "EV11_ER21", "DF17_ER23", "DF20_ER30", "DF20_EV20_ER30")


def bone_indices(model, fm):
    """Per bone index in fm: its SurfaceIndex on the neutral world mesh (the compiler's sites use the same)."""
    from anklelang.geometry.closest import SurfaceIndex
    from anklelang.geometry.meshes import load_mesh, transformed

    return {fm.index[b.name]: SurfaceIndex.of(transformed(load_mesh(b.mesh_file), b.T)) for b in model.bones}


def depths_at(fm, indices, R, p) -> tuple[np.ndarray, np.ndarray]:
    """Per fiber, the deepest of its 19 line points inside any bone at pose (R, p), and that bone's index."""
    xo, xi = fm.fiber_lengths(R, p)[:2]
    t = np.linspace(0.05, 0.95, 19)
    pts = (xo[:, None, :] + (xi - xo)[:, None, :] * t[None, :, None]).reshape(-1, 3)
    per_bone = np.zeros((len(indices), len(xo)))
    bones = sorted(indices)
    for k, b in enumerate(bones):
        q = (pts - p[b]) @ R[b] @ fm.R0[b].T + fm.p0[b]  # into bone b's neutral pose: R0 R^T (x - p) + p0
        inside = indices[b].columns.inside(q)
        if inside.any():
            d = np.zeros(len(pts))
            d[inside] = indices[b].nearest(q[inside], signed=False)[1]
            per_bone[k] = d.reshape(len(xo), -1).max(axis=1)
    return per_bone.max(axis=0), np.asarray(bones)[per_bone.argmax(axis=0)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "optimized.ankle"))
    ap.add_argument("-p", "--protocol", action="append", help="protocols (default: the six of reference_ankle.py)")
    args = ap.parse_args()
    from eversion_load_path import capture_poses

    from anklelang.compiler import compile_file
    from anklelang.physics.forces import ForceModel

    model = compile_file(args.spec)
    fm = ForceModel(model)
    indices = bone_indices(model, fm)
    owner = np.asarray(fm.fiber_owner_idx)
    worst: dict[str, tuple] = {}
    for protocol in args.protocol or PROTOCOLS:
        _, seen = capture_poses(model, protocol, fm)
        for input_deg, phase, R, p, _axis, _P in seen:
            d, bone = depths_at(fm, indices, R, p)
            for j, name in enumerate(fm.owner_names):
                mine = d[owner == j]
                if len(mine) and (name not in worst or mine.max() > worst[name][0]):
                    worst[name] = (float(mine.max()), int((mine > THROUGH_MM).sum()), len(mine), protocol, phase,
                                   float(input_deg), fm.bones[int(bone[owner == j][mine.argmax()])])
        print(f"{protocol}: {len(seen)} steps", file=sys.stderr)
    print("| ligament | deepest fiber inside bone (mm) | bone | fibers > 2 mm there | where (protocol, phase, input deg) |")
    print("|---|---:|---|---:|---|")
    for name, (dmax, n, of, protocol, phase, deg, bone) in sorted(worst.items(), key=lambda kv: -kv[1][0]):
        print(f"| {name} | {dmax:.2f} | {bone} | {n} of {of} | {protocol}, {phase}, {deg:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

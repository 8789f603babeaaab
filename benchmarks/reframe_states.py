"""A run's pre-rotation states and talus yaws re-expressed in another tibia frame (docs/validation.md, Session 7).

    .venv/bin/python benchmarks/reframe_states.py RUN_FOLDER [RUN_FOLDER ...] --whole-tibia FMA24477.stl

`anklec run` reports every bone's motion as intrinsic Z-Y-X angles of R R0^T and its origin's
displacement, in the spec's tibia frame.  Thesis 2.1's rule (Z = minimum-inertia axis, Y toward the
medial malleolus apex) applied to the uncropped tibia gives another frame Q (columns = its axes in
the spec frame); the same motion there is Q^T (R R0^T) Q and Q^T d.  Printed per run folder: the
DF20 and EV20 states (ends of DF20_ER30's 'dorsiflex' and EV20_ER30's 'evert' phases) of the talus
and fibula, and the Table 13 talus yaws at ER20 / ER30, in both frames.  Rigid algebra on the CSVs.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from anklelang.physics.kinematics import zyx_angles, zyx_matrix  # noqa: E402

CASES = ("ER30", "DF20_ER30", "EV20_ER30", "DF20_EV20_ER30")


def whole_tibia_frame(spec: str, mesh: str) -> np.ndarray:
    """Thesis 2.1's tibia axes computed on `mesh`, as columns in the spec's tibia frame."""
    import trimesh

    from anklelang.compiler import compile_file
    from anklelang.geometry.frames import tibia_frame

    tib = next(b for b in compile_file(spec).bones if b.name == "tibia")
    _, R, _ = tibia_frame(trimesh.load(mesh))
    return tib.T[:3, :3] @ R


def _rows(folder: Path) -> list[dict]:
    with open(folder / "kinematics.csv") as fh:
        return list(csv.DictReader(fh))


def _state(row: dict, Q: np.ndarray) -> tuple[float, float, float, float]:
    """(yaw, pitch, roll deg, dz mm) of one kinematics row in the frame Q."""
    R = zyx_matrix(*(math.radians(float(row[k])) for k in ("yaw_deg", "pitch_deg", "roll_deg")))
    d = np.array([float(row[k]) for k in ("dx_mm", "dy_mm", "dz_mm")])
    y, p, r = (math.degrees(a) for a in zyx_angles(Q.T @ R @ Q))
    return y, p, r, float((Q.T @ d)[2])


def phase_end_row(folder: Path, protocol: str, phase: str, bone: str) -> dict:
    with open(folder / "loads.csv") as fh:
        last = max(int(r["step"]) for r in csv.DictReader(fh) if r["protocol"] == protocol and r["phase"] == phase)
    return next(r for r in _rows(folder) if r["protocol"] == protocol and r["bone"] == bone and int(r["step"]) == last)


def yaw_at(folder: Path, protocol: str, deg: float, Q: np.ndarray) -> float:
    """Talus yaw in frame Q at input angle `deg` of the protocol's last phase (linear between steps)."""
    with open(folder / "loads.csv") as fh:
        loads = [r for r in csv.DictReader(fh) if r["protocol"] == protocol]
    last_phase = loads[-1]["phase"]
    steps = {int(r["step"]): float(r["input_deg"]) for r in loads if r["phase"] == last_phase}
    rows = {int(r["step"]): r for r in _rows(folder) if r["protocol"] == protocol and r["bone"] == "talus"}
    pts = sorted((a, _state(rows[s], Q)[0]) for s, a in steps.items() if s in rows)
    return float(np.interp(deg, [a for a, _ in pts], [y for _, y in pts]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="anklec run output folders (with the Table 12 cases)")
    ap.add_argument("--spec", default=str(ROOT / "specs" / "optimized.ankle"))
    ap.add_argument("--whole-tibia", required=True, help="BodyParts3D FMA24477.stl (the uncropped right tibia)")
    args = ap.parse_args()
    frames = {"spec frame": np.eye(3), "whole-tibia frame": whole_tibia_frame(args.spec, args.whole_tibia)}
    print("| run | frame | DF20 talus yaw / pitch / roll, fibula yaw / dz | EV20 talus yaw / pitch / roll, fibula yaw / dz | "
          "talus yaw ER20 (4 cases) | ER30 (4 cases) |")
    print("|---|---|---|---|---|---|")
    for folder in args.runs:
        for fname, Q in frames.items():
            cells = []
            for proto, phase in (("DF20_ER30", "dorsiflex"), ("EV20_ER30", "evert")):
                t = _state(phase_end_row(folder, proto, phase, "talus"), Q)
                f = _state(phase_end_row(folder, proto, phase, "fibula"), Q)
                cells.append(f"{t[0]:+.1f} / {t[1]:+.1f} / {t[2]:+.1f}, {f[0]:+.1f} / {f[3]:+.2f} mm")
            y20 = " / ".join(f"{yaw_at(folder, c, 20, Q):.1f}" for c in CASES)
            y30 = " / ".join(f"{yaw_at(folder, c, 30, Q):.1f}" for c in CASES)
            print(f"| {folder.name} | {fname} | {cells[0]} | {cells[1]} | {y20} | {y30} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

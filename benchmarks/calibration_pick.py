"""Pick the shipped toe regions from a calibration run's evaluations, with the issue's bands as constraints.

    .venv/bin/python benchmarks/calibration_pick.py out/calib_lm3 [--margin 0.5]

The `calibration` study of specs/optimized.ankle fits four published numbers (Button et al. 2015
talus yaw at ER20 and EV20+ER20, 743L's EV11_ER21 and DF17_ER23 external-rotation torques) with
eq. [2].  On this anatomy the toe regions cannot reach the torques without leaving Button's
ranges (docs/validation.md, "Reference ankle"), so the least-squares end point sits outside them.
This reads every evaluation the run made (DIR/evaluations.jsonl keeps the parameters) and prints
the least-squares point and the one with the smallest eq. [2] objective among those whose talus
yaws lie inside both Button ranges by at least `margin` deg (default 0.5: what friction and the
driver change these targets by, docs/validation.md).  Nothing is simulated here.  When no
evaluation but the start qualifies (the lm's first step jumps to the band's edge), the shipped
point was found along that step: docs/validation.md gives the three points run and their numbers.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

BANDS = {"ER30/talus.yaw@20": (13.3, 2.1), "EV20_ER30/talus.yaw@20": (10.5, 2.8)}
TARGETS = {"ER30/talus.yaw@20": 13.3, "EV20_ER30/talus.yaw@20": 10.5,
           "EV11_ER21/calcaneus.moment": 29.6, "DF17_ER23/calcaneus.moment": 30.6}


def objective(resp: dict[str, float]) -> float:
    """Sum over the four one-record cases of eq. [2]: |model - published| / |published|."""
    return sum(abs(resp[k] - v) / abs(v) for k, v in TARGETS.items())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--margin", type=float, default=0.5)
    args = ap.parse_args()
    rows = []
    for line in (args.run / "evaluations.jsonl").read_text().splitlines()[1:]:
        d = json.loads(line)
        resp = d.get("responses") or {}
        if d.get("status") != "ok" or "params" not in d or not all(k in resp for k in TARGETS):
            continue
        inside = all(abs(resp[k] - c) <= sd - args.margin for k, (c, sd) in BANDS.items())
        rows.append((objective(resp), inside, d["params"], resp))
    if not rows:
        print(f"no complete evaluations with parameters in {args.run}", file=sys.stderr)
        return 1
    best_free = min(rows, key=lambda r: r[0])
    ok = [r for r in rows if r[1]]
    for label, r in (("least squares (any)", best_free), (f"inside Button by >= {args.margin} deg", min(ok, key=lambda r: r[0]) if ok else None)):
        if r is None:
            print(f"{label}: none of {len(rows)} evaluations")
            continue
        print(f"{label}: objective {r[0]:.3f}; " + ", ".join(f"{k} {r[3][k]:.2f}" for k in TARGETS))
        print("   " + ", ".join(f"{k} {v:.3f}" for k, v in r[2].items()))
    print(f"{len(rows)} evaluations, {len(ok)} inside the bands")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

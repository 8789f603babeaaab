"""Recordings generated from a (truth) model plus measurement noise.

Used to prove the diagnosis on concealed effects: the truth spec contains an
effect the diagnosed spec lacks; only these recordings reach the diagnosis.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from anklelang.data import COLUMNS
from anklelang.diagnose.observations import unit_of

NOISE = {"deg": 0.5, "mm": 0.2}  # measurement noise SD (the 0.5 deg, 0.2 mm)


def recordings_from_model(model, cases: dict[str, tuple[str, list[float]]], channels: list[tuple[str, str]],
                          seed: int = 0, noise: dict[str, float] | None = None, step_deg: float | None = None,
                          marker: dict | None = None, contact_resolution: float | None = None,
                          zero_at: str | tuple[str, int] | None = None) -> list[dict]:
    """Rows (data.COLUMNS) for each case -> (protocol, input angles) and (bone, quantity) channel.

    `marker` = {"bone": B, "rotation": (..) deg, "translation": (..) mm} records B through a
    misregistered frame; `zero_at` = a phase name (or last_phase_start) zeroes every channel at
    that pose, (phase, k) at that phase's k-th step (the concealed observation effects; see readout.py).
    """
    from anklelang.diagnose import readout
    from backends.dart import simulate
    from anklelang.physics.forces import ForceModel

    noise = dict(NOISE if noise is None else noise)
    rng = np.random.default_rng(seed)
    from backends.dart.prefix import PrefixStore

    fm = ForceModel(model) if contact_resolution is None else ForceModel(model, contact_resolution=contact_resolution)
    store = PrefixStore()  # the cases' protocols share their preload (the rows of fresh runs, bit for bit)
    rows = []
    for case, (protocol, angles) in cases.items():
        opts = {"step_deg": step_deg} if step_deg else {}
        run = simulate(model, protocol, driver="static", force_model=fm, prefix_store=store, **opts)
        for a in angles:
            for bone, q in channels:
                mk = None
                if marker is not None and bone == marker["bone"]:
                    mk = (marker["rotation"], marker.get("translation", (0, 0, 0)))
                v = readout.as_recorded(run, bone, q, a, mk, zero_at)
                unit = unit_of(q)
                sd = noise[unit]
                rows.append({"case": case, "input_angle_deg": a, "bone": bone, "quantity": q,
                             "value": float(v + rng.normal(0.0, sd)), "sd": sd, "lower": "", "upper": "",
                             "unit": unit})
    return rows


def write_csv(rows: list[dict], path: str | Path) -> Path:
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k in COLUMNS})
    return path

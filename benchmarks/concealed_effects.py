"""Measure every concealed-effect case of tests/test_diagnose.py and print the docs table.

The truth specs stay in the tests (the diagnosis never sees them); this script imports them,
runs each case exactly as the test does, and writes one row per case:

    .venv/bin/python benchmarks/concealed_effects.py [--out out/concealed] [CASE ...]

Writes OUT/CASE/diagnosis.json and OUT/table.md (markdown, for docs/diagnosis.md).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

# kind -> (hold-out, candidate sites per pair), as in the tests
CASES = {"none": (["DF20_ER30"], 1), "potted_fibula": (["DF20_ER30"], 1), "preload": (["DF20_ER30"], 1),
         "achilles": (["DF20_ER30"], 1), "tc_ligament": (["ER30"], 3),
         "tc_between_sites": (["DF20_ER30"], 3), "marker": (["DF20_ER30"], 1),
         "soft_cartilage": (["DF20_ER30"], 1), "fibula_load": (["DF20_ER30"], 1)}


def _params(js: dict) -> str:
    se = js.get("parameters_se", {})
    return ", ".join(f"{k} {v:g}" + (f" ± {se[k]:.2g}" if se.get(k) is not None else "")
                     for k, v in js["parameters"].items()) or "—"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--out", default=str(ROOT / "out" / "concealed"))
    a = ap.parse_args()
    import test_diagnose as T

    rows = ["| truth | verdict | named mechanism | fitted parameters (± SE) | fitted RMS before → after "
            "| held-out before → after (recal. only) | wall s | runs |", "|---|---|---|---|---|---|---|---|"]
    for kind in a.cases:
        hold, sites = CASES[kind]
        out = Path(a.out) / kind
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        js, _ = T._diagnose(kind, out, holdout=hold, sites=sites)
        wall = time.perf_counter() - t0
        r = js["rms"]
        rows.append(f"| {kind} (held out {', '.join(hold)}, {sites} site/pair) | {js['verdict']} | "
                    f"{js['mechanism_key'] or '—'} | {_params(js)} | {r['fitted']['before']} → {r['fitted']['after']} | "
                    f"{r['heldout']['before']} → {r['heldout']['after']} ({r['recalibration_only']['heldout']}) | "
                    f"{wall:.0f} | {js['runs']} |")
        print(rows[-1], flush=True)
    load = os.getloadavg()[0]
    text = "\n".join(rows) + f"\n\nMeasured on {os.cpu_count()} cores, load average {load:.1f} at the end.\n"
    (Path(a.out) / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

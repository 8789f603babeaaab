"""Measure every concealed-effect case of tests/test_diagnose.py and print the docs table.

The truth specs stay in the tests (the diagnosis never sees them); this script imports them,
runs each case exactly as the test does (four Table 12 cases, DF20_EV20_ER30 held out, one
screened site per bone pair), and writes one row per case with the named mechanism, the fitted
physical values against the truth and the held-out change:

    nice -n 10 .venv/bin/python benchmarks/concealed_effects.py [--out out/concealed] [CASE ...]

Writes OUT/CASE/diagnosis.json and OUT/table.md (markdown, for docs/diagnosis.md).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

CASES = ("tc_canal", "fibula_translation", "axial_load", "achilles", "zeroed_after_preload", "heel_lock",
         "marker", "soft_cartilage", "none", "toe_null")


def _fitted_vs_truth(js: dict, truth: dict) -> str:
    p, se = js["parameters"], js.get("parameters_se", {})
    out = []
    for k, v in p.items():
        s = f"{k} {v:g}" + (f" ± {se[k]:.2g}" if se.get(k) is not None else "")
        if k in truth:
            s += f" (truth {truth[k]:g})"
        out.append(s)
    return ", ".join(out) or "—"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--out", default=str(ROOT / "out" / "concealed"))
    a = ap.parse_args()
    import test_diagnose as T

    rows = ["| truth | verdict | named mechanism | fitted (truth) | on a bound | fitted RMS before → after "
            "| held-out before → after (change) | wall s | runs |", "|---|---|---|---|---|---|---|---|---|"]
    for kind in a.cases:
        out = Path(a.out) / kind
        out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        js, _ = T._diagnose(kind, out)
        wall = time.perf_counter() - t0
        r = js["rms"]
        h0, h1 = r["heldout"]["before"], r["heldout"]["after"]
        change = f"{100 * (h1 / h0 - 1):+.0f} %" if h0 else "—"
        named = (js["mechanism_key"] or "—") + (f" ({js['interpretation']})" if js.get("interpretation") else "")
        rows.append(f"| {kind} | {js['verdict']} | {named} | {_fitted_vs_truth(js, T.TRUTH.get(kind, {}))} | "
                    f"{'yes' if js.get('on_bounds') else 'no'} | {r['fitted']['before']} → {r['fitted']['after']} | "
                    f"{h0} → {h1} ({change}) | {wall:.0f} | {js['runs']} |")
        print(rows[-1], flush=True)
    load = os.getloadavg()[0]
    text = "\n".join(rows) + f"\n\nMeasured on {os.cpu_count()} cores, load average {load:.1f} at the end.\n"
    (Path(a.out) / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

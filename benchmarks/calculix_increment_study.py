"""Does ccx's answer converge to the static driver's as its increment shrinks?  Richardson per quantity.

    python benchmarks/calculix_increment_study.py 2=CUT2/ER30.dat 1=CUT1/ER30.dat 0.5=CUT05/ER30.dat \
        0.25=CUT025/ER30.dat --static STATIC/default --static STATIC/every [--time T --at-deg A]

Each H=DAT is a ccx run (a cut deck from one start, benchmarks/calculix_cut_deck.py) turned at
increments of H degrees; its increment at total time T (default: the last) is read as
benchmarks/calculix_end_values.py reads it.  ccx pairs its contacts once per increment (SMALL
SLIDING), so a first-order error in H is expected: f(H) = f0 + C H^p.  Per ligament and for the
reaction moment the table gives f at every H, the observed order p from the three finest
(from the ratio of successive differences, when they keep their sign and shrink), the
extrapolated f0 (Richardson with that p, else p = 1 from the two finest), and f0 against
each static reference: whether the increment is what keeps ccx from the static answer.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
MIN_FORCE = 5.0


def observed_order(hs, fs) -> float | None:
    """p with (f1 - f2) / (f2 - f3) = (h1^p - h2^p) / (h2^p - h3^p) for the last three values, or None
    when the differences change sign or do not shrink (no asymptotic range seen)."""
    (h1, h2, h3), (f1, f2, f3) = hs[-3:], fs[-3:]
    d1, d2 = f1 - f2, f2 - f3
    if d1 * d2 <= 0:
        return None

    def gap(p):
        return (h1 ** p - h2 ** p) / (h2 ** p - h3 ** p) - d1 / d2
    lo, hi = 0.05, 8.0
    if gap(lo) * gap(hi) > 0:
        return None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(lo) * gap(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def richardson(hs: list[float], fs: list[float]) -> tuple[float, float | None]:
    """(f0, observed order or None) from values f at increments hs (coarse to fine), f = f0 + C h^p.

    With three values whose successive differences keep their sign and shrink, the order p is the
    observed one and f0 = f3 - (f2 - f3) h3^p / (h2^p - h3^p); otherwise (two values, or no
    asymptotic range) first order from the two finest."""
    order = observed_order(hs, fs) if len(hs) >= 3 else None
    p = 1.0 if order is None else order
    h2, h3 = hs[-2], hs[-1]
    return fs[-1] - (fs[-2] - fs[-1]) * h3 ** p / (h2 ** p - h3 ** p), order


def table(runs: dict[float, dict], statics: dict[str, dict]) -> list[str]:
    hs = sorted(runs, reverse=True)
    names = sorted(next(iter(runs.values()))["ligaments"])
    ref_names = list(statics)
    head = (["quantity"] + [f"ccx {h:g}°" for h in hs] + ["order p", "extrapolated"]
            + [f"{n}" for n in ref_names] + [f"extrapolated vs {n}" for n in ref_names])
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    quantities = [(n, lambda r, n=n: r["ligaments"][n]) for n in names] + [("moment (Nm)", lambda r: r["moment_Nm"])]
    for name, get in quantities:
        fs = [get(runs[h]) for h in hs]
        refs = [get(statics[n]) if name == "moment (Nm)" else statics[n]["ligaments"].get(name, float("nan"))
                for n in ref_names]
        if name != "moment (Nm)" and max(fs + refs) < MIN_FORCE:
            continue
        f0, p = richardson(hs, fs) if len(hs) >= 2 else (fs[-1], None)
        rel = [f"{100 * (f0 / r - 1):+.1f} %" if r > 0 else "—" for r in refs]
        cells = [name, *(f"{f:.2f}" for f in fs), "—" if p is None else f"{p:.2f}", f"{f0:.2f}",
                 *(f"{r:.2f}" for r in refs), *rel]
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def counts(c: dict, s: dict) -> tuple[int, int, int, int, float, str]:
    """(kinematic values within 1 deg / 0.5 mm, of, ligaments of >= 5 N within 10 %, of, moment %, the largest
    kinematic difference) of one ccx end against one static end, as calculix_end_values.compare counts them."""
    import numpy as np

    nin = nk = w10 = n5 = 0
    worst = (0.0, "")
    for bone, cv in c["kinematics"].items():
        diff = np.array(cv) - np.array(s["kinematics"][bone])
        for i, v in enumerate(diff):
            tol = 1.0 if i < 3 else 0.5
            nk, nin = nk + 1, nin + (abs(v) <= tol)
            if abs(v) / tol > worst[0]:
                worst = (abs(v) / tol, f"{bone} {('yaw', 'pitch', 'roll', 'dx', 'dy', 'dz')[i]} {v:+.2f}")
    for name, f in c["ligaments"].items():
        sf = s["ligaments"].get(name, 0.0)
        if sf >= MIN_FORCE:
            n5 += 1
            w10 += abs(f / sf - 1.0) <= 0.10
    return nin, nk, w10, n5, 100.0 * (c["moment_Nm"] / s["moment_Nm"] - 1.0), worst[1]


def count_table(runs: dict[float, dict], statics: dict[str, dict]) -> list[str]:
    rows = ["| ccx increment | reference | kinematics within 1° / 0.5 mm | largest (° / mm) | ligaments ≥ 5 N within 10 % "
            "| moment |", "|---|---|---|---|---|---|"]
    for h in sorted(runs, reverse=True):
        for name, s in statics.items():
            nin, nk, w10, n5, m, worst = counts(runs[h], s)
            rows.append(f"| {h:g}° | {name} | {nin} / {nk} | {worst} | {w10} / {n5} | {m:+.1f} % |")
    return rows


def main(argv=None) -> int:
    from anklelang.compiler import compile_file
    from calculix_end_values import ccx_end, compare, static_end

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="H=DAT: a ccx .dat turned at increments of H deg")
    ap.add_argument("--static", type=Path, action="append", required=True)
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--time", type=float, help="ccx total time of the increment compared (default: each run's last)")
    ap.add_argument("--at-deg", type=float, help="the static runs' input angle (default: their last)")
    ap.add_argument("--each", action="store_true", help="also print each run against each reference")
    args = ap.parse_args(argv)
    model = compile_file(args.spec)
    runs = {}
    for item in args.runs:
        h, _, path = item.partition("=")
        if not path:
            ap.error(f"{item!r}: give H=DAT")
        runs[float(h)] = ccx_end(Path(path), args.spec, args.protocol, args.time, model=model)
    statics = {folder.name: static_end(folder, args.at_deg) for folder in args.static}
    if args.each:
        for h, r in sorted(runs.items(), reverse=True):
            for folder in args.static:
                print(f"\n# ccx at {h:g} deg increments")
                compare(r, statics[folder.name], str(folder))
    print("\n".join(table(runs, statics)))
    print()
    print("\n".join(count_table(runs, statics)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

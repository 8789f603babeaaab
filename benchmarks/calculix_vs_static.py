"""CalculiX (ccx) vs the static driver on one protocol: end kinematics, ligament forces, timings.

    python benchmarks/calculix_vs_static.py                       # runs both on refined ER30
    python benchmarks/calculix_vs_static.py --static DIR --calculix DIR   # compare finished runs

A finished run is an `anklec run` output folder (summary.json).  Prints a markdown
table for docs/validation.md (CalculiX section): per bone the end yaw/pitch/roll (deg)
and dx/dy/dz (mm) of both, their difference and the issue's tolerance (1 deg / 0.5 mm);
per ligament with a force of at least 5 N in either run the end force and the relative
difference (tolerance 10 %); the reaction moment; and both drivers' seconds.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ANGLES, SHIFTS = ("yaw_deg", "pitch_deg", "roll_deg"), ("dx_mm", "dy_mm", "dz_mm")
MIN_FORCE = 5.0  # N: smaller end forces are listed but not held to the 10 % tolerance


def run(spec: str, protocol: str, driver: str, out: Path, extra: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(ROOT / ".venv" / "bin" / "anklec"), "run", spec, "-p", protocol, "--driver", driver,
                    "-o", str(out), "--no-figures", *extra], check=True)
    return time.perf_counter() - t0


def end(folder: Path, protocol: str, spec: str, step_deg) -> dict:
    """End-of-protocol values of a finished run; for a ccx run that did not finish (no summary.json),
    the last converged increment of its .dat (the deck is re-exported to read it)."""
    summary = folder / "summary.json"
    if summary.exists():
        return json.loads(summary.read_text())["protocols"][protocol]
    sys.path.insert(0, str(ROOT))
    import tempfile

    from anklelang.commands.run import end_values
    from anklelang.compiler import compile_file
    from backends.calculix.deck import export_deck
    from backends.calculix.results import read_dat, read_iterations, to_run_result

    model = compile_file(spec)
    work = folder / "calculix"
    with tempfile.TemporaryDirectory() as tmp:
        info = export_deck(model, protocol, Path(tmp) / "d.inp", step_deg=float(step_deg) if step_deg else None)
    res = to_run_result(model, info, read_dat(work / f"{protocol}.dat"), read_iterations(work / f"{protocol}.sta"),
                        float("nan"))
    last = [r for r in res.loads if r["step"] == res.last_step()][0]
    print(f"partial ccx run: last converged increment in phase {last['phase']} at {last['input_deg']} deg",
          file=sys.stderr)
    return {"driver_seconds": float("nan"), **end_values(res)}


def table(s: dict, c: dict) -> tuple[list[str], bool]:
    ok = True
    rows = ["| bone | quantity | static | CalculiX | difference | within |", "|---|---|---|---|---|---|"]
    for bone in s["kinematics"]:
        for q in ANGLES + SHIFTS:
            a, b = s["kinematics"][bone][q], c["kinematics"][bone][q]
            tol = 1.0 if q in ANGLES else 0.5
            good = abs(b - a) <= tol
            ok &= good
            unit = "deg" if q in ANGLES else "mm"
            rows.append(f"| {bone} | {q.split('_')[0]} ({unit}) | {a:.3f} | {b:.3f} | {b - a:+.3f} | "
                        f"{'yes' if good else '**no**'} (±{tol:g}) |")
    rows += ["", "| ligament | static (N) | CalculiX (N) | difference | within 10 % |", "|---|---|---|---|---|"]
    for lig in s["ligaments"]:
        a, b = s["ligaments"][lig]["force_N"], c["ligaments"][lig]["force_N"]
        big = max(a, b) >= MIN_FORCE
        rel = (b - a) / max(a, 1e-9) if big else float("nan")
        good = (not big) or abs(rel) <= 0.10
        ok &= good
        rows.append(f"| {lig} | {a:.2f} | {b:.2f} | {b - a:+.2f} N" + (f" ({100 * rel:+.1f} %)" if big else "")
                    + f" | {'yes' if good else '**no**'}" + ("" if big else f" (< {MIN_FORCE:g} N)") + " |")
    rows += ["", f"reaction moment: static {s['moment_Nm']:.3f} Nm, CalculiX {c['moment_Nm']:.3f} Nm; "
             f"largest residual: static {s['max_residual']:.2g}, CalculiX (grounding share) {c['max_residual']:.2g}",
             f"driver seconds: static {s['driver_seconds']:.1f} s, CalculiX (ccx wall) {c['driver_seconds']:.1f} s"]
    return rows, ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "specs" / "refined.ankle"))
    ap.add_argument("--protocol", default="ER30")
    ap.add_argument("--static", type=Path, help="a finished static run folder")
    ap.add_argument("--calculix", type=Path, help="a finished calculix run folder")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "calculix_vs_static")
    ap.add_argument("--step-deg", default=None, help="rotation step of both runs")
    args = ap.parse_args(argv)
    extra = ["--step-deg", args.step_deg] if args.step_deg else []
    folders = {}
    for driver, given in (("static", args.static), ("calculix", args.calculix)):
        if given is None:
            given = args.out / driver
            print(f"{driver}: {run(args.spec, args.protocol, driver, given, extra):.1f} s", file=sys.stderr)
        folders[driver] = given
    rows, ok = table(*(end(folders[d], args.protocol, args.spec, args.step_deg) for d in ("static", "calculix")))
    print("\n".join(rows))
    print(f"\nall within the tolerances: {'yes' if ok else 'no'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

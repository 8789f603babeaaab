"""CalculiX (ccx) vs the static driver on one protocol: end kinematics, ligament forces, timings.

    python benchmarks/calculix_vs_static.py                       # runs both on refined ER30
    python benchmarks/calculix_vs_static.py --static DIR --calculix DIR   # compare finished runs
    python benchmarks/calculix_vs_static.py --friction 0 --step-deg 1     # both frictionless
    python benchmarks/calculix_vs_static.py --seat-release after          # the springs' old release step
    python benchmarks/calculix_vs_static.py --static DIR --calculix DIR --attribute   # + which bone's pose

--friction MU gives every contact of both runs that coefficient (0: the frictionless pair that
separates friction's path dependence from the rest); --seat-release LO,HI (shares of the last
rotation) or "after" sets where the deck's seating springs go (deck.SEAT_RELEASE_WINDOW).  With
either, the runs go through the Python API (the CLI has neither option) into the same folders.

A finished run is an `anklec run` output folder (summary.json).  Prints a markdown
table for docs/validation.md (CalculiX section): per bone the end yaw/pitch/roll (deg)
and dx/dy/dz (mm) of both, their difference and the issue's tolerance (1 deg / 0.5 mm);
per ligament with a force of at least 5 N in either run the end force and the relative
difference (tolerance 10 %); the reaction moment; and both drivers' seconds.

--attribute adds two tables.  (1) Each ligament's force recomputed from each run's end bone poses with
the model's fiber law (the deck's springs are the model's fibers, so these equal the tables' forces),
and the change from the static force when ONE bone is put at its ccx pose and the others stay at the
static ones: which bone's pose makes each ligament's difference.  (2) Per ligament and bone, the force
change of the worst 0.5 mm translation and the worst 1 deg rotation (about the bone's origin) of that
bone alone at the static end: how far within the kinematic tolerance the 10 % force tolerance lies.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ANGLES, SHIFTS = ("yaw_deg", "pitch_deg", "roll_deg"), ("dx_mm", "dy_mm", "dz_mm")
MIN_FORCE = 5.0  # N: smaller end forces are listed but not held to the 10 % tolerance


def run(spec: str, protocol: str, driver: str, out: Path, extra: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(ROOT / ".venv" / "bin" / "anklec"), "run", spec, "-p", protocol, "--driver", driver,
                    "-o", str(out), "--no-figures", *extra], check=True)
    return time.perf_counter() - t0


def run_api(spec: str, protocol: str, driver: str, out: Path, step_deg, friction, seat_release,
            friction_side: str = "both") -> float:
    """One run through the API, written as `anklec run` writes it (tables + summary.json)."""
    sys.path.insert(0, str(ROOT))
    from anklelang.commands.run import _finite, _summary
    from anklelang.compiler import compile_file

    model = compile_file(spec)
    t0 = time.perf_counter()
    if driver == "calculix":
        from backends.calculix.solve import run_calculix

        opts = {} if seat_release == "default" else {"seat_release": seat_release}
        opts["friction_side"] = friction_side
        res = run_calculix(model, protocol, workdir=out / "calculix", friction=friction, step_deg=step_deg, **opts)
    else:
        from backends.dart.static import run_static

        res = run_static(model, protocol, friction=friction, **({"step_deg": step_deg} if step_deg else {}))
    seconds = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    res.write_csv(out)
    summary = _summary(model, spec, driver, {protocol: res}, 0.0)
    summary["friction_override"], summary["seat_release"] = friction, str(seat_release)
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=1, default=float))
    return seconds


def end(folder: Path, protocol: str, spec: str, step_deg) -> tuple[dict, tuple | None]:
    """(end-of-protocol values, None) of a finished run.  For a ccx run that did not finish (no
    summary.json): the values of its last converged increment and where it is, (phase index,
    load fraction of the phase, input deg); the deck is re-exported to read the .dat."""
    summary = folder / "summary.json"
    if summary.exists():
        return json.loads(summary.read_text())["protocols"][protocol], None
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
    incs = read_dat(work / f"{protocol}.dat", info.lead_steps)
    res = to_run_result(model, info, incs, read_iterations(work / f"{protocol}.sta", info.lead_steps), float("nan"))
    k = int(incs[-1].time - 1e-9)
    phase, _, release = info.steps[k]
    frac = 1.0 if release else info.phase_share(k, incs[-1].time - k)
    last = [r for r in res.loads if r["step"] == res.last_step()][0]
    print(f"partial ccx run: last converged increment in phase {phase} at {frac:.4f} of it "
          f"({last['input_deg']} deg)", file=sys.stderr)
    index = [p.name for p in model.protocol(protocol).phases].index(phase)
    return {"driver_seconds": float("nan"), **end_values(res)}, (index, frac, last["input_deg"])


def static_at(folder: Path, where: tuple) -> dict:
    """The static run's values at a partial ccx run's point: linear in the phase's load steps."""
    import csv

    index, frac, _ = where
    loads = list(csv.DictReader(open(folder / "loads.csv")))
    phases = list(dict.fromkeys(r["phase"] for r in loads))
    steps = [int(r["step"]) for r in loads if r["phase"] == phases[index]]
    before = [int(r["step"]) for r in loads if phases.index(r["phase"]) < index]
    x = [0.0] + [(i + 1) / len(steps) for i in range(len(steps))]
    step_of = [max(before) if before else 0] + steps

    def interp(values):  # values: step -> number (step 0: neutral = 0)
        ys = [values.get(s, 0.0) for s in step_of]
        return float(np.interp(frac, x, ys))

    kin = list(csv.DictReader(open(folder / "kinematics.csv")))
    lig = list(csv.DictReader(open(folder / "ligaments.csv")))
    out = {"kinematics": {}, "ligaments": {}, "driver_seconds": float("nan"), "max_residual": float("nan"),
           "moment_Nm": interp({int(r["step"]): float(r["moment_Nm"]) for r in loads})}
    for bone in dict.fromkeys(r["bone"] for r in kin):
        out["kinematics"][bone] = {q: interp({int(r["step"]): float(r[q]) for r in kin if r["bone"] == bone})
                                   for q in ANGLES + SHIFTS}
    for name in dict.fromkeys(r["ligament"] for r in lig):
        out["ligaments"][name] = {"force_N": interp({int(r["step"]): float(r["force_N"]) for r in lig
                                                     if r["ligament"] == name})}
    return out


def end_poses(folder: Path, protocol: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """bone -> (R_rel, displacement of its origin) at the run's last step (kinematics.csv)."""
    import csv

    from anklelang.physics.kinematics import zyx_matrix

    rows = [r for r in csv.DictReader(open(folder / "kinematics.csv")) if r["protocol"] == protocol]
    last = max(int(r["step"]) for r in rows)
    return {r["bone"]: (zyx_matrix(*np.deg2rad([float(r[q]) for q in ANGLES])),
                        np.array([float(r[q]) for q in SHIFTS])) for r in rows if int(r["step"]) == last}


def ligament_forces(model, poses: dict) -> dict[str, float]:
    """Each ligament's total fiber force (N) with its bones at `poses` (absent bones at neutral)."""
    from anklelang.physics.fiber import fiber_force

    def place(bone, x):
        if bone not in poses:
            return x
        R, d = poses[bone]
        o = np.asarray(model.bone(bone).frame.origin, float)
        return (x - o) @ R.T + o + d

    out = {}
    for owner, fs in model.fiber_sets():
        a, b, rest = fs.arrays()
        length = np.linalg.norm(place(fs.insertion_bone, b) - place(fs.origin_bone, a), axis=1)
        out[owner] = float(fiber_force(length, rest, fs.toe, fs.stiffness).sum())
    return out


def attribution(model, ps: dict, pc: dict) -> list[str]:
    """Table (1) of --attribute: the ligament forces at each run's poses and each bone's part."""
    bones = [b for b in pc if b in ps and b != model.ground]
    fs, fc = ligament_forces(model, ps), ligament_forces(model, pc)
    rows = ["| ligament | static at its poses (N) | ccx at its poses (N) | ccx − static | "
            + " | ".join(f"{b} at its ccx pose" for b in bones) + " | sum of the parts |",
            "|---" * (5 + len(bones)) + "|"]
    for lig in fs:
        if max(fs[lig], fc[lig]) < MIN_FORCE:
            continue
        parts = [ligament_forces(model, {**ps, b: pc[b]})[lig] - fs[lig] for b in bones]
        d = fc[lig] - fs[lig]
        rows.append(f"| {lig} | {fs[lig]:.2f} | {fc[lig]:.2f} | {d:+.2f} ({100 * d / max(fs[lig], 1e-9):+.1f} %) | "
                    + " | ".join(f"{p:+.1f}" for p in parts) + f" | {sum(parts):+.1f} |")
    return rows


def sensitivity(model, ps: dict, h: float = 1e-3) -> list[str]:
    """Table (2) of --attribute: per ligament and bone, |dF| of the worst 0.5 mm / 1 deg move of that bone."""
    from anklelang.physics.kinematics import rotvec_to_matrix

    bones = [b for b in ps if b != model.ground]
    f0 = ligament_forces(model, ps)
    grad = {}
    for b in bones:
        R, d = ps[b]
        for k in range(6):
            e = np.zeros(3)
            e[k % 3] = h
            moved = (R, d + e) if k < 3 else (rotvec_to_matrix(e) @ R, d)
            fk = ligament_forces(model, {**ps, b: moved})
            for lig in f0:
                grad.setdefault((lig, b), np.zeros(6))[k] = (fk[lig] - f0[lig]) / h
    rows = ["| ligament | static (N) | 10 % (N) | " + " | ".join(f"{b}: 0.5 mm / 1° (N)" for b in bones) + " |",
            "|---" * (3 + len(bones)) + "|"]
    for lig in f0:
        if f0[lig] < MIN_FORCE:
            continue
        cells = [f"{0.5 * np.linalg.norm(grad[(lig, b)][:3]):.0f} / {np.deg2rad(1.0) * np.linalg.norm(grad[(lig, b)][3:]):.0f}"
                 for b in bones]
        rows.append(f"| {lig} | {f0[lig]:.1f} | {0.1 * f0[lig]:.1f} | " + " | ".join(cells) + " |")
    return rows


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
        if max(a, b) < MIN_FORCE:
            good, note = True, f" (both < {MIN_FORCE:g} N)"
        elif a < MIN_FORCE:
            good, note = False, f" (static < {MIN_FORCE:g} N)"
        else:
            rel = (b - a) / a
            good, note = abs(rel) <= 0.10, f" ({100 * rel:+.1f} %)"
        ok &= good
        rows.append(f"| {lig} | {a:.2f} | {b:.2f} | {b - a:+.2f} N{note} | {'yes' if good else '**no**'} |")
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
    ap.add_argument("--friction", type=float, default=None, help="every contact's friction in both runs")
    ap.add_argument("--seat-release", default="default",
                    help='LO,HI: shares of the last rotation in which the seating springs go, or "after"')
    ap.add_argument("--friction-side", default="both", choices=["both", "steadier"],
                    help="the CalculiX deck's friction side (export_deck's friction_side)")
    ap.add_argument("--attribute", action="store_true",
                    help="also: which bone's pose makes each ligament's difference, and the forces' sensitivity")
    args = ap.parse_args(argv)
    extra = ["--step-deg", args.step_deg] if args.step_deg else []
    seat = args.seat_release
    if seat not in ("default", "after"):
        seat = tuple(float(x) for x in seat.split(","))
    elif seat == "after":
        seat = None
    api = args.friction is not None or args.seat_release != "default" or args.friction_side != "both"
    folders = {}
    for driver, given in (("static", args.static), ("calculix", args.calculix)):
        if given is None:
            given = args.out / driver
            if api:
                secs = run_api(args.spec, args.protocol, driver, given,
                               float(args.step_deg) if args.step_deg else None, args.friction, seat,
                               args.friction_side)
            else:
                secs = run(args.spec, args.protocol, driver, given, extra)
            print(f"{driver}: {secs:.1f} s", file=sys.stderr)
        folders[driver] = given
    static, _ = end(folders["static"], args.protocol, args.spec, args.step_deg)
    fe, where = end(folders["calculix"], args.protocol, args.spec, args.step_deg)
    if where is not None:  # compare at the point the ccx run reached
        static = {**static_at(folders["static"], where), "driver_seconds": static["driver_seconds"],
                  "max_residual": static["max_residual"]}
    rows, ok = table(static, fe)
    print("\n".join(rows))
    print(f"\nall within the tolerances: {'yes' if ok else 'no'}")
    if args.attribute:
        sys.path.insert(0, str(ROOT))
        from anklelang.compiler import compile_file

        model = compile_file(args.spec)
        ps = end_poses(folders["static"], args.protocol)
        print("\n" + "\n".join(attribution(model, ps, end_poses(folders["calculix"], args.protocol))))
        print("\n" + "\n".join(sensitivity(model, ps)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

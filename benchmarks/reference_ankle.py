"""The ablation table of docs/validation.md, "Reference ankle": what each change bought.

    nice .venv/bin/python benchmarks/reference_ankle.py -o out/reference      # runs every row
    .venv/bin/python benchmarks/reference_ankle.py -o out/reference --reuse   # tables from the runs

Each row is a cumulative variant, built as a spec that includes the shipped files:
  0  specs/refined.ankle as shipped (the nominal chapter-2 model and protocols)
  1  + the jig boundary conditions (common/mait_jig.ankle)
  2  + the talocalcaneal ligaments at their nominal counts (common/subtalar.ankle)
  3  + their calibrated counts (x2)
  4  + the CF fibular origin at its published footprint  = optimized.ankle without its toe values
  5  + the session-3 toe regions (fitted to EV11_ER21's eversion moment, the wrong channel)
  6  + the fibula turned 8 deg internally in its notch (`turn`)
  7  + toe regions re-calibrated against the external-rotation torques (session 4) = the session-4
     optimized.ankle (rows 2-7 leave out the posterior/medial talocalcaneal ligaments of session 7)
  8  + the posterior and medial talocalcaneal ligaments at their nominal counts (session 7)
  9  specs/optimized.ankle (+ toe regions re-calibrated with them, session 7)
 10  specs/optimized.ankle with friction 0 at every contact (what friction changes)
 11  (not shipped, session 5) the session-4 spec with the tibiocalcaneal band at the top of its Table-5
     fiber range (15 -> 30), the one count that raises the EV11_ER21 torque without the pure-ER cases
 12  (not shipped, session 5) row 11 with the toe regions lm re-fitted with it (all four issue bands
     met; its eversion moment is the reason it is not shipped, docs/validation.md)
 13  (not shipped, session 7) optimized.ankle with the jig's rotations aimed along the foot
     (specs/variants/jig_axes_foot.ankle; its toes fitted in the spec frame)
Every row runs the same protocols with `anklec run --step-deg 3` (static driver; the end states
equal the spec's 0.5 deg steps to 0.1 deg / 0.5 Nm) and the table compares the published numbers:
Button et al. 2015 (talus yaw at ER20, EV20+ER20), specimen 743L (EV11_ER21 peak moment), the
thesis's DF17_ER23 margin, Wei et al. 2012 (DF20+ER30, DF20+EV20+ER30; potted fibula, 1500 N),
the thesis model's ATiF forces and order (Table 13) and its DF20/EV20 states (4.4).  Nothing is
fitted here.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from validation_table13 import load_runs  # noqa: E402

from anklelang.results import peak_moment  # noqa: E402

PROTOCOLS = ("ER30", "EV20_ER30", "EV11_ER21", "DF17_ER23", "DF20_ER30", "DF20_EV20_ER30")
CASES = ("ER30", "DF20_ER30", "EV20_ER30", "DF20_EV20_ER30")
SPECS = ROOT / "specs"
ALL_TOES = ("ATaT", "PTaT", "CT", "TiN", "ATaF", "PTaF", "CF", "ATiF", "PTiF")


COUNTS = "override ligament ITCL { fibers 40 design [10, 40] }\noverride ligament CL { fibers 20 design [5, 20] }\n"
CT_COUNT = "override ligament CT { fibers 30 design [8, 30] }\n"
# The toe regions lm fitted with CT_COUNT (out/calib5, 42 evaluations; docs/validation.md).
CT_COUNT_TOES = "".join(
    f"override ligament {name} {{ toe {toe} mm design [0 mm, {top} mm] }}\n"
    for name, toe, top in (("ATaT", 3.26, 10.4), ("PTaT", 1.90, 6.0), ("CT", 0.0, 11.4), ("PTaF", 0.51, 12.5),
                           ("CF", 0.12, 7.6), ("ATiF", 0.14, 8.3)))
CF_SITE = "override site CF_fib { at (-104.3, -52.3, 42.7) mm }\n"
OPTIMIZED_ROW = 9
STEPS_DEG = (3, 5)
FIBULA_TURN = "override bone fibula { turn angle -8 deg about (0, 0, 1) through (-4.87, -30.88, 11.33) mm }\n"
# The toe regions of the session-3 calibration (lm on the eversion moment; docs/validation.md), with
# the design ranges the overrides must restate.
SESSION3_TOES = "".join(
    f"override ligament {name} {{ toe {toe} mm design [0 mm, {top} mm] }}\n"
    for name, toe, top in (("ATaT", 1.45, 10.4), ("PTaT", 1.8, 6.0), ("CT", 1.28, 11.4), ("TiN", 3.49, 16.6),
                           ("PTaF", 2.42, 12.5), ("CF", 2.10, 7.6), ("ATiF", 1.3, 8.3)))


# Session 7 added the posterior and medial talocalcaneal ligaments to common/subtalar.ankle; the rows
# before it leave them out.
NO_POSTERIOR_TCL = "remove ligament PTCL, MTCL\nremove site PTCL_tal, PTCL_cal, MTCL_tal, MTCL_cal\n"
# The toe regions of the session-4 calibration (lm on the external-rotation torques, before session 7).
SESSION4_TOES = "".join(
    f"override ligament {name} {{ toe {toe} mm design [0 mm, {top} mm] }}\n"
    for name, toe, top in (("ATaT", 2.27, 10.4), ("PTaT", 1.44, 6.0), ("CT", 0.80, 11.4), ("PTaF", 1.53, 12.5),
                           ("CF", 1.30, 7.6), ("ATiF", 0.76, 8.3)))


def _subtalar_nominal() -> str:
    return (f'include "{SPECS}/refined.ankle"\ninclude "{SPECS}/common/mait_jig.ankle"\n'
            f'include "{SPECS}/common/subtalar.ankle"\n' + NO_POSTERIOR_TCL)


def _session4() -> str:
    return f'include "{SPECS}/optimized.ankle"\n' + NO_POSTERIOR_TCL + SESSION4_TOES


ROWS = [
    ("refined.ankle as shipped", f'include "{SPECS}/refined.ankle"\n'),
    ("+ jig boundary conditions", f'include "{SPECS}/refined.ankle"\ninclude "{SPECS}/common/mait_jig.ankle"\n'),
    ("+ talocalcaneal ligaments (nominal 20/10 fibers)", _subtalar_nominal()),
    ("+ their calibrated counts (40/20)", _subtalar_nominal() + COUNTS),
    ("+ CF fibular origin at the published footprint", _subtalar_nominal() + COUNTS + CF_SITE),
    ("+ session-3 toe regions (fitted to the eversion moment)", _subtalar_nominal() + COUNTS + CF_SITE + SESSION3_TOES),
    ("+ fibula turned 8 deg in its notch", _subtalar_nominal() + COUNTS + CF_SITE + SESSION3_TOES + FIBULA_TURN),
    ("+ re-calibrated toe regions (session 4)", _session4()),
    ("+ posterior and medial talocalcaneal ligaments (4/4 fibers)", f'include "{SPECS}/optimized.ankle"\n' + SESSION4_TOES),
    ("+ toes re-calibrated with them = optimized.ankle", f'include "{SPECS}/optimized.ankle"\n'),
    ("optimized.ankle, friction 0", f'include "{SPECS}/optimized.ankle"\n'
     + "".join(f"override contact {c} {{ friction 0 }}\n"
               for c in ("talocrural", "talofibular", "subtalar", "talonavicular", "tibiofibular", "subfibular"))),
    ("(not shipped) session-4 spec + tibiocalcaneal 30 fibers", _session4() + CT_COUNT),
    ("(not shipped) + toes re-fitted with it", _session4() + CT_COUNT + CT_COUNT_TOES),
    ("(not shipped) optimized.ankle, jig along the foot (session 7)", f'include "{SPECS}/variants/jig_axes_foot.ankle"\n'),
]


def run_row(i: int | str, text: str, out: Path) -> Path:
    folder = out / f"row{i}"
    spec = out / f"row{i}.ankle"
    spec.write_text(text)
    for step in STEPS_DEG:  # 3 deg; 5 deg where friction loses an equilibrium at 3 (docs/validation.md)
        cmd = [str(ROOT / ".venv/bin/anklec"), "run", str(spec), "--step-deg", str(step), "--no-figures",
               "-o", str(folder)]
        for p in PROTOCOLS:
            cmd += ["-p", p]
        rc = subprocess.run(cmd, stdout=subprocess.DEVNULL).returncode
        if rc == 0:
            (folder / "step_deg.txt").write_text(f"{step}\n")
            return folder
        print(f"row {i}: anklec run failed at {step} deg steps (exit {rc}; its message is above)",
              file=sys.stderr)
    raise SystemExit(f"row {i} did not converge at {STEPS_DEG} deg steps")


def phase_end(res, phase: str, bone: str, col: str) -> float:
    """The value at the last step of a named phase (the pre-rotation states of thesis 4.4)."""
    steps = [r["step"] for r in res.loads if r["phase"] == phase]
    last = max(steps)
    table = res.ligaments if col in ("force_N", "elongation_mm") else res.kinematics
    key = "ligament" if table is res.ligaments else "bone"
    return next((float(r[col]) for r in table if r["step"] == last and r[key] == bone), float("nan"))


def phase_end_moment(res, phase: str) -> float:
    """The driven moment at the last step of a named phase (the eversion moment at EV20)."""
    rows = [r for r in res.loads if r["phase"] == phase]
    return float(max(rows, key=lambda r: r["step"])["moment_Nm"])


def _step(folder: Path) -> str:
    f = folder / "step_deg.txt"
    return f.read_text().strip() if f.exists() else "3"


def measures(folder: Path) -> dict[str, float | str]:
    runs = load_runs(folder)
    conv = json.loads((folder / "summary.json").read_text())["protocols"]
    peak = {p: peak_moment(runs[p]) for p in runs}  # the last rotation's peak (anklelang.results)
    atif = {c: max(r["force_N"] for r in runs[c].ligaments if r["ligament"] == "ATiF") for c in CASES}
    order = " > ".join(sorted(CASES, key=lambda c: -atif[c]))
    df, ev = runs["DF20_ER30"], runs["EV20_ER30"]
    return {
        "ER20": runs["ER30"].value("talus", "yaw", 20), "EVER20": runs["EV20_ER30"].value("talus", "yaw", 20),
        "ER30": runs["ER30"].value("talus", "yaw", 30), "FY30": runs["ER30"].value("fibula", "yaw", 30),
        "M_EV11_ER21": peak["EV11_ER21"], "M_DF17_ER23": peak["DF17_ER23"],
        "Wei_DF20_ER30": df.value("talus", "yaw", 30), "Wei_DF20_EV20_ER30": runs["DF20_EV20_ER30"].value("talus", "yaw", 30),
        **{f"ATiF_{c}": atif[c] for c in CASES}, "order": order,
        **{f"yaw{a}_{c}": runs[c].value("talus", "yaw", a) for c in CASES for a in (20, 30)},
        "DF20_talus_yaw": phase_end(df, "dorsiflex", "talus", "yaw_deg"),
        "DF20_talus_pitch": phase_end(df, "dorsiflex", "talus", "pitch_deg"),
        "DF20_fibula_yaw": phase_end(df, "dorsiflex", "fibula", "yaw_deg"),
        "DF20_fibula_dz": phase_end(df, "dorsiflex", "fibula", "dz_mm"),
        "DF20_CF": phase_end(df, "dorsiflex", "CF", "force_N"),
        "DF20_CF_dl": phase_end(df, "dorsiflex", "CF", "elongation_mm"),
        "DF20_ATaF_dl": phase_end(df, "dorsiflex", "ATaF", "elongation_mm"),
        "EV20_talus_yaw": phase_end(ev, "evert", "talus", "yaw_deg"),
        "EV20_talus_pitch": phase_end(ev, "evert", "talus", "pitch_deg"),
        "EV20_fibula_yaw": phase_end(ev, "evert", "fibula", "yaw_deg"),
        "EV20_fibula_dz": phase_end(ev, "evert", "fibula", "dz_mm"),
        "EV20_moment": phase_end_moment(ev, "evert"), "EV20_CT": phase_end(ev, "evert", "CT", "force_N"),
        "converged": ("yes" if all(v["converged"] for v in conv.values()) else "NO")
        + ("" if _step(folder) == "3" else f" ({_step(folder)} deg steps)"),
    }


HEAD = ("| variant | ER20 talus yaw | EV20+ER20 | ER30 | EV11_ER21 peak M | DF17_ER23 peak M | "
        "Wei DF20+ER30 | Wei DF20+EV20+ER30 | fibula yaw ER30 | converged |")
PUBLISHED = ("| **published** | **13.3 ± 2.1** (Button) | **10.5 ± 2.8** (Button) | 17.0 (thesis model) | "
             "**29.6 ± 5** (743L) | **≤ 35.6** (thesis) | 18.3 ± 1.8 (Wei) | 26.8 ± 1.4 (Wei) | +4.5 (thesis model) | |")


def markdown(rows: list[tuple[str, dict]]) -> str:
    lines = [HEAD, "|---|---|---|---|---|---|---|---|---|---|", PUBLISHED]
    for name, m in rows:
        lines.append(f"| {name} | {m['ER20']:.1f} | {m['EVER20']:.1f} | {m['ER30']:.1f} | {m['M_EV11_ER21']:.1f} | "
                     f"{m['M_DF17_ER23']:.1f} | {m['Wei_DF20_ER30']:.1f} | {m['Wei_DF20_EV20_ER30']:.1f} | {m['FY30']:+.1f} | "
                     f"{m['converged']} |")
    lines += ["", "| variant | ATiF peak ER30 / DF20+ER30 / EV20+ER30 / DF20+EV20+ER30 (N) | order by peak ATiF |",
              "|---|---|---|",
              "| **thesis model** (Table 13) | 1321 / 2049 / 912 / 1282 | DF20_ER30 > ER30 > DF20_EV20_ER30 > EV20_ER30 |"]
    for name, m in rows:
        lines.append(f"| {name} | " + " / ".join(f"{m['ATiF_' + c]:.0f}" for c in CASES) + f" | {m['order']} |")
    lines += ["", "| variant | DF20: talus yaw / pitch, fibula yaw / dz, CF | EV20: talus yaw / pitch, fibula yaw / dz | "
              "DF20: CF / ATaF length change | EV20: eversion moment, CT |",
              "|---|---|---|---|---|",
              "| **published** | thesis model (4.4, our signs): +6 / -11, +3 / +2.7 mm, 807 N | thesis model: -4 / -2, "
              "-3 / -0.4 mm | in vivo, max DF (de Asla et al. 2009): +1.9 / -2.4 mm | cadaver eversion failure "
              "48.1 ± 12.2 Nm (Parenteau et al. 1998); thesis model deltoid mean 188 N |"]
    for name, m in rows:
        lines.append(f"| {name} | {m['DF20_talus_yaw']:+.1f} / {m['DF20_talus_pitch']:+.1f}, {m['DF20_fibula_yaw']:+.1f} / "
                     f"{m['DF20_fibula_dz']:+.2f} mm, {m['DF20_CF']:.0f} N | {m['EV20_talus_yaw']:+.1f} / "
                     f"{m['EV20_talus_pitch']:+.1f}, {m['EV20_fibula_yaw']:+.1f} / {m['EV20_fibula_dz']:+.2f} mm | "
                     f"{m['DF20_CF_dl']:+.1f} / {m['DF20_ATaF_dl']:+.1f} mm | {m['EV20_moment']:.1f} Nm, {m['EV20_CT']:.0f} N |")
    lines += ["", "| variant | talus yaw at ER20, ER / DF20+ER / EV20+ER / DF20+EV20+ER | same at ER30 |", "|---|---|---|",
              "| **thesis model** (Table 13) | 12.5 / 12.0 / 8.5 / 6.5 | 17.0 / 14.5 / 13.0 / 8.0 |"]
    for name, m in rows:
        lines.append(f"| {name} | " + " / ".join(f"{m['yaw20_' + c]:.1f}" for c in CASES) + " | "
                     + " / ".join(f"{m['yaw30_' + c]:.1f}" for c in CASES) + " |")
    return "\n".join(lines) + "\n"


def figures(folder: Path, out: Path) -> list[Path]:
    """Thesis Figures 35-38 regenerated on one row's runs (the optimized spec)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from anklelang.figures import chapter4_figures

    runs = load_runs(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = chapter4_figures(out, {c: runs[c] for c in CASES})
    thesis = {"ER30": 1321, "DF20_ER30": 2049, "EV20_ER30": 912, "DF20_EV20_ER30": 1282}
    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = range(len(CASES))
    ax.bar([i - 0.2 for i in x], [max(r["force_N"] for r in runs[c].ligaments if r["ligament"] == "ATiF")
                                  for c in CASES], 0.4, label="optimized.ankle")
    ax.bar([i + 0.2 for i in x], [thesis[c] for c in CASES], 0.4, label="thesis model (Table 13)")
    ax.set_xticks(list(x), CASES, fontsize=8), ax.set_ylabel("peak ATiF force (N)"), ax.legend(fontsize=8)
    fig.tight_layout(), fig.savefig(out / "fig35_peak_atif.png", dpi=90), plt.close(fig)
    paths.append(out / "fig35_peak_atif.png")
    ligs = ("ATaT", "PTaT", "CT", "TiN", "ATaF", "PTaF", "CF", "ATiF", "PTiF", "ITCL", "CL", "PTCL", "MTCL")
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5), sharey=True)
    for ax, (proto, phase, title) in zip(axes, (("DF20_ER30", "dorsiflex", "DF20"), ("EV20_ER30", "evert", "EV20"))):
        forces = [phase_end(runs[proto], phase, lig, "force_N") for lig in ligs]
        ax.bar(ligs, forces)
        ax.set_title(f"{title}: ligament forces at the end of the pre-rotation", fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
    axes[0].set_ylabel("force (N)")
    fig.tight_layout(), fig.savefig(out / "fig36_prerotation_forces.png", dpi=90), plt.close(fig)
    paths.append(out / "fig36_prerotation_forces.png")
    return paths


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", type=Path, default=ROOT / "out" / "reference")
    ap.add_argument("--reuse", action="store_true", help="read the rows' runs instead of running them")
    ap.add_argument("--figures", type=Path, help="write Figures 35-38 of the optimized row here")
    ap.add_argument("--rows", default=",".join(str(i) for i in range(len(ROWS))), help="comma list of row numbers")
    ap.add_argument("--variant", nargs=2, action="append", default=[], metavar=("NAME", "TEXT"),
                    help="also a row 'optimized.ankle + TEXT' (spec text appended to its include); --rows '' for only these")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    todo = [(i, *ROWS[i]) for i in (int(x) for x in args.rows.split(",") if x)]
    todo += [(f"v{k}", name, f'include "{SPECS}/optimized.ankle"\n' + text) for k, (name, text) in enumerate(args.variant)]
    rows = []
    for i, name, text in todo:
        folder = args.out / f"row{i}" if args.reuse else run_row(i, text, args.out)
        rows.append((name, measures(folder)))
        print(f"row {i} done: {name}", file=sys.stderr)
    if args.figures:
        for path in figures(args.out / f"row{OPTIMIZED_ROW}", args.figures):
            print(f"wrote {path}", file=sys.stderr)
    md = markdown(rows)
    (args.out / "ablation.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

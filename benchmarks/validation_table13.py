"""Numbers and markdown of docs/validation.md, "Refined model vs the thesis".

    .venv/bin/python benchmarks/validation_table13.py                  # reuse out/validation if complete
    .venv/bin/python benchmarks/validation_table13.py --run            # rerun both models first
    .venv/bin/python benchmarks/validation_table13.py --markdown out/validation/section.md

It needs `anklec run specs/refined.ankle -p ER30 -p DF20_ER30 -p EV20_ER30 -p DF20_EV20_ER30
-p ER30_P500 --compare specs/baseline.ankle -o out/validation` (static driver); with --run, or
when those CSVs are missing, it runs that command itself.  Then it reads the CSVs back and
computes: Table 13 (ATiF force and talus yaw at ER = 20 and 30 deg) beside the thesis's optimised
model (data/thesis_model_table13.csv) and the cadaver data (data/table13_talus_yaw.csv), in both
sign conventions; the order of the cases by peak ATiF force and by talus-yaw magnitude; the
smoothness of the moment and talus-yaw curves, baseline vs refined (local extrema, total
variation); the joint gaps before/after cartilage as `anklec check` computes them.  Figures go to
docs/figures/validation_*.png.  Nothing here is fitted: the script only measures.
"""
from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from anklelang.figures import curve  # noqa: E402
from anklelang.results import RunResult  # noqa: E402

CASES = ("ER30", "DF20_ER30", "EV20_ER30", "DF20_EV20_ER30")
PROTOCOLS = CASES + ("ER30_P500",)
THESIS_LABEL = {"ER30": "ER30", "DF20_ER30": "DF20+ER30", "EV20_ER30": "EV20+ER30",
                "DF20_EV20_ER30": "DF20+EV20+ER30"}
NUMERIC = {"step": int, "iterations": int}


# -- reading -------------------------------------------------------------------
def _read(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k in ("protocol", "bone", "ligament", "contact", "phase"):
                continue
            r[k] = NUMERIC.get(k, float)(v) if v not in ("", None) else float("nan")
    return rows


def load_runs(folder: Path) -> dict[str, RunResult]:
    """RunResults back from the tidy CSVs `anklec run` wrote (one per protocol)."""
    tables = {name: _read(folder / f"{name}.csv") for name in ("kinematics", "ligaments", "loads", "contacts")}
    out = {}
    for proto in dict.fromkeys(r["protocol"] for r in tables["loads"]):
        pick = {k: [r for r in v if r["protocol"] == proto] for k, v in tables.items()}
        out[proto] = RunResult(proto, "static", kinematics=pick["kinematics"], ligaments=pick["ligaments"],
                               loads=pick["loads"], contacts=pick["contacts"])
    return out


def ensure_runs(folder: Path, rerun: bool) -> None:
    complete = all((sub / "loads.csv").is_file() and set(PROTOCOLS) <= set(load_runs(sub))
                   for sub in (folder, folder / "baseline"))
    if complete and not rerun:
        return
    cmd = [str(ROOT / ".venv/bin/anklec"), "run", str(ROOT / "specs/refined.ankle")]
    for p in PROTOCOLS:
        cmd += ["-p", p]
    cmd += ["--compare", str(ROOT / "specs/baseline.ankle"), "-o", str(folder)]
    print("running:", " ".join(cmd), file=sys.stderr)
    subprocess.run(cmd, check=True)


def thesis_values(path: Path) -> dict[tuple[str, str, int], float]:
    """(case, 'ATiF force' | 'talus yaw', input angle) -> value, in OUR right-ankle signs."""
    from anklelang.data import load_recordings

    return {(r.case, f"{r.bone} {r.quantity}", int(round(r.input_angle_deg))): r.value
            for r in load_recordings(path)}


# -- measures --------------------------------------------------------------------
def local_extrema(y: list[float], floor: float) -> int:
    """Interior local extrema: sign changes of the first difference, ignoring steps below `floor`."""
    signs = [1 if b - a > floor else -1 for a, b in zip(y, y[1:]) if abs(b - a) > floor]
    return sum(1 for s, t in zip(signs, signs[1:]) if s != t)


def total_variation(y: list[float]) -> float:
    return sum(abs(b - a) for a, b in zip(y, y[1:]))


def smoothness(res: RunResult, name, quantity, floor: float) -> dict:
    x, y = curve(res, name, quantity)
    tv = total_variation(y)
    net = abs(y[-1] - y[0])
    return {"extrema": local_extrema(y, floor), "tv": tv, "net": net,
            "ratio": tv / net if net > 0 else float("inf"), "x": x, "y": y}


def peak(res: RunResult, name, quantity) -> float:
    return max(curve(res, name, quantity)[1])


def joint_gaps(spec: Path) -> list[dict]:
    """Per contact pair: gap before / after cartilage, as `anklec check` prints them."""
    from anklelang.commands.check import joint_rows
    from anklelang.compiler import compile_file

    return joint_rows(compile_file(str(spec)))


# -- figures -----------------------------------------------------------------------
def table13_figure(refined: dict, thesis: dict, cadaver: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, case in enumerate(CASES):
        colour = f"C{i}"
        for ax, (name, q) in zip(axes, (("ATiF", "force"), ("talus", "yaw"))):
            x, y = curve(refined[case], name, q)
            ax.plot(x, y, color=colour, label=f"{case} (ours)")
            pts = [(a, thesis[(case, f"{name} {q}", a)]) for a in (20, 30) if (case, f"{name} {q}", a) in thesis]
            if pts:
                ax.plot(*zip(*pts), "o", color=colour, mfc="none", ms=8,
                        label="thesis model" if i == 0 else None)
            cpts = [(a, v) for (c, key, a), v in cadaver.items() if c == case and key == f"{name} {q}"]
            if cpts:
                ax.plot(*zip(*cpts), "s", color=colour, ms=6, label="cadaver (Wei/Button)" if i == 0 else None)
    axes[0].set_ylabel("ATiF force (N)")
    axes[1].set_ylabel("talus yaw (deg, right-ankle frame: ER = +)")
    for ax in axes:
        ax.set_xlabel("external rotation of the calcaneus (deg)")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper left")
    fig.suptitle("Table 12 cases, refined model (lines) vs thesis model (circles) and cadavers (squares)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def smoothness_figure(refined: dict, baseline: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, proto in enumerate(("ER30", "ER30_P500")):
        for ax, (name, q, label) in zip(axes, ((None, "moment", "moment (Nm)"), ("talus", "yaw", "talus yaw (deg)"))):
            for runs, style, tag in ((refined, "-", "refined"), (baseline, "--", "baseline")):
                x, y = curve(runs[proto], name, q)
                ax.plot(x, y, style, color=f"C{i}", label=f"{proto} {tag}")
            ax.set_ylabel(label)
    for ax in axes:
        ax.set_xlabel("external rotation of the calcaneus (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Baseline (bony contact) vs refined (cartilage): moment and talus yaw", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# -- markdown ----------------------------------------------------------------------
def _order(values: dict[str, float]) -> str:
    return " > ".join(THESIS_LABEL.get(c, c) for c, _ in sorted(values.items(), key=lambda kv: -kv[1]))


def build(folder: Path, figures: Path) -> tuple[str, dict]:
    refined, baseline = load_runs(folder), load_runs(folder / "baseline")
    thesis = thesis_values(ROOT / "data/thesis_model_table13.csv")
    cadaver = thesis_values(ROOT / "data/table13_talus_yaw.csv")
    nums: dict = {"table13": {}, "smoothness": {}, "peaks": {}, "gaps": {}}
    md = ["### Table 13: ATiF force and talus yaw (static driver, refined spec)", "",
          "Talus yaw in our right-ankle frame (ER = +yaw) and, in brackets, in the thesis's left-foot "
          "convention (yaw sign flipped, docs/anatomy.md).  ATiF force is sign-free.", "",
          "Yaw is relative to the unloaded neutral pose, as in the thesis (2.3.2: non-zero values at 0 deg "
          "of ER come from the earlier phases); the last column is our change over the ER phase alone.", "",
          "| case | ER | ATiF ours (N) | ATiF thesis (N) | talus yaw ours, right [left] | "
          "talus yaw thesis, right [left] | cadaver, right [left] | ours: yaw change in the ER phase |",
          "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for case in CASES:
        r = refined[case]
        for ang in (20, 30):
            f = r.value("ATiF", "force", input_deg=ang)
            yaw = r.value("talus", "yaw", input_deg=ang)
            tf = thesis.get((case, "ATiF force", ang))
            ty = thesis.get((case, "talus yaw", ang))
            cy = cadaver.get((case, "talus yaw", ang))
            dyaw = yaw - curve(r, "talus", "yaw")[1][0]
            nums["table13"][(case, ang)] = {"atif": f, "yaw": yaw, "yaw_change_er": dyaw}
            md.append(f"| {THESIS_LABEL[case]} | {ang} | {f:.0f} | {'' if tf is None else f'{tf:.0f}'} | "
                      f"{yaw:+.1f} [{-yaw:+.1f}] | "
                      + ("—" if ty is None else f"{ty:+.1f} [{-ty:+.1f}]") + " | "
                      + ("—" if cy is None else f"{cy:+.1f} [{-cy:+.1f}]") + f" | {dyaw:+.1f} |")
    peaks = {c: peak(refined[c], "ATiF", "force") for c in CASES}
    yaws = {c: abs(refined[c].value("talus", "yaw", input_deg=30)) for c in CASES}
    t_peaks = {c: thesis[(c, "ATiF force", 30)] for c in CASES}
    t_yaws = {c: abs(thesis[(c, "talus yaw", 30)]) for c in CASES}
    nums["peaks"] = {"atif": peaks, "yaw": yaws}
    md += ["", "| order of the four cases | ours | thesis model |", "|---|---|---|",
           f"| peak ATiF force | {_order(peaks)} | {_order(t_peaks)} |",
           f"| talus-yaw magnitude at ER = 30 | {_order(yaws)} | {_order(t_yaws)} |"]

    xs = curve(refined["ER30"], None, "moment")[0]
    md += ["", "### Smoothness of the curves: baseline (bony) vs refined (cartilage)", "",
           f"Over the external-rotation phase ({len(xs)} points, {xs[1] - xs[0]:.2g} deg steps).  Local extrema = sign changes of "
           "the step-to-step difference (differences below 1e-3 Nm / 1e-3 deg ignored); total variation "
           "(TV) = sum of |differences|; TV / net = 1 for a monotone curve.", "",
           "| protocol | curve | model | local extrema | TV | net change | TV / net |",
           "|---|---|---|---:|---:|---:|---:|"]
    for proto in ("ER30", "ER30_P500"):
        for name, q, unit in ((None, "moment", "Nm"), ("talus", "yaw", "deg")):
            for tag, runs in (("baseline", baseline), ("refined", refined)):
                s = smoothness(runs[proto], name, q, floor=1e-3)
                nums["smoothness"][(proto, q, tag)] = {k: v for k, v in s.items() if k not in ("x", "y")}
                md.append(f"| {proto} | {q} ({unit}) | {tag} | {s['extrema']} | {s['tv']:.2f} | "
                          f"{s['net']:.2f} | {s['ratio']:.2f} |")
    md += ["", "### Joint gaps before / after cartilage (`anklec check`)", "",
           "| joint | bones | baseline (bony) gap, mm | refined: gap before | refined: gap after |",
           "|---|---|---:|---:|---:|"]
    gb = {r["joint"]: r for r in joint_gaps(ROOT / "specs/baseline.ankle")}
    gr = {r["joint"]: r for r in joint_gaps(ROOT / "specs/refined.ankle")}
    def is_bony(r):  # a contact without cartilage layers: joint_rows repeats its gap as "after"
        return r["gap_after"] is None or str(r.get("layers", "")).startswith("none")

    for j, r in gr.items():
        b = gb.get(j)
        after = "bony" if is_bony(r) else f"{r['gap_after']:+.2f}"
        bony = "" if b is None else f"{b['gap_before']:+.2f}"
        md.append(f"| {j} | {r['bones']} | {bony} | "
                  f"{r['gap_before']:+.2f} | {after} |")
    afters = [r["gap_after"] for r in gr.values() if not is_bony(r)]
    befores = [r["gap_before"] for r in gr.values() if not is_bony(r)]
    nums["gaps"] = {"before_min": min(befores), "before_max": max(befores),
                    "after_min": min(afters), "after_max": max(afters)}
    md += ["", f"Articulating (cartilage) pairs: gap before {min(befores):+.2f} to {max(befores):+.2f} mm, "
               f"after {min(afters):+.2f} to {max(afters):+.2f} mm (target < 0.2 mm)."]
    figures.mkdir(parents=True, exist_ok=True)
    table13_figure(refined, thesis, cadaver, figures / "validation_table13.png")
    smoothness_figure(refined, baseline, figures / "validation_smoothness.png")
    md += ["", "![Table 13 cases](figures/validation_table13.png)", "",
           "![baseline vs refined](figures/validation_smoothness.png)"]
    return "\n".join(md) + "\n", nums


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default=str(ROOT / "out/validation"), help="output folder of anklec run --compare")
    ap.add_argument("--run", action="store_true", help="rerun the simulations first")
    ap.add_argument("--figures", default=str(ROOT / "docs/figures"))
    ap.add_argument("--markdown", help="also write the markdown here")
    a = ap.parse_args(argv)
    folder = Path(a.runs)
    ensure_runs(folder, a.run)
    md, _ = build(folder, Path(a.figures))
    if a.markdown:
        Path(a.markdown).write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

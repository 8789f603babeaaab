"""Twin recordings for the toe-region optimization (thesis 3.3) while the 743L curves are not public.

    .venv/bin/python benchmarks/make_twin_recordings.py -o out/twin [--step-deg 0.5] [--seed 1]

Simulates ER21, IR25, EV11 and DF17 of specs/refined.ankle with its own toe regions (the
thesis's Table 10 optimum: the known answer), adds 0.5 deg / 0.2 mm Gaussian noise
(`anklelang.studies.optimize.twin_data`) and writes into DIR:

* `743L_twin.csv`: the recordings, in the tidy format of data/mait2016_743L.csv;
* `twin.ankle`: refined.ankle plus a `data twin743L` block and a `study toe_twin` that is the
  spec's `toe_optimization` pointed at those recordings.

Then `anklec study DIR/twin.ankle toe_twin -o DIR/fit` fits the nine toe regions and should
find them again.  `--step-deg` coarsens the rotation steps of the simulated recordings (faster,
for smoke tests); the fit itself uses the spec's steps.
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = {"ER21": "ER21", "IR25": "IR25", "EV11": "EV11", "DF17": "DF17"}


def coarsened(model, step_deg: float):
    """The model with every rotate phase stepped at about `step_deg` (frozen IR: copies)."""
    protocols = []
    for p in model.protocols:
        phases = [ph.model_copy(update={"steps": max(1, math.ceil(abs(math.degrees(ph.rotation.angle)) / step_deg))})
                  if ph.rotation is not None else ph for ph in p.phases]
        protocols.append(p.model_copy(update={"phases": phases}))
    return model.model_copy(update={"protocols": protocols})


def twin_spec(spec: Path, out: Path, study) -> str:
    rel = os.path.relpath(spec, out)
    vary = ", ".join(f"{v.path} [{v.lower:.6g}, {v.upper:.6g}] mm" for v in study.variables)
    cases = "\n".join(f"  case {c} -> {p}" for c, p in CASES.items())
    return (f"# Written by benchmarks/make_twin_recordings.py: {spec.name} + twin recordings of its own toe regions.\n"
            f'include "{rel}"\n\n'
            f"data twin743L {{\n  file \"743L_twin.csv\"\n{cases}\n}}\n\n"
            f"study toe_twin {{\n  kind optimization\n  method ga\n  vary {vary}\n"
            f"  protocols {', '.join(CASES.values())}\n  data twin743L\n}}\n")


def main(argv=None) -> int:
    from anklelang.compiler import compile_file
    from anklelang.data import COLUMNS
    from anklelang.studies.optimize import twin_data

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", required=True, help="output folder")
    ap.add_argument("--spec", default=str(ROOT / "specs/refined.ankle"))
    ap.add_argument("--step-deg", type=float, default=None, help="rotation step of the simulated recordings")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    out = Path(a.output)
    out.mkdir(parents=True, exist_ok=True)
    spec = Path(a.spec).resolve()
    model = compile_file(str(spec))
    study = model.study("toe_optimization")
    truth = {v.path: model.parameters[v.path] for v in study.variables}
    sim = coarsened(model, a.step_deg) if a.step_deg else model
    records = twin_data(sim, truth, CASES, seed=a.seed)
    with open(out / "743L_twin.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS + ("source",))
        for r in records:
            w.writerow([r.case, f"{r.input_angle_deg:g}", r.bone, r.quantity, f"{r.value:.4f}", f"{r.sd:g}",
                        f"{r.lower:.4f}", f"{r.upper:.4f}", r.unit,
                        f"twin of {spec.name}, seed {a.seed}, toe regions as in the spec"])
    (out / "twin.ankle").write_text(twin_spec(spec, out.resolve(), study))
    print("truth (mm): " + ", ".join(f"{k.split('.')[1]} {v:.2f}" for k, v in truth.items()))
    print(f"wrote {out / '743L_twin.csv'} ({len(records)} recordings) and {out / 'twin.ankle'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

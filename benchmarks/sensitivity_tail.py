"""The tail of one sensitivity response: which samples a linear regression misses, and whether the bones'
weight makes them (docs/validation.md, "Why the fibula's roll is less well explained").

    .venv/bin/python benchmarks/sensitivity_tail.py OUT [--response fibula.roll] [--typical 18]

OUT is an `anklec study specs/refined.ankle sensitivity --samples N -o OUT` directory.  Fits the linear
regression of the response on the normalised design variables, takes the samples beyond 3 SDs of its
residuals (and as many typical ones, |z| < 1), prints what their variables have in common, and evaluates
those design rows again, as a study worker does, with the spec's gravity and with `gravity off`.
"""
from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _timing  # noqa: E402,F401  (BLAS threads = 1 before numpy is imported)


def main(argv=None) -> int:
    import numpy as np
    import pandas as pd

    from anklelang.compiler import compile_file
    from anklelang.studies.doe import maximin_lhs
    from anklelang.studies.model_eval import model_evaluator
    from anklelang.studies.sensitivity import study_variables

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--spec", default=str(_timing.DEFAULT_SPEC))
    ap.add_argument("--study", default="sensitivity")
    ap.add_argument("--response", default="fibula.roll")
    ap.add_argument("--typical", type=int, default=18)
    args = ap.parse_args(argv)

    model = compile_file(args.spec)
    study = model.study(args.study)
    names = [v.name for v in study_variables(study)]
    every = pd.read_csv(args.out / "samples.csv")
    d = every[every.status == "ok"]
    X = d[names].to_numpy(float)
    Xn = (X - X.min(0)) / np.ptp(X, 0)
    y = d[args.response].to_numpy(float)
    A = np.c_[np.ones(len(y)), Xn]
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    z = (res - res.mean()) / res.std()
    tail = d["index"].to_numpy()[np.abs(z) > 3]
    keep = np.abs(z) <= 3
    c2, *_ = np.linalg.lstsq(A[keep], y[keep], rcond=None)
    print(f"{args.response}: R² {1 - res.var() / y.var():.3f}; excess kurtosis {pd.Series(res).kurt():.1f}; "
          f"{len(tail)} samples beyond 3 SDs; R² without them {1 - (y[keep] - A[keep] @ c2).var() / y[keep].var():.3f}")
    mean_tail = Xn[np.abs(z) > 3].mean(0)
    for j in np.argsort(-np.abs(mean_tail - 0.5))[:5]:
        print(f"  {names[j]:24s} mean (normalised 0-1) in the tail {mean_tail[j]:.2f}")
    rng = np.random.default_rng(1)
    typical = rng.choice(d["index"].to_numpy()[np.abs(z) < 1], args.typical, replace=False)
    rows = maximin_lhs(len(every), study_variables(study), int(study.options.get("seed", 0))).rows()
    text = Path(args.spec).read_text()
    off = re.sub(r"(?m)^(\s*)gravity .*$", r"\1gravity off", text, count=1)
    with tempfile.NamedTemporaryFile("w", suffix=".ankle", dir=Path(args.spec).parent, delete=False) as f:
        f.write(off)
    try:
        for label, spec in (("gravity as specified", args.spec), ("gravity off", f.name)):
            m = compile_file(spec)
            ev = model_evaluator(m.to_json(), list(study.responses), list(study.protocols), "static")
            for group, idx in (("tail", tail), ("typical", typical)):
                vals = [ev(rows[int(i)]).get(args.response, float("nan")) for i in idx]
                print(f"{label:22s} {group:8s} mean {np.nanmean(vals):7.2f}: " + " ".join(f"{v:.2f}" for v in vals),
                      flush=True)
    finally:
        Path(f.name).unlink()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

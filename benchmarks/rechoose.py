"""Re-choose from the refits a diagnosis stored: the rule before session 13 (the lowest BIC among the eligible,
leave-one-out only as a gate), session 13's choice on prediction (choose.choice_score, the gate against the spec
as given) and today's (session 14: the prediction must beat the recalibrated model's by DELTA_BIC_MIN, and a fit
on a bound is confirmed only by a better held-out prediction), on the same fits.

    .venv/bin/python benchmarks/rechoose.py OUT/CASE/diagnosis.json ...

No simulation: each ranking row of diagnosis.json that was refitted becomes a stand-in fit (its chi-square,
parameter count, bounds, held-out change and leave-one-out result) and both rules choose among them.  A
diagnosis.json written before session 13 has no per-case fit chi-square nor leverage in its
cross_validation: the prediction rule then counts every left-out case (the harsher reading), said per row.
Prints one markdown row per file: the stored verdict, each rule's best, its score, and whether the held-out
cases confirm it (the verdict that rule would give).
"""
from __future__ import annotations

import json
import sys
from dataclasses import fields
from pathlib import Path
from types import SimpleNamespace as NS

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from anklelang.diagnose import stats  # noqa: E402
from anklelang.diagnose.choose import INDISTINGUISHABLE, bic_of, choice_score, choose  # noqa: E402

EVIDENCE_FIELDS = {f.name for f in fields(stats.Evidence)}


def stand_in_fits(js: dict) -> list:
    out = []
    for r in js["ranking"]:
        e = r.get("evidence")
        if not r.get("refitted") or not e:
            continue
        ev = stats.Evidence(**{k: v for k, v in e.items() if k in EVIDENCE_FIELDS})
        cv = r.get("cross_validation")
        old = cv is not None and "fit_per_case" not in cv
        if old:  # before session 13: each left-out case counts
            cv = {**cv, "fit_per_case": {c: 0.0 for c in cv["per_case"]}}
        skipped = "" if cv is not None or not (ev.passes_lr and ev.passes_bic) else "not cross-validated"
        cand = NS(key=r["key"], k=r["k"], label=r.get("mechanism", r["key"]), family=r["family"],
                  bones=r.get("bones", []), struct={})
        out.append(NS(cand=cand, chi2_mech_recal=ev.chi2_mech, cv=cv, evidence=ev, on_bounds=r.get("on_bounds") or [],
                      alternatives=[], x=[], recal_values={}, cv_skipped=skipped, stored_before_13=old))
    return out


def rechoose(js: dict) -> dict:
    fits = stand_in_fits(js)
    n = js["chi2"]["n_fitted"]
    rk = NS(fits=list(fits), z_base=[0.0] * n, cv_recal=({"chi2": js["cross_validation"]["recalibrated"]}
                                             if js["cross_validation"].get("recalibrated") is not None else None),
            chi2_recal=js["chi2"]["recalibrated"], chi2_base=js["chi2"]["as_specified"], notes=[], best=None,
            chosen=None)
    choose(NS(), rk, None)  # sets every fit's gate (passes_cv) and score, and the choice on prediction
    eligible = [f for f in fits if f.evidence.significant]
    before14 = [f for f in fits if f.evidence.passes_lr and f.evidence.passes_bic and f.evidence.passes_cv]
    return {"bic": bic_rule(before14, n), "prediction": session13_rule(before14, n), "today": rk.best,
            "today_chosen": rk.chosen, "n": n, "notes": rk.notes,
            "old_cv": any(f.stored_before_13 for f in before14)}


def session13_rule(eligible: list, n: int):
    """choose.py of session 13: the lowest score among those passing the gate against the spec as given; one
    answer within INDISTINGUISHABLE in score and BIC, off its bounds, then fewer parameters."""
    if not eligible:
        return None
    top = min(eligible, key=lambda f: (choice_score(f, n), bic_of(f, n)))
    group = [f for f in eligible if choice_score(f, n) - choice_score(top, n) < INDISTINGUISHABLE
             and abs(bic_of(f, n) - bic_of(top, n)) < INDISTINGUISHABLE]
    return min(group, key=lambda f: (bool(f.on_bounds), f.cand.k, choice_score(f, n)))


def bic_rule(eligible: list, n: int):
    """choose.py before session 13: the lowest BIC leads; within INDISTINGUISHABLE of it in BIC and in
    penalised CV (every left-out case counted) one answer, off its bounds, then fewer parameters."""
    if not eligible:
        return None
    top = min(eligible, key=lambda f: bic_of(f, n))
    group = [f for f in eligible if abs(f.evidence.cv_mech - top.evidence.cv_mech) < INDISTINGUISHABLE
             and bic_of(f, n) - bic_of(top, n) < INDISTINGUISHABLE]
    return min(group, key=lambda f: (bool(f.on_bounds), f.cand.k, bic_of(f, n)))


def _cell(f, n, confirmed=None) -> str:
    if f is None:
        return "— (nothing eligible)"
    ok = "confirmed" if (f.evidence.passes_heldout if confirmed is None else confirmed) else "not confirmed"
    return (f"`{f.cand.key}` (BIC {bic_of(f, n):.1f}, score {choice_score(f, n):.1f}; held-out "
            f"{f.evidence.heldout_rms_before:.2f} → {f.evidence.heldout_rms_after:.2f}, {ok})")


def main(paths: list[str]) -> None:
    print("| diagnosis.json | stored verdict | BIC rule (before 13) | prediction rule (session 13) | "
          "today's rule (session 14) |")
    print("|---|---|---|---|---|")
    for p in paths:
        js = json.loads(Path(p).read_text())
        got = rechoose(js)
        note = " (stored before session 13: every left-out case counted)" if got["old_cv"] else ""
        rejected = "; ".join(x for x in got["notes"] if x.startswith("best rejected") or "at its bound" in x)
        today = _cell(got["today"], got["n"], got["today_chosen"] is not None) if got["today"] is not None else \
            "— (nothing eligible)"
        print(f"| {p} | {js['verdict']} {js.get('mechanism_key') or ''} | {_cell(got['bic'], got['n'])} | "
              f"{_cell(got['prediction'], got['n'])}{note} | {today}" + (f"; {rejected}" if rejected else "") + " |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])

"""Choose among the refitted mechanisms on prediction, and say what the data cannot separate.

Every refit is scored by its fit (BIC: chi-square + k ln n, the parameter-count
penalty) and by its leave-one-case-out chi-square plus k ln n.  A mechanism is eligible when it passes the
likelihood-ratio and BIC tests against recalibration on the fitted cases and,
fitted without each case in turn, still predicts the left-out cases better than
the spec as given does after the penalty (the gate; unchanged by the choice below).

The eligible are ranked on **prediction** (`choice_score`, session 13): the sum over the fitted cases
of each left-out case's chi-square, predicted with the parameters re-fitted to the others, + k ln n.
A left-out case counts as a test unless only it shows the mechanism: its leverage
(crossvalidate.leverage: the largest share of the information on a direction of the parameters its
prediction depends on that the case holds itself) is LEVERAGE_MAX or more, i.e. on some such direction
the others hold less than a ninth of what it holds.  Then the others cannot pin the mechanism down, so
its left-out chi-square says nothing about it (a band only external rotation loads, left out with
ER30: fitted without ER30 the talocalcaneal band predicted ER30 with chi-square 484, 69 in the fit,
and ranking on that chose a lateral stiffening, session 4): that case counts with its chi-square in
the fit to all fitted cases, as BIC counts it.  Below that the left-out chi-square counts: the re-fit
to the others is shrunk by how much they gain from it (crossvalidate.py), so others with little
information leave the parameters near the fit, and what a case with a high share still loses is the
mechanism's inconsistency (talofibular_band, session 13: fitted without EV20_ER30, which holds 0.76
of the information on its coefficient, the talofibular friction mispredicts it by 23.7 of chi-square,
where a right one-parameter model would lose h (2 - h) / (1 - h) = 3.9 on average at h = 0.76, unit
noise, linear response, before the shrink).  A mechanism with no parameter to re-fit
(a DOF set, a tare pose) is predicted by its fit in every case: its score is its BIC.  A left-out
case never counts below its chi-square in the fit (a one-step re-fit that predicts a case better than
the fit that saw it is the step's artefact), so every score is at least the BIC: a fit INDISTINGUISHABLE
or more behind the best score on BIC can be neither chosen nor one answer with it (rank.py does not
cross-validate it).  So BIC decides where the leave-one-out is undefined (one fitted case) or is no
test (no other case shows the mechanism), the prediction wherever it is one: a fitted parameter that
the other cases want elsewhere (each case its own friction coefficient) costs what it mispredicts.

The lowest score leads; eligible mechanisms whose score and BIC both differ from it by less than
INDISTINGUISHABLE are one answer for these data: among them the one with no parameter on a bound,
then the one with fewer parameters, is chosen (a zero-parameter explanation that predicts as well
beats a bound-hitting fitted one), and the others (those not stopped by a bound) are listed with the
unrecorded channel that differs most between them (the measurement that would separate them).
The held-out cases only confirm the choice.

**The zero-parameter explanation is the recalibrated model** (session 14, `beats_recalibration`): a
mechanism is eligible only if its score is below the recalibrated model's leave-one-out chi-square (its
toes held, so its fit: nothing of it is re-fitted) by more than DELTA_BIC_MIN, the margin the fit must
already show on BIC.  The score is a BIC whose chi-square counts the left-out predictions where they test
the mechanism, so this asks the mechanism to stay decisive evidence when judged by what it predicts.  The
gate before compared the prediction with the spec *as given* only: a toe change alone makes that misfit
large, so a mechanism that fitted part of what one linearised toe step leaves (toe_null: the syndesmotic
ligaments 10 x stiffer) passed it however little it predicted.

**A fit on a bound is reported with what supports it** (session 14, `bound_unconfirmed`): its parameter did
not reach its optimum (the data want more than the mechanism allows, or another mechanism is at work), the
leave-one-out re-fit cannot move it outward (each left-out chi-square then equals the fit's: no test), and a
held-out case within noise that does not improve (the confirmation's "within noise and not worse") cannot
test it either; when all three hold, the verdict says so: only the fitted cases' fit supports it.  It is not
a gate: the held-out cases stay a confirmation, not a part of the choice (the lead's ruling, session 14).
"""
from __future__ import annotations

import math

from anklelang.diagnose.observations import unit_of
from anklelang.diagnose.stats import DELTA_BIC_MIN, HELDOUT_GAIN_MIN

LEVERAGE_MAX = 0.9  # a left-out case holding this share of the information its prediction needs or more: no test
INDISTINGUISHABLE = 10.0  # penalised CV chi-square difference below which the data cannot separate two
NOISE = {"deg": 0.5, "mm": 0.2}  # typical recording noise, to say how measurable a difference is


def penalised_cv(fit, n: int) -> float:
    if fit.cv is None:
        return fit.chi2_mech_recal + fit.cand.k * math.log(max(n, 2))
    return fit.cv["chi2"] + fit.cand.k * math.log(max(n, 2))


def bic_of(fit, n: int) -> float:
    """BIC of a refit with its recalibration (chi-square + k ln n; the toes are in every model alike)."""
    return fit.chi2_mech_recal + fit.cand.k * math.log(max(n, 2))


def unrefitted(fit) -> bool:
    """A fit with parameters that was left at its best start (rank.DOMINATED: no Jacobian): it cannot be
    cross-validated (there is nothing to re-fit it from), so it cannot pass the gate nor be chosen."""
    return bool(fit.cand.k) and getattr(fit, "J", True) is None


def cases_tested(fit) -> dict[str, bool]:
    """For each fitted case, whether its left-out prediction tests the mechanism: nothing was re-fitted (the
    prediction is the fit's, no parameter saw the case), or not only the case shows the mechanism (its
    leverage below LEVERAGE_MAX).  {} when not cross-validated."""
    cv = fit.cv or {}
    per_case = cv.get("per_case") or {}
    lev = cv.get("leverage")
    if not cv.get("refitted_parameters", 1.0) or lev is None:  # (no leverage: every case counts, the harsher)
        return {c: True for c in per_case}
    return {c: lev.get(c, 0.0) < LEVERAGE_MAX for c in per_case}


def choice_score(fit, n: int) -> float:
    """The penalised prediction the choice ranks on (module docstring): each fitted case's left-out
    chi-square where that tests the mechanism, else its chi-square in the fit; never below the fit's; + k ln n.
    BIC where the leave-one-out is undefined (one fitted case) or was not run."""
    cv = fit.cv or {}
    per_case, in_fit = cv.get("per_case"), cv.get("fit_per_case")
    if not per_case or in_fit is None:
        return bic_of(fit, n)
    tested = cases_tested(fit)
    total = sum(max(per_case[c], in_fit.get(c, 0.0)) if tested[c] else in_fit.get(c, per_case[c])
                for c in per_case)
    return max(total, fit.chi2_mech_recal) + fit.cand.k * math.log(max(n, 2))


def beats_recalibration(fit, n: int, cv_recal: float) -> bool:
    """The prediction gate against the zero-parameter explanation (module docstring): the recalibrated model's
    leave-one-out chi-square minus the fit's choice score above DELTA_BIC_MIN."""
    return bool(cv_recal - choice_score(fit, n) > DELTA_BIC_MIN)


def bound_unconfirmed(fit) -> bool:
    """A fit on a bound whose held-out cases do not show a better prediction (module docstring: a drop of the
    held-out RMS by HELDOUT_GAIN_MIN; no held-out cases: nothing to say)."""
    gain = fit.evidence.heldout_gain
    return bool(fit.on_bounds) and gain is not None and not gain >= HELDOUT_GAIN_MIN


def recalibrated_cv(rk) -> float:
    """The recalibrated model's leave-one-out chi-square (its fit: its toes are held, nothing re-fitted)."""
    return rk.cv_recal["chi2"] if rk.cv_recal else rk.chi2_recal


def choose(ev, rk, obs) -> None:
    n = len(rk.z_base)
    cv_recal = recalibrated_cv(rk)
    for f in rk.fits:
        e = f.evidence
        e.cv_recal = cv_recal
        e.cv_mech = penalised_cv(f, n)
        e.delta_cv = rk.chi2_base - e.cv_mech  # against the spec as given (its prediction has no parameter)
        # a fit too far behind the leader to be chosen was not cross-validated (rank.cross_validate_contenders)
        # (a fit left at its start, rank.DOMINATED, has no Jacobian: nothing to re-fit it from, no test)
        e.passes_cv = bool(e.delta_cv > 0) and not getattr(f, "cv_skipped", "") and not unrefitted(f)
        e.bic = bic_of(f, n)
        e.score = choice_score(f, n)
        e.delta_pred = cv_recal - e.score  # against the recalibrated model (session 14)
        e.passes_pred = beats_recalibration(f, n, cv_recal)

    def bic(f):
        return bic_of(f, n)

    def score(f):
        return f.evidence.score

    # among the eligible the best prediction for its parameter count leads (choice_score: the left-out
    # cases where they test the mechanism, the fit where nothing else shows it)
    eligible = sorted([f for f in rk.fits if f.evidence.significant], key=lambda f: (score(f), bic(f)))
    rk.fits.sort(key=lambda f: (not f.evidence.significant, score(f) if f.evidence.significant else bic(f)))
    # the best fit that passes every test but the prediction against the recalibrated model: reported
    rejected = sorted([f for f in rk.fits if f.evidence.passes_lr and f.evidence.passes_bic and f.evidence.passes_cv
                       and not f.evidence.passes_pred], key=score)
    if rejected and (not eligible or score(rejected[0]) < score(eligible[0])):
        r = rejected[0]
        rk.notes.append(
            f"best rejected: {r.cand.label} ({r.cand.key}) fits better than the recalibrated model (ΔBIC "
            f"{r.evidence.delta_bic:.1f}) but does not predict the left-out fitted cases better than it by more than "
            f"{DELTA_BIC_MIN:g} (score {score(r):.1f} against the recalibrated model's leave-one-out chi-square "
            f"{cv_recal:.1f})" + ("; at its bound: " + r.on_bounds[0] if r.on_bounds else ""))
    if not eligible:
        return
    top = eligible[0]
    # one answer: the data separate neither their predictions nor their fits
    group = [f for f in eligible if score(f) - score(top) < INDISTINGUISHABLE
             and abs(bic(f) - bic(top)) < INDISTINGUISHABLE]
    best = min(group, key=lambda f: (bool(f.on_bounds), f.cand.k, score(f)))
    seen = {reading(best.cand)}
    for f in group:
        sig = reading(f.cand)
        if f is best or sig in seen or f.on_bounds:
            continue  # a fit stopped by a bound did not reach its optimum: not an equal explanation
        seen.add(sig)
        best.alternatives.append({"key": f.cand.key, "mechanism": f.cand.label,
                                  "score_difference": round(score(f) - score(best), 2),
                                  "separated_by": separating_measurement(ev, best, f, obs)})
    rk.best = best
    if best.evidence.passes_heldout:
        rk.chosen = best
        if bound_unconfirmed(best):
            h = best.evidence
            rk.notes.append(
                f"{best.cand.label} is at its bound ({best.on_bounds[0]}) and does not predict the held-out case(s) "
                f"better (normalised RMS {h.heldout_rms_before:.2f} -> {h.heldout_rms_after:.2f}, a drop of "
                f"{100 * (h.heldout_gain or 0):.0f} %): neither they nor the leave-one-out (which cannot move a "
                "parameter on its bound) test it, so only the fitted cases' fit supports it")
    else:
        h = best.evidence
        rk.notes.append(
            f"the best explanation of the fitted cases, {best.cand.label}, did not predict the held-out case(s) "
            f"(normalised RMS {h.heldout_rms_before:.2f} -> {h.heldout_rms_after:.2f}): it is not confirmed, "
            "so no missing physics is claimed")


def reading(cand) -> tuple:
    """What makes two candidates other physical readings (listed as alternatives) rather than variants of one
    (a band at another place of its window): the family and bones, for a hold its DOF set (the fibula held in
    ty rz and in tz rz are other rigs), and the parameter count (a ligament group's one factor and each
    ligament's own: "the lateral ligaments 2.4 x" and "ATaF 4.1 x, PTaF 0.5 x, CF 1.4 x" fitted a concealed
    ATaF 3.5 x alike, session 12)."""
    return (cand.family, tuple(cand.bones), tuple(cand.struct.get("dofs") or ()), cand.k)


def separating_measurement(ev, a, b, obs) -> str:
    """The unrecorded channel (case, bone, quantity, angle) where two fitted explanations differ most."""
    if not hasattr(ev, "unrecorded"):
        return ""
    pa = ev.unrecorded(a.cand, a.x, obs, a.recal_values or None)
    pb = ev.unrecorded(b.cand, b.x, obs, b.recal_values or None)
    recorded = set(zip(obs.bone.tolist(), obs.quantity.tolist()))
    best, where = 0.0, None
    for key, va in pa.items():
        c, bone, q, ang = key
        if (bone, q) in recorded or key not in pb:
            continue
        diff = abs(va - pb[key]) / NOISE[unit_of(q)]
        if diff > best:
            best, where = diff, (c, bone, q, ang, va - pb[key])
    if where is None or best < 2.0:
        return ("no kinematic channel of these cases separates them by more than twice the recording noise: "
                "a force measurement or another protocol is needed")
    c, bone, q, ang, d = where
    return (f"record {bone} {q} in case {c}: at {ang:g}° the two differ by {abs(d):.2g} {unit_of(q)} "
            f"({best:.0f}× the recording noise)")


def undecidable(ev, rk, obs, top: int = 3) -> str | None:
    """What recordings too few to show any mechanism cannot decide, or None if they could have shown one.

    The evidence rule asks a mechanism to remove more chi-square than noise would (the likelihood-ratio
    test, at least `lr_threshold(1)`) and 10 of BIC; a fit cannot remove more than the recalibrated
    model's own chi-square.  When that is smaller, no explanation can pass, however right, and
    no_evidence says nothing about the physics (the four Table 13 numbers: chi-square 9.1 on three fitted
    values against 10.8).  Then say so, with the best fits, what they do to the held-out cases, and the
    unrecorded channel that would separate the best two."""
    from anklelang.diagnose.stats import DELTA_BIC_MIN, lr_threshold

    need = max(lr_threshold(1), DELTA_BIC_MIN)
    if rk.chi2_recal > need or not rk.fits:
        return None
    n = len(rk.z_base)
    best = sorted(rk.fits, key=lambda f: bic_of(f, n))[:top]

    def reading(f):
        e = f.evidence
        held = (f", held-out RMS {e.heldout_rms_before:.2f} -> {e.heldout_rms_after:.2f}"
                if e.heldout_rms_before is not None and e.heldout_rms_after is not None else "")
        return f"{f.cand.label} ({f.cand.key}: chi-square {f.chi2_mech_recal:.1f}{held}" + \
            ("; on a bound" if f.on_bounds else "") + ")"

    out = (f"these recordings cannot decide: after the toe recalibration their misfit is chi-square "
           f"{rk.chi2_recal:.1f} on {n} fitted values, less than the {need:.1f} any mechanism must remove to pass "
           f"the evidence rule, so no explanation could be shown from them, however right. The best fits: "
           + "; ".join(reading(f) for f in best))
    sep = separating_measurement(ev, best[0], best[1], obs) if len(best) >= 2 else ""
    return out + (f". To separate the first two, {sep}" if sep else "")


"""Rank the mechanisms by what their sensitivity signature explains, refit, choose on prediction.

1. Recalibration subspace (recalibrate.py): the Jacobian of the normalised residual with respect
   to the existing model's toe regions (what re-fitting alone could fix).
2. Screening (screen.py): for each candidate, finite-difference columns around a small
   value of its parameters; the bounded least-squares projection of the
   residual onto [recalibration | candidate] says how much the candidate
   explains *beyond* recalibration (the predicted BIC gain).
3. Refit (refit.py) the best candidate of every family the screen finds (plus the best
   few overall, and every DOF set of a named boundary bone) with bounded
   nonlinear least squares over all their parameters; refine.py adds the finer
   forms of what is named, crossvalidate.py scores each by leave-one-case-out prediction.
4. Choose (choose.py) on the fitted cases only, by penalised leave-one-out prediction where the other
   cases inform it (by the fit where only the left-out case does); the held-out cases confirm.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from anklelang.diagnose.evaluate import Evaluator
from anklelang.diagnose.mechanisms import Candidate
from anklelang.diagnose.observations import Observations, rms
from anklelang.diagnose.recalibrate import iterate, recalibration, same_chance
from anklelang.diagnose import parallel
from anklelang.diagnose.refit import (PENALTY_Z, Fit, _least_squares, commit_local, extend, finish,
                                        mark_stage, other_places, private_problem, start_all)
from anklelang.diagnose.screen import Screen, refit_set, screen_all

__all__ = ["Ranking", "rank", "Fit", "Screen"]

CONTEND = 3.0  # a local fit within this factor of the best local fit's chi-square is continued (refit.extend)
DOMINATED = 10.0  # a candidate whose best start is this factor worse than the best local fit is not fitted


@dataclass
class Ranking:
    screens: list[Screen]
    fits: list[Fit]
    chi2_base: float
    chi2_recal: float
    recal_values: dict[str, float]
    z_base: np.ndarray
    z_recal: np.ndarray
    z_hold_base: np.ndarray | None
    z_hold_recal: np.ndarray | None
    chosen: Fit | None
    untestable: list[tuple[str, str]] = field(default_factory=list)
    cv_recal: dict | None = None  # leave-one-case-out prediction of the recalibrated model
    best: Fit | None = None  # the choice on the fitted cases (chosen only if the held-out cases confirm it)
    notes: list[str] = field(default_factory=list)



def cross_validate_contenders(ev, fits: list[Fit], obs: Observations, rc, chi2_base: float, cv, progress=None,
                              cv_recal: float | None = None) -> None:
    """The leave-one-out of the fits that can still become the choice (choose.py), in BIC order.

    It gates a fit that passes the likelihood-ratio and BIC tests (stats.Evidence.significant needs all
    three), so for the others it is not run; and among those it is run only until the next fit's BIC is
    INDISTINGUISHABLE or more behind the best choice score of the fits that passed it so far: a score is
    never below its BIC (choose.choice_score), so such a fit can be neither the choice nor one answer with
    it, and its leave-one-out cannot change the verdict (each costs a run set per fitted case; a concealed
    navicular push had ten far-behind fits pass the first two tests).  Those are marked `cv_skipped`
    (reported, and not counted as passing the gate).  Only a fit that passes the whole gate can lead (with
    cv_recal, the recalibrated model's leave-one-out chi-square: choose.beats_recalibration too), so no fit is
    skipped behind one that cannot be chosen."""
    from anklelang.diagnose.choose import (INDISTINGUISHABLE, beats_recalibration, bic_of, choice_score,
                                           penalised_cv, unrefitted)

    n = len(obs)
    contenders = sorted([f for f in fits if f.evidence.passes_lr and f.evidence.passes_bic],
                        key=lambda f: bic_of(f, n))
    state = {"leader": None, "score": np.inf}

    def needed(i):
        f, leader = contenders[i], state["leader"]
        if unrefitted(f):
            f.cv_skipped = f"not cross-validated: left at its best start ({f.note})"
            if progress:
                progress("cross-validate", i + 1, len(contenders))
            return False
        if leader is not None and bic_of(f, n) - state["score"] >= INDISTINGUISHABLE:
            f.cv_skipped = (f"not cross-validated: its BIC is {bic_of(f, n) - state['score']:.1f} behind the "
                            f"best choice score ({leader.cand.key}'s), so it cannot be chosen")
            if progress:
                progress("cross-validate", i + 1, len(contenders))
            return False
        return True

    def apply(i, result):
        f = contenders[i]
        f.cv = result
        gated = chi2_base - penalised_cv(f, n) > 0 and (cv_recal is None or beats_recalibration(f, n, cv_recal))
        if gated and choice_score(f, n) < state["score"]:
            state["leader"], state["score"] = f, choice_score(f, n)
        if progress:
            progress("cross-validate", i + 1, len(contenders))

    parallel.in_order(ev, len(contenders), lambda i: cv(contenders[i]), needed, apply)


def fit_locals(ev, local: list, progress=None, total: int = 0) -> None:
    """The local fits from the best starts on, best start first: a candidate whose best start is DOMINATED x
    worse than the best local fit before it is not fitted (measured on a concealed navicular push: the
    refitted bands ended at chi-square 2245-3561, 13-20 x the navicular force's 171, and cost 96 of the
    215 refit run sets).  The fits run side by side (parallel.in_order), decided in this order."""
    order = sorted(local, key=lambda lf: lf.chi2)
    start = [lf.chi2 for lf in order]
    # (a candidate that changes only what is recorded, a marker frame, is fitted anyway: it costs no run)
    ruled = [lf.problem is not None and lf.cand.changes_physics for lf in order]
    private: dict[int, object] = {}
    state = {"best": np.inf, "head": 0}

    def work(i):
        if order[i].problem is None:
            return None
        pb = private[i] = private_problem(order[i])  # unneeded_early reads its best point so far
        x, z = pb.local(order[i].x, rounds=1)  # local_fit's first round
        return pb, x, z

    def needed(i):
        if ruled[i] and start[i] > DOMINATED * state["best"]:
            order[i].dominated = (f"not refitted: its best start (chi-square {start[i]:.1f}) is more than "
                                  f"{DOMINATED:g} x the best local fit's ({state['best']:.1f})")
            if progress:
                progress("refit", i + 1, total)
            return False
        state["head"] = i
        return True

    def apply(i, done):
        if done is not None:
            commit_local(order[i], done)
            mark_stage(order[i], "first round")
        state["best"] = min(state["best"], order[i].chi2)
        if progress:
            progress("refit", i + 1, total)

    def unneeded_early(k):  # the fit being waited for is kept, so its best point so far bounds the best
        h = state["head"]
        bound = min(state["best"], getattr(private.get(h), "best_chi2", np.inf))
        return ruled[k] and start[k] > DOMINATED * bound

    parallel.in_order(ev, len(order), work, needed, apply, unneeded_early)


def rank(ev: Evaluator, cands: list[Candidate], fit_obs: Observations, hold_obs: Observations | None,
         n_refit: int = 2, progress=None) -> Ranking:
    from anklelang.diagnose.choose import choose, separating_measurement
    from anklelang.diagnose.identify import profile
    from anklelang.diagnose.refine import refine
    from anklelang.diagnose.crossvalidate import cross_validate, cross_validate_recal

    # the model as specified is simulated here, before the workers fork: they inherit its kernels and
    # contact geometry, and the report reuses these runs
    has_hold = hold_obs is not None and len(hold_obs) > 0
    z0 = ev.z(None, None, fit_obs)
    z_hold_base = ev.z(None, None, hold_obs) if has_hold else None
    chi0 = float(z0 @ z0)
    rc = recalibration(ev, fit_obs, z0)
    d = rc.solve(z0)
    recal_values = rc.values(d) if d.size else {}
    z_recal, z_hold_recal = z0, z_hold_base
    if recal_values:
        zs = ev.z_batch([(None, None, fit_obs, recal_values)] + ([(None, None, hold_obs, recal_values)]
                                                                  if has_hold else []))
        z_recal = np.full(len(fit_obs), PENALTY_Z) if zs[0] is None else zs[0]
        if has_hold:
            z_hold_recal = np.full(len(hold_obs), PENALTY_Z) if zs[1] is None else zs[1]
    chi_recal = min(chi0, float(z_recal @ z_recal))
    if chi_recal == chi0:
        recal_values, z_recal, z_hold_recal = {}, z0, z_hold_base
    chi_one_step, chord_note, z_hold_one_step = chi_recal, [], z_hold_recal
    if rc.failed:  # (recalibrate.recalibration: a toe step whose run failed has no derivative)
        chord_note.append(f"the toe recalibration leaves out {', '.join(rc.failed)}: its finite-difference run "
                          "failed, so the model without a mechanism was not recalibrated there")
    if recal_values:  # the null model at its optimum: the toe step iterated (recalibrate.iterate, session 14)
        (d_it, z_it, steps), = iterate(ev, rc, fit_obs, [(None, None, d, z_recal)])
        if steps:
            recal_values, z_recal, chi_recal = rc.values(d_it), z_it, float(z_it @ z_it)
            if has_hold:
                zh = ev.z(None, None, hold_obs, recal_values)
                z_hold_recal = np.full(len(hold_obs), PENALTY_Z) if zh is None else zh
            chord_note += [f"the toe recalibration iterated ({steps} more verified step(s) on its Jacobian): the "
                          f"fitted cases' chi-square {chi_one_step:.1f} after one step, {chi_recal:.1f} after them; "
                          "every mechanism is tested against the latter"]
    # held-out reference: the better of the as-specified and the recalibrated model (one step or iterated: the
    # iterations fit the fitted cases better and can predict the held-out ones worse, toe_null 1.23 -> 1.27)
    z_hold_ref = z_hold_base
    for z_h in (z_hold_one_step, z_hold_recal):
        if has_hold and z_h is not None and rms(z_h) < rms(z_hold_ref):
            z_hold_ref = z_h
    screens = screen_all(ev, cands, fit_obs, z0, rc, progress)
    screens.sort(key=lambda s: -s.score)
    top = refit_set(screens, n_refit)
    # every candidate at its best start first (one batch), then the local fits from the best starts on: a
    # candidate whose best start is DOMINATED x worse than the best local fit so far is not fitted further
    # (measured on a concealed navicular push: the refitted bands ended at chi-square 2245-3561, 13-20 x the
    # navicular force's 171, and cost 96 of the 215 refit run sets)
    local = start_all(ev, top, fit_obs, screens)  # from the best place of a mechanism with several (site_group)
    fit_locals(ev, local, progress, len(top))
    # only a fit in contention is continued along its effect and in direction (a force refit far from the
    # noise costs ~15 run sets a round): one that fits CONTEND x worse than the best local fit cannot
    # become the choice by a continuation that works where the local fit stopped short
    best_local = min((lf.chi2 for lf in local), default=np.inf)

    def continued(lf):  # (a band in contention also fitted from its next starts at other places first)
        if not lf.dominated and lf.chi2 <= CONTEND * best_local:
            extend(other_places(ev, lf))
        return finish(ev, lf, fit_obs, rc, hold_obs if has_hold else None, chi_recal, z_hold_ref)

    fits = parallel.side_by_side(ev, [lambda lf=lf: continued(lf) for lf in local],
                                 (lambda done: progress("continue", done, len(local))) if progress else None)
    same_chance(ev, rc, fit_obs, fits, chi_one_step, chi_recal, len(rc.paths))  # its iterations too (recalibrate.py)
    refined = refine(ev, fits, fit_obs, rc, hold_obs if has_hold else None, chi_recal, z_hold_ref)
    same_chance(ev, rc, fit_obs, refined, chi_one_step, chi_recal, len(rc.paths))
    fits += refined
    cv_recal = cross_validate_recal(ev, fit_obs, rc, z_recal, recal_values)
    cross_validate_contenders(ev, fits, fit_obs, rc, chi0, lambda f: cross_validate(ev, f, fit_obs, rc), progress,
                              cv_recal=cv_recal["chi2"] if cv_recal else chi_recal)
    rk = Ranking(screens, fits, chi0, chi_recal, recal_values, z0, z_recal, z_hold_base, z_hold_recal, None,
                 cv_recal=cv_recal, notes=chord_note)
    choose(ev, rk, fit_obs)
    if rk.chosen is not None:  # can the data separate its stiffness from its slack and place?
        rk.chosen.profile = profile(ev, rk.chosen, fit_obs, _least_squares, separating_measurement)
    return rk

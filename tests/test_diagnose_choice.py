"""The choice among refits on prediction (choose.choice_score, issue 13 item 3): stand-in fits whose fit (BIC)
and leave-one-case-out prediction disagree, a mechanism only one fitted case shows, a zero-parameter
explanation against a bound-hitting one, the gate that keeps a null a null, and which fits rank.py still
cross-validates.  Analytic numbers and the analytic stand-in simulator of test_diagnose; no simulation."""
from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from anklelang.diagnose import stats
from anklelang.diagnose.choose import INDISTINGUISHABLE, bic_of, choice_score, choose, cases_tested
from anklelang.diagnose.mechanisms import Param
from test_diagnose import FakeEvaluator, _eversion_lock, _Effect, _library, _recordings

N = 90  # fitted values (three cases of 30)
CASES = ("ER30", "EV20_ER30", "DF20_ER30")
CHI2_BASE = 500.0  # the spec as given
CHI2_RECAL = 266.6  # the recalibrated spec


def _fit(key, k, per_fit, per_loo, leverage, family="f", bones=("talus",), bounds=(), refitted=None):
    """A refit as choose() reads it: its chi-square per fitted case in the fit to all, per left-out case, and
    each case's leverage (crossvalidate._loo's result)."""
    chi = float(sum(per_fit))
    cand = NS(key=key, k=k, label=key, family=family, bones=list(bones), struct={})
    cv = {"chi2": float(sum(per_loo)), "per_case": dict(zip(CASES, per_loo)), "fit_per_case": dict(zip(CASES, per_fit)),
          "leverage": dict(zip(CASES, leverage)), "refitted_parameters": float(k if refitted is None else refitted)}
    ev = stats.evidence(CHI2_RECAL, chi, N, k, 9, heldout_before=2.0, heldout_after=1.0)
    return NS(cand=cand, chi2_mech_recal=chi, cv=cv, evidence=ev, on_bounds=list(bounds), alternatives=[],
              x=np.zeros(k), recal_values={}, cv_skipped="")


def _choose(fits, chi2_base=CHI2_BASE, chi2_recal=CHI2_RECAL):
    rk = NS(fits=list(fits), z_base=np.zeros(N), cv_recal={"chi2": chi2_recal}, chi2_recal=chi2_recal,
            chi2_base=chi2_base, notes=[], best=None, chosen=None)
    choose(NS(), rk, None)  # (no `unrecorded`: a listed alternative gets no separating measurement)
    return rk


def _bic_choice(fits):
    """The rule before session 13: the lowest BIC among the eligible (LOO only as a gate)."""
    return min((f for f in fits if f.evidence.significant), key=lambda f: bic_of(f, N))


def test_a_fit_the_other_cases_mispredict_loses_to_one_that_predicts_them():
    """talofibular_band's refits (session 13's run, diagnosis.json): a one-parameter friction fits best for its
    parameter count (BIC 113.3 against the band's 114.8), but fitted without each case it mispredicts that
    case by 29 more (every case wants its own coefficient), while the band's parameters transfer.  Chosen on
    prediction: the band; by BIC it was the friction."""
    # (session 13's run: the chi-squares per case and leverages of its diagnosis.json)
    friction = _fit("friction:talofibular", 1, [48.71, 30.25, 29.84], [53.61, 53.94, 29.87], [0.23, 0.76, 0.01])
    band = _fit("restraint:fibula-talus:5", 6, [40.81, 21.63, 25.39], [40.81, 23.03, 25.86], [0.92, 0.85, 0.62],
                family="restraint", bones=("fibula", "talus"))
    assert bic_of(friction, N) < bic_of(band, N)  # the two rules disagree here
    assert _bic_choice([friction, band]) is friction
    rk = _choose([friction, band])
    assert rk.best is band and rk.chosen is band
    assert choice_score(friction, N) == pytest.approx(137.42 + math.log(N))  # every left-out case a test
    assert cases_tested(band) == {"ER30": False, "EV20_ER30": True, "DF20_ER30": True}  # ER30 alone shows one
    assert choice_score(band, N) == pytest.approx(40.81 + 23.03 + 25.86 + 6 * math.log(N))
    assert choice_score(friction, N) - choice_score(band, N) >= INDISTINGUISHABLE  # not one answer: no tie-break
    assert band.alternatives == [] and rk.fits[0] is band  # ranked by the score


def test_a_mechanism_only_one_case_shows_is_not_judged_by_its_left_out_prediction():
    """A band only ER30 loads (session 4's talocalcaneal band: fitted without ER30 it predicted ER30 with
    chi-square 484, 69 in the fit): the other cases do not show it, so ER30's left-out chi-square is no test
    and counts at its fit; EV20_ER30's and DF20_ER30's are tests (ER30 shows the band).  A lateral
    stiffening every case shows a little predicts its left-out cases fairly but fits far worse: the band
    is chosen, as BIC chose it; counting ER30's left-out chi-square would have chosen the stiffening."""
    band = _fit("restraint:talus-calcaneus:3", 6, [23.0, 22.0, 22.0], [484.0, 22.5, 22.4], [0.97, 0.02, 0.01],
                family="restraint", bones=("talus", "calcaneus"))
    assert cases_tested(band) == {"ER30": False, "EV20_ER30": True, "DF20_ER30": True}
    stiff = _fit("stiffness:lateral", 1, [60.0, 55.0, 54.5], [62.0, 57.0, 56.0], [0.35, 0.33, 0.32],
                 family="stiffness", bones=())
    naive = {f.cand.key: f.cv["chi2"] + f.cand.k * math.log(N) for f in (band, stiff)}
    assert naive["stiffness:lateral"] < naive["restraint:talus-calcaneus:3"]  # all left-out cases counted
    assert choice_score(band, N) == pytest.approx(23.0 + 22.5 + 22.4 + 6 * math.log(N))
    assert _choose([band, stiff], chi2_base=1000.0).chosen is band  # (a strong effect: the gate passes)


def test_a_left_out_case_never_scores_below_its_fit_and_nothing_refitted_scores_its_bic():
    """A one-step re-fit that predicts a case better than the fit that saw it is the step's artefact: that
    case counts at its fit.  A DOF set (no parameter re-fitted) is predicted by its fit: its score is its BIC."""
    lucky = _fit("force:calcaneus", 3, [30.0, 30.0, 30.0], [25.0, 31.0, 30.0], [0.3, 0.3, 0.3])
    assert choice_score(lucky, N) == pytest.approx(91.0 + 3 * math.log(N))
    hold = _fit("boundary:fix-navicular-ty-rx", 1, [30.0, 22.0, 26.0], [30.0, 22.0, 26.0], [0, 0, 0], refitted=0)
    assert all(cases_tested(hold).values()) and choice_score(hold, N) == pytest.approx(bic_of(hold, N))
    one_case = _fit("x", 1, [30.0, 30.0, 30.0], [30.0, 30.0, 30.0], [0.3, 0.3, 0.3])
    one_case.cv = None  # one fitted case: no leave-one-out
    assert choice_score(one_case, N) == pytest.approx(bic_of(one_case, N))


def test_a_zero_parameter_explanation_that_predicts_as_well_beats_a_bound_hitting_fit():
    """Within INDISTINGUISHABLE in score and BIC the two are one answer: the one off its bounds (then the
    one with fewer parameters) is chosen, though the bounded fit scores a little better."""
    bounded = _fit("force:calcaneus", 3, [22.0, 21.0, 21.0], [22.5, 21.5, 21.0], [0.3, 0.3, 0.3],
                   bounds=["fz = 800 N is on its upper bound"])
    pose = _fit("reference:preload", 0, [28.0, 27.0, 25.0], [28.0, 27.0, 25.0], [0, 0, 0], family="reference",
                bones=())
    assert abs(bic_of(pose, N) - bic_of(bounded, N)) < INDISTINGUISHABLE
    assert choice_score(bounded, N) < choice_score(pose, N) < choice_score(bounded, N) + INDISTINGUISHABLE
    rk = _choose([bounded, pose])
    assert rk.chosen is pose and rk.chosen.alternatives == []  # a bound-stopped fit is not listed


def test_the_choice_never_turns_a_fit_that_fails_the_evidence_rule_into_a_discovery():
    """The gate is unchanged: a fit whose chi-square gain is below the LR threshold, or whose left-out
    prediction is worse than the spec as given, is not eligible however well it scores (a null's refits)."""
    weak = _fit("stiffness:syndesmotic", 1, [88.0, 88.0, 88.0], [88.0, 88.0, 88.0], [0.3, 0.3, 0.3])
    weak.evidence = stats.evidence(270.0, 264.0, N, 1, 9, 1.0, 0.9)  # gains 6 < 10.8
    worse = _fit("marker:talus", 6, [20.0, 20.0, 20.0], [300.0, 250.0, 200.0], [0.3, 0.3, 0.3])
    rk = _choose([weak, worse])
    assert not weak.evidence.significant and not worse.evidence.passes_cv  # 750 + 27 > the spec's 500
    assert rk.chosen is None and rk.best is None


def test_the_synthetic_nulls_stay_nulls_under_the_choice_on_prediction():
    """End to end on the analytic simulator: pure noise never gives a chosen mechanism; the concealed lock
    (only EV_ER shows it) is found, and its left-out prediction of EV_ER is marked as no test."""
    for seed in range(5):
        obs = _recordings(seed=seed)
        fit, hold = obs.split(["DF_ER"])
        from anklelang.diagnose.rank import rank

        assert rank(FakeEvaluator(), _library(), fit, hold, n_refit=3).chosen is None, seed
    obs = _recordings(_eversion_lock, [12.0])
    fit, hold = obs.split(["DF_ER"])
    from anklelang.diagnose.rank import rank

    rk = rank(FakeEvaluator(), _library(), fit, hold, n_refit=3)
    assert rk.chosen is not None and rk.chosen.cand.key == "lock"
    cv = rk.chosen.cv
    assert cv["leverage"]["EV_ER"] > 0.99  # EV_ER holds all the information on the lock: ER does not see it
    assert cv["leverage"]["ER"] == pytest.approx(0.0, abs=1e-9)  # ER's prediction does not depend on it
    assert cases_tested(rk.chosen) == {"ER": True, "EV_ER": False}
    assert rk.chosen.evidence.score == pytest.approx(choice_score(rk.chosen, len(fit)))


def test_a_fit_behind_on_bic_but_within_reach_of_the_best_score_is_cross_validated():
    """rank.cross_validate_contenders skips a fit only when its BIC is INDISTINGUISHABLE behind the best
    *score* so far (a score is never below its BIC): behind the BIC leader by more, but the leader's
    prediction is poor, so the fit can still be chosen and is cross-validated (the rule before skipped it)."""
    from anklelang.diagnose.rank import cross_validate_contenders

    leader = _fit("friction:talofibular", 1, [40.0, 38.8, 30.0], [60.0, 60.0, 40.0], [0.3, 0.3, 0.3])
    near = _fit("restraint:fibula-talus:5", 6, [45.0, 26.0, 27.0], [45.5, 26.0, 27.0], [0.3, 0.3, 0.3])
    far = _fit("marker:fibula", 6, [70.0, 60.0, 60.0], [70.0, 60.0, 60.0], [0.3, 0.3, 0.3])
    assert bic_of(near, N) - bic_of(leader, N) > INDISTINGUISHABLE  # the old rule would not have run it
    results = {f.cand.key: f.cv for f in (leader, near, far)}
    for f in (leader, near, far):
        f.cv = None
    cross_validate_contenders(NS(), [leader, near, far], list(range(N)), None, CHI2_BASE,
                              lambda f: results[f.cand.key])
    assert leader.cv is not None and near.cv is not None and not near.cv_skipped
    assert far.cv is None and "behind the best choice score" in far.cv_skipped
    assert _choose([leader, near, far]).chosen is near


def test_a_fit_left_at_its_start_is_never_chosen_on_an_untested_score():
    """The review's case (session 13): a refit left at its best start (rank.DOMINATED: no Jacobian) has nothing
    to re-fit from, so it is not cross-validated and cannot pass the gate; before, it was cross-validated as
    if it had no parameter (its score its BIC, 659) and beat a refitted fit whose left-out cases are
    mispredicted (score 759), a candidate never fitted."""
    from anklelang.diagnose.crossvalidate import cross_validate
    from anklelang.diagnose.rank import cross_validate_contenders

    real = _fit("restraint:a", 2, [20.0, 20.0, 20.0], [250.0, 250.0, 250.0], [0.3, 0.3, 0.3])
    real.evidence = stats.evidence(1000.0, 60.0, N, 2, 9, 2.0, 1.0)
    start = _fit("force:b", 2, [216.0, 217.0, 217.0], [216.0, 217.0, 217.0], [0.3, 0.3, 0.3], family="force")
    start.evidence = stats.evidence(1000.0, 650.0, N, 2, 9, 2.0, 1.0)
    start.J, start.note = None, "not refitted: its best start is more than 10 x the best local fit's"
    start.z_mech_recal = start.z_fit = np.full(N, math.sqrt(650.0 / N))
    start.cand.bounds = lambda: (np.full(2, -1.0), np.full(2, 1.0))
    assert cross_validate(None, start, None) is None  # nothing to re-fit: no leave-one-out
    start.cv = None
    results = {"restraint:a": real.cv}
    real.cv = None
    cross_validate_contenders(NS(), [real, start], list(range(N)), None, 3000.0, lambda f: results[f.cand.key])
    assert "left at its best start" in start.cv_skipped and start.cv is None
    rk = _choose([real, start], chi2_base=3000.0, chi2_recal=1000.0)  # (its evidence: recalibrated 1000)
    assert not start.evidence.significant and rk.best is real


def test_the_reports_ranking_lists_the_eligible_by_the_score_the_choice_ranks_on():
    """report.md's ranking (the review's point, session 13): the eligible refits first, by their score, so the
    chosen one heads the table even where another fits better for its parameter count, with the score shown."""
    from anklelang.diagnose.rank import rank
    from anklelang.diagnose.report import RANK_COLS, _rank_rows, ranking_rows

    obs = _recordings(_eversion_lock, [12.0])
    fit, hold = obs.split(["DF_ER"])
    rk = rank(FakeEvaluator(), _library(), fit, hold, n_refit=3)
    rows = ranking_rows(rk)
    eligible = [r for r in rows if r.get("evidence", {}).get("significant")]
    assert rows[0]["key"] == rk.chosen.cand.key and rows[:len(eligible)] == eligible
    scores = [r["evidence"]["score"] for r in eligible]
    assert scores == sorted(scores)
    col = RANK_COLS.index("score (the choice: lowest first)")
    table = _rank_rows({"ranking": [{**r, "evidence": {k: v for k, v in r.get("evidence", {}).items()}}
                                    for r in rows]})
    assert table[0][col] == pytest.approx(rk.chosen.evidence.score, abs=1e-3)
    assert all(t[col] is None for t, r in zip(table, rows) if not r.get("evidence", {}).get("significant"))


# ---- session 14 (nullguard): the recalibrated model is the zero-parameter explanation to beat -------------------
# toe_null's shape (the proof test test_no_false_discovery_with_changed_toe_regions): toe regions changed within
# their bounds make the spec as given misfit (chi-square 500), one linearised toe step leaves the recalibrated
# model at 90 on 90 values, and a one-parameter stiffening at its 10 x bound fits 65.9, a held-out case within
# noise barely changed (1.103 -> 1.099)
TOE_BASE, TOE_RECAL = 500.0, 90.0


def _toe_null_fit(per_loo, bounds=("log10_factor = 1 is on its upper bound (1)",), held=(1.103, 1.099)):
    f = _fit("stiffness:syndesmotic", 1, [22.0, 22.0, 21.9], per_loo, [0.4, 0.35, 0.3], family="stiffness",
             bones=(), bounds=bounds)
    f.evidence = stats.evidence(TOE_RECAL, 65.9, N, 1, 9, *held)
    return f


def test_a_fit_that_predicts_no_better_than_the_recalibrated_model_is_no_evidence():
    """It passes the likelihood-ratio test (24.1 > 10.8), BIC (19.6 > 10) and the old gate (its penalised
    left-out chi-square 93.5 against the spec as given's 500), but predicted without each case it is no better
    than the recalibrated model (score 93.5 against 90): not eligible, reported as the best rejected.  Before
    session 14 it was chosen (the gate compared the prediction with the spec as given only)."""
    f = _toe_null_fit([30.0, 31.0, 28.0], bounds=())
    e = f.evidence
    assert e.passes_lr and e.passes_bic
    rk = _choose([f], chi2_base=TOE_BASE, chi2_recal=TOE_RECAL)
    assert rk.chosen is None and rk.best is None
    assert f.evidence.passes_cv and not f.evidence.passes_pred  # the old gate passes, the new one does not
    assert f.evidence.delta_pred == pytest.approx(TOE_RECAL - (89.0 + math.log(N)))
    assert any(n.startswith("best rejected: stiffness:syndesmotic") and "recalibrated" in n for n in rk.notes)


def test_the_prediction_gate_asks_the_bic_margin_of_the_prediction():
    """Where every left-out case tests the mechanism the score is its penalised left-out chi-square: it passes
    at more than DELTA_BIC_MIN below the recalibrated model's, not at less; where none does (each case alone
    shows it) the score is the BIC, and the gate is the BIC test the fit already passed."""
    from anklelang.diagnose.stats import DELTA_BIC_MIN

    margin = TOE_RECAL - math.log(N) - DELTA_BIC_MIN  # left-out chi-square total at which the gate is met
    just = _toe_null_fit([22.0, 22.0, margin - 44.0 - 0.5], bounds=())
    short = _toe_null_fit([22.0, 22.0, margin - 44.0 + 0.5], bounds=())
    assert _choose([just], TOE_BASE, TOE_RECAL).chosen is just
    assert _choose([short], TOE_BASE, TOE_RECAL).chosen is None
    alone = _toe_null_fit([30.0, 30.0, 30.0], bounds=())
    alone.cv["leverage"] = {c: 0.95 for c in CASES}  # no left-out case is a test: the BIC decides
    assert choice_score(alone, N) == pytest.approx(bic_of(alone, N))
    assert _choose([alone], TOE_BASE, TOE_RECAL).chosen is alone


def test_a_fit_on_its_bound_that_nothing_but_its_fit_supports_is_said_to_be_so():
    """toe_null's refit at its 10 x bound, given left-out predictions that pass the prediction gate and a held-out
    case within noise that is not worse (1.103 -> 1.099): chosen (the held-out cases confirm, they do not
    choose: the lead's ruling), and the verdict says that only the fitted cases' fit supports it.  The same fit
    with its held-out RMS halved, or off its bounds, carries no such note."""
    rk = _choose([_toe_null_fit([22.0, 22.0, 22.0])], TOE_BASE, TOE_RECAL)
    assert rk.chosen is not None
    assert any("at its bound" in n and "only the fitted cases" in n for n in rk.notes)
    for f in (_toe_null_fit([22.0, 22.0, 22.0], held=(2.0, 1.0)), _toe_null_fit([22.0, 22.0, 22.0], bounds=())):
        rk = _choose([f], TOE_BASE, TOE_RECAL)
        assert rk.chosen is f and not any("at its bound" in n for n in rk.notes)

class _SlackToeEvaluator(FakeEvaluator):
    """The analytic simulator with a toe region whose response is not linear (slack, then taut): yaw also
    moves by 0.0008 a^2 s^2 for a toe change s, so one linearised toe step leaves a residual."""

    def predict(self, cand, x, obs, recal=None):
        y = super().predict(cand, x, obs, recal)
        s = (recal or {}).get("ligament.A.toe", 1.0) - 1.0
        return y + np.where(obs.quantity == "yaw", 0.0008 * obs.input_deg ** 2 * s * s, 0.0)


def _yaw_squared(x, obs):  # a stiffening: grows with the square of the input
    return np.where(obs.quantity == "yaw", x[0] * 1e-3 * obs.input_deg ** 2, 0.0)


@pytest.mark.parametrize("seed", range(5))
def test_an_analytic_toe_null_is_no_evidence_once_the_recalibration_is_iterated(seed):
    """toe_null on the analytic simulator: the recordings are the spec with its toe at 2.5 (spec 1.0, bounds
    0-3) and noise.  One linearised toe step leaves chi-square 52-69 on 24 values, and a mechanism that mimics
    part of what it leaves ('uniform', the recalibration's own direction at its bound) was chosen in 4 of these 5
    seeds before session 14; iterated (recalibrate.iterate: chord steps, each verified) the toes reach
    2.49-2.54 and chi-square 10-33, and nothing is evidence."""
    from anklelang.diagnose.rank import rank

    obs = _obs_of(seed)
    fit, hold = obs.split(["DF_ER"])
    lib = [*_library(), _Effect("stiff", [Param("c", "-", -5, 5, 0, 0.5, 0.5)], _yaw_squared)]
    rk = rank(_SlackToeEvaluator(), lib, fit, hold, n_refit=3)
    assert rk.chosen is None, (rk.chosen.cand.key, rk.chi2_recal)
    assert rk.recal_values["ligament.A.toe"] == pytest.approx(2.5, abs=0.1)
    assert rk.chi2_recal < 2.0 * len(fit)  # the null model at its optimum fits to the noise
    assert any("toe recalibration iterated" in n for n in rk.notes)


def _obs_of(seed):
    from test_diagnose import _obs

    obs = _obs()
    obs.value = _SlackToeEvaluator().predict(None, None, obs, {"ligament.A.toe": 2.5}) + \
        np.random.default_rng(seed).normal(0, 0.5, len(obs))
    return obs



def test_a_fit_the_iterated_null_would_reject_gets_the_same_iterations():
    """recalibrate.same_chance: recordings with the toe change and a real pitch offset (0.8 deg, noise 0.5).  With
    its one toe step the offset's fit keeps the residual one linearised step leaves, so against the iterated null
    it would fail the likelihood-ratio test; given the null's iterations from its own toes it passes."""
    from anklelang.diagnose.recalibrate import iterate, recalibration, same_chance
    from test_diagnose import _pitch_offset

    ev, pitch = _SlackToeEvaluator(), _Effect("pitch", [Param("p", "deg", -10, 10, 0, 0.5, 0.5)], _pitch_offset)
    obs = _obs_of(1)
    obs.value = obs.value + _pitch_offset(np.array([0.8]), obs)
    fit, _ = obs.split(["DF_ER"])
    n, c2 = len(fit), lambda z: float(z @ z)
    z0 = ev.z(None, None, fit)
    rc = recalibration(ev, fit, z0)
    d1 = rc.solve(z0)
    z1 = ev.z(None, None, fit, rc.values(d1))
    (d_it, z_it, steps), = iterate(ev, rc, fit, [(None, None, d1, z1)])
    assert steps >= 1 and c2(z_it) < c2(z1) - 20  # the null gains much from its iterations
    x = np.array([0.8])
    zm0 = ev.z(pitch, x, fit)
    zm1 = ev.z(pitch, x, fit, rc.values(rc.solve(zm0)))
    f = NS(cand=pitch, x=x, z_mech_recal=zm1, chi2_mech_recal=c2(zm1), recal_values=rc.values(rc.solve(zm0)),
           evidence=stats.evidence(c2(z1), c2(zm1), n, 1, 1))
    assert f.evidence.passes_lr and f.evidence.passes_bic  # against the one-step null
    assert not stats.evidence(c2(z_it), c2(zm1), n, 1, 1).passes_lr  # its one step against the iterated null
    same_chance(ev, rc, fit, [f], c2(z1), c2(z_it), 1)
    assert f.chord_steps >= 1 and f.chi2_mech_recal < c2(zm1) - 20
    assert f.evidence.passes_lr and f.evidence.chi2_recal == pytest.approx(c2(z_it))

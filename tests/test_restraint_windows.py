"""The restraint family's anatomical windows and its site search across their regions (issue 13).

A missing ligament must be reachable wherever the anatomy of its bone pair puts ligaments, not only where
the library's first sites are: the windows of specs/refined.ankle (which has no talocalcaneal ligaments) must
cover the four talocalcaneal ligaments that specs/common/subtalar.ankle places on the same meshes, and the
refit must be able to start in another region of the window than the best-screened one.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from anklelang.diagnose.mechanisms.base import Param
from anklelang.diagnose.screen import Screen

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REFINED = os.path.join(ROOT, "specs", "refined.ankle")
OPTIMIZED = os.path.join(ROOT, "specs", "optimized.ankle")  # includes common/subtalar.ankle


@pytest.fixture(scope="module")
def refined():
    from anklelang.compiler import compile_file

    return compile_file(REFINED)


@pytest.fixture(scope="module")
def windows(refined):
    from anklelang.diagnose.mechanisms.restraint import restraint_candidates

    out = {}
    for c in restraint_candidates(refined):
        out.setdefault((c.struct["bone_a"], c.struct["bone_b"]), []).append(c)
    return out


def _reach(c) -> float:
    return float(c.bounds()[1][2])


def _mesh_point(model, site) -> np.ndarray:
    bone = model.bone(site.bone)
    return np.linalg.solve(bone.T, np.append(site.center, 1.0))[:3]


def _covering(cands, point) -> list:
    """The window regions (not the spec's own sites) whose site search reaches `point` (mesh coordinates)."""
    return [c for c in cands if c.struct["source"] == "window"
            and np.linalg.norm(np.subtract(c.struct["point_a"], point)) <= _reach(c)]


@pytest.mark.parametrize("ligament", ["ITCL", "CL", "PTCL", "MTCL"])
def test_the_talocalcaneal_window_covers_every_talocalcaneal_ligament_of_the_anatomy(refined, windows, ligament):
    """Interosseous and cervical (canal, sinus), posterior and medial talocalcaneal: none is in refined.ankle,
    so only the meshes make the window; each ligament's talar site must lie within some region's reach."""
    from anklelang.compiler import compile_file

    full = compile_file(OPTIMIZED)
    site = next(s for s in full.sites if s.name == f"{ligament}_tal")
    assert {b.name: b.mesh_sha256 for b in full.bones}["talus"] == refined.bone("talus").mesh_sha256
    assert _covering(windows[("talus", "calcaneus")], _mesh_point(full, site)), ligament


def test_the_windows_are_more_than_the_first_sites_and_avoid_cartilage(refined, windows):
    """Several regions per pair, far enough apart to be other places, none on the pair's articular cartilage."""
    from anklelang.diagnose.geometry import ARTICULAR, _to_mesh

    assert len(windows[("talus", "calcaneus")]) >= 3
    for (a, b), cands in windows.items():
        pts = np.array([c.struct["point_a"] for c in cands if c.struct["source"] == "window"])
        assert len(pts) >= 2, (a, b)
        far = max(np.linalg.norm(p - q) for p in pts for q in pts)
        assert far > 15.0, (a, b, far)  # the regions spread over the window, not around one centre
        cart = [p for layer in refined.cartilage if layer.bone == a and layer.opposing == b for p in layer.points]
        if cart:
            mesh = _to_mesh(refined.bone(a), cart)
            assert min(np.linalg.norm(mesh - p, axis=1).min() for p in pts) > ARTICULAR, (a, b)


def test_every_ligament_of_the_spec_between_a_pair_is_a_start_of_that_pair(refined, windows):
    """The spec's own ligament sites of a pair (distal ones) are regions of its window: the anatomy says a band
    of that pair attaches there."""
    from anklelang.diagnose.geometry import DISTAL_ZONE, _vertices

    sites = {s.name: s for s in refined.sites}
    for lig in refined.ligaments:
        so, si = sites[lig.origin_site], sites[lig.insertion_site]
        pair = next((p for p in windows if set(p) == {so.bone, si.bone}), None)
        if pair is None:
            continue
        sa = so if so.bone == pair[0] else si
        p = _mesh_point(refined, sa)
        if any(b in ("tibia", "fibula") and _mesh_point(refined, s)[2] > _vertices(refined.bone(b).mesh_file, False)[:, 2].min()
               + DISTAL_ZONE for b, s in ((so.bone, so), (si.bone, si))):
            continue  # the proximal tibiofibular restraint at the crop: outside the distal windows
        near = [c for c in windows[pair] if np.linalg.norm(np.subtract(c.struct["point_a"], p)) <= _reach(c)]
        assert near, (lig.name, pair)


def test_the_band_can_lean_and_is_written_where_it_was_searched(refined, windows):
    """The second site moves beyond the first one's shift (an oblique band); the written spec's sites are the
    searched ones."""
    from anklelang.compiler import compile_text
    from anklelang.diagnose import spec_edit

    c = windows[("talus", "calcaneus")][0]
    x0 = np.array([20.0, 0.0, 1.0, -2.0, 0.0, 0.0])
    x1 = np.array([20.0, 0.0, 1.0, -2.0, 4.0, 3.0])
    a0, b0 = c.centres(refined, *x0[2:])
    a1, b1 = c.centres(refined, *x1[2:])
    assert np.linalg.norm(a1 - a0) < 1e-9 and np.linalg.norm(b1 - b0) > 2.0
    text = c.spec_text(spec_edit.flatten(REFINED, os.path.dirname(REFINED)), x1)
    written = {s.name: s for s in compile_text(text, REFINED).sites}
    lig, sa, sb = c._names()
    assert np.linalg.norm(np.subtract(written[sa].center, a1)) < 0.05
    assert np.linalg.norm(np.subtract(written[sb].center, b1)) < 0.05


# -- the site search across regions, on an analytic stand-in ------------------------------------------
_TRUE_SITE, _TRUE_K = 25.0, 12.0  # the band's place along a line of the window (mm) and its stiffness


def _band_at(centre):
    """An analytic band: it turns the talus (yaw) more with stiffness and input, fades as its site (centre + u)
    leaves the true place (width 4 mm), and tilts it (pitch) with the sign of the miss, so that place and
    stiffness are both identified (a band off its place is not the same band stiffer)."""
    def effect(x, obs):
        miss = (centre + x[1] - _TRUE_SITE) / 4.0
        size = x[0] * 0.01 * obs.input_deg ** 1.5 * np.exp(-0.5 * miss ** 2)
        return np.where(obs.quantity == "yaw", -size, 0.5 * miss * size)
    return effect


def test_the_refit_starts_in_another_region_of_the_window_and_reaches_the_site_there():
    """Region 1 (centre 0 mm) screens best, but the band sits in region 2 (centre 20 mm), beyond region 1's
    reach (8 mm): from region 1 alone the fit cannot reach it; starting from the best of the siblings too
    (refit.start_all with every screen), it continues as region 2 and ends at the true place and stiffness."""
    from test_diagnose import FakeEvaluator, _Effect, _recordings

    from anklelang.diagnose import refit as R

    obs = _recordings()  # the model as given plus noise; the band's effect is added here
    truth = _Effect("truth", [Param("k", "N/mm", 0, 50, 0, 5, 5), Param("u", "mm", -8, 8, 0, 0, 1)], _band_at(0.0))
    obs.value = obs.value + truth.effect(np.array([_TRUE_K, _TRUE_SITE]), obs)
    fit, _ = obs.split(["DF_ER"])
    regions = []
    for i, centre in enumerate((0.0, 20.0)):
        c = _Effect(f"band:{i + 1}", [Param("k", "N/mm", 0, 50, 0, 5, 5), Param("u", "mm", -8, 8, 0, 0, 1, screened=False)],
                    _band_at(centre))
        c.site_group = "band"
        regions.append(c)
    screens = [Screen(regions[0], 0.0, 0.0, 0.5, 0.5, 100.0, np.array([3.0, 0.0])),
               Screen(regions[1], 0.0, 0.0, 0.3, 0.3, 50.0, np.array([6.0, 0.0]))]
    alone = R.local_fit(FakeEvaluator(), screens[0], fit, start=R.start_all(FakeEvaluator(), screens[:1], fit)[0])
    assert alone.cand.key == "band:1" and alone.chi2 > 3 * len(fit)  # region 1 cannot reach the band
    lf = R.start_all(FakeEvaluator(), screens[:1], fit, screens)[0]
    assert lf.cand.key == "band:2"
    lf = R.extend(R.local_fit(FakeEvaluator(), screens[0], fit, start=lf))
    assert 20.0 + lf.x[1] == pytest.approx(_TRUE_SITE, abs=0.5)
    assert lf.x[0] == pytest.approx(_TRUE_K, rel=0.1)
    assert lf.chi2 < 1.5 * len(fit)


def test_two_refitted_regions_do_not_both_continue_as_the_same_sibling():
    """Regions 1 (centre 0 mm) and 3 (40 mm) are both refitted and region 2 (20 mm, nearer the band at 25 mm)
    starts best for each of them: only the first continues as region 2, the other from its own starts (two
    fits of one candidate and none of region 3 made a duplicate ranking row and lost a region)."""
    from test_diagnose import FakeEvaluator, _Effect, _recordings

    from anklelang.diagnose import refit as R

    obs = _recordings()
    truth = _Effect("truth", [Param("k", "N/mm", 0, 50, 0, 5, 5), Param("u", "mm", -8, 8, 0, 0, 1)], _band_at(0.0))
    obs.value = obs.value + truth.effect(np.array([_TRUE_K, _TRUE_SITE]), obs)
    fit, _ = obs.split(["DF_ER"])
    regions = []
    for i, centre in enumerate((0.0, 20.0, 40.0)):
        c = _Effect(f"band:{i + 1}", [Param("k", "N/mm", 0, 50, 0, 5, 5), Param("u", "mm", -8, 8, 0, 0, 1, screened=False)],
                    _band_at(centre))
        c.site_group = "band"
        regions.append(c)
    screens = [Screen(regions[0], 0.0, 0.0, 0.5, 0.5, 100.0, np.array([3.0, 0.0])),
               Screen(regions[2], 0.0, 0.0, 0.4, 0.4, 80.0, np.array([3.0, 0.0])),
               Screen(regions[1], 0.0, 0.0, 0.3, 0.3, 50.0, np.array([6.0, 0.0]))]
    keys = [lf.cand.key for lf in R.start_all(FakeEvaluator(), screens[:2], fit, screens)]
    assert keys == ["band:2", "band:3"]


def test_a_fit_on_a_bound_is_marked_in_the_ranking_and_named_when_it_is_the_unconfirmed_best():
    """Issue 13 item 1: a parameter that ends on a bound is reported, never silently accepted; also for a fit
    that is not chosen (session 9's ptcl_band: the best fit was a deltoid loosening on its lower bound)."""
    from anklelang.diagnose.report import _rank_rows, markdown

    bound = "log10_scale = -1 log10 is on its lower bound (-1 log10: a factor of 10 either way)"
    ranking = [{"key": "stiffness:deltoid", "mechanism": "deltoid ligaments looser", "bones": ["talus"], "k": 1,
                "explained": 0.3, "explained_beyond_recalibration": 0.2, "on_bounds": [bound],
                "evidence": {"delta_chi2": 50.0, "delta_bic": 40.0, "significant": False}},
               {"key": "restraint:talus-calcaneus:3", "mechanism": "restraint talus-calcaneus", "bones": ["talus"],
                "k": 6, "explained": 0.2, "explained_beyond_recalibration": 0.1, "on_bounds": [],
                "evidence": {"delta_chi2": 30.0, "delta_bic": 5.0, "significant": False}}]
    rows = _rank_rows({"ranking": ranking})
    assert rows[0][-1] == "no; on a bound" and rows[1][-1] == "no"
    rms = {"before": 7.0, "after": 7.0}
    js = {"spec": "s.ankle", "data": "d.csv", "verdict": "no_evidence", "location": {"before": "x", "after": None},
          "rms": {"fitted": rms, "heldout": rms, "recalibration_only": {"fitted": 6.0, "heldout": 6.0}},
          "heldout_cases": ["H"], "ranking": ranking, "runs": 1, "seconds": 1.0, "notes": [],
          "best_unconfirmed": "stiffness:deltoid"}
    md = markdown(js, [])
    assert "not confirmed by the held-out cases: deltoid ligaments looser" in md
    assert f"**On a bound:** {bound}." in md


# -- session 13: starts between two places, and the next starts fitted too ----------------------------------
class _Placed:
    """Mixin of an analytic band at `centre` + u that can be placed toward another (Candidate.toward)."""

    def toward(self, other, x, t):
        y = np.array(x, float)
        y[1] = np.clip(t * (other.centre - self.centre), *self.bounds()[0][1:2], *self.bounds()[1][1:2])
        return y


def _placed_regions(centres, reach, effect_at):
    from test_diagnose import _Effect

    out = []
    for i, centre in enumerate(centres):
        c = type("PlacedEffect", (_Placed, _Effect), {})(
            f"band:{i + 1}", [Param("k", "N/mm", 0, 50, 0, 5, 5), Param("u", "mm", -reach, reach, 0, 0, 1,
                                                                        screened=False)], effect_at(centre))
        c.site_group, c.centre = "band", centre
        out.append(c)
    return out


def test_the_refit_starts_midway_between_two_regions_and_fits_a_band_that_neither_reaches():
    """The band sits at 12 mm, midway between regions 1 (0 mm) and 2 (24 mm), 4 widths from either centre:
    neither region's start sees it (its effect there is e^-8 of its size; session 12's talofibular band,
    midway between two regions of its window, was fitted elsewhere).  start_all also starts each region
    halfway toward the other (refit.midway_starts): that start is the best, the fit goes on from it and ends
    at the true place and stiffness, and the next starts at other places are kept as the fit's alternates.
    (Here a local fit from a region's own start also gets there, with the continuation's probes; on the
    real meshes it did not: the landscape of a band's place is ragged, docs/diagnosis.md session 11.)"""
    from test_diagnose import FakeEvaluator, _recordings

    from anklelang.diagnose import refit as R

    true_site = 12.0

    def band_at(centre):
        def effect(x, obs):
            miss = (centre + x[1] - true_site) / 3.0
            size = x[0] * 0.01 * obs.input_deg ** 1.5 * np.exp(-0.5 * miss ** 2)
            return np.where(obs.quantity == "yaw", -size, 0.5 * miss * size)
        return effect

    obs = _recordings()
    obs.value = obs.value + band_at(true_site)(np.array([_TRUE_K, 0.0]), obs)
    fit, _ = obs.split(["DF_ER"])
    regions = _placed_regions((0.0, 24.0), 14.0, band_at)
    screens = [Screen(regions[0], 0.0, 0.0, 0.5, 0.5, 100.0, np.array([3.0, 0.0])),
               Screen(regions[1], 0.0, 0.0, 0.3, 0.3, 50.0, np.array([3.0, 0.0]))]
    lf = R.start_all(FakeEvaluator(), screens[:1], fit, screens)[0]
    assert lf.cand.key == "band:1" and lf.x[1] == pytest.approx(12.0)  # the midway start is the best one
    assert [(c.key, round(float(x[1]), 1)) for c, x, _ in lf.alternates] == [("band:1", 0.0), ("band:2", 0.0)]
    lf = R.extend(R.local_fit(FakeEvaluator(), screens[0], fit, start=lf))
    assert lf.x[1] == pytest.approx(true_site, abs=0.5) and lf.x[0] == pytest.approx(_TRUE_K, rel=0.1)
    assert lf.chi2 < 1.5 * len(fit)


def test_the_next_start_is_fitted_too_when_the_best_start_leads_to_a_shallower_valley():
    """The band's signature has two valleys along its site: a decoy at -6 mm (it explains the yaw but leaves
    a pitch misfit) and the truth at +8 mm.  The best start (-5 mm) leads into the decoy; the second (+4 mm),
    fitted a first round too (refit.other_places), reaches the truth, and the fit goes on there."""
    from test_diagnose import FakeEvaluator, _recordings

    from anklelang.diagnose import refit as R

    def pitch_of(p):
        return 0.5 - 0.35 * np.exp(-0.5 * ((p + 6.0) / 3.0) ** 2) - 0.5 * np.exp(-0.5 * ((p - 8.0) / 3.0) ** 2)

    def band_at(centre):
        def effect(x, obs):
            size = x[0] * 0.01 * obs.input_deg ** 1.5
            return np.where(obs.quantity == "yaw", -size, size * pitch_of(centre + x[1]))
        return effect

    obs = _recordings()
    obs.value = obs.value + band_at(8.0)(np.array([_TRUE_K, 0.0]), obs)
    fit, _ = obs.split(["DF_ER"])
    cand = _placed_regions((0.0,), 12.0, band_at)[0]
    ev = FakeEvaluator()
    starts = [np.array([_TRUE_K, -5.0]), np.array([_TRUE_K, 4.0])]
    zs = [ev.z(cand, s, fit) for s in starts]
    assert float(zs[0] @ zs[0]) < float(zs[1] @ zs[1])  # the decoy's start is the better one
    for alternates, where in (([], -6.0), ([(cand, starts[1], zs[1])], 8.0)):
        lf = R.LocalFit(cand, starts[0], zs[0], [2], R._Problem(ev, cand, fit, [2]), alternates=alternates)
        lf = R.extend(R.other_places(ev, R.local_fit(ev, None, fit, start=lf)))
        assert lf.x[1] == pytest.approx(where, abs=0.7)
    assert lf.chi2 < 1.5 * len(fit) and lf.count[0] > 2


def test_a_winning_alternate_counts_every_start_s_runs_once():
    """Fit.evaluations after other_places: the runs of the first start's round and of each alternate's, each
    once (review of 240f14a: an alternate that won was counted twice)."""
    from test_diagnose import _recordings, counting_evaluator

    from anklelang.diagnose import refit as R

    Counting = counting_evaluator()

    obs = _recordings()
    obs.value = obs.value + _band_at(0.0)(np.array([_TRUE_K, _TRUE_SITE]), obs)
    fit, _ = obs.split(["DF_ER"])
    cand = _placed_regions((16.0,), 12.0, _band_at)[0]  # the truth at u = 9: the last start wins
    ev = Counting()
    starts = [np.array([3.0, -5.0]), np.array([3.0, 4.0]), np.array([3.0, 9.0])]
    zs = [ev.z(cand, s, fit) for s in starts]
    lf = R.LocalFit(cand, starts[0], zs[0], [0], R._Problem(ev, cand, fit, [0]),
                    alternates=[(cand, starts[1], zs[1]), (cand, starts[2], zs[2])])
    lf.problem.store(starts[0].tobytes(), zs[0])
    Counting.n = 0
    R.other_places(ev, R.local_fit(ev, None, fit, start=lf))
    assert lf.x[1] == pytest.approx(9.0, abs=1.0)  # an alternate won
    assert lf.count[0] == Counting.n > 0


def test_a_band_placed_toward_another_region_lands_between_them_on_both_bones(refined, windows):
    """Restraint.toward on the meshes: from each region of the fibula-talus window, halfway toward each other
    region (the targets: the two midpoints projected onto the fibula and the talus).  The sites walk over
    curved surfaces across the band's fiber direction only, so a straight offset falls short; the placement
    corrects it by where the sites land.  Over the window's 30 ordered pairs the placed sites are, in the
    median, less than half as far from the targets as the region's own sites (many targets lie beyond a
    region's reach, where the placement stops on its bound)."""
    from anklelang.geometry.sites import project_to_surface

    cands = windows[("fibula", "talus")]
    own, placed = [], []
    for c in cands:
        _ba, _bb, wa, wb, pa, pb, _e1, _e2 = c._world(refined)
        for o in cands:
            if o is c:
                continue
            oa, ob = o._world(refined)[4:6]
            ta = project_to_surface(wa, pa + 0.5 * (oa - pa))[0]
            tb = project_to_surface(wb, pb + 0.5 * (ob - pb))[0]
            y = c.toward(o, np.array([20.0, 0.3, 0.0, 0.0, 0.0, 0.0]), 0.5)
            lo, hi = c.bounds()
            assert np.all((lo <= y) & (y <= hi)) and y[0] == 20.0 and y[1] == 0.3
            ca, cb = c.centres(refined, *y[2:6])
            own.append(np.linalg.norm(ta - pa) + np.linalg.norm(tb - pb))
            placed.append(np.linalg.norm(ta - ca) + np.linalg.norm(tb - cb))
    assert len(own) == len(cands) * (len(cands) - 1) >= 20
    assert np.median(placed) < 0.5 * np.median(own)
    assert windows[("fibula", "talus")][0].toward(windows[("tibia", "talus")][0], np.zeros(6), 0.5) is None


def test_a_refit_books_its_run_sets_by_stage():
    """Fit.stages (diagnosis.json's evaluations_by_stage): the run sets of a band's refit booked by stage, every
    one once, so a diagnosis says where a refit's cost went (session 14: tn_friction's five bands cost 531 of its
    709 refit run sets, and the total could not say how much of it their next starts were)."""
    from test_diagnose import _recordings, counting_evaluator

    from anklelang.diagnose import refit as R
    from anklelang.diagnose.recalibrate import recalibration

    Counting = counting_evaluator()

    obs = _recordings()
    obs.value = obs.value + _band_at(0.0)(np.array([_TRUE_K, _TRUE_SITE]), obs)
    fit, _ = obs.split(["DF_ER"])
    regions = _placed_regions((16.0, 40.0), 12.0, _band_at)
    screens = [Screen(regions[0], 0.0, 0.0, 0.5, 0.5, 100.0, np.array([3.0, 0.0])),
               Screen(regions[1], 0.0, 0.0, 0.3, 0.3, 50.0, np.array([3.0, 0.0]))]
    ev = Counting()
    z0 = ev.z(None, None, fit)
    rc = recalibration(ev, fit, z0)
    Counting.n = 0
    lf = R.start_all(ev, screens[:1], fit, screens)[0]
    assert lf.alternates and lf.stages == {"starts": Counting.n}
    lf = R.extend(R.other_places(ev, R.local_fit(ev, None, fit, start=lf)))
    done = Counting.n
    f = R.finish(ev, lf, fit, rc, None, float(z0 @ z0), None)
    assert list(f.stages)[:3] == ["starts", "first round", "next starts"]  # (a continuation only if it ran)
    assert all(v > 0 for v in f.stages.values()) and sum(f.stages.values()) == f.evaluations
    # every run set the refit simulated is booked once (finish's recalibrated run is the evidence's, not the fit's)
    assert f.evaluations == done + f.stages.get("final Jacobian", 0)

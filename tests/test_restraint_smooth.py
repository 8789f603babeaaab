"""A restraint's band moves continuously as the refit slides its sites over the bone meshes (issue 13).

The shipped meshes are coarse (tibia edges ~4 mm, neighbouring facets 20-25 deg apart), and session 10's
tf_tie refit met a χ² that jumped by 60 within 0.05 mm of site motion: the fibers' spread followed the facet
normal at the site centre (it turned by 11-22 deg at each facet edge), and a site's centre was the
closest-point projection of an offset point, which jumps where that point crosses the bone's medial axis
(0.3-0.4 mm on the fibula).  Here the centres walk over the surface and the spread direction is tangent to
the interpolated normal; the band written into the spec must still compile to the fibers that were fitted.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REFINED = os.path.join(ROOT, "specs", "refined.ankle")
STEP = 0.1  # mm of site motion between two placements


@pytest.fixture(scope="module")
def refined():
    from anklelang.compiler import compile_file

    return compile_file(REFINED)


@pytest.fixture(scope="module")
def tibia_fibula(refined):
    from anklelang.diagnose.mechanisms.restraint import restraint_candidates

    return [c for c in restraint_candidates(refined) if c.key in ("restraint:tibia-fibula:1", "restraint:tibia-fibula:2")]


def _slide(c, model):
    """(largest centre motion per mm of shift, largest turn of the band's mean fiber direction per step in
    deg, largest change of its mean fiber length per mm of shift) over a 6 mm slide (with lean)."""
    prev, rate, turn, stretch = None, 0.0, 0.0, 0.0
    ds = STEP * np.hypot(1.0, 0.5)
    for u in np.arange(-3.0, 3.0 + 1e-9, STEP):
        sites, o, i, _gap, _along = c._geometry(model, u, 0.5 * u)
        centres = np.array([s.center for s in sites])
        f = (i - o).mean(axis=0)
        f /= np.linalg.norm(f)
        length = float(np.linalg.norm(i - o, axis=1).mean())
        if prev is not None:
            rate = max(rate, float(np.linalg.norm(centres - prev[0], axis=1).max()) / ds)
            turn = max(turn, float(np.degrees(np.arccos(min(1.0, f @ prev[1])))))
            stretch = max(stretch, abs(length - prev[2]) / ds)
        prev = (centres, f, length)
    return rate, turn, stretch


def test_a_sliding_band_moves_continuously_on_the_mesh(refined, tibia_fibula):
    """Both syndesmotic regions: a site moves hardly further than its shift (measured 1.01-1.06 mm per mm; the
    old projection: 1.8 and 5.8), the band's mean fiber direction turns < 2 deg per 0.1 mm step (0.6-1.0; old:
    11.4 deg at a facet edge) and its mean length changes < 0.8 mm per mm of shift (0.49; old: 0.82, 1.04)."""
    assert len(tibia_fibula) == 2
    for c in tibia_fibula:
        rate, turn, stretch = _slide(c, refined)
        assert rate < 1.5, (c.key, rate)
        assert turn < 2.0, (c.key, turn)
        assert stretch < 0.8, (c.key, stretch)


def test_the_written_band_compiles_to_the_fibers_that_were_fitted(refined, tibia_fibula):
    """The spec text of a shifted, leaning band compiles to the same fiber end points and site directions as
    the model the fit simulated, to the 1e-3 mm the written numbers carry (the sites' `along` is written as the tangent the fit used)."""
    from anklelang.compiler import compile_text
    from anklelang.diagnose import spec_edit

    c = tibia_fibula[1]
    x = np.array([40.0, 0.2, 1.7, -2.3, 1.1, 0.6])
    fitted = c.apply(refined, x)
    text = c.spec_text(spec_edit.flatten(REFINED, os.path.dirname(REFINED)), x)
    written = compile_text(text, REFINED)
    lig, sa, sb = c._names()
    a = next(l for l in fitted.ligaments if l.name == lig).fibers
    b = next(l for l in written.ligaments if l.name == lig).fibers
    for end in ("origin", "insertion"):
        assert np.allclose(np.asarray(getattr(a, end)), np.asarray(getattr(b, end)), atol=1e-3), end
    assert np.allclose(a.rest_length, b.rest_length, atol=1e-3)
    sites_f = {s.name: s for s in fitted.sites}
    sites_w = {s.name: s for s in written.sites}
    for name in (sa, sb):
        assert np.allclose(sites_f[name].direction, sites_w[name].direction, atol=1e-3), name


# -- a recorded value that flips between two equilibria: the forward differences ------------------------
_FLIP_AT, _FLIP_SD = 0.05, 6.5  # the flip's place in the second parameter, and its size in recording SDs


def _flipping(x, obs):
    """Smooth in both parameters (yaw with k, pitch with u), and one recorded value (the last ER yaw) that
    jumps by _FLIP_SD SDs where u passes _FLIP_AT (ER30's calcaneus in tf_tie: a snap-through landing)."""
    smooth = np.where(obs.quantity == "yaw", -0.01 * x[0] * obs.input_deg, 0.02 * x[1] * obs.input_deg)
    last = (obs.case == "ER") & (obs.quantity == "yaw") & (obs.input_deg == obs.input_deg.max())
    return smooth + np.where(last & (x[1] > _FLIP_AT), _FLIP_SD * obs.scale, 0.0)


def test_a_forward_difference_across_a_flip_takes_the_slope_of_the_smooth_side():
    from test_diagnose import FakeEvaluator, _Effect, _obs, counting_evaluator

    from anklelang.diagnose import refit as R

    Counting = counting_evaluator()

    obs = _obs()
    obs.value = FakeEvaluator().predict(None, None, obs)
    c = _Effect("flip", [Param_("k", 0.0, 50.0), Param_("u", -10.0, 10.0)], _flipping)
    ev = Counting()
    x = np.array([5.0, 0.0])  # the forward step of u (0.2) crosses the flip, the backward one does not
    J = R._fd_jacobian(ev, c, obs, x, ev.z(c, x, obs))
    last = int(np.flatnonzero((obs.case == "ER") & (obs.quantity == "yaw") & (obs.input_deg == obs.input_deg.max()))[0])
    slope = 0.02 * obs.input_deg[last] / obs.scale[last] * (obs.quantity[last] != "yaw")  # yaw: u has no smooth effect
    assert J[last, 1] == pytest.approx(slope, abs=1e-6)  # a plain forward difference: 6.5 / 0.2 = 32 per mm
    assert Counting.n == 3  # two forward steps and the one backward check
    Counting.n = 0
    x = np.array([5.0, 1.0])  # away from the flip: plain forward differences, no extra run
    J = R._fd_jacobian(ev, c, obs, x, ev.z(c, x, obs))
    assert Counting.n == 2
    pitch = obs.quantity == "pitch"
    assert np.allclose(J[pitch, 1], 0.02 * obs.input_deg[pitch] / obs.scale[pitch])


def Param_(name, lo, hi):
    from anklelang.diagnose.mechanisms.base import Param

    return Param(name, "-", lo, hi, 0.0, 0.0, 1.0)


def test_a_fits_evaluations_count_the_backward_checks_of_its_jacobians():
    """Fit.evaluations (diagnosis.json) counts the points a fit simulated: the backward check of a forward
    difference across a flip is one of them (it was run but not counted)."""
    from test_diagnose import FakeEvaluator, _Effect, _obs

    from anklelang.diagnose import refit as R

    obs = _obs()
    obs.value = FakeEvaluator().predict(None, None, obs)
    c = _Effect("flip", [Param_("k", 0.0, 50.0), Param_("u", -10.0, 10.0)], _flipping)
    for x, checks in ((np.array([5.0, 0.0]), 1), (np.array([5.0, 1.0]), 0)):  # across the flip; away from it
        pb = R._Problem(FakeEvaluator(), c, obs, [0])
        pb.jac(x)
        assert pb.count == [1 + 2 + checks]  # the point, two forward steps, the backward check(s)

"""anklec diagnose: the pure parts on synthetic responses, then concealed effects on simulations.

Part 1 (fast): locating, statistics, marker-frame algebra, spec editing and the ranking/decision
logic with an analytic stand-in for the simulator.  Part 2: recordings generated from truth specs
that exist only in this file (the diagnosed spec plus one concealed effect), with noise; the
diagnosis never sees the truth spec.
"""
from __future__ import annotations

import json
import math
import os
import textwrap

import numpy as np
import pytest

from anklelang.diagnose import markers, spec_edit, stats
from anklelang.diagnose.locate import locate, window_label
from anklelang.diagnose.mechanisms import Candidate, Param
from anklelang.diagnose.observations import Observations, rms
from anklelang.diagnose.rank import rank


# ---- part 1: pure parts ------------------------------------------------------------------------
def _obs(cases=("ER", "EV_ER", "DF_ER"), angles=(5, 10, 15, 20, 25, 30), channels=(("talus", "yaw"),
                                                                                  ("talus", "pitch"))):
    rows = []
    for c in cases:
        for b, q in channels:
            for a in angles:
                rows.append({"case": c, "input_deg": a, "bone": b, "quantity": q, "value": 0.0, "sd": 0.5})
    return Observations.from_rows(rows, {c: c for c in cases})


def test_locate_names_the_channel_cases_and_onset():
    obs = _obs()
    z = np.zeros(len(obs))
    m = (obs.case == "EV_ER") & (obs.quantity == "yaw")
    z[m] = -0.2 * np.maximum(obs.input_deg[m] - 8.0, 0.0) * 2.0  # grows after ~10 deg
    z[~m] = 0.3
    loc = locate(obs, z)
    assert next(iter(loc.channel_share)) == "talus yaw"
    assert loc.channel_share["talus yaw"] > 0.8
    assert "talus yaw in case EV_ER" in loc.sentence
    assert "under-predicts" in loc.sentence
    assert "after 10°" in loc.sentence
    assert abs(sum(g.share for g in loc.groups) - 1.0) < 1e-9
    assert window_label(10.0) == "0-10 deg" and window_label(10.5) == "10-20 deg"


def test_locate_says_nothing_stands_out_for_noise():
    obs = _obs()
    z = np.random.default_rng(0).normal(size=len(obs))
    assert "within their uncertainty" in locate(obs, z).sentence


def test_information_criteria_and_evidence_rule():
    assert stats.bic(10.0, 2, 100) == pytest.approx(10.0 + 2 * math.log(100))
    assert stats.aicc(10.0, 2, 10) == pytest.approx(10.0 + 4 + 12 / 7)
    assert stats.lr_threshold(1) == pytest.approx(10.828, abs=1e-3)
    e = stats.evidence(200.0, 50.0, 60, 2, 5, heldout_before=4.0, heldout_after=1.0)
    assert e.significant and e.delta_bic == pytest.approx(150 - 2 * math.log(60))
    weak = stats.evidence(60.0, 52.0, 60, 2, 5)
    assert not weak.passes_lr and not weak.significant
    no_hold = stats.evidence(200.0, 50.0, 60, 2, 5, heldout_before=4.0, heldout_after=3.9)
    assert not no_hold.passes_heldout and not no_hold.significant


def test_marker_offset_crosstalk_and_identity():
    kin = {"yaw": -20.0, "pitch": 3.0, "roll": 1.0, "dx": 1.0, "dy": 0.0, "dz": 0.5}
    same = markers.as_recorded(kin, (0, 0, 0), (0, 0, 0))
    assert all(same[k] == pytest.approx(v) for k, v in kin.items())
    tilted = markers.as_recorded({"yaw": -20.0, "pitch": 0.0, "roll": 0.0, "dx": 0, "dy": 0, "dz": 0},
                                 (10.0, 0, 0), (0, 0, 5.0))
    # a frame tilted 10 deg about X sees a pure yaw partly as pitch (crosstalk ~ yaw * sin 10 deg)
    assert abs(tilted["pitch"]) == pytest.approx(20 * math.sin(math.radians(10)), rel=0.1)
    assert tilted["dz"] == pytest.approx(0.0, abs=1e-9)  # a Z offset does not move under a Z rotation
    shifted = markers.as_recorded({"yaw": 90.0, "pitch": 0.0, "roll": 0.0, "dx": 0, "dy": 0, "dz": 0},
                                  (0, 0, 0), (10.0, 0, 0))
    assert (shifted["dx"], shifted["dy"]) == pytest.approx((-10.0, 10.0))


def test_spec_edits_flatten_and_insert(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "p.ankle").write_text(textwrap.dedent("""\
        # protocols
        protocol ER {
          phase preload {
            fix tibia
            load calcaneus 100 N direction (0, 0, -1)
          }
          phase turn { hold 1 s }
        }
        material m { strain [0, 0.1]
          stress [0, 2] MPa }
        data d { file "../rec.csv" }
        """))
    (tmp_path / "main.ankle").write_text('model x { side right }\ninclude "sub/p.ankle"\n')
    out = tmp_path / "out"
    out.mkdir()
    flat = spec_edit.flatten(tmp_path / "main.ankle", out)
    assert "include" not in flat.replace("begin include", "").replace("end include", "")
    assert '"../rec.csv"' in flat  # sub/../rec.csv seen from out/ is ../rec.csv
    t = spec_edit.append_to_phases(flat, ["fix fibula"])
    assert t.count("fix fibula") == 2
    t = spec_edit.scale_load_forces(t, "calcaneus", 2.5)
    assert "load calcaneus 250 N" in t
    t = spec_edit.scale_material(t, "m", 3.0)
    assert "stress [0, 6] MPa" in t
    t = spec_edit.add_to_block(t, "data", "d", ["marker_offset talus rotation (1, 2, 3) deg"])
    assert "marker_offset talus" in t
    spec_edit.insert_in_first_phase(t, ["load fibula 10 N direction (0, 0, 1)"])  # parses again


def test_boundary_edits_compile_and_match_the_search_model():
    """What diagnosed.ankle says must be what was searched: text edit == in-memory change."""
    from anklelang.compiler import compile_file, compile_text
    from anklelang.diagnose.mechanisms import boundary_candidates

    spec = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "specs", "refined.ankle")
    model = compile_file(spec)
    flat = spec_edit.flatten(spec, os.path.dirname(spec))
    cands = boundary_candidates(model, [p.name for p in model.protocols])
    assert {c.key for c in cands} >= {"boundary:fix-fibula", "boundary:fix-calcaneus-tx", "boundary:free-calcaneus-tz"}
    for c in cands:
        written = compile_text(c.spec_text(flat, []), spec)  # no 'both fixed and free' error
        searched = c.apply(model, np.zeros(0))
        for pw, ps in zip(written.protocols, searched.protocols):
            for phw, phs in zip(pw.phases, ps.phases):
                assert phw.dofs == phs.dofs, (c.key, pw.name, phw.name)


class _Effect(Candidate):
    """An analytic mechanism: adds effect(x, obs) to the prediction."""

    def __init__(self, key, params, effect):
        super().__init__(key=key, family="synthetic", label=key, bones=["talus"], params=params,
                         explanation="synthetic")
        self.effect = effect


class FakeEvaluator:
    """Stands in for the simulator: yaw = -0.6 a (+ toe recalibration) (+ a mechanism's effect)."""

    def __init__(self, truth=None, noise=0.5, seed=1):
        self.truth = truth

    def recal_parameters(self):
        return [("ligament.A.toe", 1.0, 0.0, 3.0)]

    def predict(self, cand, x, obs, recal=None):
        a = obs.input_deg
        y = np.where(obs.quantity == "yaw", -0.6 * a, 0.1 * a)
        toe = (recal or {}).get("ligament.A.toe", 1.0)
        y = y + np.where(obs.quantity == "yaw", 0.15 * a * (toe - 1.0), 0.0)  # recalibration direction
        if cand is not None and len(np.atleast_1d(x)):
            y = y + cand.effect(np.atleast_1d(x), obs)
        return y

    def z(self, cand, x, obs, recal=None, **kw):
        return obs.normalised(self.predict(cand, x, obs, recal))

    def z_batch(self, jobs):
        return [self.z(*j) for j in jobs]


def _eversion_lock(x, obs):  # grows with input in the everted case only (a restraint-like signature)
    return np.where((obs.case == "EV_ER") & (obs.quantity == "yaw"), -x[0] * 0.01 * obs.input_deg ** 1.5, 0.0)


def _pitch_offset(x, obs):
    return np.where(obs.quantity == "pitch", x[0], 0.0)


def _uniform_yaw(x, obs):  # exactly what recalibration can do: must not be credited
    return np.where(obs.quantity == "yaw", -0.15 * obs.input_deg * x[0], 0.0)


def _library():
    return [_Effect("lock", [Param("k", "N/mm", 0, 50, 0, 1, 1)], _eversion_lock),
            _Effect("pitch", [Param("p", "deg", -10, 10, 0, 0.5, 0.5)], _pitch_offset),
            _Effect("uniform", [Param("u", "-", -5, 5, 0, 0.5, 0.5)], _uniform_yaw)]


def _recordings(effect=None, x=None, seed=3):
    obs = _obs()
    y = FakeEvaluator().predict(None, None, obs)
    if effect is not None:
        y = y + effect(np.atleast_1d(x), obs)
    obs.value = y + np.random.default_rng(seed).normal(0, 0.5, len(obs))
    return obs


def test_rank_finds_the_concealed_synthetic_effect():
    obs = _recordings(_eversion_lock, [12.0])
    fit, hold = obs.split(["DF_ER"])
    # hold out a case without the effect and one with it: use EV_ER as held-out too
    fit, hold = obs.split(["DF_ER"])
    rk = rank(FakeEvaluator(), _library(), fit, hold, n_refit=3)
    assert rk.screens[0].cand.key == "lock"
    assert rk.chosen is not None and rk.chosen.cand.key == "lock"
    assert rk.chosen.x[0] == pytest.approx(12.0, rel=0.1)


def test_rank_does_not_credit_what_recalibration_fixes():
    obs = _recordings(_uniform_yaw, [-1.5])  # looks like a toe-region change
    fit, hold = obs.split(["DF_ER"])
    rk = rank(FakeEvaluator(), _library(), fit, hold, n_refit=3)
    assert rk.chosen is None
    assert rk.chi2_recal < 0.3 * rk.chi2_base  # recalibration alone explains it


def test_rank_no_false_discovery_on_pure_noise():
    for seed in range(5):
        obs = _recordings(seed=seed)
        fit, hold = obs.split(["DF_ER"])
        rk = rank(FakeEvaluator(), _library(), fit, hold, n_refit=3)
        assert rk.chosen is None, f"seed {seed}: false discovery {rk.chosen.cand.key}"


# ---- part 2: concealed effects on the refined model (static driver) ------------------------------
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REFINED = os.path.join(ROOT, "specs", "refined.ankle")
STEP_DEG = 10.0  # coarse load steps: recordings at 10, 20, 30 deg lie on steps
CONTACT_RES = 3.0  # mm: coarse contact sampling, used for the truth and the diagnosis alike
CASES = {"ER30": ("ER30", [10, 20, 30]), "EV20_ER30": ("EV20_ER30", [10, 20, 30]),
         "DF20_ER30": ("DF20_ER30", [10, 20, 30])}
HOLDOUT = ["DF20_ER30"]
CHANNELS = ([("talus", q) for q in ("yaw", "pitch", "roll", "dx", "dy", "dz")]
            + [("fibula", "yaw"), ("fibula", "dz"), ("calcaneus", "dx"), ("calcaneus", "dy")])

# Truth effects: each is the refined spec plus ONE construct the diagnosed spec lacks.  They are
# written here only; the diagnosis sees refined.ankle and the recordings.
TC_LIGAMENT = """
site TRUTH_ITC_talus {
  bone talus
  at (-77.3, -74.6, 45.1) mm
  width 6 mm
  along (0, -0.88, -0.48)
}
site TRUTH_ITC_calc {
  bone calcaneus
  at (-77.3, -71.3, 39.2) mm
  width 6 mm
  along (0, -0.88, -0.48)
}
ligament TRUTH_ITC {
  group other
  origin TRUTH_ITC_talus
  insertion TRUTH_ITC_calc
  fibers 10
  toe 0.5 mm
  stiffness 40 N/mm
}
"""


def _truth_text(kind: str) -> str:
    flat = spec_edit.flatten(REFINED, os.path.dirname(REFINED))
    if kind == "none":
        return flat
    if kind == "tc_ligament":
        return spec_edit.append_blocks(flat, TC_LIGAMENT, "truth")
    if kind == "potted_fibula":
        return spec_edit.append_to_phases(flat, ["fix fibula"])
    if kind == "achilles":
        d = (math.sin(math.radians(25.0)) * 0.917, -math.sin(math.radians(25.0)) * 0.383,
             -math.cos(math.radians(25.0)))
        return spec_edit.add_force_to_loads(flat, "calcaneus", 200.0, d, "", "truth Achilles 200 N")[0]
    if kind == "preload":
        return spec_edit.scale_load_forces(flat, "calcaneus", 3.0)  # 408 N instead of 136.1 N
    if kind == "marker":
        return flat  # the physics is unchanged; the recording frame is not
    if kind == "soft_cartilage":  # degenerated / softer cartilage than the Mow & Mansour curve
        return spec_edit.scale_material(flat, "mow_mansour", 0.25)
    if kind == "fibula_load":  # load applied from the tibia+fibula side: 200 N on the fibula, 8 deg off its axis
        t = math.radians(8.0)
        return spec_edit.insert_in_first_phase(
            flat, [f"load fibula 200 N direction ({math.sin(t):.4f}, 0, {math.cos(t):.4f})"])
    if kind == "tc_between_sites":  # the ligament 2.5 mm / 2 mm away from every candidate site
        lig = TC_LIGAMENT.replace("(-77.3, -74.6, 45.1)", "(-77.3, -77.1, 47.1)").replace(
            "(-77.3, -71.3, 39.2)", "(-77.3, -73.8, 41.2)")
        return spec_edit.append_blocks(flat, lig, "truth")
    raise ValueError(kind)


# a registration error of the talus marker cluster: axes turned and the origin 11 mm off
MARKER = {"bone": "talus", "rotation": (6.0, -8.0, 0.0), "translation": (8.0, -6.0, 5.0)}


def _diagnose(kind: str, tmp_path, holdout=HOLDOUT, sites=1):
    from anklelang.compiler import compile_text
    from anklelang.diagnose.pipeline import Options, run_diagnosis
    from anklelang.diagnose.report import write
    from anklelang.diagnose.synthetic import recordings_from_model, write_csv

    truth = compile_text(_truth_text(kind), REFINED)
    rows = recordings_from_model(truth, CASES, CHANNELS, seed=11, step_deg=STEP_DEG,
                                 marker=MARKER if kind == "marker" else None, contact_resolution=CONTACT_RES)
    rec = write_csv(rows, tmp_path / "recordings.csv")
    out = tmp_path / "out"
    d = run_diagnosis(REFINED, str(rec), str(out),
                      Options(holdout=list(holdout), step_deg=STEP_DEG, contact_resolution=CONTACT_RES,
                              sites_per_pair=sites, n_refit=3))
    js = write(d, out)
    (tmp_path / "summary.json").write_text(json.dumps({"kind": kind, **{k: js[k] for k in (
        "verdict", "mechanism", "bones", "parameters", "rms")}}, indent=1))
    return js, out


def _assert_found(js, key_prefix: str, bones: set[str]):
    assert js["verdict"] == "missing_physics", js["location"]["before"]
    assert js["mechanism_key"].startswith(key_prefix), js["mechanism_key"]
    assert set(js["bones"]) == bones
    r = js["rms"]["heldout"]
    assert r["after"] <= 0.5 * r["before"], r


needs_refined = pytest.mark.skipif(not os.path.isfile(REFINED), reason="specs/refined.ankle missing")


@needs_refined
@pytest.mark.slow
def test_concealed_talocalcaneal_ligament(tmp_path):
    # An experimenter tests a subtalar ligament on a case that loads the subtalar joint: the
    # neutral ER30 case carries the effect (calcaneus dy, talus yaw), so it is the one held out;
    # three candidate sites per bone pair, so one can land near the tarsal sinus.
    js, out = _diagnose("tc_ligament", tmp_path, holdout=["ER30"], sites=3)
    _assert_found(js, "restraint:talus-calcaneus", {"talus", "calcaneus"})
    k = js["parameters"]["stiffness"]
    assert 10.0 <= k <= 150.0  # truth 40 N/mm per fiber at a nearby (not identical) site
    from anklelang.compiler import compile_file

    m = compile_file(out / "diagnosed.ankle")  # the written spec compiles
    assert any(l.name.startswith("DX_") for l in m.ligaments)


@needs_refined
@pytest.mark.slow
def test_concealed_potted_fibula(tmp_path):
    js, _ = _diagnose("potted_fibula", tmp_path)
    _assert_found(js, "boundary:fix-fibula", {"fibula"})
    assert js["mechanism_key"] == "boundary:fix-fibula"


@needs_refined
@pytest.mark.slow
def test_concealed_larger_preload(tmp_path):
    js, _ = _diagnose("preload", tmp_path)
    _assert_found(js, "load:scale-calcaneus", {"calcaneus"})
    assert js["parameters"]["force_N"] == pytest.approx(408.3, rel=0.25)
    _assert_near_truth(js, {"force_N": 408.3})


@needs_refined
@pytest.mark.slow
def test_concealed_achilles_load(tmp_path):
    js, _ = _diagnose("achilles", tmp_path)
    _assert_found(js, "tendon:achilles", {"calcaneus"})
    assert js["parameters"]["force"] == pytest.approx(200.0, rel=0.4)


def _assert_near_truth(js, truth: dict[str, float], n_se: float = 3.0):
    """Each fitted parameter within n_se standard errors of the truth (and its SE is defined)."""
    p, se = js["parameters"], js["parameters_se"]
    for k, v in truth.items():
        assert se[k] is not None, (k, p[k])
        assert abs(p[k] - v) <= n_se * se[k], (k, p[k], se[k], v)


@needs_refined
@pytest.mark.slow
def test_concealed_misregistered_talus_frame(tmp_path):
    js, _ = _diagnose("marker", tmp_path)
    _assert_found(js, "marker:talus", {"talus"})
    p, se = js["parameters"], js["parameters_se"]
    truth = dict(zip(("rot_x", "rot_y", "rot_z"), MARKER["rotation"]))
    truth.update(zip(("trans_x", "trans_y", "trans_z"), MARKER["translation"]))
    _assert_near_truth(js, truth)
    # the origin offset is well identified (lever arm on the talus displacements) ...
    assert all(abs(p[k] - truth[k]) <= 1.5 and se[k] <= 1.5 for k in ("trans_x", "trans_y", "trans_z"))
    # ... the axis rotation less so: the talus turns ~5 deg here, so the crosstalk is ~1 deg
    assert all(se[k] <= 3.0 for k in ("rot_x", "rot_y", "rot_z"))


@needs_refined
@pytest.mark.slow
def test_concealed_softer_cartilage(tmp_path):
    js, _ = _diagnose("soft_cartilage", tmp_path)
    assert js["mechanism_key"] == "cartilage:scale-mow_mansour", js["mechanism_key"]
    _assert_found(js, "cartilage:scale-mow_mansour", set(js["bones"]))
    assert {"talus", "tibia", "calcaneus"} <= set(js["bones"])
    assert js["parameters"]["scale"] == pytest.approx(0.25, rel=0.3)
    _assert_near_truth(js, {"scale": 0.25})


@needs_refined
@pytest.mark.slow
def test_concealed_fibula_load_path(tmp_path):
    js, _ = _diagnose("fibula_load", tmp_path)
    _assert_found(js, "load:fibula-share", {"fibula"})
    assert js["parameters"]["force"] == pytest.approx(200.0, rel=0.3)  # truth 200 N, 8 deg off the library axis
    _assert_near_truth(js, {"force": 200.0 * math.cos(math.radians(8.0))})  # its component along the axis


@needs_refined
@pytest.mark.slow
def test_concealed_talocalcaneal_ligament_between_candidate_sites(tmp_path):
    # Robustness of the location: the truth ligament lies 2-3 mm from every candidate site.  Its
    # effect shows in ER30 and EV20_ER30 only, so DF20_ER30 (held out) cannot show an improvement;
    # the verdict must still name the pair and must not make the held-out case worse.
    js, _ = _diagnose("tc_between_sites", tmp_path, holdout=["DF20_ER30"], sites=3)
    assert js["verdict"] == "missing_physics", js["location"]["before"]
    assert js["mechanism_key"].startswith("restraint:talus-calcaneus"), js["mechanism_key"]
    assert set(js["bones"]) == {"talus", "calcaneus"}
    assert js["rms"]["fitted"]["after"] <= 0.5 * js["rms"]["fitted"]["before"]
    assert js["rms"]["heldout"]["after"] <= 1.1 * js["rms"]["heldout"]["before"]


@needs_refined
@pytest.mark.slow
def test_no_false_discovery_on_the_spec_itself(tmp_path):
    js, _ = _diagnose("none", tmp_path)
    assert js["verdict"] == "no_evidence", js["mechanism"]
    assert js["rms"]["fitted"]["before"] < 1.5  # the recordings are the spec plus noise


def test_cli_reports_user_mistakes_without_traceback(tmp_path, capsys):
    from anklelang.cli import main

    spec = tmp_path / "tiny.ankle"
    spec.write_text(textwrap.dedent(f"""\
        model tiny {{ side right }}
        bone tibia {{
          mesh "{ROOT}/meshes/tibia.stl"
          frame tibia
          landmark medial_malleolus_apex auto
          landmark plafond auto
          exclude_above 179 mm
          ground
        }}
        bone talus {{ mesh "{ROOT}/meshes/talus.stl"; frame centroid }}
        protocol P {{
          phase preload {{
            fix tibia
            load talus 10 N direction (0, 0, -1)
          }}
        }}
        """))
    rec = tmp_path / "rec.csv"
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n"
                   "XX,10,talus,yaw,1.0,0.5,,,deg\n")
    assert main(["diagnose", str(spec), "--data", str(rec), "-o", str(tmp_path / "o")]) == 1
    assert "recorded case 'XX' has no protocol" in capsys.readouterr().err
    rec.write_text("case,input_angle_deg,bone,quantity,value,sd,lower,upper,unit\n"
                   "P,0,talus,yaw,1.0,0.5,,,deg\n")
    assert main(["diagnose", str(spec), "--data", str(rec), "--holdout", "Q", "-o", str(tmp_path / "o")]) == 1
    assert "--holdout names case(s) not in the recordings: Q" in capsys.readouterr().err
    assert main(["diagnose", str(spec), "--data", str(tmp_path / "missing.csv"), "-o", str(tmp_path)]) == 1
    assert "recordings file not found" in capsys.readouterr().err
    assert main(["diagnose", str(spec), "--data", str(rec), "--only", "magic", "-o", str(tmp_path)]) == 1
    assert "unknown family magic" in capsys.readouterr().err

"""Selection machinery on a small noise-free problem whose truth is known: the screening points at
the hidden effect with about its size; the acceptance rules reject what they must; a refit
absorbs k_c = 2 k_d and the identifiability check says so."""
import numpy as np
import pytest

from plyfit.diagnose import select
from plyfit.diagnose.locate import Locator
from plyfit.fit.problem import FitProblem

from conftest import grid_recordings

FREE = ["G_Pa", "k_min_per_s", "a", "m"]


def _with_truth(card, effect, size, seed=0):
    """Context whose 'measured' curves are the model with ``effect`` at ``size`` plus 1 % scatter."""
    recs = grid_recordings()
    select._init_context(card, recs, 16, 120, FREE)
    base = select._base()
    truth = select.build_model([effect] if effect else [], size or {})
    v = dict(truth.values)
    v.update(size or {})
    y = truth(v)
    rng = np.random.default_rng(seed)
    for g, yy in zip(base.grids, y):
        scale = 1.0 + 0.01 * rng.standard_normal()
        g.measured_kPa = yy * scale + rng.normal(0, 0.02, yy.size)
        g.measured_median_kPa = g.measured_kPa
    return base


def _fit(effects=(), start=None):
    model = select.build_model(list(effects), start or {})
    free = select._free_of(list(effects))
    pr = FitProblem(model, list(range(len(model.recordings))), free)
    sol = pr.solve(pr.x_of(), max_nfev=60)
    vals = pr.values_of(sol.x)
    J = pr.jacobian(sol.x)
    return {"effects": list(effects), "values": vals, "free": free, "cost": float(sol.cost),
            "jacobian": J, "residuals": sol.residuals, "w": pr.w, "owner": pr.owner, "tau": 1.0,
            "model_kPa": model(vals), "stderr": {n: 0.01 * abs(vals[n]) for n in free}}


def test_screening_points_at_the_hidden_slack(peek_card):
    base = _with_truth(peek_card, "slack", {"slack_mm": 0.06})
    state = _fit()
    loc = Locator(base.recordings, base.grids)
    mp = loc.map(state["model_kPa"])
    assert any(c.phase == "start-up" for c in mp.significant)
    scr = select.screen(state, ["slack", "fibre_contact", "load_offset", "temperature_offset"], loc,
                        mp.keys(), peek_card, base.recordings, {"cv": mp.cv, "realisation": None})
    assert scr[0].effect == "slack"
    assert scr[0].estimate["slack_mm"] == pytest.approx(0.06, rel=0.35)
    assert scr[0].flagged_reduction > 0.5
    top = select.promising(scr)
    assert top and top[0].effect == "slack"


def test_acceptance_rules_reject_what_they_must():
    loc_keys = [(5.0, "late")]

    class FakeLoc:
        groups = [[0]]
        grids = None

        def group_rate(self, g):
            return 5.0

        def cell_means(self, model):
            return {0: {"late": float(model[0][0])}}, None, None, None

    cur = {"cost": 100.0, "model_kPa": [np.array([2.0])]}
    good = {"cost": 40.0, "n_eff": 30.0, "converged": True, "free": ["offset_kPa", "drift_kPa_per_min"],
            "ci95": {"offset_kPa": [0.4, 0.9], "drift_kPa_per_min": [-0.1, 0.1]},
            "at_bound": {}, "values": {"offset_kPa": 0.6, "drift_kPa_per_min": 0.0},
            "model_kPa": [np.array([0.2])]}
    a = select.assess(cur, good, "load_offset", FakeLoc(), loc_keys)
    assert a.passes_cheap(), a.reasons
    assert a.delta_aic_eff == pytest.approx(30 * np.log(0.4) + 4)
    b = select.finish_assessment(a, {"rmse_kPa": 2.0}, {"rmse_kPa": 2.5})
    assert not b.accepted and "held-out" in b.reasons[-1]
    noisy = dict(good, ci95={"offset_kPa": [-0.1, 0.9], "drift_kPa_per_min": [-0.1, 0.1]})
    assert any("no effect" in r for r in select.assess(cur, noisy, "load_offset", FakeLoc(), loc_keys).reasons)
    shaving = dict(good, model_kPa=[np.array([1.5])])
    assert any("flagged" in r for r in select.assess(cur, shaving, "load_offset", FakeLoc(), loc_keys).reasons)
    edge = dict(good, at_bound={"offset_kPa": True})
    assert any("edge" in r for r in select.assess(cur, edge, "load_offset", FakeLoc(), loc_keys).reasons)
    weak = dict(good, cost=95.0)
    assert any("AIC" in r for r in select.assess(cur, weak, "load_offset", FakeLoc(), loc_keys).reasons)


def test_best_of_prefers_the_better_held_out_prediction():
    mk = lambda name, held, aic: select.Assessment(name, {}, aic, True, 1.0, 0.1, 2.0, held)  # noqa: E731
    best = select.best_of([mk("a", 1.5, -40.0), mk("b", 1.2, -20.0)])
    assert best.effect == "b"


def test_kc_ratio_is_absorbed_by_the_kinetic_parameters(peek_card):
    base = _with_truth(peek_card, None, None, seed=3)
    state = _fit()
    loc = Locator(base.recordings, base.grids)
    mp = loc.map(state["model_kPa"])
    assert not mp.significant
    res = select._absorb_task([], state["values"], "kc_ratio")
    entry = select.absorption_entry(res, loc, {"cv": mp.cv, "realisation": None}, state)
    assert entry is not None
    assert entry["effect"] == "kc_ratio"
    assert set(entry["absorbed_by"]) & {"k_min_per_s", "a", "m"}
    assert entry["absorbed_fraction"] > 0.8            # the refit mimics it almost exactly
    assert max(abs(v) for v in entry["parameter_shift_pct"].values()) >= 5.0


def test_a_large_slack_is_not_absorbed(peek_card):
    base = _with_truth(peek_card, None, None, seed=4)
    state = _fit()
    loc = Locator(base.recordings, base.grids)
    mp = loc.map(state["model_kPa"])
    res = select._absorb_task([], state["values"], "slack")
    assert select.absorption_entry(res, loc, {"cv": mp.cv, "realisation": None}, state) is None


def test_effect_share_says_where_an_effect_acts(peek_card):
    base = _with_truth(peek_card, "slack", {"slack_mm": 0.06})
    state = _fit(["slack"], {"slack_mm": 0.05})
    loc = Locator(base.recordings, base.grids)
    mp = loc.map(state["model_kPa"])
    yard = {"cv": mp.cv, "realisation": None}
    rates = mp.rates_mm_min
    startup = [(r, "start-up") for r in rates]
    late = [(r, "late") for r in rates]
    assert select.effect_share(state, "slack", loc, startup + [(r, "peak") for r in rates], yard) > 0.8
    assert select.effect_share(state, "slack", loc, late, yard) < 0.1


def test_replicate_n_eff_counts_a_shared_residual_once():
    """Three replicates with independent white residuals count as three curves (n_eff ~ 3 x 160);
    with the same residual in all three (a misfit they share) as one curve."""
    from types import SimpleNamespace
    rng = np.random.default_rng(0)
    owner = np.repeat([0, 1, 2], 160)
    loc = SimpleNamespace(groups=[[0, 1, 2]])
    indep = select.replicate_n_eff({"residuals": rng.normal(size=480), "owner": owner, "n_eff": 0.0}, loc)
    assert 380 < indep <= 480
    e = rng.normal(size=160)
    shared = select.replicate_n_eff({"residuals": np.tile(e, 3), "owner": owner, "n_eff": 0.0}, loc)
    one = select.replicate_n_eff({"residuals": e, "owner": np.zeros(160, int), "n_eff": 0.0},
                                 SimpleNamespace(groups=[[0]]))
    assert shared == pytest.approx(one)


def test_common_n_eff_is_the_best_fitting_refits():
    fits = [{"converged": True, "cost": 5.0, "n_eff": 30.0}, {"converged": True, "cost": 3.0, "n_eff": 12.0},
            {"converged": False, "cost": 1.0, "n_eff": 99.0}]
    assert select.common_n_eff(fits) == 12.0
    assert select.common_n_eff([fits[2]]) is None


def test_a_candidate_that_leaves_the_flagged_cells_at_noise_explains_them():
    """+1.2 kPa in the late phase at every rate, significant at 5 mm/min: a candidate removing
    half of it leaves the flagged cell at noise level (explained, though < 60 %); one removing a
    tenth does not."""
    from test_diagnose_adequacy import _series
    loc, pred = _series(np.random.default_rng(5), shift=1.2, shift_from_mm=4.25,
                        rates=(5.0, 25.0, 40.0, 60.0, 125.0), n_rep=3)
    mp0 = loc.map(pred)
    keys = mp0.keys()
    assert keys
    yard = {"cv": mp0.cv, "realisation": None, "phase_corr": mp0.phase_corr}

    def cand(frac):
        return {"model_kPa": [p + frac * 1.2 * (g.displacement_mm > 4.25) for p, g in zip(pred, loc.grids)]}
    half = select.flagged_left(loc, {"model_kPa": pred}, cand(0.5), keys, yard)
    assert half["significant_before"] and half["explained_to_noise"] and half["p_after"] >= select.ALPHA_EXPLAINED
    tenth = select.flagged_left(loc, {"model_kPa": pred}, cand(0.1), keys, yard)
    assert not tenth["explained_to_noise"]
    # nothing significant to begin with (a cell that only leans): nothing to explain to noise
    none = select.flagged_left(loc, cand(0.9), cand(0.95), keys, yard)
    assert not none["explained_to_noise"]


def test_delta_aicc_by_hand():
    # n_eff 20, 4 -> 5 parameters, S halves: 20 ln 0.5 + 2 + 2*5*6/14 - 2*4*5/15
    assert select.delta_aicc(20.0, 10.0, 5.0, 4, 5) == pytest.approx(20 * np.log(0.5) + 2 + 60 / 14 - 40 / 15)
    # the small-sample term grows without bound as n_eff approaches k + 1
    assert select.aicc_correction(6.0, 5) == float("inf")
    assert select.aicc_correction(1e9, 5) == pytest.approx(0.0, abs=1e-6)

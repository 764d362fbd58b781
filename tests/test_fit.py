"""The fit engine: recovery of known truths, honest intervals, multi-start, flags, weights.

Data are synthetic (tests/test_fit_synth.py: full h(x), twice the time resolution, tester
sampling), so the fit (48 or 96 adaptive segments, default steps, binned grid) never sees
its own output. Runtime about 35 s on 2 cores (plus ~25 s for the slow coverage test).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from plyfit.errors import ComputationError, UsageError
from plyfit.fit.engine import BasePredictor, ParameterSpec, Predictor, fit
from plyfit.fit.batch import evaluate_jobs, set_stacking, stacking_enabled
from plyfit.fit.grid import build_grid, point_weights, rate_groups
from plyfit.fit.predictor import base_specs, resolve_names
from plyfit.fit.uncertainty import integrated_autocorrelation_time
from plyfit.io.recording import Recording
from test_fit_synth import ar1, synthetic_recordings

NAMES = ("G_Pa", "k_min_per_s", "a", "m")
SMALL_PLAN = ((5.0, 1), (25.0, 1), (60.0, 1), (125.0, 1))


def rel_err(result, truth):
    return {n: result.values[n] / getattr(truth, n) - 1.0 for n in NAMES}


def off_start_specs(truth, factors):
    """The default specs (bounds around the truth) started at truth * factor."""
    return [s.with_value(getattr(truth, s.name) * factors.get(s.name, 1.0)) for s in base_specs(truth)]


# --------------------------------------------------------------------------- building blocks

def test_grid_bins_average_noise_and_model_alike():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 10.0, 4001)
    d = 0.5 * t
    noise = rng.normal(0.0, 1.0, t.size)
    rec = Recording(t, d, 20.0 + noise, 30.0)
    g = build_grid(rec, 100)
    assert g.n_points == 100
    assert abs(np.mean(g.count) - 40.01) < 0.1
    # white noise averages out: bin means scatter with sd 1/sqrt(40)
    assert abs(np.std(g.measured_kPa - 20.0) * math.sqrt(40.0) - 1.0) < 0.2
    # the same operator applied to a linear function gives its value at the bin's mean time
    lin = 3.0 + 2.0 * g.sample_time_s
    assert np.allclose(g.average(lin), 3.0 + 2.0 * g.time_s, atol=1e-12)
    # bins are uniform in displacement
    assert np.allclose(np.diff(g.displacement_mm), 0.05, atol=1e-3)


def test_sparse_recording_keeps_every_sample():
    t = np.linspace(0, 1, 30)
    rec = Recording(t, t, np.sin(t), 60.0)
    g = build_grid(rec, 160)
    assert g.n_points == 30 and np.allclose(g.measured_kPa, np.sin(t))


def test_each_rate_group_gets_equal_total_weight(peek_card):
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=((5.0, 3), (25.0, 1), (125.0, 2)),
                                travel_mm=1.0)
    grids = [build_grid(r, 50) for r in recs]
    w, info = point_weights(recs, grids, range(len(recs)))
    groups = rate_groups(recs)
    totals = [sum(w[i] ** 2 * grids[i].n_points for i in g) for g in groups]
    assert [len(g) for g in groups] == [3, 1, 2]
    assert np.allclose(totals, totals[0])
    # normalised: mean squared weight 1
    assert abs(sum(w[i] ** 2 * grids[i].n_points for i in w) / sum(g.n_points for g in grids) - 1) < 1e-12


def test_stacked_evaluation_equals_one_call_per_parameter_set(peek_card):
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=SMALL_PLAN, travel_mm=1.5)
    pred = BasePredictor(peek_card, recs)
    sets = [dict(G_Pa=400.0 * (1 + 0.2 * k), k_min_per_s=0.5 + 0.1 * k, a=4.0, m=1.5 + 0.2 * k)
            for k in range(4)]
    jobs = [pred.model_inputs(v) for v in sets]
    assert stacking_enabled()
    stacked = evaluate_jobs(jobs, common_steps=True)
    set_stacking(False)
    try:
        plain = evaluate_jobs(jobs, common_steps=True)
    finally:
        set_stacking(True)
    for a, b in zip(stacked, plain):
        for ta, tb in zip(a, b):
            assert np.allclose(ta.shear_stress_Pa, tb.shear_stress_Pa, rtol=1e-10, atol=1e-6)


def test_replicates_at_one_rate_share_one_history(peek_card):
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=((25.0, 3), (125.0, 2)), travel_mm=1.0)
    pred = BasePredictor(peek_card, recs)
    assert len(pred.histories) == 2
    assert pred.history_of == [0, 0, 0, 1, 1]


def test_autocorrelation_time_of_ar1_noise():
    """tau = (1 + rho) / (1 - rho) for AR(1); 1 for white noise."""
    rng = np.random.default_rng(7)
    white = [integrated_autocorrelation_time(rng.normal(size=4000)) for _ in range(5)]
    assert all(0.8 < w < 1.6 for w in white)
    rho = 0.8
    taus = [integrated_autocorrelation_time(ar1(rng, 20000, rho, 1.0)) for _ in range(5)]
    assert abs(np.mean(taus) / ((1 + rho) / (1 - rho)) - 1) < 0.15


def test_free_names_accept_short_and_full_names(peek_card):
    specs = base_specs(peek_card.parameters)
    assert resolve_names("G,k_min,a,m", specs) == list(NAMES)
    assert resolve_names(["m", "G_Pa", "m"], specs) == ["m", "G_Pa"]
    with pytest.raises(UsageError, match="unknown parameter 'Gx'"):
        resolve_names("Gx,m", specs)


def test_parameter_spec_checks_its_bounds():
    with pytest.raises(UsageError, match="outside its bounds"):
        ParameterSpec("x", 5.0, 1.0, 2.0)
    with pytest.raises(UsageError, match="lower bound > 0"):
        ParameterSpec("x", 0.0, -1.0, 2.0, log=True)
    s = ParameterSpec("off", 0.0, -1.0, 1.0, log=False)
    assert s.from_x(s.to_x(0.3)) == pytest.approx(0.3)


# --------------------------------------------------------------------------- recovery

def test_noise_free_recovery_within_half_a_percent(peek_card):
    """Data from the full h(x) at twice the time resolution; fit with 96 adaptive segments."""
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=((5.0, 1), (25.0, 1), (40.0, 1), (60.0, 1), (125.0, 1)))
    specs = off_start_specs(truth, {"G_Pa": 1.6, "k_min_per_s": 0.5, "a": 2.5, "m": 0.8})
    res = fit(BasePredictor(peek_card, recs, segments=96, specs=specs), n_starts=8,
              profiles=False, leave_one_rate_out=False)
    assert res.converged
    err = rel_err(res, truth)
    assert max(abs(e) for e in err.values()) < 0.005, err
    assert res.rmse_kPa < 0.05


def test_lmpaek_noise_free_recovery(lmpaek_card):
    truth = lmpaek_card.parameters
    recs = synthetic_recordings(lmpaek_card, truth, plan=SMALL_PLAN, travel_mm=3.0)
    res = fit(BasePredictor(lmpaek_card, recs, segments=96), n_starts=0, profiles=False,
              leave_one_rate_out=False)
    err = rel_err(res, truth)
    assert max(abs(e) for e in err.values()) < 0.005, err


def test_noisy_data_truth_inside_the_95_intervals_and_within_5_percent(peek_card):
    """White + AR(1) noise (rho = 0.98 per sample): the intervals must account for it."""
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, white_kPa=0.5, ar_kPa=0.5, rho=0.98, seed=104)
    res = fit(BasePredictor(peek_card, recs), n_starts=6, leave_one_rate_out=False)
    assert res.converged
    for n in NAMES:
        lo, hi = res.ci95[n]
        assert lo <= getattr(truth, n) <= hi, (n, res.ci95[n])
        assert abs(res.values[n] / getattr(truth, n) - 1) < 0.05, (n, res.values[n])
        assert res.ci95_method[n] == "profile" and res.identifiable[n] and not res.at_bound[n]
    # the residuals are correlated: far fewer effective points than grid points
    assert res.n_eff < 0.3 * res.n_points
    # and the stated uncertainty is not absurdly wide either (noise is small)
    assert res.stderr["G_Pa"] / res.values["G_Pa"] < 0.03


@pytest.mark.slow
def test_interval_coverage_on_twenty_noisy_data_sets(peek_card):
    """Calibration: the 95 % intervals (Wald, same scale as the profiles) hold the truth in
    most of 20 independent noisy data sets (binomial: >= 16 of 20 unless coverage < ~88 %)."""
    truth = peek_card.parameters
    hits = dict.fromkeys(NAMES, 0)
    for k in range(20):
        recs = synthetic_recordings(peek_card, truth, white_kPa=0.5, ar_kPa=0.5, rho=0.98, seed=100 + k)
        res = fit(BasePredictor(peek_card, recs), n_starts=0, profiles=False, leave_one_rate_out=False)
        for n in NAMES:
            lo, hi = res.ci95[n]
            hits[n] += lo <= getattr(truth, n) <= hi
    assert all(h >= 16 for h in hits.values()), hits


def test_ignoring_autocorrelation_would_give_too_narrow_intervals(peek_card):
    """The reported standard errors exceed the i.i.d. ones by about sqrt(tau)."""
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=SMALL_PLAN, white_kPa=0.2, ar_kPa=0.5,
                                rho=0.98, seed=3, travel_mm=3.0)
    res = fit(BasePredictor(peek_card, recs), n_starts=0, profiles=False, leave_one_rate_out=False)
    J, r = res.jacobian, res.weighted_residuals
    s2 = float(r @ r) / (r.size - J.shape[1])
    naive = np.sqrt(np.diag(s2 * np.linalg.inv(J.T @ J)))
    se_x = np.sqrt(np.diag(res.covariance_x))
    assert np.all(se_x > 2.0 * naive)


def _level_problem(curves, deviations):
    """Curves f_c sharing one scale parameter (J = -f: d residual / d ln scale), residuals
    pure level deviations r_c = e_c f_c, weights 1."""
    from types import SimpleNamespace
    f = np.concatenate(curves)
    r = np.concatenate([e * c for e, c in zip(deviations, curves)])
    owner = np.concatenate([np.full(c.size, i) for i, c in enumerate(curves)])
    prob = SimpleNamespace(w=np.ones(f.size), measured=f + r, owner=owner, active=list(range(len(curves))),
                           n=f.size, p=1)
    return prob, -f[:, None], r


def test_level_term_by_hand():
    """Three curves f, 2f, f sharing one scale parameter: the fit follows the share
    h_c = ||f_c||^2 / sum ||f||^2 (1/6, 4/6, 1/6) of each curve's level, the residuals keep
    phi_c = (1 - h_c)^2, sigma^2 = sum e_c^2 / sum (1 - h_c)^2, and the covariance adds
    sigma^2 (1 - phi_c) ||f_c||^4 / (sum ||f||^2)^2 to the long-run-variance sandwich."""
    from plyfit.fit.uncertainty import covariance, effective_sample_size, level_terms
    base = np.linspace(1.0, 2.0, 60)
    curves, e = [base, 2.0 * base, base], [0.03, -0.015, 0.01]
    prob, J, r = _level_problem(curves, e)
    nf = [float(c @ c) for c in curves]
    tot = sum(nf)
    lev = level_terms(prob, J, r, np.linalg.inv(J.T @ J))
    h = [v / tot for v in nf]
    for i in range(3):
        assert lev["per_curve"][i]["level_leverage"] == pytest.approx(h[i], rel=1e-12)
        assert lev["per_curve"][i]["seen_fraction"] == pytest.approx((1 - h[i]) ** 2, rel=1e-12)
        assert lev["per_curve"][i]["level_deviation"] == pytest.approx(e[i], rel=1e-12)
    sigma2 = sum(x * x for x in e) / sum((1 - v) ** 2 for v in h)
    assert lev["level_variance"] == pytest.approx(sigma2, rel=1e-12)
    ess = effective_sample_size(prob, r)
    cov = covariance(prob, J, r, float(r @ r), ess)["cov_x"][0, 0]
    n = r.size
    lrv = sum(ess["per_curve"][i]["tau"] * float(r[prob.owner == i] @ r[prob.owner == i]) / curves[i].size
              * n / (n - 1) * nf[i] for i in range(3))
    extra = sigma2 * sum((1 - (1 - v) ** 2) * x * x for v, x in zip(h, nf))
    assert cov == pytest.approx((lrv + extra) / tot ** 2, rel=1e-10)


def test_level_term_needs_curves_that_show_their_level():
    """One curve alone (its level is the parameter) shows no specimen scatter: no level term,
    the textbook standard error of a mean stays; of four replicates each keeps (3/4)^2."""
    from plyfit.fit.uncertainty import level_terms
    base = np.linspace(1.0, 2.0, 60)
    prob, J, r = _level_problem([base], [0.05])
    lev = level_terms(prob, J, r, np.linalg.inv(J.T @ J))
    assert lev["level_variance"] == 0.0 and lev["per_curve"][0]["seen_fraction"] == pytest.approx(0.0, abs=1e-12)
    prob, J, r = _level_problem([base] * 4, [0.02, -0.02, 0.01, -0.01])
    lev = level_terms(prob, J, r, np.linalg.inv(J.T @ J))
    assert lev["per_curve"][0]["seen_fraction"] == pytest.approx(0.75 ** 2)
    assert lev["level_variance"] == pytest.approx((2 * 0.02 ** 2 + 2 * 0.01 ** 2) / (4 * 0.75 ** 2))


@pytest.mark.slow
def test_lone_fast_specimen_is_covered_on_independent_data():
    """A fixed subset of ``benchmarks/bench_fit.py --coverage-blind`` (design lone500, seeds
    0-7): series from the independent generator (no plyfit code; 2 % scatter of G and of the
    stress level per specimen) with 5, 25, 125 mm/min x 3 and ONE specimen at 500 mm/min. The
    fit follows the lone specimen's level (seen fraction < 0.2) and not the slow ones' (> 0.9);
    the pooled level scatter is the generator's 2 % within a factor 2; G's 95 % interval holds
    the truth in at least 6 of 8 series (the sandwich without the level term: 20/30 in the
    benchmark)."""
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root / "benchmarks"))
    try:
        import independent_data
        independent_data.generator()
    except Exception as exc:  # noqa: BLE001 - the generator is on another branch
        pytest.skip(f"independent generator not available: {exc}")
    import bench_fit
    import plyfit
    card = plyfit.load_card(root / "configs" / "c_peek.yaml")
    hits = 0
    for seed in range(8):
        rec = bench_fit.blind_fit(card, "lone500", seed)
        phi = dict(zip(rec["rates"], rec["phi"]))
        assert phi[500.0] < 0.2 and phi[5.0] > 0.9, rec["phi"]
        assert 0.01 < rec["sigma_level"] < 0.04
        j = rec["free"].index("G_Pa")
        hits += abs(rec["x_hat"][j] - rec["x_true"][j]) <= rec["q"] * rec["se_x_plyfit"][j]
    assert hits >= 6, hits


# --------------------------------------------------------------------------- multi-start

class SineToy(Predictor):
    """A toy predictor with many local minima: y = A sin(omega t) (fit omega, A)."""

    def __init__(self, omega0=0.8):
        super().__init__()
        t = np.linspace(0.0, 10.0, 400)
        self.recordings = [Recording(t, t, 2.0 * np.sin(3.0 * t), 6.0)]
        self.grids = [build_grid(r, 200) for r in self.recordings]
        self.specs = [ParameterSpec("omega", omega0, 0.3, 10.0, spread=4.0),
                      ParameterSpec("A", 1.0, 0.1, 10.0)]
        self.calls = 0

    def __call__(self, values):
        self.calls += 1
        if values["omega"] > 9.0:
            raise ComputationError("toy model fails here")   # the objective must not raise
        g = self.grids[0]
        return [g.average(values["A"] * np.sin(values["omega"] * g.sample_time_s))]


def test_multistart_finds_the_global_minimum_from_a_poor_start():
    single = fit(SineToy(), n_starts=0, profiles=False, leave_one_rate_out=False)
    assert abs(single.values["omega"] - 3.0) > 0.1        # the start really is poor
    multi = fit(SineToy(), n_starts=24, n_refine=4, seed=1, profiles=False, leave_one_rate_out=False)
    assert abs(multi.values["omega"] - 3.0) < 1e-4
    assert abs(multi.values["A"] - 2.0) < 1e-4
    assert multi.cost < 1e-8 < single.cost


def test_same_seed_same_result_and_model_failures_are_penalised():
    a = fit(SineToy(omega0=8.5), n_starts=16, seed=5, profiles=False, leave_one_rate_out=False)
    b = fit(SineToy(omega0=8.5), n_starts=16, seed=5, profiles=False, leave_one_rate_out=False)
    assert a.values == b.values and a.starts == b.starts
    assert a.converged
    # some screened points fell where the toy model fails: penalised, not raised
    from plyfit.fit.problem import PENALTY_KPA
    assert any(s["screen_cost"] >= 0.5 * PENALTY_KPA ** 2 for s in a.starts)


def test_poor_card_values_on_the_real_model(peek_card):
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=SMALL_PLAN, travel_mm=3.0)
    specs = off_start_specs(truth, {"G_Pa": 0.2, "k_min_per_s": 10.0, "a": 0.05, "m": 3.0})
    res = fit(BasePredictor(peek_card, recs, specs=specs), n_starts=12, profiles=False,
              leave_one_rate_out=False)
    assert max(abs(e) for e in rel_err(res, truth).values()) < 0.01


def test_profiles_as_jobs_of_their_own_give_the_fit_s_intervals(peek_card):
    """plyfit campaign profiles its joint fit one parameter per job: fit_to_optimum, then
    profile_parameter per name (in other processes: pickled; in any order), then finish_fit.
    The result must not depend on the order, the jobs must not touch the state they are given,
    and it must be fit()'s up to the profiles' own stopping rule (|z - q| <= 0.05 q, i.e. a few
    per cent of each half-width): profiled alone, a parameter's sides may get another stacked
    step count than beside the other parameters' sides."""
    import pickle
    from plyfit.fit.engine import finish_fit, finish_profiles, fit_to_optimum, profile_inputs, profile_parameter
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=((5.0, 1), (25.0, 1), (125.0, 1)),
                                travel_mm=1.5, white_kPa=0.2, ar_kPa=0.3, rho=0.95, seed=4)
    kw = dict(n_starts=0, leave_one_rate_out=False)
    whole = fit(BasePredictor(peek_card, recs, segments=8, grid_points=40), **kw)
    trip = lambda o: pickle.loads(pickle.dumps(o))   # noqa: E731 - what a process pool does

    def split(order):
        state = trip(fit_to_optimum(BasePredictor(peek_card, recs, segments=8, grid_points=40), **kw))
        counts = dict(state.run.stats)
        inputs = profile_inputs(state)
        parts = [trip(profile_parameter(inputs, n)) for n in order]
        assert state.run.stats == counts and parts[0]["evaluations"] > 0   # the jobs counted on copies
        prof, cost = finish_profiles(state, parts)
        return finish_fit(state, prof, seconds=cost["seconds"], evaluations=cost["evaluations"])

    a, b = split(list(NAMES)), split(list(NAMES)[::-1])
    assert a.ci95 == b.ci95 and a.n_evaluations == b.n_evaluations and a.warnings == b.warnings
    assert a.values == whole.values and a.stderr == whole.stderr and a.warnings == whole.warnings
    assert a.ci95_method == whole.ci95_method and set(a.ci95_method.values()) == {"profile"}
    assert a.parts["profiles"]["evaluations"] > 0
    for s in whole.specs:
        x = s.to_x(whole.values[s.name])
        for side, (u, v) in enumerate(zip(a.ci95[s.name], whole.ci95[s.name])):
            assert abs(s.to_x(u) - s.to_x(v)) <= 0.05 * abs(s.to_x(v) - x), (s.name, side, u, v)


# --------------------------------------------------------------------------- options and flags

def test_free_subset_keeps_the_others_fixed(peek_card):
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=SMALL_PLAN, travel_mm=3.0)
    specs = off_start_specs(truth, {"G_Pa": 1.5, "m": 0.7, "a": 1.3})
    res = fit(BasePredictor(peek_card, recs, specs=specs), free="G,m", n_starts=4, profiles=False,
              leave_one_rate_out=False)
    assert res.free == ["G_Pa", "m"]
    assert res.values["a"] == pytest.approx(truth.a * 1.3, rel=1e-12)          # kept, wrong on purpose
    assert res.values["k_min_per_s"] == pytest.approx(truth.k_min_per_s, rel=1e-12)
    assert res.stderr["a"] is None and res.ci95["a"] is None and res.ci95_method["a"] == "fixed"
    assert res.jacobian.shape[1] == 2
    # with a wrong a fixed, G and m absorb it: they no longer match the truth
    assert abs(res.values["m"] / truth.m - 1) > 0.005


def test_robust_fit_resists_load_cell_spikes(peek_card):
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=SMALL_PLAN, travel_mm=3.0, white_kPa=0.1, seed=2)
    rng = np.random.default_rng(9)
    for r in recs:
        idx = rng.choice(r.n_points, size=max(1, r.n_points // 25), replace=False)
        r.shear_stress_kPa[idx] += 40.0
    plain = fit(BasePredictor(peek_card, recs), n_starts=0, profiles=False, leave_one_rate_out=False)
    robust = fit(BasePredictor(peek_card, recs), n_starts=0, robust=True, profiles=False,
                 leave_one_rate_out=False)
    e_plain = max(abs(e) for e in rel_err(plain, truth).values())
    e_rob = max(abs(e) for e in rel_err(robust, truth).values())
    assert e_rob < 0.02 and e_rob < 0.5 * e_plain
    assert robust.settings["loss"] == "soft_l1"


def test_parameter_at_a_bound_is_flagged(peek_card):
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=SMALL_PLAN, travel_mm=3.0)
    specs = [ParameterSpec("G_Pa", truth.G_Pa * 1.5, truth.G_Pa * 1.4, truth.G_Pa * 3.0, unit="Pa")]
    specs += [s for s in base_specs(truth) if s.name != "G_Pa"]
    res = fit(BasePredictor(peek_card, recs, specs=specs), n_starts=0, profiles=False,
              leave_one_rate_out=False)
    assert res.at_bound["G_Pa"] and not res.at_bound["m"]
    assert res.values["G_Pa"] == pytest.approx(truth.G_Pa * 1.4, rel=1e-3)
    assert any("G_Pa" in w and "bound" in w for w in res.warnings)


def test_a_and_m_are_not_identifiable_from_one_rate(peek_card):
    """At a single rate only k_max(V) = k_min + a V^m is seen: m trades off with a exactly."""
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=((60.0, 2),), travel_mm=3.0, white_kPa=0.2, seed=4)
    res = fit(BasePredictor(peek_card, recs), n_starts=0, profiles=["m"], leave_one_rate_out=False)
    assert res.identifiable["m"] is False
    assert any("m is not identifiable" in w for w in res.warnings)


def test_leave_one_rate_out_exposes_a_rate_that_breaks_the_rate_law(peek_card):
    """Eq. (10) holds for 5..60 mm/min but the 125 mm/min data were made with a larger a."""
    truth = peek_card.parameters
    law = (lambda rate: truth.replace(a=truth.a * 2.0) if rate > 100 else truth)
    plan = ((5.0, 1), (25.0, 1), (40.0, 1), (60.0, 1), (125.0, 1))
    clean = synthetic_recordings(peek_card, truth, plan=plan, travel_mm=3.0)
    broken = synthetic_recordings(peek_card, truth, plan=plan, travel_mm=3.0, rate_law=law)
    r_clean = fit(BasePredictor(peek_card, clean), n_starts=0, profiles=False)
    r_broken = fit(BasePredictor(peek_card, broken), n_starts=0, profiles=False)
    held_clean = {row["rate_mm_min"]: row["rmse_kPa"] for row in r_clean.leave_one_rate_out}
    held_broken = {row["rate_mm_min"]: row["rmse_kPa"] for row in r_broken.leave_one_rate_out}
    assert sorted(held_clean) == [5.0, 25.0, 40.0, 60.0, 125.0]
    assert max(held_clean.values()) < 0.2                  # the law holds: every rate predicted
    assert held_broken[125.0] > 10 * max(held_clean.values())
    assert held_broken[125.0] > 2 * max(v for k, v in held_broken.items() if k < 100)


def test_paper_route_start_and_report(peek_card):
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=((5.0, 1), (25.0, 1), (60.0, 1), (125.0, 1)),
                                travel_mm=3.0)
    specs = off_start_specs(truth, {"G_Pa": 2.0, "k_min_per_s": 0.3, "a": 3.0, "m": 0.6})
    res = fit(BasePredictor(peek_card, recs, specs=specs), init="paper", n_starts=0, profiles=False,
              leave_one_rate_out=False)
    pi = res.paper_init
    assert pi is not None and len(pi["k_max_per_rate"]) == 3
    # the stepwise route lands near the truth (Table 1 was found this way) ...
    assert abs(pi["parameters"]["G_Pa"] / truth.G_Pa - 1) < 0.15
    # k_max per rate follows Eq. (10) of the truth
    for row in pi["k_max_per_rate"]:
        true_k = truth.k_min_per_s + truth.a * (row["rate_mm_min"] / 60.0) ** truth.m
        assert abs(row["k_max_per_s"] / true_k - 1) < 0.3, row
    # ... and the joint fit started there recovers it
    assert max(abs(e) for e in rel_err(res, truth).values()) < 0.01
    assert res.rmse_kPa <= pi["rmse_kPa"]


def test_scatter_weights_need_replicates(peek_card):
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=SMALL_PLAN, travel_mm=1.0)
    with pytest.raises(UsageError, match="replicates"):
        fit(BasePredictor(peek_card, recs), weights="scatter", n_starts=0)


def test_effect_predictor_adds_a_parameter(peek_card):
    """The hook diagnose uses: an output offset fitted next to the base parameters."""
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=SMALL_PLAN, travel_mm=3.0)
    for r in recs:
        r.shear_stress_kPa += 1.5
    base = BasePredictor(peek_card, recs)
    off = base.with_effect([ParameterSpec("offset_kPa", 0.0, -5.0, 5.0, log=False)],
                           output=lambda pred, v, job: {i: p + v["offset_kPa"] for i, p in pred.items()})
    res = fit(off, n_starts=0, profiles=["offset_kPa"], leave_one_rate_out=False)
    assert res.values["offset_kPa"] == pytest.approx(1.5, abs=0.02)
    lo, hi = res.ci95["offset_kPa"]
    assert lo < 1.5 < hi
    assert max(abs(e) for e in rel_err(res, truth).values()) < 0.01


def test_a_measured_ramp_in_d_t_is_used_as_the_sliding_history(peek_card):
    """An actuator that reaches 60 mm/min only after 0.5 s: the fit must follow the measured
    d(t) (plyfit.io.recording.sliding_history_of), not assume a constant rate."""
    from dataclasses import replace as dc_replace

    from plyfit.physics.model import SlidingHistory, integrate
    truth = peek_card.parameters
    v = 1.0
    hist = SlidingHistory.from_velocity([0.0, 0.5, 3.0], [0.0, v, v])
    traj = integrate(peek_card.material, truth, peek_card.interlayer_full, [hist],
                     dc_replace(peek_card.options, resolution=2.0))[0]
    t = np.arange(0.0, 3.0 + 1e-9, 0.01)
    ramp = Recording(t, hist.displacement_at(t), traj.sample(t) * 1e-3, 60.0, source="ramp.csv")
    others = synthetic_recordings(peek_card, truth, plan=((5.0, 1), (25.0, 1), (125.0, 1)), travel_mm=2.5)
    pred = BasePredictor(peek_card, [ramp, *others], segments=96)
    assert pred.histories[pred.history_of[0]].kind == "displacement"   # the measured d(t)
    res = fit(pred, n_starts=0, profiles=False, leave_one_rate_out=False)
    assert max(abs(e) for e in rel_err(res, truth).values()) < 0.01
    assert res.recordings[0]["rmse_kPa"] < 0.1
    # assuming a constant 60 mm/min from t = 0 instead would misfit the start-up badly
    const = Recording(t, 1.0 * t, ramp.shear_stress_kPa, 60.0)
    pred_c = BasePredictor(peek_card, [const, *others], segments=96)
    assert pred_c.histories[pred_c.history_of[0]].kind == "velocity"
    bad = pred_c(res.values)[0] - pred_c.grids[0].measured_kPa
    assert np.sqrt(np.mean(bad ** 2)) > 10 * res.recordings[0]["rmse_kPa"]


# --------------------------------------------------------------------------- progress

def test_progress_reports_true_counts_and_an_eta(peek_card):
    """Each stage says what it does with its real count (24 screened starts are 24, not
    "2/2"); lockstep stages carry an ETA in their label while they run."""
    from plyfit.fit.engine import STAGE_A_NFEV
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=((5.0, 1), (25.0, 1), (125.0, 1)),
                                travel_mm=1.5, white_kPa=0.3, seed=1)
    log = []
    fit(BasePredictor(peek_card, recs), n_starts=6, profiles=["G", "m"],
        progress=lambda label, done, total: log.append((label, done, total)))
    stages = {}
    for label, done, total in log:
        assert 0 <= done <= total
        stages.setdefault(label.split(",")[0], []).append((done, total))
    assert stages["screening 6 starts"] == [(0, 6), (6, 6)]
    assert stages["refining 3 candidates (rounds)"][-1] == (STAGE_A_NFEV + 1, STAGE_A_NFEV + 1)
    assert stages["profiles"][0] == (0, 2) and stages["profiles"][-1] == (2, 2)
    assert stages["leave-one-rate-out"][0] == (0, 3) and stages["leave-one-rate-out"][-1] == (3, 3)
    for name, calls in stages.items():      # "done" is said once per stage, at its end
        assert sum(d == t for d, t in calls) == 1, (name, calls)
    assert any(label.startswith("leave-one-rate-out, at most ") and label.endswith(" s left")
               for label, _, _ in log)


def test_stage_eta_is_measured_time_per_round_times_rounds_left(monkeypatch):
    import plyfit.fit.engine as engine
    clock = [100.0]
    monkeypatch.setattr(engine.time, "perf_counter", lambda: clock[0])
    log = []
    stage = engine._Stage(lambda *a: log.append(a), "profiles", 4)
    clock[0] += 4.0                          # 2 rounds in 4 s, at most 10: 8 more rounds
    stage.update(2, 10, 1)
    assert log[-1] == ("profiles, at most 16 s left", 1, 4)
    clock[0] += 146.0                        # 150 s for 5 rounds: 5 more take 150 s
    stage.update(5, 10, 3)
    assert log[-1] == ("profiles, at most 2 min left", 3, 4)
    stage.update(10, 10, 4)                  # no rounds left: no ETA, not yet "done"
    assert log[-1] == ("profiles", 3, 4)
    stage.finish()
    assert log[-1] == ("profiles", 4, 4)


# --------------------------------------------------------------------------- identifiability

def test_one_rate_says_before_fitting_that_a_and_m_cannot_be_separated(peek_card):
    """One rate (25 mm/min): the warning comes before the first model evaluation, suggests
    --free G,k_min, and a and m are flagged whatever their intervals; G and k_min are not."""
    truth = peek_card.parameters
    recs = synthetic_recordings(peek_card, truth, plan=((25.0, 2),), travel_mm=2.0, white_kPa=0.2, seed=5)
    pred = BasePredictor(peek_card, recs)
    seen = []
    res = fit(pred, n_starts=0, profiles=False, leave_one_rate_out=False,
              warn=lambda msg: seen.append((msg, pred.stats["evaluations"])))
    first, evaluations_then = seen[0]
    assert evaluations_then == 0 and "one sliding rate (25 mm/min)" in first and "--free G,k_min" in first
    assert res.warnings[0] == first and [m for m, _ in seen] == res.warnings
    assert not res.identifiable["a"] and not res.identifiable["m"]
    assert res.identifiable["G_Pa"] and res.identifiable["k_min_per_s"]
    assert abs(res.values["G_Pa"] / truth.G_Pa - 1) < 0.02
    # with m fixed, a is k_max - k_min at this rate: determined, no warning about the rates
    res_a = fit(pred, free="G,k_min,a", n_starts=0, profiles=False, leave_one_rate_out=False)
    assert res_a.identifiable["a"] and not any("one sliding rate" in w for w in res_a.warnings)


def test_two_rates_warn_that_m_comes_from_a_ratio(peek_card):
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=((5.0, 1), (125.0, 1)), travel_mm=1.0)
    res = fit(BasePredictor(peek_card, recs), n_starts=0, uncertainty=False, profiles=False,
              leave_one_rate_out=False)
    assert "two sliding rates (5 and 125 mm/min): m follows only from the ratio" in res.warnings[0]


class ConstantToy(Predictor):
    """y = A on 100 points with white noise (sd 7, mean exactly 0): A_hat = 1, se(A) ~ 0.7."""

    def __init__(self):
        super().__init__()
        t = np.linspace(0.0, 10.0, 100)
        e = np.random.default_rng(0).normal(size=t.size)
        e = (e - e.mean()) / e.std() * 7.0
        self.recordings = [Recording(t, t, 1.0 + e, 6.0)]
        self.grids = [build_grid(r, 100) for r in self.recordings]
        self.specs = [ParameterSpec("A", 1.0, 1e-6, 100.0)]

    def __call__(self, values):
        return [np.full(self.grids[0].n_points, values["A"])]


def test_an_interval_over_two_decades_is_not_identifiable():
    """The profile of A reaches the lower bound 1e-6 with q/2 < |z| < q: open but not flat, so
    the profile rule alone would call A identifiable; its interval spans 6 decades."""
    from plyfit.fit.identifiability import wide_interval
    res = fit(ConstantToy(), n_starts=0, leave_one_rate_out=False)
    lo, hi = res.ci95["A"]
    assert res.ci95_open["A"] == (True, False) and lo == pytest.approx(1e-6) and 1.5 < hi < 4
    assert res.identifiable["A"] is False
    assert any("A is not identifiable" in w and "spans 6.4 decades" in w for w in res.warnings), res.warnings
    assert wide_interval(0.0046, 62.0, True) and wide_interval(1.712, 28.4, True) is None
    assert wide_interval(-5.0, 5.0, False) is None

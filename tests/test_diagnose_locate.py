"""Locate: phases of analytic curves, and the significance of the rate x phase map on constructed
residuals (noise and specimen scatter only -> nothing significant; a systematic cell -> that cell)."""
import numpy as np
import pytest

from plyfit.diagnose.locate import Locator, bootstrap_interlayer, features_of, phases_of
from plyfit.fit.grid import build_grid
from plyfit.physics.interlayer import Interlayer
from plyfit.io.recording import Recording

D = np.linspace(0.0, 5.0, 2001)   # fine, so that the 5-bin median barely blunts the tip


def peaked(d, tau_p=100.0, d_p=0.5, tau_inf=50.0, length=0.5):
    return np.where(d <= d_p, tau_p * d / d_p, tau_inf + (tau_p - tau_inf) * np.exp(-(d - d_p) / length))


def test_phases_of_a_peaked_curve_by_hand():
    ph = phases_of(D, peaked(D))
    step = 2 * (D[1] - D[0])    # a bound is the last bin inside the phase
    # start-up ends at 65 % of the peak on the linear rise: d = 0.65 * 0.5
    assert ph.bounds_mm["start-up"][1] == pytest.approx(0.325, abs=step)
    assert ph.d_p_mm == pytest.approx(0.5, abs=step)
    # peak ends after a quarter of the drop: 0.5 + 0.5 ln(50/37.5); decay after three quarters
    assert ph.bounds_mm["peak"][1] == pytest.approx(0.5 + 0.5 * np.log(50 / 37.5), abs=step)
    assert ph.bounds_mm["decay"][1] == pytest.approx(0.5 + 0.5 * np.log(50 / 12.5), abs=step)
    assert ph.bounds_mm["late"][0] == pytest.approx(4.25, abs=step)
    assert ph.pronounced_peak
    # the phases tile the curve without overlap
    total = sum(m.astype(int) for m in ph.masks.values())
    assert np.all(total == 1)


def test_a_curve_without_peak_has_no_decay_and_a_long_steady_phase():
    y = 14.0 * (1 - np.exp(-D / 0.1))
    ph = phases_of(D, y)
    assert not ph.pronounced_peak
    assert not ph.masks["decay"].any()
    assert ph.masks["steady"].sum() > 0.5 * D.size


def test_features_by_hand():
    f = features_of(D, peaked(D))
    assert f["startup_slope_kPa_per_mm"] == pytest.approx(200.0, rel=0.02)
    assert f["tau_p_kPa"] == pytest.approx(100.0, rel=0.015)
    # decay length to 63.2 % of the drop: one exponential length
    assert f["decay_length_mm"] == pytest.approx(0.5, abs=0.01)
    assert f["late_slope_kPa_per_mm"] == pytest.approx(0.0, abs=0.1)


def _series(rng, shift_late=0.0, specimen_sd=0.03, rates=(5.0, 25.0, 125.0), n_rep=3):
    recs, models = [], []
    for rate in rates:
        level = 20.0 + rate / 2
        for k in range(n_rep):
            d = np.linspace(0.0, 5.0, 400)
            model = peaked(d, tau_p=1.6 * level, tau_inf=level)
            spec = 1.0 + specimen_sd * rng.standard_normal()        # a specimen 3 % off overall
            noise = rng.normal(0, 0.1, d.size)
            meas = model * spec + noise + np.where(d >= 4.25, shift_late, 0.0)
            recs.append(Recording(d / (rate / 60), d, meas, rate, source=f"V{rate:g}_{k}"))
            models.append(model)
    grids = [build_grid(r, 160) for r in recs]
    pred = [g.average(np.interp(r.displacement_mm, r.displacement_mm, m)) for g, r, m in zip(grids, recs, models)]
    return recs, grids, pred


@pytest.mark.parametrize("seed", range(5))
def test_specimen_scatter_and_noise_alone_are_not_significant(seed):
    rng = np.random.default_rng(seed)
    recs, grids, pred = _series(rng)
    mp = Locator(recs, grids).map(pred)
    assert not mp.significant
    assert 0.005 < np.median(list(mp.cv.values())) < 0.1     # the 3 % scatter is seen, roughly


def test_a_systematic_late_misfit_is_located():
    rng = np.random.default_rng(7)
    recs, grids, pred = _series(rng, shift_late=6.0)
    mp = Locator(recs, grids).map(pred)
    sig = {(c.rate_mm_min, c.phase) for c in mp.significant}
    assert sig, "a 6 kPa shift of every late phase must be significant"
    assert all(ph == "late" for _, ph in sig)
    assert all(c.mean_residual_kPa > 0 for c in mp.significant)


def test_significance_threshold_is_bonferroni_over_cells():
    rng = np.random.default_rng(1)
    recs, grids, pred = _series(rng)
    mp = Locator(recs, grids).map(pred)
    from scipy.stats import norm
    n_tests = len(mp.cells) + len(mp.info["rows"])        # cells and phase rows
    assert mp.z_critical == pytest.approx(norm.ppf(1 - 0.05 / (2 * n_tests)))


def test_a_consistent_small_misfit_of_one_phase_is_seen_in_its_row():
    rng = np.random.default_rng(5)
    # (-1.9 kPa, was -1.6: the specimen-scatter prior of locate.PRIOR_DOF widens the yardstick a
    # little; the first assertion checks that still no single cell stands out)
    recs, grids, pred = _series(rng, shift_late=-1.9, rates=(5.0, 25.0, 60.0, 125.0, 200.0))
    loc = Locator(recs, grids)
    mp0 = loc.map(pred)
    late = [mp0.cell(r, "late") for r in mp0.rates_mm_min]
    assert max(abs(c.z) for c in late) < mp0.z_critical      # no single late cell stands out
    # with the model's own error independent between rates the row adds the evidence up
    corr = {ph: {"rates": [round(r, 9) for r in mp0.rates_mm_min], "matrix": np.eye(5).tolist()}
            for ph in ("start-up", "peak", "decay", "steady", "late")}
    mp = loc.map(pred, cv=mp0.cv, realisation={"var": {}, "corr": corr})
    row = next(r for r in mp.info["rows"] if r["phase"] == "late")
    assert row["significant"] and row["z"] < 0
    assert {c.phase for c in mp.significant} == {"late"}
    # fully correlated (the conservative default) it does not
    assert not next(r for r in mp0.info["rows"] if r["phase"] == "late")["significant"]


def test_a_larger_realisation_variance_lowers_z():
    rng = np.random.default_rng(3)
    recs, grids, pred = _series(rng, shift_late=6.0)
    loc = Locator(recs, grids)
    mp = loc.map(pred)
    big = {(round(r, 9), "late"): 1e4 for r in mp.rates_mm_min}
    mp2 = loc.map(pred, cv=mp.cv, realisation=big)
    for r in mp.rates_mm_min:
        assert abs(mp2.cell(r, "late").z) < abs(mp.cell(r, "late").z)
        assert not mp2.cell(r, "late").significant


def test_block_bootstrap_keeps_the_points_of_h():
    rng = np.random.default_rng(0)
    h = np.abs(np.sin(np.linspace(0, 20, 1000))) + 0.05
    il = Interlayer.uniform(h)
    b = bootstrap_interlayer(il, rng)
    assert b.n_segments == il.n_segments
    assert set(np.round(b.h_um, 9)) <= set(np.round(il.h_um, 9))
    assert not np.array_equal(b.h_um, il.h_um)


def test_one_odd_specimen_at_a_single_rate_is_not_a_model_misfit():
    rng = np.random.default_rng(11)
    recs, grids, pred = _series(rng, rates=(5.0, 25.0, 125.0))
    # one more rate with a single specimen whose late phase is far off
    d = np.linspace(0.0, 5.0, 400)
    model = peaked(d, tau_p=1.6 * 40, tau_inf=40)
    meas = model + np.where(d >= 4.25, 8.0, 0.0) + rng.normal(0, 0.1, d.size)
    recs.append(Recording(d / (40 / 60), d, meas, 40.0, source="V40_1"))
    g = build_grid(recs[-1], 160)
    grids.append(g)
    pred.append(g.average(model))
    mp = Locator(recs, grids).map(pred)
    cell = mp.cell(40.0, "late")
    assert abs(cell.z) > mp.z_critical          # far off on its own ...
    assert not cell.significant                  # ... but one specimen is no evidence

"""The adequacy tests on constructed residuals: coloured noise alone is not structure; an
oscillation after the peak (zero mean in every cell, invisible to the map) is found with its
period, size and rates; a small misfit consistent over many cells is seen by the omnibus test
before any single cell is significant."""
import numpy as np
import pytest

from plyfit.diagnose import adequacy
from plyfit.diagnose.locate import Locator
from plyfit.fit.grid import build_grid
from plyfit.io.recording import Recording


def peaked(d, tau_p, tau_inf, d_p=0.5, length=0.5):
    return np.where(d <= d_p, tau_p * d / d_p, tau_inf + (tau_p - tau_inf) * np.exp(-(d - d_p) / length))


def ar1(rng, n, rho, sd):
    x = np.zeros(n)
    e = rng.normal(0, sd * np.sqrt(1 - rho * rho), n)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def _series(rng, *, osc_kPa=0.0, period_mm=0.5, shift=0.0, shift_from_mm=3.5, rates=(5.0, 25.0, 60.0, 125.0),
            n_rep=2):
    recs, models = [], []
    for rate in rates:
        level = 12.0 + rate / 3
        for k in range(n_rep):
            d = np.linspace(0.0, 5.0, 1000)
            model = peaked(d, 1.5 * level, level)
            meas = (model * (1 + 0.01 * rng.standard_normal()) + ar1(rng, d.size, 0.97, 0.08)
                    + rng.normal(0, 0.05, d.size))
            meas = meas + osc_kPa * np.sin(2 * np.pi * d / period_mm + 1.0) * (d > 1.5)
            meas = meas + shift * (d > shift_from_mm)
            recs.append(Recording(d / (rate / 60), d, meas, rate, source=f"V{rate:g}_{k}"))
            models.append(model)
    grids = [build_grid(r, 160) for r in recs]
    pred = [g.average(np.interp(r.displacement_mm, r.displacement_mm, m)) for g, r, m in zip(grids, recs, models)]
    return Locator(recs, grids), pred


@pytest.mark.parametrize("seed", range(4))
def test_coloured_noise_alone_is_not_structure(seed):
    loc, pred = _series(np.random.default_rng(seed))
    res = adequacy.spectral_test(loc, pred)
    assert res["tested"] and not res["significant"]
    assert not adequacy.omnibus_test(loc.map(pred))["significant"]


def test_an_oscillation_after_the_peak_is_found_with_its_period():
    loc, pred = _series(np.random.default_rng(11), osc_kPa=1.5, period_mm=0.5)
    mp = loc.map(pred)
    assert not mp.significant                      # the map averages it away
    res = adequacy.spectral_test(loc, pred)
    assert res["significant"]
    assert res["period_mm"] == pytest.approx(0.5, rel=0.1)
    assert 0.7 < res["amplitude_kPa"] < 1.8
    assert len(res["rates_mm_min"]) >= 3
    assert 1.0 < res["starts_at_mm"] < 2.5
    desc = adequacy.describe(adequacy.assess(loc, pred, mp), mp)
    assert desc["kind"] == "periodic" and desc["period_mm"] == pytest.approx(0.5, rel=0.1)


def test_a_small_misfit_spread_over_phases_is_seen_by_the_omnibus_test():
    # +1 kPa from 1 mm on (decay, steady and late) at every rate: no cell and no phase row is
    # significant on its own, the sum of z^2 over all cells is
    loc, pred = _series(np.random.default_rng(5), shift=1.0, shift_from_mm=1.0,
                        rates=(5.0, 25.0, 40.0, 60.0, 125.0), n_rep=3)
    mp = loc.map(pred)
    assert not mp.significant and not any(r["significant"] for r in mp.info["rows"])
    om = adequacy.omnibus_test(mp)
    assert om["significant"] and om["p_value"] < adequacy.ALPHA_OMNIBUS
    assert {c["phase"] for c in om["cells"]} <= {"decay", "steady", "late"}
    assert all(c["mean_residual_kPa"] > 0 for c in om["cells"])


def test_satterthwaite_moments_by_hand():
    # independent cells: chi^2 on their number
    assert adequacy.effective_chi2(np.eye(6), 6) == pytest.approx((1.0, 6.0))
    assert adequacy.effective_chi2(None, 6) == (1.0, 6.0)
    # three blocks of two perfectly correlated cells: sum z^2 = 2 chi^2_3
    R = np.kron(np.eye(3), np.ones((2, 2)))
    assert adequacy.effective_chi2(R, 6) == pytest.approx((2.0, 3.0))


def test_the_omnibus_p_value_is_calibrated_on_correlated_cells():
    """z ~ N(0, R) with a strongly correlated R (one common pattern plus independent parts, as
    the model's own h(x) error makes them): counted as independent cells the omnibus rejects
    far more often than its level; with the Satterthwaite correction about at its level."""
    from scipy import stats
    rng = np.random.default_rng(0)
    n = 23
    u = rng.normal(size=(n, 3))
    C = u @ u.T + 0.5 * np.eye(n)
    d = np.sqrt(np.diag(C))
    R = C / np.outer(d, d)
    c, nu = adequacy.effective_chi2(R, n)
    assert nu < 8
    z = rng.multivariate_normal(np.zeros(n), R, size=4000)
    q = np.sum(z * z, axis=1)
    naive = np.mean(stats.chi2.sf(q, n) < 0.05)
    corrected = np.mean(stats.chi2.sf(q / c, nu) < 0.05)
    assert naive > 0.15
    assert 0.02 < corrected < 0.08

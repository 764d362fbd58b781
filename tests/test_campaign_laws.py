"""Temperature laws: the Arrhenius form, the weighted regressions and the choice of kinds."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from plyfit.campaign.laws import (Point, gls_stacked, log_se, pressure_trend, reference_temperature,
                                  regression, select_laws)
from plyfit.physics.laws import TemperatureLaw, arrhenius_factor

R = 8.314
NAMES = ["G_Pa", "k_min_per_s", "a", "m"]


def test_arrhenius_law_rate_convention():
    law = TemperatureLaw("arrhenius", 2.0, 385.0, 80e3)
    assert law.at(385.0) == 2.0
    # hand calculation: 2 exp(-(80e3/8.314)(1/673.15 - 1/658.15))
    assert law.at(400.0) == pytest.approx(2.0 * math.exp(-80e3 / 8.314 * (1 / 673.15 - 1 / 658.15)), rel=1e-14)
    assert law.at(400.0) > 2.0 > law.at(370.0)          # E > 0 rises with temperature
    assert arrhenius_factor(370, 385, 0.0) == 1.0
    assert TemperatureLaw("constant", 3.0, 385.0).at(250.0) == 3.0
    with pytest.raises(ValueError):
        TemperatureLaw("linear", 1.0, 385.0)


def test_reference_temperature_is_at_mean_inverse_temperature():
    assert reference_temperature([370, 385, 400]) == 385.0      # 384.83 C, rounded
    assert reference_temperature([300, 400]) == round(1 / (0.5 / 573.15 + 0.5 / 673.15) - 273.15)


def test_log_se_from_intervals():
    q = 2.0
    assert log_se(10.0, (5.0, 20.0), (False, False), q) == pytest.approx(math.log(2) / q)
    # a side cut at a bound: the other side's half-width
    assert log_se(10.0, (0.1, 20.0), (True, False), q) == pytest.approx(math.log(2) / q)
    assert log_se(10.0, (0.1, 1000.0), (True, True), q) == math.inf
    assert log_se(10.0, (5.0, 20.0), (False, False), q, identifiable=False) == math.inf
    assert log_se(10.0, None, None, q, stderr=1.0) == pytest.approx(0.1)


def test_regression_recovers_an_exact_line_and_a_constant():
    law = TemperatureLaw("arrhenius", 0.75, 385.0, 80e3)
    pts = [Point(t, law.at(t), 0.05) for t in (370, 385, 400)]
    ev = regression(pts, 385.0)
    assert ev["activation_energy_J_mol"] == pytest.approx(80e3, rel=1e-9)
    assert ev["arrhenius_value"] == pytest.approx(0.75, rel=1e-9)
    assert ev["chi2_arrhenius"] == pytest.approx(0.0, abs=1e-18)
    # slope z by hand: beta / se, se = 1/sqrt(sum w (x - xbar)^2), equal weights 1/0.05^2
    x = np.array([1 / (t + 273.15) - 1 / 658.15 for t in (370, 385, 400)])
    se = 1 / math.sqrt(np.sum((x - x.mean()) ** 2) / 0.05 ** 2)
    assert ev["slope_z"] == pytest.approx((-80e3 / R) / se, rel=1e-9)
    flat = regression([Point(t, 500.0, 0.05) for t in (370, 385, 400)], 385.0)
    assert flat["slope_z"] == pytest.approx(0.0, abs=1e-9) and flat["constant_value"] == pytest.approx(500.0)


def test_gls_with_independent_parameters_is_the_weighted_regression():
    rng = np.random.default_rng(3)
    temps = (360.0, 375.0, 390.0, 405.0)
    se = np.array([0.03, 0.08, 0.12, 0.05])
    thetas = [np.log([500, 0.7, 4.0, 2.0]) + rng.normal(0, se) for _ in temps]
    W = np.kron(np.eye(len(temps)), np.diag(1 / se ** 2))   # independent conditions
    xs = [1 / (t + 273.15) - 1 / 658.15 for t in temps]
    g = gls_stacked(np.concatenate(thetas), W, xs, 4, slopes=[1, 2])
    for j in (1, 2):
        pts = [Point(t, math.exp(th[j]), se[j]) for t, th in zip(temps, thetas)]
        ev = regression(pts, 385.0)
        assert -R * g["beta"][j] == pytest.approx(ev["activation_energy_J_mol"], rel=1e-9)
    for j in (0, 3):   # no slope: the weighted mean
        assert g["beta"][j] == 0.0
        assert math.exp(g["alpha"][j]) == pytest.approx(
            regression([Point(t, math.exp(th[j]), se[j]) for t, th in zip(temps, thetas)], 385.0)["constant_value"])


def _fake_results(truth: dict, temps, se, corr_am: float, rng):
    """Per-condition 'fits' whose ln p scatter with the covariance they report."""
    cov = np.diag(np.asarray(se) ** 2)
    cov[2, 3] = cov[3, 2] = corr_am * se[2] * se[3]
    L = np.linalg.cholesky(cov)
    out = []
    q = 1.96
    for t in temps:
        x = np.log([truth[n].at(t) for n in NAMES]) + L @ rng.standard_normal(4)
        v = dict(zip(NAMES, np.exp(x)))
        out.append(SimpleNamespace(
            values=v, free=list(NAMES), settings={"t_quantile": q}, covariance_x=cov,
            ci95={n: (v[n] * math.exp(-q * s), v[n] * math.exp(q * s)) for n, s in zip(NAMES, se)},
            ci95_open={n: (False, False) for n in NAMES}, stderr={n: None for n in NAMES},
            identifiable={n: True for n in NAMES}))
    return out


def test_select_laws_right_kinds_with_correlated_a_and_m():
    """k_min and a Arrhenius, G and m constant; a and m strongly correlated within a condition
    (Eq. 10): the kinds come out right in nearly every draw, and given kinds are kept."""
    truth = {"G_Pa": TemperatureLaw("constant", 500, 385, 0), "k_min_per_s": TemperatureLaw("arrhenius", 0.75, 385, 80e3),
             "a": TemperatureLaw("arrhenius", 4.6, 385, 50e3), "m": TemperatureLaw("constant", 1.95, 385, 0)}
    temps = (370.0, 385.0, 400.0)
    se = [0.01, 0.05, 0.08, 0.04]
    rng = np.random.default_rng(11)
    right = 0
    for _ in range(40):
        res = _fake_results(truth, temps, se, 0.9, rng)
        laws, ev = select_laws(res, temps, NAMES, {}, 385.0)
        right += all(laws[n].kind == truth[n].kind for n in NAMES)
    assert right >= 34, right    # the 5 % test on two constant parameters: ~10 % false alarms at most
    laws, ev = select_laws(res, temps, NAMES, {"G_Pa": "arrhenius", "a": "constant"}, 385.0)
    assert laws["G_Pa"].kind == "arrhenius" and laws["a"].kind == "constant"
    assert ev["G_Pa"]["chosen_by"] == "campaign file" and ev["k_min_per_s"]["chosen_by"] == "evidence"
    assert "univariate" in ev["m"] and "slope_z" in ev["k_min_per_s"]


def test_uninformative_condition_carries_no_weight():
    truth = {n: TemperatureLaw("constant", v, 385, 0) for n, v in zip(NAMES, (500, 0.75, 4.6, 1.95))}
    temps = (370.0, 385.0, 400.0)
    res = _fake_results(truth, temps, [0.01, 0.05, 0.08, 0.04], 0.0, np.random.default_rng(2))
    res[2].values["k_min_per_s"] *= 100.0              # wild, but flagged as unidentifiable
    res[2].identifiable["k_min_per_s"] = False
    laws, _ = select_laws(res, temps, NAMES, {}, 385.0)
    assert laws["k_min_per_s"].kind == "constant"
    assert laws["k_min_per_s"].value == pytest.approx(0.75, rel=0.2)


def test_pressure_trend_detects_a_real_slope_only():
    pts = [Point(385, 500 * math.exp(0.01 * p), 0.01) for p in (10, 15, 20, 25)]
    tr = pressure_trend([10, 15, 20, 25], pts)
    assert tr["slope_per_kPa"] == pytest.approx(0.01, rel=1e-9) and tr["significant"]
    flat = pressure_trend([10, 20], [Point(385, 500, 0.05), Point(385, 505, 0.05)])
    assert not flat["significant"] and flat["p_value"] > 0.5


def _exact_results(temps, slopes, se, corr_kmin_a: float):
    """Per-condition 'fits' lying exactly on ln p = ln p_ref + beta x (no scatter: Birge ratio 0,
    so the slopes' covariance is the stated one), each with the same covariance Sigma: se of
    ln(G, k_min, a, m) and a correlation between ln k_min and ln a only (no a-m correlation,
    so the pivot velocity is 1 mm/s and a is tested as itself)."""
    cov = np.diag(np.asarray(se) ** 2)
    cov[1, 2] = cov[2, 1] = corr_kmin_a * se[1] * se[2]
    ref = np.log([500.0, 0.75, 4.6, 1.95])
    out = []
    q = 1.96
    for t in temps:
        x = 1 / (t + 273.15) - 1 / (385.0 + 273.15)
        v = dict(zip(NAMES, np.exp(ref + np.asarray(slopes) * x)))
        out.append(SimpleNamespace(
            values=v, free=list(NAMES), settings={"t_quantile": q}, covariance_x=cov,
            ci95={n: (v[n] * math.exp(-q * s), v[n] * math.exp(q * s)) for n, s in zip(NAMES, se)},
            ci95_open={n: (False, False) for n in NAMES}, stderr={n: None for n in NAMES},
            identifiable={n: True for n in NAMES}))
    return out, cov


def _hand_slope_tests(temps, slopes, cov):
    """z of each slope and the joint chi2 of (k_min, a), by hand: every condition with the same
    Sigma and every parameter with a slope, GLS is ordinary least squares per parameter and
    cov(beta) = Sigma / S_xx, S_xx = sum (x_c - mean x)^2."""
    x = np.array([1 / (t + 273.15) - 1 / (385.0 + 273.15) for t in temps])
    cb = cov / np.sum((x - x.mean()) ** 2)
    z = np.asarray(slopes) / np.sqrt(np.diag(cb))
    b = np.asarray(slopes)[[1, 2]]
    chi2 = float(b @ np.linalg.solve(cb[np.ix_([1, 2], [1, 2])], b))
    return z, chi2


def test_collinear_slopes_jointly_significant_are_both_kept():
    """k_min and a: slopes with |z| < 1.96 each but strongly anti-correlated (rho -0.95, as
    through Eq. 10), so jointly far beyond chi2(2) 5 %: both stay Arrhenius under the joint
    rule; backward elimination alone makes one of them constant. An uncorrelated slope (G)
    with |z| < 1.96 is still made constant, and m without a slope stays constant."""
    temps = (370.0, 385.0, 400.0)
    se = [0.02, 0.30, 0.30, 0.04]
    # beta = -E/R; E chosen so that |z| is ~1.2 for k_min and a and ~1.0 for G (hand check below)
    x = np.array([1 / (t + 273.15) - 1 / 658.15 for t in temps])
    sxx = np.sum((x - x.mean()) ** 2)
    slopes = [-1.0 * se[0] / math.sqrt(sxx), -1.2 * se[1] / math.sqrt(sxx), -1.2 * se[2] / math.sqrt(sxx), 0.0]
    res, cov = _exact_results(temps, slopes, se, -0.95)
    z, chi2 = _hand_slope_tests(temps, slopes, cov)
    assert np.all(np.abs(z) < 1.96) and chi2 > 5.99, (z, chi2)       # the premise, by hand
    laws, ev = select_laws(res, temps, NAMES, {}, 385.0)              # the default rule
    assert [laws[n].kind for n in NAMES] == ["constant", "arrhenius", "arrhenius", "constant"], ev
    assert ev["a"]["held_with"]["parameter"] == "k_min_per_s" or ev["k_min_per_s"]["held_with"]["parameter"] == "a"
    for n, j in (("k_min_per_s", 1), ("a", 2)):   # exact data: the GLS start is the truth
        assert laws[n].activation_energy_J_mol == pytest.approx(-R * slopes[j], rel=1e-6)
    off, _ = select_laws(res, temps, NAMES, {}, 385.0, joint_rule=False)
    assert sorted(off[n].kind for n in ("k_min_per_s", "a")) == ["arrhenius", "constant"]
    assert off["G_Pa"].kind == "constant"


def test_collinear_pair_not_jointly_significant_is_made_constant():
    """The same correlation, but slopes along the poorly determined direction (opposite
    signs with rho -0.95): jointly insignificant, so both constant. Without correlation and
    at |z| ~1.8 each, jointly significant: both held (the two terms of one rate law, Eq. 10,
    are tested as a pair whatever their correlation); with the joint rule off, both constant."""
    temps = (370.0, 385.0, 400.0)
    se = [0.02, 0.30, 0.30, 0.04]
    x = np.array([1 / (t + 273.15) - 1 / 658.15 for t in temps])
    sxx = np.sum((x - x.mean()) ** 2)
    slopes = [0.0, -1.2 * se[1] / math.sqrt(sxx), 1.2 * se[2] / math.sqrt(sxx), 0.0]
    res, cov = _exact_results(temps, slopes, se, -0.95)
    z, chi2 = _hand_slope_tests(temps, slopes, cov)
    assert np.all(np.abs(z) < 1.96) and chi2 < 5.99, (z, chi2)
    laws, ev = select_laws(res, temps, NAMES, {}, 385.0)
    assert all(laws[n].kind == "constant" for n in NAMES), ev
    slopes = [0.0, -1.8 * se[1] / math.sqrt(sxx), -1.8 * se[2] / math.sqrt(sxx), 0.0]
    res, cov = _exact_results(temps, slopes, se, 0.0)
    z, chi2 = _hand_slope_tests(temps, slopes, cov)
    assert np.all(np.abs(z) < 1.96) and chi2 > 5.99, (z, chi2)   # jointly significant, uncorrelated
    laws, ev = select_laws(res, temps, NAMES, {}, 385.0)
    assert [laws[n].kind for n in NAMES] == ["constant", "arrhenius", "arrhenius", "constant"], ev
    off, _ = select_laws(res, temps, NAMES, {}, 385.0, joint_rule=False)
    assert all(off[n].kind == "constant" for n in NAMES)


def _pair_case(z_kmin: float, z_a: float, rho: float):
    """Exact 'fits' at 370/385/400 C whose k_min and a slopes are z_kmin and z_a of their own
    standard errors (beta_j = z_j se_j / sqrt(S_xx)), correlated rho; G and m without slopes.
    Returns temps, slopes, results and the hand-computed slope z's and joint chi2."""
    temps = (370.0, 385.0, 400.0)
    se = [0.02, 0.30, 0.30, 0.04]
    x = np.array([1 / (t + 273.15) - 1 / 658.15 for t in temps])
    sxx = np.sum((x - x.mean()) ** 2)
    slopes = [0.0, z_kmin * se[1] / math.sqrt(sxx), z_a * se[2] / math.sqrt(sxx), 0.0]
    res, cov = _exact_results(temps, slopes, se, rho)
    z, chi2 = _hand_slope_tests(temps, slopes, cov)
    return temps, slopes, res, z, chi2


def test_slope_hardly_moving_a_significant_partner_is_made_constant():
    """k_min significant alone (|z| ~3), a at |z| ~0.5 with rho -0.9: the pair is jointly
    significant through k_min, but making a constant moves k_min's slope by |rho z_a| ~0.45 of
    its standard errors (< 1): a is made constant, k_min stays Arrhenius with its slope."""
    temps, slopes, res, z, chi2 = _pair_case(-3.0, -0.5, -0.9)
    assert abs(z[1]) > 1.96 > abs(z[2]) and 0.9 * abs(z[2]) < 1.0 and chi2 > 5.99, (z, chi2)
    laws, ev = select_laws(res, temps, NAMES, {}, 385.0)
    assert [laws[n].kind for n in NAMES] == ["constant", "arrhenius", "constant", "constant"], ev
    assert "held_with" not in ev["a"]


def _per_condition_gls(thetas, weights, xs, slopes):
    """Reference: theta_c = alpha + beta x_c by GLS with the normal equations summed condition by
    condition (what independent conditions mean), Birge-inflated standard errors."""
    p, S = thetas[0].size, list(slopes)
    k = p + len(S)
    N, b, n_obs, blocks = np.zeros((k, k)), np.zeros(k), 0, []
    for th, W, x in zip(thetas, weights, xs):
        A = np.zeros((p, k))
        A[:, :p] = np.eye(p)
        for m, j in enumerate(S):
            A[j, p + m] = x
        N += A.T @ W @ A
        b += A.T @ W @ th
        n_obs += p
        blocks.append((th, W, A))
    cov = np.linalg.inv(N)
    u = cov @ b
    chi2 = sum(float((th - A @ u) @ W @ (th - A @ u)) for th, W, A in blocks)
    dof = n_obs - k
    infl = max(1.0, math.sqrt(chi2 / dof))
    beta, beta_se = np.zeros(p), np.full(p, np.nan)
    beta[S] = u[p:]
    beta_se[S] = np.sqrt(np.diag(cov)[p:]) * infl
    return {"alpha": u[:p], "alpha_se": np.sqrt(np.diag(cov)[:p]) * infl, "beta": beta, "beta_se": beta_se,
            "chi2": chi2, "dof": dof}


def test_stacked_gls_with_independent_conditions_is_the_per_condition_gls():
    """gls_stacked on a block-diagonal weight matrix (independent conditions) gives the
    per-condition GLS written out by hand (normal equations summed over conditions): slopes,
    their standard errors and chi2."""
    rng = np.random.default_rng(5)
    temps = (360.0, 380.0, 400.0, 420.0)
    xs = [1 / (t + 273.15) - 1 / 658.15 for t in temps]
    thetas, Ws = [], []
    for _ in temps:
        A = rng.normal(size=(4, 4))
        Ws.append(A @ A.T + 4 * np.eye(4))
        thetas.append(np.log([500, 0.7, 4.0, 2.0]) + rng.normal(0, 0.1, 4))
    W = np.zeros((16, 16))
    for c, Wc in enumerate(Ws):
        W[4 * c:4 * c + 4, 4 * c:4 * c + 4] = Wc
    g1 = _per_condition_gls(thetas, Ws, xs, slopes=[0, 2])
    g2 = gls_stacked(np.concatenate(thetas), W, xs, 4, [0, 2])
    for k in ("alpha", "beta", "beta_se", "alpha_se"):
        assert np.allclose(np.nan_to_num(g1[k]), np.nan_to_num(g2[k]), rtol=1e-10, atol=1e-14), k
    assert g1["chi2"] == pytest.approx(g2["chi2"], rel=1e-10) and g1["dof"] == g2["dof"]


def test_collinear_slope_is_held_beside_a_partner_significant_alone():
    """k_min not significant alone (|z| ~1.2), a significant alone (|z| ~2.6), slopes
    correlated rho -0.95: making k_min constant would hand its share to a (its slope would
    move by rho z_kmin of its standard errors), so both stay Arrhenius with the true
    activation energies (exact data); G without a slope is made constant."""
    temps, slopes, res, z, chi2 = _pair_case(-1.2, -2.6, -0.95)
    assert abs(z[1]) < 1.96 < abs(z[2]) and chi2 > 5.99, (z, chi2)       # the premise, by hand
    laws, ev = select_laws(res, temps, NAMES, {}, 385.0)
    assert [laws[n].kind for n in NAMES] == ["constant", "arrhenius", "arrhenius", "constant"], ev
    assert ev["k_min_per_s"]["held_with"]["parameter"] == "a"
    for n, j in (("k_min_per_s", 1), ("a", 2)):
        assert laws[n].activation_energy_J_mol == pytest.approx(-R * slopes[j], rel=1e-6)


def _with_bootstrap(results, shifts):
    """Give each 'fit' interlayer-bootstrap refits: refit k of condition c at ln p + shifts[c][k]."""
    for r, sh in zip(results, shifts):
        r.bootstrap = {"refits": [{"used": True, "values": {n: r.values[n] * math.exp(d) for n, d in zip(NAMES, row)}}
                                  for row in sh]}
    return results


def _slopes(results, temps, st_kwargs):
    from plyfit.campaign.laws import _weights, stacked_covariance
    xs = [1 / (t + 273.15) - 1 / 658.15 for t in temps]
    st = stacked_covariance(results, NAMES, xs=xs if st_kwargs.get("xs", True) else None,
                            total=st_kwargs.get("total", True))
    return st, gls_stacked(st["theta"], _weights(st["sigma"], st["informative"]), xs, 4, [0, 1, 2, 3])


def test_interlayer_shift_common_to_all_conditions_cancels_in_the_slopes():
    """Refit k moving every condition's ln p by the same amount (the card's h(x) wrong in one
    way at every temperature) widens the values at T_ref but not the slopes: their standard
    errors equal those without any interlayer part (the shift lies along the intercepts). The
    same deviations taken as independent per condition (no temperatures for the share: the
    fully independent model) widen the slopes."""
    temps = (370.0, 385.0, 400.0)
    se = [0.02, 0.30, 0.30, 0.04]
    rng = np.random.default_rng(3)
    common = rng.normal(0.0, 0.1, (8, 4))
    base = _exact_results(temps, [0.0, -2000.0, -1000.0, 0.0], se, 0.0)[0]
    st0, g0 = _slopes(base, temps, {"total": False})
    res = _with_bootstrap(_exact_results(temps, [0.0, -2000.0, -1000.0, 0.0], se, 0.0)[0], [common] * 3)
    st, g = _slopes(res, temps, {})
    assert st["between_conditions"]["tau2"] == 0.0            # exact lines: no excess scatter
    assert np.allclose(g["beta_se"], g0["beta_se"], rtol=1e-8)
    assert np.all(g["alpha_se"] > g0["alpha_se"] * 1.05)
    st_i, g_i = _slopes(res, temps, {"xs": False})
    assert st_i["between_conditions"]["tau2"] == 1.0
    assert np.all(g_i["beta_se"] > g0["beta_se"] * 1.05)


def test_independent_share_follows_the_scatter_between_conditions():
    """Paule-Mandel: conditions off their lines by more than the statistical part allows, with
    interlayer deviations that would cover it only as each condition's own, give 0 < tau2 < 1
    with chi2(tau2) = dof of the all-Arrhenius GLS; on their lines, tau2 = 0; two temperatures
    (no degree of freedom), tau2 = 1."""
    from plyfit.campaign.laws import _weights, pivot_stacked, with_share
    temps = (360.0, 375.0, 390.0, 405.0)
    se = [0.02, 0.30, 0.30, 0.04]
    rng = np.random.default_rng(11)
    res = _exact_results(temps, [0.0, -2000.0, -1000.0, 0.0], se, 0.0)[0]
    kick = [0.06, -0.08, 0.07, -0.05]                          # 3 se of G off its line, alternating
    for r, k in zip(res, kick):
        r.values["G_Pa"] *= math.exp(k)
        r.ci95["G_Pa"] = tuple(v * math.exp(k) for v in r.ci95["G_Pa"])
    common = rng.normal(0.0, 0.2, (8, 4))                      # the same deviations at every condition
    st, _ = _slopes(_with_bootstrap(res, [common] * 4), temps, {})
    share = st["between_conditions"]
    assert 0.0 < share["tau2"] < 1.0, share
    xs = [1 / (t + 273.15) - 1 / 658.15 for t in temps]
    s = with_share(st, share)
    th, sig, _ = pivot_stacked(s, NAMES)
    g = gls_stacked(th, _weights(sig, st["informative"]), xs, 4, [0, 1, 2, 3])
    assert g["chi2"] == pytest.approx(g["dof"], rel=1e-4)
    on_line = _with_bootstrap(_exact_results(temps, [0.0, -2000.0, -1000.0, 0.0], se, 0.0)[0], [common] * 4)
    assert _slopes(on_line, temps, {})[0]["between_conditions"]["tau2"] == 0.0
    two = _with_bootstrap(_exact_results(temps[:2], [0.0, -2000.0, -1000.0, 0.0], se, 0.0)[0], [common] * 2)
    assert _slopes(two, temps[:2], {})[0]["between_conditions"]["tau2"] == 1.0


def test_rule_quantiles_by_hand():
    """The 5 % points of the kind rules: Student-t with 2 dof in closed form,
    q = (2p - 1) sqrt(2 / (4 p (1 - p))) at p = 0.975, and F(2, 2) with cdf x / (1 + x), so
    2 F_0.95(2, 2) = 2 * 19; 4 dof from the t table (2.7764) and F(2, 4) = 2 (0.05^(-1/2) - 1)
    = 6.9443 (F(2, n) survival (1 + 2x/n)^(-n/2)); Sigma taken as known: 1.96 and
    chi2_2 = -2 ln 0.05."""
    from plyfit.campaign.laws import rule_quantiles
    p = 0.975
    q2, f2 = rule_quantiles("birge", 2)
    assert q2 == pytest.approx((2 * p - 1) * math.sqrt(2 / (4 * p * (1 - p))), rel=1e-9)
    assert f2 == pytest.approx(2 * 19.0, rel=1e-9)
    q4, f4 = rule_quantiles("birge_full", 4)
    assert q4 == pytest.approx(2.7764, abs=1e-4)
    assert f4 == pytest.approx(2 * 2 * (0.05 ** -0.5 - 1), rel=1e-9)
    for rule, dof in (("inflate", 4), ("birge", None), ("birge", 0)):
        z, c2 = rule_quantiles(rule, dof)
        assert z == pytest.approx(1.959964, abs=1e-6) and c2 == pytest.approx(-2 * math.log(0.05), rel=1e-9)


def _drawn_results(truth, temps, se_true, se_reported, rng):
    """'Fits' scattered with standard errors se_true about the truth, reporting se_reported
    (their covariance known only up to a scale when the two differ), uncorrelated."""
    out = []
    q = 1.96
    for t in temps:
        x = np.log([truth[n].at(t) for n in NAMES]) + np.asarray(se_true) * rng.standard_normal(4)
        v = dict(zip(NAMES, np.exp(x)))
        out.append(SimpleNamespace(
            values=v, free=list(NAMES), settings={"t_quantile": q}, covariance_x=np.diag(np.square(se_reported)),
            ci95={n: (v[n] * math.exp(-q * s), v[n] * math.exp(q * s)) for n, s in zip(NAMES, se_reported)},
            ci95_open={n: (False, False) for n in NAMES}, stderr={n: None for n in NAMES},
            identifiable={n: True for n in NAMES}))
    return out


TRUTH_KMIN_A = {"G_Pa": TemperatureLaw("constant", 500, 385, 0), "m": TemperatureLaw("constant", 1.95, 385, 0),
                "k_min_per_s": TemperatureLaw("arrhenius", 0.75, 385, 80e3),
                "a": TemperatureLaw("arrhenius", 4.6, 385, 50e3)}


def test_birge_rules_are_scale_invariant_and_inflate_is_not():
    """The same per-condition values with their covariance multiplied by 4 (intervals twice as
    wide): the Birge-scaled rules choose the same kinds with the same slope t (Sigma known up to
    a scale), the current rule does not in every draw (it makes slopes constant that it kept)."""
    temps = (360.0, 375.0, 390.0, 405.0)
    se = [0.02, 0.15, 0.2, 0.04]
    rng = np.random.default_rng(7)
    changed = 0
    for _ in range(12):
        state = rng.bit_generator.state
        narrow = _drawn_results(TRUTH_KMIN_A, temps, se, se, rng)
        rng.bit_generator.state = state
        wide = _drawn_results(TRUTH_KMIN_A, temps, se, 2 * np.asarray(se), rng)
        assert all(w.values == n.values for w, n in zip(wide, narrow))
        for rule in ("birge", "birge_full"):
            l1, e1 = select_laws(narrow, temps, NAMES, {}, 385.0, rule=rule)
            l2, e2 = select_laws(wide, temps, NAMES, {}, 385.0, rule=rule)
            assert [l1[n].kind for n in NAMES] == [l2[n].kind for n in NAMES], rule
            for n in NAMES:
                assert e1[n]["slope_z"] == pytest.approx(e2[n]["slope_z"], rel=1e-8), (rule, n)
        k1 = [v.kind for v in select_laws(narrow, temps, NAMES, {}, 385.0, rule="inflate")[0].values()]
        k2 = [v.kind for v in select_laws(wide, temps, NAMES, {}, 385.0, rule="inflate")[0].values()]
        changed += k1 != k2
    assert changed >= 1


def test_birge_rule_has_its_size_whatever_the_scale():
    """One free slope (a; the others given constant) truly zero, the conditions scattering 0.3
    of their reported standard errors: the Birge-scaled t test on 12 - 5 = 7 dof makes a
    Arrhenius in 5 % of the draws (exact: Sigma known up to a scale); the current rule, judging
    the too-wide Sigma against 1.96, almost never; the scaled slope judged against 1.96 instead
    of t_7 would be P(|t_7| > 1.96) = 9 %."""
    from scipy import stats
    temps = (370.0, 385.0, 400.0)
    se = np.array([0.02, 0.15, 0.2, 0.04])
    truth = dict(TRUTH_KMIN_A, k_min_per_s=TemperatureLaw("constant", 0.75, 385, 0),
                 a=TemperatureLaw("constant", 4.6, 385, 0))
    forced = {"G_Pa": "constant", "k_min_per_s": "constant", "m": "constant"}
    rng = np.random.default_rng(2024)
    n, hits = 600, {"birge": 0, "inflate": 0}
    for _ in range(n):
        res = _drawn_results(truth, temps, 0.3 * se, se, rng)
        for rule in hits:
            laws, ev = select_laws(res, temps, NAMES, forced, 385.0, rule=rule)
            hits[rule] += laws["a"].kind == "arrhenius"
            assert ev["a"]["step"] == 0 and ev["a"].get("scale_dof") == (7 if rule == "birge" else None)
    assert 2 * stats.t.sf(1.96, 7) > 0.085
    assert 0.03 < hits["birge"] / n < 0.07, hits
    assert hits["inflate"] / n < 0.01, hits

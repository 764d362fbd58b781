"""Which law each parameter follows over temperature, from the per-condition fits.

Each condition's fit (``plyfit fit``'s engine) gives theta_c = ln(G, k_min, a, m) at T_c with
its covariance Sigma_c (the Jacobian-sandwich covariance of the fit, in log scale; where it
is not available, the variances from the 95 % intervals, s = (ln hi - ln lo) / (2 q), and
nothing from an unidentifiable or wholly open interval). With ``x_c = 1/T_c - 1/T_ref`` the
laws of :mod:`plyfit.physics.laws` make one linear model for all parameters at once::

    theta_c = alpha + beta * x_c,   beta_j = -E_j / R for Arrhenius parameters, 0 for constant ones

fitted by generalised least squares (weights Sigma_c^-1: the within-condition correlations,
e.g. a with m through Eq. 10, are used, so a constant m sharpens the slope of a).

Sigma is the conditions' *total* covariance when their fits ran an interlayer bootstrap
(``plyfit campaign`` does, :data:`plyfit.campaign.run.INTERLAYER_BOOTSTRAP` realisations,
the same realisations k at every temperature): the statistical part plus the covariance of
the refits over other h(x) realisations (:func:`stacked_covariance`). G, above all, absorbs
h(x) (the start-up slope is G V <1/h>). How that part is shared between temperatures decides
the power of the slopes, and the data decide it (a random-effects model)::

    Sigma = blockdiag(Sigma_stat,c) + (1 - tau2) S_joint + tau2 blockdiag(S_c)

* ``S_joint`` = D^T D / K with D the stacked deviations of realisation k at every
  condition: the card's h(x) is wrong in the same way at every temperature (one material,
  one card), so this part is common to all conditions and cancels in the slopes;
* ``blockdiag(S_c)``, the same deviations taken as independent between conditions: each
  temperature's specimens had their own h(x), so a part of the h(x) error can be each
  specimen set's own. Both have the same diagonal blocks S_c (each condition's interlayer
  variance, that of its ``ci95_total``); they differ in the correlation between conditions;
* ``tau2`` in [0, 1], the share of the h(x) error that is each condition's own, is
  estimated from the scatter of the conditions about the largest model (every parameter Arrhenius) by the Paule-Mandel
  rule (chi2(tau2) = dof: the estimator of between-study variance in meta-analysis): 0 when
  the conditions scatter no more than their statistical and common parts say, 1 (the fully
  independent model) when they scatter as much as that or more, and 1 without degrees of
  freedom to judge it (two temperatures). Scatter beyond tau2 = 1 inflates the slopes'
  standard errors by the Birge ratio.

Measured on 22 campaigns of the independent generator (benchmarks/bench_campaign.py, the
per-condition fits replayed) and the shipped sample campaign: the conditions scatter *less*
than their statistical parts alone say (chi2 0.0-0.9 on 1-4 dof, Birge ratios 0.03-0.9),
tau2 = 0 in every one, and the all-Arrhenius slopes' 95 % intervals held the true activation
energy (0 for a constant parameter) 92 times out of 92 (conservative intervals). The fully
independent model (what ``plyfit campaign`` used before) widened G's slope interval 3-5x
(+-64 against +-13 to +-21 kJ/mol), and G's fall of -40 kJ/mol was never seen.
Their effect on the joint fit's unknowns is :func:`propagated_interlayer_covariance`.

a and m trade off through Eq. (10), k_max = k_min + a V^m: within one condition only the
rate-law term near the middle of the tested rates is well determined, so the slopes of ln a
and m are nearly collinear and a test could credit either with the temperature dependence.
The tests are therefore made on a_p = a V_p^m, the term at the *pivot velocity* V_p where
ln a_p is uncorrelated with m (ln V_p = -sum_c cov_c(ln a, ln m) / sum_c m_c var_c(ln m),
covariances mapped by the delta method); with m constant, a_p and a have the same
activation energy, so the kind found for a_p is the kind of a.

**Criterion** (decided here): backward elimination at the 5 % level with a joint rule for
the two terms of one rate law. Start with every parameter Arrhenius (kinds given in the
campaign file stay as given); repeatedly make constant the parameter whose slope has the
smallest |z| = |beta_j| / se(beta_j) among those with |z| <= 1.96 that are not *held*; stop
when every remaining slope is significant at the 5 % level or held. Joint rule: k_min and a
(:data:`JOINT_PAIRS`) are the two terms of k_max = k_min + a V^m, Eq. (10), so their slopes
trade off (GLS correlations -0.7 to -0.96 on the benchmark's campaigns) and the data often
say that one of them depends on temperature but not which. A slope j of the pair with
|z_j| <= 1.96 is *held* while the pair is jointly significant (Wald chi2 of the two slopes
above 5.99, its 5 % point with 2 dof) and either

* the partner is not significant alone either (the pair carries the temperature dependence
  together), or
* the partner is, but making j constant would move the partner's slope by more than
  :data:`SHIFT_LIMIT` (1) of its standard errors (the move is |rho z_j| se: the partner
  would take j's share with an interval narrowed by sqrt(1 - rho^2), which then misses the
  truth -- on the shipped sample, k_min at z = 1.94 beside a, rho -0.9, made constant, left a
  at E = 101 +- 14 kJ/mol against its true 50).

A partner significant alone and hardly moved (|rho z_j| <= 1) does not hold j: a constant a
beside an Arrhenius k_min stays constant. A slope of the pair that is not held is made
constant only after the slopes outside the pair (their removal sharpens the pair's joint
test). Before this rule the pair was held only at |rho| >= 0.8 and with both slopes below
1.96: on the 23 replayed benchmark campaigns (benchmarks/bench_campaign.py) that chose all
four kinds right in 11, this rule in 16, with no constant parameter made Arrhenius in either
(0 of 47) and the GLS intervals of the chosen Arrhenius slopes holding the truth 36 times of
38 (28 of 33 before). On 42 fresh campaigns (README) all four kinds were right in 29; a
constant a was held beside an Arrhenius k_min in 6 of 11 (its interval holding 0). se(beta) is
inflated by the Birge ratio sqrt(chi2 / dof) when that exceeds 1 (scatter beyond the
per-condition covariances -- specimen variation, model error -- must not count as
evidence). ``evidence`` reports for each parameter its slope z and p-value in the last
model that had it free, the step at which it was made constant, the partner that held it
(``held_with``: partner, slope correlation, joint chi2 and p-value, the partner's move in
se), the Birge ratio, ``between_conditions`` (tau2 and its chi2), ``arrhenius_alternative``
(E and its 95 % interval in the all-Arrhenius GLS, whatever kind was chosen), and the
one-parameter weighted regression (:func:`regression`) with Delta AIC for reference.
The GLS line is only the start of the joint fit (:mod:`plyfit.campaign.joint`), whose
intervals are the ones to trust.

**Other rules measured, not used** (:data:`KIND_RULES`; ``select_laws(rule=...)``, for the
benchmark). ``birge`` scales Sigma by the Birge ratio of the GLS in use in *both* directions and
judges slopes against Student-t on its dof (the pair against 2 F(2, dof)); ``birge_full`` takes
the scale and dof of the all-Arrhenius GLS; ``inflate_t`` is this rule with Student-t when it
inflates. Under "Sigma known up to a scale" one such t test has exact size whatever the scale
(tests/test_campaign_laws.py), but on these campaigns (370/385/400 C; k_min or a often
uninformative at 400 C) the all-Arrhenius GLS has 1-4 dof (median 2: t_0.975 = 4.30), and on
exact GLS draws from the 54 kept campaigns' Sigma (benchmarks/bench_kind_rule.py, 2160 draws
a cell) ``birge`` gained little where Sigma is twice too wide (c = 0.5: k_min 79 -> 85 %,
a 94 -> 93 %, all four kinds right 68 -> 61 %) and lost its size to the elimination (the
weakest slope's residual enters the scale: G and m 6 %, k_min and a 13 % when all constant,
at every c); ``birge_full`` kept G and m at 5 % but lost power (c = 0.5: a 82 %, G 86 %).
Replayed on the 54 kept campaigns, ``birge`` chose all four kinds right in 24 against 37, and
made a constant m Arrhenius in 11 of 54 (0 with this rule): the slopes' errors there are not a
common scale, they carry a bias of the same size as their scatter (all-Arrhenius GLS,
(beta_hat - beta_true)/se: m -0.67 +- 0.54, k_min -0.50 +- 0.54, G +0.29 +- 0.42), which
Sigma's width covers and a Birge-narrowed Sigma declares significant. This rule is not honest
where Sigma is too narrow (c = 1.5: G and m Arrhenius in 9-10 %, k_min and a in 22 %, all
constant); ``inflate_t`` halves that (5.5-6.5 %, 14-15 %), is the same where the scatter is
smaller than Sigma says, and costs power at c = 1 (G_falls' G 99 -> 85 %, k_min 68 -> 61 %).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import stats as _stats

from ..physics.laws import TemperatureLaw, inverse_temperature
from ..physics.viscosity import KELVIN, R_GAS

Z_CRITICAL = float(_stats.norm.ppf(0.975))   # 1.96: two-sided 5 % slope test
CHI2_2DOF_5PCT = float(_stats.chi2.ppf(0.95, 2))   # 5.99: joint test of two slopes
# The pairs the joint rule applies to: k_min and a, which trade off through Eq. (10) whatever
# the test plan. Not any correlated pair: G's slope can be as correlated with k_min's on a
# plan with few rates, and then the pair is jointly significant through k_min alone and would
# keep a constant G Arrhenius (seen on tests/test_campaign.py's tiny campaign).
JOINT_PAIRS = frozenset({frozenset(("k_min_per_s", "a"))})
SHIFT_LIMIT = 1.0  # a partner significant alone holds j when j's removal moves it by more (its se)
_CRITERION_INFLATE = ("backward elimination at the 5 % level: all parameters Arrhenius (given kinds fixed), "
             "then the parameter with the smallest |slope z| of ln p against 1/T is made constant while "
             "|z| <= 1.96, except that a slope of k_min or a is held while the pair is jointly significant "
             "(Wald chi2, 2 dof, 5 %) and the other is not significant alone or would move by more than one "
             "standard error (|rho z|) without it; the pair's slopes not held are removed after the others; "
             "generalised least squares with the conditions' covariances "
             "(statistical + interlayer bootstrap, a share tau2 of it each condition's own and the rest "
             "common to all conditions, tau2 by Paule-Mandel), se inflated by the Birge ratio when > 1")


# The kind rules (how the slopes' standard errors are scaled and what they are judged against;
# module docstring, "Other rules measured"). ``inflate`` is plyfit campaign's; the others were
# measured against it (benchmarks/bench_kind_rule.py) and are kept for that comparison.
KIND_RULES = ("inflate", "inflate_t", "birge", "birge_full")
KIND_RULE = "inflate"
_SCALED = ("; the slopes' standard errors scaled by the Birge ratio of {which} in both directions and judged "
           "against Student-t on its degrees of freedom (the pair's Wald chi2 against 2 F(2, dof)); "
           "1.96 and 5.99 with the covariances as given when there is no degree of freedom")
CRITERIA = {"inflate": _CRITERION_INFLATE,
            "inflate_t": _CRITERION_INFLATE.replace(
                "se inflated by the Birge ratio when > 1",
                "se inflated by the Birge ratio when > 1 and then judged against Student-t on the GLS dof "
                "(2 F(2, dof) for the pair)"),
            "birge": _CRITERION_INFLATE.split("; generalised least squares")[0] + _SCALED.format(
                which="the GLS in use"),
            "birge_full": _CRITERION_INFLATE.split("; generalised least squares")[0] + _SCALED.format(
                which="the all-Arrhenius GLS")}
CRITERION = CRITERIA[KIND_RULE]


@dataclass(frozen=True)
class Point:
    """One condition's estimate of a parameter: value and standard error of its log."""

    temperature_C: float
    value: float
    se_log: float            # inf: no information (unidentifiable / open interval)


def log_se(value: float, ci95, ci95_open, q: float, stderr: float | None = None,
           identifiable: bool = True) -> float:
    """Standard error of ln p from a fit's 95 % interval (see module docstring)."""
    if not identifiable or value is None or not value > 0:
        return math.inf
    if ci95 is not None and q > 0:
        lo, hi = ci95
        op = tuple(ci95_open or (False, False))
        half = []
        if lo is not None and lo > 0 and not op[0]:
            half.append(math.log(value) - math.log(lo))
        if hi is not None and hi > 0 and not op[1]:
            half.append(math.log(hi) - math.log(value))
        half = [h for h in half if h > 0]
        if half:
            return float(np.mean(half)) / q
        return math.inf
    if stderr is not None and stderr > 0:
        return float(stderr) / value
    return math.inf


def points_of(results: Sequence, temperatures_C: Sequence[float], name: str) -> list[Point]:
    """Points of parameter ``name`` from per-condition :class:`~plyfit.fit.FitResult` objects."""
    out = []
    for res, t in zip(results, temperatures_C):
        q = float(res.settings.get("t_quantile", Z_CRITICAL))
        se = log_se(res.values[name], res.ci95.get(name), res.ci95_open.get(name), q,
                    res.stderr.get(name), res.identifiable.get(name, True)) if name in res.free else math.inf
        out.append(Point(float(t), float(res.values[name]), se))
    return out


def inverse_offsets(temperatures_C: Sequence[float], reference_temperature_C: float) -> list[float]:
    """x_c = 1/T_c - 1/T_ref [1/K], the abscissa of every law line."""
    x0 = inverse_temperature(reference_temperature_C)
    return [inverse_temperature(t) - x0 for t in temperatures_C]


def reference_temperature(temperatures_C: Sequence[float]) -> float:
    """The temperature at the mean of 1/T, rounded to 1 C (value and E nearly uncorrelated there)."""
    inv = float(np.mean([inverse_temperature(t) for t in temperatures_C]))
    return float(round(1.0 / inv - KELVIN))


def regression(points: Sequence[Point], reference_temperature_C: float) -> dict:
    """Weighted least squares of ln p on 1/T - 1/T_ref: both laws and the slope test."""
    use = [p for p in points if math.isfinite(p.se_log) and p.se_log > 0 and p.value > 0]
    n = len(use)
    out = {"n_conditions": len(points), "n_used": n, "criterion": CRITERION}
    if n < 2 or len({round(p.temperature_C, 6) for p in use}) < 2:
        out.update(constant_value=_wmean_value(use, points), slope_z=None, p_value=None,
                   note="fewer than two temperatures with an informative interval: constant")
        return out
    x = np.array(inverse_offsets([p.temperature_C for p in use], reference_temperature_C))
    y = np.log([p.value for p in use])
    w = 1.0 / np.array([p.se_log for p in use]) ** 2
    c0 = float(np.sum(w * y) / np.sum(w))
    chi2_c = float(np.sum(w * (y - c0) ** 2))
    xb = float(np.sum(w * x) / np.sum(w))
    sxx = float(np.sum(w * (x - xb) ** 2))
    beta = float(np.sum(w * (x - xb) * (y - c0)) / sxx)
    c1 = c0 - beta * xb                      # intercept at x = 0 (T = T_ref)
    chi2_a = float(np.sum(w * (y - c1 - beta * x) ** 2))
    se_beta = 1.0 / math.sqrt(sxx)
    birge = math.sqrt(chi2_a / (n - 2)) if n > 2 else None
    infl = max(1.0, birge) if birge is not None else 1.0
    z = beta / (se_beta * infl)
    se_c1 = math.sqrt(1.0 / float(np.sum(w)) + xb ** 2 / sxx) * infl
    out.update({
        "constant_value": math.exp(c0),
        "arrhenius_value": math.exp(c1),
        "arrhenius_value_se_log": se_c1,
        "activation_energy_J_mol": -R_GAS * beta,
        "activation_energy_se_J_mol": R_GAS * se_beta * infl,
        "slope_z": z,
        "p_value": float(2.0 * _stats.norm.sf(abs(z))),
        "chi2_constant": chi2_c,
        "chi2_arrhenius": chi2_a,
        "birge_ratio": birge,
        "delta_aic": chi2_c - chi2_a - 2.0,
    })
    return out


def _wmean_value(use, points) -> float:
    src = use or [p for p in points if p.value > 0]
    if not src:
        return float("nan")
    w = np.array([1.0 / p.se_log ** 2 if math.isfinite(p.se_log) and p.se_log > 0 else 1.0 for p in src])
    return float(math.exp(np.sum(w * np.log([p.value for p in src])) / np.sum(w)))


def choose_law(points: Sequence[Point], reference_temperature_C: float,
               forced: str | None = None) -> tuple[TemperatureLaw, dict]:
    """The law of one parameter (forced kind or by the criterion) and its evidence.

    The returned law holds the regression's values: the start of the joint fit.
    """
    ev = regression(points, reference_temperature_C)
    if forced is not None:
        kind, chosen_by = forced, "campaign file"
    else:
        z = ev.get("slope_z")
        kind = "arrhenius" if z is not None and abs(z) > Z_CRITICAL else "constant"
        chosen_by = "evidence"
    ev["chosen_by"] = chosen_by
    if kind == "arrhenius" and ev.get("slope_z") is not None:
        law = TemperatureLaw("arrhenius", ev["arrhenius_value"], reference_temperature_C,
                             ev["activation_energy_J_mol"])
    elif kind == "arrhenius":  # forced, but the points cannot tell a slope
        law = TemperatureLaw("arrhenius", ev["constant_value"], reference_temperature_C, 0.0)
    else:
        law = TemperatureLaw("constant", ev["constant_value"], reference_temperature_C)
    return law, ev


def law_through(temperatures_C: Sequence[float], values: Sequence[float], kind: str,
                reference_temperature_C: float) -> TemperatureLaw:
    """A law through given values (tau_c2, tau_y from other measurements): unweighted least
    squares of ln p on 1/T (exact for two temperatures)."""
    y = np.log(np.asarray(values, float))
    if kind == "constant" or len({round(t, 6) for t in temperatures_C}) < 2:
        return TemperatureLaw("constant", float(np.exp(np.mean(y))), reference_temperature_C)
    x = np.array(inverse_offsets(temperatures_C, reference_temperature_C))
    beta, c = np.polyfit(x, y, 1)
    return TemperatureLaw("arrhenius", float(np.exp(c)), reference_temperature_C, float(-R_GAS * beta))


def pressure_trend(pressures_kPa: Sequence[float], points: Sequence[Point]) -> dict:
    """Weighted slope of ln p against the normal pressure (no law: the model has no pressure
    dependence). Returns the relative change per kPa, its 95 % interval, z and p."""
    use = [(P, p) for P, p in zip(pressures_kPa, points) if math.isfinite(p.se_log) and p.se_log > 0]
    if len(use) < 2 or len({P for P, _ in use}) < 2:
        return {"n_used": len(use), "slope_per_kPa": None, "significant": False,
                "note": "fewer than two pressures with an informative interval"}
    x = np.array([P for P, _ in use], float)
    y = np.log([p.value for _, p in use])
    w = 1.0 / np.array([p.se_log for _, p in use]) ** 2
    xb = float(np.sum(w * x) / np.sum(w))
    sxx = float(np.sum(w * (x - xb) ** 2))
    yb = float(np.sum(w * y) / np.sum(w))
    b = float(np.sum(w * (x - xb) * (y - yb)) / sxx)
    n = len(use)
    chi2 = float(np.sum(w * (y - yb - b * (x - xb)) ** 2))
    birge = math.sqrt(chi2 / (n - 2)) if n > 2 else None
    se = (1.0 / math.sqrt(sxx)) * (max(1.0, birge) if birge is not None else 1.0)
    z = b / se
    return {"n_used": n, "slope_per_kPa": b, "relative_change_per_kPa": math.expm1(b),
            "relative_change_per_kPa_ci95": [math.expm1(b - Z_CRITICAL * se), math.expm1(b + Z_CRITICAL * se)],
            "slope_z": z, "p_value": float(2.0 * _stats.norm.sf(abs(z))),
            "significant": bool(abs(z) > Z_CRITICAL), "birge_ratio": birge}


# --- all parameters at once: generalised least squares and backward elimination ---------------

def interlayer_deviations(res, names: Sequence[str]) -> tuple[list[int], np.ndarray] | None:
    """The interlayer-bootstrap refits of one condition's fit (:mod:`plyfit.fit.bootstrap`) as
    deviations d_k = (q_h / q) (ln p_k - ln p_hat) of ``names`` (K x p; about the fit, as
    ``ci95_total``; q_h the Student-t 97.5 % quantile with K - 1 dof, q the fit's, so that
    the diagonal of D R D + d^T d / K gives the half-widths of ``ci95_total``), with the
    indices k of the realisations used (the same k is the same h(x) at every condition of a
    campaign). None without a usable bootstrap."""
    boot = getattr(res, "bootstrap", None)
    if not boot or not all(n in res.free for n in names):
        return None
    refits = boot.get("refits", [])
    used = [k for k, r in enumerate(refits) if r.get("used", True)
            and all((r.get("values", {}).get(n) or 0) > 0 for n in names)]
    if len(used) < 2:
        return None
    hat = np.array([math.log(res.values[n]) for n in names])
    d = np.array([[math.log(refits[k]["values"][n]) for n in names] for k in used]) - hat
    q = float(res.settings.get("t_quantile", Z_CRITICAL))
    q_h = float(_stats.t.ppf(0.975, len(used) - 1))
    return used, (q_h / q) * d


def _statistical_block(res, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta = ln p of ``names``, its statistical covariance D R D and which entries carry
    information: R the correlation of the fit's sandwich covariance (identity where it is not
    available), D the standard errors of ln p from the reported 95 % intervals (so the weights
    agree with the intervals the user sees); an unidentifiable or wholly open interval: none."""
    p = len(names)
    theta = np.array([math.log(res.values[n]) if res.values[n] > 0 else 0.0 for n in names])
    q = float(res.settings.get("t_quantile", Z_CRITICAL))
    se = np.array([log_se(res.values[n], res.ci95.get(n), res.ci95_open.get(n), q, res.stderr.get(n),
                          res.identifiable.get(n, True)) if n in res.free else math.inf for n in names])
    corr = np.eye(p)
    cov_x = getattr(res, "covariance_x", None)
    if cov_x is not None and all(n in res.free for n in names):
        idx = [res.free.index(n) for n in names]
        c = np.asarray(cov_x, float)[np.ix_(idx, idx)]
        d = np.sqrt(np.maximum(np.diag(c), 0.0))
        if np.all(d > 0) and np.all(np.isfinite(c)):
            corr = c / np.outer(d, d)
    ok = np.isfinite(se) & (se > 0)
    sig = np.zeros((p, p))
    sig[np.ix_(ok, ok)] = corr[np.ix_(ok, ok)] * np.outer(se[ok], se[ok])
    return theta, sig, ok


def stacked_covariance(results, names: Sequence[str], total: bool = True,
                       xs: Sequence[float] | None = None) -> dict:
    """All conditions' ln p stacked (C p), their total covariance and the interlayer part of it.

    Sigma = blockdiag(statistical covariances) + (1 - tau2) S_joint + tau2 blockdiag(S_c) (module
    docstring): S_joint from the realisations that every condition with a bootstrap refitted,
    S_c = d_c^T d_c / K_c each condition's own, tau2 by :func:`independent_share` on ``xs``
    (1/T_c - 1/T_ref; None: tau2 = 1, the fully independent model). ``total`` False: no
    interlayer part at all.
    """
    blocks = [_statistical_block(r, names) for r in results]
    p, C = len(names), len(results)
    theta = np.concatenate([b[0] for b in blocks])
    ok = np.concatenate([b[2] for b in blocks])
    stat = np.zeros((C * p, C * p))
    for c, b in enumerate(blocks):
        stat[c * p:(c + 1) * p, c * p:(c + 1) * p] = b[1]
    S_ind = np.zeros_like(stat)
    S_joint = np.zeros_like(stat)
    devs = [interlayer_deviations(r, names) for r in results] if total else [None] * C
    for c, d in enumerate(devs):
        if d is not None:
            S_ind[c * p:(c + 1) * p, c * p:(c + 1) * p] = d[1].T @ d[1] / d[1].shape[0]
    have = [c for c, d in enumerate(devs) if d is not None]
    common = sorted(set.intersection(*(set(devs[c][0]) for c in have))) if have else []
    if len(common) >= 2:
        D = np.zeros((len(common), C * p))
        for c in have:
            row = {k: i for i, k in enumerate(devs[c][0])}
            D[:, c * p:(c + 1) * p] = devs[c][1][[row[k] for k in common]]
        S_joint = D.T @ D / len(common)
    else:                    # no shared realisations: nothing known to be common
        S_joint = S_ind.copy()
    mask = np.outer(ok, ok)
    st = {"theta": theta, "statistical": np.where(mask, stat, 0.0), "interlayer_joint": np.where(mask, S_joint, 0.0),
          "interlayer_independent": np.where(mask, S_ind, 0.0), "informative": ok, "p": p, "n_conditions": C,
          "bootstrap": bool(have)}
    share = independent_share(st, xs, names) if (st["bootstrap"] and xs is not None) else \
        {"tau2": 1.0, "rule": "fully independent (no temperatures given or no bootstrap)"}
    return with_share(st, share)


def with_share(st: dict, share: dict) -> dict:
    """``st`` with ``sigma`` and ``interlayer`` for the independent share ``share['tau2']``."""
    out = dict(st)
    tau2 = float(share["tau2"])
    out["interlayer"] = (1.0 - tau2) * st["interlayer_joint"] + tau2 * st["interlayer_independent"]
    out["sigma"] = st["statistical"] + out["interlayer"]
    out["between_conditions"] = share
    return out


def independent_share(st: dict, xs: Sequence[float], names: Sequence[str]) -> dict:
    """tau2, the share of the conditions' own interlayer parts that their scatter calls for
    (Paule-Mandel: the GLS of the largest model -- every parameter Arrhenius, a tested at its
    pivot -- has chi2(tau2) = dof; module docstring). chi2 falls as tau2 grows; tau2 = 0 when
    chi2(0) <= dof, 1 when chi2(1) >= dof or there is no degree of freedom."""
    p = st["p"]
    slopes = list(range(p))

    def chi2(tau2: float) -> tuple[float, int]:
        s = with_share(st, {"tau2": tau2})
        th, sig, _ = pivot_stacked(s, names)
        g = gls_stacked(th, _weights(sig, st["informative"]), xs, p, slopes)
        return g["chi2"], g["dof"]

    c0, dof = chi2(0.0)
    out = {"rule": "Paule-Mandel on the all-Arrhenius model: chi2(tau2) = dof, tau2 in [0, 1]",
           "chi2_at_0": c0, "dof": dof}
    if dof <= 0:
        out.update(tau2=1.0, note="no degree of freedom to judge the scatter between conditions: fully independent")
    elif c0 <= dof:
        out["tau2"] = 0.0
    else:
        c1, _ = chi2(1.0)
        out["chi2_at_1"] = c1
        if c1 >= dof:
            out["tau2"] = 1.0
        else:
            from scipy.optimize import brentq
            out["tau2"] = float(brentq(lambda t: chi2(t)[0] - dof, 0.0, 1.0, xtol=1e-6))
    return out


def _weights(sigma: np.ndarray, ok: np.ndarray) -> np.ndarray:
    W = np.zeros_like(sigma)
    if ok.any():
        sub = sigma[np.ix_(ok, ok)]
        try:
            W[np.ix_(ok, ok)] = np.linalg.inv(sub)
        except np.linalg.LinAlgError:
            W[np.ix_(ok, ok)] = np.linalg.pinv(sub)
    return W


def law_design(x: float, names: Sequence[str], slopes: Sequence[int]) -> np.ndarray:
    """A_c (p x (p + |S|)): theta_c = A_c u with u = (alpha, beta_S), x = 1/T_c - 1/T_ref."""
    p = len(names)
    A = np.zeros((p, p + len(slopes)))
    A[:, :p] = np.eye(p)
    for m, j in enumerate(slopes):
        A[j, p + m] = x
    return A


def gls_stacked(theta: np.ndarray, W: np.ndarray, xs: Sequence[float], p: int, slopes: Sequence[int],
                scale: float | str | None = None) -> dict:
    """theta_c = alpha + beta x_c (beta_j free for j in ``slopes``) by GLS on the stacked
    vector with the full weight matrix W (conditions may be correlated; independent conditions
    give a block-diagonal W). Returns alpha, beta (full length, 0 where fixed), their standard
    errors, chi2, dof, the Birge ratio, the gain K (u = K theta), the slopes' covariance and
    the factor ``scale`` applied to the standard errors: ``None``, the Birge ratio when it
    exceeds 1 (else 1); ``"birge"``, the Birge ratio in both directions (Sigma known up to a
    scale; 1 without degrees of freedom); a number, that number."""
    S = list(slopes)
    k = p + len(S)
    A = np.vstack([law_design(x, range(p), S) for x in xs])
    N = A.T @ W @ A
    cov = np.linalg.pinv(N)
    u = cov @ (A.T @ W @ theta)
    r = theta - A @ u
    chi2 = float(r @ W @ r)
    dof = int(np.count_nonzero(np.any(W != 0, axis=1))) - k
    birge = math.sqrt(max(chi2, 0.0) / dof) if dof > 0 else None
    if scale is None:
        infl = max(1.0, birge) if birge is not None else 1.0
    elif scale == "birge":
        infl = birge if birge is not None else 1.0
    else:
        infl = float(scale)
    beta = np.zeros(p)
    beta_se = np.full(p, np.nan)
    beta[S] = u[p:]
    beta_se[S] = np.sqrt(np.maximum(np.diag(cov)[p:], 0.0)) * infl
    alpha_se = np.sqrt(np.maximum(np.diag(cov)[:p], 0.0)) * infl
    return {"alpha": u[:p], "alpha_se": alpha_se, "beta": beta, "beta_se": beta_se, "chi2": chi2,
            "dof": dof, "birge_ratio": birge, "determined": np.diag(N)[:p] > 0, "K": cov @ A.T @ W,
            "cov_slopes": cov[p:, p:] * infl * infl, "scale": infl}


def pivot_stacked(st: dict, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, float | None]:
    """(theta, Sigma) with ln a replaced by ln a_p = ln a + m ln V_p in every condition (module
    docstring), V_p [mm/s] from the conditions' total covariance blocks; unchanged (V_p None)
    without both a and m informative somewhere."""
    theta, sigma, ok, p = st["theta"], st["sigma"], st["informative"], st["p"]
    if "a" not in names or "m" not in names:
        return theta, sigma, None
    ia, im = list(names).index("a"), list(names).index("m")
    num = den = 0.0
    for c in range(st["n_conditions"]):
        o = c * p
        if ok[o + ia] and ok[o + im]:
            num += sigma[o + ia, o + im]
            den += math.exp(theta[o + im]) * sigma[o + im, o + im]
    if den <= 0:
        return theta, sigma, None
    L = -num / den
    T = np.eye(theta.size)
    th = theta.copy()
    for c in range(st["n_conditions"]):
        o = c * p
        m = math.exp(theta[o + im])
        T[o + ia, o + im] = L * m                  # d(ln a + m L) / d ln m
        th[o + ia] = theta[o + ia] + m * L
    return th, T @ sigma @ T.T, float(math.exp(L))


def propagated_interlayer_covariance(results, temperatures_C, names: Sequence[str], kinds: dict[str, str],
                                     reference_temperature_C: float) -> tuple[list[str], np.ndarray] | None:
    """Covariance of the law unknowns that the h(x) uncertainty adds.

    The joint fit's unknowns are, to first order, the GLS combination u = K theta of the
    stacked per-condition estimates (u = (ln p_ref of every parameter, beta = -E/R of the
    Arrhenius ones); K = N^-1 A^T W with the total weights of :func:`stacked_covariance`), so
    Var_h(u) = K S_h K^T (S_h the interlayer part, (1 - tau2) S_joint + tau2 blockdiag(S_c): the common
    part shifts every ln p_ref but cancels in the slopes). Returned in the joint fit's spec names and x (ln p_ref; E in J/mol =
    -R beta); None when no condition has a bootstrap.
    """
    xs = inverse_offsets(temperatures_C, reference_temperature_C)
    st = stacked_covariance(results, names, xs=xs)
    if not st["bootstrap"]:
        return None
    slopes = [j for j, n in enumerate(names) if kinds.get(n) == "arrhenius"]
    fitg = gls_stacked(st["theta"], _weights(st["sigma"], st["informative"]), xs, len(names), slopes)
    K = fitg["K"]
    V = K @ st["interlayer"] @ K.T
    from .joint import energy_name
    spec_names = list(names) + [energy_name(names[j]) for j in slopes]
    scale = np.array([1.0] * len(names) + [-R_GAS] * len(slopes))
    return spec_names, V * np.outer(scale, scale)


def _slope_correlation(fitg: dict, S: Sequence[int], j: int, k: int) -> float:
    """Correlation of the GLS slopes j and k (both in ``S``); 0 when either is undetermined."""
    cov = fitg["cov_slopes"]
    i, m = list(S).index(j), list(S).index(k)
    if cov[i, i] <= 0 or cov[m, m] <= 0:
        return 0.0
    return float(cov[i, m] / math.sqrt(cov[i, i] * cov[m, m]))


def _partners(S: Sequence[int], j: int, names: Sequence[str], joint_rule: bool) -> list[int]:
    """The free slopes k != j, significant alone or not and whatever their correlation, that
    form a pair of :data:`JOINT_PAIRS` with j (none when ``joint_rule`` is off)."""
    if not joint_rule:
        return []
    return [k for k in S if k != j and frozenset((names[j], names[k])) in JOINT_PAIRS]


def _held_by_partner(fitg: dict, S: Sequence[int], j: int, joint_rule: bool, z: dict,
                     names: Sequence[str], record: dict, q: tuple[float, float] = (Z_CRITICAL, CHI2_2DOF_5PCT)
                     ) -> bool:
    """True when slope j, not significant alone, and its partner are jointly significant and
    the partner is not significant alone or would be moved by j's removal (the joint rule of
    the module docstring).

    Partners: the other slope of the pair if still free, also one that is significant alone:
    making j constant moves the partner's slope by rho z_j of its standard errors and
    shrinks them by sqrt(1 - rho^2) -- the
    partner then carries j's share with an interval that excludes the truth (measured on the
    shipped sample campaign: a's slope alone z = -13.8, E 101 +- 14 kJ/mol against the true
    50, after k_min, z = 1.94, was made constant). Jointly significant: the Wald
    chi2 = b^T C^-1 b of the two slopes above ``q[1]`` (the rule's 5 % point: 2 F(2, dof) with
    the scale estimated, 5.99 with 2 dof when taken as known). The data then
    say that one of the two depends on temperature but not which (k_min and a through
    Eq. 10, k_max = k_min + a V^m, of Pierik et al. 2024), and making either constant would
    hand its share to the other with an interval that no longer holds the truth.
    A partner that is significant alone holds j only when j's removal would move it by more
    than :data:`SHIFT_LIMIT` of its standard errors (|rho z_j|; module docstring).
    ``joint_rule`` False: never held. The partner found is recorded in ``record``.
    """
    S = list(S)
    cov = fitg["cov_slopes"]
    for other in _partners(S, j, names, joint_rule):
        idx = [S.index(j), S.index(other)]
        b = np.array([fitg["beta"][j], fitg["beta"][other]])
        try:
            chi2 = float(b @ np.linalg.solve(cov[np.ix_(idx, idx)], b))
        except np.linalg.LinAlgError:
            continue
        rho = _slope_correlation(fitg, S, j, other)
        shift = abs(rho) * z[j]
        if chi2 > q[1] and (z.get(other, math.inf) <= q[0] or shift > SHIFT_LIMIT):
            record["held_with"] = {"parameter": names[other], "slope_correlation": rho,
                                   "joint_chi2": chi2, "joint_p_value": _pair_p(chi2, fitg.get("test_dof")),
                                   "partner_shift_se": shift}
            return True
    return False


def rule_quantiles(rule: str, dof: int | None) -> tuple[float, float]:
    """The 5 % points (|slope z|, Wald chi2 of a pair) of kind rule ``rule`` on ``dof``
    degrees of freedom of the scale: Student-t and 2 F(2, dof) when Sigma was scaled by an
    estimate on dof degrees of freedom, 1.96 and chi2_2 5.99 for ``"inflate"`` or ``dof`` None
    (Sigma taken as known)."""
    if rule == "inflate" or not dof or dof <= 0:
        return Z_CRITICAL, CHI2_2DOF_5PCT
    return float(_stats.t.ppf(0.975, dof)), float(2.0 * _stats.f.ppf(0.95, 2, dof))


def _pair_p(chi2: float, dof: int | None) -> float:
    return float(_stats.f.sf(chi2 / 2.0, 2, dof)) if dof else float(_stats.chi2.sf(chi2, 2))


def _rule_gls(theta, W, xs, p, S, rule: str, full: dict | None) -> dict:
    """The GLS of slopes S with the standard errors of kind rule ``rule`` (module docstring):
    ``"inflate"``, the Birge ratio of this GLS when above 1; ``"inflate_t"``, the same, tested
    on this GLS's dof when it inflated; ``"birge"``, the Birge ratio of
    this GLS in both directions, tested on its dof; ``"birge_full"``, that of the all-Arrhenius
    GLS ``full`` on its dof. ``test_dof``: the dof of the scale (None: Sigma taken as known)."""
    if rule in ("inflate", "inflate_t"):
        g = gls_stacked(theta, W, xs, p, S)
        g["test_dof"] = g["dof"] if rule == "inflate_t" and g["scale"] > 1.0 else None
    elif rule == "birge":
        g = gls_stacked(theta, W, xs, p, S, scale="birge")
        g["test_dof"] = g["dof"] if g["dof"] > 0 else None
    elif rule == "birge_full":
        ok = full is not None and full["dof"] > 0
        g = gls_stacked(theta, W, xs, p, S, scale=full["birge_ratio"] if ok else 1.0)
        g["test_dof"] = full["dof"] if ok else None
    else:
        raise ValueError(f"unknown kind rule {rule!r}; expected one of {', '.join(KIND_RULES)}")
    return g


def _slope_z(fitg: dict, j: int) -> float:
    b, se = float(fitg["beta"][j]), float(fitg["beta_se"][j])
    if se > 0:
        return abs(b) / se
    # a scale estimated as 0 (a Birge rule on exact lines): the slope is exact; otherwise a
    # slope without a standard error counts as 0, as in the rule used
    return math.inf if b != 0 and fitg.get("scale") == 0.0 else 0.0


def eliminate(theta: np.ndarray, W: np.ndarray, xs: Sequence[float], names: Sequence[str],
              forced: dict[str, str], *, joint_rule: bool = True, rule: str | None = None) -> dict:
    """Backward elimination of the slopes (the criterion of the module docstring) on stacked
    per-condition estimates ``theta`` (ln p, a as a_p; C p) with weights W (Sigma^-1, zero
    rows for uninformative entries), x_c = 1/T_c - 1/T_ref [1/K] in ``xs``.

    Returns ``slopes`` (indices of the Arrhenius parameters), ``steps`` (per index: its slope
    record in the last GLS that had it free, the step it was made constant at, the partner
    that held it), ``fit`` (the GLS of the chosen slopes), ``all_arrhenius`` (the GLS with
    every slope free, under the rule's scale; None with fewer than two temperatures) and
    ``rule``."""
    rule = rule or KIND_RULE
    p = len(names)
    n_temps = len({round(float(x), 12) for x in xs})
    # the all-Arrhenius scale that "birge_full" applies at every step
    full = (gls_stacked(theta, W, xs, p, list(range(p)), scale="birge")
            if n_temps >= 2 and rule == "birge_full" else None)
    all_arr = _rule_gls(theta, W, xs, p, list(range(p)), rule, full) if n_temps >= 2 else None
    free_kind = [j for j, n in enumerate(names) if n not in forced]
    S = [j for j, n in enumerate(names) if forced.get(n, "arrhenius") == "arrhenius"] if n_temps >= 2 else []
    steps: dict[int, dict] = {}
    step = 0
    while True:
        fitg = _rule_gls(theta, W, xs, p, S, rule, full)
        cand = [j for j in S if j in free_kind]
        if not cand:
            break
        q = rule_quantiles(rule, fitg["test_dof"])
        z = {j: _slope_z(fitg, j) for j in cand}
        for j in cand:
            steps[j] = _slope_record(fitg, j, step)
        removable = [j for j in cand if z[j] <= q[0]
                     and not _held_by_partner(fitg, S, j, joint_rule, z, names, steps[j], q)]
        if not removable:
            break
        # a slope of the pair is judged with its partner last: first the others go (their
        # removal sharpens the pair's joint test), then the pair, if not jointly significant
        alone = [j for j in removable if not _partners(S, j, names, joint_rule)]
        weakest = min(alone or removable, key=lambda j: (z[j], j))
        steps[weakest]["made_constant_at_step"] = step
        S = [j for j in S if j != weakest]
        step += 1
    return {"slopes": S, "steps": steps, "fit": fitg, "all_arrhenius": all_arr, "rule": rule}


def select_kinds(st: dict, xs: Sequence[float], names: Sequence[str], forced: dict[str, str], *,
                 joint_rule: bool = True, rule: str | None = None) -> dict:
    """:func:`eliminate` on the stacked covariance ``st`` (:func:`stacked_covariance`, or any
    dict with its ``theta``, ``sigma``, ``informative``, ``p`` and ``n_conditions``), a tested
    at its pivot velocity (:func:`pivot_stacked`); adds ``pivot_velocity_mm_s``."""
    theta_t, sigma_t, v_pivot = pivot_stacked(st, names)
    out = eliminate(theta_t, _weights(sigma_t, st["informative"]), xs, names, forced,
                    joint_rule=joint_rule, rule=rule)
    out["pivot_velocity_mm_s"] = v_pivot
    return out


def select_laws(results: Sequence, temperatures_C: Sequence[float], names: Sequence[str],
                forced: dict[str, str], reference_temperature_C: float, *, total: bool = True,
                joint_rule: bool = True, rule: str | None = None) -> tuple[dict, dict]:
    """Laws (GLS start values) and evidence of the parameters ``names`` (module docstring);
    ``total`` False leaves the interlayer part out of the conditions' covariance;
    ``joint_rule`` False makes no slope of k_min and a held by the other
    (:func:`_held_by_partner`); ``rule`` one of :data:`KIND_RULES` (None: :data:`KIND_RULE`)."""
    xs = inverse_offsets(temperatures_C, reference_temperature_C)
    st = stacked_covariance(results, names, total, xs=xs)
    p = len(names)
    sel = select_kinds(st, xs, names, forced, joint_rule=joint_rule, rule=rule)
    S, steps, fitg, alternative, v_pivot = (sel["slopes"], sel["steps"], sel["fit"], sel["all_arrhenius"],
                                            sel["pivot_velocity_mm_s"])
    n_temps = len({round(t, 6) for t in temperatures_C})
    theta = st["theta"]
    if v_pivot is not None:   # the start values of the chosen laws in the card's basis (a, m)
        fitg = gls_stacked(theta, _weights(st["sigma"], st["informative"]), xs, p, S,
                           scale=None if sel["rule"] == "inflate" else sel["fit"]["scale"])
        fitg["test_dof"] = sel["fit"]["test_dof"]
    laws, evidence = {}, {}
    C = st["n_conditions"]
    for j, n in enumerate(names):
        kind = "arrhenius" if j in S else "constant"
        value = (math.exp(fitg["alpha"][j]) if fitg["determined"][j]
                 else math.exp(float(np.mean([theta[c * p + j] for c in range(C)]))))
        if kind == "arrhenius":
            law = TemperatureLaw("arrhenius", value, reference_temperature_C, float(-R_GAS * fitg["beta"][j]))
        else:
            law = TemperatureLaw("constant", value, reference_temperature_C)
        ev = {"criterion": CRITERIA[sel["rule"]], "chosen_by": "campaign file" if n in forced else "evidence",
              "n_conditions": len(results), "birge_ratio_final": fitg["birge_ratio"],
              "dof_final": fitg["dof"],
              "covariance": ("statistical + interlayer bootstrap (a share tau2 each condition's own, the rest "
                             "common to all conditions)" if st["bootstrap"] else "statistical"),
              "between_conditions": st["between_conditions"] if st["bootstrap"] else None}
        if alternative is not None and alternative["beta_se"][j] > 0:
            b, se = float(alternative["beta"][j]), float(alternative["beta_se"][j])
            q = rule_quantiles(sel["rule"], alternative["test_dof"])[0]
            ev["arrhenius_alternative"] = {
                "activation_energy_J_mol": -R_GAS * b,
                "activation_energy_ci95": [-R_GAS * (b + q * se), -R_GAS * (b - q * se)],
                "slope_z": b / se,
                "model": "every parameter Arrhenius (GLS of the conditions' values; a as a_p at the pivot "
                         "velocity when m is free): the activation energy this parameter would have, whatever "
                         "kind was chosen"}
        if n == "a" and v_pivot is not None:
            ev["tested_as"] = f"a_p = a V_p^m at the pivot velocity V_p = {v_pivot:.4g} mm/s"
            ev["pivot_velocity_mm_s"] = v_pivot
        ev.update(steps.get(j, _slope_record(fitg, j, None) if j in S else {}))
        if sel["rule"] != "inflate":       # a measured rule (KIND_RULES): what it scaled and judged by
            ev["kind_rule"] = sel["rule"]
            if "arrhenius_alternative" in ev:
                ev["arrhenius_alternative"].update(quantile=q, scale=alternative["scale"],
                                                   scale_dof=alternative["test_dof"])
        if n_temps < 2:
            ev["note"] = "a single temperature: constant"
        ev["univariate"] = {k: v for k, v in regression(points_of(results, temperatures_C, n),
                                                         reference_temperature_C).items() if k != "criterion"}
        laws[n], evidence[n] = law, ev
    return laws, evidence


def _slope_record(fitg: dict, j: int, step) -> dict:
    """The slope test of parameter j in GLS ``fitg``: z (a Student-t statistic on ``scale_dof``
    degrees of freedom when the scale was estimated), its p-value, E and its se."""
    b, se = float(fitg["beta"][j]), float(fitg["beta_se"][j])
    z = b / se if se > 0 else 0.0
    dof = fitg.get("test_dof")
    p = float(2.0 * (_stats.t.sf(abs(z), dof) if dof else _stats.norm.sf(abs(z))))
    out = {"slope_z": z, "p_value": p, "step": step,
           "activation_energy_J_mol": -R_GAS * b, "activation_energy_se_J_mol": R_GAS * se,
           "birge_ratio": fitg["birge_ratio"], "made_constant_at_step": None}
    if dof is not None:
        out["scale_dof"] = dof
    return out

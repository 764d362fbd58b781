"""Which law each parameter follows over temperature, from the per-condition fits.

Each condition's fit (``plyfit fit``'s engine) gives theta_c = ln(G, k_min, a, m) at T_c with
its covariance Sigma_c (the Jacobian-sandwich covariance of the fit, in log scale; where it
is not available, the variances from the 95 % intervals, s = (ln hi - ln lo) / (2 q), and
nothing from an unidentifiable or wholly open interval). With ``x_c = 1/T_c - 1/T_ref`` the
laws of :mod:`plyfit.physics.laws` make one linear model for all parameters at once::

    theta_c = alpha + beta * x_c,   beta_j = -E_j / R for Arrhenius parameters, 0 for constant ones

fitted by generalised least squares (weights Sigma_c^-1: the within-condition correlations,
e.g. a with m through Eq. 10, are used, so a constant m sharpens the slope of a).

Sigma_c is the condition's *total* covariance when its fit ran an interlayer bootstrap
(``plyfit campaign`` does, :data:`plyfit.campaign.run.INTERLAYER_BOOTSTRAP` realisations):
the statistical part plus the covariance of the refits over other h(x) realisations
(:func:`interlayer_covariance`). Every condition's specimens have their own h(x) and G, above
all, absorbs it (the start-up slope is G V <1/h>), so without that part a difference between
the specimen sets of two temperatures reads as a temperature law. The conditions' interlayer
parts are taken as independent (another specimen set at each temperature); their effect on
the joint fit's unknowns is :func:`propagated_interlayer_covariance`.

a and m trade off through Eq. (10), k_max = k_min + a V^m: within one condition only the
rate-law term near the middle of the tested rates is well determined, so the slopes of ln a
and m are nearly collinear and a test could credit either with the temperature dependence.
The tests are therefore made on a_p = a V_p^m, the term at the *pivot velocity* V_p where
ln a_p is uncorrelated with m (ln V_p = -sum_c cov_c(ln a, ln m) / sum_c m_c var_c(ln m),
covariances mapped by the delta method); with m constant, a_p and a have the same
activation energy, so the kind found for a_p is the kind of a.

**Criterion** (decided here): backward elimination at the 5 % level. Start with every
parameter Arrhenius (kinds given in the campaign file stay as given); repeatedly make
constant the parameter whose slope has the smallest |z| = |beta_j| / se(beta_j) while that
|z| <= 1.96; stop when every remaining slope differs from zero at the 5 % level. se(beta) is
inflated by the Birge ratio sqrt(chi2 / dof) when that exceeds 1 (scatter beyond the
per-condition covariances -- specimen variation, model error -- must not count as
evidence). ``evidence`` reports for each parameter its slope z and p-value in the last
model that had it free, the step at which it was made constant, the Birge ratio, and the
one-parameter weighted regression (:func:`regression`) with Delta AIC for reference.
The GLS line is only the start of the joint fit (:mod:`plyfit.campaign.joint`), whose
intervals are the ones to trust.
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
CRITERION = ("backward elimination at the 5 % level: all parameters Arrhenius (given kinds fixed), "
             "then the parameter with the smallest |slope z| of ln p against 1/T is made constant while "
             "|z| <= 1.96; generalised least squares with the per-condition covariances, se inflated by "
             "the Birge ratio when > 1")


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
    x = np.array([inverse_temperature(p.temperature_C) - inverse_temperature(reference_temperature_C)
                  for p in use])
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
    x = np.array([inverse_temperature(t) - inverse_temperature(reference_temperature_C) for t in temperatures_C])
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

def interlayer_covariance(res, names: Sequence[str]) -> np.ndarray | None:
    """Covariance of ln p (``names``) over the interlayer-bootstrap refits of one condition's
    fit (:mod:`plyfit.fit.bootstrap`): S_h = mean_k d_k d_k^T, d_k = ln p_k - ln p_hat (about
    the fit, as ``ci95_total``), scaled by (q_h / q)^2 -- q_h the Student-t 97.5 % quantile with
    n_used - 1 dof, q the fit's -- so that the diagonal of D R D + S_h gives the half-widths
    of ``ci95_total``. None without a bootstrap (or fewer than 2 usable refits)."""
    boot = getattr(res, "bootstrap", None)
    if not boot or not all(n in res.free for n in names):
        return None
    used = [r for r in boot.get("refits", []) if r.get("used", True)
            and all((r.get("values", {}).get(n) or 0) > 0 for n in names)]
    if len(used) < 2:
        return None
    hat = np.array([math.log(res.values[n]) for n in names])
    d = np.array([[math.log(r["values"][n]) for n in names] for r in used]) - hat
    q = float(res.settings.get("t_quantile", Z_CRITICAL))
    q_h = float(_stats.t.ppf(0.975, len(used) - 1))
    return (q_h / q) ** 2 * (d.T @ d) / len(used)


def _condition_block(res, names: Sequence[str], total: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """theta = ln p of ``names`` and its weight matrix Sigma^-1 for one per-condition fit.

    Sigma = D R D + S_h: R the correlation of the fit's sandwich covariance (identity where it
    is not available), D the standard errors of ln p from the reported 95 % intervals (so the
    weights agree with the intervals the user sees), S_h the interlayer-bootstrap covariance
    (:func:`interlayer_covariance`; with ``total`` and when the fit ran a bootstrap): each
    condition's own specimen set has its own h(x), an uncertainty the statistical interval
    does not hold and that differs between conditions. A parameter without information gets
    zero weight.
    """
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
    S_h = interlayer_covariance(res, names) if total else None
    ok = np.isfinite(se) & (se > 0)
    W = np.zeros((p, p))
    if ok.any():
        sub = corr[np.ix_(ok, ok)] * np.outer(se[ok], se[ok])
        if S_h is not None:
            sub = sub + S_h[np.ix_(ok, ok)]
        try:
            W[np.ix_(ok, ok)] = np.linalg.inv(sub)
        except np.linalg.LinAlgError:
            W[np.ix_(ok, ok)] = np.diag(1.0 / np.diag(sub))
    return theta, W


def law_design(x: float, names: Sequence[str], slopes: Sequence[int]) -> np.ndarray:
    """A_c (p x (p + |S|)): theta_c = A_c u with u = (alpha, beta_S), x = 1/T_c - 1/T_ref."""
    p = len(names)
    A = np.zeros((p, p + len(slopes)))
    A[:, :p] = np.eye(p)
    for m, j in enumerate(slopes):
        A[j, p + m] = x
    return A


def propagated_interlayer_covariance(results, temperatures_C, names: Sequence[str], kinds: dict[str, str],
                                     reference_temperature_C: float) -> tuple[list[str], np.ndarray] | None:
    """Covariance of the law unknowns that the conditions' h(x) uncertainty adds.

    The joint fit's unknowns are, to first order, the GLS combination u = K theta of the
    per-condition estimates (u = (ln p_ref of every parameter, beta = -E/R of the Arrhenius
    ones); K = N^-1 A^T W with the total weights of :func:`_condition_block`). With each
    condition's interlayer part S_h,c independent between conditions (each specimen set has
    its own h(x)), Var_h(u) = sum_c K_c S_h,c K_c^T. Returned in the joint fit's spec names and
    x (ln p_ref; E in J/mol = -R beta); None when no condition has a bootstrap.
    """
    S_hs = [interlayer_covariance(r, names) for r in results]
    if all(S is None for S in S_hs):
        return None
    x0 = inverse_temperature(reference_temperature_C)
    slopes = [j for j, n in enumerate(names) if kinds.get(n) == "arrhenius"]
    blocks = [_condition_block(r, names) for r in results]
    As = [law_design(inverse_temperature(t) - x0, names, slopes) for t in temperatures_C]
    N = sum(A.T @ W @ A for A, (_, W) in zip(As, blocks))
    Ni = np.linalg.pinv(N)
    V = np.zeros_like(N)
    for A, (_, W), S in zip(As, blocks, S_hs):
        if S is None:
            continue
        K = Ni @ A.T @ W
        V += K @ S @ K.T
    from .joint import energy_name
    spec_names = list(names) + [energy_name(names[j]) for j in slopes]
    scale = np.array([1.0] * len(names) + [-R_GAS] * len(slopes))
    return spec_names, V * np.outer(scale, scale)


def gls(thetas, weights, xs, slopes: Sequence[int]) -> dict:
    """theta_c = alpha + beta x_c with beta_j free for j in ``slopes`` (0 otherwise), by GLS.

    Returns alpha, beta (full length, 0 where fixed), their covariance (Birge-inflated when
    the ratio exceeds 1), chi2, dof and the Birge ratio.
    """
    p = thetas[0].size
    S = list(slopes)
    k = p + len(S)
    N = np.zeros((k, k))
    b = np.zeros(k)
    n_obs = 0
    for th, W, x in zip(thetas, weights, xs):
        A = np.zeros((p, k))
        A[:, :p] = np.eye(p)
        for m, j in enumerate(S):
            A[j, p + m] = x
        N += A.T @ W @ A
        b += A.T @ W @ th
        n_obs += int(np.count_nonzero(np.any(W != 0, axis=1)))
    cov = np.linalg.pinv(N)
    u = cov @ b
    chi2 = 0.0
    for th, W, x in zip(thetas, weights, xs):
        beta = np.zeros(p)
        beta[S] = u[p:]
        r = th - u[:p] - beta * x
        chi2 += float(r @ W @ r)
    dof = n_obs - k
    birge = math.sqrt(chi2 / dof) if dof > 0 else None
    infl = max(1.0, birge) if birge is not None else 1.0
    beta = np.zeros(p)
    beta_se = np.full(p, np.nan)
    beta[S] = u[p:]
    beta_se[S] = np.sqrt(np.maximum(np.diag(cov)[p:], 0.0)) * infl
    alpha_se = np.sqrt(np.maximum(np.diag(cov)[:p], 0.0)) * infl
    determined = np.diag(N)[:p] > 0
    return {"alpha": u[:p], "alpha_se": alpha_se, "beta": beta, "beta_se": beta_se, "chi2": chi2,
            "dof": dof, "birge_ratio": birge, "determined": determined}


def pivot_transform(thetas, weights, names) -> tuple[list, list, float | None]:
    """(thetas, weights) with ln a replaced by ln a_p = ln a + m ln V_p (module docstring), and
    V_p [mm/s]; unchanged (V_p None) without both a and m or their covariances."""
    if "a" not in names or "m" not in names:
        return thetas, weights, None
    ia, im = list(names).index("a"), list(names).index("m")
    num = den = 0.0
    covs = []
    for th, W in zip(thetas, weights):
        try:
            C = np.linalg.pinv(W)
        except np.linalg.LinAlgError:
            C = None
        covs.append(C)
        if C is None or W[ia, ia] == 0 or W[im, im] == 0:
            continue
        num += C[ia, im]
        den += math.exp(th[im]) * C[im, im]
    if den <= 0:
        return thetas, weights, None
    L = -num / den
    out_t, out_w = [], []
    for th, W, C in zip(thetas, weights, covs):
        m = math.exp(th[im])
        T = np.eye(len(th))
        T[ia, im] = L * m                      # d(ln a + m L) / d ln m
        th2 = th.copy()
        th2[ia] = th[ia] + m * L
        if C is None or W[ia, ia] == 0 or W[im, im] == 0:
            out_t.append(th2)
            out_w.append(W)
            continue
        Ti = np.linalg.inv(T)
        out_t.append(th2)
        out_w.append(Ti.T @ W @ Ti)            # (T C T^T)^-1
    return out_t, out_w, float(math.exp(L))


def select_laws(results: Sequence, temperatures_C: Sequence[float], names: Sequence[str],
                forced: dict[str, str], reference_temperature_C: float, *, total: bool = True) -> tuple[dict, dict]:
    """Laws (GLS start values) and evidence of the parameters ``names`` (module docstring);
    ``total`` False leaves the interlayer part out of the conditions' covariances."""
    blocks = [_condition_block(r, names, total) for r in results]
    thetas0 = [b[0] for b in blocks]
    weights0 = [b[1] for b in blocks]
    thetas, weights, v_pivot = pivot_transform(thetas0, weights0, names)
    x0 = inverse_temperature(reference_temperature_C)
    xs = [inverse_temperature(t) - x0 for t in temperatures_C]
    n_temps = len({round(t, 6) for t in temperatures_C})
    free_kind = [j for j, n in enumerate(names) if n not in forced]
    S = [j for j, n in enumerate(names) if forced.get(n, "arrhenius") == "arrhenius"] if n_temps >= 2 else []
    steps: dict[int, dict] = {}
    step = 0
    while True:
        fitg = gls(thetas, weights, xs, S)
        cand = [j for j in S if j in free_kind]
        if not cand:
            break
        z = {j: abs(fitg["beta"][j] / fitg["beta_se"][j]) if fitg["beta_se"][j] > 0 else 0.0 for j in cand}
        for j in cand:
            steps[j] = _slope_record(fitg, j, step)
        weakest = min(cand, key=lambda j: (z[j], j))
        if z[weakest] > Z_CRITICAL:
            break
        steps[weakest]["made_constant_at_step"] = step
        S = [j for j in S if j != weakest]
        step += 1
    if v_pivot is not None:   # the start values of the chosen laws in the card's basis (a, m)
        fitg = gls(thetas0, weights0, xs, S)
        thetas = thetas0
    laws, evidence = {}, {}
    for j, n in enumerate(names):
        kind = "arrhenius" if j in S else "constant"
        value = math.exp(fitg["alpha"][j]) if fitg["determined"][j] else math.exp(float(np.mean([t[j] for t in thetas])))
        if kind == "arrhenius":
            law = TemperatureLaw("arrhenius", value, reference_temperature_C, float(-R_GAS * fitg["beta"][j]))
        else:
            law = TemperatureLaw("constant", value, reference_temperature_C)
        ev = {"criterion": CRITERION, "chosen_by": "campaign file" if n in forced else "evidence",
              "n_conditions": len(results), "birge_ratio_final": fitg["birge_ratio"],
              "dof_final": fitg["dof"]}
        if n == "a" and v_pivot is not None:
            ev["tested_as"] = f"a_p = a V_p^m at the pivot velocity V_p = {v_pivot:.4g} mm/s"
            ev["pivot_velocity_mm_s"] = v_pivot
        ev.update(steps.get(j, _slope_record(fitg, j, None) if j in S else {}))
        if n_temps < 2:
            ev["note"] = "a single temperature: constant"
        ev["univariate"] = {k: v for k, v in regression(points_of(results, temperatures_C, n),
                                                         reference_temperature_C).items() if k != "criterion"}
        laws[n], evidence[n] = law, ev
    return laws, evidence


def _slope_record(fitg: dict, j: int, step) -> dict:
    b, se = float(fitg["beta"][j]), float(fitg["beta_se"][j])
    z = b / se if se > 0 else 0.0
    return {"slope_z": z, "p_value": float(2.0 * _stats.norm.sf(abs(z))), "step": step,
            "activation_energy_J_mol": -R_GAS * b, "activation_energy_se_J_mol": R_GAS * se,
            "birge_ratio": fitg["birge_ratio"], "made_constant_at_step": None}

"""Checks on the recordings themselves, independent of any model fit.

Two catalogue effects can be seen in the raw data before the model is involved, and are
reported under their effect names even where the model already follows the data:

* ``actuator_ramp`` -- d(t) at the start of motion. Each recording's first 20 % of travel is
  fitted with an actuator that accelerates, d = V [(t - t0) - t_r (1 - exp(-(t - t0)/t_r))]
  for t > t0, and with the straight line (t_r = 0); V is the slope of the middle 80 % of the
  travel. The ramp time t_r is pooled over recordings (mean, and a Student-t interval from
  their spread). Reported when the pooled interval excludes 0, the lag V t_r at the fastest
  rate exceeds five displacement resolution steps (the smallest non-zero increment of d) and
  t_r exceeds two sampling intervals (shorter lags cannot be told from where motion starts).
* ``load_offset`` -- the stress logged before the ply starts to move (``Recording.pre_motion``,
  kept aside by the loader; its earliest 75 %, before any load builds up), where the force
  should be zero. Per recording: the mean and its
  standard error from the effective sample size (integrated autocorrelation time); pooled
  over recordings like t_r. Reported when the pooled 95 % interval excludes 0 and the
  offset is at least 0.1 kPa (0.5 N on two 50 x 50 mm interfaces). Only holds *at rest*
  count (:func:`hold_at_rest`): a stress that rises over the hold faster than any zero
  drift of the catalogue (:data:`DRIFT_MAX_KPA_PER_MIN`) -- the 95 % interval of its
  least-squares trend, standard error from the effective sample size, wholly beyond it --
  means the ply already moves there -- a file that starts inside an actuator's start-up,
  where motion is detected only once d(t) leaves the noise, puts the first samples of the
  load build-up (tau_y and the rising viscous stress, 2-4 kPa) before the detected start;
  read as a zero offset they were a confident wrong ``load_offset``. Such holds are listed
  (``holds_not_at_rest``) and not used; with none at rest the file counts as one without
  samples before motion (a model-fitted offset is then ambiguous with tau_y).

Evidence (the ``evidence`` block of a finding): ``delta_aic_eff`` compares the check's two
models (with/without the effect) with the effective sample size of the residuals;
``held_out_rmse_before/after`` predict each recording from the others (leave one recording
out) without and with the effect, in the unit given by ``evidence.unit``.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import stats as _stats
from scipy.optimize import least_squares

from ..fit.uncertainty import integrated_autocorrelation_time

RAMP_WINDOW = 0.2
OFFSET_MIN_KPA = 0.1
#: The steepest zero drift a hold at rest may show: the load_offset effect's bound on its
#: drift (plyfit/diagnose/effects/load_offset.py), kPa/min.
DRIFT_MAX_KPA_PER_MIN = 20.0


def _ramp_d(t, v, t0, tr):
    u = np.maximum(t - t0, 0.0)
    if tr <= 0:
        return v * u
    return v * (u - tr * (-np.expm1(-u / tr)))


def _slope_mm_s(t, d):
    lo, hi = 0.1 * d[-1], 0.9 * d[-1]
    sel = (d >= lo) & (d <= hi)
    if sel.sum() < 5:
        return float(d[-1] / t[-1])
    return float(np.polyfit(t[sel], d[sel], 1)[0])


def _resolution_mm(d):
    steps = np.abs(np.diff(d))
    steps = steps[steps > 0]
    return float(np.min(steps)) if steps.size else 0.0


def fit_ramp(rec) -> dict | None:
    """Ramp fit of one recording's start (module docstring); None when too few samples."""
    t = np.asarray(rec.time_s, float)
    d = np.asarray(rec.displacement_mm, float)
    if t.size < 20 or d[-1] <= 0:
        return None
    v = _slope_mm_s(t, d)
    if v <= 0:
        return None
    sel = d <= RAMP_WINDOW * d[-1]
    if sel.sum() < 10:
        sel = np.arange(t.size) < 10
    ts, ds = t[sel], d[sel]
    dt = float(np.median(np.diff(t)))

    def res_lin(p):
        return ds - _ramp_d(ts, v, p[0], 0.0)

    def res_ramp(p):
        return ds - _ramp_d(ts, v, p[0], p[1])

    lin = least_squares(res_lin, [0.0], bounds=([-10 * dt], [ts[-1]]))
    span = max(ts[-1], dt)
    best = None
    for tr0 in (dt, 0.1 * span, 0.3 * span):
        sol = least_squares(res_ramp, [lin.x[0], tr0], bounds=([-10 * dt, 0.0], [ts[-1], 5 * span]))
        if best is None or sol.cost < best.cost:
            best = sol
    r = best.fun
    tau = integrated_autocorrelation_time(r)
    n_eff = r.size / tau
    s2 = 2 * best.cost / max(r.size - 2, 1)
    se = float("nan")
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * s2 * tau
        se = float(math.sqrt(max(cov[1, 1], 0.0)))
    except np.linalg.LinAlgError:
        pass
    S0, S1 = 2 * lin.cost, 2 * best.cost
    return {"file": rec.source, "rate_mm_min": float(rec.rate_mm_min), "v_mm_s": v, "t0_s": float(best.x[0]),
            "ramp_time_s": float(best.x[1]), "se_s": se, "dt_s": dt, "n_eff": float(n_eff),
            "rss_linear": float(S0), "rss_ramp": float(S1), "resolution_mm": _resolution_mm(d),
            "ts": ts, "ds": ds, "t0_linear_s": float(lin.x[0])}


def _pooled(values: np.ndarray, ses: np.ndarray) -> tuple[float, float, float]:
    """Mean, and a 95 % interval from the spread of the values (Student-t; n = 1: its own se)."""
    values = np.asarray(values, float)
    n = values.size
    m = float(np.mean(values))
    if n >= 2:
        se = float(np.std(values, ddof=1) / math.sqrt(n))
        within = float(math.sqrt(np.nanmean(np.square(ses)) / n)) if np.any(np.isfinite(ses)) else 0.0
        se = max(se, within)
        q = float(_stats.t.ppf(0.975, n - 1))
    else:
        se = float(ses[0]) if np.isfinite(ses[0]) else float("inf")
        q = 1.96
    return m, m - q * se, m + q * se


def check_actuator_ramp(recordings: Sequence) -> dict | None:
    fits = [f for f in (fit_ramp(r) for r in recordings) if f is not None]
    if not fits:
        return None
    tr = np.array([f["ramp_time_s"] for f in fits])
    se = np.array([f["se_s"] for f in fits])
    m, lo, hi = _pooled(tr, se)
    vmax = max(f["v_mm_s"] for f in fits)
    res = max(f["resolution_mm"] for f in fits) or 1e-3
    dt = float(np.median([f["dt_s"] for f in fits]))
    daic = float(sum(f["n_eff"] * math.log(max(f["rss_ramp"], 1e-300) / max(f["rss_linear"], 1e-300)) + 2.0
                     for f in fits))
    found = bool(lo > 0 and vmax * m > 5 * res and m > 2 * dt)
    # leave one recording out: predict its start with the others' pooled t_r (only t0 refitted)
    before, after = [], []
    for k, f in enumerate(fits):
        others = np.delete(tr, k)
        tr_k = float(np.mean(others)) if others.size else 0.0
        ts, ds, v = f["ts"], f["ds"], f["v_mm_s"]
        for t_r, acc in ((0.0, before), (tr_k, after)):
            sol = least_squares(lambda p: ds - _ramp_d(ts, v, p[0], t_r), [f["t0_linear_s"]])
            acc.append(float(np.sqrt(np.mean(sol.fun ** 2))))
    out = {"effect": "actuator_ramp", "found": found,
           "parameters": {"ramp_time_s": {"value": m, "ci95": [lo, hi]}},
           "evidence": {"delta_aic_eff": daic, "held_out_rmse_before": float(np.sqrt(np.mean(np.square(before)))),
                        "held_out_rmse_after": float(np.sqrt(np.mean(np.square(after)))), "unit": "mm",
                        "source": "recordings: d(t) at the start of motion",
                        "lag_at_fastest_rate_mm": vmax * m, "displacement_resolution_mm": res,
                        "sampling_interval_s": dt},
           "per_recording": [{"file": f["file"], "rate_mm_min": f["rate_mm_min"],
                              "ramp_time_s": f["ramp_time_s"], "stderr_s": f["se_s"]} for f in fits]}
    return out


def _hold(rec):
    """(time, stress) of the earliest 75 % of a recording's samples before motion (the last
    samples before the detected start may already carry load: motion is detected only once
    d exceeds the noise), or None when there are fewer than 5."""
    pre = getattr(rec, "pre_motion", None)
    if not pre or len(pre.get("shear_stress_kPa", ())) < 5:
        return None
    y = np.asarray(pre["shear_stress_kPa"], float)
    t = np.asarray(pre.get("time_s", np.arange(y.size)), float)
    k = max(5, int(0.75 * y.size))
    return t[:k], y[:k]


def hold_at_rest(rec) -> dict | None:
    """Whether a recording's samples before motion are at rest (module docstring): not at
    rest when the 95 % interval of the stress trend over the hold (least squares, standard
    error from the effective sample size) lies wholly beyond the steepest load-cell drift of
    the catalogue (:data:`DRIFT_MAX_KPA_PER_MIN`). None without such samples."""
    h = _hold(rec)
    if h is None:
        return None
    t, y = h
    span = float(t[-1] - t[0])
    if not span > 0:
        return {"at_rest": True, "trend_kPa_per_min": 0.0, "t": 0.0}
    b, c = np.polyfit(t, y, 1)
    r = y - (b * t + c)
    tau = integrated_autocorrelation_time(r)
    n_eff = max(y.size / tau, 3.0)
    s2 = float(r @ r) / max(y.size - 2, 1)
    se = math.sqrt(s2 * tau / float(np.sum((t - t.mean()) ** 2)))
    q = float(_stats.t.ppf(0.975, max(n_eff - 2.0, 1.0)))
    # not at rest: the trend's 95 % interval lies wholly beyond the steepest drift at rest
    lower = (abs(b) - q * se) * 60.0
    return {"at_rest": not lower > DRIFT_MAX_KPA_PER_MIN, "trend_kPa_per_min": float(b * 60.0),
            "trend_lower_bound_kPa_per_min": float(lower)}


def check_load_offset(recordings: Sequence) -> dict | None:
    rows, moving = [], []
    for r in recordings:
        h = _hold(r)
        if h is None:
            continue
        rest = hold_at_rest(r)
        if not rest["at_rest"]:
            # the stress rises before the detected start of motion: the ply is already
            # moving (e.g. inside an actuator's start-up), so these samples do not measure the
            # load-cell zero
            moving.append({"file": r.source, "trend_kPa_per_min": rest["trend_kPa_per_min"]})
            continue
        y = h[1]
        m = float(np.mean(y))
        tau = integrated_autocorrelation_time(y - m)
        se = float(np.std(y, ddof=1) * math.sqrt(tau / y.size))
        rows.append({"file": r.source, "mean_kPa": m, "stderr_kPa": se, "n": int(y.size),
                     "n_eff": float(y.size / tau), "y": y})
    if not rows:
        return None
    means = np.array([x["mean_kPa"] for x in rows])
    ses = np.array([x["stderr_kPa"] for x in rows])
    m, lo, hi = _pooled(means, ses)
    daic = 0.0
    for x in rows:
        S0 = float(x["y"] @ x["y"])
        S1 = float(np.sum((x["y"] - m) ** 2))
        daic += x["n_eff"] * math.log(max(S1, 1e-300) / max(S0, 1e-300))
    daic += 2.0
    before = np.sqrt(np.mean(means ** 2))
    loo = [means[k] - np.mean(np.delete(means, k)) for k in range(means.size)] if means.size > 1 else [means[0]]
    after = float(np.sqrt(np.mean(np.square(loo))))
    found = bool((lo > 0 or hi < 0) and abs(m) >= OFFSET_MIN_KPA)
    return {"effect": "load_offset", "found": found,
            "parameters": {"offset_kPa": {"value": m, "ci95": [lo, hi]}},
            "evidence": {"delta_aic_eff": float(daic), "held_out_rmse_before": float(before),
                         "held_out_rmse_after": after, "unit": "kPa",
                         "source": "recordings: stress logged before the ply moves",
                         **({"holds_not_at_rest": moving} if moving else {})},
            "per_recording": [{k: v for k, v in x.items() if k != "y"} for x in rows]}


def run_checks(recordings: Sequence) -> list[dict]:
    """All checks that could run (each with ``found`` True/False)."""
    out = []
    for check in (check_actuator_ramp, check_load_offset):
        res = check(recordings)
        if res is not None:
            out.append(res)
    return out

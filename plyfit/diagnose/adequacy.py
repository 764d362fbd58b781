"""Model adequacy beside the rate x phase map: is what is left in the residual noise?

The map (:mod:`plyfit.diagnose.locate`) averages residuals per cell, so a misfit with zero
mean in every cell -- an oscillation, stick-slip -- averages away, and a small misfit that is
consistent over many cells never makes one cell significant. Two tests see those, each with
its noise level measured from the data themselves:

1. **Structure along displacement (spectral).** After the peak phase, each recording's
   residual on its grid (uniform in displacement) is detrended (running mean over
   :data:`TREND_MM`, what the map judges) and tapered (Hann); its periodogram is taken at
   displacement frequencies from 1/:data:`PERIOD_MAX_MM` to 1/:data:`PERIOD_MIN_MM`. The
   noise background of each periodogram is the recording's own: a running median over
   frequency (robust to a narrow peak; the median of chi^2_2/2 is ln 2 of its mean), so
   coloured tester noise (AR(1), AR(2) pick-up) sets its own level. The ratios R_i(f) are
   Exp(1) under "noise only"; pooled over the recordings at each frequency, sum_i R_i(f) is
   Gamma(N, 1). Significant when its upper tail probability, Bonferroni-corrected over the
   independent frequencies of the band, is below :data:`ALPHA_SPECTRAL`, when the peak is
   supported at two or more rates (R > :data:`SUPPORT_RATIO` in recordings of at least two
   rate groups: a noise peak fixed in *time* falls at another displacement frequency at each
   rate) and when its amplitude is at least :data:`AMPLITUDE_NOISE_RATIO` times the noise
   s.d. of the measured curves and :data:`RELEVANT_FRACTION` of their stress level (practical
   relevance, like the map's 2 % of a cell's level: on clean series a red noise spectrum left
   ratios of a few at the low end of the band, as 0.15 kPa "oscillations" on 30 kPa curves).
   Reported: period, amplitude, the rates where it shows, where it starts (its envelope first
   reaching half its maximum).
2. **Consistent small misfit (omnibus).** Q = sum z^2 over the cells of the map (the cells'
   z are standardised on the fixed yardstick: noise from each curve's fast part and
   autocorrelation, specimen scatter from replicates, the card's h(x) realisation error).
   The cells are correlated under "no misfit" (:mod:`plyfit.diagnose.locate`, correlation
   between cells: a specimen's deviation moves all its phases, the model's own h(x) error
   moves all cells in a few patterns), so Q is not chi^2 on the number of cells: with R the
   cells' correlation matrix, Q ~ c chi^2_nu with c = tr(R^2)/tr(R) and nu = tr(R)^2/tr(R^2)
   (Satterthwaite: mean and variance of Q matched; nu is the effective number of independent
   cells, ``effective_dof``, typically 4 of 23 with the h(x) bootstrap). Significant when
   its tail probability is below :data:`ALPHA_OMNIBUS` and the cells with |z| >= 2 lean one
   way in one phase at two or more rates. Those cells are then the flagged cells of the
   selection. Counting the 23 cells as independent (as before) read the slow, replicate-
   consistent residual of clean series as structure: 2 of the 3 false alarms on 74 clean
   series of the power study (sum z^2 of 51-60 on 23 cells, p < 1e-3 as independent,
   p = 0.03-0.06 with nu = 4-5).

The noise levels used are reported with the test (``noise``): per recording the s.d. of the
fast part of the *measured* curve (a running-median residual, model-free), the s.d. of the
samples before motion where the file has them, and the relative specimen scatter from the
replicates (the map's yardstick).

Thresholds: family levels of 1 % each, so that together with the map's 5 % Bonferroni
family the false-alarm rate on clean series stays near 5 %; measured on the independent
generator's clean series (tests/blind/README.md).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy import special, stats

TREND_MM = 1.0
PERIOD_MIN_MM = 0.12
PERIOD_MAX_MM = 1.2
MEDIAN_WIDTH = 15
SUPPORT_RATIO = 4.0
ALPHA_SPECTRAL = 0.01
ALPHA_OMNIBUS = 0.01
AMPLITUDE_NOISE_RATIO = 2.0
RELEVANT_FRACTION = 0.01
MEMBER_Z = 2.0


def _running(x: np.ndarray, k: int, how: str = "mean") -> np.ndarray:
    if x.size < k:
        return np.full(x.size, np.mean(x) if how == "mean" else np.median(x))
    pad = np.concatenate([np.full(k // 2, x[0]), x, np.full(k - 1 - k // 2, x[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, k)
    return np.median(win, axis=1) if how == "median" else win.mean(axis=1)


def measured_noise_kPa(measured_kPa: np.ndarray) -> float:
    """s.d. of the fast part of a measured curve on its grid (minus a 7-bin running median)."""
    y = np.asarray(measured_kPa, float)
    fast = y - _running(y, 7, "median")
    return float(1.4826 * np.median(np.abs(fast - np.median(fast))))


def _segment(locator, i):
    """Grid indices of recording ``i`` after its peak phase (the sliding regime)."""
    ph = locator.phases[i]
    keep = ph.masks["decay"] | ph.masks["steady"] | ph.masks["late"]
    idx = np.nonzero(keep)[0]
    return idx


def spectral_test(locator, model: Sequence[np.ndarray]) -> dict:
    """Test 1 of the module docstring on the residuals of ``model``."""
    recs = []
    for i in locator.active:
        g = locator.grids[i]
        idx = _segment(locator, i)
        if idx.size < 24:
            continue
        x = np.asarray(g.displacement_mm, float)[idx]
        e = (g.measured_kPa - np.asarray(model[i], float))[idx]
        dx = float(np.median(np.diff(x)))
        if not dx > 0:
            continue
        k = max(3, int(round(TREND_MM / dx)) | 1)
        fast = e - _running(e, k)
        recs.append((i, x, fast, float(x[-1] - x[0]), measured_noise_kPa(g.measured_kPa[idx]),
                     float(np.mean(np.abs(g.measured_kPa[idx])))))
    if len(recs) < 2:
        return {"tested": False, "significant": False, "reason": "fewer than two curves with a sliding regime"}
    L = float(np.median([r[3] for r in recs]))
    f_lo, f_hi = 1.0 / PERIOD_MAX_MM, 1.0 / PERIOD_MIN_MM
    df = 1.0 / (2.0 * L)                                   # 2x oversampled
    freqs = np.arange(f_lo, f_hi + 0.5 * df, df)
    R = np.zeros((len(recs), freqs.size))
    amp = np.zeros((len(recs), freqs.size))
    for a, (i, x, fast, span, _, _) in enumerate(recs):
        w = np.hanning(x.size + 2)[1:-1]
        ph = np.exp(-2j * np.pi * np.outer(freqs, x - x[0]))
        F = ph @ (w * fast)
        P = np.abs(F) ** 2 / float(w @ w)
        # background: running median of the recording's own periodogram (ln 2: median of Exp(1))
        bg = _running(P, MEDIAN_WIDTH, "median") / math.log(2.0)
        R[a] = P / np.maximum(bg, 1e-300)
        # amplitude of a sinusoid with that periodogram ordinate (above the background)
        amp[a] = 2.0 * np.sqrt(np.maximum(P - bg, 0.0) * float(w @ w)) / float(w.sum())
    n = len(recs)
    S = R.sum(axis=0)
    p = special.gammaincc(n, S)                            # P(Gamma(n, 1) > S)
    n_indep = max(1.0, (f_hi - f_lo) * L)
    p_adj = np.minimum(p * n_indep, 1.0)
    k = int(np.argmin(p_adj))
    f_star = float(freqs[k])
    rates = [locator.recordings[r[0]].rate_mm_min for r in recs]
    support = sorted({round(rates[a], 6) for a in range(n) if R[a, k] > SUPPORT_RATIO})
    amplitude = float(np.median([amp[a, k] for a in range(n) if R[a, k] > SUPPORT_RATIO])) if support else 0.0
    noise = float(np.median([r[4] for r in recs]))
    level = float(np.median([recs[a][5] for a in range(n) if R[a, k] > SUPPORT_RATIO])) if support else 0.0
    significant = bool(p_adj[k] < ALPHA_SPECTRAL and len(support) >= 2
                       and amplitude >= AMPLITUDE_NOISE_RATIO * noise and amplitude >= RELEVANT_FRACTION * level)
    out = {"tested": True, "significant": significant, "p_value": float(p_adj[k]),
           "period_mm": 1.0 / f_star, "amplitude_kPa": amplitude, "rates_mm_min": support,
           "pooled_ratio": float(S[k] / n), "n_curves": n, "noise_kPa": noise, "level_kPa": level,
           "band_mm": [PERIOD_MIN_MM, PERIOD_MAX_MM]}
    if support:
        out["starts_at_mm"] = _onset(recs, R[:, k], f_star)
    return out


def _onset(recs, ratios, f) -> float:
    """Where the oscillation at ``f`` starts: its demodulated envelope (smoothed over one
    period) first reaching half its maximum, median over the curves that show it."""
    starts = []
    for (i, x, fast, span, _, _), r in zip(recs, ratios):
        if r <= SUPPORT_RATIO:
            continue
        z = fast * np.exp(-2j * np.pi * f * x)
        dx = float(np.median(np.diff(x)))
        k = max(3, int(round(1.0 / (f * dx))))
        env = np.abs(_running(z.real, k) + 1j * _running(z.imag, k))
        above = np.nonzero(env >= 0.5 * env.max())[0]
        if above.size:
            starts.append(float(x[above[0]]))
    return float(np.median(starts)) if starts else float("nan")


def effective_chi2(R, n: int) -> tuple[float, float]:
    """(c, nu) of the Satterthwaite approximation sum z^2 ~ c chi^2_nu for z ~ N(0, R):
    c = tr(R^2)/tr(R), nu = tr(R)^2/tr(R^2) (the first two moments matched); (1, n) when
    the cells are independent or R is unknown."""
    if R is None or np.size(R) == 0 or np.shape(R) != (n, n):
        return 1.0, float(n)
    R = np.asarray(R, float)
    tr, tr2 = float(np.trace(R)), float(np.sum(R * R.T))
    if not (tr > 0 and tr2 > 0):
        return 1.0, float(n)
    return tr2 / tr, tr * tr / tr2


def omnibus_test(mp) -> dict:
    """Test 2 of the module docstring on a mismatch map."""
    z = np.array([c.z for c in mp.cells], float)
    if z.size == 0:
        return {"tested": False, "significant": False}
    chi2 = float(np.sum(z * z))
    scale, dof = effective_chi2(mp.info.get("z_corr"), z.size)
    p = float(stats.chi2.sf(chi2 / scale, dof))
    members = []
    by_phase: dict[str, list] = {}
    for c in mp.cells:
        if abs(c.z) >= MEMBER_Z:
            by_phase.setdefault(c.phase, []).append(c)
    for ph, cs in by_phase.items():
        for sign in (1.0, -1.0):
            same = [c for c in cs if np.sign(c.z) == sign]
            if len({round(c.rate_mm_min, 6) for c in same}) >= 2:
                members += same
    return {"tested": True, "significant": bool(p < ALPHA_OMNIBUS and members), "p_value": p,
            "chi2": chi2, "dof": int(z.size), "effective_dof": dof, "scale": scale,
            "cells": [{"rate_mm_min": round(c.rate_mm_min, 6), "phase": c.phase,
                       "mean_residual_kPa": round(c.mean_residual_kPa, 4), "z": round(c.z, 3)}
                      for c in sorted(members, key=lambda c: -abs(c.z))],
            "keys": [(c.rate_mm_min, c.phase) for c in members]}


def noise_report(locator) -> dict:
    """The noise levels measured from the data (module docstring)."""
    per = []
    for i in locator.active:
        r = locator.recordings[i]
        row = {"file": r.source, "rate_mm_min": r.rate_mm_min,
               "fast_part_sd_kPa": round(measured_noise_kPa(locator.grids[i].measured_kPa), 4)}
        pre = getattr(r, "pre_motion", None)
        if pre and len(pre.get("shear_stress_kPa", ())) >= 5:
            row["pre_motion_sd_kPa"] = round(float(np.std(pre["shear_stress_kPa"], ddof=1)), 4)
        per.append(row)
    return {"per_recording": per}


def assess(locator, model, mp) -> dict:
    """Both tests on ``model`` with its map ``mp``; ``adequate`` when neither is significant."""
    spec = spectral_test(locator, model)
    omni = omnibus_test(mp)
    return {"adequate": not (spec["significant"] or omni["significant"]), "spectral": spec,
            "omnibus": {k: v for k, v in omni.items() if k != "keys"}, "_omnibus_keys": omni.get("keys", []),
            "thresholds": {"alpha_spectral": ALPHA_SPECTRAL, "alpha_omnibus": ALPHA_OMNIBUS,
                           "support_ratio": SUPPORT_RATIO, "amplitude_noise_ratio": AMPLITUDE_NOISE_RATIO,
                           "relevant_fraction": RELEVANT_FRACTION,
                           "period_band_mm": [PERIOD_MIN_MM, PERIOD_MAX_MM], "trend_mm": TREND_MM}}


def describe(adequacy: dict, mp) -> dict:
    """The ``unexplained`` description: where the residual structure starts, its size, periodic
    or not (and the period), which rates."""
    spec = adequacy["spectral"]
    if spec.get("significant"):
        return {"kind": "periodic", "period_mm": round(spec["period_mm"], 4),
                "amplitude_kPa": round(spec["amplitude_kPa"], 3),
                "starts_at_mm": round(spec.get("starts_at_mm", float("nan")), 3),
                "rates_mm_min": spec["rates_mm_min"],
                "note": (f"an oscillation of about {spec['amplitude_kPa']:.2g} kPa with a period of "
                         f"{spec['period_mm']:.2g} mm in displacement, from about "
                         f"{spec.get('starts_at_mm', float('nan')):.2g} mm on, at "
                         f"{', '.join(f'{r:g}' for r in spec['rates_mm_min'])} mm/min (e.g. stick-slip); "
                         "it averages out in the rate x phase cells")}
    cells = [c for c in mp.cells if c.significant] or []
    if not cells:
        keys = {(round(k[0], 6), k[1]) for k in adequacy.get("_omnibus_keys", [])}
        cells = [c for c in mp.cells if (round(c.rate_mm_min, 6), c.phase) in keys]
    if not cells:
        return {}
    order = ["start-up", "peak", "decay", "steady", "late"]
    first = min(cells, key=lambda c: order.index(c.phase))
    return {"kind": "not periodic",
            "starts_in_phase": first.phase,
            "largest_kPa": round(max(abs(c.mean_residual_kPa) for c in cells), 3),
            "sign": "measured above the model" if np.mean([c.mean_residual_kPa for c in cells]) > 0
            else "measured below the model",
            "rates_mm_min": sorted({round(c.rate_mm_min, 6) for c in cells}),
            "phases": sorted({c.phase for c in cells}, key=order.index)}

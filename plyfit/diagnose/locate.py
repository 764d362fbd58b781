"""Locate model-data mismatch: phases of each measured curve, per-curve features and the
rate x phase map of standardised mean residuals.

Phases (taken from the *measured* curve on its fit grid, smoothed by a 5-bin running median,
and then fixed for every model compared). tau_p is the maximum within the first half of the
travel (the paper's peaks lie within the first 1.5 mm of 5), tau_inf the mean of the last
15 % of the travel, and the peak is *pronounced* when tau_p - tau_inf > 5 % of tau_p:

* ``start-up``: from the start to where the stress first reaches 65 % of tau_p;
* ``peak``: from there until the stress has fallen by a quarter of the drop tau_p - tau_inf
  after the maximum (without a pronounced peak: until as far past the first approach to
  98 % of tau_p as that point is past the 65 % point);
* ``decay``: from there until three quarters of the drop are done, but not beyond 70 % of
  the travel (empty without a pronounced peak);
* ``steady``: from there to the last 15 % of the travel;
* ``late``: the last 15 % of the travel (the end of the test).

Significance of a cell (rate group g, phase c) -- decided here, see also the README:

* m_ic: mean residual (measured - model, kPa) of recording i over the cell's bins.
* Noise of m_ic: the recording's residual with its slow part removed (a 9-bin running mean),
  its s.d. s_i and integrated autocorrelation time tau_i (Geyer's initial positive
  sequence, :func:`plyfit.fit.uncertainty.integrated_autocorrelation_time`):
  se_ic^2 = s_i^2 tau_i / n_ic -- the effective sample size n_ic/tau_i, not n_ic.
* Specimen scatter: the slow part of a residual is not noise but specimen-to-specimen
  variation (another h(x), scatter of G), the same size whatever the model. It is measured
  from replicates: for every rate with >= 2 recordings, the variance of m_ic between them
  minus the mean noise variance, relative to the cell's stress level, pooled over rates
  (weighted by degrees of freedom) per phase, and shrunk towards a prior of 3 % with the
  weight of 6 degrees of freedom (three replicates at each of three rates give only 6, and a
  scatter estimate that is small by chance made clean series look misfit):
  cv_c^2 = (sum dof v/L^2 + 6 (0.03)^2) / (dof + 6). Without any replicates, cv_c = 3 %
  (an assumption, stated in the output).
* The model's own realisation error: the card's h(x) is one finite sample of the interlayer,
  so the model differs from the population's mean response even when its physics is right.
  Its size per cell, v_gc, comes from a block bootstrap of the card's h(x)
  (:func:`realisation_variance`): the model is re-evaluated with resampled h(x) at the fitted
  parameters, the part a refit of the free parameters would absorb (the span of the fit's
  Jacobian) is projected out, and the variance of the cell means over the resamples is
  taken. The replicate scatter cv_c^2 L^2 is a second estimate of the same quantity (the
  card's h(x) as one more specimen); the larger of the two is used.
* var(M_gc) = cv_c^2 L_gc^2 / n_g + max(cv_c^2 L_gc^2, v_gc) + mean_i(se_ic^2) / n_g and
  z_gc = M_gc / sqrt(var), with M_gc the mean of m_ic over the n_g replicates and L_gc the
  cell's mean stress level.
* Phase rows: the same phase at all rates, sum of M_gc over rates; specimen scatter and
  noise add independently, the model's own realisation error with the correlation between
  rates that the h(x) bootstrap shows. A consistent misfit of one phase at every rate (a
  contact area that shrinks, a drift) is seen here before any single cell is significant.
* A cell is significant when |z| exceeds the Bonferroni-corrected two-sided 5 % normal
  quantile over all cells and rows of the map and the mean residual is at least 2 % of the
  cell's level (practical relevance); a row likewise. The cells of a significant row that
  lean the same way (|z| >= 1) are flagged with it. A cell resting on a single recording
  (40 and 60 mm/min in the usual plan) is flagged on its own only when its phase row leans
  the same way with |z_row| >= 2: one specimen can be an outlier (in the calibration runs a
  single 40 mm/min start-up was 25 % stiffer than its neighbours), and an effect of the
  catalogue shows at more than one rate.
* Correlation between cells (for the omnibus test of :mod:`plyfit.diagnose.adequacy` and the
  flagged-cell test of the selection; ``MismatchMap.info["z_corr"]``): the cells of a map
  are not independent pieces of evidence. A specimen's deviation (its level, its own h(x))
  moves all phases of its curve -- the correlation between phases is measured from the
  replicates' deviations from their rate's mean (pooled over rates, shrunk towards the h(x)
  bootstrap's correlation between the phases of one rate with the weight of 6 degrees of
  freedom; ``MismatchMap.phase_corr``, fixed with the yardstick) -- and the model's own
  realisation error is one h(x) for every cell: its correlation between all cells is the
  bootstrap's. Noise is independent between cells (disjoint bins). The residual of a
  baseline fit to clean series wanders slowly along each curve (lag-one autocorrelation
  0.85-0.97 on the 160-bin grid) and alike in replicates (their residual curves correlate
  0.9-0.95 at 25 mm/min); that is the specimens' h(x) and scatter against the card's h(x),
  not the tester: with the tester noise switched off entirely the same series gave the same
  sum of z^2 (58 against 60 on 23 cells).

Calibration (``python tests/blind/run_blind.py``): on clean synthetic series (specimen
h(x) realisations, scatter of G and k_min, tester noise) the largest |z| stays well below
the critical value; the catalogue effects at the blind suite's sizes exceed it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import stats as _stats

from ..fit.grid import rate_groups
from ..fit.uncertainty import integrated_autocorrelation_time

PHASES = ("start-up", "peak", "decay", "steady", "late")
STARTUP_FRACTION = 0.65
LATE_FRACTION = 0.15
DECAY_CAP = 0.70
MIN_BINS = 3
DEFAULT_CV = 0.03
PRIOR_DOF = 6
RELEVANT_FRACTION = 0.02
FAMILY_ALPHA = 0.05
ROW_MEMBER_Z = 1.0
ROW_SUPPORT_Z = 2.0


def _running(x: np.ndarray, k: int, how: str) -> np.ndarray:
    if x.size < k:
        return x.copy()
    pad = np.concatenate([np.full(k // 2, x[0]), x, np.full(k - 1 - k // 2, x[-1])])
    win = np.lib.stride_tricks.sliding_window_view(pad, k)
    return np.median(win, axis=1) if how == "median" else win.mean(axis=1)


@dataclass
class Phases:
    """Bin masks of the five phases for one curve, and the landmarks they come from."""

    masks: dict[str, np.ndarray]
    tau_p_kPa: float
    d_p_mm: float
    tau_inf_kPa: float
    pronounced_peak: bool
    bounds_mm: dict[str, tuple[float, float]]


def phases_of(displacement_mm: np.ndarray, measured_kPa: np.ndarray) -> Phases:
    """The phases of one measured curve on its grid (module docstring)."""
    d = np.asarray(displacement_mm, float)
    y = _running(np.asarray(measured_kPa, float), 5, "median")
    n = d.size
    idx = np.arange(n)
    span = d[-1] - d[0]
    late = d >= d[-1] - LATE_FRACTION * span
    search = (d <= d[0] + 0.5 * span) & ~late
    if not search.any():
        search = ~late if (~late).any() else np.ones(n, bool)
    kp = int(np.argmax(np.where(search, y, -np.inf)))
    tau_p = float(y[kp])
    tau_inf = float(np.mean(y[late])) if late.any() else float(y[-1])
    drop = tau_p - tau_inf
    pronounced = drop > 0.05 * abs(tau_p)
    above = np.nonzero(y[: kp + 1] >= STARTUP_FRACTION * tau_p)[0]
    k65 = int(above[0]) if above.size else kp
    if pronounced:
        after = np.nonzero((idx > kp) & (y <= tau_p - 0.25 * drop))[0]
        k_peak_end = int(after[0]) if after.size else n
        after = np.nonzero((idx > kp) & (y <= tau_p - 0.75 * drop))[0]
        k_decay_end = int(after[0]) if after.size else n
        k_cap = int(np.searchsorted(d, d[0] + DECAY_CAP * span))
        k_decay_end = max(min(k_decay_end, k_cap), k_peak_end)
    else:
        near = np.nonzero(y[: kp + 1] >= 0.98 * tau_p)[0]
        k98 = int(near[0]) if near.size else kp
        k_peak_end = min(n, k98 + max(k98 - k65, MIN_BINS) + 1)
        k_decay_end = k_peak_end
    masks = {
        "start-up": idx < k65,
        "peak": (idx >= k65) & (idx < k_peak_end),
        "decay": (idx >= k_peak_end) & (idx < k_decay_end),
        "steady": (idx >= k_decay_end),
        "late": late.copy(),
    }
    for k in ("start-up", "peak", "decay", "steady"):
        masks[k] &= ~late
    bounds = {k: ((float(d[m].min()), float(d[m].max())) if m.any() else (float("nan"),) * 2)
              for k, m in masks.items()}
    return Phases(masks, tau_p, float(d[kp]), tau_inf, bool(pronounced), bounds)


# --- per-curve features ---------------------------------------------------------------------------

FEATURES = ("startup_slope_kPa_per_mm", "tau_p_kPa", "d_p_mm", "decay_length_mm",
            "tau_inf_kPa", "late_slope_kPa_per_mm")


def features_of(displacement_mm, stress_kPa) -> dict[str, float]:
    """Start-up slope (10-50 % of tau_p), tau_p, d at the peak, decay length (peak to 63 % of
    the drop), tau_inf and the slope of the late window, for one curve on its grid."""
    d = np.asarray(displacement_mm, float)
    y = _running(np.asarray(stress_kPa, float), 5, "median")
    ph = phases_of(d, stress_kPa)
    kp = int(np.argmin(np.abs(d - ph.d_p_mm)))
    sel = (y >= 0.1 * ph.tau_p_kPa) & (y <= 0.5 * ph.tau_p_kPa) & (np.arange(d.size) <= kp)
    slope = float(np.polyfit(d[sel], y[sel], 1)[0]) if sel.sum() >= 2 else float("nan")
    decay = float("nan")
    if ph.pronounced_peak:
        target = ph.tau_p_kPa - 0.632 * (ph.tau_p_kPa - ph.tau_inf_kPa)
        after = np.nonzero((np.arange(d.size) > kp) & (y <= target))[0]
        if after.size:
            decay = float(d[after[0]] - ph.d_p_mm)
    late = ph.masks["late"]
    ls = float(np.polyfit(d[late], np.asarray(stress_kPa, float)[late], 1)[0]) if late.sum() >= 3 else float("nan")
    return {"startup_slope_kPa_per_mm": slope, "tau_p_kPa": ph.tau_p_kPa, "d_p_mm": ph.d_p_mm,
            "decay_length_mm": decay, "tau_inf_kPa": ph.tau_inf_kPa, "late_slope_kPa_per_mm": ls}


# --- the map -------------------------------------------------------------------------------------

@dataclass
class Cell:
    rate_mm_min: float
    phase: str
    mean_residual_kPa: float
    z: float
    significant: bool
    level_kPa: float
    n_recordings: int
    n_bins: int
    se_kPa: float

    def as_dict(self) -> dict:
        return {"rate_mm_min": round(self.rate_mm_min, 6), "phase": self.phase,
                "mean_residual_kPa": round(self.mean_residual_kPa, 4), "z": round(self.z, 3),
                "significant": bool(self.significant)}


@dataclass
class MismatchMap:
    cells: list[Cell]
    z_critical: float
    cv: dict[str, float]
    cv_assumed: bool
    rates_mm_min: list[float]
    info: dict = field(default_factory=dict)
    #: Correlation between the phases of one specimen's deviation (replicates, module docstring).
    phase_corr: dict = field(default_factory=dict)

    def cell(self, rate: float, phase: str) -> Cell | None:
        for c in self.cells:
            if abs(c.rate_mm_min - rate) <= 1e-9 * max(1.0, rate) and c.phase == phase:
                return c
        return None

    @property
    def significant(self) -> list[Cell]:
        return [c for c in self.cells if c.significant]

    def keys(self, significant_only: bool = True) -> list[tuple[float, str]]:
        return [(c.rate_mm_min, c.phase) for c in self.cells if c.significant or not significant_only]

    def as_list(self, significant_only: bool = False) -> list[dict]:
        cells = self.significant if significant_only else self.cells
        return [c.as_dict() for c in sorted(cells, key=lambda c: -abs(c.z))]


def noise_of(residual_kPa: np.ndarray) -> tuple[float, float]:
    """(s.d., integrated autocorrelation time) of a residual's fast part (9-bin high-pass)."""
    r = np.asarray(residual_kPa, float)
    fast = r - _running(r, 9, "mean")
    return float(np.std(fast)), integrated_autocorrelation_time(fast)


class Locator:
    """Phases, groups and levels of a set of recordings (fixed), to map any model's residuals."""

    def __init__(self, recordings: Sequence, grids: Sequence, *, active: Sequence[int] | None = None):
        self.recordings = list(recordings)
        self.grids = list(grids)
        self.active = list(range(len(recordings))) if active is None else list(active)
        self.groups = rate_groups(self.recordings, self.active)
        self.phases = {i: phases_of(self.grids[i].displacement_mm, self.grids[i].measured_kPa)
                       for i in self.active}

    def group_rate(self, g: Sequence[int]) -> float:
        return float(np.mean([self.recordings[i].rate_mm_min for i in g]))

    def cell_means(self, model: Sequence[np.ndarray]):
        """m[i][phase], se2[i][phase], n[i][phase], level[i][phase] for the given model."""
        m, se2, nb, lev = {}, {}, {}, {}
        for i in self.active:
            g = self.grids[i]
            e = g.measured_kPa - np.asarray(model[i], float)
            s, tau = noise_of(e)
            m[i], se2[i], nb[i], lev[i] = {}, {}, {}, {}
            for ph, mask in self.phases[i].masks.items():
                k = int(mask.sum())
                if k < MIN_BINS:
                    continue
                m[i][ph] = float(np.mean(e[mask]))
                se2[i][ph] = s * s * min(tau, k) / k
                nb[i][ph] = k
                lev[i][ph] = float(np.mean(np.abs(g.measured_kPa[mask])))
        return m, se2, nb, lev

    def specimen_cv(self, m, se2, lev) -> tuple[dict[str, float], bool]:
        """Pooled relative specimen scatter per phase from replicate groups (module docstring)."""
        cv, assumed = {}, True
        for ph in PHASES:
            num, dof = 0.0, 0
            for g in self.groups:
                vals = [(m[i][ph], se2[i][ph], lev[i][ph]) for i in g if ph in m[i]]
                if len(vals) < 2:
                    continue
                mm = np.array([v[0] for v in vals])
                v_spec = max(float(np.var(mm, ddof=1)) - float(np.mean([v[1] for v in vals])), 0.0)
                level = float(np.mean([v[2] for v in vals]))
                if level <= 0:
                    continue
                num += (len(vals) - 1) * v_spec / level ** 2
                dof += len(vals) - 1
            if dof > 0:
                # shrunk towards the prior DEFAULT_CV with PRIOR_DOF degrees of freedom: from
                # three replicates per rate the estimate has a handful of degrees of freedom,
                # and an estimate that is small by chance made the z of clean series 2x too large
                cv[ph] = float(np.sqrt((num + PRIOR_DOF * DEFAULT_CV ** 2) / (dof + PRIOR_DOF)))
                assumed = False
            else:
                cv[ph] = DEFAULT_CV
        if not assumed:  # a phase without replicates takes the median of the others
            known = [v for ph, v in cv.items()]
            for ph in PHASES:
                cv.setdefault(ph, float(np.median(known)))
        return cv, assumed

    def specimen_phase_corr(self, m, lev, prior: dict | None = None) -> dict:
        """Correlation between phases of one specimen's deviation from its replicates' mean
        (module docstring, omnibus correlation): pooled over the rate groups with >= 2
        recordings (relative to the cells' level), shrunk towards ``prior`` (the h(x)
        bootstrap's correlation between the phases of one rate; 1 where it is unknown: a
        specimen's level scatter moves all its phases together) with PRIOR_DOF degrees of
        freedom. Returns {(phase_a, phase_b): rho} for a != b."""
        prior = prior or {}
        out = {}
        for a_i, pa in enumerate(PHASES):
            for pb in PHASES[a_i + 1:]:
                sab = saa = sbb = 0.0
                dof = 0
                for g in self.groups:
                    rows = [i for i in g if pa in m[i] and pb in m[i]]
                    if len(rows) < 2:
                        continue
                    da = np.array([m[i][pa] / lev[i][pa] for i in rows])
                    db = np.array([m[i][pb] / lev[i][pb] for i in rows])
                    da, db = da - da.mean(), db - db.mean()
                    sab += float(da @ db)
                    saa += float(da @ da)
                    sbb += float(db @ db)
                    dof += len(rows) - 1
                r0 = float(prior.get((pa, pb), 1.0))
                rho = sab / math.sqrt(saa * sbb) if dof > 0 and saa > 0 and sbb > 0 else r0
                rho = (dof * rho + PRIOR_DOF * r0) / (dof + PRIOR_DOF)
                out[(pa, pb)] = out[(pb, pa)] = float(np.clip(rho, -1.0, 1.0))
        return out

    def map(self, model: Sequence[np.ndarray], *, cv: dict[str, float] | None = None,
            realisation: dict | None = None, cv_assumed: bool = False,
            phase_corr: dict | None = None) -> MismatchMap:
        """The rate x phase map of ``model`` (predictions on the grids, one per recording).

        ``cv`` and ``realisation`` (:func:`realisation_variance`: variance per (rate, phase)
        cell and, per phase, the correlation between rates) fix the yardstick -- measured
        once for the baseline and kept for every model compared, so that no model is judged
        on a yardstick of its own.
        """
        m, se2, nb, lev = self.cell_means(model)
        assumed = cv_assumed
        if cv is None:
            cv, assumed = self.specimen_cv(m, se2, lev)
        realisation = realisation or {}
        r_var = realisation.get("var", {}) if "var" in realisation else realisation
        r_corr = realisation.get("corr", {}) if "var" in realisation else {}
        r_cross = realisation.get("cross") if "var" in realisation else None
        if phase_corr is None:
            phase_corr = self.specimen_phase_corr(m, lev, _within_rate_prior(r_cross))
        raw = []
        for g in self.groups:
            rate = self.group_rate(g)
            for ph in PHASES:
                members = [i for i in g if ph in m[i]]
                if not members:
                    continue
                n = len(members)
                M = float(np.mean([m[i][ph] for i in members]))
                L = float(np.mean([lev[i][ph] for i in members]))
                spec = (cv[ph] * L) ** 2
                own = max(spec, float(r_var.get((round(rate, 9), ph), 0.0)))
                indep = spec / n + float(np.mean([se2[i][ph] for i in members])) / n
                var = indep + own
                se = float(np.sqrt(var)) if var > 0 else float("inf")
                raw.append((rate, ph, M, M / se if se > 0 else 0.0, L, n,
                            int(sum(nb[i][ph] for i in members)), se, indep, own, spec / n))
        # Phase rows: one phase across all rates. Specimen scatter and noise are independent
        # between rates; the model's own realisation error is not (one h(x) for all rates):
        # its correlation between rates is the h(x) bootstrap's (fully correlated if unknown).
        rows = []
        for ph in PHASES:
            rr = [x for x in raw if x[1] == ph]
            if len(rr) < 2:
                continue
            rates = [round(x[0], 9) for x in rr]
            R = np.ones((len(rr), len(rr)))
            known = r_corr.get(ph)
            if known is not None:
                idx = [known["rates"].index(r) if r in known["rates"] else None for r in rates]
                for a, ia in enumerate(idx):
                    for b, ib in enumerate(idx):
                        if ia is not None and ib is not None:
                            R[a, b] = known["matrix"][ia][ib]
                np.fill_diagonal(R, 1.0)
            own = np.sqrt([x[9] for x in rr])
            var = float(sum(x[8] for x in rr) + own @ R @ own)
            S = float(sum(x[2] for x in rr))
            Lsum = float(sum(x[4] for x in rr))
            rows.append({"phase": ph, "sum_residual_kPa": S, "z": S / np.sqrt(var) if var > 0 else 0.0,
                         "level_kPa": Lsum, "n_rates": len(rr)})
        n_tests = max(len(raw) + len(rows), 1)
        zc = float(_stats.norm.ppf(1.0 - FAMILY_ALPHA / (2.0 * n_tests)))
        for row in rows:
            row["significant"] = bool(abs(row["z"]) > zc and abs(row["sum_residual_kPa"]) >= RELEVANT_FRACTION
                                      * row["level_kPa"])
        cells = []
        for rate, ph, M, z, L, n, k, se, *_ in raw:
            sig = bool(abs(z) > zc and abs(M) >= RELEVANT_FRACTION * L)
            row = next((r_ for r_ in rows if r_["phase"] == ph), None)
            if sig and n == 1:
                # One specimen can be an outlier (specimen scatter is heavy-tailed: a few very
                # thin gaps stiffen a whole start-up); on its own it is no evidence of a model
                # misfit. It needs its phase row leaning the same way at the other rates.
                sig = bool(row is not None and np.sign(row["z"]) == np.sign(z) and abs(row["z"]) >= ROW_SUPPORT_Z)
            via_row = bool(row is not None and row["significant"] and np.sign(z) == np.sign(row["z"])
                           and abs(z) >= ROW_MEMBER_Z and abs(M) >= RELEVANT_FRACTION * L)
            cells.append(Cell(rate, ph, M, z, sig or via_row, L, n, k, se))
        return MismatchMap(cells, zc, dict(cv), assumed, [self.group_rate(g) for g in self.groups],
                           info={"rows": rows, "z_corr": _z_correlation(raw, phase_corr, r_cross, r_corr)},
                           phase_corr=dict(phase_corr))

    def features(self, model: Sequence[np.ndarray]) -> list[dict]:
        """Per rate group: mean measured and model features and their difference."""
        out = []
        for g in self.groups:
            meas = [features_of(self.grids[i].displacement_mm, self.grids[i].measured_kPa) for i in g]
            mod = [features_of(self.grids[i].displacement_mm, model[i]) for i in g]
            row = {"rate_mm_min": round(self.group_rate(g), 6), "n_recordings": len(g)}
            for f in FEATURES:
                a = np.array([x[f] for x in meas], float)
                b = np.array([x[f] for x in mod], float)
                ma = float(np.nanmean(a)) if np.any(np.isfinite(a)) else None
                mb = float(np.nanmean(b)) if np.any(np.isfinite(b)) else None
                row[f] = {"measured": _r(ma), "model": _r(mb),
                          "difference": _r(ma - mb) if ma is not None and mb is not None else None}
            out.append(row)
        return out


def _r(x, nd=4):
    return None if x is None or not np.isfinite(x) else round(float(x), nd)


def _within_rate_prior(cross) -> dict:
    """The h(x) bootstrap's correlation between two phases of one rate, averaged over rates
    ({(phase_a, phase_b): rho}; empty without a bootstrap)."""
    if not cross:
        return {}
    keys, C = cross["keys"], np.asarray(cross["matrix"], float)
    acc: dict = {}
    for a, (ra, pa) in enumerate(keys):
        for b, (rb, pb) in enumerate(keys):
            if a != b and ra == rb and pa != pb:
                acc.setdefault((pa, pb), []).append(C[a, b])
    return {k: float(np.mean(v)) for k, v in acc.items()}


def _z_correlation(raw, phase_corr: dict, cross, per_phase: dict) -> np.ndarray:
    """Correlation matrix of the cells' z under "no misfit" (module docstring, omnibus
    correlation), in the order of ``raw`` (the map's cells).

    cov(M_a, M_b) = [same rate] rho_spec(phase_a, phase_b) sqrt(s_a s_b)
                    + rho_own(a, b) sqrt(o_a o_b) + [a = b] noise_a,
    s the specimen-scatter part spec/n, o the model's own realisation part, noise the
    tester noise of the cell mean (independent between cells, which hold disjoint bins).
    rho_own is the h(x) bootstrap's correlation between the two cells (or, for one phase at
    two rates, the rows' matrix); where the bootstrap measured nothing the cells' own errors
    count as independent.
    """
    n = len(raw)
    if n == 0:
        return np.zeros((0, 0))
    idx = {}
    if cross:
        idx = {(round(float(r), 9), p): k for k, (r, p) in enumerate(cross["keys"])}
        X = np.asarray(cross["matrix"], float)
    se = np.array([x[7] for x in raw], float)
    own = np.sqrt(np.maximum([x[9] for x in raw], 0.0))
    spec = np.sqrt(np.maximum([x[10] for x in raw], 0.0))
    noise = np.maximum(np.array([x[8] - x[10] for x in raw], float), 0.0)
    C = np.diag(noise)
    for a in range(n):
        ra, pa = round(raw[a][0], 9), raw[a][1]
        for b in range(n):
            rb, pb = round(raw[b][0], 9), raw[b][1]
            rho_s = 1.0 if pa == pb else float(phase_corr.get((pa, pb), 1.0))
            if ra == rb:
                C[a, b] += rho_s * spec[a] * spec[b]
            ia, ib = idx.get((ra, pa)), idx.get((rb, pb))
            if a == b:
                rho_o = 1.0
            elif ia is not None and ib is not None:
                rho_o = float(X[ia, ib])
            elif pa == pb and per_phase.get(pa) is not None and ra in per_phase[pa]["rates"] \
                    and rb in per_phase[pa]["rates"]:
                known = per_phase[pa]
                rho_o = float(known["matrix"][known["rates"].index(ra)][known["rates"].index(rb)])
            else:
                rho_o = 0.0     # not measured (no bootstrap): independent, as the omnibus had it
            C[a, b] += rho_o * own[a] * own[b]
    d = np.where(se > 0, se, 1.0)
    return C / np.outer(d, d)


def bootstrap_interlayer(inter, rng: np.random.Generator, block_fraction: float = 0.025):
    """A block-bootstrap resample of a full h(x) (blocks of 2.5 % of the points, circular).

    Blocks keep the spatial correlation of neighbouring points (fibres span several points);
    a file sorted by thickness has no spatial order left, so it is resampled point by point.
    """
    from ..physics.interlayer import Interlayer

    h, w = inter.h_m, inter.weight
    n = h.size
    sorted_file = bool(np.all(np.diff(h) >= 0) or np.all(np.diff(h) <= 0))
    L = 1 if sorted_file else max(1, int(round(block_fraction * n)))
    k = int(np.ceil(n / L))
    idx = (rng.integers(0, n, k)[:, None] + np.arange(L)[None, :]).ravel()[:n] % n
    return Interlayer(h[idx], w[idx])


def realisation_variance(locator: "Locator", base, values: dict, jacobian: np.ndarray,
                         weights: np.ndarray, active: Sequence[int], *, n_boot: int = 16,
                         seed: int = 0, segments: int | None = None) -> dict:
    """Variance of each (rate, phase) cell mean caused by the finite sample of the card's h(x).

    ``base`` is the fit's :class:`~plyfit.fit.predictor.BasePredictor` (its interlayer is
    swapped for resampled ones and restored), ``values`` the fitted parameters, ``jacobian``
    and ``weights`` the weighted Jacobian of the fit and the point weights (the part of a
    change a refit absorbs is removed by projecting onto the Jacobian's column space).
    """
    rng = np.random.default_rng(seed)
    y0 = base(values)
    seg = segments or base.segments
    q = None
    if jacobian is not None and jacobian.size:
        q, _ = np.linalg.qr(jacobian)
    sizes = [base.grids[i].n_points for i in active]
    cuts = np.cumsum(sizes)[:-1]
    cells: dict[tuple, list[float]] = {}
    saved = base.interlayer
    try:
        for _ in range(n_boot):
            base.interlayer = bootstrap_interlayer(base.card.interlayer_full, rng).compressed(seg, "adaptive")
            try:
                yb = base(values)
            except Exception:  # noqa: BLE001 - a failed resample is skipped
                continue
            dy = np.concatenate([yb[i] - y0[i] for i in active])
            wd = weights * dy
            if q is not None:
                wd = wd - q @ (q.T @ wd)
            parts = dict(zip(active, np.split(wd / weights, cuts)))
            for g in locator.groups:
                rate = round(locator.group_rate(g), 9)
                for ph in PHASES:
                    vals = [float(np.mean(parts[i][locator.phases[i].masks[ph]])) for i in g
                            if i in parts and locator.phases[i].masks[ph].sum() >= MIN_BINS]
                    if vals:
                        cells.setdefault((rate, ph), []).append(float(np.mean(vals)))
    finally:
        base.interlayer = saved
    var = {k: float(np.var(v, ddof=1)) for k, v in cells.items() if len(v) >= 3}
    corr = {}
    for ph in PHASES:
        keys = [k for k in cells if k[1] == ph and len(cells[k]) >= 3]
        lens = {len(cells[k]) for k in keys}
        if len(keys) < 2 or len(lens) != 1:
            continue
        X = np.array([cells[k] for k in keys])
        sd = X.std(axis=1, ddof=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            C = np.corrcoef(X) if np.all(sd > 0) else np.ones((len(keys), len(keys)))
        C = np.where(np.isfinite(C), np.clip(C, -1.0, 1.0), 1.0)
        corr[ph] = {"rates": [k[0] for k in keys], "matrix": C.tolist()}
    return {"var": var, "corr": corr, "cross": _cross_correlation(cells)}


def _cross_correlation(cells: dict) -> dict | None:
    """Correlation between all (rate, phase) cells over the bootstrap resamples (None when
    the cells do not share the same resamples)."""
    keys = [k for k in cells if len(cells[k]) >= 3]
    if len(keys) < 2 or len({len(cells[k]) for k in keys}) != 1:
        return None
    X = np.array([cells[k] for k in keys])
    sd = X.std(axis=1, ddof=1)
    Xc = X - X.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        C = (Xc @ Xc.T) / (X.shape[1] - 1) / np.outer(sd, sd)
    C = np.where(np.isfinite(C), np.clip(C, -1.0, 1.0), 0.0)
    np.fill_diagonal(C, 1.0)
    return {"keys": [list(k) for k in keys], "matrix": C.tolist()}

"""Predicted information of a fit: the current data plus candidate tests, linearised at the fit.

The fit (:mod:`plyfit.fit.uncertainty`) reports the sandwich covariance of the log
parameters x,

    C = B^-1 M B^-1,   B = sum_c w_c^2 D_c^T D_c,
    M = sum_c w_c^4 [L_c D_c^T D_c + sigma^2 (1 - phi_c) (D_c^T m_c)(D_c^T m_c)^T],

over curves c, with D_c the sensitivities d model / d x of curve c on its fit grid
(unweighted, kPa per unit x), w_c the curve's weight (:func:`plyfit.fit.grid.point_weights`:
every rate group the same total weight) and L_c = tau_c s_c^2 its *long-run variance*
(integrated autocorrelation time times mean squared residual, kPa^2); the second term is the
fit's share of a specimen's scale deviation that the parameters follow (phi_c the share its
residuals keep, sigma^2 the specimens' relative level variance, :func:`fit_level_shares` and
:func:`plyfit.fit.uncertainty.level_terms`).
Written this way it is the fit's own formula with the weights taken out of the residuals; the
overall scale of the weights cancels.

A candidate test adds curves whose D_c come from the model at the fitted parameters on the
candidate's fit grid (a synthetic constant-rate recording binned like the fit bins a real
one), whose L_c come from the noise model (:class:`NoiseModel`), and -- because adding a
rate adds a rate group -- it changes the weights of *every* curve, exactly as the fit would
(:func:`curve_weights_sq`). The prediction is therefore the covariance the fit would report
for the data plus the test, if the test came out as the model says (linearisation).

Everything the ranking needs per curve is a p x p matrix A_c = D_c^T D_c, so thousands of
candidate sets are evaluated in milliseconds once the sensitivities are known.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import ComputationError, UsageError
from ..fit.predictor import BasePredictor, ParameterSpec
from ..fit.problem import FitProblem
from ..fit.uncertainty import LEVEL_MIN_DOF, t_quantile
from ..io.recording import Recording

SAMPLES_PER_BIN = 8  # raw samples per grid bin of a synthetic candidate recording


@dataclass
class Curve:
    """One curve as the prediction sees it.

    ``A`` = D^T D (p x p, unweighted sensitivities on the curve's grid, x = log value for log
    parameters); ``lrv_kPa2`` the long-run variance tau * s^2 [kPa^2] of the curve's noise;
    ``n_eff`` = n / tau; ``n_points`` bins; ``model_rms_kPa`` the RMS model stress on the grid.
    """

    rate_mm_min: float
    travel_mm: float
    n_points: int
    A: np.ndarray
    model_rms_kPa: float
    lrv_kPa2: float = float("nan")      # of the noise (before the fit absorbs part of it)
    n_eff: float = float("nan")
    source: str = ""
    existing: bool = False
    lrv_fit_kPa2: float | None = None   # current curves: tau_c s_c^2 as the fit measured it
    varying_rate: bool = False          # a varying-rate recording: a rate group of its own
    level_sum_kPa: float = 0.0          # sum of the model over the bins (1^T m)
    ones_sens: np.ndarray | None = None     # D^T 1 (p)
    level_sens: np.ndarray | None = None    # D^T m (p)
    level_deviation: float = 0.0            # current curves: m^T (measured - m) / m^T m on the grid


def candidate_recording(rate_mm_min: float, travel_mm: float, *, grid_points: int = 160,
                        source: str | None = None) -> Recording:
    """A synthetic constant-rate recording (d = V t from 0 to ``travel_mm``, stress zero) with
    ``SAMPLES_PER_BIN`` samples per fit bin: the model averaged over its bins is the bin mean
    of the model whatever the tester's logging rate."""
    if not (rate_mm_min > 0 and math.isfinite(rate_mm_min)):
        raise UsageError(f"candidate rate must be > 0 mm/min, got {rate_mm_min}")
    if not (travel_mm > 0 and math.isfinite(travel_mm)):
        raise UsageError(f"candidate travel must be > 0 mm, got {travel_mm}")
    n = SAMPLES_PER_BIN * grid_points + 1
    t = np.linspace(0.0, travel_mm / (rate_mm_min / 60.0), n)
    d = np.linspace(0.0, travel_mm, n)
    return Recording(time_s=t, displacement_mm=d, shear_stress_kPa=np.zeros(n),
                     rate_mm_min=float(rate_mm_min),
                     source=source or f"candidate {rate_mm_min:g} mm/min {travel_mm:g} mm")


def sensitivities(card, recordings: Sequence[Recording], specs: Sequence[ParameterSpec],
                  free: Sequence[str], values: dict[str, float], *, segments: int = 48,
                  grid_points: int = 160) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Model and sensitivities d model / d x of every recording on its fit grid at ``values``.

    Central finite differences in x (log value for log parameters), all 2p + 1 parameter sets
    in one stacked model call over all recordings (:meth:`FitProblem.jacobian`, as the fit's
    uncertainty step does). Returns ([model kPa per recording], [D (n_i x p) per recording]).
    """
    specs = [s.with_value(min(max(values.get(s.name, s.value), s.lower), s.upper))
             for s in specs]
    pred = BasePredictor(card, recordings, segments=segments, grid_points=grid_points, specs=specs)
    prob = FitProblem(pred, list(range(len(recordings))), list(free))
    x = prob.x_of()
    pts, span = prob.fd_points(x, central=True)
    outs = pred.predict_many([prob.values_of(p) for p in pts], prob.active, common_steps=True)
    if any(o is None for o in outs):
        raise ComputationError("the model failed at the fitted parameters (or a finite-difference "
                               "step next to them) for a candidate test")
    model = [np.asarray(o, float) for o in outs[0]]
    D = []
    for i in range(len(recordings)):
        cols = []
        for j in range(prob.p):
            cols.append((outs[1 + 2 * j][i] - outs[2 + 2 * j][i]) / span[j] if span[j] else
                        np.zeros_like(model[i]))
        D.append(np.column_stack(cols) if cols else np.zeros((model[i].size, 0)))
    return model, D


@dataclass
class NoiseModel:
    """What a new curve's noise on its fit grid is predicted to be.

    Long-run variance (tau s^2) = ``level_rel_sd``^2 * n * RMS(model)^2 and integrated
    autocorrelation time ``tau_fraction`` * n bins (clipped to [1, n]): the deviation of a
    specimen is mostly its own level and shape, shared by all the bins of its curve, so a curve
    is worth ``1 / tau_fraction`` independent points however long it is or however finely it
    is logged, and only another specimen adds a new draw of the level.

    ``level_rel_sd`` is the larger of (a) the pooled relative long-run s.d. of the current
    curves' noise (the fit's tau_c s_c^2, with the part the fit absorbed put back, see
    :meth:`InformationModel.calibrate`) and (b) the pooled relative replicate scatter (the
    specimen-to-specimen variation measured between replicates, RMS over the curve) correlated
    like the current residuals, rel_sd_replicate^2 * tau_fraction. ``shared_rel_sd``: the part
    of the residual scatter the replicate scatter does not explain (model error at a rate
    shared by its replicates).
    """

    level_rel_sd: float
    tau_fraction: float
    rel_sd_residual: float
    rel_sd_replicate: float | None
    shared_rel_sd: float
    n_curves: int
    notes: list[str] = field(default_factory=list)

    def curve_lrv_kPa2(self, n_points: int, model_rms_kPa: float) -> tuple[float, float]:
        """(long-run variance tau s^2 [kPa^2], n_eff) of a new curve of ``n_points`` bins."""
        tau = min(max(self.tau_fraction * n_points, 1.0), float(n_points))
        return n_points * (self.level_rel_sd * model_rms_kPa) ** 2, n_points / tau

    def as_dict(self) -> dict:
        return {"level_rel_sd": self.level_rel_sd, "tau_fraction": self.tau_fraction,
                "n_eff_per_curve": 1.0 / self.tau_fraction if self.tau_fraction > 0 else None,
                "rel_sd_residual": self.rel_sd_residual, "rel_sd_replicate": self.rel_sd_replicate,
                "shared_rel_sd": self.shared_rel_sd, "n_curves": self.n_curves, "notes": list(self.notes)}


def noise_model(level_rel_var: Sequence[float], rel_sd_curves: Sequence[float], tau_fractions: Sequence[float],
                replicate_rel_sd: Sequence[tuple[float, int]]) -> NoiseModel:
    """Pool the current curves' noise into a :class:`NoiseModel`.

    ``level_rel_var``: LRV_c / (n_c RMS(model_c)^2) of each current curve's noise;
    ``rel_sd_curves``: RMS residual / RMS model; ``tau_fractions``: tau_c / n_c;
    ``replicate_rel_sd``: (pooled between-replicate s.d. / RMS model, replicates) per rate group
    with >= 2 replicates. Variances are pooled as means (the replicate scatter weighted by its
    degrees of freedom, replicates - 1).
    """
    r2 = float(np.mean(np.square(rel_sd_curves)))
    f = float(np.mean(tau_fractions))
    lam2 = float(np.mean(level_rel_var))
    notes = []
    rep = None
    if replicate_rel_sd:
        dof = np.array([k - 1 for _, k in replicate_rel_sd], float)
        rep = float(math.sqrt(np.sum(dof * np.square([s for s, _ in replicate_rel_sd])) / np.sum(dof)))
        lam2 = max(lam2, f * rep ** 2)
    else:
        notes.append("no replicates in the data: the specimen scatter is taken from the residuals alone")
    shared = math.sqrt(max(r2 - rep ** 2, 0.0)) if rep is not None else 0.0
    return NoiseModel(level_rel_sd=math.sqrt(lam2), tau_fraction=f, rel_sd_residual=math.sqrt(r2),
                      rel_sd_replicate=rep, shared_rel_sd=shared, n_curves=len(rel_sd_curves), notes=notes)


def group_curves(rates_mm_min: Sequence[float], rel_tol: float = 0.02,
                 varying: Sequence[bool] | None = None) -> list[list[int]]:
    """Rate groups with the fit's rule (:func:`plyfit.fit.grid.rate_groups`): sorted by rate, a
    curve joins the current group when its rate is within ``rel_tol`` of the group's first; a
    varying-rate curve is a group of its own."""
    varying = list(varying) if varying is not None else [False] * len(rates_mm_min)
    order = sorted((i for i in range(len(rates_mm_min)) if not varying[i]), key=lambda i: (rates_mm_min[i], i))
    groups: list[list[int]] = []
    for i in order:
        if groups and abs(rates_mm_min[i] / rates_mm_min[groups[-1][0]] - 1) <= rel_tol:
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups + [[i] for i in range(len(rates_mm_min)) if varying[i]]


def curve_weights_sq(rates_mm_min: Sequence[float], n_points: Sequence[int], mode: str = "equal",
                     scatter_kPa: dict[int, float] | None = None,
                     counts: Sequence[float] | None = None, varying: Sequence[bool] | None = None) -> np.ndarray:
    """Squared per-bin weights of curves as :func:`plyfit.fit.grid.point_weights` gives them.

    Groups are formed with the fit's rule (rates within 2 %); each group carries the same total
    weight, shared equally by its curves, uniform over a curve's bins: w_c^2 = 1 / (G R_g n_c).
    ``counts`` gives each entry a multiplicity (identical replicates; R_g counts them);
    ``varying`` marks varying-rate curves (a group each, as in the fit).
    ``scatter`` (``--weights scatter``) divides each group by its replicate scatter squared;
    ``scatter_kPa`` maps an entry to its group's measured scatter (groups without one get the
    median of the others, as the fit does for a group with a single curve). The overall
    normalisation (mean squared weight 1 in the fit) is left out: it cancels in the covariance.
    """
    counts = np.ones(len(rates_mm_min)) if counts is None else np.asarray(counts, float)
    groups = group_curves(rates_mm_min, varying=varying)
    out = np.zeros(len(rates_mm_min))
    factor = {}
    if mode == "scatter":
        sc = {}
        for k, g in enumerate(groups):
            vals = [scatter_kPa[i] for i in g if scatter_kPa and scatter_kPa.get(i)]
            sc[k] = vals[0] if vals else None
        known = [v for v in sc.values() if v] or [1.0]
        fill = float(np.median(known))
        for k in sc:
            factor[k] = 1.0 / max(sc[k] or fill, 0.05 * fill) ** 2
    elif mode != "equal":
        raise UsageError(f"weights must be 'equal' or 'scatter', got {mode!r}")
    for k, g in enumerate(groups):
        r_g = float(sum(counts[i] for i in g))
        for i in g:
            out[i] = factor.get(k, 1.0) / (len(groups) * r_g * n_points[i])
    return out


@dataclass
class Prediction:
    """Covariance of x and the derived intervals for one set of curves."""

    cov_x: np.ndarray | None
    se_x: np.ndarray
    q: float
    n_eff: float
    rel_halfwidth_pct: np.ndarray      # 100 sinh(q se_x) for log parameters, 100 q se / |value| else
    logdet: float
    cov_true_x: np.ndarray | None = None   # with the noise's long-run variances (nothing absorbed)
    seen_fraction: np.ndarray | None = None
    level_share: np.ndarray | None = None    # phi_c: share of a curve's scale deviation its residuals keep
    level_leverage: np.ndarray | None = None  # h_c


MIN_SEEN = 1e-3       # a curve's measured long-run variance is at least this share of its noise's
MAX_INFLATION = 10.0  # a current curve's noise is at most this many times what its residuals show


def seen_fraction(w2, Bi, level_sum, ones_sens, level_sens) -> np.ndarray:
    """Share of each curve's noise long-run variance that the fit's residuals still show.

    A specimen's deviation is modelled as a random scale of its curve, e m (m the model on the
    grid): the level a replicate does not share. The fit follows part of it with its
    parameters -- most for a curve that alone determines a parameter (a single test at a new
    rate carries its rate group's whole weight): the parameters move by
    delta = B^-1 w_c^2 D_c^T m e, the residual is e (m - D_c delta / e) and its long-run
    variance (tau s^2 ~ (sum r)^2 / n for a smooth pattern) keeps the share

        phi_c = ((1^T m - w_c^2 (D_c^T 1)^T B^-1 D_c^T m) / 1^T m)^2

    of the noise's, floored at ``MIN_SEEN`` (linearised; the other curves' noise moving the
    parameters is left out).
    """
    absorbed = w2 * np.einsum("ci,ij,cj->c", ones_sens, Bi, level_sens)
    ls = np.where(np.abs(level_sum) > 0, level_sum, 1.0)
    return np.maximum(((level_sum - absorbed) / ls) ** 2, MIN_SEEN)


def fit_level_shares(w2, Bi, A, level_sq, level_sens) -> tuple[np.ndarray, np.ndarray]:
    """(phi_c, h_c) of every curve as the fit computes them (:func:`plyfit.fit.uncertainty.level_terms`):
    phi_c = ||(I - H_cc) m_c||^2 / ||m_c||^2 and h_c = m_c^T H_cc m_c / ||m_c||^2 with
    H_cc = w_c^2 D_c B^-1 D_c^T, from ``level_sq`` = m^T m, ``level_sens`` = D^T m and A = D^T D:

        m^T H m = w^2 (D^T m)^T B^-1 D^T m,   ||H m||^2 = w^4 (D^T m)^T B^-1 A B^-1 D^T m.
    """
    u = np.einsum("ij,cj->ci", Bi, level_sens)                 # B^-1 D^T m per curve
    mHm = w2 * np.einsum("ci,ci->c", level_sens, u)
    HmHm = w2 * w2 * np.einsum("ci,cij,cj->c", u, A, u)
    ok = level_sq > 0
    ls = np.where(ok, level_sq, 1.0)
    phi = np.where(ok, np.clip((level_sq - 2.0 * mHm + HmHm) / ls, 0.0, 1.0), 1.0)
    h = np.where(ok, np.clip(mHm / ls, 0.0, 1.0), 0.0)
    return phi, h


class InformationModel:
    """The current curves plus candidate curves; :meth:`predict` for any multiset of candidates.

    ``specs`` are the free parameters' specs (with the fitted values), in the order of the
    columns of every ``A``.
    """

    def __init__(self, existing: Sequence[Curve], candidates: Sequence[Curve], specs: Sequence[ParameterSpec],
                 *, weights: str = "equal", scatter_kPa: dict[int, float] | None = None):
        self.existing = list(existing)
        self.candidates = list(candidates)
        self.specs = list(specs)
        self.p = len(self.specs)
        self.weights = weights
        self.scatter_kPa = dict(scatter_kPa or {})
        self.log = np.array([s.log for s in self.specs])
        self.seen_now: np.ndarray | None = None
        self.value = np.array([s.value for s in self.specs])
        self.level_variance = 0.0   # sigma^2 of the fit's level term (set by calibrate)

    def entries(self, added: Sequence[tuple[int, float]]) -> tuple[list[Curve], np.ndarray]:
        """The current curves (count 1 each) and the candidates of ``added`` with their counts."""
        curves = list(self.existing)
        counts = [1.0] * len(curves)
        for k, reps in added:
            if reps > 0:
                curves.append(self.candidates[k])
                counts.append(float(reps))
        return curves, np.array(counts)

    def predict(self, added: Sequence[tuple[int, float]] = ()) -> Prediction:
        """Prediction for the current curves plus ``reps`` curves of candidate ``k`` per (k, reps).

        The covariance the fit will report: its sandwich with each curve's long-run variance as
        the fit will *measure* it on its residuals -- a new curve's noise times its
        :func:`seen_fraction` in the new design; a current curve's measured tau_c s_c^2 times the
        ratio of its seen fraction in the new design to now (at most ``MAX_INFLATION``), so the
        prediction for the current data is exactly the fit's -- plus the fit's term for the share of a specimen's scale deviation that its
        parameters follow, sigma^2 (1 - phi_c) w_c^4 (D_c^T m_c)(D_c^T m_c)^T
        (:func:`fit_level_shares`; sigma^2 = ``level_variance``, the fit's, from :meth:`calibrate`).
        ``cov_true_x``: the LRV sandwich with the noise's long-run variances.
        """
        curves, counts = self.entries(added)
        scatter = ({i: self.scatter_kPa.get(i) for i in range(len(self.existing))}
                   if self.weights == "scatter" else None)
        w2 = curve_weights_sq([c.rate_mm_min for c in curves], [c.n_points for c in curves], self.weights,
                              scatter, counts, [c.varying_rate for c in curves])
        A = np.stack([c.A for c in curves])
        lrv = np.array([c.lrv_kPa2 for c in curves])
        m = np.array([c.n_eff for c in curves])
        n_eff = float(np.sum(counts * m))
        q = t_quantile(n_eff, self.p) if math.isfinite(n_eff) else 1.959963984540054
        B = np.einsum("c,cij->ij", counts * w2, A)
        try:
            Bi = np.linalg.inv(B)
        except np.linalg.LinAlgError:
            return self._finish(B, B, q, n_eff, singular=True)
        level_sens = np.stack([c.level_sens for c in curves])
        phi = seen_fraction(w2, Bi, np.array([c.level_sum_kPa for c in curves]),
                            np.stack([c.ones_sens for c in curves]), level_sens)
        share, lev = fit_level_shares(w2, Bi, A, np.array([c.n_points * c.model_rms_kPa ** 2 for c in curves]),
                                      level_sens)
        seen_lrv = lrv * phi
        if self.seen_now is not None:   # current curves: what the fit measured, scaled by their new share
            k = len(self.existing)
            ratio = np.minimum(phi[:k] / np.maximum(self.seen_now, MIN_SEEN), MAX_INFLATION)
            seen_lrv[:k] = np.array([c.lrv_fit_kPa2 for c in self.existing]) * ratio
        M = np.einsum("c,cij->ij", counts * w2 * w2 * seen_lrv, A)
        M += self.level_variance * np.einsum("c,ci,cj->ij", counts * w2 * w2 * (1.0 - share), level_sens, level_sens)
        pr = self._finish(B, M, q, n_eff)
        C_true = Bi @ np.einsum("c,cij->ij", counts * w2 * w2 * lrv, A) @ Bi
        pr.cov_true_x = 0.5 * (C_true + C_true.T)
        pr.seen_fraction = phi
        pr.level_share, pr.level_leverage = share, lev
        return pr

    def calibrate(self) -> None:
        """The current curves' noise from the fit's measured tau_c s_c^2: divided by the share the
        current fit leaves in its residuals (:func:`seen_fraction`, at most ``MAX_INFLATION``
        times; used for ``cov_true_x`` and the noise model); their seen fractions now
        (``seen_now``, which :meth:`predict` scales the measured tau_c s_c^2 by); and the
        specimens' level variance as the fit estimates it, sigma^2 = sum eps_c^2 / sum (1 - h_c)^2
        over the current curves (``Curve.level_deviation``; 0 below ``LEVEL_MIN_DOF``)."""
        for c in self.existing:
            c.lrv_kPa2 = float(c.lrv_fit_kPa2)
        self.level_variance = 0.0
        pr = self.predict()
        phi = pr.seen_fraction
        if phi is None:
            return
        den = float(np.sum((1.0 - pr.level_leverage) ** 2))
        self.level_variance = (float(np.sum([c.level_deviation ** 2 for c in self.existing])) / den
                               if den >= LEVEL_MIN_DOF else 0.0)
        for c, f in zip(self.existing, phi):
            c.lrv_kPa2 = float(c.lrv_fit_kPa2) / max(float(f), 1.0 / MAX_INFLATION)
        self.seen_now = np.asarray(phi, float).copy()

    def _finish(self, B, M, q, n_eff, singular: bool = False) -> Prediction:
        p = self.p
        nan = np.full(p, np.nan)
        if singular:
            return Prediction(None, nan, q, n_eff, nan, math.inf)
        try:
            sv = np.linalg.svd(B, compute_uv=False)
        except np.linalg.LinAlgError:
            return Prediction(None, nan, q, n_eff, nan, math.inf)
        if not np.all(np.isfinite(sv)) or sv[-1] <= 1e-12 * sv[0]:
            return Prediction(None, nan, q, n_eff, nan, math.inf)
        Bi = np.linalg.inv(B)
        C = Bi @ M @ Bi
        C = 0.5 * (C + C.T)
        se = np.sqrt(np.maximum(np.diag(C), 0.0))
        sign, logdet = np.linalg.slogdet(C)
        return Prediction(C, se, q, n_eff, self._rel(se, q), float(logdet) if sign > 0 else -math.inf)

    def _rel(self, se, q) -> np.ndarray:
        """Relative 95 % half-width [%] of the Wald interval: x +- q se in log scale gives
        [v e^-q se, v e^q se], half its width over v is sinh(q se); linear: q se / |v|."""
        return np.where(self.log, 100.0 * np.sinh(q * np.asarray(se)),
                        100.0 * q * np.asarray(se) / np.maximum(np.abs(self.value), 1e-300))

    def floor(self, big: float = 1e6) -> Prediction:
        """The limit of very many replicates of every candidate (``big`` each): the candidate
        groups add their sensitivities but (almost) no noise, and replicates of a current rate
        push that rate's current curves out of its weight. The best any plan from these
        candidates can reach under the fit's rate weighting."""
        pr = self.predict([(k, big) for k in range(len(self.candidates))])
        return Prediction(pr.cov_x, pr.se_x, 1.959963984540054, math.inf,
                          self._rel(pr.se_x, 1.959963984540054), pr.logdet)

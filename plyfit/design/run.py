"""``plyfit design``: which next tests pin down the parameters the current data leave loose.

Stages (each a function): :func:`build_information` (sensitivities of the current and
candidate curves in one stacked model call, the noise model), :func:`rank_candidates`
(every candidate test, D-optimal score and per-parameter predicted half-widths),
:func:`plan_tests` (smallest set of added tests reaching ``target_rel``: exhaustive over
small sets, greedy beyond), :func:`design_document` (design.json).
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import UsageError
from ..fit.grid import build_grid, rate_groups, replicate_scatter_kPa
from .fitfolder import FitFolder
from .information import (MAX_INFLATION, Curve, InformationModel, NoiseModel, Prediction, candidate_recording,
                          noise_model, sensitivities)

DEFAULT_RATES_MM_MIN = (1, 2, 5, 10, 25, 50, 125, 250, 500)
DEFAULT_TRAVEL_MM = (5, 10, 20)
DEFAULT_REPLICATES = (1, 3)
DEFAULT_TARGET_REL_PCT = 10.0
MAX_PLAN_TESTS = 30          # the greedy plan stops here
EXHAUSTIVE_LIMIT = 4_000     # sets of tests evaluated exhaustively per plan size

METHOD = (
    "Linearised prediction of the uncertainty the fit will report after the candidate tests. The fit "
    "reports the sandwich covariance C = B^-1 M B^-1 of the log parameters, B = sum_c w_c^2 D_c^T D_c, "
    "M = sum_c w_c^4 L_c D_c^T D_c, over curves c with sensitivities D_c on the curve's fit grid, weights "
    "w_c (every rate group the same total weight, shared by its replicates) and L_c = tau_c s_c^2 the "
    "long-run variance of its residuals. A candidate is a synthetic constant-rate recording binned like a "
    "real one (160 bins of equal displacement); its D_c are central finite differences of the model at "
    "the fitted parameters, all candidates in one stacked model call. Adding it re-forms the rate groups "
    "and re-weights every curve exactly as the fit would. Noise of a new specimen: a long-run variance "
    "L = n (level_rel_sd x RMS model stress)^2 and n/tau = 1/tau_fraction independent points, from the "
    "current fit's tau_c s_c^2 and tau_c (pooled over curves, relative to the stress level) and at least "
    "the measured replicate scatter (specimen-to-specimen variation); the deviation of a specimen is "
    "mostly its own level and shape, shared by all bins of its curve, so a longer or more finely logged "
    "curve is not worth more independent points, and a replicate adds one new draw of the level. The "
    "fit follows part of each curve's noise with its parameters, most where one curve alone determines "
    "a parameter: modelling a specimen's deviation as a random scale of its curve, the share of L the "
    "residuals still show is phi_c = ((1^T m - w_c^2 (D_c^T 1)^T B^-1 D_c^T m) / 1^T m)^2 (m the model "
    "on the curve's grid); the prediction uses phi_c L_c, and the current curves' noise is the fit's "
    "tau_c s_c^2 divided by their phi_c now (at most 10x), so that the prediction for the current data "
    "is the fit's own covariance. The t quantile is the fit's (97.5 %, n_eff - p dof, n_eff including "
    "the candidates'). Predicted relative half-width = 100 sinh(q se_x) (the Wald interval in log scale "
    "[v e^-q se, v e^q se], half its width over v), the convention of fit.json's wald_log intervals; "
    "'current' is the same quantity for the current data, so candidates compare with it like for like; "
    "'current_reported' is (upper - lower) / (2 value) of fit.json's own intervals (profile intervals "
    "where the fit ran them: they are not symmetric in log scale where the model is non-linear). Score = "
    "D-optimal gain ln(det C_now / det C_with) / (2 |S|) over the parameters S that miss the target (all "
    "of them when none or all do; settings.score_parameters), the mean log-factor by which the axes of "
    "their confidence ellipsoid shrink. Plan: the smallest multiset of single-specimen tests reaching the "
    "target for every free parameter, exhaustive over all sets while a size has at most 4000, greedy "
    "beyond (each step the test that most lowers the summed log excess over the target).")

LIMITS = (
    "Linearised around the current fit: the sensitivities are those of the fitted parameters, so a "
    "fit far from the truth predicts the wrong tests, and profile intervals (fit.json) of a strongly "
    "non-linear parameter differ from the Wald widths predicted here (compare current with "
    "current_reported). A parameter at a bound or with an interval cut at a bound is poorly described "
    "by a linearisation. The noise model assumes the new specimens scatter like the current ones "
    "(relative to the stress level); model error in h(x) or a missing effect is not included, and the "
    "fit -- like this prediction -- treats replicates as independent specimens: a misfit shared by all "
    "specimens at a rate (noise_model.shared_rel_sd) is not averaged out by replicates. The prediction "
    "is of the interval the fit will report: the fit follows a lone specimen at a new extreme rate with "
    "its parameters, its residuals then show little of that specimen's deviation and fit.json's "
    "intervals do not count it, so one specimen there can rank above three; prefer replicates where "
    "that rate matters.")


@dataclass
class CandidateTest:
    rate_mm_min: float
    travel_mm: float
    replicates: int
    index: int                      # into InformationModel.candidates
    prediction: Prediction | None = None
    score: float = float("nan")


@dataclass
class DesignResult:
    info: InformationModel
    noise: NoiseModel
    fit: FitFolder
    current: Prediction
    floor: Prediction
    candidates: list[CandidateTest]
    plan: dict
    target_rel_pct: float
    settings: dict
    seconds: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def free(self) -> list[str]:
        return [s.name for s in self.info.specs]


def _parse_list(text, what: str, *, integer: bool = False) -> list:
    if isinstance(text, (list, tuple)):
        items = list(text)
    else:
        items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise UsageError(f"--{what}: give at least one value")
    out = []
    for it in items:
        try:
            v = float(it)
        except (TypeError, ValueError):
            raise UsageError(f"--{what}: {it!r} is not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--{what}: values must be > 0, got {it}")
        if integer:
            if v != int(v):
                raise UsageError(f"--{what}: replicates are whole numbers, got {it}")
            v = int(v)
        out.append(v)
    return sorted(set(out))


def parse_grid(rates, travel, replicates) -> tuple[list[float], list[float], list[int]]:
    """Candidate grid from the CLI strings ('1,2,5'), checked."""
    return (_parse_list(rates, "rates"), _parse_list(travel, "travel"),
            _parse_list(replicates, "replicates", integer=True))


def build_information(fit: FitFolder, rates: Sequence[float], travels: Sequence[float]
                      ) -> tuple[InformationModel, NoiseModel, list[tuple[float, float]]]:
    """Sensitivities of the current recordings and of one synthetic recording per (rate, travel),
    in one stacked call; the noise model pooled from fit.json's per-curve tau and RMS residual
    and the replicate scatter of the current recordings."""
    doc = fit.doc
    pairs = [(float(r), float(t)) for r in rates for t in travels]
    cands = [candidate_recording(r, t, grid_points=fit.grid_points) for r, t in pairs]
    recs = list(fit.recordings) + cands
    model, D = sensitivities(fit.card, recs, fit.specs, fit.free, fit.values, segments=fit.segments,
                             grid_points=fit.grid_points)
    n_cur = len(fit.recordings)
    n_tot = float(doc["metrics"].get("n_points") or sum(r["n_grid"] for r in doc["recordings"]))
    dof = n_tot / max(n_tot - len(fit.free), 1.0)   # the fit's n / (n - p) on s_c^2
    existing, rel_sd, tau_frac = [], [], []
    for i, row in enumerate(doc["recordings"]):
        rms = float(np.sqrt(np.mean(model[i] ** 2)))
        n_i = int(D[i].shape[0])
        tau, rmse = row.get("tau"), row.get("rmse_kPa")
        if tau is None or rmse is None:
            raise UsageError(f"fit.json: recordings[{i}] has no tau/rmse_kPa (a fit from an older plyfit?)")
        lrv = float(tau) * float(rmse) ** 2 * dof
        meas = build_grid(fit.recordings[i], fit.grid_points).measured_kPa
        mm = float(model[i] @ model[i])
        existing.append(Curve(rate_mm_min=float(row["rate_mm_min"]),
                              travel_mm=float(np.max(fit.recordings[i].displacement_mm)),
                              n_points=n_i, A=D[i].T @ D[i], model_rms_kPa=rms, lrv_kPa2=lrv, lrv_fit_kPa2=lrv,
                              level_sum_kPa=float(model[i].sum()), ones_sens=D[i].sum(axis=0),
                              level_sens=D[i].T @ model[i],
                              level_deviation=float(model[i] @ (meas - model[i])) / mm if mm > 0 else 0.0,
                              n_eff=float(row.get("n_eff") or n_i / float(tau)),
                              source=str(row["file"]), existing=True,
                              varying_rate=bool(getattr(fit.recordings[i], "varying_rate", False))))
        rel_sd.append(float(rmse) / rms)
        tau_frac.append(float(tau) / n_i)
    scatter, reps = {}, []
    for g in rate_groups(fit.recordings):
        grids = [build_grid(fit.recordings[i], fit.grid_points) for i in g]
        sc = replicate_scatter_kPa(grids)
        for i in g:
            scatter[i] = sc
        rms = float(np.sqrt(np.mean(np.concatenate([model[i] for i in g]) ** 2)))
        if sc is not None and rms > 0:
            reps.append((sc / rms, len(g)))
    free_specs = [s for s in fit.specs if s.name in fit.free]
    info = InformationModel(existing, [], free_specs, weights=fit.weights,
                            scatter_kPa=scatter if fit.weights == "scatter" else None)
    info.calibrate()
    # pooled like residual variances over their degrees of freedom: sum of what the residuals
    # show over the sum of the shares they show (a curve the fit follows closely tells little)
    seen = (np.maximum(info.seen_now, 1.0 / MAX_INFLATION) if info.seen_now is not None
            else np.ones(len(existing)))
    level = float(np.sum([c.lrv_fit_kPa2 / (c.n_points * c.model_rms_kPa ** 2) for c in existing])
                  / np.sum(seen))
    noise = noise_model([level], rel_sd, tau_frac, reps)
    for k, ((r, t), rec) in enumerate(zip(pairs, cands)):
        i = n_cur + k
        rms = float(np.sqrt(np.mean(model[i] ** 2)))
        n_i = int(D[i].shape[0])
        lrv, n_eff = noise.curve_lrv_kPa2(n_i, rms)
        info.candidates.append(Curve(rate_mm_min=r, travel_mm=t, n_points=n_i, A=D[i].T @ D[i],
                                     model_rms_kPa=rms, lrv_kPa2=lrv, n_eff=n_eff, source=rec.source,
                                     level_sum_kPa=float(model[i].sum()), ones_sens=D[i].sum(axis=0),
                                     level_sens=D[i].T @ model[i]))
    return info, noise, pairs


def score_subset(current: Prediction, target: float) -> list[int]:
    """Parameters the score looks at: those whose current half-width misses ``target`` (all of
    them when every one meets it, or when the current information is singular)."""
    hw = current.rel_halfwidth_pct
    if current.cov_x is None or not np.all(np.isfinite(hw)):
        return list(range(hw.size))
    miss = [j for j in range(hw.size) if hw[j] > target]
    return miss or list(range(hw.size))


def d_score(current: Prediction, pred: Prediction, subset: Sequence[int]) -> float:
    """D_s-optimal gain ln(det C_now[S,S] / det C_with[S,S]) / (2 |S|) over the parameters S
    (D-optimal when S holds them all): the mean log-factor by which the axes of their joint
    confidence ellipsoid shrink."""
    if pred.cov_x is None:
        return -math.inf
    if current.cov_x is None:
        return math.inf  # the current data leave a direction undetermined; this test fixes it
    S = np.asarray(subset, int)
    s0, l0 = np.linalg.slogdet(current.cov_x[np.ix_(S, S)])
    s1, l1 = np.linalg.slogdet(pred.cov_x[np.ix_(S, S)])
    if s1 <= 0:
        return -math.inf
    if s0 <= 0:
        return math.inf
    return float((l0 - l1) / (2 * S.size))


def rank_candidates(info: InformationModel, pairs, replicates: Sequence[int], current: Prediction,
                    subset: Sequence[int]) -> list[CandidateTest]:
    """Every (rate, travel, replicates) candidate with its prediction, best score first."""
    out = []
    for k, (r, t) in enumerate(pairs):
        for n in replicates:
            pr = info.predict([(k, n)])
            out.append(CandidateTest(r, t, int(n), k, pr, d_score(current, pr, subset)))
    out.sort(key=lambda c: (-c.score if math.isfinite(c.score) or c.score > 0 else math.inf,
                            c.replicates, c.rate_mm_min, c.travel_mm))
    return out


def _excess(pred: Prediction, target: float) -> float:
    """Sum over parameters of ln(half-width / target) above the target (0 when all are met)."""
    hw = pred.rel_halfwidth_pct
    if pred.cov_x is None or not np.all(np.isfinite(hw)):
        return math.inf
    return float(np.sum(np.maximum(np.log(np.maximum(hw, 1e-300) / target), 0.0)))


def _sets_of(n_cand: int, k: int) -> int:
    return math.comb(n_cand + k - 1, k)


def plan_tests(info: InformationModel, pairs, target: float, current: Prediction, floor: Prediction,
               subset: Sequence[int]) -> dict:
    """Smallest multiset of single tests (one specimen each; a test picked twice is a replicate)
    after which every free parameter's predicted half-width is <= ``target`` %.

    Exhaustive over all sets of 1, 2, ... tests while a size has at most ``EXHAUSTIVE_LIMIT``
    sets (so the size found there is the true minimum), greedy beyond that (each step adds the
    test that most lowers the summed log excess over the target, ties by D-score), up to
    ``MAX_PLAN_TESTS`` tests. Among sets of the minimal size the one with the best D-score wins.
    """
    names = [s.name for s in info.specs]
    hw_now = current.rel_halfwidth_pct
    if current.cov_x is not None and np.all(hw_now <= target):
        return _plan_doc([], pairs, current, current, info, "exhaustive", True,
                         f"the current data already reach {target:g} % for every free parameter", subset)
    blocked = [n for n, v in zip(names, floor.rel_halfwidth_pct) if not (v <= target)]
    if blocked:
        what = "; ".join(f"{n} at best {v:.3g} %" for n, v in zip(names, floor.rel_halfwidth_pct)
                         if n in blocked)
        cand_rates = sorted({r for r, _ in pairs})
        alone = sorted({c.rate_mm_min for c in info.existing
                        if not any(abs(r / c.rate_mm_min - 1) <= 0.02 for r in cand_rates)})
        if alone:
            why = (f"the current tests at {', '.join(f'{r:g}' for r in alone)} mm/min are not among the "
                   "candidate rates and keep their share of the fit's weight (every rate weighs the same) with "
                   "their noise; add those rates to --rates so that replicates can outweigh them")
        else:
            why = "no candidate rate determines these parameters well enough"
        return _plan_doc([], pairs, current, current, info, "none", False,
                         f"the candidates cannot reach {target:g} % for {', '.join(blocked)} ({what}, even with "
                         f"unlimited replicates of every candidate test): {why}", subset)
    n_c = len(pairs)
    best_set, best_pred, method = None, None, "exhaustive"
    k = 0
    while k < MAX_PLAN_TESTS:
        k += 1
        if _sets_of(n_c, k) > EXHAUSTIVE_LIMIT:
            break
        hits = []
        for combo in itertools.combinations_with_replacement(range(n_c), k):
            added = _counts(combo)
            pr = info.predict(added)
            if pr.cov_x is not None and np.all(pr.rel_halfwidth_pct <= target):
                hits.append((d_score(current, pr, subset), combo, pr))
        if hits:
            hits.sort(key=lambda h: -h[0])
            best_set, best_pred = list(hits[0][1]), hits[0][2]
            break
    if best_set is None:
        method = f"exhaustive up to {k - 1} tests, greedy beyond"
        chosen = []
        pr = current
        while len(chosen) < MAX_PLAN_TESTS:
            trial = []
            for c in range(n_c):
                p2 = info.predict(_counts(chosen + [c]))
                trial.append((_excess(p2, target), -d_score(current, p2, subset), c, p2))
            trial.sort(key=lambda t: (t[0], t[1]))
            ex, _, c, p2 = trial[0]
            if ex >= _excess(pr, target) - 1e-12:
                break          # no test helps any more
            chosen.append(c)
            pr = p2
            if ex == 0.0:
                break
        if _excess(pr, target) > 0:
            left = ", ".join(f"{n} {v:.3g} %" for n, v in zip(names, pr.rel_halfwidth_pct) if v > target)
            return _plan_doc(chosen, pairs, pr, current, info, method, False,
                             f"not reached with {len(chosen)} added tests (greedy; still above target: {left}); "
                             "the tests found are listed", subset)
        best_set, best_pred = chosen, pr
        if len(chosen) == k:   # no set of k - 1 tests reaches it (exhaustive): greedy's k is the minimum
            method = f"exhaustive up to {k - 1} tests (none reaches the target), greedy: minimal"
    return _plan_doc(best_set, pairs, best_pred, current, info, method, True,
                     f"{len(best_set)} added test{'s' if len(best_set) != 1 else ''} reach {target:g} % "
                     "for every free parameter", subset)


def _counts(combo) -> list[tuple[int, int]]:
    out: dict[int, int] = {}
    for c in combo:
        out[c] = out.get(c, 0) + 1
    return sorted(out.items())


def _plan_doc(chosen, pairs, pred, current, info, method, reached, statement, subset) -> dict:
    names = [s.name for s in info.specs]
    tests = [{"rate_mm_min": pairs[k][0], "travel_mm": pairs[k][1], "replicates": n}
             for k, n in _counts(chosen)]
    return {"reached": bool(reached), "statement": statement, "method": method,
            "n_tests": int(len(chosen)), "tests": tests,
            "predicted_rel_halfwidth_pct": {n: float(v) for n, v in zip(names, pred.rel_halfwidth_pct)},
            "score": d_score(current, pred, subset) if chosen else 0.0}


def design(fit: FitFolder, *, rates=DEFAULT_RATES_MM_MIN, travels=DEFAULT_TRAVEL_MM,
           replicates=DEFAULT_REPLICATES, target_rel_pct: float = DEFAULT_TARGET_REL_PCT) -> DesignResult:
    """Rank candidate tests for a fit folder and plan the smallest set reaching ``target_rel_pct``."""
    if not (target_rel_pct > 0 and math.isfinite(target_rel_pct)):
        raise UsageError(f"--target-rel must be > 0 %, got {target_rel_pct}")
    if not fit.free:
        raise UsageError("the fit has no free parameters; nothing to design for", source=str(fit.path))
    t0 = time.perf_counter()
    info, noise, pairs = build_information(fit, rates, travels)
    t1 = time.perf_counter()
    current = info.predict()
    floor = info.floor()
    subset = score_subset(current, target_rel_pct)
    cands = rank_candidates(info, pairs, replicates, current, subset)
    t2 = time.perf_counter()
    plan = plan_tests(info, pairs, target_rel_pct, current, floor, subset)
    t3 = time.perf_counter()
    warnings = list(fit.warnings) + list(noise.notes)
    for s in info.specs:
        prm = fit.doc["parameters"][s.name]
        if prm.get("at_bound"):
            warnings.append(f"{s.name} is at a bound of its range: the linearised prediction is unreliable for it")
        elif any(prm.get("ci95_open") or ()):
            warnings.append(f"the 95 % interval of {s.name} is cut at a bound in fit.json: its predicted width "
                            "is a linearisation of a non-linear profile (see current vs current_reported)")
    if current.cov_x is None:
        warnings.append("the current data leave some parameter combination undetermined (singular information)")
    return DesignResult(info=info, noise=noise, fit=fit, current=current, floor=floor, candidates=cands,
                        plan=plan, target_rel_pct=float(target_rel_pct),
                        settings={"rates_mm_min": [float(r) for r in rates], "travel_mm": [float(t) for t in travels],
                                  "replicates": [int(n) for n in replicates], "target_rel_pct": float(target_rel_pct),
                                  "weights": fit.weights, "segments": fit.segments, "grid_points": fit.grid_points,
                                  "score_parameters": [info.specs[j].name for j in subset]},
                        seconds={"sensitivities": t1 - t0, "ranking": t2 - t1, "plan": t3 - t2},
                        warnings=warnings)

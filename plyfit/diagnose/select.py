"""Decide honestly: screen the catalogue, refit the promising effects, accept only on evidence.

Steps (greedy forward selection, at most ``max_effects`` effects):

1. **Screening** (cheap, :func:`screen`). At the current model's optimum, every candidate's
   parameters are moved from "no effect" to a plausible size one at a time; the change of
   the model (a secant, one evaluation per parameter) is a derivative column. Columns are
   projected onto the complement of the current fit's Jacobian (what a refit of the current
   parameters could not do anyway) and the residual is regressed on them (a Gauss-Newton
   step of the augmented model from the current optimum, i.e. the score test direction).
   Reported per candidate: the projected reduction dS of the weighted sum of squares, its
   score statistic dS / (tau s^2) with the residuals' autocorrelation time tau, and -- on the
   map's fixed yardstick -- the projected reduction of the flagged cells' misfit and of the
   map's sum of z^2. Parameters bounded at their null value (a slack cannot be negative) are
   dropped when the regression wants them below it. Refitted: candidates projected to
   remove at least 20 % of the flagged cells' misfit (and to lower the sum of z^2), at most
   :data:`MAX_REFITS`, best first. (The score statistic is reported but not used as a
   filter: with a few effective points per curve it is too blunt to rank effects that act
   on one phase.)
2. **Refit** (:func:`plyfit.diagnose.refit.fit_state`: a multi-start around the current values
   and the screening's linear estimate of the effect parameters; in parallel with ``workers``).
3. **Acceptance** -- all of:
   * delta AICc with an effective sample size, ``n_eff ln(S1/S0) + 2 k + c(K1) - c(K0)``
     (c the small-sample term 2K(K+1)/(n_eff-K-1) of all K parameters, :func:`delta_aicc`),
     at most :data:`DELTA_AIC_MAX` (``delta_aicc_eff``; ``delta_aic_eff`` is the plain AIC
     on the same n_eff). One n_eff for every candidate of a step (:func:`common_n_eff`: that
     of the refit with the lowest cost, the model closest to the global one -- the rule of
     quasi-AIC, where the overdispersion is estimated once from the global model and used
     for all models compared), counting a residual that replicates share once
     (:func:`replicate_n_eff`: specimen scatter and noise are independent between specimens,
     a misfit is not). With each candidate's own n_eff, a candidate that removes more of the
     structured misfit leaves residuals that are *more* autocorrelated relative to their
     size, so its n_eff falls and the better fit got the smaller gain: a temperature offset
     that took the RMSE from 2.29 to 1.02 kPa scored -40 (n_eff 26) while fibre contact, at
     1.39 kPa, scored -44 (n_eff 46). Counting 11 curves as 11 when three replicates share
     their residual (correlation 0.95 on clean series, the specimens' h(x) against the card's)
     made a fibre_contact that took up that shared residual look like evidence;
   * the 95 % interval (Wald, autocorrelation-inflated, from the fit engine) of at least
     one effect parameter excludes its no-effect value, and no effect parameter ran to the
     edge of its plausible range;
   * the candidate explains the flagged cells: their RMS mean residual falls by at least
     :data:`FLAGGED_REDUCTION` (a practically relevant improvement, not noise shaving), *or*
     what it leaves there is noise (:func:`flagged_left`: the flagged cells were significant
     before -- some cell, or their sum of z^2 against its Satterthwaite chi^2 on their
     correlation -- and after the refit no flagged cell is significant and their sum of z^2
     is within chance at :data:`ALPHA_EXPLAINED`; a share of 60 % says nothing once the
     misfit is down to the noise: the temperature offset above removed 54 % of the flagged
     misfit with the RMSE at the clean series' level). The second branch does not apply in
     the continuation step, whose cells were never significant. And the effect acts there: at least :data:`SHARE_MIN` of its own cell-level change (the
     model with minus without it, same base parameters, in z units) lies in the flagged cells
     (:func:`effect_share`) -- an effect that acts elsewhere and is compensated there by the
     refitted parameters is not credited with a misfit it removes by accident;
   * leave-one-rate-out: refitted without each rate in turn, the candidate predicts the
     left-out rates better than the current model: the geometric mean over rates of the
     held-out RMSE falls (i.e. the mean log-ratio after/before is negative).
   Of the accepted candidates the one that predicts the held-out rates best joins the model
   (:func:`best_of`); repeat while cells remain flagged. When none is left after the first
   effect, one continuation step takes the cells that still lean (|z| >= 1) as the flagged
   ones (``plyfit.diagnose.run._select``); the model is then checked for parsimony across
   kinds (``run._parsimony``, :func:`cancellation`).
4. **Identifiability** (:func:`absorption`): each catalogue effect not in the final model is
   simulated at its plausible size on top of the final model (noise-free, on the
   recordings' own grids and histories), and the final model *without* it is refitted to
   that simulation. When the effect matters at that size (>= 0.5 kPa in some cell), the
   refit takes it up (it was visible before the refit, or the refit removed at least half of
   it), leaves no significant cell on the real data's yardstick and moves some fitted
   parameter by 5 % or more (or two standard errors), the effect is not identifiable from
   these recordings: it is listed with those parameters (``absorbed_by``), how far every
   fitted parameter moved (``parameter_shift_pct``) and how much of it the refit absorbed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..fit.predictor import BasePredictor
from . import interlayer_shape
from .effects import EFFECTS, get_effect
from .predictor import EffectModel

DELTA_AIC_MAX = -4.0
FLAGGED_REDUCTION = 0.6
ALPHA_EXPLAINED = 0.05
SHARE_MIN = 0.1
SCREEN_FLAGGED_MIN = 0.2
MAX_REFITS = 4
ABSORB_MIN_KPA = 0.5
ABSORBED_FRACTION = 0.5
SHIFT_PCT = 5.0


# --- the model context, in the main process and in every worker ----------------------------

_CTX: dict = {}


def _init_context(card, recordings, segments, grid_points, free):
    _CTX.clear()
    _CTX.update(card=card, recordings=list(recordings), segments=segments,
                grid_points=grid_points, free=list(free))
    _CTX["base"] = BasePredictor(card, recordings, segments=segments, grid_points=grid_points)


def _base() -> BasePredictor:
    return _CTX["base"]


def model_effect(name: str):
    """A catalogue effect, or the interlayer-shape rival (:mod:`plyfit.diagnose.interlayer_shape`),
    which refits like one but is not in the catalogue."""
    return interlayer_shape.SHAPE if name == interlayer_shape.NAME else get_effect(name)


def build_model(effect_names: Sequence[str], values: dict | None = None,
                base: BasePredictor | None = None) -> EffectModel:
    """The model with ``effect_names``, its specs started at ``values`` (clipped to bounds)."""
    base = base or _base()
    values = values or {}
    specs = [s.with_value(min(max(values.get(s.name, s.value), s.lower), s.upper)) for s in base.specs]
    effects = [model_effect(n) for n in effect_names]
    start = {}
    for e in effects:
        for p in e.parameters:
            v = values.get(p.name, p.null)
            start[p.name] = min(max(v, p.lower), p.upper)
    return EffectModel(base, effects, start, base_specs=specs)


def _free_of(effect_names, fixed=()) -> list[str]:
    """Free parameters: the baseline's and the effects', minus those ``fixed`` (measured in the data)."""
    free = list(_CTX["free"])
    for n in effect_names:
        free += [p for p in model_effect(n).parameter_names if p not in fixed]
    return free


def _fit_task(effect_names, start_values, seed, fixed=(), n_starts=0, n_refine=2):
    """Refit the model with ``effect_names`` from ``start_values``; with ``n_starts`` > 0 a
    multi-start (Latin-hypercube points around the start, screened coarsely, the best
    ``n_refine`` refined, :func:`plyfit.diagnose.refit.multistart`) guards a candidate against
    losing by a local minimum."""
    from .refit import fit_state
    model = build_model(effect_names, start_values)
    return fit_state(model, _free_of(effect_names, fixed), effect_names, seed=seed, n_starts=n_starts,
                     n_refine=n_refine, fixed=fixed)


def _loro_task(effect_names, values, fixed=()):
    """Leave-one-rate-out of one fitted model (all its rate refits in lockstep,
    :func:`plyfit.diagnose.refit.loro`), summarised by :func:`loro_summary`."""
    from .refit import loro
    model = build_model(effect_names, values)
    return loro_summary(loro(model, _free_of(effect_names, fixed), values))


def loro_summary(rows) -> dict:
    """Held-out summary: the geometric mean over rates of the left-out rate's RMSE -- one badly
    extrapolated rate (the rate law beyond the fitted range) must not outweigh a clear gain at
    the others, nor hide a loss."""
    errs = np.array([r["rmse_kPa"] for r in rows], float)
    ok = errs.size and np.all(np.isfinite(errs)) and np.all(errs > 0)
    return {"per_rate": list(rows), "rmse_kPa": float(np.exp(np.mean(np.log(errs)))) if ok else float("inf")}


def loro_many(runner, models: Sequence[tuple]) -> list[dict]:
    """Leave-one-rate-out of several fitted models ``(effect_names, values, fixed)``, one task
    per model (its rate refits in lockstep), spread over the workers."""
    return runner.map(_loro_task, [tuple(m) for m in models])


def _absorb_chunk(final_names, values, effect_names, fixed=()):
    """Simulate each of ``effect_names`` at its plausible size on the final model and refit the
    final model without it (all refits in lockstep, :func:`plyfit.diagnose.refit.absorb_many`)."""
    from .refit import absorb_many
    model = build_model(final_names, values)
    sims, truths = [], []
    for name in effect_names:
        truth = dict(values)
        truth.update(get_effect(name).plausible_values())
        sims.append(build_model(list(final_names) + [name], truth))
        truths.append(truth)
    return absorb_many(model, sims, truths, _free_of(final_names, fixed), values, list(effect_names))


def _absorb_task(final_names, values, effect_name, fixed=()):
    """One effect of :func:`_absorb_chunk`."""
    got = _absorb_chunk(final_names, values, [effect_name], fixed)
    return got[0] if got else None


# --- running tasks ---------------------------------------------------------------------------

class Runner:
    """Runs tasks in this process (``workers=1``) or in a pool of processes
    (:func:`plyfit.parallel.open_pool`; every worker builds the model context once)."""

    def __init__(self, card, recordings, *, segments, grid_points, free, workers: int = 1,
                 scheduler: str | None = None):
        from ..parallel import open_pool

        self.workers = max(1, int(workers))
        _init_context(card, recordings, segments, grid_points, free)
        # the workers start now: they import and build their context while this process
        # fits the baseline
        self.pool = None
        if self.workers > 1 or scheduler is not None:   # scheduler: a dask cluster (plyfit[dask])
            self.pool = open_pool(self.workers, initializer=_init_context, scheduler=scheduler,
                                  initargs=(card, recordings, segments, grid_points, free))

    def map(self, fn, argsets: Sequence[tuple]) -> list:
        """``[fn(*a) for a in argsets]``, in the workers when there is more than one task."""
        if self.pool is None or len(argsets) <= 1:
            return [fn(*a) for a in argsets]
        return self.pool.map(fn, argsets)

    def close(self):
        """Stop the workers (joined; none is left behind)."""
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    def terminate(self):
        """Stop the workers now (after an error or an interrupt)."""
        if self.pool is not None:
            self.pool.terminate()
            self.pool = None


# --- screening -------------------------------------------------------------------------------

@dataclass
class Screened:
    effect: str
    delta_S: float
    score: float
    flagged_reduction: float
    z2_reduction: float
    estimate: dict
    note: str = ""

    def as_dict(self) -> dict:
        return {"effect": self.effect, "projected_rss_reduction": _r(self.delta_S),
                "score": _r(self.score, 4), "projected_flagged_reduction": _r(self.flagged_reduction, 4),
                "projected_cell_chi2_reduction": _r(self.z2_reduction, 4),
                "estimate": {k: _r(v) for k, v in self.estimate.items()},
                **({"note": self.note} if self.note else {})}


def _cell_rms(locator, model, keys) -> float:
    """RMS over cells ``keys`` (rate, phase) of the replicate-mean residual of ``model``."""
    if not keys:
        return 0.0
    m, _, _, _ = locator.cell_means(model)
    vals = []
    for rate, ph in keys:
        for g in locator.groups:
            if abs(locator.group_rate(g) - rate) <= 1e-9 * max(1.0, rate):
                xs = [m[i][ph] for i in g if ph in m[i]]
                if xs:
                    vals.append(float(np.mean(xs)))
    return float(np.sqrt(np.mean(np.square(vals)))) if vals else 0.0


def _z2(mp) -> float:
    return float(sum(c.z * c.z for c in mp.cells))


def screen(state: dict, candidates: Sequence[str], locator, flagged_keys, card, recordings,
           yardstick: dict) -> list[Screened]:
    """Projected improvement of every candidate at the current optimum (module docstring, 1)."""
    J = state["jacobian"]
    r0 = state["residuals"]
    w = state["w"]
    owner = state["owner"]
    active = sorted(set(owner.tolist()))
    n, p = J.shape
    q = np.linalg.qr(J)[0] if p else np.zeros((n, 0))
    s2 = state["cost"] / max(n - p, 1)
    scale = state["tau"] * s2
    cur_model = build_model(state["effects"], state["values"])
    y0 = cur_model(state["values"])
    base_cells = _cell_rms(locator, y0, flagged_keys)
    z2_0 = _z2(locator.map(y0, **yardstick))
    cuts = np.cumsum([locator.grids[i].n_points for i in active])[:-1]
    out = []
    for name in candidates:
        eff = get_effect(name)
        why = eff.not_applicable(card, recordings)
        if why:
            out.append(Screened(name, 0.0, 0.0, 0.0, 0.0, {}, f"not applicable: {why}"))
            continue
        model = build_model(list(state["effects"]) + [name], state["values"])
        cols, pars = [], []
        for prm in eff.parameters:
            v = dict(state["values"])
            v.update(eff.null_values())
            step = prm.plausible - prm.null
            v[prm.name] = prm.plausible
            try:
                y = model(v)
            except Exception:  # noqa: BLE001 - a failing candidate just scores zero
                continue
            dy = np.concatenate([y[i] - y0[i] for i in active])
            if np.max(np.abs(dy)) > 0:
                cols.append(w * dy / step)
                pars.append(prm)
        est: dict[str, float] = {}
        dS = 0.0
        r_new = r0
        while cols:
            C = np.column_stack(cols)
            Cp = C - q @ (q.T @ C)
            beta, *_ = np.linalg.lstsq(Cp, r0, rcond=None)
            # r = w (meas - y); the model grows by (C beta)/w, so r_new = r0 - Cp beta.
            bad = [k for k, prm in enumerate(pars)
                   if (prm.null <= prm.lower and beta[k] < 0) or (prm.null >= prm.upper and beta[k] > 0)]
            if bad:
                del cols[bad[0]], pars[bad[0]]
                continue
            fitted = Cp @ beta
            dS = float(fitted @ fitted)
            r_new = r0 - fitted
            est = {prm.name: float(np.clip(prm.null + b, prm.lower, prm.upper)) for prm, b in zip(pars, beta)}
            break
        score = dS / scale if scale > 0 else 0.0
        red, dz2 = 0.0, 0.0
        if dS > 0:
            parts = dict(zip(active, np.split(r_new / w, cuts)))
            model_new = [locator.grids[i].measured_kPa - parts[i] if i in parts else None
                         for i in range(len(locator.grids))]
            after = _cell_rms(locator, model_new, flagged_keys)
            red = 1.0 - after / base_cells if base_cells > 0 else 0.0
            dz2 = z2_0 - _z2(locator.map(model_new, **yardstick))
        note = "" if cols else "no effect on these recordings' model (e.g. the model already follows d(t))"
        out.append(Screened(name, dS, score, red, dz2, est, note))
    out.sort(key=lambda s: -s.flagged_reduction)
    return out


def promising(screened: Sequence[Screened], limit: int = MAX_REFITS) -> list[Screened]:
    """Candidates worth a refit: projected to remove >= 20 % of the flagged cells' misfit and to
    lower the map's sum of z^2, best (largest flagged reduction) first."""
    keep = [s for s in screened if s.delta_S > 0 and s.flagged_reduction >= SCREEN_FLAGGED_MIN
            and s.z2_reduction > 0]
    return keep[:limit]


# --- acceptance ------------------------------------------------------------------------------

@dataclass
class Assessment:
    effect: str
    fit: dict
    delta_aic_eff: float
    ci_excludes_null: bool
    flagged_before_kPa: float
    flagged_after_kPa: float
    held_out_before: float | None = None
    held_out_after: float | None = None
    loro: dict | None = None
    share: float | None = None
    accepted: bool = False
    reasons: list = field(default_factory=list)
    names: list = field(default_factory=list)
    n_eff: float | None = None
    flagged_left: dict | None = None
    delta_aicc: float | None = None

    @property
    def effects(self) -> list[str]:
        return self.names or [self.effect]

    @property
    def flagged_reduction(self) -> float:
        b = self.flagged_before_kPa
        return 1.0 - self.flagged_after_kPa / b if b > 0 else 0.0

    def passes_cheap(self) -> bool:
        return not self.reasons

    def as_dict(self) -> dict:
        return {"effect": self.effect, "accepted": self.accepted,
                "delta_aic_eff": _r(self.delta_aic_eff), "ci_excludes_no_effect": self.ci_excludes_null,
                "flagged_cells_rms_kPa_before": _r(self.flagged_before_kPa),
                "flagged_cells_rms_kPa_after": _r(self.flagged_after_kPa),
                "held_out_rmse_before": _r(self.held_out_before), "held_out_rmse_after": _r(self.held_out_after),
                "effect_share_in_flagged_cells": _r(self.share, 4),
                "n_eff_common": _r(self.n_eff, 4), "delta_aicc_eff": _r(self.delta_aicc),
                **({"flagged_cells_left": self.flagged_left} if self.flagged_left else {}),
                "rmse_kPa_after": _r(self.fit.get("rmse_kPa")),
                "parameters": {p: _r(self.fit["values"][p]) for n in self.effects
                               for p in get_effect(n).parameter_names},
                "rejected_because": list(self.reasons)}


def _r(x, nd=6):
    if x is None:
        return None
    x = float(x)
    return float(f"{x:.{nd}g}") if math.isfinite(x) else None


def effect_share(cand: dict, effect: str, locator, flagged_keys, yardstick: dict | None) -> float:
    """Where the fitted effect itself acts: the share of its cell-level change (in z units on the
    fixed yardstick) that falls in the flagged cells.

    The change is the candidate model minus the same model with this effect's parameters at
    "no effect" (same base parameters). An effect that mainly acts elsewhere -- and is
    compensated there by the refitted parameters -- only removes the flagged misfit by
    accident, whatever the numbers say.
    """
    names = [effect] if isinstance(effect, str) else list(effect)
    model = build_model(cand["effects"], cand["values"])
    off = dict(cand["values"])
    for n in names:
        off.update(get_effect(n).null_values())
    y_on, y_off = model(cand["values"]), model(off)
    mp = locator.map(_as_model(locator, y_on, y_off), **(yardstick or {}))
    z2 = {(c.rate_mm_min, c.phase): c.z * c.z for c in mp.cells}
    total = sum(z2.values())
    keys = {(float(r), p) for r, p in flagged_keys}
    inside = sum(v for (r, p), v in z2.items() if any(abs(r - fr) <= 1e-9 * max(1.0, r) and p == fp
                                                     for fr, fp in keys))
    return inside / total if total > 0 else 0.0


def cancellation(cand: dict, effects: Sequence[str], locator) -> float:
    """How much the effects of a combination cancel: RMS over the map's cells of the change
    of all of them together (the model minus the same model with every one at "no effect")
    over the sum of the RMS changes of each alone (only it at "no effect"). 1 for changes
    in the same direction, ~0.71 for changes in different cells, near 0 when two large
    effects mostly undo each other (e.g. a growing tau_y against a shrinking contact area)."""
    names = list(effects)
    if len(names) < 2:
        return 1.0
    model = build_model(cand["effects"], cand["values"])
    on = cand["values"]
    offs = []
    for n in names:
        v = dict(on)
        v.update(get_effect(n).null_values())
        offs.append(v)
    all_off = dict(on)
    for n in names:
        all_off.update(get_effect(n).null_values())
    ys = model.predict_many([on, all_off] + offs)
    if any(y is None for y in ys):
        return 1.0

    def rms(y_a, y_b):
        mp = locator.map(_as_model(locator, y_a, y_b))
        return _rms_cells(mp)
    together = rms(ys[0], ys[1])
    alone = sum(rms(ys[0], y) for y in ys[2:])
    return together / alone if alone > 0 else 1.0


def aicc_correction(n_eff: float, k: int) -> float:
    """The small-sample term of AICc, 2 k (k + 1) / (n - k - 1) (Hurvich & Tsai 1989; Burnham &
    Anderson advise AICc whenever n/k < 40 -- here n_eff is 15-50 for 4-7 parameters); inf
    when n_eff <= k + 1."""
    d = n_eff - k - 1.0
    return 2.0 * k * (k + 1.0) / d if d > 0 else float("inf")


def delta_aicc(n_eff: float, S0: float, S1: float, k0: int, k1: int) -> float:
    """AICc of a model with ``k1`` parameters and weighted sum of squares ``S1`` minus that of
    one with ``k0`` and ``S0``, both on the effective sample size ``n_eff``."""
    return (n_eff * math.log(max(S1, 1e-300) / max(S0, 1e-300)) + 2.0 * (k1 - k0)
            + aicc_correction(n_eff, k1) - aicc_correction(n_eff, k0))


def common_n_eff(fits: Sequence[dict], locator=None) -> float | None:
    """The effective sample size every candidate of one step is judged with (module
    docstring, 3): that of the converged refit with the lowest cost (the model closest to
    the global one), counting the correlation of its residuals between replicates
    (:func:`replicate_n_eff`) when ``locator`` is given. None without a converged refit."""
    ok = [f for f in fits if f.get("converged") and math.isfinite(f.get("n_eff", float("nan")))]
    if not ok:
        return None
    best = min(ok, key=lambda f: f["cost"])
    return replicate_n_eff(best, locator) if locator is not None else float(best["n_eff"])


def replicate_n_eff(state: dict, locator) -> float:
    """Effective sample size of a fitted model's residuals, within curves and between
    replicates (module docstring, 3).

    Within a curve: n_i / tau_i (integrated autocorrelation time of its weighted residual).
    Between the m_g replicates of a rate: a residual they share (a misfit of the model, not
    specimen scatter or noise, which are independent between specimens) makes them one
    curve rather than m_g; with rho_g the mean pairwise uncentred correlation of their
    residual curves (clipped to [0, 1]) the rate counts sum_i n_i/tau_i / (1 + (m_g - 1) rho_g).
    """
    from ..fit.uncertainty import integrated_autocorrelation_time
    r, owner = np.asarray(state["residuals"], float), np.asarray(state["owner"])
    per = {int(i): r[owner == i] for i in np.unique(owner)}
    total = 0.0
    for g in locator.groups:
        curves = [per[i] for i in g if i in per and per[i].size >= 3]
        if not curves:
            continue
        neff = sum(c.size / integrated_autocorrelation_time(c) for c in curves)
        rho = 0.0
        if len(curves) >= 2:
            k = min(c.size for c in curves)
            cs = [c[:k] for c in curves]
            pairs = [float(a @ b) / math.sqrt(float(a @ a) * float(b @ b))
                     for j, a in enumerate(cs) for b in cs[j + 1:] if float(a @ a) > 0 and float(b @ b) > 0]
            rho = float(np.clip(np.mean(pairs), 0.0, 1.0)) if pairs else 0.0
        total += neff / (1.0 + (len(curves) - 1) * rho)
    return float(total) if total > 0 else float(state["n_eff"])


def _z_sub(mp, keys):
    """z and their correlation (the map's, :func:`plyfit.diagnose.locate._z_correlation`) of
    the cells ``keys`` of map ``mp``."""
    idx = []
    for r, p in keys:
        for k, c in enumerate(mp.cells):
            if abs(c.rate_mm_min - r) <= 1e-9 * max(1.0, r) and c.phase == p:
                idx.append(k)
                break
    z = np.array([mp.cells[k].z for k in idx], float)
    R = mp.info.get("z_corr")
    R = None if R is None or np.size(R) == 0 else np.asarray(R)[np.ix_(idx, idx)]
    return idx, z, R


def flagged_left(locator, current: dict, cand: dict, flagged_keys, yardstick: dict) -> dict:
    """Is what the candidate leaves in the flagged cells noise (module docstring, 3)? On the
    fixed yardstick: before, some flagged cell significant or their sum of z^2 beyond
    chance (Satterthwaite on their correlation, :func:`plyfit.diagnose.adequacy.effective_chi2`,
    level :data:`ALPHA_EXPLAINED`); after, no flagged cell significant and their sum of z^2
    within chance at that level."""
    from .adequacy import effective_chi2
    from scipy import stats

    def test(model):
        mp = locator.map(model, **yardstick)
        idx, z, R = _z_sub(mp, flagged_keys)
        if not idx:
            return False, 1.0
        c, nu = effective_chi2(R, len(idx))
        p = float(stats.chi2.sf(float(z @ z) / c, nu))
        return any(mp.cells[k].significant for k in idx), p
    sig0, p0 = test(current["model_kPa"])
    sig1, p1 = test(cand["model_kPa"])
    explained = bool((sig0 or p0 < ALPHA_EXPLAINED) and not sig1 and p1 >= ALPHA_EXPLAINED)
    return {"significant_before": bool(sig0), "p_before": _r(p0, 4), "significant_after": bool(sig1),
            "p_after": _r(p1, 4), "explained_to_noise": explained}


def assess(current: dict, cand: dict, effect, locator, flagged_keys,
           yardstick: dict | None = None, *, n_eff: float | None = None,
           to_noise: bool = True) -> Assessment:
    """The cheap acceptance criteria of a refitted candidate (module docstring, 3). ``effect``
    is one effect name or, for a pair added together, a list of names: then every one of them
    needs a parameter whose interval excludes "no effect". ``n_eff``: the step's common
    effective sample size (:func:`common_n_eff`; default the candidate's own). ``to_noise``:
    whether a candidate that leaves the flagged cells at noise level passes the flagged-cell
    rule without removing 60 % of their misfit (not in the continuation step, whose cells
    were never significant)."""
    names = [effect] if isinstance(effect, str) else list(effect)
    effs = [get_effect(n) for n in names]
    k = len([p for e in effs for p in e.parameter_names if p in cand["free"]])
    S0, S1 = current["cost"], cand["cost"]
    n_eff = cand["n_eff"] if n_eff is None else float(n_eff)
    daic = n_eff * math.log(max(S1, 1e-300) / max(S0, 1e-300)) + 2.0 * k

    def excludes(e):
        for prm in e.parameters:
            ci = cand["ci95"].get(prm.name)
            if ci is not None and ci[0] is not None and ci[1] is not None and (ci[0] > prm.null or ci[1] < prm.null):
                return True
        return False
    excl = all(excludes(e) for e in effs)
    effect = names[0] if len(names) == 1 else "+".join(names)
    before = _cell_rms(locator, current["model_kPa"], flagged_keys)
    after = _cell_rms(locator, cand["model_kPa"], flagged_keys)
    a = Assessment(effect, cand, daic, excl, before, after)
    a.names = names
    a.n_eff = n_eff
    k1 = len(cand["free"])
    k0 = len(current["free"]) if "free" in current else k1 - k
    a.delta_aicc = delta_aicc(n_eff, S0, S1, k0, k1)
    a.share = effect_share(cand, names, locator, flagged_keys, yardstick) if yardstick is not None else None
    if not cand["converged"]:
        a.reasons.append("the refit did not converge")
    if a.delta_aicc > DELTA_AIC_MAX:
        a.reasons.append(f"delta AICc (effective sample size {n_eff:.3g}) {a.delta_aicc:.1f} > {DELTA_AIC_MAX:g}")
    if not excl:
        a.reasons.append("the 95 % interval of its parameters includes 'no effect'" if len(names) == 1 else
                         "for one of the pair the 95 % interval of its parameters includes 'no effect'")
    at_edge = [p.name for e in effs for p in e.parameters if p.name in cand["free"] and cand["at_bound"].get(p.name)
               and cand["values"][p.name] != p.null]
    if at_edge:
        a.reasons.append(f"{', '.join(at_edge)} ran to the edge of its plausible range "
                         "(the effect is being used to mimic something else)")
    if a.share is not None and a.share < SHARE_MIN:
        a.reasons.append(f"only {100 * a.share:.0f} % of the effect's own change falls in the flagged cells "
                         f"(< {100 * SHARE_MIN:.0f} %): it acts elsewhere and removes the misfit by accident")
    if a.flagged_reduction < FLAGGED_REDUCTION:
        if to_noise and yardstick is not None and cand.get("model_kPa") is not None:
            a.flagged_left = flagged_left(locator, current, cand, flagged_keys, yardstick)
        if not (a.flagged_left and a.flagged_left["explained_to_noise"]):
            a.reasons.append(f"the flagged cells' misfit falls by only {100 * a.flagged_reduction:.0f} % "
                             f"(< {100 * FLAGGED_REDUCTION:.0f} %)"
                             + (" and what is left there is more than noise" if a.flagged_left else ""))
    return a


def finish_assessment(a: Assessment, loro_before: dict, loro_after: dict) -> Assessment:
    a.held_out_before = loro_before["rmse_kPa"]
    a.held_out_after = loro_after["rmse_kPa"]
    a.loro = loro_after
    if not (a.held_out_after < a.held_out_before):
        a.reasons.append(f"held-out rates are not predicted better ({a.held_out_after:.3g} vs "
                         f"{a.held_out_before:.3g} kPa)")
    a.accepted = not a.reasons
    return a


def best_of(accepted: Sequence[Assessment]) -> Assessment:
    """The accepted candidate that predicts held-out rates best (ties: lower delta AIC).

    Held-out prediction rather than delta AIC decides between rivals: with residuals as
    autocorrelated as these (a few effective points per curve) AIC differences of a few
    units are noise, while a left-out rate is an independent test.
    """
    return min(accepted, key=lambda a: (round(a.held_out_after, 9), _aicc(a)))


def _aicc(a: Assessment) -> float:
    return a.delta_aicc if a.delta_aicc is not None else a.delta_aic_eff


# --- identifiability -------------------------------------------------------------------------

def _max_cell(mp) -> float:
    return max((abs(c.mean_residual_kPa) for c in mp.cells), default=0.0)


def absorption_entry(result: dict, locator, yardstick: dict, final: dict) -> dict | None:
    """Turn an absorption simulation into a ``not_identifiable`` entry, or None (module docstring, 4).

    Listed when the effect changes some cell by at least 0.5 kPa at its plausible size, after
    the refit no cell of the map is significant on the real data's yardstick (these
    recordings could not reveal it), the refit took it up -- it would have been visible
    without the refit, or the refit removed at least half of its cell-level change -- and at
    least one parameter moved by 5 % or more (or by more than two of its standard errors):
    those are ``absorbed_by``. An effect that is merely too small to see at that size and
    is not mimicked by the parameters is not listed. ``absorbed_fraction`` (share of the
    cell-level change the refit took up) tells a near-exact confounding (close to 1) from
    an effect that the refit hides in the specimen scatter.
    """
    before = locator.map(_as_model(locator, result["y_sim"], result["y_final"]), **yardstick)
    after = locator.map(_as_model(locator, result["y_sim"], result["y_refit"]), **yardstick)
    if after.significant:
        return None
    rms_b = _rms_cells(before)
    rms_a = _rms_cells(after)
    absorbed_fraction = 1.0 - rms_a / rms_b if rms_b > 0 else 0.0
    if _max_cell(before) < ABSORB_MIN_KPA or not (before.significant or absorbed_fraction >= ABSORBED_FRACTION):
        return None
    shift, absorbed = {}, []
    for name, v in result["refit"].items():
        v0 = final["values"][name]
        if v0 == 0:
            continue
        pct = 100.0 * (v / v0 - 1.0)
        shift[name] = round(pct, 2)
        se = final["stderr"].get(name)
        if abs(pct) >= SHIFT_PCT or (se and abs(v - v0) > 2.0 * se and abs(pct) >= 1.0):
            absorbed.append(name)
    if not absorbed:
        return None
    eff = get_effect(result["effect"])
    return {"effect": result["effect"], "absorbed_by": absorbed, "parameter_shift_pct": shift,
            "plausible_size": eff.plausible_values(),
            "misfit_before_refit_kPa": _r(_max_cell(before), 4),
            "misfit_after_refit_kPa": _r(_max_cell(after), 4),
            "visible_before_refit": bool(before.significant),
            "absorbed_fraction": _r(absorbed_fraction, 3),
            "note": (f"at this size the effect changes the rate x phase cells by up to "
                     f"{_max_cell(before):.2g} kPa; after a refit ({', '.join(absorbed)} move) "
                     f"{_max_cell(after):.2g} kPa are left, inside specimen scatter and noise")}


def _rms_cells(mp) -> float:
    vals = [c.mean_residual_kPa for c in mp.cells]
    return float(np.sqrt(np.mean(np.square(vals)))) if vals else 0.0


def _as_model(locator, data, model):
    """A map of ``data - model``: Locator.map maps measured - model, so feed data as the
    reference through a shifted model (measured - (model + measured - data))."""
    out = []
    for i, g in enumerate(locator.grids):
        if data[i] is None or model[i] is None:
            out.append(None)
            continue
        out.append(g.measured_kPa - (np.asarray(data[i]) - np.asarray(model[i])))
    return out


def candidate_names(current: Sequence[str], only: Sequence[str] | None = None) -> list[str]:
    names = list(only) if only else list(EFFECTS)
    return [n for n in names if n not in current]

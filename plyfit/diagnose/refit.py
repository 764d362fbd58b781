"""The refits of a diagnosis, cheap enough to run dozens of them: multi-start candidate fits,
leave-one-rate-out and the identifiability refits, each in lockstep where problems share a model.

Why not :func:`plyfit.fit.engine.fit` for every refit: a diagnosis compares ~10-20 models
(baseline, candidates, pairs) and refits each of them again without every rate and against
simulated effects; the engine's settings are made for one fit whose numbers a user reads
(24 starts, a polish to a relative cost change of 1e-10, profiles). Here:

* **Multi-start** (:func:`multistart`): ``n_starts`` Latin-hypercube points in the start box
  around the start (the engine's box and sampling), their costs at the coarse time step
  (:data:`plyfit.fit.predictor.COARSE`) in one stacked call; the start and the best
  ``n_refine - 1`` of them are refined in lockstep (:func:`plyfit.fit.problem.solve_many`,
  :data:`REFINE_ROUNDS` rounds), also at the coarse time step -- this stage only has to find
  the right basin -- and the best is polished at full resolution by ``least_squares`` to a
  relative cost change of :data:`POLISH_TOL`. With ~1800 points and a few hundred effective
  ones, 1e-8 moves a delta AIC by < 1e-5 and a parameter by < 0.01 of its standard error
  (cost excess dS/S ~ (dx/se)^2 / n).
* **Uncertainty at the optimum**: the fit engine's method (central-difference Jacobian in one
  stacked call, per-curve sandwich covariance with each curve's integrated autocorrelation
  time, Wald intervals in x on the t quantile of n_eff, :mod:`plyfit.fit.uncertainty`).
* **Leave-one-rate-out** (:func:`loro`): the refits without each rate group of one model,
  solved together in lockstep (one stacked model call per round for all of them) at the
  coarse time step for :data:`LORO_ROUNDS` rounds from the joint optimum. Held-out RMSEs
  are compared between models refitted the same way; on the mixed blind cases the coarse
  step changed them by < 0.5 % (the held-out misfit is the rate law's extrapolation, ~1-10
  kPa, the coarse step's own error ~0.1 kPa), less than 15 rounds instead of 10 do.
* **Identifiability** (:func:`absorb_many`): every effect simulated at its plausible size on
  the final model and the final model refitted to each simulation -- all refits share the
  final model, so they run in lockstep; simulation and refits use the coarse time step,
  the same for both, so its discretisation error cancels in the comparison of simulation
  and refit.
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Sequence

import numpy as np

from ..fit.engine import latin_hypercube
from ..fit.grid import rate_groups
from ..fit.problem import PENALTY_KPA, FitProblem, solve_many
from ..fit.uncertainty import (at_bound, covariance, effective_sample_size, summarise_values,
                               t_quantile, wald_interval)

REFINE_ROUNDS = 6
POLISH_TOL = 1e-8
POLISH_NFEV = 60
LORO_ROUNDS = 10
ABSORB_ROUNDS = 20


def multistart(problem: FitProblem, x_init: np.ndarray, *, seed: int, n_starts: int, n_refine: int):
    """Best solution of the multi-start (module docstring); returns a
    :class:`~plyfit.fit.problem.Solution` polished at full resolution."""
    cands = [np.asarray(x_init, float)]
    if n_starts > 0 and problem.p:
        rng = np.random.default_rng(seed)
        v_init = problem.values_of(x_init)
        X = latin_hypercube(rng, n_starts, [s.start_box(v_init[s.name]) for s in problem.free_specs])
        costs = [problem.cost_of(r) for r in problem.residuals_many([x_init, *X], coarse=True)]
        ok = [k for k in np.argsort(costs[1:]) if costs[1 + k] < 0.5 * problem.n * PENALTY_KPA ** 2]
        cands += [X[k] for k in ok[:max(n_refine - 1, 0)]]
    if len(cands) > 1:
        with coarse(problem.predictor):
            sols = solve_many([problem] * len(cands), cands, max_iter=REFINE_ROUNDS, tol=1e-6)
        x0 = sols[int(np.argmin([s.cost for s in sols]))].x
    else:
        x0 = cands[0]
    return problem.solve(x0, max_nfev=POLISH_NFEV, tol=POLISH_TOL)


def state_at(problem: FitProblem, sol, effects: Sequence[str], fixed: Sequence[str] = ()) -> dict:
    """The state of a fitted model (values, cost, n_eff, Wald intervals, Jacobian, residuals,
    model on the grids): what the selection compares (keys of ``run._state_from_result``)."""
    model = problem.predictor
    x = np.asarray(sol.x, float)
    pred = problem.predict_x([x])[0]
    r = problem.residual_of(pred)
    cost = problem.cost_of(r)
    penalised = pred is None or cost >= 0.25 * problem.n * PENALTY_KPA ** 2
    ess = effective_sample_size(problem, r)
    J = problem.jacobian(x, central=True) if problem.p else np.zeros((problem.n, 0))
    cov = covariance(problem, J, r, cost, ess)
    q = t_quantile(ess["n_eff"], problem.p)
    se_units = summarise_values(problem, x, cov["se_x"])
    bound = at_bound(problem, x)
    values = problem.values_of(x)
    ci95, stderr, at_b = {}, {}, {}
    for s in model.specs:
        n = s.name
        if n not in problem.free:
            ci95[n], stderr[n], at_b[n] = None, None, False
            continue
        j = problem.free.index(n)
        at_b[n] = bool(bound[j])
        se_x = cov["se_x"][j]
        stderr[n] = float(se_units[n]) if np.isfinite(se_units[n]) else None
        if np.isfinite(se_x):
            lo, hi = wald_interval(x[j], se_x, q)
            spec = problem.free_specs[j]
            ci95[n] = [spec.from_x(max(lo, problem.lower[j])), spec.from_x(min(hi, problem.upper[j]))]
        else:
            ci95[n] = None
    res_kpa = [] if pred is None else [problem.predictor.grids[i].measured_kPa - pred[i] for i in problem.active]
    allres = np.concatenate(res_kpa) if res_kpa else np.array([np.nan])
    warnings = [] if sol.success and not penalised else [f"the fit did not converge: {sol.message}"]
    if cov["cov_x"] is None and problem.p:
        warnings.append("the Jacobian is (nearly) singular: standard errors not available")
    return {"effects": list(effects), "fixed": list(fixed), "values": dict(values), "free": list(problem.free),
            "cost": float(cost), "n": int(problem.n), "n_eff": float(ess["n_eff"]), "tau": float(ess["tau"]),
            "rmse_kPa": float(math.sqrt(np.mean(allres * allres))),
            "weighted_rmse_kPa": math.sqrt(cost / problem.n), "converged": bool(sol.success and not penalised),
            "ci95": ci95, "stderr": stderr, "at_bound": at_b, "jacobian": J, "residuals": np.asarray(r),
            "w": np.asarray(problem.w), "owner": np.asarray(problem.owner), "x": x,
            "model_kPa": [None if pred is None or pred[i] is None else np.asarray(pred[i])
                          for i in range(len(model.recordings))],
            "n_evaluations": int(sol.nfev), "warnings": warnings}


def fit_state(model, free: Sequence[str], effects: Sequence[str], *, seed: int = 0, n_starts: int = 0,
              n_refine: int = 2, fixed: Sequence[str] = ()) -> dict:
    """Multi-start fit of ``model`` (its specs' values are the start) and its state."""
    problem = FitProblem(model, list(range(len(model.recordings))), list(free))
    sol = multistart(problem, problem.x_of(), seed=seed, n_starts=n_starts, n_refine=n_refine)
    return state_at(problem, sol, effects, fixed)


def loro(model, free: Sequence[str], values: dict) -> list[dict]:
    """Leave-one-rate-out of one fitted model: the refits without each rate group, in lockstep
    from ``values``, and the RMSE of each left-out group's prediction (rows of
    :func:`plyfit.diagnose.select.loro_summary`)."""
    active = list(range(len(model.recordings)))
    groups = rate_groups(model.recordings, active)
    subs = [FitProblem(model, [i for i in active if i not in g], list(free)) for g in groups]
    with coarse(model):
        sols = solve_many(subs, [s.x_of(values) for s in subs], max_iter=LORO_ROUNDS, tol=1e-6)
        held = model.predict_many([s.values_of(sl.x) for s, sl in zip(subs, sols)], [list(g) for g in groups])
    rows = []
    for g, h in zip(groups, held):
        if h is None or any(h[i] is None for i in g):
            err = float("nan")
        else:
            e = np.concatenate([model.grids[i].measured_kPa - h[i] for i in g])
            err = float(np.sqrt(np.mean(e * e)))
        rows.append({"rate_mm_min": float(np.mean([model.recordings[i].rate_mm_min for i in g])), "rmse_kPa": err})
    return rows


def absorb_many(model, sim_models: Sequence, truths: Sequence[dict], free: Sequence[str], values: dict,
                names: Sequence[str]) -> list[dict]:
    """Identifiability refits (module docstring): ``sim_models[k]`` at ``truths[k]`` is the
    final model with effect ``names[k]`` at its plausible size; ``model`` (the final model at
    ``values``) is refitted to each simulation, all refits in lockstep at the coarse time step.
    Returns per effect the refitted free parameters and the three curves (simulation, final
    model, refit) on the grids."""
    active = list(range(len(model.recordings)))
    y_final = model.predict_many([values], coarse=True)[0]
    problems, x0s, sims, keep = [], [], [], []
    for k, (sm, truth) in enumerate(zip(sim_models, truths)):
        y_sim = sm.predict_many([truth], coarse=True)[0]
        if y_sim is None or y_final is None:
            continue
        # one problem per simulation on the *same* predictor (so that all refits are stacked);
        # its data are the simulated curves instead of the measured ones
        pr = FitProblem(model, active, list(free))
        pr.measured = np.concatenate([np.asarray(y_sim[i], float) for i in active])
        problems.append(pr)
        x0s.append(pr.x_of(values))
        sims.append(y_sim)
        keep.append(k)
    sols = _solve_coarse(problems, x0s)
    refits = model.predict_many([pr.values_of(s.x) for pr, s in zip(problems, sols)], coarse=True)
    out = []
    for k, pr, sol, y_sim, y_refit in zip(keep, problems, sols, sims, refits):
        if y_refit is None:
            continue
        refit = pr.values_of(sol.x)
        out.append({"effect": names[k], "refit": {n: float(refit[n]) for n in free},
                    "y_sim": [np.asarray(y) for y in y_sim], "y_final": [np.asarray(y) for y in y_final],
                    "y_refit": [np.asarray(y) for y in y_refit]})
    return out


@contextmanager
def coarse(model):
    """Every evaluation of ``model`` (an :class:`~plyfit.diagnose.predictor.EffectModel`) at the
    coarse time step while the block runs."""
    old = model.force_coarse
    model.force_coarse = True
    try:
        yield model
    finally:
        model.force_coarse = old


def _solve_coarse(problems, x0s):
    """solve_many of problems on one model, every evaluation at the coarse time step."""
    if not problems:
        return []
    with coarse(problems[0].predictor):
        return solve_many(problems, x0s, max_iter=ABSORB_ROUNDS, tol=1e-6)

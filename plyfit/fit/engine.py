"""Joint weighted least-squares fit of the model to recordings, with honest uncertainty.

This replaces the paper's calibration "by visual inspection" (Section 5 of Pierik et al.
2024) by a reproducible fit of G (Eq. 4), k_min, a and m (Eqs. 7, 10) over all rates at
once::

    from plyfit import load_card
    from plyfit.io.loaders import load_recordings
    from plyfit.fit import BasePredictor, fit

    card = load_card("configs/c_peek.yaml")
    recs = load_recordings(sorted(Path("sample_data/c_peek").glob("*.csv")), card=card)
    result = fit(BasePredictor(card, recs), seed=0)
    print(result.values, result.ci95, result.rmse_kPa)

How (decisions made here; details in the modules named):

* Residuals on a common displacement grid per curve, each rate group weighted equally
  (:mod:`plyfit.fit.grid`); parameters in log scale within bounds (:mod:`plyfit.fit.predictor`);
  ``scipy.optimize.least_squares`` (trust-region reflective) with a finite-difference
  Jacobian whose points are integrated in one stacked model call (:mod:`plyfit.fit.batch`).
* Multi-start: ``n_starts`` Latin-hypercube points (seeded) in the start box around the
  initial values are *screened* with a coarse time step (cheap, ranks costs correctly);
  the initial point and the best ``n_refine - 1`` points are refined for a few rounds at
  full resolution, in lockstep (:func:`plyfit.fit.problem.solve_many`: one stacked model
  call per round for all of them), and the best one is polished to convergence by
  ``least_squares``. A model failure inside the objective is penalised
  (:mod:`plyfit.fit.problem`), never raised.
* Profiles and leave-one-rate-out refits also run in lockstep, so the whole default fit of
  the 11 sample curves costs ~750 model evaluations in ~120 integrate calls
  (``benchmarks/bench_fit.py``).
* ``robust=True``: bins use the median of their samples and the loss is soft-l1 with a scale
  from the median absolute residual of a first (least-squares) fit -- for load-cell spikes.
* ``init="paper"``: the paper's stepwise route (:mod:`plyfit.fit.paper`) gives the start;
  its own result is kept in ``FitResult.paper_init``.
* Uncertainty: Jacobian standard errors and correlations inflated by the residuals'
  autocorrelation, profile-likelihood intervals on the same scale, flags
  (:mod:`plyfit.fit.uncertainty`); leave-one-rate-out refits report how well each left-out
  rate is predicted -- the honest test of the rate law k_max = k_min + a V^m (Eq. 10).
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..errors import UsageError
from .batch import ModelJob
from .grid import DEFAULT_GRID_POINTS, FitGrid, group_rate_mm_min, rate_groups
from .grid import replicate_scatter_kPa
from .identifiability import RateInformation, rate_information, wide_interval
from .paper import paper_route
from .predictor import (BasePredictor, EffectPredictor, ModelPredictor, ParameterSpec, Predictor,
                        SHORT_NAMES, base_specs, resolve_names)
from .problem import PENALTY_KPA, FitProblem, Solution, irls_weights, solve_many
from .result import FitResult
from .uncertainty import (UNCERTAINTY_METHOD, at_bound, covariance, effective_sample_size,
                          summarise_values, t_quantile, wald_interval)
from .uncertainty import profiles as profile_intervals
from ..physics.model import PARAMETER_NAMES

__all__ = ["BasePredictor", "EffectPredictor", "FitGrid", "FitProblem", "FitResult", "ModelJob",
           "ModelPredictor", "ParameterSpec", "Predictor", "SHORT_NAMES", "base_specs", "fit",
           "resolve_names", "DEFAULT_STARTS", "DEFAULT_REFINE", "DEFAULT_GRID_POINTS"]

DEFAULT_STARTS = 24     # Latin-hypercube points screened
DEFAULT_REFINE = 3      # candidates refined (the initial point and the best screened ones)
STAGE_A_NFEV = 6        # iterations each candidate gets before the best is polished
POLISH_NFEV = 100
POLISH_TOL = 1e-10

ProgressFn = Callable[[str, int, int], None]


def _silent(label: str, done: int, total: int) -> None:
    """No progress (a module-level function: a FitState stays picklable)."""


class _Part:
    """Wall time and model evaluations of one part of the fit."""

    def __init__(self, parts: dict, name: str, stats: dict):
        self.parts, self.name, self.stats = parts, name, stats

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.e0 = dict(self.stats)
        return self

    def __exit__(self, *exc):
        d = self.parts.setdefault(self.name, {"seconds": 0.0, "evaluations": 0, "integrate_calls": 0})
        d["seconds"] += time.perf_counter() - self.t0
        for k in ("evaluations", "integrate_calls"):
            d[k] += self.stats.get(k, 0) - self.e0.get(k, 0)
        return False


class _Stage:
    """Progress of one stage with true counts and, for the lockstep stages, an ETA.

    ``update(rounds_done, max_rounds, done)``: ``done`` (of ``total``) is what the user
    is told (starts screened, candidates, parameters profiled, refits finished); the ETA is
    the measured seconds per round (one stacked model call, all open problems together,
    about equal cost) times the rounds that may remain -- an upper bound, shown as
    "at most". Sent through the plain ``progress(label, done, total)`` callback, the ETA
    is part of the label.
    """

    def __init__(self, tick: ProgressFn, label: str, total: int, *, count_rounds: bool = False):
        self.tick, self.label, self.total, self.count_rounds = tick, label, total, count_rounds
        self.t0 = time.perf_counter()
        tick(label, 0, total)

    def update(self, rounds_done: int, max_rounds: int, done: int) -> None:
        if self.count_rounds:  # a fixed budget of rounds: the rounds are the count
            done, self.total = rounds_done, max_rounds
        total = self.total
        left = max_rounds - rounds_done
        label = self.label
        if rounds_done > 0 and left > 0 and done < total:
            eta = (time.perf_counter() - self.t0) / rounds_done * left
            label = f"{self.label}, at most {_duration(eta)} left"
        self.tick(label, min(done, total - 1), total)   # only finish() says it is done

    def finish(self) -> None:
        self.tick(self.label, self.total, self.total)


def _duration(seconds: float) -> str:
    if seconds < 1:
        return "1 s"
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.0f} min"


@dataclass
class _Run:
    """What the stages of one fit share: the problem (its loss changes in the robust stage),
    the recordings and rate groups, counters, warnings and the progress callback."""

    predictor: Predictor
    problem: FitProblem
    active: list[int]
    names_free: list[str]
    groups: list[list[int]]
    weights: str
    stats: dict
    parts: dict
    warnings: list[str]
    tick: ProgressFn
    notify: Callable[[str], None] | None = None
    rate_info: RateInformation | None = None

    def part(self, name: str) -> _Part:
        return _Part(self.parts, name, self.stats)

    def warn(self, message: str) -> None:
        """A warning of the fit: kept in ``FitResult.warnings`` and passed on at once."""
        self.warnings.append(message)
        if self.notify is not None:
            self.notify(message)


def latin_hypercube(rng: np.random.Generator, n: int, boxes: list[tuple[float, float]]) -> np.ndarray:
    """Latin hypercube: one point per stratum of each coordinate, strata shuffled (the multi-start
    points of the fit engine and of the diagnosis refits)."""
    p = len(boxes)
    u = (rng.permuted(np.tile(np.arange(n), (p, 1)), axis=1).T + rng.random((n, p))) / n
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    return lo + u * (hi - lo)


def _active_indices(predictor: Predictor, recordings) -> list[int]:
    if recordings is None:
        return list(range(len(predictor.recordings)))
    out = []
    for r in recordings:
        if isinstance(r, (int, np.integer)):
            out.append(int(r))
            continue
        for i, q in enumerate(predictor.recordings):
            if q is r:
                out.append(i)
                break
        else:
            raise UsageError("fit(): a recording is not one of the predictor's recordings")
    if not out:
        raise UsageError("no recordings to fit")
    return sorted(set(out))


def _rmse(v) -> float:
    v = np.asarray(v, float)
    return float(math.sqrt(np.mean(v * v))) if v.size else float("nan")


def _residuals_kPa(problem: FitProblem, pred) -> list[np.ndarray | None]:
    n_rec = len(problem.predictor.recordings)
    out: list[np.ndarray | None] = [None] * n_rec
    if pred is None:
        return out
    for i in range(n_rec):
        if pred[i] is None:
            continue
        g = problem.predictor.grids[i]
        meas = g.measured_median_kPa if problem.robust else g.measured_kPa
        out[i] = meas - pred[i]
    return out


# ----------------------------------------------------------------------------- the driver

def fit(predictor: Predictor, recordings=None, *, free: str | Sequence[str] | None = None,
        seed: int = 0, n_starts: int = DEFAULT_STARTS, n_refine: int = DEFAULT_REFINE,
        robust: bool = False, init: str = "card", weights: str = "equal",
        uncertainty: bool = True, profiles: bool | Sequence[str] = True,
        leave_one_rate_out: bool = True, progress: ProgressFn | None = None,
        warn: Callable[[str], None] | None = None) -> FitResult:
    """Fit the free parameters of ``predictor`` jointly to its recordings.

    The stages, each a function of this module: what the rates can determine
    (:func:`_check_rate_information`, before any model run), the start (:func:`_initial_point`), the
    multi-start (:func:`_screen_starts`, :func:`_refine_and_polish`, :func:`_robust_refit`),
    the uncertainty at the optimum (:func:`_uncertainty`), profile intervals
    (:func:`_profiles`), the parameter table with its flags (:func:`_parameter_table`), the
    per-recording rows (:func:`_recording_rows`) and leave-one-rate-out refits
    (:func:`_leave_one_rate_out`).

    Parameters
    ----------
    predictor:
        A :class:`Predictor` (usually :class:`BasePredictor`); its specs' values are the
        start (``init="card"``) and the values of the fixed parameters.
    recordings:
        The recordings (objects of ``predictor.recordings``, or their indices) that enter
        the objective; default all.
    free:
        Names to fit (short ``G,k_min,a,m`` or full), default the specs with ``free=True``.
    seed, n_starts, n_refine:
        Multi-start: ``n_starts`` Latin-hypercube points screened, ``n_refine`` candidates
        refined (0 starts: only the initial point).
    robust:
        Median bins and soft-l1 loss (load-cell spikes).
    init:
        ``"card"`` (spec values) or ``"paper"`` (the paper's stepwise route as the start).
    weights:
        ``"equal"`` (each rate group the same total weight) or ``"scatter"`` (also divided
        by the group's replicate scatter).
    uncertainty, profiles, leave_one_rate_out:
        Jacobian standard errors and correlations; profile-likelihood intervals (True, or
        the names to profile); leave-one-rate-out refits (needs >= 3 rates).
    progress:
        ``progress(label, done, total)`` callback (e.g. :class:`plyfit.cli.app.Progress`).
    warn:
        Called with every warning as it arises (the first ones before any model run); all
        are also in ``FitResult.warnings``.
    """
    state = fit_to_optimum(predictor, recordings, free=free, seed=seed, n_starts=n_starts,
                           n_refine=n_refine, robust=robust, init=init, weights=weights,
                           uncertainty=uncertainty, profiles=profiles,
                           leave_one_rate_out=leave_one_rate_out, progress=progress, warn=warn)
    t0 = time.perf_counter()
    prof = _profiles(state.run, state.unc, profiles)
    return finish_fit(state, prof, seconds=time.perf_counter() - t0)


@dataclass
class FitState:
    """A fit up to its optimum and the uncertainty there: what its profiles and the rest of
    :func:`fit` need. :func:`fit` is ``fit_to_optimum`` -> profiles -> :func:`finish_fit`;
    a caller that spreads the profiles over processes runs :func:`profile_parameter` once per
    name of :func:`profile_names` (each a job of its own) and gives the results to
    :func:`finish_fit`. Picklable when no ``progress``/``warn`` callbacks were given."""

    run: _Run
    unc: dict
    sol: Solution
    converged: bool
    message: str
    starts: list[dict]
    paper: dict | None
    options: dict          # seed, n_starts, n_refine, robust, init, profiles, leave_one_rate_out
    evals0: int
    seconds: float         # wall time up to here


def fit_to_optimum(predictor: Predictor, recordings=None, *, free=None, seed: int = 0,
                   n_starts: int = DEFAULT_STARTS, n_refine: int = DEFAULT_REFINE, robust: bool = False,
                   init: str = "card", weights: str = "equal", uncertainty: bool = True,
                   profiles: bool | Sequence[str] = True, leave_one_rate_out: bool = True,
                   progress: ProgressFn | None = None, warn: Callable[[str], None] | None = None) -> FitState:
    """The stages of :func:`fit` before the profiles (same arguments): rate information,
    start, multi-start, convergence, uncertainty at the optimum."""
    t_start = time.perf_counter()
    run = _prepare(predictor, recordings, free, init, n_starts, n_refine, weights, progress)
    run.notify = warn
    evals0 = int(run.stats.get("evaluations", 0))
    _check_rate_information(run)
    x_init, paper = _initial_point(run, init)
    with run.part("multistart"):
        cands, starts = _screen_starts(run, x_init, seed, n_starts, n_refine)
        sol = _refine_and_polish(run, cands, starts)
        if robust:
            sol = _robust_refit(run, sol)
    converged, message = _convergence(run, sol)
    unc = _uncertainty(run, sol.x, need_jacobian=bool(uncertainty or profiles))
    options = {"seed": seed, "n_starts": n_starts, "n_refine": n_refine, "robust": robust, "init": init,
               "profiles": profiles, "leave_one_rate_out": leave_one_rate_out}
    return FitState(run, unc, sol, converged, message, starts, paper, options, evals0,
                    time.perf_counter() - t_start)


def finish_fit(state: FitState, prof: dict[str, dict], *, seconds: float = 0.0,
               evaluations: int = 0) -> FitResult:
    """The stages of :func:`fit` after the profiles ``prof`` ({name: ProfileResult}, as
    :func:`plyfit.fit.uncertainty.profiles` returns them): the parameter table, per-recording
    rows, leave-one-rate-out refits, settings. ``seconds`` and ``evaluations``: what the
    profiles cost where the state's counters did not see it (other processes)."""
    t0 = time.perf_counter()
    run, unc, o = state.run, state.unc, state.options
    table = _parameter_table(run, unc, prof)
    rows = _recording_rows(run, unc)
    loro = _leave_one_rate_out(run, unc, rows) if o["leave_one_rate_out"] else []
    settings = _settings(run, unc, seed=o["seed"], n_starts=o["n_starts"], n_refine=o["n_refine"],
                         robust=o["robust"], init=o["init"], profiled=bool(_profile_names(run, o["profiles"])))
    return _result(run, unc, table, rows, sol=state.sol, converged=state.converged, message=state.message,
                   starts=state.starts, paper=state.paper, loro=loro, settings=settings,
                   evaluations=int(run.stats.get("evaluations", 0)) - state.evals0 + int(evaluations),
                   seconds=state.seconds + seconds + time.perf_counter() - t0)


def profile_names(state: FitState) -> list[str]:
    """The free parameters whose profiles :func:`fit` would compute (in its order)."""
    problem = state.run.problem
    return [n for n in _profile_names(state.run, state.options["profiles"]) if n in problem.free]


def profile_inputs(state: FitState) -> dict:
    """What :func:`profile_parameter` needs of a state (the problem and the uncertainty at the
    optimum), smaller to send to another process than the whole state."""
    unc = state.unc
    return {"problem": state.run.problem, "x": unc["x"], "cost": unc["cost"], "se_x": unc["se_x"],
            "scale_x": unc["cov"]["scale_x"], "q": unc["q"], "cov_x": unc["cov"]["cov_x"]}


def profile_parameter(inputs: dict, name: str) -> dict:
    """The profile of one free parameter (:func:`plyfit.fit.uncertainty.profiles` with that
    parameter alone; ``inputs`` from :func:`profile_inputs`), on a copy of the problem whose
    predictor counts its own evaluations, so that jobs running side by side -- in threads or
    in this process -- neither share counters nor change the inputs. Returns ``profile`` (the
    ProfileResult), ``seconds``, ``evaluations`` and ``integrate_calls``.

    The two sides of the parameter advance in lockstep as in :func:`fit`; a parameter profiled
    alone shares no stacked model call with the others' sides, so where two sides would have
    shared one (sub-problems of at most 4 free parameters, whose finite-difference sets fit two
    to a stacked call of :data:`plyfit.fit.batch.MAX_STACK`) its step count can differ from
    the all-parameters lockstep at the level of the step rule.
    """
    t0 = time.perf_counter()
    problem = copy.copy(inputs["problem"])
    problem.predictor = problem.predictor.counting_copy()
    j = problem.free.index(name)
    prof = profile_intervals(problem, inputs["x"], inputs["cost"], [j], inputs["se_x"], inputs["scale_x"],
                             inputs["q"], cov_x=inputs["cov_x"])
    stats = problem.predictor.stats
    return {"name": name, "profile": prof[name], "seconds": time.perf_counter() - t0,
            "evaluations": int(stats.get("evaluations", 0)), "integrate_calls": int(stats.get("integrate_calls", 0))}


def finish_profiles(state: FitState, parts: Sequence[dict]) -> tuple[dict, dict]:
    """Merge :func:`profile_parameter` results (any order) into the {name: ProfileResult} of
    :func:`finish_fit`, in :func:`profile_names` order, with the warnings and the ``profiles``
    part that :func:`fit` records; returns (profiles, cost: seconds and evaluations)."""
    by = {p["name"]: p for p in parts}
    names = [n for n in profile_names(state) if n in by]
    prof = {n: by[n]["profile"] for n in names}
    run = state.run
    if names:
        d = run.parts.setdefault("profiles", {"seconds": 0.0, "evaluations": 0, "integrate_calls": 0})
        for k in ("seconds", "evaluations", "integrate_calls"):
            d[k] += sum(by[n][k] for n in names)
        _profile_warnings(run, prof, state.unc["cost"])
    return prof, {"seconds": sum(by[n]["seconds"] for n in names),
                  "evaluations": sum(by[n]["evaluations"] for n in names)}


# ----------------------------------------------------------------------------- the stages

def _prepare(predictor, recordings, free, init, n_starts, n_refine, weights, progress) -> _Run:
    """Check the arguments and set up the least-squares problem (:class:`FitProblem`)."""
    if init not in ("card", "paper"):
        raise UsageError(f"init must be 'card' or 'paper', got {init!r}")
    if n_starts < 0 or n_refine < 1:
        raise UsageError(f"n_starts must be >= 0 and n_refine >= 1, got {n_starts}, {n_refine}")
    stats = predictor.stats if hasattr(predictor, "stats") else {}
    if not hasattr(predictor, "stats"):
        predictor.stats = stats
    active = _active_indices(predictor, recordings)
    names_free = resolve_names(free, predictor.specs) or [s.name for s in predictor.specs if s.free]
    if not names_free:
        raise UsageError("no free parameters to fit")
    groups = rate_groups(predictor.recordings, active)
    if weights == "scatter" and all(len(g) < 2 for g in groups):
        raise UsageError("--weights scatter needs replicates (several recordings at one rate)")
    problem = FitProblem(predictor, active, names_free, weights=weights, robust=False)
    return _Run(predictor=predictor, problem=problem, active=active, names_free=names_free,
                groups=groups, weights=weights, stats=stats, parts={}, warnings=[],
                tick=progress or _silent)


def _check_rate_information(run: _Run) -> None:
    """Say before fitting what the sliding rates cannot determine (one rate: a and m apart;
    two rates: m only from a ratio), see :mod:`plyfit.fit.identifiability`."""
    run.rate_info = rate_information(run.predictor.recordings, run.active, run.names_free)
    for note in run.rate_info.notes:
        run.warn(note)


def _initial_point(run: _Run, init: str) -> tuple[np.ndarray, dict | None]:
    """The start in x: the card's values, or the paper's stepwise route (Section 5 of the
    paper, :func:`plyfit.fit.paper.paper_route`), whose own result is returned as well."""
    problem = run.problem
    x_init = problem.x_of()
    if init != "paper":
        return x_init, None
    with run.part("paper_init"):
        try:
            route = paper_route(problem)
        except ValueError as exc:
            raise UsageError(f"--init paper: {exc}") from None
        x_init = problem.x_of(route["values"])
        r_p = problem.fun(x_init)
        pred_p = problem.predict_x([x_init])[0]
        res_p = _residuals_kPa(problem, pred_p)
        paper = {"parameters": {n: float(route["values"][n]) for n in PARAMETER_NAMES},
                 "k_max_per_rate": route["k_max_per_rate"], "steps": route["steps"],
                 "rmse_kPa": _rmse(np.concatenate([res_p[i] for i in run.active])) if pred_p else None,
                 "weighted_rmse_kPa": math.sqrt(problem.cost_of(r_p) / problem.n)}
    return x_init, paper


def _screen_starts(run: _Run, x_init: np.ndarray, seed: int, n_starts: int,
                   n_refine: int) -> tuple[list[np.ndarray], list[dict]]:
    """Multi-start screening: ``n_starts`` Latin-hypercube points (seeded) in the start box
    around the initial values, costs at a coarse time step in one stacked call; returns the
    candidates to refine (the initial point first, then the best ``n_refine - 1`` points
    that the model did not fail at) and one entry per start for fit.json."""
    problem = run.problem
    rng = np.random.default_rng(seed)
    v_init = problem.values_of(x_init)
    boxes = [s.start_box(v_init[s.name]) for s in problem.free_specs]
    cands = [x_init]
    starts: list[dict] = []
    if n_starts > 0:
        X = latin_hypercube(rng, n_starts, boxes)
        stage = _Stage(run.tick, f"screening {n_starts} starts", n_starts)
        costs = [problem.cost_of(r) for r in problem.residuals_many([x_init, *X], coarse=True)]
        stage.finish()
        penalty_cost = 0.5 * problem.n * PENALTY_KPA ** 2
        order = [k for k in np.argsort(costs[1:]) if costs[1 + k] < penalty_cost]
        for k in range(n_starts):
            starts.append({"x": X[k].tolist(), "screen_cost": costs[1 + k], "refined": False})
        for k in order[:max(n_refine - 1, 0)]:
            cands.append(X[k])
            starts[k]["refined"] = True
        init_entry = {"x": x_init.tolist(), "screen_cost": costs[0], "refined": True, "initial": True}
    else:
        init_entry = {"x": x_init.tolist(), "screen_cost": None, "refined": True, "initial": True}
    starts.insert(0, init_entry)
    return cands, starts


def _refine_and_polish(run: _Run, cands: list[np.ndarray], starts: list[dict]) -> Solution:
    """Refine the candidates for ``STAGE_A_NFEV`` rounds at full resolution in lockstep
    (:func:`plyfit.fit.problem.solve_many`), then polish the best one to convergence with
    ``least_squares`` (a single candidate is polished directly). Records the refined costs
    and the start values in ``starts``."""
    problem, tick = run.problem, run.tick
    refined = [s for s in starts if s["refined"]]
    if len(cands) == 1:
        polish = _Stage(tick, "fitting from the initial values", 1)
        sol = problem.solve(cands[0], max_nfev=POLISH_NFEV, tol=POLISH_TOL)
        polish.finish()
    else:
        stage = _Stage(tick, f"refining {len(cands)} candidates (rounds)", STAGE_A_NFEV + 1,
                       count_rounds=True)
        sols = solve_many([problem] * len(cands), cands, max_iter=STAGE_A_NFEV, tol=1e-6,
                          progress=stage.update)
        stage.finish()
        for entry, s in zip(refined, sols):
            entry["cost_after_refine"] = s.cost
        best = min(range(len(sols)), key=lambda k: sols[k].cost)
        polish = _Stage(tick, "polishing the best candidate", 1)
        sol = problem.solve(sols[best].x, max_nfev=POLISH_NFEV, tol=POLISH_TOL)
        refined[best]["polished"] = True
        polish.finish()
    for s_ in starts:
        s_["start"] = {n: float(v) for n, v in problem.values_of(np.array(s_.pop("x"))).items()
                       if n in problem.free}
    return sol


def _robust_refit(run: _Run, sol: Solution) -> Solution:
    """Refit with median bins and the soft-l1 loss, its scale the median absolute residual of
    the least-squares fit; the robust problem replaces ``run.problem`` for all later stages."""
    problem_r = FitProblem(run.predictor, run.active, run.names_free, weights=run.weights, robust=True)
    r0 = problem_r.fun(sol.x)
    mad = float(np.median(np.abs(r0 - np.median(r0)))) * 1.4826
    problem_r.f_scale = max(mad, 1e-6)
    run.problem = problem_r
    return problem_r.solve(sol.x, max_nfev=POLISH_NFEV, tol=POLISH_TOL)


def _convergence(run: _Run, sol: Solution) -> tuple[bool, str]:
    """Converged unless the solver says otherwise or the optimum is a penalised point."""
    penalised = sol.cost >= 0.25 * run.problem.n * PENALTY_KPA ** 2
    converged = bool(sol.success and not penalised)
    message = sol.message if not penalised else "the model failed at every point tried"
    if not converged:
        run.warn(f"the fit did not converge: {message}")
    return converged, message


def _uncertainty(run: _Run, x_hat: np.ndarray, *, need_jacobian: bool) -> dict:
    """Residuals, effective sample size, Jacobian and covariance at the optimum
    (:mod:`plyfit.fit.uncertainty`). For the robust loss they come from the IRLS-weighted
    residuals and Jacobian (the Gauss-Newton curvature of the soft-l1 cost), so profiles and
    standard errors share one scale. Returns a dict (keys used by the later stages)."""
    problem = run.problem
    with run.part("uncertainty"):
        stage = _Stage(run.tick, "uncertainty at the optimum", 1)
        pred = problem.predict_x([x_hat])[0]
        r = problem.residual_of(pred)
        cost = problem.cost_of(r)
        w_u = irls_weights(problem, r)
        ess = effective_sample_size(problem, r * w_u)
        J = None
        s2 = cost / max(problem.n - problem.p, 1)
        cov = {"se_x": np.full(problem.p, np.nan), "correlation": None, "cov_x": None,
               "scale_x": np.full(problem.p, ess["tau_weighted"] * s2), "condition": math.inf,
               "n_eff_x": np.full(problem.p, ess["n_eff"])}
        if need_jacobian:
            J = problem.jacobian(x_hat, central=True)
            cov = covariance(problem, J * w_u[:, None], r * w_u, cost, ess)
            if cov["cov_x"] is None:
                run.warn("the Jacobian is (nearly) singular: some parameters are not "
                                    "determined by these recordings; standard errors not available")
        stage.finish()
    return {"x": x_hat, "pred": pred, "r": r, "cost": cost, "ess": ess, "J": J, "cov": cov,
            "q": t_quantile(ess["n_eff"], problem.p), "se_x": cov["se_x"],
            "at_bound": at_bound(problem, x_hat)}


def _profile_names(run: _Run, profiles) -> list[str]:
    return (list(run.problem.free) if profiles is True else
            [] if not profiles else resolve_names(list(profiles), run.predictor.specs))


def _profiles(run: _Run, unc: dict, profiles) -> dict[str, dict]:
    """Profile-likelihood 95 % intervals of the parameters asked for, all sides in lockstep
    (:func:`plyfit.fit.uncertainty.profiles`); warns when a profile finds a lower cost."""
    problem, tick = run.problem, run.tick
    js = [problem.free.index(n) for n in _profile_names(run, profiles) if n in problem.free]
    if not js:
        return {}
    cost = unc["cost"]
    with run.part("profiles"):
        stage = _Stage(tick, "profiles", len(js))
        prof = profile_intervals(problem, unc["x"], cost, js, unc["se_x"], unc["cov"]["scale_x"],
                                 unc["q"], cov_x=unc["cov"]["cov_x"], progress=stage.update)
        _profile_warnings(run, prof, cost)
        stage.finish()
    return prof


def _profile_warnings(run: _Run, prof: dict, cost: float) -> None:
    for name, pr in prof.items():
        if pr.get("better") is not None:
            run.warn(f"the profile of {name} found a lower cost than the fit "
                     f"({pr['better'][0]:.6g} < {cost:.6g}): the reported optimum "
                     "may be a local minimum")


def _parameter_table(run: _Run, unc: dict, prof: dict) -> dict:
    """Standard error, 95 % interval (profile, else Wald in x), flags and warnings per parameter.

    ``identifiable`` is False (the warning says why) for a profile that is flat towards a
    bound it reaches (|z| < q/2 there), without a profile for a standard error of x above 1
    (a factor e) or a singular Jacobian (:mod:`plyfit.fit.uncertainty`), for a log-scale
    parameter whose interval spans more than two decades, and for a and m when the rates
    cannot separate them (:mod:`plyfit.fit.identifiability`).
    """
    problem, x_hat, se_x, q = run.problem, unc["x"], unc["se_x"], unc["q"]
    values = problem.values_of(x_hat)
    se_units = summarise_values(problem, x_hat, se_x)
    out = {k: {} for k in ("stderr", "ci95", "ci95_method", "at_bound", "identifiable", "ci95_open")}
    stderr, ci95, ci_method = out["stderr"], out["ci95"], out["ci95_method"]
    bound, ident, ci_open = out["at_bound"], out["identifiable"], out["ci95_open"]
    structural = run.rate_info.not_identifiable if run.rate_info is not None else {}
    for s in run.predictor.specs:
        n = s.name
        if n not in problem.free:
            stderr[n], ci95[n], ci_method[n], bound[n], ident[n] = None, None, "fixed", False, True
            ci_open[n] = (False, False)
            continue
        j = problem.free.index(n)
        spec = problem.free_specs[j]
        se = se_units[n]
        stderr[n] = float(se) if np.isfinite(se) else None
        bound[n] = unc["at_bound"][j]
        why = None
        if n in prof:
            pr = prof[n]
            ci95[n] = (spec.from_x(pr["lower"]), spec.from_x(pr["upper"]))
            ci_method[n] = "profile"
            ci_open[n] = (bool(pr["lower_open"]), bool(pr["upper_open"]))
            flat = [pr[f"edge_z_{side}"] is not None and pr[f"{side}_open"] and pr[f"edge_z_{side}"] < 0.5 * q
                    for side in ("lower", "upper")]
            why = "flat profile towards a bound" if any(flat) else None
        elif np.isfinite(se_x[j]):
            lo, hi = wald_interval(x_hat[j], se_x[j], q)
            why = None if se_x[j] < 1.0 else "standard error above a factor e"
            ci_open[n] = (bool(lo < problem.lower[j]), bool(hi > problem.upper[j]))
            lo, hi = max(lo, problem.lower[j]), min(hi, problem.upper[j])
            ci95[n] = (spec.from_x(lo), spec.from_x(hi))
            ci_method[n] = "wald_log" if spec.log else "wald"
        else:
            ci95[n], ci_method[n], why = None, "unavailable", "no standard error (singular Jacobian)"
        why = why or structural.get(n) or wide_interval(*(ci95[n] or (None, None)), spec.log)
        ident[n] = why is None
        if any(ci_open.get(n, (False, False))) and ident[n]:
            ends = [e for e, o in zip(("lower", "upper"), ci_open[n]) if o]
            run.warn(f"the 95 % interval of {n} is cut at the {' and '.join(ends)} end of its fit range "
                     f"({spec.lower:.4g} to {spec.upper:.4g}): the true limit of the interval lies beyond it")
        if bound[n]:
            run.warn(f"{n} = {values[n]:.4g} is at a bound of its range "
                     f"[{spec.lower:.4g}, {spec.upper:.4g}]")
        if not ident[n]:
            run.warn(f"{n} is not identifiable from these recordings ({why}); its value is "
                     "arbitrary within its interval")
    out["values"] = values
    return out


def _recording_rows(run: _Run, unc: dict) -> dict:
    """Model, residuals and one row of statistics (fit.json ``recordings``) per recording."""
    problem, pred, predictor = run.problem, unc["pred"], run.predictor
    res_kpa = _residuals_kPa(problem, pred)
    model_kpa = [None if (pred is None or pred[i] is None) else np.asarray(pred[i]) for i in
                 range(len(predictor.recordings))]
    rows = []
    for i in run.active:
        rec = predictor.recordings[i]
        pc = unc["ess"]["per_curve"].get(i, {})
        rows.append({"index": i, "file": rec.source, "rate_mm_min": float(rec.rate_mm_min),
                     "varying_rate": bool(getattr(rec, "varying_rate", False)),
                     "specimen": rec.specimen, "sha256": rec.sha256, "n_points": rec.n_points,
                     "n_grid": predictor.grids[i].n_points,
                     "rmse_kPa": _rmse(res_kpa[i]) if res_kpa[i] is not None else None,
                     "n_eff": pc.get("n_eff"), "tau": pc.get("tau"), "rho1": pc.get("rho1"),
                     "warnings": list(getattr(rec, "warnings", []) or [])})
    all_res = np.concatenate([res_kpa[i] for i in run.active if res_kpa[i] is not None]) \
        if pred is not None else np.array([np.nan])
    return {"rows": rows, "residual_kPa": res_kpa, "model_kPa": model_kpa, "all_residuals": all_res}


def _leave_one_rate_out(run: _Run, unc: dict, rows: dict) -> list[dict]:
    """Refit without each rate group in turn (all refits in lockstep, started at the joint
    optimum) and predict the left-out group: the honest test of Eq. (10). Needs >= 3 groups."""
    problem, predictor, groups, tick = run.problem, run.predictor, run.groups, run.tick
    if len(groups) < 3:
        run.warn(f"leave-one-rate-out needs at least 3 rates, got {len(groups)}; skipped")
        return []
    x_hat, cost, res_kpa, pred = unc["x"], unc["cost"], rows["residual_kPa"], unc["pred"]
    loro = []
    with run.part("leave_one_rate_out"):
        stage = _Stage(tick, "leave-one-rate-out", len(groups))
        subs = [problem.subproblem(problem.free, active=[i for i in run.active if i not in g])
                for g in groups]
        tol_sub = float(min(1e-4, max(1e-9, 0.01 * float(np.min(unc["cov"]["scale_x"]))
                                      / max(cost, 1e-300))))
        sols_l = solve_many(subs, [x_hat] * len(subs), max_iter=15, tol=tol_sub, progress=stage.update)
        held_all = predictor.predict_many([sub.values_of(sl.x) for sub, sl in zip(subs, sols_l)],
                                          run.active)
        for g, sub, s_sub, held in zip(groups, subs, sols_l, held_all):
            if held is None:
                err = float("nan")
            else:
                meas = [predictor.grids[i].measured_median_kPa if problem.robust
                        else predictor.grids[i].measured_kPa for i in g]
                err = _rmse(np.concatenate([m - held[i] for m, i in zip(meas, g)]))
            in_fit = _rmse(np.concatenate([res_kpa[i] for i in g])) if pred is not None else None
            loro.append({"rate_mm_min": group_rate_mm_min(predictor.recordings, g),
                         "varying_rate": bool(getattr(predictor.recordings[g[0]], "varying_rate", False)),
                         "recordings": [predictor.recordings[i].source for i in g],
                         "rmse_kPa": err, "rmse_kPa_in_joint_fit": in_fit,
                         "parameters": {n: float(v) for n, v in sub.values_of(s_sub.x).items()
                                        if n in problem.free},
                         "converged": bool(s_sub.success)})
        stage.finish()
    return loro


def _settings(run: _Run, unc: dict, *, seed, n_starts, n_refine, robust, init, profiled) -> dict:
    """The settings block of fit.json (what reproduces the fit)."""
    problem, predictor = run.problem, run.predictor
    settings = {"seed": seed, "n_starts": n_starts, "n_refine": n_refine, "robust": robust,
                "loss": problem.loss, "f_scale": problem.f_scale if robust else None,
                "init": init, "weights": run.weights, "weight_info": problem.weight_info,
                "free": list(problem.free), "grid_points_max": max(g.n_points for g in predictor.grids),
                "t_quantile": unc["q"], "profiles": profiled}
    if run.weights == "scatter":
        settings["replicate_scatter_kPa"] = {f"{group_rate_mm_min(predictor.recordings, g):g}":
                                             replicate_scatter_kPa([predictor.grids[i] for i in g])
                                             for g in run.groups}
    return settings


def _result(run: _Run, unc: dict, table: dict, rows: dict, *, sol, converged, message, starts,
            paper, loro, settings, evaluations, seconds) -> FitResult:
    """Assemble the :class:`FitResult`."""
    problem, predictor, values, cov = run.problem, run.predictor, table["values"], unc["cov"]
    n_eff_x = cov["n_eff_x"]
    return FitResult(
        names=[s.name for s in predictor.specs], values={n: float(v) for n, v in values.items()},
        free=list(problem.free),
        specs=[s.with_value(min(max(values[s.name], s.lower), s.upper), free=s.name in problem.free)
               for s in predictor.specs],
        stderr=table["stderr"], ci95=table["ci95"], ci95_method=table["ci95_method"],
        ci95_open=table["ci95_open"], at_bound=table["at_bound"], identifiable=table["identifiable"],
        correlation=cov["correlation"], converged=converged, message=message, cost=unc["cost"],
        rmse_kPa=_rmse(rows["all_residuals"]), weighted_rmse_kPa=math.sqrt(unc["cost"] / problem.n),
        n_points=problem.n, n_eff=float(unc["ess"]["n_eff"]), tau=float(unc["ess"]["tau"]),
        n_eff_parameters={n: (float(n_eff_x[problem.free.index(n)])
                              if n in problem.free and np.isfinite(n_eff_x[problem.free.index(n)])
                              else None) for n in values},
        uncertainty_method=UNCERTAINTY_METHOD, active=run.active, model_kPa=rows["model_kPa"],
        residual_kPa=rows["residual_kPa"], recordings=rows["rows"], x=np.asarray(unc["x"]),
        jacobian=unc["J"], weighted_residuals=unc["r"], point_recording=problem.owner,
        starts=starts, paper_init=paper, leave_one_rate_out=loro, parts=run.parts,
        n_evaluations=evaluations, seconds=seconds, warnings=run.warnings, settings=settings,
        covariance_x=cov["cov_x"], problem=problem)

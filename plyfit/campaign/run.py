"""The staged driver of ``plyfit campaign``: per-condition fits, laws, joint fit, held-out.

Stages (each a function below):

1. :func:`load_conditions` -- each condition's recordings, loaded against its own card (the
   base card at the condition's temperature and pressure, with its overrides), so the
   loaders' header checks compare each recording with its own condition.
2. Per condition exactly ``plyfit fit``'s engine, :func:`plyfit.fit.fit` on a
   :class:`~plyfit.fit.BasePredictor`, cut into jobs: :func:`condition_optimum` (the
   multi-start up to the optimum and its uncertainty), then one job per profiled parameter
   (:func:`plyfit.fit.engine.profile_parameter`) and :func:`finish_condition`; then its
   interlayer bootstrap (``plyfit fit --interlayer-bootstrap N``, :mod:`plyfit.fit.bootstrap`;
   setting ``interlayer_bootstrap``, default :data:`INTERLAYER_BOOTSTRAP`, 0 to skip): each
   condition's specimens have their own h(x), so its estimates carry an uncertainty the
   statistical interval does not hold and that differs from condition to condition. The
   bootstrap's refits are jobs of their own, :data:`BOOTSTRAP_CHUNK` realisations each
   (:func:`bootstrap_chunk`), started with the profiles as soon as their condition's optimum
   is found and combined here (:func:`plyfit.fit.bootstrap.apply_bootstrap`): a
   realisation's refit does not depend on the others run with it, so the numbers are those
   of ``plyfit fit``. Cutting a fit into ~0.3-1.5 s jobs keeps two workers busy to the end
   of the stage (one job per condition left one worker idle for a whole fit of ~3 s). The
   profiles computed alone are those of ``plyfit fit`` within its stopping rule (see stage 4;
   equal to the last digit on the sample campaign's three conditions).
3. :func:`choose_laws` -- per parameter constant or Arrhenius from the per-condition values
   and intervals (:mod:`plyfit.campaign.laws` states the criterion); kinds given in the
   campaign file are forced. tau_c2/tau_y get a law only when asked. The evidence uses the
   conditions' *total* covariance (statistical + interlayer bootstrap over the same h(x)
   realisations at every condition, a share of it each condition's own estimated from
   their scatter: :func:`plyfit.campaign.laws.stacked_covariance`).
4. :func:`joint_optimum` and :func:`fit_joint` (one job for the joint fit, one per held-out
   condition, all independent) -- the joint fit of all conditions with the law parameters as unknowns
   (:class:`~plyfit.campaign.joint.JointPredictor`), its intervals from the same uncertainty
   machinery; and for every condition the joint fit without it, which predicts its curves.
   The joint fit starts from the laws of stage 3; each held-out fit has the same kinds,
   started from values of the other conditions alone (:func:`held_out_laws`). The joint fit's intervals are its profile
   intervals widened, side by side in x, by the h(x) part of the conditions propagated to
   the law unknowns (:func:`total_joint_intervals`). The joint fit is one job up to its
   optimum (:func:`joint_optimum`) and then one job per profiled unknown
   (:func:`plyfit.fit.engine.profile_parameter`), finished here
   (:func:`plyfit.fit.engine.finish_fit`) -- serially too, so that every run does the same.
   A profile computed alone shares no stacked model call with the other unknowns' profiles;
   with at most 5 unknowns (where two profile sides fit in one stacked call) its step count,
   and so its interval, can differ from the all-in-lockstep profiles of
   :func:`plyfit.fit.fit` within the profiles' stopping rule (|z - q| <= 0.05 q).

Every job is computed by the same code from the same inputs wherever it runs, and the jobs
are the same whatever runs them: one :func:`plyfit.parallel.open_pool` runs them serially, in
a process pool or on a dask cluster, with identical results. Jobs that need a finished job
(a condition's profiles and bootstrap chunks, its finish after its profiles, the joint
fit's profiles) are queued as it finishes
(:meth:`plyfit.parallel.SerialPool.run`), behind those waiting, so two workers stay busy
across the dependency; the longest jobs are given first (the conditions with the most
recordings, the joint fit before the held-out refits).

Pressure: the model has no pressure dependence. Temperature laws use the conditions at the
*main pressure* (the pressure with the most temperatures; ties: the card's, else the
lowest); at every temperature tested at several pressures, each parameter's trend with
pressure and its significance are reported (:func:`plyfit.campaign.laws.pressure_trend`),
without a law.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import UsageError
from ..fit import BasePredictor, FitResult, fit
from ..fit.bootstrap import apply_bootstrap, bootstrap_refits
from ..fit.engine import (FitState, finish_fit, finish_profiles, fit_to_optimum, profile_inputs,
                          profile_names, profile_parameter)
from ..fit.predictor import resolve_names, base_specs
from ..io.card import Card
from ..io.recording import Recording
from ..parallel import Task, open_pool
from ..physics.laws import TemperatureLaw
from ..physics.model import PARAMETER_NAMES
from .file import Campaign, Condition
from .joint import JointPredictor, energy_name
from .laws import (law_through, points_of, pressure_trend, propagated_interlayer_covariance,
                   reference_temperature, select_laws)

MIN_HELD_OUT = 3    # temperatures needed for held-out refits (two remain to fit the laws)
INTERLAYER_BOOTSTRAP = 8   # h(x) realisations per condition (about 1 s each for 7 curves)
BOOTSTRAP_CHUNK = 2        # realisations per bootstrap job (a fixed number: the same jobs for any --workers)
Log = Callable[[str], None]


# --- jobs (module-level functions with picklable arguments: they run in other processes) ----

@dataclass
class ConditionJob:
    label: str
    card: Card
    recordings: list[Recording]
    settings: dict


def _predictor(card: Card, recordings, settings: dict) -> BasePredictor:
    return BasePredictor(card, recordings, segments=settings["segments"], grid_points=settings["grid_points"])


def condition_optimum(job: ConditionJob) -> FitState:
    """One condition fitted as ``plyfit fit`` does it, up to its optimum and the uncertainty
    there (:func:`plyfit.fit.engine.fit_to_optimum`); its profiles and interlayer bootstrap
    follow as jobs of their own, and :func:`finish_condition` completes the fit."""
    s = job.settings
    return fit_to_optimum(_predictor(job.card, job.recordings, s), free=s["free"], seed=s["seed"],
                          n_starts=s["starts"], robust=s["robust"], weights=s["weights"],
                          profiles=s["profiles"], leave_one_rate_out=s["leave_one_rate_out"])


def finish_condition(state: FitState, profiles: Sequence[dict]) -> FitResult:
    """The rest of :func:`plyfit.fit.fit` after the :func:`plyfit.fit.engine.profile_parameter`
    jobs of ``state``: the parameter table, rows and any leave-one-rate-out refits (a job: those
    refits are model runs). The result's problem is dropped (the stage has the state's)."""
    prof, cost = finish_profiles(state, profiles)
    res = finish_fit(state, prof, seconds=cost["seconds"], evaluations=cost["evaluations"])
    res.problem = None
    return res


def fit_condition(job: ConditionJob) -> FitResult:
    """The jobs of one condition run one after the other, in this process: what the stage
    computes for it, before the bootstrap (a benchmark's unit of work)."""
    state = condition_optimum(job)
    inputs = profile_inputs(state)
    return finish_condition(state, [profile_parameter(inputs, n) for n in profile_names(state)])


def bootstrap_chunks(n_boot: int) -> list[list[int]]:
    """The realisations of each bootstrap job: 0..n_boot-1 in runs of :data:`BOOTSTRAP_CHUNK`
    (none below the bootstrap's 2 realisations)."""
    if n_boot < 2:
        return []
    return [list(range(k, min(k + BOOTSTRAP_CHUNK, n_boot))) for k in range(0, n_boot, BOOTSTRAP_CHUNK)]


def bootstrap_chunk(problem, x, n_boot: int, seed: int, indices: list[int]) -> dict:
    """Refits of one condition's fit on realisations ``indices`` of its ``n_boot`` h(x)
    (:func:`plyfit.fit.bootstrap.bootstrap_refits`)."""
    return bootstrap_refits(problem, x, n_boot, seed=seed, indices=indices)


@dataclass
class JointJob:
    cards: list[Card]
    recordings: list[list[Recording]]
    temperatures_C: list[float]
    laws: dict[str, TemperatureLaw]
    free: list[str]
    reference_temperature_C: float
    settings: dict
    held_out: int | None = None     # index of the condition left out (None: the joint fit, joint_optimum)


def joint_predictor(job: JointJob) -> JointPredictor:
    conds = [_predictor(c, r, job.settings) for c, r in zip(job.cards, job.recordings)]
    return JointPredictor(conds, job.temperatures_C, job.laws, job.free, job.reference_temperature_C)


def joint_optimum(job: JointJob) -> FitState:
    """The joint fit of all conditions up to its optimum and uncertainty; its profiles follow as
    jobs of their own (:func:`plyfit.fit.engine.profile_parameter`)."""
    s = job.settings
    return fit_to_optimum(joint_predictor(job), seed=s["seed"], n_starts=s.get("joint_starts", 0),
                          robust=s["robust"], weights=s["weights"], uncertainty=True, profiles=s["profiles"],
                          leave_one_rate_out=False)


def fit_joint(job: JointJob) -> dict:
    """The joint fit without condition ``job.held_out`` (no uncertainty: only its values are
    used) and its prediction of that condition's curves."""
    s = job.settings
    pred = joint_predictor(job)
    k = job.held_out
    held = list(range(pred.offsets[k], pred.offsets[k] + len(job.recordings[k])))
    active = [i for i in range(len(pred.recordings)) if i not in held]
    res = fit(pred, active, seed=s["seed"], n_starts=s.get("joint_starts", 0), robust=s["robust"],
              weights=s["weights"], uncertainty=False, profiles=False, leave_one_rate_out=False)
    res.problem = None
    out = {"result": res, "held_out": k, "kinds": {n: law.kind for n, law in job.laws.items()}}
    p = pred.predict_many([res.values], held)[0]
    out["predicted_kPa"] = None if p is None else [np.asarray(p[i]) for i in held]
    meas = [pred.grids[i].measured_median_kPa if s["robust"] else pred.grids[i].measured_kPa for i in held]
    out["rmse_kPa_predicted"] = (float("nan") if p is None else
                                 _rmse([m - q for m, q in zip(meas, out["predicted_kPa"])]))
    out["condition_values"] = pred.condition_values(res.values)[k]
    return out


# --- the result ----------------------------------------------------------------------------------

@dataclass
class CampaignResult:
    campaign: Campaign
    recordings: list[list[Recording]]
    condition_results: list[FitResult]
    series: list[int]                          # conditions at the main pressure (temperature laws)
    main_pressure_kPa: float | None
    reference_temperature_C: float | None
    laws: dict[str, TemperatureLaw]            # start laws (regression) of the fitted parameters
    evidence: dict[str, dict]
    material_laws: dict[str, dict]             # tau_c2 / tau_y laws (given or through values)
    joint: dict | None
    held_out: list[dict]
    pressure: list[dict]
    warnings: list[str]
    seconds: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)


def load_conditions(campaign: Campaign) -> tuple[list[list[Recording]], list[str]]:
    """Each condition's recordings, loaded against the condition's own card."""
    from ..io.loaders import load_recordings
    recs, warns = [], []
    for c in campaign.conditions:
        rs = load_recordings(c.files, columns=campaign.columns, card=c.card)
        for r in rs:
            warns += [f"{r.source}: {w}" for w in r.warnings]
        recs.append(rs)
    return recs, warns


def main_pressure(conds: Sequence[Condition], card_pressure: float | None) -> float | None:
    by: dict = {}
    for c in conds:
        by.setdefault(c.normal_pressure_kPa, set()).add(round(c.temperature_C, 6))
    most = max(len(v) for v in by.values())
    top = [p for p, v in by.items() if len(v) == most]
    if card_pressure in top:
        return card_pressure
    return sorted(top, key=lambda p: (p is None, p))[0]


def worker_ready() -> None:
    """A worker's initializer. Nothing to do: unpickling this reference in a spawned worker
    imports plyfit.campaign.run and with it the fit engine, scipy and numpy (~1 s), at the
    pool's start rather than inside the first job."""


def run_campaign(campaign: Campaign, *, settings: dict | None = None, workers: int = 1,
                 scheduler: str | None = None, progress: Callable[[str, int, int], None] | None = None,
                 log: Log | None = None) -> CampaignResult:
    """All stages (module docstring). ``settings`` override the campaign file's ``fit:`` keys;
    ``workers``/``scheduler`` choose where the jobs run (:func:`plyfit.parallel.open_pool`)."""
    log = log or (lambda m: None)
    tick = progress or (lambda label, done, total: None)
    s = {"interlayer_bootstrap": INTERLAYER_BOOTSTRAP, **campaign.fit, **(settings or {})}
    s["free"] = resolve_names(s["free"], base_specs(campaign.card.parameters))
    t0 = time.perf_counter()
    # the workers start, and import this module and everything its jobs need (the
    # initializer's reference does that), while the data load here
    with open_pool(workers, scheduler=scheduler, initializer=worker_ready) as pool:
        recs, warnings = load_conditions(campaign)
        warnings = list(campaign.warnings) + warnings
        seconds = {"load": time.perf_counter() - t0}
        results = _condition_stage(pool, campaign, recs, s, tick, log, warnings, seconds)
        out = CampaignResult(campaign, recs, results, [], None, None, {}, {}, {}, None, [],
                             pressure_trends(campaign.conditions, results, s["free"]), warnings, seconds, s)
        if _law_stage(out, log):
            _joint_stage(pool, out, tick, log)
    seconds["total"] = time.perf_counter() - t0
    return out


def _condition_stage(pool, campaign, recs, s, tick, log, warnings, seconds) -> list[FitResult]:
    """Stage 2: per condition its optimum, then its profiles and bootstrap chunks, then its
    finish (jobs; module docstring)."""
    t1 = time.perf_counter()
    conds = campaign.conditions
    n = len(conds)
    n_boot = int(s.get("interlayer_bootstrap", INTERLAYER_BOOTSTRAP) or 0)
    chunks = bootstrap_chunks(n_boot)
    label = "per-condition fits" + (f" and interlayer bootstraps ({n_boot} h(x))" if chunks else "")
    count = {"done": 0, "total": n * (2 + len(chunks))}     # optimum, finish, chunks; + profiles
    tick(label, 0, count["total"])
    states: dict[int, FitState] = {}
    profiles: dict[int, list] = {i: [] for i in range(n)}
    boots: dict[int, list] = {i: [] for i in range(n)}

    def finish(i):
        return Task(("finish", i), finish_condition, (states[i], profiles[i]))

    def then(key, value):
        count["done"] += 1
        kind, i = key[0], key[1]
        follow = []
        if kind == "optimum":
            states[i] = value
            names = profile_names(value)
            count["total"] += len(names)
            log(f"condition {conds[i].label}: {len(recs[i])} recordings, optimum after {value.seconds:.1f} s"
                f"{'' if value.converged else ' (NOT CONVERGED)'}; {len(names)} profiles to go")
            inputs = profile_inputs(value) if names else None
            follow = [Task(("condition_profile", i, nm), profile_parameter, (inputs, nm)) for nm in names]
            if chunks and value.converged:
                follow += [Task(("bootstrap", i, c), bootstrap_chunk,
                                (value.run.problem, value.unc["x"], n_boot, s["seed"], idx))
                           for c, idx in enumerate(chunks)]
            else:
                count["done"] += len(chunks)                # no bootstrap for this condition
            if not names:
                follow.append(finish(i))
        elif kind == "condition_profile":
            profiles[i].append(value)
            if len(profiles[i]) == len(profile_names(states[i])):
                follow = [finish(i)]
        elif kind == "bootstrap":
            boots[i].append(value)
            if len(boots[i]) == len(chunks):
                log(f"condition {conds[i].label}: interlayer bootstrap over {n_boot} h(x), "
                    f"{sum(b['seconds'] for b in boots[i]):.1f} s")
        else:
            log(f"condition {conds[i].label}: RMSE {value.rmse_kPa:.3g} kPa, {value.seconds:.1f} s")
        tick(label, count["done"], count["total"])
        return follow

    order = sorted(range(n), key=lambda i: -len(recs[i]))      # longest first (stable)
    got = pool.run([Task(("optimum", i), condition_optimum, (ConditionJob(conds[i].label, conds[i].card, recs[i], s),))
                    for i in order], then)
    results = []
    for i, c in enumerate(conds):
        res = got[("finish", i)]
        parts = [got[("bootstrap", i, k)] for k in range(len(chunks)) if ("bootstrap", i, k) in got]
        if parts:
            apply_bootstrap(res, states[i].run.problem, n_boot, parts)
        warnings += [f"condition {c.label}: {w}" for w in res.warnings]
        results.append(res)
    seconds["conditions"] = time.perf_counter() - t1
    return results


def _law_stage(out: CampaignResult, log: Log) -> bool:
    """Stage 3: the series at the main pressure and its laws; False when there is no series."""
    campaign, conds, s = out.campaign, out.campaign.conditions, out.settings
    out.main_pressure_kPa = main_pressure(conds, campaign.card.normal_pressure_kPa)
    out.series = sorted((i for i, c in enumerate(conds) if c.normal_pressure_kPa == out.main_pressure_kPa),
                        key=lambda i: conds[i].temperature_C)
    temps = [conds[i].temperature_C for i in out.series]
    if len({round(t, 6) for t in temps}) < 2:
        out.warnings.append("fewer than two temperatures at one pressure: no temperature laws, no joint fit")
        return False
    t_ref = campaign.reference_temperature_C or reference_temperature(temps)
    out.reference_temperature_C = t_ref
    out.laws, out.evidence = choose_laws([out.condition_results[i] for i in out.series], temps, s["free"],
                                         campaign.laws, t_ref)
    out.material_laws = material_laws(campaign, out.series, t_ref, out.warnings)
    for name, law in out.laws.items():
        ev = out.evidence[name]
        log(f"law of {name}: {law.kind} ({ev['chosen_by']}"
            + (f", slope z = {ev['slope_z']:.2f}" if ev.get("slope_z") is not None else "") + ")")
    return True


def joint_job(out: CampaignResult) -> JointJob:
    """The joint fit's job: the series' conditions with the laws of stage 3."""
    conds, series = out.campaign.conditions, out.series
    return JointJob([conds[i].card for i in series], [out.recordings[i] for i in series],
                    [conds[i].temperature_C for i in series], out.laws, out.settings["free"],
                    out.reference_temperature_C, out.settings)


def _joint_stage(pool, out: CampaignResult, tick, log: Log) -> None:
    """Stage 4: the joint fit (its optimum, then one job per profile) and the held-out refits,
    all from the same start (module docstring)."""
    t2 = time.perf_counter()
    conds, s, series = out.campaign.conditions, out.settings, out.series
    base = joint_job(out)
    tasks = [Task(("joint",), joint_optimum, (base,))]
    if len(series) >= MIN_HELD_OUT:
        tasks += [Task(("held", k), fit_joint, (JointJob(**{**vars(base), "held_out": k,
                                                            "laws": held_out_laws(out, k)}),))
                  for k in range(len(series))]
    else:
        out.warnings.append(f"held-out predictions need at least {MIN_HELD_OUT} temperatures; skipped")
    label = "joint fit and held-out"
    count = {"done": 0, "total": len(tasks)}
    tick(label, 0, count["total"])
    names: list[str] = []

    def then(key, value):
        count["done"] += 1
        follow = []
        if key[0] == "joint":
            names.extend(profile_names(value))
            inputs = profile_inputs(value)
            follow = [Task(("profile", nm), profile_parameter, (inputs, nm)) for nm in names]
            count["total"] += len(follow)
            log(f"joint fit: optimum after {value.seconds:.1f} s; {len(follow)} profiles to go")
        elif key[0] == "held":
            log(f"held-out {conds[series[key[1]]].label}: predicted RMSE {value['rmse_kPa_predicted']:.3g} kPa, "
                f"{value['result'].seconds:.1f} s")
        tick(label, count["done"], count["total"])
        return follow

    got = pool.run(tasks, then)
    state = got[("joint",)]
    prof, cost = finish_profiles(state, [got[("profile", nm)] for nm in names])
    jr = finish_fit(state, prof, seconds=cost["seconds"], evaluations=cost["evaluations"])
    jr.problem = None
    log(f"joint fit: RMSE {jr.rmse_kPa:.3g} kPa, {jr.seconds:.1f} s")
    out.seconds["joint_and_held_out"] = time.perf_counter() - t2
    out.joint = {"result": jr, "held_out": None}
    total_joint_intervals(out)
    out.warnings += [f"joint fit: {w}" for w in jr.warnings]
    out.held_out = held_out_rows(out, [got[("held", k)] for k in range(len(tasks) - 1)])


def held_out_laws(out: CampaignResult, k: int) -> dict[str, TemperatureLaw]:
    """The start laws of the joint fit without condition ``k`` of the series: the campaign's
    kinds (the description under test), their values from the other conditions' fits alone
    (:func:`choose_laws` with every kind forced), so that condition k does not even enter the
    start. Choosing the kinds again from two temperatures instead was tried on the benchmark's
    campaigns: with two temperatures nothing can be judged, k_min and a came out constant, and
    370 C was predicted 3-4x worse than its own fit (1.3-1.5x with the campaign's kinds)."""
    keep = [i for j, i in enumerate(out.series) if j != k]
    kinds = {n: law.kind for n, law in out.laws.items()}
    laws, _ = choose_laws([out.condition_results[i] for i in keep],
                          [out.campaign.conditions[i].temperature_C for i in keep],
                          out.settings["free"], kinds, out.reference_temperature_C)
    return laws


def total_joint_intervals(out: CampaignResult) -> None:
    """Widen the joint fit's intervals by the conditions' h(x) uncertainty (in place).

    V_h = the interlayer part of the law unknowns' covariance
    (:func:`plyfit.campaign.laws.propagated_interlayer_covariance`); each side of each
    interval becomes sqrt(d_stat^2 + q^2 V_h,jj) in x (the law of total variance side by side,
    as ``ci95_total`` of a fit), clipped to the bounds; ``covariance_x``, ``stderr`` and
    ``correlation`` become the total ones. The statistical intervals and V_h are kept in
    ``evidence[name]["interval"]``. Nothing changes without a bootstrap.
    """
    jr: FitResult = out.joint["result"]
    names = [n for n in PARAMETER_NAMES if n in out.laws]
    kinds = {n: out.laws[n].kind for n in names}
    temps = [out.campaign.conditions[i].temperature_C for i in out.series]
    got = propagated_interlayer_covariance([out.condition_results[i] for i in out.series], temps, names,
                                           kinds, out.reference_temperature_C)
    if got is None or jr.covariance_x is None:
        return
    spec_names, V = got
    q = float(jr.settings.get("t_quantile", 1.96))
    specs = {s.name: s for s in jr.specs}
    idx = [spec_names.index(n) for n in jr.free]
    cov = np.asarray(jr.covariance_x, float) + V[np.ix_(idx, idx)]
    jr.covariance_x = 0.5 * (cov + cov.T)
    se = np.sqrt(np.maximum(np.diag(jr.covariance_x), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = jr.covariance_x / np.outer(se, se)
    np.fill_diagonal(corr, 1.0)
    jr.correlation = np.clip(np.nan_to_num(corr), -1.0, 1.0)
    for j, name in enumerate(jr.free):
        spec = specs[name]
        k = spec_names.index(name)
        half_h = q * math.sqrt(max(V[k, k], 0.0))
        x_hat = float(jr.x[j])
        stat = jr.ci95.get(name)
        jr.stderr[name] = abs(jr.values[name]) * se[j] if spec.log else float(se[j])
        record = {"ci95_statistical": list(stat) if stat is not None else None,
                  "interlayer_halfwidth_x": half_h,
                  "method": "total = statistical (joint fit) and h(x) (conditions' interlayer bootstraps "
                            "propagated through the GLS of the laws), side by side in x"}
        if stat is not None:
            lo, hi = (spec.to_x(v) for v in stat)
            lo_b, hi_b = spec.x_bounds
            lo_t = max(x_hat - math.hypot(max(x_hat - lo, 0.0), half_h), lo_b)
            hi_t = min(x_hat + math.hypot(max(hi - x_hat, 0.0), half_h), hi_b)
            jr.ci95[name] = (spec.from_x(lo_t), spec.from_x(hi_t))
            jr.ci95_method[name] = f"{jr.ci95_method.get(name, 'profile')}+interlayer"
        owner = name if name in out.evidence else next((n for n in names if energy_name(n) == name), None)
        if owner is not None:
            out.evidence[owner].setdefault("interval", {})[name] = record
    jr.ci95_total = dict(jr.ci95)


def choose_laws(results: Sequence[FitResult], temps: Sequence[float], free: Sequence[str],
                forced: dict[str, str], t_ref: float) -> tuple[dict, dict]:
    """Stage 3: the law (start values) and evidence of every free parameter
    (:func:`plyfit.campaign.laws.select_laws`)."""
    names = [n for n in PARAMETER_NAMES if n in free]
    return select_laws(results, temps, names, {n: k for n, k in forced.items() if n in names}, t_ref)


def material_laws(campaign: Campaign, series: Sequence[int], t_ref: float, warnings: list) -> dict:
    """tau_c2 / tau_y laws: given in the campaign file, or (when asked) through the values of
    the conditions; unasked values that differ between conditions only get a warning."""
    out = {}
    conds = [campaign.conditions[i] for i in series]
    for name in ("tau_c2_Pa", "tau_y_Pa"):
        vals = [getattr(c.card.material, name) for c in conds]
        if name in campaign.given_laws:
            out[name] = {"law": campaign.given_laws[name], "chosen_by": "campaign file (given law)"}
        elif name in campaign.laws:
            law = law_through([c.temperature_C for c in conds], vals, campaign.laws[name], t_ref)
            out[name] = {"law": law, "chosen_by": "campaign file: "
                         f"{campaign.laws[name]} through the conditions' values (no uncertainty)"}
        elif len({round(v, 9) for v in vals}) > 1:
            warnings.append(f"{name} differs between conditions ({', '.join(f'{v:g}' for v in vals)} Pa) "
                            f"but has no law: card.campaign.yaml keeps the base card's value; ask for "
                            f"one with laws: {{{name}: arrhenius}}")
    return out


def held_out_rows(out: CampaignResult, jres: Sequence[dict]) -> list[dict]:
    """One row per held-out condition: predicted vs fitted RMSE (module docstring, stage 4)."""
    jr: FitResult = out.joint["result"]
    pred_joint = JointPredictorIndex(out)
    rows = []
    for r in jres:
        k = r["held_out"]
        ci = out.series[k]
        c = out.campaign.conditions[ci]
        idx = pred_joint.indices(k)
        fitted = _rmse([jr.residual_kPa[i] for i in idx])
        predicted = r["rmse_kPa_predicted"]
        own = out.condition_results[ci].rmse_kPa
        rows.append({"temperature_C": c.temperature_C, "label": c.label,
                     "normal_pressure_kPa": c.normal_pressure_kPa,
                     "rmse_kPa_predicted": predicted, "rmse_kPa_fitted": fitted,
                     "rmse_kPa_own_fit": own,
                     "ratio_to_fitted": predicted / fitted if fitted > 0 else None,
                     "ratio_to_own_fit": predicted / own if own > 0 else None,
                     "parameters": {k_: float(v) for k_, v in r["result"].values.items()},
                     "condition_parameters": r.get("condition_values"),
                     "converged": bool(r["result"].converged),
                     "kinds": r.get("kinds"),
                     "predicted_kPa": r.get("predicted_kPa")})
    return rows


class JointPredictorIndex:
    """Joint-recording indices of each condition of the series (without building grids)."""

    def __init__(self, out: CampaignResult):
        self.offsets = np.cumsum([0] + [len(out.recordings[i]) for i in out.series])

    def indices(self, k: int) -> list[int]:
        return list(range(int(self.offsets[k]), int(self.offsets[k + 1])))


def _rmse(parts) -> float:
    parts = [np.asarray(p, float) for p in parts if p is not None]
    if not parts:
        return float("nan")
    v = np.concatenate(parts)
    return float(math.sqrt(np.mean(v * v)))


def pressure_trends(conds: Sequence[Condition], results: Sequence[FitResult], free: Sequence[str]) -> list[dict]:
    """Per temperature tested at several pressures: each parameter's trend with pressure."""
    by: dict = {}
    for i, c in enumerate(conds):
        by.setdefault(round(c.temperature_C, 6), []).append(i)
    rows = []
    for t, idx in sorted(by.items()):
        ps = [conds[i].normal_pressure_kPa for i in idx]
        if len(idx) < 2 or any(p is None for p in ps) or len(set(ps)) < 2:
            continue
        row = {"temperature_C": float(t), "normal_pressure_kPa": ps,
               "conditions": [conds[i].label for i in idx], "parameters": {}}
        for name in free:
            pts = points_of([results[i] for i in idx], [conds[i].temperature_C for i in idx], name)
            row["parameters"][name] = {"values": [p.value for p in pts], **pressure_trend(ps, pts)}
        rows.append(row)
    return rows


def check_settings(settings: dict) -> None:
    if settings.get("starts", 0) < 0:
        raise UsageError(f"--starts must be >= 0, got {settings['starts']}")

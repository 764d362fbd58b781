"""The whole diagnosis: baseline fit, locate, data checks, selection, identifiability, final fit.

:func:`diagnose` returns a :class:`Diagnosis` whose ``document`` is diagnosis.json (contract
of issue 5, section 4) and whose ``final_result``/``final_model`` are the fit of the final
model (written as fit.json etc. by :func:`plyfit.fit.outputs.write_fit_outputs`).

Verdict (decided here):

* ``unexplained`` -- the final model still has significant cells in the rate x phase map or
  fails the adequacy test (:mod:`plyfit.diagnose.adequacy`: structure along displacement such
  as an oscillation, a small misfit consistent over many cells). ``unexplained`` describes
  the residual (first entry: periodic or not, period, amplitude, where it starts, which
  rates; ``closest_candidates``: the refitted candidates that came closest, with why they
  were rejected, and a note when only the delta AICc on a small effective sample size kept
  one out) and lists the significant cells. Findings accepted on the way are kept (they did
  explain part of the misfit).
* ``ambiguous`` -- no structured misfit is left, but rival explanations fit about equally
  (:func:`_rivals`: delta AIC within :data:`AMBIGUITY_DAIC`, held-out RMSE within
  :data:`AMBIGUITY_HELD_OUT`; across kinds, a model of two effects that does not beat a
  single effect significant on its own by :data:`PARSIMONY_DAIC`, or whose effects largely
  cancel, :func:`_parsimony`; or a load-cell offset without samples at rest, the same as
  another tau_y; or the card's h(x) of another shape, :func:`_shape_rival`, refitted in place
  of the found effects, within :data:`AMBIGUITY_DAIC` of them or better while the effects add
  nothing beyond it -- an entry with ``"effects": []`` and its fitted
  ``interlayer_log_spread``, first when it is better by more than :data:`AMBIGUITY_DAIC`).
  ``ambiguous`` lists the candidates best first (at most three, each
  ``{"effects", "evidence", "rmse_kPa"}``), ``separating_test`` says in words which
  measurement would decide, ``findings`` holds the best candidate's effects (none but the
  data checks' when the h(x) shape is first). ``interlayer_shape`` reports that check
  whenever the model found an effect or was left with structured misfit (null otherwise).
* ``explained`` -- no significant cell is left and there is at least one finding (from the
  model comparison or from the checks on the recordings themselves).
* ``no_mismatch`` -- no significant cell in the baseline and no finding; ``findings`` is
  empty. Effects listed under ``not_identifiable`` are not findings: they are a property
  of the test plan (what a refit would absorb), reported on clean data too.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .. import __version__
from ..errors import UsageError
from ..fit.outputs import _clean  # one JSON cleaner for fit.json and diagnosis.json
from ..fit.predictor import base_specs, resolve_names
from . import adequacy, datachecks, interlayer_shape, select
from .effects import EFFECTS, NAMES, get_effect
from .locate import Locator, realisation_variance

ProgressFn = Callable[[str, int, int], None]
BASE_NAMES = ("G_Pa", "k_min_per_s", "a", "m")
#: Starts of each candidate's refit (the fit engine's multi-start around the screening estimate).
CANDIDATE_STARTS = 6
#: Pairs are formed from the best this many promising candidates (3 pairs).
MAX_PAIR_CANDIDATES = 3
#: Ambiguity: a rival within this delta AIC (effective sample size) of the best candidate ...
AMBIGUITY_DAIC = 6.0
#: ... and with a held-out RMSE at most this much (relative) above the best's.
AMBIGUITY_HELD_OUT = 0.10
#: Parsimony across kinds: a model with more effects must beat a simpler candidate that is
#: significant on its own by this much delta AIC (effective sample size, its extra
#: parameters counted), else the two are rivals (:func:`_parsimony`).
PARSIMONY_DAIC = 6.0
#: Continuation after an effect is accepted and no cell stays significant: the cells whose
#: residual still leans by at least this many standard errors are what a second effect
#: must explain (:func:`_select`).
CONTINUE_Z = 1.0
#: Effects of a combination that largely cancel each other (the cell-level change of all of
#: them together below this share of the sum of their separate changes,
#: :func:`plyfit.diagnose.select.cancellation`) are no confident finding when a single
#: effect is significant on its own: ambiguous. Orthogonal changes give 0.71, full
#: cancellation 0.
CANCEL_RATIO = 0.5


@dataclass
class Diagnosis:
    document: dict
    baseline: dict
    final: dict
    final_result: object | None
    final_model: object | None
    locator: Locator
    baseline_map: object
    final_map: object
    seconds: float
    timings: dict = field(default_factory=dict)


def _r(x, nd=6):
    if x is None:
        return None
    x = float(x)
    return float(f"{x:.{nd}g}") if math.isfinite(x) else None


def _where(cells, fixed_keys=None, all_rates=None) -> str:
    """'At every rate in the steady and late phases; at 125 mm/min in the peak phase (...)'."""
    cells = [c for c in cells if fixed_keys is None or (c.rate_mm_min, c.phase) in fixed_keys]
    if not cells:
        return "Across the recordings"
    by_phase: dict[str, tuple] = {}
    for c in cells:
        by_phase[c.phase] = tuple(sorted(set(by_phase.get(c.phase, ())) | {c.rate_mm_min}))
    groups: dict[tuple, list[str]] = {}
    for ph, rates in by_phase.items():
        groups.setdefault(rates, []).append(ph)

    def join(xs):
        xs = list(xs)
        return xs[0] if len(xs) == 1 else ", ".join(xs[:-1]) + " and " + xs[-1]

    parts = []
    for rates, phs in groups.items():
        if all_rates is not None and len(rates) == len(all_rates) and len(rates) > 1:
            r = "every rate"
        else:
            r = join([f"{x:g}" for x in rates]) + " mm/min"
        parts.append(f"{r} in the {join(phs)} phase{'s' if len(phs) > 1 else ''}")
    lo = min(c.mean_residual_kPa for c in cells)
    hi = max(c.mean_residual_kPa for c in cells)
    if hi < 0:
        size = f"measured below the model by up to {-lo:.2g} kPa"
    elif lo > 0:
        size = f"measured above the model by up to {hi:.2g} kPa"
    else:
        size = f"mean residuals from {lo:+.2g} to {hi:+.2g} kPa"
    return "At " + "; at ".join(parts) + f" ({size})"


def _acts_on(name: str, base) -> bool:
    """Whether a data-measured effect changes this model at all: an actuator ramp only acts
    where the model runs at the nominal constant rate (elsewhere it follows the measured d(t))."""
    if name == "actuator_ramp":
        return any(h.kind == "velocity" for h in base.histories)
    return True


def _params_block(values: dict, ci: dict, names: Sequence[str]) -> dict:
    out = {}
    for n in names:
        c = ci.get(n)
        out[n] = {"value": _r(values[n]), "ci95": [_r(c[0]), _r(c[1])] if c else None}
    return out


@dataclass
class _Run:
    """What the stages of one diagnosis share: inputs, settings, the task runner and the log."""

    card: object
    recordings: Sequence
    effects: Sequence[str] | None
    free: list[str]
    max_effects: int
    workers: int
    seed: int
    segments: int
    grid_points: int
    n_starts: int
    n_boot: int
    final_profiles: bool
    tick: ProgressFn
    progress: ProgressFn | None
    runner: object = None
    base: object = None
    timings: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    t_last: float = field(default_factory=time.perf_counter)

    def lap(self, name: str) -> None:
        """Add the time since the last lap to stage ``name`` of ``timings_s``."""
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self.t_last
        self.t_last = now


@dataclass
class _Located:
    """Result of the locate stage: the fixed phases and yardstick, the baseline map, the checks."""

    locator: Locator
    realisation: dict
    map0: object
    yard: dict
    features0: list
    checks: list
    active: list


@dataclass
class _Selected:
    """Result of model selection: the current model and how it was reached."""

    current: dict
    cur_map: object
    data_state: dict
    data_in_model: list
    fixed: object
    steps: list
    findings_model: list
    flagged: list = field(default_factory=list)
    adequacy: dict = field(default_factory=dict)
    adequacy_baseline: dict = field(default_factory=dict)
    ambiguous: list = field(default_factory=list)
    flagged0: list = field(default_factory=list)
    singles: list = field(default_factory=list)
    loro_data: dict | None = None
    loro_current: dict | None = None
    data_map: object = None
    parsimony: dict = field(default_factory=dict)
    shape_rival: dict | None = None


def diagnose(card, recordings: Sequence, *, max_effects: int = 2, workers: int = 1, seed: int = 0,
             effects: Sequence[str] | None = None, free: str | Sequence[str] | None = None,
             segments: int = 48, grid_points: int = 160, n_starts: int = 24,
             final_profiles: bool = True, n_boot: int = 16, progress: ProgressFn | None = None,
             card_path: str | None = None, command: str | None = None,
             scheduler: str | None = None) -> Diagnosis:
    """Diagnose the model-data mismatch of ``recordings`` for ``card`` (module docstring).

    ``effects`` restricts the catalogue (default all of :data:`~plyfit.diagnose.effects.NAMES`);
    ``workers`` > 1 runs candidate refits, leave-one-rate-out and identifiability checks in
    that many processes (``scheduler``: on that dask.distributed cluster); ``final_profiles`` adds profile-likelihood intervals to the final
    fit's outputs (the diagnosis itself uses Wald intervals). Deterministic for a ``seed``.

    The stages, one function each: baseline fit (:func:`_fit_baseline`), locate
    (:func:`_locate`), model selection (:func:`_select`: data-informed effects, then greedy
    forward selection), identifiability (:func:`_identifiability`), the data checks as
    findings (:func:`_data_check_findings`), the final fit (:func:`_final_fit`), the verdict
    (:func:`_verdict`) and diagnosis.json (:func:`_document`).
    """
    t0 = time.perf_counter()
    run = _start(card, recordings, max_effects=max_effects, workers=workers, seed=seed,
                 effects=effects, free=free, segments=segments, grid_points=grid_points,
                 n_starts=n_starts, n_boot=n_boot, final_profiles=final_profiles, progress=progress,
                 scheduler=scheduler)
    try:
        state0 = _fit_baseline(run)
        loc = _locate(run, state0)
        sel = _select(run, state0, loc)
        _shape_rival(run, loc, sel)
        not_ident = _identifiability(run, loc, sel)
    except BaseException:
        run.runner.terminate()          # Ctrl-C, SIGTERM, an error: no worker outlives this call
        raise
    run.runner.close()
    findings = _data_check_findings(run, loc, sel, state0)
    final_res, final_model, final_map = _final_fit(run, loc, sel)
    verdict, findings, unexplained, ambiguous, separating, adq = _verdict(run, loc, sel, final_res,
                                                                          final_map, findings)
    doc = _document(run, state0, loc, sel, not_ident, findings, final_res, final_map, verdict,
                    unexplained, card_path=card_path, command=command, t0=t0)
    doc["ambiguous"] = _clean(ambiguous)
    doc["separating_test"] = separating
    doc["parsimony"] = _clean(sel.parsimony) or None
    doc["interlayer_shape"] = _clean(sel.shape_rival)
    doc["adequacy"] = _clean({"baseline": _public(sel.adequacy_baseline), "final": _public(adq),
                              "noise": adequacy.noise_report(loc.locator)})
    return Diagnosis(document=doc, baseline=state0, final=sel.current, final_result=final_res,
                     final_model=final_model, locator=loc.locator, baseline_map=loc.map0,
                     final_map=final_map, seconds=time.perf_counter() - t0, timings=run.timings)


def _start(card, recordings, *, max_effects, workers, seed, effects, free, segments, grid_points,
           n_starts, n_boot, final_profiles, progress, scheduler=None) -> _Run:
    """Check the arguments and start the task runner (its workers warm up meanwhile)."""
    if max_effects < 0:
        raise UsageError(f"--max-effects must be >= 0, got {max_effects}")
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    if effects is not None:
        for n in effects:
            get_effect(n)
    free_names = resolve_names(free, base_specs(card.parameters)) or list(BASE_NAMES)
    run = _Run(card=card, recordings=recordings, effects=effects, free=free_names,
               max_effects=max_effects, workers=workers, seed=seed, segments=segments,
               grid_points=grid_points, n_starts=n_starts, n_boot=n_boot,
               final_profiles=final_profiles, tick=progress or (lambda label, done, total: None),
               progress=progress)
    run.runner = select.Runner(card, recordings, segments=segments, grid_points=grid_points,
                               free=free_names, workers=workers, scheduler=scheduler)
    run.base = select._base()
    run.t_last = time.perf_counter()
    return run


def _fit_baseline(run: _Run) -> dict:
    """Stage 1: the paper's model fitted with a multi-start (the reference for everything else;
    ``n_starts`` Latin-hypercube points, the best three refined, :mod:`plyfit.diagnose.refit`)."""
    run.tick("baseline fit", 0, 1)
    state0 = select._fit_task([], {}, run.seed, (), run.n_starts, 3)
    run.warnings += [f"baseline fit: {w}" for w in state0["warnings"]]
    run.tick("baseline fit", 1, 1)
    run.lap("baseline_fit")
    return state0


def _locate(run: _Run, state0: dict) -> _Located:
    """Stage 2: phases, the yardstick (specimen scatter, h(x) bootstrap), the baseline map,
    per-curve features and the checks on the recordings themselves."""
    base = run.base
    locator = Locator(base.recordings, base.grids)
    active = list(range(len(base.recordings)))
    realisation = realisation_variance(locator, base, state0["values"], state0["jacobian"],
                                       state0["w"], active, n_boot=run.n_boot, seed=run.seed)
    map0 = locator.map(state0["model_kPa"], realisation=realisation)
    yard = {"cv": map0.cv, "realisation": realisation, "cv_assumed": map0.cv_assumed,
            "phase_corr": map0.phase_corr}
    if map0.cv_assumed:
        run.warnings.append("no replicates (several recordings at one rate): specimen scatter "
                            "could not be measured and is assumed to be 3 % of the stress level")
    features0 = locator.features(state0["model_kPa"])
    checks = datachecks.run_checks(base.recordings)
    moving = [r.source for r in base.recordings if (datachecks.hold_at_rest(r) or {}).get("at_rest") is False]
    if moving:
        run.warnings.append(f"{len(moving)} recording(s) ({', '.join(moving[:3])}{', ...' if len(moving) > 3 else ''}): "
                            "the stress rises before the detected start of motion (the ply already moves, "
                            "e.g. inside an actuator start-up); those samples are not used as the load-cell zero")
    run.lap("locate")
    return _Located(locator, realisation, map0, yard, features0, checks, active)


def _data_informed(run: _Run, state0: dict, loc: _Located):
    """Stage 3a: effects measured in the recordings themselves (data checks) enter the model at
    the measured value; the model is refitted with them. Returns (state, map, names, fixed)."""
    fixed: dict[str, float] = {}
    names = []
    for chk in loc.checks:
        name = chk["effect"]
        if chk["effect"] == "load_offset" and not chk["found"]:
            # Samples at rest measured the load-cell zero and found no offset: a model-fitted
            # offset would contradict the recordings (it would stand in for a tau_y other than
            # the card's). The offset stays at its measured value; a load_offset candidate
            # can still add the drift, which the samples at rest cannot see.
            fixed.update({k: v["value"] for k, v in chk["parameters"].items()})
            continue
        if not chk["found"] or (run.effects is not None and name not in run.effects):
            continue
        if get_effect(name).not_applicable(run.card, run.base.recordings) or not _acts_on(name, run.base):
            continue
        fixed.update({k: v["value"] for k, v in chk["parameters"].items()})
        names.append(name)
    if not names:
        return state0, loc.map0, names, fixed
    run.tick("data-informed refit", 0, 1)
    start = {**state0["values"], **fixed}
    state = run.runner.map(select._fit_task, [(names, start, run.seed, tuple(fixed))])[0]
    mp = loc.locator.map(state["model_kPa"], **loc.yard)
    run.tick("data-informed refit", 1, 1)
    run.lap("data_informed_refit")
    return state, mp, names, fixed


def _flagged(loc: _Located, model, mp) -> tuple[list, dict]:
    """Cells the selection must explain: the map's significant cells and, when the omnibus
    test of :mod:`plyfit.diagnose.adequacy` sees a consistent small misfit, its cells."""
    adq = adequacy.assess(loc.locator, model, mp)
    keys = list(mp.keys())
    if adq["omnibus"].get("significant"):
        keys += [k for k in adq["_omnibus_keys"] if k not in keys]
    return keys, adq


def _select(run: _Run, state0: dict, loc: _Located) -> _Selected:
    """Stage 3: data-informed effects, then greedy forward selection while cells stay flagged
    (one :func:`_selection_step` per effect or pair added, at most ``max_effects`` effects)."""
    current, cur_map, data_in_model, fixed = _data_informed(run, state0, loc)
    sel = _Selected(current=current, cur_map=cur_map, data_state=current, data_in_model=data_in_model,
                    fixed=fixed, steps=[], findings_model=[])
    sel.flagged, sel.adequacy = _flagged(loc, current["model_kPa"], cur_map)
    sel.adequacy_baseline = sel.adequacy
    sel.flagged0 = list(sel.flagged)
    sel.data_map = cur_map
    loro_cur = None
    step = 0
    while _n_found(sel) < run.max_effects and sel.flagged:
        added, loro_cur = _selection_step(run, loc, sel, step, loro_cur)
        step += 1
        if not added:
            break
    if 1 <= _n_found(sel) < run.max_effects and not sel.flagged:
        # The refit with the first effect may have absorbed a second one into G, k_min, a, m
        # down to below the map's threshold; it is still named when, added to the model, it
        # is significant on its own (interval excludes "no effect", delta AIC, held-out rates)
        # and removes most of the misfit of the cells that still lean (|z| >= CONTINUE_Z).
        lean = [c for c in sel.cur_map.cells if abs(c.z) >= CONTINUE_Z]
        if lean:
            sel.flagged = [(c.rate_mm_min, c.phase) for c in lean]
            _selection_step(run, loc, sel, step, loro_cur, continuation=lean)
    _parsimony(run, loc, sel)
    return sel


def _n_found(sel: _Selected) -> int:
    """Effects in the current model found by model comparison (not measured in the data)."""
    return len(sel.current["effects"]) - len(sel.data_in_model)


def _refit_candidates(run: _Run, current: dict, jobs: list, fixed, label: str) -> list[dict]:
    """Multi-start refits of candidate models ``jobs`` = [(effect names to add, start estimate)]."""
    run.tick(label, 0, len(jobs))
    fits = run.runner.map(select._fit_task, [(current["effects"] + list(names), {**current["values"], **est, **fixed},
                                              run.seed, tuple(fixed), CANDIDATE_STARTS)
                                             for names, est in jobs])
    run.tick(label, len(jobs), len(jobs))
    run.lap("candidate_refits")
    return fits


def _held_out(run: _Run, current: dict, cheap_ok: list, fixed, loro_cur, label: str):
    """Leave-one-rate-out of the candidates that passed the cheap criteria (and of the current
    model, once); completes their assessments. Returns the current model's LORO."""
    if not cheap_ok:
        return loro_cur
    jobs = [(a.fit["effects"], a.fit["values"], tuple(fixed)) for a in cheap_ok]
    if loro_cur is None:
        jobs.append((current["effects"], current["values"], tuple(fixed)))
    run.tick(label, 0, len(jobs))
    loros = select.loro_many(run.runner, jobs)
    run.tick(label, len(jobs), len(jobs))
    if loro_cur is None:
        loro_cur = loros.pop()
    for a, lo in zip(cheap_ok, loros):
        select.finish_assessment(a, loro_cur, lo)
    run.lap("held_out")
    return loro_cur


def _few_rates(run: _Run, loc: _Located, cheap_ok: list) -> list:
    if cheap_ok and len(loc.locator.groups) < 3:
        for a in cheap_ok:
            a.reasons.append("fewer than 3 rates: held-out rates cannot be tested, so the effect "
                             "cannot be accepted")
        msg = ("fewer than 3 rates: no effect can pass the held-out-rate test; "
               "candidates are listed under selection only")
        if msg not in run.warnings:
            run.warnings.append(msg)
        return []
    return cheap_ok


def _selection_step(run: _Run, loc: _Located, sel: _Selected, step: int, loro_cur, continuation=None):
    """One step of forward selection: screen, refit the promising candidates (multi-start),
    check the cheap acceptance criteria, then held-out rates; the best accepted candidate
    joins the model (:mod:`plyfit.diagnose.select`). When no single effect is accepted, pairs
    of the promising candidates are refitted and assessed together (:func:`_try_pairs`).
    Candidates that explain the data about as well as the best are kept as rivals
    (:func:`_rivals`). ``continuation`` (cells of the current map that still lean) marks the
    step after the last significant cell was explained: no pairs, and those cells are the
    flagged ones. Returns (whether effects were added, the current LORO)."""
    locator, yard = loc.locator, loc.yard
    current, cur_map = sel.current, sel.cur_map
    flagged = sel.flagged
    cands = select.candidate_names(current["effects"], run.effects)
    run.tick(f"screening {step + 1}", 0, 1)
    scr = select.screen(current, cands, locator, flagged, run.card, run.base.recordings, yard)
    top = select.promising(scr)
    run.tick(f"screening {step + 1}", 1, 1)
    run.lap("screening")
    record = {"step": step + 1, "rmse_kPa_before": current.get("rmse_kPa"),
              "flagged_cells": [c.as_dict() for c in (continuation or cur_map.significant)],
              **({"continuation": f"no significant cell left; cells whose residual still leans by >= "
                                  f"{CONTINUE_Z:g} standard errors"} if continuation else {}),
              "flagged_by_omnibus": [{"rate_mm_min": r, "phase": p} for r, p in flagged
                                     if (r, p) not in set(cur_map.keys())],
              "screening": [s.as_dict() for s in scr], "refitted": [s.effect for s in top],
              "assessments": []}
    sel.steps.append(record)
    if not top:
        return False, loro_cur
    fixed = sel.fixed
    fits = _refit_candidates(run, current, [([s.effect], s.estimate) for s in top], fixed,
                             f"candidate refits {step + 1}")
    n_eff = select.common_n_eff(fits, locator)
    ass = [select.assess(current, f, s.effect, locator, flagged, yard, n_eff=n_eff, to_noise=not continuation)
           for s, f in zip(top, fits)]
    cheap_ok = _few_rates(run, loc, [a for a in ass if a.passes_cheap()])
    loro_cur = _held_out(run, current, cheap_ok, fixed, loro_cur, f"held-out rates {step + 1}")
    if step == 0:
        sel.singles = list(ass)
    accepted = [a for a in ass if a.accepted]
    room = run.max_effects - _n_found(sel)
    if not accepted and room >= 2 and len(top) >= 2 and not continuation:
        pairs, loro_cur = _try_pairs(run, loc, sel, top, loro_cur, step, fits)
        ass += pairs
        accepted = [a for a in pairs if a.accepted]
    if step == 0:
        sel.loro_data = loro_cur
    record["assessments"] = [a.as_dict() for a in ass]
    if not accepted:
        return False, loro_cur
    best = select.best_of(accepted)
    rivals = _rivals(best, accepted)
    if rivals:
        sel.ambiguous.append({"step": step + 1, "best": best, "rivals": rivals, "current": current})
    new_map = locator.map(best.fit["model_kPa"], **yard)
    for name in best.effects:
        sel.findings_model.append(_model_finding(best, current, cur_map, new_map, name, cells=continuation))
    sel.current, sel.cur_map = best.fit, new_map
    sel.loro_current = best.loro
    sel.flagged, sel.adequacy = _flagged(loc, best.fit["model_kPa"], new_map)
    return True, best.loro


def _try_pairs(run: _Run, loc: _Located, sel: _Selected, top: list, loro_cur, step: int,
               single_fits: Sequence[dict] = ()) -> list:
    """Pairs of the promising candidates, refitted together and assessed as one addition
    (two effects at once, e.g. slack with contact-area loss, where neither alone removes
    enough of the flagged misfit to be accepted)."""
    import itertools
    pairs = [(a, b) for a, b in itertools.combinations(top[:MAX_PAIR_CANDIDATES], 2)]
    if not pairs:
        return [], loro_cur
    current = sel.current
    fits = _refit_candidates(run, current, [([a.effect, b.effect], {**a.estimate, **b.estimate}) for a, b in pairs],
                             sel.fixed, f"pair refits {step + 1}")
    n_eff = select.common_n_eff(list(single_fits) + list(fits), loc.locator)
    ass = [select.assess(current, f, [a.effect, b.effect], loc.locator, sel.flagged, loc.yard, n_eff=n_eff)
           for (a, b), f in zip(pairs, fits)]
    cheap_ok = _few_rates(run, loc, [x for x in ass if x.passes_cheap()])
    loro_cur = _held_out(run, current, cheap_ok, sel.fixed, loro_cur, f"held-out rates, pairs {step + 1}")
    return ass, loro_cur


def _rivals(best, accepted: list) -> list:
    """Accepted candidates that explain the data about as well as ``best`` (the ambiguity
    criterion): delta AIC (effective sample size) within :data:`AMBIGUITY_DAIC` of the best's
    and a held-out RMSE within :data:`AMBIGUITY_HELD_OUT` (relative) of the best's."""
    out = []
    for a in accepted:
        if a is best:
            continue
        if (select._aicc(a) - select._aicc(best) <= AMBIGUITY_DAIC
                and a.held_out_after <= (1.0 + AMBIGUITY_HELD_OUT) * best.held_out_after):
            out.append(a)
    out.sort(key=lambda a: (a.held_out_after, select._aicc(a)))
    return out[:2]


def _parsimony(run: _Run, loc: _Located, sel: _Selected) -> None:
    """Parsimony across kinds: a model of two or more effects found by model comparison (a
    pair, or an effect added to another) must beat every simpler explanation that is
    significant on its own by :data:`PARSIMONY_DAIC`.

    Also when the effects of the model largely cancel each other (:data:`CANCEL_RATIO`), every
    other single effect significant on its own is a rival whatever the margin.

    The simpler explanations are the single effects refitted in the first step whose refit
    converged, whose parameter interval excludes "no effect" and whose delta AIC against the
    data-informed model is at most ``DELTA_AIC_MAX`` (accepted or not: a single effect may fail
    the flagged-cell rule and still fit about as well as a pair). The criterion is delta AICc on
    the effective sample size of the larger model (replicate-aware), its extra parameters
    counted: d = n_eff(M) ln(S_M / S_C) + 2 (k_M - k_C) + c(k_M) - c(k_C), c the small-sample
    term (:func:`plyfit.diagnose.select.aicc_correction`). With d > -PARSIMONY_DAIC for some
    single C:

    * C one of the final model's own effects: the extra effect is not needed -- when C alone
      leaves no significant cell and passes the adequacy test, C replaces the model;
    * otherwise the verdict becomes ``ambiguous`` with both candidates; the simpler one comes
      first (and becomes the model the findings and the final fit are about) when d >= 0 --
      the larger model does not fit better at all -- and C alone is adequate, else the
      larger model comes first.
    """
    found = [e for e in sel.current["effects"] if e not in sel.data_in_model]
    if len(found) < 2 or not sel.singles:
        return
    M = sel.current
    rivals = [(d, a) for d, a in _all_singles(sel, M, loc.locator) if d > -PARSIMONY_DAIC]
    cancel = select.cancellation(M, found, loc.locator)
    if not rivals and cancel < CANCEL_RATIO:
        # effects that largely cancel each other: the data see their difference, which a single
        # effect that is significant on its own may explain as well (AIC margin or not)
        rivals = [(d, a) for d, a in _all_singles(sel, M, loc.locator) if a.effect not in found]
    if not rivals:
        return
    d, a = max(rivals, key=lambda t: t[0])          # the simpler model that M beats least
    mapC = loc.locator.map(a.fit["model_kPa"], **loc.yard)
    adqC = adequacy.assess(loc.locator, a.fit["model_kPa"], mapC)
    adequate = not mapC.significant and adqC["adequate"]
    subset = a.effect in found
    sel.parsimony = {"model": found, "simpler": a.effect, "delta_aic_eff_vs_simpler": _r(d),
                     "margin": PARSIMONY_DAIC, "cancellation_ratio": _r(cancel, 4),
                     "cancellation_ratio_min": CANCEL_RATIO, "simpler_adequate": bool(adequate)}
    if subset and not adequate:
        sel.parsimony["decision"] = f"kept: {a.effect} alone leaves structured misfit"
        return
    if subset or (d >= 0 and adequate):
        sel.parsimony["decision"] = f"{a.effect} alone" + ("" if subset else ", with the larger model as a rival")
        aM = _whole_model_assessment(run, loc, sel, found)
        sel.current, sel.cur_map, sel.adequacy = a.fit, mapC, adqC
        sel.flagged = list(mapC.keys())
        sel.findings_model = [_model_finding(a, sel.data_state, sel.data_map, mapC, a.effect)]
        sel.ambiguous = [] if subset else [{"step": "parsimony", "best": a, "rivals": [aM], "current": sel.data_state}]
        if a.held_out_after is None:
            _complete_held_out(run, sel, a)
        for f in sel.findings_model:
            f["evidence"]["held_out_rmse_before"] = _r(a.held_out_before)
            f["evidence"]["held_out_rmse_after"] = _r(a.held_out_after)
        return
    sel.parsimony["decision"] = "ambiguous: the larger model first"
    aM = _whole_model_assessment(run, loc, sel, found)
    if a.held_out_after is None:
        _complete_held_out(run, sel, a)
    sel.ambiguous = [{"step": "parsimony", "best": aM, "rivals": [a], "current": sel.data_state}]


def _all_singles(sel: _Selected, M: dict, locator=None) -> list:
    """(d, assessment) of every first-step single effect significant on its own (refit
    converged, interval excludes "no effect", delta AICc <= DELTA_AIC_MAX); d = delta AICc of
    the model ``M`` against it (n_eff of M, counting residuals its replicates share once,
    :func:`plyfit.diagnose.select.replicate_n_eff`; all parameters counted)."""
    n_eff = select.replicate_n_eff(M, locator) if locator is not None else M["n_eff"]
    out = []
    for a in sel.singles:
        C = a.fit
        if not (C["converged"] and a.ci_excludes_null and select._aicc(a) <= select.DELTA_AIC_MAX):
            continue
        d = select.delta_aicc(n_eff, C["cost"], M["cost"], len(C["free"]), len(M["free"]))
        out.append((d, a))
    return out


def _shape_rival(run: _Run, loc: _Located, sel: _Selected) -> None:
    """Check the model's findings against the card's h(x) of another shape
    (:mod:`plyfit.diagnose.interlayer_shape`), when the model found an effect or is left with
    structured misfit. Three models, each refitted from several starts, compared by delta AICc
    (all their parameters, on the replicate-aware n_eff of the best fit, as every comparison of
    a step): F, the model with its findings (the card's h(x)); S, the data-informed model with
    the log-spread of h(x) free instead of the found effects; FS, the findings with the
    log-spread free.

    * S more than :data:`AMBIGUITY_DAIC` worse than F: the card's h(x) is no rival.
    * Otherwise, FS (started from F and from S, the better kept) better than S by more than
      :data:`AMBIGUITY_DAIC`: the effects are needed
      beyond the shape; the findings stand (the shape is reported, not a rival).
    * Otherwise the shape is a rival (``ambiguous``, :func:`_ambiguity`): listed after the
      findings, or first -- the findings then withdrawn -- when S is better than F by more
      than :data:`AMBIGUITY_DAIC` (:func:`_shape_first`). Where F is left with structured
      misfit, S must also leave no significant cell and pass the adequacy test.

    Recorded in ``sel.shape_rival`` (diagnosis.json ``interlayer_shape``)."""
    found = [n for n in sel.current["effects"] if n not in sel.data_state["effects"]] if sel.findings_model else []
    misfit_left = bool(sel.cur_map.significant) or not sel.adequacy.get("adequate", True)
    if not found and not misfit_left:
        return
    jobs = [([interlayer_shape.NAME], {})]
    if found:
        jobs.append((found + [interlayer_shape.NAME], dict(sel.current["values"])))
    fits = _refit_candidates(run, sel.data_state, jobs, sel.fixed, "interlayer shape")
    shape, both = fits[0], (fits[1] if found else None)
    if found and shape.get("converged"):
        # FS nests S (the effects at their null values): started from S too, the better kept
        from_s = _refit_candidates(run, sel.data_state, [(found + [interlayer_shape.NAME],
                                                          dict(shape["values"]))], sel.fixed, "interlayer shape")[0]
        if from_s.get("converged") and (not both.get("converged") or from_s["cost"] < both["cost"]):
            both = from_s
    record = {"effects_checked": found, "converged": bool(shape.get("converged"))}
    if shape.get("converged"):
        ok = [f for f in (sel.current, shape, both) if f is not None and f.get("converged")]
        n_eff = select.common_n_eff(ok, loc.locator)
        k = lambda f: len(f["free"])  # noqa: E731
        d = select.delta_aicc(n_eff, sel.current["cost"], shape["cost"], k(sel.current), k(shape))
        d_both = (select.delta_aicc(n_eff, shape["cost"], both["cost"], k(shape), k(both))
                  if both is not None and both.get("converged") else None)
        s = float(shape["values"][interlayer_shape.PARAMETER])
        ci = (shape.get("ci95") or {}).get(interlayer_shape.PARAMETER)
        model = [None if m is None else np.asarray(m) for m in shape["model_kPa"]]
        smap = loc.locator.map(model, **loc.yard)
        adequate = not smap.significant and adequacy.assess(loc.locator, model, smap)["adequate"]
        needed = d_both is not None and d_both < -AMBIGUITY_DAIC
        record.update(delta_aicc_against_findings=d, n_eff=n_eff, rmse_kPa=shape["rmse_kPa"],
                      rmse_kPa_findings=sel.current["rmse_kPa"], log_spread=s, log_spread_ci95=ci,
                      adequate=bool(adequate),
                      findings_with_shape={"delta_aicc_against_shape": d_both,
                                           "rmse_kPa": both["rmse_kPa"] if both is not None else None,
                                           "log_spread": (both["values"].get(interlayer_shape.PARAMETER)
                                                          if both is not None else None)},
                      effects_needed_beyond_shape=bool(needed),
                      rival=bool(d <= AMBIGUITY_DAIC and not needed and (found or adequate)),
                      criterion=(f"the h(x) shape within {AMBIGUITY_DAIC:g} of the findings' AICc or better, "
                                 f"and the findings with the shape not better than the shape alone by more "
                                 f"than {AMBIGUITY_DAIC:g}; where the model is left with structured misfit, "
                                 "the shape also leaves no significant cell and is adequate"))
    sel.shape_rival = record


def _rival_shape(sel: _Selected) -> dict | None:
    """The interlayer-shape record when it is a rival (:func:`_shape_rival`), else None."""
    return sel.shape_rival if (sel.shape_rival or {}).get("rival") else None


def _findings_candidate(shape: dict, findings: list[dict], evidence=None) -> dict:
    """The ``ambiguous`` entry of the findings the interlayer shape was checked against;
    ``evidence`` default: each finding's own."""
    model = [f for f in findings if f["effect"] in shape["effects_checked"]]
    return {"effects": [f["effect"] for f in model] or list(shape["effects_checked"]),
            "rmse_kPa": _r(shape["rmse_kPa_findings"]),
            "parameters": {k: v.get("value") for f in model for k, v in f["parameters"].items()},
            "evidence": evidence if evidence is not None else {f["effect"]: f.get("evidence", {}) for f in model}}


def _shape_first(rec: dict) -> bool:
    """The interlayer shape explains the data better than the findings by more than the
    ambiguity margin: it is listed first and the findings are withdrawn."""
    return rec["delta_aicc_against_findings"] < -AMBIGUITY_DAIC


def _shape_candidate(rec: dict) -> dict:
    """The ``ambiguous`` entry of the interlayer-shape rival (no catalogue effect)."""
    s = rec["log_spread"]
    return {"effects": [], "rmse_kPa": _r(rec["rmse_kPa"]),
            "parameters": {interlayer_shape.PARAMETER: _r(s)},
            "interpretation": (f"no effect: the specimens' h(x) {interlayer_shape.words(s)} "
                               "(h' = c g (h/g)^s at the card's viscous level)"),
            "evidence": {"delta_aicc_against_findings": _r(rec["delta_aicc_against_findings"]),
                         "log_spread_ci95": rec.get("log_spread_ci95"), "n_eff": _r(rec["n_eff"])}}


def _data_loro(run: _Run, sel: _Selected) -> dict:
    if sel.loro_data is None:
        st = sel.data_state
        sel.loro_data = select.loro_many(run.runner, [(st["effects"], st["values"], tuple(sel.fixed))])[0]
    return sel.loro_data


def _complete_held_out(run: _Run, sel: _Selected, a) -> None:
    """Held-out rates of a candidate that was not tested on them (it failed a cheaper rule)."""
    lo = select.loro_many(run.runner, [(a.fit["effects"], a.fit["values"], tuple(sel.fixed))])[0]
    a.held_out_before, a.held_out_after, a.loro = _data_loro(run, sel)["rmse_kPa"], lo["rmse_kPa"], lo


def _whole_model_assessment(run: _Run, loc: _Located, sel: _Selected, found: list):
    """The current model as one candidate against the data-informed model (its evidence as a
    whole: delta AIC with all its effect parameters, flagged cells of the first map, held-out)."""
    aM = select.assess(sel.data_state, sel.current, found, loc.locator, sel.flagged0, loc.yard)
    lo = sel.loro_current or select.loro_many(run.runner, [(sel.current["effects"], sel.current["values"],
                                                            tuple(sel.fixed))])[0]
    aM.held_out_before, aM.held_out_after, aM.loro = _data_loro(run, sel)["rmse_kPa"], lo["rmse_kPa"], lo
    return aM


def _model_finding(best, current: dict, cur_map, new_map, name: str | None = None, cells=None) -> dict:
    """The finding of an effect accepted by model comparison (``findings`` entry); for a pair,
    one finding per effect with the pair's evidence. ``cells``: the cells it had to explain
    (default the significant cells of ``cur_map``; in a continuation step the leaning ones,
    explained when their |z| falls below :data:`CONTINUE_Z`)."""
    if cells:
        explained = {(c.rate_mm_min, c.phase) for c in cells
                     if (lambda n: n is None or abs(n.z) < CONTINUE_Z)(new_map.cell(c.rate_mm_min, c.phase))}
    else:
        cells = cur_map.significant
        explained = {(c.rate_mm_min, c.phase) for c in cells} - set(new_map.keys())
    name = name or best.effect
    eff = get_effect(name)
    vals = best.fit["values"]
    return {
        "effect": name,
        "explanation": eff.explain(vals, _where(cells, explained or None, cur_map.rates_mm_min)),
        "parameters": _params_block(vals, best.fit["ci95"], eff.parameter_names),
        "rmse_kPa_before": _r(current["rmse_kPa"]), "rmse_kPa_after": _r(best.fit["rmse_kPa"]),
        "evidence": {"delta_aic_eff": _r(best.delta_aic_eff),
                     "held_out_rmse_before": _r(best.held_out_before),
                     "held_out_rmse_after": _r(best.held_out_after),
                     "flagged_cells_rms_kPa_before": _r(best.flagged_before_kPa),
                     "flagged_cells_rms_kPa_after": _r(best.flagged_after_kPa),
                     "cells_explained": [{"rate_mm_min": r, "phase": p} for r, p in sorted(explained)],
                     "source": "model comparison" if len(best.effects) == 1 else
                     "model comparison, added together with " + ", ".join(n for n in best.effects if n != name)},
        "physics": eff.physics,
    }


def _identifiability(run: _Run, loc: _Located, sel: _Selected) -> list[dict]:
    """Stage 4: every other applicable effect simulated at its plausible size on the final
    model and refitted without it; those a refit absorbs are ``not_identifiable``."""
    current = sel.current
    others = [n for n in (run.effects or NAMES) if n not in current["effects"]
              and EFFECTS[n].not_applicable(run.card, run.base.recordings) is None]
    run.tick("identifiability", 0, len(others))
    # tasks of as many effects as one stacked model call holds (their refits in lockstep,
    # select._absorb_chunk); the chunks do not depend on --workers, so neither do the results
    from ..fit.batch import MAX_STACK
    n_free = len(select._free_of(current["effects"], sel.fixed))
    size = max(1, MAX_STACK // (n_free + 1))
    chunks = [others[k:k + size] for k in range(0, len(others), size)]
    sims = [x for part in run.runner.map(select._absorb_chunk, [(current["effects"], current["values"], c,
                                                                  tuple(sel.fixed)) for c in chunks])
            for x in part]
    run.tick("identifiability", len(others), len(others))
    not_ident = [e for e in (select.absorption_entry(s, loc.locator, loc.yard, current) for s in sims) if e]
    not_ident.sort(key=lambda e: -(e.get("absorbed_fraction") or 0.0))
    run.lap("identifiability")
    return not_ident


def _data_check_findings(run: _Run, loc: _Located, sel: _Selected, state0: dict) -> list[dict]:
    """Stage 5: the findings of the checks on the recordings, merged with the model findings."""
    findings = list(sel.findings_model)
    current = sel.current
    for chk in loc.checks:
        if not chk["found"]:
            continue
        ev = dict(chk["evidence"])
        same = [f for f in findings if f["effect"] == chk["effect"]]
        if same:
            same[0]["evidence"]["data_check"] = {"parameters": chk["parameters"], **ev}
            continue
        eff = get_effect(chk["effect"])
        in_model = chk["effect"] in sel.data_in_model
        params = dict(chk["parameters"])
        if in_model:
            for pn in eff.parameter_names:
                if pn not in params:
                    c = current["ci95"].get(pn)
                    params[pn] = {"value": _r(current["values"][pn]), "ci95": [_r(c[0]), _r(c[1])] if c else None}
        findings.append({"effect": chk["effect"], "explanation": _check_text(run, chk, in_model),
                         "parameters": params,
                         "rmse_kPa_before": _r(state0["rmse_kPa"] if in_model else current["rmse_kPa"]),
                         "rmse_kPa_after": _r(sel.data_state["rmse_kPa"] if in_model else current["rmse_kPa"]),
                         "evidence": ev, "physics": eff.physics,
                         "in_model": in_model})
    return findings


def _check_text(run: _Run, chk: dict, in_model: bool) -> str:
    """The explanation of a data-check finding, in words."""
    ev = chk["evidence"]
    base = run.base
    if chk["effect"] == "actuator_ramp":
        n_const = sum(h.kind == "velocity" for h in base.histories)
        v = chk["parameters"]["ramp_time_s"]["value"]
        text = (f"In the recordings themselves: d(t) lags the straight line at the start of every "
                f"test; the actuator needs about {v:.3g} s to reach the set rate (lag "
                f"{ev['lag_at_fastest_rate_mm']:.3g} mm at the fastest rate).")
        return text + (" The model follows the measured d(t) where it deviates from a straight line and "
                       f"uses this ramp where it ran at the nominal rate ({n_const} of "
                       f"{len(base.histories)} sliding histories)." if in_model else
                       " The model already follows the measured d(t), so the fit is not affected.")
    v = chk["parameters"]["offset_kPa"]["value"]
    return (f"In the recordings themselves: before the ply moves the load cell already reads "
            f"{v:+.3g} kPa ({v / run.card.stress_per_force_kPa_N:+.3g} N) where it should read zero; "
            "a zero offset of the load cell adds to every measured stress. The model includes it "
            "at the measured value (its drift is fitted).")


def _final_fit(run: _Run, loc: _Located, sel: _Selected):
    """Stage 6: the final model refitted on fresh predictors with uncertainty, optional profiles
    and leave-one-rate-out (the fit outputs); returns (result, model, map)."""
    from ..fit import fit

    run.t_last = time.perf_counter()
    current = sel.current
    final_model = select.build_model(current["effects"], current["values"],
                                     base=select.BasePredictor(run.card, run.recordings, segments=run.segments,
                                                               grid_points=run.grid_points))
    final_free = list(run.free) + [p for n in current["effects"] for p in get_effect(n).parameter_names
                                   if p not in sel.fixed]
    tick = run.tick
    final_res = fit(final_model, free=final_free, seed=run.seed, n_starts=0, uncertainty=True,
                    profiles=run.final_profiles, leave_one_rate_out=True,
                    progress=(lambda l, d, n: tick(f"final fit: {l}", d, n)) if run.progress else None)
    run.lap("final_fit")
    final_map = loc.locator.map([None if m is None else np.asarray(m) for m in final_res.model_kPa], **loc.yard)
    return final_res, final_model, final_map


#: Which measurement tells two look-alike effects apart (ambiguous verdicts).
SEPARATING_TESTS = {
    frozenset({"load_offset", "squeeze_flow"}):
        "a dwell at rest: log the force for a minute with the plies pressed but not moving, then "
        "slide -- a load-cell drift shows in the force at rest, squeeze flow does not (it only "
        "raises the stress once sliding starts, the more the longer the dwell)",
    frozenset({"load_offset", "fibre_contact"}):
        "the same travel at a much slower and a much faster rate: a load-cell drift grows with "
        "time (far larger in the slow test), a change of fibre contact with displacement (the "
        "same at both)",
    frozenset({"contact_area_loss", "fibre_contact"}):
        "a test at a rate with a much higher stress: a shrinking contact area scales with the "
        "stress, a change of fibre contact does not",
    frozenset({"contact_area_loss", "load_offset"}):
        "a longer slow test: a drift grows with time, an area loss with displacement and stress",
    frozenset({"load_offset", "actuator_ramp"}):
        "samples logged at rest before the ply moves, with the measured position: a load-cell offset "
        "is there at rest and stays flat; an actuator start-up shows as a d(t) that lags V t and a "
        "stress that rises only once the ply moves (already in the first samples when the file "
        "starts inside the start-up)",
    frozenset({"slack", "actuator_ramp"}):
        "the displacement of the ply itself (e.g. a mark filmed at the pad edge): a slack is the "
        "same travel at every rate, an actuator ramp a lag growing with the rate",
    frozenset({"squeeze_flow", "fibre_contact"}):
        "the same travel at a slower rate: squeeze flow grows with time, fibre contact with "
        "displacement",
    frozenset({"temperature_offset", "squeeze_flow"}):
        "a thermocouple in the interface, or a second test after a longer dwell: a temperature "
        "offset is there from the start, thinning grows during the test",
}
OFFSET_VS_TAU_Y_TEST = ("samples logged at rest before the ply moves (the load cell's zero): without "
                        "them a constant load-cell offset and a tau_y other than the card's give the "
                        "same curves")


def _separating_test(names_a, names_b) -> str:
    """In words: the measurement that decides between two candidate explanations."""
    for x in names_a:
        for y in names_b:
            t = SEPARATING_TESTS.get(frozenset({x, y}))
            if t:
                return t
    sig = "; ".join(f"{n}: {get_effect(n).signature}" for n in list(names_a) + list(names_b) if n in NAMES)
    return (f"a test where their signatures differ ({sig}) -- another rate, a longer travel or "
            "samples at rest before sliding")


def _candidate(a, current) -> dict:
    """An ``ambiguous`` entry: the candidate's effects, its evidence, its RMSE."""
    return {"effects": list(a.effects), "rmse_kPa": _r(a.fit["rmse_kPa"]),
            "parameters": {p: _r(a.fit["values"][p]) for n in a.effects for p in get_effect(n).parameter_names},
            "evidence": {"delta_aic_eff": _r(a.delta_aic_eff), "held_out_rmse_before": _r(a.held_out_before),
                         "held_out_rmse_after": _r(a.held_out_after),
                         "flagged_cells_rms_kPa_before": _r(a.flagged_before_kPa),
                         "flagged_cells_rms_kPa_after": _r(a.flagged_after_kPa)}}


def _ambiguity(run: _Run, sel: _Selected, findings: list[dict]) -> tuple[list, str | None]:
    """Candidates that explain the data about equally (criterion: :func:`_rivals`), best first,
    at most three, and the measurement that would decide; plus the look-alikes the data
    cannot tell apart in principle (an offset found by the model without samples at rest:
    a tau_y other than the card's fits the same)."""
    shape = _rival_shape(sel)
    if sel.ambiguous:
        amb = sel.ambiguous[0]
        best, rivals = amb["best"], amb["rivals"]
        cands = [_candidate(best, amb["current"])] + [_candidate(r, amb["current"]) for r in rivals]
        if shape:
            cands = [_shape_candidate(shape)] + cands if _shape_first(shape) else cands[:2] + [_shape_candidate(shape)]
        return cands[:3], _separating_test(best.effects, rivals[0].effects)
    if shape and findings:
        found = _findings_candidate(shape, findings)
        cands = [_shape_candidate(shape), found] if _shape_first(shape) else [found, _shape_candidate(shape)]
        return cands, interlayer_shape.SEPARATING_TEST
    # samples before motion that measure the load-cell zero: at rest (datachecks.hold_at_rest)
    has_pre = any((datachecks.hold_at_rest(r) or {}).get("at_rest") for r in run.base.recordings)
    for f in findings:
        if f["effect"] == "load_offset" and f.get("evidence", {}).get("source", "").startswith("model") and not has_pre:
            off = f["parameters"].get("offset_kPa", {})
            ci = off.get("ci95") or [None, None]
            if ci[0] is not None and (ci[0] > 0 or ci[1] < 0):
                tau_y = run.card.material.tau_y_Pa * 1e-3
                cands = [{"effects": ["load_offset"], "rmse_kPa": f["rmse_kPa_after"],
                          "parameters": {k: v.get("value") for k, v in f["parameters"].items()},
                          "evidence": dict(f["evidence"])},
                         {"effects": [], "rmse_kPa": f["rmse_kPa_after"],
                          "interpretation": f"tau_y = {tau_y + off['value']:.3g} kPa instead of the card's "
                                            f"{tau_y:.3g} kPa (a constant offset of the interface stress)",
                          "evidence": {"note": "identical curves: the offset and a different tau_y are the "
                                               "same parameter when no samples at rest exist"}}]
                return cands, OFFSET_VS_TAU_Y_TEST
    return [], None


def _verdict(run: _Run, loc: _Located, sel: _Selected, final_res, final_map, findings: list[dict]):
    """Stage 7: the verdict. ``unexplained`` when the final model still has significant cells
    or fails the adequacy test (:mod:`plyfit.diagnose.adequacy`: structure along displacement,
    consistent small misfit); else ``ambiguous`` when rival explanations fit about equally
    (:func:`_ambiguity`); else ``explained`` with findings, ``no_mismatch`` without.
    Returns (verdict, findings, unexplained, ambiguous, separating_test, final adequacy)."""
    final_model = [None if m is None else np.asarray(m) for m in final_res.model_kPa]
    adq = adequacy.assess(loc.locator, final_model, final_map)
    ambiguous, separating = _ambiguity(run, sel, findings)
    shape = _rival_shape(sel)
    if (final_map.significant or not adq["adequate"]) and shape and shape["adequate"] and _shape_first(shape) \
            and any(f["effect"] in shape["effects_checked"] for f in findings):
        # the catalogue's findings leave structured misfit, the card's h(x) of another shape does not
        verdict = "ambiguous"
        ambiguous = [_shape_candidate(shape), _findings_candidate(
            shape, findings, {"note": "structured misfit left (unexplained without the h(x) shape)"})]
        separating = interlayer_shape.SEPARATING_TEST
        findings = [f for f in findings if f["effect"] not in shape["effects_checked"]]
    elif final_map.significant or not adq["adequate"]:
        verdict = "unexplained"
    elif ambiguous and findings:
        verdict = "ambiguous"
        if shape and _shape_first(shape):    # the best candidate is no effect: findings keep the data checks'
            findings = [f for f in findings if f["effect"] not in shape["effects_checked"]]
    elif findings:
        verdict = "explained"
    else:
        verdict = "no_mismatch"
    if verdict == "no_mismatch":
        findings = []
    if verdict != "ambiguous":
        ambiguous, separating = [], None
    unexplained = []
    if verdict == "unexplained":
        desc = adequacy.describe(adq, final_map)
        if desc:
            desc["note"] = desc.get("note") or (
                f"structured misfit, {desc['sign']} by up to {desc['largest_kPa']:.2g} kPa, from the "
                f"{desc['starts_in_phase']} phase on ({', '.join(desc['phases'])}) at "
                f"{', '.join(f'{r:g}' for r in desc['rates_mm_min'])} mm/min; no effect of the catalogue "
                "explains it")
            unexplained.append(desc)
        if shape and shape["adequate"] and _shape_first(shape) and unexplained:
            unexplained[0]["interlayer_shape"] = _shape_candidate(shape)
            unexplained[0]["note"] = (unexplained[0].get("note", "") + f"; an h(x) "
                                      f"{interlayer_shape.words(shape['log_spread'])} fits it at noise level "
                                      "(interlayer_shape): measure the specimens' h(x)")
        near = _closest_rejected(sel)
        if near and unexplained:
            unexplained[0]["closest_candidates"] = near
            top = near[0]
            if all(r.startswith("delta AICc") for r in top["rejected_because"]):
                unexplained[0]["note"] = (
                    unexplained[0].get("note", "") + f"; closest: {' + '.join(top['effects'])} (RMSE "
                    f"{top['rmse_kPa_before']:.3g} -> {top['rmse_kPa']:.3g} kPa), rejected only by delta AICc "
                    f"{top['delta_aicc']:.1f} > {select.DELTA_AIC_MAX:g} on an effective sample size of "
                    f"{top['n_eff']:.3g}: more recordings (other rates, more replicates) would decide")
        for c in sorted(final_map.significant, key=lambda c: -abs(c.z)):
            d = c.as_dict()
            d["note"] = ("structured misfit that no effect of the catalogue explains "
                         "(screened and refitted candidates failed the acceptance criteria)")
            unexplained.append(d)
    return verdict, findings, unexplained, ambiguous, separating, adq


#: How many of the rejected candidates an ``unexplained`` verdict names (closest first).
CLOSEST_SHOWN = 2


def _closest_rejected(sel: _Selected) -> list[dict]:
    """The refitted candidates that came closest without being accepted, best delta AICc first:
    those that improved the fit at all (delta AICc < 0), at most CLOSEST_SHOWN, each with its
    effects, RMSE, delta AICc, effective sample size and why it was rejected."""
    rows = [dict(a, rmse_kPa_before=step.get("rmse_kPa_before")) for step in sel.steps
            for a in step.get("assessments", [])
            if not a.get("accepted") and a.get("delta_aicc_eff") is not None and a["delta_aicc_eff"] < 0]
    rows.sort(key=lambda a: a["delta_aicc_eff"])
    rows = [a for i, a in enumerate(rows) if a["effect"] not in {b["effect"] for b in rows[:i]}]
    return [{"effects": a["effect"].split("+"), "rmse_kPa_before": a["rmse_kPa_before"],
             "rmse_kPa": a["rmse_kPa_after"],
             "delta_aicc": a["delta_aicc_eff"], "n_eff": a["n_eff_common"],
             "rejected_because": list(a["rejected_because"])} for a in rows[:CLOSEST_SHOWN]]


def _document(run: _Run, state0, loc: _Located, sel: _Selected, not_ident, findings, final_res,
              final_map, verdict, unexplained, *, card_path, command, t0) -> dict:
    """Stage 8: diagnosis.json (the contract of issue 5 section 4 and issue 9)."""
    map0, realisation, base = loc.map0, loc.realisation, run.base
    base_params = {n: _r(state0["values"][n]) for n in BASE_NAMES}
    final_params = {n: _r(final_res.values[n]) for n in final_res.names}
    doc = {
        "plyfit_version": __version__,
        "command": command,
        "card": card_path,
        "material": getattr(run.card, "name", None),
        "verdict": verdict,
        "baseline": {"rmse_kPa": _r(state0["rmse_kPa"]), "parameters": base_params,
                     "ci95": {n: ([_r(c[0]), _r(c[1])] if c else None) for n, c in state0["ci95"].items()},
                     "mismatch": map0.as_list()},
        "mismatch": map0.as_list(),
        "mismatch_rows": _rows(map0),
        "findings": findings,
        "not_identifiable": not_ident,
        "final": {"rmse_kPa": _r(final_res.rmse_kPa), "parameters": final_params,
                  "effects": list(sel.current["effects"]),
                  "ci95": {n: ([_r(c[0]), _r(c[1])] if c else None) for n, c in final_res.ci95.items()},
                  "mismatch": final_map.as_list(), "mismatch_rows": _rows(final_map)},
        "unexplained": unexplained,
        "features": {"baseline": loc.features0, "final": loc.locator.features(final_res.model_kPa)},
        "phases": [{"file": base.recordings[i].source, "rate_mm_min": base.recordings[i].rate_mm_min,
                    **{ph: [_r(a, 4), _r(b, 4)] for ph, (a, b) in loc.locator.phases[i].bounds_mm.items()}}
                   for i in loc.active],
        "data_checks": [{k: v for k, v in c.items()} for c in loc.checks],
        "selection": sel.steps,
        "yardstick": {"z_critical": _r(map0.z_critical),
                      "hx_bootstrap_correlation": {ph: v for ph, v in realisation.get("corr", {}).items()},
                      "specimen_cv": {k: _r(v) for k, v in map0.cv.items()},
                      "specimen_cv_assumed": map0.cv_assumed, "hx_bootstrap_resamples": run.n_boot,
                      "method": ("z = replicate-mean residual / sqrt(specimen scatter/n + max(specimen "
                                 "scatter, h(x) block-bootstrap realisation variance) + noise/n_eff); "
                                 "Bonferroni over cells; >= 2 % of the cell's level")},
        "settings": {"max_effects": run.max_effects, "workers": run.workers, "seed": run.seed,
                     "effects_considered": list(run.effects or NAMES), "free": list(run.free),
                     "segments": run.segments, "grid_points": run.grid_points,
                     "thresholds": {"delta_aic_eff_max": select.DELTA_AIC_MAX,
                                    "flagged_reduction_min": select.FLAGGED_REDUCTION,
                                    "effect_share_min": select.SHARE_MIN,
                                    "screen_flagged_reduction_min": select.SCREEN_FLAGGED_MIN}},
        "warnings": run.warnings,
        "seconds": _r(time.perf_counter() - t0, 4),
        "timings_s": {k: _r(v, 4) for k, v in run.timings.items()},
    }
    return _clean(doc)


def _public(adq: dict) -> dict:
    return {k: v for k, v in (adq or {}).items() if not k.startswith("_")}


def _rows(mp) -> list[dict]:
    return [{"phase": r["phase"], "sum_residual_kPa": _r(r["sum_residual_kPa"], 5), "z": _r(r["z"], 4),
             "n_rates": r["n_rates"], "significant": bool(r["significant"])} for r in mp.info.get("rows", [])]


def summary_text(doc: dict) -> str:
    """A short plain-language summary of a diagnosis (what `plyfit diagnose` prints)."""
    lines = []
    b, f = doc["baseline"], doc["final"]
    sig = [c for c in doc["mismatch"] if c["significant"]]
    lines.append(f"{doc.get('material') or 'model'}: baseline RMSE {b['rmse_kPa']:.3g} kPa; "
                 f"{len(sig)} of {len(doc['mismatch'])} rate x phase cells misfit"
                 + (f" (largest: {sig[0]['rate_mm_min']:g} mm/min {sig[0]['phase']}, "
                    f"{sig[0]['mean_residual_kPa']:+.2g} kPa, z = {sig[0]['z']:.1f})" if sig else ""))
    for k, fd in enumerate(doc["findings"], 1):
        ps = "; ".join(f"{n} = {p['value']:.3g}" + (f" [{p['ci95'][0]:.3g}, {p['ci95'][1]:.3g}]"
                                                   if p.get("ci95") and None not in p["ci95"] else "")
                       for n, p in fd["parameters"].items() if p.get("value") is not None)
        ev = fd["evidence"]
        held = ""
        if ev.get("held_out_rmse_before") is not None:
            unit = ev.get("unit", "kPa")
            held = f"; held-out {ev['held_out_rmse_before']:.3g} -> {ev['held_out_rmse_after']:.3g} {unit}"
        lines.append(f"finding {k}: {fd['effect']} ({ps}); RMSE {fd['rmse_kPa_before']:.3g} -> "
                     f"{fd['rmse_kPa_after']:.3g} kPa{held}")
        lines.append(f"  {fd['explanation']}")
    verdict = {"no_mismatch": "no mismatch beyond specimen scatter and noise",
               "explained": "explained: no structured misfit is left",
               "ambiguous": "ambiguous: rival explanations fit about equally well",
               "unexplained": "unexplained structured misfit remains"}[doc["verdict"]]
    lines.append(f"verdict: {doc['verdict']} ({verdict}); final RMSE {f['rmse_kPa']:.3g} kPa")
    for c in doc.get("ambiguous") or []:
        name = " + ".join(c["effects"]) or c.get("interpretation", "baseline")
        lines.append(f"  candidate: {name} (RMSE {c['rmse_kPa']:.3g} kPa)")
    if doc.get("separating_test"):
        lines.append(f"  would decide: {doc['separating_test']}")
    for u in doc.get("unexplained", [])[:5]:
        if "phase" in u and "z" in u:
            lines.append(f"  unexplained: {u['rate_mm_min']:g} mm/min {u['phase']}: "
                         f"{u['mean_residual_kPa']:+.3g} kPa (z = {u['z']:.1f})")
        elif u.get("note"):
            lines.append(f"  unexplained: {u['note']}")
    ni = doc["not_identifiable"]
    if ni:
        lines.append("not identifiable from these recordings (at a plausible size a refit would take "
                     "them up; fitted parameters would move by):")
    for e in ni[:6]:
        sh = ", ".join(f"{k} {v:+.0f} %" for k, v in e["parameter_shift_pct"].items() if k in e["absorbed_by"])
        size = ", ".join(f"{k}={v:g}" for k, v in e["plausible_size"].items())
        lines.append(f"  {e['effect']} ({size}): {sh}")
    if len(ni) > 6:
        lines.append(f"  ... and {len(ni) - 6} more in diagnosis.json")
    return "\n".join(lines) + "\n"

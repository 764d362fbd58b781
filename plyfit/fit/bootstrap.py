"""Interlayer bootstrap: the uncertainty that the choice of one h(x) adds to a fit.

A fit uses the card's one h(x), but every specimen of a test series has its own (the paper
uses one of ten generated distributions, Sections 3.1 and 6.2). The statistical interval
(``ci95``, :mod:`plyfit.fit.uncertainty`) holds the noise of the recordings *given* that
h(x); it does not hold how much the parameters move with another, equally likely h(x) --
on the shipped sample data, made with G = 500 Pa and a fresh h(x) per specimen, G comes out
as 611 [535, 704] Pa. :func:`interlayer_bootstrap` refits over ``N`` other realisations:

* **Realisations.** If the card's interlayer file says it was generated
  (``# generator: ... generate_interlayer`` with a ``# parameters: ...`` line, as
  ``plyfit interlayer generate`` and ``configs/*_interlayer.csv`` write), N new h(x) come
  from :func:`plyfit.physics.interlayer.generate_interlayer` with the same settings and
  the seeds ``BOOT_SEED + 1000 seed + k``, k = 0..N-1 (``seed`` of the fit). Otherwise (a
  measured h(x)) a circular block bootstrap of the file's h(x) along x: blocks of
  ``L`` consecutive points (L = twice the first lag at which the autocorrelation of h falls
  below 1/e, at least 2) drawn with replacement until the width is filled, so that
  fibre-scale structure is kept.
* **Refits.** Each realisation is compressed like the fit's h(x) and the fit's problem
  (same free parameters, weights, loss, fit grid) is refitted, starting at the fitted
  values, without profiles and leave-one-rate-out, all realisations in lockstep
  (:func:`plyfit.fit.problem.solve_many`, at most 15 rounds, relative cost decrease 1e-4).
  A refit that ends at the round limit is used (it is within a small step of its optimum;
  ``converged`` says which did); one where the model failed is reported and left out.
* **Total interval** (``ci95_total``), in the fit's variable x (log value for log-scale
  parameters), side by side: by the law of total variance, Var(x) = E[Var(x | h)] +
  Var(E[x | h]), with E[Var(x | h)] taken as the statistical variance at the card's h(x)
  and Var(E[x | h]) as s_h^2 = mean over the refits of (x_k - x_hat)^2 (about the card's
  fit, so a card h(x) that is atypical widens the interval instead of shifting it). Each
  side's half-width is sqrt(d_stat^2 + (q_h s_h)^2), d_stat the statistical half-width on
  that side (profile or Wald) and q_h the 97.5 % Student-t quantile with N_ok - 1 degrees
  of freedom (few refits, a wider interval); clipped to the parameter's bounds.

Coverage on series where every specimen has its own h(x): ``benchmarks/bench_bootstrap.py``.
"""
from __future__ import annotations

import copy
import inspect
import math
import time
from pathlib import Path

import numpy as np
from scipy import stats as _stats

from ..errors import UsageError
from ..physics.interlayer import Interlayer, generate_interlayer
from .problem import PENALTY_KPA, solve_many

BOOT_SEED = 500_000          # seeds of the generated realisations: BOOT_SEED + 1000 seed + k
MAX_ROUNDS = 15              # lockstep rounds of the refits


def generator_settings(path: str | Path) -> dict | None:
    """The ``generate_interlayer`` arguments recorded in a generated interlayer file's header
    (without ``seed``), or None for a file that does not say it was generated."""
    try:
        lines = Path(path).read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    head = [ln.lstrip("#").strip() for ln in lines if ln.lstrip().startswith("#")]
    if not any(h.startswith("generator:") and "generate_interlayer" in h for h in head):
        return None
    params = next((h[len("parameters:"):] for h in head if h.startswith("parameters:")), None)
    if params is None:
        return None
    known = set(inspect.signature(generate_interlayer).parameters) - {"seed"}
    out = {}
    for item in params.split(","):
        key, _, raw = item.strip().partition("=")
        key, raw = key.strip(), raw.strip()
        if key not in known:
            continue
        for conv in (int, float):
            try:
                out[key] = conv(raw)
                break
            except ValueError:
                continue
        else:
            out[key] = raw
    return out


def block_length(h: np.ndarray) -> int:
    """Twice the first lag at which the autocorrelation of h along x falls below 1/e (>= 2)."""
    x = np.asarray(h, float) - np.mean(h)
    denom = float(x @ x)
    if denom <= 0 or x.size < 4:
        return 2
    f = np.fft.rfft(x, 2 * x.size)
    rho = np.fft.irfft(f * np.conj(f), 2 * x.size)[:x.size] / denom
    below = np.nonzero(rho < math.exp(-1.0))[0]
    lag = int(below[0]) if below.size else x.size // 4
    return int(min(max(2 * lag, 2), max(x.size // 2, 2)))


def block_bootstrap(inter: Interlayer, rng: np.random.Generator, length: int) -> Interlayer:
    """A circular block bootstrap of h(x) in file order (blocks of ``length`` points)."""
    n = inter.n_segments
    starts = rng.integers(0, n, int(math.ceil(n / length)))
    idx = (starts[:, None] + np.arange(length)[None, :]).ravel()[:n] % n
    return Interlayer(inter.h_m[idx], inter.weight[idx])


def realisations(card, n: int, seed: int = 0, indices=None) -> tuple[list[Interlayer], dict]:
    """Realisations ``indices`` (default all, 0..n-1) of ``n`` of the card's h(x), and how the
    ``n`` were made (module docstring). Realisation k is the same whichever others are asked
    for (a generated one has its own seed; block bootstraps are drawn in order from one
    generator, so the earlier ones are drawn and dropped)."""
    if n < 2:
        raise UsageError(f"--interlayer-bootstrap needs at least 2 realisations, got {n}")
    idx = list(range(n)) if indices is None else [int(k) for k in indices]
    if any(k < 0 or k >= n for k in idx):
        raise UsageError(f"realisations {idx} are not all among 0..{n - 1}")
    path = None
    if getattr(card, "path", None) is not None and "interlayer" in card.raw:
        path = Path(card.path).parent / card.raw["interlayer"]["file"]
    settings = generator_settings(path) if path is not None else None
    if settings is not None:
        seeds = [BOOT_SEED + 1000 * int(seed) + k for k in range(n)]
        return ([generate_interlayer(**settings, seed=seeds[k]) for k in idx],
                {"method": "generator", "file": str(path), "settings": settings, "seeds": seeds})
    full = card.interlayer_full
    length = block_length(full.h_m)
    rng = np.random.default_rng(BOOT_SEED + int(seed))
    drawn = [block_bootstrap(full, rng, length) for _ in range(max(idx, default=-1) + 1)]
    return ([drawn[k] for k in idx],
            {"method": "block", "file": None if path is None else str(path), "block_points": length,
             "seed": BOOT_SEED + int(seed)})


def _with_interlayer(predictor, full: Interlayer):
    """A shallow copy of a BasePredictor (same recordings, grids, histories) on another h(x),
    compressed as the predictor's own."""
    if not hasattr(predictor, "interlayer") or not hasattr(predictor, "segments"):
        raise UsageError("the interlayer bootstrap needs the paper's model (plyfit fit), not effects")
    other = copy.copy(predictor)
    other.interlayer = full.compressed(predictor.segments, "adaptive")
    other.stats = {"evaluations": 0, "integrate_calls": 0}
    return other


def interlayer_bootstrap(result, predictor, n: int, *, seed: int = 0, progress=None) -> dict:
    """Refit ``result`` over ``n`` realisations of h(x) and set ``result.ci95_total`` and
    ``result.bootstrap`` (returned); see the module docstring for every decision.

    The same as :func:`bootstrap_refits` over all realisations followed by
    :func:`apply_bootstrap` -- which is how ``plyfit campaign`` spreads the refits of one fit
    over several jobs (chunks of realisations) with the same numbers.
    """
    if result.problem is None:
        raise UsageError("the fit result carries no problem to refit")
    part = bootstrap_refits(result.problem, result.x, n, seed=seed, progress=progress, predictor=predictor)
    return apply_bootstrap(result, result.problem, n, [part])


def bootstrap_refits(problem, x, n: int, *, seed: int = 0, indices=None, progress=None,
                     predictor=None) -> dict:
    """The refits of realisations ``indices`` (default all) of ``n`` (module docstring,
    "Refits"), started at ``x`` (the fit's optimum), on ``predictor`` (default the problem's)
    moved to each h(x).

    Each realisation has its own predictor, so its refit shares no model call with the others
    (:func:`plyfit.fit.problem.solve_many` stacks per predictor): a realisation's refit is the
    same number for number whichever other realisations run with it, and chunks of
    realisations can run as separate jobs. Inputs are not changed. Returns ``indices``,
    ``solutions`` (one :class:`~plyfit.fit.problem.Solution` each), ``realisations`` (how the
    ``n`` were made), ``seconds``, ``evaluations`` and ``integrate_calls``.
    """
    t0 = time.perf_counter()
    predictor = problem.predictor if predictor is None else predictor
    idx = list(range(n)) if indices is None else [int(k) for k in indices]
    inters, how = realisations(predictor.card, n, seed, idx)
    preds = [_with_interlayer(predictor, il) for il in inters]
    probs = [problem.on_predictor(p) for p in preds]
    tick = progress or (lambda label, done, total: None)
    label = f"interlayer bootstrap ({n} h(x))"
    k_done = len(idx)
    tick(label, 0, k_done)
    t_round = time.perf_counter()

    def step(rounds, max_rounds, done):
        left = max_rounds - rounds
        eta = (time.perf_counter() - t_round) / max(rounds, 1) * left
        tick(f"{label}, at most {eta:.0f} s left" if left and done < k_done else label,
             min(done, k_done - 1), k_done)

    # a relative cost decrease of 1e-4 is far below one unit of the profile scale (kappa s^2)
    sols = solve_many(probs, [np.asarray(x)] * len(idx), max_iter=MAX_ROUNDS, tol=1e-4, progress=step)
    tick(label, k_done, k_done)
    return {"indices": idx, "solutions": sols, "realisations": how, "seconds": time.perf_counter() - t0,
            "evaluations": sum(p.stats.get("evaluations", 0) for p in preds),
            "integrate_calls": sum(p.stats.get("integrate_calls", 0) for p in preds)}


def apply_bootstrap(result, problem, n: int, parts) -> dict:
    """Set ``result.ci95_total`` and ``result.bootstrap`` (returned) from the
    :func:`bootstrap_refits` ``parts`` (in any order) that together hold realisations 0..n-1."""
    by = {k: s for part in parts for k, s in zip(part["indices"], part["solutions"])}
    if sorted(by) != list(range(n)):
        raise UsageError(f"the bootstrap parts hold realisations {sorted(by)}, not 0..{n - 1}")
    sols = [by[k] for k in range(n)]
    penalty = 0.25 * problem.n * PENALTY_KPA ** 2
    ok = [k for k, s in enumerate(sols) if s.cost < penalty and np.all(np.isfinite(s.x))]
    X = np.array([sols[k].x for k in ok]) if ok else np.empty((0, problem.p))
    total, spread = _combine(result, problem, X)
    evaluations = sum(part["evaluations"] for part in parts)
    calls = sum(part["integrate_calls"] for part in parts)
    seconds = sum(part["seconds"] for part in parts)
    result.ci95_total = total
    result.bootstrap = {
        "n": n, "n_used": len(ok), "n_converged": sum(bool(s.success) for s in sols),
        "realisations": parts[0]["realisations"],
        "method": ("law of total variance in x (log value for log-scale parameters), each side: "
                   "sqrt(d_stat^2 + (q_h s_h)^2), s_h the RMS deviation of the refits from the fit, "
                   "q_h the Student-t 97.5 % quantile with n_used - 1 dof"),
        "s_h_x": spread,
        "refits": [{"converged": bool(s.success), "used": k in ok, "cost": float(s.cost), "message": s.message,
                    "values": {nm: float(v) for nm, v in problem.values_of(s.x).items() if nm in problem.free}}
                   for k, s in enumerate(sols)],
        "seconds": seconds, "evaluations": evaluations, "integrate_calls": calls,
    }
    result.parts["interlayer_bootstrap"] = {"seconds": seconds, "evaluations": evaluations,
                                            "integrate_calls": calls}
    if len(ok) < n:
        result.warnings.append(f"interlayer bootstrap: the model failed in {n - len(ok)} of {n} refits; "
                               "they are left out of ci95_total")
    return result.bootstrap


def _combine(result, problem, X: np.ndarray) -> tuple[dict, dict]:
    """ci95_total per parameter (None where there is no statistical interval or < 2 refits)."""
    total: dict = {}
    spread: dict = {}
    q_h = float(_stats.t.ppf(0.975, X.shape[0] - 1)) if X.shape[0] >= 2 else math.nan
    for name in result.names:
        total[name] = None
        if name not in problem.free or result.ci95.get(name) is None or not np.isfinite(q_h):
            continue
        j = problem.free.index(name)
        spec = problem.free_specs[j]
        x_hat = float(result.x[j])
        lo, hi = (spec.to_x(v) if spec.log else float(v) for v in result.ci95[name])
        s_h = float(np.sqrt(np.mean((X[:, j] - x_hat) ** 2)))
        spread[name] = s_h
        lo_t = x_hat - math.hypot(max(x_hat - lo, 0.0), q_h * s_h)
        hi_t = x_hat + math.hypot(max(hi - x_hat, 0.0), q_h * s_h)
        lo_t, hi_t = max(lo_t, problem.lower[j]), min(hi_t, problem.upper[j])
        total[name] = (spec.from_x(lo_t), spec.from_x(hi_t))
    return total, spread

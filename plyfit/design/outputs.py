"""The files of ``plyfit design`` (design.json, design.png) and its stdout table, as pure
functions of a :class:`~plyfit.design.run.DesignResult`.

design.json (contract of issue 12): ``current`` (relative 95 % half-width now, %, per free
parameter), ``candidates`` (every candidate test, best first: ``rate_mm_min``, ``travel_mm``,
``replicates``, ``predicted_rel_halfwidth_pct``, ``score``), ``recommended`` (the first),
``plan`` (smallest set of added tests reaching ``target_rel_pct``, or why not), ``method``.
Also: ``current_reported`` (fit.json's own intervals, same measure), ``best_for`` (the best
candidate per parameter), ``floor`` (the best any number of candidate tests can reach),
``parameters`` (fitted value and flags), ``noise_model``, ``limits``, ``settings``,
``warnings``.
"""
from __future__ import annotations

import datetime as _dt

import numpy as np

from .. import __version__
from ..io.jsonio import plain
from .run import LIMITS, METHOD, CandidateTest, DesignResult


def _hw(names, values) -> dict:
    return {n: float(v) for n, v in zip(names, values)}


def candidate_entry(c: CandidateTest, names) -> dict:
    return {"rate_mm_min": c.rate_mm_min, "travel_mm": c.travel_mm, "replicates": c.replicates,
            "predicted_rel_halfwidth_pct": _hw(names, c.prediction.rel_halfwidth_pct), "score": c.score}


def reported_rel_halfwidth(doc: dict, names) -> dict:
    """fit.json's own 95 % intervals as relative half-widths [%]: (upper - lower) / (2 value)."""
    out = {}
    for n in names:
        p = doc["parameters"][n]
        ci, v = p.get("ci95"), p.get("value")
        out[n] = (100.0 * (ci[1] - ci[0]) / (2.0 * abs(v))
                  if ci and ci[0] is not None and ci[1] is not None and v else None)
    return out


def best_for(result: DesignResult) -> dict:
    """Per free parameter the candidate with the smallest predicted half-width (fewest replicates
    on a tie within 0.1 %)."""
    names = result.free
    out = {}
    for j, n in enumerate(names):
        ok = [c for c in result.candidates if c.prediction.cov_x is not None]
        if not ok:
            out[n] = None
            continue
        best = min(ok, key=lambda c: (round(float(c.prediction.rel_halfwidth_pct[j]), 1), c.replicates))
        out[n] = candidate_entry(best, names)
    return out


def design_document(result: DesignResult, *, fit_dir: str | None = None, command: str | None = None,
                    date: str | None = None) -> dict:
    names = result.free
    doc = result.fit.doc
    cands = [candidate_entry(c, names) for c in result.candidates]
    return plain({
        "plyfit_version": __version__,
        "command": command,
        "date": date or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "fit": fit_dir if fit_dir is not None else str(result.fit.path),
        "fit_command": doc.get("command"),
        "material": doc.get("material"),
        "temperature_C": result.fit.card.temperature_C,
        "current": _hw(names, result.current.rel_halfwidth_pct),
        "current_reported": reported_rel_halfwidth(doc, names),
        "candidates": cands,
        "recommended": cands[0] if cands else None,
        "best_for": best_for(result),
        "plan": result.plan,
        "floor": _hw(names, result.floor.rel_halfwidth_pct),
        "target_rel_pct": result.target_rel_pct,
        "parameters": {n: {"value": doc["parameters"][n]["value"], "unit": doc["parameters"][n].get("unit"),
                           "at_bound": doc["parameters"][n].get("at_bound", False),
                           "ci95": doc["parameters"][n].get("ci95"),
                           "ci95_method": doc["parameters"][n].get("ci95_method"),
                           "ci95_open": doc["parameters"][n].get("ci95_open"),
                           "identifiable": doc["parameters"][n].get("identifiable", True),
                           "predicted_se_log": float(result.current.se_x[j])}
                       for j, n in enumerate(names)},
        "t_quantile": result.current.q,
        "n_eff": result.current.n_eff,
        "noise_model": result.noise.as_dict(),
        "method": METHOD,
        "limits": LIMITS,
        "settings": result.settings,
        "seconds": result.seconds,
        "warnings": result.warnings,
    })


def _f(v, w=8) -> str:
    if v is None or not np.isfinite(v):
        return f"{'-':>{w}}"
    return f"{v:>{w}.3g}" if abs(v) < 1000 else f"{v:>{w}.0f}"


def summary_table(ddoc: dict, out: str | None, top: int = 10) -> str:
    """The table printed on stdout."""
    names = list(ddoc["current"])
    short = [n.replace("_per_s", "").replace("_Pa", "") for n in names]
    w = max(8, max(len(s) for s in short) + 1)
    head = "".join(f"{s:>{w}}" for s in short)
    at = f" (the fit's card at {ddoc['temperature_C']:g} °C)" if ddoc.get("temperature_C") is not None else ""
    lines = [f"{ddoc.get('material') or ''}{at}: design for the fit in {ddoc['fit']} "
             f"(relative 95 % half-width of each free parameter, %)"]
    lines.append(f"  {'':<34}{head}")
    lines.append(f"  {'now, linearised (as predicted)':<34}" + "".join(_f(ddoc["current"][n], w) for n in names))
    lines.append(f"  {'now, fit.json intervals':<34}" + "".join(_f(ddoc["current_reported"][n], w) for n in names))
    lines.append(f"  {'best with unlimited tests':<34}" + "".join(_f(ddoc["floor"][n], w) for n in names))
    lines.append(f"  {'rank  rate mm/min  travel mm  reps  score':<34}")
    for k, c in enumerate(ddoc["candidates"][:top], 1):
        lab = f"{k:>4}  {c['rate_mm_min']:>9g}  {c['travel_mm']:>9g}  {c['replicates']:>4}  {_f(c['score'], 5)}"
        lines.append(f"  {lab:<34}" + "".join(_f(c["predicted_rel_halfwidth_pct"][n], w) for n in names))
    if len(ddoc["candidates"]) > top:
        lines.append(f"  ... {len(ddoc['candidates']) - top} more in design.json")
    rec = ddoc["recommended"]
    if rec:
        lines.append(f"recommended: {rec['rate_mm_min']:g} mm/min, {rec['travel_mm']:g} mm travel, "
                     f"{rec['replicates']} specimen{'s' if rec['replicates'] != 1 else ''} (best score: D-optimal for "
                     f"{', '.join(ddoc['settings'].get('score_parameters') or names)})")
    bf = ddoc.get("best_for") or {}
    worst = max(names, key=lambda n: ddoc["current"][n] if ddoc["current"][n] is not None else np.inf)
    if bf.get(worst):
        b = bf[worst]
        lines.append(f"best for {worst} (the loosest now): {b['rate_mm_min']:g} mm/min, {b['travel_mm']:g} mm, "
                     f"{b['replicates']} specimen{'s' if b['replicates'] != 1 else ''} -> "
                     f"{b['predicted_rel_halfwidth_pct'][worst]:.3g} %")
    plan = ddoc["plan"]
    tests = ", ".join(f"{t['replicates']} x {t['rate_mm_min']:g} mm/min {t['travel_mm']:g} mm" for t in plan["tests"])
    lines.append(f"plan (target {ddoc['target_rel_pct']:g} %, {plan['method']}): {plan['statement']}"
                 + (f": {tests}" if tests else ""))
    if plan["tests"]:
        lines.append(f"  {'after the plan':<34}" + "".join(_f(plan["predicted_rel_halfwidth_pct"][n], w) for n in names))
    for wmsg in ddoc.get("warnings") or []:
        lines.append(f"note: {wmsg}")
    if out is not None:
        lines.append(f"wrote {out}/: design.json design.png")
    return "\n".join(lines) + "\n"

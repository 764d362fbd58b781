"""The files of a fit (contract of ``plyfit fit``, issue 3 section 4), as pure functions of a result.

``DIR/fit.json``          everything below, machine-readable (see :func:`fit_document`);
                          each recording's ``file`` as given and its absolute ``path``;
                          a varying-rate recording has ``"varying_rate": true`` and its
                          ``rate_mm_min`` is the mean rate of its history; each parameter has
                          ``ci95_total`` (the interval that also holds the uncertainty of
                          h(x), :mod:`plyfit.fit.bootstrap`; null without a bootstrap) and
                          ``interlayer_bootstrap`` its details
``DIR/parameters.csv``    one row per parameter: value, stderr, 95 % interval, flags and, with
                          ``--interlayer-bootstrap``, the total interval (ci95_total_low/high)
``DIR/card.fitted.yaml``  the input card with the fitted values and a ``provenance:`` block
``DIR/interlayer.csv``    a copy of the card's h(x) file, which card.fitted.yaml names
``DIR/curves.csv``        long format: file, rate_mm_min, displacement_mm, measured_kPa,
                          model_kPa, residual_kPa (on the fit grid)
``DIR/fit.png``           measured replicate mean +- 1 s.d. and the model dashed (Fig. 8)
``DIR/residuals.png``     residuals against displacement, one panel per rate

``plyfit diagnose`` writes the same files for its final model with :func:`write_fit_outputs`.
"""
from __future__ import annotations

import csv
import datetime as _dt
import io
import json
from pathlib import Path
from typing import Sequence

from .. import __version__
from . import FitResult
from ..io.card import write_card
from ..io.inputs import file_sha256, is_stdin
from ..io.jsonio import plain as _clean  # one cleaner for fit.json, diagnosis.json and cards

CONTRACT_KEYS = ("plyfit_version", "card", "recordings", "parameters", "correlation", "metrics",
                 "leave_one_rate_out")


def _absolute(name) -> str | None:
    """The absolute path of a recording named as the user gave it (relative to the folder the
    command ran in), so that ``plyfit design`` finds it from any folder; None for standard input."""
    if not name or is_stdin(name):
        return None
    return str(Path(name).absolute())


def fit_document(result: FitResult, predictor, *, card_path: str | None = None,
                 command: str | None = None, date: str | None = None,
                 loading_warnings: Sequence[str] = ()) -> dict:
    """The content of fit.json (contract keys plus the extras listed in the module docstring)."""
    specs = {s.name: s for s in result.specs}
    params = {}
    for n in result.names:
        s = specs[n]
        ci = result.ci95.get(n)
        tot = (result.ci95_total or {}).get(n)
        params[n] = {"value": result.values[n], "stderr": result.stderr.get(n),
                     "ci95": list(ci) if ci is not None else None,
                     "ci95_total": list(tot) if tot is not None else None,
                     "ci95_method": result.ci95_method.get(n),
                     "ci95_open": list(result.ci95_open.get(n, (False, False))), "free": n in result.free,
                     "at_bound": result.at_bound.get(n, False),
                     "identifiable": result.identifiable.get(n, True),
                     "n_eff": result.n_eff_parameters.get(n),
                     "lower": s.lower, "upper": s.upper, "unit": s.unit, "log_scale": s.log}
    corr = result.correlation
    card = getattr(predictor, "card", None)
    warnings = list(loading_warnings) + list(result.warnings)
    doc = {
        "plyfit_version": __version__,
        "command": command,
        "date": date or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "card": card_path,
        "card_sha256": file_sha256(card_path) if card_path else None,
        "material": getattr(card, "name", None),
        "recordings": [{**{k: r.get(k) for k in ("file", "rate_mm_min", "varying_rate", "specimen", "sha256",
                                                  "n_points", "n_grid", "rmse_kPa", "n_eff", "tau")},
                        "path": _absolute(r.get("file"))}
                       for r in result.recordings],
        "parameters": params,
        "correlation": {"names": list(result.free),
                        "matrix": corr.tolist() if corr is not None else None},
        "metrics": {"rmse_kPa": result.rmse_kPa, "weighted_rmse_kPa": result.weighted_rmse_kPa,
                    "n_evaluations": result.n_evaluations, "converged": result.converged,
                    "message": result.message, "seconds": result.seconds,
                    "n_points": result.n_points, "n_eff": result.n_eff,
                    "autocorrelation_time": result.tau, "cost": result.cost},
        "uncertainty_method": result.uncertainty_method,
        "leave_one_rate_out": [{k: v for k, v in row.items()} for row in result.leave_one_rate_out],
        "paper_init": result.paper_init,
        "interlayer_bootstrap": result.bootstrap,
        "evaluations": {k: {"seconds": v["seconds"], "evaluations": v["evaluations"],
                            "integrate_calls": v["integrate_calls"]} for k, v in result.parts.items()},
        "model": {"segments": getattr(predictor, "segments", None),
                  "compression": "adaptive",
                  "slip_onset": getattr(getattr(card, "options", None), "slip_onset", None),
                  "grid": "bins uniform in displacement, measured and model averaged alike",
                  "grid_points_max": result.settings.get("grid_points_max")},
        "settings": {k: v for k, v in result.settings.items()},
        "starts": result.starts,
        "warnings": warnings,
    }
    return _clean(doc)


def parameters_csv(result: FitResult) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["name", "value", "stderr", "ci95_low", "ci95_high", "ci95_method", "ci95_open", "free",
                "at_bound", "identifiable", "lower", "upper", "unit", "ci95_total_low", "ci95_total_high"])
    specs = {s.name: s for s in result.specs}
    for n in result.names:
        ci = result.ci95.get(n)
        se = result.stderr.get(n)
        w.writerow([n, f"{result.values[n]:.8g}", "" if se is None else f"{se:.6g}",
                    "" if ci is None else f"{ci[0]:.8g}", "" if ci is None else f"{ci[1]:.8g}",
                    result.ci95_method.get(n),
                    "+".join(e for e, o in zip(("low", "high"), result.ci95_open.get(n, (False, False))) if o),
                    str(n in result.free).lower(),
                    str(result.at_bound.get(n, False)).lower(),
                    str(result.identifiable.get(n, True)).lower(),
                    f"{specs[n].lower:.8g}", f"{specs[n].upper:.8g}", specs[n].unit,
                    *(("", "") if (result.ci95_total or {}).get(n) is None else
                      (f"{result.ci95_total[n][0]:.8g}", f"{result.ci95_total[n][1]:.8g}"))])
    return buf.getvalue()


def curves_csv(result: FitResult, predictor) -> str:
    buf = io.StringIO()
    buf.write("file,rate_mm_min,displacement_mm,measured_kPa,model_kPa,residual_kPa\n")
    for i in result.active:
        rec, g = predictor.recordings[i], predictor.grids[i]
        model = result.model_kPa[i]
        res = result.residual_kPa[i]
        meas = model + res if (model is not None and res is not None) else g.measured_kPa
        name = rec.source.replace('"', "'")
        if "," in name:
            name = f'"{name}"'
        for k in range(g.n_points):
            mv = "" if model is None else f"{model[k]:.6f}"
            rv = "" if res is None else f"{res[k]:.6f}"
            buf.write(f"{name},{rec.rate_mm_min:g},{g.displacement_mm[k]:.6f},{meas[k]:.6f},{mv},{rv}\n")
    return buf.getvalue()


def provenance(result: FitResult, predictor, *, card_path=None, command=None, date=None) -> dict:
    return _clean({
        "plyfit_version": __version__,
        "created": date or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command,
        "seed": result.settings.get("seed"),
        "card": {"file": card_path, "sha256": file_sha256(card_path) if card_path else None},
        "recordings": [{"file": r["file"], "sha256": r["sha256"], "rate_mm_min": r["rate_mm_min"]}
                       for r in result.recordings],
        "free": list(result.free),
        "metrics": {"rmse_kPa": result.rmse_kPa, "converged": result.converged,
                    "n_evaluations": result.n_evaluations},
        "fit": "fit.json",
    })


def write_fit_outputs(stage: Path, result: FitResult, predictor, *, card_path: str | None = None,
                      target: Path | None = None, command: str | None = None,
                      loading_warnings: Sequence[str] = (), plots: bool = True) -> dict:
    """Write the six files into ``stage`` (an :class:`~plyfit.io.outputs.OutputDir` staging folder).

    The fitted card takes a copy of its h(x) file with it (:func:`plyfit.io.card.write_card`);
    ``target`` is the final folder, which a card without an h(x) file of its own names its
    interlayer path from.
    Returns the fit.json document.
    """
    stage = Path(stage)
    date = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    doc = fit_document(result, predictor, card_path=card_path, command=command, date=date,
                       loading_warnings=loading_warnings)
    (stage / "fit.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    (stage / "parameters.csv").write_text(parameters_csv(result), encoding="utf-8")
    (stage / "curves.csv").write_text(curves_csv(result, predictor), encoding="utf-8")
    card = getattr(predictor, "card", None)
    if card is not None:
        write_card(card.with_parameters(result.parameters()), stage, "card.fitted.yaml",
                   provenance=provenance(result, predictor, card_path=card_path, command=command, date=date),
                   relative_to=target if target is not None else stage)
    if plots:
        from .plots import plot_fit, plot_residuals
        title = getattr(card, "name", None)
        plot_fit(result, predictor, stage / "fit.png", title=title)
        plot_residuals(result, predictor, stage / "residuals.png", title=title)
    return doc

"""`plyfit fit`: joint least-squares fit of G, k_min, a, m over all recordings."""
from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import List, Optional

import typer

from ..errors import ComputationError, UsageError
from ..io.outputs import OutputDir
from .loading import (ColumnsOption, EncodingOption, HeaderRowOption, LoadOptions, RateOption,
                      SkipRowsOption, TemperatureOption, UnitsRowOption, load_card_for_command,
                      load_for_command)
from .app import Progress, app, format_option
from ..plots.style import check_format

INITS = ("card", "paper")
WEIGHTS = ("equal", "scatter")


def _command_line(card_path, recordings, out, free, seed, starts, robust, init, weights, no_profiles,
                  no_loro, segments, grid_points, loading: LoadOptions, bootstrap=0, temperature=None) -> str:
    """A canonical command line that reproduces the fit (recorded in fit.json and the card)."""
    parts = ["plyfit", "fit", str(card_path), *map(str, recordings)]
    parts += ["--out", str(out)] if out is not None else ["--json"]
    parts += ["--free", free, "--seed", str(seed), "--starts", str(starts), "--init", init]
    parts += ["--weights", weights, "--segments", str(segments), "--grid-points", str(grid_points)]
    if robust:
        parts.append("--robust")
    if no_profiles:
        parts.append("--no-profiles")
    if no_loro:
        parts.append("--no-loro")
    parts += loading.command_args()
    if temperature is not None:
        parts += ["--temperature", f"{temperature:g}"]
    if bootstrap:
        parts += ["--interlayer-bootstrap", str(bootstrap)]
    return " ".join(shlex.quote(p) for p in parts)


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def _group_name(row: dict) -> str:
    if row.get("varying_rate"):
        return f"history {Path(row['recordings'][0]).name}"
    return f"{row['rate_mm_min']:g} mm/min"


def _summary(doc: dict, out: Path, fig_format: str = "png") -> str:
    m = doc["metrics"]
    rates = sorted({r["rate_mm_min"] for r in doc["recordings"] if not r.get("varying_rate")})
    n_var = sum(bool(r.get("varying_rate")) for r in doc["recordings"])
    where = " and ".join(([f"{', '.join(f'{r:g}' for r in rates)} mm/min"] if rates else [])
                         + ([f"{n_var} varying-rate histor{'y' if n_var == 1 else 'ies'}"] if n_var else []))
    lines = [f"{doc.get('material') or doc['card']}: {len(doc['recordings'])} recordings at {where}; "
             f"{'converged' if m['converged'] else 'NOT CONVERGED'}; RMSE {m['rmse_kPa']:.3g} kPa "
             f"(n_eff {m['n_eff']:.0f} of {m['n_points']} grid points)"]
    total = any(p.get("ci95_total") for p in doc["parameters"].values())
    lines.append(f"  {'parameter':<13}{'value':>11}{'stderr':>11}   95 % interval"
                 + ("        95 % with h(x) (ci95_total)" if total else ""))
    for name, p in doc["parameters"].items():
        if not p["free"]:
            lines.append(f"  {name:<13}{_fmt(p['value']):>11}{'fixed':>11}")
            continue
        ci = p["ci95"]
        ci_s = f"[{_fmt(ci[0])}, {_fmt(ci[1])}]" if ci else "-"
        if total:
            ct = p.get("ci95_total")
            ci_s = f"{ci_s:<20} " + (f"[{_fmt(ct[0])}, {_fmt(ct[1])}]" if ct else "-")
        flags = [f for f, on in (("at bound", p["at_bound"]), ("not identifiable", not p["identifiable"]),
                                 ("interval cut at a bound", any(p.get("ci95_open") or ())))
                 if on]
        lines.append(f"  {name:<13}{_fmt(p['value']):>11}{_fmt(p['stderr']):>11}   {ci_s}"
                     + (f"  ({', '.join(flags)})" if flags else ""))
    if doc.get("paper_init"):
        pi = doc["paper_init"]
        vals = ", ".join(f"{k} {_fmt(v)}" for k, v in pi["parameters"].items())
        lines.append(f"  paper's stepwise route: {vals}; RMSE {_fmt(pi['rmse_kPa'])} kPa")
    if doc["leave_one_rate_out"]:
        held = "; ".join(f"{_group_name(r)} {_fmt(r['rmse_kPa'])} kPa "
                         f"(in joint fit {_fmt(r['rmse_kPa_in_joint_fit'])})" for r in doc["leave_one_rate_out"])
        lines.append(f"  leave-one-rate-out RMSE: {held}")
    lines.append(f"wrote {out}/: fit.json parameters.csv card.fitted.yaml interlayer.csv curves.csv fit.{fig_format} "
                 f"residuals.{fig_format} "
                 f"({m['seconds']:.1f} s, {m['n_evaluations']} model evaluations)")
    return "\n".join(lines) + "\n"


@app.command("fit")
def fit_cmd(
    card_path: Path = typer.Argument(..., metavar="CARD", help="Material card (YAML)."),
    recordings: List[str] = typer.Argument(..., metavar="RECORDING...",
                                           help="Recordings (v1 CSV or tester exports); '-' reads stdin."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (fit.json, parameters.csv, "
                                       "card.fitted.yaml, curves.csv, fit.png, residuals.png); may be "
                                       "omitted with --json (pipelines: only fit.json, on stdout)."),
    free: str = typer.Option("G,k_min,a,m", "--free", help="Parameters to fit, comma-separated: "
                             "G, k_min, a, m (or G_Pa, k_min_per_s); the others keep the card's values."),
    seed: int = typer.Option(0, "--seed", help="Seed of the Latin-hypercube multi-start."),
    starts: int = typer.Option(24, "--starts", help="Latin-hypercube start points screened "
                               "(0: only the initial values)."),
    robust: bool = typer.Option(False, "--robust", help="Robust fit against load-cell spikes: median "
                                "bins and a soft-l1 loss."),
    init: str = typer.Option("card", "--init", help="Start from the card's values ('card') or from "
                             "the paper's stepwise route ('paper', also reported in fit.json)."),
    weights: str = typer.Option("equal", "--weights", help="'equal': every rate the same total weight; "
                                "'scatter': also divided by the rate's replicate scatter."),
    no_profiles: bool = typer.Option(False, "--no-profiles", help="Skip profile-likelihood intervals "
                                     "(Wald intervals in log scale instead)."),
    no_loro: bool = typer.Option(False, "--no-loro", help="Skip the leave-one-rate-out refits."),
    segments: int = typer.Option(48, "--segments", help="Segments of the compressed h(x) used in the fit."),
    grid_points: int = typer.Option(160, "--grid-points", help="Bins per curve (uniform in displacement)."),
    columns: ColumnsOption = None,
    rate: RateOption = None,
    skip_rows: SkipRowsOption = 0,
    header_row: HeaderRowOption = None,
    units_row: UnitsRowOption = False,
    encoding: EncodingOption = None,
    temperature: TemperatureOption = None,
    interlayer_bootstrap: int = typer.Option(0, "--interlayer-bootstrap", metavar="N", help="Also refit over N "
                                             "other realisations of h(x) and report ci95_total, the interval "
                                             "that holds the uncertainty of h(x) too (about 1 s per realisation "
                                             "on the sample data)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing output folder."),
    as_json: bool = typer.Option(False, "--json", help="Print fit.json to stdout (nothing else there)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no summary (warnings still "
                               "go to stderr)."),
    fig_format: str = format_option(),
):
    """Fit G, k_min, a, m jointly to recordings at several rates, with honest uncertainty.

    Exit code 1 (results still written, "converged": false) when the fit did not converge.

        plyfit fit configs/c_peek.yaml sample_data/c_peek/*.csv --out fit_peek

        plyfit simulate configs/c_peek.yaml --rate 25 | plyfit fit configs/c_peek.yaml - --json

        plyfit fit camp/card.campaign.yaml T392/*.csv --temperature 392 --out fit_392C
    """
    from ..fit import BasePredictor, fit
    from ..fit.predictor import base_specs, resolve_names

    fig_format = check_format(fig_format)
    _check_options(init=init, weights=weights, starts=starts, segments=segments, grid_points=grid_points,
                   bootstrap=interlayer_bootstrap, out=out, as_json=as_json)
    card, card_warnings = load_card_for_command(card_path, temperature=temperature)
    free_names = resolve_names(free, base_specs(card.parameters))
    out_dir = OutputDir(out, force) if out is not None else None
    if out_dir is not None:
        out_dir.check()
    progress = Progress(quiet)
    loading = LoadOptions(columns=columns, rate_mm_min=rate, skip_rows=skip_rows, header_row=header_row,
                          units_row=units_row, encoding=encoding)
    recs, loading_warnings = load_for_command(recordings, card, loading, progress)
    warnings = card_warnings + loading_warnings + _effects_note(card, progress)
    command = _command_line(card_path, recordings, out, free, seed, starts, robust, init, weights,
                            no_profiles, no_loro, segments, grid_points, loading, interlayer_bootstrap,
                            temperature)
    predictor = BasePredictor(card, recs, segments=segments, grid_points=grid_points)
    result = fit(predictor, free=free_names, seed=seed, n_starts=starts, robust=robust, init=init,
                 weights=weights, profiles=not no_profiles, leave_one_rate_out=not no_loro,
                 progress=progress, warn=progress.note)
    if interlayer_bootstrap:
        _bootstrap(result, predictor, interlayer_bootstrap, seed, progress)
    doc = _write_outputs(out_dir, out, result, predictor, card_path=card_path, command=command,
                         warnings=warnings, fig_format=fig_format)
    if as_json:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    elif not quiet:
        sys.stdout.write(_summary(doc, out, fig_format))
    if not result.converged:
        where = f"results are in {out}" if out is not None else "fit.json is on stdout"
        raise ComputationError(f"the fit did not converge ({result.message}); {where} "
                               "with \"converged\": false")


def _check_options(*, init, weights, starts, segments, grid_points, bootstrap, out, as_json) -> None:
    """Refuse option values the fit cannot use (UsageError, exit 2) before anything is read."""
    if init not in INITS:
        raise UsageError(f"--init must be one of {', '.join(INITS)}, got {init!r}")
    if weights not in WEIGHTS:
        raise UsageError(f"--weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    if starts < 0:
        raise UsageError(f"--starts must be >= 0, got {starts}")
    if segments < 1:
        raise UsageError(f"--segments must be >= 1, got {segments}")
    if bootstrap and bootstrap < 2:
        raise UsageError(f"--interlayer-bootstrap needs N >= 2 realisations, got {bootstrap}")
    if grid_points < 10:
        raise UsageError(f"--grid-points must be >= 10, got {grid_points}")
    if out is None and not as_json:
        raise UsageError("give --out DIR for the fit outputs (or --json for fit.json on stdout only)")


def _bootstrap(result, predictor, n: int, seed: int, progress) -> None:
    """Refit over ``n`` other realisations of h(x) (ci95_total into ``result``); its warnings noted."""
    from ..fit.bootstrap import interlayer_bootstrap

    n_warn = len(result.warnings)
    interlayer_bootstrap(result, predictor, n, seed=seed, progress=progress)
    for w in result.warnings[n_warn:]:
        progress.note(w)


def _effects_note(card, progress) -> list[str]:
    """A card with effects (from plyfit diagnose) is fitted without them: say so."""
    if not card.effects:
        return []
    msg = (f"the card has effects ({', '.join(card.effects)}); plyfit fit uses the paper's "
           "model without them (plyfit diagnose fits effects)")
    progress.note(msg)
    return [msg]


def _write_outputs(out_dir, out, result, predictor, *, card_path, command, warnings, fig_format) -> dict:
    """Write the fit outputs into ``out_dir`` (staged, renamed into place); without a folder
    (--json only) just build fit.json. Returns the fit.json document."""
    from ..fit.outputs import fit_document, write_fit_outputs
    from ..fit.plots import write_fit_figures

    if out_dir is None:
        return fit_document(result, predictor, card_path=str(card_path), command=command,
                            loading_warnings=warnings)
    with out_dir as stage:
        doc = write_fit_outputs(stage, result, predictor, card_path=str(card_path), target=out,
                                command=command, loading_warnings=warnings, plots=False)
        write_fit_figures(stage, result, predictor, title=predictor.card.name, fmt=fig_format)
    return doc

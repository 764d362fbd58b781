"""`plyfit diagnose`: locate model-data mismatch, name the missing physics, add it, refit."""
from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import List, Optional

import typer

from ..errors import UsageError
from ..io.card import write_card
from ..io.outputs import OutputDir
from .loading import (ColumnsOption, EncodingOption, HeaderRowOption, LoadOptions, RateOption,
                      SkipRowsOption, TemperatureOption, UnitsRowOption, load_card_for_command,
                      load_for_command)
from .app import Progress, app, format_option
from ..plots.style import check_format, figure_path, reproducible_files


def _command_line(card_path, recordings, out, workers, max_effects, seed, effects,
                  loading: LoadOptions, temperature=None) -> str:
    parts = ["plyfit", "diagnose", str(card_path), *map(str, recordings), "--out", str(out),
             "--max-effects", str(max_effects), "--seed", str(seed)]
    if effects:
        parts += ["--effects", effects]
    parts += loading.command_args()
    if temperature is not None:
        parts += ["--temperature", f"{temperature:g}"]
    return " ".join(shlex.quote(p) for p in parts)


def _card_with_effects(card, result, effects):
    """The fitted card plus an ``effects:`` block with the fitted effect parameters."""
    import copy
    from dataclasses import replace

    from ..diagnose.effects import get_effect

    fitted = card.with_parameters(result.parameters())
    raw = copy.deepcopy(fitted.raw)
    if effects:
        raw["effects"] = {n: {p: float(result.values[p]) for p in get_effect(n).parameter_names}
                          for n in effects}
    return replace(fitted, raw=raw)


@app.command("diagnose")
def diagnose_cmd(
    card_path: Path = typer.Argument(..., metavar="CARD", help="Material card (YAML)."),
    recordings: List[str] = typer.Argument(..., metavar="RECORDING...",
                                           help="Recordings (v1 CSV or tester exports); '-' reads stdin."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (diagnosis.json, diagnosis.png and "
                             "the fit outputs of the final model)."),
    workers: int = typer.Option(1, "--workers", "-j", help="Processes for the candidate refits, "
                                "held-out refits and identifiability checks."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Run the refits on an existing "
                                            "dask.distributed scheduler, e.g. tcp://host:8786 "
                                            "(pip install 'plyfit[dask]')."),
    max_effects: int = typer.Option(2, "--max-effects", help="Effects added at most (greedy forward "
                                    "selection)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the multi-start and the h(x) bootstrap."),
    effects: Optional[str] = typer.Option(None, "--effects", help="Consider only these catalogue effects "
                                          "(comma-separated; default all)."),
    no_profiles: bool = typer.Option(False, "--no-profiles", help="Final fit without profile-likelihood "
                                     "intervals (faster)."),
    columns: ColumnsOption = None,
    rate: RateOption = None,
    skip_rows: SkipRowsOption = 0,
    header_row: HeaderRowOption = None,
    units_row: UnitsRowOption = False,
    encoding: EncodingOption = None,
    temperature: TemperatureOption = None,
    force: bool = typer.Option(False, "--force", help="Replace an existing output folder."),
    as_json: bool = typer.Option(False, "--json", help="Print diagnosis.json to stdout instead of the summary."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no summary (warnings still "
                               "go to stderr)."),
    fig_format: str = format_option(),
):
    """Locate where model and recordings disagree, name the missing physics, add it and refit.

    Fits the paper's model, maps the mismatch by rate and phase (start-up, peak, decay,
    steady, late), screens a catalogue of effects (slack, actuator_ramp, rig_compliance,
    load_offset, contact_area_loss, fibre_contact, temperature_offset, kc_ratio,
    forced_disentanglement, second_branch, partial_entanglement, squeeze_flow), adds an
    effect only on evidence (effective-sample-size AIC, held-out rates, its interval, the
    flagged cells' misfit) and says which effects a refit would silently absorb.

    \b
        plyfit diagnose configs/c_peek.yaml \\
            sample_data/c_peek_concealed/*.csv --out diag --workers 2
    """
    from ..diagnose.run import diagnose, summary_text

    fig_format = check_format(fig_format)
    from ..parallel import check_execution
    check_execution(workers, scheduler, reach=True)
    if max_effects < 0:
        raise UsageError(f"--max-effects must be >= 0, got {max_effects}")
    chosen = _chosen_effects(effects)
    card, card_warnings = load_card_for_command(card_path, temperature=temperature)
    out_dir = OutputDir(out, force)
    out_dir.check()
    progress = Progress(quiet)
    loading = LoadOptions(columns=columns, rate_mm_min=rate, skip_rows=skip_rows, header_row=header_row,
                          units_row=units_row, encoding=encoding)
    recs, loading_warnings = load_for_command(recordings, card, loading, progress)
    loading_warnings = card_warnings + loading_warnings
    command = _command_line(card_path, recordings, out, workers, max_effects, seed, effects, loading, temperature)
    diag = diagnose(card, recs, max_effects=max_effects, workers=workers, seed=seed, effects=chosen,
                    final_profiles=not no_profiles, progress=progress, card_path=str(card_path),
                    command=command, scheduler=scheduler)
    doc = diag.document
    doc["warnings"] = loading_warnings + doc["warnings"]
    for w in diag.document["warnings"]:
        if w not in loading_warnings:
            progress.note(w)
    with out_dir as stage:
        _write_outputs(stage, diag, card, card_path=card_path, out=out, command=command,
                       loading_warnings=loading_warnings, fig_format=fig_format)
    if as_json:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    elif not quiet:
        sys.stdout.write(summary_text(doc))
        f = fig_format
        sys.stdout.write(f"wrote {out}/: diagnosis.json diagnosis.{f} fit.json parameters.csv "
                         f"card.fitted.yaml interlayer.csv curves.csv fit.{f} residuals.{f} ({diag.seconds:.1f} s)\n")


def _chosen_effects(effects: str | None) -> list[str] | None:
    """The catalogue effects named by --effects (None: all); unknown names are a UsageError."""
    from ..diagnose.effects import NAMES

    if not effects:
        return None
    chosen = [e.strip() for e in effects.split(",") if e.strip()]
    unknown = [e for e in chosen if e not in NAMES]
    if unknown or not chosen:
        raise UsageError(f"--effects: unknown effect(s) {', '.join(unknown) or '(none given)'}; "
                         f"known: {', '.join(NAMES)}")
    return chosen


def _write_outputs(stage: Path, diag, card, *, card_path, out, command, loading_warnings, fig_format) -> None:
    """The fit outputs of the final model, its card with the effects, diagnosis.json and its figure."""
    from ..diagnose.plots import plot_diagnosis
    from ..fit.outputs import provenance, write_fit_outputs
    from ..fit.plots import write_fit_figures

    doc = diag.document
    write_fit_outputs(stage, diag.final_result, diag.final_model, card_path=str(card_path), target=out,
                      command=command, loading_warnings=loading_warnings, plots=False)
    write_fit_figures(stage, diag.final_result, diag.final_model, title=card.name, fmt=fig_format)
    prov = provenance(diag.final_result, diag.final_model, card_path=str(card_path), command=command)
    prov["diagnosis"] = "diagnosis.json"
    write_card(_card_with_effects(card, diag.final_result, doc["final"]["effects"]), stage,
               "card.fitted.yaml", provenance=prov, relative_to=out)
    (stage / "diagnosis.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    with reproducible_files():
        plot_diagnosis(diag, figure_path(stage / "diagnosis.png", fig_format), title=card.name)

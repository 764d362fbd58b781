"""`plyfit campaign`: a test campaign over temperature -- per-condition fits, laws, joint fit, held-out."""
from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import Optional

import typer

from ..errors import ComputationError, UsageError
from ..io.outputs import OutputDir
from .app import Progress, app


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def _summary(doc: dict, out) -> str:
    lines = [f"{doc['name']}: {len(doc['conditions'])} conditions "
             f"({', '.join(c['label'] for c in doc['conditions'])})"]
    for n, law in doc["laws"].items():
        ci = law.get("ci95")
        s = f"  {n:<12} {law['kind']:<9} {_fmt(law['value'])} at {law['reference_temperature_C']:g} C"
        s += f" [{_fmt(ci[0])}, {_fmt(ci[1])}]" if ci else ""
        if law["kind"] == "arrhenius":
            eci = law.get("activation_energy_ci95")
            s += f"; E {law['activation_energy_J_mol'] / 1e3:.1f} kJ/mol"
            s += f" [{eci[0] / 1e3:.1f}, {eci[1] / 1e3:.1f}]" if eci else ""
        lines.append(s + f"  ({law['evidence']['chosen_by']})")
    if doc["joint"]:
        lines.append(f"  joint fit RMSE {doc['joint']['rmse_kPa']:.3g} kPa"
                     + ("" if doc["joint"]["converged"] else " (NOT CONVERGED)"))
    for h in doc["held_out"]:
        lines.append(f"  held out {h['label']}: predicted RMSE {_fmt(h['rmse_kPa_predicted'])} kPa, "
                     f"fitted {_fmt(h['rmse_kPa_fitted'])} kPa")
    for row in doc["pressure"]:
        sig = [n for n, p in row["parameters"].items() if p.get("significant")]
        lines.append(f"  pressure at {row['temperature_C']:g} C: "
                     + (f"significant trend of {', '.join(sig)}" if sig else "no significant trend"))
    if out is not None:
        lines.append(f"wrote {out}/: campaign.json card.campaign.yaml interlayer.csv laws.csv conditions.csv curves.csv "
                     "laws.png joint.png held_out.png conditions/")
    return "\n".join(lines) + "\n"


@app.command("campaign")
def campaign_cmd(
    campaign_file: Path = typer.Argument(..., metavar="FILE", help="Campaign file (YAML): card, conditions, laws."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (campaign.json, card.campaign.yaml, "
                                       "laws.csv, figures, conditions/<label>/ fits); may be omitted with --json."),
    workers: int = typer.Option(1, "--workers", "-j", help="Processes for the independent jobs (conditions, "
                                "joint and held-out fits); results identical to --workers 1."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Run the jobs on an existing dask.distributed "
                                            "scheduler, e.g. tcp://host:8786 (pip install 'plyfit[dask]')."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of the multi-start (default: the file's fit.seed, 0)."),
    starts: Optional[int] = typer.Option(None, "--starts", help="Latin-hypercube starts of each condition's fit."),
    segments: Optional[int] = typer.Option(None, "--segments", help="Segments of the compressed h(x) in the fits."),
    grid_points: Optional[int] = typer.Option(None, "--grid-points", help="Bins per curve."),
    force: bool = typer.Option(False, "--force", help="Replace an existing output folder."),
    as_json: bool = typer.Option(False, "--json", help="Print campaign.json to stdout (nothing else there)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress and no summary (warnings still go to stderr)."),
):
    """Fit a test campaign over temperature: per-condition fits, laws, one joint fit.

    Per-condition fits, constant or Arrhenius laws chosen by evidence, the joint fit of all
    conditions with the law parameters as unknowns, and each temperature predicted by the
    joint fit made without it.

    Exit code 1 (results still written) when the joint fit did not converge.

        plyfit campaign sample_data/c_peek_campaign/campaign.yaml --out camp --workers 2
    """
    from ..campaign.file import load_campaign
    from ..campaign.outputs import campaign_document, write_campaign_outputs
    from ..campaign.run import run_campaign
    from ..parallel import check_execution

    check_execution(workers, scheduler, reach=True)   # before any work: a clear error, nothing half-done
    if out is None and not as_json:
        raise UsageError("give --out DIR for the campaign outputs (or --json for campaign.json on stdout only)")
    overrides = {k: v for k, v in (("seed", seed), ("starts", starts), ("segments", segments),
                                   ("grid_points", grid_points)) if v is not None}
    if overrides.get("starts", 0) < 0 or overrides.get("segments", 1) < 1 or overrides.get("grid_points", 10) < 10:
        raise UsageError("--starts must be >= 0, --segments >= 1 and --grid-points >= 10")
    campaign = load_campaign(campaign_file)
    out_dir = OutputDir(out, force) if out is not None else None
    if out_dir is not None:
        out_dir.check()
    progress = Progress(quiet)
    for w in campaign.warnings:
        progress.note(w)
    log = (lambda m: None) if quiet else (lambda m: sys.stderr.write(f"campaign: {m}\n"))
    parts = ["plyfit", "campaign", str(campaign_file)] + (["--out", str(out)] if out else ["--json"])
    for k, v in overrides.items():
        parts += [f"--{k.replace('_', '-')}", str(v)]
    if scheduler:
        parts += ["--scheduler", scheduler]
    elif workers != 1:
        parts += ["--workers", str(workers)]
    command = " ".join(shlex.quote(p) for p in parts)
    result = run_campaign(campaign, settings=overrides, workers=workers, scheduler=scheduler,
                          progress=progress, log=log)
    for w in result.warnings[len(campaign.warnings):]:
        progress.note(w)
    execution = {"workers": workers, "scheduler": scheduler, "seconds": result.seconds}
    if out_dir is not None:
        with out_dir as stage:
            doc = write_campaign_outputs(stage, result, target=out, command=command, execution=execution)
    else:   # --json only: the document, no files
        doc = campaign_document(result, command=command, execution=execution)
    if as_json:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    elif not quiet:
        sys.stdout.write(_summary(doc, out))
    if doc["joint"] is not None and not doc["joint"]["converged"]:
        raise ComputationError("the joint fit did not converge; "
                               + (f"results are in {out}" if out else "campaign.json is on stdout"))

"""`plyfit export`: the fitted friction law for forming simulations (C, Abaqus, tables, Python)."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from ..errors import UsageError
from ..export.common import FORMATS
from ..io.outputs import OutputDir
from .app import app, warn
from .loading import TemperatureOption, load_card_for_command


@app.command("export")
def export_cmd(
    card_path: Path = typer.Argument(..., metavar="CARD", help="Material card (YAML), e.g. a fit's card.fitted.yaml."),
    fmt: str = typer.Option(..., "--format", "-f", help="Target: c (C99 kernel), abaqus (VFRICTION), "
                            "table (CSV), python (self-contained numpy module)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder."),
    tolerance: float = typer.Option(1.0, "--tolerance", help="Reduced order: fewest adaptive segments within "
                                    "this %% of the full h(x) peak (5-125 mm/min and a rate jump)."),
    segments: Optional[int] = typer.Option(None, "--segments", "-N", help="Force this many segments "
                                           "(the export reports the error reached)."),
    no_figure: bool = typer.Option(False, "--no-figure", help="Skip the verification figure."),
    temperature: TemperatureOption = None,
    force: bool = typer.Option(False, "--force", help="Replace an existing output folder."),
    as_json: bool = typer.Option(False, "--json", help="Print export.json to stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No summary on stderr."),
):
    """Write the calibrated law for a forming code into DIR.

        plyfit export fit_peek/card.fitted.yaml --format abaqus --out law_abaqus

        plyfit export configs/c_peek.yaml --format c --segments 10 --out law_c

        plyfit export camp/card.campaign.yaml --temperature 392 --format table --out law_392C

    Files: c: plyfit_law.h, plyfit_law.c; abaqus: vfriction_plyfit.f; table: tau_d.csv,
    tau_steady.csv; python: plyfit_law.py; always export.json and verification.png (the law
    beside plyfit simulate on a forming-like history).
    """
    if fmt not in FORMATS:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    card, _ = load_card_for_command(card_path, temperature=temperature)
    out_dir = OutputDir(out, force)
    out_dir.check()
    from ..export.run import export
    with out_dir as stage:
        doc = export(card, fmt, stage, tolerance_pct=tolerance, segments=segments,
                     card_path=str(card_path), figure=not no_figure)
    for w in doc["warnings"]:
        warn(w)
    if as_json:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    elif not quiet:
        r = doc["reduction"]
        how = "forced" if r["forced"] else f"tolerance {r['tolerance_pct']:g} %"
        sys.stderr.write(f"{fmt}: {r['segments']} segments ({how}), max deviation {r['error_pct']:.3g} % of the "
                         f"peak from the full h(x); {doc['state_size']} state doubles per point\n")
        if "verification" in doc:
            v = doc["verification"]
            sys.stderr.write(f"forming-like history: law vs simulate (same segments) "
                             f"{v['kernel_vs_simulate_same_segments_pct']:.3g} %, vs full h(x) "
                             f"{v['kernel_vs_simulate_full_pct']:.3g} % of the peak\n")
        sys.stderr.write(f"wrote {', '.join(doc['files'])} to {out}\n")

"""`plyfit simulate`: run the model from a material card."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .. import __version__
from ..errors import UsageError
from ..physics.interlayer import Interlayer
from ..physics.model import SlidingHistory
from ..simulation import (card_effects, curve_summary, simulate_history, states_csv, synthetic_recordings,
                          with_interlayer)
from ..io.outputs import OutputDir
from .app import app, format_option
from .loading import TemperatureOption, load_card_for_command
from ..io.histories import load_history
from ..plots.style import check_format


@app.command("simulate")
def simulate_cmd(
    card_path: Path = typer.Argument(..., metavar="CARD", help="Material card (YAML)."),
    rate: List[float] = typer.Option([], "--rate", "-r", help="Constant sliding rate [mm/min]; repeat for several."),
    history: List[Path] = typer.Option([], "--history", help="Sliding history CSV: time_s and velocity_mm_s "
                                       "(piecewise-linear V) or displacement_mm (piecewise-linear d); repeatable."),
    displacement_mm: float = typer.Option(5.0, "--displacement-mm", "-d", help="Displacement of constant-rate runs [mm]."),
    points: int = typer.Option(500, "--points", "-n", help="Samples per curve in the output."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (recordings, plot, summary)."),
    states_h: Optional[str] = typer.Option(None, "--states-h", help="Comma-separated h [um]: also write states "
                                           "Z^a, Z^d, Z^s and V_s/V for these thicknesses (Figs. 6, 10a)."),
    noise_kpa: float = typer.Option(0.0, "--noise-kPa", help="Add white noise of this s.d. [kPa] (synthetic data)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the noise."),
    temperature: TemperatureOption = None,
    force: bool = typer.Option(False, "--force", help="Replace an existing output folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary JSON to stdout."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress output."),
    fig_format: str = format_option(),
):
    """Simulate pull tests at constant rates or along a sliding history.

    Without --out and with one curve, the recording (plyfit v1 CSV) goes to stdout:

        plyfit simulate configs/c_peek.yaml --rate 25 > V25.csv

        plyfit simulate configs/c_peek.yaml -r 5 -r 25 -r 125 --out sim --states-h 0.5,1.5,5

        plyfit simulate camp/card.campaign.yaml --temperature 392 --rate 25 > V25_392C.csv
    """
    fig_format = check_format(fig_format)
    card, _ = load_card_for_command(card_path, temperature=temperature)
    h_um = _check_options(points, noise_kpa, states_h, out, as_json)
    hists = [SlidingHistory.constant(r, displacement_mm) for r in rate]
    hists += [load_history(p) for p in history]
    if not hists:
        raise UsageError("give at least one --rate or --history")
    if out is None and len(hists) > 1:
        raise UsageError(f"{len(hists)} curves need --out DIR (stdout takes one recording)")
    out_dir = OutputDir(out, force) if out is not None else None
    if out_dir is not None:
        out_dir.check()

    curves = simulate_history(card, hists, points=points)   # with the card's effects, if any
    specimens = [None] * len(rate) + [Path(h).stem for h in history]   # None: a constant rate
    texts = synthetic_recordings(card, curves, specimens, noise_kPa=noise_kpa, seed=seed,
                                 generator=str(card_path))
    summary = [curve_summary(c) for c in curves]
    doc = {"plyfit_version": __version__, "card": str(card_path), "parameters": card.parameters.as_dict(),
           "effects": {e.name: vals for e, vals in card_effects(card)},
           "slip_onset": card.options.slip_onset, "segments": card.interlayer.n_segments, "curves": summary}
    if out_dir is None:
        sys.stdout.write(texts[0])
        return
    from ..plots.simulate import plot_simulation, plot_states
    with out_dir as stage:
        for s, c, specimen, text in zip(summary, curves, specimens, texts):
            s["file"] = f"sim_V{c.rate_mm_min:g}.csv" if specimen is None else f"sim_{specimen}.csv"
            (stage / s["file"]).write_text(text, encoding="utf-8")
        plot_simulation(curves, stage / "simulate", title=card.name, labels=specimens, fmt=fig_format)
        if h_um:
            # the states of uniform probe thicknesses h along the same histories (Figs. 6, 10a)
            st_curves = simulate_history(with_interlayer(card, Interlayer.uniform(h_um)), hists,
                                         points=points, record_states=True)
            for c, specimen in zip(st_curves, specimens):
                tr = c.trajectory
                plot_states(tr.time_s, tr.states, h_um, c.rate_mm_min, stage / f"states_V{c.rate_mm_min:g}",
                            fmt=fig_format, label=None if specimen is None else f"{specimen} (V(t) history)")
            (stage / "states.csv").write_text(states_csv(st_curves, h_um, points), encoding="utf-8")
            doc["states_h_um"] = h_um
        (stage / "simulation.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    if as_json:
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    elif not quiet:
        for s in summary:
            sys.stderr.write(f"{s['rate_mm_min']:8.3g} mm/min  peak {s['peak_kPa']:7.2f} kPa at "
                             f"{s['displacement_at_peak_mm']:.2f} mm, final {s['final_kPa']:7.2f} kPa\n")
        sys.stderr.write(f"wrote {len(curves)} recording(s) to {out}\n")


def _check_options(points: int, noise_kpa: float, states_h: str | None, out, as_json: bool) -> list[float]:
    """Refuse unusable option values (UsageError, exit 2); return the --states-h thicknesses [um]."""
    if points < 2:
        raise UsageError(f"--points must be >= 2, got {points}")
    if noise_kpa < 0:
        raise UsageError(f"--noise-kPa must be >= 0, got {noise_kpa}")
    if out is None and states_h:
        raise UsageError("--states-h needs --out DIR")
    if out is None and as_json:
        raise UsageError("--json needs --out DIR when the recording itself goes to stdout")
    if not states_h:
        return []
    try:
        h_um = [float(x) for x in states_h.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--states-h expects comma-separated numbers [um], got {states_h!r}") from None
    if not h_um or min(h_um) <= 0:
        raise UsageError("--states-h thicknesses must be > 0 um")
    return h_um

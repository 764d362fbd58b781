"""diagnosis.png: the rate x phase mismatch maps before and after, and overlays before/after.

Pure function of a :class:`~plyfit.diagnose.run.Diagnosis` (no fitting here).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fit.grid import replicate_band
from .locate import MIN_BINS, PHASES


def _heatmap(ax, mp, title, *, ylabel=True):
    """One rate x phase map; a cell without enough bins of that phase (fewer than
    :data:`~plyfit.diagnose.locate.MIN_BINS`, e.g. the start-up of a slow test logged on a
    coarse grid) is hatched and labelled, not left blank."""
    rates = mp.rates_mm_min
    z = np.full((len(rates), len(PHASES)), np.nan)
    mean = z.copy()
    sig = np.zeros(z.shape, bool)
    for c in mp.cells:
        i = int(np.argmin([abs(r - c.rate_mm_min) for r in rates]))
        j = PHASES.index(c.phase)
        z[i, j], mean[i, j], sig[i, j] = c.z, c.mean_residual_kPa, c.significant
    lim = max(2.0 * mp.z_critical, float(np.nanmax(np.abs(z))) if np.any(np.isfinite(z)) else 1.0)
    im = ax.imshow(np.ma.masked_invalid(z), cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto")
    for i in range(len(rates)):
        for j in range(len(PHASES)):
            if np.isfinite(z[i, j]):
                ax.text(j, i, f"{mean[i, j]:+.1f} kPa\nz={z[i, j]:+.1f}", ha="center", va="center",
                        fontsize=7, fontweight="bold" if sig[i, j] else "normal",
                        color="black")
                if sig[i, j]:
                    ax.add_patch(_rect(j, i))
            else:
                ax.add_patch(_rect(j, i, hatch=True))
                ax.text(j, i, f"too few\npoints (< {MIN_BINS})", ha="center", va="center",
                        fontsize=6, color="0.35")
    ax.set_xticks(range(len(PHASES)), PHASES, fontsize=8)
    ax.set_yticks(range(len(rates)), [f"{r:g}" for r in rates], fontsize=8)
    if ylabel:
        ax.set_ylabel("rate [mm/min]", fontsize=8)
    n_sig = int(sig.sum())
    ax.set_title(f"{title}\n{n_sig} significant cell(s) (|z| > {mp.z_critical:.2f}, boxed)", fontsize=9)
    return im


def _rect(j, i, hatch=False):
    from matplotlib.patches import Rectangle
    if hatch:
        return Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=0.0, ec="0.75", hatch="///")
    return Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=2.0, ec="black")


def plot_diagnosis(diag, path: Path, *, title: str | None = None) -> None:
    """Write diagnosis.png for ``diag`` (a :class:`~plyfit.diagnose.run.Diagnosis`)."""
    from ..plots.style import pyplot
    plt = pyplot()

    loc = diag.locator
    doc = diag.document
    groups = loc.groups
    n = len(groups)
    # Top row: the two maps side by side with one shared colour bar in a column of its own
    # (a colour bar stolen from one map made the maps unequal and squeezed the second map's
    # axis label into the first); bottom row: one overlay per rate group.
    fig = plt.figure(figsize=(max(11.0, 2.7 * n), 8.6), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.0])
    ax1, ax2, cax = top.subplots(1, 3, width_ratios=[1.0, 1.0, 0.04])
    im = _heatmap(ax1, diag.baseline_map, f"baseline (RMSE {doc['baseline']['rmse_kPa']:.3g} kPa)")
    eff = doc["final"].get("effects") or []
    _heatmap(ax2, diag.final_map, f"final{' + ' + ', '.join(eff) if eff else ''} "
                                  f"(RMSE {doc['final']['rmse_kPa']:.3g} kPa)", ylabel=False)
    cb = top.colorbar(im, cax=cax)
    cb.set_label("z (mean residual / its s.e.)", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    axes = bottom.subplots(1, n, squeeze=False)[0]
    base_model = diag.baseline["model_kPa"]
    final_model = diag.final_result.model_kPa if diag.final_result is not None else diag.final["model_kPa"]
    for k, g in enumerate(groups):
        ax = axes[k]
        grids = [loc.grids[i] for i in g]
        x, mean, sd = replicate_band(grids)
        ax.fill_between(x, mean - sd, mean + sd, color="0.8", lw=0, label="measured ±1 s.d." if len(g) > 1 else None)
        ax.plot(x, mean, color="0.3", lw=1.2, label="measured")
        _, mb, _ = replicate_band(grids, [base_model[i] for i in g])
        _, mf, _ = replicate_band(grids, [final_model[i] for i in g])
        ax.plot(x, mb, "--", color="tab:red", lw=1.2, label="baseline")
        ax.plot(x, mf, "-", color="tab:blue", lw=1.2, label="final")
        ax.set_title(f"{loc.group_rate(g):g} mm/min ({len(g)})", fontsize=9)
        ax.set_xlabel("displacement [mm]", fontsize=8)
        if k == 0:
            ax.set_ylabel("shear stress [kPa]", fontsize=8)
            ax.legend(fontsize=7, loc="lower right")
        ax.tick_params(labelsize=7)
    names = ", ".join(f["effect"] for f in doc["findings"]) or "none"
    fig.suptitle((title + ": " if title else "") + f"verdict {doc['verdict']}; findings: {names}", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)

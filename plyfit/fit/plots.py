"""Figures of a fit, pure functions of a :class:`~plyfit.fit.engine.FitResult` (Agg backend).

``plot_fit``: like Fig. 8 of Pierik et al. 2024 -- per rate the replicate mean (solid) with a
+-1 s.d. band (replicates interpolated to a common displacement grid), the model dashed.
``plot_residuals``: measured - model against displacement, one panel per rate, each
replicate its own line, with the panel's RMSE. A varying-rate recording is a group of its
own, labelled by its history ("history <specimen>"), never by its mean rate.
``write_fit_figures`` writes both in the format asked for (``--format``). Colours and styles:
:mod:`plyfit.plots.style`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots.style import (DEFAULT_DPI, DEFAULT_FORMAT, DISP_LABEL, MODEL_DASHES, REPLICATE_STYLES, degrees, pyplot,
                           rate_colours, save_figure, stress_axes)
from .grid import group_rate_mm_min, rate_groups, replicate_band

plt = pyplot()
FIGURES = ("fit", "residuals")


def write_fit_figures(folder: Path, result, predictor, *, title: str | None = None, fmt: str = DEFAULT_FORMAT,
                      dpi: int = DEFAULT_DPI) -> list[str]:
    """fit.<fmt> and residuals.<fmt> into ``folder``; returns the file names written."""
    folder = Path(folder)
    return [plot_fit(result, predictor, folder / "fit", title, fmt=fmt, dpi=dpi).name,
            plot_residuals(result, predictor, folder / "residuals", title, fmt=fmt, dpi=dpi).name]


HISTORY_COLOURS = ("#2ca02c", "#8c564b", "#17becf", "#7f7f7f")


def group_label(predictor, g) -> str:
    """"25 mm/min" for a rate group; "history <specimen or file>" for a varying-rate
    recording, whose mean rate is not a rate of the test."""
    rec = predictor.recordings[g[0]]
    if getattr(rec, "varying_rate", False):
        return f"history {rec.specimen or Path(rec.source).stem}"
    return f"{group_rate_mm_min(predictor.recordings, g):g} mm/min"


def _groups(result, predictor):
    """(label, colour, indices) per group: rates coloured slow to fast, histories apart."""
    gs = rate_groups(predictor.recordings, result.active)
    varying = [getattr(predictor.recordings[g[0]], "varying_rate", False) for g in gs]
    cols = rate_colours([group_rate_mm_min(predictor.recordings, g) for g, v in zip(gs, varying) if not v])
    out, k = [], 0
    for g, v in zip(gs, varying):
        if v:
            c = HISTORY_COLOURS[k % len(HISTORY_COLOURS)]
            k += 1
        else:
            c = cols[group_rate_mm_min(predictor.recordings, g)]
        out.append((group_label(predictor, g), c, g))
    return out


def plot_fit(result, predictor, path: Path, title: str | None = None, *, fmt: str | None = None,
             dpi: int = DEFAULT_DPI) -> Path:
    """Replicate mean ±1 s.d. and the model dashed, all rates (Fig. 8). ``fmt`` None: from the
    suffix of ``path`` (png when it has none). Returns the path written."""
    groups = _groups(result, predictor)
    fig, ax = plt.subplots(figsize=(7.0, 4.8), constrained_layout=True)
    for name, c, g in groups:
        grids = [predictor.grids[i] for i in g]
        meas = [result.model_kPa[i] + result.residual_kPa[i] if result.model_kPa[i] is not None
                else predictor.grids[i].measured_kPa for i in g]
        x, mean, sd = replicate_band(grids, meas)
        n = len(g)
        ax.plot(x, mean, "-", color=c, lw=1.6,
                label=f"{name}, measured" + (f" (mean of {n}, ±1 s.d.)" if n > 1 else ""))
        if n > 1:
            ax.fill_between(x, mean - sd, mean + sd, color=c, alpha=0.22, lw=0)
        models = [result.model_kPa[i] for i in g if result.model_kPa[i] is not None]
        if models:
            _, mm, _ = replicate_band([predictor.grids[i] for i in g if result.model_kPa[i] is not None],
                                      models)
            ax.plot(x, mm, "--", dashes=MODEL_DASHES, color=c, lw=1.3)
    ax.plot([], [], "--", dashes=MODEL_DASHES, color="0.2", lw=1.3, label="model (fitted)")
    stress_axes(ax, loc="lower right")
    status = "" if result.converged else "  [NOT CONVERGED]"
    head = (degrees(title) + "\n") if title else ""
    ax.set_title(f"{head}fit: RMSE {result.rmse_kPa:.3g} kPa over {len(result.active)} curves{status}",
                 fontsize=10)
    return save_figure(fig, path, _fmt_of(path, fmt), dpi=dpi)


def _fmt_of(path, fmt):
    return fmt or (Path(path).suffix.lstrip(".") or DEFAULT_FORMAT)


def plot_residuals(result, predictor, path: Path, title: str | None = None, *, fmt: str | None = None,
                   dpi: int = DEFAULT_DPI) -> Path:
    """Residuals against displacement, one panel per rate (``fmt`` as for :func:`plot_fit`)."""
    groups = _groups(result, predictor)
    n = len(groups)
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 1.25 + 1.35 * n), sharex=True, squeeze=False,
                             constrained_layout=True)
    lim = 0.0
    for (name, c, g), ax in zip(groups, axes[:, 0]):
        for k, i in enumerate(g):
            r = result.residual_kPa[i]
            if r is None:
                continue
            lim = max(lim, float(np.max(np.abs(r))))
            ls = REPLICATE_STYLES[k % len(REPLICATE_STYLES)]
            spec = predictor.recordings[i].specimen or Path(predictor.recordings[i].source).name
            ax.plot(predictor.grids[i].displacement_mm, r, ls, color=c, lw=1.0, label=spec)
        ax.axhline(0.0, color="0.4", lw=0.8)
        res = [result.residual_kPa[i] for i in g if result.residual_kPa[i] is not None]
        rmse = float(np.sqrt(np.mean(np.concatenate(res) ** 2))) if res else float("nan")
        ax.set_ylabel("τ meas − model\n[kPa]", fontsize=8)
        ax.text(0.01, 0.92, f"{name}, RMSE {rmse:.3g} kPa", transform=ax.transAxes,
                fontsize=8, va="top")
        ax.grid(alpha=0.3)
        ax.legend(frameon=False, fontsize=7, loc="upper right", ncol=3)
    for ax in axes[:, 0]:
        ax.set_ylim(-1.15 * lim if lim > 0 else -1, 1.15 * lim if lim > 0 else 1)
    axes[-1, 0].set_xlabel(DISP_LABEL)
    axes[-1, 0].set_xlim(left=0)
    if title:
        axes[0, 0].set_title(f"{degrees(title)}: residuals on the fit grid", fontsize=10)
    return save_figure(fig, path, _fmt_of(path, fmt), dpi=dpi)

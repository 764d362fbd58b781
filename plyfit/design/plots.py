"""design.png: predicted relative 95 % half-width of each free parameter against the candidate
rate, one line per travel (solid: the fewest replicates of the grid, dashed: the most), with
the current width (dotted) and the target (red)."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib.ticker

from ..plots.style import pyplot

plt = pyplot()


def plot_design(ddoc: dict, path: Path) -> None:
    """Write design.png for a design.json document."""
    from ..plots.style import save_figure
    fig = design_figure(ddoc)
    save_figure(fig, path, "png")
    plt.close(fig)


def design_figure(ddoc: dict):
    """The figure of design.png (a matplotlib Figure; the caller closes it)."""
    names = list(ddoc["current"])
    cands = ddoc["candidates"]
    travels = sorted({c["travel_mm"] for c in cands})
    reps = sorted({c["replicates"] for c in cands})
    ncol = 2 if len(names) > 1 else 1
    nrow = math.ceil(len(names) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), constrained_layout=True,
                             squeeze=False)
    cmap = plt.get_cmap("viridis")
    colours = {t: cmap(0.85 * k / max(len(travels) - 1, 1)) for k, t in enumerate(travels)}
    for ax, n in zip(axes.flat, names):
        for t in travels:
            for r, style in ((reps[0], "-"), (reps[-1], "--")):
                if style == "--" and r == reps[0]:
                    continue
                pts = sorted((c["rate_mm_min"], c["predicted_rel_halfwidth_pct"][n]) for c in cands
                             if c["travel_mm"] == t and c["replicates"] == r
                             and c["predicted_rel_halfwidth_pct"][n] is not None)
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, style, marker="o", ms=3, color=colours[t],
                            label=f"{t:g} mm, {r} specimen{'s' if r != 1 else ''}")
        cur = ddoc["current"][n]
        if cur is not None:
            ax.axhline(cur, color="k", ls=":", lw=1.2, label="now (linearised)")
        ax.axhline(ddoc["target_rel_pct"], color="tab:red", lw=1.0, label="target")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        rates = sorted({c["rate_mm_min"] for c in cands})
        ax.set_xticks(rates)
        ax.set_xticklabels([f"{r:g}" for r in rates], fontsize=7)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("candidate rate [mm/min]")
        ax.set_ylabel("95 % half-width [%]")
        lo, hi = ax.get_ylim()
        if hi / max(lo, 1e-300) < 5:   # less than a factor 5: label the minor ticks too
            ax.yaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
        ax.set_title(n, fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{ddoc.get('material') or ''}: predicted 95 % half-width with one candidate test added",
                 fontsize=10)
    return fig

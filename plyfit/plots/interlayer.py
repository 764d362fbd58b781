"""Figure of the sorted interlayer thickness and its compression (Fig. 12a of Pierik et al. 2024).

Pure functions of :class:`~plyfit.physics.interlayer.Interlayer` objects (matplotlib, Agg backend).
:func:`draw_interlayer` draws into a given axes (for composite figures such as the report);
:func:`plot_interlayer` writes the stand-alone figure.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..physics.interlayer import Interlayer
from .style import DEFAULT_DPI, DEFAULT_FORMAT, SEGMENT_COLOUR, degrees, pyplot, save_figure

plt = pyplot()


def sorted_curve(inter: Interlayer) -> tuple[np.ndarray, np.ndarray]:
    """The sorted h(x) as a step curve: normalised width edges (n+1) and heights h [um] (n)."""
    s = inter.sorted()
    edges = np.concatenate([[0.0], np.cumsum(s.weight)])
    edges[-1] = 1.0
    return edges, s.h_um


def _steps(edges, h):
    """x, y of a staircase through segments [edges[i], edges[i+1]] at height h[i]."""
    return np.repeat(edges, 2)[1:-1], np.repeat(h, 2)


def draw_interlayer(ax, full: Interlayer, compressed: Interlayer | None = None, *,
                    log_y: bool = False, label_full: str | None = None,
                    label_compressed: str | None = None) -> None:
    """Sorted h against normalised width (black) and the compressed segments (in colour)."""
    e, h = sorted_curve(full)
    inv_f = 1.0 / full.mean_inverse_h_per_m() * 1e6
    x, y = _steps(e, h) if full.n_segments <= 200 else (0.5 * (e[1:] + e[:-1]), h)
    ax.plot(x, y, color="k", lw=1.4,
            label=label_full or f"sorted h(x), {full.n_segments} points (1/<1/h> = {inv_f:.3g} µm)")
    if compressed is not None:
        ec, hc = sorted_curve(compressed)
        inv_c = 1.0 / compressed.mean_inverse_h_per_m() * 1e6
        xc, yc = _steps(ec, hc)
        ax.plot(xc, yc, color=SEGMENT_COLOUR, lw=1.2,
                label=label_compressed or f"{compressed.n_segments} segments (1/<1/h> = {inv_c:.3g} µm)")
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel("Normalised width [-]")
    ax.set_ylabel("Matrix interlayer thickness h [µm]")
    if log_y:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(frameon=False, fontsize=8, loc="upper left")


def plot_interlayer(full: Interlayer, compressed: Interlayer | None, path: str | Path, *,
                    title: str = "", fmt: str = DEFAULT_FORMAT, dpi: int = DEFAULT_DPI) -> Path:
    """Write the Fig. 12a-like figure: linear axes (as in the paper) and, beside it, the same
    on a logarithmic h axis, where the thin segments that carry most of the stress are visible.
    Returns the path written (``path`` with the suffix of ``fmt``)."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.5, 4.2), constrained_layout=True)
    draw_interlayer(a1, full, compressed)
    draw_interlayer(a2, full, compressed, log_y=True)
    a1.set_title("Sorted h(x) and its segments (like Fig. 12a)", fontsize=10)
    a2.set_title("Same, logarithmic h: the thin end carries the stress (τ ~ 1/h)", fontsize=10)
    if title:
        fig.suptitle(degrees(title), fontsize=10)
    return save_figure(fig, path, fmt, dpi=dpi)

"""One look for every plyfit figure: the rate palette, line styles, fonts, and saving a figure
in the format a user asks for (``--format png|svg|pdf``).

The rate palette runs along 'plasma' from dark blue (slow) to orange-red (fast) and stops at
0.62 of the map: every colour keeps a contrast of at least 3:1 on white (no pale colour that
vanishes on paper), and the rates are spaced in equal steps of grey level (0.09 ... 0.55), so
neighbouring rates stay apart in a greyscale print as well (five rates: steps of 0.115).
"""
from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Sequence


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend, imported on first use: the
    format helpers here serve every command's option checks, and importing pyplot (~0.4 s)
    only when a figure is drawn keeps ``plyfit`` quick to start -- and its worker processes,
    which import the command line's module when they are spawned."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt

RATE_CMAP = "plasma"
RATE_RANGE = (0.0, 0.62)         # darkest .. lightest part of the map used (contrast >= 3:1 on white)
REPLICATE_STYLES = ("-", "-.", ":", (0, (6, 1.5, 1, 1.5)), (0, (3, 1)))   # specimens of one rate
HISTORY_COLOURS = ("#000000", "#1b7837", "#b12a90", "#8c510a")   # sliding histories (no single rate)
STATE_COLOURS = {"Za": "#0d0887", "Zd": "#b12a90", "Zs": "#1b7837"}   # Figs. 6: active, disentangled, steady
SEGMENT_COLOUR = "#cc4778"       # a compressed h(x) drawn over the full one
MODEL_DASHES = (4, 2.5)          # the model is dashed, as in Fig. 8 of Pierik et al. 2024
FONT = {"font.size": 9, "axes.titlesize": 9.5, "axes.labelsize": 9, "legend.fontsize": 8,
        "xtick.labelsize": 8, "ytick.labelsize": 8}
TAU_LABEL = "Shear stress τ [kPa]"
DISP_LABEL = "Displacement d [mm]"
RATE_LABEL = "Sliding rate V [mm/min]"
TIME_LABEL = "Time t [s]"

FORMATS = ("png", "svg", "pdf")
DEFAULT_FORMAT = "png"
DEFAULT_DPI = 200                # PNG resolution of the commands' figures (print quality at 1:1)
# No time stamps and fixed SVG ids: the same inputs give the same figure files, byte for byte.
_METADATA = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}
_RC_FILES = {"svg.hashsalt": "plyfit", "pdf.fonttype": 42}   # 42: text stays text in the PDF


def _grey(rgba) -> float:
    """Grey level of a colour printed in greyscale (ITU-R 601 luma)."""
    return 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2]


def rate_colours(rates: Sequence[float]) -> dict[float, tuple]:
    """One colour per distinct rate, slow (dark blue) to fast (orange-red), in equal steps of
    grey level along :data:`RATE_CMAP` within :data:`RATE_RANGE` (see the module docstring)."""
    import numpy as np
    uniq = sorted(set(float(r) for r in rates))
    cmap = pyplot().get_cmap(RATE_CMAP)
    lo, hi = RATE_RANGE
    if len(uniq) == 1:
        return {uniq[0]: cmap(lo)}
    t = np.linspace(lo, hi, 257)
    grey = np.maximum.accumulate([_grey(cmap(x)) for x in t])   # monotone along the map
    targets = np.linspace(grey[0], grey[-1], len(uniq))
    return {r: cmap(float(np.interp(g, grey, t))) for r, g in zip(uniq, targets)}


def degrees(text: str) -> str:
    """'385 C' -> '385 °C' in display text (card names are often typed without the sign)."""
    return re.sub(r"(\d)\s?C\b(?![/-])", r"\1 °C", str(text))


def stress_axes(ax, **legend) -> None:
    """The axes of a tau(d) plot: labels with units, both axes from 0, a light grid and a
    frameless legend (``legend``: its keywords, e.g. loc, handles, title; font size 8)."""
    ax.set_xlabel(DISP_LABEL)
    ax.set_ylabel(TAU_LABEL)
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(frameon=False, **{"fontsize": 8, **legend})


def check_format(fmt: str) -> str:
    """``fmt`` lower-cased when it is a figure format plyfit writes, else a UsageError (exit 2)."""
    from ..errors import UsageError
    f = str(fmt).lower().lstrip(".")
    if f not in FORMATS:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    return f


def figure_path(path: str | Path, fmt: str = DEFAULT_FORMAT) -> Path:
    """``path`` with the suffix of ``fmt`` (``fit.png`` -> ``fit.svg``)."""
    return Path(path).with_suffix("." + check_format(fmt))


def save_figure(fig, path: str | Path, fmt: str = DEFAULT_FORMAT, *, dpi: int = DEFAULT_DPI,
                close: bool = True) -> Path:
    """Save ``fig`` as ``path`` with the suffix of ``fmt`` (png, svg or pdf), deterministically.

    Returns the path written. Vector formats ignore ``dpi`` except for raster parts (images).
    """
    fmt = check_format(fmt)
    out = figure_path(path, fmt)
    plt = pyplot()
    with plt.rc_context(_RC_FILES):
        fig.savefig(out, format=fmt, dpi=dpi, metadata=_METADATA[fmt])
    if close:
        plt.close(fig)
    return out


@contextlib.contextmanager
def reproducible_files():
    """For figure code that calls ``savefig`` itself: fixed SVG ids, and SVG/PDF dates taken
    from SOURCE_DATE_EPOCH (set to 0 unless the caller set it), so reruns give the same bytes."""
    old = os.environ.get("SOURCE_DATE_EPOCH")
    if old is None:
        os.environ["SOURCE_DATE_EPOCH"] = "0"
    try:
        with pyplot().rc_context(_RC_FILES):
            yield
    finally:
        if old is None:
            os.environ.pop("SOURCE_DATE_EPOCH", None)

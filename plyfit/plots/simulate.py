"""Figures of ``plyfit simulate``: pure functions of simulated curves (matplotlib, Agg backend).

``plot_simulation``: τ against displacement for every curve (like Fig. 8 of Pierik et al. 2024);
a sliding history (V(t) or d(t), ``--history``) is labelled as a history with its mean rate,
and a second panel shows the sliding rate V(t) it imposes. ``plot_states``: Z^a, Z^d, Z^s
(Fig. 6) and V_s/V (Fig. 10a) for chosen thicknesses.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .style import (DEFAULT_DPI, DEFAULT_FORMAT, FONT, HISTORY_COLOURS, MODEL_DASHES, STATE_COLOURS,
                    TIME_LABEL, degrees, pyplot, rate_colours, save_figure, stress_axes)

plt = pyplot()


def history_of(curve):
    """The sliding history of a simulated curve when it is not a constant rate, else None."""
    hist = getattr(getattr(curve, "trajectory", None), "history", None)
    if hist is None:
        return None
    if hist.kind == "velocity" and np.ptp(np.asarray(hist.velocity_mm_s, float)) == 0.0:
        return None
    return hist


def rate_of_history_mm_min(hist) -> tuple[np.ndarray, np.ndarray]:
    """(time [s], V [mm/min]) to draw a history's sliding rate: the knots of a piecewise-linear
    V(t), or the steps of the piecewise-constant V of a piecewise-linear d(t)."""
    t = np.asarray(hist.time_s, float)
    if hist.kind == "velocity":
        return t, 60.0 * np.asarray(hist.velocity_mm_s, float)
    v = 60.0 * np.diff(hist.displacement_mm) / np.diff(t)
    return np.repeat(t, 2)[1:-1], np.repeat(v, 2)


def plot_simulation(curves, path: Path, title: str = "", *, labels: Sequence[str] | None = None,
                    fmt: str = DEFAULT_FORMAT, dpi: int = DEFAULT_DPI) -> Path:
    """Shear stress against displacement for all curves; with a history, V(t) beside it.

    ``labels``: a name per curve for histories (e.g. the history file's stem). Returns the
    path written (``path`` with the suffix of ``fmt``).
    """
    hists = [history_of(c) for c in curves]
    any_hist = any(h is not None for h in hists)
    with plt.rc_context(FONT):
        if any_hist:
            fig, (ax, axv) = plt.subplots(1, 2, figsize=(10.5, 4.2), layout="constrained",
                                          gridspec_kw={"width_ratios": [1.35, 1.0]})
        else:
            fig, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
            axv = None
        const = [float(c.rate_mm_min) for c, h in zip(curves, hists) if h is None]
        cols = rate_colours(const) if const else {}
        k_hist = 0
        for i, (c, h) in enumerate(zip(curves, hists)):
            if h is None:
                colour = cols[float(c.rate_mm_min)]
                label = f"{c.rate_mm_min:g} mm/min"
            else:
                colour = HISTORY_COLOURS[k_hist % len(HISTORY_COLOURS)]
                name = labels[i] if labels is not None else f"history {k_hist + 1}"
                label = f"{name}: V(t) history, mean {c.rate_mm_min:.3g} mm/min"
                k_hist += 1
            ax.plot(c.displacement_mm, c.shear_stress_kPa, "--", dashes=MODEL_DASHES, color=colour, lw=1.5,
                    label=label)
            if h is not None:   # constant rates stay out of this panel: their long tests would hide V(t)
                tv, vv = rate_of_history_mm_min(h)
                axv.plot(tv, vv, "-", color=colour, lw=1.5, label=label.split(":")[0])
        stress_axes(ax, title="model", title_fontsize=8)
        if axv is not None:
            axv.set_xlabel(TIME_LABEL)
            axv.set_ylabel("Sliding rate V [mm/min]")
            axv.set_xlim(left=0)
            axv.set_ylim(bottom=0)
            axv.grid(alpha=0.3)
            axv.set_title("Sliding rate V(t) of the histories")
            axv.legend(frameon=False, fontsize=8)
        if title:
            (fig.suptitle if axv is not None else ax.set_title)(degrees(title), fontsize=10)
        return save_figure(fig, path, fmt, dpi=dpi)


def plot_states(time_s, states: dict, h_um, rate_mm_min: float, path: Path, *,
                fmt: str = DEFAULT_FORMAT, dpi: int = DEFAULT_DPI, label: str | None = None) -> Path:
    """Z^a, Z^d, Z^s against time for each chosen h (Fig. 6) and V_s/V (Fig. 10a).

    ``label`` names the run in the titles (default "V mm/min"; a history passes its own).
    """
    run = label or f"{rate_mm_min:g} mm/min"
    styles = ["-", "--", ":", "-."]
    with plt.rc_context(FONT):
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
        hcols = plt.get_cmap("viridis")
        for j, h in enumerate(h_um):
            ls = styles[j % len(styles)]
            a1.plot(time_s, states["Za"][:, j], ls, color=STATE_COLOURS["Za"], label=f"$Z^a$, h = {h:g} µm")
            a1.plot(time_s, states["Zd"][:, j], ls, color=STATE_COLOURS["Zd"], label=f"$Z^d$, h = {h:g} µm")
            a1.plot(time_s, states["Zs"][:, j], ls, color=STATE_COLOURS["Zs"], label=f"$Z^s$, h = {h:g} µm")
            a2.plot(time_s, states["Vs_over_V"][:, j], ls, color=hcols(0.8 * j / max(len(h_um) - 1, 1)),
                    label=f"h = {h:g} µm")
        a1.set_xlabel(TIME_LABEL)
        a1.set_ylabel("State fraction Z [-]")
        a1.set_title(f"Surface-chain states at {run}", fontsize=10)
        a1.set_ylim(-0.02, 1.02)
        a1.legend(frameon=False, fontsize=7, ncol=1)
        a2.axhline(0.5, color="0.4", lw=0.8, ls=":")
        a2.set_xlabel(TIME_LABEL)
        a2.set_ylabel("Normalised slip velocity $V_s/V$ [-]")
        a2.set_ylim(0, 0.55)
        a2.set_title(f"Slip evolution at {run} (limit 0.5)", fontsize=10)
        a2.legend(frameon=False, fontsize=8)
        for a in (a1, a2):
            a.grid(alpha=0.3)
        return save_figure(fig, path, fmt, dpi=dpi)

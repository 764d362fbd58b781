"""Figures of ``plyfit report``: pure functions of the analysed results, returning matplotlib figures.

Every function takes plain arrays/dicts (built by :mod:`plyfit.report.document`) and returns a
:class:`matplotlib.figure.Figure`; the caller embeds it in the HTML as a PNG data URI
(:func:`to_png`) and, with ``--pdf``, adds the very same figure as a page of the PDF. No
function reads or writes files. Conventions: shear stress tau in kPa, displacement in mm,
time in s, sliding rate in mm/min, thickness h in µm; measured curves solid, model dashed
(as in Fig. 8 of Pierik et al. 2024); one colour per sliding rate from the palette every
plyfit figure shares (:mod:`plyfit.plots.style`: dark enough on white, apart in greyscale).
"""
from __future__ import annotations

import io
import math
from typing import Sequence

import matplotlib.patches
import numpy as np
from matplotlib.figure import Figure

from ..plots.style import (DISP_LABEL, FONT, HISTORY_COLOURS, MODEL_DASHES, RATE_LABEL, REPLICATE_STYLES, STATE_COLOURS,
                           TAU_LABEL, pyplot, rate_colours, stress_axes)

plt = pyplot()

PNG_DPI = 130      # figures embedded in the HTML (the PDF draws them as vector graphics)


def to_png(fig: Figure, dpi: int = PNG_DPI) -> bytes:
    """PNG bytes of ``fig`` (deterministic: no time stamp in the metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def _rate_label(rate: float) -> str:
    return f"{rate:g} mm/min"


# --------------------------------------------------------------------------- measured vs model

def fig_measured_vs_model(groups: list[dict], title: str = "", measured_label: str = "measured") -> Figure:
    """Fig. 8 of the paper: replicate mean (solid) with a ±1 s.d. band, model dashed, all rates.

    ``groups``: one dict per rate with ``rate_mm_min``, ``n``, ``d_mm`` (common grid),
    ``mean_kPa``, ``sd_kPa`` (None for a single test) and ``model_kPa`` (None when unknown).
    """
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(8.4, 4.6), layout="constrained")
        ax = fig.add_subplot()
        cols = rate_colours([g["rate_mm_min"] for g in groups if not g.get("history")] or [0.0])
        handles = []
        any_model = any_band = False
        k_hist = 0
        for g in groups:
            n = g["n"]
            count = "" if measured_label == "simulated" else (f" ({n} tests)" if n > 1 else " (1 test)")
            if g.get("history"):   # a V(t)/d(t) history: its name and mean rate, not a rate of its own
                c = HISTORY_COLOURS[k_hist % len(HISTORY_COLOURS)]
                k_hist += 1
                label = f"{g.get('label') or 'history'}: V(t) history, mean {g['rate_mm_min']:.3g} mm/min"
            else:
                c = cols[float(g["rate_mm_min"])]
                label = f"{_rate_label(g['rate_mm_min'])}{count}"
            h, = ax.plot(g["d_mm"], g["mean_kPa"], "-", color=c, lw=1.6, label=label)
            handles.append(h)
            if g.get("sd_kPa") is not None and n > 1:
                any_band = True
                ax.fill_between(g["d_mm"], g["mean_kPa"] - g["sd_kPa"], g["mean_kPa"] + g["sd_kPa"],
                                color=c, alpha=0.22, lw=0)
            if g.get("model_kPa") is not None:
                any_model = True
                ax.plot(g["d_mm"], g["model_kPa"], "--", color=c, lw=1.4, dashes=MODEL_DASHES)
        # line styles explained once, rates by colour: a short legend outside the data
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch
        if any_model or any_band:
            handles.append(Line2D([], [], color="0.2", lw=1.6, label=f"{measured_label}" +
                                  (" (replicate mean)" if any_band else "")))
        if any_band:
            handles.append(Patch(color="0.2", alpha=0.22, lw=0, label="±1 s.d. of the replicates"))
        if any_model:
            handles.append(Line2D([], [], color="0.2", lw=1.4, ls="--", dashes=(4, 2.5), label="model"))
        stress_axes(ax, handles=handles, loc="upper right")
        if title:
            ax.set_title(title)
    return fig


def fig_per_rate(groups: list[dict], measured_label: str = "measured") -> Figure:
    """One small plot per rate (replicates solid, model dashed) with the residual underneath.

    ``groups`` as in :func:`fig_measured_vs_model`, plus ``replicates``: a list of dicts with
    ``label``, ``d_mm``, ``measured_kPa``, ``model_kPa`` (the model may be None), and ``rmse_kPa``.
    """
    n = len(groups)
    ncols = min(3, n)
    nrows = int(math.ceil(n / ncols))
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(3.5 * ncols + 0.4, 3.5 * nrows), layout="constrained")
        gs = fig.add_gridspec(2 * nrows, ncols, height_ratios=[3, 1.15] * nrows)
        cols = rate_colours([g["rate_mm_min"] for g in groups])
        for i, g in enumerate(groups):
            r, cidx = divmod(i, ncols)
            ax = fig.add_subplot(gs[2 * r, cidx])
            axr = fig.add_subplot(gs[2 * r + 1, cidx], sharex=ax)
            c = cols[float(g["rate_mm_min"])]
            reps = g["replicates"]
            any_model = False
            for k, rep in enumerate(reps):
                ls = REPLICATE_STYLES[k % len(REPLICATE_STYLES)]
                ax.plot(rep["d_mm"], rep["measured_kPa"], linestyle=ls, color=c, lw=1.0,
                        label=rep["label"] if len(reps) <= 4 else None)
                if rep.get("model_kPa") is not None:
                    any_model = True
                    axr.plot(rep["d_mm"], rep["measured_kPa"] - rep["model_kPa"], linestyle=ls, color=c, lw=0.8)
            if g.get("model_kPa") is not None:
                ax.plot(g["d_mm"], g["model_kPa"], "--", color="k", lw=1.3, dashes=(4, 2.5), label="model")
            axr.axhline(0.0, color="0.3", lw=0.8)
            rm = g.get("rmse_kPa")
            ttl = f"{_rate_label(g['rate_mm_min'])}: {len(reps)} {measured_label} curve" + ("s" if len(reps) != 1 else "")
            if rm is not None and np.isfinite(rm):
                ttl += f"\nRMSE {rm:.3g} kPa"
            ax.set_title(ttl, fontsize=8.5)
            ax.set_ylabel(TAU_LABEL)
            ax.set_ylim(bottom=0)
            ax.set_xlim(left=0)
            ax.grid(alpha=0.3)
            ax.tick_params(labelbottom=False)
            ax.legend(frameon=False, fontsize=7, loc="lower right")
            axr.set_xlabel(DISP_LABEL)
            axr.set_ylabel("meas. − model\n[kPa]", fontsize=8)
            axr.grid(alpha=0.3)
            if not any_model:
                axr.text(0.5, 0.5, "no model values", transform=axr.transAxes, ha="center", va="center",
                         fontsize=8, color="0.4")
            else:
                lim = max(np.nanmax(np.abs(axr.get_ylim())), 1e-3)
                axr.set_ylim(-lim, lim)
    return fig


# --------------------------------------------------------------------------- rate dependence

def fig_rate_dependence(rows: list[dict], dense: dict | None, measured_label: str = "measured") -> Figure:
    """τ_p, displacement at peak and τ_∞ against sliding rate: measured specimens, their mean ±1 s.d., model.

    ``rows``: one dict per rate with ``rate_mm_min``, ``specimens`` (list of dicts with
    ``tau_p_kPa``, ``d_peak_mm`` (nan without a peak), ``tau_inf_kPa``), the means/s.d.
    (``tau_p_kPa``, ``tau_p_sd_kPa``, ...) and the model values at that rate
    (``model_tau_p_kPa``, ...; nan when unknown). ``dense``: model on a fine rate grid
    (``rate_mm_min``, ``tau_p_kPa``, ``d_peak_mm``, ``tau_inf_kPa`` arrays) or None.
    """
    quantities = [("tau_p_kPa", "Peak shear stress τ_p [kPa]", "τ_p"),
                  ("d_peak_mm", "Displacement at peak d_p [mm]", "d_p"),
                  ("tau_inf_kPa", "Long-time shear stress τ_∞ [kPa]", "τ_∞")]
    rates = [r["rate_mm_min"] for r in rows]
    simulated = measured_label == "simulated"
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(10.5, 3.6), layout="constrained")
        axes = fig.subplots(1, 3)
        for ax, (key, ylabel, short) in zip(axes, quantities):
            if simulated:   # one curve per rate: the values themselves, joined
                m = np.array([r[key] for r in rows], float)
                ax.plot(rates, m, "o-", color="C0", ms=5, lw=1.2, label="simulated")
                _rate_axis(ax, rates, ylabel)
                continue
            first = True
            for r in rows:
                ys = [s[key] for s in r["specimens"] if np.isfinite(s[key])]
                if ys:
                    ax.plot([r["rate_mm_min"]] * len(ys), ys, "o", mfc="none", mec="0.45", ms=4.5,
                            label=f"{measured_label}, each specimen" if first else None)
                    first = False
            m = np.array([r[key] for r in rows], float)
            sd = np.array([r.get(key.replace("_kPa", "_sd_kPa").replace("_mm", "_sd_mm"), np.nan)
                           for r in rows], float)
            ok = np.isfinite(m)
            if ok.any():
                ax.errorbar(np.array(rates)[ok], m[ok], yerr=np.where(np.isfinite(sd[ok]), sd[ok], 0.0),
                            fmt="s", color="C0", ms=5, capsize=3, lw=1.2,
                            label=f"{measured_label}, mean ±1 s.d.")
            if dense is not None and np.any(np.isfinite(dense[key])):
                ax.plot(dense["rate_mm_min"], dense[key], "--", color="k", lw=1.3, dashes=(4, 2.5),
                        label="model (fitted card)")
            mod = np.array([r.get(f"model_{key}", np.nan) for r in rows], float)
            if np.any(np.isfinite(mod)):
                okm = np.isfinite(mod)
                ax.plot(np.array(rates)[okm], mod[okm], "x", color="k", ms=6, mew=1.5,
                        ls="none" if dense is not None else "--",
                        label="model at the tested rates")
            _rate_axis(ax, rates, ylabel)
        axes[1].set_title("no marker for a curve without a distinct peak (plateau)", fontsize=7.5,
                          color="0.35")
        handles, labels = [], []
        for ax in axes:
            for h, l in zip(*ax.get_legend_handles_labels()):
                if l not in labels:
                    handles.append(h)
                    labels.append(l)
        axes[0].legend(handles, labels, frameon=False, fontsize=7.5, loc="lower right")
    return fig


def _rate_axis(ax, rates, ylabel):
    ax.set_xscale("log")
    ax.set_xticks(rates)
    ax.set_xticklabels([f"{r:g}" for r in rates])
    ax.minorticks_off()
    ax.set_xlabel(RATE_LABEL)
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)


# --------------------------------------------------------------------------- parameters

def fig_correlation(names: list[str], matrix: np.ndarray, display: dict | None = None) -> Figure:
    """The parameter correlation matrix as an annotated heat map (−1 blue, +1 red)."""
    display = display or {}
    m = np.asarray(matrix, float)
    k = len(names)
    size = 1.0 + 0.75 * k
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(size + 1.1, size), layout="constrained")
        ax = fig.add_subplot()
        im = ax.imshow(m, vmin=-1, vmax=1, cmap="RdBu_r")
        labels = [display.get(n, n) for n in names]
        ax.set_xticks(range(k))
        ax.set_xticklabels(labels, rotation=0)
        ax.set_yticks(range(k))
        ax.set_yticklabels(labels)
        for i in range(k):
            for j in range(k):
                v = m[i, j]
                txt = "–" if not np.isfinite(v) else f"{v:+.2f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                        color="white" if np.isfinite(v) and abs(v) > 0.6 else "black")
        cb = fig.colorbar(im, ax=ax, shrink=0.85)
        cb.set_label("correlation [-]")
        ax.set_title("Parameter correlation")
    return fig


# --------------------------------------------------------------------------- model inside

def fig_states(time_s, za, zd, zs, h_um: float, rate_mm_min: float) -> Figure:
    """Fig. 6: average state of the surface chains Z^a, Z^d, Z^s against time for one h."""
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(6.4, 3.9), layout="constrained")
        ax = fig.add_subplot()
        ax.plot(time_s, za, "-", color=STATE_COLOURS["Za"], lw=1.6, label="$Z^a$ active (entangled)")
        ax.plot(time_s, zd, "--", color=STATE_COLOURS["Zd"], lw=1.6, label="$Z^d$ disentangled")
        ax.plot(time_s, zs, "-.", color=STATE_COLOURS["Zs"], lw=1.6, label="$Z^s$ steady (slipping)")
        ax.set_xlabel("Time t [s]")
        ax.set_ylabel("Fraction of surface chains Z [-]")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        ax.legend(frameon=False, loc="center right")
        if not np.nanmax(zs) > 1e-6:
            ax.text(0.03, 0.7, "τ₁₂ stays below τ_c2 in this layer: the kinetics never\n"
                    "start (slip onset at τ_c2), so all chains stay active", transform=ax.transAxes,
                    ha="left", va="center", fontsize=8.5, color="0.25")
        ax.set_title(f"States at V = {rate_mm_min:g} mm/min, h = {h_um:.3g} µm (like Fig. 6)")
    return fig


def fig_slip(time_s, vs_over_v: np.ndarray, h_um: Sequence[float], rate_mm_min: float,
             labels: Sequence[str] | None = None) -> Figure:
    """Fig. 10a: normalised slip velocity V_s/V against time for several h (limit 0.5)."""
    vs = np.asarray(vs_over_v, float)
    cmap = plt.get_cmap("viridis")
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(6.4, 3.9), layout="constrained")
        ax = fig.add_subplot()
        k = len(h_um)
        for j, h in enumerate(h_um):
            lab = f"h = {h:.3g} µm" + (f" ({labels[j]})" if labels else "")
            if not np.nanmax(vs[:, j]) > 1e-6:
                lab += ": no slip (τ₁₂ < τ_c2)"
            ax.plot(time_s, vs[:, j], "-", color=cmap(0.85 * j / max(k - 1, 1)), lw=1.5, label=lab)
        ax.axhline(0.5, color="0.4", lw=0.9, ls=":", label="limit 0.5")
        ax.set_xlabel("Time t [s]")
        ax.set_ylabel("Normalised slip velocity $V_s/V$ [-]")
        ax.set_ylim(0, 0.55)
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
        ax.legend(frameon=False, fontsize=7.5, loc="lower right")
        ax.set_title(f"Slip evolution at V = {rate_mm_min:g} mm/min (like Fig. 10a)")
    return fig


def fig_interlayer(full, compressed=None) -> Figure:
    """Fig. 12a: sorted h(x) against normalised width with the segments used; log axis beside it.

    Drawn by :func:`plyfit.plots.interlayer.draw_interlayer`, so the report and
    ``plyfit interlayer`` draw the same picture.
    """
    from ..plots.interlayer import draw_interlayer
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(10.5, 3.9), layout="constrained")
        a1, a2 = fig.subplots(1, 2)
        draw_interlayer(a1, full, compressed)
        draw_interlayer(a2, full, compressed, log_y=True)
        a1.set_title("Sorted interlayer thickness and segments used (like Fig. 12a)")
        a2.set_title("Same, logarithmic h: thin segments carry most stress (τ ~ 1/h)")
    return fig


# --------------------------------------------------------------------------- leave-one-rate-out

def fig_loro(rows: list[dict], overlays: list[dict] | None = None) -> Figure:
    """Leave-one-rate-out: RMSE of each rate when it is fitted and when it is predicted.

    ``rows``: ``rate_mm_min``, ``rmse_in_fit_kPa`` (nan if unknown), ``rmse_left_out_kPa``.
    ``overlays`` (optional): per left-out rate ``rate_mm_min``, ``d_mm``, ``mean_kPa``,
    ``model_kPa`` (joint fit), ``predicted_kPa`` (refit without that rate).
    """
    n_ov = len(overlays or [])
    with plt.rc_context(FONT):
        width = 10.5 if n_ov else 5.6
        fig = plt.figure(figsize=(width, 3.6 if n_ov <= 3 else 6.6), layout="constrained")
        if n_ov:
            ncols = 1 + min(n_ov, 3)
            nrows = 1 if n_ov <= 3 else 2
            gs = fig.add_gridspec(nrows, ncols, width_ratios=[1.25] + [1] * (ncols - 1))
            ax = fig.add_subplot(gs[:, 0])
        else:
            ax = fig.add_subplot()
        x = np.arange(len(rows))
        fitted = np.array([r.get("rmse_in_fit_kPa", np.nan) for r in rows], float)
        left = np.array([r["rmse_left_out_kPa"] for r in rows], float)
        ax.bar(x - 0.2, np.nan_to_num(fitted), 0.4, color="0.6", label="in the joint fit")
        ax.bar(x + 0.2, np.nan_to_num(left), 0.4, color="C3", label="predicted, rate left out")
        for xi, v in zip(x, left):
            if np.isfinite(v):
                ax.text(xi + 0.2, v, f"{v:.2g}", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x)
        ax.set_xticklabels([f"{r['rate_mm_min']:g}" for r in rows])
        ax.set_xlabel("Rate left out [mm/min]")
        ax.set_ylabel("RMSE at that rate [kPa]")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(frameon=False, fontsize=7.5, loc="upper left")
        ax.set_title("Leave-one-rate-out")
        for i, ov in enumerate(overlays or []):
            r, c = divmod(i, 3)
            a = fig.add_subplot(gs[r, 1 + c])
            a.plot(ov["d_mm"], ov["mean_kPa"], "-", color="0.25", lw=1.4, label="measured (mean)")
            if ov.get("model_kPa") is not None:
                a.plot(ov["d_mm"], ov["model_kPa"], "--", color="0.55", lw=1.2, dashes=(4, 2.5), label="joint fit")
            a.plot(ov["d_mm"], ov["predicted_kPa"], "--", color="C3", lw=1.3, dashes=(4, 2.5),
                   label="predicted without this rate")
            a.set_title(f"{ov['rate_mm_min']:g} mm/min left out", fontsize=8.5)
            stress_axes(a, fontsize=6.5, loc="lower right")
    return fig


# --------------------------------------------------------------------------- diagnosis

def fig_mismatch(maps: list[tuple[str, list[float], list[str], np.ndarray, np.ndarray, np.ndarray]]) -> Figure:
    """Rate x phase mismatch maps side by side: colour = standardised mean residual z.

    ``maps``: (title, rates, phases, z (rates x phases), mean residual [kPa], significant mask).
    Cells are annotated with the mean residual in kPa; significant cells are framed.
    """
    k = len(maps)
    zmax = 3.0
    for _, _, _, z, _, _ in maps:
        if np.any(np.isfinite(z)):
            zmax = max(zmax, float(np.nanmax(np.abs(z))))
    with plt.rc_context(FONT):
        n_ph = max(len(m[2]) for m in maps)
        n_r = max(len(m[1]) for m in maps)
        fig = plt.figure(figsize=(min(2.4 + 0.55 * n_ph, 4.9) * k + 1.0, 1.7 + 0.42 * n_r), layout="constrained")
        axes = np.atleast_1d(fig.subplots(1, k))
        im = None
        for ax, (title, rates, phases, z, mean, sig) in zip(axes, maps):
            im = ax.imshow(z, cmap="RdBu_r", vmin=-zmax, vmax=zmax, aspect="auto")
            ax.set_xticks(range(len(phases)))
            ax.set_xticklabels(phases, rotation=20)
            ax.set_yticks(range(len(rates)))
            ax.set_yticklabels([f"{r:g}" for r in rates])
            ax.set_ylabel(RATE_LABEL)
            ax.set_xlabel("Phase of the curve")
            for i in range(len(rates)):
                for j in range(len(phases)):
                    if not np.isfinite(mean[i, j]):
                        ax.text(j, i, "–", ha="center", va="center", fontsize=8, color="0.4")
                        continue
                    strong = np.isfinite(z[i, j]) and abs(z[i, j]) > 0.6 * zmax
                    ax.text(j, i, f"{mean[i, j]:+.2g}" + ("*" if sig[i, j] else ""), ha="center", va="center",
                            fontsize=7.5, color="white" if strong else "black",
                            fontweight="bold" if sig[i, j] else "normal")
                    if sig[i, j]:
                        ax.add_patch(matplotlib.patches.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False,
                                                                  ec="k", lw=1.6))
            ax.set_title(title)
        cb = fig.colorbar(im, ax=list(axes), shrink=0.9)
        cb.set_label("standardised mean residual z [-]\n(measured − model; * significant)")
    return fig


def fig_image(png: bytes, title: str) -> Figure:
    """A stored PNG (e.g. ``diagnosis.png``) as a figure, so the PDF carries it too."""
    img = plt.imread(io.BytesIO(png), format="png")
    h, w = img.shape[:2]
    width = 10.5
    with plt.rc_context(FONT):
        fig = plt.figure(figsize=(width, width * h / w + 0.4), layout="constrained")
        ax = fig.add_subplot()
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(title)
    return fig

"""Figures of a campaign (Agg backend), pure functions of a :class:`~plyfit.campaign.run.CampaignResult`.

``plot_laws``: every fitted parameter against 1000/T (log scale), the per-condition values
with their 95 % intervals, the joint fit's law with its pointwise 95 % band (the intervals to
trust) and the law's kind and activation energy in the title. ``plot_joint``: measured
(replicate mean +- 1 s.d. per rate) against the joint model, one panel per condition.
``plot_held_out``: each condition's measured curves, the joint model fitted with it (dashed)
and the prediction of the joint fit made without it (dotted).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter

from ..plots.style import pyplot

plt = pyplot()

from ..fit.grid import group_rate_mm_min, rate_groups, replicate_band  # noqa: E402
from ..fit.plots import rate_colours  # noqa: E402
from ..physics.viscosity import KELVIN  # noqa: E402
from .joint import energy_name  # noqa: E402

LABELS = {"G_Pa": "G [Pa]", "k_min_per_s": "k_min [1/s]", "a": "a [(1/s)/(mm/s)^m]", "m": "m [-]"}


def _inv_k(t_c):
    return 1000.0 / (np.asarray(t_c, float) + KELVIN)


def plot_laws(out, path: Path) -> None:
    from .outputs import joint_laws, law_band
    names = list(out.laws)
    n = len(names)
    ncol = 2 if n > 1 else 1
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.3 * nrow), constrained_layout=True,
                             squeeze=False)
    temps = [out.campaign.conditions[i].temperature_C for i in out.series]
    lo, hi = min(temps), max(temps)
    pad = max(0.15 * (hi - lo), 3.0)
    tt = np.linspace(lo - pad, hi + pad, 60)
    laws = joint_laws(out)
    jr = out.joint["result"]
    for ax, name in zip(axes.flat, names):
        y, blo, bhi = law_band(out, name, tt)
        ax.plot(_inv_k(tt), y, "-", color="C0", lw=1.5, label="joint fit (law)")
        if np.all(np.isfinite(blo)):
            ax.fill_between(_inv_k(tt), blo, bhi, color="C0", alpha=0.18, lw=0, label="95 % band")
        for ci in out.series:
            c, res = out.campaign.conditions[ci], out.condition_results[ci]
            v = res.values[name]
            ci95 = res.ci95.get(name)
            x = _inv_k(c.temperature_C)
            if ci95 is not None:
                ax.errorbar([x], [v], yerr=[[max(v - ci95[0], 0)], [max(ci95[1] - v, 0)]], fmt="o",
                            color="k", ms=4, capsize=3)
            else:
                ax.plot([x], [v], "o", color="k", ms=4)
        ax.plot([], [], "o", color="k", ms=4, label="per-condition fit (95 %)")
        ax.set_yscale("log")
        fmt = FuncFormatter(lambda v, _: f"{v:.4g}")
        ax.yaxis.set_major_formatter(fmt)
        ax.yaxis.set_minor_formatter(fmt)
        ax.tick_params(axis="y", which="minor", labelsize=7)
        ax.set_xlabel("1000 / T [1/K]")
        ax.set_ylabel(LABELS.get(name, name))
        law = laws[name]
        if law.kind == "arrhenius":
            e_ci = jr.ci95.get(energy_name(name))
            extra = (f", 95 % [{e_ci[0] / 1e3:.0f}, {e_ci[1] / 1e3:.0f}]" if e_ci else "")
            ax.set_title(f"{name}: Arrhenius, E = {law.activation_energy_J_mol / 1e3:.0f} kJ/mol{extra}",
                         fontsize=9)
        else:
            ax.set_title(f"{name}: constant", fontsize=9)
        top = ax.secondary_xaxis("top", functions=(lambda x: 1000.0 / np.maximum(x, 1e-9) - KELVIN,
                                                   lambda t: 1000.0 / (t + KELVIN)))
        top.set_xlabel("T [°C]", fontsize=8)
        ax.grid(alpha=0.3, which="both")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(frameon=False, fontsize=7)
    fig.suptitle(f"{out.campaign.name}: parameters against temperature", fontsize=10)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _panels(n):
    ncol = min(n, 3)
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 3.4 * nrow), constrained_layout=True,
                             squeeze=False, sharey=True)
    return fig, axes


def _measured(jr, jp, i):
    return jr.model_kPa[i] + jr.residual_kPa[i] if jr.model_kPa[i] is not None else jp.grids[i].measured_kPa


def plot_joint(out, jp, path: Path, *, held: dict | None = None) -> None:
    """Measured vs joint model per condition; with ``held`` ({label: row}) also the held-out
    prediction (dotted)."""
    jr = out.joint["result"]
    fig, axes = _panels(len(out.series))
    for k, (ax, ci) in enumerate(zip(axes.flat, out.series)):
        c = out.campaign.conditions[ci]
        idx = list(range(jp.offsets[k], jp.offsets[k] + len(out.recordings[ci])))
        groups = rate_groups([jp.recordings[i] for i in idx])
        cols = rate_colours([jp.recordings[idx[g[0]]].rate_mm_min for g in groups])
        pred = (held or {}).get(c.label, {}).get("predicted_kPa")
        for g in groups:
            ii = [idx[j] for j in g]
            rate = group_rate_mm_min([jp.recordings[i] for i in idx], g)
            col = cols[jp.recordings[ii[0]].rate_mm_min]
            grids = [jp.grids[i] for i in ii]
            x, mean, sd = replicate_band(grids, [_measured(jr, jp, i) for i in ii])
            ax.plot(x, mean, "-", color=col, lw=1.4, label=f"{rate:g} mm/min")
            if len(ii) > 1:
                ax.fill_between(x, mean - sd, mean + sd, color=col, alpha=0.2, lw=0)
            if all(jr.model_kPa[i] is not None for i in ii):
                _, mm, _ = replicate_band(grids, [jr.model_kPa[i] for i in ii])
                ax.plot(x, mm, "--", color="k", lw=1.0)
            if pred is not None:
                _, pm, _ = replicate_band(grids, [pred[j] for j in g])
                ax.plot(x, pm, ":", color="C3", lw=1.4)
        rmse = np.sqrt(np.mean(np.concatenate([jr.residual_kPa[i] for i in idx]) ** 2))
        head = f"{c.label}: {c.temperature_C:g} °C, joint RMSE {rmse:.3g} kPa"
        if pred is not None:
            head += f"\nheld out: predicted RMSE {held[c.label]['rmse_kPa_predicted']:.3g} kPa"
        ax.set_title(head, fontsize=8)
        ax.set_xlabel("Displacement d [mm]")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes.flat[0].set_ylabel("Shear stress τ [kPa]")
    axes.flat[0].plot([], [], "--", color="k", lw=1.0, label="joint model")
    if held:
        axes.flat[0].plot([], [], ":", color="C3", lw=1.4, label="predicted without it")
    axes.flat[0].legend(frameon=False, fontsize=7, loc="lower right")
    for ax in list(axes.flat)[len(out.series):]:
        ax.set_visible(False)
    what = "held-out prediction" if held else "measured (±1 s.d.) vs joint model"
    fig.suptitle(f"{out.campaign.name}: {what}", fontsize=10)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_held_out(out, jp, path: Path) -> None:
    plot_joint(out, jp, path, held={h["label"]: h for h in out.held_out})

"""The verification figure of an export: the exported law beside ``plyfit simulate`` on a
forming-like history (accelerate, slide, slow down, speed up, stop, restart).

Three curves: ``simulate`` with the full h(x) of the card (the reference), ``simulate`` with
the exported segments at 4x its default resolution (converged), and the exported law driven
with host increments of ``dt_s``. Their differences split the error into the reduced order
(segments) and the host's time stepping.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..physics.law import Law
from ..physics.model import SlidingHistory, integrate

FIGURE = "verification.png"
# (time [s], velocity [mm/s]) knots, piecewise linear: 200 mm/min, 20, 300, stop 1 s, 100
FORMING_KNOTS = ((0.0, 0.0), (0.2, 200 / 60), (1.2, 200 / 60), (1.4, 20 / 60), (3.0, 20 / 60),
                 (3.2, 300 / 60), (3.7, 300 / 60), (3.8, 0.0), (4.8, 0.0), (5.0, 100 / 60),
                 (6.0, 100 / 60))


def forming_history() -> SlidingHistory:
    t, v = zip(*FORMING_KNOTS)
    return SlidingHistory.from_velocity(t, v)


@dataclass
class Verification:
    time_s: np.ndarray
    velocity_mm_s: np.ndarray
    kernel_kPa: np.ndarray
    simulate_segments_kPa: np.ndarray
    simulate_full_kPa: np.ndarray
    dt_s: float
    kernel_label: str

    @property
    def peak_kPa(self) -> float:
        return float(self.simulate_full_kPa.max())

    def errors_pct(self) -> dict:
        """Largest deviations, % of the peak of simulate with the full h(x)."""
        p = self.peak_kPa
        return {"kernel_vs_simulate_same_segments_pct":
                100 * float(np.max(np.abs(self.kernel_kPa - self.simulate_segments_kPa))) / p,
                "simulate_segments_vs_full_pct":
                100 * float(np.max(np.abs(self.simulate_segments_kPa - self.simulate_full_kPa))) / p,
                "kernel_vs_simulate_full_pct":
                100 * float(np.max(np.abs(self.kernel_kPa - self.simulate_full_kPa))) / p,
                "dt_s": self.dt_s}


def verify(model, dt_s: float = 1e-3, kernel=None, kernel_label: str | None = None) -> Verification:
    """Run the three curves. ``kernel(time_s, slip_mm) -> tau_Pa`` replaces the law (e.g. the
    compiled C kernel); by default :class:`plyfit.physics.law.Law` with the exported constants."""
    card = model.card
    hist = forming_history()
    t = np.arange(0, int(round(hist.duration_s / dt_s)) + 1) * dt_s
    d = hist.displacement_at(t)
    if kernel is None:
        from ..physics.law import drive
        tau = drive(Law(model.constants), t, d)[:, 0]
        kernel_label = kernel_label or "exported law (plyfit.physics.law, exported constants)"
    else:
        tau = np.asarray(kernel(t, d), dtype=float)
    fine = replace(card.options, resolution=4.0)
    seg = integrate(card.material, card.parameters, model.reduction.interlayer, [hist], fine)[0]
    full = integrate(card.material, card.parameters, card.interlayer_full, [hist], card.options)[0]
    v = np.gradient(d, t)
    return Verification(t[1:], v[1:], tau[1:] * 1e-3, seg.sample(t[1:]) * 1e-3,
                        full.sample(t[1:]) * 1e-3, dt_s, kernel_label)


def plot_verification(ver: Verification, path: Path, title: str = "", segments: int | None = None) -> None:
    from ..plots.style import pyplot
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.2), sharex=True, constrained_layout=True,
                             gridspec_kw={"height_ratios": [1, 2.4, 1.3]})
    t = ver.time_s
    axes[0].plot(t, ver.velocity_mm_s * 60, color="0.3")
    axes[0].set_ylabel("V [mm/min]")
    seg_label = f"{segments} segments" if segments else "exported segments"
    axes[1].plot(t, ver.simulate_full_kPa, color="0.75", lw=4, label="plyfit simulate, full h(x)")
    axes[1].plot(t, ver.simulate_segments_kPa, "--", color="C0", lw=1.6,
                 label=f"plyfit simulate, {seg_label} (4x steps)")
    axes[1].plot(t, ver.kernel_kPa, ":", color="C3", lw=1.8,
                 label=f"{ver.kernel_label}, dt = {ver.dt_s:g} s")
    axes[1].set_ylabel("τ [kPa]")
    axes[1].legend(loc="lower right", fontsize=8)
    p = ver.peak_kPa
    axes[2].plot(t, 100 * (ver.kernel_kPa - ver.simulate_segments_kPa) / p, color="C3",
                 label="kernel − simulate (same segments)")
    axes[2].plot(t, 100 * (ver.simulate_segments_kPa - ver.simulate_full_kPa) / p, color="C0",
                 label="segments − full h(x)")
    axes[2].axhline(0, color="0.6", lw=0.8)
    axes[2].set_ylabel("difference [% of peak]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="lower left", fontsize=8)
    if title:
        axes[0].set_title(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)

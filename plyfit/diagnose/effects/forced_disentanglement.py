"""forced_disentanglement: stress-activated chain pull-out at high rates (paper 6.1)."""
from __future__ import annotations

from dataclasses import replace

from .base import Effect, EffectParameter

PHYSICS = (
    "The paper's kinetics let surface chains disentangle at k_d between k_min and k_max "
    "(Eqs. 7, 10). At high rates the local stress overshoots tau_c2 before slip develops, and "
    "the paper suggests that 'a more destructive mechanism of forced disentanglement through "
    "chain pull-out or breakage might become dominant', explaining the too-sharp measured peak "
    "at the highest rate (Section 6.1). The extension adds a stress-activated rate to the "
    "disentanglement of each segment, k_d + k_f max(0, tau_12/tau_c2 - 1): zero until the local "
    "stress exceeds tau_c2 and growing with the overshoot. It lowers and sharpens the peak at "
    "high rates and leaves low rates (little overshoot) unchanged. A mild k_f resembles a "
    "steeper rate law (a, m of Eq. 10); plyfit checks how much a refit absorbs.")


class ForcedDisentanglement(Effect):
    def inputs(self, job, values, card):
        kf = float(values["k_f_per_s"])
        if kf <= 0:
            return job
        return job.replace(options=replace(job.options, forced_rate_per_s=kf))

    def explain(self, values, where):
        return (f"{where}: the measured peak is sharper and lower at the high rates than the model's; "
                f"stress-activated chain pull-out with k_f = {values['k_f_per_s']:.3g} 1/s per unit "
                "overshoot of tau_c2 disentangles the surface chains faster.")


EFFECT = ForcedDisentanglement(
    name="forced_disentanglement",
    summary="stress-activated chain pull-out at high rates (paper 6.1)",
    physics=PHYSICS,
    parameters=(EffectParameter("k_f_per_s", 0.0, 0.0, 500.0, 2.0, "1/s",
                                "forced disentanglement rate per unit relative overshoot of tau_c2"),),
    absorbable_by=("G_Pa", "k_min_per_s", "a", "m"),
    stage=0,
    signature="peak and decay at the highest rates",
)

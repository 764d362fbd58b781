"""kc_ratio: the conformation rate differs from the disentanglement rate, k_c = r k_d (paper 6.1)."""
from __future__ import annotations

from dataclasses import replace

from .base import Effect, EffectParameter

PHYSICS = (
    "The paper sets the conformation rate equal to the disentanglement rate, k_c = k_d "
    "(Eq. 7), 'as a first step', and names distinct formulations for k_d and k_c as a possible "
    "improvement (Section 6.1). With k_c = r k_d, disentangled surface chains settle into the "
    "steady state faster (r > 1) or re-entangle more often before settling (r < 1). r > 1 makes "
    "slip develop sooner after the peak: a lower, earlier peak and a faster decay; r < 1 the "
    "opposite. Because k_min, a and m also set how fast slip develops, a refit of those "
    "parameters can take up much of it; plyfit checks how much.")


class KcRatio(Effect):
    def inputs(self, job, values, card):
        r = float(values["kc_ratio"])
        if r == 1.0:
            return job
        return job.replace(options=replace(job.options, kc_ratio=r))

    def explain(self, values, where):
        r = values["kc_ratio"]
        return (f"{where}: the slip develops {'faster' if r > 1 else 'slower'} after the peak than the "
                f"paper's k_c = k_d allows; the conformation rate is k_c = {r:.3g} k_d.")


EFFECT = KcRatio(
    name="kc_ratio",
    summary="conformation rate differs from disentanglement rate, k_c = r k_d (paper 6.1)",
    physics=PHYSICS,
    parameters=(EffectParameter("kc_ratio", 1.0, 0.1, 10.0, 2.0, "-",
                                "k_c / k_d"),),
    absorbable_by=("G_Pa", "k_min_per_s", "a", "m"),
    stage=0,
    signature="peak and decay, mostly at the higher rates",
)

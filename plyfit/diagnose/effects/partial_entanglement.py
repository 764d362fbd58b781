"""partial_entanglement: the surface chains were not fully entangled at the start, Z^a(0) < 1."""
from __future__ import annotations

from dataclasses import replace

from .base import Effect, EffectParameter

PHYSICS = (
    "The model starts every test from a fully entangled interface, Z^a(0) = 1 (Fig. 5). After a "
    "short heating time, or when the plies were pre-sheared during closing of the pressure "
    "pads, part of the surface chains may still be disentangled: Z^a(0) < 1 with "
    "Z^d(0) = 1 - Z^a(0). Slip then develops sooner: the peak is lower and earlier at the "
    "higher rates, while the long-time stress is unchanged. Faster kinetics (k_min, a, m) do "
    "much the same, so a refit can absorb it; plyfit checks how much.")


class PartialEntanglement(Effect):
    def inputs(self, job, values, card):
        z = float(values["za0"])
        if z == 1.0:
            return job
        return job.replace(options=replace(job.options, za0=z))

    def explain(self, values, where):
        return (f"{where}: slip starts sooner than a fully entangled interface allows; only "
                f"{100 * values['za0']:.0f} % of the surface chains were entangled at the start.")


EFFECT = PartialEntanglement(
    name="partial_entanglement",
    summary="the surface chains were not fully entangled at the start, Z^a(0) < 1",
    physics=PHYSICS,
    parameters=(EffectParameter("za0", 1.0, 0.05, 1.0, 0.8, "-",
                                "entangled fraction Z^a at the start of sliding"),),
    absorbable_by=("G_Pa", "k_min_per_s", "a", "m"),
    stage=0,
    signature="peak height and position at the higher rates",
)

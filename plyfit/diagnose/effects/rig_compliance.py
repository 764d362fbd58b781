"""rig_compliance: the load train stretches in series with the interface."""
from __future__ import annotations

from dataclasses import replace

from .base import Effect, EffectParameter

PHYSICS = (
    "The pull force passes through grips, rods, the load cell and the tape ends outside the "
    "pressurised area, which all stretch elastically. With the displacement recorded at the "
    "actuator, the interface moves d_int = d - C (tau - tau_y): the load train is a spring in "
    "series with the interface. While the stress rises, part of the actuator travel goes into "
    "the spring, so the apparent start-up is softer and the peak is reached later; when the "
    "stress falls after the peak the spring gives the travel back and the decay is steeper. For "
    "one Newtonian layer the series spring is exactly a lower White-Metzner stiffness, "
    "1/G_eff = 1/G + C/h, so this effect is largely absorbed by G -- plyfit checks how much.")


class RigCompliance(Effect):
    def inputs(self, job, values, card):
        c = float(values["compliance_mm_per_kPa"])
        if c <= 0:
            return job
        return job.replace(options=replace(job.options, rig_compliance_mm_per_kPa=c))

    def explain(self, values, where):
        c = values["compliance_mm_per_kPa"]
        return (f"{where}: the start-up is softer and the peak later than the model; a load train of "
                f"{c * 1e3:.3g} um/kPa stretches in series with the interface.")


EFFECT = RigCompliance(
    name="rig_compliance",
    summary="the load train stretches in series with the interface",
    physics=PHYSICS,
    parameters=(EffectParameter("compliance_mm_per_kPa", 0.0, 0.0, 0.05, 0.002, "mm/kPa",
                                "load-train compliance per kPa of interface shear stress"),),
    absorbable_by=("G_Pa", "k_min_per_s", "a", "m"),
    stage=1,
    signature="start-up slope and peak position at all rates, like a lower G",
)

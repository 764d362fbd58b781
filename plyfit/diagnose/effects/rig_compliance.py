"""rig_compliance: the load train stretches in series with the interface."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .base import Effect, EffectParameter
from .slack import slack_history

PHYSICS = (
    "The pull force passes through grips, rods, the load cell and the tape ends outside the "
    "pressurised area, which all stretch elastically. With the displacement recorded at the "
    "actuator, the load train is a spring in series with the interface and carries the whole "
    "force, the fibre-contact friction tau_y included: the plies stay stuck until the spring "
    "holds tau_y (the recorded stress rises as d/C over the first C tau_y of travel) and then "
    "slide with d_int = d - C tau. While the stress rises, part of the actuator travel goes into "
    "the spring, so the apparent start-up is softer and the peak is reached later; when the "
    "stress falls after the peak the spring gives the travel back and the decay is steeper. For "
    "one Newtonian layer the series spring is exactly a lower White-Metzner stiffness, "
    "1/G_eff = 1/G + C/h, so this effect is largely absorbed by G -- plyfit checks how much.")


class RigCompliance(Effect):
    def inputs(self, job, values, card):
        """The series spring in the model's time loop (``rig_compliance_mm_per_kPa``: sliding
        with d_int = d - C (tau - tau_y)), started once the actuator has travelled C tau_y."""
        c = float(values["compliance_mm_per_kPa"])
        if c <= 0:
            return job
        stuck_mm = c * job.material.tau_y_Pa * 1e-3
        return job.replace(options=replace(job.options, rig_compliance_mm_per_kPa=c),
                           histories=[slack_history(h, stuck_mm) for h in job.histories])

    def transform(self, tau_kPa, ctx, values):
        """Before the plies slip the stress is the spring's, d / C (it reaches tau_y at d = C tau_y)."""
        c = float(values["compliance_mm_per_kPa"])
        if c <= 0:
            return tau_kPa
        stuck_mm = c * ctx.tau_y_kPa
        return np.where(ctx.displacement_mm < stuck_mm, ctx.displacement_mm / c, tau_kPa)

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

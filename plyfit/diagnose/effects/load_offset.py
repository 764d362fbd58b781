"""load_offset: load-cell zero offset and drift."""
from __future__ import annotations

from .base import Effect, EffectParameter

PHYSICS = (
    "A load cell that was not zeroed with the tape hanging free, or whose zero drifts as the "
    "oven heats the load train, adds a force that has nothing to do with the interface: a "
    "constant offset F0 and a drift that grows with time. In stress terms tau_meas = tau + "
    "tau_0 + r t. The offset shifts every curve by the same amount at all rates and in every "
    "phase; the drift shows mostly in slow tests, which last longest (60 s at 5 mm/min against "
    "2.4 s at 125 mm/min). Samples logged before the ply starts to move show the offset "
    "directly: there the force should be zero, and plyfit's data check reports it.")


class LoadOffset(Effect):
    def transform(self, tau_kPa, ctx, values):
        return tau_kPa + values["offset_kPa"] + values["drift_kPa_per_min"] * ctx.time_s / 60.0

    def explain(self, values, where):
        return (f"{where}: the measured stress is shifted by the same amount at all rates; the load "
                f"cell reads {values['offset_kPa']:+.3g} kPa at rest and drifts by "
                f"{values['drift_kPa_per_min']:+.3g} kPa/min.")


EFFECT = LoadOffset(
    name="load_offset",
    summary="load-cell zero offset and drift",
    physics=PHYSICS,
    parameters=(EffectParameter("offset_kPa", 0.0, -20.0, 20.0, 0.5, "kPa",
                                "zero offset of the load cell, as shear stress"),
                EffectParameter("drift_kPa_per_min", 0.0, -20.0, 20.0, 0.2, "kPa/min",
                                "drift of the load-cell zero with time")),
    stage=2,
    signature="every phase and rate by the same amount (offset); slow tests more (drift)",
)

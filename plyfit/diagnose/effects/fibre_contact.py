"""fibre_contact: the yield stress from fibre-fibre contact changes with displacement."""
from __future__ import annotations

from .base import Effect, EffectParameter

PHYSICS = (
    "The yield stress tau_y of Eq. (5) stands for friction where fibres of the two plies touch "
    "through the matrix film. The number and load of those contacts need not stay constant "
    "while the ply slides: fibres nest into the opposite ply (more contact) or the ply surface "
    "is smoothed and fibres are pushed apart (less contact). A tau_y that changes linearly with "
    "displacement, tau_y(d) = tau_y + s d, adds the same slope in kPa/mm to every curve, "
    "independent of the rate -- unlike a load-cell drift (which grows with time, so mostly at "
    "low rates) or a loss of contact area (which scales with the stress, so mostly at high "
    "rates).")


class FibreContact(Effect):
    def transform(self, tau_kPa, ctx, values):
        return tau_kPa + values["tau_y_slope_kPa_per_mm"] * ctx.displacement_mm

    def explain(self, values, where):
        s = values["tau_y_slope_kPa_per_mm"]
        word = "grows" if s > 0 else "falls"
        return (f"{where}: the measured stress {word} with displacement by the same {abs(s):.3g} kPa/mm "
                "at every rate; the fibre-fibre contact (tau_y) changes as the ply slides.")


EFFECT = FibreContact(
    name="fibre_contact",
    summary="the yield stress from fibre-fibre contact changes with displacement",
    physics=PHYSICS,
    parameters=(EffectParameter("tau_y_slope_kPa_per_mm", 0.0, -10.0, 10.0, 0.3, "kPa/mm",
                                "change of tau_y per mm of sliding"),),
    stage=0,
    signature="steady and late phases, the same slope at every rate",
)

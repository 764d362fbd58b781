"""contact_area_loss: the loaded overlap area shrinks with displacement."""
from __future__ import annotations

import numpy as np

from .base import Effect, EffectParameter

PHYSICS = (
    "The shear stress is computed as tau = F/(2 A0) with the nominal pressurised area A0 "
    "(Eq. 12). If the overlap of the central ply with the outer plies under the pressure pad "
    "shrinks as the ply is pulled through -- a short overlap, a pad edge, a ply end running "
    "out of the pressurised zone -- the force is carried by a smaller area A(d) = A0 (1 - b d), "
    "and F/(2 A0) under-reads the interface stress by the factor 1 - b d. The error grows with "
    "displacement and is proportional to the stress itself: the steady and late phases fall "
    "below the model, more at high rates where the stress is higher.")


class ContactAreaLoss(Effect):
    def transform(self, tau_kPa, ctx, values):
        b = values["area_loss_per_mm"]
        return tau_kPa * np.clip(1.0 - b * ctx.displacement_mm, 0.0, None)

    def explain(self, values, where):
        b = values["area_loss_per_mm"]
        return (f"{where}: the measured stress falls below the model with displacement, in proportion "
                f"to the stress; the loaded contact area shrinks by {100 * b:.2g} % per mm of travel, "
                "so F/(2 A0) under-reads.")


EFFECT = ContactAreaLoss(
    name="contact_area_loss",
    summary="the loaded overlap area shrinks with displacement, so F/(2A0) under-reads",
    physics=PHYSICS,
    parameters=(EffectParameter("area_loss_per_mm", 0.0, 0.0, 0.2, 0.01, "1/mm",
                                "fraction of the nominal contact area lost per mm of travel"),),
    stage=1,
    signature="steady and late phases, proportional to the stress (larger at high rates)",
)

"""squeeze_flow: the matrix interlayer thins during the test."""
from __future__ import annotations

from dataclasses import replace

from .base import Effect, EffectParameter

PHYSICS = (
    "Under the 15 kPa normal pressure the molten matrix keeps flowing out of the interface: the "
    "interlayer thins during the test. For a film squeezed between plates at constant pressure "
    "Stefan's law gives h(t) = h0 / sqrt(1 + 2 kappa t), with kappa the initial relative thinning "
    "rate. Thinner films carry a higher viscous stress (tau ~ eta V/h) and reach tau_c2 sooner, "
    "so the stress creeps upward with time. The effect grows with the test duration: it is "
    "largest in the late phase of slow tests (60 s at 5 mm/min) and negligible at 125 mm/min "
    "(2.4 s), unlike a contact change that grows with displacement.")


class SqueezeFlow(Effect):
    def inputs(self, job, values, card):
        k = float(values["thinning_per_min"])
        if k <= 0:
            return job
        return job.replace(options=replace(job.options, thinning_rate_per_s=k / 60.0))

    def explain(self, values, where):
        k = values["thinning_per_min"]
        return (f"{where}: the stress creeps upward with time, most in the slow tests; the interlayer "
                f"thins by squeeze flow at an initial rate of {100 * k:.2g} % per minute.")


EFFECT = SqueezeFlow(
    name="squeeze_flow",
    summary="the matrix interlayer thins during the test",
    physics=PHYSICS,
    parameters=(EffectParameter("thinning_per_min", 0.0, 0.0, 5.0, 0.1, "1/min",
                                "initial relative thinning rate kappa of h(t) = h0/sqrt(1 + 2 kappa t)"),),
    stage=0,
    signature="late phase of the slow tests (grows with time)",
)

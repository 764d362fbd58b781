"""second_branch: beyond the marginal regime the wall stress rises above tau_c2 (Fig. 2)."""
from __future__ import annotations

from dataclasses import replace

from .base import Effect, EffectParameter

PHYSICS = (
    "In the model a slipping segment settles at exactly tau_c2: fully developed slip takes up "
    "all of the shear rate above gdot_c (Eqs. 1, 8, 9), the plateau of the marginal regime. "
    "Polymer melts leave the plateau at high enough rates and follow a second stable branch on "
    "which the wall stress rises again with the rate (Fig. 2); the paper notes that its "
    "tau_infinity is bounded by tau_c2 and that the end of the marginal regime was not "
    "observed. The extension lets slip relieve only a fraction 1 - beta of the excess shear "
    "rate, gdot_t = gdot_n - (1 - beta) Z^s max(0, gdot_n - gdot_c), so the long-time stress "
    "of the thin, fast-sheared segments rises above tau_c2 -- more at high rates. It shows in "
    "the decay, steady and late phases of the fast tests.")


class SecondBranch(Effect):
    def inputs(self, job, values, card):
        b = float(values["branch2_fraction"])
        if b <= 0:
            return job
        return job.replace(options=replace(job.options, branch2_fraction=b))

    def explain(self, values, where):
        return (f"{where}: the long-time stress at high rates stays above what tau_c2 allows; the wall "
                f"stress follows a second branch (slip relieves all but {100 * values['branch2_fraction']:.2g} % "
                "of the excess shear rate).")


EFFECT = SecondBranch(
    name="second_branch",
    summary="beyond the marginal regime the wall stress rises above tau_c2 (Fig. 2)",
    physics=PHYSICS,
    parameters=(EffectParameter("branch2_fraction", 0.0, 0.0, 0.3, 0.1, "-",
                                "fraction of the excess shear rate that slip does not relieve"),),
    stage=0,
    signature="steady and late phases, rising with the rate",
)

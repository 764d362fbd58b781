"""slack: displacement taken up before the plies are loaded (grip seating, tape slack)."""
from __future__ import annotations

import numpy as np

from ...physics.model import SlidingHistory
from .base import Effect, EffectParameter

PHYSICS = (
    "Before the central ply is pulled through, the load train has to take up any play: the "
    "grips seat on the tape, a slightly wavy or loose tape straightens, pins settle in their "
    "holes. The actuator (whose position is what the tester records) travels a distance s "
    "before the plies start to slide relative to each other, so the interface sees "
    "d_int = max(0, d - s). The whole measured curve is shifted to larger displacement by s at "
    "every rate: the start-up rises later than the model, the peak sits s further out, and "
    "the stress at a given displacement in the start-up and peak phases is lower than the "
    "model's. While the slack is taken up the plies carry no load at all: the recorded stress "
    "is zero, the fibre-contact friction tau_y included, and tau_y appears only once the plies "
    "engage. Unlike a softer interface (G) it does not change the start-up slope, and unlike an "
    "actuator ramp it does not grow with the rate.")


def slack_history(h: SlidingHistory, slack_mm: float) -> SlidingHistory:
    """The interface's history when the actuator travels ``slack_mm`` before the plies move."""
    if slack_mm <= 0:
        return h
    if slack_mm >= h.total_displacement_mm:
        slack_mm = 0.999 * h.total_displacement_mm
    if h.kind == "velocity" and h.time_s.size == 2 and h.velocity_mm_s[0] == h.velocity_mm_s[1]:
        v = float(h.velocity_mm_s[0])
        t_s = slack_mm / v
        t = np.array([0.0, t_s, h.duration_s])
        d = np.array([0.0, 0.0, h.total_displacement_mm - slack_mm])
        return SlidingHistory(t, d, None, "displacement")
    t = h.time_s if h.kind == "displacement" else np.linspace(0.0, h.duration_s, 401)
    d = h.displacement_at(t)
    k = int(np.searchsorted(d, slack_mm, side="left"))
    if 0 < k < t.size:  # knot where the slack is taken up
        t_s = t[k - 1] + (slack_mm - d[k - 1]) * (t[k] - t[k - 1]) / max(d[k] - d[k - 1], 1e-300)
        t = np.concatenate([t[:k], [t_s], t[k:]])
        d = np.concatenate([d[:k], [slack_mm], d[k:]])
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, d = t[keep], d[keep]
    return SlidingHistory(t, np.maximum(d - slack_mm, 0.0), None, "displacement")


class Slack(Effect):
    def inputs(self, job, values, card):
        s = float(values["slack_mm"])
        if s <= 0:
            return job
        return job.replace(histories=[slack_history(h, s) for h in job.histories])

    def transform(self, tau_kPa, ctx, values):
        """No stress at all (tau_y included) before the actuator has travelled the slack."""
        s = float(values["slack_mm"])
        if s <= 0:
            return tau_kPa
        return np.where(ctx.displacement_mm < s, 0.0, tau_kPa)

    def explain(self, values, where):
        return (f"{where}: the measured curves rise later than the model at every rate, by the same "
                f"displacement; {values['slack_mm']:.3f} mm of actuator travel is taken up before the "
                "plies are loaded (grip seating, tape slack).")


EFFECT = Slack(
    name="slack",
    summary="displacement taken up before the plies are loaded (grip seating, tape slack)",
    physics=PHYSICS,
    parameters=(EffectParameter("slack_mm", 0.0, 0.0, 1.0, 0.05, "mm",
                                "actuator travel before the plies slide"),),
    stage=1,
    signature="start-up and peak at all rates, a shift in displacement independent of the rate",
)

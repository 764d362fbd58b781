"""The rival that every model finding of `plyfit diagnose` is checked against: the specimens'
h(x) of another shape than the card's.

Not a catalogue effect (the catalogue names what the paper's model leaves out; this is the
card's own interlayer being wrong for these specimens). One parameter, the log-spread s of
the card's thickness distribution about its width-weighted geometric mean g, at the card's
viscous level::

    h' = c g (h / g)^s,   c such that <1/h'> = <1/h>

s = 1 is the card's h(x); s < 1 a narrower distribution (fewer very thin and very thick
places), s > 1 a wider one. <1/h> fixes the start-up slope G V <1/h> and the viscous level,
so s changes only *where in the curve* the segments reach the critical stress: the shape of
the rise, the peak and the approach to the steady state at every rate.

Why it is checked (tests/blind/README.md, "The clean misfit is the interlayer's shape"): on
clean series of the independent generator, whose specimens have h(x) of other families than
the card's, s alone removed a median 18 % of the baseline RMSE and almost all that catalogue
candidates gained there; on the power study's missed temperature offsets, load-cell offsets
and fibre-contact changes it took up the effect just as well. A finding that an h(x) of
another shape explains as well is therefore reported as ``ambiguous``
(:func:`plyfit.diagnose.run._shape_rival`), with the measurement that decides.
"""
from __future__ import annotations

import numpy as np

from ..physics.interlayer import Interlayer
from .effects.base import Effect, EffectParameter

NAME = "interlayer_shape"
PARAMETER = "interlayer_log_spread"

SEPARATING_TEST = ("a measurement of the tested specimens' interlayer thickness distribution h(x) "
                   "(micrographs of sections through the tested plies, as for the card's h(x)): if its "
                   "spread in log matches the card's, the finding stands; if it is narrower or wider by about "
                   "the fitted factor, the specimens' h(x) explains the curves and the card needs it")


def spread_interlayer(il: Interlayer, s: float) -> Interlayer:
    """``il`` with its thicknesses spread by the factor ``s`` in log about their geometric mean,
    rescaled so that <1/h> stays the same (module docstring)."""
    w, h = il.weight, il.h_m
    g = float(np.exp(np.sum(w * np.log(h))))
    h2 = g * (h / g) ** float(s)
    return Interlayer(h2 * (np.sum(w / h2) / np.sum(w / h)), w)


def words(s: float) -> str:
    """A fitted log-spread in words, e.g. "narrower in log than the card's by the factor 0.8"."""
    return f"{'narrower' if s < 1 else 'wider'} in log than the card's by the factor {s:.3g}"


class InterlayerShape(Effect):
    def inputs(self, job, values, card):
        s = float(values[PARAMETER])
        return job if s == 1.0 else job.replace(interlayer=spread_interlayer(job.interlayer, s))

    def explain(self, values, where):
        return (f"{where}: the curves fit as well with an h(x) {words(values[PARAMETER])} (at the card's "
                "viscous level) -- the specimens' interlayer of another shape than the card's.")


SHAPE = InterlayerShape(
    name=NAME,
    summary="the specimens' h(x) of another shape than the card's (not a catalogue effect)",
    physics=__doc__.split("\n\n")[1],
    parameters=(EffectParameter(PARAMETER, 1.0, 0.3, 3.0, 1.25, "-",
                                "log-spread s of h(x) about its geometric mean, <1/h> kept: "
                                "h' = c g (h/g)^s"),),
    stage=0,
    signature="the shape of the rise and the peak at every rate; the viscous level unchanged",
)

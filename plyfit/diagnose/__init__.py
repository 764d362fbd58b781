"""`plyfit diagnose`: locate model-data mismatch, name the missing physics, model it, refit.

    from plyfit.diagnose import diagnose
    result = diagnose(card, recordings, max_effects=2, workers=1, seed=0)
    result.document        # the content of diagnosis.json

Modules: :mod:`.effects` (the catalogue, one module per effect), :mod:`.predictor` (the
model plus effects as a fit-engine predictor), :mod:`.locate` (phases, features, the
rate x phase mismatch map), :mod:`.datachecks` (checks on the recordings themselves),
:mod:`.select` (screening, refits, acceptance, identifiability), :mod:`.run` (the whole
procedure and diagnosis.json), :mod:`.plots` (diagnosis.png).
"""
from __future__ import annotations

from .effects import EFFECTS, NAMES

__all__ = ["EFFECTS", "NAMES", "diagnose", "Diagnosis"]


def __getattr__(name):  # lazy: importing the catalogue must not pull in the fit engine
    if name in ("diagnose", "Diagnosis"):
        from . import run
        return getattr(run, name)
    raise AttributeError(name)

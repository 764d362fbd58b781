"""The catalogue of missing physics. Effect names are a contract (issue 5, section 2).

Each effect lives in its own module with a one-paragraph physical explanation
(``EFFECT.physics``), its parameters with plausible ranges, and its model extension
(:class:`~plyfit.diagnose.effects.base.Effect`).
"""
from __future__ import annotations

from importlib import import_module

from ...errors import UsageError
from .base import Effect, EffectParameter, SampleContext

#: The contract: names and order of the catalogue.
NAMES = ("slack", "actuator_ramp", "rig_compliance", "load_offset", "contact_area_loss",
         "fibre_contact", "temperature_offset", "kc_ratio", "forced_disentanglement",
         "second_branch", "partial_entanglement", "squeeze_flow")

EFFECTS: dict[str, Effect] = {n: import_module(f"{__name__}.{n}").EFFECT for n in NAMES}
for _n, _e in EFFECTS.items():
    assert _e.name == _n, (_n, _e.name)


def get_effect(name: str) -> Effect:
    try:
        return EFFECTS[name]
    except KeyError:
        raise UsageError(f"unknown effect {name!r}; known: {', '.join(NAMES)}") from None


__all__ = ["Effect", "EffectParameter", "SampleContext", "EFFECTS", "NAMES", "get_effect"]

"""The joint model of a campaign: one predictor over all conditions whose unknowns are the laws.

For conditions c at temperatures T_c, each parameter p of the paper's model (G, k_min, a, m;
Eqs. 4, 7, 10 of Pierik et al. 2024) follows its law (:mod:`plyfit.physics.laws`)::

    constant:   p_c = p_ref                                   unknown: p_ref
    arrhenius:  p_c = p_ref exp(-(E/R)(1/T_c - 1/T_ref))      unknowns: p_ref, E

:class:`JointPredictor` maps that parameter vector to each condition's G, k_min, a, m and
evaluates the condition's own :class:`~plyfit.fit.BasePredictor` (its card at T_c: the
viscosity shifted by the card's Arrhenius law, tau_c2 and tau_y of the condition), so the
whole campaign is one least-squares problem for :func:`plyfit.fit.fit` -- the same
residuals, weights, solver, multi-start, Jacobian-sandwich uncertainty and profile
intervals as a single fit. Weights follow ``plyfit fit``: each rate group (replicates, here
across all conditions) carries the same total weight, so with the same test plan at every
temperature every (condition, rate) weighs the same.

Unknowns: ``G_Pa``, ``k_min_per_s``, ``a``, ``m`` (value at T_ref, log scale, bounds of
:func:`~plyfit.fit.predictor.base_specs` around the start) and, for Arrhenius laws,
``E_G_J_mol``, ``E_k_min_J_mol``, ``E_a_J_mol``, ``E_m_J_mol`` (linear, within
+-:data:`E_BOUND_J_MOL`). Parameters that are not free keep each condition's card value.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import ComputationError
from ..fit.predictor import BasePredictor, ParameterSpec, Predictor, base_specs
from ..physics.laws import TemperatureLaw, arrhenius_factor
from ..physics.model import PARAMETER_NAMES, Parameters

E_BOUND_J_MOL = 500e3     # |E| above this would change a parameter > 60x over 30 K near 650 K
E_SPREAD_J_MOL = 40e3     # half-width of the multi-start box of E
SHORT = {"G_Pa": "G", "k_min_per_s": "k_min", "a": "a", "m": "m"}


def energy_name(name: str) -> str:
    """Spec name of the activation energy of parameter ``name`` (``E_k_min_J_mol``)."""
    return f"E_{SHORT.get(name, name)}_J_mol"


def law_specs(laws: dict[str, TemperatureLaw], free: Sequence[str]) -> list[ParameterSpec]:
    """Specs of the unknowns for the laws of the ``free`` parameters (module docstring)."""
    ref = Parameters.from_mapping({n: (laws[n].value if n in laws else 1.0) for n in PARAMETER_NAMES})
    by = {s.name: s for s in base_specs(ref)}
    specs: list[ParameterSpec] = []
    for n in PARAMETER_NAMES:
        if n not in free:
            continue
        specs.append(by[n])
        if laws[n].kind == "arrhenius":
            e = float(np.clip(laws[n].activation_energy_J_mol, -0.9 * E_BOUND_J_MOL, 0.9 * E_BOUND_J_MOL))
            specs.append(ParameterSpec(energy_name(n), e, -E_BOUND_J_MOL, E_BOUND_J_MOL, log=False,
                                       spread=E_SPREAD_J_MOL, unit="J/mol",
                                       description=f"activation energy of {n} (rate convention: "
                                                   "E > 0 rises with temperature)"))
    return specs


class JointPredictor(Predictor):
    """All conditions of a campaign as one predictor (module docstring).

    ``conditions`` are the per-condition predictors (same segments and grid points),
    ``temperatures_C`` their temperatures, ``laws`` the start law of every free parameter
    (kind, value at T_ref, E), ``free`` the parameters whose laws are fitted.
    """

    def __init__(self, conditions: Sequence[BasePredictor], temperatures_C: Sequence[float],
                 laws: dict[str, TemperatureLaw], free: Sequence[str], reference_temperature_C: float):
        super().__init__()
        self.conditions = list(conditions)
        self.temperatures_C = [float(t) for t in temperatures_C]
        self.reference_temperature_C = float(reference_temperature_C)
        self.free_parameters = [n for n in PARAMETER_NAMES if n in free]
        self.kinds = {n: laws[n].kind for n in self.free_parameters}
        self.specs = law_specs(laws, self.free_parameters)
        self.recordings, self.grids, self.offsets = [], [], []
        for c in self.conditions:
            self.offsets.append(len(self.recordings))
            self.recordings += c.recordings
            self.grids += c.grids
        self.segments = self.conditions[0].segments

    def counting_copy(self) -> "JointPredictor":
        """A shallow copy whose counters, and its conditions' (which count the integrate calls),
        are its own."""
        other = super().counting_copy()
        other.conditions = [c.counting_copy() for c in self.conditions]
        return other

    def condition_of(self, i: int) -> int:
        """Index of the condition of (joint) recording ``i``."""
        return int(np.searchsorted(self.offsets, i, side="right") - 1)

    def laws_of(self, values: dict[str, float]) -> dict[str, TemperatureLaw]:
        """The laws given by a parameter vector (values by spec name)."""
        out = {}
        for n in self.free_parameters:
            v = values.get(n, self.spec(n).value)
            if self.kinds[n] == "arrhenius":
                e = values.get(energy_name(n), self.spec(energy_name(n)).value)
                out[n] = TemperatureLaw("arrhenius", v, self.reference_temperature_C, e)
            else:
                out[n] = TemperatureLaw("constant", v, self.reference_temperature_C)
        return out

    def condition_values(self, values: dict[str, float]) -> list[dict[str, float]]:
        """G, k_min, a, m of every condition for a parameter vector (fixed ones: the card's)."""
        out = []
        for c, t in zip(self.conditions, self.temperatures_C):
            own = {s.name: s.value for s in c.specs}
            v = {}
            for n in PARAMETER_NAMES:
                if n not in self.kinds:
                    v[n] = own[n]
                elif self.kinds[n] == "arrhenius":
                    e = values.get(energy_name(n), self.spec(energy_name(n)).value)
                    v[n] = values.get(n, self.spec(n).value) * arrhenius_factor(t, self.reference_temperature_C, e)
                else:
                    v[n] = values.get(n, self.spec(n).value)
            out.append(v)
        return out

    def predict_many(self, values_list, active=None, *, common_steps=False, coarse=False):
        """Each condition's sets evaluated by its own predictor (stacked there); a set is
        None when the model fails in any condition it needs."""
        n_rec, K = len(self.recordings), len(values_list)
        if active is None:
            actives = [list(range(n_rec))] * K
        elif len(active) and isinstance(active[0], (list, tuple, range)):
            actives = [list(a) for a in active]
        else:
            actives = [list(active)] * K
        labels = None if isinstance(common_steps, bool) else list(common_steps)
        per_set = [self.condition_values(v) for v in values_list]
        out: list[list | None] = [[None] * n_rec for _ in range(K)]
        failed = [False] * K
        calls0 = sum(c.stats.get("integrate_calls", 0) for c in self.conditions)
        for ci, cond in enumerate(self.conditions):
            o, n_c = self.offsets[ci], len(cond.recordings)
            ks = [k for k in range(K) if any(o <= i < o + n_c for i in actives[k])]
            if not ks:
                continue
            local = [[i - o for i in actives[k] if o <= i < o + n_c] for k in ks]
            steps = [labels[k] for k in ks] if labels is not None else common_steps
            preds = cond.predict_many([per_set[k][ci] for k in ks], local, common_steps=steps, coarse=coarse)
            for k, pred in zip(ks, preds):
                if pred is None:
                    failed[k] = True
                    continue
                for j in range(n_c):
                    out[k][o + j] = pred[j]
        self.stats["evaluations"] = self.stats.get("evaluations", 0) + K
        self.stats["integrate_calls"] = self.stats.get("integrate_calls", 0) + \
            sum(c.stats.get("integrate_calls", 0) for c in self.conditions) - calls0
        return [None if failed[k] else out[k] for k in range(K)]

    def __call__(self, values: dict[str, float]) -> list[np.ndarray]:
        pred = self.predict_many([values])[0]
        if pred is None:
            raise ComputationError(f"the joint model failed (non-finite output) for parameters {values}")
        return pred

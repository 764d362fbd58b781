"""The paper's model plus catalogue effects, as a predictor the fit engine can fit.

:class:`EffectModel` wraps a :class:`~plyfit.fit.predictor.BasePredictor` (same recordings,
grids, histories, interlayer) and adds the parameters of the chosen effects. Effects change
the inputs of :func:`plyfit.physics.model.integrate` (``Effect.inputs``) and transform the model
stress at the raw sample times of each recording (``Effect.transform``, in the order of
their ``stage``) before it is bin-averaged onto the fit grid with the same operator as the
measured stress. With every effect parameter at its null value the output is the baseline's.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..fit.predictor import BasePredictor, ModelPredictor, ParameterSpec
from .effects import Effect, SampleContext


class EffectModel(ModelPredictor):
    """``base`` extended by ``effects``; ``values`` may give starting values of effect parameters."""

    def __init__(self, base: BasePredictor, effects: Sequence[Effect],
                 values: dict[str, float] | None = None,
                 base_specs: Sequence[ParameterSpec] | None = None):
        super().__init__()
        self.base = base
        self.card = base.card
        self.recordings = base.recordings
        self.grids = base.grids
        self.effects = list(effects)
        values = values or {}
        specs = list(base_specs) if base_specs is not None else list(base.specs)
        for e in self.effects:
            specs += e.specs(values)
        self.specs = specs
        self.stats = base.stats
        self._stages = sorted(self.effects, key=lambda e: e.stage)
        self._sample_d = [np.asarray(r.displacement_mm, float) for r in self.recordings]
        self.tau_y_kPa = self.card.material.tau_y_Pa * 1e-3

    #: Evaluate every call at the coarse time step (:data:`plyfit.fit.predictor.COARSE`): set
    #: while the identifiability refits run (:func:`plyfit.diagnose.refit.absorb_many`).
    force_coarse: bool = False

    def predict_many(self, values_list, active=None, *, common_steps=False, coarse=False):
        return super().predict_many(values_list, active, common_steps=common_steps,
                                    coarse=coarse or self.force_coarse)

    @property
    def effect_names(self) -> list[str]:
        return [e.name for e in self.effects]

    def model_inputs(self, values, active=None):
        job = self.base.model_inputs(values, active)
        for e in self.effects:
            job = e.inputs(job, values, self.card)
        return job

    def model_output(self, values, job, trajectories):
        out = {}
        for i, h in job.index.items():
            g = self.grids[i]
            t = g.sample_time_s
            tau = trajectories[h].sample(t) * 1e-3
            if self._stages:
                ctx = SampleContext(time_s=t, displacement_mm=self._sample_d[i],
                                    rate_mm_min=self.recordings[i].rate_mm_min,
                                    history=job.histories[h], tau_y_kPa=self.tau_y_kPa)
                for e in self._stages:
                    tau = e.transform(tau, ctx, values)
            out[i] = g.average(tau)
        return out

"""Predictors: a model bound to recordings, evaluated on each recording's fit grid.

The fit engine (:func:`plyfit.fit.engine.fit`) knows nothing of the physics: it sees a predictor
with ``specs`` (the parameters, :class:`ParameterSpec`), ``recordings``, ``grids`` (the
measured data on the fit grid, :mod:`plyfit.fit.grid`) and a call
``predictor(values) -> list of arrays`` (model shear stress [kPa] on each recording's grid).

:class:`BasePredictor` is the paper's model (Eqs. 1-11 of Pierik et al. 2024) with the four
parameters G, k_min, a, m. Its evaluation is split into two hooks that extensions override
or wrap (``plyfit diagnose`` adds effects this way, see :class:`EffectPredictor`):

* :meth:`ModelPredictor.model_inputs` ``(values, active) -> ModelJob`` -- material, parameters,
  options, interlayer and sliding histories handed to :func:`plyfit.physics.model.integrate`
  (an effect may shift eta0, set ``kc_ratio``/``za0``, add slack or a ramp to the histories);
* :meth:`ModelPredictor.model_output` ``(values, job, trajectories) -> {recording: array}`` --
  the model on the grids (an effect may add an offset or correct the contact area).

Many parameter sets are evaluated at once by :meth:`ModelPredictor.predict_many`, which
stacks them into one ``integrate`` call (:mod:`plyfit.fit.batch`).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from ..errors import ComputationError, UsageError
from .batch import ModelJob, evaluate_jobs
from .grid import DEFAULT_GRID_POINTS, FitGrid, build_grid
from ..physics.model import PARAMETER_NAMES, Parameters, SlidingHistory
from ..io.recording import Recording, sliding_history_of

DEFAULT_SEGMENTS = 48

#: Short names accepted by ``--free`` (and by :func:`resolve_names`).
SHORT_NAMES = {"G": "G_Pa", "k_min": "k_min_per_s", "kmin": "k_min_per_s", "a": "a", "m": "m"}


@dataclass
class ParameterSpec:
    """One model parameter as the fit sees it.

    ``value`` is the start (and the value used when ``free`` is False); ``lower``/``upper``
    the bounds. ``log=True`` fits log(value) (positive parameters); ``log=False`` fits the
    value itself (parameters that may be zero or negative, e.g. an offset). ``spread`` sets
    the box of the multi-start around ``value``: a factor for log parameters (value/spread
    .. value*spread), a half-width for linear ones; ``None`` takes a quarter of the bound
    range on each side.
    """

    name: str
    value: float
    lower: float
    upper: float
    log: bool = True
    free: bool = True
    spread: float | None = None
    unit: str = ""
    description: str = ""

    def __post_init__(self):
        self.value, self.lower, self.upper = float(self.value), float(self.lower), float(self.upper)
        if not (self.lower < self.upper):
            raise UsageError(f"parameter {self.name}: lower bound {self.lower:g} must be below "
                             f"the upper bound {self.upper:g}")
        if self.log and self.lower <= 0:
            raise UsageError(f"parameter {self.name}: a log-scale parameter needs a lower bound > 0")
        if not (self.lower <= self.value <= self.upper):
            raise UsageError(f"parameter {self.name}: value {self.value:g} is outside its bounds "
                             f"[{self.lower:g}, {self.upper:g}]")

    # x is the variable the optimiser sees.
    def to_x(self, value: float) -> float:
        return math.log(value) if self.log else float(value)

    def from_x(self, x: float) -> float:
        return math.exp(x) if self.log else float(x)

    @property
    def x_bounds(self) -> tuple[float, float]:
        return self.to_x(self.lower), self.to_x(self.upper)

    def start_box(self, value: float | None = None) -> tuple[float, float]:
        """Multi-start box in x, centred on ``value`` (default: the spec's value), inside the bounds."""
        v = self.value if value is None else value
        lo, hi = self.x_bounds
        xv = self.to_x(min(max(v, self.lower), self.upper))
        if self.spread is None:
            half = 0.25 * (hi - lo)
        else:
            half = math.log(self.spread) if self.log else self.spread
        return max(lo, xv - half), min(hi, xv + half)

    def with_value(self, value: float, **changes) -> "ParameterSpec":
        return replace(self, value=float(value), **changes)


def base_specs(params: Parameters) -> list[ParameterSpec]:
    """The paper's four parameters with bounds around the card's values (decided here).

    G_Pa and k_min_per_s within a factor 20 and 50 of the card, a within a factor 1000
    (a trades off with m, Eq. 10), m in [0.2, 8]. The multi-start box is narrower (factors
    4, 5, 10, 2): wide enough to leave a poor card value, narrow enough to avoid spending
    evaluations on extreme kinetics (k dt >> 1 needs many steps). A zero card value
    (allowed for k_min, a) starts from a small positive value instead.
    """
    g = params.G_Pa
    k = params.k_min_per_s if params.k_min_per_s > 0 else 0.1
    a = params.a if params.a > 0 else 0.1
    m = min(max(params.m, 0.2), 8.0)
    return [
        ParameterSpec("G_Pa", g, g / 20, g * 20, spread=4.0, unit="Pa",
                      description="White-Metzner stiffness, Eq. (4)"),
        ParameterSpec("k_min_per_s", k, k / 50, k * 50, spread=5.0, unit="1/s",
                      description="minimum rate of the surface-chain kinetics, Eqs. (7), (10)"),
        ParameterSpec("a", a, a / 1000, a * 1000, spread=10.0, unit="(1/s)/(mm/s)^m",
                      description="rate-law prefactor, k_max = k_min + a V^m, Eq. (10)"),
        ParameterSpec("m", m, min(0.2, m), max(8.0, m), spread=2.0, unit="-",
                      description="rate-law exponent, Eq. (10)"),
    ]


def resolve_names(names: str | Sequence[str] | None, specs: Sequence[ParameterSpec]) -> list[str] | None:
    """Turn ``"G,k_min"`` or ``["G_Pa", "a"]`` into full spec names (UsageError for unknown ones)."""
    if names is None:
        return None
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    known = [s.name for s in specs]
    out: list[str] = []
    for n in names:
        full = n if n in known else SHORT_NAMES.get(n)
        if full is None or full not in known:
            short = [k for k, v in SHORT_NAMES.items() if v in known and k != "kmin"]
            raise UsageError(f"unknown parameter {n!r} in --free; expected some of "
                             f"{', '.join(short + [k for k in known if k not in SHORT_NAMES.values()])} "
                             f"(or {', '.join(known)})")
        if full not in out:
            out.append(full)
    if not out:
        raise UsageError("--free needs at least one parameter name")
    return out


class Predictor:
    """Protocol of the fit engine (a minimal predictor needs ``specs``, ``recordings``,
    ``grids`` and ``__call__``).

    ``__call__(values)`` returns, for every recording, the model shear stress [kPa] on its
    grid (``grids[i]``); it raises :class:`ComputationError` if the model fails.
    :meth:`predict_many` evaluates several parameter sets, returning ``None`` for a set
    whose model fails (the fit penalises it); ``active`` lists the recordings needed (the
    others may come back as None).
    """

    specs: list[ParameterSpec]
    recordings: list[Recording]
    grids: list[FitGrid]

    def __init__(self):
        self.stats: dict[str, int] = {"evaluations": 0, "integrate_calls": 0}

    def __call__(self, values: dict[str, float]) -> list[np.ndarray]:
        raise NotImplementedError

    def counting_copy(self) -> "Predictor":
        """A shallow copy (same recordings, grids, model) with counters of its own, for work
        that runs beside other work on the same predictor (e.g. a profile job)."""
        other = copy.copy(self)
        other.stats = {"evaluations": 0, "integrate_calls": 0}
        return other

    def predict_many(self, values_list: Sequence[dict[str, float]], active: Sequence[int] | None = None,
                     *, common_steps: bool = False, coarse: bool = False) -> list[list | None]:
        out = []
        for v in values_list:
            self.stats["evaluations"] = self.stats.get("evaluations", 0) + 1
            try:
                with np.errstate(all="ignore"):
                    pred = list(self(v))
                if not all(p is None or np.all(np.isfinite(p)) for p in pred):
                    pred = None
            except (ComputationError, UsageError, FloatingPointError, ValueError,
                    ZeroDivisionError, OverflowError):
                pred = None
            out.append(pred)
        return out

    def spec(self, name: str) -> ParameterSpec:
        for s in self.specs:
            if s.name == name:
                return s
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    @property
    def values(self) -> dict[str, float]:
        return {s.name: s.value for s in self.specs}


#: Options for the cheap screening of multi-start points (coarse time steps: the exponential
#: updates are stable for any step, so costs are approximate but ranked correctly).
COARSE = {"kinetic_steps": 3.0, "steps_per_mm": 30.0, "min_steps": 100, "max_steps": 2000}


class ModelPredictor(Predictor):
    """A predictor evaluated through :func:`plyfit.physics.model.integrate` (hooks: see module docstring)."""

    def model_inputs(self, values: dict[str, float], active: Sequence[int] | None = None) -> ModelJob:
        raise NotImplementedError

    def model_output(self, values: dict[str, float], job: ModelJob, trajectories) -> dict[int, np.ndarray]:
        """Model on the grids of the recordings in ``job.index``: sampled at the raw sample
        times and bin-averaged like the measured values."""
        out = {}
        for i, h in job.index.items():
            g = self.grids[i]
            out[i] = g.average(trajectories[h].sample(g.sample_time_s) * 1e-3)
        return out

    def predict_many(self, values_list, active=None, *, common_steps=False, coarse=False):
        """Batched evaluation; ``active`` is one list of recordings for all parameter sets, or
        one list per parameter set (sub-fits on different recordings in one stacked call)."""
        n_rec = len(self.recordings)
        if active is None:
            actives = [list(range(n_rec))] * len(values_list)
        elif len(active) and isinstance(active[0], (list, tuple, range)):
            actives = [list(a) for a in active]
        else:
            actives = [list(active)] * len(values_list)
        jobs = []
        for v, act in zip(values_list, actives):
            try:
                job = self.model_inputs(v, act)
                if coarse:
                    job = job.replace(options=replace(job.options, **COARSE))
            except (ComputationError, UsageError, FloatingPointError, ValueError,
                    ZeroDivisionError, OverflowError):
                job = None
            jobs.append(job)
        trajs = evaluate_jobs(jobs, common_steps=common_steps, stats=self.stats)
        out: list[list | None] = []
        for v, job, tr, active in zip(values_list, jobs, trajs, actives):
            if tr is None:
                out.append(None)
                continue
            try:
                with np.errstate(all="ignore"):
                    got = self.model_output(v, job, tr)
            except (ComputationError, UsageError, FloatingPointError, ValueError,
                    ZeroDivisionError, OverflowError):
                out.append(None)
                continue
            pred = [got.get(i) for i in range(len(self.recordings))]
            if not all(pred[i] is not None and np.all(np.isfinite(pred[i])) for i in active):
                out.append(None)
            else:
                out.append(pred)
        return out

    def __call__(self, values: dict[str, float]) -> list[np.ndarray]:
        pred = self.predict_many([values])[0]
        if pred is None:
            raise ComputationError(f"the model failed (non-finite output) for parameters {values}")
        return pred

    def with_effect(self, specs: Sequence[ParameterSpec], *,
                    inputs: Callable[[ModelJob, dict], ModelJob] | None = None,
                    output: Callable[[dict, dict, ModelJob], dict] | None = None) -> "EffectPredictor":
        """This predictor extended by effect parameters ``specs`` (see :class:`EffectPredictor`)."""
        return EffectPredictor(self, specs, inputs=inputs, output=output)


def varying_history(rec: Recording, rel_floor: float = 1e-5) -> SlidingHistory:
    """The sliding history of a varying-rate recording: its measured d(t), piecewise linear.

    The knots are chosen by the Douglas-Peucker rule: the chord between two knots is split
    at the sample farthest from it while that sample is more than ``tol`` away, with ``tol``
    (2 + sqrt(2 ln n)) times the displacement noise sigma (above the largest of n noise
    deviations; sigma from the median absolute second difference of d, which a
    piecewise-linear d(t) does not feel) and at least ``rel_floor`` of the travel.
    So rate jumps stay jumps (a knot at the samples around each corner; the instantaneous
    V of Eq. 10 changes within one sample interval) while encoder noise is not turned into
    velocity noise -- a moving average, as :func:`plyfit.io.recording.sliding_history_of`
    uses for ramps, would smear a 5 -> 125 mm/min jump over ~1 % of the test.
    """
    t = np.asarray(rec.time_s, dtype=float)
    d = np.maximum.accumulate(np.asarray(rec.displacement_mm, dtype=float))
    travel = float(d[-1] - d[0])
    d2 = np.diff(d, 2)
    sigma = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0) if d2.size else 0.0
    # the largest of n Gaussian deviations is about sqrt(2 ln n) sigma: beyond it, a corner
    tol = max((2.0 + math.sqrt(2.0 * math.log(max(t.size, 2)))) * sigma, rel_floor * max(travel, 1e-12))
    keep = np.zeros(t.size, bool)
    keep[[0, -1]] = True
    stack = [(0, t.size - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        seg = slice(i + 1, j)
        chord = d[i] + (d[j] - d[i]) * (t[seg] - t[i]) / (t[j] - t[i])
        dev = np.abs(d[seg] - chord)
        k = int(np.argmax(dev))
        if dev[k] > tol:
            k += i + 1
            keep[k] = True
            stack += [(i, k), (k, j)]
    return SlidingHistory.from_displacement(t[keep] - t[0], d[keep])


class BasePredictor(ModelPredictor):
    """The paper's model for a card and recordings (parameters G_Pa, k_min_per_s, a, m).

    Sliding histories come from :func:`plyfit.io.recording.sliding_history_of` (for a
    varying-rate recording: its measured d(t), :func:`varying_history`); recordings at one
    constant rate share one history (the longest of them), so replicates cost nothing extra. The interlayer is the card's full h(x) compressed to ``segments`` adaptive
    segments (``Interlayer.compressed``: ~0.05 % peak error at 48); one ``integrate``
    call per evaluation.
    """

    def __init__(self, card, recordings: Sequence[Recording], *, segments: int = DEFAULT_SEGMENTS,
                 grid_points: int = DEFAULT_GRID_POINTS, compression: str = "adaptive",
                 specs: Sequence[ParameterSpec] | None = None):
        super().__init__()
        if not recordings:
            raise UsageError("give at least one recording")
        if segments < 1:
            raise UsageError(f"--segments must be >= 1, got {segments}")
        self.card = card
        self.recordings = list(recordings)
        self.grids = [build_grid(r, grid_points) for r in self.recordings]
        self.interlayer = card.interlayer_full.compressed(segments, compression)
        self.segments = self.interlayer.n_segments
        self.specs = list(specs) if specs is not None else base_specs(card.parameters)
        self.histories, self.history_of = self._unique_histories()

    def _unique_histories(self) -> tuple[list[SlidingHistory], list[int]]:
        hists: list[SlidingHistory] = []
        of: list[int] = []
        const: dict[float, int] = {}
        for rec in self.recordings:
            h = varying_history(rec) if getattr(rec, "varying_rate", False) else sliding_history_of(rec)
            if h.kind == "velocity" and h.time_s.size == 2 and h.velocity_mm_s[0] == h.velocity_mm_s[1]:
                key = round(float(h.velocity_mm_s[0]), 12)
                if key in const:
                    k = const[key]
                    if h.duration_s > hists[k].duration_s:
                        hists[k] = h
                    of.append(k)
                    continue
                const[key] = len(hists)
            of.append(len(hists))
            hists.append(h)
        return hists, of

    def parameters_of(self, values: dict[str, float]) -> Parameters:
        base = self.card.parameters.as_dict()
        fallback = {s.name: s.value for s in self.specs}
        return Parameters.from_mapping({n: values.get(n, fallback.get(n, base[n])) for n in PARAMETER_NAMES})

    def model_inputs(self, values, active=None) -> ModelJob:
        active = range(len(self.recordings)) if active is None else active
        needed = sorted({self.history_of[i] for i in active})
        pos = {h: k for k, h in enumerate(needed)}
        return ModelJob(material=self.card.material, params=self.parameters_of(values),
                        options=self.card.options, interlayer=self.interlayer,
                        histories=[self.histories[h] for h in needed],
                        index={i: pos[self.history_of[i]] for i in active})


class EffectPredictor(ModelPredictor):
    """A predictor plus extra parameters that change the model's inputs and/or output.

    ``inputs(job, values) -> job`` may replace material, params, options, interlayer or
    histories (keeping ``job.index`` consistent); ``output(pred, values, job) -> pred`` maps
    ``{recording: model kPa on its grid}`` to the corrected one. Both see all parameter
    values (base and effect). Stacked evaluation still applies to jobs that share material,
    options and interlayer.
    """

    def __init__(self, base: ModelPredictor, specs: Sequence[ParameterSpec], *, inputs=None, output=None):
        super().__init__()
        clash = {s.name for s in specs} & set(base.names)
        if clash:
            raise UsageError(f"effect parameters {sorted(clash)} already exist")
        self.base = base
        self.recordings = base.recordings
        self.grids = base.grids
        self.specs = list(base.specs) + list(specs)
        self.stats = base.stats  # one count for everything evaluated on these recordings
        self._inputs = inputs
        self._output = output

    def model_inputs(self, values, active=None) -> ModelJob:
        job = self.base.model_inputs(values, active)
        return self._inputs(job, values) if self._inputs is not None else job

    def model_output(self, values, job, trajectories):
        out = self.base.model_output(values, job, trajectories)
        return self._output(out, values, job) if self._output is not None else out

    def __getattr__(self, name):  # card, interlayer, histories, ... of the base model
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

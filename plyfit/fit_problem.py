"""The least-squares problem of a fit: residual vector, Jacobian and solver on a predictor.

Residuals are ``w * (measured - model)`` on the fit grids of the active recordings (weights
from :func:`plyfit.fit_grid.point_weights`), as a function of x: log(value) for log-scale
parameters, the value itself otherwise. A parameter set whose model fails (non-finite
output, an exception in the model) gets the constant residual :data:`PENALTY_KPA` on every
point -- a cost far above any physical misfit -- so the optimiser backs off; the objective
never raises.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from .errors import UsageError
from .fit_grid import point_weights
from .fit_predictor import ParameterSpec, Predictor

PENALTY_KPA = 1.0e3
FD_STEP = 1e-4  # finite-difference step in x (relative 1e-4 for log parameters)


@dataclass
class Solution:
    x: np.ndarray
    cost: float          # sum of squared (or robust-loss) weighted residuals, i.e. 2 * scipy's cost
    residuals: np.ndarray
    success: bool
    status: int
    message: str
    nfev: int
    njev: int


class FitProblem:
    """Weighted least squares of ``predictor`` over recordings ``active`` with ``free`` parameters.

    ``fixed`` overrides the values of non-free parameters; ``specs`` overrides individual
    specs (bounds) by name; ``masks`` selects grid points per recording (True = used).
    """

    def __init__(self, predictor: Predictor, active: Sequence[int], free: Sequence[str], *,
                 fixed: dict[str, float] | None = None, specs: dict[str, ParameterSpec] | None = None,
                 weights: str = "equal", robust: bool = False,
                 masks: dict[int, np.ndarray] | None = None):
        self.predictor = predictor
        self.active = list(active)
        if not self.active:
            raise UsageError("no recordings to fit")
        all_specs = {s.name: s for s in predictor.specs}
        all_specs.update(specs or {})
        self.specs = all_specs
        unknown = [n for n in free if n not in all_specs]
        if unknown:
            raise UsageError(f"unknown free parameters {unknown}")
        self.free = list(free)
        self.free_specs = [all_specs[n] for n in self.free]
        self.values0 = {n: s.value for n, s in all_specs.items()}
        self.values0.update(fixed or {})
        self.robust = robust
        self.weights_mode = weights
        w, self.weight_info = point_weights(predictor.recordings, predictor.grids, self.active, weights)
        self.curve_weight = w
        masks = masks or {}
        self.sel = {i: (np.asarray(masks[i], bool) if i in masks else
                        np.ones(predictor.grids[i].n_points, bool)) for i in self.active}
        meas, wt, owner = [], [], []
        for i in self.active:
            g = predictor.grids[i]
            m = g.measured_median_kPa if robust else g.measured_kPa
            meas.append(m[self.sel[i]])
            wt.append(np.full(int(self.sel[i].sum()), w[i]))
            owner.append(np.full(int(self.sel[i].sum()), i))
        self.measured = np.concatenate(meas)
        self.w = np.concatenate(wt)
        self.owner = np.concatenate(owner)
        self.n = int(self.measured.size)
        lo, hi = zip(*(s.x_bounds for s in self.free_specs)) if self.free_specs else ((), ())
        self.lower, self.upper = np.array(lo, float), np.array(hi, float)
        self.loss = "soft_l1" if robust else "linear"
        self.f_scale = 1.0

    def subproblem(self, free: Sequence[str], *, fixed: dict[str, float] | None = None,
                   active: Sequence[int] | None = None,
                   specs: dict[str, ParameterSpec] | None = None) -> "FitProblem":
        """The same problem (weights mode, loss, masks, spec overrides) with other free
        parameters, fixed values or recordings. Weights are recomputed for ``active``."""
        act = self.active if active is None else list(active)
        sub = FitProblem(self.predictor, act, free, fixed={**self.values0, **(fixed or {})},
                         specs={**self.specs, **(specs or {})}, weights=self.weights_mode,
                         robust=self.robust, masks={i: m for i, m in self.sel.items() if i in act})
        sub.f_scale = self.f_scale
        return sub

    @property
    def p(self) -> int:
        return len(self.free)

    # --- parameter transforms -------------------------------------------------------------
    def values_of(self, x) -> dict[str, float]:
        v = dict(self.values0)
        for s, xi in zip(self.free_specs, np.asarray(x, float)):
            v[s.name] = s.from_x(float(xi))
        return v

    def x_of(self, values: dict[str, float] | None = None) -> np.ndarray:
        values = self.values0 if values is None else {**self.values0, **values}
        x = np.array([s.to_x(min(max(values[s.name], s.lower), s.upper)) for s in self.free_specs])
        return np.clip(x, self.lower, self.upper) if x.size else x

    # --- residuals --------------------------------------------------------------------------
    def model_vector(self, pred) -> np.ndarray | None:
        if pred is None:
            return None
        return np.concatenate([pred[i][self.sel[i]] for i in self.active])

    def residual_of(self, pred) -> np.ndarray:
        mv = self.model_vector(pred)
        if mv is None:
            return np.full(self.n, PENALTY_KPA)
        return self.w * (self.measured - mv)

    def predict_x(self, xs: Sequence[np.ndarray], *, common_steps=False, coarse=False):
        return self.predictor.predict_many([self.values_of(x) for x in xs], self.active,
                                           common_steps=common_steps, coarse=coarse)

    def residuals_many(self, xs, **kw) -> list[np.ndarray]:
        return [self.residual_of(p) for p in self.predict_x(xs, **kw)]

    def fun(self, x) -> np.ndarray:
        return self.residuals_many([x])[0]

    def cost_of(self, r: np.ndarray) -> float:
        """Sum of squares, or the robust loss sum_i f_scale^2 rho((r_i/f_scale)^2) (soft_l1)."""
        if self.loss == "linear":
            return float(r @ r)
        z = (r / self.f_scale) ** 2
        return float(self.f_scale ** 2 * np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)))

    def jacobian(self, x, *, central: bool = False) -> np.ndarray:
        """d residual / dx by finite differences, all points in one stacked model call."""
        x = np.asarray(x, float)
        steps = []
        for j, s in enumerate(self.free_specs):
            h = FD_STEP if s.log else FD_STEP * max(abs(x[j]), 0.01 * (self.upper[j] - self.lower[j]))
            steps.append(h)
        pts = [x]
        sign = []
        for j, h in enumerate(steps):
            e = np.zeros_like(x)
            if central:
                lo_ok = x[j] - h >= self.lower[j]
                hi_ok = x[j] + h <= self.upper[j]
                e[j] = h
                pts += [x + e if hi_ok else x, x - e if lo_ok else x]
                sign.append((h if hi_ok else 0.0) + (h if lo_ok else 0.0))
            else:
                s_ = 1.0 if x[j] + h <= self.upper[j] else -1.0
                e[j] = s_ * h
                pts.append(x + e)
                sign.append(s_ * h)
        res = self.residuals_many(pts, common_steps=True)
        J = np.empty((self.n, self.p))
        for j in range(self.p):
            if central:
                J[:, j] = (res[1 + 2 * j] - res[2 + 2 * j]) / sign[j] if sign[j] else 0.0
            else:
                J[:, j] = (res[1 + j] - res[0]) / sign[j]
        bad = ~np.isfinite(J) | (np.abs(J) > 1e8)
        J[bad] = 0.0
        return J

    # --- solver -----------------------------------------------------------------------------
    def solve(self, x0, *, max_nfev: int = 60, tol: float = 1e-8) -> Solution:
        x0 = np.clip(np.asarray(x0, float), self.lower, self.upper)
        if self.p == 0:
            r = self.fun(x0)
            return Solution(x0, self.cost_of(r), r, True, 1, "no free parameters", 1, 0)
        # least_squares wants x0 strictly inside the bounds
        span = self.upper - self.lower
        x0 = np.clip(x0, self.lower + 1e-10 * span, self.upper - 1e-10 * span)
        res = least_squares(self.fun, x0, jac=lambda x: self.jacobian(x), bounds=(self.lower, self.upper),
                            method="trf", loss=self.loss, f_scale=self.f_scale, x_scale=1.0,
                            ftol=tol, xtol=tol, gtol=tol, max_nfev=max_nfev)
        r = res.fun
        return Solution(res.x, self.cost_of(r), r, bool(res.status > 0), int(res.status),
                        str(res.message), int(res.nfev), int(res.njev or 0))

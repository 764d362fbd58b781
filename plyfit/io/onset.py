"""What the measured d(t) says about a test: when the ply starts to move, when it stops,
and whether the test ran at one constant rate.

Both are decided from the data in ways that do not depend on the sampling rate: the start
of motion is the corner of a hinge fitted to d(t) and to the stress together (a fit over a
window of the *travel*, not over a number of samples), and the constant-rate test compares
slopes over pieces of the travel.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

# The hinge fit sees d(t) up to this fraction of the total travel past the start (and at
# least ONSET_MIN_MOVING moving samples): short enough that an actuator's start-up ramp
# bends it little, long enough to hold several samples at 10 Hz.
ONSET_WINDOW = 0.02
ONSET_MIN_MOVING = 4
ONSET_MAX_SAMPLES = 4000   # samples the hinge fit looks at (more are thinned evenly)
ONSET_GRID = 200
ONSET_SNAP = 1e-3          # of the local sample interval

# End of motion: a hinge (moving, then at rest) fitted to d(t) over the last ONSET_WINDOW of
# the travel and the samples after it; the ply is at rest after the corner when d(t) there
# moves at less than END_REST_SHARE of the rate before it.
END_REST_SHARE = 0.1
END_MIN_AT_REST = 2
END_REST_NOISE = 10.0
END_REST_TRAVEL = 1e-3

# Varying-rate test: the travel between VARYING_FROM and VARYING_TO (after any start-up
# ramp, before any stop) is cut into VARYING_PIECES equal pieces of displacement; the test
# is "varying" when the fastest piece is more than VARYING_RATIO times the slowest and d(t)
# departs from one straight line by more than VARYING_DEVIATION of the travel.
VARYING_FROM, VARYING_TO = 0.20, 0.95
VARYING_PIECES = 6
VARYING_RATIO = 1.25
VARYING_DEVIATION = 0.01


@dataclass(frozen=True)
class Onset:
    """Start of motion: time ``t0_s`` [s] on the file's clock and displacement ``d0_mm``
    [mm] there (the level of the hold before motion)."""

    t0_s: float
    d0_mm: float


def _hinge_sse(t: np.ndarray, y: np.ndarray, t0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares misfit of y = c + s * max(0, t - t0) for each corner ``t0`` (vector).

    Returns (SSE, c): linear least squares in (c, s) for every t0, in closed form; the
    residuals are summed directly (not as syy - s sxy) to keep SSE accurate near zero.
    """
    x = np.maximum(0.0, t[None, :] - t0[:, None])
    xm = x.mean(axis=1, keepdims=True)
    yc = y - y.mean()
    xc = x - xm
    sxx = np.einsum("ij,ij->i", xc, xc)
    slope = np.divide(xc @ yc, sxx, out=np.zeros(t0.size), where=sxx > 0)
    r = yc[None, :] - slope[:, None] * xc
    sse = np.einsum("ij,ij->i", r, r)
    c = y.mean() - slope * xm[:, 0]
    return sse, c


def _snap(t: np.ndarray, t0: float) -> float:
    """A corner within ONSET_SNAP of a sample interval from a sample is that sample."""
    k = int(np.clip(np.searchsorted(t, t0), 1, t.size - 1))
    near = k - 1 if t0 - t[k - 1] <= t[k] - t0 else k
    if abs(t0 - t[near]) <= ONSET_SNAP * (t[k] - t[k - 1]):
        return float(t[near])
    return float(t0)


def _refined_min(cost, grid: np.ndarray) -> tuple[float, float]:
    """Minimum (x, f) of a scalar ``cost`` (vectorised) on ``grid``, refined around the best."""
    values = cost(grid)
    k = int(np.argmin(values))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    best = minimize_scalar(lambda x: float(cost(np.array([x]))[0]), bounds=(a, b), method="bounded",
                           options={"xatol": 1e-10 * max(grid[-1] - grid[0], 1e-12)})
    if best.fun <= values[k]:
        return float(best.x), float(best.fun)
    return float(grid[k]), float(values[k])


def motion_onset(time_s: np.ndarray, displacement_mm: np.ndarray,
                 stress_kPa: np.ndarray) -> Onset:
    """The start of motion from a joint hinge fit of d(t) and of the stress.

    Near the start both are fitted with a hinge sharing one corner t0,
    d = d0 + V max(0, t - t0) and tau = tau0 + S max(0, t - t0), over the samples up to
    ONSET_WINDOW of the travel past the start. Each misfit is divided by its own noise
    variance (the residual variance of its separate best hinge), so the quieter signal
    leads: a clean d(t) pins t0 exactly, a coarse encoder lets the force's rise help.
    The corner is searched on a grid and refined; it is never before the first sample.
    For data that follow the hinge exactly the result is the true t0 at any sampling rate.

    Args:
        time_s: sample times [s], strictly increasing.
        displacement_mm: d(t) [mm], moving forward.
        stress_kPa: shear stress [kPa] at the same samples.
    """
    t = np.asarray(time_s, float)
    d = np.asarray(displacement_mm, float)
    s = np.asarray(stress_kPa, float)
    travel = float(d.max() - d.min())
    past = np.nonzero(d - d[0] > ONSET_WINDOW * travel)[0]
    i_end = int(past[0]) if past.size else t.size - 1
    first = np.nonzero(d - d[0] > 0.1 * ONSET_WINDOW * travel)[0]
    i_end = min(t.size - 1, max(i_end, (int(first[0]) if first.size else 0) + ONSET_MIN_MOVING))
    # The hold before the departure enters up to twice the moving window's duration; a window
    # of more than ONSET_MAX_SAMPLES is thinned evenly (an exact hinge stays exact).
    i_dep = int(first[0]) if first.size else 0
    i_beg = int(np.searchsorted(t, t[i_dep] - 2.0 * (t[i_end] - t[i_dep]), side="left"))
    idx = np.arange(i_beg, i_end + 1)
    if idx.size > ONSET_MAX_SAMPLES:
        idx = np.unique(np.append(idx[::int(np.ceil(idx.size / ONSET_MAX_SAMPLES))], i_end))
    tw, dw, sw = t[idx], d[idx], s[idx]
    if tw.size < 4:
        return Onset(float(t[0]), float(d[0]))
    lo, hi = float(tw[0]), float(tw[-3])   # at least two samples after the corner
    grid = np.linspace(lo, hi, ONSET_GRID)
    dof = max(tw.size - 3, 1)
    # Noise variance of each signal: the residual of its own best hinge (floored for exact data).
    var_d = max(_refined_min(lambda x: _hinge_sse(tw, dw, x)[0], grid)[1] / dof,
                (1e-9 * max(travel, 1e-12)) ** 2)
    var_s = max(_refined_min(lambda x: _hinge_sse(tw, sw, x)[0], grid)[1] / dof,
                (1e-9 * max(float(np.ptp(sw)), 1e-12)) ** 2)
    t0, _ = _refined_min(lambda x: _hinge_sse(tw, dw, x)[0] / var_d + _hinge_sse(tw, sw, x)[0] / var_s,
                         grid)
    # A corner within ONSET_SNAP of a sample interval from a sample is that sample (rounding
    # of d in the file moves it by that little); at the first sample: moving from the start.
    t0 = _snap(t, t0)
    if t0 <= t[0]:
        return Onset(float(t[0]), float(d[0]))
    d0 = float(_hinge_sse(tw, dw, np.array([t0]))[1][0])
    return Onset(t0, d0)


def motion_end(time_s: np.ndarray, displacement_mm: np.ndarray) -> float | None:
    """The time [s] the ply stops moving, when samples at rest follow it; None otherwise.

    A hinge d = c - V max(0, t_s - t) (moving at V up to t_s, at rest after) is fitted to
    the samples from the last ONSET_WINDOW of the travel to the end of the record. The ply is
    taken to be at rest after t_s when at least END_MIN_AT_REST samples follow it and their
    least-squares slope is below END_REST_SHARE of V, and when at V the ply would have moved
    by more than END_REST_NOISE times the hinge's noise and END_REST_TRAVEL of the travel in
    that time; a record that moves on to its last sample gives None. Like
    :func:`motion_onset` this looks at a share of the travel, not at a number of samples, so
    it does not depend on the sampling rate.
    """
    t = np.asarray(time_s, float)
    d = np.asarray(displacement_mm, float)
    travel = float(d.max() - d.min())
    if travel <= 0:
        return None
    first = int(np.argmax(d >= d.max() - ONSET_WINDOW * travel))
    idx = np.arange(first, t.size)
    if idx.size < END_MIN_AT_REST + 3:
        return None
    if idx.size > ONSET_MAX_SAMPLES:
        idx = np.unique(np.concatenate([idx[::int(np.ceil(idx.size / ONSET_MAX_SAMPLES))], idx[-1:]]))
    tw, dw = t[idx], d[idx]
    # reversed time: y = c + s max(0, tau - tau_s) with tau = -t is the hinge above
    tau, y = -tw[::-1], dw[::-1]
    grid = np.linspace(float(tau[END_MIN_AT_REST]), float(tau[-3]), ONSET_GRID)
    tau_s, sse = _refined_min(lambda x: _hinge_sse(tau, y, x)[0], grid)
    t_s = _snap(t, -tau_s)
    rest = t > t_s
    moving = (t >= tw[0]) & (t <= t_s)
    if rest.sum() < END_MIN_AT_REST or moving.sum() < 2:
        return None
    v_move = np.polyfit(t[moving], d[moving], 1)[0]
    v_rest = np.polyfit(t[rest], d[rest], 1)[0]
    if v_move <= 0 or abs(v_rest) >= END_REST_SHARE * v_move:
        return None
    # A rest must be long enough to be told from a slow motion under d's noise and resolution:
    # at the rate before it the ply would have moved by END_REST_NOISE times the hinge's noise
    # and END_REST_TRAVEL of the travel (two samples alike at 2 mm/min and a 1 um encoder are
    # not a rest).
    sd = float(np.sqrt(sse / max(tau.size - 3, 1)))
    if v_move * (t[-1] - t_s) < max(END_REST_NOISE * sd, END_REST_TRAVEL * travel):
        return None
    return float(t_s)


def return_start(time_s: np.ndarray, displacement_mm: np.ndarray, i_peak: int, i_below: int) -> int:
    """The first sample of a return stroke: after the corner of a hinge d = c - s max(0, t - t_r)
    (at rest, then running back) fitted from the maximum ``i_peak`` to ``i_below``, the first
    sample clearly below it, and as far again; ``i_below`` itself when too few samples."""
    t = np.asarray(time_s, float)
    d = np.asarray(displacement_mm, float)
    i_end = min(t.size - 1, i_below + max(i_below - i_peak, 2))
    tw, dw = t[i_peak:i_end + 1], d[i_peak:i_end + 1]
    if tw.size < 5:
        return int(i_below)
    t_r, _ = _refined_min(lambda x: _hinge_sse(tw, dw, x)[0], np.linspace(tw[0], tw[-3], ONSET_GRID))
    k = int(np.searchsorted(t, _snap(t, t_r), side="right"))   # first sample after the corner
    return int(min(max(k, i_peak + 1), i_below))


def piece_rates_mm_min(time_s: np.ndarray, displacement_mm: np.ndarray) -> np.ndarray:
    """Sliding rate [mm/min] of each piece of the travel (see the module constants).

    d(t) from VARYING_FROM to VARYING_TO of the travel is cut into VARYING_PIECES pieces of
    equal displacement; each piece's rate is the least-squares slope of d against t.
    Pieces with fewer than 3 samples are left out.
    """
    t = np.asarray(time_s, float)
    d = np.asarray(displacement_mm, float)
    d_end = float(d[-1] - d[0])
    edges = d[0] + d_end * np.linspace(VARYING_FROM, VARYING_TO, VARYING_PIECES + 1)
    rates = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (d >= lo) & (d <= hi)
        if sel.sum() >= 3 and np.ptp(t[sel]) > 0:
            rates.append(np.polyfit(t[sel], d[sel], 1)[0] * 60.0)
    return np.asarray(rates)


def varying_rate_evidence(time_s: np.ndarray, displacement_mm: np.ndarray) -> str | None:
    """Why d(t) is clearly not one straight line, or None when it is (a constant-rate test).

    Varying: the piece rates (:func:`piece_rates_mm_min`) span more than VARYING_RATIO and
    d(t) over the same span departs from its best straight line by more than
    VARYING_DEVIATION of the travel. The first VARYING_FROM of the travel is not looked
    at, so an actuator's start-up ramp of a constant-rate test does not count.
    """
    t = np.asarray(time_s, float)
    d = np.asarray(displacement_mm, float)
    rates = piece_rates_mm_min(t, d)
    if rates.size < 2 or rates.min() <= 0:
        return None
    if rates.max() / rates.min() <= VARYING_RATIO:
        return None
    d_end = float(d[-1] - d[0])
    sel = (d >= d[0] + VARYING_FROM * d_end) & (d <= d[0] + VARYING_TO * d_end)
    line = np.polyval(np.polyfit(t[sel], d[sel], 1), t[sel])
    dev = float(np.max(np.abs(d[sel] - line)))
    if dev <= VARYING_DEVIATION * d_end:
        return None
    return (f"the rate of d(t) changes from {rates.min():.3g} to {rates.max():.3g} mm/min "
            f"(d departs {dev:.3g} mm from one straight line)")

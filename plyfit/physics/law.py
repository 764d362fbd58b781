"""The transient friction model as an incremental contact-point law (vectorised over points).

A forming code asks, at every contact point and every increment: given the time step dt and the
slip increment over it, what is the shear traction at the end of the increment? This module
answers with the model of Pierik et al. 2024 (Composites A 108040) over the segments of a
compressed h(x), one state per point:

    gdot_t = (V - 2 V_s)/h,  V_s = V_s,inf Z^s                     Eqs. (1), (8)
    tau_12 + lambda(gdot_t) dtau_12/dt = eta(gdot_t) gdot_t         Eq. (4), lambda = eta/G
    dZ/dt = A(Z^a; k_min, k_max(|V|)) Z                             Eqs. (6), (7), (10)
    tau = sum_j w_j tau_12,j + tau_y                                Eqs. (2), (5)

with the numerics of :func:`plyfit.physics.model.integrate` (exact exponential update of Eq. (4)
with coefficients at the step midpoint; exact solution of the linear 3-state system with the
rates at a 2nd-order extrapolation of Z^a to the midpoint; stress-based slip onset with the
crossing time credited to the next step). Driven with the increments of the time grid of
``plyfit simulate`` it reproduces ``simulate`` to rounding; driven with any other dt it is the
same 2nd-order scheme on the host's grid, stable for any dt (1e-7 s to 0.1 s and beyond).

Speed (``python benchmarks/bench_export.py``): the points go through in cache-sized chunks
with preallocated work arrays; a chunk whose kinetic arguments are all small (explicit
increments) takes the Taylor polynomial of the kinetic step instead of its closed form (the
same numbers to rounding; the order by the one rule of :func:`taylor_threshold`, which the C
and Fortran kernels read too), rows of segments that have not started skip their kinetics, and
no BLAS call is made (OpenBLAS threads spin after a call and take the second core). The
result does not depend on the chunking beyond rounding.

Beyond the paper (which treats constant forward sliding only), defined here
---------------------------------------------------------------------------
* **Signed slip and 2D in-plane slip.** The slip velocity is a vector V = ds/dt in the plane of
  the interface; the law is isotropic in that plane. Each segment carries the in-plane shear
  stress vector tau_12 = (tau_x, tau_y). With the upper-convected derivative of the
  White-Metzner model (Eq. 3), the shear components of a planar Couette flow in any in-plane
  direction obey Eq. (4) component by component (the normal stresses it creates do not feed
  back), so  tau + lambda dtau/dt = eta(|gdot_t|) gdot_t  with the vector true shear rate
  gdot_t = (V - 2 V_s)/h, V_s = V_s,inf Z^s V/|V| along the slip velocity (Eq. 1 as vectors),
  i.e. gdot_t = e (|V|/h - Z^s max(0, |V|/h - gdot_c)), e = V/|V|. The kinetics (Eqs. 6-7,
  10) are driven by |V|. 1D signed slip is the special case along one axis.
* **Stop (V = 0).** gdot_t = 0: the stress of every segment relaxes with lambda0 = eta0/G
  towards zero; the states keep evolving at k_max(0) = k_min (Eq. 10; k_min + a for m = 0),
  exactly the model's equations at V = 0. A segment that has not reached tau_c2 does not start
  its kinetics at rest.
* **Restart.** Nothing is reset: the stress builds up again from its relaxed value and the
  states continue from where they are (the model has no healing term beyond k_e), so a
  restart after a short stop shows a smaller peak than the virgin interface.
* **Reversal.** tau_12 is signed: after a reversal it relaxes through zero towards the new
  direction with lambda(|gdot_t|); the slip states are direction-free (Z^s keeps its value).
  Slip onset compares |tau_12| with tau_c2.
* **Yield stress.** tau_y (fibre-fibre contact, Eq. 5) opposes the current slip direction, or
  the last one while the interface is at rest; a virgin interface at rest carries no tau_y.
* **Temperature.** If the card has an Arrhenius shift of eta0, ``temperature_C`` shifts eta0
  by a_T = exp(E/R (1/T - 1/T_card)); by time-temperature superposition of the Cross model
  (eta(gdot; T) = a_T eta_card(a_T gdot)) the critical shear rate of Eq. (9) becomes
  gdot_c/a_T exactly. G, tau_c2, tau_y, k_min, a, m keep the card's values (the paper has no
  temperature dependence for them). A card without a shift ignores the temperature.
* **Normal pressure.** The model has none (the paper tests at 15 kPa normal pressure): the
  traction does not depend on the contact pressure.
* **Variable dt.** The midpoint extrapolation of Z^a uses the ratio dt/dt_prev (capped at 1,
  so a step much longer than the previous one falls back towards first order for that step).

State layout (shared by the exported C, Fortran and Python kernels)
------------------------------------------------------------------
``state`` is a float64 array of shape (state_size, n_points): column i is the state of point
i, the same doubles in the same order as the C kernel's ``double *state``. With N segments,
state_size = 3 + 6 N::

    0            e_x   last slip direction (0, 0 for a virgin interface)
    1            e_y
    2            dt_prev_s   the previous time step (0 before the first)
    3 + 0N + j   tau_x,j [Pa]   in-plane shear stress of segment j (tau_12 in 1D)
    3 + 1N + j   tau_y,j [Pa]
    3 + 2N + j   1 - Z^a_j      (so that an all-zero state is the virgin interface)
    3 + 3N + j   Z^d_j
    3 + 4N + j   1 - Z^a_j at the start of the previous step
    3 + 5N + j   onset code: 0 = tau_c2 not reached yet; >= 1: kinetics running, and
                 code - 1 [s] is the time credit of the crossing to add to the next step

An all-zero state is a virgin interface at rest (hosts that zero-initialise their state
variables need no init call). Drive a state either with :meth:`Law.step` (1D) or with
:meth:`Law.step_2d`, not both.

This module uses numpy only and imports nothing else from plyfit at run time:
``plyfit export --format python`` ships it unchanged, with the card's constants appended.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

R_GAS_J_MOL_K = 8.314   # as plyfit.physics.viscosity (wjbg/RheoModels.jl)
KELVIN = 273.15
HEADER = 3              # e_x, e_y, dt_prev
PER_SEGMENT = 6         # tau_x, tau_y, 1 - Za, Zd, 1 - Za_prev, onset code
FIELDS = ("tau_x_Pa", "tau_y_Pa", "one_minus_Za", "Zd", "one_minus_Za_prev", "onset")


@dataclass(frozen=True)
class LawConstants:
    """Everything the law needs, in SI units (plus ``a`` in (1/s)/(mm/s)^m, Eq. 10).

    h_m, weight: segment thickness [m] and width fraction (sum 1) of the compressed h(x).
    G_Pa, k_min_per_s, a, m: the four model parameters. eta0_Pa_s, tau_star_Pa, n: Cross
    viscosity (Eq. 11) at ``temperature_C``. gdot_c_per_s: eta(gdot_c) gdot_c = tau_c2 (Eq. 9).
    activation_energy_J_mol: Arrhenius shift of eta0 (None: the card has none).
    slip_onset: ``stress`` (kinetics start when |tau_12| reaches tau_c2) or ``immediate``.
    """

    h_m: tuple
    weight: tuple
    G_Pa: float
    k_min_per_s: float
    a: float
    m: float
    eta0_Pa_s: float
    tau_star_Pa: float
    n: float
    tau_c2_Pa: float
    tau_y_Pa: float
    gdot_c_per_s: float
    temperature_C: float
    activation_energy_J_mol: float | None = None
    slip_onset: str = "stress"
    name: str = ""
    source: str = ""

    def __post_init__(self):
        h = tuple(float(x) for x in np.ravel(self.h_m))
        w = np.asarray(np.ravel(self.weight), dtype=float)
        if len(h) == 0 or len(h) != w.size:
            raise ValueError("h_m and weight must be non-empty and of the same length")
        if min(h) <= 0 or np.any(w < 0) or w.sum() <= 0:
            raise ValueError("h_m must be > 0 and weights >= 0 with a positive sum")
        if self.slip_onset not in ("stress", "immediate"):
            raise ValueError(f"slip_onset must be 'stress' or 'immediate', got {self.slip_onset!r}")
        object.__setattr__(self, "h_m", h)
        object.__setattr__(self, "weight", tuple(float(x) for x in w / w.sum()))

    @property
    def n_segments(self) -> int:
        return len(self.h_m)

    @property
    def state_size(self) -> int:
        """Doubles of state per contact point (module docstring: state layout)."""
        return HEADER + PER_SEGMENT * self.n_segments

    @property
    def has_temperature_shift(self) -> bool:
        return self.activation_energy_J_mol is not None

    def shift_factor(self, temperature_C):
        """a_T = eta0(T)/eta0(T_card) = exp(E/R (1/T - 1/T_card)), T in kelvin [-]."""
        t = np.asarray(temperature_C, dtype=float) + KELVIN
        return np.exp(self.activation_energy_J_mol / R_GAS_J_MOL_K
                      * (1.0 / t - 1.0 / (self.temperature_C + KELVIN)))

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def constants_from_card(card, interlayer=None) -> LawConstants:
    """The law's constants from a plyfit card (duck-typed: no import of plyfit.io here).

    ``interlayer`` (an :class:`~plyfit.physics.interlayer.Interlayer`) replaces the card's
    h(x), e.g. a reduced-order compression; default: the h(x) the card's model uses.
    """
    il = card.interlayer if interlayer is None else interlayer
    mat, p = card.material, card.parameters
    raw_v = (getattr(card, "raw", None) or {}).get("viscosity", {})
    energy = raw_v.get("activation_energy_J_mol")
    return LawConstants(
        h_m=tuple(il.h_m), weight=tuple(il.weight), G_Pa=p.G_Pa, k_min_per_s=p.k_min_per_s,
        a=p.a, m=p.m, eta0_Pa_s=mat.viscosity.eta0_Pa_s, tau_star_Pa=mat.viscosity.tau_star_Pa,
        n=mat.viscosity.n, tau_c2_Pa=mat.tau_c2_Pa, tau_y_Pa=mat.tau_y_Pa,
        gdot_c_per_s=mat.critical_shear_rate_per_s(), temperature_C=float(card.temperature_C),
        activation_energy_J_mol=None if energy is None else float(energy),
        slip_onset=card.options.slip_onset, name=str(card.name), source=str(card.source or ""))


@dataclass
class Law:
    """The incremental law for one card: ``state = law.init(n)``; ``law.step(state, dt, ds)``.

    Units: dt [s], slip increments [mm], stresses and tractions [Pa], temperature [C].
    """

    constants: LawConstants
    _inv_h: np.ndarray = field(init=False, repr=False)
    _w: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        c = self.constants
        self._inv_h = (1.0 / np.asarray(c.h_m))[:, None]     # (N, 1) [1/m]
        self._half_inv_h = 0.5 * self._inv_h
        self._w = np.asarray(c.weight)                         # (N,)

    @classmethod
    def from_card(cls, card, interlayer=None) -> "Law":
        return cls(constants_from_card(card, interlayer))

    @property
    def n_segments(self) -> int:
        return self.constants.n_segments

    @property
    def state_size(self) -> int:
        return self.constants.state_size

    def init(self, n_points: int = 1) -> np.ndarray:
        """Virgin interfaces at rest: an all-zero state, shape (state_size, n_points)."""
        return np.zeros((self.state_size, int(n_points)))

    def view(self, state: np.ndarray) -> dict:
        """Named (N, n_points) views of a state: tau_x_Pa, tau_y_Pa, Za, Zd, Zs, onset, ..."""
        n = self.n_segments
        out = {f: state[HEADER + k * n:HEADER + (k + 1) * n] for k, f in enumerate(FIELDS)}
        out["Za"] = 1.0 - out["one_minus_Za"]
        out["Zs"] = out["one_minus_Za"] - out["Zd"]
        out["direction"] = state[0:2]
        out["dt_prev_s"] = state[2]
        return out

    def step(self, state, dt_s, slip_increment_mm, temperature_C=None) -> np.ndarray:
        """Advance every point by dt_s (a number, or one per point) with 1D signed slip increments.

        Returns tau [Pa] (n_points,).

        tau = sum_j w_j tau_12,j + tau_y sign(slip), the shear stress at the end of the
        increment, positive for forward slip like ``plyfit simulate`` (Eqs. 2, 4, 5).
        ``slip_increment_mm``: (n_points,) or a scalar; ``temperature_C``: scalar or
        (n_points,), used only where the card has an Arrhenius shift.
        """
        ds = np.broadcast_to(np.asarray(slip_increment_mm, dtype=float), state.shape[1:])
        return _advance(self, state, dt_s, ds, None, temperature_C)[0]

    def step_2d(self, state, dt_s, slip_increment_mm, temperature_C=None) -> np.ndarray:
        """Advance with in-plane slip increments (2, n_points) [mm]; return the traction (2, n_points) [Pa].

        The traction is the one acting on the slave (moving) side, opposite to the stress
        vector: t = -(sum_j w_j tau_12,j + tau_y e), e the current or last slip direction.
        """
        ds = np.asarray(slip_increment_mm, dtype=float)
        if ds.ndim == 1:
            ds = ds[:, None]
        if ds.shape[0] != 2:
            raise ValueError(f"slip_increment_mm must have shape (2, n_points), got {ds.shape}")
        ds = np.broadcast_to(ds, (2,) + state.shape[1:])
        tx, ty = _advance(self, state, dt_s, ds[0], ds[1], temperature_C)
        return -np.stack([tx, ty])

    def _workspace(self, width: int) -> dict:
        """Work arrays of (n_segments, width) for :func:`_advance_chunk`, kept between calls."""
        ws = getattr(self, "_ws", None)
        if ws is None or ws["width"] < width:
            size = self.n_segments * width
            ws = {"width": width, "f": [np.empty(size) for _ in range(8)], "m": np.empty(size, dtype=bool),
                  "views": {}}
            self._ws = ws
        return ws

    def _work_views(self, work: dict, width: int):
        """The work arrays as (n_segments, width): ([b1, ..., b8], mask), made once per width.

        Contiguous for every width (numpy's loops over a (N, w) view of wider rows run 2-4x
        slower here).
        """
        views = work["views"].get(width)
        if views is None:
            shape, size = (self.n_segments, width), self.n_segments * width
            views = work["views"][width] = ([w[:size].reshape(shape) for w in work["f"]],
                                            work["m"][:size].reshape(shape))
        return views

    def traction_1d(self, state) -> np.ndarray:
        """The current 1D shear stress of a state without advancing it [Pa]."""
        tau_x = self.view(state)["tau_x_Pa"]
        out = np.empty(state.shape[1])
        _weighted_sum(self, state, 0, out)
        return out


# Points x (segments + 2) per pass: the work arrays (one per segment and point) and the
# per-point temporaries of a chunk stay in the CPU cache, and a chunk is wide enough that
# numpy's cost per call (~1 us, ~110 calls per chunk) stays small; but at least CHUNK_POINTS
# points, since numpy's loops over the state's rows (n_points apart in memory) cost more per
# element when those rows are short (N = 48: 1.46 against 1.62 us per point-update). Measured
# on a 2-core Xeon (2 MB L2) with benchmarks/bench_export.py; any values give the same
# numbers to rounding.
CHUNK_ELEMENTS = 60000
CHUNK_POINTS = 4096


def _advance(law: Law, s: np.ndarray, dt_s, dx, dy, temperature_C):
    """One increment for all points, in place; returns the stress vector (x, y) [Pa].

    Works through the points in chunks of max(CHUNK_POINTS, CHUNK_ELEMENTS // (N + 2)) points so
    that the work arrays stay in the CPU cache; :func:`_advance_chunk` holds the equations.
    """
    c = law.constants
    n_pts = s.shape[1]
    if s.shape[0] != law.state_size:
        raise ValueError(f"state must have shape ({law.state_size}, n_points), got {s.shape}")
    dt = np.asarray(dt_s, dtype=float)
    if not (np.all(np.isfinite(dt)) and np.all(dt >= 0.0)):
        raise ValueError(f"dt_s must be finite and >= 0, got {dt_s}")
    frozen = None
    if dt.ndim == 0:
        dt = float(dt)
        moving = dt > 0.0
    else:
        # one dt per point (e.g. several hosts' histories side by side); dt = 0 leaves a point as it is
        if dt.shape != (n_pts,):
            raise ValueError(f"dt_s must be a number or have shape ({n_pts},), got {dt.shape}")
        moving = bool(np.any(dt > 0.0))
        if not np.all(dt > 0.0):
            frozen = np.flatnonzero(dt <= 0.0)
            kept = s[:, frozen].copy()
            # computed with the largest dt and restored: the chunk's Taylor bound stays the host's
            dt = np.where(dt > 0.0, dt, dt.max())
    a_t = None
    if c.has_temperature_shift and temperature_C is not None:
        a_t = np.broadcast_to(c.shift_factor(temperature_C), (n_pts,))
    n = c.n_segments
    out_x = np.empty(n_pts)
    out_y = None if dy is None else np.empty(n_pts)
    width = max(CHUNK_POINTS, CHUNK_ELEMENTS // (n + 2))
    work = law._workspace(min(width, n_pts)) if moving else None
    for i0 in range(0, n_pts, width):
        i1 = min(i0 + width, n_pts)
        sc = s[:, i0:i1]
        if moving:
            _advance_chunk(law, work, sc, dt if isinstance(dt, float) else dt[i0:i1],
                           dx[i0:i1], None if dy is None else dy[i0:i1],
                           None if a_t is None else a_t[i0:i1])
            if frozen is not None:                                 # dt = 0: as they were
                lo, hi = np.searchsorted(frozen, (i0, i1))
                sc[:, frozen[lo:hi] - i0] = kept[:, lo:hi]
        _weighted_sum(law, sc, 0, out_x[i0:i1])
        if out_y is not None:
            _weighted_sum(law, sc, 1, out_y[i0:i1])
    return out_x, out_y


def _weighted_sum(law: Law, s: np.ndarray, axis: int, out: np.ndarray) -> None:
    """out = sum_j w_j tau_axis,j + tau_y e_axis (Eqs. 2, 5) for the state columns ``s``.

    einsum's own loop, not a BLAS call: over 1e5 points OpenBLAS would run the product in
    threads that then spin-wait and take the second core (measured: twice the CPU time of
    the whole step at N = 10).
    """
    n = law.n_segments
    np.einsum("j,jk->k", law._w, s[HEADER + axis * n:HEADER + (axis + 1) * n], out=out)
    out += law.constants.tau_y_Pa * s[axis]


def _point_rates(c: LawConstants, s: np.ndarray, dt, dx, dy, a_t):
    """Per point of the chunk ``s``: |V| [mm/s] (V = ds/dt; the slip direction e = V/|V| is
    written to the state, the last one kept at rest), k_max - k_min = a |V|^m (Eq. 10), the
    midpoint ratio dt/(2 dt_prev) (capped at 1/2), eta0 and gdot_c at the contact temperature.
    """
    ex, ey, dtp = s[0], s[1], s[2]
    if dy is None:
        vx = dx / dt
        speed = np.abs(vx)
        np.copyto(ex, np.sign(vx), where=speed > 0.0)
    else:
        vx, vy = dx / dt, dy / dt
        speed = np.sqrt(vx * vx + vy * vy)
        moving = speed > 0.0
        inv = 1.0 / np.where(moving, speed, 1.0)
        np.copyto(ex, vx * inv, where=moving)
        np.copyto(ey, vy * inv, where=moving)
    if c.m > 0.0:                                  # x^m = exp(m log x) costs less than pow
        with np.errstate(divide="ignore"):         # log 0 = -inf: 0^m = 0
            dk = np.log(speed); dk *= c.m; np.exp(dk, out=dk); dk *= c.a
    else:
        dk = c.a * speed ** c.m
    if isinstance(dt, float) and dtp[0] == dt and np.all(dtp == dt):
        hr = 0.5                                   # the usual constant step: one number
    else:
        hr = 0.5 * np.minimum(dt, dtp) / np.maximum(dtp, 1e-300)
    if a_t is None:
        return speed, dk, hr, c.eta0_Pa_s, c.gdot_c_per_s
    return speed, dk, hr, c.eta0_Pa_s * a_t, c.gdot_c_per_s / a_t


def _advance_chunk(law: Law, work: dict, s: np.ndarray, dt, dx, dy, a_t):
    """Eqs. (1), (4), (6)-(10) over one increment for a chunk of points (state columns ``s``).

    1. V = ds/dt [mm/s], e = V/|V| (the last direction at rest), k_max(|V|) (Eq. 10):
       :func:`_point_rates`.
    2. Kinetics, Eqs. (6)-(7): :func:`_kinetics`.
    3. White-Metzner, Eq. (4) with gdot_t of Eqs. (1), (8) and eta of Eq. (11): here, since
       it writes the stresses of the state in place per in-plane component.
    4. Slip onset where |tau_12| reaches tau_c2 within the step: :func:`_slip_onset`.
    Every line is one in-place array operation on the work arrays ``b1`` ... ``b8`` (numpy
    has no fused kernels); the stages hand them on, so their meaning is noted where set.
    """
    c = law.constants
    n, width = c.n_segments, s.shape[1]
    b, mask2 = law._work_views(work, width)
    b1, b2, b3, b4, b5, b6, b7, b8 = b
    ex, ey, dtp = s[0], s[1], s[2]
    tx, ty = s[HEADER:HEADER + n], s[HEADER + n:HEADER + 2 * n]

    # 1. per point: speed, direction, rates (Eq. 10), midpoint ratio, viscosity constants.
    speed, dk, hr, eta0, gdot_c = _point_rates(c, s, dt, dx, dy, a_t)

    # 2. kinetics: b2 = 2 Z^s at the step midpoint; rows ``pending`` hold segments before their
    #    slip onset (``waiting``: which ones, None where the whole row waits).
    pending, waiting, credit = _kinetics(c, s, b, mask2, dt, dk, hr)

    # 3. White-Metzner, Eq. (4): b3 = gdot_t, b4 = (c_eta gdot_t)^(1-n) = exp((1-n) log ..).
    gn0 = speed * 1e-3
    np.multiply(law._half_inv_h, gn0, out=b4)                    # gdot_n/2 (scaling by 2 is exact)
    b4 -= 0.5 * gdot_c; np.maximum(b4, 0.0, out=b4); b4 *= b2    # Z^s max(0, gdot_n - gdot_c)
    np.multiply(law._inv_h, gn0, out=b3); b3 -= b4               # gdot_t, Eq. (1) with Eq. (8)
    if c.n < 1.0:                                                # exp and log cost less than power
        with np.errstate(divide="ignore"):                       # log 0 = -inf: eta(0) = eta0
            np.log(b3, out=b4)
        b4 *= 1.0 - c.n; b4 += (1.0 - c.n) * np.log(eta0 / c.tau_star_Pa)
        np.exp(b4, out=b4)
    else:
        np.multiply(b3, eta0 / c.tau_star_Pa, out=b4); np.power(b4, 1.0 - c.n, out=b4)
    b4 += 1.0                                                    # eta = eta0 / b4, Eq. (11)
    if dy is None:                                               # b3 = eta gdot_t e
        b3 *= eta0 * ex; b3 /= b4                                # (eta0 e = +-eta0 exactly)
    else:
        b3 /= b4                                                 # eta gdot_t / eta0
    b4 *= -dt * c.G_Pa / eta0; np.exp(b4, out=b4)                # decay exp(-dt G / eta)
    if dy is None:
        if pending is not None:
            b5 = np.abs(tx[pending])                             # |tau| before
        tx -= b3; tx *= b4; tx += b3                             # Eq. (4) over the step
        if pending is not None:
            b6 = np.abs(tx[pending])                             # |tau| after
    else:
        if pending is not None:
            b5 = np.hypot(tx[pending], ty[pending])
        for t_k, e_k in ((tx, ex), (ty, ey)):                    # Eq. (4) per component
            np.multiply(b3, eta0 * e_k, out=b6); t_k -= b6; t_k *= b4; t_k += b6
        if pending is not None:
            b6 = np.hypot(tx[pending], ty[pending])

    # 4. slip onset (b5, b6: |tau| before and after, rows ``pending``)
    if c.slip_onset != "immediate":
        _slip_onset(c, s, pending, waiting, b5, b6, dt, credit)
    dtp[...] = dt


# When exp is a Taylor polynomial: ONE rule for every kernel (this numpy law, the exported
# Python module, which is this file, and the C and Fortran kernels, whose generators in
# plyfit/export write these numbers into the source). See :func:`taylor_threshold`.
TAYLOR_REMAINDER = 2.0 ** -56
TAYLOR_ORDERS = (2, 3, 4)


def taylor_threshold(order: int, remainder: float = TAYLOR_REMAINDER) -> float:
    """The largest argument x_K up to which exp's Taylor polynomial of ``order`` K is exp to ``remainder``.

    The rule, for exp(B) v with B = A t (the kinetic step of Eqs. 6-7, v = (Z^a, Z^d)) or a
    scalar B (the relaxation factor exp(-dt/lambda) of Eq. 4): the polynomial
    T_K(B) = sum_{j<=K} B^j/j! leaves R_K = sum_{j>K} B^j/j!, and in any sub-multiplicative
    norm, with x = ||B||,

        ||R_K|| <= sum_{j>K} x^j/j! = x^(K+1) sum_{i>=0} x^i/(K+1+i)! <= x^(K+1)/(K+1)! e^x.

    With the max-norm (||A t||_inf = (k_sum + k_d) t for A = [[-k_d, k_e], [k_d, -k_sum]]; |B|
    for a scalar) and ||v||_inf <= 1 (0 <= Z^a, Z^d <= 1; the relaxation factor multiplies
    a difference of stresses whose scale it keeps), every component of T_K(B) v is within
    ``remainder`` of exp(B) v where x^(K+1)/(K+1)! e^x <= ``remainder``. x_K is the root of
    that equation (Newton on (K+1) ln x + x = ln((K+1)! remainder), increasing in x), rounded
    down to three significant digits so that the literal in the generated C and Fortran reads
    as the number here. The default remainder 2^-56 is 1/8 of the half-ulp (2^-53) to which a
    state of order 1 is rounded anyway: the polynomial gives the exact step to rounding.
    Thresholds (2^-56): x_2 = 4.36e-6, x_3 = 1.35e-4, x_4 = 1.10e-3. A kernel takes order K
    where x <= x_K and the closed form (Sylvester's formula; exp) above its last order.
    """
    k1 = int(order) + 1
    target = math.log(math.factorial(k1) * remainder)
    x = math.exp(target / k1)                          # the root without the e^x factor
    for _ in range(8):                                 # Newton: converged to rounding in ~3
        x -= (k1 * math.log(x) + x - target) / (k1 / x + 1.0)
    exponent = math.floor(math.log10(x)) - 2
    return float(f"{math.floor(x / 10.0 ** exponent)}e{exponent}")


TAYLOR_BOUNDS = tuple((k, taylor_threshold(k)) for k in TAYLOR_ORDERS)


def taylor_order(x: float):
    """The lowest order K of :data:`TAYLOR_ORDERS` with x <= x_K (:func:`taylor_threshold`), None above."""
    return next((k for k, bound in TAYLOR_BOUNDS if x <= bound), None)


def _kinetics(c: LawConstants, s: np.ndarray, b: list, mask2: np.ndarray, dt, dk, hr):
    """Eqs. (6)-(7) over one increment, in place on the state ``s``; leaves Z^s at the step
    midpoint times 2 in ``b[1]``. Returns (rows with a segment whose kinetics have not started
    or None, the mask of those segments (``mask2``) or None where such rows have not started
    at all, the largest crossing credit [s]).

    1 - Z^a extrapolated to the step midpoint (ratio ``hr`` = dt/(2 dt_prev), capped); rates of
    Eq. (7) frozen there (k_d + k_e = k_min + k_max, k_c = k_d; ``dk`` = k_max - k_min from
    Eq. 10); Eq. (6) solved over the kinetic time t = dt + credit of the segments whose
    kinetics run (0 for the others: the step is the identity). The chunk's largest ||A t||
    picks the way by the rule of :func:`taylor_threshold`, the same numbers to rounding: the
    Taylor polynomial of the lowest order that covers it (:func:`_kinetic_taylor`), above
    x_4 Sylvester's formula
    (:func:`_kinetic_exact`). Rows of segments that all have not started are skipped.
    """
    n = c.n_segments
    ya, zd = s[HEADER + 2 * n:HEADER + 3 * n], s[HEADER + 3 * n:HEADER + 4 * n]
    yp, on = s[HEADER + 4 * n:HEADER + 5 * n], s[HEADER + 5 * n:HEADER + 6 * n]
    r0, r1, waiting_rows, mask, credit = 0, n, None, None, 0.0
    if c.slip_onset != "immediate":
        lowest, highest = on.min(axis=1), on.max(axis=1)
        credit = max(float(highest.max()) - 1.0, 0.0)
        waiting = lowest <= 0.0                                  # tau_c2 not reached yet somewhere
        if waiting.any():
            waiting_rows = np.flatnonzero(waiting)
            running = np.flatnonzero(highest > 0.0)              # rows with a running segment
            r0, r1 = (int(running[0]), int(running[-1]) + 1) if running.size else (0, 0)
            if waiting[r0:r1].any():                             # rows partly started
                mask = np.less_equal(on, 0.0, out=mask2)
            for lo, hi in ((0, r0), (r1, n)):                    # identity: nothing runs there
                if hi > lo:
                    np.subtract(ya[lo:hi], zd[lo:hi], out=b[1][lo:hi])
                    b[1][lo:hi] *= 2.0
                    yp[lo:hi] = ya[lo:hi]
    if r1 > r0:
        rows = slice(r0, r1)
        part = b if r1 - r0 == n else [w[rows] for w in b]
        x_max = (3.0 * c.k_min_per_s + 2.0 * float(dk.max())) * ((dt if isinstance(dt, float) else float(dt.max())) + credit)
        order = taylor_order(x_max)        # x_max >= ||A t||_inf = (k_sum + k_d) t of every point
        args = (c, ya[rows], zd[rows], yp[rows], on[rows], part, None if mask is None else mask[rows],
                dt, dk, hr)
        if order is None:
            _kinetic_exact(*args)
        else:
            _kinetic_taylor(*args, order=order, scalar_t=credit == 0.0 and mask is None and isinstance(dt, float))
    return waiting_rows, mask, credit


def _midpoint_rates(c: LawConstants, ya, yp, out, hr, dk, kmin) -> None:
    """out = k_d at the step midpoint: k_min + (k_max - k_min)(1 - Z^a) there, Eq. (7)."""
    np.subtract(ya, yp, out=out); out *= hr; out += ya; np.clip(out, 0.0, 1.0, out=out)
    out *= dk; out += kmin


def _kinetic_time(c: LawConstants, on, out, pending, dt) -> None:
    """out = kinetic time of each segment: dt + the crossing credit where it runs, else 0."""
    if c.slip_onset == "immediate":
        out[...] = dt
        return
    np.subtract(on, 1.0, out=out); out += dt
    if pending is not None:
        np.copyto(out, 0.0, where=pending)


def _taylor_coefficients(s, order):
    """p' = sum_i P_i u^i and q - 1 = u^2 sum_i Q_i u^i, for exp(B) = q I + p' B (:func:`_kinetic_taylor`).

    ``s`` = k_sum t (per point, or per segment and point), u = k_d t. From sigma = s + u and
    delta = u^2 in p' = 1 - sigma/2 + (sigma^2 - delta)/6 - sigma (sigma^2 - 2 delta)/24 and
    q - 1 = -delta/2 + sigma delta/6 - delta (sigma^2 - delta)/24, truncated at ``order``.
    """
    if order == 2:
        return (1.0 - 0.5 * s, -0.5), (-0.5,)
    if order == 3:
        return (1.0 + s * (s / 6.0 - 0.5), s / 3.0 - 0.5), (s / 6.0 - 0.5, 1.0 / 6.0)
    return ((1.0 + s * (-0.5 + s * (1.0 / 6.0 - s / 24.0)), -0.5 + s * (1.0 / 3.0 - s / 8.0), -s / 24.0, 1.0 / 24.0),
            (-0.5 + s * (1.0 / 6.0 - s / 24.0), 1.0 / 6.0 - s / 12.0))


def _kinetic_taylor(c, ya, zd, yp, on, b, pending, dt, dk, hr, *, order, scalar_t) -> None:
    """exp(A t) Z by its Taylor polynomial of ``order`` (2 to 4), A = [[-k_d, k_e], [k_d, -k_sum]].

    With B = A t, sigma = -trace B = (k_sum + k_d) t and delta = det B = (k_d t)^2, Cayley-
    Hamilton gives B^2 = -sigma B - delta I, so exp(B) = q I + p' B with p', q - 1 polynomials
    in u = k_d t whose coefficients depend on the point only (:func:`_taylor_coefficients`).
    The step Z' = Z + (q - 1) Z + p' B Z then needs no exp, expm1, sqrt or division.
    """
    b1, b2, b3, b4, b5, b6, b7, b8 = b
    kmin = c.k_min_per_s
    if scalar_t:                                  # every segment runs for dt: t folds into the rates
        _midpoint_rates(c, ya, yp, b1, hr, dk * dt, kmin * dt)   # u = k_d t
        s = (2.0 * kmin + dk) * dt                               # k_sum t per point
    else:
        _midpoint_rates(c, ya, yp, b1, hr, dk, kmin)
        _kinetic_time(c, on, b5, pending, dt)
        b1 *= b5                                                 # u = k_d t
        s = np.multiply(b5, 2.0 * kmin + dk, out=b8)             # k_sum t
    p_co, q_co = _taylor_coefficients(s, order)
    np.multiply(b1, p_co[-1], out=b6)                            # b6 = p' (Horner in u)
    for co in p_co[-2:0:-1]:
        b6 += co; b6 *= b1
    b6 += p_co[0]
    np.multiply(b1, q_co[-1], out=b7)                            # b7 = q - 1
    for co in q_co[-2::-1]:
        b7 += co; b7 *= b1
    b7 *= b1
    # B Z = (s Z^d - u (Z^a + Z^d), u Z^a - s Z^d) = (-(F_d + u Z^d), F_d)
    np.subtract(1.0, ya, out=b4)                                 # Z^a
    np.multiply(b1, b4, out=b3)                                  # u Z^a
    np.multiply(zd, s, out=b5); np.subtract(b3, b5, out=b5)      # F_d
    b1 *= zd; b1 += b5; b1 *= b6                                 # -p' (B Z)_a
    b4 *= b7; b4 -= b1                                           # Z^a' - Z^a
    b5 *= b6; b7 *= zd; b7 += b5                                 # Z^d' - Z^d
    np.subtract(ya, zd, out=b2)                                  # Z^s at the start
    yp[...] = ya
    ya -= b4; np.clip(ya, 0.0, 1.0, out=ya)                      # 1 - Z^a'
    # Z^d' <= 1 - Z^a'; Z^d' >= 0 holds without a pass: Z^d' >= Z^d (1 - p' s + q - 1) with
    # p' s - (q - 1) < 2 x_4 < 1, so Z^d + (Z^d' - Z^d) cannot round below 0 from Z^d >= 0
    zd += b7; np.minimum(zd, ya, out=zd)
    b2 += ya; b2 -= zd                                           # 2 Z^s at the midpoint


def _kinetic_exact(c, ya, zd, yp, on, b, pending, dt, dk, hr) -> None:
    """exp(A t) Z by Sylvester's formula, stable for any k t.

    With A = [[-k_d, k_e], [k_d, -(k_e + k_c)]], eigenvalues mu1 >= mu2 (mu1 - mu2 = disc =
    sqrt(k_e (k_e + 4 k_d)) without cancellation), exp(A t) = q I + p A with
    p = e^{mu1 t} t g(disc t), g(x) = (1 - e^{-x})/x (no overflow or cancellation for any x),
    q = e^{mu1 t} - mu1 p.
    """
    b1, b2, b3, b4, b5, b6, b7, b8 = b
    kmin = c.k_min_per_s
    ksum = 2.0 * kmin + dk                         # k_d + k_e = k_min + k_max
    # b1 = k_d (from 1 - Z^a at the midpoint), b3 = k_e, b4 = disc, b5 = t.
    _midpoint_rates(c, ya, yp, b1, hr, dk, kmin)
    np.subtract(ksum, b1, out=b3)                                # k_e
    np.multiply(b1, 3.0, out=b4); b4 += ksum; b4 *= b3; np.sqrt(b4, out=b4)
    _kinetic_time(c, on, b5, pending, dt)
    # b7 = mu1 t = -2 k_d k_c t/(tr + disc), tr = k_d + k_e + k_c = ksum + k_d
    np.add(b1, ksum, out=b6); b6 += b4; np.maximum(b6, 1e-300, out=b6)
    np.multiply(b1, -2.0, out=b7); b7 *= b1; b7 *= b5; b7 /= b6
    # b8 = g(x) = (1 - e^-x)/x with x = disc t; p = e1 t g, q = e1 (1 - mu1 t g)
    b4 *= b5; np.negative(b4, out=b6); np.expm1(b6, out=b8)
    np.minimum(b6, -1e-300, out=b6); b8 /= b6
    np.exp(b7, out=b6)                                           # e1
    b8 *= b6                                                     # e1 g
    b7 *= b8; np.subtract(b6, b7, out=b7)                        # q = e1 - mu1 t e1 g
    b5 *= b8                                                     # p = e1 g t
    # new states: Z^a' = q Z^a + p (k_e Z^d - k_d Z^a); Z^d' = q Z^d + p (k_d Z^a - ksum Z^d)
    np.subtract(ya, zd, out=b2)                                  # Z^s at the start (half below)
    yp[...] = ya
    np.subtract(1.0, ya, out=b4)                                 # Z^a
    b1 *= b4                                                     # k_d Z^a
    b4 *= b7                                                     # q Z^a
    b3 *= zd; b3 -= b1; b3 *= b5; b4 += b3                       # Z^a'
    np.multiply(zd, ksum, out=b6); np.subtract(b1, b6, out=b6); b6 *= b5
    zd *= b7; zd += b6                                           # Z^d'
    np.subtract(1.0, b4, out=ya); np.clip(ya, 0.0, 1.0, out=ya)  # 1 - Z^a'
    np.maximum(zd, 0.0, out=zd); np.minimum(zd, ya, out=zd)      # 0 <= Z^d' <= 1 - Z^a'
    b2 += ya; b2 -= zd                                           # 2 Z^s at the midpoint


def _slip_onset(c: LawConstants, s: np.ndarray, pending, waiting, before, after, dt, credit) -> None:
    """Onset codes of the state ``s``: codes >= 1 become 1 (the credit is used); a segment of
    the rows ``pending`` that has not started (mask ``waiting``, None: all of these rows) and
    whose |tau_12| went from ``before`` to ``after`` >= tau_c2 in this step gets 1 + the rest of
    the step after the crossing (linear interpolation)."""
    n = c.n_segments
    on = s[HEADER + 5 * n:HEADER + 6 * n]
    if credit > 0.0:
        np.minimum(on, 1.0, out=on)
    if pending is None:
        return
    cross = after >= c.tau_c2_Pa
    if waiting is not None:
        cross &= waiting[pending]
    if cross.any():
        jj, i = np.nonzero(cross)
        old, new = before[jj, i], after[jj, i]
        rise = new - old
        theta = np.clip((c.tau_c2_Pa - old) / np.where(rise > 0.0, rise, 1.0), 0.0, 1.0)
        on[pending[jj], i] = 1.0 + (1.0 - theta) * (dt if isinstance(dt, float) else dt[i])


def drive(law: Law, time_s, slip_mm, temperature_C=None) -> np.ndarray:
    """Drive fresh points along 1D slip histories; return tau [Pa] at every time (T, P).

    ``time_s``: (T,) increasing times; ``slip_mm``: (T,) or (T, P) slip at those times.
    Row 0 is the virgin interface before any increment (0 Pa).
    """
    t = np.asarray(time_s, dtype=float)
    d = np.asarray(slip_mm, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    state = law.init(d.shape[1])
    out = np.zeros(d.shape)
    for k in range(1, t.size):
        out[k] = law.step(state, t[k] - t[k - 1], d[k] - d[k - 1], temperature_C)
    return out


def drive_2d(law: Law, time_s, slip_mm, temperature_C=None) -> np.ndarray:
    """Drive fresh points along in-plane paths (T, 2, P) [mm]; return tractions (T, 2, P) [Pa]."""
    t = np.asarray(time_s, dtype=float)
    d = np.asarray(slip_mm, dtype=float)
    if d.ndim == 2:
        d = d[:, :, None]
    state = law.init(d.shape[2])
    out = np.zeros(d.shape)
    for k in range(1, t.size):
        out[k] = law.step_2d(state, t[k] - t[k - 1], d[k] - d[k - 1], temperature_C)
    return out

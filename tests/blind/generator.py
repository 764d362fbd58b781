"""Synthetic ply-ply pull tests made WITHOUT plyfit: an independent implementation of the model
of Pierik et al. 2024 (Composites A 108040), of the rig and of the tester, to judge
``plyfit diagnose`` on data it was not built from.

This module imports nothing from ``plyfit`` (checked by tests/test_diagnose_blind_generator.py):
materials, h(x), the equations, the effects, the noise and the v1 CSV writer are all its own.

Model (Eqs. 1-11 of the paper), per interlayer segment j of thickness h_j and width share w_j:

* nominal shear rate gdot_n = V_int / h_j (V_int the sliding rate of the plies);
* Eq. (9): gdot_c solves eta(gdot) gdot = tau_c2 (bisection in log gdot), Eq. (11) Cross
  viscosity eta = eta0 / (1 + (eta0 gdot / tau*)^(1 - n)), eta0 at the test temperature by
  Arrhenius from the material table;
* Eqs. (1), (8): true shear rate gdot_t = gdot_n - Z^s max(0, gdot_n - gdot_inf), with
  gdot_inf = gdot_c (the marginal regime; the ``second_branch`` effect raises it);
* Eq. (4): d tau_j/dt = (G / eta(gdot_t)) (eta(gdot_t) gdot_t - tau_j);
* Eqs. (6), (7), (10): d Z^a/dt = -k_d Z^a + k_e Z^d, d Z^d/dt = k_d Z^a - (k_e + k_c) Z^d,
  k_d = k_min Z^a + k_max (1 - Z^a), k_e = k_max Z^a + k_min (1 - Z^a), k_c = k_d,
  k_max = k_min + a V^m (V in mm/s); the kinetics of a segment start when its tau_j first
  reaches tau_c2 (found by a first pass without slip, where Z^s = 0 exactly);
* Eqs. (2), (5): tau = sum_j w_j tau_j + tau_y.

Integrated with ``scipy.integrate.solve_ivp`` (LSODA, rtol 1e-6) for all segment groups of a
specimen at once; h(x) is represented by ~70 quantile groups of the 1000-point sample (finer
at small h, harmonic mean in a group: the start-up slope G V <1/h> is kept exactly), checked
against 4x as many groups in the tests.

The rig and the tester (what a real test adds):

* h(x) families (4000 points over 2 mm of width): ``fibre_gap`` -- two plies of randomly
  placed fibres (r = 3.5 um, no lattice) pressed until they touch, h = gap between the
  facing fibre envelopes (a second, deeper fibre row where the first leaves a pocket);
  ``lognormal`` -- h log-normal, log-s.d. drawn per series, floored at 0.05 um. Both are
  scaled so that a slow test (5 mm/min, no slip) has the viscous level of the material's
  tape within +-2 % (:data:`SLOW_LEVEL_KPA`): a tape far from the card would be another
  material. Every specimen has its own realisation.
* specimen scatter: each specimen's G and its overall stress level (pressure, area) scatter
  by 2 % (s.d.).
* noise families: ``ar1`` -- load-cell noise AR(1) (rho 0.95-0.99 per sample) plus white
  noise whose s.d. grows with the force; ``ar2`` -- an oscillating AR(2) (drive/mains pick-up)
  plus white noise, force quantised in steps of 0.1-0.4 N. Displacement with encoder noise
  and 1 um resolution.
* logging: a fixed sampling rate per rate (chosen per series), with or without samples
  logged at rest before the motion starts.

Effects (the catalogue of ``plyfit diagnose``, written here from their physical description,
not from plyfit's effect modules), with the sizes ``SIZE_RANGES`` and what they mean in
:func:`effect_description`; plus ``stick_slip`` (an oscillation outside the catalogue) and
``bump`` (a lump of extra friction).

Everything is seeded: :func:`make_series` returns the same files every time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

GENERATOR_VERSION = "independent-2"
METHOD = "RK45"
R_GAS = 8.314462618
KELVIN = 273.15

#: Material data (MATERIALS.md: Table 1 of the paper; Cross fits of wjbg/RheoModels.jl).
MATERIALS = {
    "C/PEEK": dict(name="C/PEEK (Cetex TC1200) at 385 C", temperature_C=385.0, eta0_ref_Pa_s=733.67,
                   T_ref_C=370.0, E_J_mol=55700.0, tau_star_Pa=60500.0, n=0.38, tau_c2_Pa=35000.0,
                   tau_y_Pa=1800.0, G_Pa=500.0, k_min=0.75, a=4.6, m=1.95),
    "C/LM-PAEK": dict(name="C/LM-PAEK (Cetex TC1225) at 365 C", temperature_C=365.0, eta0_ref_Pa_s=681.90,
                      T_ref_C=345.0, E_J_mol=51300.0, tau_star_Pa=253000.0, n=0.42, tau_c2_Pa=55000.0,
                      tau_y_Pa=500.0, G_Pa=400.0, k_min=1.8, a=0.25, m=4.2),
}
AREA_MM2 = 2500.0          # per interface (50 x 50 mm)
INTERFACES = 2
PLAN = ((5.0, 3), (25.0, 3), (40.0, 1), (60.0, 1), (125.0, 3))
TRAVEL_MM = 5.0

#: Effect sizes: (low, high) of the range the power study sweeps, and the parameter names.
SIZE_RANGES = {
    "slack": {"slack_mm": (0.02, 0.4)},
    "actuator_ramp": {"ramp_time_s": (0.02, 0.4)},
    "rig_compliance": {"compliance_mm_per_kPa": (0.0005, 0.008)},
    "load_offset": {"offset_N": (1.0, 12.0), "drift_N_per_min": (0.5, 6.0)},
    "contact_area_loss": {"area_loss_per_mm": (0.003, 0.04)},
    "fibre_contact": {"tau_y_change_kPa": (0.5, 6.0)},
    "temperature_offset": {"temperature_offset_C": (-2.0, -15.0)},
    "kc_ratio": {"kc_ratio": (1.3, 4.0)},
    "forced_disentanglement": {"k_f_per_s": (1.0, 30.0)},
    "second_branch": {"branch_exponent": (0.02, 0.25)},
    "partial_entanglement": {"za0": (0.95, 0.4)},
    "squeeze_flow": {"thinning_per_min": (0.1, 2.0)},
    "stick_slip": {"amplitude_kPa": (0.5, 4.0)},
    "bump": {"amplitude_kPa": (1.0, 6.0)},
}
CATALOGUE = tuple(k for k in SIZE_RANGES if k not in ("stick_slip", "bump"))


def size_at(effect: str, u: float) -> dict:
    """Effect parameters at relative size ``u`` in [0, 1] of :data:`SIZE_RANGES` (geometric
    between the ends when both are positive, linear otherwise)."""
    out = {}
    for k, (lo, hi) in SIZE_RANGES[effect].items():
        if lo > 0 and hi > 0 or lo < 0 and hi < 0:
            out[k] = float(math.copysign(abs(lo) ** (1 - u) * abs(hi) ** u, lo))
        else:
            out[k] = float(lo + u * (hi - lo))
    return out


def effect_description(effect: str, size: dict) -> str:
    """What the effect does in the generator, in words (for the README and the files)."""
    d = {
        "slack": "the actuator travels {slack_mm:g} mm before the plies engage; no force at all before",
        "actuator_ramp": "V(t) = V (1 - exp(-t/{ramp_time_s:g} s)); the recorded d(t) is the real position",
        "rig_compliance": "a load train of {compliance_mm_per_kPa:g} mm/kPa in series; it stretches under the "
                          "whole force (tau_y included) before the plies slide",
        "load_offset": "load-cell zero {offset_N:g} N and drift {drift_N_per_min:g} N/min from the start of logging",
        "contact_area_loss": "loaded area A0 (1 - {area_loss_per_mm:g}/mm (d - d0)+), d0 in [0, 0.5] mm",
        "fibre_contact": "tau_y grows by {tau_y_change_kPa:g} kPa towards saturation, (1 - exp(-d/L)), "
                         "L in [4, 10] mm",
        "temperature_offset": "interface {temperature_offset_C:+g} K off the set temperature (Arrhenius eta0)",
        "kc_ratio": "k_c = {kc_ratio:g} k_d",
        "forced_disentanglement": "k_d + {k_f_per_s:g} 1/s (exp((tau_j - tau_c2)/(0.2 tau_c2)) - 1)+",
        "second_branch": "wall stress tau_c2 (gdot_n/gdot_c)^{branch_exponent:g} above gdot_c",
        "partial_entanglement": "Z^a(0) = {za0:g}",
        "squeeze_flow": "h(t) = h0 / sqrt(1 + 2 ({thinning_per_min:g}/min) t), h >= 0.05 um",
        "stick_slip": "+{amplitude_kPa:g} kPa sin(2 pi d/P) after the peak, P in [0.4, 0.8] mm",
        "bump": "+{amplitude_kPa:g} kPa Gaussian lump, s.d. 0.5 mm, at 3 mm",
    }
    return d[effect].format(**size)


# --- material ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Material:
    eta0_Pa_s: float
    tau_star_Pa: float
    n: float
    tau_c2_Pa: float
    tau_y_Pa: float

    def eta(self, gdot):
        """Eq. (11)."""
        return self.eta0_Pa_s / (1.0 + (self.eta0_Pa_s * np.abs(gdot) / self.tau_star_Pa) ** (1.0 - self.n))

    def gdot_for_stress(self, tau_Pa: float) -> float:
        """gdot with eta(gdot) gdot = tau (Eq. 9 for tau = tau_c2), by bisection in log gdot."""
        lo, hi = 1e-6, 1e9
        for _ in range(200):
            mid = math.sqrt(lo * hi)
            if float(self.eta(mid)) * mid < tau_Pa:
                lo = mid
            else:
                hi = mid
        return math.sqrt(lo * hi)


def material_of(name: str, temperature_offset_C: float = 0.0) -> Material:
    m = MATERIALS[name]
    T = m["temperature_C"] + temperature_offset_C + KELVIN
    eta0 = m["eta0_ref_Pa_s"] * math.exp(m["E_J_mol"] / R_GAS * (1.0 / T - 1.0 / (m["T_ref_C"] + KELVIN)))
    return Material(eta0, m["tau_star_Pa"], m["n"], m["tau_c2_Pa"], m["tau_y_Pa"])


# --- interlayer h(x) -------------------------------------------------------------------------

def fibre_gap_interlayer(rng, *, points=4000, width_um=2000.0, r_um=3.5, vf=0.59, min_gap_um=0.05,
                         harmonic_mean_um=None):
    """h(x) [um] between two plies of randomly placed fibres pressed together (module docstring).

    Each ply surface has two rows of fibres: centres placed by random sequential adsorption
    along x (no overlap; line density from V_f), the rows' depths jittered. The ply envelope at
    x is the surface of the outermost fibre covering x. The plies are brought together until
    the envelopes touch (gap ``min_gap_um``).
    ``harmonic_mean_um`` rescales the gaps to that harmonic mean (a tape's fibre bed and resin
    content set how close the plies come; the series draws it near the shipped cards').
    """
    x = np.linspace(0.0, width_um, points, endpoint=False)

    def row(depth_um, spacing_um):
        centres = []
        pos = rng.uniform(0, spacing_um)
        while pos < width_um + r_um:
            centres.append(pos)
            pos += 2.0 * r_um * 1.02 + rng.exponential(max(spacing_um - 2.04 * r_um, 0.1))
        c = np.array(centres)
        depth = depth_um + rng.normal(0.0, 0.6, c.size)
        return c, depth

    def envelope():
        # distance of the ply surface from the ply's reference plane (larger = recessed)
        spacing = 2.0 * r_um / math.sqrt(vf)
        env = np.full(x.size, 2.0 * r_um + 2.0)
        for depth, sp in ((0.0, spacing), (1.9 * r_um, spacing)):
            c, dpt = row(depth, sp)
            dx = x[:, None] - c[None, :]
            inside = np.abs(dx) < r_um
            surf = np.where(inside, dpt[None, :] + r_um - np.sqrt(np.maximum(r_um ** 2 - dx ** 2, 0.0)), np.inf)
            env = np.minimum(env, surf.min(axis=1))
        return env

    gap = envelope() + envelope()          # recess of the upper ply + recess of the lower ply
    gap = gap - gap.min()
    if harmonic_mean_um is not None:       # the series' tape: its fibre bed sets <1/h>
        gap = gap * (harmonic_mean_um / (1.0 / np.mean(1.0 / np.maximum(gap, min_gap_um))))
    return np.maximum(gap, min_gap_um)


def lognormal_interlayer(rng, *, points=4000, harmonic_mean_um=2.25, sigma=None, min_gap_um=0.05):
    """h(x) [um]: log-normal thicknesses with log-s.d. ``sigma`` (0.7-1.0 drawn if not given) and
    the median that gives ``harmonic_mean_um`` (median exp(-sigma^2/2))."""
    sig = rng.uniform(0.7, 1.0) if sigma is None else sigma
    med = harmonic_mean_um * math.exp(0.5 * sig * sig)
    return np.maximum(med * np.exp(sig * rng.standard_normal(points)), min_gap_um)


#: No-slip viscous stress [kPa] of the shipped cards' h(x) at 5 mm/min (mean of eta(V/h) V/h over
#: configs/c_*_interlayer.csv, with this module's viscosity): the level a tape of that material
#: shows in a slow test. A series' h(x) is scaled to this level times 1 + U(-2 %, 2 %); a tape
#: whose level is far from the card's is another material, not a clean series.
SLOW_LEVEL_KPA = {"C/PEEK": 11.87, "C/LM-PAEK": 13.07}


def scale_to_level(h_um, material: Material, level_kPa: float, rate_mm_min: float = 5.0):
    """h scaled by the factor that gives the no-slip viscous stress ``level_kPa`` at the rate."""
    h = np.asarray(h_um, float) * 1e-6
    v = rate_mm_min / 60e3

    def level(sc):
        g = v / (sc * h)
        return float(np.mean(material.eta(g) * g)) * 1e-3
    lo, hi = 0.05, 20.0
    for _ in range(80):
        mid = math.sqrt(lo * hi)
        if level(mid) > level_kPa:
            lo = mid
        else:
            hi = mid
    return np.asarray(h_um, float) * math.sqrt(lo * hi)


def segment_groups(h_um, n_fine=16, n_coarse=40):
    """(h [m], weight) of quantile groups of the sorted h: the thinnest 10 % in ``n_fine``
    groups, the rest in ``n_coarse``; each group's h is its harmonic mean (keeps <1/h>)."""
    h = np.sort(np.asarray(h_um, float))
    n = h.size
    edges = np.unique(np.concatenate([np.linspace(0, 0.1, n_fine + 1), np.linspace(0.1, 1.0, n_coarse + 1)]))
    idx = np.unique(np.round(edges * n).astype(int))
    hs, ws = [], []
    for a, b in zip(idx[:-1], idx[1:]):
        if b > a:
            hs.append(1.0 / np.mean(1.0 / h[a:b]))
            ws.append((b - a) / n)
    return np.array(hs) * 1e-6, np.array(ws)


# --- the model ------------------------------------------------------------------------------

@dataclass
class Specimen:
    """One specimen's interface: material, parameters, segment groups and effects."""

    material: Material
    G_Pa: float
    k_min: float
    a: float
    m: float
    h_m: np.ndarray
    w: np.ndarray
    effects: dict = field(default_factory=dict)
    gdot_c: float = 0.0           # Eq. (9), set on creation

    def __post_init__(self):
        self.gdot_c = self.material.gdot_for_stress(self.material.tau_c2_Pa)


def _k_max(sp: Specimen, v_mm_s):
    return sp.k_min + sp.a * np.abs(v_mm_s) ** sp.m


def _gdot_inf(sp: Specimen, gdot_n):
    """Fully developed true shear rate: gdot_c in the marginal regime; on the second branch
    (effect) the wall stress rises as tau_c2 (gdot_n/gdot_c)^beta, so gdot_inf solves
    eta(g) g = that stress (a few Newton steps in log g)."""
    gc = sp.gdot_c
    beta = sp.effects.get("second_branch", {}).get("branch_exponent", 0.0)
    if beta <= 0:
        return np.full_like(gdot_n, gc)
    target = sp.material.tau_c2_Pa * np.maximum(gdot_n / gc, 1.0) ** beta
    g = np.full_like(gdot_n, gc) * np.maximum(gdot_n / gc, 1.0) ** beta
    for _ in range(30):
        s = sp.material.eta(g) * g
        # d ln s / d ln g = 1 - (1-n) x/(1+x), x = (eta0 g/tau*)^(1-n)
        xx = (sp.material.eta0_Pa_s * g / sp.material.tau_star_Pa) ** (1.0 - sp.material.n)
        slope = 1.0 - (1.0 - sp.material.n) * xx / (1.0 + xx)
        g = g * np.exp(np.log(target / s) / np.maximum(slope, 0.05))
    return np.minimum(g, np.maximum(gdot_n, gc))


def _h_of_t(sp: Specimen, t):
    kappa = sp.effects.get("squeeze_flow", {}).get("thinning_per_min", 0.0) / 60.0
    if kappa <= 0:
        return sp.h_m
    return np.maximum(sp.h_m / math.sqrt(1.0 + 2.0 * kappa * t), 0.05e-6)


def _rhs_parts(sp: Specimen, t, tau, za, zd, v_m_s, on):
    """Time derivatives of tau_j [Pa], Z^a_j, Z^d_j at interface velocity ``v_m_s``."""
    mat = sp.material
    h = _h_of_t(sp, t)
    gdot_n = v_m_s / h
    zs = np.clip(1.0 - za - zd, 0.0, 1.0)
    g_inf = _gdot_inf(sp, gdot_n)
    gdot_t = gdot_n - zs * np.maximum(gdot_n - g_inf, 0.0)
    eta = mat.eta(gdot_t)
    dtau = sp.G_Pa / eta * (eta * gdot_t - tau)
    kmax = _k_max(sp, v_m_s * 1e3)
    kd = sp.k_min * za + kmax * (1.0 - za)
    ke = kmax * za + sp.k_min * (1.0 - za)
    kf = sp.effects.get("forced_disentanglement", {}).get("k_f_per_s", 0.0)
    if kf > 0:
        over = (tau - mat.tau_c2_Pa) / (0.2 * mat.tau_c2_Pa)
        kd = kd + kf * np.where(over > 0, np.expm1(np.minimum(over, 50.0)), 0.0)
    kc = sp.effects.get("kc_ratio", {}).get("kc_ratio", 1.0) * kd
    dza = np.where(on, -kd * za + ke * zd, 0.0)
    dzd = np.where(on, kd * za - (ke + kc) * zd, 0.0)
    return dtau, dza, dzd


@dataclass
class Drive:
    """The actuator: position d(t) [mm] and velocity [mm/s] (constant rate, or a start-up ramp)."""

    rate_mm_min: float
    ramp_time_s: float = 0.0

    def velocity_mm_s(self, t):
        v = self.rate_mm_min / 60.0
        if self.ramp_time_s <= 0:
            return np.full_like(np.asarray(t, float), v)
        return v * -np.expm1(-np.asarray(t, float) / self.ramp_time_s)

    def position_mm(self, t):
        v = self.rate_mm_min / 60.0
        t = np.asarray(t, float)
        if self.ramp_time_s <= 0:
            return v * t
        tr = self.ramp_time_s
        return v * (t + tr * np.expm1(-t / tr))

    def duration_s(self, travel_mm):
        v = self.rate_mm_min / 60.0
        if self.ramp_time_s <= 0:
            return travel_mm / v
        t = travel_mm / v + self.ramp_time_s
        for _ in range(50):  # Newton on position(t) = travel
            t -= (float(self.position_mm(t)) - travel_mm) / max(float(self.velocity_mm_s(t)), 1e-12)
        return t


def simulate_specimen(sp: Specimen, drive: Drive, t_out, *, rtol=1e-5):
    """Interface shear stress [kPa] (Eq. 5, tau_y included) at times ``t_out`` [s] after the
    actuator starts, and the interface displacement [mm], with the rig effects that change
    the kinematics (slack, compliance).

    Slip onset: the kinetics of segment j start at t_on,j, the first time tau_j reaches
    tau_c2. Before that Z^s_j = 0 exactly, so a first pass without slip gives every t_on,j
    (dense output, located to 1e-9 s by bisection); the second pass switches each segment's
    kinetics on at its t_on,j. With a compliant rig the interface velocity depends on the
    slip of the other segments too, so the onsets are re-found on the second pass and it is
    repeated until they settle (two rounds).
    """
    mat = sp.material
    t_out = np.asarray(t_out, float)
    n = sp.h_m.size
    T = float(t_out[-1])
    slack = sp.effects.get("slack", {}).get("slack_mm", 0.0)
    comp = sp.effects.get("rig_compliance", {}).get("compliance_mm_per_kPa", 0.0) * 1e-6   # m per Pa
    za0 = sp.effects.get("partial_entanglement", {}).get("za0", 1.0)
    tau_y = mat.tau_y_Pa
    # engagement: the actuator time at which the plies start to slide (after the slack, and
    # with a compliant rig once the load train carries the static friction tau_y)
    t_engage = _time_at(drive, slack + comp * 1e3 * tau_y) if (slack > 0 or comp > 0) else 0.0

    def v_int(t, tau, za, zd, on):
        va = float(drive.velocity_mm_s(t)) * 1e-3
        if comp <= 0:
            return va
        # series spring: V_int = V - C d(tau_avg)/dt with Eq. (4) linear in V_int once eta is
        # frozen; three fixed-point rounds on eta
        v = va
        for _ in range(3):
            h = _h_of_t(sp, t)
            zs = np.where(on, np.clip(1.0 - za - zd, 0.0, 1.0), 0.0)
            gn = v / h
            slipping = gn > sp.gdot_c
            a = np.where(slipping, 1.0 - zs, 1.0) / h
            b = np.where(slipping, zs * sp.gdot_c, 0.0)
            eta = mat.eta(a * v + b)
            p = float((sp.G_Pa * a) @ sp.w)
            q = float((sp.G_Pa * (b - tau / eta)) @ sp.w)
            v = max((va - comp * q) / (1.0 + comp * p), 0.0)
        return v

    def rhs_factory(t_on):
        def rhs(t, y):
            tau, za, zd = y[:n], y[n:2 * n], y[2 * n:3 * n]
            on = t >= t_on
            v = v_int(t, tau, za, zd, on)
            dtau, dza, dzd = _rhs_parts(sp, t, tau, za, zd, v, on)
            return np.concatenate([dtau, dza, dzd, [v * 1e3]])
        return rhs

    y0 = np.concatenate([np.zeros(n), np.full(n, za0), np.full(n, 1.0 - za0), [0.0]])
    out_tau = np.zeros(t_out.size)
    out_dint = np.zeros(t_out.size)
    sel = t_out >= t_engage
    if not sel.any() or t_engage >= T:
        return out_tau, out_dint
    t_on = np.full(n, np.inf)
    rounds = 3 if comp > 0 else 2
    first = None                           # the no-slip pass: the solution before any onset
    for _ in range(rounds):
        t_start, y_start = t_engage, y0
        if first is not None and np.isfinite(t_on).any():
            # up to the earliest onset every pass is the no-slip one: start there
            t_start = float(np.min(t_on))
            y_start = first.sol(t_start)
        sol = solve_ivp(rhs_factory(t_on), (t_start, T), y_start, method=METHOD, rtol=rtol,
                        atol=_atol(n), dense_output=True, max_step=max(T / 120.0, 1e-3))
        if first is None:
            first = sol
        new_on = _onsets(sol, n, mat.tau_c2_Pa, t_start, T, t_on)
        if np.array_equal(np.isfinite(new_on), np.isfinite(t_on)) and np.allclose(
                new_on[np.isfinite(new_on)], t_on[np.isfinite(t_on)], atol=1e-6, rtol=0):
            break
        t_on = new_on
    ts = t_out[sel]
    yy = np.empty((3 * n + 1, ts.size))
    late = ts >= sol.t[0]
    yy[:, late] = sol.sol(ts[late])
    if (~late).any():
        yy[:, ~late] = first.sol(ts[~late])
    out_tau[sel] = sp.w @ yy[:n] + tau_y
    out_dint[sel] = yy[3 * n]
    if comp > 0:
        # stuck: the load train stretches, the force rises with the travel beyond the slack
        before = ~sel
        d_rel = np.maximum(drive.position_mm(t_out[before]) - slack, 0.0)
        out_tau[before] = d_rel * 1e-3 / comp
    # slack alone: no force at all before the plies engage (tau_y included)
    return out_tau * 1e-3, out_dint


def _onsets(sol, n, tau_c2, t0, T, previous):
    """First time each tau_j reaches tau_c2 on a dense solution (keeps ``previous`` onsets
    that are earlier: a segment switched on stays on)."""
    grid = np.linspace(t0, T, 2001)
    tau = sol.sol(grid)[:n]
    out = previous.copy()
    above = tau >= tau_c2
    for j in np.nonzero(above.any(axis=1))[0]:
        k = int(np.argmax(above[j]))
        if k == 0:
            t = grid[0]
        else:
            lo, hi = grid[k - 1], grid[k]
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                if sol.sol(mid)[j] >= tau_c2:
                    hi = mid
                else:
                    lo = mid
            t = hi
        out[j] = min(out[j], t) if np.isfinite(out[j]) else t
    return out


def _atol(n):
    return np.concatenate([np.full(n, 1e-3), np.full(2 * n, 1e-8), [1e-9]])


def _time_at(drive: Drive, d_mm: float) -> float:
    v = drive.rate_mm_min / 60.0
    t = d_mm / v + drive.ramp_time_s
    for _ in range(60):
        t -= (float(drive.position_mm(t)) - d_mm) / max(float(drive.velocity_mm_s(t)), 1e-12)
        t = max(t, 0.0)
    return t


# --- noise ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class NoiseModel:
    family: str                  # "ar1" or "ar2"
    params: dict

    @staticmethod
    def draw(family: str, rng) -> "NoiseModel":
        if family == "ar1":
            p = dict(rho=rng.uniform(0.95, 0.99), ar_sd_N=rng.uniform(0.3, 0.7),
                     white_N=rng.uniform(0.15, 0.35), white_rel=rng.uniform(0.003, 0.008), step_N=0.0)
        elif family == "ar2":
            r = rng.uniform(0.9, 0.97)
            w = rng.uniform(0.25, 0.9)
            p = dict(phi1=2 * r * math.cos(w), phi2=-r * r, ar_sd_N=rng.uniform(0.3, 0.8),
                     white_N=rng.uniform(0.2, 0.45), white_rel=0.0, step_N=float(rng.choice([0.1, 0.2, 0.25, 0.4])))
        else:
            raise ValueError(f"unknown noise family {family!r}")
        return NoiseModel(family, p)

    def apply(self, force_N, rng):
        p = self.params
        n = force_N.size
        e = rng.standard_normal(n)
        x = np.zeros(n)
        if self.family == "ar1":
            rho = p["rho"]
            x[0] = e[0] * p["ar_sd_N"]
            s = p["ar_sd_N"] * math.sqrt(1 - rho * rho)
            for i in range(1, n):
                x[i] = rho * x[i - 1] + s * e[i]
        else:
            f1, f2 = p["phi1"], p["phi2"]
            for i in range(2, n):
                x[i] = f1 * x[i - 1] + f2 * x[i - 2] + e[i]
            sd = np.std(x[min(50, n // 2):]) or 1.0
            x = x / sd * p["ar_sd_N"]
        white = rng.standard_normal(n) * (p["white_N"] + p["white_rel"] * np.abs(force_N))
        out = force_N + x + white
        if p["step_N"] > 0:
            out = np.round(out / p["step_N"]) * p["step_N"]
        return out


# --- a test series ------------------------------------------------------------------------------

@dataclass
class SeriesSpec:
    """Everything that defines one synthetic test series (the seed draws the rest)."""

    material: str = "C/PEEK"
    effects: dict = field(default_factory=dict)      # {effect: {parameter: value}}
    seed: int = 0
    noise: str = "ar1"                                # "ar1" or "ar2"
    hx: str = "fibre_gap"                             # "fibre_gap" or "lognormal"
    pre_motion: bool = True
    plan: tuple = PLAN
    travel_mm: float = TRAVEL_MM

    def label(self) -> str:
        eff = "+".join(self.effects) or "clean"
        return f"{eff}-{self.material.split('/')[-1]}-{self.noise}-{self.hx}-{'pre' if self.pre_motion else 'nopre'}-s{self.seed}"


def _sampling_hz(rate, rng_choice):
    base = {5.0: (10.0, 20.0, 25.0), 25.0: (20.0, 50.0), 40.0: (50.0, 100.0), 60.0: (50.0, 100.0),
            125.0: (100.0, 200.0)}
    opts = base.get(rate, (50.0, 100.0))
    return float(opts[rng_choice % len(opts)])


def make_series(spec: SeriesSpec):
    """The recordings of one series as v1 CSV texts: list of (file name, text, truth dict)."""
    rng = np.random.default_rng([spec.seed, 7919])
    m = MATERIALS[spec.material]
    eff = {k: dict(v) for k, v in spec.effects.items()}
    mat = material_of(spec.material, eff.get("temperature_offset", {}).get("temperature_offset_C", 0.0))
    noise = NoiseModel.draw(spec.noise, rng)
    choice = int(rng.integers(0, 6))
    level_kPa = SLOW_LEVEL_KPA[spec.material] * (1.0 + rng.uniform(-0.02, 0.02))
    sigma = rng.uniform(0.7, 1.0)
    mat0 = material_of(spec.material)
    area_d0 = rng.uniform(0.0, 0.5)
    fib_L = rng.uniform(4.0, 10.0)
    ss_period = rng.uniform(0.4, 0.8)
    ss_phase = rng.uniform(0, 2 * math.pi)
    pre_s = rng.uniform(0.4, 1.0)
    out = []
    for rate, n_rep in spec.plan:
        for k in range(1, n_rep + 1):
            srng = np.random.default_rng([spec.seed, int(rate * 10), k])
            if spec.hx == "fibre_gap":
                h_um = fibre_gap_interlayer(srng)
            else:
                h_um = lognormal_interlayer(srng, sigma=sigma)
            h_um = scale_to_level(h_um, mat0, level_kPa)
            h_m, w = segment_groups(h_um)
            sp = Specimen(mat, m["G_Pa"] * (1 + 0.02 * srng.standard_normal()), m["k_min"], m["a"], m["m"],
                          h_m, w, eff)
            level = 1.0 + 0.02 * srng.standard_normal()
            drive = Drive(rate, eff.get("actuator_ramp", {}).get("ramp_time_s", 0.0))
            fs = _sampling_hz(rate, choice)
            T = drive.duration_s(spec.travel_mm)
            t_move = np.arange(0.0, T + 0.5 / fs, 1.0 / fs)
            t_move = t_move[t_move <= T + 1e-9]
            tau_kPa, d_int = simulate_specimen(sp, drive, t_move)
            d_act = drive.position_mm(t_move)
            tau_kPa = tau_kPa * level
            tau_kPa = _stress_effects(tau_kPa, d_act, d_int, t_move, eff, mat, area_d0=area_d0, fib_L=fib_L,
                                      ss_period=ss_period, ss_phase=ss_phase)
            force = tau_kPa * 1e3 * INTERFACES * AREA_MM2 * 1e-6
            area_loss = eff.get("contact_area_loss", {}).get("area_loss_per_mm", 0.0)
            if area_loss > 0:
                force = force * np.clip(1.0 - area_loss * np.maximum(d_act - area_d0, 0.0), 0.0, None)
            n_pre = int(round(pre_s * fs)) if spec.pre_motion else 0
            t = np.concatenate([np.arange(-n_pre, 0) / fs, t_move]) + n_pre / fs
            d = np.concatenate([np.zeros(n_pre), d_act])
            f = np.concatenate([np.zeros(n_pre), force])
            lo = eff.get("load_offset", {})
            if lo:
                f = f + lo.get("offset_N", 0.0) + lo.get("drift_N_per_min", 0.0) * t / 60.0
            f = noise.apply(f, srng)
            d_meas = np.round((d + srng.normal(0, 0.0004, d.size)) / 0.001) * 0.001
            d_meas = np.maximum.accumulate(np.maximum(d_meas, 0.0))
            name = f"V{rate:g}_{k}.csv"
            truth = {"material": spec.material, "rate_mm_min": rate, "specimen": k, "effects": eff,
                     "noise": {"family": noise.family, **noise.params}, "hx": spec.hx, "pre_motion_s": n_pre / fs,
                     "sampling_hz": fs, "G_Pa": sp.G_Pa, "level": level}
            out.append((name, _v1_text(t, d_meas, f, spec, m, rate, k), truth))
    return out


def _stress_effects(tau_kPa, d_act, d_int, t, eff, mat, *, area_d0, fib_L, ss_period, ss_phase):
    """Effects that add to the interface stress itself (after the plies engage)."""
    out = tau_kPa.copy()
    engaged = out > 0
    if "fibre_contact" in eff:
        dy = eff["fibre_contact"]["tau_y_change_kPa"]
        out = out + np.where(engaged, dy * -np.expm1(-d_int / fib_L), 0.0)
    if "stick_slip" in eff:
        amp = eff["stick_slip"]["amplitude_kPa"]
        # starts after the peak: from the displacement where the stress has fallen 20 % of the
        # way from the peak to the end
        kp = int(np.argmax(out))
        after = np.nonzero((np.arange(out.size) > kp) & (out <= out[kp] - 0.2 * (out[kp] - out[-1])))[0]
        d0 = d_act[after[0]] if after.size else d_act[kp]
        ramp = np.clip((d_act - d0) / 0.3, 0.0, 1.0)
        out = out + amp * ramp * np.sin(2 * np.pi * d_act / ss_period + ss_phase)
    if "bump" in eff:
        amp = eff["bump"]["amplitude_kPa"]
        out = out + amp * np.exp(-0.5 * ((d_act - 3.0) / 0.5) ** 2)
    return out


def _v1_text(t, d, f, spec: SeriesSpec, m: dict, rate: float, k: int) -> str:
    lines = ["# plyfit recording v1",
             f"# material: {spec.material}",
             f"# sliding_rate_mm_min: {rate:g}",
             f"# temperature_C: {m['temperature_C']:g}",
             "# normal_pressure_kPa: 15",
             f"# contact_area_mm2: {AREA_MM2:g}",
             f"# interfaces: {INTERFACES}",
             f"# specimen: {spec.material.split('/')[-1]}-{rate:g}-{k}",
             "# synthetic: true",
             f"# generator: tests/blind/generator.py ({GENERATOR_VERSION}) seed={spec.seed} "
             f"noise={spec.noise} hx={spec.hx}",
             "time_s,displacement_mm,force_N"]
    body = "\n".join(f"{a:.5f},{b:.4f},{c:.4f}" for a, b, c in zip(t, d, f))
    return "\n".join(lines) + "\n" + body + "\n"


def write_series(folder: Path, files) -> list[Path]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text, _ in files:
        p = folder / name
        p.write_text(text)
        paths.append(p)
    return paths

"""The incremental contact-point law (plyfit.physics.law) against independent truths:
the public integrator on its own grid and on host grids, analytic limits (Maxwell start-up,
relaxation at rest, linear kinetics at V = 0), a plain ODE solve of the signed / 2D equations
for reversal and a 90-degree turn, symmetry and isotropy, and the Arrhenius shift."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import plyfit
from plyfit.physics.interlayer import Interlayer
from plyfit.physics.law import HEADER, Law, LawConstants, drive, drive_2d
from plyfit.physics.model import ModelOptions, SlidingHistory, integrate
from plyfit.physics.viscosity import CrossViscosity

RATES = (5.0, 25.0, 125.0)


RAMP_S = 0.05   # velocity changes take 50 ms, so that every grid resolves them


def jump_history():
    """5 mm/min for 12 s (1 mm), then 125 mm/min for 1.44 s (3 mm): the jump of issue 10."""
    t1 = 12.0
    return SlidingHistory.from_velocity([0.0, t1, t1 + RAMP_S, t1 + RAMP_S + 1.44],
                                        [5 / 60, 5 / 60, 125 / 60, 125 / 60])


def stop_history():
    """25 mm/min for 2.4 s (1 mm), a stop of 2 s, 25 mm/min again for 4.8 s."""
    v, t1, r = 25 / 60, 2.4, RAMP_S
    return SlidingHistory.from_velocity([0.0, t1, t1 + r, t1 + r + 2.0, t1 + 2 * r + 2.0, t1 + 2 * r + 6.8],
                                        [v, v, 0.0, 0.0, v, v])


@pytest.fixture(scope="module")
def card(peek_card):
    return peek_card


@pytest.fixture(scope="module")
def il10(card):
    return card.interlayer_full.compressed(10, "adaptive")


def run_on_grid(law, traj):
    return drive(law, traj.time_s, traj.displacement_mm)[:, 0]


@pytest.mark.parametrize("history", ["5", "25", "125", "jump", "stop"])
def test_on_the_integrators_grid_the_law_is_the_integrator(card, il10, history):
    hist = {"jump": jump_history, "stop": stop_history}.get(history)
    hist = hist() if hist else SlidingHistory.constant(float(history), 4.0)
    tr = integrate(card.material, card.parameters, il10, [hist], card.options)[0]
    tau = run_on_grid(Law.from_card(card, il10), tr)
    peak = tr.shear_stress_Pa.max()
    assert np.max(np.abs(tau[1:] - tr.shear_stress_Pa[1:])) / peak < 1e-9


@pytest.mark.parametrize("history,dt", [("5", 1e-2), ("25", 1e-3), ("125", 1e-4), ("125", 1e-3),
                                        ("jump", 1e-3), ("stop", 1e-3)])
def test_on_a_host_grid_the_law_reproduces_converged_simulate_within_0_1_percent(card, il10, history, dt):
    hist = {"jump": jump_history, "stop": stop_history}.get(history)
    hist = hist() if hist else SlidingHistory.constant(float(history), 4.0)
    # simulate at 4x its default resolution: on a rate jump its own uniform grid (set by the
    # fastest rate over the whole history) is 0.25 % off the converged curve
    tr = integrate(card.material, card.parameters, il10, [hist],
                   replace(card.options, resolution=4.0))[0]
    t = np.arange(0.0, hist.duration_s + 0.5 * dt, dt)
    tau = drive(Law.from_card(card, il10), t, hist.displacement_at(t))[:, 0]
    # compare at the integrator's own times (its samples between steps are interpolated)
    law_at = np.interp(tr.time_s[1:], t[1:], tau[1:])
    peak = tr.shear_stress_Pa.max()
    assert np.max(np.abs(law_at - tr.shear_stress_Pa[1:])) / peak < 1e-3


def test_full_card_segments_by_default(card):
    law = Law.from_card(card)
    assert law.n_segments == card.interlayer.n_segments
    assert law.state_size == HEADER + 6 * law.n_segments


def newtonian_constants(**kw):
    base = dict(h_m=(3e-6,), weight=(1.0,), G_Pa=500.0, k_min_per_s=0.75, a=4.6, m=1.95,
                eta0_Pa_s=800.0, tau_star_Pa=1e5, n=1.0, tau_c2_Pa=1e12, tau_y_Pa=0.0,
                gdot_c_per_s=1e12, temperature_C=385.0)
    base.update(kw)
    return LawConstants(**base)


@pytest.mark.parametrize("dt", [1e-6, 1e-3, 0.1])
def test_maxwell_start_up_is_exact_for_any_dt(dt):
    # n = 1 gives eta = eta0/2 at all rates; no slip: tau = eta gdot (1 - exp(-t G/eta)).
    law = Law(newtonian_constants())
    v = 25 / 60
    t = np.arange(0, 2001) * dt
    tau = drive(law, t, v * t)[:, 0]
    eta, gdot = 400.0, v * 1e-3 / 3e-6
    exact = eta * gdot * (1 - np.exp(-t * 500.0 / eta))
    assert np.max(np.abs(tau - exact)) < 1e-10 * exact.max()


def test_at_rest_the_stress_relaxes_with_lambda0_and_the_states_evolve_at_k_min(card, il10):
    law = Law.from_card(card, il10)
    v, dt = 125 / 60, 1e-3
    state = law.init(1)
    for _ in range(300):                      # slide 0.6 mm: past the peak, kinetics running
        law.step(state, dt, v * dt)
    before = {k: x.copy() for k, x in law.view(state).items() if k in ("tau_x_Pa", "Za", "Zd")}
    running = law.view(state)["onset"][:, 0] > 0
    assert running[:5].all() and not running[-1]      # thin segments slip, the thickest not
    t_rest = 0.7
    for _ in range(int(round(t_rest / dt))):
        tau = law.step(state, dt, 0.0)
    lam0 = card.material.viscosity.eta0_Pa_s / card.parameters.G_Pa
    expected = before["tau_x_Pa"][:, 0] * np.exp(-t_rest / lam0)
    assert np.allclose(law.view(state)["tau_x_Pa"][:, 0], expected, rtol=1e-9)
    # tau_y keeps opposing the last slip direction
    assert tau[0] == pytest.approx(il10.weight @ expected + card.material.tau_y_Pa, rel=1e-9)
    k = card.parameters.k_min_per_s                    # k_max(0) = k_min: linear kinetics
    a_mat = np.array([[-k, k], [k, -2 * k]])
    for j in range(il10.n_segments):
        z = np.array([before["Za"][j, 0], before["Zd"][j, 0]])
        if running[j]:          # a segment that never reached tau_c2 keeps Za = 1 at rest
            z = expm(a_mat * t_rest) @ z
        assert law.view(state)["Za"][j, 0] == pytest.approx(z[0], abs=1e-10)
        assert law.view(state)["Zd"][j, 0] == pytest.approx(z[1], abs=1e-10)


def test_restart_after_a_stop_peaks_lower_than_the_virgin_interface(card, il10):
    hist = stop_history()
    law = Law.from_card(card, il10)
    t = np.arange(0.0, hist.duration_s, 1e-3)
    tau = drive(law, t, hist.displacement_at(t))[:, 0]
    t_restart = 2.4 + RAMP_S + 2.0
    first, second = tau[t < t_restart].max(), tau[t > t_restart].max()
    assert second < first


def signed_reference(consts, t_eval, vel_mm_s):
    """One segment, 2D: the equations of the law's docstring written out, solved with DOP853.

    State (tau_x, tau_y, Za, Zd); kinetics start when |tau| reaches tau_c2 (event).
    ``vel_mm_s(t)`` returns the in-plane velocity (2,) [mm/s], piecewise constant.
    """
    c = consts
    h = c.h_m[0]
    visc = CrossViscosity(c.eta0_Pa_s, c.tau_star_Pa, c.n)

    def rhs(t, y, on):
        v = np.asarray(vel_mm_s(t))
        speed = np.hypot(*v)
        e = v / speed if speed > 0 else np.zeros(2)
        za, zd = y[2], y[3]
        zs = 1 - za - zd
        gn = speed * 1e-3 / h
        g = gn - zs * max(gn - c.gdot_c_per_s, 0.0)
        eta = float(visc(g))
        dtau = (eta * g * e - y[:2]) * c.G_Pa / eta
        if not on:
            return [dtau[0], dtau[1], 0.0, 0.0]
        kmax = c.k_min_per_s + c.a * speed ** c.m
        kd = c.k_min_per_s * za + kmax * (1 - za)
        ke = kmax * za + c.k_min_per_s * (1 - za)
        return [dtau[0], dtau[1], -kd * za + ke * zd, kd * za - (ke + kd) * zd]

    def hit(t, y, on):
        return np.hypot(y[0], y[1]) - c.tau_c2_Pa
    hit.terminal, hit.direction = True, 1
    kw = dict(rtol=1e-10, atol=1e-8, method="DOP853", max_step=2e-3, dense_output=True)
    s1 = solve_ivp(rhs, (0, t_eval[-1]), [0, 0, 1, 0], args=(False,), events=hit, **kw)
    if s1.status != 1:
        return s1.sol(t_eval)
    t_on = s1.t_events[0][0]
    s2 = solve_ivp(rhs, (t_on, t_eval[-1]), s1.y_events[0][0], args=(True,), **kw)
    return np.where(t_eval < t_on, s1.sol(np.minimum(t_eval, t_on)), s2.sol(np.maximum(t_eval, t_on)))


def one_segment(card, h_um):
    law = Law.from_card(card, Interlayer.uniform([h_um]))
    return law, law.constants


def test_reversal_follows_the_signed_equations(card):
    law, c = one_segment(card, 1.0)
    v, t_rev, t_end, dt = 60 / 60, 1.0, 2.0, 1e-3       # 1 mm forward, then back
    t = np.arange(0, int(round(t_end / dt)) + 1) * dt
    d = np.where(t < t_rev, v * t, v * (2 * t_rev - t))
    tau = drive(law, t, d)[:, 0]
    ref = signed_reference(c, t, lambda s: (v if s < t_rev else -v, 0.0))
    tau_ref = ref[0] + c.tau_y_Pa * np.where(t <= t_rev + 1e-12, 1.0, -1.0)
    peak = np.abs(tau_ref).max()
    assert np.max(np.abs(tau[1:] - tau_ref[1:])) / peak < 2e-3
    assert tau[-1] < 0                                  # the stress follows the new direction
    k = int(round(t_rev / dt))                          # tau_y flips with the slip at once
    jump_visc = ref[0][k + 1] - ref[0][k]
    assert tau[k + 1] - tau[k] - jump_visc == pytest.approx(-2 * c.tau_y_Pa, rel=0.02)


def test_a_reversed_history_gives_the_opposite_stress(card, il10):
    law = Law.from_card(card, il10)
    hist = jump_history()
    t = np.linspace(0, hist.duration_s, 4001)
    d = hist.displacement_at(t)
    both = drive(law, t, np.stack([d, -d], axis=1))
    assert np.array_equal(both[:, 0], -both[:, 1])


def test_a_straight_2d_path_is_the_1d_law_along_it(card, il10):
    law = Law.from_card(card, il10)
    t = np.linspace(0, 3.0, 3001)
    d = (125 / 60) * t
    one = drive(law, t, d)[:, 0]
    angles = np.array([0.0, 0.4, 2.0, -2.9])
    path = d[:, None, None] * np.stack([np.cos(angles), np.sin(angles)])[None]
    trac = drive_2d(law, t, path)
    for k, a in enumerate(angles):
        assert np.allclose(trac[:, 0, k], -one * np.cos(a), atol=1e-9 * one.max())
        assert np.allclose(trac[:, 1, k], -one * np.sin(a), atol=1e-9 * one.max())


def test_a_90_degree_turn_follows_the_2d_equations(card):
    law, c = one_segment(card, 1.5)
    v, t_turn, t_end, dt = 60 / 60, 1.0, 2.5, 1e-3
    t = np.arange(0, int(round(t_end / dt)) + 1) * dt
    path = np.stack([np.minimum(t, t_turn) * v, np.maximum(t - t_turn, 0) * v], axis=1)
    trac = drive_2d(law, t, path)[:, :, 0]
    ref = signed_reference(c, t, lambda s: (v, 0.0) if s < t_turn else (0.0, v))
    e = np.where(t[:, None] <= t_turn + 1e-12, [1.0, 0.0], [0.0, 1.0])
    stress_ref = ref[:2].T + c.tau_y_Pa * e
    peak = np.abs(stress_ref).max()
    assert np.max(np.abs(-trac[1:] - stress_ref[1:])) / peak < 2e-3
    # after the turn the old component relaxes monotonically and the new one takes over
    after = t > t_turn
    assert np.all(np.diff(np.abs(trac[after, 0])) <= 0)
    assert -trac[-1, 1] > 10 * abs(trac[-1, 0])


def shifted_card(card, temperature_C):
    """The same card at another test temperature (eta0 re-evaluated by plyfit.io.card)."""
    from plyfit.io.card import parse_card
    import yaml
    raw = dict(card.raw)
    raw["temperature_C"] = temperature_C
    return parse_card(yaml.safe_dump(raw), base_dir=card.path.parent)


def test_temperature_shift_equals_the_card_at_that_temperature(card, il10):
    law = Law.from_card(card, il10)
    assert law.constants.has_temperature_shift
    hot = shifted_card(card, 400.0)
    assert hot.material.viscosity.eta0_Pa_s < card.material.viscosity.eta0_Pa_s
    hist = SlidingHistory.constant(60.0, 3.0)
    tr = integrate(hot.material, hot.parameters, il10, [hist], hot.options)[0]
    t = tr.time_s
    tau_t = drive(law, t, tr.displacement_mm, temperature_C=400.0)[:, 0]
    assert np.max(np.abs(tau_t[1:] - tr.shear_stress_Pa[1:])) / tr.shear_stress_Pa.max() < 1e-9
    tau_385 = drive(law, t, tr.displacement_mm, temperature_C=385.0)[:, 0]
    assert np.allclose(tau_385, drive(law, t, tr.displacement_mm)[:, 0], rtol=1e-12)


def test_a_card_without_shift_ignores_the_temperature(il10):
    c = newtonian_constants(n=0.38, tau_star_Pa=60500.0, eta0_Pa_s=578.6, tau_c2_Pa=35e3,
                            gdot_c_per_s=CrossViscosity(578.6, 60500.0, 0.38).critical_shear_rate(35e3))
    law = Law(c)
    t = np.linspace(0, 2, 401)
    a = drive(law, t, t)[:, 0]
    b = drive(law, t, t, temperature_C=300.0)[:, 0]
    assert np.array_equal(a, b)


def test_zero_dt_changes_nothing_and_bad_dt_is_refused(card, il10):
    law = Law.from_card(card, il10)
    state = law.init(3)
    law.step(state, 1e-3, np.array([1e-3, 0.0, -1e-3]))
    copy = state.copy()
    tau = law.step(state, 0.0, np.array([5.0, 5.0, 5.0]))
    assert np.array_equal(state, copy)
    assert tau[2] < 0 < tau[0]
    with pytest.raises(ValueError):
        law.step(state, -1e-3, 0.0)
    with pytest.raises(ValueError):
        law.step(state, float("nan"), 0.0)


@pytest.mark.parametrize("dt", [1e-6, 0.1, 1.0])
def test_stable_and_bounded_for_any_dt_and_fast_sliding(card, il10, dt):
    law = Law.from_card(card, il10)
    state = law.init(2)
    steps = min(2000, int(round(2.0 / dt)) + 1)
    for _ in range(steps):
        tau = law.step(state, dt, np.array([2000 / 60 * dt, 0.1 / 60 * dt]))   # 2000, 0.1 mm/min
        v = law.view(state)
        assert np.all(np.isfinite(tau))
        assert np.all((v["Za"] >= 0) & (v["Zd"] >= 0) & (v["Zs"] >= -1e-15) & (v["Za"] <= 1))
    # no stress above the no-slip steady stress of the thinnest segment plus tau_y
    visc = card.material.viscosity
    cap = float(visc.stress(2000 / 60 * 1e-3 / il10.h_m.min())) + card.material.tau_y_Pa
    assert np.all(tau <= cap)


def test_immediate_onset_is_the_integrators(card, il10):
    c2 = replace(card, options=ModelOptions(slip_onset="immediate"))
    tr = integrate(c2.material, c2.parameters, il10, [SlidingHistory.constant(125.0, 3.0)], c2.options)[0]
    tau = run_on_grid(Law.from_card(c2, il10), tr)
    assert np.max(np.abs(tau[1:] - tr.shear_stress_Pa[1:])) / tr.shear_stress_Pa.max() < 1e-9


def mixed_histories(n_points=16, n_alike=14):
    """Host increments for many 1D points side by side: explicit (1e-6, 1e-5 s) and implicit
    (2e-3 s) stretches; constant rates, a jump, a stop and restart, a reversal, a late start,
    forward and backward, so that points start slipping, stop and reverse at different steps;
    then ``n_alike`` points at 125 mm/min +- 1 % (whose chunks have all segments alike)."""
    dt = np.concatenate([np.full(200, 1e-5), np.full(300, 2e-3), np.full(200, 1e-6), np.full(300, 2e-3)])
    t_mid = np.cumsum(dt) - 0.5 * dt
    rates = np.array([125.0, 25.0, 5.0, 60.0, 200.0, 90.0, 125.0, 40.0])
    v = np.empty((dt.size, n_points))
    for i in range(n_points):
        r = rates[i % rates.size] / 60 * (1 + 0.01 * i)
        kind = i % 4
        if kind == 0:
            vi = np.full(dt.size, r)                                          # constant
        elif kind == 1:
            vi = np.where(t_mid < 0.5, r / 25, r)                             # jump
        elif kind == 2:
            vi = np.where((t_mid > 0.6) & (t_mid < 1.1), 0.0, r)              # stop, restart
        else:
            vi = np.where(t_mid < 0.05 * i, 0.0, np.where(t_mid < 1.0, r, -r))  # late start, reversal
        v[:, i] = vi if i % 2 == 0 else -vi
    alike = 125 / 60 * (1 + 0.01 * (np.arange(n_alike) % 3 - 1))
    v = np.concatenate([v, np.broadcast_to(alike, (dt.size, n_alike))], axis=1)
    return dt, v * dt[:, None]


def drive_increments(law, dt, ds, two_d=False):
    state = law.init(ds.shape[-1])
    out = [law.step_2d(state, dt[k], ds[k]) if two_d else law.step(state, dt[k], ds[k])
           for k in range(len(dt))]
    return np.array(out), state


def test_the_result_does_not_depend_on_the_chunk_of_points(card, il10, monkeypatch):
    # chunks of 7 points (1D) and 2 points (2D) against all points in one pass: the chunks
    # take their own ways (Taylor order, skipped rows, credits), the same numbers to rounding
    import plyfit.physics.law as law_module
    law = Law.from_card(card, il10)
    dt, ds = mixed_histories()
    angle = np.linspace(0.0, 2.5, 6)
    turn = np.where(np.arange(dt.size)[:, None] < 600, 0.0, np.pi / 2)[:, :, None] + angle  # (T, 1, 6)
    speed = np.abs(ds[:, :6])[:, None, :]
    ds2 = speed * np.concatenate([np.cos(turn), np.sin(turn)], axis=1)                     # (T, 2, 6)
    ds2[:, :, 3] *= np.where(np.arange(dt.size) < 400, 1.0, -1.0)[:, None]                  # a 2D reversal
    dt_points = np.repeat(dt[:, None], ds.shape[1], axis=1)
    dt_points[::7, ::3] = 0.0                         # one dt per point: some hosts skip steps
    runs = {"1D": (dt, ds, False), "2D": (dt, ds2, True), "dt per point": (dt_points, ds, False)}
    for name, chunk in (("1D", 7), ("2D", 2), ("dt per point", 7)):
        got = {}
        for size in (chunk, None):
            monkeypatch.setattr(law_module, "CHUNK_POINTS", 10 ** 9 if size is None else size)
            monkeypatch.setattr(law_module, "CHUNK_ELEMENTS", 0)
            law._ws = None
            got[size] = drive_increments(law, *runs[name])
        (ref, ref_state), (out, state) = got[None], got[chunk]
        peak = np.abs(ref).max()
        assert np.max(np.abs(out - ref)) <= 1e-13 * peak, name
        tau_rows = slice(HEADER, HEADER + 2 * law.n_segments)
        assert np.max(np.abs(state[tau_rows] - ref_state[tau_rows])) <= 1e-13 * peak, name
        assert np.allclose(state, ref_state, rtol=1e-12, atol=1e-14), name
        onset = law.view(ref_state)["onset"]      # some segments slip, others have not yet
        assert (onset > 0).any() and (onset <= 0).any(), name


@pytest.mark.parametrize("order", [2, 3, 4, None])
def test_the_kinetic_step_is_the_matrix_exponential_to_rounding(card, il10, order):
    # one step from a slid state (kinetics running, no credit) against scipy's expm of A t with
    # the midpoint rates of Eq. (7), at the largest dt of each Taylor order (the largest
    # remainder) and just above the last one (Sylvester's formula)
    import plyfit.physics.law as law_module
    law = Law.from_card(card, il10)
    c = law.constants
    v = 125 / 60
    state = law.init(1)
    for _ in range(500):
        law.step(state, 1e-3, v * 1e-3)
    dk = c.a * v ** c.m                               # k_max - k_min, Eq. (10)
    bounds = dict(law_module.TAYLOR_BOUNDS)
    rate = 3 * c.k_min_per_s + 2 * dk                 # the bound on ||A|| the chunk uses
    dt = 0.98 * bounds[order] / rate if order else 1.5 * bounds[4] / rate
    y0 = law.view(state)["one_minus_Za"][:, 0].copy()
    law.step(state, dt, v * dt)                       # now dt_prev = dt: the midpoint ratio is 1/2
    running = law.view(state)["onset"][:, 0] == 1.0
    assert running.sum() >= 5
    # every other running segment put far from its quasi-steady state (Z^a = 0, Z^d = 1), so
    # that the fast kinetic mode, with k_sum + k_d at the bound, carries the Taylor remainder
    far = np.flatnonzero(running)[::2]
    for key in ("one_minus_Za", "one_minus_Za_prev", "Zd"):
        law.view(state)[key][far] = 1.0
    y0[far] = 1.0
    y1 = law.view(state)["one_minus_Za"][:, 0].copy()
    zd1 = law.view(state)["Zd"][:, 0].copy()
    assert order == next((k for k, x in law_module.TAYLOR_BOUNDS if rate * dt <= x), None)
    law.step(state, dt, v * dt)
    after = law.view(state)
    yam = np.clip(y1 + 0.5 * (y1 - y0), 0.0, 1.0)     # 1 - Z^a extrapolated to the midpoint
    for j in np.flatnonzero(running):
        kd = c.k_min_per_s + dk * yam[j]
        ke = 2 * c.k_min_per_s + dk - kd
        a_mat = np.array([[-kd, ke], [kd, -(ke + kd)]])
        z = expm(a_mat * dt) @ np.array([1 - y1[j], zd1[j]])
        assert after["Za"][j, 0] == pytest.approx(z[0], abs=4e-16)
        assert after["Zd"][j, 0] == pytest.approx(z[1], abs=4e-16)

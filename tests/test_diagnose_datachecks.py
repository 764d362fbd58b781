"""Checks on the recordings themselves: recover a known actuator ramp and load-cell offset, and
report nothing for a straight d(t) and a zero-mean pre-load."""
import numpy as np
import pytest

from plyfit.diagnose.datachecks import check_actuator_ramp, check_load_offset, fit_ramp
from plyfit.io.recording import Recording


def ar1(rng, n, rho, sd):
    e = rng.normal(0, sd * np.sqrt(1 - rho ** 2), n)
    x = np.empty(n)
    x[0] = rng.normal(0, sd)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def recording(rng, rate, ramp_s=0.0, pre_kPa=None, fs=100.0, travel=5.0):
    v = rate / 60.0
    T = travel / v + ramp_s
    t = np.arange(0.0, T, 1.0 / fs)
    d = v * (t - ramp_s * (1 - np.exp(-t / ramp_s))) if ramp_s > 0 else v * t
    d = np.maximum.accumulate(np.round((d + rng.normal(0, 0.0005, t.size)) / 0.001) * 0.001)
    pre = None
    if pre_kPa is not None:
        n = 50
        pre = {"time_s": -np.arange(n)[::-1] / fs,
               "shear_stress_kPa": pre_kPa + rng.normal(0, 0.08, n) + ar1(rng, n, 0.98, 0.12)}
    return Recording(t, d - d[0], np.full(t.size, 10.0), rate, source=f"V{rate:g}", pre_motion=pre)


@pytest.mark.parametrize("ramp_s", [0.05, 0.2])
def test_a_known_actuator_ramp_is_recovered(ramp_s):
    rng = np.random.default_rng(1)
    recs = [recording(rng, r, ramp_s) for r in (25.0, 60.0, 125.0, 125.0)]
    res = check_actuator_ramp(recs)
    assert res["found"]
    p = res["parameters"]["ramp_time_s"]
    assert p["ci95"][0] < ramp_s * 1.15 and p["ci95"][1] > ramp_s * 0.85
    assert p["value"] == pytest.approx(ramp_s, rel=0.2)
    ev = res["evidence"]
    assert ev["delta_aic_eff"] < -10 and ev["held_out_rmse_after"] < ev["held_out_rmse_before"]


def test_a_straight_d_of_t_has_no_ramp():
    for seed in range(3):
        rng = np.random.default_rng(seed)
        recs = [recording(rng, r) for r in (5.0, 25.0, 125.0, 125.0)]
        assert not check_actuator_ramp(recs)["found"]


def test_single_ramp_fit_by_hand():
    rng = np.random.default_rng(4)
    f = fit_ramp(recording(rng, 125.0, 0.1))
    assert f["ramp_time_s"] == pytest.approx(0.1, rel=0.15)
    assert f["rss_ramp"] < 0.2 * f["rss_linear"]


def test_a_known_load_offset_before_motion_is_recovered():
    rng = np.random.default_rng(2)
    recs = [recording(rng, r, pre_kPa=0.6) for r in (5.0, 25.0, 25.0, 125.0, 125.0)]
    res = check_load_offset(recs)
    assert res["found"]
    lo, hi = res["parameters"]["offset_kPa"]["ci95"]
    assert lo < 0.6 < hi
    assert res["evidence"]["held_out_rmse_after"] < res["evidence"]["held_out_rmse_before"]


@pytest.mark.parametrize("seed", range(4))
def test_a_zero_load_before_motion_gives_no_offset(seed):
    rng = np.random.default_rng(seed)
    recs = [recording(rng, r, pre_kPa=0.0) for r in (5.0, 25.0, 25.0, 125.0, 125.0)]
    assert not check_load_offset(recs)["found"]


def test_no_samples_before_motion_means_no_check():
    rng = np.random.default_rng(0)
    assert check_load_offset([recording(rng, 25.0)]) is None


def test_samples_at_rest_without_offset_hold_the_model_offset_at_the_measured_value():
    """With samples at rest that show no offset, a load_offset candidate may fit the drift only:
    its offset enters at the measured value, whatever the cell pattern's estimate was (a free
    offset would stand in for a tau_y other than the card's, against the recordings)."""
    from types import SimpleNamespace

    from plyfit.diagnose import run as drun

    rng = np.random.default_rng(7)
    recs = [recording(rng, r, pre_kPa=0.0) for r in (5.0, 25.0, 125.0)]
    chk = check_load_offset(recs)
    assert chk is not None and not chk["found"]
    measured = chk["parameters"]["offset_kPa"]["value"]
    state0 = {"values": {"G_Pa": 500.0}, "effects": []}
    fake = SimpleNamespace(effects=None, card=None, base=SimpleNamespace(recordings=recs))
    loc = SimpleNamespace(checks=[chk], map0="map0")
    state, mp, names, fixed = drun._data_informed(fake, state0, loc)
    assert names == [] and state is state0 and fixed == {"offset_kPa": measured}

    seen = []
    runner = SimpleNamespace(map=lambda fn, jobs: seen.extend(jobs) or [None] * len(jobs))
    fake_run = SimpleNamespace(runner=runner, seed=0, tick=lambda *a: None, lap=lambda *a: None)
    drun._refit_candidates(fake_run, state0, [(["load_offset"], {"offset_kPa": 4.0, "drift_kPa_per_min": 1.0})],
                           fixed, "candidates")
    names_, start, _seed, fixed_names, _starts = seen[0]
    assert names_ == ["load_offset"] and start["offset_kPa"] == measured and start["drift_kPa_per_min"] == 1.0
    assert "offset_kPa" in fixed_names


def _with_hold(rec, stress_kPa, fs=100.0):
    n = stress_kPa.size
    rec.pre_motion = {"time_s": -np.arange(n)[::-1] / fs, "shear_stress_kPa": np.asarray(stress_kPa, float)}
    return rec


@pytest.mark.parametrize("seed", range(4))
def test_a_hold_at_rest_with_coloured_noise_and_drift_is_at_rest(seed):
    from plyfit.diagnose.datachecks import DRIFT_MAX_KPA_PER_MIN, hold_at_rest
    rng = np.random.default_rng(seed)
    t = np.arange(50) / 100.0
    # a drift of half the steepest allowed one plus AR(1) load-cell noise: a zero at rest
    y = 0.4 + 0.5 * DRIFT_MAX_KPA_PER_MIN / 60.0 * t + rng.normal(0, 0.08, t.size) + ar1(rng, t.size, 0.98, 0.12)
    assert hold_at_rest(_with_hold(recording(rng, 25.0), y))["at_rest"]


def test_a_load_build_up_before_the_detected_start_is_not_a_zero_offset():
    """A file that starts inside an actuator start-up: the first samples already carry tau_y and
    a rising viscous stress (by hand: 1.8 kPa + 5 kPa/s over 0.2 s, about what the start-up of
    a 0.3 s ramp at 5 mm/min gives) before motion is detected. They do not measure the
    load-cell zero: not at rest, and with no other hold the offset check does not run."""
    from plyfit.diagnose.datachecks import hold_at_rest
    rng = np.random.default_rng(3)
    t = np.arange(20) / 100.0
    recs = [_with_hold(recording(rng, r), 1.8 + 5.0 * t + rng.normal(0, 0.1, t.size)) for r in (5.0, 25.0, 125.0)]
    rest = hold_at_rest(recs[0])
    assert not rest["at_rest"] and rest["trend_kPa_per_min"] == pytest.approx(300.0, rel=0.2)
    assert check_load_offset(recs) is None
    # one hold at rest among them: only it measures the zero
    recs.append(recording(rng, 60.0, pre_kPa=0.0))
    res = check_load_offset(recs)
    assert res is not None and not res["found"] and len(res["per_recording"]) == 1
    assert {r["file"] for r in res["evidence"]["holds_not_at_rest"]} == {"V5", "V25", "V125"}

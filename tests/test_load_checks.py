"""Load-time checks of issue 13: varying-rate recordings (item 2), headers that contradict the
card or each other (item 3), force sign and unit (item 4), the same data twice (item 9)."""
import shutil

import numpy as np
import pytest

from plyfit.cli import main
from plyfit.errors import RecordingError
from plyfit.io.loaders import load_recordings, parse_recording
from plyfit.io.recording import format_v1

from conftest import CONFIGS, ROOT

CARD = str(CONFIGS / "c_peek.yaml")
GEOM = {"contact_area_mm2": 2500, "interfaces": 2}
PEEK = {"material": "C/PEEK (Cetex TC1200) at 385 C", "temperature_C": 385, "normal_pressure_kPa": 15}


def curve(rate=25.0, n=400, travel=5.0):
    t = np.linspace(0.0, travel / rate * 60.0, n)
    d = rate / 60.0 * t
    force = 9 + 91 * (1 - np.exp(-d / 0.3))           # N: 1.8 kPa (tau_y) .. 20 kPa
    return t, d, force


def v1(t, d, f, **meta):
    return format_v1(t, d, f, metadata={**GEOM, **meta}).encode()


# ---------------------------------------------------------------- item 2: varying rate
def rate_jump(rates=(5.0, 125.0, 25.0), lengths=(1.0, 2.0, 2.0), fs=50.0):
    """d(t) of a 5 -> 125 -> 25 mm/min test (piecewise constant V), logged at fs Hz."""
    knots_t, knots_d = [0.0], [0.0]
    for r, L in zip(rates, lengths):
        knots_t.append(knots_t[-1] + L / r * 60.0)
        knots_d.append(knots_d[-1] + L)
    t = np.arange(0.0, knots_t[-1], 1.0 / fs)
    d = np.interp(t, knots_t, knots_d)
    return t, d, 20 + 80 * (1 - np.exp(-d / 0.3)), float(knots_d[-1] / knots_t[-1] * 60.0)


def test_header_varying_rate_is_accepted_with_its_mean_rate():
    t, d, f, mean = rate_jump()
    rec = parse_recording(v1(t, d, f, sliding_rate_mm_min="varying", mean_rate_mm_min=f"{mean:.4g}"),
                          source="jump.csv")
    assert rec.varying_rate is True
    assert rec.rate_mm_min == pytest.approx(t.size / (t.size - 1) * mean, rel=0.01)
    assert not any("differs" in w for w in rec.warnings), rec.warnings


def test_varying_rate_found_in_the_data_and_rate_option_ignored():
    t, d, f, mean = rate_jump()
    data = v1(t, d, f, sliding_rate_mm_min=f"{mean:.4g}")   # what a logger with a mean rate writes
    rec = parse_recording(data, source="jump.csv", rate_mm_min=25.0)
    assert rec.varying_rate is True and rec.rate_mm_min == pytest.approx(mean, rel=0.01)
    assert any("--rate 25 ignored" in w for w in rec.warnings), rec.warnings
    assert any("varying-rate" in w and "mm/min" in w for w in rec.warnings), rec.warnings


@pytest.mark.parametrize("ramp_s", [0.0, 0.3, 2.0])
def test_constant_rate_with_actuator_ramp_is_not_varying(ramp_s):
    rate = 125.0 if ramp_s < 1 else 5.0
    t = np.linspace(0.0, 5.0 / rate * 60.0 + 3 * ramp_s, 600)
    v = rate / 60.0
    d = v * (t - ramp_s * (1 - np.exp(-t / ramp_s))) if ramp_s else v * t
    rec = parse_recording(v1(t, d, 20 + 80 * (1 - np.exp(-d / 0.3)), sliding_rate_mm_min=rate),
                          source="r.csv")
    assert rec.varying_rate is False and rec.rate_mm_min == rate


def test_cli_fit_of_a_varying_recording_is_not_refused(tmp_path, capsys):
    t, d, f, mean = rate_jump()
    p = tmp_path / "jump.csv"
    p.write_bytes(v1(t, d, f, sliding_rate_mm_min="varying", mean_rate_mm_min=f"{mean:.4g}", **PEEK))
    code = main(["fit", CARD, str(p), "--free", "G", "--starts", "0", "--no-profiles", "--segments", "4",
                 "--json", "--quiet"])
    err = capsys.readouterr().err
    assert "contradicts" not in err and "not a rate" not in err
    assert code in (0, 1), err


# ---------------------------------------------------------------- item 3: header vs card
@pytest.mark.parametrize("meta,fragment", [
    ({"temperature_C": 370}, "more than 5 K"),
    ({"material": "C/LM-PAEK (Cetex TC1225) at 365 C"}, "another polymer"),
    ({"normal_pressure_kPa": 50}, "more than 20 %"),
])
def test_header_contradicting_the_card_is_refused(peek_card, meta, fragment):
    with pytest.raises(RecordingError, match=fragment):
        parse_recording(v1(*curve(), sliding_rate_mm_min=25, **{**PEEK, **meta}), source="x.csv",
                        card=peek_card)


@pytest.mark.parametrize("meta,fragment", [
    ({"temperature_C": 387}, "differs from the card's 385 C by 2 K"),
    ({"material": "PEEK"}, "header material 'PEEK' differs"),
    ({"normal_pressure_kPa": 16.5}, "differs from the card's 15 kPa by 10 %"),
])
def test_small_differences_from_the_card_are_warned(peek_card, meta, fragment):
    rec = parse_recording(v1(*curve(), sliding_rate_mm_min=25, **{**PEEK, **meta}), source="x.csv",
                          card=peek_card)
    assert any(fragment in w for w in rec.warnings), rec.warnings


def test_matching_headers_give_no_warning(peek_card):
    rec = parse_recording(v1(*curve(), sliding_rate_mm_min=25, **PEEK), source="x.csv", card=peek_card)
    assert rec.warnings == []


def test_headers_that_contradict_each_other(tmp_path):
    t, d, f = curve()
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    a.write_bytes(v1(t, d, f, sliding_rate_mm_min=25, temperature_C=385))
    b.write_bytes(v1(t, d, f * 1.01, sliding_rate_mm_min=25, temperature_C=378))
    c.write_bytes(v1(t, d, f * 1.02, sliding_rate_mm_min=25, material="C/LM-PAEK"))
    with pytest.raises(RecordingError, match="385 C differs from .*b.csv's 378 C by 7 K"):
        load_recordings([a, b])
    a.write_bytes(v1(t, d, f, sliding_rate_mm_min=25, material="C/PEEK"))
    with pytest.raises(RecordingError, match="another polymer"):
        load_recordings([a, c])


def test_cli_lmpaek_data_with_the_peek_card_is_refused(capsys):
    code = main(["fit", CARD, str(ROOT / "sample_data/c_lmpaek/V5_1.csv"), "--json"])
    err = capsys.readouterr().err
    assert code == 2 and "another polymer" in err and err.count("\n") == 1, err


# ---------------------------------------------------------------- item 4: force sign and unit
@pytest.mark.parametrize("scale,fragment", [
    (-1.0, "load cell reads tension as negative"),
    (0.0, "zero in every row"),
    (1e28, "above 10 MPa"),
    (1e3, "above 10 MPa"),           # N values under a [kN] label: 100 kN -> 20 MPa
])
def test_impossible_force_is_refused(peek_card, scale, fragment):
    t, d, f = curve()
    with pytest.raises(RecordingError, match=fragment):
        parse_recording(v1(t, d, f * scale, sliding_rate_mm_min=25), source="x.csv", card=peek_card)


def test_force_in_kn_under_an_n_label_is_warned(peek_card):
    t, d, f = curve()
    rec = parse_recording(v1(t, d, f / 1e3, sliding_rate_mm_min=25), source="x.csv", card=peek_card)
    assert any("maximum stress 0.02 kPa is below tau_y = 1.8 kPa: check the force unit" in w
               for w in rec.warnings), rec.warnings


def test_small_negative_offset_is_a_warning_not_an_error(peek_card):
    t, d, f = curve()
    f = f.copy()
    f[: 60] = -10.0                      # 15 % of the rows below zero: the load cell's zero
    rec = parse_recording(v1(t, d, f, sliding_rate_mm_min=25), source="x.csv", card=peek_card)
    assert any("negative in 15 % of the rows" in w for w in rec.warnings), rec.warnings


# ---------------------------------------------------------------- item 9: the same data twice
def test_same_file_twice_or_a_copy_is_refused(tmp_path, capsys):
    src = ROOT / "sample_data/c_peek/V25_1.csv"
    copy = tmp_path / "V25_copy.csv"
    shutil.copy(src, copy)
    with pytest.raises(RecordingError, match="the same file as .*V25_1.csv"):
        load_recordings([src, src])
    with pytest.raises(RecordingError, match="the same file as"):
        load_recordings([src, copy])
    relabelled = tmp_path / "V25_9.csv"
    relabelled.write_text(src.read_text().replace("PEEK-25-1", "PEEK-25-9"))
    with pytest.raises(RecordingError, match="the same data as .*only the header differs"):
        load_recordings([src, relabelled])
    assert main(["fit", CARD, str(src), str(copy), "--json"]) == 2
    assert "V25_copy.csv" in capsys.readouterr().err


# ---------------------------------------------------------------- the end of the record
def with_tail(t, d, f, *, rest_s=0.0, return_mm=0.0, fs=None, rate=25.0):
    """The test of ``curve`` followed by a rest of ``rest_s`` (the force relaxing) and then a
    return stroke of ``return_mm`` at the test rate; the kept part is (t, d, f) unchanged."""
    fs = fs or (t.size - 1) / (t[-1] - t[0])
    tail_t = np.arange(1, int(round(rest_s * fs)) + 1) / fs
    rest_d = np.full(tail_t.size, d[-1])
    rest_f = 9 + (f[-1] - 9) * np.exp(-tail_t / 0.4)
    back_t = np.arange(1, int(round(return_mm / rate * 60 * fs)) + 1) / fs
    back_d = d[-1] - rate / 60.0 * back_t
    back_f = np.full(back_t.size, 9.0 - 5.0)
    t_all = np.concatenate([t, t[-1] + tail_t, t[-1] + rest_s + back_t])
    return t_all, np.concatenate([d, rest_d, back_d]), np.concatenate([f, rest_f, back_f])


@pytest.mark.parametrize("fs", [10.0, 50.0, 400.0])
def test_a_rest_after_the_motion_is_cut_at_any_sampling_rate(fs):
    t = np.arange(0.0, 12.0 + 1e-9, 1.0 / fs)
    d, f = 25.0 / 60.0 * t, 9 + 91 * (1 - np.exp(-25.0 / 60.0 * t / 0.3))
    plain = parse_recording(v1(t, d, f, sliding_rate_mm_min=25), source="V25.csv")
    rec = parse_recording(v1(*with_tail(t, d, f, rest_s=3.0, fs=fs), sliding_rate_mm_min=25), source="V25.csv")
    cut = [w for w in rec.warnings if "after the motion stops" in w]
    assert len(cut) == 1 and f"{int(round(3.0 * fs))} rows" in cut[0], rec.warnings
    # what is kept is the recording without the rest, sample for sample
    np.testing.assert_allclose(rec.time_s, plain.time_s, atol=1e-9)
    np.testing.assert_allclose(rec.shear_stress_kPa, plain.shear_stress_kPa, atol=1e-9)
    assert not any("after the motion stops" in w for w in plain.warnings)


def test_noisy_motion_to_the_last_sample_is_not_cut():
    rng = np.random.default_rng(3)
    for rate in (5.0, 125.0):
        t, d, f = curve(rate=rate, n=2000)
        d = d + rng.normal(0.0, 0.002, d.size)       # a 2 um encoder, moving to the end
        rec = parse_recording(v1(t, d, f, sliding_rate_mm_min=rate), source="x.csv")
        assert rec.time_s.size == t.size
        assert not any("ignored" in w for w in rec.warnings), rec.warnings
    # 2 mm/min at 50 Hz through a 1 um encoder with 0.5 um noise: 0.7 um a sample, so the last
    # samples often read alike; that is no rest, wherever the record ends
    from plyfit.io.onset import motion_end
    t = np.arange(0.0, 180.0 + 1e-9, 0.02)
    for k in range(10):
        d = np.round((2.0 / 60.0 * t + rng.normal(0.0, 0.5e-3, t.size)) * 1000.0) / 1000.0
        assert [e for e in range(t.size - 8, t.size + 1) if motion_end(t[:e], d[:e]) is not None] == []
    # ... and a rest of 1 s at its end is one
    d = np.concatenate([d, np.full(50, d[-1])])
    assert motion_end(np.arange(d.size) * 0.02, d) == pytest.approx(t[-1], abs=0.05)


@pytest.mark.parametrize("rest_s", [0.0, 2.0])
def test_a_return_stroke_is_cut_and_named_and_a_backwards_test_still_refused(rest_s):
    t, d, f = curve()
    plain = parse_recording(v1(t, d, f, sliding_rate_mm_min=25), source="V25.csv")
    rec = parse_recording(v1(*with_tail(t, d, f, rest_s=rest_s, return_mm=3.0), sliding_rate_mm_min=25),
                          source="V25.csv")
    assert any("return stroke" in w for w in rec.warnings), rec.warnings
    assert any("after the motion stops" in w for w in rec.warnings) == (rest_s > 0), rec.warnings
    np.testing.assert_allclose(rec.shear_stress_kPa, plain.shear_stress_kPa, atol=1e-9)
    with pytest.raises(RecordingError, match="backwards"):      # mostly backwards: not a return stroke
        parse_recording(v1(t, -d, f, sliding_rate_mm_min=25), source="neg.csv")
    with pytest.raises(RecordingError, match="backwards"):      # a step back in the middle
        bad = d.copy()
        bad[150:] -= 0.5
        parse_recording(v1(t, bad, f, sliding_rate_mm_min=25), source="mid.csv")


def test_a_varying_rate_test_keeps_its_rest():
    t, d, f, mean = rate_jump()
    t2, d2, f2 = with_tail(t, d, f, rest_s=2.0, fs=50.0)
    rec = parse_recording(v1(t2, d2, f2, sliding_rate_mm_min="varying"), source="jump.csv")
    assert rec.varying_rate and rec.time_s.size == t2.size
    assert not any("after the motion stops" in w for w in rec.warnings)

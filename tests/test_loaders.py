"""Loader tests: every accepted format gives the same numbers; every rejected one a clear error."""
import numpy as np
import pytest

from plyfit.errors import PlyfitError, RecordingError
from plyfit.io.loaders import group_by_rate, load_recording, parse_recording
from plyfit.io.recording import format_v1, sliding_history_of

N = 200
T = np.linspace(0, 12, N)              # s
D = T * 25 / 60                         # mm at 25 mm/min
F = 100 + 50 * np.sin(T)                # N
TAU = F / (2 * 2500e-6) * 1e-3          # kPa, Eq. (12)
META = {"sliding_rate_mm_min": 25, "contact_area_mm2": 2500, "interfaces": 2, "specimen": "S1"}


def v1_text():
    return format_v1(T, D, F, metadata=META)


def check(rec, tau=TAU):
    assert rec.rate_mm_min == pytest.approx(25.0)
    assert np.allclose(rec.time_s, T, atol=1e-6)
    assert np.allclose(rec.displacement_mm, D, atol=1e-6)
    assert np.allclose(rec.shear_stress_kPa, tau, rtol=1e-5, atol=1e-5)


def table(sep, dec, names, cols, header_lines=("# sliding_rate_mm_min: 25", "# contact_area_mm2: 2500",
                                               "# interfaces: 2")):
    rows = [sep.join(names)]
    for vals in zip(*cols):
        rows.append(sep.join(f"{v:.6f}".replace(".", dec) for v in vals))
    return "\n".join(list(header_lines) + rows) + "\n"


def test_v1_round_trip(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text(v1_text())
    rec = load_recording(p)
    check(rec)
    assert rec.metadata["specimen"] == "S1"
    assert rec.sha256 and len(rec.sha256) == 64


def test_tester_brackets_kn_and_semicolon_decimal_comma():
    text = table(";", ",", ["Time [s]", "Displacement (mm)", "Force [kN]"], [T, D, F / 1e3])
    check(parse_recording(text.encode(), source="t.csv"))


def test_tab_separated_with_ms_and_um():
    text = table("\t", ".", ["Time (ms)", "Position [um]", "Load [N]"], [T * 1e3, D * 1e3, F])
    check(parse_recording(text.encode(), source="t.tsv"))


def test_shear_stress_column_instead_of_force():
    text = table(",", ".", ["time_s", "displacement_mm", "shear_stress_kPa"], [T, D, TAU], header_lines=())
    rec = parse_recording(text.encode(), source="V25.csv")
    check(rec)
    assert rec.metadata["rate_source"] == "file name"


def test_shear_stress_in_pa():
    text = table(",", ".", ["t [s]", "d [mm]", "tau [Pa]"], [T, D, TAU * 1e3], header_lines=())
    check(parse_recording(text.encode(), source="x.csv", rate_mm_min=25))


def test_columns_option_maps_names_and_units():
    text = table(",", ".", ["Zeit", "Weg", "Kraft"], [T, D, F / 1e3])
    rec = parse_recording(text.encode(), source="x.csv", columns="time=Zeit:s,displacement=Weg:mm,force=Kraft:kN")
    check(rec)


def test_utf8_bom_and_utf16_accepted():
    text = v1_text()
    check(parse_recording(b"\xef\xbb\xbf" + text.encode("utf-8"), source="bom.csv"))
    check(parse_recording(text.encode("utf-16"), source="u16.csv"))


@pytest.mark.parametrize("name,rate", [("V40_2.csv", 40), ("peek_40mm_min_1.csv", 40), ("x_2.5mmmin.csv", 2.5),
                                       ("run V125.csv", 125)])
def test_rate_from_file_name(name, rate):
    from plyfit.io.loaders import _rate_from_name
    assert _rate_from_name(name) == pytest.approx(rate)


def test_rate_from_slope_with_warning_and_option_priority():
    text = table(",", ".", ["time_s", "displacement_mm", "force_N"], [T, D, F],
                 header_lines=("# contact_area_mm2: 2500", "# interfaces: 2"))
    rec = parse_recording(text.encode(), source="x.csv")
    assert rec.rate_mm_min == pytest.approx(25.0, rel=1e-6)
    assert any("slope" in w for w in rec.warnings)
    rec2 = parse_recording(text.encode(), source="x.csv", rate_mm_min=24.0)
    assert rec2.rate_mm_min == 24.0
    assert any("differs" in w for w in rec2.warnings) is False  # 4 % off: no warning


def test_rate_mismatch_warns_then_refuses():
    text = v1_text().replace("sliding_rate_mm_min: 25", "sliding_rate_mm_min: 27")
    rec = parse_recording(text.encode(), source="x.csv")
    assert any("differs" in w for w in rec.warnings)
    bad = v1_text().replace("sliding_rate_mm_min: 25", "sliding_rate_mm_min: 125")
    with pytest.raises(RecordingError, match="contradicts"):
        parse_recording(bad.encode(), source="x.csv")


def test_card_supplies_geometry(peek_card):
    text = table(",", ".", ["time_s", "displacement_mm", "force_N"], [T, D, F], header_lines=("# rate: 25 mm/min",))
    check(parse_recording(text.encode(), source="x.csv", card=peek_card))


def test_pre_motion_split_off_and_time_rezeroed():
    t = np.concatenate([np.linspace(-2, -0.01, 50), T])
    d = np.concatenate([np.zeros(50), D])
    f = np.concatenate([np.full(50, 12.0), F])
    rec = parse_recording(format_v1(t - t[0], d, f, metadata=META).encode(), source="x.csv")
    assert rec.pre_motion is not None and rec.pre_motion["time_s"].size >= 40
    assert rec.time_s[0] == 0 and rec.displacement_mm[0] == pytest.approx(0)
    assert rec.time_s[-1] == pytest.approx(12.0 + 0.01, abs=0.02)


def test_large_recording_is_thinned_with_warning():
    n = 200_000
    t = np.linspace(0, 12, n)
    text = format_v1(t, t * 25 / 60, 100 + 0 * t, metadata=META)
    rec = parse_recording(text.encode(), source="big.csv")
    assert rec.n_points <= 20_000
    assert any("thinned" in w for w in rec.warnings)


def test_sliding_history_constant_when_linear_else_measured():
    rec = parse_recording(v1_text().encode(), source="x.csv")
    h = sliding_history_of(rec)
    assert h.kind == "velocity" and h.total_displacement_mm == pytest.approx(D[-1])
    ramp = np.minimum(T / 3.0, 1.0)
    d2 = np.concatenate([[0], np.cumsum(np.diff(T) * 25 / 60 * ramp[1:])])
    rec2 = parse_recording(format_v1(T, d2, F, metadata={**META, "sliding_rate_mm_min": 25}).encode(),
                           source="y.csv", rate_mm_min=None)
    h2 = sliding_history_of(rec2)
    assert h2.kind == "displacement"
    assert h2.displacement_at(1.0) < 0.5 * 25 / 60 * 1.0 * 1.2


def test_group_by_rate():
    recs = [parse_recording(v1_text().replace("25", r).encode(), source=f"{i}.csv", rate_mm_min=float(r))
            for i, r in enumerate(["25", "25", "25"])]
    g = group_by_rate(recs)
    assert list(g) == [25.0] and len(g[25.0]) == 3


BAD = [
    (b"", "empty"),
    (b"# plyfit recording v1\n# sliding_rate_mm_min: 25\n", "no column header"),
    (b"time_s,displacement_mm,force_N\n", "header only"),
    (b"time_s;displacement_mm\n" + b"1;2\n" * 30, "missing column"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{i},{i}.5,1,5\n" for i in range(30))).encode(),
     "decimal commas need ';'"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{i},{i * .1},abc\n" for i in range(30))).encode(),
     "not a number"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{i},{i * .1},{'nan' if i == 7 else 1}\n" for i in range(30))).encode(),
     "NaN"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{30 - i},{i * .1},1\n" for i in range(30))).encode(),
     "time decreases"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{i // 2},{i * .1},1\n" for i in range(30))).encode(),
     "duplicate time stamp"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{i},{(i if i < 15 else i - 5) * .1},1\n" for i in range(30))).encode(),
     "runs backwards"),   # backwards in the middle (a return stroke at the end is cut instead)
    (("time,displacement,force\n" + "".join(f"{i},{i * .1},{i}\n" for i in range(30))).encode(), "has no unit"),
    (b"\x00\x01\x02\xff\xfe\x00garbage" * 20, "not"),
    (("time_s,displacement_mm,force_N\n" + "".join(f"{i},{i * .1},1\n" for i in range(5))).encode(), "at least 20"),
    (("time_s,displacement_mm,force [furlong]\n" + "".join(f"{i},{i * .1},1\n" for i in range(30))).encode(),
     "unknown force unit"),
]


@pytest.mark.parametrize("data,fragment", BAD, ids=[b[1] for b in BAD])
def test_rejected_inputs(data, fragment):
    with pytest.raises(PlyfitError) as exc:
        parse_recording(data, source="bad.csv", rate_mm_min=6.0, card=None)
    assert fragment.lower() in str(exc.value).lower()
    assert str(exc.value).startswith("bad.csv")


def test_force_needs_geometry():
    text = table(",", ".", ["time_s", "displacement_mm", "force_N"], [T, D, F], header_lines=())
    with pytest.raises(RecordingError, match="contact area"):
        parse_recording(text.encode(), source="x.csv", rate_mm_min=25)


def test_zero_contact_area():
    text = v1_text().replace("contact_area_mm2: 2500", "contact_area_mm2: 0")
    with pytest.raises(RecordingError, match="contact_area_mm2 must be > 0"):
        parse_recording(text.encode(), source="x.csv")


def test_negative_rate_refused():
    with pytest.raises(RecordingError, match="> 0"):
        parse_recording(v1_text().encode(), source="x.csv", rate_mm_min=-5)

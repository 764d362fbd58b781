"""plyfit design: the information model by hand, the fit's weights, the fit folder, the CLI.

The end-to-end check against refits is in test_design_mc.py (slow).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from plyfit.cli import main  # noqa: E402
from plyfit.design.information import (Curve, InformationModel, candidate_recording,  # noqa: E402
                                       curve_weights_sq, noise_model)
from plyfit.fit.grid import build_grid, point_weights  # noqa: E402
from plyfit.fit.predictor import ParameterSpec  # noqa: E402
from plyfit.fit.uncertainty import t_quantile  # noqa: E402
from plyfit.io.recording import Recording  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


# --- the information model, by hand ------------------------------------------------------------

def _curve(rate, A, L, n=100, existing=True, n_eff=2.0):
    """A one-parameter curve whose sensitivity is orthogonal to its level (nothing absorbed)."""
    return Curve(rate_mm_min=rate, travel_mm=5.0, n_points=n, A=np.array([[float(A)]]), model_rms_kPa=1.0,
                 lrv_kPa2=float(L), n_eff=n_eff, existing=existing, level_sum_kPa=float(n),
                 ones_sens=np.zeros(1), level_sens=np.zeros(1))


SPEC = [ParameterSpec("k", 1.0, 0.01, 100.0)]


def test_sandwich_and_reweighting_by_hand():
    """One parameter: var = M / B^2 with w_c^2 = 1 / (G R_g n_c); a new rate re-weights all groups."""
    info = InformationModel([_curve(10, 4, 2), _curve(20, 9, 1)],
                            [_curve(40, 16, 3, existing=False), _curve(10, 4, 2, existing=False)], SPEC)
    # current: two groups of one curve, w^2 = 1/200: B = 13/200, M = (4*2 + 9*1)/200^2
    assert info.predict().cov_x[0, 0] == pytest.approx(17 / 13 ** 2, rel=1e-12)
    # a third rate: w^2 = 1/300 for all three curves
    assert info.predict([(0, 1)]).cov_x[0, 0] == pytest.approx((8 + 9 + 48) / 29 ** 2, rel=1e-12)
    # a replicate of rate 10: that group's two curves get 1/400 each, rate 20 keeps 1/200
    B = 2 * 4 / 400 + 9 / 200
    M = 2 * 4 * 2 / 400 ** 2 + 9 / 200 ** 2
    assert info.predict([(1, 1)]).cov_x[0, 0] == pytest.approx(M / B ** 2, rel=1e-12)
    # three replicates of the new rate: its group's noise falls by 3, its weight stays 1/3
    B3 = (4 + 9 + 16) / 300
    M3 = (8 + 9 + 48 / 3) / 300 ** 2
    pr = info.predict([(0, 3)])
    assert pr.cov_x[0, 0] == pytest.approx(M3 / B3 ** 2, rel=1e-12)
    # the t quantile counts the candidate's n_eff; the width is 100 sinh(q se) (log scale)
    assert pr.q == pytest.approx(t_quantile(2 + 2 + 3 * 2, 1))
    assert pr.rel_halfwidth_pct[0] == pytest.approx(100 * math.sinh(pr.q * math.sqrt(M3 / B3 ** 2)))
    # unlimited replicates of every candidate: only the current rate-20 curve keeps its noise
    # (rate 10's own curve is swamped by the replicates of candidate 1)
    fl = info.floor()
    assert fl.cov_x[0, 0] == pytest.approx((9 / 300 ** 2) / (29 / 300) ** 2, rel=1e-4)


def test_one_noisy_test_at_a_new_rate_can_widen_the_interval():
    """Equal weight per rate group: a single noisy curve at a new rate takes a third of the weight."""
    info = InformationModel([_curve(10, 4, 0.1), _curve(20, 4, 0.1)], [_curve(40, 4, 10.0, existing=False)], SPEC)
    assert info.predict([(0, 1)]).se_x[0] > info.predict().se_x[0]


def test_weights_are_the_fits_point_weights():
    rates = [5, 5.05, 5, 25, 25, 40, 125, 124.0, 25.0]
    npts = [160, 150, 160, 160, 120, 160, 90, 160, 160]
    varying = [False] * 8 + [True]   # a varying-rate test is a group of its own in the fit
    recs = [SimpleNamespace(rate_mm_min=float(r), varying_rate=v) for r, v in zip(rates, varying)]
    grids = [SimpleNamespace(n_points=n) for n in npts]
    w, _ = point_weights(recs, grids, list(range(len(rates))))
    fit_w2 = np.array([w[i] ** 2 for i in range(len(rates))])
    mine = curve_weights_sq(rates, npts, varying=varying)
    np.testing.assert_allclose(mine / mine.sum(), fit_w2 / fit_w2.sum(), rtol=1e-12)


def test_scatter_weights_are_the_fits_too():
    """--weights scatter: each group divided by its replicate scatter squared, a group without
    replicates gets the median of the others (the fit's fill rule)."""
    from plyfit.fit.grid import rate_groups, replicate_scatter_kPa
    rng = np.random.default_rng(2)
    recs = []
    for rate, n, sd in ((5.0, 3, 0.2), (25.0, 2, 1.0), (60.0, 1, 0.5), (125.0, 3, 2.0)):
        for _ in range(n):
            t = np.linspace(0.0, 300.0 / rate, 400)
            recs.append(Recording(time_s=t, displacement_mm=rate / 60.0 * t,
                                  shear_stress_kPa=20.0 + rng.normal(0.0, sd) + rng.normal(0.0, 0.1, t.size),
                                  rate_mm_min=rate))
    grids = [build_grid(r, 160) for r in recs]
    w, _ = point_weights(recs, grids, list(range(len(recs))), mode="scatter")
    fit_w2 = np.array([w[i] ** 2 for i in range(len(recs))])
    scatter = {}
    for g in rate_groups(recs):
        sc = replicate_scatter_kPa([grids[i] for i in g])
        scatter.update({i: sc for i in g})
    mine = curve_weights_sq([r.rate_mm_min for r in recs], [g.n_points for g in grids], "scatter", scatter)
    np.testing.assert_allclose(mine / mine.sum(), fit_w2 / fit_w2.sum(), rtol=1e-10)


def test_noise_model_pools_relative_scatter_and_correlation():
    # the residuals' level (0.01^2) is below what the replicate scatter implies: the scatter wins
    nm = noise_model([1e-4], [0.04, 0.06], [0.5, 0.7], [(0.07, 3), (0.03, 2)])
    rep = math.sqrt((2 * 0.07 ** 2 + 1 * 0.03 ** 2) / 3)
    assert nm.rel_sd_replicate == pytest.approx(rep)
    assert nm.tau_fraction == pytest.approx(0.6)
    assert nm.level_rel_sd == pytest.approx(math.sqrt(0.6 * rep ** 2))
    lrv, n_eff = nm.curve_lrv_kPa2(160, 30.0)
    assert lrv == pytest.approx(160 * 0.6 * (rep * 30.0) ** 2)
    assert n_eff == pytest.approx(1 / 0.6)
    assert nm.shared_rel_sd == 0.0
    # residuals above the replicate scatter: their level is used, the excess is "shared"
    nm2 = noise_model([0.05 ** 2], [0.08], [0.5], [(0.03, 3)])
    assert nm2.level_rel_sd == pytest.approx(0.05)
    assert nm2.shared_rel_sd == pytest.approx(math.sqrt(0.08 ** 2 - 0.03 ** 2))
    # a curve cannot be worth less than one point
    _, n1 = noise_model([0.01], [0.05], [2.0], []).curve_lrv_kPa2(50, 10.0)
    assert n1 == pytest.approx(1.0)


def test_seen_fraction_limits_by_hand():
    """A curve alone in the fit whose sensitivity is its own level: its scale is absorbed
    entirely; a sensitivity that sums to zero over the curve (a tilt) absorbs none of it."""
    from plyfit.design.information import MIN_SEEN, seen_fraction

    x = np.linspace(0.0, 1.0, 50)
    m = 10.0 + 5.0 * x
    for d, expect in ((m.copy(), MIN_SEEN), (x - x.mean(), 1.0), (np.ones_like(x), MIN_SEEN)):
        w2 = np.array([0.3])
        Bi = np.linalg.inv(w2[0] * np.array([[d @ d]]))
        phi = seen_fraction(w2, Bi, np.array([m.sum()]), np.array([[d.sum()]]), np.array([[d @ m]]))
        assert phi[0] == pytest.approx(expect, abs=1e-12)
    # half the information from another curve: (1 - 1/2)^2 of the level stays in the residuals
    d = m.copy()
    B = 2 * 0.3 * (d @ d)
    phi = seen_fraction(np.array([0.3]), np.array([[1 / B]]), np.array([m.sum()]), np.array([[d.sum()]]),
                        np.array([[d @ m]]))
    assert phi[0] == pytest.approx(0.25)


def test_candidate_recording_is_binned_like_a_real_one(peek_card):
    """160 bins of equal displacement, and the model on them equals the model on a real
    recording's grid at the same rate and travel (same binning as the fit)."""
    from plyfit.fit import BasePredictor
    from test_fit_synth import synthetic_recordings

    cand = candidate_recording(25.0, 4.0)
    g = build_grid(cand, 160)
    assert g.n_points == 160
    np.testing.assert_allclose(np.diff(g.displacement_mm)[:-1], 4.0 / 160, rtol=1e-6)  # last bin holds d = 4
    real = synthetic_recordings(peek_card, peek_card.parameters, plan=((25.0, 1),), travel_mm=4.0)[0]
    pred = BasePredictor(peek_card, [real, cand])
    m_real, m_cand = pred(pred.values)
    x = pred.grids[0].displacement_mm
    np.testing.assert_allclose(np.interp(x, pred.grids[1].displacement_mm, m_cand)[2:-2], m_real[2:-2],
                               rtol=0.01)


# --- a real (small) fit folder ----------------------------------------------------------------

def _write(path: Path, rec: Recording, card):
    from plyfit.io.recording import format_v1
    f = rec.shear_stress_kPa / card.stress_per_force_kPa_N
    path.write_text(format_v1(rec.time_s, rec.displacement_mm, f, metadata={
        "sliding_rate_mm_min": f"{rec.rate_mm_min:g}", "synthetic": "true"}), encoding="utf-8")


def _quick_fit(tmp: Path, recs, card) -> Path:
    """Write ``recs`` as v1 files in ``tmp`` and fit them with the C/PEEK card (no multi-start,
    profiles or leave-one-rate-out); the fit folder."""
    names = []
    for k, r in enumerate(recs):
        p = tmp / f"V{r.rate_mm_min:g}_{k}.csv"
        _write(p, r, card)
        names.append(str(p))
    out = tmp / "fit"
    rc = main(["fit", str(ROOT / "configs" / "c_peek.yaml"), *names, "--out", str(out), "--starts", "0",
               "--no-profiles", "--no-loro", "-q"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def fit_dir(tmp_path_factory, ):
    """SYNTHETIC: 25 (x2), 60, 125 (x2) mm/min, 4 mm, white + AR(1) noise, fitted by `plyfit fit`."""
    import plyfit
    from test_fit_synth import synthetic_recordings

    card = plyfit.load_card(ROOT / "configs" / "c_peek.yaml")
    tmp = tmp_path_factory.mktemp("design")
    recs = synthetic_recordings(card, card.parameters, plan=((25.0, 2), (60.0, 1), (125.0, 2)),
                                travel_mm=4.0, white_kPa=0.3, ar_kPa=0.8, seed=5)
    return _quick_fit(tmp, recs, card)


GRID = ["--rates", "10,50,250", "--travel", "4,12", "--replicates", "1,3"]


@pytest.fixture(scope="module")
def design_doc(fit_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("dout") / "design"
    rc = main(["design", str(fit_dir), "--out", str(out), *GRID, "--target-rel", "40", "-q"])
    assert rc == 0
    return json.loads((out / "design.json").read_text()), out


def test_current_prediction_reproduces_the_fits_standard_errors(fit_dir, design_doc):
    """The information of the current curves (sensitivities recomputed at the fitted values,
    the fit's tau_c and s_c) gives back fit.json's standard errors."""
    doc, _ = design_doc
    fj = json.loads((fit_dir / "fit.json").read_text())
    for n, p in doc["parameters"].items():
        se_fit = fj["parameters"][n]["stderr"] / fj["parameters"][n]["value"]
        assert p["predicted_se_log"] == pytest.approx(se_fit, rel=0.03), n
    assert doc["t_quantile"] == pytest.approx(fj["settings"]["t_quantile"], rel=1e-9)
    # the fit's wald_log intervals, measured as design does, equal "current"
    for n in doc["current"]:
        assert doc["current_reported"][n] == pytest.approx(doc["current"][n], rel=0.05)


def test_design_json_contract(design_doc):
    doc, out = design_doc
    assert {"current", "candidates", "recommended", "plan", "method"} <= set(doc)
    assert set(doc["current"]) == {"G_Pa", "k_min_per_s", "a", "m"}
    import plyfit
    assert doc["temperature_C"] == plyfit.load_card(ROOT / "configs" / "c_peek.yaml").temperature_C
    assert len(doc["candidates"]) == 3 * 2 * 2
    keys = {"rate_mm_min", "travel_mm", "replicates", "predicted_rel_halfwidth_pct", "score"}
    assert all(set(c) == keys for c in doc["candidates"])
    scores = [c["score"] for c in doc["candidates"]]
    assert scores == sorted(scores, reverse=True)
    assert doc["recommended"] == doc["candidates"][0]
    assert (out / "design.png").stat().st_size > 10_000
    # three specimens of a test: the same weight for their rate group, a third of its noise, so
    # the noise-level covariance (nothing absorbed by the fit) is smaller; what the fit will
    # *report* need not be (it sees less of a single specimen's deviation, see seen_fraction)
    from plyfit.design.fitfolder import load_fit_folder
    from plyfit.design.run import design
    d = design(load_fit_folder(Path(doc["fit"])), rates=(10, 250), travels=(4,), replicates=(1, 3))
    by = {(c.rate_mm_min, c.replicates): c.prediction for c in d.candidates}
    for r in (10, 250):
        one, three = by[(r, 1)].cov_true_x, by[(r, 3)].cov_true_x
        assert np.all(np.linalg.eigvalsh(one - three) > -1e-12 * np.abs(one).max())


def test_plan_is_minimal_and_reaches_the_target(fit_dir):
    """The plan reaches the target, and no smaller set of the candidates does (brute force here)."""
    import itertools
    from plyfit.design.fitfolder import load_fit_folder
    from plyfit.design.run import design

    folder = load_fit_folder(fit_dir)
    rates = (25, 60, 125, 250)  # the current rates too: replicates can outweigh their noise
    target = 0.85 * float(np.max(design(folder, rates=(60,), travels=(4,), replicates=(1,)).current.rel_halfwidth_pct))
    d = design(folder, rates=rates, travels=(4, 12), replicates=(1,), target_rel_pct=target)
    plan = d.plan
    assert plan["reached"], plan
    assert plan["n_tests"] >= 1
    assert all(v <= target for v in plan["predicted_rel_halfwidth_pct"].values())
    pairs = [(r, t) for r in rates for t in (4, 12)]
    for k in range(plan["n_tests"]):
        for combo in itertools.combinations_with_replacement(range(len(pairs)), k):
            counts = {}
            for c in combo:
                counts[c] = counts.get(c, 0) + 1
            hw = d.info.predict(sorted(counts.items())).rel_halfwidth_pct
            assert not np.all(hw <= target), (k, combo)
    # the plan's tests predict what it says
    idx = {p: k for k, p in enumerate(pairs)}
    added = [(idx[(t["rate_mm_min"], t["travel_mm"])], t["replicates"]) for t in plan["tests"]]
    np.testing.assert_allclose(d.info.predict(added).rel_halfwidth_pct,
                               list(plan["predicted_rel_halfwidth_pct"].values()), rtol=1e-9)
    # an impossible target is stated as such, with the parameter that blocks it
    d2 = design(folder, rates=(10, 50, 250), travels=(4,), replicates=(1,), target_rel_pct=0.01)
    assert not d2.plan["reached"] and "cannot reach" in d2.plan["statement"]


def test_json_stdout_table_and_determinism(fit_dir, capsys):
    rc = main(["design", str(fit_dir), "--json", "--rates", "50", "--travel", "4", "--replicates", "1"])
    assert rc == 0
    a = json.loads(capsys.readouterr().out)
    main(["design", str(fit_dir), "--json", "--rates", "50", "--travel", "4", "--replicates", "1"])
    b = json.loads(capsys.readouterr().out)
    for d in (a, b):
        d.pop("date"), d.pop("seconds")
    assert a == b
    rc = main(["design", str(fit_dir), "--json", "--rates", "50", "--travel", "4", "--replicates", "1",
               "--target-rel", "1000"])
    assert json.loads(capsys.readouterr().out)["plan"]["reached"]


def _err(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    return [e for e in err if "warning" not in e]


def test_recordings_are_found_from_any_folder(fit_dir, tmp_path, monkeypatch):
    """fit.json records each recording's absolute path beside its name as given; a fit folder
    whose names are relative to a folder the design does not run in (a campaign's condition
    folder, a fit run elsewhere) still finds them there, and still checks their SHA-256."""
    import shutil
    from plyfit.design.fitfolder import load_fit_folder
    fj = json.loads((fit_dir / "fit.json").read_text())
    for row in fj["recordings"]:
        assert Path(row["path"]).is_absolute() and Path(row["path"]).samefile(row["file"])
    moved = tmp_path / "elsewhere" / "deeper" / "fit_copy"   # the folder alone: its card takes its h(x)
    shutil.copytree(fit_dir, moved)
    for row in fj["recordings"]:
        row["file"] = "data/" + Path(row["file"]).name      # relative to a folder we are not in
    (moved / "fit.json").write_text(json.dumps(fj))
    monkeypatch.chdir(tmp_path)
    ff = load_fit_folder(moved)
    assert [Path(p) for p in ff.recording_paths] == [Path(r["path"]) for r in fj["recordings"]]
    fj["recordings"][0]["sha256"] = "0" * 64                  # the file at the path is not the one fitted
    (moved / "fit.json").write_text(json.dumps(fj))
    with pytest.raises(Exception, match="differs"):
        load_fit_folder(moved)
    for row in fj["recordings"]:
        row["path"] = None                                     # a fit.json written before the key
    (moved / "fit.json").write_text(json.dumps(fj))
    with pytest.raises(Exception, match="not found"):
        load_fit_folder(moved)


def test_bad_fit_folders_are_refused_in_one_line(fit_dir, tmp_path, capsys):
    import shutil
    assert main(["design", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert len(_err(capsys)) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["design", str(empty), "--out", str(tmp_path / "o")]) == 2
    assert "fit.json" in _err(capsys)[0]
    # a recording that changed since the fit, and one that is gone
    fj = json.loads((fit_dir / "fit.json").read_text())
    src = Path(fj["recordings"][0]["file"])
    keep = src.read_bytes()
    try:
        src.write_bytes(keep + b"0.0,0.0,0.0\n")
        assert main(["design", str(fit_dir), "--out", str(tmp_path / "o")]) == 2
        err = _err(capsys)
        assert len(err) == 1 and "differs" in err[0]
        src.unlink()
        assert main(["design", str(fit_dir), "--out", str(tmp_path / "o")]) == 2
        err = _err(capsys)
        assert len(err) == 1 and "not found" in err[0]
    finally:
        src.write_bytes(keep)
    assert not (tmp_path / "o").exists()
    # a fit with an effect parameter (a diagnose folder): refused, the design is for G, k_min, a, m
    fj_path = fit_dir / "fit.json"
    keep_fj = fj_path.read_text()
    try:
        fj["parameters"]["area_loss_per_mm"] = dict(fj["parameters"]["a"], value=0.01, lower=1e-4, upper=1.0)
        fj_path.write_text(json.dumps(fj))
        assert main(["design", str(fit_dir), "--out", str(tmp_path / "o")]) == 2
        err = _err(capsys)
        assert len(err) == 1 and "effects" in err[0]
    finally:
        fj_path.write_text(keep_fj)
    # bad options
    for args in (["--rates", "0,5"], ["--travel", "x"], ["--replicates", "1.5"], ["--target-rel", "-1"]):
        assert main(["design", str(fit_dir), "--out", str(tmp_path / "o"), *args]) == 2, args
        assert len(_err(capsys)) == 1
    assert not (tmp_path / "o").exists()
    # an existing output folder needs --force
    (tmp_path / "o").mkdir()
    assert main(["design", str(fit_dir), "--out", str(tmp_path / "o"), "--rates", "50"]) == 2
    shutil.rmtree(tmp_path / "o")


def test_report_renders_a_design_folder(design_doc, tmp_path):
    doc, out = design_doc
    assert main(["report", str(out), "--out", str(tmp_path / "r.html"), "-q"]) == 0
    html = (tmp_path / "r.html").read_text()
    assert "Design of the next tests" in html and "data:image/png;base64" in html
    rec = doc["recommended"]
    assert f"{rec['rate_mm_min']:g} mm/min, {rec['travel_mm']:g} mm" in html
    assert doc["plan"]["statement"].split(" (")[0][:40] in html.replace("&#x27;", "'")


@pytest.fixture(scope="module")
def lone_fit_dir(tmp_path_factory):
    """SYNTHETIC: 25 and 125 mm/min x 2 and ONE specimen at 500 mm/min (4 mm), each specimen's
    stress scaled by its own level (3 % s.d.), white + AR(1) noise, fitted by `plyfit fit`."""
    import plyfit
    from test_fit_synth import synthetic_recordings

    card = plyfit.load_card(ROOT / "configs" / "c_peek.yaml")
    tmp = tmp_path_factory.mktemp("design_lone")
    recs = synthetic_recordings(card, card.parameters, plan=((25.0, 2), (125.0, 2), (500.0, 1)),
                                travel_mm=4.0, white_kPa=0.3, ar_kPa=0.5, seed=9)
    rng = np.random.default_rng(17)
    for r in recs:
        r.shear_stress_kPa = r.shear_stress_kPa * (1.0 + 0.03 * rng.standard_normal())
    return _quick_fit(tmp, recs, card)


def test_prediction_carries_the_fits_level_term_for_a_lone_specimen(lone_fit_dir):
    """A single specimen at 500 mm/min: the fit adds the share of its scale deviation that the
    parameters follow (plyfit.fit.uncertainty.level_terms). The design's prediction for the
    current data still reproduces fit.json's standard errors, and that term is a real part of
    them (leaving it out would change G or m by more than 5 %)."""
    from plyfit.design.fitfolder import load_fit_folder
    from plyfit.design.run import build_information

    fit = load_fit_folder(lone_fit_dir)
    info, _, _ = build_information(fit, [10.0], [4.0])
    fj = json.loads((lone_fit_dir / "fit.json").read_text())
    pr = info.predict()
    for j, s in enumerate(info.specs):
        se_fit = fj["parameters"][s.name]["stderr"] / fj["parameters"][s.name]["value"]
        assert pr.se_x[j] == pytest.approx(se_fit, rel=0.03), s.name
    lone = [k for k, c in enumerate(info.existing) if c.rate_mm_min == 500.0][0]
    assert pr.level_share[lone] < 0.3 < min(pr.level_share[k] for k in range(len(info.existing)) if k != lone)
    assert 0.005 < math.sqrt(info.level_variance) < 0.08    # the 3 % level scatter, roughly
    sigma2, info.level_variance = info.level_variance, 0.0
    without = info.predict()
    info.level_variance = sigma2
    names = [s.name for s in info.specs]
    ratio = pr.se_x / without.se_x
    assert ratio[names.index("G_Pa")] > 1.05 or ratio[names.index("m")] > 1.05, ratio

"""Interlayer bootstrap (--interlayer-bootstrap N): realisations, the total interval, outputs.

Recordings are SYNTHETIC (tests/test_fit_synth.py). Coverage over many series where every
specimen has its own h(x) is measured by benchmarks/bench_bootstrap.py (slow subset below).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from plyfit.fit.bootstrap import (BOOT_SEED, _combine, block_bootstrap, block_length, generator_settings,
                                  realisations)
from plyfit.fit.predictor import ParameterSpec
from plyfit.physics.interlayer import Interlayer, generate_interlayer

from conftest import CONFIGS, ROOT


def test_generator_settings_are_read_from_the_header_and_realisations_reproduce():
    s = generator_settings(CONFIGS / "c_peek_interlayer.csv")
    assert s == {"fibre_radius_um": 3.5, "fibre_volume_fraction": 0.59, "width_um": 500.0, "points": 1000,
                 "min_gap_um": 0.05, "arrangement": "hexagonal"}
    assert generator_settings(ROOT / "README.md") is None


def test_generated_realisations_use_the_recorded_settings(peek_card):
    inters, how = realisations(peek_card, 3, seed=2)
    assert how["method"] == "generator" and how["seeds"] == [BOOT_SEED + 2000 + k for k in range(3)]
    again = generate_interlayer(**how["settings"], seed=BOOT_SEED + 2001)
    assert np.array_equal(inters[1].h_m, again.h_m)
    assert not np.array_equal(inters[0].h_m, inters[1].h_m)


def test_block_bootstrap_of_a_measured_h_keeps_blocks_of_the_file(peek_card, tmp_path):
    h = peek_card.interlayer_full
    L = block_length(h.h_m)
    assert 2 <= L <= 100                           # fibre-scale structure: a few points to a few dozen
    b = block_bootstrap(h, np.random.default_rng(1), L)
    assert b.n_segments == h.n_segments and set(np.round(b.h_m, 15)) <= set(np.round(h.h_m, 15))
    # consecutive points of the resample are consecutive in the file (circularly) within blocks
    pos = {v: i for i, v in enumerate(np.round(h.h_m, 15))}
    steps = np.diff([pos[v] for v in np.round(b.h_m, 15)]) % h.n_segments
    assert np.mean(steps == 1) > 1 - 1.5 / L
    # a card whose interlayer file does not say it was generated: block bootstrap
    (tmp_path / "measured.csv").write_text("h_um,weight\n" + "".join(f"{v:.6g},1\n" for v in h.h_um))
    card = SimpleNamespace(path=tmp_path / "card.yaml", raw={"interlayer": {"file": "measured.csv"}},
                           interlayer_full=Interlayer(h.h_m, h.weight))
    inters, how = realisations(card, 2, seed=0)
    assert how["method"] == "block" and how["block_points"] == L


def test_total_interval_is_the_law_of_total_variance_side_by_side():
    """Hand calculation on made-up numbers: x = log G, statistical interval [e^5.9, e^6.4]."""
    spec = ParameterSpec("G_Pa", 500.0, 25.0, 10000.0)
    problem = SimpleNamespace(free=["G_Pa"], free_specs=[spec], lower=np.array([math.log(25.0)]),
                              upper=np.array([math.log(1e4)]))
    x_hat = 6.2
    result = SimpleNamespace(names=["G_Pa", "m"], x=np.array([x_hat]),
                             ci95={"G_Pa": (math.exp(5.9), math.exp(6.4)), "m": None})
    X = np.array([[6.0], [6.3], [6.5], [6.1]])
    total, spread = _combine(result, problem, X)
    s_h = math.sqrt(np.mean((X[:, 0] - x_hat) ** 2))
    q = stats.t.ppf(0.975, 3)
    assert spread["G_Pa"] == pytest.approx(s_h)
    lo, hi = total["G_Pa"]
    assert math.log(lo) == pytest.approx(x_hat - math.sqrt(0.3 ** 2 + (q * s_h) ** 2))
    assert math.log(hi) == pytest.approx(x_hat + math.sqrt(0.2 ** 2 + (q * s_h) ** 2))
    assert total["m"] is None


def test_cli_reports_ci95_total_beside_ci95(peek_card, tmp_path):
    from test_fit_cli import CARD, run, write_recordings
    data = write_recordings(peek_card, tmp_path / "recs", plan=((5.0, 1), (25.0, 1), (125.0, 1)), travel_mm=1.5)
    out = tmp_path / "fit"
    rc, stdout, err = run(["fit", CARD, *data, "--out", out, "--starts", "0", "--no-profiles", "--no-loro",
                           "--interlayer-bootstrap", "3"])
    assert rc == 0, err
    doc = json.loads((out / "fit.json").read_text())
    boot = doc["interlayer_bootstrap"]
    assert boot["n"] == 3 and boot["realisations"]["method"] == "generator" and len(boot["refits"]) == 3
    assert "--interlayer-bootstrap 3" in doc["command"]
    with open(out / "parameters.csv", newline="") as fh:
        rows = {r["name"]: r for r in csv.DictReader(fh)}
    for name, p in doc["parameters"].items():
        lo, hi = p["ci95"]
        tlo, thi = p["ci95_total"]
        assert tlo <= lo < p["value"] < hi <= thi               # the total holds the statistical one
        assert float(rows[name]["ci95_total_low"]) == pytest.approx(tlo, rel=1e-7)
    assert "95 % with h(x) (ci95_total)" in stdout and "interlayer bootstrap (3 h(x)): 3/3 done" in err
    rc, _, err = run(["fit", CARD, *data, "--out", tmp_path / "f1", "--interlayer-bootstrap", "1"])
    assert rc == 2 and "--interlayer-bootstrap needs N >= 2" in err


@pytest.mark.slow
def test_total_interval_covers_the_truth_on_a_fixed_subset_of_the_coverage_study(peek_card):
    """Seeds 7000-7002 of benchmarks/bench_bootstrap.py (every specimen its own h(x),
    independent generator): ci95_total holds the card's parameters for every parameter."""
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_bootstrap import NAMES, series
    from plyfit.fit import BasePredictor, fit
    from plyfit.fit.bootstrap import interlayer_bootstrap
    truth = peek_card.parameters.as_dict()
    for seed in (7000, 7001, 7002):
        pred = BasePredictor(peek_card, series(peek_card, seed))
        res = fit(pred, n_starts=0, profiles=False, leave_one_rate_out=False)
        interlayer_bootstrap(res, pred, 10, seed=0)
        for n in NAMES:
            lo, hi = res.ci95_total[n]
            assert lo <= truth[n] <= hi, (seed, n, res.ci95_total[n])


def _strip_seconds(boot: dict) -> dict:
    return {k: v for k, v in boot.items() if k != "seconds"}


def test_refits_in_chunks_of_realisations_are_the_refits_of_all_at_once(peek_card):
    """plyfit campaign runs a fit's bootstrap as jobs of a few realisations each: every
    realisation's refit must be the same number for number whichever others run with it, and
    the combined bootstrap the same as one call over all (as plyfit fit makes it)."""
    import copy
    from test_fit_synth import synthetic_recordings
    from plyfit.fit import BasePredictor, fit
    from plyfit.fit.bootstrap import apply_bootstrap, bootstrap_refits, interlayer_bootstrap
    recs = synthetic_recordings(peek_card, peek_card.parameters, plan=((5.0, 1), (25.0, 1), (125.0, 1)),
                                travel_mm=1.5, white_kPa=0.2, ar_kPa=0.3, rho=0.95, seed=4)
    pred = BasePredictor(peek_card, recs, segments=8, grid_points=40)
    res = fit(pred, n_starts=0, profiles=False, leave_one_rate_out=False)
    n = 5
    whole = copy.deepcopy(res)
    boot_whole = interlayer_bootstrap(whole, pred, n, seed=1)
    parts = [bootstrap_refits(res.problem, res.x, n, seed=1, indices=ix) for ix in ([3, 4], [0], [1, 2])]
    one = bootstrap_refits(res.problem, res.x, n, seed=1)
    by = {k: s for p in parts for k, s in zip(p["indices"], p["solutions"])}
    for k, s in enumerate(one["solutions"]):
        assert np.array_equal(by[k].x, s.x) and by[k].cost == s.cost and by[k].message == s.message, k
    xs = np.array([s.x for s in one["solutions"]])
    assert np.all(np.ptp(xs, axis=0) > 0)          # other h(x), other estimates: the check is not vacuous
    chunked = copy.deepcopy(res)
    boot_chunked = apply_bootstrap(chunked, chunked.problem, n, parts[::-1])
    assert json.dumps(_strip_seconds(boot_chunked), default=str) == json.dumps(_strip_seconds(boot_whole), default=str)
    assert chunked.ci95_total == whole.ci95_total and chunked.warnings == whole.warnings
    assert chunked.parts["interlayer_bootstrap"]["evaluations"] == whole.parts["interlayer_bootstrap"]["evaluations"]
    assert res.bootstrap is None and res.ci95_total is None       # the refits do not change their inputs
    with pytest.raises(Exception, match="not 0..4"):
        apply_bootstrap(copy.deepcopy(res), res.problem, n, parts[:2])

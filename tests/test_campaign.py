"""plyfit campaign end to end on a tiny synthetic campaign (3 temperatures x 3 rates).

The recordings are simulated with plyfit's own model (the card's h(x), compressed; the noise
of the sample data: white 0.4 N and AR(1) 0.6 N) from stated laws: a round trip simulate -> campaign -> laws,
i.e. self-consistency. The coverage study against an independent generator is
benchmarks/bench_campaign.py.
"""
from __future__ import annotations

import contextlib
import functools
import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import plyfit
from plyfit.campaign.file import load_campaign
from plyfit.campaign.joint import JointPredictor
from plyfit.campaign.run import run_campaign
from plyfit.cli import main
from plyfit.fit import BasePredictor
from plyfit.io.loaders import load_recordings
from plyfit.io.temperature_laws import card_at_temperature
from plyfit.physics.laws import TemperatureLaw

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import make_campaign_data as mcd  # noqa: E402

TEMPS = (370.0, 385.0, 400.0)
TAU_C2 = {370.0: 37000.0, 385.0: 35000.0, 400.0: 33000.0}
VOLATILE = ("date", "command", "execution")


def run(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign")
    raw = yaml.safe_load((ROOT / "configs" / "c_peek.yaml").read_text())
    raw["interlayer"] = {"file": str(ROOT / "configs" / "c_peek_interlayer.csv"), "segments": 6,
                         "compression": "adaptive"}
    (folder / "card.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    gen = functools.partial(mcd.make_condition, specimen_h=False, scatter=0.0, resolution=2.0, noise_scale=1.0,
                            preload_N=0.0)
    path = mcd.write_campaign(folder, seed=3, plan=((5.0, 1), (25.0, 1), (125.0, 1)), travel_mm=2.5,
                              card_path=folder / "card.yaml", generator=gen, tau_c2=TAU_C2,
                              laws_block="laws:\n  tau_c2_Pa: arrhenius\n",
                              fit_block="fit: {starts: 0, segments: 6, grid_points: 30}\n")
    return path


@pytest.fixture(scope="module")
def serial(tiny):
    out = tiny.parent / "out1"
    rc, so, se = run(["campaign", tiny, "--out", out])
    assert rc == 0, se
    return out, so, se


def _doc(folder: Path) -> dict:
    d = json.loads((folder / "campaign.json").read_text())
    return {k: v for k, v in d.items() if k not in VOLATILE}


def test_contract_keys_and_progress(serial):
    out, so, se = serial
    d = json.loads((out / "campaign.json").read_text())
    for k in ("conditions", "laws", "joint", "held_out"):
        assert k in d
    for c in d["conditions"]:
        assert {"temperature_C", "normal_pressure_kPa", "n_recordings", "parameters", "rmse_kPa"} <= set(c)
        assert {"value", "ci95"} <= set(c["parameters"]["G_Pa"]) and c["n_recordings"] == 3
    for n in ("G_Pa", "k_min_per_s", "a", "m"):
        law = d["laws"][n]
        assert {"kind", "reference_temperature_C", "value", "ci95", "evidence"} <= set(law)
        if law["kind"] == "arrhenius":
            assert {"activation_energy_J_mol", "activation_energy_ci95"} <= set(law)
    assert {"value", "ci95"} <= set(d["joint"]["parameters"]["E_k_min_J_mol"])
    assert all(k in d["joint"] for k in ("parameters", "rmse_kPa", "conditions"))
    assert [h["temperature_C"] for h in d["held_out"]] == list(TEMPS)
    for h in d["held_out"]:
        assert {"temperature_C", "rmse_kPa_predicted", "rmse_kPa_fitted"} <= set(h)
    for f in ("card.campaign.yaml", "laws.csv", "conditions.csv", "curves.csv", "laws.png", "joint.png",
              "held_out.png", "conditions/T370/fit.json", "conditions/T400/card.fitted.yaml"):
        assert (out / f).is_file(), f
    assert "condition T385" in se and "joint fit" in se and "held-out T400" in se
    assert "arrhenius" in so and "held out T370" in so


def test_laws_recovered_within_their_intervals(serial):
    d = json.loads((serial[0] / "campaign.json").read_text())
    laws = d["laws"]
    truth = mcd.TRUTH
    assert d["reference_temperature_C"] == 385.0
    for n, law in truth.items():
        got = laws[n]
        assert got["kind"] == law.kind, (n, got["evidence"])
        assert got["ci95"][0] <= law.value <= got["ci95"][1], (n, got["value"], got["ci95"])
        if law.kind == "arrhenius":
            lo, hi = got["activation_energy_ci95"]
            assert lo <= law.activation_energy_J_mol <= hi, (n, got["activation_energy_J_mol"], lo, hi)
    # tau_c2 asked for as arrhenius: the law through the given 37/35/33 kPa
    tau = laws["tau_c2_Pa"]
    assert tau["kind"] == "arrhenius" and tau["fitted"] is False
    t_law = TemperatureLaw("arrhenius", tau["value"], 385.0, tau["activation_energy_J_mol"])
    assert np.allclose([t_law.at(t) for t in TEMPS], [TAU_C2[t] for t in TEMPS], rtol=0.01)


def test_held_out_predictions(tiny, serial):
    """Interpolated (385 C from 370 and 400): within 1.5x of its RMSE in the joint fit. At the ends
    (extrapolated from two temperatures, at the noise floor of these data, ~0.05 kPa) the laws
    must predict far better than ignoring temperature: the neighbour's joint parameters with only
    the viscosity shifted."""
    d = json.loads((serial[0] / "campaign.json").read_text())
    rows = {h["temperature_C"]: h for h in d["held_out"]}
    assert all(h["converged"] for h in rows.values())
    assert rows[385.0]["rmse_kPa_predicted"] <= 1.5 * rows[385.0]["rmse_kPa_fitted"], rows[385.0]
    camp = load_campaign(tiny)
    joint = {c["temperature_C"]: c["parameters"] for c in d["joint"]["conditions"]}
    for t, neighbour in ((370.0, 385.0), (400.0, 385.0)):
        cond = next(c for c in camp.conditions if c.temperature_C == t)
        p = BasePredictor(cond.card, load_recordings(cond.files, card=cond.card), segments=6, grid_points=30)
        naive = np.concatenate([g.measured_kPa - y for g, y in zip(p.grids, p(joint[neighbour]))])
        naive_rmse = float(np.sqrt(np.mean(naive ** 2)))
        assert rows[t]["rmse_kPa_predicted"] < 0.25 * naive_rmse, (t, rows[t], naive_rmse)
        assert rows[t]["rmse_kPa_predicted"] >= rows[t]["rmse_kPa_fitted"] * 0.9


def test_campaign_card_evaluates_the_laws(serial):
    out = serial[0]
    d = json.loads((out / "campaign.json").read_text())
    card = plyfit.load_card(out / "card.campaign.yaml")
    assert card.temperature_C == 385.0 and card.warnings == ()
    for t in (372.0, 385.0, 398.0):
        ct = card_at_temperature(card, t)
        for n in ("G_Pa", "k_min_per_s", "a", "m"):
            law = d["laws"][n]
            want = TemperatureLaw(law["kind"], law["value"], 385.0, law.get("activation_energy_J_mol", 0.0)).at(t)
            assert getattr(ct.parameters, n) == pytest.approx(want, rel=1e-12)
        # the joint fit's own parameters at a tested temperature
        if t in TEMPS:
            row = next(c for c in d["joint"]["conditions"] if c["temperature_C"] == t)
            assert ct.parameters.k_min_per_s == pytest.approx(row["parameters"]["k_min_per_s"], rel=1e-12)
    # fit accepts it as its start: the predictor's specs start at the laws' values at the card's temperature
    p = BasePredictor(card_at_temperature(card, 392.0), load_recordings(
        sorted((out.parent / "T400").glob("*.csv"))[:1]), segments=6, grid_points=20)
    assert p.spec("k_min_per_s").value == pytest.approx(card_at_temperature(card, 392.0).parameters.k_min_per_s)
    rc, so, se = run(["simulate", out / "card.campaign.yaml", "-T", "410", "-r", "25", "-d", "1", "-n", "20"])
    assert rc == 0 and "outside the range" in se


def test_joint_predictor_maps_laws_to_each_condition(tiny):
    """With the laws fixed, the joint model of each condition is that condition's own model
    at the law's parameters (a hand evaluation of Eq. 10's parameters at T_c)."""
    camp = load_campaign(tiny)
    laws = dict(mcd.TRUTH)
    conds = [BasePredictor(c.card, load_recordings(c.files, card=c.card), segments=6, grid_points=30)
             for c in camp.conditions]
    jp = JointPredictor(conds, TEMPS, laws, list(laws), 385.0)
    values = {s.name: s.value for s in jp.specs}
    assert set(values) == {"G_Pa", "k_min_per_s", "E_k_min_J_mol", "a", "E_a_J_mol", "m"}
    joint = jp(values)
    for k, (c, t) in enumerate(zip(conds, TEMPS)):
        own = c({n: laws[n].at(t) for n in laws})
        for j in range(len(c.recordings)):
            np.testing.assert_allclose(joint[jp.offsets[k] + j], own[j], rtol=1e-12)


def test_condition_fits_are_plyfit_fits(tiny):
    """The campaign cuts each condition's fit into jobs (optimum, one profile each, finish);
    the pieces give plyfit.fit.fit's result: the same optimum to the bit, the same profile
    intervals within the profiles' stopping rule (|z - q| <= 0.05 q, far below 1 % of the
    interval here)."""
    from plyfit.fit import fit
    camp = load_campaign(tiny)
    out = run_campaign(camp, settings={"interlayer_bootstrap": 0})
    s = out.settings
    for c, res in zip(camp.conditions, out.condition_results):
        pred = BasePredictor(c.card, load_recordings(c.files, card=c.card), segments=s["segments"],
                             grid_points=s["grid_points"])
        ref = fit(pred, free=s["free"], seed=s["seed"], n_starts=s["starts"], robust=s["robust"],
                  weights=s["weights"], profiles=s["profiles"], leave_one_rate_out=s["leave_one_rate_out"])
        assert res.values == ref.values
        assert res.rmse_kPa == ref.rmse_kPa
        for n in s["free"]:
            lo, hi = ref.ci95[n]
            np.testing.assert_allclose(res.ci95[n], (lo, hi), rtol=0, atol=0.01 * (hi - lo))


def test_json_without_out_prints_campaign_json_and_writes_nothing(tiny, serial):
    before = sorted(p.name for p in tiny.parent.iterdir())
    rc, so, se = run(["campaign", tiny, "--json", "-q"])
    assert rc == 0, se
    doc = {k: v for k, v in json.loads(so).items() if k not in VOLATILE}
    assert json.dumps(doc) == json.dumps(_doc(serial[0]))
    assert sorted(p.name for p in tiny.parent.iterdir()) == before


def _steady(obj):
    """A written document without what says when, how and how fast it was made (dates, the
    command line, execution, wall-clock seconds)."""
    if isinstance(obj, dict):
        return {k: _steady(v) for k, v in obj.items() if k not in VOLATILE + ("created", "seconds")}
    if isinstance(obj, list):
        return [_steady(v) for v in obj]
    return obj


def assert_same_folders(a: Path, b: Path) -> int:
    """Every file of two output folders the same: JSON and YAML apart from :func:`_steady`'s
    keys, everything else (CSV, PNG) byte for byte. Returns the number of files compared."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        x, y = (a / f).read_bytes(), (b / f).read_bytes()
        if f.suffix == ".json":
            x, y = (json.dumps(_steady(json.loads(v))) for v in (x, y))
        elif f.suffix == ".yaml":
            x, y = (json.dumps(_steady(yaml.safe_load(v))) for v in (x, y))
        assert x == y, f
    return len(files)


def test_workers_2_gives_identical_results(tiny, serial):
    """Every written file is the same with --workers 2 -- the jobs are finer than one per
    condition: a condition's bootstrap refits run in chunks of BOOTSTRAP_CHUNK realisations,
    the joint fit's profiles one job per unknown."""
    from plyfit.campaign.run import BOOTSTRAP_CHUNK
    out2 = tiny.parent / "out2"
    rc, so, se = run(["campaign", tiny, "--out", out2, "--workers", "2", "-q"])
    assert rc == 0, se
    assert json.dumps(_doc(out2)) == json.dumps(_doc(serial[0]))
    assert assert_same_folders(serial[0], out2) >= 20
    doc = _doc(out2)
    for c in doc["conditions"]:                # the split jobs were there to compare
        boot = json.loads((out2 / c["folder"] / "fit.json").read_text())["interlayer_bootstrap"]
        assert boot["n"] > BOOTSTRAP_CHUNK and boot["n_used"] == boot["n"] == len(boot["refits"])
    methods = [p["ci95_method"] for p in doc["joint"]["parameters"].values()]
    assert len(methods) >= 4 and all(m == "profile+interlayer" for m in methods)


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_results(tiny, serial):
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed (extra plyfit[dask])")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        out3 = tiny.parent / "out3"
        rc, so, se = run(["campaign", tiny, "--out", out3, "--scheduler", cluster.scheduler_address, "-q"])
    assert rc == 0, se
    assert json.dumps(_doc(out3)) == json.dumps(_doc(serial[0]))
    assert_same_folders(serial[0], out3)
    assert json.loads((out3 / "campaign.json").read_text())["execution"]["scheduler"] == cluster.scheduler_address


def test_scheduler_errors_are_one_line(tiny, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr("plyfit.parallel.CONNECT_TIMEOUT_S", 1.0)
    rc, so, se = run(["campaign", tiny, "--out", tiny.parent / "never", "--scheduler", "tcp://127.0.0.1:9"])
    assert rc == 2 and "cannot reach the dask scheduler" in se.strip().splitlines()[-1]
    assert not (tiny.parent / "never").exists()
    monkeypatch.setitem(sys.modules, "distributed", None)       # as if dask were not installed
    rc, so, se = run(["campaign", tiny, "--out", tiny.parent / "never", "--scheduler", "tcp://127.0.0.1:9"])
    assert rc == 2 and "pip install 'plyfit[dask]'" in se


def test_several_pressures_trend_without_a_law(tiny):
    """385 C also at 30 kPa: per-pressure fits, a trend with its significance, no pressure law;
    the laws over temperature use the main pressure (15 kPa) only."""
    folder = tiny.parent
    base = plyfit.load_card(folder / "card.yaml")
    card30 = mcd.condition_card(card_at_temperature(base, 385.0, changes={"test.normal_pressure_kPa": 30.0}),
                                385.0, mcd.TRUTH, TAU_C2[385.0])
    gen = functools.partial(mcd.make_condition, specimen_h=False, scatter=0.0, resolution=2.0, noise_scale=1.0,
                            preload_N=0.0)
    (folder / "P30").mkdir()
    for name, text in gen(card30, 99, plan=((5.0, 1), (25.0, 1), (125.0, 1)), travel_mm=2.5):
        (folder / "P30" / name).write_text(text)
    text = tiny.read_text().replace("conditions:\n", "conditions:\n  - temperature_C: 385\n"
                                    "    normal_pressure_kPa: 30\n    recordings: P30/*.csv\n"
                                    "    overrides: {tau_c2_Pa: 35000}\n")
    text = text.replace("fit: {starts: 0, segments: 6, grid_points: 30}",
                        "fit: {starts: 0, segments: 6, grid_points: 30, free: 'G,k_min', profiles: false}")
    p = folder / "pressure.yaml"
    p.write_text(text)
    camp = load_campaign(p)
    assert [c.label for c in camp.conditions] == ["T385_P30", "T370_P15", "T385_P15", "T400_P15"]
    res = run_campaign(camp)
    assert res.main_pressure_kPa == 15.0 and [camp.conditions[i].label for i in res.series] == \
        ["T370_P15", "T385_P15", "T400_P15"]
    (row,) = res.pressure
    assert row["temperature_C"] == 385.0 and sorted(row["normal_pressure_kPa"]) == [15.0, 30.0]
    for n in ("G_Pa", "k_min_per_s"):
        tr = row["parameters"][n]
        assert {"slope_per_kPa", "p_value", "significant"} <= set(tr)
        assert tr["significant"] == (abs(tr["slope_z"]) > 1.96)
        # made with the same model at both pressures (it has no pressure dependence): the two
        # fits agree closely, and the trend is reported, not turned into a law
        assert tr["values"][0] == pytest.approx(tr["values"][1], rel=0.02), (n, json.dumps(tr))
    assert set(res.laws) == {"G_Pa", "k_min_per_s"} and len(res.held_out) == 3


def test_report_renders_a_campaign_folder(serial):
    out = serial[0]
    d = json.loads((out / "campaign.json").read_text())
    rc, so, se = run(["report", out, "-q"])
    assert rc == 0, se
    html = (out / "report.html").read_text()
    for text in ("Test campaign over temperature", "Laws over temperature", "Joint fit and held-out predictions",
                 "Parameters against temperature", "Held-out predictions", "Criterion:"):
        assert text in html, text
    e = d["laws"]["k_min_per_s"]["activation_energy_J_mol"] / 1e3
    assert f"{e:.4g}" in html
    assert html.count("data:image/png;base64,") >= 3


@pytest.mark.slow
def test_coverage_subset_recovers_the_laws(tmp_path):
    """A fixed subset of benchmarks/bench_campaign.py (scenario 'sample', seed 1): a campaign
    from the INDEPENDENT generator (every specimen its own fibre-gap h(x), 2 % specimen
    scatter). Every condition ran its interlayer bootstrap; k_min (80 kJ/mol, the clearest law)
    is found Arrhenius; each joint interval of an activation energy holds its statistical part
    (the h(x) part only widens it); the interpolated temperature is predicted within 1.5x of its
    own fit's RMSE; the all-Arrhenius interval of every parameter holds its truth."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import independent_data
    try:
        independent_data.generator()
    except Exception as exc:  # noqa: BLE001 - the generator is on another branch
        pytest.skip(f"independent generator not available: {exc}")
    import bench_campaign
    r = bench_campaign.one("sample", 1, tmp_path)
    assert r["interlayer_bootstrap"] >= 2
    assert r["kinds"]["k_min_per_s"] == "arrhenius", r["kinds"]
    for n, (e, ci) in r["E"].items():
        st = r["E_statistical"].get(n)
        if ci is not None and st is not None:
            assert ci[0] <= st[0] + 1e-6 and st[1] - 1e-6 <= ci[1], (n, ci, st)
    mid = [h for h in r["held_out"] if h["temperature_C"] == 385.0][0]
    assert mid["ratio_to_own_fit"] <= 1.5, r["held_out"]
    # every parameter's all-Arrhenius interval holds its true activation energy (0 for G, m)
    assert set(r["alternative"]) == {"G_Pa", "k_min_per_s", "a", "m"}
    assert all(a["inside"] for a in r["alternative"].values()), r["alternative"]


def test_benchmark_scenarios_and_plans():
    """bench_campaign's derived scenarios (the power study) and rate plans (the plan study):
    ``sample+a=0`` is the a_const scenario's laws, ``+k_min=160`` changes only k_min's energy;
    a plan label names the replicate factor of PLAN or the rates of another plan, and bad
    ``--rates`` text is refused with the part it could not read."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_campaign as bc
    assert bc.scenario_laws("sample+a=0") == bc.SCENARIOS["a_const"]
    d = bc.scenario_laws("sample+k_min=160")
    assert d["k_min_per_s"].kind == "arrhenius" and d["k_min_per_s"].activation_energy_J_mol == 160e3
    assert d["k_min_per_s"].value == bc.SCENARIOS["sample"]["k_min_per_s"].value
    assert {n: d[n] for n in ("G_Pa", "a", "m")} == {n: bc.SCENARIOS["sample"][n] for n in ("G_Pa", "a", "m")}
    for bad in ("nope+a=1", "sample+b=1", "sample+a"):
        with pytest.raises(KeyError):
            bc.scenario_laws(bad)
    assert bc.plan_label((370, 385, 400)) == "370-385-400_x1"
    assert bc.plan_label((370, 385, 400), bc.plan_of(3)) == "370-385-400_x3"
    plan = bc.parse_rates("5x1, 25x2,40x2")
    assert plan == ((5.0, 1), (25.0, 2), (40.0, 2))
    assert bc.plan_label((370, 400), plan) == "370-400_r5x1-25x2-40x2"
    assert bc.row_plan({"temperatures_C": [370, 400], "plan": [[5, 1], [25, 2], [40, 2]]}) == "370-400_r5x1-25x2-40x2"
    for bad in ("5x", "5,25x2", "0x1", "5x0"):
        with pytest.raises(ValueError, match="--rates"):
            bc.parse_rates(bad)


def _init_offset(x):
    import plyfit.parallel as pp
    pp._test_offset = x


def _add_offset(y):
    import plyfit.parallel as pp
    if y < 0:
        from plyfit.errors import RecordingError
        raise RecordingError("negative", source="f.csv", line=3)
    return pp._test_offset + y


def test_dask_pool_initializer_order_and_errors():
    distributed = pytest.importorskip("distributed")
    from plyfit.errors import RecordingError
    from plyfit.parallel import open_pool
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with open_pool(1, scheduler=cluster.scheduler_address, initializer=_init_offset, initargs=(10,)) as pool:
            done = []
            assert pool.map(_add_offset, [(k,) for k in range(6)], on_done=lambda i, r: done.append(i)) == \
                [10, 11, 12, 13, 14, 15]
            assert sorted(done) == list(range(6))
            with pytest.raises(RecordingError) as ei:
                pool.map(_add_offset, [(1,), (-1,)])
            assert str(ei.value) == "f.csv:3: negative"
            from test_parallel import _follow_ups
            got, seen = _follow_ups(pool)            # tasks that make tasks, on the cluster
            assert got == {**{("fit", i): i * i for i in range(3)},
                           **{("boot", i, j): (i * i + j) ** 2 for i in range(3) for j in range(2)}}
            assert all(seen.index(("fit", i)) < seen.index(("boot", i, 0)) for i in range(3))


def test_diagnose_scheduler_option_fails_fast(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr("plyfit.parallel.CONNECT_TIMEOUT_S", 1.0)
    rec = tmp_path / "V25_1.csv"
    rec.write_text("# plyfit recording v1\n# sliding_rate_mm_min: 25\ntime_s,displacement_mm,force_N\n"
                   + "".join(f"{0.1 * i:.2f},{25 / 600 * i:.4f},{50 + i * 0.1:.2f}\n" for i in range(40)))
    rc, so, se = run(["diagnose", ROOT / "configs" / "c_peek.yaml", rec, "--out", tmp_path / "d",
                      "--scheduler", "tcp://127.0.0.1:9"])
    assert rc == 2 and "cannot reach the dask scheduler" in se and not (tmp_path / "d").exists()


@pytest.mark.slow
def test_shipped_sample_campaign_recovers_its_stated_laws(tmp_path):
    """The README's example on sample_data/c_peek_campaign (synthetic, made by
    scripts/make_campaign_data.py with the laws in mcd.TRUTH): the chosen kinds are the true
    ones, every true value at T_ref and every true activation energy lies inside its joint 95 %
    interval, and every parameter's all-Arrhenius interval holds its true activation energy
    (0 for a constant)."""
    out = tmp_path / "camp"
    rc, so, se = run(["campaign", ROOT / "sample_data" / "c_peek_campaign" / "campaign.yaml", "--out", out,
                      "--workers", "2", "-q"])
    assert rc == 0, se
    laws = json.loads((out / "campaign.json").read_text())["laws"]
    for n, truth in mcd.TRUTH.items():
        law = laws[n]
        assert law["kind"] == truth.kind, (n, law["kind"], law["evidence"])
        lo, hi = law["ci95"]
        t_ref = law["reference_temperature_C"]
        assert lo <= truth.at(t_ref) <= hi, (n, truth.at(t_ref), law["ci95"])
        e_true = truth.activation_energy_J_mol if truth.kind == "arrhenius" else 0.0
        if truth.kind == "arrhenius":
            elo, ehi = law["activation_energy_ci95"]
            assert elo <= e_true <= ehi, (n, e_true, law["activation_energy_ci95"])
        alo, ahi = law["evidence"]["arrhenius_alternative"]["activation_energy_ci95"]
        assert alo <= e_true <= ahi, (n, e_true, (alo, ahi))

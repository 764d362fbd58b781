"""`plyfit diagnose` end to end on a small synthetic series with a hidden slack (CliRunner, tmp_path):
the outputs of the contract, the effect named, and one-line errors for bad usage."""
import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from plyfit.cli import app, main

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.blind.generator import SeriesSpec, make_series, write_series  # noqa: E402

PLAN = ((5.0, 2), (25.0, 2), (125.0, 2))
CONTRACT_TOP = {"verdict", "baseline", "mismatch", "findings", "not_identifiable", "final"}


@pytest.fixture(scope="module")
def slack_dir(tmp_path_factory, peek_card):
    d = tmp_path_factory.mktemp("slack")
    write_series(d, make_series(SeriesSpec(effects={"slack": {"slack_mm": 0.12}}, seed=11, plan=PLAN,
                                           travel_mm=3.0)))
    return d


@pytest.fixture(scope="module")
def diagnosed(slack_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "diag"
    files = sorted(str(p) for p in slack_dir.glob("*.csv"))
    res = CliRunner().invoke(app, ["diagnose", str(ROOT / "configs" / "c_peek.yaml"), *files,
                                   "--out", str(out), "--effects", "slack,fibre_contact",
                                   "--no-profiles", "--quiet", "--json"])
    assert res.exit_code == 0, res.output
    return out, json.loads(res.stdout)


def test_outputs_follow_the_contract(diagnosed):
    out, doc = diagnosed
    for name in ("diagnosis.json", "diagnosis.png", "fit.json", "parameters.csv", "card.fitted.yaml",
                 "curves.csv", "fit.png", "residuals.png"):
        assert (out / name).is_file(), name
    on_disk = json.loads((out / "diagnosis.json").read_text())
    assert on_disk["verdict"] == doc["verdict"]
    assert CONTRACT_TOP <= set(doc)
    assert doc["verdict"] in ("no_mismatch", "explained", "ambiguous", "unexplained")
    assert isinstance(doc["ambiguous"], list) and "separating_test" in doc
    assert (doc["verdict"] == "ambiguous") == bool(doc["ambiguous"])
    assert set(doc["baseline"]) >= {"rmse_kPa", "parameters"}
    assert set(doc["baseline"]["parameters"]) == {"G_Pa", "k_min_per_s", "a", "m"}
    for c in doc["mismatch"]:
        assert set(c) == {"rate_mm_min", "phase", "mean_residual_kPa", "z", "significant"}
    for f in doc["findings"]:
        assert {"effect", "explanation", "parameters", "rmse_kPa_before", "rmse_kPa_after", "evidence"} <= set(f)
        assert {"delta_aic_eff", "held_out_rmse_before", "held_out_rmse_after"} <= set(f["evidence"])
        for p in f["parameters"].values():
            assert {"value", "ci95"} <= set(p)
    for e in doc["not_identifiable"]:
        assert {"effect", "absorbed_by", "parameter_shift_pct"} <= set(e)
    assert {"rmse_kPa", "parameters"} <= set(doc["final"])


def test_the_hidden_slack_is_named_and_the_fit_improves(diagnosed):
    out, doc = diagnosed
    assert doc["verdict"] == "explained"
    assert [f["effect"] for f in doc["findings"]] == ["slack"]
    f = doc["findings"][0]
    lo, hi = f["parameters"]["slack_mm"]["ci95"]
    assert lo < 0.12 < hi
    assert f["rmse_kPa_after"] < f["rmse_kPa_before"]
    assert f["evidence"]["held_out_rmse_after"] < f["evidence"]["held_out_rmse_before"]
    assert any(c["significant"] and c["phase"] == "start-up" for c in doc["mismatch"])
    assert not any(c["significant"] for c in doc["final"]["mismatch"])
    # checked against the card's h(x) of another shape, which does not take the slack's place
    assert doc["interlayer_shape"]["effects_checked"] == ["slack"] and doc["interlayer_shape"]["rival"] is False
    # the fitted card carries the effect and is readable by plyfit
    import plyfit
    card = plyfit.load_card(out / "card.fitted.yaml")
    assert card.effects["slack"]["slack_mm"] == pytest.approx(f["parameters"]["slack_mm"]["value"], rel=1e-5)


def test_summary_on_stdout_without_json(slack_dir, tmp_path):
    files = sorted(str(p) for p in slack_dir.glob("*.csv"))[:4]
    res = CliRunner().invoke(app, ["diagnose", str(ROOT / "configs" / "c_peek.yaml"), *files,
                                   "--out", str(tmp_path / "d"), "--effects", "slack", "--max-effects", "0",
                                   "--no-profiles"])
    assert res.exit_code == 0, res.output
    assert "verdict:" in res.stdout and "baseline RMSE" in res.stdout
    assert json.loads((tmp_path / "d" / "diagnosis.json").read_text())["verdict"] in res.stdout


@pytest.mark.parametrize("args, needle", [
    (["--workers", "0"], "--workers"),
    (["--max-effects", "-1"], "--max-effects"),
    (["--effects", "gremlins"], "gremlins"),
])
def test_bad_usage_is_one_line_exit_2(slack_dir, tmp_path, capsys, args, needle):
    files = sorted(str(p) for p in slack_dir.glob("*.csv"))[:2]
    code = main(["diagnose", str(ROOT / "configs" / "c_peek.yaml"), *files, "--out", str(tmp_path / "x"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "x").exists()


def test_existing_output_needs_force(diagnosed, slack_dir, capsys):
    out, _ = diagnosed
    files = sorted(str(p) for p in slack_dir.glob("*.csv"))[:2]
    code = main(["diagnose", str(ROOT / "configs" / "c_peek.yaml"), *files, "--out", str(out)])
    assert code == 2 and "--force" in capsys.readouterr().err

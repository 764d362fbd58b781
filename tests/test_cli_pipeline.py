"""Shell pipelines: `plyfit simulate CARD --rate 25 | plyfit fit CARD - --json` (issue 6 contract)."""
import json
import subprocess
import sys

import pytest

from conftest import CONFIGS, ROOT

CARD = str(CONFIGS / "c_peek.yaml")
EXE = [sys.executable, "-m", "plyfit"]


def test_simulate_pipe_fit_json_recovers_the_card():
    sim = subprocess.run(EXE + ["simulate", CARD, "--rate", "25"], capture_output=True, cwd=ROOT, check=True)
    fit = subprocess.run(EXE + ["fit", CARD, "-", "--json", "--no-profiles"], input=sim.stdout,
                         capture_output=True, cwd=ROOT)
    assert fit.returncode == 0, fit.stderr.decode()
    doc = json.loads(fit.stdout)  # stdout is the JSON document and nothing else
    assert doc["recordings"][0]["file"] == "<stdin>"
    assert doc["metrics"]["converged"] is True
    # one noise-free rate pins G and the equilibrium; the fit reproduces the curve
    assert doc["metrics"]["rmse_kPa"] < 0.05
    assert doc["parameters"]["G_Pa"]["value"] == pytest.approx(500.0, rel=0.02)


def test_fit_without_out_or_json_is_a_usage_error():
    r = subprocess.run(EXE + ["fit", CARD, str(ROOT / "sample_data/c_peek/V25_1.csv")], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2 and "--out" in r.stderr and r.stdout == ""


def test_stdin_twice_is_refused():
    r = subprocess.run(EXE + ["fit", CARD, "-", "-", "--json"], input="", capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and "only once" in r.stderr


def test_a_fit_from_stdin_records_no_path_and_design_says_why_it_cannot_use_it(tmp_path):
    sim = subprocess.run(EXE + ["simulate", CARD, "--rate", "25"], capture_output=True, cwd=ROOT, check=True)
    out = tmp_path / "fit"
    fit = subprocess.run(EXE + ["fit", CARD, "-", "--out", str(out), "--no-profiles"], input=sim.stdout,
                         capture_output=True, cwd=ROOT)
    assert fit.returncode == 0, fit.stderr.decode()
    rec = json.loads((out / "fit.json").read_text())["recordings"][0]
    assert rec["file"] == "<stdin>" and rec.get("path") is None
    d = subprocess.run(EXE + ["design", str(out), "--out", str(tmp_path / "d")], capture_output=True,
                       text=True, cwd=ROOT)
    assert d.returncode == 2 and d.stdout == ""
    lines = d.stderr.strip().splitlines()
    assert len(lines) == 1 and "standard input" in lines[0]
    assert not (tmp_path / "d").exists()

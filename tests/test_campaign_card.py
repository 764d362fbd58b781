"""The card's temperature_laws block: evaluation at temperature_C, round trips, simulate --temperature."""
from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import plyfit
from plyfit.cli import main
from plyfit.errors import CardError
from plyfit.io.loaders import parse_recording
from plyfit.io.temperature_laws import card_at_temperature
from plyfit.physics.viscosity import arrhenius_eta0

ROOT = Path(__file__).resolve().parent.parent
CARD = ROOT / "configs" / "c_peek.yaml"
LAWS = {"range_C": [370, 400], "source": "test",
        "G_Pa": {"kind": "constant", "value": 520.0},
        "k_min_per_s": {"kind": "arrhenius", "value": 0.75, "reference_temperature_C": 385,
                        "activation_energy_J_mol": 80000},
        "a": {"kind": "arrhenius", "value": 4.6, "reference_temperature_C": 385, "activation_energy_J_mol": 50000},
        "tau_c2_Pa": {"kind": "arrhenius", "value": 35000, "reference_temperature_C": 385,
                      "activation_energy_J_mol": -14000}}


def run(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def card_file(tmp_path, temperature_C=385, laws=LAWS, name="laws.yaml") -> Path:
    raw = yaml.safe_load(CARD.read_text())
    raw["interlayer"]["file"] = str(CARD.parent / raw["interlayer"]["file"])
    raw["temperature_C"] = temperature_C
    if laws is not None:
        raw["temperature_laws"] = laws
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def arr(value, e, t, t_ref=385.0):
    return value * math.exp(-e / 8.314 * (1 / (t + 273.15) - 1 / (t_ref + 273.15)))


def test_load_card_gives_parameters_at_its_temperature(tmp_path):
    for t in (370, 392.5, 400):
        c = plyfit.load_card(card_file(tmp_path, t))
        assert c.parameters.G_Pa == 520.0
        assert c.parameters.k_min_per_s == pytest.approx(arr(0.75, 80e3, t), rel=1e-13)
        assert c.parameters.a == pytest.approx(arr(4.6, 50e3, t), rel=1e-13)
        assert c.parameters.m == 1.95                          # no law: the card's value
        assert c.material.tau_c2_Pa == pytest.approx(arr(35000, -14e3, t), rel=1e-13)
        assert c.material.viscosity.eta0_Pa_s == pytest.approx(arrhenius_eta0(733.67, 370, t, 55700))
        assert c.warnings == ()
    c = plyfit.load_card(card_file(tmp_path, 420))
    assert len(c.warnings) == 1 and "outside the range" in c.warnings[0] and "370-400" in c.warnings[0]


def test_round_trip_through_yaml_and_another_temperature(tmp_path):
    c = plyfit.load_card(card_file(tmp_path, 385))
    c392 = card_at_temperature(c, 392.0)
    assert c392.parameters.k_min_per_s == pytest.approx(arr(0.75, 80e3, 392), rel=1e-13)
    # written out and read back: the same card
    p = tmp_path / "back.yaml"
    p.write_text(c392.to_yaml(relative_to=tmp_path))
    back = plyfit.load_card(p)
    assert back.temperature_C == 392.0
    assert np.allclose(back.parameters.as_array(), c392.parameters.as_array(), rtol=1e-14, atol=0)
    assert back.material == c392.material
    # and back to 385: the laws' reference values exactly
    c385 = card_at_temperature(back, 385.0)
    assert c385.parameters.k_min_per_s == pytest.approx(0.75, rel=1e-14)
    assert c385.parameters.a == pytest.approx(4.6, rel=1e-14)


def test_fitted_parameters_replace_the_parameter_laws(tmp_path):
    c = plyfit.load_card(card_file(tmp_path, 385))
    fitted = c.with_parameters(c.parameters.replace(G_Pa=600.0))
    block = fitted.raw["temperature_laws"]
    assert "G_Pa" not in block and "k_min_per_s" not in block and "tau_c2_Pa" in block
    p = tmp_path / "fitted.yaml"
    p.write_text(fitted.to_yaml(relative_to=tmp_path))
    assert plyfit.load_card(p).parameters.G_Pa == 600.0        # the fit's value, not the law's


@pytest.mark.parametrize("law, key", [
    ({"kind": "linear", "value": 1.0}, "temperature_laws.G_Pa.kind"),
    ({"kind": "arrhenius", "value": 1.0, "reference_temperature_C": 385}, "temperature_laws.G_Pa"),
    ({"kind": "constant", "value": -1.0}, "temperature_laws.G_Pa.value"),
    ({"kind": "constant", "value": 1.0, "activation_energy_J_mol": 5.0}, "temperature_laws.G_Pa.activation_energy_J_mol"),
    ({"kind": "constant", "valu": 1.0}, "temperature_laws.G_Pa.valu"),
])
def test_bad_laws_are_refused_with_their_line(tmp_path, law, key):
    p = card_file(tmp_path, 385, {"G_Pa": law})
    with pytest.raises(CardError) as ei:
        plyfit.load_card(p)
    assert ei.value.key == key
    lines = p.read_text().splitlines()
    assert ei.value.line is not None
    assert key.rpartition(".")[2] in lines[ei.value.line - 1]


def test_viscosity_range_and_cards_without_arrhenius(tmp_path):
    raw = yaml.safe_load(CARD.read_text())
    raw["interlayer"]["file"] = str(CARD.parent / raw["interlayer"]["file"])
    raw["viscosity"]["temperature_range_C"] = [360, 390]
    raw["temperature_C"] = 395
    p = tmp_path / "r.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(CardError, match="outside the card's viscosity data"):
        plyfit.load_card(p)
    for k in ("temperature_range_C", "reference_temperature_C", "activation_energy_J_mol"):
        del raw["viscosity"][k]
    p.write_text(yaml.safe_dump(raw))
    c = plyfit.load_card(p)
    with pytest.raises(CardError, match="no Arrhenius shift"):
        card_at_temperature(c, 380)
    assert card_at_temperature(c, 395).material == c.material


def test_simulate_at_another_temperature(tmp_path):
    p = card_file(tmp_path, 385)
    rc, so, se = run(["simulate", p, "--rate", "25", "--temperature", "392", "-d", "2", "-n", "50"])
    assert rc == 0, se
    rec = parse_recording(so, source="sim")
    assert rec.metadata["temperature_C"] == "392"
    want = plyfit.simulate(card_at_temperature(plyfit.load_card(p), 392.0), [25], displacement_mm=2.0, points=50)[0]
    assert np.allclose(rec.shear_stress_kPa, want.shear_stress_kPa, atol=2e-6)
    other = plyfit.simulate(plyfit.load_card(p), [25], displacement_mm=2.0, points=50)[0]
    assert np.max(np.abs(other.shear_stress_kPa - want.shear_stress_kPa)) > 0.1   # it did change
    rc, so, se = run(["simulate", p, "--rate", "25", "--temperature", "410", "-d", "1", "-n", "20"])
    assert rc == 0 and "outside the range" in se
    rc, so, se = run(["simulate", CARD, "--rate", "25", "--temperature", "390", "-d", "1", "-n", "20"])
    assert rc == 0 and "has no temperature_laws" in se


def test_fit_diagnose_and_export_take_the_temperature(tmp_path):
    """``--temperature`` evaluates the card there in fit, diagnose and export as in simulate:
    recordings made at 392 C, refused against the card's 385 C (more than 5 K), are fitted
    without a temperature warning at -T 392, the fitted card is at 392 C and the command line that fit.json records
    repeats the option; export.json carries the temperature and the laws' values there."""
    import json
    p = card_file(tmp_path, 385)
    data = tmp_path / "T392"
    data.mkdir()
    for r in (5, 25, 125):
        rc, so, se = run(["simulate", p, "-r", r, "-T", "392", "-d", "1.5", "-n", "120"])
        assert rc == 0, se
        (data / f"V{r}.csv").write_text(so)
    files = sorted(data.glob("*.csv"))
    quick = ["--starts", "0", "--no-profiles", "--no-loro", "--segments", "8", "--grid-points", "40", "--free", "G"]
    rc, _, se = run(["fit", p, *files, "--out", tmp_path / "f385", *quick, "-q"])
    assert rc == 2 and "differs from the card's 385 C by 7 K" in se, se     # refused: more than 5 K
    rc, _, se = run(["fit", p, *files, "-T", "392", "--out", tmp_path / "f392", *quick, "-q"])
    assert rc == 0 and "differs from the card's" not in se, se
    fitted = yaml.safe_load((tmp_path / "f392" / "card.fitted.yaml").read_text())
    assert fitted["temperature_C"] == 392.0
    assert fitted["parameters"]["k_min_per_s"] == pytest.approx(arr(0.75, 80e3, 392.0), rel=1e-12)  # not fitted
    doc = json.loads((tmp_path / "f392" / "fit.json").read_text())
    assert "--temperature 392" in doc["command"]
    rc, so, se = run(["export", p, "-T", "392", "--format", "table", "--no-figure", "--out", tmp_path / "e", "--json"])
    assert rc == 0, se
    ex = json.loads(so)
    assert ex["temperature_C"] == 392.0
    assert ex["parameters"]["a"] == pytest.approx(arr(4.6, 50e3, 392.0), rel=1e-12)
    assert ex["parameters"]["G_Pa"] == 520.0
    # a temperature the card cannot be evaluated at: one line, exit 2, nothing written
    raw = yaml.safe_load(p.read_text())
    raw["viscosity"]["temperature_range_C"] = [360, 400]
    q = tmp_path / "ranged.yaml"
    q.write_text(yaml.safe_dump(raw))
    for cmd in (["fit", q, *files, "-T", "430", "--out", tmp_path / "bad", *quick],
                ["export", q, "-T", "430", "--format", "table", "--out", tmp_path / "bad"],
                ["diagnose", q, *files, "-T", "430", "--out", tmp_path / "bad"]):
        rc, _, se = run(cmd)
        assert rc == 2 and len(se.strip().splitlines()) == 1 and "viscosity" in se, (cmd[0], se)
        assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("command", [
    ["export", "{card}", "--format", "c", "--segments", "2", "--no-figure", "--out", "{out}", "-q"],
    ["export", "{card}", "--format", "c", "--segments", "2", "--no-figure", "--out", "{out}", "--json"],
    ["simulate", "{card}", "-r", "25", "-d", "0.2", "--points", "20"],
    ["interlayer", "compress", "{card}", "-N", "3", "-r", "25", "-d", "0.2", "-q"],
])
def test_every_command_that_loads_a_card_prints_its_warnings(tmp_path, command):
    """A card used outside its temperature laws' range warns in every command, in one format."""
    card = card_file(tmp_path, 420)
    rc, _, err = run([a.format(card=card, out=tmp_path / "out") for a in command])
    assert rc == 0
    lines = [ln for ln in err.splitlines() if "outside the range" in ln]
    assert len(lines) == 1 and lines[0].startswith(f"plyfit: warning: {card}: ")

"""Material cards: the contract keys are read exactly; bad cards name file, line and key."""
from pathlib import Path

import numpy as np
import pytest
import yaml

import plyfit
from plyfit.errors import CardError

from conftest import CONFIGS


def write_card(tmp_path, mutate=None, text=None, interlayer="h_um\n1.0\n2.0\n0.5\n"):
    (tmp_path / "h.csv").write_text(interlayer)
    raw = yaml.safe_load((CONFIGS / "c_peek.yaml").read_text())
    raw["interlayer"]["file"] = "h.csv"
    if mutate:
        mutate(raw)
    p = tmp_path / "card.yaml"
    p.write_text(text if text is not None else yaml.safe_dump(raw, sort_keys=False))
    return p


def test_shipped_cards_carry_table_1_and_materials_viscosity(peek_card, lmpaek_card):
    assert peek_card.parameters.as_dict() == {"G_Pa": 500, "k_min_per_s": 0.75, "a": 4.6, "m": 1.95}
    assert lmpaek_card.parameters.as_dict() == {"G_Pa": 400, "k_min_per_s": 1.8, "a": 0.25, "m": 4.2}
    assert peek_card.material.tau_c2_Pa == 35e3 and lmpaek_card.material.tau_c2_Pa == 55e3
    assert peek_card.material.viscosity.eta0_Pa_s == pytest.approx(578.6, abs=0.05)
    assert lmpaek_card.material.viscosity.eta0_Pa_s == pytest.approx(498.7, abs=0.05)
    assert peek_card.source and lmpaek_card.source
    # Eq. (12): 100 N is 20 kPa
    assert 100 * peek_card.stress_per_force_kPa_N == pytest.approx(20.0)


def test_eta0_without_reference_is_at_test_temperature(tmp_path):
    def m(raw):
        del raw["viscosity"]["reference_temperature_C"]
        del raw["viscosity"]["activation_energy_J_mol"]
    card = plyfit.load_card(write_card(tmp_path, m))
    assert card.material.viscosity.eta0_Pa_s == 733.67


def test_segments_compress_the_interlayer(tmp_path):
    def m(raw):
        raw["interlayer"]["segments"] = 2
    card = plyfit.load_card(write_card(tmp_path, m))
    assert card.interlayer.n_segments == 2 and card.interlayer_full.n_segments == 3
    assert card.interlayer.mean_h_m() == pytest.approx(card.interlayer_full.mean_h_m())


def test_round_trip_with_provenance_from_another_folder(tmp_path, peek_card):
    out = tmp_path / "deep" / "er"
    out.mkdir(parents=True)
    p2 = peek_card.with_parameters(peek_card.parameters.replace(G_Pa=321.0))
    (out / "card.fitted.yaml").write_text(p2.to_yaml(relative_to=out, provenance={"by": "test"}))
    back = plyfit.load_card(out / "card.fitted.yaml")
    assert back.parameters.G_Pa == 321.0
    assert back.interlayer_full.n_segments == peek_card.interlayer_full.n_segments
    assert back.raw["provenance"] == {"by": "test"}


def test_a_written_card_takes_its_interlayer_along(tmp_path, peek_card):
    """write_card copies the h(x) file beside the card, byte for byte, and the card names the
    copy: the folder loads after being moved on its own. A card parsed from text (no file of
    its own) keeps its path, made relative to the folder given."""
    import shutil
    from plyfit.io.card import INTERLAYER_COPY, parse_card, write_card as write
    out = tmp_path / "fit"
    out.mkdir()
    fitted = peek_card.with_parameters(peek_card.parameters.replace(G_Pa=321.0))
    write(fitted, out, "card.fitted.yaml", provenance={"by": "test"})
    assert (out / INTERLAYER_COPY).read_bytes() == peek_card.interlayer_path().read_bytes()
    moved = tmp_path / "a" / "b" / "c"
    shutil.move(str(out), str(moved))
    back = plyfit.load_card(moved / "card.fitted.yaml")
    assert back.raw["interlayer"]["file"] == INTERLAYER_COPY and back.parameters.G_Pa == 321.0
    assert np.array_equal(back.interlayer_full.h_m, peek_card.interlayer_full.h_m)
    text_card = parse_card(peek_card.to_yaml(), source="<text>", base_dir=peek_card.path.parent)
    assert text_card.interlayer_path() is None
    other = tmp_path / "other"
    other.mkdir()
    write(text_card, other, "card.yaml", relative_to=other)
    assert not (other / INTERLAYER_COPY).exists()
    assert yaml.safe_load((other / "card.yaml").read_text())["interlayer"]["file"] == \
        peek_card.raw["interlayer"]["file"]


def _set(path, value):
    def m(raw):
        d = raw
        keys = path.split(".")
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return m


def _del(path):
    def m(raw):
        d = raw
        keys = path.split(".")
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]
    return m


BAD = [
    ("n > 1", _set("viscosity.n", 1.5), "viscosity.n"),
    ("n = 0", _set("viscosity.n", 0), "viscosity.n"),
    ("negative viscosity", _set("viscosity.eta0_Pa_s", -5), "viscosity.eta0_Pa_s"),
    ("wrong type", _set("tau_c2_Pa", "35 kPa"), "tau_c2_Pa"),
    ("unknown key", _set("parameters.Gee", 3), "parameters.Gee"),
    ("unknown top key", _set("colour", "red"), "colour"),
    ("missing key", _del("parameters.m"), "parameters"),
    ("missing interlayer file", _set("interlayer.file", "nope.csv"), "interlayer.file"),
    ("zero area", _set("test.contact_area_mm2", 0), "test.contact_area_mm2"),
    ("bad onset", _set("slip_onset", "sometimes"), "slip_onset"),
    ("half arrhenius", _del("viscosity.activation_energy_J_mol"), "viscosity.activation_energy_J_mol"),
    ("negative G", _set("parameters.G_Pa", -1), "parameters.G_Pa"),
    ("bool as number", _set("tau_y_Pa", True), "tau_y_Pa"),
    ("not cross", _set("viscosity.model", "carreau"), "viscosity.model"),
]


@pytest.mark.parametrize("label,mutate,key", BAD, ids=[b[0] for b in BAD])
def test_bad_cards_name_the_key_and_line(tmp_path, label, mutate, key):
    p = write_card(tmp_path, mutate)
    with pytest.raises(CardError) as exc:
        plyfit.load_card(p)
    msg = str(exc.value)
    assert msg.startswith(str(p))
    assert key in msg
    assert msg.split(":")[1].isdigit()  # a line number (the parent's for a missing key)


def test_tabs_in_yaml(tmp_path):
    p = write_card(tmp_path, text="name: x\nviscosity:\n\tmodel: cross\n")
    with pytest.raises(CardError, match="tab"):
        plyfit.load_card(p)


def test_h_not_positive_in_interlayer(tmp_path):
    p = write_card(tmp_path, interlayer="h_um\n1.0\n0.0\n")
    with pytest.raises(CardError, match="h_um must be a finite number > 0"):
        plyfit.load_card(p)


def test_not_a_mapping(tmp_path):
    p = write_card(tmp_path, text="- just\n- a list\n")
    with pytest.raises(CardError, match="mapping"):
        plyfit.load_card(p)

"""The effect catalogue: names are a contract; every effect is "no effect" at its null values and
does what its physics paragraph says, checked against hand calculations."""
from dataclasses import replace

import numpy as np
import pytest

from plyfit.diagnose.effects import EFFECTS, NAMES, get_effect
from plyfit.diagnose.effects.actuator_ramp import ramp_history
from plyfit.diagnose.effects.base import SampleContext
from plyfit.diagnose.effects.slack import slack_history
from plyfit.diagnose.effects.temperature_offset import eta0_factor
from plyfit.diagnose.predictor import EffectModel
from plyfit.errors import UsageError
from plyfit.fit.predictor import BasePredictor
from plyfit.physics.model import SlidingHistory
from plyfit.io.recording import Recording
from plyfit.physics.viscosity import arrhenius_eta0

CONTRACT = ("slack", "actuator_ramp", "rig_compliance", "load_offset", "contact_area_loss",
            "fibre_contact", "temperature_offset", "kc_ratio", "forced_disentanglement",
            "second_branch", "partial_entanglement", "squeeze_flow")


def test_catalogue_names_are_the_contract():
    assert tuple(NAMES) == CONTRACT
    assert list(EFFECTS) == list(CONTRACT)
    with pytest.raises(UsageError):
        get_effect("friction_gremlins")


@pytest.mark.parametrize("name", CONTRACT)
def test_every_effect_documents_its_physics_and_ranges(name):
    e = EFFECTS[name]
    assert e.name == name
    assert len(e.physics.split()) >= 40          # a paragraph, not a label
    assert e.summary and e.signature
    assert 1 <= len(e.parameters) <= 2
    for p in e.parameters:
        assert p.lower <= p.null <= p.upper
        assert p.lower <= p.plausible <= p.upper and p.plausible != p.null
        assert p.unit and p.description


def _recordings(rates=(5.0, 125.0), travel=2.0):
    recs = []
    for r in rates:
        v = r / 60.0
        t = np.linspace(0.0, travel / v, 200)
        recs.append(Recording(t, v * t, np.full(t.size, 10.0), r, source=f"V{r:g}.csv"))
    return recs


@pytest.fixture(scope="module")
def base(peek_card):
    return BasePredictor(peek_card, _recordings(), segments=12)


@pytest.mark.parametrize("name", CONTRACT)
def test_null_values_reproduce_the_baseline_exactly(base, name):
    ref = base(base.values)
    model = EffectModel(base, [EFFECTS[name]])
    got = model(model.values)            # effect parameters start at their null values
    for a, b in zip(ref, got):
        assert np.array_equal(a, b)
    v = dict(model.values)
    v.update(EFFECTS[name].plausible_values())
    moved = model(v)
    assert max(np.max(np.abs(a - b)) for a, b in zip(ref, moved)) > 0.01   # and it does something


def test_slack_history_is_the_actuator_history_delayed_by_the_slack():
    h = SlidingHistory.constant(60.0, 3.0)            # 1 mm/s for 3 s
    s = slack_history(h, 0.4)
    t = np.linspace(0, h.duration_s, 301)
    assert np.allclose(s.displacement_at(t), np.maximum(t * 1.0 - 0.4, 0.0), atol=1e-12)
    meas = SlidingHistory.from_displacement(np.linspace(0, 3, 31), np.linspace(0, 3, 31) ** 1.1)
    sm = slack_history(meas, 0.4)
    assert np.allclose(sm.displacement_at(t), np.maximum(meas.displacement_at(t) - 0.4, 0.0), atol=1e-9)


def test_ramp_history_lags_by_V_times_tr_and_leaves_measured_histories_alone():
    h = SlidingHistory.constant(125.0, 5.0)
    tr = 0.1
    r = ramp_history(h, tr)
    v = 125.0 / 60.0
    T = h.duration_s
    # d(t) = V (t - tr (1 - exp(-t/tr))): the integral of V (1 - exp(-t/tr))
    t = np.linspace(0, T, 50)
    exact = v * (t - tr * (1 - np.exp(-t / tr)))
    assert np.max(np.abs(r.displacement_at(t) - exact)) < 2e-3 * v * tr
    assert r.displacement_at(T) == pytest.approx(5.0 - v * tr, rel=1e-3)
    meas = SlidingHistory.from_displacement(np.linspace(0, 3, 31), np.linspace(0, 3, 31))
    assert ramp_history(meas, tr) is meas


def test_temperature_factor_is_the_cards_arrhenius_law(peek_card):
    v = peek_card.raw["viscosity"]
    for dT in (-10.0, 3.0):
        expect = (arrhenius_eta0(v["eta0_Pa_s"], v["reference_temperature_C"], peek_card.temperature_C + dT,
                                 v["activation_energy_J_mol"]) /
                  arrhenius_eta0(v["eta0_Pa_s"], v["reference_temperature_C"], peek_card.temperature_C,
                                 v["activation_energy_J_mol"]))
        assert eta0_factor(peek_card, dT) == pytest.approx(expect, rel=1e-12)
    assert eta0_factor(peek_card, 5.0) < 1.0          # hotter is thinner


def test_temperature_offset_is_not_applicable_without_activation_energy(peek_card):
    raw = dict(peek_card.raw)
    raw["viscosity"] = {k: v for k, v in raw["viscosity"].items() if k != "activation_energy_J_mol"}
    card = replace(peek_card, raw=raw)
    assert EFFECTS["temperature_offset"].not_applicable(card, []) is not None
    assert EFFECTS["temperature_offset"].not_applicable(peek_card, []) is None


def test_output_transforms_by_hand():
    t = np.linspace(0, 60, 7)
    d = t / 12.0
    tau = np.full(t.size, 20.0)
    ctx = SampleContext(t, d, 5.0, None, 1.8)
    off = EFFECTS["load_offset"].transform(tau, ctx, {"offset_kPa": 0.5, "drift_kPa_per_min": 1.0})
    assert np.allclose(off, 20.0 + 0.5 + t / 60.0)
    area = EFFECTS["contact_area_loss"].transform(tau, ctx, {"area_loss_per_mm": 0.02})
    assert np.allclose(area, 20.0 * (1 - 0.02 * d))
    fib = EFFECTS["fibre_contact"].transform(tau, ctx, {"tau_y_slope_kPa_per_mm": -0.3})
    assert np.allclose(fib, 20.0 - 0.3 * d)


@pytest.mark.parametrize("name, option, value, expected", [
    ("kc_ratio", "kc_ratio", 2.5, 2.5),
    ("partial_entanglement", "za0", 0.7, 0.7),
    ("forced_disentanglement", "forced_rate_per_s", 3.0, 3.0),
    ("second_branch", "branch2_fraction", 0.05, 0.05),
    ("squeeze_flow", "thinning_rate_per_s", 0.6, 0.01),      # 0.6 per minute = 0.01 per second
    ("rig_compliance", "rig_compliance_mm_per_kPa", 0.003, 0.003),
])
def test_interface_effects_set_the_model_hooks(base, name, option, value, expected):
    e = EFFECTS[name]
    job = base.model_inputs(base.values)
    out = e.inputs(job, {e.parameters[0].name: value}, base.card)
    assert getattr(out.options, option) == pytest.approx(expected)


def test_slack_transmits_no_stress_at_all_before_the_plies_engage(base):
    """Slack of s mm: zero stress (tau_y included) before d = s; after, the model shifted by s."""
    model = EffectModel(base, [EFFECTS["slack"]])
    v = dict(model.values, slack_mm=0.3)
    got = model(v)
    ref = base(base.values)
    tau_y = base.card.material.tau_y_Pa * 1e-3
    for g, y, y0 in zip(base.grids, got, ref):
        before = g.displacement_mm < 0.3 - 0.05          # bins wholly before engagement
        assert before.any() and np.all(y[before] == 0.0)
        assert np.all(y0[before] >= tau_y)               # the baseline carries tau_y from d = 0
        after = g.displacement_mm > 0.3 + 0.05
        assert np.all(y[after] >= tau_y)


def test_rig_compliance_loads_the_spring_before_the_plies_slide(base):
    """A series spring carries the whole force: the stress rises as d/C until it holds tau_y."""
    model = EffectModel(base, [EFFECTS["rig_compliance"]])
    c = 0.05                                              # mm/kPa: tau_y = 1.8 kPa needs 0.09 mm
    got = model(dict(model.values, compliance_mm_per_kPa=c))
    tau_y = base.card.material.tau_y_Pa * 1e-3
    for g, y in zip(base.grids, got):
        stuck = g.displacement_mm < c * tau_y - 0.03
        assert stuck.any()
        np.testing.assert_allclose(y[stuck], g.displacement_mm[stuck] / c, rtol=0.2)
        assert np.all(y[stuck] < tau_y)

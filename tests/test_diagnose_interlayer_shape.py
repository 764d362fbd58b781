"""The interlayer-shape rival of `plyfit diagnose` (plyfit/diagnose/interlayer_shape.py).

The data here are made with plyfit's own model (a round trip: the card's h(x) spread by a
known factor), so they test the mechanism, not the method's power -- that is judged on the
independent generator (tests/blind/README.md).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from plyfit.diagnose.interlayer_shape import NAME, PARAMETER, SHAPE, spread_interlayer
from plyfit.diagnose.predictor import EffectModel
from plyfit.diagnose.refit import fit_state
from plyfit.fit.predictor import BasePredictor

FREE = ["G_Pa", "k_min_per_s", "a", "m"]
TRUE_S = 0.75


def _log_sd(il) -> float:
    ln = np.log(il.h_m)
    mean = float(np.sum(il.weight * ln))
    return math.sqrt(float(np.sum(il.weight * (ln - mean) ** 2)))


def test_spread_keeps_the_viscous_level_and_scales_the_log_spread(peek_card):
    """<1/h> (start-up slope and viscous level) is kept exactly; the weighted s.d. of ln h is
    multiplied by s (ln h' = const + s ln h); s = 1 is the card's h(x); weights unchanged."""
    il = peek_card.interlayer_full
    for s in (0.5, 0.8, 1.0, 1.7):
        il2 = spread_interlayer(il, s)
        assert il2.mean_inverse_h_per_m() == pytest.approx(il.mean_inverse_h_per_m(), rel=1e-12)
        assert _log_sd(il2) == pytest.approx(s * _log_sd(il), rel=1e-10)
        assert np.allclose(il2.weight, il.weight, rtol=1e-12, atol=0)
    assert np.allclose(spread_interlayer(il, 1.0).h_m, il.h_m, rtol=1e-12)
    assert SHAPE.is_null({PARAMETER: 1.0}) and not SHAPE.is_null({PARAMETER: 0.9})


@pytest.fixture(scope="module")
def spread_recordings(peek_card):
    from test_fit_synth import synthetic_recordings
    il = spread_interlayer(peek_card.interlayer_full, TRUE_S)
    return synthetic_recordings(peek_card, peek_card.parameters, plan=((5.0, 2), (25.0, 2), (125.0, 2)),
                                interlayer=il, white_kPa=0.2, ar_kPa=0.4, seed=3)


def test_the_spread_is_recovered(peek_card, spread_recordings):
    """Recordings of the card's model with h(x) spread by 0.75: the refit with the log-spread
    free finds it (the compressed h(x) of the fit against the full one of the data) and leaves
    a smaller misfit than G, k_min, a, m alone."""
    base = BasePredictor(peek_card, spread_recordings, segments=32, grid_points=100)
    with_s = fit_state(EffectModel(base, [SHAPE], {PARAMETER: 1.0}), FREE + [PARAMETER], [NAME], n_starts=2)
    without = fit_state(EffectModel(base, []), FREE, [], n_starts=2)
    assert with_s["values"][PARAMETER] == pytest.approx(TRUE_S, abs=0.05)
    assert with_s["rmse_kPa"] < 0.8 * without["rmse_kPa"], (with_s["rmse_kPa"], without["rmse_kPa"])


def _spread_data(card, s):
    from test_fit_synth import synthetic_recordings
    return synthetic_recordings(card, card.parameters, plan=((5.0, 2), (25.0, 2), (60.0, 1), (125.0, 2)),
                                interlayer=spread_interlayer(card.interlayer_full, s), white_kPa=0.1,
                                ar_kPa=0.2, seed=3)


@pytest.mark.slow
@pytest.mark.parametrize("s", [0.6, 1.4])
def test_a_finding_the_shape_explains_better_is_not_confident(peek_card, s):
    """Recordings of the card's model with h(x) spread by s (no catalogue effect): the
    catalogue's candidates fit part of the misfit and are found, but the h(x) shape explains
    the data far better. The verdict is ``ambiguous`` with the shape first (an
    ``effects: []`` entry with the fitted log-spread, close to s), the found effects after it,
    no finding left, and the separating test names a measurement of h(x)."""
    from plyfit.diagnose import diagnose
    doc = diagnose(peek_card, _spread_data(peek_card, s), final_profiles=False, n_starts=8, segments=32).document
    assert doc["verdict"] == "ambiguous", (doc["verdict"], doc["findings"], doc["interlayer_shape"])
    first, *rest = doc["ambiguous"]
    assert first["effects"] == [] and first["parameters"][PARAMETER] == pytest.approx(s, abs=0.03)
    assert rest and rest[0]["effects"] == doc["interlayer_shape"]["effects_checked"] != []
    assert doc["findings"] == []
    assert doc["interlayer_shape"]["rival"] and doc["interlayer_shape"]["delta_aicc_against_findings"] < -6
    assert doc["interlayer_shape"]["effects_needed_beyond_shape"] is False   # no effect was hidden
    assert "h(x)" in doc["separating_test"]


@pytest.mark.slow
def test_structured_misfit_the_shape_removes_is_described(peek_card):
    """With no catalogue finding at all (h(x) spread by 0.5), the verdict stays
    ``unexplained`` (the catalogue does not explain it) and its description says that the card's
    h(x) narrower by about 0.5 fits the data at noise level."""
    from plyfit.diagnose import diagnose
    doc = diagnose(peek_card, _spread_data(peek_card, 0.5), final_profiles=False, n_starts=8, segments=32).document
    assert doc["verdict"] == "unexplained" and doc["findings"] == []
    u = doc["unexplained"][0]
    assert u["interlayer_shape"]["parameters"][PARAMETER] == pytest.approx(0.5, abs=0.03)
    assert "narrower" in u["note"] and "measure the specimens' h(x)" in u["note"]
    # the candidates that came closest: refitted, rejected, each with its reasons, best first
    rejected = [a for st in doc["selection"] for a in st.get("assessments", []) if not a["accepted"]]
    near = u.get("closest_candidates", [])
    assert len(near) <= 2 and [c["delta_aicc"] for c in near] == sorted(c["delta_aicc"] for c in near)
    for c in near:
        same = [a for a in rejected if a["effect"] == "+".join(c["effects"])]
        assert c["delta_aicc"] == min(a["delta_aicc_eff"] for a in same) < 0
        assert c["rejected_because"] and c["rejected_because"] in [a["rejected_because"] for a in same]

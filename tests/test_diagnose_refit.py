"""The diagnosis's own refits (plyfit/diagnose/refit.py) against independent truths on small
noise-free problems: the multi-start refit recovers a hidden effect with an interval that holds
it; leave-one-rate-out in lockstep gives the held-out errors of separate converged refits; the
cancellation measure of a combination is ~1 for effects pushing the same way, ~0.7 or more for
effects in different phases and small for two effects that undo each other."""
import numpy as np
import pytest

from plyfit.diagnose import refit, select
from plyfit.diagnose.locate import Locator
from plyfit.fit.grid import rate_groups
from plyfit.fit.problem import FitProblem

from conftest import grid_recordings

FREE = ["G_Pa", "k_min_per_s", "a", "m"]


def _truth(card, effects, size, rates=(5.0, 25.0, 125.0)):
    """Context whose 'measured' curves are the model with ``effects`` at ``size`` (noise-free)."""
    recs = grid_recordings(rates)
    select._init_context(card, recs, 16, 120, FREE)
    base = select._base()
    truth = select.build_model(list(effects), size)
    v = dict(truth.values)
    v.update(size)
    for g, y in zip(base.grids, truth(v)):
        g.measured_kPa = np.asarray(y, float)
        g.measured_median_kPa = g.measured_kPa
    return base, v


def test_multistart_refit_recovers_a_hidden_slack(peek_card):
    _truth(peek_card, ["slack"], {"slack_mm": 0.08})
    start = dict(select._base().values)
    st = select._fit_task(["slack"], {**start, "G_Pa": 0.7 * start["G_Pa"], "slack_mm": 0.03}, 0, (), 6)
    assert st["converged"]
    assert st["values"]["slack_mm"] == pytest.approx(0.08, rel=0.02)
    lo, hi = st["ci95"]["slack_mm"]
    assert lo <= 0.08 <= hi and lo > 0.0
    assert st["values"]["G_Pa"] == pytest.approx(start["G_Pa"], rel=0.02)


def test_lockstep_leave_one_rate_out_matches_separate_refits(peek_card):
    """Four rates, k_min and a perturbed away from the truth so that every left-out refit has to move."""
    _truth(peek_card, [], {}, rates=(5.0, 15.0, 40.0, 125.0))
    model = select.build_model([], {})
    start = {**model.values, "k_min_per_s": 1.3 * model.values["k_min_per_s"], "a": 0.8 * model.values["a"]}
    rows = refit.loro(model, FREE, start)
    groups = rate_groups(model.recordings)
    assert len(rows) == len(groups) == 4
    with refit.coarse(model):
        for g, row in zip(groups, rows):
            rest = [i for i in range(len(model.recordings)) if i not in g]
            pr = FitProblem(model, rest, FREE)
            sol = pr.solve(pr.x_of(start), max_nfev=200, tol=1e-12)
            held = model.predict_many([pr.values_of(sol.x)], g)[0]
            e = np.concatenate([model.grids[i].measured_kPa - held[i] for i in g])
            ref = float(np.sqrt(np.mean(e * e)))
            assert row["rmse_kPa"] == pytest.approx(ref, rel=0.1, abs=0.02)


def test_cancellation_tells_opposing_effects_from_additive_ones(peek_card):
    base, _ = _truth(peek_card, [], {})
    loc = Locator(base.recordings, base.grids)
    v0 = dict(base.values)

    def ratio(effects, size):
        cand = {"effects": list(effects), "values": {**v0, **size}}
        return select.cancellation(cand, effects, loc)

    # a growing tau_y against a shrinking contact area: they undo each other over the travel
    opposing = ratio(["fibre_contact", "contact_area_loss"], {"tau_y_slope_kPa_per_mm": 1.0,
                                                               "area_loss_per_mm": 0.03})
    same_way = ratio(["fibre_contact", "load_offset"], {"tau_y_slope_kPa_per_mm": 1.0, "offset_kPa": 1.0,
                                                         "drift_kPa_per_min": 0.0})
    apart = ratio(["slack", "contact_area_loss"], {"slack_mm": 0.1, "area_loss_per_mm": 0.03})
    assert same_way > 0.95
    assert apart > 0.65
    assert opposing < 0.5
    assert ratio(["slack"], {"slack_mm": 0.1}) == 1.0

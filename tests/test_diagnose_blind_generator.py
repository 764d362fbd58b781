"""The independent generator (tests/blind/generator.py) against plyfit's model: two
implementations of Eqs. 1-11 written apart must agree on the same h(x) and parameters, and the
generator's own discretisation must converge; its files load with plyfit's loader."""
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.blind import generator as G  # noqa: E402


@pytest.fixture(scope="module")
def groups():
    h = G.fibre_gap_interlayer(np.random.default_rng(5))
    return h, G.segment_groups(h)


@pytest.mark.parametrize("rate", [5.0, 125.0])
def test_generator_and_plyfit_agree_on_the_papers_model(peek_card, groups, rate):
    from plyfit.physics.interlayer import Interlayer
    from plyfit.physics.model import SlidingHistory, integrate

    _, (hm, w) = groups
    m = G.MATERIALS["C/PEEK"]
    sp = G.Specimen(G.material_of("C/PEEK"), m["G_Pa"], m["k_min"], m["a"], m["m"], hm, w, {})
    drive = G.Drive(rate)
    t = np.linspace(0.0, drive.duration_s(5.0), 400)
    tau, _ = G.simulate_specimen(sp, drive, t)
    ref = integrate(peek_card.material, peek_card.parameters, Interlayer(hm, w),
                    [SlidingHistory.constant(rate, 5.0)], peek_card.options)[0].sample(t) * 1e-3
    assert np.max(np.abs(tau - ref)) < 0.002 * ref.max()


def test_generator_converges_in_segment_groups(groups):
    h, (hm, w) = groups
    m = G.MATERIALS["C/PEEK"]
    mat = G.material_of("C/PEEK")
    drive = G.Drive(125.0)
    t = np.linspace(0.0, drive.duration_s(5.0), 300)
    coarse, _ = G.simulate_specimen(G.Specimen(mat, m["G_Pa"], m["k_min"], m["a"], m["m"], hm, w, {}), drive, t)
    hm4, w4 = G.segment_groups(h, 64, 160)
    fine, _ = G.simulate_specimen(G.Specimen(mat, m["G_Pa"], m["k_min"], m["a"], m["m"], hm4, w4, {}), drive, t,
                                  rtol=1e-8)
    assert np.max(np.abs(coarse - fine)) < 0.005 * fine.max()


def test_slack_in_the_generator_carries_no_force_before_engagement():
    h = G.lognormal_interlayer(np.random.default_rng(1))
    hm, w = G.segment_groups(h)
    m = G.MATERIALS["C/PEEK"]
    sp = G.Specimen(G.material_of("C/PEEK"), m["G_Pa"], m["k_min"], m["a"], m["m"], hm, w,
                    {"slack": {"slack_mm": 0.3}})
    drive = G.Drive(25.0)
    t = np.linspace(0.0, drive.duration_s(2.0), 200)
    tau, d_int = G.simulate_specimen(sp, drive, t)
    before = drive.position_mm(t) < 0.3
    assert np.all(tau[before] == 0.0) and np.all(tau[~before] >= m["tau_y_Pa"] * 1e-3)


def test_series_files_load_with_plyfits_loader(peek_card, tmp_path):
    from plyfit.io.loaders import load_recordings

    spec = G.SeriesSpec(seed=3, plan=((5.0, 1), (125.0, 1)), travel_mm=2.0, noise="ar2", pre_motion=True)
    paths = G.write_series(tmp_path, G.make_series(spec))
    again = G.make_series(spec)
    assert [p.read_text() for p in paths] == [text for _, text, _ in again]      # seeded
    recs = load_recordings([str(p) for p in paths], card=peek_card)
    assert [r.rate_mm_min for r in recs] == [5.0, 125.0]
    assert all(r.pre_motion is not None for r in recs)
    assert all("synthetic: true" in p.read_text() for p in paths)

"""The blind suite (slow; CI runs it with --run-slow): every catalogue effect hidden in recordings
made independently of the fitting path must come back with its name (or, for effects a refit
absorbs at a realistic size, be reported as not identifiable without a wrong name); five clean
series must give no finding; a structured misfit outside the catalogue must be `unexplained`.

The confusion matrix: ``python tests/blind/run_blind.py``.
"""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.blind.run_blind import plan, run_set, verdict_ok  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("label, effect, seed", plan(), ids=[p[0] for p in plan()])
def test_blind(label, effect, seed):
    r = run_set(label, effect, seed, workers=2)
    ok, rule = verdict_ok(r)
    assert ok, (f"{label}: expected ({rule}), got verdict {r['verdict']}, findings {r['findings']}, "
                f"not_identifiable {r['not_identifiable']}")


def test_workers_do_not_change_the_diagnosis(peek_card):
    from plyfit.diagnose import diagnose
    from tests.blind.generator import make_set

    recs = make_set(peek_card, "fibre_contact", seed=17, plan=((5.0, 2), (25.0, 2), (125.0, 2)))
    docs = [diagnose(peek_card, recs, workers=w, seed=3, final_profiles=False,
                     effects=["fibre_contact", "load_offset", "kc_ratio"]).document for w in (1, 2)]
    for d in docs:
        for k in ("seconds", "timings_s", "settings"):
            d.pop(k)
    assert docs[0] == docs[1]

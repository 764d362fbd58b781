"""The blind check in CI (slow, a few minutes with two workers): a small fixed subset of the
mixed cases of run_blind.py, made by the independent generator (tests/blind/generator.py,
which imports nothing from plyfit) -- a clean series with the quantised AR(2) noise and no
samples before motion must give no finding, a hidden slack must be named, and an
oscillation outside the catalogue must come back `unexplained` and periodic.

The full study (power curves, false alarms): ``python tests/blind/power_study.py``.
"""
import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.blind.run_blind import MIXED, diagnose_spec, verdict_ok  # noqa: E402
from tests.blind.generator import SeriesSpec  # noqa: E402

SUBSET = ("clean-ar2-lmpaek", "slack", "stick_slip")


@pytest.mark.slow
@pytest.mark.parametrize("label", SUBSET)
def test_blind_subset(label):
    kw = dict(MIXED)[label]
    r = diagnose_spec(SeriesSpec(**kw), workers=2)
    ok, rule = verdict_ok(r)
    assert ok, (f"{label}: expected ({rule}), got verdict {r['verdict']}, findings {r['findings']}, "
                f"ambiguous {r['ambiguous']}, unexplained {r['unexplained']}")


def test_the_generator_imports_nothing_from_plyfit():
    """The generator judging plyfit must share no code with it (tests/blind/README.md)."""
    src = (ROOT / "tests" / "blind" / "generator.py").read_text()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            assert not any(a.name.split(".")[0] == "plyfit" for a in node.names)
        if isinstance(node, ast.ImportFrom):
            assert not (node.module or "").split(".")[0] == "plyfit" and node.level == 0


@pytest.mark.slow
def test_workers_do_not_change_the_diagnosis(peek_card, tmp_path):
    """The pool returns results in task order: one worker or two, the same diagnosis.json."""
    from plyfit.diagnose import diagnose
    from plyfit.io.loaders import load_recordings
    from tests.blind.generator import make_series, write_series

    spec = SeriesSpec(seed=17, effects={"fibre_contact": {"tau_y_change_kPa": 4.0}},
                      plan=((5.0, 2), (25.0, 2), (125.0, 2)))
    recs = load_recordings([str(p) for p in write_series(tmp_path, make_series(spec))], card=peek_card)
    docs = [diagnose(peek_card, recs, workers=w, seed=3, final_profiles=False,
                     effects=["fibre_contact", "load_offset", "kc_ratio"]).document for w in (1, 2)]
    for d in docs:
        for k in ("seconds", "timings_s", "settings"):
            d.pop(k)
    assert docs[0] == docs[1]

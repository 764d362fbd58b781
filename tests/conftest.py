import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


def grid_recordings(rates=(5.0, 25.0, 125.0), n_rep=2, travel=3.0):
    """Constant-rate recordings with 240 samples to ``travel`` mm and zero force: the time and
    displacement grids of a noise-free problem whose 'measured' curves a test sets itself."""
    from plyfit.io.recording import Recording

    out = []
    for r in rates:
        v = r / 60.0
        for k in range(n_rep):
            t = np.linspace(0.0, travel / v, 240)
            out.append(Recording(t, v * t, np.zeros(t.size), r, source=f"V{r:g}_{k}"))
    return out

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def peek_card():
    import plyfit
    return plyfit.load_card(CONFIGS / "c_peek.yaml")


@pytest.fixture(scope="session")
def lmpaek_card():
    import plyfit
    return plyfit.load_card(CONFIGS / "c_lmpaek.yaml")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", default=False,
                     help="also run tests marked slow (CI and the README's test command do)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"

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

"""Generate sample_data/c_peek_concealed/: SYNTHETIC C/PEEK recordings that hide one effect the
paper's model lacks (for `plyfit diagnose` to find; see the README).

    python scripts/make_concealed_data.py

The recordings are made by the independent generator of the blind checks
(tests/blind/generator.py, which shares no code with plyfit): every specimen its own
fibre-gap h(x), 2 % scatter of G and of the stress level, logged like a tester (fixed sampling
rate, samples before motion, encoder and AR(1) load-cell noise). The data folder does not say
which effect is hidden; this script does.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.blind.generator import SeriesSpec, make_series, write_series  # noqa: E402

SEED = 20245
HIDDEN = "contact_area_loss"
SIZE = {"area_loss_per_mm": 0.03}
OUT = ROOT / "sample_data" / "c_peek_concealed"

README = """# c_peek_concealed -- SYNTHETIC recordings, not measured

Made by `scripts/make_concealed_data.py` (seed {seed}) with the independent generator
`tests/blind/generator.py` (its own implementation of the paper's model with the C/PEEK data of
Table 1): rates 5, 25, 125 mm/min (three specimens each) and 40, 60 mm/min (one each), 5 mm of
travel. Every specimen has its own generated interlayer h(x) and a 2 % scatter of G and of the
stress level; logged like a tester (a fixed sampling rate per test, samples before the motion
starts, 1 um encoder resolution, force with white noise growing with the force and AR(1)
load-cell noise).

These recordings contain one physical effect that the paper's model leaves out. Which one
is not written here: finding it is the job of

    plyfit diagnose configs/c_peek.yaml sample_data/c_peek_concealed/*.csv --out diag_concealed
"""


def main() -> None:
    files = make_series(SeriesSpec(material="C/PEEK", effects={HIDDEN: SIZE}, seed=SEED, noise="ar1",
                                   hx="fibre_gap", pre_motion=True))
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*.csv"):
        old.unlink()
    paths = write_series(OUT, files)
    (OUT / "README.md").write_text(README.format(seed=SEED))
    for p in paths:
        print(f"{p.name}: {len(p.read_text().splitlines()) - 11} rows")


if __name__ == "__main__":
    main()

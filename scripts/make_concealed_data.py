"""Generate sample_data/c_peek_concealed/: SYNTHETIC C/PEEK recordings that hide one effect the
paper's model lacks (for `plyfit diagnose` to find; see the README).

    python scripts/make_concealed_data.py

The recordings are made like the blind suite's (tests/blind/generator.py): every specimen its
own 1000-point h(x), 3 % scatter of G and k_min, a finer time step than the fit uses, logged
like a tester (fixed sampling rate, samples before motion, encoder and load-cell noise,
quantisation). The data folder does not say which effect is hidden; this script does.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from plyfit import load_card  # noqa: E402
from tests.blind.generator import make_set, write_set  # noqa: E402

SEED = 20245
HIDDEN = "contact_area_loss"
SIZE = {"area_loss_per_mm": 0.03}
OUT = ROOT / "sample_data" / "c_peek_concealed"

README = """# c_peek_concealed -- SYNTHETIC recordings, not measured

Made by `scripts/make_concealed_data.py` (seed {seed}) with plyfit's model and the C/PEEK card
(`configs/c_peek.yaml`): rates 5, 25, 125 mm/min (three specimens each) and 40, 60 mm/min (one
each), 5 mm of travel. Every specimen has its own generated interlayer h(x) (1000 points) and
a 3 % scatter of G and k_min; logged like a tester (25 Hz at 5 mm/min, 100 Hz otherwise, 0.5 s
before the motion starts, 1 um encoder resolution, force with white and correlated noise,
0.05 N quantisation).

These recordings contain one physical effect that the paper's model leaves out. Which one
is not written here: finding it is the job of

    plyfit diagnose configs/c_peek.yaml sample_data/c_peek_concealed/*.csv --out diag_concealed
"""


def main() -> None:
    card = load_card(ROOT / "configs" / "c_peek.yaml")
    recs, texts = make_set(card, HIDDEN, seed=SEED, size=SIZE, with_text=True,
                           label="scripts/make_concealed_data.py", specimen_prefix="PEEK-C")
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*.csv"):
        old.unlink()
    write_set(OUT, texts)
    (OUT / "README.md").write_text(README.format(seed=SEED))
    for r in recs:
        print(f"{r.source}: {r.n_points} points, max {r.shear_stress_kPa.max():.2f} kPa")


if __name__ == "__main__":
    main()

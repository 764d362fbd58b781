"""Regenerate the shipped interlayer distributions configs/*_interlayer.csv (synthetic, seeded).

    python scripts/make_configs_interlayer.py
"""
from pathlib import Path

from plyfit.interlayer import generate_interlayer, interlayer_to_csv

HERE = Path(__file__).resolve().parent.parent / "configs"
SETTINGS = dict(fibre_radius_um=3.5, fibre_volume_fraction=0.59, width_um=500.0, points=1000,
                min_gap_um=0.05)
for name, seed in (("c_peek", 385), ("c_lmpaek", 365)):
    inter = generate_interlayer(seed=seed, **SETTINGS)
    header = [
        "plyfit interlayer thickness distribution h(x) -- GENERATED, not measured",
        "generator: plyfit.interlayer.generate_interlayer (scripts/make_configs_interlayer.py)",
        "parameters: " + ", ".join(f"{k}={v}" for k, v in SETTINGS.items()) + f", seed={seed}",
        "two plies' surface fibres (jittered hexagonal rows) pressed together; h = gap between envelopes",
        "weight = width fraction of each point (equal)",
    ]
    (HERE / f"{name}_interlayer.csv").write_text(interlayer_to_csv(inter, header))
    print(name, inter.n_segments, "segments; mean h", inter.h_um.mean(), "um")

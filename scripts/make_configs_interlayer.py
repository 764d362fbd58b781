"""Regenerate the shipped interlayer distributions configs/*_interlayer.csv (synthetic, seeded).

    python scripts/make_configs_interlayer.py            # rewrite configs/ (byte-identical today)
    python scripts/make_configs_interlayer.py --check    # verify configs/ is reproduced, write nothing
    python scripts/make_configs_interlayer.py --arrangement hexagonal --out-dir /tmp/il_new

The shipped files were made with plyfit 0.1.0's generator, now
``generate_interlayer(arrangement="legacy")``: independent lateral phase per fibre row and
overlapping fibres allowed (see the docstring of plyfit.interlayer.generate_interlayer).
The default here reproduces them exactly, so nothing changes for data already generated
from them. ``--arrangement hexagonal`` uses the reviewed generator (hard fibres, hexagonal
registry); write it to ``--out-dir`` first and compare before replacing the shipped files.
"""
import argparse
import sys
from pathlib import Path

from plyfit.interlayer import generate_interlayer, interlayer_to_csv, interlayer_statistics
from plyfit.outputs import write_atomic

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
SETTINGS = dict(fibre_radius_um=3.5, fibre_volume_fraction=0.59, width_um=500.0, points=1000,
                min_gap_um=0.05)
SEEDS = (("c_peek", 385), ("c_lmpaek", 365))


def header(seed: int, arrangement: str) -> list[str]:
    params = ", ".join(f"{k}={v}" for k, v in SETTINGS.items()) + f", seed={seed}"
    if arrangement == "legacy":
        # Kept word for word: these are the header lines of the shipped files.
        return [
            "plyfit interlayer thickness distribution h(x) -- GENERATED, not measured",
            "generator: plyfit.interlayer.generate_interlayer (scripts/make_configs_interlayer.py)",
            "parameters: " + params,
            "two plies' surface fibres (jittered hexagonal rows) pressed together; h = gap between envelopes",
            "weight = width fraction of each point (equal)",
        ]
    return [
        "plyfit interlayer thickness distribution h(x) -- GENERATED, not measured",
        "generator: plyfit.interlayer.generate_interlayer (scripts/make_configs_interlayer.py)",
        "parameters: " + params + f", arrangement={arrangement}",
        "two plies of hard fibres (jittered hexagonal lattice, 3 rows) pressed together; "
        "h = gap between the fibre envelopes",
        "weight = width fraction of each point (equal)",
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arrangement", default="legacy", choices=("legacy", "hexagonal"))
    ap.add_argument("--out-dir", type=Path, default=CONFIGS)
    ap.add_argument("--check", action="store_true", help="compare with the files in --out-dir; write nothing")
    args = ap.parse_args(argv)
    status = 0
    for name, seed in SEEDS:
        inter = generate_interlayer(seed=seed, arrangement=args.arrangement, **SETTINGS)
        text = interlayer_to_csv(inter, header(seed, args.arrangement))
        path = args.out_dir / f"{name}_interlayer.csv"
        st = interlayer_statistics(inter)
        summary = (f"{name}: {inter.n_segments} points, mean h {st['mean_um']:.3f} um, "
                   f"1/<1/h> {st['harmonic_mean_um']:.3f} um, max {st['max_um']:.2f} um")
        if args.check:
            same = path.exists() and path.read_text(encoding="utf-8") == text
            print(("reproduced " if same else "DIFFERS    ") + f"{path}  ({summary})")
            status |= 0 if same else 1
            continue
        if path.exists() and path.read_text(encoding="utf-8") == text:
            print(f"unchanged {path}  ({summary})")
            continue
        write_atomic(path, text)  # never a half-written file for someone reading it right now
        print(f"wrote {path}  ({summary})")
    return status


if __name__ == "__main__":
    sys.exit(main())

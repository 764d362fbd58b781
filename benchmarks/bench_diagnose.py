"""Wall time of `plyfit diagnose` on the shipped sample data (target: <= 2 minutes on 2 cores).

    python benchmarks/bench_diagnose.py                    # concealed C/PEEK set, 1 and 2 workers
    python benchmarks/bench_diagnose.py --workers 2 --data sample_data/c_peek

Prints the machine, the setup and, per run, the total and the time of every stage (baseline
fit, locate, screening, candidate refits, held-out refits, identifiability checks, final fit
with profile-likelihood intervals) -- the same work as the CLI without writing files.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="sample_data/c_peek_concealed")
    ap.add_argument("--card", default="configs/c_peek.yaml")
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--no-profiles", action="store_true")
    a = ap.parse_args(argv)

    from plyfit import __version__, load_card
    from plyfit.diagnose import diagnose
    from plyfit.io.loaders import load_recordings

    card = load_card(ROOT / a.card)
    files = sorted((ROOT / a.data).glob("*.csv"))
    recs = load_recordings(files, card=card)
    print(f"plyfit {__version__}, Python {platform.python_version()}, {platform.machine()}, "
          f"{os.cpu_count()} CPUs visible, load average {os.getloadavg()[0]:.1f} (other work on the machine "
          "slows every figure below)")
    print(f"data: {a.data} ({len(recs)} recordings at "
          f"{', '.join(f'{r:g}' for r in sorted({x.rate_mm_min for x in recs}))} mm/min); card {a.card}; "
          f"48 adaptive segments, 160 grid bins, 24 Latin-hypercube starts, 12 catalogue effects, "
          f"max 2 effects, final fit {'without' if a.no_profiles else 'with'} profiles")
    for w in a.workers:
        t0 = time.perf_counter()
        d = diagnose(card, recs, workers=w, seed=0, final_profiles=not a.no_profiles)
        total = time.perf_counter() - t0
        doc = d.document
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in d.timings.items())
        print(f"workers={w}: {total:.1f} s total ({stages}); verdict {doc['verdict']}, findings "
              f"{[f['effect'] for f in doc['findings']]}, RMSE {doc['baseline']['rmse_kPa']:.3g} -> "
              f"{doc['final']['rmse_kPa']:.3g} kPa")
    return 0


if __name__ == "__main__":
    sys.exit(main())

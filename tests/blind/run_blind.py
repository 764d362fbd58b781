"""The blind suite: hide each catalogue effect in independently made recordings, diagnose, tally.

    python tests/blind/run_blind.py                 # all sets, prints the confusion matrix
    python tests/blind/run_blind.py --jobs 2        # two sets at a time
    python tests/blind/run_blind.py --only slack,clean-301 --json out.json

The sets (generator: :mod:`tests.blind.generator`, sizes :data:`BLIND_SIZES`): one per catalogue
effect (seed 200 + its index), five clean series (seeds 301-305) and one structured misfit outside
the catalogue (``bump``, seed 401). The seeds differ from those used while designing the
thresholds (clean seeds 1-12, effect seed 1). Expectations (see ``EXPECT`` and README.md):

* ``identifiable``: the hidden effect must be the first finding and the verdict ``explained``;
* ``confounded``: either found by name, or listed under ``not_identifiable`` with no finding of
  another name (a refit absorbs it at this size -- the honest answer);
* clean: verdict ``no_mismatch``, no finding;
* ``bump``: verdict ``unexplained``, no finding.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from plyfit.diagnose.effects import NAMES  # noqa: E402

#: Decided from the evidence of the blind runs (README.md): which effects a refit absorbs at
#: a realistic size with this test plan (5, 25, 40, 60, 125 mm/min, 5 mm).
CONFOUNDED = ("rig_compliance", "kc_ratio", "forced_disentanglement", "partial_entanglement")
IDENTIFIABLE = tuple(n for n in NAMES if n not in CONFOUNDED)
CLEAN_SEEDS = (301, 302, 303, 304, 305)


def plan(offset: int = 0) -> list[tuple[str, str | None, int]]:
    """(label, hidden effect or None, seed); ``offset`` shifts every seed (a fresh realisation)."""
    sets = [(name, name, 200 + k + offset) for k, name in enumerate(NAMES)]
    sets += [(f"clean-{s + offset}", None, s + offset) for s in CLEAN_SEEDS]
    sets.append(("bump", "bump", 401 + offset))
    return sets


def run_set(label: str, effect: str | None, seed: int, workers: int = 1) -> dict:
    import plyfit
    from plyfit.diagnose import diagnose
    from tests.blind.generator import make_set

    card = plyfit.load_card(ROOT / "configs" / "c_peek.yaml")
    recs = make_set(card, effect, seed=seed)
    t0 = time.perf_counter()
    d = diagnose(card, recs, seed=0, workers=workers, final_profiles=False)
    doc = d.document
    return {"label": label, "hidden": effect, "seed": seed, "verdict": doc["verdict"],
            "findings": [f["effect"] for f in doc["findings"]],
            "finding_parameters": [{k: v["value"] for k, v in f["parameters"].items()} for f in doc["findings"]],
            "not_identifiable": [e["effect"] for e in doc["not_identifiable"]],
            "baseline_rmse_kPa": doc["baseline"]["rmse_kPa"], "final_rmse_kPa": doc["final"]["rmse_kPa"],
            "significant_before": sum(c["significant"] for c in doc["mismatch"]),
            "significant_after": sum(c["significant"] for c in doc["final"]["mismatch"]),
            "assessments": [{k: a[k] for k in ("effect", "accepted", "delta_aic_eff",
                                               "flagged_cells_rms_kPa_before", "flagged_cells_rms_kPa_after",
                                               "effect_share_in_flagged_cells", "held_out_rmse_before",
                                               "held_out_rmse_after", "rejected_because")}
                            for st in doc["selection"] for a in st["assessments"]],
            "seconds": time.perf_counter() - t0}


def verdict_ok(r: dict) -> tuple[bool, str]:
    h = r["hidden"]
    if h is None:
        return (r["verdict"] == "no_mismatch" and not r["findings"], "clean: no finding")
    if h == "bump":
        return (r["verdict"] == "unexplained" and not r["findings"], "outside the catalogue: unexplained")
    if h in IDENTIFIABLE:
        return (bool(r["findings"]) and r["findings"][0] == h and r["verdict"] == "explained",
                "identifiable: named")
    named = bool(r["findings"]) and r["findings"][0] == h
    honest = (not r["findings"] or r["findings"] == [h]) and h in r["not_identifiable"]
    return (named or honest, "confounded: named or not_identifiable")


def outcome(r: dict) -> str:
    if r["findings"]:
        return r["findings"][0]
    if r["verdict"] == "unexplained":
        return "unexplained"
    return "not_identifiable" if r["hidden"] in r["not_identifiable"] else "none"


def confusion(results: list[dict]) -> str:
    cols = list(NAMES) + ["not_identifiable", "unexplained", "none"]
    short = {n: n[:6] for n in cols}
    short.update({"not_identifiable": "n_ident", "unexplained": "unexpl", "none": "none"})
    lines = ["hidden \\ diagnosed".ljust(24) + " ".join(short[c].rjust(7) for c in cols) + "   ok"]
    for r in results:
        o = outcome(r)
        ok, _ = verdict_ok(r)
        row = r["label"].ljust(24) + " ".join(("1" if c == o else ".").rjust(7) for c in cols)
        lines.append(row + ("   yes" if ok else "   NO"))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1, help="sets diagnosed at the same time")
    ap.add_argument("--only", default=None, help="comma-separated labels (e.g. slack,clean-301,bump)")
    ap.add_argument("--json", default=None, help="write the per-set results here")
    ap.add_argument("--seed-offset", type=int, default=0, help="shift all seeds (another realisation "
                    "of every set; the suite itself uses 0)")
    a = ap.parse_args(argv)
    sets = plan(a.seed_offset)
    if a.only:
        keep = set(a.only.split(","))
        sets = [s for s in sets if s[0] in keep or s[0].split("-")[0] in keep]
    t0 = time.perf_counter()
    if a.jobs > 1:
        with ProcessPoolExecutor(max_workers=a.jobs) as pool:
            results = list(pool.map(run_set, *zip(*sets)))
    else:
        results = []
        for s in sets:
            results.append(run_set(*s))
            r = results[-1]
            print(f"{r['label']:24s} verdict {r['verdict']:12s} findings {r['findings']} "
                  f"not_identifiable {r['not_identifiable']} ({r['seconds']:.0f} s)", flush=True)
    print()
    print(confusion(results))
    n_ok = sum(verdict_ok(r)[0] for r in results)
    print(f"\n{n_ok}/{len(results)} sets as expected; {time.perf_counter() - t0:.0f} s in all")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0 if n_ok == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Judge `plyfit diagnose` on series from the independent generator (tests/blind/generator.py).

    python tests/blind/run_blind.py                  # the 13 mixed cases, --workers 2 each
    python tests/blind/run_blind.py --only clean-ar1,stick_slip --json out.json
    python tests/blind/run_blind.py --seed-offset 50     # a fresh realisation of the same cases
    python tests/blind/run_blind.py --plan 10x2,50x2,100x2 --travel 4   # on another test plan

The mixed cases (``MIXED``): two clean series (one per noise family), nine single effects at
sizes where they matter, one pair (slack with contact-area loss) and one oscillating misfit
outside the catalogue (stick-slip). Pass rules: :func:`verdict_ok`. Each series is written as
v1 CSV files by the generator and read back by plyfit's loader, as a user's files would be.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.blind.generator import SeriesSpec, make_series, write_series  # noqa: E402

#: Effects a refit of G, k_min, a, m can absorb at moderate sizes (the honest answer there is
#: ``not_identifiable``); at large sizes they may be named.
CONFOUNDED = ("rig_compliance", "kc_ratio", "forced_disentanglement", "partial_entanglement")

#: (label, SeriesSpec keyword arguments)
MIXED = [
    ("clean-ar1", dict(seed=901, noise="ar1", hx="fibre_gap", pre_motion=True)),
    ("clean-ar2-lmpaek", dict(seed=902, noise="ar2", hx="lognormal", pre_motion=False, material="C/LM-PAEK")),
    ("slack", dict(seed=903, effects={"slack": {"slack_mm": 0.3}}, noise="ar2", pre_motion=False)),
    ("actuator_ramp", dict(seed=904, effects={"actuator_ramp": {"ramp_time_s": 0.2}})),
    ("load_offset", dict(seed=905, effects={"load_offset": {"offset_N": 8.0, "drift_N_per_min": 3.0}})),
    ("contact_area_loss", dict(seed=906, effects={"contact_area_loss": {"area_loss_per_mm": 0.02}},
                               noise="ar2", hx="lognormal")),
    ("fibre_contact", dict(seed=907, effects={"fibre_contact": {"tau_y_change_kPa": 4.0}})),
    ("temperature_offset", dict(seed=908, effects={"temperature_offset": {"temperature_offset_C": -10.0}},
                                hx="lognormal")),
    ("second_branch", dict(seed=909, effects={"second_branch": {"branch_exponent": 0.2}}, noise="ar2")),
    ("squeeze_flow", dict(seed=910, effects={"squeeze_flow": {"thinning_per_min": 1.5}})),
    ("kc_ratio", dict(seed=911, effects={"kc_ratio": {"kc_ratio": 3.0}}, hx="lognormal", noise="ar2")),
    ("slack+contact_area_loss", dict(seed=912, effects={"slack": {"slack_mm": 0.25},
                                                         "contact_area_loss": {"area_loss_per_mm": 0.02}})),
    ("stick_slip", dict(seed=913, effects={"stick_slip": {"amplitude_kPa": 2.0}}, noise="ar2")),
]


def parse_plan(text: str) -> tuple:
    """``--plan`` "10x2,50x2,100x2" -> ((10.0, 2), (50.0, 2), (100.0, 2)): rate in mm/min x
    replicates; the campaign benchmark's parser (bench_campaign.parse_rates), a bad plan a
    one-line exit."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_campaign import parse_rates
    try:
        return parse_rates(text)
    except ValueError as exc:
        raise SystemExit(str(exc).replace("--rates", "--plan")) from None


def on_plan(spec: SeriesSpec, plan: tuple | None, travel_mm: float | None) -> SeriesSpec:
    changes = {k: v for k, v in (("plan", plan), ("travel_mm", travel_mm)) if v is not None}
    return dataclasses.replace(spec, **changes) if changes else spec


def card_path(material: str) -> Path:
    return ROOT / "configs" / ("c_peek.yaml" if material == "C/PEEK" else "c_lmpaek.yaml")


def diagnose_spec(spec: SeriesSpec, workers: int = 2, **kw) -> dict:
    """Generate, write, load and diagnose one series; a summary of the diagnosis."""
    import plyfit
    from plyfit.diagnose import diagnose
    from plyfit.io.loaders import load_recordings

    card = plyfit.load_card(card_path(spec.material))
    with tempfile.TemporaryDirectory() as d:
        paths = write_series(Path(d), make_series(spec))
        recs = load_recordings([str(p) for p in paths], card=card)
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    doc = diagnose(card, recs, seed=0, workers=workers, final_profiles=False, **kw).document
    out = summarise(doc, spec, time.perf_counter() - t0)
    # CPU seconds of this process: the whole cost with --workers 1, robust to other load
    out["cpu_seconds_main_process"] = round(time.process_time() - c0, 2)
    out["load_average"] = [round(load0, 2), round(os.getloadavg()[0], 2)]   # 1-min, before/after
    return out


def summarise(doc: dict, spec: SeriesSpec, seconds: float) -> dict:
    return {"label": spec.label(), "hidden": sorted(spec.effects), "size": spec.effects,
            "seed": spec.seed, "noise": spec.noise, "hx": spec.hx, "pre_motion": spec.pre_motion,
            "material": spec.material, "plan": [list(x) for x in spec.plan], "travel_mm": spec.travel_mm,
            "verdict": doc["verdict"],
            "findings": [f["effect"] for f in doc["findings"]],
            "finding_parameters": [{k: v.get("value") for k, v in f["parameters"].items()} for f in doc["findings"]],
            "ambiguous": [c["effects"] for c in doc.get("ambiguous") or []],
            "parsimony": doc.get("parsimony"),
            "separating_test": doc.get("separating_test"),
            "unexplained": (doc.get("unexplained") or [{}])[0].get("kind") if doc.get("unexplained") else None,
            "not_identifiable": [e["effect"] for e in doc["not_identifiable"]],
            "baseline_rmse_kPa": doc["baseline"]["rmse_kPa"], "final_rmse_kPa": doc["final"]["rmse_kPa"],
            "significant_before": sum(c["significant"] for c in doc["mismatch"]),
            "timings_s": doc.get("timings_s"),
            "seconds": seconds}


def verdict_ok(r: dict) -> tuple[bool, str]:
    """Right answer for a series (the rules of tests/blind/README.md)."""
    hidden = [h for h in r["hidden"]]
    named = set(r["findings"]) | {e for c in r.get("ambiguous") or [] for e in c}
    if not hidden:
        return (r["verdict"] == "no_mismatch" and not r["findings"], "clean: no finding")
    if hidden in (["stick_slip"], ["bump"]):
        return (r["verdict"] == "unexplained" and not r["findings"] and
                (hidden != ["stick_slip"] or r["unexplained"] == "periodic"),
                "outside the catalogue: unexplained (periodic for stick-slip)")
    if len(hidden) > 1:
        return (set(hidden) <= named and r["verdict"] in ("explained", "ambiguous"), "pair: both named")
    h = hidden[0]
    # named first, or among the findings, or among the `ambiguous` candidates -- also when the
    # first candidate is the card's h(x) of another shape (no effects), which leaves
    # `findings` empty (README, "Mixed cases")
    first_ok = ((bool(r["findings"]) and (r["findings"][0] == h or h in named))
                or (r["verdict"] == "ambiguous" and h in named))
    if h in CONFOUNDED:
        honest = (not r["findings"]) and h in r["not_identifiable"]
        return (first_ok or honest, "confounded: named, or not_identifiable without a wrong name")
    return (first_ok and r["verdict"] in ("explained", "ambiguous"), "identifiable: named")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="comma-separated labels")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, help="write the per-series results here")
    ap.add_argument("--seed-offset", type=int, default=0,
                    help="add this to every case's seed: a fresh realisation of the same cases")
    ap.add_argument("--plan", default=None,
                    help="another test plan for every case, e.g. 10x2,50x2,100x2 (rate mm/min x replicates)")
    ap.add_argument("--travel", type=float, default=None, help="another travel in mm for every case")
    a = ap.parse_args(argv)
    plan = parse_plan(a.plan) if a.plan else None
    cases = [c for c in MIXED if not a.only or c[0] in a.only.split(",")]
    results = []
    for label, kw in cases:
        spec = on_plan(SeriesSpec(**{**kw, "seed": kw["seed"] + a.seed_offset}), plan, a.travel)
        r = diagnose_spec(spec, workers=a.workers)
        ok, rule = verdict_ok(r)
        r["ok"], r["case"] = ok, label
        results.append(r)
        print(f"{label:26s} {'ok ' if ok else 'NO '} verdict {r['verdict']:12s} findings {r['findings']} "
              f"ambiguous {r['ambiguous']} not_identifiable {r['not_identifiable'][:3]} ({r['seconds']:.0f} s, "
              f"CPU {r['cpu_seconds_main_process']:.0f} s in this process, "
              f"load {r['load_average'][0]:.1f}-{r['load_average'][1]:.1f})",
              flush=True)
        if a.json:
            Path(a.json).write_text(json.dumps(results, indent=1) + "\n")
    n_ok = sum(r["ok"] for r in results)
    print(f"\n{n_ok}/{len(results)} right; slowest {max(r['seconds'] for r in results):.0f} s")
    return 0 if n_ok == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Probe (not a test, not part of `plyfit diagnose`): what the baseline refit leaves on series
of the independent generator, and what a directed candidate step *would* do there.

    python tests/blind/probe_baseline.py omnibus clean:0:40 out.jsonl
    python tests/blind/probe_baseline.py directed clean:0:74 out.jsonl [--starts 24]
    python tests/blind/probe_baseline.py directed mixed:temperature_offset@100,contact_area_loss@100 out.jsonl
    python tests/blind/probe_baseline.py directed seeds:2026,2036 out.jsonl     # power-study series

``omnibus``: baseline fit and map only; per series the sum of z^2 of the cells with its
Satterthwaite p (what `diagnose` uses) and, for comparison, the generalised (Mahalanobis)
statistic z' R^-1 z on the cells' correlation R with its eigenvalues floored at 0.05, 0.1,
0.2, referred to chi^2 on the number of cells.

``directed``: the whole diagnosis, except that when the baseline map flags nothing (no
significant cell, omnibus not significant), one candidate step is run anyway on the cells
that lean by >= 1 standard error -- the rules of the continuation step of
``plyfit.diagnose.run._select`` applied from the baseline (a monkeypatch here; the package is
unchanged). It tells whether a miss is a miss of the map (the right candidate would pass the
model comparison) and what the same step does on clean series. tests/blind/README.md,
section "Held-out draw 150 and why the misses are missed", has the figures.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.blind.generator import SeriesSpec, make_series, write_series  # noqa: E402
from tests.blind.power_study import clean_specs, effect_specs  # noqa: E402
from tests.blind.run_blind import MIXED, card_path, summarise, verdict_ok  # noqa: E402


def specs_from(arg: str) -> list[tuple[str, SeriesSpec]]:
    kind, _, rest = arg.partition(":")
    if kind == "clean":
        a, b = map(int, rest.split(":"))
        return [("clean", s) for s in clean_specs(b)[a:]]
    if kind == "seeds":
        want = {int(x) for x in rest.split(",")}
        return [(e, s) for e, u, s in effect_specs() if s.seed in want]
    out = []
    for tok in rest.split(","):
        case, off = tok.split("@")
        kw = dict(MIXED)[case]
        out.append((case, SeriesSpec(**{**kw, "seed": kw["seed"] + int(off)})))
    return out


def load(spec: SeriesSpec):
    import plyfit
    from plyfit.io.loaders import load_recordings
    card = plyfit.load_card(card_path(spec.material))
    with tempfile.TemporaryDirectory() as d:
        paths = write_series(Path(d), make_series(spec))
        recs = load_recordings([str(p) for p in paths], card=card)
    return card, recs


def omnibus_row(spec: SeriesSpec) -> dict:
    from plyfit.diagnose import adequacy
    from plyfit.diagnose import run as R_
    card, recs = load(spec)
    run = R_._start(card, recs, max_effects=2, workers=1, seed=0, effects=None, free=None, segments=48,
                    grid_points=160, n_starts=24, n_boot=16, final_profiles=False, progress=None)
    s0 = R_._fit_baseline(run)
    loc = R_._locate(run, s0)
    cur, mp, _, _ = R_._data_informed(run, s0, loc)
    run.runner.close()
    z = np.array([c.z for c in mp.cells])
    R = np.asarray(mp.info["z_corr"])
    c, nu = adequacy.effective_chi2(R, z.size)
    w, V = np.linalg.eigh(R)
    y = V.T @ z
    out = {"n_cells": int(z.size), "Q": float(z @ z), "nu": nu, "p_satterthwaite": float(stats.chi2.sf(z @ z / c, nu)),
           "eig_min": float(w.min()), "eig_max": float(w.max()), "rmse_kPa": cur["rmse_kPa"],
           "max_abs_z": float(np.max(np.abs(z))), "n_significant": len(mp.significant)}
    for floor in (0.05, 0.1, 0.2):
        m = float(np.sum(y * y / np.maximum(w, floor)))
        out[f"p_mahalanobis_floor{floor}"] = float(stats.chi2.sf(m, z.size))
    return out


def patch_directed() -> None:
    """When the baseline map flags nothing, one candidate step on the leaning cells."""
    from plyfit.diagnose import run as R_
    orig = R_._select

    def _select(run, state0, loc):
        current, cur_map, data_in_model, fixed = R_._data_informed(run, state0, loc)
        keys, adq = R_._flagged(loc, current["model_kPa"], cur_map)
        if keys:
            return orig(run, state0, loc)
        sel = R_._Selected(current=current, cur_map=cur_map, data_state=current, data_in_model=data_in_model,
                           fixed=fixed, steps=[], findings_model=[])
        sel.flagged, sel.adequacy, sel.adequacy_baseline = keys, adq, adq
        sel.flagged0, sel.data_map = [], cur_map
        lean = [c for c in cur_map.cells if abs(c.z) >= R_.CONTINUE_Z]
        if lean and run.max_effects >= 1:
            sel.flagged = [(c.rate_mm_min, c.phase) for c in lean]
            R_._selection_step(run, loc, sel, 0, None, continuation=lean)
        return sel
    R_._select = _select


def directed_row(spec: SeriesSpec) -> dict:
    from plyfit.diagnose import diagnose
    card, recs = load(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    doc = diagnose(card, recs, seed=0, workers=1, final_profiles=False).document
    r = summarise(doc, spec, time.perf_counter() - t0)
    r["cpu_s"] = round(time.process_time() - c0, 2)
    r["ok"], _ = verdict_ok(r)
    keys = ("effect", "accepted", "delta_aicc_eff", "n_eff_common", "rmse_kPa_after", "flagged_cells_rms_kPa_before",
            "flagged_cells_rms_kPa_after", "held_out_rmse_before", "held_out_rmse_after", "rejected_because")
    r["assessments"] = [{k: a.get(k) for k in keys} for s in doc["selection"] for a in s["assessments"]]
    r["omnibus_p"] = doc["adequacy"]["baseline"]["omnibus"].get("p_value")
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("omnibus", "directed"))
    ap.add_argument("series", help="clean:A:B | mixed:case@offset,... | seeds:s1,s2,...")
    ap.add_argument("out")
    ap.add_argument("--starts", type=int, default=None, help="starts of each candidate refit (default the package's)")
    a = ap.parse_args(argv)
    if a.mode == "directed":
        patch_directed()
        if a.starts:
            from plyfit.diagnose import run as R_
            R_.CANDIDATE_STARTS = a.starts
    with Path(a.out).open("a") as fh:
        for lab, spec in specs_from(a.series):
            row = omnibus_row(spec) if a.mode == "omnibus" else directed_row(spec)
            row.update(case=lab, label=spec.label(), noise=spec.noise)
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            print(lab, spec.label(), row.get("verdict", ""), row.get("findings", ""),
                  {k: row[k] for k in ("p_satterthwaite", "Q") if k in row}, flush=True)
            for x in row.get("assessments", []):
                print("   ", x["effect"], x["accepted"], x["delta_aicc_eff"], x["rejected_because"][:1], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

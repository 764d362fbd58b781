"""Probe (not a test, not part of plyfit): is the structured misfit that clean series of the
independent generator leave the specimens' h(x), of another family than the card's?

    python tests/blind/probe_interlayer_spread.py clean:0:16 out.jsonl
    python tests/blind/probe_interlayer_spread.py seeds:2026,2036 out.jsonl   # power-study series

Per series (generated, written and loaded as `plyfit diagnose` would), refits with
``plyfit.diagnose.refit.fit_state`` (4 starts, 32 segments, 160 bins):

* the baseline (G, k_min, a, m) and each candidate (``fibre_contact`` and
  ``contact_area_loss`` for clean series; the hidden effect and ``fibre_contact`` for effect
  series), as the catalogue's effect modules define them;
* the same with one more free parameter, the log-spread s of
  :mod:`plyfit.diagnose.interlayer_shape` (written as ``log_spread``): the card's h(x)
  replaced by h' = c g (h/g)^s (g the width-weighted geometric mean, c so that <1/h>, the
  viscous level, stays the card's) -- a one-parameter change of the *shape* of the thickness
  distribution, 1 = the card's. (The results of fb7a52e were made with the same formula
  defined in this script, before the package had it.)

Written per series: RMSE, cost, n_eff and s of every refit. tests/blind/README.md, section
"The clean misfit is the interlayer's shape", has the figures.
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import plyfit  # noqa: E402
from plyfit.diagnose.effects import get_effect  # noqa: E402
from plyfit.diagnose.interlayer_shape import PARAMETER, SHAPE  # noqa: E402
from plyfit.diagnose.predictor import EffectModel  # noqa: E402
from plyfit.diagnose.refit import fit_state  # noqa: E402
from plyfit.fit.predictor import BasePredictor  # noqa: E402
from plyfit.io.loaders import load_recordings  # noqa: E402
from tests.blind.generator import make_series, write_series  # noqa: E402
from tests.blind.power_study import clean_specs, effect_specs  # noqa: E402
from tests.blind.run_blind import card_path  # noqa: E402

FREE = ["G_Pa", "k_min_per_s", "a", "m"]


def probe(spec, candidates) -> dict:
    card = plyfit.load_card(card_path(spec.material))
    with tempfile.TemporaryDirectory() as d:
        paths = write_series(Path(d), make_series(spec))
        recs = load_recordings([str(p) for p in paths], card=card)
    base = BasePredictor(card, recs, segments=32, grid_points=160)
    out = {"label": spec.label(), "seed": spec.seed, "hidden": sorted(spec.effects), "noise": spec.noise,
           "hx": spec.hx, "material": spec.material}
    for spread in (False, True):
        for cand in [None] + list(candidates):
            effs = ([get_effect(cand)] if cand else []) + ([SHAPE] if spread else [])
            free = FREE + [p for e in effs for p in e.parameter_names]
            st = fit_state(EffectModel(base, effs), free, [e.name for e in effs], n_starts=4)
            out[f"{'spread' if spread else 'card'}:{cand or 'baseline'}"] = {
                "rmse_kPa": st["rmse_kPa"], "cost": st["cost"], "n_eff": st["n_eff"],
                "log_spread": st["values"].get(PARAMETER),
                "parameters": {n: st["values"][n] for n in FREE}}
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    what, out = argv[0], Path(argv[1])
    kind, _, rest = what.partition(":")
    if kind == "clean":
        lo, hi = (int(x) for x in rest.split(":"))
        jobs = [(s, ("fibre_contact", "contact_area_loss")) for s in clean_specs(hi)[lo:hi]]
    elif kind == "seeds":
        seeds = {int(x) for x in rest.split(",")}
        jobs = [(sp, (eff, "fibre_contact" if eff != "fibre_contact" else "contact_area_loss"))
                for eff, _, sp in effect_specs() if sp.seed in seeds]
    else:
        raise SystemExit(f"expected clean:LO:HI or seeds:S1,S2, got {what!r}")
    with out.open("a") as fh:
        for spec, cands in jobs:
            fh.write(json.dumps(probe(spec, cands)) + "\n")
            fh.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

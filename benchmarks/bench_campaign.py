"""Benchmarks of `plyfit campaign`: recovery of the laws over seeds, and the speed-up of --workers.

    nice -n 15 python benchmarks/bench_campaign.py --coverage 5   # 4 scenarios x 5 seeds, ~30-60 s each
    nice -n 15 python benchmarks/bench_campaign.py --coverage 5 --seed-offset 30 \
        --temperatures 360,370,380,390,400 --replicates 1     # another test plan (results per plan)
    nice -n 15 python benchmarks/bench_campaign.py --coverage 5 --seed-offset 30 \
        --rates 5x1,25x2,40x2,60x1,125x1                       # another rate plan (7 specimens)
    nice -n 15 python benchmarks/bench_campaign.py --coverage 5 --seed-offset 60 \
        --scenarios sample+a=0,sample+a=50,sample+a=100,sample+a=150,sample+a=200 \
        --results benchmarks/results/campaign_power_370-385-400_x1.jsonl   # power study (one E varied)
    nice -n 10 python benchmarks/bench_campaign.py --speed --repeat 3   # sample campaign, --workers 1 vs 2
    nice -n 10 python benchmarks/bench_campaign.py --concurrency 3      # one job alone vs two at once

Coverage study (printed; every campaign appended to --results, default
benchmarks/results/campaign_plans_<plan>.jsonl, JSON lines, a rerun skips what is there; the
plan -- temperatures, specimens per rate, viscosity range -- is recorded in every row):
campaigns at ``--temperatures`` (default 370, 385 and 400 C) from the INDEPENDENT generator
(benchmarks/independent_data.py over tests/blind/generator.py: no plyfit code -- its own
Eqs. 1-11 with solve_ivp, every specimen its own fibre-gap h(x) scaled to the tape's slow
level, 2 % scatter of G and of the stress level per specimen, AR(1) + white force noise in N,
its own v1 writer); the laws of each scenario are evaluated here (p_ref exp(-(E/R)(1/T -
1/T_ref)), written out, not plyfit's). The fit's card is configs/c_peek.yaml with its own
(plyfit-generated) h(x): unlike the specimens', as in a real campaign, with its viscosity
range stated (VISCOSITY_RANGE_C, an assumption: the card states none). PLAN: rates 5, 25,
125 mm/min x 2 and 60 mm/min x 1 (``--replicates K``: each count times K), 5 mm; fit settings starts 8, 100 grid points, 32 segments, the
default interlayer bootstrap (plyfit.campaign.run.INTERLAYER_BOOTSTRAP realisations per
condition). Per campaign: the kinds chosen (with the conditions' total covariance, as
plyfit campaign does, and -- on the same per-condition fits -- with the statistical
covariance alone, as before the interlayer part was added); each true activation energy
inside the joint fit's 95 % interval (total, and its statistical part alone; a kind chosen
wrongly counts as a miss); each held-out temperature's predicted RMSE over its own
per-condition fit's RMSE (inside the range interpolated; its two ends extrapolated).

Scenarios: ``sample``, ``fast_kmin``, ``G_falls`` (SCENARIOS below) and ``a_const`` (k_min
Arrhenius beside a constant a: the collinear pair with one slope truly zero, where a joint rule
for correlated slopes could make a constant parameter Arrhenius); derived scenarios
``BASE+PARAM=E`` (scenario_laws: BASE's laws with PARAM's activation energy E kJ/mol, 0 for
constant; the generator's draws depend on the seed only, so the sizes of one seed share their
specimens and noise). ``--seed-offset K`` runs
seeds K+1..K+N (fresh draws). PLYFIT_BENCH_KEEP=DIR pickles each campaign's per-condition
fits; PLYFIT_BENCH_REPLAY=DIR reuses them (deterministic: the same as refitting) so that a
change of the law criterion or the joint fit is judged on the same fits in a fraction of
the time; ``--replay-only`` skips the campaigns without a kept file. ``--kind-rule RULE``
chooses the kinds by plyfit.campaign.laws rule RULE (KIND_RULES; default the package's
KIND_RULE), e.g. to compare rules on the same kept fits (benchmarks/bench_kind_rule.py).

Speed: the shipped sample campaign (33 recordings, default settings), serial and with
2 workers; the documents must agree apart from date/command/execution. The machine is
shared: the printed load average says how busy it was, and every job is timed where it runs
(wall clock and CPU time of its process; the pool is wrapped, the jobs are not changed), so
that the figure can be judged under load:

* per stage: jobs, the sum of their wall and CPU seconds, the longest job and the longest
  chain of jobs that wait for each other (a condition's fit and its longest bootstrap chunk;
  the joint optimum and its longest profile);
* the parent's own time (loading, laws, combining: the wall time outside the stages' jobs);
* ``ideal``: the two-worker wall time that the serial run's job times allow -- the jobs
  replayed in the pool's order (first in, first out, follow-up jobs queued as their job
  ends) on two idle workers, plus the parent's serial time (Amdahl). A measured speed-up
  below it on a busy machine is the load's doing, not the job structure's;
* the CPU seconds that *other* processes used during each run (/proc/stat minus this
  process and its workers): the load average also counts this benchmark's own processes.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

sys.path.insert(0, str(ROOT / "benchmarks"))
import numpy as np  # noqa: E402

import make_campaign_data as mcd  # noqa: E402
from plyfit.campaign.file import load_campaign  # noqa: E402
from plyfit.campaign.outputs import campaign_document  # noqa: E402
from plyfit.campaign.run import run_campaign  # noqa: E402
from plyfit.physics.laws import TemperatureLaw as L  # noqa: E402
from plyfit.physics.model import PARAMETER_NAMES  # noqa: E402

T_REF = 385.0
SCENARIOS = {
    "sample": {"G_Pa": L("constant", 500, T_REF), "k_min_per_s": L("arrhenius", 0.75, T_REF, 80e3),
               "a": L("arrhenius", 4.6, T_REF, 50e3), "m": L("constant", 1.95, T_REF)},
    "fast_kmin": {"G_Pa": L("constant", 500, T_REF), "k_min_per_s": L("arrhenius", 0.75, T_REF, 120e3),
                  "a": L("arrhenius", 4.6, T_REF, 80e3), "m": L("constant", 1.95, T_REF)},
    "G_falls": {"G_Pa": L("arrhenius", 500, T_REF, -40e3), "k_min_per_s": L("arrhenius", 0.75, T_REF, 60e3),
                "a": L("arrhenius", 4.6, T_REF, 100e3), "m": L("constant", 1.95, T_REF)},
    # a constant beside an Arrhenius k_min: the collinear pair (Eq. 10) with one slope truly zero,
    # the case in which a joint rule for correlated slopes could make a constant parameter Arrhenius
    "a_const": {"G_Pa": L("constant", 500, T_REF), "k_min_per_s": L("arrhenius", 0.75, T_REF, 80e3),
                "a": L("constant", 4.6, T_REF), "m": L("constant", 1.95, T_REF)},
}
_SHORT = {"G": "G_Pa", "G_Pa": "G_Pa", "k_min": "k_min_per_s", "k_min_per_s": "k_min_per_s", "a": "a", "m": "m"}


def scenario_changes(name: str) -> tuple[str, list[tuple[str, float]]]:
    """``BASE+PARAM=E[+...]`` -> (BASE, [(parameter name, E kJ/mol), ...]) (:func:`scenario_laws`)."""
    base, *changes = name.split("+")
    out = []
    for ch in changes:
        key, _, e = ch.partition("=")
        if key not in _SHORT or not e:
            raise KeyError(f"scenario {name!r}: expected PARAM=E_kJ_mol with PARAM one of G, k_min, a, m, got {ch!r}")
        out.append((_SHORT[key], float(e)))
    return base, out


def scenario_laws(name: str) -> dict:
    """The true laws of scenario ``name``: one of SCENARIOS, or a derived one
    ``BASE+PARAM=E[+PARAM=E...]`` -- BASE's laws with PARAM (G, k_min, a or m) given the
    activation energy E in kJ/mol (0: constant, at BASE's value at T_REF), e.g.
    ``sample+a=150`` (the power study, campaign_table.py --power)."""
    base, changes = scenario_changes(name)
    if base not in SCENARIOS:
        raise KeyError(f"scenario {name!r}: unknown base {base!r}; expected one of {', '.join(SCENARIOS)}")
    truth = dict(SCENARIOS[base])
    for n, e_kj in changes:
        E = e_kj * 1e3
        law = truth[n]
        truth[n] = (L("constant", law.value, law.reference_temperature_C) if E == 0.0 else
                    L("arrhenius", law.value, law.reference_temperature_C, E))
    return truth


PLAN = ((5.0, 2), (25.0, 2), (60.0, 1), (125.0, 2))
FIT = "fit: {starts: 8, segments: 32, grid_points: 100}\n"
TEMPERATURES_C = (370.0, 385.0, 400.0)
# The study card states where its viscosity law is trusted (plyfit.campaign.file refuses a
# condition outside viscosity.temperature_range_C): configs/c_peek.yaml states none. ASSUMED:
# the Cross fit of PEEK 150P with its Arrhenius shift of eta0 (MATERIALS.md) holds 355-420 C
# (the paper's PEEK data cover ~360-420 C; 355 C is a 5 K extrapolation). The independent
# generator uses the same Arrhenius eta0 (its own code), so the range adds no model error.
VISCOSITY_RANGE_C = (355.0, 420.0)


def plan_of(replicates: int = 1) -> tuple:
    """PLAN with every rate's number of specimens multiplied by ``replicates``."""
    return tuple((rate, n * int(replicates)) for rate, n in PLAN)


def parse_rates(text: str) -> tuple:
    """``--rates`` "5x1,25x2,40x2" -> ((5.0, 1), (25.0, 2), (40.0, 2)): rate [mm/min] x specimens."""
    plan = []
    for part in text.split(","):
        rate, sep, n = part.strip().partition("x")
        try:
            plan.append((float(rate), int(n)))
        except ValueError:
            raise ValueError(f"--rates: expected RATExSPECIMENS separated by commas, e.g. 5x2,25x2, got {part!r}")
        if not sep or plan[-1][0] <= 0 or plan[-1][1] < 1:
            raise ValueError(f"--rates: expected a positive rate and at least 1 specimen, got {part!r}")
    return tuple(plan)


def plan_label(temperatures_C, plan=PLAN) -> str:
    """A result file's plan name: the temperatures and the replicate factor of PLAN, e.g.
    370-385-400_x1, or for another rate plan its rates, e.g. 370-385-400_r5x1-25x2-40x2."""
    plan = tuple((float(r), int(n)) for r, n in plan)
    head = "-".join(f"{t:g}" for t in temperatures_C)
    reps = {n // m if n % m == 0 else 0 for (_, n), (_, m) in zip(plan, PLAN)}
    if len(plan) == len(PLAN) and all(r == q for (r, _), (q, _) in zip(plan, PLAN)) and len(reps) == 1 and 0 not in reps:
        return head + f"_x{reps.pop()}"
    return head + "_r" + "-".join(f"{r:g}x{n}" for r, n in plan)


def study_card(folder: Path, viscosity_range_C=VISCOSITY_RANGE_C) -> Path:
    """configs/c_peek.yaml with ``viscosity.temperature_range_C`` stated (VISCOSITY_RANGE_C: an
    assumption) and its interlayer file by absolute path, written into ``folder``; otherwise the
    same text, so the fit's inputs are those of the card."""
    src = ROOT / "configs" / "c_peek.yaml"
    text = src.read_text(encoding="utf-8")
    lo, hi = viscosity_range_C
    for old, new in (("viscosity:\n", f"viscosity:\n  temperature_range_C: [{lo:g}, {hi:g}]\n"),
                     ("file: c_peek_interlayer.csv", f"file: {(src.parent / 'c_peek_interlayer.csv').as_posix()}")):
        assert text.count(old) == 1, (src, old)
        text = text.replace(old, new)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "study_card.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def independent_generator(scenario: str):
    """write_campaign's generator: the condition's files from the independent generator, with
    the scenario's laws evaluated at the condition's temperature (independent_data.arrhenius)."""
    import independent_data as ind
    truth = scenario_laws(scenario)

    def gen(card, seed, plan, travel_mm):
        T = float(card.temperature_C)
        p = {}
        for n, key in (("G_Pa", "G_Pa"), ("k_min_per_s", "k_min"), ("a", "a"), ("m", "m")):
            law = truth[n]
            p[key] = (law.value if law.kind == "constant" else
                      ind.arrhenius(law.value, law.activation_energy_J_mol, T, law.reference_temperature_C))
        files, _ = ind.series_files(seed, plan, temperature_C=T, params=p, hx="own", travel_mm=travel_mm,
                                    tag=int(round(T)))
        return files
    return gen


def _replayed(camp, kept: Path, settings=None):
    """run_campaign with the per-condition fits taken from a PLYFIT_BENCH_KEEP file of the same
    scenario and seed (the fits are deterministic, so this equals refitting them) -- to judge a
    change of the later stages (laws, joint fit) on the same fits in a quarter of the time."""
    import pickle
    import plyfit.campaign.run as run
    with open(kept, "rb") as fh:
        results, temps, _ = pickle.load(fh)
    order = sorted(range(len(camp.conditions)), key=lambda i: camp.conditions[i].temperature_C)
    assert [camp.conditions[i].temperature_C for i in order] == temps, (kept, temps)
    full = [None] * len(order)
    for i, r in zip(order, results):
        full[i] = r
    real = run._condition_stage
    run._condition_stage = lambda *a, **k: list(full)
    try:
        return run_campaign(camp, settings=settings)
    finally:
        run._condition_stage = real


ALL_ARRHENIUS = "laws:\n" + "".join(f"  {n}: arrhenius\n" for n in PARAMETER_NAMES)


def one(scenario: str, seed: int, folder: Path, plan=PLAN, fit_block=FIT, settings=None,
        temperatures_C=TEMPERATURES_C, viscosity_range_C=VISCOSITY_RANGE_C, laws_block: str = "") -> dict:
    """Generate and fit one campaign; the score of the study (module docstring).

    ``plan``: ((rate mm/min, specimens), ...) at every temperature of ``temperatures_C`` [C];
    the base card is :func:`study_card` (its viscosity range ``viscosity_range_C``)."""
    from plyfit.campaign.joint import energy_name
    from plyfit.campaign.laws import rule_quantiles, select_laws
    truth = scenario_laws(scenario)
    temperatures_C = tuple(float(t) for t in temperatures_C)
    card = study_card(Path(folder) / "card", viscosity_range_C)
    path = mcd.write_campaign(folder, seed=seed, plan=plan, fit_block=fit_block, laws_block=laws_block,
                              temperatures=temperatures_C,
                              card_path=card, generator=independent_generator(scenario),
                              name=f"bench {scenario} seed {seed}")
    t0 = time.perf_counter()
    camp = load_campaign(path)
    replay = (Path(os.environ["PLYFIT_BENCH_REPLAY"]) / f"{scenario}_{seed}.pkl"
              if os.environ.get("PLYFIT_BENCH_REPLAY") else None)
    if replay is not None and replay.is_file():
        out = _replayed(camp, replay, settings)
    elif os.environ.get("PLYFIT_BENCH_REPLAY_ONLY"):
        return None
    else:
        out = run_campaign(camp, settings=settings)
    seconds = time.perf_counter() - t0
    if os.environ.get("PLYFIT_BENCH_KEEP") and not (replay and replay.is_file()):   # per-condition fits, for later criteria
        import pickle
        keep = Path(os.environ["PLYFIT_BENCH_KEEP"])
        keep.mkdir(parents=True, exist_ok=True)
        with open(keep / f"{scenario}_{seed}.pkl", "wb") as fh:
            pickle.dump(([out.condition_results[i] for i in out.series],
                         [out.campaign.conditions[i].temperature_C for i in out.series],
                         out.reference_temperature_C), fh)
    doc = campaign_document(out)
    laws = doc["laws"]
    names = [n for n in truth]
    temps = [out.campaign.conditions[i].temperature_C for i in out.series]
    before, ev_before = select_laws([out.condition_results[i] for i in out.series], temps, names, {},
                                    out.reference_temperature_C, total=False)
    e_in, e_in_stat, e_gls = {}, {}, {}
    for n, law in truth.items():
        if law.kind != "arrhenius":
            continue
        E = law.activation_energy_J_mol
        chosen = laws[n]["kind"] == "arrhenius"
        ci = laws[n].get("activation_energy_ci95") if chosen else None
        e_in[n] = bool(ci and ci[0] <= E <= ci[1])
        st = laws[n]["evidence"].get("interval", {}).get(energy_name(n), {}).get("ci95_statistical") if chosen else None
        e_in_stat[n] = bool(st and st[0] <= E <= st[1])
        for tag_, ev, kinds in (("total", laws[n]["evidence"], {k: laws[k]["kind"] for k in truth}),
                                ("statistical", ev_before[n], {k: before[k].kind for k in truth})):
            e_hat, se = ev.get("activation_energy_J_mol"), ev.get("activation_energy_se_J_mol")
            q = rule_quantiles(ev.get("kind_rule", "inflate"), ev.get("scale_dof"))[0]
            ok = kinds[n] == "arrhenius" and e_hat is not None and se is not None and abs(e_hat - E) <= q * se
            e_gls.setdefault(n, {})[tag_] = bool(ok)
    # the Arrhenius alternative of every parameter (whatever kind was chosen): is the truth --
    # 0 for a constant parameter -- inside its 95 % interval? Interval honesty apart from selection.
    alt = {}
    for n, law in truth.items():
        a_ = laws[n]["evidence"].get("arrhenius_alternative")
        if a_:
            E = law.activation_energy_J_mol if law.kind == "arrhenius" else 0.0
            lo, hi = a_["activation_energy_ci95"]
            alt[n] = {"E": a_["activation_energy_J_mol"], "ci95": [lo, hi], "z": a_["slope_z"],
                      "q": a_.get("quantile", 1.96), "truth": E, "inside": bool(lo <= E <= hi)}
    share = next((laws[n]["evidence"].get("between_conditions") for n in truth), None)
    rows = []
    for h in doc["held_out"]:
        rows.append({"temperature_C": h["temperature_C"], "ratio_to_own_fit": h["rmse_kPa_predicted"] / h["rmse_kPa_own_fit"],
                     "ratio_to_fitted": h["rmse_kPa_predicted"] / h["rmse_kPa_fitted"]})
    kinds = {n: laws[n]["kind"] for n in truth}
    kinds_before = {n: before[n].kind for n in truth}
    rule = laws[names[0]]["evidence"].get("kind_rule", "inflate")
    return {"scenario": scenario, "seed": seed, "kind_rule": rule, "laws_given": laws_block or None,
            "truth": {n: {"kind": law.kind, "activation_energy_J_mol": law.activation_energy_J_mol
                          if law.kind == "arrhenius" else 0.0} for n, law in truth.items()}, "temperatures_C": list(temperatures_C),
            "plan": [list(x) for x in plan], "n_recordings": len(temperatures_C) * sum(n for _, n in plan),
            "viscosity_range_C": list(viscosity_range_C), "kinds": kinds, "kinds_before": kinds_before,
            "kinds_ok": all(kinds[n] == law.kind for n, law in truth.items()),
            "kinds_ok_before": all(kinds_before[n] == law.kind for n, law in truth.items()),
            "E_inside": e_in, "E_inside_statistical": e_in_stat, "E_inside_gls": e_gls,
            "E": {n: (laws[n].get("activation_energy_J_mol"), laws[n].get("activation_energy_ci95")) for n in truth},
            "E_statistical": {n: laws[n]["evidence"].get("interval", {}).get(energy_name(n), {}).get("ci95_statistical")
                              for n in truth if laws[n]["kind"] == "arrhenius"},
            "alternative": alt, "tau2": (share or {}).get("tau2"),
            "held_out": rows, "reference_temperature_C": out.reference_temperature_C,
            "seconds": seconds, "seconds_stages": dict(out.seconds),
            "interlayer_bootstrap": out.settings.get("interlayer_bootstrap")}


def _frac(rs, key, sub=None):
    k = n = 0
    for r in rs:
        vals = r[key].values() if sub is None else [v[sub] for v in r[key].values()]
        k += sum(bool(v) for v in vals)
        n += len(list(vals))
    return k, n


def row_plan(r: dict) -> str:
    """The plan_label of a result row (rows written before the plans were recorded: PLAN at
    370/385/400 C)."""
    return plan_label(r.get("temperatures_C", TEMPERATURES_C), r.get("plan", PLAN))


def held_out_end(r: dict, temperature_C: float) -> bool:
    """Whether a held-out temperature is an end of the row's range (extrapolated), not inside."""
    temps = r.get("temperatures_C", TEMPERATURES_C)
    return abs(temperature_C - min(temps)) < 0.5 or abs(temperature_C - max(temps)) < 0.5


def coverage(n_seeds: int, scenarios, results_path: Path, seed_offset: int = 0,
             temperatures_C=TEMPERATURES_C, plan=PLAN, laws_block: str = "") -> list[dict]:
    """Seeds seed_offset + 1 .. seed_offset + n_seeds of every scenario (module docstring), the
    rate plan ``plan`` ((rate mm/min, specimens), ...) at every temperature of ``temperatures_C`` [C]."""
    from bench_fit import wilson
    label = plan_label(temperatures_C, plan)
    rows = []
    if results_path.exists():
        rows = [json.loads(x) for x in results_path.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if row_plan(r) == label]
    done = {(r["scenario"], r["seed"]) for r in rows}
    for sc in scenarios:
        for seed in range(seed_offset + 1, seed_offset + n_seeds + 1):
            if (sc, seed) in done:
                continue
            tmp = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
            try:
                r = one(sc, seed, tmp, plan=plan, temperatures_C=temperatures_C, laws_block=laws_block)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            if r is None:                 # --replay-only and no kept fits
                continue
            rows.append(r)
            with results_path.open("a") as fh:
                fh.write(json.dumps(r) + "\n")
            print(f"{sc:10s} seed {seed:3d}: kinds {'ok ' if r['kinds_ok'] else 'BAD'} {r['kinds']} "
                  f"(statistical only: {'ok' if r['kinds_ok_before'] else 'BAD'})  E inside {r['E_inside']}  "
                  f"held-out/own " + ", ".join(f"{h['temperature_C']:g}: {h['ratio_to_own_fit']:.2f}" for h in r["held_out"])
                  + f"  ({r['seconds']:.0f} s)", flush=True)
    rows = [r for r in rows if r["scenario"] in scenarios and seed_offset < r["seed"] <= seed_offset + n_seeds]
    print("\nscenario   seeds  kinds right (total / stat. only)  E in joint 95 % (total / stat. part)")
    for sc in scenarios:
        rs = [r for r in rows if r["scenario"] == sc]
        k1, n1 = _frac(rs, "E_inside")
        k2, n2 = _frac(rs, "E_inside_statistical")
        print(f"{sc:10s} {len(rs):5d}  {sum(r['kinds_ok'] for r in rs):3d} / {sum(r['kinds_ok_before'] for r in rs):3d}"
              f"                      {k1}/{n1} / {k2}/{n2}")
    k1, n1 = _frac(rows, "E_inside")
    k2, n2 = _frac(rows, "E_inside_statistical")
    kg1, ng1 = _frac(rows, "E_inside_gls", "total")
    kg2, ng2 = _frac(rows, "E_inside_gls", "statistical")
    kr, kb = sum(r["kinds_ok"] for r in rows), sum(r["kinds_ok_before"] for r in rows)
    w = lambda k, n: "[{:.0f}, {:.0f}] %".format(*(100 * v for v in wilson(k, n)))
    print(f"all        {len(rows):5d}  kinds right {kr}/{len(rows)} {w(kr, len(rows))} (statistical covariance only: "
          f"{kb}/{len(rows)} {w(kb, len(rows))})")
    print(f"           E inside the joint fit's 95 % interval: total {k1}/{n1} {w(k1, n1)}; its statistical part "
          f"alone {k2}/{n2} {w(k2, n2)}")
    print(f"           E inside the law-stage GLS interval (kind right): total {kg1}/{ng1}; statistical only {kg2}/{ng2}")
    alts = [a for r in rows for a in r.get("alternative", {}).values()]
    if alts:
        for label, sel in (("Arrhenius", lambda a: a["truth"] != 0), ("constant (E = 0)", lambda a: a["truth"] == 0)):
            sub = [a for a in alts if sel(a)]
            k = sum(a["inside"] for a in sub)
            sig = sum(abs(a["z"]) > a.get("q", 1.96) for a in sub)
            print(f"           all-Arrhenius alternative, truly {label}: truth inside the 95 % interval {k}/{len(sub)} "
                  f"{w(k, len(sub))}; slope significant (|z| > its 5 % point) {sig}/{len(sub)} {w(sig, len(sub))}")
        for n in dict.fromkeys(k for r in rows for k in r.get("alternative", {})):
            sub = [r["alternative"][n] for r in rows if n in r.get("alternative", {})]
            hw = [0.5 * (a["ci95"][1] - a["ci95"][0]) / 1e3 for a in sub]
            print(f"             {n:12s} half-width of the E interval median {np.median(hw):.0f} kJ/mol "
                  f"({min(hw):.0f}-{max(hw):.0f}); inside {sum(a['inside'] for a in sub)}/{len(sub)}")
        t2 = [r["tau2"] for r in rows if r.get("tau2") is not None]
        if t2:
            print(f"           tau2 (share of each condition's own interlayer part): median {np.median(t2):.2f}, "
                  f"range {min(t2):.2f}-{max(t2):.2f}")
    for what, end in (("interpolated (inside the range)", False), ("extrapolated (its ends)", True)):
        rat = [h["ratio_to_own_fit"] for r in rows for h in r["held_out"] if held_out_end(r, h["temperature_C"]) == end]
        if rat:
            print(f"           held out {what}: predicted / own-fit RMSE median {np.median(rat):.2f}, range "
                  f"{min(rat):.2f}-{max(rat):.2f}, <= 1.5x in {sum(x <= 1.5 for x in rat)}/{len(rat)}")
    print(f"           seconds per campaign (workers 1): median {np.median([r['seconds'] for r in rows]):.0f}")
    return rows


def _timed(fn, args):
    """A job run as the pool would, with its wall clock interval and its process's CPU time."""
    t0, c0 = time.time(), time.process_time()
    result = fn(*args)
    return result, {"start": t0, "end": time.time(), "cpu": time.process_time() - c0, "pid": os.getpid()}


class TimedPool:
    """A plyfit.parallel pool whose jobs are timed (``log``: one entry per job, by key)."""

    def __init__(self, inner):
        self.inner, self.log, self.workers = inner, [], inner.workers

    def _wrap(self, tasks):
        from plyfit.parallel import Task
        return [Task(t.key, _timed, (t.fn, t.args)) for t in (tasks or ())]

    def run(self, tasks, then=None):
        def th(key, value):
            result, rec = value
            self.log.append({"key": key, "submitted_after": list(pending.get(key, ())), **rec})
            more = list((then(key, result) if then is not None else None) or ())
            for t in more:
                pending[t.key] = (key,)
            return self._wrap(more)
        pending: dict = {}
        got = self.inner.run(self._wrap(tasks), th)
        return {k: v[0] for k, v in got.items()}

    def map(self, fn, argsets, on_done=None):
        from plyfit.parallel import _map_by_run
        return _map_by_run(self, fn, argsets, on_done)

    def __enter__(self):
        self.inner.__enter__()
        return self

    def __exit__(self, *exc):
        return self.inner.__exit__(*exc)


STAGES = {"optimum": "conditions", "condition_profile": "conditions", "bootstrap": "conditions",
          "finish": "conditions", "joint": "joint_and_held_out",
          "held": "joint_and_held_out", "profile": "joint_and_held_out"}


def _stage_rows(log: list[dict]) -> dict:
    """Per stage: jobs, sum of wall and CPU seconds, longest job, longest chain (module docstring)."""
    out = {}
    for st in dict.fromkeys(STAGES.values()):
        jobs = [r for r in log if STAGES[r["key"][0]] == st]
        if not jobs:
            continue
        wall = {r["key"]: r["end"] - r["start"] for r in jobs}
        chain = {}
        for r in jobs:                                   # parents end before their follow-ups
            up = r["submitted_after"]
            chain[r["key"]] = wall[r["key"]] + (chain.get(up[0], wall.get(up[0], 0.0)) if up else 0.0)
        out[st] = {"jobs": len(jobs), "wall": sum(wall.values()), "cpu": sum(r["cpu"] for r in jobs),
                   "longest": max(wall.values()), "chain": max(chain.values()),
                   "span": max(r["end"] for r in jobs) - min(r["start"] for r in jobs)}
    return out


def _replay(log: list[dict], workers: int, cpu: bool = False) -> dict:
    """Per stage: the wall time of the serial run's jobs on ``workers`` idle workers, in the
    pool's order (FIFO; follow-ups queued when their job ends); ``cpu``: each job lasting its
    CPU time (what it would take without other processes on its core)."""
    out = {}
    for st in dict.fromkeys(STAGES.values()):
        jobs = [r for r in log if STAGES[r["key"][0]] == st]
        if not jobs:
            continue
        dur = {r["key"]: (r["cpu"] if cpu else r["end"] - r["start"]) for r in jobs}
        kids: dict = {}
        for r in jobs:
            if r["submitted_after"]:
                kids.setdefault(r["submitted_after"][0], []).append(r["key"])
        queue = [r["key"] for r in jobs if not r["submitted_after"]]
        free_at = [0.0] * workers
        running = []                                     # (end, key)
        t = 0.0
        while queue or running:
            while queue and min(free_at) <= t:
                w = free_at.index(min(free_at))
                k = queue.pop(0)
                free_at[w] = t + dur[k]
                running.append((free_at[w], k))
            running.sort()
            t, k = running.pop(0)
            queue += kids.get(k, [])
        out[st] = t
    return out


def _busy_seconds() -> float:
    """CPU seconds all processes of the machine have used so far (/proc/stat, not idle/iowait)."""
    with open("/proc/stat") as fh:
        v = [int(x) for x in fh.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def _own_seconds() -> float:
    """CPU seconds of this process and its reaped children (the pool's workers, once closed)."""
    import resource
    return sum(getattr(resource.getrusage(who), f) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
               for f in ("ru_utime", "ru_stime"))


def speed(workers: int = 2, repeat: int = 1) -> None:
    """``repeat`` pairs of runs (serial, then ``workers``), each as :func:`speed_pair`; the
    speed-ups and their median."""
    ups = [speed_pair(workers) for _ in range(repeat)]
    if repeat > 1:
        print(f"speed-ups of {repeat} pairs: " + ", ".join(f"{u:.2f}x" for u in ups)
              + f"; median {float(np.median(ups)):.2f}x")


def speed_pair(workers: int = 2) -> float:
    import plyfit.campaign.run as run_mod
    path = ROOT / "sample_data" / "c_peek_campaign" / "campaign.yaml"
    camp = load_campaign(path)
    times, docs, logs, outs = {}, {}, {}, {}
    real_open = run_mod.open_pool
    for w in (1, workers):
        pools = []
        run_mod.open_pool = lambda *a, **k: pools.append(TimedPool(real_open(*a, **k))) or pools[-1]
        try:
            load = os.getloadavg()[0]
            b0, o0 = _busy_seconds(), _own_seconds()
            t0, c0 = time.perf_counter(), time.process_time()
            out = run_campaign(camp, workers=w)
            times[w], cpu_parent = time.perf_counter() - t0, time.process_time() - c0
            others = (_busy_seconds() - b0) - (_own_seconds() - o0)
        finally:
            run_mod.open_pool = real_open
        logs[w], outs[w] = pools[0].log, out
        d = campaign_document(out, date="-", command="-")
        docs[w] = json.dumps({k: v for k, v in d.items() if k != "execution"}, sort_keys=True)
        rows = _stage_rows(logs[w])
        parent = times[w] - sum(out.seconds.get(st, 0.0) for st in rows)
        print(f"--workers {w}: {times[w]:.1f} s (load average before: {load:.2f}; after: {os.getloadavg()[0]:.2f}; "
              f"other processes used {max(others, 0.0):.1f} CPU s meanwhile, {max(others, 0.0) / times[w]:.2f} cores); "
              "stages " + ", ".join(f"{k} {v:.1f} s" for k, v in out.seconds.items()), flush=True)
        for st, r in rows.items():
            print(f"    {st}: {r['jobs']} jobs, wall {r['wall']:.1f} s (CPU {r['cpu']:.1f} s) summed, "
                  f"longest job {r['longest']:.1f} s, longest chain {r['chain']:.1f} s; stage {out.seconds[st]:.1f} s")
        job_cpu = sum(r["cpu"] for r in logs[w]) if w > 1 else 0.0
        print(f"    parent outside the stages {parent:.1f} s; CPU: parent {cpu_parent:.1f} s"
              + (f" + jobs {job_cpu:.1f} s" if w > 1 else " (all jobs included)"), flush=True)
    parent1 = times[1] - sum(outs[1].seconds.get(st, 0.0) for st in _stage_rows(logs[1]))
    for cpu in (False, True):
        rep = _replay(logs[1], workers, cpu=cpu)
        ideal = parent1 + sum(rep.values())
        base = parent1 + sum(r["cpu"] if cpu else r["end"] - r["start"] for r in logs[1])
        print(f"ideal with {workers} idle workers from the serial run's job {'CPU' if cpu else 'wall'} times: "
              f"{ideal:.1f} s (parent {parent1:.1f} s + " + " + ".join(f"{st} {v:.1f} s" for st, v in rep.items())
              + f") against {base:.1f} s serial: {base / ideal:.2f}x")
    print(f"speed-up {times[1] / times[workers]:.2f}x with {workers} workers on {os.cpu_count()} cores; "
          f"documents identical: {docs[1] == docs[workers]}")
    print("settings: " + ", ".join(f"{k} {outs[1].settings[k]}" for k in ("starts", "segments", "grid_points",
                                                                          "interlayer_bootstrap", "profiles")))
    return times[1] / times[workers]


def _condition_fit_seconds(label: str) -> tuple[float, float]:
    """One condition fit of the sample campaign (a job of the campaign): wall and CPU seconds."""
    from plyfit.campaign.run import INTERLAYER_BOOTSTRAP, ConditionJob, fit_condition, load_conditions
    from plyfit.fit.predictor import base_specs, resolve_names
    camp = load_campaign(ROOT / "sample_data" / "c_peek_campaign" / "campaign.yaml")
    recs, _ = load_conditions(camp)
    s = {"interlayer_bootstrap": INTERLAYER_BOOTSTRAP, **camp.fit}
    s["free"] = resolve_names(s["free"], base_specs(camp.card.parameters))
    i = [c.label for c in camp.conditions].index(label)
    t0, c0 = time.perf_counter(), time.process_time()
    fit_condition(ConditionJob(label, camp.conditions[i].card, recs[i], s))
    return time.perf_counter() - t0, time.process_time() - c0


def _joint_job():
    """The sample campaign's joint fit as the campaign gives it to a worker (its laws chosen
    from per-condition fits without bootstrap or profiles, to save time)."""
    from plyfit.campaign.run import joint_job, run_campaign
    camp = load_campaign(ROOT / "sample_data" / "c_peek_campaign" / "campaign.yaml")
    return joint_job(run_campaign(camp, settings={"interlayer_bootstrap": 0, "profiles": False}))


def _joint_optimum_seconds(job) -> tuple[float, float]:
    from plyfit.campaign.run import joint_optimum
    t0, c0 = time.perf_counter(), time.process_time()
    joint_optimum(job)
    return time.perf_counter() - t0, time.process_time() - c0


def concurrency(rounds: int = 3) -> None:
    """What two workers can give on this machine at all: the same job alone on one worker,
    then two copies at once on two; per-job slowdown = mean time of the two / time alone (1.0
    on two independent cores). Bounds any --workers 2 speed-up by 2 / slowdown. Two jobs: a
    condition fit (the sample's T385) and the joint fit's optimum (three conditions: the
    largest linear algebra). The workers have max(1, cores // 2) BLAS threads each unless the environment
    sets it (plyfit.parallel; e.g. OPENBLAS_NUM_THREADS=2 for a thread per core)."""
    from plyfit.parallel import BLAS_THREAD_VARIABLES, ProcessPool, Task
    print("BLAS threads in the workers: " + ", ".join(f"{v}={os.environ.get(v, 'plyfit default')}"
                                                      for v in BLAS_THREAD_VARIABLES[:2]), flush=True)
    jobs = {"condition fit T385": (_condition_fit_seconds, ("T385",)),
            "joint optimum": (_joint_optimum_seconds, (_joint_job(),))}
    with ProcessPool(2) as pool:
        for name, (fn, args) in jobs.items():
            pool.run([Task(k, fn, args) for k in range(2)])     # warm up
            for _ in range(rounds):
                alone = pool.run([Task("a", fn, args)])["a"]
                both = pool.run([Task(k, fn, args) for k in range(2)])
                mean = sum(w for w, _ in both.values()) / 2
                print(f"{name}: alone {alone[0]:.2f} s (CPU {alone[1]:.2f} s); two at once "
                      + ", ".join(f"{w:.2f} s (CPU {c:.2f} s)" for w, c in both.values())
                      + f"; per-job slowdown {mean / alone[0]:.2f}x, at most {2 * alone[0] / mean:.2f}x from two "
                      f"workers (load average {os.getloadavg()[0]:.2f}, incl. this benchmark)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coverage", type=int, default=0, help="seeds per scenario")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--seed-offset", type=int, default=0, help="seeds offset+1 .. offset+N (fresh draws)")
    ap.add_argument("--temperatures", default=",".join(f"{t:g}" for t in TEMPERATURES_C),
                    help="--coverage: the campaign's temperatures [C], comma-separated")
    ap.add_argument("--replicates", type=int, default=1,
                    help="--coverage: multiplies PLAN's specimens per rate at every temperature")
    ap.add_argument("--rates", default=None,
                    help="--coverage: another rate plan, RATExSPECIMENS by commas (e.g. 5x1,25x2,40x2,60x1,125x1)")
    ap.add_argument("--all-arrhenius", action="store_true",
                    help="--coverage: the campaign file gives every parameter Arrhenius (laws:), so the joint fit "
                         "estimates all four activation energies from the curves (default results: "
                         "campaign_allarrhenius_<plan>.jsonl)")
    ap.add_argument("--kind-rule", default=None, help="plyfit.campaign.laws kind rule (KIND_RULES)")
    ap.add_argument("--replay-only", action="store_true",
                    help="with PLYFIT_BENCH_REPLAY: skip the campaigns without kept fits")
    ap.add_argument("--results", type=Path, default=None,
                    help="--coverage: JSON lines (default benchmarks/results/campaign_plans_<plan>.jsonl)")
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="--speed: pairs of runs (serial, then --workers)")
    ap.add_argument("--concurrency", type=int, default=0, metavar="ROUNDS",
                    help="one job alone vs two copies at once (what two workers can give on this machine)")
    a = ap.parse_args()
    print(f"plyfit campaign benchmark; cpu count {os.cpu_count()}", flush=True)
    import plyfit.campaign.laws as laws_mod
    if a.kind_rule:
        if a.kind_rule not in laws_mod.KIND_RULES:
            ap.error(f"--kind-rule: expected one of {', '.join(laws_mod.KIND_RULES)}")
        laws_mod.KIND_RULE = a.kind_rule
    if a.replay_only:
        os.environ["PLYFIT_BENCH_REPLAY_ONLY"] = "1"
    print(f"kind rule: {laws_mod.KIND_RULE}", flush=True)
    if a.coverage:
        try:
            temps = tuple(sorted(float(t) for t in a.temperatures.split(",")))
        except ValueError:
            ap.error(f"--temperatures: expected temperatures in C separated by commas, got {a.temperatures!r}")
        if len(set(temps)) < 2 or a.replicates < 1:
            ap.error("--temperatures: at least two different temperatures; --replicates: at least 1")
        lo, hi = VISCOSITY_RANGE_C
        if not all(lo <= t <= hi for t in temps):
            ap.error(f"--temperatures: the study card's viscosity range is {lo:g}-{hi:g} C (VISCOSITY_RANGE_C)")
        try:
            plan = parse_rates(a.rates) if a.rates else plan_of(a.replicates)
        except ValueError as exc:
            ap.error(str(exc))
        label = plan_label(temps, plan)
        print(f"coverage: plan {label}: {plan} at {temps} C; "
              f"{FIT.strip()}; viscosity range stated {VISCOSITY_RANGE_C} C", flush=True)
        a.results = a.results or ROOT / "benchmarks" / "results" / (
            f"campaign_allarrhenius_{label}.jsonl" if a.all_arrhenius else f"campaign_plans_{label}.jsonl")
        a.results.parent.mkdir(parents=True, exist_ok=True)
        coverage(a.coverage, a.scenarios.split(","), a.results, a.seed_offset, temps, plan,
                 ALL_ARRHENIUS if a.all_arrhenius else "")
    if a.speed:
        speed(a.workers, a.repeat)
    if a.concurrency:
        concurrency(a.concurrency)
    if not (a.coverage or a.speed or a.concurrency):
        ap.print_help()


if __name__ == "__main__":
    main()

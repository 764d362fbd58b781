"""The README's campaign table from bench_campaign.py --coverage result files (JSON lines).

    python benchmarks/campaign_table.py [FILE.jsonl ...]    # default: the two RESULTS files
    python benchmarks/campaign_table.py --plans [FILE.jsonl ...]
        # one row per test plan; default: the fresh campaigns of RESULTS (the current plan)
        # and every benchmarks/results/campaign_plans_*.jsonl
    python benchmarks/campaign_table.py --power [FILE.jsonl ...]
        # the power study: one row per derived scenario BASE+PARAM=E (default POWER_RESULTS)

Design set: the campaigns whose per-condition fits were kept and replayed while the law rules
were settled (:data:`DESIGN`); fresh: every other campaign of the two files. The true kinds
are bench_campaign's (scenario_laws: SCENARIOS and the derived BASE+PARAM=E). ``--plans`` groups the campaigns by their plan (temperatures
and specimens per rate, bench_campaign.row_plan; the design set left out) and prints, per plan:
all four kinds right and each true activation energy inside the joint fit's 95 % interval
(with Wilson 95 % intervals of the proportions), the all-Arrhenius alternative holding the
truth, the held-out ratios (inside the range and at its ends, <= 1.5x), the median half-widths
of the E intervals per parameter (all-Arrhenius GLS; the joint fit's where chosen Arrhenius),
and per parameter how often its kind was right. ``--power`` (campaigns of derived scenarios,
one parameter's activation energy E varied, the others as in BASE) prints per plan, parameter
and E: how often that parameter's kind was right, all four kinds right, its true E inside the
joint 95 % interval (E > 0), its all-Arrhenius slope significant at 5 % (the test's power; its
size at E = 0) and the alternative's interval holding the truth, with Wilson 95 % intervals.
"""
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_campaign import held_out_end, row_plan, scenario_changes, scenario_laws  # noqa: E402
from bench_fit import wilson  # noqa: E402

RESULTS = ("campaign_coverage_seeds1-8.jsonl", "campaign_coverage_seeds11-18.jsonl")
DESIGN = ({("sample", s) for s in range(1, 9)} | {("fast_kmin", s) for s in range(1, 6)}
          | {("a_const", s) for s in range(1, 6)} | {("G_falls", s) for s in (1, 2, 4, 5)})
HELD_OUT_LIMIT = 1.5


def load(files=None) -> dict[str, list[dict]]:
    paths = [Path(f) for f in files] if files else [HERE / "results" / name for name in RESULTS]
    rows = [json.loads(x) for path in paths for x in open(path) if x.strip()]
    return {"design (replayed)": [r for r in rows if (r["scenario"], r["seed"]) in DESIGN],
            "fresh": [r for r in rows if (r["scenario"], r["seed"]) not in DESIGN]}


def counts(rows: list[dict]) -> dict:
    """(hits, cases) of every score of the table over ``rows``."""
    e_in = [v for r in rows for v in r["E_inside"].values()]
    alt = [a for r in rows for a in r["alternative"].values()]
    ratios = [(held_out_end(r, h["temperature_C"]), h["ratio_to_own_fit"]) for r in rows for h in r["held_out"]]
    mid = [x <= HELD_OUT_LIMIT for end, x in ratios if not end]
    end = [x <= HELD_OUT_LIMIT for end, x in ratios if end]
    slope_true = [abs(a["z"]) > a.get("q", 1.96) for a in alt if a["truth"] != 0]
    slope_false = [abs(a["z"]) > a.get("q", 1.96) for a in alt if a["truth"] == 0]
    made_arrhenius = [r["kinds"][n] == "arrhenius" for r in rows
                      for n, law in scenario_laws(r["scenario"]).items() if law.kind == "constant"]
    made_a = [r["kinds"]["a"] == "arrhenius" for r in rows if scenario_laws(r["scenario"])["a"].kind == "constant"]
    pair = lambda xs: (sum(xs), len(xs))  # noqa: E731
    return {"kinds": pair([r["kinds_ok"] for r in rows]), "E": pair(e_in), "alt": pair([a["inside"] for a in alt]),
            "mid": pair(mid), "end": pair(end), "slope_true": pair(slope_true), "slope_false": pair(slope_false),
            "made_arrhenius": pair(made_arrhenius), "made_a": pair(made_a)}


PARAMS = ("k_min_per_s", "a", "G_Pa", "m")
SHORT = {"k_min_per_s": "k_min", "a": "a", "G_Pa": "G", "m": "m"}


def by_plan(files=None) -> dict[str, list[dict]]:
    """The campaigns of ``files`` (default: the fresh ones of RESULTS and every
    results/campaign_plans_*.jsonl) grouped by plan, in the order first met."""
    if files:
        rows = [json.loads(x) for f in files for x in open(f) if x.strip()]
    else:
        rows = load()["fresh"] + [json.loads(x) for f in sorted((HERE / "results").glob("campaign_plans_*.jsonl"))
                                  for x in open(f) if x.strip()]
    out: dict[str, list[dict]] = {}
    for r in rows:
        if (r["scenario"], r["seed"]) in DESIGN and "temperatures_C" not in r:
            continue                      # the replayed design set of the current plan
        out.setdefault(row_plan(r), []).append(r)
    return out


def _half_widths(rows: list[dict], n: str) -> tuple[float | None, float | None]:
    """Median half-widths [kJ/mol] of n's E interval: all-Arrhenius GLS; joint fit where chosen."""
    import numpy as np
    alt = [0.5 * (r["alternative"][n]["ci95"][1] - r["alternative"][n]["ci95"][0]) / 1e3
           for r in rows if n in r.get("alternative", {})]
    joint = [0.5 * (ci[1] - ci[0]) / 1e3 for r in rows for ci in [r["E"][n][1]] if ci]
    med = lambda xs: float(np.median(xs)) if xs else None  # noqa: E731
    return med(alt), med(joint)


def plans_table(plans: dict[str, list[dict]]) -> None:
    """The per-plan markdown tables (module docstring)."""
    w = lambda k, n: "[{:.0f}, {:.0f}] %".format(*(100 * v for v in wilson(k, n)))  # noqa: E731
    pc = lambda k, n: f"{k}/{n} ({100 * k / n:.0f} %, {w(k, n)})" if n else "-"  # noqa: E731
    hw = lambda x: "-" if x is None else f"{x:.0f}"  # noqa: E731
    print("| plan (°C × specimens per temperature) | campaigns (seeds) | all four kinds right | true E inside joint 95 % "
          "| Arrhenius alternative holds the truth | held out inside ≤ 1.5× | ends ≤ 1.5× "
          "| median E half-width k_min / a / G / m, kJ/mol (joint k_min / a) |")
    print("|---|---|---|---|---|---|---|---|")
    for label, rows in plans.items():
        c = counts(rows)
        temps = rows[0].get("temperatures_C", [370, 385, 400])
        per = sum(n for _, n in rows[0].get("plan", ((5, 2), (25, 2), (60, 1), (125, 2))))
        seeds = sorted({r["seed"] for r in rows})
        alt = [_half_widths(rows, n)[0] for n in PARAMS]
        joint = [_half_widths(rows, n)[1] for n in PARAMS[:2]]
        rates = rows[0].get("plan", ((5, 2), (25, 2), (60, 1), (125, 2)))
        what = (f"{'/'.join(f'{t:g}' for t in temps)} × {per}" if "_r" not in label else
                f"{'/'.join(f'{t:g}' for t in temps)} × {per} ({', '.join(f'{r:g}×{n}' for r, n in rates)} mm/min)")
        print(f"| {what} | {len(rows)} ({seeds[0]}-{seeds[-1]}) "
              f"| {pc(*c['kinds'])} | {pc(*c['E'])} | {c['alt'][0]}/{c['alt'][1]} | {c['mid'][0]}/{c['mid'][1]} "
              f"| {c['end'][0]}/{c['end'][1]} | {' / '.join(map(hw, alt))} ({' / '.join(map(hw, joint))}) |")
    print("\nPer scenario (all four kinds right; true E inside joint 95 %) and per parameter (kind right):\n")
    scen = ("sample", "fast_kmin", "G_falls", "a_const")
    print("| plan | " + " | ".join(scen) + " | " + " | ".join(f"{SHORT[n]} kind right" for n in PARAMS) + " |")
    print("|---" * (1 + len(scen) + len(PARAMS)) + "|")
    for label, rows in plans.items():
        cells = []
        for sc in scen:
            sub = [r for r in rows if r["scenario"] == sc]
            c = counts(sub) if sub else None
            cells.append(f"{c['kinds'][0]}/{c['kinds'][1]}; {c['E'][0]}/{c['E'][1]}" if c else "-")
        for n in PARAMS:
            ok = [r["kinds"][n] == scenario_laws(r["scenario"])[n].kind for r in rows]
            cells.append(f"{sum(ok)}/{len(ok)}")
        print(f"| {label} | " + " | ".join(cells) + " |")
    for label, rows in plans.items():
        c = counts(rows)
        print(f"{label}: constant parameters made Arrhenius {c['made_arrhenius'][0]}/{c['made_arrhenius'][1]}; "
              f"true slopes significant in the all-Arrhenius GLS {c['slope_true'][0]}/{c['slope_true'][1]}; "
              f"false ones {c['slope_false'][0]}/{c['slope_false'][1]}")


POWER_RESULTS = ("campaign_power_370-385-400_x1.jsonl",)


def power_table(files=None) -> None:
    """The power study's table (module docstring)."""
    paths = [Path(f) for f in files] if files else [HERE / "results" / f for f in POWER_RESULTS]
    rows = [json.loads(x) for path in paths for x in open(path) if x.strip()]
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        base, changes = scenario_changes(r["scenario"])
        if len(changes) != 1:
            continue
        (n, e), = changes
        groups.setdefault((row_plan(r), base, n, e), []).append(r)
    w = lambda k, n: "[{:.0f}, {:.0f}]".format(*(100 * v for v in wilson(k, n)))  # noqa: E731
    pc = lambda xs: f"{sum(xs)}/{len(xs)} {w(sum(xs), len(xs))}" if xs else "-"  # noqa: E731
    print("| plan | base | parameter | true E, kJ/mol | campaigns (seeds) | its kind right [Wilson 95 %] "
          "| all four kinds right | true E inside joint 95 % | all-Arrhenius slope significant "
          "| alternative holds the truth | median alternative E ± half-width, kJ/mol |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    import numpy as np
    for (plan, base, n, e), rs in sorted(groups.items()):
        truth = scenario_laws(rs[0]["scenario"])[n].kind
        kind_ok = [r["kinds"][n] == truth for r in rs]
        e_in = [r["E_inside"][n] for r in rs if n in r["E_inside"]]
        alt = [r["alternative"][n] for r in rs if n in r["alternative"]]
        sig = [abs(a["z"]) > a.get("q", 1.96) for a in alt]
        E_alt = np.median([a["E"] for a in alt]) / 1e3 if alt else float("nan")
        hw = np.median([0.5 * (a["ci95"][1] - a["ci95"][0]) for a in alt]) / 1e3 if alt else float("nan")
        seeds = sorted(r["seed"] for r in rs)
        print(f"| {plan} | {base} | {SHORT[n]} | {e:g} | {len(rs)} ({seeds[0]}-{seeds[-1]}) | {pc(kind_ok)} "
              f"| {pc([r['kinds_ok'] for r in rs])} | {pc(e_in) if e > 0 else '-'} | {pc(sig)} "
              f"| {pc([a['inside'] for a in alt])} | {E_alt:.0f} ± {hw:.0f} |")


def main() -> None:
    if sys.argv[1:2] == ["--power"]:
        power_table(sys.argv[2:])
        return
    if sys.argv[1:2] == ["--plans"]:
        plans_table(by_plan(sys.argv[2:]))
        return
    sets = load(sys.argv[1:])
    w = lambda k, n: "[{:.0f}, {:.0f}] %".format(*(100 * v for v in wilson(k, n)))  # noqa: E731
    f = lambda c: f"{c[0]}/{c[1]}"  # noqa: E731
    print("| set | scenario | campaigns | all four kinds right | true E inside joint 95 % | Arrhenius alternative "
          "holds the truth | held out 385 °C ≤ 1.5× | 370/400 °C ≤ 1.5× |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rows in sets.items():
        for sc in ("sample", "fast_kmin", "G_falls", "a_const", None):
            sub = [r for r in rows if sc is None or r["scenario"] == sc]
            if sub:
                c = counts(sub)
                print(f"| {name} | {sc or '**all**'} | {len(sub)} | {c['kinds'][0]} | {f(c['E'])} | {f(c['alt'])} "
                      f"| {f(c['mid'])} | {f(c['end'])} |")
    for name, rows in list(sets.items()) + [("both", sets["design (replayed)"] + sets["fresh"])]:
        c = counts(rows)
        print(name, "kinds", *c["kinds"], w(*c["kinds"]), "E", *c["E"], w(*c["E"]), "alt", *c["alt"], w(*c["alt"]),
              "slope sig true", *c["slope_true"], "false", *c["slope_false"], w(*c["slope_false"]),
              "mid", *c["mid"], "end", *c["end"])
    for name, rows in sets.items():
        c = counts(rows)
        print(name, "constant params made Arrhenius:", *c["made_arrhenius"][:1], "of", c["made_arrhenius"][1],
              "(a in a_const:", c["made_a"][0], ")")


if __name__ == "__main__":
    main()

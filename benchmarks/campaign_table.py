"""The README's campaign table from bench_campaign.py --coverage result files (JSON lines).

    python benchmarks/campaign_table.py [FILE.jsonl ...]    # default: the two RESULTS files

Design set: the campaigns whose per-condition fits were kept and replayed while the law rules
were settled (:data:`DESIGN`); fresh: every other campaign of the two files. The true kinds
are bench_campaign's SCENARIOS.
"""
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_campaign import SCENARIOS  # noqa: E402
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
    ratios = [(h["temperature_C"], h["ratio_to_own_fit"]) for r in rows for h in r["held_out"]]
    mid = [x <= HELD_OUT_LIMIT for t, x in ratios if t == 385]
    end = [x <= HELD_OUT_LIMIT for t, x in ratios if t != 385]
    slope_true = [abs(a["z"]) > a.get("q", 1.96) for a in alt if a["truth"] != 0]
    slope_false = [abs(a["z"]) > a.get("q", 1.96) for a in alt if a["truth"] == 0]
    made_arrhenius = [r["kinds"][n] == "arrhenius" for r in rows
                      for n, law in SCENARIOS[r["scenario"]].items() if law.kind == "constant"]
    made_a = [r["kinds"]["a"] == "arrhenius" for r in rows if SCENARIOS[r["scenario"]]["a"].kind == "constant"]
    pair = lambda xs: (sum(xs), len(xs))  # noqa: E731
    return {"kinds": pair([r["kinds_ok"] for r in rows]), "E": pair(e_in), "alt": pair([a["inside"] for a in alt]),
            "mid": pair(mid), "end": pair(end), "slope_true": pair(slope_true), "slope_false": pair(slope_false),
            "made_arrhenius": pair(made_arrhenius), "made_a": pair(made_a)}


def main() -> None:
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

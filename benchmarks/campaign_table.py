"""The README's campaign table from bench_campaign.py --coverage result files (JSON lines).

    python benchmarks/campaign_table.py

Design set: the campaigns whose per-condition fits were kept and replayed while the law rules
were settled (seeds below); fresh: every other campaign of the two files.
"""
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_fit import wilson
kept = {("sample", s) for s in range(1, 9)} | {("fast_kmin", s) for s in range(1, 6)} | {("a_const", s) for s in range(1, 6)} | {("G_falls", s) for s in (1, 2, 4, 5)}
rep = [json.loads(x) for x in open(HERE / "results" / "campaign_coverage_seeds1-8.jsonl")]
fresh = [json.loads(x) for x in open(HERE / "results" / "campaign_coverage_seeds11-18.jsonl")]
sets = {"design (replayed)": [r for r in rep if (r["scenario"], r["seed"]) in kept],
        "fresh": [r for r in rep if (r["scenario"], r["seed"]) not in kept] + fresh}
def agg(rs):
    k = sum(r["kinds_ok"] for r in rs)
    ei = [v for r in rs for v in r["E_inside"].values()]
    alt = [a for r in rs for a in r["alternative"].values()]
    mid = [h["ratio_to_own_fit"] for r in rs for h in r["held_out"] if h["temperature_C"] == 385]
    end = [h["ratio_to_own_fit"] for r in rs for h in r["held_out"] if h["temperature_C"] != 385]
    fa = [a for a in alt if a["truth"] == 0]; ta = [a for a in alt if a["truth"] != 0]
    return dict(n=len(rs), kinds=k, ein=sum(ei), en=len(ei), alt=sum(a["inside"] for a in alt), altn=len(alt),
                mid=sum(x <= 1.5 for x in mid), midn=len(mid), end=sum(x <= 1.5 for x in end), endn=len(end),
                sig=sum(abs(a["z"]) > 1.96 for a in ta), sign=len(ta), fsig=sum(abs(a["z"]) > 1.96 for a in fa), fn=len(fa))
w = lambda k, n: "[{:.0f}, {:.0f}] %".format(*(100 * v for v in wilson(k, n)))
print("| set | scenario | campaigns | all four kinds right | true E inside joint 95 % | Arrhenius alternative holds the truth | held out 385 °C ≤ 1.5× | 370/400 °C ≤ 1.5× |")
print("|---|---|---|---|---|---|---|---|")
for name, rs in sets.items():
    for sc in ("sample", "fast_kmin", "G_falls", "a_const", None):
        sub = [r for r in rs if sc is None or r["scenario"] == sc]
        if not sub: continue
        a = agg(sub)
        lab = sc or "**all**"
        print(f"| {name} | {lab} | {a['n']} | {a['kinds']} | {a['ein']}/{a['en']} | {a['alt']}/{a['altn']} | {a['mid']}/{a['midn']} | {a['end']}/{a['endn']} |")
allr = sets["design (replayed)"] + sets["fresh"]
for name, rs in list(sets.items()) + [("both", allr)]:
    a = agg(rs)
    print(name, "kinds", a["kinds"], a["n"], w(a["kinds"], a["n"]), "E", a["ein"], a["en"], w(a["ein"], a["en"]), "alt", a["alt"], a["altn"], w(a["alt"], a["altn"]),
          "slope sig true", a["sig"], a["sign"], "false", a["fsig"], a["fn"], w(a["fsig"], a["fn"]), "mid", a["mid"], a["midn"], "end", a["end"], a["endn"])
for name, rs in sets.items():
    fals = sum(1 for r in rs for n, k in r["kinds"].items() if k == "arrhenius" and n in ("G_Pa", "m") and not (r["scenario"] == "G_falls" and n == "G_Pa"))
    fa_a = sum(1 for r in rs if r["scenario"] == "a_const" and r["kinds"]["a"] == "arrhenius")
    nconst = sum(2 if r["scenario"] != "G_falls" else 1 for r in rs) + sum(1 for r in rs if r["scenario"] == "a_const")
    print(name, "constant params made Arrhenius:", fals + fa_a, "of", nconst, "(a in a_const:", fa_a, ")")

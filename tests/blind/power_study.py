"""Power and false alarms of `plyfit diagnose` on the independent generator (slow: hours).

    nice -n 15 python tests/blind/power_study.py --out power.jsonl          # run (resumable)
    python tests/blind/power_study.py --summarise power.jsonl                # the tables

One diagnosis per line of ``--out`` (JSON), appended as soon as it is done, so a stopped run
loses nothing and a restart skips what is there. Order: the clean series first (false
alarms), then every catalogue effect at every size before any effect gets its next seed, so a
partial run already gives every curve a point per size.

* False alarms: :data:`N_CLEAN` clean series (seeds 1000+), noise families AR(1)+white and
  AR(2)+white+quantisation alternating, h(x) fibre-gap and log-normal, with and without
  samples before motion, one in four C/LM-PAEK. A false alarm is any verdict other than
  ``no_mismatch`` or any finding. Wilson 95 % intervals.
* Detection: each catalogue effect at the relative sizes :data:`SIZES` of the generator's
  ``SIZE_RANGES`` (geometric between the ends) x :data:`N_SEEDS` seeds (seeds 2000+), noise
  and h(x) families varied with the seed. Right = :func:`tests.blind.run_blind.verdict_ok`.
  The size detected 80 % of the time is interpolated linearly in the relative size.
  The baseline RMSE relative to the clean series' median says how large the misfit is that a
  refit of G, k_min, a, m leaves.
* Another test plan (``--plan 10x2,50x2,100x2 --travel 4``): every series is made on it
  instead of the generator's (5 mm/min x3, 25 x3, 40 x1, 60 x1, 125 x3 over 5 mm), to see
  whether the rules hold on plans they were not designed on. Use a separate ``--out`` file.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from scipy import stats as _stats

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.blind.generator import CATALOGUE, SIZE_RANGES, SeriesSpec, size_at  # noqa: E402
from tests.blind.run_blind import diagnose_spec, on_plan, parse_plan, verdict_ok  # noqa: E402

N_CLEAN = 24
SIZES = (0.1, 0.3, 0.5, 0.7, 0.9)
N_SEEDS = 4


def clean_specs(n: int = N_CLEAN) -> list[SeriesSpec]:
    out = []
    for k in range(n):
        out.append(SeriesSpec(seed=1000 + k, noise=("ar1", "ar2")[k % 2], hx=("fibre_gap", "lognormal")[(k // 2) % 2],
                              pre_motion=(k // 4) % 2 == 0, material="C/LM-PAEK" if k % 4 == 3 else "C/PEEK"))
    return out


def effect_specs() -> list[tuple[str, float, SeriesSpec]]:
    out = []
    for j in range(N_SEEDS):
        for u in SIZES:
            for i, eff in enumerate(CATALOGUE):
                seed = 2000 + 100 * j + 10 * SIZES.index(u) + i
                out.append((eff, u, SeriesSpec(seed=seed, effects={eff: size_at(eff, u)},
                                               noise=("ar1", "ar2")[(j + i) % 2],
                                               hx=("fibre_gap", "lognormal")[(j // 2 + i) % 2],
                                               pre_motion=(j + i // 2) % 2 == 0)))
    return out


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score 95 % interval of a proportion k/n (scipy's binomtest; (0, 1) for n = 0)."""
    if n == 0:
        return (0.0, 1.0)
    ci = _stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def run(out: Path, workers: int, limit: int | None, tag: str | None = None, only: str | None = None,
        n_clean: int = N_CLEAN, plan: tuple | None = None, travel_mm: float | None = None) -> None:
    done = set()
    if out.exists():
        done = {json.loads(line)["label"] for line in out.read_text().splitlines() if line.strip()}
    jobs = [("clean", None, s) for s in clean_specs(n_clean)] + effect_specs()
    if only:
        jobs = [j for j in jobs if j[0] in only.split(",")]
    n = 0
    for eff, u, spec in jobs:
        if spec.label() in done:
            continue
        spec = on_plan(spec, plan, travel_mm)
        r = diagnose_spec(spec, workers=workers)
        r["ok"], r["rule"] = verdict_ok(r)
        r["effect"], r["relative_size"] = eff, u
        if tag:
            r["code"] = tag
        with out.open("a") as fh:
            fh.write(json.dumps(r) + "\n")
        print(f"{spec.label():60s} {'ok' if r['ok'] else 'NO'} {r['verdict']:12s} {r['findings']} "
              f"({r['seconds']:.0f} s)", flush=True)
        n += 1
        if limit and n >= limit:
            break


def summarise(path: Path) -> str:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    lines = []
    clean = [r for r in rows if r["effect"] == "clean"]
    med_rmse = sorted(r["baseline_rmse_kPa"] for r in clean)[len(clean) // 2] if clean else float("nan")
    lines.append("False alarms (clean series: any verdict but no_mismatch, or any finding)")
    lines.append("")
    lines.append("| series | n | false alarms | rate | Wilson 95 % |")
    lines.append("|---|---|---|---|---|")
    for name, sel in (("AR(1)+white", [r for r in clean if r["noise"] == "ar1"]),
                      ("AR(2)+white, quantised", [r for r in clean if r["noise"] == "ar2"]),
                      ("all", clean)):
        k = sum(not r["ok"] for r in sel)
        lo, hi = wilson(k, len(sel))
        rate = f"{100 * k / len(sel):.0f} %" if sel else "-"
        lines.append(f"| {name} | {len(sel)} | {k} | {rate} | [{100 * lo:.0f} %, {100 * hi:.0f} %] |")
    wrong = [f"{r['label']}: {r['verdict']} {r['findings']}" for r in clean if not r["ok"]]
    if wrong:
        lines.append("")
        lines.append("False alarms: " + "; ".join(wrong))
    lines.append("")
    lines.append(f"Detection (share diagnosed right per relative size {', '.join(map(str, SIZES))}; "
                 f"baseline RMSE / clean median {med_rmse:.2f} kPa in brackets)")
    lines.append("")
    lines.append("| effect | parameter range | " + " | ".join(f"u={u}" for u in SIZES) + " | 80 % at |")
    lines.append("|---|---|" + "---|" * len(SIZES) + "---|")
    for eff in CATALOGUE:
        cells, shares = [], []
        for u in SIZES:
            sel = [r for r in rows if r["effect"] == eff and abs(r["relative_size"] - u) < 1e-9]
            if not sel:
                cells.append("-")
                shares.append(None)
                continue
            k = sum(r["ok"] for r in sel)
            ratio = sum(r["baseline_rmse_kPa"] for r in sel) / len(sel) / med_rmse
            cells.append(f"{k}/{len(sel)} ({ratio:.1f}x)")
            shares.append(k / len(sel))
        at = _size_at_80(shares)
        rng = ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in SIZE_RANGES[eff].items())
        at_txt = "not reached" if at is None else ", ".join(f"{k} {v:.3g}" for k, v in size_at(eff, at).items())
        if at is not None and at == SIZES[0]:
            at_txt = "≤ " + at_txt   # already at the smallest size tried
        lines.append(f"| {eff} | {rng} | " + " | ".join(cells) + f" | {at_txt} |")
    lines.append("")
    lines.extend(_misses_table(rows, clean))
    lines.append(f"{len(rows)} diagnoses; slowest {max(r['seconds'] for r in rows):.0f} s, "
                 f"median {sorted(r['seconds'] for r in rows)[len(rows) // 2]:.0f} s")
    return "\n".join(lines)


def _misses_table(rows: list[dict], clean: list[dict]) -> list[str]:
    """Per effect: the series whose baseline misfit is clearly above noise (baseline RMSE >= 1.3x
    the median of the clean series of the same noise family: the issue's criterion) and how
    many of them were right; and every miss by kind: nothing flagged (no_mismatch), flagged but
    no effect accepted (unexplained), a wrong name, a not_identifiable without a name."""
    med = {}
    for fam in ("ar1", "ar2"):
        xs = sorted(r["baseline_rmse_kPa"] for r in clean if r["noise"] == fam)
        med[fam] = xs[len(xs) // 2] if xs else float("nan")
    out = ["Misses by kind, and detection where the misfit is clearly above noise (baseline RMSE >= 1.3x "
           "the clean median of the same noise family)", "",
           "| effect | series | right | RMSE >= 1.3x: right | missed: no_mismatch | unexplained | wrong name | other |",
           "|---|---|---|---|---|---|---|---|"]
    for eff in CATALOGUE:
        sel = [r for r in rows if r["effect"] == eff]
        if not sel:
            continue
        big = [r for r in sel if r["baseline_rmse_kPa"] >= 1.3 * med[r["noise"]]]
        miss = [r for r in sel if not r["ok"]]
        kinds = {"no_mismatch": 0, "unexplained": 0, "wrong": 0, "other": 0}
        for r in miss:
            if r["verdict"] == "no_mismatch":
                kinds["no_mismatch"] += 1
            elif r["verdict"] == "unexplained" and not r["findings"]:
                kinds["unexplained"] += 1
            elif r["findings"]:
                kinds["wrong"] += 1
            else:
                kinds["other"] += 1
        out.append(f"| {eff} | {len(sel)} | {sum(r['ok'] for r in sel)} | "
                   f"{sum(r['ok'] for r in big)}/{len(big)} | {kinds['no_mismatch']} | {kinds['unexplained']} | "
                   f"{kinds['wrong']} | {kinds['other']} |")
    out.append("")
    return out


def _size_at_80(shares) -> float | None:
    pts = [(u, s) for u, s in zip(SIZES, shares) if s is not None]
    for (u0, s0), (u1, s1) in zip(pts, pts[1:]):
        if s0 < 0.8 <= s1:
            return u0 + (0.8 - s0) * (u1 - u0) / (s1 - s0)
    if pts and pts[0][1] >= 0.8:
        return pts[0][0]
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="power.jsonl", help="results, one JSON line per diagnosis (appended)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--limit", type=int, default=None, help="stop after this many new diagnoses")
    ap.add_argument("--summarise", default=None, help="print the tables of a results file and exit")
    ap.add_argument("--only", default=None, help="comma-separated: 'clean' and/or effect names (default all)")
    ap.add_argument("--tag", default=None, help="recorded in every line (e.g. the commit of the code)")
    ap.add_argument("--clean", type=int, default=N_CLEAN,
                    help=f"clean series for the false-alarm rate (default {N_CLEAN}; seeds 1000+)")
    ap.add_argument("--plan", default=None,
                    help="another test plan for every series, e.g. 10x2,50x2,100x2 (rate mm/min x replicates)")
    ap.add_argument("--travel", type=float, default=None, help="another travel in mm for every series")
    a = ap.parse_args(argv)
    if a.summarise:
        print(summarise(Path(a.summarise)))
        return 0
    run(Path(a.out), a.workers, a.limit, a.tag, a.only, a.clean,
        parse_plan(a.plan) if a.plan else None, a.travel)
    print(summarise(Path(a.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

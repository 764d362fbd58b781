"""Speed of `plyfit fit` (issue 3, section 7) and calibration of its intervals.

    python benchmarks/bench_fit.py                   # sample_data/c_peek, ~30-60 s in all
    python benchmarks/bench_fit.py --data sample_data/c_lmpaek --card configs/c_lmpaek.yaml
    python benchmarks/bench_fit.py --coverage 40     # interval coverage on synthetic data (~1 min)

What it measures on the 11 SYNTHETIC sample curves (5, 25, 125 mm/min x 3, 40 and 60 x 1,
5 mm of travel), four free parameters, seed 0, default settings:

1. The multi-start fit with its Jacobian-based uncertainty (``fit(..., profiles=False,
   leave_one_rate_out=False)``): wall time and model evaluations per part. Target <= 5 s.
2. The whole default fit as ``plyfit fit`` runs it (profiles and leave-one-rate-out),
   in-process, plus writing the outputs and plots: wall time and evaluations per part.
3. ``plyfit fit`` end to end as a user runs it (a subprocess: start-up, loading, plots).
4. The reference: ONE run of the paper's own per-segment scheme (plain Python, RK4 with
   dt = 0.01 s, every segment of the 1000-point h(x), every curve) over the same curves,
   timed on ``--naive-segments`` segments and extrapolated linearly (its cost per segment
   does not depend on h) -- the function of benchmarks/bench_model.py. Target: (2) in less
   than half of it.

"Model evaluations" count parameter sets integrated; "integrate calls" count calls of
plyfit.physics.model.integrate (several parameter sets are stacked into one call, see
plyfit/fit/batch.py). Timings are wall clock on a shared machine: compare figures of one run.

``--coverage-blind N``: coverage of the 95 % Wald intervals of several covariance estimators
(benchmarks/fit_estimators.py: plyfit's before and after the leverage correction, cluster-
robust CR1-CR3) on the SAME fits of series from the INDEPENDENT generator
(benchmarks/independent_data.py: no plyfit code; 2 % specimen scatter of G and of the stress
level, AR(1) + white force noise; all specimens of a series share one fibre-gap h(x), which the
fit is given, so the model is exact up to specimen scatter and noise), seeds 0..N-1, for the
designs ``--designs`` (default ``lone``: 5, 25, 125 mm/min x 3 and 40, 60 x 1, the sample's
plan; ``replicated``: 5, 25, 125 x 3 and 40, 60 x 2; ``lone500``: 5, 25, 125 x 3 and
500 x 1). Fit: ``n_starts=0`` (from the card's values), no profiles, no leave-one-rate-out.
Each fit is appended to ``--results`` (JSON lines; a rerun skips what is there) and the
summary (hits with Wilson 95 % intervals, mean width ratios to the old estimator) is printed.

``--coverage N``: N synthetic data sets (the card's parameters, white 0.5 kPa + AR(1)
0.5 kPa with rho = 0.98 per sample, full h(x), seeds 100..), each fitted with Wald intervals
(``--coverage-profiles`` for profile intervals, slower); prints how often each 95 % interval
holds the truth.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats as _stats

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))

import plyfit  # noqa: E402
from plyfit.fit.engine import BasePredictor, fit  # noqa: E402
from plyfit.io.loaders import load_recordings  # noqa: E402


def parts_table(result) -> str:
    rows = [f"    {'part':<20}{'seconds':>9}{'evaluations':>13}{'integrate calls':>17}"]
    for k, v in result.parts.items():
        rows.append(f"    {k:<20}{v['seconds']:>9.2f}{v['evaluations']:>13d}{v['integrate_calls']:>17d}")
    tot_e = sum(v["evaluations"] for v in result.parts.values())
    tot_c = sum(v["integrate_calls"] for v in result.parts.values())
    rows.append(f"    {'total (fit())':<20}{result.seconds:>9.2f}{tot_e:>13d}{tot_c:>17d}")
    return "\n".join(rows)


def coverage(card, n: int, profiles: bool) -> None:
    from test_fit_synth import synthetic_recordings
    truth = card.parameters.as_dict()
    hits = {k: 0 for k in truth}
    errs = {k: [] for k in truth}
    t0 = time.perf_counter()
    for k in range(n):
        recs = synthetic_recordings(card, card.parameters, white_kPa=0.5, ar_kPa=0.5, rho=0.98, seed=100 + k)
        r = fit(BasePredictor(card, recs), n_starts=0, profiles=profiles, leave_one_rate_out=False)
        for name in truth:
            lo, hi = r.ci95[name]
            hits[name] += lo <= truth[name] <= hi
            errs[name].append(r.values[name] / truth[name] - 1)
    print(f"\n== coverage of the 95 % {'profile' if profiles else 'Wald'} intervals on {n} synthetic data sets "
          f"({time.perf_counter() - t0:.0f} s)")
    for name in truth:
        print(f"    {name:<13} {100 * hits[name] / n:5.1f} %   rms error {100 * np.sqrt(np.mean(np.square(errs[name]))):.2f} %")


BLIND_DESIGNS = {
    "lone": ((5.0, 3), (25.0, 3), (40.0, 1), (60.0, 1), (125.0, 3)),
    "replicated": ((5.0, 3), (25.0, 3), (40.0, 2), (60.0, 2), (125.0, 3)),
    "lone500": ((5.0, 3), (25.0, 3), (125.0, 3), (500.0, 1)),
}
#  "<design>-own": the same plan, every specimen its own h(x), the card the family's pooled h(x)
NAMES = ("G_Pa", "k_min_per_s", "a", "m")


def blind_fit(card, design: str, seed: int) -> dict:
    """One series from the independent generator, fitted; every estimator's se (module docstring)."""
    import json  # noqa: F401
    import independent_data as ind
    from fit_estimators import estimators
    from plyfit.fit.uncertainty import t_quantile
    plan_name, _, own = design.partition("-")
    files, truth = ind.series_files(seed, BLIND_DESIGNS[plan_name], hx="own_pooled" if own else "shared", tag=7)
    c2 = ind.card_with_interlayer(card, truth["h_um"])
    with tempfile.TemporaryDirectory() as d:
        recs = ind.load(ind.write(Path(d), files), c2)
    r = fit(BasePredictor(c2, recs), n_starts=0, profiles=False, leave_one_rate_out=False)
    prob = r.problem
    J, rw = r.jacobian, r.weighted_residuals
    f = prob.w * prob.measured - rw
    est = estimators(J, rw, prob.owner, f)
    if os.environ.get("PLYFIT_BENCH_KEEP"):   # the fit's J, r, f for estimators tried later
        keep = Path(os.environ["PLYFIT_BENCH_KEEP"])
        keep.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(keep / f"{design}_{seed}.npz", J=J, r=rw, f=f, owner=prob.owner, x=r.x,
                            x_true=[prob.free_specs[j].to_x(truth[n]) for j, n in enumerate(prob.free)],
                            n_eff=r.n_eff)
    q = t_quantile(r.n_eff, prob.p)
    x_true = [prob.free_specs[j].to_x(truth[n]) for j, n in enumerate(prob.free)]
    rec = {"design": design, "seed": seed, "converged": bool(r.converged), "q": q, "n_eff": r.n_eff,
           "free": list(prob.free), "x_hat": [float(v) for v in r.x], "x_true": [float(v) for v in x_true],
           "se_x": {k: [float(v) for v in np.sqrt(np.maximum(np.diag(c), 0))] for k, c in est.items()
                    if not k.startswith("_")},
           "se_x_plyfit": [float(v) for v in np.sqrt(np.maximum(np.diag(r.covariance_x), 0))],
           "phi": [float(v) for v in est["_phi"]], "sigma_level": float(est["_sigma_level"][0]),
           "rates": [float(rc.rate_mm_min) for rc in recs]}
    return rec


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score 95 % interval of a proportion k/n (scipy's binomtest; (0, 1) for n = 0)."""
    if n == 0:
        return (0.0, 1.0)
    ci = _stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def blind_summary(records: list[dict], base: str = "iact") -> str:
    lines = []
    for design in dict.fromkeys(r["design"] for r in records):
        rs = [r for r in records if r["design"] == design and r["converged"]]
        if not rs:
            continue
        lines.append(f"\n== design {design}: {BLIND_DESIGNS.get(design.split('-')[0])}"
                     f"{' (own h(x) per specimen)' if '-own' in design else ''}; {len(rs)} series "
                     f"(seeds {min(r['seed'] for r in rs)}..{max(r['seed'] for r in rs)})")
        lines.append(f"    {'estimator':<14}" + "".join(f"{n:>26}" for n in rs[0]["free"]))
        for est in rs[0]["se_x"]:
            row = f"    {est:<14}"
            for j, n in enumerate(rs[0]["free"]):
                hits = sum(abs(r["x_hat"][j] - r["x_true"][j]) <= r["q"] * r["se_x"][est][j] for r in rs)
                lo, hi = wilson(hits, len(rs))
                ratio = float(np.mean([r["se_x"][est][j] / r["se_x"][base][j] for r in rs]))
                row += f"   {hits:>2}/{len(rs)} [{100 * lo:3.0f},{100 * hi:3.0f}] x{ratio:4.2f}"
            lines.append(row)
        z = np.array([[(r["x_hat"][j] - r["x_true"][j]) for j in range(len(r["free"]))] for r in rs])
        lines.append("    actual s.d. of x_hat - x_true / mean se(" + base + "): " + ", ".join(
            f"{n} {np.sqrt(np.mean(z[:, j] ** 2)) / np.mean([r['se_x'][base][j] for r in rs]):.2f}"
            for j, n in enumerate(rs[0]["free"])))
    lines.append("    (hits/series [Wilson 95 % interval of the coverage, %] x mean se ratio to " + base + ")")
    return "\n".join(lines)


def coverage_blind(card, n: int, designs: list[str], results: Path) -> None:
    import json
    results.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    records = []
    if results.exists():
        for line in results.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                records.append(rec)
                done.add((rec["design"], rec["seed"]))
    t0 = time.perf_counter()
    for design in designs:
        for seed in range(n):
            if (design, seed) in done:
                continue
            rec = blind_fit(card, design, seed)
            records.append(rec)
            with results.open("a") as fh:
                fh.write(json.dumps(rec) + "\n")
            print(f"{design} seed {seed}: {time.perf_counter() - t0:.0f} s", flush=True)
    print(blind_summary([r for r in records if r["design"] in designs and r["seed"] < n]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--card", default=str(ROOT / "configs" / "c_peek.yaml"))
    ap.add_argument("--data", default=str(ROOT / "sample_data" / "c_peek"))
    ap.add_argument("--naive-segments", type=int, default=10,
                    help="segments of the naive reference's timed subset (extrapolated linearly)")
    ap.add_argument("--skip-naive", action="store_true")
    ap.add_argument("--skip-cli", action="store_true")
    ap.add_argument("--coverage", type=int, default=0, help="run the coverage experiment with N data sets")
    ap.add_argument("--coverage-profiles", action="store_true")
    ap.add_argument("--coverage-blind", type=int, default=0,
                    help="coverage of the covariance estimators on N series per design from the independent generator")
    ap.add_argument("--designs", default="lone,replicated,lone500")
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "fit_coverage_blind.jsonl"))
    args = ap.parse_args(argv)

    card = plyfit.load_card(args.card)
    files = sorted(str(p) for p in Path(args.data).glob("*.csv"))
    print(f"plyfit {plyfit.__version__}, Python {platform.python_version()}, numpy {np.__version__}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    if args.coverage:
        coverage(card, args.coverage, args.coverage_profiles)
        return 0
    if args.coverage_blind:
        coverage_blind(card, args.coverage_blind, args.designs.split(","), Path(args.results))
        return 0
    recs = load_recordings(files, card=card)
    rates = [r.rate_mm_min for r in recs]
    print(f"card {args.card}; {len(recs)} recordings in {args.data} at "
          f"{', '.join(f'{x:g}' for x in sorted(set(rates)))} mm/min "
          f"({sum(r.n_points for r in recs)} samples); free G, k_min, a, m; seed 0; 48 adaptive segments; "
          f"160-bin grid")

    print("\n== 1. multi-start fit with Jacobian uncertainty (target <= 5 s)")
    t0 = time.perf_counter()
    r1 = fit(BasePredictor(card, recs), seed=0, profiles=False, leave_one_rate_out=False)
    t1 = time.perf_counter() - t0
    print(parts_table(r1))
    print(f"    wall time {t1:.2f} s; converged {r1.converged}; RMSE {r1.rmse_kPa:.3f} kPa; "
          + ", ".join(f"{k} {v:.4g}" for k, v in r1.values.items()))

    print("\n== 2. whole default fit (profiles + leave-one-rate-out) and outputs, in-process")
    from plyfit.fit.outputs import write_fit_outputs
    t0 = time.perf_counter()
    pred = BasePredictor(card, recs)
    r2 = fit(pred, seed=0)
    t_fit = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t_w = time.perf_counter()
        write_fit_outputs(Path(tmp), r2, pred, card_path=args.card, command="bench")
        t_write = time.perf_counter() - t_w
    t2 = time.perf_counter() - t0
    print(parts_table(r2))
    print(f"    writing outputs and plots {t_write:.2f} s; wall time {t2:.2f} s")
    for n in r2.free:
        lo, hi = r2.ci95[n]
        print(f"    {n:<13} {r2.values[n]:10.4g}  95 % [{lo:.4g}, {hi:.4g}]  n_eff {r2.n_eff_parameters[n]:.1f}")
    print("    leave-one-rate-out RMSE [kPa]: " + ", ".join(
        f"{row['rate_mm_min']:g}: {row['rmse_kPa']:.2f} (in fit {row['rmse_kPa_in_joint_fit']:.2f})"
        for row in r2.leave_one_rate_out))

    t3 = None
    if not args.skip_cli:
        print("\n== 3. `plyfit fit CARD DATA/*.csv --out DIR` end to end (subprocess)")
        exe = Path(sys.executable).with_name("plyfit")
        cmd = [str(exe) if exe.exists() else sys.executable, *([] if exe.exists() else ["-m", "plyfit"]),
               "fit", args.card, *files, "--out", "", "--quiet"]
        with tempfile.TemporaryDirectory() as tmp:
            cmd[cmd.index("")] = str(Path(tmp) / "fit")
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            t3 = time.perf_counter() - t0
        print(f"    exit code {proc.returncode}; wall time {t3:.2f} s")

    if not args.skip_naive:
        from bench_model import naive_reference
        print("\n== 4. reference: the paper's per-segment scheme (RK4, dt = 0.01 s), one run over the curves")
        full = card.interlayer_full.sorted()
        k = max(1, min(args.naive_segments, full.n_segments))
        idx = np.unique(np.linspace(0, full.n_segments - 1, k).round().astype(int))
        travel = float(np.median([r.displacement_mm[-1] for r in recs]))
        t0 = time.perf_counter()
        naive_reference(card, [float(x) for x in full.h_m[idx]], [1.0 / idx.size] * idx.size, rates, travel)
        t_sub = time.perf_counter() - t0
        t_naive = t_sub * full.n_segments / idx.size
        print(f"    {idx.size} of {full.n_segments} segments, {len(rates)} curves to {travel:.2f} mm: "
              f"{t_sub:.2f} s -> extrapolated {t_naive:.1f} s")
        print(f"\n== summary: multi-start + Jacobian {t1:.1f} s (target <= 5 s); whole default fit "
              f"{t2:.1f} s in-process" + (f", {t3:.1f} s as a command" if t3 else "")
              + f"; half of one naive run = {0.5 * t_naive:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

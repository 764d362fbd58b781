"""Size and power of `plyfit campaign`'s kind rules on exact GLS draws, and what the kept campaigns say.

    nice -n 15 python benchmarks/bench_kind_rule.py --by-dof      # ~2 min; benchmarks/results/kind_rule_mc.txt
    nice -n 15 python benchmarks/bench_kind_rule.py --draws 40 --seed 1 --kept /tmp/c2/keep /tmp/s18/keep_fresh

The kept fits are not in the repository: ``PLYFIT_BENCH_KEEP=DIR python
benchmarks/bench_campaign.py --coverage N`` writes them (about 2 min a campaign).

Setup. The conditions' covariances Sigma (statistical + interlayer bootstrap at the campaign's
tau2, as :func:`plyfit.campaign.laws.stacked_covariance` builds them), the informative entries
and the abscissae x_c = 1/T_c - 1/T_ref are taken from the per-condition fits kept by
``PLYFIT_BENCH_KEEP`` (benchmarks/bench_campaign.py: files <scenario>_<seed>.pkl, 370/385/400 C,
independent generator). Each draw replaces the conditions' ln(G, k_min, a, m) by

    theta ~ N(alpha + beta x_c, c^2 Sigma)        (exact: a GLS world with Sigma known up to c)

with alpha = ln of the scenario's values at T_ref and beta = -E/R of the scenario's laws
(bench_campaign.SCENARIOS: the campaign's own scenario, "scenario truth"), or beta = 0 for
every parameter ("all constant"); c in --scales. The kinds are then chosen by
:func:`plyfit.campaign.laws.select_kinds` (the package's elimination, a tested at its pivot
velocity, the k_min-a joint rule) under each rule of --rules:

* ``inflate``: Sigma as given, inflated by the Birge ratio B = sqrt(chi2/dof) of the GLS in
  use when B > 1; |z| against 1.96, the pair's Wald chi2 against chi2_2 5.99;
* ``birge``: Sigma scaled by B^2 of the GLS in use in both directions, |t| against Student-t
  on that GLS's dof, the pair's Wald chi2 against 2 F(2, dof) (exact under "Sigma known up to
  a scale" whatever the scale: the residuals of a model that holds the truth are independent
  of its slopes); 1.96 / 5.99 with Sigma as given when dof = 0;
* ``birge_full``: the same with the scale and dof of the all-Arrhenius GLS at every step;
* ``inflate_t``: ``inflate``, but a slope whose GLS inflated (B > 1) is judged against
  Student-t on that GLS's dof (2 F(2, dof) for the pair).

The same normal deviates serve every rule and scale (common random numbers), seeded by --seed.
Printed per cell (truth set, c, rule): per parameter the rate of "Arrhenius" among the draws in
which it is truly constant (size; goal <= 5 % at c = 1) and truly Arrhenius (power), and all
four kinds right, each with its Wilson 95 % interval; then the same at c = 1 and 0.5 split by
the dof of the all-Arrhenius GLS (uninformative entries -- k_min or a at 400 C, open intervals
-- take degrees of freedom away: dof 1-4 on these campaigns).

Last, what the kept campaigns' own per-condition fits say (no draws): per parameter the mean
and SD of the all-Arrhenius GLS slope errors (beta_hat - beta_true) / se with Sigma as given
(a scale model says mean 0, SD c), and the Birge ratios and dof. The rule for the campaigns
themselves (kinds, E inside the joint 95 %, held-out ratios) is measured by replaying them:
``PLYFIT_BENCH_REPLAY=DIR python benchmarks/bench_campaign.py --coverage 8 --replay-only
--kind-rule RULE``.
"""
from __future__ import annotations

import argparse
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from bench_campaign import SCENARIOS  # noqa: E402
from bench_fit import wilson  # noqa: E402
from plyfit.campaign.laws import (KIND_RULES, _weights, gls_stacked, inverse_offsets,  # noqa: E402
                                  pivot_stacked, select_kinds, stacked_covariance)
from plyfit.physics.viscosity import R_GAS  # noqa: E402

NAMES = ["G_Pa", "k_min_per_s", "a", "m"]
KEPT = (Path("/tmp/c2/keep"), Path("/tmp/s18/keep_fresh"))


def load_campaigns(dirs) -> list[dict]:
    """Per kept campaign: scenario, seed, xs, the stacked covariance and the truth lines."""
    out = []
    for d in dirs:
        for f in sorted(Path(d).glob("*.pkl")):
            scenario, seed = f.stem.rsplit("_", 1)
            with open(f, "rb") as fh:
                results, temps, t_ref = pickle.load(fh)
            xs = inverse_offsets(temps, t_ref)
            st = stacked_covariance(results, NAMES, xs=xs)
            ok = st["informative"]
            L = np.linalg.cholesky(st["sigma"][np.ix_(ok, ok)])
            truth = SCENARIOS[scenario]
            alpha = np.log([truth[n].at(t_ref) for n in NAMES])
            beta = np.array([-truth[n].activation_energy_J_mol / R_GAS if truth[n].kind == "arrhenius" else 0.0
                             for n in NAMES])
            out.append({"scenario": scenario, "seed": int(seed), "file": str(f), "xs": xs, "st": st, "L": L,
                        "ok": ok, "alpha": alpha, "beta": beta,
                        "arrhenius": np.array([truth[n].kind == "arrhenius" for n in NAMES])})
    return out


def mean_line(camp: dict, slopes: bool) -> np.ndarray:
    b = camp["beta"] if slopes else np.zeros(len(NAMES))
    return np.concatenate([camp["alpha"] + b * x for x in camp["xs"]])


def full_dof(camp: dict) -> int:
    th, sig, _ = pivot_stacked(camp["st"], NAMES)
    g = gls_stacked(th, _weights(sig, camp["ok"]), camp["xs"], len(NAMES), list(range(len(NAMES))))
    return g["dof"]


def simulate(camps, scales, rules, draws: int, seed: int) -> list[dict]:
    """One record per (campaign, draw, truth set, c, rule): the kinds chosen (module docstring)."""
    rng = np.random.default_rng(seed)
    recs = []
    for ci, camp in enumerate(camps):
        dof = full_dof(camp)
        zs = rng.standard_normal((draws, int(camp["ok"].sum())))
        for truth_set in ("scenario truth", "all constant"):
            mu = mean_line(camp, truth_set == "scenario truth")
            arr = camp["arrhenius"] if truth_set == "scenario truth" else np.zeros(len(NAMES), bool)
            for k in range(draws):
                for c in scales:
                    theta = mu.copy()
                    theta[camp["ok"]] += c * (camp["L"] @ zs[k])
                    st = dict(camp["st"], theta=theta)
                    for rule in rules:
                        S = select_kinds(st, camp["xs"], NAMES, {}, rule=rule)["slopes"]
                        chosen = np.array([j in S for j in range(len(NAMES))])
                        recs.append({"campaign": ci, "truth": truth_set, "c": c, "rule": rule, "dof": dof,
                                     "chosen": chosen, "arrhenius": arr})
    return recs


def _rate(k: int, n: int) -> str:
    if n == 0:
        return "      -       "
    lo, hi = wilson(k, n)
    return f"{100 * k / n:5.1f} [{100 * lo:4.1f},{100 * hi:5.1f}]"


def rates(recs, truth_set: str, scales, rules, split_dof: bool = False) -> None:
    """Per parameter: % "Arrhenius" where it is truly constant (size) and truly Arrhenius (power),
    and all four kinds right, each with its Wilson 95 % interval and number of draws."""
    sub = [r for r in recs if r["truth"] == truth_set]
    print(f"\n{truth_set}: % chosen Arrhenius [Wilson 95 %] (draws)")
    print(f"{'c':>5s} {'rule':10s} {'dof':>4s}  " + "  ".join(f"{n + ' ' + w:^27s}" for n in NAMES
                                                            for w in ("size", "power"))
          + f"  {'all four right':^27s}")
    groups = sorted({r["dof"] for r in sub}) if split_dof else [None]
    for c in scales:
        for rule in rules:
            for g in groups:
                rs = [r for r in sub if r["c"] == c and r["rule"] == rule and (g is None or r["dof"] == g)]
                if not rs:
                    continue
                cells = []
                for j in range(len(NAMES)):
                    for want in (False, True):
                        pick = [r for r in rs if bool(r["arrhenius"][j]) == want]
                        cells.append(f"{_rate(sum(r['chosen'][j] for r in pick), len(pick))} ({len(pick)})"
                                     if pick else "-")
                right = sum(bool(np.all(r["chosen"] == r["arrhenius"])) for r in rs)
                print(f"{c:5.2f} {rule:10s} {'all' if g is None else g:>4}  " + "  ".join(f"{x:27s}" for x in cells)
                      + f"  {_rate(right, len(rs))} ({len(rs)})")


def single_test_power(dofs=(1, 2, 3, 4, 8, 16), effects=(2.0, 3.0, 4.0), scales=(0.5, 1.0)) -> None:
    """Power of ONE slope test, exact (no draws): effect delta = true slope / its true se (c times
    the reported one), the residual chi2 on dof independent of the slope. ``inflate``: |z| > 1.96
    max(1, B) with z = c (delta + Z), B = c sqrt(chi2_dof / dof), by quadrature over chi2;
    ``birge``: the noncentral t, P(|T_dof(delta)| > t_0.975(dof)) whatever c."""
    from scipy import integrate, stats
    print("\none slope test, exact: power (%) at effect delta = slope / true se; size at delta = 0")
    print(f"{'dof':>4s} {'t_0.975':>8s}  " + "  ".join(f"c={c:g} delta={d:g} inflate/birge".rjust(30)
                                                     for c in scales for d in (0.0,) + tuple(effects)))
    for dof in dofs:
        qt = stats.t.ppf(0.975, dof)
        cells = []
        for c in scales:
            for d in (0.0,) + tuple(effects):
                def rej(v, c=c, d=d):
                    k = 1.96 * max(1.0, c * math.sqrt(v / dof)) / c
                    return (stats.norm.sf(k - d) + stats.norm.cdf(-k - d)) * stats.chi2.pdf(v, dof)
                p_inf = integrate.quad(rej, 0, np.inf, limit=200)[0]
                p_t = stats.nct.sf(qt, dof, d) + stats.nct.cdf(-qt, dof, d)
                cells.append(f"{100 * p_inf:5.1f} / {100 * p_t:5.1f}".rjust(30))
        print(f"{dof:4d} {qt:8.3f}  " + "  ".join(cells))


def observed(camps) -> None:
    """What the kept campaigns' own fits say (module docstring)."""
    err = {n: [] for n in NAMES}
    birge, dofs = [], []
    for camp in camps:
        th, sig, _ = pivot_stacked(camp["st"], NAMES)
        g = gls_stacked(th, _weights(sig, camp["ok"]), camp["xs"], len(NAMES), list(range(len(NAMES))), scale=1.0)
        for j, n in enumerate(NAMES):
            if g["beta_se"][j] > 0:
                err[n].append((g["beta"][j] - camp["beta"][j]) / g["beta_se"][j])
        birge.append(g["birge_ratio"])
        dofs.append(g["dof"])
    print(f"\nthe {len(camps)} kept campaigns' own fits, all-Arrhenius GLS with Sigma as given:")
    for n, e in err.items():
        e = np.array(e)
        print(f"  {n:12s} (beta_hat - beta_true)/se: mean {e.mean():+.2f}, SD {e.std(ddof=1):.2f}, "
              f"RMS {math.sqrt(np.mean(e ** 2)):.2f} (n {len(e)}; a scale model: mean 0, SD = RMS = c)")
    b = np.array([x for x in birge if x is not None])
    print(f"  Birge ratio median {np.median(b):.2f} (range {b.min():.2f}-{b.max():.2f}); dof "
          + ", ".join(f"{d}: {dofs.count(d)}" for d in sorted(set(dofs))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kept", nargs="+", type=Path, default=list(KEPT), help="PLYFIT_BENCH_KEEP folders")
    ap.add_argument("--draws", type=int, default=40, help="draws per campaign and truth set (>= 2000 per cell)")
    ap.add_argument("--scales", default="0.5,0.75,1,1.5", help="c: theta ~ N(line, c^2 Sigma)")
    ap.add_argument("--rules", default="inflate,inflate_t,birge,birge_full")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--by-dof", action="store_true", help="also split the tables by the all-Arrhenius dof")
    a = ap.parse_args()
    rules = a.rules.split(",")
    for r in rules:
        if r not in KIND_RULES:
            ap.error(f"--rules: {r!r} is not one of {', '.join(KIND_RULES)}")
    scales = [float(x) for x in a.scales.split(",")]
    t0 = time.perf_counter()
    camps = load_campaigns(a.kept)
    print(f"kind rules on exact GLS draws: {len(camps)} kept campaigns ({', '.join(map(str, a.kept))}), "
          f"{a.draws} draws each per truth set ({len(camps) * a.draws} per cell), c in {scales}, seed {a.seed}")
    recs = simulate(camps, scales, rules, a.draws, a.seed)
    for ts in ("scenario truth", "all constant"):
        rates(recs, ts, scales, rules)
    if a.by_dof:
        for ts in ("scenario truth", "all constant"):
            rates(recs, ts, [s for s in scales if s in (0.5, 1.0)], rules, split_dof=True)
    single_test_power()
    observed(camps)
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()

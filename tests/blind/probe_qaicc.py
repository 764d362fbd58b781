"""Probe (not a test, not part of plyfit): would QAICc's small-sample term on the number of
observations, instead of on the effective sample size, change the verdicts?

    python tests/blind/probe_qaicc.py run_blind --workers 1 --plan 10x2,50x2,100x2 --travel 4 --json out.json
    python tests/blind/probe_qaicc.py power_study --only clean --clean 74 --out out.jsonl

plyfit's delta AICc (``plyfit.diagnose.select.delta_aicc``) is
n_eff ln(S1/S0) + 2 dk + c(n_eff, K1) - c(n_eff, K0), with c(n, K) = 2K(K+1)/(n - K - 1).
Burnham & Anderson's QAICc puts the number of observations n into c and the overdispersion
into the likelihood term only. Here n is the number of binned points (about 160 a curve),
so c is below 0.1 and the criterion is QAIC: this probe sets c to 0 for the whole run
(``select.aicc_correction``, a monkeypatch; the package is unchanged) and then runs the
named harness with the remaining arguments. Workers must be 1 (the patch is in this process).
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in ("run_blind", "power_study"):
        raise SystemExit("usage: probe_qaicc.py run_blind|power_study [their arguments]")
    import plyfit.diagnose.select as select
    select.aicc_correction = lambda n_eff, k: 0.0
    if argv[0] == "run_blind":
        from tests.blind.run_blind import main as harness
    else:
        from tests.blind.power_study import main as harness
    return harness(argv[1:])


if __name__ == "__main__":
    sys.exit(main())

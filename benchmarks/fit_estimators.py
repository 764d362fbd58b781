"""Candidate covariance estimators of a fit, computed from one fit's Jacobian and residuals.

Used by ``bench_fit.py --coverage-blind`` to compare them on the SAME fits (so the before /
after comparison is not blurred by different data). Every estimator is written out here from
its definition, so that a change of plyfit's default does not change what "before" means:

``iact`` (plyfit before the correction)
    (J^T J)^-1 [sum_c tau_c s_c^2 J_c^T J_c] (J^T J)^-1 over curves c.
``iact+lev`` (the correction, plyfit's default after it)
    the same with each curve's tau_c s_c^2 divided by phi_c = ||(I - H_cc) f_c||^2 / ||f_c||^2,
    the share of a random scale deviation of the curve (e f_c, f_c its weighted model) that
    its residuals keep (H = J (J^T J)^-1 J^T, H_cc its block of curve c), floored at 1/cap.
``iact+lev-sum``
    phi_c = (1^T (I - H_cc) f_c / 1^T f_c)^2 instead (the share of the long-run variance of a
    smooth pattern, as plyfit design's seen fraction did).
``iact+scale``
    the ``iact`` meat plus, per curve, the share of a random scale deviation that its residuals
    do not show, in its own direction: sigma^2 (1 - phi_c) g_c g_c^T with g_c = J_c^T f_c and
    sigma^2 the pooled relative level variance, sum_c eps_c^2 / sum_c (1 - h_c)^2 with
    eps_c = f_c^T r_c / ||f_c||^2 and h_c = f_c^T H_cc f_c / ||f_c||^2.
``iact+lev50``
    ``iact+lev`` with phi_c replaced by min(1, phi_c / 0.5): only curves whose residuals keep
    less than half of a scale deviation are corrected.
``CR1``, ``CR2``, ``CR3``
    cluster-robust sandwiches with a curve as the cluster: meat sum_c J_c^T A_c r_c r_c^T A_c J_c
    with A_c = I (times C/(C-1)), (I - H_cc)^-1/2 (Bell & McCaffrey 2002) and (I - H_cc)^-1
    (times (C-1)/C; the linearised leave-one-curve-out jackknife).
"""
from __future__ import annotations

import numpy as np

from plyfit.fit.uncertainty import integrated_autocorrelation_time


def _blocks(J, r, owner):
    ids = list(dict.fromkeys(owner.tolist()))
    return ids, [owner == i for i in ids]


def hat_blocks(J, sels):
    """U_c, s_c^2 with H_cc = U_c diag(s_c^2) U_c^T (thin SVD of J_c L, L L^T = (J^T J)^-1)."""
    B = J.T @ J
    L = np.linalg.cholesky(np.linalg.inv(B))
    out = []
    for sel in sels:
        U, s, _ = np.linalg.svd(J[sel] @ L, full_matrices=False)
        out.append((U, np.clip(s * s, 0.0, 1.0)))
    return out


def estimators(J, r, owner, f, *, cap: float = 1000.0) -> dict[str, np.ndarray]:
    """{name: covariance of x} for the estimators of the module docstring.

    ``J``: Jacobian of the weighted residuals; ``r`` weighted residuals; ``owner`` the curve of
    each row; ``f`` the weighted model (w * model) on the same rows.
    """
    n, p = J.shape
    ids, sels = _blocks(J, r, owner)
    C = len(ids)
    Bi = np.linalg.inv(J.T @ J)
    hb = hat_blocks(J, sels)
    dof = n / max(n - p, 1)
    M = {k: np.zeros((p, p)) for k in ("iact", "iact+lev", "iact+lev-sum", "iact+lev50", "iact+scale",
                                         "CR1", "CR2", "CR3")}
    phis, eps2, lev2, scale_terms = [], 0.0, 0.0, []
    for sel, (U, s2) in zip(sels, hb):
        Jc, rc, fc = J[sel], r[sel], f[sel]
        tau = integrated_autocorrelation_time(rc)
        lrv = tau * float(rc @ rc) / rc.size * dof
        JtJ = Jc.T @ Jc
        M["iact"] += lrv * JtJ
        Hf = U @ (s2 * (U.T @ fc))
        kept = fc - Hf
        phi = float(kept @ kept) / max(float(fc @ fc), 1e-300)
        phi_sum = (float(np.sum(kept)) / float(np.sum(fc))) ** 2 if np.sum(fc) != 0 else 1.0
        phis.append(phi)
        M["iact+lev"] += lrv / max(phi, 1.0 / cap) * JtJ
        M["iact+lev-sum"] += lrv / max(phi_sum, 1.0 / cap) * JtJ
        M["iact+lev50"] += lrv / max(min(1.0, phi / 0.5), 1.0 / cap) * JtJ
        ff = max(float(fc @ fc), 1e-300)
        h = float(fc @ Hf) / ff
        eps2 += (float(fc @ rc) / ff) ** 2
        lev2 += (1.0 - h) ** 2
        gc = Jc.T @ fc
        scale_terms.append((1.0 - phi) * np.outer(gc, gc))
        M["iact+scale"] += lrv * JtJ
        g = Jc.T @ rc
        M["CR1"] += np.outer(g, g) * C / max(C - 1, 1)
        for name, power in (("CR2", -0.5), ("CR3", -1.0)):
            fac = np.maximum(1.0 - s2, 1.0 / cap) ** power - 1.0
            rc2 = rc + U @ (fac * (U.T @ rc))
            g2 = Jc.T @ rc2
            M[name] += np.outer(g2, g2) * ((C - 1) / C if name == "CR3" else 1.0)
    sigma2 = eps2 / max(lev2, 1e-12)
    for t in scale_terms:
        M["iact+scale"] += sigma2 * t
    out = {}
    for k, m in M.items():
        c = Bi @ m @ Bi
        out[k] = 0.5 * (c + c.T)
    out["_phi"] = np.array(phis)
    out["_sigma_level"] = np.array([np.sqrt(sigma2)])
    return out

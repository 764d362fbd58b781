"""The one rule for where exp is a Taylor polynomial (plyfit.physics.law.taylor_threshold).

1. The rule's bound holds: at each threshold x_K the remainder of the Taylor polynomial of order
   K of exp -- the scalar (the relaxation factor) and the 2x2 kinetic matrix of Eqs. (6)-(7)
   with ||A t||_inf = x_K -- computed exactly in rational arithmetic, is below the stated
   2^-56 and nearly reaches it; one order less at the same x violates it.
2. The generated C and Fortran sources carry exactly the rule's thresholds (parsed from the
   files) and compare their arguments with nothing else.
3. Each kernel's Taylor branches (orders 2 to 4 and the closed form, picked per segment by
   the thresholds) give the numpy law's numbers on a history whose dt spans them all.
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

import plyfit
from plyfit.export import abaqus
from plyfit.export import c as c_target
from plyfit.export.common import ExportModel
from plyfit.export.reduce import reduce_order
from plyfit.physics.law import (TAYLOR_BOUNDS, TAYLOR_ORDERS, TAYLOR_REMAINDER, Law,
                                taylor_order, taylor_threshold)

import test_export_support as sup

CC = shutil.which("cc") or shutil.which("gcc")
FC = shutil.which("gfortran")
EPS = Fraction(TAYLOR_REMAINDER)
RATIOS = [Fraction(0), Fraction(1, 1000), Fraction(1, 100), Fraction(1, 10), Fraction(3, 10),
          Fraction(1, 2), Fraction(7, 10), Fraction(9, 10), Fraction(1)]


def taylor_tail(b, v, order, terms=25):
    """sum_{order < j <= order + terms} B^j v / j! exactly (Fractions); what is left off is below
    2 x^(order + terms + 1)/(order + terms + 1)! (< 1e-80 at the thresholds)."""
    term, tail = list(v), [Fraction(0)] * len(v)
    for j in range(1, order + terms + 1):
        term = [sum(b[i][k] * term[k] for k in range(len(v))) / j for i in range(len(v))]
        if j > order:
            tail = [a + t for a, t in zip(tail, term)]
    return tail


def kinetic_matrix(x, ratio):
    """B = A t with A = [[-k_d, k_e], [k_d, -k_sum]] (k_sum = k_d + k_e = 1, k_d = ratio) and t
    such that ||B||_inf = (k_sum + k_d) t = x exactly."""
    t = x / (1 + ratio)
    kd, ke = ratio, 1 - ratio
    return [[-kd * t, ke * t], [kd * t, -(kd + ke) * t]]


def worst_matrix_remainder(x, order):
    """max over k_d/k_sum in RATIOS and the vertices of 0 <= Z^a, Z^d, Z^a + Z^d <= 1 (the
    remainder is linear in Z) of the largest component of the remainder, exactly."""
    return max(abs(r) for ratio in RATIOS for z in ((1, 0), (0, 1))
               for r in taylor_tail(kinetic_matrix(x, ratio), [Fraction(z[0]), Fraction(z[1])], order))


def test_the_thresholds_solve_the_stated_bound():
    # independent of taylor_threshold's Newton: bisection on x^(K+1)/(K+1)! e^x = 2^-56; the
    # thresholds are that root rounded down to three significant digits
    assert TAYLOR_ORDERS == (2, 3, 4) and dict(TAYLOR_BOUNDS) == {k: taylor_threshold(k) for k in TAYLOR_ORDERS}
    for order, x_k in TAYLOR_BOUNDS:
        lo, hi = 0.0, 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if mid ** (order + 1) / math.factorial(order + 1) * math.exp(mid) <= TAYLOR_REMAINDER else (lo, mid)
        assert 0.99 * lo < x_k <= lo, order
        assert float(f"{x_k:.2e}") == x_k, order                         # three digits
    assert [taylor_order(x) for x in (0.0, 4.36e-6, 4.37e-6, 1.35e-4, 1.36e-4, 1.1e-3, 1.11e-3)] \
        == [2, 2, 3, 3, 4, 4, None]


@pytest.mark.parametrize("order", TAYLOR_ORDERS)
def test_the_remainder_at_each_threshold_is_within_the_bound(order):
    x = Fraction(taylor_threshold(order))
    # the kernels' argument is the max-norm of A t: (k_sum + k_d) t
    for ratio in RATIOS:
        b = np.array(kinetic_matrix(x, ratio), dtype=float)
        assert np.abs(b).sum(axis=1).max() == pytest.approx(float(x), rel=1e-15)
    # scalar exp(+-x) (the relaxation takes -dt/lambda) and the kinetic matrix
    scalar = [abs(taylor_tail([[s * x]], [Fraction(1)], order)[0]) for s in (1, -1)]
    matrix = worst_matrix_remainder(x, order)
    for rem in (*scalar, matrix):
        assert rem <= EPS, (order, float(rem / EPS))
        assert rem >= Fraction(9, 10) * EPS, (order, float(rem / EPS))       # the rule is not slack
    # one order less at the same argument is far outside the bound
    assert abs(taylor_tail([[-x]], [Fraction(1)], order - 1)[0]) > 1000 * EPS
    assert worst_matrix_remainder(x, order - 1) > 1000 * EPS


def test_the_exact_remainder_is_expm_minus_the_polynomial():
    # the rational reference against scipy's expm where the remainder is large enough for
    # float64 (x = 0.5): the same numbers to rounding
    for ratio in (Fraction(1, 10), Fraction(7, 10)):
        b = kinetic_matrix(Fraction(1, 2), ratio)
        bf = np.array(b, dtype=float)
        for order in TAYLOR_ORDERS:
            z = np.array([0.3, 0.6])
            poly = sum(np.linalg.matrix_power(bf, j) @ z / math.factorial(j) for j in range(order + 1))
            exact = [float(r) for r in taylor_tail(b, [Fraction(0.3), Fraction(0.6)], order)]
            assert np.allclose(expm(bf) @ z - poly, exact, rtol=1e-9, atol=1e-17)


@pytest.fixture(scope="module")
def peek():
    return plyfit.load_card(Path(__file__).parent.parent / "configs" / "c_peek.yaml")


@pytest.fixture(scope="module")
def model(peek):
    return ExportModel.build(peek, reduce_order(peek, segments=5))


def _c_number(text, name):
    return float(re.search(rf"static const double {name} = ([^;]+);", text).group(1))


def _f_number(text, name):
    return float(re.search(rf"parameter \( {name} = ([0-9.eEdD+-]+) \)", text).group(1).lower().replace("d", "e"))


def test_the_generated_sources_carry_the_rule(model):
    x = dict(TAYLOR_BOUNDS)
    src = c_target.render(model)["plyfit_law.c"]
    assert _c_number(src, "TAYLOR_X3") == x[3] and _c_number(src, "TAYLOR_X4") == x[4]
    # every Taylor decision of the C kernel compares with these constants and nothing else
    tests = re.findall(r"\b(xk|arg)\s*(<=|>=|>)\s*(-?[\w.]+)", src)
    assert sorted(set(tests)) == [("arg", ">=", "-TAYLOR_X4"), ("xk", "<=", "TAYLOR_X3"), ("xk", ">", "TAYLOR_X4")]
    assert "2^-56" in src and "x_2 = 4.36e-06, x_3 = 1.35e-04, x_4 = 1.10e-03" in src
    fsrc = abaqus.render(model)
    assert {k: _f_number(fsrc, f"xtay{k}") for k in x} == x
    ftests = re.findall(r"\((xk|arg) \.(le|ge)\. (-?[\w.]+)\)", fsrc)
    assert sorted(set(ftests)) == [("arg", "ge", "-xtay4"), ("xk", "le", "xtay2"), ("xk", "le", "xtay3"),
                                   ("xk", "le", "xtay4")]
    assert "2^-56" in fsrc and "x_2 = 4.36e-06, x_3 = 1.35e-04, x_4 = 1.10e-03" in fsrc


C_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "plyfit_law.h"
int main(void)
{
    int k, i, n = plyfit_law_state_size(), steps;
    double *s = malloc(sizeof(double) * (size_t)n), dt, ds;
    plyfit_law_init(s);
    if (scanf("%d", &steps) != 1) return 2;
    for (k = 0; k < steps; k++) {
        if (scanf("%lf %lf", &dt, &ds) != 2) return 3;
        printf("%.17g\n", plyfit_law_step(s, dt, ds));
    }
    for (i = 0; i < n; i++) printf("%.17g\n", s[i]);
    free(s);
    return 0;
}
"""

F_DRIVER = """      program host
      implicit none
      integer NL, k, i, steps
      parameter ( NL = {nl} )
      double precision s(NL), dt, ds, out(2)
      do 10 i = 1, NL
         s(i) = 0.0d0
   10 continue
      read(*, *) steps
      do 20 k = 1, steps
         read(*, *) dt, ds
         call plfw_adv(s, dt, ds, 0.0d0, 0, 1.0d0, out)
         write(*, '(ES26.17E3)') out(1)
   20 continue
      do 30 i = 1, NL
         write(*, '(ES26.17E3)') s(i)
   30 continue
      end
c     the Abaqus utilities vfriction calls (not reached here)
      subroutine xplb_abqerr(lop, text, intv, realv, charv)
      integer lop, intv
      double precision realv
      character*(*) text, charv
      write(0, *) lop, text, intv, realv, charv
      end
      subroutine xplb_exit()
      stop 9
      end
"""


def every_branch_history():
    """1D increments at 125 mm/min whose kinetic arguments x = (k_sum + k_d) t (about 40.7 t
    for the fastest segment) fall in each Taylor order of the rule and above, with a stop."""
    v = 125 / 60
    dts = np.concatenate([np.full(300, 1e-3),          # slide past the onset (closed form)
                          np.full(400, 1e-7),          # x < x_2
                          np.full(400, 2e-6),          # x_2 < x < x_3 (slower segments lower)
                          np.full(300, 2e-5),          # x_3 < x < x_4
                          np.full(100, 1e-3)])
    ds = v * dts
    ds[-40:] = 0.0                                     # a stop: k_min only
    return dts, ds


def _run(cmd, dts, ds, cwd):
    text = f"{dts.size}\n" + "\n".join(f"{a!r} {b!r}" for a, b in zip(dts.tolist(), ds.tolist())) + "\n"
    res = subprocess.run(cmd, input=text, capture_output=True, text=True, cwd=cwd)
    assert res.returncode == 0, res.stderr
    vals = np.array([float(x) for x in res.stdout.split()])
    return vals[:dts.size], vals[dts.size:]


@pytest.mark.parametrize("target", ["c", "fortran"])
def test_every_taylor_branch_of_the_kernels_is_the_law(model, tmp_path, target):
    dts, ds = every_branch_history()
    c = model.constants
    dk = c.a * (125 / 60) ** c.m
    x = (3 * c.k_min_per_s + 2 * dk) * np.unique(dts)
    assert {taylor_order(xi) for xi in x} == {2, 3, 4, None}     # the history spans the rule
    if target == "c":
        if CC is None:
            pytest.skip("no C compiler (cc or gcc) on this machine")
        c_target.write(model, tmp_path)
        (tmp_path / "driver.c").write_text(C_DRIVER)
        res = subprocess.run([CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-o", "driver", "driver.c",
                              "plyfit_law.c", "-lm"], cwd=tmp_path, capture_output=True, text=True)
    else:
        if FC is None:
            pytest.skip("gfortran not installed (CI installs Debian's gfortran)")
        abaqus.write(model, tmp_path)
        (tmp_path / "vaba_param.inc").write_text("      implicit real*8(a-h,o-z)\n      parameter (nprecd=2)\n")
        (tmp_path / "host.f").write_text(F_DRIVER.format(nl=model.state_size))
        res = subprocess.run([FC, "-O2", "-o", "driver", "host.f", "vfriction_plyfit.f"], cwd=tmp_path,
                             capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    tau, state = _run([str(tmp_path / "driver")], dts, ds, tmp_path)
    ref, ref_state = sup.law_run(Law(c), sup.Case("every branch", dts, ds))
    peak = sup.peak_of(ref)
    assert np.max(np.abs(tau - ref)) <= 1e-9 * peak
    n = model.n_segments
    kinetic = slice(3 + 2 * n, 3 + 5 * n)                         # 1 - Z^a, Z^d, 1 - Z^a before
    assert np.max(np.abs(state[kinetic] - ref_state[kinetic])) <= 1e-12
    assert (ref_state[3 + 5 * n:] > 0).sum() >= n - 1            # the kinetics ran (the thickest: not yet)

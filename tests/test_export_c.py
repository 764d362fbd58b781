"""The exported C kernel: compiled with cc -std=c99 -O2 -Wall -Wextra -Werror, driven by a small
host program through the verification histories of issue 10, compared with plyfit.physics.law
on the same increments (<= 0.5 % of the peak; in fact rounding) and with plyfit simulate."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import plyfit
from plyfit.export import c as c_target
from plyfit.export.common import ExportModel
from plyfit.export.reduce import reduce_order
from plyfit.physics.law import Law
from plyfit.physics.model import ModelOptions, integrate

import test_export_support as sup

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on this machine")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror"]

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "plyfit_law.h"
/* A host as a forming code would be: one state per contact point, one call per increment. */
int main(int argc, char **argv)
{
    FILE *in = fopen(argv[1], "r");
    int npts, p, k, i, mode, nsteps, n = plyfit_law_state_size();
    double *state = malloc(sizeof(double) * (size_t)n);
    (void)argc;
    if (!in || fscanf(in, "%d", &npts) != 1) return 2;
    printf("segments %d state %d\n", plyfit_law_segments(), n);
    for (p = 0; p < npts; p++) {
        if (fscanf(in, "%d %d", &mode, &nsteps) != 2) return 3;
        plyfit_law_init(state);
        for (k = 0; k < nsteps; k++) {
            double dt, d[2] = {0.0, 0.0}, T = 0.0, tr[2];
            if (fscanf(in, "%lf %lf", &dt, &d[0]) != 2) return 4;
            if ((mode == 2 || mode == 4) && fscanf(in, "%lf", &d[1]) != 1) return 5;
            if (mode >= 3 && fscanf(in, "%lf", &T) != 1) return 6;
            if (mode == 1) printf("%.17g\n", plyfit_law_step(state, dt, d[0]));
            else if (mode == 2) { plyfit_law_step_2d(state, dt, d, tr); printf("%.17g %.17g\n", tr[0], tr[1]); }
#if PLYFIT_LAW_HAS_TEMPERATURE
            else if (mode == 3) printf("%.17g\n", plyfit_law_step_T(state, dt, d[0], T));
            else { plyfit_law_step_2d_T(state, dt, d, T, tr); printf("%.17g %.17g\n", tr[0], tr[1]); }
#else
            else return 7;
#endif
        }
        printf("S");
        for (i = 0; i < n; i++) printf(" %.17g", state[i]);
        printf("\n");
    }
    free(state);
    return 0;
}
"""


def build(model, folder: Path, extra_flags=()) -> Path:
    c_target.write(model, folder)
    (folder / "driver.c").write_text(DRIVER)
    exe = folder / "driver"
    res = subprocess.run([CC, *CFLAGS, *extra_flags, "-o", str(exe), str(folder / "driver.c"),
                          str(folder / "plyfit_law.c"), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


def run(exe: Path, cases, folder: Path):
    lines = [str(len(cases))]
    for case in cases:
        mode = (2 if case.two_d else 1) + (2 if case.temperature_C is not None else 0)
        lines.append(f"{mode} {case.dt_s.size}")
        for k in range(case.dt_s.size):
            d = case.slip_mm[k]
            row = [case.dt_s[k]] + (list(d) if case.two_d else [d])
            if case.temperature_C is not None:
                row.append(case.temperature_C[k])
            lines.append(" ".join(repr(float(x)) for x in row))
    (folder / "input.txt").write_text("\n".join(lines) + "\n")
    res = subprocess.run([str(exe), str(folder / "input.txt")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = res.stdout.splitlines()
    meta, rows = out[0].split(), out[1:]
    results, i = [], 0
    for case in cases:
        vals = np.array([[float(x) for x in r.split()] for r in rows[i:i + case.dt_s.size]])
        i += case.dt_s.size
        state = np.array([float(x) for x in rows[i].split()[1:]])
        i += 1
        results.append((vals if case.two_d else vals[:, 0], state))
    return (int(meta[1]), int(meta[3])), results


@pytest.fixture(scope="module")
def peek():
    return plyfit.load_card(Path(__file__).parent.parent / "configs" / "c_peek.yaml")


@pytest.fixture(scope="module")
def exported(peek, tmp_path_factory):
    model = ExportModel.build(peek, reduce_order(peek, segments=10))
    folder = tmp_path_factory.mktemp("c_kernel")
    return model, build(model, folder), folder


def test_contract_and_generated_constants(exported):
    model, exe, folder = exported
    (segments, size), _ = run(exe, [], folder)
    assert segments == 10 and size == 3 + 6 * 10 == model.state_size
    header = (folder / "plyfit_law.h").read_text()
    for name in ("int    plyfit_law_state_size(void);", "void   plyfit_law_init(double *state);",
                 "double plyfit_law_step(double *state, double dt_s, double slip_increment_mm);",
                 "void   plyfit_law_step_2d(double *state, double dt_s, const double slip_increment_mm[2],",
                 "int    plyfit_law_segments(void);",
                 "double plyfit_law_step_T(double *state, double dt_s, double slip_mm, double T_C);"):
        assert name in header
    source = (folder / "plyfit_law.c").read_text()
    assert "C/PEEK (Cetex TC1200) at 385 C" in source and "No normal-pressure dependence" in source
    assert "malloc" not in source
    # no global mutable state: every file-scope declaration is a const table, a function or a
    # type (typedef declares no object)
    file_scope = [ln for ln in source.splitlines() if ln[:1].isalpha()]
    assert len(file_scope) > 20
    for line in file_scope:
        assert line.startswith(("static const ", "typedef ")) or "(" in line.split("=")[0], line


def test_the_kernel_is_the_law_on_every_verification_history(exported):
    model, exe, folder = exported
    cases = sup.standard_cases() + [sup.temperature_ramp(1e-3)]
    _, results = run(exe, cases, folder)
    law = Law(model.constants)
    for case, (c_out, c_state), (ref, ref_state) in zip(cases, results, sup.law_run_all(law, cases)):
        peak = sup.peak_of(ref)
        assert np.max(np.abs(c_out - ref)) <= 1e-9 * peak, case.name          # spec: 0.5 %
        assert np.allclose(c_state, ref_state, rtol=1e-9, atol=1e-9 * max(1.0, peak)), case.name


@pytest.mark.parametrize("flags, segments", [(["-DPLYFIT_LAW_SCALAR"], 10), ([], 7), ([], 1),
                                             (["-O3", "-march=native"], 10)],
                         ids=["scalar", "padded-lanes", "one-segment", "native"])
def test_every_build_of_the_kernel_is_the_law(peek, tmp_path, flags, segments):
    """The scalar build (libm), segments that do not fill the last vector, a single segment
    (scalar by construction), and the machine's own instruction set: each is the law to
    rounding on the verification set."""
    if "-march=native" in flags:
        probe = subprocess.run([CC, "-march=native", "-x", "c", "-c", "-o", "/dev/null", "-"],
                               input="int x;", capture_output=True, text=True)
        if probe.returncode != 0:
            pytest.skip("the compiler does not take -march=native here")
    model = ExportModel.build(peek, reduce_order(peek, segments=segments))
    exe = build(model, tmp_path, flags)
    cases = sup.standard_cases()
    _, results = run(exe, cases, tmp_path)
    law = Law(model.constants)
    for case, (c_out, _), (ref, _) in zip(cases, results, sup.law_run_all(law, cases)):
        assert np.max(np.abs(c_out - ref)) <= 1e-9 * sup.peak_of(ref), (flags, case.name)


def test_the_kernel_reproduces_simulate_where_the_increments_resolve_the_history(exported, peek):
    model, exe, folder = exported
    cases = [sup.constant(5.0, 4.0, 0.05), sup.constant(25.0, 4.0, 1e-2), sup.constant(125.0, 4.0, 1e-3),
             sup.constant(125.0, 0.25, 1e-5), sup.jump(2e-3), sup.stop_restart(2e-3)]
    _, results = run(exe, cases, folder)
    il = model.reduction.interlayer
    fine = ModelOptions(slip_onset=peek.options.slip_onset, resolution=4.0)
    trs = integrate(peek.material, peek.parameters, il, [c.history for c in cases], fine)
    for case, (c_out, _), tr in zip(cases, results, trs):
        # simulate at 4x resolution is converged; its linear interpolation onto the host's
        # times is then accurate to far below the tolerance
        peak = tr.shear_stress_Pa.max()
        assert np.max(np.abs(c_out - tr.sample(case.time_s[1:]))) <= 5e-3 * peak, case.name


def test_many_points_keep_their_own_state(exported):
    model, exe, folder = exported
    cases = [sup.constant(r, 1.0, 1e-3) for r in (5.0, 60.0, 125.0)]
    _, results = run(exe, cases, folder)
    peaks = [r[0].max() for r in results]
    assert peaks[0] < peaks[1] < peaks[2]


POWER_DRIVER = r"""
#include <stdio.h>
#include "plyfit_law.c"
/* the kernel's own powers, lane by lane: reads "y x_1 .. x_VW", prints vpow_cross(x_l, y) and
 * rate_power(x_l, y) for each lane */
int main(void)
{
    double x[VW], y, out[VW];
    int l;
    printf("%d\n", VW);
    while (scanf("%lf", &y) == 1) {
        for (l = 0; l < VW; l++) if (scanf("%lf", &x[l]) != 1) return 1;
        vstore(out, vpow_cross(vload(x), y));
        for (l = 0; l < VW; l++) printf("%.17g %.17g\n", out[l], rate_power(x[l], y));
    }
    return 0;
}
"""


@pytest.mark.parametrize("flags", [[], ["-O3", "-march=native"]], ids=["sse2", "native"])
def test_the_kernels_own_powers_keep_their_stated_error_bounds(peek, tmp_path, flags):
    """vpow_cross (the Cross power x^y, 0 <= y <= 1) and rate_power (a V^m) against x^y in
    40-digit decimal arithmetic, over x from 1e-300 to 1e300 (log-uniform, plus the edges of
    the reductions: sqrt(2) 2^k and the 64 intervals of the mantissa): the bounds the source
    states, |rel. error| < 6e-14 + 1.6e-16 |t| and < 5e-16 + 2.3e-16 (|t| + |y|), t = y log2 x."""
    from decimal import Decimal, getcontext
    if "-march=native" in flags:
        probe = subprocess.run([CC, "-march=native", "-x", "c", "-c", "-o", "/dev/null", "-"],
                               input="int x;", capture_output=True, text=True)
        if probe.returncode != 0:
            pytest.skip("the compiler does not take -march=native here")
    model = ExportModel.build(peek, reduce_order(peek, segments=10))   # the vector build
    c_target.write(model, tmp_path)
    (tmp_path / "power.c").write_text(POWER_DRIVER)
    exe = tmp_path / "power"
    res = subprocess.run([CC, *CFLAGS, *flags, "-o", str(exe), str(tmp_path / "power.c"), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    rng = np.random.default_rng(7)
    k = rng.integers(-60, 60, 64)
    xs = np.concatenate([10.0 ** rng.uniform(-300, 300, 256), 10.0 ** rng.uniform(-6, 6, 256),
                         np.sqrt(2.0) * 2.0 ** k * (1.0 + rng.uniform(-1e-12, 1e-12, 64)),
                         2.0 ** k * (1.0 + (np.arange(64) + rng.choice([0.0, 0.5, 1.0], 64)) / 64)])
    getcontext().prec = 40
    lanes = int(subprocess.run([str(exe)], input="", capture_output=True, text=True).stdout)
    assert lanes >= 2                                  # the vector build, not libm

    def powers(y, x):
        lines = [f"{y!r} " + " ".join(repr(float(v)) for v in x[i:i + lanes]) for i in range(0, x.size, lanes)]
        out = subprocess.run([str(exe)], input="\n".join(lines), capture_output=True, text=True)
        return np.array(out.stdout.split()[1:], dtype=float).reshape(-1, 2)

    for y in (0.0, 0.05, 0.38, 0.62, 0.95, 1.0, 1.95, 3.0):
        got = powers(y, xs)
        assert got.shape == (xs.size, 2), out.stderr
        exact = [Decimal(float(v)) ** Decimal(y) for v in xs]
        rel = np.array([[abs(float((Decimal(float(g)) - e) / e)) for g in row] for row, e in zip(got, exact)])
        t = np.abs(y * np.log2(xs))
        if y <= 1.0:
            assert np.all(rel[:, 0] <= 6e-14 + 1.6e-16 * t), (y, rel[:, 0].max())
            assert np.max(rel[np.abs(np.log2(xs)) < 100, 0]) < 1e-13, y
        inside = t < 999.0                        # beyond that rate_power hands over to pow
        assert np.all(rel[inside, 1] <= 5e-16 + 2.3e-16 * (t[inside] + y)), (y, rel[:, 1].max())
        # speeds of 1e-6 to 1e6 mm/s: within a few ulp of the correctly rounded power
        assert np.max(rel[np.abs(np.log10(xs)) <= 6.0, 1]) < 1.5e-14, y
    # the edges rate_power hands to libm's pow: V = 0, subnormal, beyond 2^1000, NaN
    edges = np.array([0.0, 1e-310, 1e305, np.nan])
    for y, want in ((1.95, [0.0, 0.0, np.inf, np.nan]), (0.62, [0.0, 1e-310 ** 0.62, 1e305 ** 0.62, np.nan])):
        rate = powers(y, np.resize(edges, lanes * 4))[:, 1]
        for got, x, w in zip(rate, np.resize(edges, lanes * 4), np.resize(want, lanes * 4)):
            assert (np.isnan(got) and np.isnan(w)) or got == pytest.approx(w, rel=1e-15, abs=0.0), (x, y, got)

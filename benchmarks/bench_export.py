"""Speed of the exported law per contact-point increment, and the README verification figure.

    python benchmarks/bench_export.py                  # C kernel and numpy law, N = 1, 5, 10, 48
    python benchmarks/bench_export.py --libm           # cost of the libm calls a segment update makes
    python benchmarks/bench_export.py --figure benchmarks/figures/export_verification.png
    python benchmarks/bench_export.py --accuracy           # law vs simulate against the host's dt
    python benchmarks/bench_export.py --drift              # C builds vs a long-double build, 1e6 increments

What it measures, with the C/PEEK card (configs/c_peek.yaml) compressed to N adaptive segments:

1. The C kernel (plyfit export --format c), compiled with ``cc -std=c99 -O2`` (the flags of the
   test, no -march, no fast-math: SSE2, two lanes), with ``-std=c99 -O3 -march=native`` (the
   machine's vector width: four lanes with AVX) and with ``-O3 -march=native`` in GCC's default
   GNU dialect, which also fuses a * b + c into one instruction where the machine has FMA (ISO
   -std=c99 does not: -ffp-contract=off), called once per point and increment as a host would: P = 1000
   points, each first slid 0.5 s at 125 mm/min with dt = 1e-3 s (past the peak: the kinetics of
   the thin segments run, the thick ones are still loading), then timed over increments of
   dt = 1e-6 s (explicit) and dt = 1e-3 s (implicit) at 125 mm/min +- 1 %. CPU time of the
   process (clock_gettime(CLOCK_PROCESS_CPUTIME_ID)), best of --repeats.
2. The numpy law (plyfit.physics.law.Law.step) over P = 1e5 points in the same state (one
   slid point tiled), dt = 1e-6 s, best of --repeats calls; also over P = 3000 points, whose
   state stays in the CPU cache between calls (the difference is memory traffic); and the
   exported module (plyfit export --format python, its ``step``) over P = 1e5 points.
3. --drift: rounding drift of the C kernel over 10^6 increments: each build (the flags of 1.)
   against the same kernel compiled in long double (every ``double`` of the generated files
   made ``long double``, <tgmath.h> for libm, the scalar build: the same equations and
   constants with 64-bit mantissas and libm's long-double functions). Histories: 125 mm/min at
   dt = 1e-6 s (1 s of sliding, through the peak), and at dt = 1e-5 s five periods of 2 s of
   125 mm/min, a 0.2 s stop, -60 mm/min (reversal) and 5 mm/min. Printed: the largest
   |tau - tau_ref| over all increments and at the last one, as a fraction of the peak.
4. --libm: ns per call of pow, exp, log, expm1, sqrt and a division in a loop of independent
   calls (cc -O2), the bound on what one segment update can cost.

Figures are point-updates per second (one point advanced by one increment, all N segments) and
ns per point-update. The machine is shared: compare figures from one run, not across runs; the
load average is printed before and after.
"""
from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import plyfit  # noqa: E402
from plyfit.export import c as c_target  # noqa: E402
from plyfit.export.common import ExportModel  # noqa: E402
from plyfit.export.reduce import reduce_order  # noqa: E402
from plyfit.physics.law import Law, drive  # noqa: E402

BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "plyfit_law.h"
static double cpu(void) { struct timespec t; clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
int main(int argc, char **argv)
{
    int P = atoi(argv[1]), steps = atoi(argv[2]), reps = atoi(argv[3]), n = plyfit_law_state_size();
    double dt = atof(argv[4]), v = 125.0 / 60.0, sink = 0.0, best = 1e300;
    double *s = malloc(sizeof(double) * (size_t)n * (size_t)P);
    int i, k, r;
    for (i = 0; i < P; i++) {
        plyfit_law_init(s + (size_t)i * n);
        for (k = 0; k < 500; k++) sink += plyfit_law_step(s + (size_t)i * n, 1e-3, v * 1e-3);
    }
    for (r = 0; r < reps; r++) {
        double t0 = cpu(), el;
        for (k = 0; k < steps; k++)
            for (i = 0; i < P; i++)
                sink += plyfit_law_step(s + (size_t)i * n, dt, v * (1.0 + 0.01 * (i % 3 - 1)) * dt);
        el = cpu() - t0;
        if (el < best) best = el;
    }
    printf("%.6e %.17g\n", best / ((double)P * steps), sink);
    free(s);
    return 0;
}
"""

FIG_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "plyfit_law.h"
int main(void)
{
    int n = plyfit_law_state_size();
    double *s = calloc((size_t)n, sizeof(double)), dt, ds;
    plyfit_law_init(s);
    while (scanf("%lf %lf", &dt, &ds) == 2) printf("%.17g\n", plyfit_law_step(s, dt, ds));
    free(s);
    return 0;
}
"""


DRIFT_C = r"""
#include <stdio.h>
#include <stdlib.h>
#include "plyfit_law.h"
#ifdef LONGREF
typedef long double real;
#else
typedef double real;
#endif
/* argv: dt, steps, history (0: 125 mm/min; 1: 2 s periods of 125, stop, -60, 5 mm/min).
 * Writes the stress after every increment as binary doubles to stdout. */
static double rate_mm_s(int hist, double t)
{
    double u = t - 2.0 * (double)(long)(t / 2.0);
    if (hist == 0 || u < 0.5) return 125.0 / 60.0;
    if (u < 0.7) return 0.0;
    return u < 1.5 ? -1.0 : 5.0 / 60.0;
}
int main(int argc, char **argv)
{
    double dt = atof(argv[1]), out;
    long k, steps = atol(argv[2]);
    int hist = atoi(argv[3]), n = plyfit_law_state_size();
    real *s = calloc((size_t)n, sizeof(real));
    (void)argc;
    plyfit_law_init(s);
    for (k = 0; k < steps; k++) {
        out = (double)plyfit_law_step(s, dt, rate_mm_s(hist, (double)k * dt) * dt);
        fwrite(&out, sizeof out, 1, stdout);
    }
    free(s);
    return 0;
}
"""


C_FLAGS = (("-std=c99 -O2", ["-std=c99", "-O2"]),
           ("-std=c99 -O3 -march=native", ["-std=c99", "-O3", "-march=native"]),
           ("-O3 -march=native", ["-O3", "-march=native"]))

LIBM_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <time.h>
static double cpu(void) { struct timespec t; clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
#define NX 1000
static double x[NX], y[NX];
#define T(name, expr) do { int r, k, i; double best = 1e300, t0; \
    for (r = 0; r < 20; r++) { t0 = cpu(); for (k = 0; k < 200; k++) for (i = 0; i < NX; i++) y[i] = expr; \
        t0 = cpu() - t0; if (t0 < best) best = t0; } \
    printf("%s %.3f %g\n", name, best / (200.0 * NX) * 1e9, y[7]); } while (0)
int main(void)
{
    int i;
    for (i = 0; i < NX; i++) x[i] = 0.5 + 1e-3 * i;
    T("pow", pow(x[i], 0.62)); T("exp", exp(-x[i])); T("log", log(x[i])); T("expm1", expm1(-x[i]));
    T("sqrt", sqrt(x[i])); T("division", 1.0 / x[i]);
    return 0;
}
"""


def _cc() -> str:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("no C compiler (cc or gcc) found")
    return cc


def compiler_version() -> str:
    out = subprocess.run([_cc(), "--version"], capture_output=True, text=True).stdout
    return out.splitlines()[0] if out else "?"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def compile_kernel(model, folder: Path, driver: str, name: str, flags=("-std=c99", "-O2")) -> Path:
    c_target.write(model, folder)
    (folder / f"{name}.c").write_text(driver)
    exe = folder / name
    subprocess.run([_cc(), *flags, "-o", str(exe), str(folder / f"{name}.c"),
                    str(folder / "plyfit_law.c"), "-lm"], check=True)
    return exe


def bench_c(card, segments, repeats, points=1000):
    rows = []
    print(f"C kernel: {compiler_version()}; P = {points} points, one call per point and increment")
    for n in segments:
        model = ExportModel.build(card, reduce_order(card, segments=n))
        with tempfile.TemporaryDirectory() as tmp:
            for label, flags in C_FLAGS:
                exe = compile_kernel(model, Path(tmp), BENCH_C, "bench", flags)
                for dt in (1e-6, 1e-3):
                    steps = max(2, int(2e6 / (points * max(n, 1))))
                    out = subprocess.run([str(exe), str(points), str(steps), str(repeats), repr(dt)],
                                         capture_output=True, text=True, check=True).stdout.split()
                    per = float(out[0])
                    rows.append((n, label, dt, per))
                    print(f"C kernel   N = {n:3d}  cc {label:27s} dt = {dt:g} s: {per * 1e9:8.1f} ns "
                          f"per point-update, {1.0 / per:10.3g} point-updates/s", flush=True)
    return rows


def _time_steps(step, state, ds, repeats, dt=1e-6):
    """Best CPU time of one step call over all points of ``state``, per point [s]."""
    step(state, dt, ds)
    p = state.shape[1]
    calls = max(1, 100_000 // p)
    best = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            step(state, dt, ds)
        best = min(best, (time.process_time() - t0) / calls)
    return best / p


def _exported_module(model, folder: Path):
    """Write plyfit_law.py (plyfit export --format python) to ``folder`` and import it."""
    import importlib.util
    from plyfit.export import python as py_target
    py_target.write(model, folder)
    name = f"plyfit_law_bench_{model.n_segments}"
    spec = importlib.util.spec_from_file_location(name, folder / "plyfit_law.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod                    # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def bench_numpy(card, segments, repeats, points):
    rows = []
    print(f"numpy law: dt = 1e-6 s, one Law.step call over all P points; the exported module "
          f"(plyfit export --format python) over P = {points}")
    for n in segments:
        model = ExportModel.build(card, reduce_order(card, segments=n))
        law = Law(model.constants)
        one = law.init(1)
        for _ in range(500):
            law.step(one, 1e-3, 125 / 60 * 1e-3)
        with tempfile.TemporaryDirectory() as tmp:
            module = _exported_module(model, Path(tmp))
        for label, step, sizes in (("numpy law", law.step, (points, 3000)),
                                   ("exported ", module.step, (points,))):
            for p in sizes:
                ds = 125 / 60 * 1e-6 * (1.0 + 0.01 * (np.arange(p) % 3 - 1))
                per = _time_steps(step, np.tile(one, (1, p)), ds, repeats)
                rows.append((n, label.strip(), p, per))
                print(f"{label}  N = {n:3d}  P = {p:6d}: {per * 1e9:8.1f} ns per point-update, "
                      f"{1.0 / per:10.3g} point-updates/s", flush=True)
    return rows


def bench_libm():
    with tempfile.TemporaryDirectory() as tmp:
        src, exe = Path(tmp) / "libm.c", Path(tmp) / "libm"
        src.write_text(LIBM_C)
        subprocess.run([_cc(), "-std=c99", "-O2", "-o", str(exe), str(src), "-lm"], check=True)
        out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    print(f"libm, {compiler_version()}, cc -std=c99 -O2, independent calls, ns per call:")
    for line in out.splitlines():
        name, ns, _ = line.split()
        print(f"  {name:9s} {float(ns):6.2f} ns")


def _long_double_sources(folder: Path):
    """Rewrite the generated plyfit_law.{c,h} in ``folder`` to long double (the reference)."""
    import re
    for name in ("plyfit_law.c", "plyfit_law.h"):
        f = folder / name
        text = re.sub(r"\bdouble\b", "long double", f.read_text())
        f.write_text(text.replace("#include <math.h>", "#include <tgmath.h>"))


def drift(card, segments=10, steps=1_000_000):
    """Largest deviation of each C build from its long-double build over ``steps`` increments."""
    model = ExportModel.build(card, reduce_order(card, segments=segments))
    print(f"rounding drift of the C kernel ({segments} segments) over {steps} increments: "
          f"max |tau - tau_long_double| over all increments, and at the last one, / peak")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        runs = {}
        for label, flags in (("long double", ["-std=c99", "-O2", "-DPLYFIT_LAW_SCALAR", "-DLONGREF"]),) + C_FLAGS:
            folder = tmp / label.replace(" ", "_").replace("=", "")
            folder.mkdir()
            c_target.write(model, folder)
            if label == "long double":
                _long_double_sources(folder)
            (folder / "drift.c").write_text(DRIFT_C)
            subprocess.run([_cc(), *flags, "-o", str(folder / "drift"), str(folder / "drift.c"),
                            str(folder / "plyfit_law.c"), "-lm"], check=True)
            runs[label] = folder / "drift"
        for dt, hist, what in ((1e-6, 0, "125 mm/min"), (1e-5, 1, "125, stop, -60, 5 mm/min")):
            out = {label: np.frombuffer(subprocess.run([str(exe), repr(dt), str(steps), str(hist)],
                                                       capture_output=True, check=True).stdout, float)
                   for label, exe in runs.items()}
            ref = out.pop("long double")
            peak = np.max(np.abs(ref))
            for label, tau in out.items():
                err = np.abs(tau - ref) / peak
                print(f"  dt = {dt:g} s, {what:24s} cc {label:27s}: max {err.max():.2e}, "
                      f"last {err[-1]:.2e} of the peak ({peak:.4g} Pa)", flush=True)


def figure(card, path: Path, segments: int | None):
    from plyfit.export.verify import plot_verification, verify
    model = ExportModel.build(card, reduce_order(card, segments=segments) if segments
                              else reduce_order(card, tolerance_pct=1.0))
    with tempfile.TemporaryDirectory() as tmp:
        exe = compile_kernel(model, Path(tmp), FIG_DRIVER, "drive")   # cc -std=c99 -O2

        def kernel(t, d):
            text = "\n".join(f"{a!r} {b!r}" for a, b in zip(np.diff(t).tolist(), np.diff(d).tolist()))
            out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
            return np.concatenate([[0.0], np.array(out.split(), dtype=float)])

        ver = verify(model, dt_s=1e-3, kernel=kernel, kernel_label="exported C kernel (cc -O2)")
    path.parent.mkdir(parents=True, exist_ok=True)
    plot_verification(ver, path, title=f"{card.name}: plyfit export --format c", segments=model.n_segments)
    e = ver.errors_pct()
    print(f"figure {path}: {model.n_segments} segments; C kernel vs simulate (same segments) "
          f"{e['kernel_vs_simulate_same_segments_pct']:.3g} %, segments vs full h(x) "
          f"{e['simulate_segments_vs_full_pct']:.3g} %, kernel vs full {e['kernel_vs_simulate_full_pct']:.3g} % of the peak")


def accuracy(card, segments=10):
    """Largest deviation of the law at host dt from converged simulate (4x steps), % of the peak."""
    from dataclasses import replace
    from plyfit.physics.model import SlidingHistory, integrate
    model = ExportModel.build(card, reduce_order(card, segments=segments))
    law = Law(model.constants)
    print(f"accuracy of the law in the host's increments ({segments} segments), max |law - simulate| "
          f"over the curve, % of the peak (simulate at 4x its default steps):")
    for rate, mm in ((5.0, 4.0), (25.0, 4.0), (125.0, 4.0)):
        hist = SlidingHistory.constant(rate, mm)
        tr = integrate(card.material, card.parameters, model.reduction.interlayer, [hist],
                       replace(card.options, resolution=4.0))[0]
        cells = []
        for dt in (1e-5, 1e-4, 1e-3, 1e-2, 5e-2, 1e-1):
            t_end = min(hist.duration_s, 0.6) if dt < 1e-4 else hist.duration_s
            t = np.arange(0, int(round(t_end / dt)) + 1) * dt
            tau = drive(law, t, hist.displacement_at(t))[:, 0]
            err = np.max(np.abs(tau[1:] - tr.sample(t[1:]))) / tr.shear_stress_Pa.max()
            cells.append(f"dt {dt:g}: {100 * err:.2g} %")
        print(f"  {rate:5g} mm/min  " + ", ".join(cells))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--card", default=str(ROOT / "configs" / "c_peek.yaml"))
    ap.add_argument("--segments", type=int, action="append", help="N to time (repeatable; default 1, 5, 10, 48)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points", type=int, default=100_000, help="points of the numpy law")
    ap.add_argument("--no-numpy", action="store_true")
    ap.add_argument("--figure", type=Path, help="write the verification figure (C kernel) here and stop")
    ap.add_argument("--figure-segments", type=int, help="segments of the figure (default: --tolerance 1)")
    ap.add_argument("--accuracy", action="store_true", help="print the accuracy against dt and stop")
    ap.add_argument("--libm", action="store_true", help="print the cost of the libm calls and stop")
    ap.add_argument("--drift", action="store_true", help="print the rounding drift of the C builds over 1e6 increments and stop")
    args = ap.parse_args(argv)
    card = plyfit.load_card(args.card)
    if args.figure:
        figure(card, args.figure, args.figure_segments)
        return
    if args.accuracy:
        accuracy(card)
        return
    if args.libm:
        bench_libm()
        return
    if args.drift:
        drift(card)
        return
    segs = args.segments or [1, 5, 10, 48]
    print(f"plyfit {plyfit.__version__}, {platform.python_implementation()} {platform.python_version()}, "
          f"numpy {np.__version__}, {cpu_model()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"card {args.card}; N = {', '.join(map(str, segs))} segments; 125 mm/min after 0.5 s of sliding; "
          f"CPU time, best of {args.repeats}")
    bench_c(card, segs, args.repeats)
    if not args.no_numpy:
        bench_numpy(card, segs, args.repeats, args.points)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()

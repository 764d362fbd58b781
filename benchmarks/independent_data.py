"""Test series from the INDEPENDENT generator (tests/blind/generator.py), for coverage studies.

The generator imports nothing from plyfit: its own Eqs. (1)-(11) of Pierik et al. 2024
integrated with ``solve_ivp`` over segment groups, its own fibre-gap h(x), its own tester
noise (AR(1) plus white, force in N) and its own v1 CSV writer. This module only arranges its
building blocks into the series the benchmarks need -- a test plan at one temperature, with
the parameters given (for a campaign: the laws evaluated at the temperature) -- and loads the
files with plyfit's loaders as a user would.

Where the generator comes from: ``tests/blind/generator.py`` when it is the independent one
(``GENERATOR_VERSION`` starting with "independent"), else the version on branch ``diagnose``
(``git show diagnose:tests/blind/generator.py``, read only, copied to a temporary file).

What is drawn per series (seeded): the noise model (AR(1) rho 0.95-0.99 per sample, 0.3-0.7 N,
white 0.15-0.35 N + 0.3-0.8 % of the force), the sampling rates, the tape's viscous level at
5 mm/min (+-2 %). Per specimen: its G and its overall stress level scatter by 2 % (s.d.),
and -- with ``hx="own"`` -- its own fibre-gap h(x) (4000 points); with ``hx="shared"`` all
specimens of the series share one realisation, which the fit is then given as the card's
h(x) (so the model is exact up to the specimen scatter and the noise: the setting that judges
the *statistical* intervals); ``hx="own_pooled"``: every specimen its own h(x), and the truth
carries 8 further realisations side by side (32000 points) as the family's h(x) for the card
(specimen-to-specimen h(x) variation is then specimen scatter the intervals must hold, with no
systematic card mismatch beyond the compression).
"""
from __future__ import annotations

import importlib.util
import math
import re
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
_GEN = None


def generator():
    """The independent generator module (module docstring: where it comes from)."""
    global _GEN
    if _GEN is not None:
        return _GEN
    path = ROOT / "tests" / "blind" / "generator.py"
    text = path.read_text() if path.exists() else ""
    if 'GENERATOR_VERSION = "independent' not in text:
        text = subprocess.run(["git", "-C", str(ROOT), "show", "diagnose:tests/blind/generator.py"],
                              capture_output=True, text=True, check=True).stdout
        path = Path(tempfile.gettempdir()) / "plyfit_independent_generator.py"
        path.write_text(text)
    if re.search(r"^\s*(import plyfit|from plyfit)", text, re.M):
        raise RuntimeError(f"{path} imports plyfit: not an independent generator")
    spec = importlib.util.spec_from_file_location("plyfit_independent_generator", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses look their module up there
    spec.loader.exec_module(mod)
    _GEN = mod
    return mod


def series_files(seed: int, plan, *, temperature_C: float = 385.0, params: dict | None = None,
                 hx: str = "own", travel_mm: float = 5.0, material: str = "C/PEEK",
                 tag: int = 0) -> tuple[list[tuple[str, str]], dict]:
    """v1 CSV texts [(name, text)] of one series and its truth.

    ``plan``: ((rate mm/min, specimens), ...); ``params``: G_Pa, k_min, a, m at this
    temperature (default the material's); ``tag`` separates the random streams of several
    series with one seed (the conditions of a campaign). Truth: the parameters, the shared
    h(x) [um] when ``hx="shared"``.
    """
    g = generator()
    m = dict(g.MATERIALS[material])
    p = {"G_Pa": m["G_Pa"], "k_min": m["k_min"], "a": m["a"], "m": m["m"], **(params or {})}
    rng = np.random.default_rng([seed, 7919, tag])
    mat = g.material_of(material, temperature_C - m["temperature_C"])
    mat0 = g.material_of(material)
    noise = g.NoiseModel.draw("ar1", rng)
    choice = int(rng.integers(0, 6))
    level_kPa = g.SLOW_LEVEL_KPA[material] * (1.0 + rng.uniform(-0.02, 0.02))
    shared = None
    if hx == "shared":
        shared = g.scale_to_level(g.fibre_gap_interlayer(np.random.default_rng([seed, 31, tag])), mat0, level_kPa)
    header = {**m, "temperature_C": temperature_C}
    spec = g.SeriesSpec(material=material, seed=seed, plan=tuple(plan), travel_mm=travel_mm)
    out = []
    for rate, n_rep in plan:
        for k in range(1, n_rep + 1):
            srng = np.random.default_rng([seed, int(rate * 10), k, tag])
            h_um = shared if hx == "shared" else g.scale_to_level(g.fibre_gap_interlayer(srng), mat0, level_kPa)
            h_m, w = g.segment_groups(h_um)
            sp = g.Specimen(mat, p["G_Pa"] * (1 + 0.02 * srng.standard_normal()), p["k_min"], p["a"], p["m"], h_m, w)
            level = 1.0 + 0.02 * srng.standard_normal()
            drive = g.Drive(rate)
            fs = g._sampling_hz(rate, choice)
            T = drive.duration_s(travel_mm)
            t = np.arange(0.0, T + 0.5 / fs, 1.0 / fs)
            t = t[t <= T + 1e-9]
            tau_kPa, _ = g.simulate_specimen(sp, drive, t)
            force = tau_kPa * level * 1e3 * g.INTERFACES * g.AREA_MM2 * 1e-6
            n_pre = int(round(0.5 * fs))
            tt = np.concatenate([np.arange(-n_pre, 0) / fs, t]) + n_pre / fs
            d = np.concatenate([np.zeros(n_pre), drive.position_mm(t)])
            f = noise.apply(np.concatenate([np.zeros(n_pre), force]), srng)
            d_meas = np.maximum.accumulate(np.maximum(np.round((d + srng.normal(0, 0.0004, d.size)) / 0.001) * 0.001, 0.0))
            out.append((f"T{temperature_C:g}_V{rate:g}_{k}.csv", g._v1_text(tt, d_meas, f, spec, header, rate, k)))
    pooled = None
    if hx == "own_pooled":   # the family's h(x): 8 other realisations side by side, for the card
        pooled = np.concatenate([g.scale_to_level(g.fibre_gap_interlayer(np.random.default_rng([seed, 97, tag, k])),
                                                  mat0, level_kPa) for k in range(8)])
    truth = {"G_Pa": p["G_Pa"], "k_min_per_s": p["k_min"], "a": p["a"], "m": p["m"],
             "h_um": shared if shared is not None else pooled, "generator": g.GENERATOR_VERSION}
    return out, truth


def write(folder: Path, files) -> list[str]:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in files:
        (folder / name).write_text(text)
        paths.append(str(folder / name))
    return paths


def card_with_interlayer(card, h_um):
    """The card with h(x) replaced by ``h_um`` (equal-width points, as an interlayer file)."""
    from plyfit.physics.interlayer import Interlayer
    full = Interlayer.uniform(np.asarray(h_um, float))
    return replace(card, interlayer_full=full, interlayer=full)


def load(paths, card):
    from plyfit.io.loaders import load_recordings
    return load_recordings(paths, card=card)


def arrhenius(value_ref: float, E_J_mol: float, T_C: float, T_ref_C: float) -> float:
    """p(T) = p_ref exp(-(E/R)(1/T - 1/T_ref)) (rate convention, written out here)."""
    R = 8.314462618
    return value_ref * math.exp(-(E_J_mol / R) * (1.0 / (T_C + 273.15) - 1.0 / (T_ref_C + 273.15)))

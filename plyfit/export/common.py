"""What every export target shares: the law's constants, the header text, number formatting."""
from __future__ import annotations

import math
import unicodedata
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template

from .. import __version__
from ..io.inputs import file_sha256
from ..physics.law import TAYLOR_BOUNDS, TAYLOR_REMAINDER, LawConstants, constants_from_card
from .reduce import Reduction

FORMATS = ("c", "abaqus", "table", "python")


@dataclass
class ExportModel:
    """A card bound to its reduced-order h(x): everything a target writes out."""

    card: object
    reduction: Reduction
    constants: LawConstants
    card_sha256: str | None

    @classmethod
    def build(cls, card, reduction: Reduction) -> "ExportModel":
        sha = file_sha256(card.path) if getattr(card, "path", None) is not None else None
        return cls(card, reduction, constants_from_card(card, reduction.interlayer), sha)

    @property
    def n_segments(self) -> int:
        return self.constants.n_segments

    @property
    def state_size(self) -> int:
        return self.constants.state_size


def taylor_thresholds() -> dict[int, float]:
    """Order K -> x_K of the one Taylor rule (:func:`plyfit.physics.law.taylor_threshold`).

    The C and Fortran generators write these numbers into their kernels, so every target takes
    exp(A t) v and exp(-dt/lambda) as a Taylor polynomial under the same rule as the numpy law.
    """
    return dict(TAYLOR_BOUNDS)


def taylor_rule_lines(used: str) -> list[str]:
    """The comment stating the rule and its derivation above the thresholds in a kernel's
    source; ``used`` says which orders that kernel takes where."""
    x = taylor_thresholds()
    exponent = round(math.log2(TAYLOR_REMAINDER))
    return [
        "Where exp is a Taylor polynomial (the rule of plyfit.physics.law.taylor_threshold, the",
        "same for the numpy law and every exported kernel). exp(B) v, B = A t of the kinetic step",
        "(A = [[-k_d, k_e], [k_d, -k_sum]], v = (Z^a, Z^d)) or B = -dt/lambda of the relaxation:",
        "the polynomial of order K leaves sum_{j>K} B^j/j!, and with x = ||B||_inf",
        "((k_sum + k_d) t; |B| for a scalar) and ||v||_inf <= 1 every component is within",
        f"x^(K+1)/(K+1)! e^x of exp(B) v. x_K solves x^(K+1)/(K+1)! e^x = 2^{exponent} (1/8 of the",
        "half-ulp rounding of a state of order 1: the polynomial is the exact step to rounding),",
        "rounded down to 3 digits: " + ", ".join(f"x_{k} = {v:.2e}" for k, v in x.items()) + ".",
    ] + used.splitlines()


def template(name: str) -> Template:
    """A template file of plyfit/export/templates/ (package data) as a string.Template."""
    return Template(resources.files("plyfit.export").joinpath("templates", name).read_text("utf-8"))


def c_double(x: float) -> str:
    """A float as a C literal that round-trips exactly (17 significant digits)."""
    s = repr(float(x))
    return s if any(ch in s for ch in ".en") else s + ".0"


def f_double(x: float) -> str:
    """A float as a Fortran double-precision literal (d exponent) that round-trips exactly."""
    s = repr(float(x))
    if "e" in s:
        mant, exp = s.split("e")
        return f"{mant}d{int(exp)}"
    return s + "d0"


def header_lines(model: ExportModel, target: str) -> list[str]:
    """The header every exported file starts with: card, provenance, what the law assumes."""
    card, red, c = model.card, model.reduction, model.constants
    prov = (card.raw or {}).get("provenance") or {}
    pressure = card.normal_pressure_kPa
    lines = [
        f"plyfit_law ({target}): transient ply-ply friction law exported by plyfit {__version__}",
        "Model: Pierik, Grouve, Wijskamp, Akkerman, Composites Part A 2024, 108040: wall slip that",
        "grows through a 3-state disentanglement model (Eqs. 6-10) over a White-Metzner matrix",
        "interlayer of thickness distribution h(x) (Eqs. 1-5), Cross viscosity (Eq. 11).",
        "",
        f"Card: {ascii_text(card.name)}",
    ]
    if card.source:
        lines += _wrap("Source: " + " ".join(ascii_text(card.source).split()))
    if card.path is not None:
        lines.append(f"Card file: {Path(card.path).name}" + (f" (sha256 {model.card_sha256})" if model.card_sha256 else ""))
    if prov:
        bits = [f"{k}={prov[k]}" for k in ("plyfit_version", "created", "seed") if prov.get(k) is not None]
        metrics = prov.get("metrics") or {}
        if metrics.get("rmse_kPa") is not None:
            bits.append(f"rmse_kPa={metrics['rmse_kPa']:.4g}")
        if metrics.get("converged") is not None:
            bits.append(f"converged={metrics['converged']}")
        lines += _wrap("Provenance (fit): " + ", ".join(bits))
        if prov.get("command"):
            lines += _wrap("Fit command: " + str(prov["command"]))
    else:
        lines.append("Provenance: none in the card (not written by plyfit fit)")
    lines += [
        f"Parameters: G = {c.G_Pa:.6g} Pa, k_min = {c.k_min_per_s:.6g} 1/s, a = {c.a:.6g} (1/s)/(mm/s)^m,",
        f"  m = {c.m:.6g}; tau_c2 = {c.tau_c2_Pa:.6g} Pa, tau_y = {c.tau_y_Pa:.6g} Pa; Cross eta0 = "
        f"{c.eta0_Pa_s:.6g} Pa s at {c.temperature_C:g} C,",
        f"  tau* = {c.tau_star_Pa:.6g} Pa, n = {c.n:.6g}; gdot_c = {c.gdot_c_per_s:.6g} 1/s (Eq. 9); "
        f"slip onset: {c.slip_onset}.",
        f"Segments: {model.n_segments} adaptive segments of the card's h(x) ({red.full_points} points):",
        f"  max deviation {red.error_pct:.3g} % of the peak from the full h(x) at 5, 25, 40, 60, 125 mm/min",
        "  and a 5 -> 125 mm/min jump " + (f"(forced with --segments)." if red.forced else
                                          f"(tolerance {red.tolerance_pct:g} %"
                                          + ("" if red.met else ", NOT reached") + ")."),
        "Units: time s, slip mm, stress and traction Pa, temperature C.",
        "",
        "What the law assumes (beyond the paper, which treats constant forward sliding):",
        "- No normal-pressure dependence: the traction does not change with contact pressure",
        "  (" + (f"this card: {pressure:g} kPa; " if pressure is not None else "")
        + "the paper tests at 15 kPa).",
        "- Isotropic in-plane: the slip velocity V is a vector; each segment carries the in-plane shear",
        "  stress vector, tau + lambda dtau/dt = eta(|g|) g with g = (V - 2 V_s)/h, V_s along V,",
        "  lambda = eta/G; the slip kinetics are driven by |V|. 1D is the same along one axis.",
        "- Stop (V = 0): the stress relaxes with lambda0 = eta0/G; the slip states keep evolving at",
        "  k_min (Eq. 10 at V = 0); nothing is reset, so a restart shows a lower peak.",
        "- Reversal: the signed stress relaxes through zero towards the new direction; the slip states",
        "  are direction-free. Slip onset where |tau_12| first reaches tau_c2 in a segment.",
        "- tau_y opposes the current slip direction, or the last one at rest (0 on a virgin interface).",
    ]
    if c.has_temperature_shift:
        lines += [f"- Temperature: eta0 shifts by exp(E/R (1/T - 1/T_card)), E = {c.activation_energy_J_mol:.6g}"
                  f" J/mol, T_card = {c.temperature_C:g} C,",
                  "  gdot_c by 1/a_T; G, tau_c2, tau_y, k_min, a, m stay at the card's values."]
    else:
        lines.append("- Temperature: the card has no Arrhenius shift: the law is for the card's temperature.")
    if card.effects:
        lines.append("- The card's extra effects (" + ", ".join(sorted(card.effects))
                     + ") are NOT part of the law (nor of plyfit simulate).")
    lines += [
        "- Accuracy in the host's increments: 2nd order in dt, stable for any dt. At 125 mm/min the",
        "  largest deviation from the converged curve is 0.002 % at dt = 1e-3 s, 0.3 % at 1e-2 s,",
        "  6 % at 5e-2 s (0.07 % at 25 mm/min even at 0.1 s): keep dt * k_max(V) <= 0.2 and the",
        "  slip per increment <= 0.02 mm for 0.5 % (benchmarks/bench_export.py --accuracy).",
        "",
        f"State: {model.state_size} doubles per contact point, all zero for a virgin interface:",
        "  [0] e_x, [1] e_y (last slip direction), [2] previous dt [s], then per segment j (N = "
        f"{model.n_segments}):",
        "  [3+j] tau_x, [3+N+j] tau_y [Pa], [3+2N+j] 1 - Z^a, [3+3N+j] Z^d, [3+4N+j] 1 - Z^a at the",
        "  previous step, [3+5N+j] onset code (0: tau_c2 not reached; >= 1: kinetics run, code - 1 s",
        "  of credit). The same layout as plyfit.physics.law and the other exported kernels.",
    ]
    return lines


def ascii_text(text) -> str:
    """``text`` in ASCII for the headers of exported source files, which any compiler and
    editor must read ('385 °C' -> '385 C', as the header writes every temperature; dashes
    '-', accents dropped, anything else '?')."""
    s = str(text).replace("°C", "C").replace("°", "deg").replace("\u2013", "-").replace("\u2014", "-")
    s = unicodedata.normalize("NFKD", s)
    return "".join(ch for ch in s if not unicodedata.combining(ch)).encode("ascii", "replace").decode("ascii")


def _wrap(text: str, width: int = 94, indent: str = "  ") -> list[str]:
    words, out, line = text.split(), [], ""
    for w in words:
        if line and len(line) + 1 + len(w) > width:
            out.append(line)
            line = indent + w
        else:
            line = f"{line} {w}" if line else w
    if line:
        out.append(line)
    return out


def comment_block(lines: list[str], prefix: str) -> str:
    """Lines with a comment prefix (` * ` for C, `c ` for Fortran, `# ` for Python)."""
    return "\n".join((prefix + ln).rstrip() for ln in lines)

"""Matrix interlayer thickness distribution h(x) (Sections 3.1 and 6.2 of Pierik et al. 2024).

An :class:`Interlayer` is a set of segments, each with a thickness ``h_m`` [m] and a
width fraction ``weight`` (summing to 1). The model treats each segment as an
independent 1-D shear flow, so only the distribution of h matters, not the order:
h(x) may be sorted and compressed to N equal-width segments (Fig. 12a).
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InterlayerError


@dataclass(frozen=True)
class Interlayer:
    """Segments of the matrix interlayer: thickness ``h_m`` [m] and width fraction ``weight``."""

    h_m: np.ndarray
    weight: np.ndarray

    def __post_init__(self):
        h = np.asarray(self.h_m, dtype=float).ravel()
        w = np.asarray(self.weight, dtype=float).ravel()
        if h.size == 0:
            raise InterlayerError("the interlayer has no segments")
        if w.shape != h.shape:
            raise InterlayerError("h_um and weight must have the same length")
        if not np.all(np.isfinite(h)) or np.any(h <= 0):
            raise InterlayerError("interlayer thickness must be finite and > 0")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise InterlayerError("weights must be finite, >= 0 and not all zero")
        object.__setattr__(self, "h_m", h)
        object.__setattr__(self, "weight", w / w.sum())

    @classmethod
    def uniform(cls, h_um) -> "Interlayer":
        """Equal-width segments of the given thicknesses [um]."""
        h = np.atleast_1d(np.asarray(h_um, dtype=float)) * 1e-6
        return cls(h, np.ones_like(h))

    @property
    def n_segments(self) -> int:
        return int(self.h_m.size)

    @property
    def h_um(self) -> np.ndarray:
        return self.h_m * 1e6

    def mean_inverse_h_per_m(self) -> float:
        """Width-weighted <1/h> [1/m]; the initial slope of the model is G V <1/h>."""
        return float(np.sum(self.weight / self.h_m))

    def mean_h_m(self) -> float:
        return float(np.sum(self.weight * self.h_m))

    def sorted(self) -> "Interlayer":
        order = np.argsort(self.h_m, kind="stable")
        return Interlayer(self.h_m[order], self.weight[order])

    def compressed(self, n_segments: int, method: str = "area") -> "Interlayer":
        """Sort h(x) and replace it by at most ``n_segments`` segments.

        ``method="area"`` (the paper's, Section 6.2 and Fig. 12a): equal-width segments whose
        height is the mean of the sorted h(x) over the segment, so the enclosed area is kept.
        The response is dominated by the thin segments (stress ~ 1/h), so this converges
        only like 1/N (about 1 % peak error with 50 segments).

        ``method="adaptive"``: segment boundaries put an equal share of the integral of
        w/sqrt(h) in each segment (narrow segments where h is small) and each segment's
        height is the harmonic mean of h over it, which keeps <1/h> -- and so the start-up
        slope G V <1/h> -- exact. About 0.05 % peak error with 50 segments; used by the fit.
        """
        if n_segments < 1:
            raise InterlayerError(f"segments must be >= 1, got {n_segments}")
        s = self.sorted()
        if n_segments >= s.n_segments:
            return s
        if method == "area":
            edges_w = np.concatenate([[0.0], np.cumsum(s.weight)])
            edges_w[-1] = 1.0
            area = np.concatenate([[0.0], np.cumsum(s.weight * s.h_m)])
            bounds = np.linspace(0.0, 1.0, n_segments + 1)
            # Cumulative area is piecewise linear in the width coordinate (h constant per point).
            a_b = np.interp(bounds, edges_w, area)
            h = np.diff(a_b) / np.diff(bounds)
            return Interlayer(h, np.full(n_segments, 1.0 / n_segments))
        if method == "adaptive":
            share = np.cumsum(s.weight / np.sqrt(s.h_m))
            cuts = np.searchsorted(share / share[-1], np.linspace(0, 1, n_segments + 1)[1:-1])
            groups = [g for g in np.split(np.arange(s.n_segments), cuts) if g.size]
            w = np.array([s.weight[g].sum() for g in groups])
            inv = np.array([np.sum(s.weight[g] / s.h_m[g]) for g in groups])
            return Interlayer(w / inv, w)
        raise InterlayerError(f"compression method must be 'area' or 'adaptive', got {method!r}")


def load_interlayer_csv(path: str | Path) -> Interlayer:
    """Read an interlayer file: column ``h_um`` [um], optional ``weight``; ``#`` lines are comments."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InterlayerError("interlayer file not found", source=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InterlayerError(f"cannot read interlayer file ({exc.__class__.__name__})",
                              source=str(path)) from None
    return parse_interlayer_text(text, source=str(path))


def parse_interlayer_text(text: str, source: str = "<interlayer>") -> Interlayer:
    lines = text.splitlines()
    header_idx = None
    for i, line in enumerate(lines):
        if line.strip() and not line.lstrip().startswith("#"):
            header_idx = i
            break
    if header_idx is None:
        raise InterlayerError("no header line with column h_um", source=source)
    cols = [c.strip() for c in lines[header_idx].split(",")]
    if "h_um" not in cols:
        raise InterlayerError(f"expected a column 'h_um', found {cols}", source=source,
                              line=header_idx + 1)
    ih = cols.index("h_um")
    iw = cols.index("weight") if "weight" in cols else None
    h, w = [], []
    for j in range(header_idx + 1, len(lines)):
        raw = lines[j].strip()
        if not raw or raw.startswith("#"):
            continue
        parts = [p.strip() for p in raw.split(",")]
        if len(parts) != len(cols):
            raise InterlayerError(f"expected {len(cols)} fields, found {len(parts)}",
                                  source=source, line=j + 1)
        try:
            hv = float(parts[ih])
            wv = float(parts[iw]) if iw is not None else 1.0
        except ValueError:
            raise InterlayerError(f"not a number: {raw!r}", source=source, line=j + 1) from None
        if not np.isfinite(hv) or hv <= 0:
            raise InterlayerError(f"h_um must be a finite number > 0, got {parts[ih]}",
                                  source=source, line=j + 1)
        if not np.isfinite(wv) or wv < 0:
            raise InterlayerError(f"weight must be a finite number >= 0, got {parts[iw]}",
                                  source=source, line=j + 1)
        h.append(hv)
        w.append(wv)
    if not h:
        raise InterlayerError("no data rows below the header", source=source)
    if sum(w) <= 0:
        raise InterlayerError("weights are all zero", source=source)
    return Interlayer(np.array(h) * 1e-6, np.array(w))


def interlayer_to_csv(inter: Interlayer, header_lines: list[str] | None = None) -> str:
    buf = io.StringIO()
    for line in header_lines or []:
        buf.write(f"# {line}\n")
    buf.write("h_um,weight\n")
    for h, w in zip(inter.h_um, inter.weight):
        buf.write(f"{h:.6g},{w:.6g}\n")
    return buf.getvalue()


def generate_interlayer(*, fibre_radius_um: float = 3.5, fibre_volume_fraction: float = 0.59,
                        width_um: float = 500.0, points: int = 1000, min_gap_um: float = 0.05,
                        seed: int = 0) -> Interlayer:
    """Generate h(x) as the gap between the fibre envelopes of two plies pressed together.

    Each ply's surface is built from three rows of fibres (radius r) in a jittered hexagonal
    arrangement whose in-row spacing s = r sqrt(2 pi / (sqrt(3) V_f)) gives the fibre volume
    fraction V_f; surface fibres are recessed by a random depth (|N(0, 0.3 r)|) and shifted
    sideways (N(0, 0.15 s)). The envelope of a ply is the fibre surface closest to the
    interface at each x; h(x) is the distance between the two envelopes, with the plies
    brought together until the closest approach equals ``min_gap_um`` (the matrix film left
    where fibres of both plies nearly touch). Deterministic for a given ``seed``.
    """
    if fibre_radius_um <= 0 or not (0 < fibre_volume_fraction < 0.9069):
        raise InterlayerError("fibre radius must be > 0 and volume fraction in (0, 0.907)")
    if width_um <= 0 or points < 2 or min_gap_um <= 0:
        raise InterlayerError("width and minimum gap must be > 0 and points >= 2")
    rng = np.random.default_rng(seed)
    r = fibre_radius_um
    s = r * np.sqrt(2.0 * np.pi / (np.sqrt(3.0) * fibre_volume_fraction))
    pitch = s * np.sqrt(3.0) / 2.0
    x = (np.arange(points) + 0.5) * width_um / points

    def envelope(sign: float) -> np.ndarray:
        # Distance from the mid-plane to the nearest fibre surface, for one ply.
        env = np.full(points, np.inf)
        n_fib = int(np.ceil(width_um / s)) + 4
        for row in range(3):
            xc = (np.arange(n_fib) - 2) * s + (0.5 * s if row % 2 else 0.0) + rng.uniform(0, s)
            xc = xc + rng.normal(0.0, 0.15 * s, n_fib)
            yc = r + row * pitch + np.abs(rng.normal(0.0, 0.3 * r, n_fib))
            dx = x[None, :] - xc[:, None]
            inside = np.abs(dx) < r
            depth = np.where(inside, yc[:, None] - np.sqrt(np.clip(r * r - dx * dx, 0, None)),
                             np.inf)
            env = np.minimum(env, depth.min(axis=0))
        # Gaps not covered by any fibre (rare): fall back to the deepest row's centre line.
        env[~np.isfinite(env)] = r + 2 * pitch
        return env

    gap = envelope(+1.0) + envelope(-1.0)
    h = gap - gap.min() + min_gap_um
    return Interlayer(h * 1e-6, np.ones(points))

"""Reading a ``plyfit fit`` output folder back: fit.json, card.fitted.yaml and the recordings.

fit.json records every recording as it was named on the fit's command line (relative to the
folder the fit ran in) with its SHA-256. A relative name is looked for in the current folder,
then in the fit folder and its parent; the first file whose hash matches is used. A file that
is found but differs from the one fitted is refused (the prediction would be about other
data), and so is a recording that was read from standard input.
"""
from __future__ import annotations

import json
import shlex
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UsageError
from ..fit.predictor import ParameterSpec
from ..io.inputs import file_sha256, is_stdin
from ..io.card import Card, load_card
from ..io.recording import Recording


@dataclass
class FitFolder:
    """A fit folder as the design needs it."""

    path: Path
    doc: dict
    card: Card
    recordings: list[Recording]
    recording_paths: list[Path]
    specs: list[ParameterSpec]          # all parameters, fitted values, the fit's bounds
    free: list[str]
    segments: int
    grid_points: int
    weights: str
    robust: bool
    warnings: list[str] = field(default_factory=list)

    @property
    def values(self) -> dict[str, float]:
        return {s.name: s.value for s in self.specs}


def _option(tokens: list[str], name: str) -> str | None:
    """Value of ``--name VALUE`` (or ``--name=VALUE``) in a tokenised command line."""
    for k, tok in enumerate(tokens):
        if tok == name and k + 1 < len(tokens):
            return tokens[k + 1]
        if tok.startswith(name + "="):
            return tok.split("=", 1)[1]
    return None


def _resolve(name: str, sha: str | None, folder: Path, where: str, path: str | None = None) -> Path:
    """The recording ``name`` of fit.json: as given (absolute, or relative to the current folder,
    the fit folder or its parent), else at its absolute ``path`` recorded by the fit (a fit run
    from another folder, e.g. a campaign's condition folder); the first whose SHA-256 matches."""
    if is_stdin(name):
        raise UsageError("the fit read this recording from standard input; plyfit design needs the "
                         "recordings as files (rerun the fit with file names)", source=where)
    p = Path(name)
    tries = [p] if p.is_absolute() else [Path.cwd() / p, folder / p, folder.parent / p]
    if path and Path(path).is_absolute() and Path(path) not in tries:
        tries.append(Path(path))
    found = [t for t in tries if t.is_file()]
    if not found:
        raise UsageError(f"recording {name} named in fit.json not found (looked in "
                         f"{', '.join(str(t.parent) for t in tries)})", source=where)
    for t in found:
        if sha is None or file_sha256(t) == sha:
            return t
    raise UsageError(f"recording {found[0]} differs from the one fitted (SHA-256 in fit.json "
                     f"{sha[:12]}..., file {file_sha256(found[0])[:12]}...); refit it first", source=where)


def load_fit_folder(path: str | Path) -> FitFolder:
    """Read fit.json, card.fitted.yaml and the recordings of a ``plyfit fit --out`` folder."""
    from ..io.loaders import load_recording

    folder = Path(path)
    if not folder.is_dir():
        raise UsageError("not a folder; expected the output folder of plyfit fit", source=str(folder))
    fj = folder / "fit.json"
    if not fj.is_file():
        raise UsageError("no fit.json here; expected the output folder of plyfit fit --out",
                         source=str(folder))
    try:
        doc = json.loads(fj.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"cannot read fit.json ({exc})", source=str(fj)) from None
    for key in ("parameters", "recordings", "settings", "metrics"):
        if not isinstance(doc.get(key), (dict, list)):
            raise UsageError(f"fit.json has no '{key}'; expected a fit.json written by plyfit fit",
                             source=str(fj))
    card_path = folder / "card.fitted.yaml"
    if not card_path.is_file():
        raise UsageError("card.fitted.yaml missing from the fit folder", source=str(folder))
    card = load_card(card_path)
    tokens = shlex.split(doc.get("command") or "")
    columns = _option(tokens, "--columns")
    rate = _option(tokens, "--rate")
    grid = _option(tokens, "--grid-points")
    segments = (doc.get("model") or {}).get("segments") or _option(tokens, "--segments") or 48
    paths, recs = [], []
    for row in doc["recordings"]:
        p = _resolve(str(row.get("file")), row.get("sha256"), folder, str(fj), row.get("path"))
        rec = load_recording(p, columns=columns, rate_mm_min=float(rate) if rate else None, card=card)
        if abs(rec.rate_mm_min / float(row["rate_mm_min"]) - 1.0) > 1e-6:
            raise UsageError(f"recording {p} loads at {rec.rate_mm_min:g} mm/min, fit.json says "
                             f"{row['rate_mm_min']:g}", source=str(fj))
        rec.source = str(row.get("file"))
        paths.append(p)
        recs.append(rec)
    specs, free = [], []
    for name, prm in doc["parameters"].items():
        try:
            specs.append(ParameterSpec(name, float(prm["value"]), float(prm["lower"]), float(prm["upper"]),
                                       log=bool(prm.get("log_scale", True)), free=bool(prm["free"]),
                                       unit=prm.get("unit") or ""))
        except (KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"fit.json: parameters.{name}: expected value, lower, upper, free ({exc})",
                             source=str(fj)) from None
        if prm["free"]:
            free.append(name)
    from ..physics.model import PARAMETER_NAMES
    extra = [n for n in free if n not in PARAMETER_NAMES]
    if extra or card.effects:
        what = ", ".join(extra) if extra else ", ".join(sorted(card.effects))
        raise UsageError(f"the fit carries effects ({what}; a plyfit diagnose folder?): plyfit design predicts "
                         f"for the paper's model with {', '.join(PARAMETER_NAMES)} only", source=str(folder))
    settings = doc["settings"]
    warnings = []
    if settings.get("robust"):
        warnings.append("the fit was robust (soft-l1 loss): the prediction uses least-squares "
                        "weights, i.e. it ignores the down-weighting of outlying bins")
    if not doc["metrics"].get("converged", True):
        warnings.append("the fit did not converge: the prediction is linearised around its last point")
    return FitFolder(path=folder, doc=doc, card=card, recordings=recs, recording_paths=paths,
                     specs=specs, free=free, segments=int(segments),
                     grid_points=int(grid) if grid else 160, weights=str(settings.get("weights", "equal")),
                     robust=bool(settings.get("robust")), warnings=warnings)

"""Run one export: reduced order, the target's files, the verification figure, export.json."""
from __future__ import annotations

import json
from pathlib import Path

from .. import __version__
from ..physics.model import PARAMETER_NAMES
from ..errors import UsageError
from . import abaqus, c, python, table
from .common import FORMATS, ExportModel
from .reduce import reduce_order
from .verify import FIGURE, plot_verification, verify

TARGETS = {"c": c, "abaqus": abaqus, "table": table, "python": python}
DOCUMENT = "export.json"


def export(card, fmt: str, stage: Path, *, tolerance_pct: float = 1.0, segments: int | None = None,
           card_path: str | None = None, figure: bool = True) -> dict:
    """Write the files of target ``fmt`` into ``stage`` (an OutputDir staging folder); return export.json."""
    if fmt not in FORMATS:
        raise UsageError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    reduction = reduce_order(card, tolerance_pct=tolerance_pct, segments=segments)
    model = ExportModel.build(card, reduction)
    files = TARGETS[fmt].write(model, stage)
    doc = {
        "plyfit_version": __version__, "format": fmt, "card": card_path, "card_sha256": model.card_sha256,
        "material": card.name, "temperature_C": card.temperature_C,
        "parameters": {n: float(getattr(card.parameters, n)) for n in PARAMETER_NAMES},
        "files": list(files),
        "reduction": reduction.as_dict(),
        "state_size": model.state_size,
        "temperature_shift": model.constants.has_temperature_shift,
        "warnings": [],
    }
    if fmt == "abaqus":
        doc["abaqus"] = {"n_states": abaqus.n_states(model), "keywords": abaqus.keywords(model)}
    if fmt == "table":
        doc["note"] = "tables use the card's own h(x) (as plyfit simulate); the reduction is for kernels"
    if not reduction.met:
        doc["warnings"].append(f"no compression up to {len(reduction.tried)} segments reached "
                               f"{reduction.tolerance_pct:g} %; using {reduction.n_segments} "
                               f"({reduction.error_pct:.3g} %)")
    if card.effects:
        doc["warnings"].append("the card's extra effects (" + ", ".join(sorted(card.effects))
                               + ") are not part of the exported law")
    if figure:
        ver = verify(model)
        plot_verification(ver, Path(stage) / FIGURE, title=card.name, segments=model.n_segments)
        doc["verification"] = {"figure": FIGURE, "history": "forming-like: 200, 20, 300 mm/min, "
                               "stop 1 s, 100 mm/min", **ver.errors_pct()}
        doc["files"].append(FIGURE)
    (Path(stage) / DOCUMENT).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    doc["files"].append(DOCUMENT)
    return doc

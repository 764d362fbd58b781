"""``plyfit report``: one self-contained HTML report (and optionally a PDF) of an output folder.

The report is a pure function of the files of one folder (:mod:`.folder` reads them):

1. :func:`~.folder.load_folder` -- the parsed files, with notes on what is missing;
2. :func:`~.analysis.analyse` -- the numbers derived from them (rate groups, features, ...);
3. the sections (:mod:`.sections`, one module each) turn both into blocks (:mod:`.blocks`)
   and draw their figures (:mod:`.figures`);
4. :mod:`.html` renders the blocks as one HTML page, :mod:`.pdf` as an A4 document.

Numbers are printed with 4 significant digits. The report carries no time stamp of its own,
so the same folder always gives the same HTML and PDF, byte for byte; the date shown is the fit's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .. import __version__
from . import html, sections
from .analysis import RATE_CSV, analyse, rate_dependence_csv
from .blocks import Section
from .context import Context
from .folder import check_folder, load_folder
from .text import degrees

REPORT_HTML = "report.html"
CITATION = "Pierik, Grouve, Wijskamp, Akkerman, Composites Part A 2024, 108040"

__all__ = ["REPORT_HTML", "RATE_CSV", "Report", "build_report", "check_folder", "load_folder"]


@dataclass
class Report:
    """A built report: the HTML text, the PDF bytes (or None), the rate-dependence CSV (None
    where the folder has no constant-rate curves, e.g. export and design folders) and the figures."""

    html: str
    csv: str | None
    pdf: bytes | None
    figures: list[str]
    notes: list[str]


def build_report(path: str | Path, *, pdf: bool = False, csv_name: str = RATE_CSV) -> Report:
    """Load, analyse, draw and render the report of one output folder (nothing is written)."""
    from ..plots.style import pyplot
    plt = pyplot()

    folder = load_folder(path)
    a = analyse(folder)
    a.csv_name = csv_name
    ctx = Context(folder, a, keep_figures=pdf)
    try:
        built = [Section(key, title, module.build(ctx)) for key, title, module in sections.for_folder(folder)]
        kind = ("simulation" if folder.kind == "simulate" else "export" if folder.kind == "export" else
                "campaign" if folder.kind == "campaign" else
                "design" if folder.kind == "design" else
                "fit and diagnosis" if folder.diagnosis is not None else "fit")
        title = f"plyfit report: {degrees(a.card_name)}" if a.card_name else "plyfit report"
        subtitle = (f"Report of a plyfit {kind} output folder, made with plyfit {__version__}. "
                    f"Model: {CITATION}.")
        html_text = html.render(title, subtitle, built, ctx.figures)
        pdf_bytes = None
        if pdf:
            from . import pdf as pdf_doc
            pdf_bytes = pdf_doc.render(title, subtitle, built, ctx.figures, folder_name=folder.path.name)
    finally:
        for f in ctx.figures.values():
            if f.fig is not None:
                plt.close(f.fig)
    csv = None
    if a.rate_rows:
        csv = rate_dependence_csv(a.rate_rows, measured="simulated" if folder.kind == "simulate" else "measured")
    return Report(html_text, csv, pdf_bytes, list(ctx.figures), list(folder.notes) + a.notes)

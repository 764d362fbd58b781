"""Loading the inputs of a command: the card (:func:`load_card_for_command`), and the
recordings with the options every loading command shares (:func:`load_for_command`). Both
report what the loaders noticed in one way: ``plyfit: warning: <file>: <warning>`` on stderr.

A command declares the recording options with the ``Annotated`` aliases below, bundles them
with :class:`LoadOptions` and calls :func:`load_for_command`. All checks live in
:mod:`plyfit.io`; nothing numeric happens here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Optional, Sequence

import typer

from .app import warn

ColumnsOption = Annotated[Optional[str], typer.Option(
    "--columns", help="Map column names, e.g. 'time=Zeit,displacement=Weg:mm,force=Kraft:kN'.")]
RateOption = Annotated[Optional[float], typer.Option(
    "--rate", help="Sliding rate [mm/min] of all recordings (overrides header and file name; "
    "ignored, with a warning, for a varying-rate recording).")]
SkipRowsOption = Annotated[int, typer.Option(
    "--skip-rows", help="Ignore this many lines at the top of each recording (metadata lines "
    "that do not start with '#').")]
HeaderRowOption = Annotated[Optional[int], typer.Option(
    "--header-row", help="Line number (1 = first) of the column header in each recording.")]
TemperatureOption = Annotated[Optional[float], typer.Option(
    "--temperature", "-T", metavar="C", help="Evaluate the card at this temperature [C] first: eta0 by its "
    "Arrhenius shift, G, k_min, a, m (and tau_c2, tau_y) by its temperature_laws (plyfit campaign's "
    "card.campaign.yaml); a warning outside the laws' range.")]
UnitsRowOption = Annotated[bool, typer.Option(
    "--units-row", help="The line under the header holds the units (e.g. 's;mm;kN'); detected "
    "without this flag when every cell of it is a unit.")]
EncodingOption = Annotated[Optional[str], typer.Option(
    "--encoding", help="Text encoding of the recordings, e.g. cp1252 or latin-1 (default UTF-8, "
    "or UTF-16 with a BOM).")]


@dataclass(frozen=True)
class LoadOptions:
    """How to read the recordings of one command (the shared loading options)."""

    columns: str | None = None
    rate_mm_min: float | None = None
    skip_rows: int = 0
    header_row: int | None = None
    units_row: bool = False
    encoding: str | None = None

    def loader_kwargs(self) -> dict:
        """Keyword arguments of :func:`plyfit.io.loaders.load_recordings`."""
        from ..io.loaders import ReadOptions

        return {"columns": self.columns, "rate_mm_min": self.rate_mm_min,
                "read": ReadOptions(skip_rows=self.skip_rows, header_row=self.header_row,
                                    units_row=self.units_row, encoding=self.encoding)}

    def command_args(self) -> list[str]:
        """The options as command-line arguments (for the reproducing command line)."""
        args: list[str] = []
        if self.columns:
            args += ["--columns", self.columns]
        if self.rate_mm_min is not None:
            args += ["--rate", f"{self.rate_mm_min:g}"]
        if self.skip_rows:
            args += ["--skip-rows", str(self.skip_rows)]
        if self.header_row is not None:
            args += ["--header-row", str(self.header_row)]
        if self.units_row:
            args.append("--units-row")
        if self.encoding:
            args += ["--encoding", self.encoding]
        return args


def load_for_command(recordings: Sequence[str], card, options: LoadOptions, progress):
    """Load the recordings of a command; every loading warning goes to ``progress.note``.

    Returns ``(recordings, warnings)``: the :class:`~plyfit.io.recording.Recording` list and
    the warnings as ``"<file>: <warning>"`` lines (for fit.json and diagnosis.json).
    """
    from ..io.loaders import load_recordings

    recs = load_recordings(recordings, card=card, **options.loader_kwargs())
    warnings = []
    for rec in recs:
        for w in rec.warnings:
            line = f"{rec.source}: {w}"
            warnings.append(line)
            progress.note(line)
    return recs, warnings


def note_card_warnings(card, card_path, note=warn) -> list[str]:
    """Pass every warning of ``card`` (e.g. its temperature laws used outside their range) to
    ``note`` as ``"<card_path>: <warning>"``; return those lines (for the command's JSON)."""
    lines = [f"{card_path}: {w}" for w in card.warnings]
    for line in lines:
        note(line)
    return lines


def load_card_for_command(card_path, note=warn, temperature: float | None = None):
    """Load the card of a command, evaluated at ``temperature`` [C] when given (``--temperature``:
    :func:`plyfit.io.temperature_laws.card_at_temperature`), and report its warnings
    (:func:`note_card_warnings`, of the card at that temperature).

    Returns ``(card, warning_lines)``.
    """
    from ..io.card import load_card
    from ..io.temperature_laws import card_at_temperature

    card = load_card(card_path)
    lines = []
    if temperature is not None:
        card = card_at_temperature(card, temperature)
        if not card.raw.get("temperature_laws"):
            lines.append(f"{card_path}: has no temperature_laws: G, k_min, a, m, tau_c2 and tau_y are the card's; "
                         f"only eta0 follows the temperature ({temperature:g} C)")
            note(lines[-1])
    return card, lines + note_card_warnings(card, card_path, note)

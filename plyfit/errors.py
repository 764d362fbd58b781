"""One exception family for everything a user can get wrong.

The CLI turns any :class:`PlyfitError` into a single line on stderr,
``plyfit: error: <file>[:<line>]: <message>``, and an exit code, in one place
(:func:`plyfit.cli.main`).  Library code raises these with the file, line or
YAML key path it knows about; it never prints.
"""
from __future__ import annotations


class PlyfitError(Exception):
    """Base class of plyfit's user-facing errors.

    Parameters
    ----------
    message:
        What is wrong and what was expected.
    source:
        File (or ``<stdin>``) the problem was found in, if any.
    line:
        1-based line number in ``source``, if known.
    key:
        Dotted key path inside a YAML card (``viscosity.n``), if relevant.
    """

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None,
                 line: int | None = None, key: str | None = None):
        super().__init__(message)
        self.message = message
        self.source = source
        self.line = line
        self.key = key

    def located(self, source: str | None = None, line: int | None = None) -> "PlyfitError":
        """Return the same error with a file/line filled in where missing."""
        if self.source is None and source is not None:
            self.source = source
        if self.line is None and line is not None:
            self.line = line
        return self

    def __str__(self) -> str:
        where = ""
        if self.source is not None:
            where = str(self.source)
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        key = f"{self.key}: " if self.key else ""
        return f"{where}{key}{self.message}"


class CardError(PlyfitError):
    """Invalid material card (YAML): missing/unknown key, wrong type, non-physical value."""


class InterlayerError(PlyfitError):
    """Invalid interlayer thickness file or generator settings."""


class RecordingError(PlyfitError):
    """A force-displacement recording that cannot be read or fails validation."""


class UsageError(PlyfitError):
    """Bad command-line usage: contradictory options, an output path that cannot be used."""


class ComputationError(PlyfitError):
    """The computation itself failed (e.g. the fit did not converge). Exit code 1."""

    exit_code = 1

"""Loading measured recordings: the v1 format and what real testers export.

Accepted (decided here, documented in the README, "Loading recordings"):

* Text encodings: UTF-8 (with or without BOM), UTF-16 with a BOM, or the encoding named
  by ``--encoding`` (:class:`ReadOptions`). Anything else that does not decode, or
  contains NUL bytes, is refused as "not a text file".
* Header metadata: lines starting with ``#`` of the form ``# key: value`` (the v1 header).
  Other lines above the column header are skipped with ``--skip-rows`` / ``--header-row``.
  A units row under the header (``s;mm;kN``) is detected, or named with ``--units-row``.
  Trailing lines whose first cell is not a number (a footer) are dropped with a warning.
* Separators: ``,`` (decimal point), ``;`` or tab (decimal point or decimal comma).
  Decimal commas with ``,`` as separator are ambiguous and refused.
* Columns: time, displacement and either force or shear stress, recognised by name with
  the unit in brackets/parentheses, as a suffix or in the units row (``Time [s]``,
  ``Displacement (mm)``, ``Force [kN]``, ``force_N``, ``shear_stress_kPa``, ``tau [kPa]``)
  or mapped explicitly with ``--columns time=Zeit,displacement=Weg:mm,force=Kraft:kN`` (by
  the full name or the name without its unit). A time column without unit is taken as
  seconds and a displacement column without unit as millimetres (with a warning); a force
  or stress column without unit is refused, because N/kN (Pa/kPa) mix-ups are common and
  change the result a thousandfold.
* Units are converted once, here: s, mm, N and kPa inside plyfit.
* Sliding rate: ``--rate`` > header (``sliding_rate_mm_min``, ``rate``, ``speed``) > file name
  (``V25``, ``25mm_min``, ``25mmmin``, ``25 mm-min``) > the measured d(t) slope (warning).
  The slope of the moving part of d(t) is compared with the stated rate: > 5 % off gives a
  warning, > 25 % off is refused as contradicting the data. Varying-rate tests (header
  ``sliding_rate_mm_min: varying`` or a d(t) that is clearly not one line, see
  :mod:`plyfit.io.onset`) have no single rate: their mean rate is used, nothing is checked.
* Validation: no NaN/inf (line named), time strictly increasing, displacement not running
  backwards by more than noise (1 % of the total travel or 0.02 mm), at least 20 points,
  positive rate, force sign and size (:func:`_check_force`), header against the card and
  the headers against each other, the same data twice (:mod:`plyfit.io.consistency`),
  pre-load reported. Samples before motion starts (found by a hinge fit that does not depend
  on the sampling rate, :func:`plyfit.io.onset.motion_onset`) are kept aside
  (``Recording.pre_motion``) and time is re-zeroed at the start of motion. A return stroke
  after the test (:func:`_cut_return_stroke`) and, for a constant-rate test, a rest after the
  motion stops (:func:`_cut_final_rest`, :func:`plyfit.io.onset.motion_end`) are dropped
  with a warning.
* Very long recordings (> 50 000 rows) are block-averaged to 20 000 points, with a warning.
"""
from __future__ import annotations

import hashlib
import io
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from ..errors import RecordingError, UsageError
from .consistency import check_header_against_card, check_no_duplicates, check_recordings_agree
from .inputs import STDIN_ARG, STDIN_NAME, is_stdin, read_input
from .onset import motion_end, motion_onset, return_start, varying_rate_evidence
from .recording import Recording

MIN_POINTS = 20
THIN_ABOVE = 50_000
THIN_TO = 20_000
RATE_WARN = 0.05
RATE_REFUSE = 0.25
STRESS_REFUSE_KPA = 10_000.0   # 10 MPa
STRESS_WARN_KPA = 1_000.0      # 1 MPa
STRESS_LOW_KPA = 0.05

_TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "min": 60.0, "h": 3600.0}
_DISP_UNITS = {"mm": 1.0, "m": 1e3, "um": 1e-3, "µm": 1e-3, "micron": 1e-3, "cm": 10.0, "in": 25.4}
_FORCE_UNITS = {"n": 1.0, "kn": 1e3, "mn": 1e-3, "lbf": 4.4482216152605}
_STRESS_UNITS = {"kpa": 1.0, "pa": 1e-3, "mpa": 1e3, "n/mm2": 1e3, "n/mm^2": 1e3, "psi": 6.894757293168}

_ROLE_NAMES = {
    "time": ("time", "t", "zeit", "tijd", "temps", "elapsed time", "test time"),
    "displacement": ("displacement", "disp", "d", "position", "extension", "stroke", "travel",
                     "crosshead", "weg", "verplaatsing", "deplacement"),
    "force": ("force", "f", "load", "pull force", "pulling force", "kraft", "kracht"),
    "stress": ("shear stress", "shear_stress", "tau", "stress", "shear"),
}
_UNIT_TABLES = {"time": _TIME_UNITS, "displacement": _DISP_UNITS, "force": _FORCE_UNITS,
                "stress": _STRESS_UNITS}


def _split_name(col: str) -> tuple[str, str | None]:
    """'Force [kN]' -> ('force', 'kn'); 'force_N' -> ('force', 'n'); 'Time' -> ('time', None)."""
    c = col.strip().strip('"').strip("'")
    m = re.match(r"^(.*?)\s*[\[(]\s*([^\])]*)\s*[\])]\s*$", c)
    if m:
        return m.group(1).strip().lower(), m.group(2).strip().lower()
    low = c.lower()
    m = re.match(r"^(.*?)[_\s]+([a-zµ/^0-9]+)$", low)
    if m:
        base, unit = m.group(1), m.group(2)
        for role, table in _UNIT_TABLES.items():
            if base in _ROLE_NAMES[role] and unit in table:
                return base, unit
    return low, None


def _role_of(base: str) -> str | None:
    for role, names in _ROLE_NAMES.items():
        if base in names:
            return role
    return None


def parse_columns_option(spec: str | None) -> dict[str, tuple[str, str | None]]:
    """``time=Zeit,displacement=Weg:mm,force=Kraft:kN`` -> {role: (column, unit or None)}."""
    out: dict[str, tuple[str, str | None]] = {}
    if not spec:
        return out
    for part in spec.split(","):
        if not part.strip():
            continue
        if "=" not in part:
            raise UsageError(f"--columns expects role=column[:unit] items, got {part!r}")
        role, col = (x.strip() for x in part.split("=", 1))
        role = {"disp": "displacement", "shear_stress": "stress", "tau": "stress"}.get(role, role)
        if role not in _ROLE_NAMES:
            raise UsageError(f"--columns: unknown role {role!r}; use time, displacement, force or stress")
        unit = None
        if ":" in col:
            col, unit = (x.strip() for x in col.rsplit(":", 1))
            if unit.lower() not in _UNIT_TABLES[role]:
                raise UsageError(f"--columns: unknown {role} unit {unit!r}; use one of "
                                 f"{', '.join(_UNIT_TABLES[role])}")
            unit = unit.lower()
        out[role] = (col, unit)
    return out


def _decode(data: bytes, src: str, encoding: str | None = None) -> str:
    """Bytes to text: UTF-16 with a BOM, else UTF-8 (BOM optional), or ``encoding`` if given."""
    if not data.strip():
        raise RecordingError("the file is empty", source=src)
    if encoding is not None:
        import codecs
        try:
            codec = codecs.lookup(encoding)
        except LookupError:
            raise UsageError(f"--encoding: unknown text encoding {encoding!r} (e.g. utf-8, cp1252, "
                             "latin-1, utf-16)") from None
        try:
            text = data.decode(codec.name)
        except UnicodeDecodeError as exc:
            line = data[: exc.start].count(b"\n") + 1
            raise RecordingError(f"not valid {encoding} text", source=src, line=line) from None
        return text.lstrip("\ufeff")
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            return data.decode("utf-16")
        except UnicodeDecodeError:
            raise RecordingError("not valid UTF-16 text", source=src) from None
    if b"\x00" in data:
        raise RecordingError("not a text file (contains NUL bytes); expected CSV text", source=src)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise RecordingError("not UTF-8 text (binary or another encoding); expected CSV text, or "
                             "name its encoding with --encoding (e.g. cp1252)",
                             source=src, line=line) from None


_RATE_KEYS = ("sliding_rate_mm_min", "rate_mm_min", "sliding_rate", "rate", "speed", "velocity")


def _parse_rate_value(value: str) -> float | None:
    m = re.match(r"^\s*([-+]?\d+(?:[.,]\d*)?(?:[eE][-+]?\d+)?)\s*(mm/min|mm/s|mm/sec|m/s)?", value)
    if not m:
        return None
    v = float(m.group(1).replace(",", "."))
    unit = (m.group(2) or "mm/min").lower()
    return v * {"mm/min": 1.0, "mm/s": 60.0, "mm/sec": 60.0, "m/s": 60e3}[unit]


def _rate_from_name(name: str) -> float | None:
    stem = Path(name).stem
    for pat in (r"(\d+(?:[.p]\d+)?)\s*[-_ ]?mm[-_ /]?min", r"(?:^|[^a-z])v(\d+(?:[.p]\d+)?)(?:[^0-9]|$)"):
        m = re.search(pat, stem, flags=re.IGNORECASE)
        if m:
            return float(m.group(1).replace("p", "."))
    return None


@dataclass(frozen=True)
class ReadOptions:
    """How a tester's export is laid out (``--skip-rows``, ``--header-row``, ``--units-row``,
    ``--encoding``); the defaults read the v1 format and most exports unchanged.

    ``skip_rows``: lines at the top ignored (metadata that does not start with ``#``);
    ``header_row``: 1-based line number of the column header; ``units_row``: the line under
    the header holds the units (also detected when all its cells are units);
    ``encoding``: text encoding, e.g. ``cp1252`` (default: UTF-8, or UTF-16 with a BOM).
    """

    skip_rows: int = 0
    header_row: int | None = None
    units_row: bool = False
    encoding: str | None = None

    def __post_init__(self):
        if self.skip_rows < 0:
            raise UsageError(f"--skip-rows must be >= 0, got {self.skip_rows}")
        if self.header_row is not None:
            if self.header_row < 1:
                raise UsageError(f"--header-row is a line number (1 = first line), got {self.header_row}")
            if self.header_row <= self.skip_rows:
                raise UsageError(f"--header-row {self.header_row} lies within the {self.skip_rows} "
                                 "lines skipped by --skip-rows")


def load_recording(path: str | Path, *, columns: str | dict | None = None,
                   rate_mm_min: float | None = None, card=None,
                   read: ReadOptions | None = None) -> Recording:
    """Read one recording; ``"-"`` reads standard input. Raises :class:`RecordingError`."""
    src = STDIN_NAME if is_stdin(path) else str(path)
    if is_stdin(path):
        data = sys.stdin.buffer.read() if hasattr(sys.stdin, "buffer") else sys.stdin.read().encode()
    else:
        data = read_input(path, RecordingError, noun="recording", expected="a CSV recording")
    return parse_recording(data, source=src, columns=columns, rate_mm_min=rate_mm_min, card=card,
                           read=read)


def load_recordings(paths: Sequence[str | Path], *, columns=None, rate_mm_min=None,
                    card=None, read: ReadOptions | None = None) -> list[Recording]:
    """Read several recordings (at most one of them ``-``) and check them as a set.

    Each recording is checked against the card (:func:`parse_recording`); the set is then
    checked for the same data given twice and for headers that contradict each other
    (:mod:`plyfit.io.consistency`).
    """
    if not paths:
        raise UsageError("give at least one recording file")
    if sum(1 for p in paths if str(p) == STDIN_ARG) > 1:
        raise UsageError("standard input ('-') can be given only once")
    recs = [load_recording(p, columns=columns, rate_mm_min=rate_mm_min, card=card, read=read)
            for p in paths]
    check_no_duplicates(recs)
    check_recordings_agree(recs)
    return recs


@dataclass
class _Layout:
    """Where things are in the text: metadata, the header line and how cells are separated."""

    lines: list[str]
    meta: dict[str, str]          # header metadata as written (keys with '_' for spaces)
    header_idx: int               # 0-based index of the column-header line
    names: list[str]              # column names
    sep: str
    units: list[str | None] | None = None   # from a units row under the header
    units_idx: int | None = None            # 0-based index of that row

    @property
    def hline(self) -> int:
        """1-based line number of the column header."""
        return self.header_idx + 1

    @property
    def lmeta(self) -> dict[str, str]:
        return {k.lower(): v for k, v in self.meta.items()}


@dataclass
class _Table:
    """The numeric columns in plyfit's units (s, mm, N or kPa) and their file line numbers."""

    time_s: np.ndarray
    displacement_mm: np.ndarray
    force_N: np.ndarray | None
    stress_kPa: np.ndarray | None
    line_no: np.ndarray
    warnings: list[str] = field(default_factory=list)


@dataclass
class _Moving:
    """The part of a recording after motion starts (time and displacement re-zeroed there)."""

    time_s: np.ndarray
    displacement_mm: np.ndarray
    stress_kPa: np.ndarray
    force_N: np.ndarray | None
    pre_motion: dict | None
    t0_s: float = 0.0              # start of motion on the file's clock [s]


def parse_recording(data: bytes | str, *, source: str = "<recording>", columns=None,
                    rate_mm_min: float | None = None, card=None,
                    read: ReadOptions | None = None) -> Recording:
    """Parse one recording (file bytes or text) into a validated :class:`Recording`.

    A driver over one function per stage: decode the bytes, find the metadata, the column
    header and a units row, assign column roles and units, read the numeric table (a footer
    dropped), check the series, turn force into shear stress (Eq. 12 of Pierik et al. 2024)
    and check its sign and size, compare the header with the card, split off the samples
    logged before motion, resolve the sliding rate (or recognise a varying-rate test),
    collect warnings and thin very long recordings. Every stage raises
    :class:`RecordingError` (file and line) on bad input.

    Args:
        data: the file content; bytes are decoded (UTF-8/UTF-16 with BOM or
            ``read.encoding``), text is used as is.
        source: the name used in messages and in ``Recording.source``.
        columns: ``--columns`` mapping (string or {role: (column, unit)}).
        rate_mm_min: sliding rate [mm/min] that overrides the header and file name.
        card: the material card (geometry fallback, tau_y, temperature, material, pressure).
        read: how the file is laid out (:class:`ReadOptions`).
    """
    read = read or ReadOptions()
    raw = data if isinstance(data, bytes) else data.encode("utf-8")
    text = _decode(raw, source, read.encoding) if isinstance(data, bytes) else data
    layout = _find_header(text, source, read)
    mapping = parse_columns_option(columns) if isinstance(columns, (str, type(None))) else dict(columns)
    roles = _assign_roles(layout.names, mapping, source, layout.hline, layout.units)
    table = _read_table(layout, roles, source)
    table = _cut_return_stroke(table)
    _check_series(table, source)
    stress, warnings = _shear_stress(table, layout.lmeta, card, source)
    warnings += _check_force(stress, table.force_N is not None, card, source)
    warnings += check_header_against_card(layout.lmeta, card, source)
    moving = _split_pre_motion(table, stress, source)
    rate, rate_src, varying, rate_warnings = _resolve_rate(moving, layout.lmeta, rate_mm_min, source)
    warnings += rate_warnings
    if not varying:
        moving, hold_warnings = _cut_final_rest(moving)
        warnings += hold_warnings
    warnings += _preload_warnings(moving, stress, card)
    warnings += [w for (_, _, w) in roles.values() if w]
    warnings += table.warnings
    moving, thin_warnings = _thin(moving)
    warnings += thin_warnings
    meta = dict(layout.meta)
    if "sliding_rate_mm_min" not in layout.lmeta:
        meta["sliding_rate_mm_min"] = "varying" if varying else f"{rate:g}"
    if varying:
        meta["mean_rate_mm_min"] = f"{rate:g}"
    meta["rate_source"] = rate_src
    return Recording(time_s=moving.time_s, displacement_mm=moving.displacement_mm,
                     shear_stress_kPa=moving.stress_kPa, rate_mm_min=float(rate),
                     force_N=moving.force_N, metadata=meta, source=source, warnings=warnings,
                     sha256=hashlib.sha256(raw).hexdigest(), pre_motion=moving.pre_motion,
                     varying_rate=varying, motion_start_s=moving.t0_s)


def _find_header(text: str, source: str, read: ReadOptions) -> _Layout:
    """Read the ``# key: value`` metadata and locate the column header (and a units row).

    The header is line ``read.header_row`` if given, else the first line after the
    ``read.skip_rows`` skipped lines that is neither blank nor a ``#`` comment. ``#`` lines
    before it (and after the skipped lines) are metadata; other lines before a given
    ``--header-row`` are ignored. The separator is taken from the header: ``;`` if present,
    else tab, else ``,``. The line under the header holds units when ``read.units_row`` is
    set or when every cell of it is a known unit (Zwick style ``Zeit;Weg;Kraft`` over
    ``s;mm;kN``).
    """
    lines = text.splitlines()
    skip = read.skip_rows
    if read.header_row is not None and read.header_row > len(lines):
        raise RecordingError(f"--header-row {read.header_row}: the file has only {len(lines)} lines",
                             source=source)
    meta: dict[str, str] = {}
    header_idx = None
    for i in range(skip, len(lines)):
        s = lines[i].strip()
        if read.header_row is not None and i == read.header_row - 1:
            header_idx = i
            break
        if not s:
            continue
        if s.startswith("#"):
            body = s.lstrip("#").strip()
            if ":" in body:
                k, v = body.split(":", 1)
                meta[k.strip().replace(" ", "_")] = v.strip()
            continue
        if read.header_row is None:
            header_idx = i
            break
    if header_idx is None:
        more = f" after the {skip} skipped lines" if skip else ""
        raise RecordingError(f"no column header found{more} (only comments or blank lines)", source=source)
    header = lines[header_idx]
    sep = ";" if ";" in header else ("\t" if "\t" in header else ",")
    names = [c.strip() for c in header.split(sep)]
    layout = _Layout(lines=lines, meta=meta, header_idx=header_idx, names=names, sep=sep)
    if len(names) < 2:
        raise RecordingError(f"could not split the header into columns (found {header.strip()!r}); "
                             "expected ',', ';' or tab separators (metadata lines above the header "
                             "that do not start with '#': --skip-rows or --header-row)",
                             source=source, line=layout.hline)
    if any(_looks_numeric(n) for n in names):
        raise RecordingError("the first non-comment line is numbers, expected a header with column "
                             "names (time, displacement, force)", source=source, line=layout.hline)
    layout.units = _units_row(layout, read.units_row, source)
    return layout


def _units_row(layout: _Layout, forced: bool, source: str) -> list[str | None] | None:
    """The units under the header (one per column, None where empty), or None if no units row."""
    idx = layout.header_idx + 1
    while idx < len(layout.lines) and not layout.lines[idx].strip():
        idx += 1
    if idx >= len(layout.lines):
        if forced:
            raise RecordingError("--units-row: no line under the header", source=source, line=layout.hline)
        return None
    cells = [c.strip().strip("[]()").strip() for c in layout.lines[idx].split(layout.sep)]
    known = {u for table in _UNIT_TABLES.values() for u in table}
    is_units = (len(cells) == len(layout.names) and not any(_looks_numeric(c) for c in cells if c)
                and sum(1 for c in cells if c.lower().replace(" ", "") in known) >= 2
                and all(not c or c.lower().replace(" ", "") in known for c in cells))
    if forced and not (len(cells) == len(layout.names) and not any(_looks_numeric(c) for c in cells if c)):
        raise RecordingError(f"--units-row: line {idx + 1} is not a row of units "
                             f"(found {layout.lines[idx].strip()!r})", source=source, line=idx + 1)
    if not (forced or is_units):
        return None
    layout.units_idx = idx
    return [c or None for c in cells]


def _data_rows(layout: _Layout, source: str) -> tuple[list[tuple[int, str]], list[str]]:
    """The non-blank, non-comment lines below the header (and units row), with their 1-based
    line numbers, and warnings.

    A footer is tolerated: trailing lines whose first cell is not a number ("End of test",
    "Max force;123;N") are dropped with a warning. A non-numeric line between data rows
    stays an error, reported with its line number when the table is read.
    """
    first = (layout.units_idx if layout.units_idx is not None else layout.header_idx) + 1
    rows = [(first + 1 + j, ln) for j, ln in enumerate(layout.lines[first:])
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise RecordingError("header only: no data rows below it", source=source, line=layout.hline)
    k = len(rows)
    while k > 0 and not _looks_numeric(rows[k - 1][1].split(layout.sep)[0].strip()):
        k -= 1
    warnings = []
    if 0 < k < len(rows):
        footer = rows[k:]
        warnings.append(f"{len(footer)} footer line(s) after the data ignored (line {footer[0][0]}: "
                        f"{footer[0][1].strip()[:40]!r})")
        rows = rows[:k]
    return rows, warnings


def _decimal_mark(layout: _Layout, rows: list[tuple[int, str]], source: str) -> str:
    """``','`` for decimal commas (only with ``;`` or tab separators), else ``'.'``.

    With ``,`` as separator every row must have as many fields as the header: a decimal
    comma there would silently split numbers, so it is refused with a hint.
    """
    n_names = len(layout.names)
    if layout.sep in (";", "\t"):
        sample = " ".join(ln for _, ln in rows[:50])
        return "," if re.search(r"\d,\d", sample) else "."
    if layout.sep == ",":
        n_fields = np.array([ln.count(",") + 1 for _, ln in rows[:200]])
        if np.any(n_fields != n_names):
            bad = int(np.argmax(n_fields != n_names))
            hint = " (decimal commas need ';' as separator)" if np.any(n_fields > n_names) else ""
            raise RecordingError(f"expected {n_names} fields, found {n_fields[bad]}{hint}",
                                 source=source, line=rows[bad][0])
    return "."


def _read_table(layout: _Layout, roles: dict, source: str) -> _Table:
    """Read the numeric table and convert each role's column to plyfit's units.

    Fast path: every cell a plain number (what testers write), read as floats by pandas.
    Otherwise the cells are read as text so that the first bad cell can be named with its
    line number ("'abc' is not a number", "not finite (NaN/inf)").
    """
    rows, warnings = _data_rows(layout, source)
    decimal = _decimal_mark(layout, rows, source)
    names, sep = layout.names, layout.sep
    line_no = np.array([n for n, _ in rows])
    block = "\n".join(ln for _, ln in rows)
    fast = None
    try:
        fast = pd.read_csv(io.StringIO(block), sep=sep, header=None, decimal=decimal, dtype=float,
                           skipinitialspace=True, engine="c", na_filter=False).to_numpy()
        if fast.shape[1] != len(names) or not np.all(np.isfinite(fast)):
            fast = None
    except (ValueError, pd.errors.ParserError):
        fast = None
    frame = None
    if fast is None:
        try:
            frame = pd.read_csv(io.StringIO(block), sep=sep, header=None, decimal=decimal,
                                dtype=str, skipinitialspace=True, engine="c", na_filter=False)
        except pd.errors.ParserError as exc:
            m = re.search(r"line (\d+)", str(exc))
            k = int(m.group(1)) - 1 if m else -1
            line = int(line_no[k]) if 0 <= k < line_no.size else None
            raise RecordingError(f"rows do not all have {len(names)} fields", source=source,
                                 line=line) from None
        if frame.shape[1] != len(names):
            raise RecordingError(f"expected {len(names)} fields per row, found {frame.shape[1]}",
                                 source=source, line=int(line_no[0]))

    def column(role):
        idx, factor, _ = roles[role]
        if fast is not None:
            return fast[:, idx] * factor
        return _text_column(frame, idx, names[idx], decimal, line_no, source) * factor

    has_force = "force" in roles
    return _Table(time_s=column("time"), displacement_mm=column("displacement"),
                  force_N=column("force") if has_force else None,
                  stress_kPa=None if has_force else column("stress"), line_no=line_no,
                  warnings=warnings)


def _text_column(frame, idx: int, name: str, decimal: str, line_no, source: str) -> np.ndarray:
    """One column read as text, converted to float; the first bad cell is named."""
    col = frame.iloc[:, idx].str.strip()
    if decimal == ",":
        col = col.str.replace(",", ".", regex=False)
    values = pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.argmax(bad))
        txt = frame.iloc[k, idx]
        what = ("not finite (NaN/inf)"
                if txt.strip().lower() in ("nan", "inf", "-inf", "+inf", "infinity") else "not a number")
        raise RecordingError(f"{name} value {txt!r} is {what}", source=source, line=int(line_no[k]))
    return values


def _check_series(table: _Table, source: str) -> None:
    """At least MIN_POINTS rows, time strictly increasing, displacement moving forward.

    Displacement may run backwards by noise only: 1 % of the total travel or 0.02 mm.
    """
    t, d, line_no = table.time_s, table.displacement_mm, table.line_no
    if t.size < MIN_POINTS:
        raise RecordingError(f"only {t.size} data rows; at least {MIN_POINTS} are needed", source=source)
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        kind = "duplicate time stamp" if dt[k] == 0 else "time decreases"
        raise RecordingError(f"{kind} ({t[k]:g} s then {t[k + 1]:g} s); time must be strictly increasing",
                             source=source, line=int(line_no[k + 1]))
    travel = float(d.max() - d.min())
    if travel <= 0:
        raise RecordingError("displacement never changes; expected a sliding test", source=source)
    tol = max(0.01 * travel, 0.02)
    reached = np.maximum.accumulate(d)
    if np.any(reached - d > tol):
        k = int(np.argmax(reached - d > tol))
        raise RecordingError(f"displacement runs backwards ({reached[k]:g} mm then {d[k]:g} mm); "
                             "expected a forward sliding test", source=source, line=int(line_no[k]))


def _cut_return_stroke(table: _Table) -> _Table:
    """Drop a return stroke logged after the test: the rows from the first one after the
    maximum of d(t) that lies below it by more than the backwards tolerance of
    :func:`_check_series` (1 % of the travel or 0.02 mm). Only when the forward part holds at
    least half the travel; otherwise d(t) runs backwards and is refused there."""
    d = table.displacement_mm
    travel = float(d.max() - d.min()) if d.size else 0.0
    if d.size < 2 or travel <= 0:
        return table
    i_peak = int(np.argmax(d))
    if d[i_peak] - d[0] < 0.5 * travel:
        return table
    below = np.nonzero(d[i_peak:] < d[i_peak] - max(0.01 * travel, 0.02))[0]
    if below.size == 0:
        return table
    j = return_start(table.time_s, d, i_peak, i_peak + int(below[0]))
    keep = slice(0, j)
    msg = (f"displacement returns from its maximum {d[i_peak]:g} mm (line {int(table.line_no[i_peak])}): "
           f"the {d.size - j} rows from line {int(table.line_no[j])} on (a return stroke) are ignored")
    return _Table(time_s=table.time_s[keep], displacement_mm=d[keep],
                  force_N=table.force_N[keep] if table.force_N is not None else None,
                  stress_kPa=table.stress_kPa[keep] if table.stress_kPa is not None else None,
                  line_no=table.line_no[keep], warnings=table.warnings + [msg])


def _cut_final_rest(moving: _Moving) -> tuple[_Moving, list[str]]:
    """Drop the samples logged after the ply stopped (:func:`plyfit.io.onset.motion_end`):
    a constant-rate test is modelled at its rate to the end, so a rest (and the relaxation in
    it) would be compared with sliding. Varying-rate tests keep them: their d(t) is the
    history the model follows."""
    t_stop = motion_end(moving.time_s, moving.displacement_mm)
    if t_stop is None:
        return moving, []
    keep = moving.time_s <= t_stop
    n_cut = int((~keep).sum())
    d_stop = float(np.interp(t_stop, moving.time_s, moving.displacement_mm))
    out = _Moving(time_s=moving.time_s[keep], displacement_mm=moving.displacement_mm[keep],
                  stress_kPa=moving.stress_kPa[keep],
                  force_N=moving.force_N[keep] if moving.force_N is not None else None,
                  pre_motion=moving.pre_motion, t0_s=moving.t0_s)
    return out, [f"{n_cut} rows after the motion stops (t = {t_stop:.4g} s after its start, d = "
                 f"{d_stop:.4g} mm) ignored: the ply is at rest there, and a constant-rate test is "
                 "modelled as sliding to its end"]


def _shear_stress(table: _Table, lmeta: dict, card, source: str) -> tuple[np.ndarray, list[str]]:
    """Shear stress [kPa] per interface, tau = F / (interfaces * A), Eq. (12).

    The geometry comes from the header (``contact_area_mm2``, ``interfaces``), else from the
    card; a header that differs from the card is used, with a warning.
    """
    if table.force_N is None:
        return table.stress_kPa, []
    area = _meta_float(lmeta, "contact_area_mm2", source)
    interfaces = _meta_float(lmeta, "interfaces", source)
    if area is None and card is not None:
        area = card.contact_area_mm2
    if interfaces is None and card is not None:
        interfaces = card.interfaces
    if area is None or interfaces is None:
        raise RecordingError("force given but no contact area/interfaces (header "
                             "'# contact_area_mm2:' and '# interfaces:' or a card)", source=source)
    if area <= 0:
        raise RecordingError(f"contact_area_mm2 must be > 0, got {area:g}", source=source)
    if interfaces < 1 or interfaces != int(interfaces):
        raise RecordingError(f"interfaces must be an integer >= 1, got {interfaces:g}", source=source)
    warnings = []
    if card is not None and (abs(area - card.contact_area_mm2) > 1e-9 or interfaces != card.interfaces):
        warnings.append(f"header geometry (A = {area:g} mm2, {interfaces:g} interfaces) differs "
                        f"from the card's; the header is used")
    return table.force_N / (interfaces * area * 1e-6) * 1e-3, warnings


def _split_pre_motion(table: _Table, stress: np.ndarray, source: str) -> _Moving:
    """Keep the samples before motion aside and re-zero time and displacement at its start.

    The start of motion t0 is the corner of a hinge fitted to d(t) and the stress together
    (:func:`plyfit.io.onset.motion_onset`), which does not depend on the sampling rate.
    Samples before t0 go to ``pre_motion`` (time <= 0); the moving part starts with a point
    at t0 itself (time 0, displacement 0, stress and force interpolated between the two
    samples around t0) unless a sample falls on t0.
    """
    t, d, force = table.time_s, table.displacement_mm, table.force_N
    onset = motion_onset(t, d, stress)
    t0 = onset.t0_s
    eps = 1e-9 * max(float(t[-1] - t[0]), 1e-12)
    n_pre = int(np.searchsorted(t, t0 - eps, side="left"))   # samples strictly before t0
    on_sample = n_pre < t.size and abs(t[n_pre] - t0) <= eps
    after = slice(n_pre + 1 if on_sample else n_pre, None)
    d0 = float(d[n_pre]) if n_pre == 0 else onset.d0_mm

    def at_t0(y):
        return float(y[n_pre]) if on_sample else float(np.interp(t0, t, y))

    pre = None
    if n_pre > 0:
        pre = {"time_s": np.append(t[:n_pre] - t0, 0.0),
               "shear_stress_kPa": np.append(stress[:n_pre], at_t0(stress))}
    out = _Moving(time_s=np.concatenate([[0.0], t[after] - t0]),
                  displacement_mm=np.concatenate([[0.0], d[after] - d0]),
                  stress_kPa=np.concatenate([[at_t0(stress)], stress[after]]),
                  force_N=(np.concatenate([[at_t0(force)], force[after]]) if force is not None else None),
                  pre_motion=pre, t0_s=float(t0))
    if out.time_s.size < MIN_POINTS:
        raise RecordingError(f"only {out.time_s.size} rows after motion starts; at least {MIN_POINTS} "
                             "needed", source=source)
    return out


def _stated_rate(lmeta: dict, rate_mm_min: float | None, source: str) -> tuple[float | None, str | None]:
    """The stated sliding rate [mm/min] and where it came from: option > header > file name."""
    if rate_mm_min is not None:
        return float(rate_mm_min), "--rate"
    for key in _RATE_KEYS:
        if key in lmeta:
            rate = _parse_rate_value(lmeta[key])
            if rate is None:
                raise RecordingError(f"header '{key}: {lmeta[key]}' is not a rate in mm/min", source=source)
            return rate, f"header '{key}'"
    rate = _rate_from_name(source)
    return rate, ("file name" if rate is not None else None)


def _resolve_rate(moving: _Moving, lmeta: dict, rate_mm_min: float | None,
                  source: str) -> tuple[float, str, bool, list[str]]:
    """The sliding rate [mm/min], its source, whether it varies, and warnings.

    A varying-rate test (header ``sliding_rate_mm_min: varying``, or a d(t) that is clearly
    not one straight line, :func:`plyfit.io.onset.varying_rate_evidence`) has no single
    rate: its mean rate (travel over duration) is returned, nothing is checked against it
    and ``--rate`` is ignored with a warning. Otherwise the stated rate is checked against
    the d(t) slope of the middle of the travel (or taken from it when none is stated): more
    than RATE_WARN off gives a warning, more than RATE_REFUSE off is refused.
    """
    t, d = moving.time_s, moving.displacement_mm
    said_varying = [k for k in _RATE_KEYS if lmeta.get(k, "").strip().lower() == "varying"]
    evidence = None if said_varying else varying_rate_evidence(t, d)
    if said_varying or evidence:
        return _mean_rate(moving, lmeta, rate_mm_min, said_varying, evidence, source)
    slope = _moving_slope_mm_min(t, d)
    warnings = []
    rate, rate_src = _stated_rate(lmeta, rate_mm_min, source)
    if rate is None:
        rate, rate_src = slope, "d(t) slope"
        warnings.append(f"no sliding rate given; using the measured d(t) slope {slope:.4g} mm/min")
    if not np.isfinite(rate) or rate <= 0:
        raise RecordingError(f"sliding rate must be > 0 mm/min, got {rate:g} (from {rate_src})",
                             source=source)
    mismatch = abs(slope / rate - 1.0)
    if mismatch > RATE_REFUSE:
        raise RecordingError(f"sliding rate {rate:g} mm/min (from {rate_src}) contradicts the data: "
                             f"d(t) slope is {slope:.4g} mm/min", source=source)
    if mismatch > RATE_WARN:
        warnings.append(f"d(t) slope {slope:.4g} mm/min differs from the stated rate {rate:g} mm/min "
                        f"by {100 * mismatch:.0f} %")
    return rate, rate_src, False, warnings


def _mean_rate(moving: _Moving, lmeta: dict, rate_mm_min, said_varying, evidence,
               source: str) -> tuple[float, str, bool, list[str]]:
    """Mean rate [mm/min] of a varying-rate test (travel / duration) and its warnings."""
    t, d = moving.time_s, moving.displacement_mm
    mean = float((d[-1] - d[0]) / (t[-1] - t[0]) * 60.0)
    if not np.isfinite(mean) or mean <= 0:
        raise RecordingError(f"varying-rate test with mean rate {mean:g} mm/min; expected forward "
                             "sliding", source=source)
    why = f"header '{said_varying[0]}: varying'" if said_varying else evidence
    warnings = []
    if rate_mm_min is not None:
        warnings.append(f"--rate {rate_mm_min:g} ignored for this recording: its rate varies ({why}); "
                        "the measured d(t) is its sliding history")
    if not said_varying:
        stated, src = _stated_rate(lmeta, None, source)
        also = f" (the {src} says {stated:g} mm/min)" if stated is not None else ""
        warnings.append(f"treated as a varying-rate test: {evidence}{also}; mean rate {mean:.4g} mm/min")
    header_mean = _parse_rate_value(lmeta["mean_rate_mm_min"]) if "mean_rate_mm_min" in lmeta else None
    if header_mean is not None and abs(header_mean / mean - 1.0) > RATE_WARN:
        warnings.append(f"header mean_rate_mm_min {header_mean:g} differs from the measured mean "
                        f"{mean:.4g} mm/min by {100 * abs(header_mean / mean - 1):.0f} %; the measured "
                        "mean is used")
    return mean, "mean of d(t)", True, warnings


def _check_force(stress: np.ndarray, from_force: bool, card, source: str) -> list[str]:
    """Refuse a force that no pull test gives; warn on one that points to a wrong unit.

    Refused: zero in every row; negative in most rows with its largest magnitude negative
    (a load cell that reads tension as negative); |stress| above STRESS_REFUSE_KPA (10 MPa,
    far beyond any molten-ply friction). Warned: maximum above STRESS_WARN_KPA (1 MPa: a
    force in N under a [kN] label reads 1000x too large), maximum below the card's tau_y
    or below STRESS_LOW_KPA (a force in kN under an [N] label reads 1000x too small), and
    negative values beyond noise in more than 5 % of the rows (the load cell's zero).
    """
    what = "force" if from_force else "shear stress"
    col = "force" if from_force else "stress"
    if not np.any(stress):
        raise RecordingError(f"the {what} is zero in every row; expected the pull force of a sliding "
                             "test", source=source)
    top, bottom = float(np.max(stress)), float(np.min(stress))
    negative = float(np.mean(stress < 0))
    if negative > 0.5 and -bottom > top:
        raise RecordingError(f"the {what} is negative in {100 * negative:.0f} % of the rows (down to "
                             f"{bottom:.3g} kPa of stress): a pull test gives a positive force; the load "
                             f"cell reads tension as negative: flip the sign of the {col} column",
                             source=source)
    size = max(top, -bottom)
    if size > STRESS_REFUSE_KPA:
        raise RecordingError(f"the {what} gives a shear stress of {size:.3g} kPa, above "
                             f"{STRESS_REFUSE_KPA / 1e3:g} MPa: not a molten-ply friction test; check the "
                             f"{col} unit (e.g. N values under a [kN] label read 1000x too large) and "
                             "the contact area", source=source)
    warnings = []
    if top > STRESS_WARN_KPA:
        warnings.append(f"maximum stress {top:.3g} kPa is above {STRESS_WARN_KPA / 1e3:g} MPa, far above "
                        f"molten-ply friction: check the {col} unit (N under a [kN] label reads "
                        "1000x too large)")
    tau_y = card.material.tau_y_Pa * 1e-3 if card is not None else 0.0
    if tau_y > 0 and top < tau_y:
        warnings.append(f"maximum stress {top:.3g} kPa is below tau_y = {tau_y:.3g} kPa: check the "
                        f"{col} unit (kN under an [N] label reads 1000x too small)")
    elif top < STRESS_LOW_KPA:
        warnings.append(f"maximum stress {top:.3g} kPa is below {STRESS_LOW_KPA:g} kPa: check the "
                        f"{col} unit (kN under an [N] label reads 1000x too small)")
    share = float(np.mean(stress < -0.05 * top)) if top > 0 else 0.0
    if share > 0.05:
        warnings.append(f"the {what} is negative in {100 * share:.0f} % of the rows: check the zero "
                        "of the load cell")
    return warnings


def _preload_warnings(moving: _Moving, stress: np.ndarray, card) -> list[str]:
    """A pre-load: the stress at the start exceeds tau_y by more than 10 % of the maximum.

    The model starts at tau_y (Eq. 5 of Pierik et al. 2024); more than that before sliding
    means the specimen was loaded before the test started.
    """
    pre = moving.pre_motion
    start = float(np.median(pre["shear_stress_kPa"])) if pre is not None else float(moving.stress_kPa[0])
    peak = float(np.max(stress))
    tau_y = card.material.tau_y_Pa * 1e-3 if card is not None else 0.0
    if peak > 0 and start - tau_y > 0.1 * peak:
        ref = f" (card tau_y = {tau_y:.3g} kPa)" if card is not None else ""
        return [f"pre-load: the stress at the start is {start:.3g} kPa{ref}, "
                f"{100 * start / peak:.0f} % of the maximum"]
    return []


def _thin(moving: _Moving) -> tuple[_Moving, list[str]]:
    """Block-average recordings longer than THIN_ABOVE rows to about THIN_TO points."""
    n = moving.time_s.size
    if n <= THIN_ABOVE:
        return moving, []
    k = int(np.ceil(n / THIN_TO))
    m = (n // k) * k

    def avg(x):
        return x[:m].reshape(-1, k).mean(axis=1)

    t, d = avg(moving.time_s), avg(moving.displacement_mm)
    out = _Moving(time_s=t - t[0], displacement_mm=d - d[0], stress_kPa=avg(moving.stress_kPa),
                  force_N=avg(moving.force_N) if moving.force_N is not None else None,
                  pre_motion=moving.pre_motion, t0_s=moving.t0_s)
    return out, [f"{n} rows thinned to {m // k} block averages of {k} for fitting"]


def _looks_numeric(s: str) -> bool:
    try:
        float(s.replace(",", "."))
        return True
    except ValueError:
        return False


def _meta_float(meta, key, source):
    if key not in meta:
        return None
    try:
        return float(meta[key].split()[0].replace(",", "."))
    except (ValueError, IndexError):
        raise RecordingError(f"header '{key}: {meta[key]}' is not a number", source=source) from None


def _assign_roles(names, mapping, source, hline, units=None):
    """Find the column index, unit factor and any warning for each role.

    A ``--columns`` name matches a column by its full name or by its name without the
    unit (``time=Prüfzeit`` for ``Prüfzeit [s]``). A unit comes from ``--columns``, else
    from the column name, else from the units row.
    """
    roles: dict[str, tuple[int, float, str | None]] = {}
    lowered = [n.strip().lower() for n in names]
    bases = [_split_name(n)[0] for n in names]

    def unit_of(idx):
        from_name = _split_name(names[idx])[1]
        from_row = units[idx].lower() if units and units[idx] else None
        if from_name and from_row and from_name.replace(" ", "") != from_row.replace(" ", ""):
            raise RecordingError(f"column '{names[idx]}' has the unit {from_name!r} in its name but "
                                 f"{from_row!r} in the units row", source=source, line=hline)
        return from_name or from_row

    for role, (col, unit) in mapping.items():
        key = col.strip().lower()
        hits = [i for i, n in enumerate(lowered) if n == key] or [i for i, b in enumerate(bases) if b == key]
        if not hits:
            raise UsageError(f"--columns: no column {col!r} in {source} (columns: {', '.join(names)})")
        if len(hits) > 1:
            raise UsageError(f"--columns: {col!r} matches several columns in {source} "
                             f"({', '.join(names[i] for i in hits)}); give the full name")
        roles[role] = _with_unit(role, unit or unit_of(hits[0]), names[hits[0]], hits[0], source, hline)
    for idx, name in enumerate(names):
        base = bases[idx]
        role = _role_of(base)
        if role is None or role in roles or any(r[0] == idx for r in roles.values()):
            continue
        roles[role] = _with_unit(role, unit_of(idx), name, idx, source, hline)
    missing = [r for r in ("time", "displacement") if r not in roles]
    if "force" not in roles and "stress" not in roles:
        missing.append("force or shear stress")
    if missing:
        raise RecordingError(f"missing column(s): {', '.join(missing)} (found: {', '.join(names)}); "
                             "name them e.g. 'time_s', 'displacement_mm', 'force_N' or map with --columns",
                             source=source, line=hline)
    if "force" in roles and "stress" in roles:
        del roles["stress"]  # force is the primary measurement; stress is derived from it
    return roles


def _with_unit(role, unit, name, idx, source, hline):
    table = _UNIT_TABLES[role]
    if unit is None:
        if role == "time":
            return idx, 1.0, f"column '{name}' has no unit; taken as seconds"
        if role == "displacement":
            return idx, 1.0, f"column '{name}' has no unit; taken as millimetres"
        expect = "N or kN" if role == "force" else "kPa, Pa or MPa"
        raise RecordingError(f"column '{name}' has no unit; expected e.g. '{name} [{expect.split()[0]}]' "
                             f"({expect}) or --columns {role}={name}:<unit>", source=source, line=hline)
    key = unit.lower().replace(" ", "")
    if key not in table:
        raise RecordingError(f"column '{name}': unknown {role} unit '{unit}'; expected one of "
                             f"{', '.join(table)}", source=source, line=hline)
    return idx, table[key], None


def _moving_slope_mm_min(t, d) -> float:
    """Slope of d(t) over the middle 80 % of the travel (ignores start-up ramps and the end)."""
    lo, hi = d[-1] * 0.1, d[-1] * 0.9
    sel = (d >= lo) & (d <= hi)
    if sel.sum() < 5:
        sel = slice(None)
    tt, dd = t[sel], d[sel]
    if np.ptp(tt) <= 0:
        return float(d[-1] / t[-1] * 60.0)
    return float(np.polyfit(tt, dd, 1)[0] * 60.0)


def group_by_rate(recordings: Iterable[Recording], rel_tol: float = 0.02) -> dict[float, list[Recording]]:
    """Replicates: recordings whose rates agree within ``rel_tol`` share a group (keyed by the mean)."""
    groups: list[list[Recording]] = []
    for rec in sorted(recordings, key=lambda r: r.rate_mm_min):
        if groups and abs(rec.rate_mm_min / groups[-1][0].rate_mm_min - 1) <= rel_tol:
            groups[-1].append(rec)
        else:
            groups.append([rec])
    return {float(np.mean([r.rate_mm_min for r in g])): g for g in groups}

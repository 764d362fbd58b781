"""Reading input files: one clear error per way a file cannot be read, and YAML with the line
of every key (cards, campaign files), so that a message can say ``<file>:<line>: <key>: ...``.

Key paths are dotted for mappings and indexed for lists: ``viscosity.n``,
``conditions[2].recordings``.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import yaml


#: The file name that reads standard input, and the name standard input goes by in messages
#: and in a fit's recordings.
STDIN_ARG = "-"
STDIN_NAME = "<stdin>"


def is_stdin(name) -> bool:
    """Whether a recording's name means standard input (``-`` as given, ``<stdin>`` as recorded)."""
    return str(name) in (STDIN_ARG, STDIN_NAME)


def read_input(path: str | os.PathLike, error, *, noun: str, expected: str, text: bool = False):
    """The content of ``path`` (bytes, or UTF-8 text without a BOM when ``text``).

    ``error`` is the :class:`~plyfit.errors.PlyfitError` class raised (with ``source=path``):
    "<noun> file not found", "is a directory, expected <expected>", "not UTF-8 text;
    expected <expected>" (text only) or "cannot read <noun> file (<reason>)".
    """
    src = str(path)
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8-sig") if text else p.read_bytes()
    except FileNotFoundError:
        raise error(f"{noun} file not found", source=src) from None
    except IsADirectoryError:
        raise error(f"is a directory, expected {expected}", source=src) from None
    except UnicodeDecodeError:
        raise error(f"not UTF-8 text; expected {expected}", source=src) from None
    except OSError as exc:
        raise error(f"cannot read {noun} file ({exc.strerror})", source=src) from None


def file_sha256(path) -> str | None:
    """SHA-256 (hex) of a file's bytes, for provenance; None if it cannot be read."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def load_yaml(text: str, error, source: str):
    """``yaml.safe_load(text)``; invalid YAML raises ``error`` with the line of the problem
    (and, for tab indentation, says so: YAML allows only spaces)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if "\t" in text and ("tab" in str(exc).lower() or "\\t" in str(exc)):
            problem = "tab characters are not allowed for indentation in YAML; use spaces"
        raise error(f"invalid YAML: {problem}", source=source,
                    line=mark.line + 1 if mark is not None else None) from None


def line_map(text: str) -> dict[str, int]:
    """Key paths (``a.b``, ``a[1].b``) -> 1-based line numbers, from the YAML node tree.

    Empty for text that is not valid YAML (:func:`load_yaml` reports that).
    """
    out: dict[str, int] = {}
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return out

    def walk(n, prefix):
        if isinstance(n, yaml.MappingNode):
            for k, v in n.value:
                key = f"{prefix}.{k.value}" if prefix else str(k.value)
                out[key] = k.start_mark.line + 1
                walk(v, key)
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                key = f"{prefix}[{i}]"
                out[key] = v.start_mark.line + 1
                walk(v, key)

    if node is not None:
        walk(node, "")
    return out


def line_of(lines: dict[str, int], key: str) -> int | None:
    """The line of ``key`` in a :func:`line_map`, or of its nearest parent that has one (a
    missing key has no line of its own: the message points at the mapping that lacks it)."""
    k = key
    while k:
        if k in lines:
            return lines[k]
        k = k[:max(k.rfind("."), k.rfind("["), 0)]
    return None

"""Material cards (YAML): load, validate, write back.

A card holds everything the model needs that is not a recording: the matrix viscosity
(Cross, Eq. 11, with an optional Arrhenius shift of eta0 from a reference temperature),
tau_c2, tau_y, the interlayer h(x), the test geometry and the four parameters
G, k_min, a, m. Units are in the key names. Conventions the paper leaves implicit:
k in 1/s and V in mm/s in k_max = k_min + a V^m, so ``a`` is in (1/s)/(mm/s)^m.

Every problem is reported as ``<file>:<line>: <key.path>: <what was expected>``.
"""
from __future__ import annotations

import copy
import os
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import CardError, PlyfitError
from ..physics.interlayer import Interlayer
from .inputs import line_map, line_of, load_yaml, read_input
from .interlayer_file import load_interlayer_csv
from .jsonio import plain
from ..physics.model import Material, ModelOptions, Parameters, PARAMETER_NAMES, SLIP_ONSETS
from ..physics.viscosity import CrossViscosity, arrhenius_eta0
from .temperature_laws import BLOCK_SCHEMA as _LAWS_SCHEMA, apply_temperature_laws, without_parameter_laws

# key -> (required, type); nested dicts are schemas of their own.
_NUM = (int, float)
SCHEMA: dict[str, Any] = {
    "name": (True, str),
    "source": (False, str),
    "description": (False, str),
    "temperature_C": (True, _NUM),
    "viscosity": (True, {
        "model": (True, str),
        "eta0_Pa_s": (True, _NUM),
        "reference_temperature_C": (False, _NUM),
        "activation_energy_J_mol": (False, _NUM),
        "temperature_range_C": (False, list),   # where the viscosity data hold: [lo, hi]
        "tau_star_Pa": (True, _NUM),
        "n": (True, _NUM),
        "source": (False, str),
    }),
    "tau_c2_Pa": (True, _NUM),
    "tau_y_Pa": (True, _NUM),
    "interlayer": (True, {
        "file": (True, str),
        "segments": (False, int),
        "compression": (False, str),
    }),
    "test": (True, {
        "contact_area_mm2": (True, _NUM),
        "interfaces": (True, int),
        "normal_pressure_kPa": (False, _NUM),
    }),
    "parameters": (True, {
        "G_Pa": (True, _NUM),
        "k_min_per_s": (True, _NUM),
        "a": (True, _NUM),
        "m": (True, _NUM),
    }),
    "slip_onset": (False, str),
    "temperature_laws": (False, _LAWS_SCHEMA),  # written by `plyfit campaign` (io/temperature_laws.py)
    "effects": (False, dict),       # extra physics added by `plyfit diagnose`
    "provenance": (False, dict),    # written by `plyfit fit`; free-form
}


@dataclass(frozen=True)
class Card:
    """A validated material card."""

    name: str
    temperature_C: float
    material: Material
    interlayer: Interlayer          # as used by the model (compressed if the card says so)
    interlayer_full: Interlayer     # as read from the file
    contact_area_mm2: float
    interfaces: int
    normal_pressure_kPa: float | None
    parameters: Parameters
    options: ModelOptions
    source: str | None = None
    path: Path | None = None
    raw: dict = field(default_factory=dict, repr=False, compare=False)
    warnings: tuple = field(default=(), compare=False)  # e.g. temperature laws extrapolated

    @property
    def stress_per_force_kPa_N(self) -> float:
        """tau [kPa] per pull force [N], Eq. (12): tau = F / (interfaces * A)."""
        return 1.0 / (self.interfaces * self.contact_area_mm2 * 1e-6) * 1e-3

    @property
    def effects(self) -> dict:
        return dict(self.raw.get("effects") or {})

    def with_parameters(self, params: Parameters) -> "Card":
        raw = without_parameter_laws(self.raw)  # the new values replace the laws' at this temperature
        raw["parameters"] = params.as_dict()
        return replace(self, parameters=params, raw=raw)

    def interlayer_path(self) -> Path | None:
        """The h(x) file the card names, absolute; None for a card parsed from text alone."""
        if self.path is None:
            return None
        return (self.path.parent / self.raw["interlayer"]["file"]).resolve()

    def to_yaml(self, *, relative_to: Path | None = None, provenance: dict | None = None,
                interlayer_file: str | None = None) -> str:
        """The card as YAML; the interlayer path is rewritten to stay valid from ``relative_to``,
        or set to ``interlayer_file`` (a file written beside the card, :func:`write_card`)."""
        raw = copy.deepcopy(self.raw)
        if interlayer_file is not None:
            raw["interlayer"]["file"] = interlayer_file
        elif self.path is not None and relative_to is not None:
            inter_abs = self.interlayer_path()
            try:
                rel = os.path.relpath(inter_abs, Path(relative_to).resolve())
            except ValueError:  # different drives (Windows)
                rel = str(inter_abs)
            raw["interlayer"]["file"] = rel
        if provenance is not None:
            raw["provenance"] = provenance
        return yaml.safe_dump(plain(raw), sort_keys=False, allow_unicode=True)


#: The copy of its h(x) file that a card written into an output folder takes with it.
INTERLAYER_COPY = "interlayer.csv"


def write_card(card: Card, folder: Path, name: str, *, provenance: dict | None = None,
               relative_to: Path | None = None) -> None:
    """Write ``card`` as ``folder/name`` with a copy of its h(x) file beside it
    (:data:`INTERLAYER_COPY`), which the written card names: the folder holds all the card
    needs and can be moved or sent on its own. A card whose h(x) file is not at hand keeps its
    interlayer path: as written for a card parsed from text, rebased to stay valid from
    ``relative_to`` for a card read from a file (:meth:`Card.to_yaml`)."""
    folder = Path(folder)
    src = card.interlayer_path()
    if src is not None and src.is_file():
        shutil.copyfile(src, folder / INTERLAYER_COPY)
        text = card.to_yaml(provenance=provenance, interlayer_file=INTERLAYER_COPY)
    else:
        text = card.to_yaml(provenance=provenance, relative_to=relative_to)
    (folder / name).write_text(text, encoding="utf-8")


def load_card(path: str | os.PathLike) -> Card:
    """Read and validate a material card (YAML). Raises :class:`CardError` naming file, line and key."""
    path = Path(path)
    text = read_input(path, CardError, noun="card", expected="a YAML card file", text=True)
    return parse_card(text, source=str(path), base_dir=path.parent, path=path)


def parse_card(text: str, *, source: str = "<card>", base_dir: Path | None = None,
               path: Path | None = None) -> Card:
    """Parse and validate the text of a card: a driver over one function per stage.

    Read the YAML (with the line of every key), check keys and types against
    :data:`SCHEMA`, evaluate the card's temperature laws at its temperature, then build and
    check the viscosity (Eq. 11 with its Arrhenius shift) with the temperature, the material
    (tau_c2, tau_y), the test geometry, the parameters G, k_min, a, m, the slip onset and
    the interlayer h(x) (read from its file, compressed if the card says so). Every stage
    raises :class:`CardError` with file, line and key; ``base_dir`` is where the interlayer
    path is relative to (default: the working folder).
    """
    raw = load_yaml(text, CardError, source)
    if not isinstance(raw, dict):
        raise CardError("expected a YAML mapping of card keys (name, viscosity, parameters, ...)",
                        source=source, line=1)
    lines = line_map(text)

    def err(key, msg):
        return CardError(msg, source=source, line=line_of(lines, key), key=key)

    _check_schema(raw, SCHEMA, "", err)
    notes = apply_temperature_laws(raw, float(raw["temperature_C"]), err)
    visc, t_c = _viscosity(raw, err)
    material = _material(raw, visc, err)
    t = raw["test"]
    _check_test(t, err)
    params = _parameters(raw["parameters"], err)
    onset = raw.get("slip_onset", "stress")
    if onset not in SLIP_ONSETS:
        raise err("slip_onset", f"must be one of {', '.join(SLIP_ONSETS)}, got {onset!r}")
    full, used = _interlayer(raw["interlayer"], base_dir, err)
    return Card(name=raw["name"], temperature_C=t_c, material=material, interlayer=used,
                interlayer_full=full, contact_area_mm2=float(t["contact_area_mm2"]),
                interfaces=int(t["interfaces"]),
                normal_pressure_kPa=float(t["normal_pressure_kPa"]) if "normal_pressure_kPa" in t else None,
                parameters=params, options=ModelOptions(slip_onset=onset),
                source=raw.get("source"), path=path, raw=raw, warnings=tuple(notes))


def _viscosity(raw: dict, err) -> tuple[CrossViscosity, float]:
    """The Cross viscosity (Eq. 11) at the card's temperature, and that temperature [C].

    The temperature is checked here, between the viscosity's own keys and its Arrhenius
    shift, because ``viscosity.temperature_range_C`` decides whether it is valid.
    """
    v = raw["viscosity"]
    if str(v["model"]).lower() != "cross":
        raise err("viscosity.model", f"only the 'cross' viscosity model is supported, got {v['model']!r}")
    _positive(v, "eta0_Pa_s", "viscosity", err)
    _positive(v, "tau_star_Pa", "viscosity", err)
    if not (0 < v["n"] <= 1):
        raise err("viscosity.n", f"power-law index n must be in (0, 1], got {v['n']}")
    t_c = float(raw["temperature_C"])
    if not (-273.15 < t_c < 1000):
        raise err("temperature_C", f"temperature must be in (-273.15, 1000) C, got {t_c}")
    eta0 = float(v["eta0_Pa_s"])
    has_ref = "reference_temperature_C" in v
    has_e = "activation_energy_J_mol" in v
    if has_ref != has_e:
        missing = "activation_energy_J_mol" if has_ref else "reference_temperature_C"
        raise err(f"viscosity.{missing}", "reference_temperature_C and activation_energy_J_mol "
                  "go together (Arrhenius shift of eta0); one is missing")
    if "temperature_range_C" in v:
        r = v["temperature_range_C"]
        if len(r) != 2 or not all(isinstance(x, _NUM) and not isinstance(x, bool) for x in r) or not r[0] <= r[1]:
            raise err("viscosity.temperature_range_C", f"expected [lowest, highest] in C, got {r!r}")
        if not r[0] <= t_c <= r[1]:
            raise err("temperature_C", f"{t_c:g} C is outside the card's viscosity data "
                      f"(viscosity.temperature_range_C: {r[0]:g}-{r[1]:g} C)")
    if has_ref:
        if v["activation_energy_J_mol"] < 0:
            raise err("viscosity.activation_energy_J_mol", "activation energy must be >= 0")
        if not (-273.15 < v["reference_temperature_C"] < 1000):
            raise err("viscosity.reference_temperature_C", "reference temperature must be in (-273.15, 1000) C")
        eta0 = arrhenius_eta0(eta0, float(v["reference_temperature_C"]), t_c,
                              float(v["activation_energy_J_mol"]))
    return CrossViscosity(eta0, float(v["tau_star_Pa"]), float(v["n"])), t_c


def _material(raw: dict, visc: CrossViscosity, err) -> Material:
    """The viscosity with tau_c2 (Eq. 9) and the yield stress tau_y (Eq. 5)."""
    _positive(raw, "tau_c2_Pa", "", err)
    if raw["tau_y_Pa"] < 0 or not np.isfinite(raw["tau_y_Pa"]):
        raise err("tau_y_Pa", f"yield stress must be a finite number >= 0, got {raw['tau_y_Pa']}")
    return Material(visc, float(raw["tau_c2_Pa"]), float(raw["tau_y_Pa"]))


def _check_test(t: dict, err) -> None:
    """The test geometry of Eq. (12): contact area, interfaces, normal pressure."""
    _positive(t, "contact_area_mm2", "test", err)
    if t["interfaces"] < 1:
        raise err("test.interfaces", f"number of interfaces must be >= 1, got {t['interfaces']}")
    if "normal_pressure_kPa" in t and t["normal_pressure_kPa"] < 0:
        raise err("test.normal_pressure_kPa", "normal pressure must be >= 0")


def _parameters(p: dict, err) -> Parameters:
    """G > 0; k_min, a, m >= 0 (Eqs. 4, 10)."""
    _positive(p, "G_Pa", "parameters", err)
    for k in ("k_min_per_s", "a", "m"):
        if p[k] < 0 or not np.isfinite(p[k]):
            raise err(f"parameters.{k}", f"must be a finite number >= 0, got {p[k]}")
    return Parameters.from_mapping(p)


def _interlayer(il: dict, base_dir: Path | None, err) -> tuple[Interlayer, Interlayer]:
    """(h(x) as read from its file, h(x) as the model uses it: compressed if the card says so)."""
    base = base_dir if base_dir is not None else Path.cwd()
    try:
        full = load_interlayer_csv(base / il["file"])
    except PlyfitError as exc:
        where = f"{exc.source}" + (f":{exc.line}" if exc.line else "")
        raise err("interlayer.file", f"{exc.message} ({where})") from None
    segments = il.get("segments")
    method = il.get("compression", "area")
    if method not in ("area", "adaptive"):
        raise err("interlayer.compression", f"must be 'area' or 'adaptive', got {method!r}")
    if segments is not None and segments < 1:
        raise err("interlayer.segments", f"must be an integer >= 1, got {segments}")
    return full, (full.compressed(segments, method) if segments is not None else full)


def _positive(d, key, prefix, err):
    full = f"{prefix}.{key}" if prefix else key
    val = d[key]
    if not np.isfinite(val) or val <= 0:
        raise err(full, f"must be a finite number > 0, got {val}")


def _type_name(t) -> str:
    if t is _NUM:
        return "a number"
    return {str: "a string", int: "an integer", dict: "a mapping", bool: "true/false",
            list: "a list"}.get(t, str(t))


def _check_schema(d: dict, schema: dict, prefix: str, err) -> None:
    for key in d:
        full = f"{prefix}.{key}" if prefix else str(key)
        if key not in schema:
            import difflib
            close = difflib.get_close_matches(str(key), [str(k) for k in schema], n=1)
            hint = f"; did you mean '{close[0]}'?" if close else f"; known keys: {', '.join(schema)}"
            raise err(full, f"unknown key{hint}")
    for key, (required, typ) in schema.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in d or d[key] is None:
            if required:
                raise err(prefix or full, f"missing required key '{full}'") if prefix else err(full, "missing required key")
            d.pop(key, None)
            continue
        val = d[key]
        if isinstance(typ, dict):
            if not isinstance(val, dict):
                raise err(full, f"expected a mapping with keys {', '.join(typ)}, got {type(val).__name__}")
            _check_schema(val, typ, full, err)
            continue
        ok = isinstance(val, typ) and not isinstance(val, bool)
        if typ is str and not isinstance(val, str) and key in ("name", "source", "description"):
            ok = isinstance(val, (int, float)) and not isinstance(val, bool)
            if ok:
                d[key] = str(val)
        if not ok:
            raise err(full, f"expected {_type_name(typ)}, got {val!r}")
        if typ is _NUM and not np.isfinite(float(val)):
            raise err(full, f"expected a finite number, got {val!r}")

"""Case files: reading, validating, rendering and summarising a pemvbi case.

A *case* describes one train-bridge random-vibration analysis: the vehicle, the
train, the bridge, the track irregularity band, the time integration, the
running-safety limits and the outputs.  It is stored as a TOML file.

Case-file format
----------------
* The reference case is ``pem/data/paper.toml``: the case study of Zhang, Zhou
  & Wu (2021), Section 3.  It holds every key, with its default value and, in a
  comment, its unit and meaning.  The defaults live only there; this module
  holds the schema (type, unit, allowed range, one-line description) of every
  key, and a test keeps the two in step.
* A user case file lists only what differs from the paper case.  It is read on
  top of ``paper.toml``, table by table: a key given in the user file replaces
  the paper value, every other key keeps it.  Example::

      # fast.toml: the paper case at 300 km/h on a three-span bridge
      [analysis]
      speed_kmh = 300.0

      [bridge]
      n_spans = 3

* Tables: ``[vehicle]`` (one rigid-body car: car body, two bogies, four
  wheelsets), ``[train]``, ``[bridge]``, ``[track]``, ``[analysis]``,
  ``[limits]``, ``[outputs]``.  Every key must be one of the keys of
  ``paper.toml``; an unknown table or key is an error (so a typo is never
  silently ignored).
* Types: numbers are floats unless stated otherwise; an integer is accepted
  where a float is expected (``speed_kmh = 300``) but a float is not accepted
  where an integer is expected (``n_cars = 2.5``); booleans are ``true`` /
  ``false`` and are never accepted as numbers; NaN and infinities are rejected
  everywhere.  ``analysis.duration`` is a number of seconds or the string
  ``"auto"``; ``bridge.rayleigh_frequencies`` is a list of two numbers.
* Command-line overrides ``KEY=VALUE`` (``pemvbi ... --set KEY=VALUE``) are
  applied after the file: KEY is a dotted key (``analysis.speed_kmh``), VALUE
  is read as a TOML value (``300``, ``true``, ``[6, 14]``, ``"log"``) and, if
  it is not valid TOML, taken as a bare string (``uniform``, ``auto``).

Conventions
-----------
* Units are SI everywhere (m, s, kg, N, rad; frequencies in Hz), with one
  exception: the train speed ``analysis.speed_kmh`` is in km/h.  The unit of
  every key is in its comment in ``paper.toml`` and in :data:`SCHEMA`.
* Axes: x forward (the direction of travel), y to the left, z up
  (right-handed).
* Wheelsets are numbered from the front of the train: wheelset 1 is the
  leading wheelset of car 1; a car's wheelsets are at
  ``+-half_bogie_spacing +- half_wheelbase`` from its centre, cars are
  ``car_length`` apart.
* "Left" and "right" are as seen in the direction of travel.
* Time: at t = 0 the first wheelset is ``analysis.approach_length`` before the
  first beam end of the bridge, on rigid track; the approach and the exit are
  rigid track.  With ``duration = "auto"`` the analysis runs until the last
  wheelset has left the bridge.  The time grid is ``t_k = k dt``,
  ``k = 0 .. n_steps`` (:func:`n_steps` intervals, ``n_steps + 1`` points).

Public API
----------
:class:`CaseError`, :data:`SCHEMA`, :func:`load_case`, :func:`loads_case`,
:func:`validate_case`, :func:`render_case`, :func:`case_hash`,
:func:`speed_ms`, :func:`n_wheelsets`, :func:`train_length`,
:func:`bridge_length`, :func:`duration_s`, :func:`n_steps`,
:func:`excitation_band_hz`, :func:`case_summary`, :func:`paper_text`,
:func:`builtin_cases`, :func:`schema_markdown`.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "CaseError",
    "Field",
    "SCHEMA",
    "TABLES",
    "STEPS_PER_PERIOD",
    "builtin_cases",
    "paper_text",
    "load_case",
    "loads_case",
    "validate_case",
    "render_case",
    "case_hash",
    "speed_ms",
    "n_wheelsets",
    "train_length",
    "bridge_length",
    "duration_s",
    "n_steps",
    "excitation_band_hz",
    "case_summary",
    "schema_markdown",
]

DATA_DIR = Path(__file__).resolve().parent / "data"
PAPER_PATH = DATA_DIR / "paper.toml"

#: Minimum number of time steps per period of the highest excitation frequency.
STEPS_PER_PERIOD = 8


class CaseError(ValueError):
    """An invalid case: the message is one line naming the key, the value and what is allowed."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class Field:
    """Schema of one case key.

    kind: ``"float"``, ``"int"``, ``"bool"``, ``"str"``, ``"float2"`` (list of two
    numbers) or ``"duration"`` (number of seconds or ``"auto"``).
    lo / hi: bounds (None: unbounded); lo_open / hi_open: exclusive bounds.
    choices: allowed strings (``"str"`` only).  even: integer must be even.
    """

    kind: str
    unit: str
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    even: bool = False

    def range_text(self) -> str:
        """The allowed range as text: ``> 0``, ``in [0, 1)``, ``one of "log", "uniform"``."""
        if self.choices:
            return "one of " + ", ".join(_fmt(c) for c in self.choices)
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            return (f"in {'(' if self.lo_open else '['}{_num(lo)}, "
                    f"{_num(hi)}{')' if self.hi_open else ']'}")
        if lo is not None:
            return f"{'>' if self.lo_open else '>='} {_num(lo)}"
        if hi is not None:
            return f"{'<' if self.hi_open else '<='} {_num(hi)}"
        return ""


def _pos(unit: str, description: str) -> Field:  # physical quantity, zero non-physical
    return Field("float", unit, description, lo=0.0, lo_open=True)


def _nonneg(unit: str, description: str) -> Field:  # zero is physical (damping, offsets)
    return Field("float", unit, description, lo=0.0)


def _real(unit: str, description: str) -> Field:  # any finite number
    return Field("float", unit, description)


def _count(description: str, lo: int = 1, even: bool = False) -> Field:
    return Field("int", "-", description, lo=lo, even=even)


#: Schema of every case key, by table, in the order of ``paper.toml``.
SCHEMA: dict[str, dict[str, Field]] = {
    "vehicle": {
        "car_body_mass": _pos("kg", "car body mass"),
        "car_body_roll_inertia": _pos("kg*m^2", "car body moment of inertia about x"),
        "car_body_pitch_inertia": _pos("kg*m^2", "car body moment of inertia about y"),
        "car_body_yaw_inertia": _pos("kg*m^2", "car body moment of inertia about z"),
        "bogie_mass": _pos("kg", "bogie mass"),
        "bogie_roll_inertia": _pos("kg*m^2", "bogie moment of inertia about x"),
        "bogie_pitch_inertia": _pos("kg*m^2", "bogie moment of inertia about y"),
        "bogie_yaw_inertia": _pos("kg*m^2", "bogie moment of inertia about z"),
        "wheelset_mass": _pos("kg", "wheelset mass"),
        "wheelset_roll_inertia": _pos("kg*m^2", "wheelset moment of inertia about x"),
        "wheel_radius": _pos("m", "wheel rolling radius"),
        "half_wheelbase": _pos("m", "bogie centre to wheelset, longitudinal (d1)"),
        "half_bogie_spacing": _pos("m", "car body centre to bogie centre, longitudinal"),
        "half_primary_spacing": _pos("m", "track centre to primary spring, lateral (b1)"),
        "half_secondary_spacing": _pos("m", "track centre to secondary spring, lateral (b2)"),
        "car_body_cg_to_secondary": _nonneg(
            "m", "vertical, car body centre of mass down to secondary suspension"),
        "secondary_to_bogie_cg": _nonneg(
            "m", "vertical, secondary suspension down to bogie centre of mass"),
        "bogie_cg_to_primary": _nonneg(
            "m", "vertical, bogie centre of mass down to primary suspension"),
        "primary_above_axle": _nonneg("m", "vertical, axle up to primary suspension"),
        "primary_stiffness_x": _pos("N/m", "primary stiffness, longitudinal, per axle box"),
        "primary_stiffness_y": _pos("N/m", "primary stiffness, lateral, per axle box"),
        "primary_stiffness_z": _pos("N/m", "primary stiffness, vertical, per axle box (k1)"),
        "primary_damping_x": _nonneg("N*s/m", "primary damping, longitudinal, per axle box"),
        "primary_damping_y": _nonneg("N*s/m", "primary damping, lateral, per axle box"),
        "primary_damping_z": _nonneg("N*s/m", "primary damping, vertical, per axle box (c1)"),
        "secondary_stiffness_x": _pos("N/m", "secondary stiffness, longitudinal, per side of each bogie"),
        "secondary_stiffness_y": _pos("N/m", "secondary stiffness, lateral, per side of each bogie"),
        "secondary_stiffness_z": _pos("N/m", "secondary stiffness, vertical, per side of each bogie"),
        "secondary_damping_x": _nonneg("N*s/m", "secondary damping, longitudinal, per side of each bogie"),
        "secondary_damping_y": _nonneg("N*s/m", "secondary damping, lateral, per side of each bogie"),
        "secondary_damping_z": _nonneg("N*s/m", "secondary damping, vertical, per side of each bogie"),
        "contact_spacing": _pos("m", "lateral distance between the two wheel-rail contact points (g0)"),
        "lateral_creep_coefficient": _pos(
            "N", "lateral Kalker creep coefficient f22 per wheel; creep damping c_c = f22/V"),
    },
    "train": {
        "n_cars": _count("number of identical cars"),
        "car_length": _pos("m", "car centre to car centre"),
    },
    "bridge": {
        "rigid": Field("bool", "-", "true: no bridge, the whole track is rigid"),
        "n_spans": _count("number of simply supported spans (on n_spans - 1 piers)"),
        "span_length": _pos("m", "span length, bearing to bearing"),
        "overhang": _nonneg("m", "beam end to bearing"),
        "gap": _nonneg("m", "gap between adjacent beam ends"),
        "mass_per_length": _pos("kg/m", "span mass per length, with secondary load"),
        "torsional_inertia_per_length": _pos("kg*m^2/m", "span mass moment of inertia about x per length"),
        "axial_stiffness": _pos("N", "axial stiffness E*A of the span"),
        "vertical_frequency": _pos("Hz", "first vertical span mode (calibration target)"),
        "torsional_frequency": _pos("Hz", "first torsional span mode (calibration target)"),
        "lateral_frequency": _pos("Hz", "first lateral span mode (calibration target)"),
        "damping_ratio": Field("float", "-", "Rayleigh damping ratio at the two reference frequencies",
                               lo=0.0, hi=1.0, hi_open=True),
        "rayleigh_frequencies": Field("float2", "Hz", "the two reference frequencies of Rayleigh damping",
                                      lo=0.0, lo_open=True),
        "pier_height": _pos("m", "pier base (fixed) to bearing level"),
        "pier_diameter": _pos("m", "diameter of the solid circular pier section"),
        "pier_youngs_modulus": _pos("Pa", "Young's modulus of the piers"),
        "pier_poisson_ratio": Field("float", "-", "Poisson's ratio of the piers",
                                    lo=-1.0, hi=0.5, lo_open=True, hi_open=True),
        "pier_density": _pos("kg/m^3", "density of the piers"),
        "elements_per_span": _count("beam elements along each span (between beam ends)", lo=2, even=True),
        "elements_per_pier": _count("beam elements along each pier"),
        "mode_cutoff": _pos("Hz", "modal reduction: keep every bridge mode below this frequency"),
    },
    "track": {
        "eccentricity": _real("m", "lateral offset of the track centre from the section centre, + to the left (e)"),
        "height": _real("m", "height of the rail top above the section centre (h)"),
        "load_spread": _nonneg("m", "half-width of the triangular longitudinal distribution of a wheel load by the rail (EN 1991-2 6.3.6.1); 0: point load (A4)"),
        "wavelength_min": _pos("m", "shortest irregularity wavelength"),
        "wavelength_max": _pos("m", "longest irregularity wavelength"),
        # a frequency band needs at least its two end points
        "n_frequencies": _count("points of the shared spatial-frequency grid", lo=2),
        "frequency_spacing": Field("str", "-", "spacing of the spatial-frequency grid (loglinear: log cells above the knee wavelength, equal cells in n below it)",
                                   choices=("log", "uniform", "loglinear")),
        "wavelength_knee": _pos("m", "knee of the loglinear grid: wavelength where the log cells turn into equal cells in n"),
        "profile_psd_file": Field("path", "-", 'CSV table (n in 1/m, S in m^2/(1/m)) replacing the TB/T 3352 profile spectrum; "" = the standard'),
        "cross_level_psd_file": Field("path", "-", 'CSV table (n, S of the cross-level c in m^2/(1/m)) replacing the standard; ""= the standard'),
        "alignment_psd_file": Field("path", "-", 'CSV table (n, S in m^2/(1/m)) replacing the TB/T 3352 alignment spectrum; "" = the standard'),
    },
    "analysis": {
        "speed_kmh": _pos("km/h", "constant train speed"),
        "dt": _pos("s", "time step (Newmark, average acceleration)"),
        "precision": Field("str", "-", "floating-point precision of the PEM and Monte Carlo columns "
                           "(the deterministic command runs in float64)", choices=("float32", "float64")),
        "duration": Field("duration", "s", 'analysis duration, or "auto": until the last wheelset has left the bridge',
                          lo=0.0, lo_open=True),
        "approach_length": _nonneg("m", "rigid track between the first wheelset at t = 0 and the bridge"),
        "gravity": _pos("m/s^2", "gravitational acceleration"),
    },
    "limits": {
        "name": Field("str", "-", "name of the set of running-safety limits (reported)"),
        "derailment_coefficient": _pos("-", "limit of the derailment coefficient Q/P"),
        "wheel_unloading_rate": Field("float", "-", "limit of the wheel unloading rate 1 - P/P0",
                                      lo=0.0, hi=1.0, lo_open=True),
        "lateral_axle_force_factor": _pos(
            "-", "lateral wheel-axle force limit = factor * (15 kN + P_st/3), P_st the static axle load"),
        "car_body_acc_vertical": _pos("m/s^2", "limit of the vertical car body acceleration"),
        "car_body_acc_lateral": _pos("m/s^2", "limit of the lateral car body acceleration"),
    },
    "outputs": {
        "span": Field("int", "-", "span whose mid-span is reported (1 = first); 0 = the middle span", lo=0),
        "wheelset": Field("int", "-", "wheelset whose safety factors Table 6 and the envelopes show (1 = front)", lo=1),
    },
}

#: The tables of a case, in order.
TABLES: tuple[str, ...] = tuple(SCHEMA)


# --------------------------------------------------------------------------- formatting


def _num(x: float) -> str:
    return f"{x:g}"


def _toml_string(s: str) -> str:
    out = ['"']
    for ch in s:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _fmt(value: Any) -> str:
    """A value as TOML-like text (used in messages and in :func:`render_case`)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_fmt(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _fmt_down(x: float, digits: int = 6) -> str:
    """x rounded *down* to `digits` significant digits (a bound the user can copy)."""
    if x <= 0 or not math.isfinite(x):
        return _num(x)
    q = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return f"{math.floor(x / q * (1 + 1e-15)) * q:.{digits}g}"


# --------------------------------------------------------------------------- sources


def builtin_cases() -> list[str]:
    """Names of the built-in cases (``pem/data/*.toml`` without the suffix)."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def paper_text() -> str:
    """The text of ``pem/data/paper.toml``."""
    return PAPER_PATH.read_text(encoding="utf-8")


def _parse_toml(text: str, name: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"case file {name!r}: invalid TOML: {exc}") from None


def _paper_data() -> dict:
    return _parse_toml(paper_text(), str(PAPER_PATH))


def _resolve(source: str | os.PathLike) -> Path:
    """A built-in case name or a file path -> the path of the file to read."""
    text = os.fspath(source)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    is_bare_name = (text and os.sep not in text and "/" not in text
                    and not text.endswith(".toml") and text not in (".", ".."))
    if is_bare_name and (DATA_DIR / f"{text}.toml").is_file():
        return DATA_DIR / f"{text}.toml"
    path = Path(text)
    if not path.exists():
        hint = ""
        if is_bare_name:
            hint = " (built-in cases: " + ", ".join(builtin_cases()) + ")"
        raise CaseError(f"case file {text!r} not found{hint}")
    if path.is_dir():
        raise CaseError(f"case file {text!r} is a directory, not a TOML file")
    return path


def _read_file(path: Path, shown: str) -> dict:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CaseError(f"case file {shown!r}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CaseError(f"case file {shown!r}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return _parse_toml(text, shown)


# --------------------------------------------------------------------------- merging


def _unknown_table(table: str, value: Any, key: str | None = None) -> CaseError:
    where = f"{table}.{key} = {_fmt(value)}" if key is not None else f"[{table}]"
    close = difflib.get_close_matches(table, TABLES, n=1)
    hint = f" (did you mean [{close[0]}]?)" if close else ""
    return CaseError(f"{where}: unknown table {table!r}{hint}; allowed tables: {', '.join(TABLES)}")


def _unknown_key(table: str, key: str, value: Any) -> CaseError:
    allowed = list(SCHEMA[table])
    close = difflib.get_close_matches(key, allowed, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return CaseError(f"{table}.{key} = {_fmt(value)}: unknown key{hint}; "
                     f"allowed keys in [{table}]: {', '.join(allowed)}")


def _merge(base: dict, data: Mapping, origin: str) -> None:
    """Merge a parsed (partial) case into `base` in place, table by table."""
    for table, content in data.items():
        if table not in SCHEMA:
            if isinstance(content, Mapping):
                raise _unknown_table(table, content)
            raise CaseError(f"{table} = {_fmt(content)}: unknown top-level key in {origin}; "
                            f"a case file holds only the tables {', '.join(TABLES)}")
        if not isinstance(content, Mapping):
            raise CaseError(f"{table} = {_fmt(content)}: must be a table [{table}] in {origin}")
        for key, value in content.items():
            if key not in SCHEMA[table]:
                raise _unknown_key(table, key, value)
            base[table][key] = copy.deepcopy(value)


def _parse_override(item: str) -> tuple[str, str, Any]:
    if not isinstance(item, str) or "=" not in item:
        raise CaseError(f"override {item!r}: must be KEY=VALUE, e.g. analysis.speed_kmh=300")
    key, _, text = item.partition("=")
    key, text = key.strip(), text.strip()
    parts = key.split(".")
    if len(parts) != 2 or not all(parts):
        raise CaseError(f"override {item!r}: KEY must be TABLE.KEY, e.g. analysis.speed_kmh=300")
    table, name = parts
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    if table not in SCHEMA:
        raise _unknown_table(table, value, name)
    if name not in SCHEMA[table]:
        raise _unknown_key(table, name, value)
    return table, name, value


# --------------------------------------------------------------------------- validation


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _in_range(f: Field, x: float) -> bool:
    if f.lo is not None and (x <= f.lo if f.lo_open else x < f.lo):
        return False
    if f.hi is not None and (x >= f.hi if f.hi_open else x > f.hi):
        return False
    return True


def _check_value(table: str, key: str, f: Field, value: Any) -> Any:
    """Check one value against its schema; return it normalised (ints -> floats for floats)."""
    name = f"{table}.{key} = {_fmt(value)}"
    unit = f" ({f.unit})" if f.unit and f.unit != "-" else ""
    rng = f.range_text()

    if f.kind == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{name}: must be true or false")
        return value

    if f.kind == "path":
        if not isinstance(value, str):
            raise CaseError(f"{name} = {_fmt(value)}: must be a file path (string), or \"\" for none")
        if value and not Path(value).is_file():
            raise CaseError(f"{name} = {_fmt(value)}: file not found (paths are relative to the "
                            f"working directory; \"\" for none)")
        return value

    if f.kind == "str":
        if not isinstance(value, str):
            raise CaseError(f"{name}: must be a string" + (f", {rng}" if rng else ""))
        if f.choices and value not in f.choices:
            raise CaseError(f"{name}: must be {rng}")
        if not f.choices and not value.strip():
            raise CaseError(f"{name}: must be a non-empty string")
        return value

    if f.kind == "int":
        what = "an even integer" if f.even else "an integer"
        if not isinstance(value, int) or isinstance(value, bool):
            raise CaseError(f"{name}: must be {what} {rng}")
        if not _in_range(f, value) or (f.even and value % 2):
            raise CaseError(f"{name}: must be {what} {rng}")
        return value

    if f.kind == "duration":
        if isinstance(value, str) and value == "auto":
            return value
        if not _is_number(value) or not math.isfinite(value) or not _in_range(f, value):
            raise CaseError(f'{name}: must be a number {rng}{unit} or "auto"')
        return float(value)

    if f.kind == "float2":
        if (not isinstance(value, list) or len(value) != 2
                or not all(_is_number(v) and math.isfinite(v) and _in_range(f, v) for v in value)):
            raise CaseError(f"{name}: must be a list of two distinct numbers, each {rng}{unit}")
        a, b = float(value[0]), float(value[1])
        if a == b:
            raise CaseError(f"{name}: the two frequencies must be distinct{unit}")
        return [a, b]

    if f.kind == "float":
        if not _is_number(value):
            raise CaseError(f"{name}: must be a number {rng}{unit}")
        if not math.isfinite(value):
            raise CaseError(f"{name}: must be a finite number {rng}{unit}")
        if not _in_range(f, value):
            raise CaseError(f"{name}: must be {rng}{unit}")
        return float(value)

    raise AssertionError(f"unknown schema kind {f.kind!r}")  # pragma: no cover


def _check_consistency(c: dict) -> None:
    """Cross-field checks on a case whose values are individually valid."""
    tr, veh, trn, br, an, out = (c["track"], c["vehicle"], c["train"], c["bridge"],
                                 c["analysis"], c["outputs"])
    if not tr["wavelength_min"] < tr["wavelength_max"]:
        raise CaseError(
            f"track.wavelength_min = {_fmt(tr['wavelength_min'])}, track.wavelength_max = "
            f"{_fmt(tr['wavelength_max'])}: wavelength_min must be < wavelength_max (m)")
    if tr["frequency_spacing"] == "loglinear" and not tr["wavelength_min"] < tr["wavelength_knee"] < tr["wavelength_max"]:
        raise CaseError(
            f"track.wavelength_knee = {_fmt(tr['wavelength_knee'])}: must lie between track.wavelength_min = "
            f"{_fmt(tr['wavelength_min'])} and track.wavelength_max = {_fmt(tr['wavelength_max'])} (m) "
            f"for the loglinear grid")

    reach = veh["half_bogie_spacing"] + veh["half_wheelbase"]
    if not reach < trn["car_length"] / 2:
        raise CaseError(
            f"vehicle.half_bogie_spacing + vehicle.half_wheelbase = {_fmt(veh['half_bogie_spacing'])} + "
            f"{_fmt(veh['half_wheelbase'])} = {_num(reach)} m: must be < train.car_length / 2 = "
            f"{_num(trn['car_length'] / 2)} m (the wheelsets must lie inside the car)")

    if out["span"] > br["n_spans"]:
        raise CaseError(
            f"outputs.span = {out['span']}: must be in [0, bridge.n_spans] = [0, {br['n_spans']}] "
            f"(1 = first span, 0 = the middle span)")

    if out["wheelset"] > 4 * trn["n_cars"]:
        raise CaseError(
            f"outputs.wheelset = {out['wheelset']}: must be in [1, 4 * train.n_cars] = "
            f"[1, {4 * trn['n_cars']}] (1 = the front wheelset)")

    v = an["speed_kmh"] / 3.6
    f_max = v / tr["wavelength_min"]
    dt_max = 1.0 / (STEPS_PER_PERIOD * f_max)
    if an["dt"] > dt_max * (1 + 1e-12):
        raise CaseError(
            f"analysis.dt = {_fmt(an['dt'])}: too coarse; the highest excitation frequency "
            f"V / track.wavelength_min = {f_max:.6g} Hz (at analysis.speed_kmh = {_fmt(an['speed_kmh'])}) "
            f"needs at least {STEPS_PER_PERIOD} steps per period: dt must be <= {_fmt_down(dt_max)} s")

    if an["duration"] != "auto" and not an["duration"] > an["dt"]:
        raise CaseError(f"analysis.duration = {_fmt(an['duration'])}: must be > analysis.dt = "
                        f"{_fmt(an['dt'])} s (or \"auto\")")


def validate_case(case: Mapping) -> dict:
    """Validate a complete case (every table and key) and return a normalised deep copy.

    Normalisation: integers given for float keys become floats, lists of two numbers
    become lists of two floats.  Raises :class:`CaseError` on the first problem.
    """
    if not isinstance(case, Mapping):
        raise CaseError(f"a case must be a mapping of tables, not {type(case).__name__}")
    for table, content in case.items():
        if table not in SCHEMA:
            raise _unknown_table(table, content)
    out: dict[str, dict[str, Any]] = {}
    for table, fields in SCHEMA.items():
        content = case.get(table)
        if not isinstance(content, Mapping):
            raise CaseError(f"[{table}]: missing table" if content is None
                            else f"{table} = {_fmt(content)}: must be a table")
        for key, value in content.items():
            if key not in fields:
                raise _unknown_key(table, key, value)
        out[table] = {}
        for key, f in fields.items():
            if key not in content:
                raise CaseError(f"{table}.{key}: missing key ({f.description})")
            out[table][key] = _check_value(table, key, f, content[key])
    _check_consistency(out)
    return out


def _build(data: Mapping | None, origin: str, overrides: Sequence[str]) -> dict:
    if isinstance(overrides, str):
        overrides = [overrides]
    case = _paper_data()
    if data is not None:
        _merge(case, data, origin)
    for item in overrides:
        table, key, value = _parse_override(item)
        case[table][key] = value
    return validate_case(case)


def load_case(source: str | os.PathLike = "paper", overrides: Sequence[str] = ()) -> dict:
    """Read, merge and validate a case.

    source: ``"paper"`` (or the name of any built-in case ``pem/data/<name>.toml``) or
    the path of a TOML case file.  The file is read on top of ``paper.toml`` (table by
    table), then each override ``"TABLE.KEY=VALUE"`` is applied (VALUE parsed as TOML,
    else taken as a bare string).  Returns a plain nested dict ``{table: {key: value}}``.
    Raises :class:`CaseError` for a missing file, bad TOML, unknown table or key, wrong
    type, value out of range or inconsistent values.
    """
    path = _resolve(source)
    shown = os.fsdecode(os.fspath(source))
    data = _read_file(path, shown)
    return _build(data, f"case file {shown!r}", overrides)


def loads_case(text: str, overrides: Sequence[str] = (), *, name: str = "<string>") -> dict:
    """Like :func:`load_case`, from the text of a case file (`name` is used in messages)."""
    return _build(_parse_toml(text, name), f"case {name!r}", overrides)


# --------------------------------------------------------------------------- rendering

_KEY_LINE = re.compile(r"^(\s*)([A-Za-z0-9_-]+)(\s*=\s*)(.*)$")
_TABLE_LINE = re.compile(r"^\s*\[\s*([A-Za-z0-9_-]+)\s*\]")


def _split_value_comment(rest: str) -> tuple[str, str]:
    """Split 'VALUE   # comment' into ('VALUE', '   # comment'), '#' in strings respected."""
    pos = rest.find("#")
    while pos != -1:
        try:
            tomllib.loads("v = " + rest[:pos])
        except tomllib.TOMLDecodeError:
            pos = rest.find("#", pos + 1)
            continue
        value = rest[:pos].rstrip()
        return value, rest[len(value):]
    return rest.rstrip(), ""


def render_case(case: Mapping) -> str:
    """The text of ``paper.toml`` with every value replaced by the case's value.

    Comments, units and layout are kept; a value equal to the paper value keeps its
    original spelling (``1.0e5``).  The result is a complete, valid case file:
    ``loads_case(render_case(c)) == c`` for every valid case ``c``.
    """
    case = validate_case(case)
    lines = []
    table = None
    for line in paper_text().splitlines(keepends=True):
        body = line.rstrip("\r\n")
        ending = line[len(body):]
        m_table = _TABLE_LINE.match(body)
        if m_table:
            table = m_table.group(1)
            lines.append(line)
            continue
        m_key = _KEY_LINE.match(body)
        if not m_key or table is None or m_key.group(2) not in case.get(table, {}):
            lines.append(line)
            continue
        indent, key, eq, rest = m_key.groups()
        old_text, comment = _split_value_comment(rest)
        old_value = tomllib.loads("v = " + old_text)["v"]
        new_value = case[table][key]
        if type(old_value) is type(new_value) and old_value == new_value:
            lines.append(line)
            continue
        head = f"{indent}{key}{eq}{_fmt(new_value)}"
        if comment:
            column = len(body) - len(comment.lstrip())  # where the comment starts
            head = (head.ljust(column) if len(head) + 2 <= column else head + "  ") + comment.lstrip()
        lines.append(head + ending)
    return "".join(lines)


# --------------------------------------------------------------------------- derived values


def case_hash(case: Mapping) -> str:
    """First 16 hex characters of the sha256 of the case as canonical JSON (sorted keys)."""
    text = json.dumps(case, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def speed_ms(case: Mapping) -> float:
    """Train speed V in m/s."""
    return case["analysis"]["speed_kmh"] / 3.6


def n_wheelsets(case: Mapping) -> int:
    """Number of wheelsets of the train (4 per car)."""
    return 4 * case["train"]["n_cars"]


def train_length(case: Mapping) -> float:
    """Distance from the first to the last wheelset, m."""
    v, t = case["vehicle"], case["train"]
    return (t["n_cars"] - 1) * t["car_length"] + 2.0 * (v["half_bogie_spacing"] + v["half_wheelbase"])


def bridge_length(case: Mapping) -> float:
    """Deck length from the first to the last beam end, m (0 for a rigid bridge)."""
    b = case["bridge"]
    if b["rigid"]:
        return 0.0
    n = b["n_spans"]
    return n * (b["span_length"] + 2.0 * b["overhang"]) + (n - 1) * b["gap"]


def duration_s(case: Mapping) -> float:
    """Analysis duration in s.

    ``"auto"``: the time for the first wheelset to travel approach_length + bridge
    length + train length, i.e. until the last wheelset has left the bridge (bridge
    length 0 for a rigid bridge).
    """
    d = case["analysis"]["duration"]
    if d == "auto":
        travel = case["analysis"]["approach_length"] + bridge_length(case) + train_length(case)
        return travel / speed_ms(case)
    return float(d)


def n_steps(case: Mapping) -> int:
    """Number of time steps ceil(duration / dt); the grid has n_steps + 1 points k*dt."""
    return max(1, math.ceil(round(duration_s(case) / case["analysis"]["dt"], 9)))


def excitation_band_hz(case: Mapping) -> tuple[float, float]:
    """Temporal excitation band (V / wavelength_max, V / wavelength_min) in Hz."""
    v = speed_ms(case)
    return v / case["track"]["wavelength_max"], v / case["track"]["wavelength_min"]


def case_summary(case: Mapping) -> list[tuple[str, str]]:
    """Label/value lines derivable from the case alone (no model is built)."""
    an, tr = case["analysis"], case["track"]
    f_lo, f_hi = excitation_band_hz(case)
    if case["bridge"]["rigid"]:
        bridge = "0 m (rigid track, no bridge)"
    else:
        b = case["bridge"]
        bridge = f"{bridge_length(case):.3f} m ({b['n_spans']} spans of {b['span_length']:g} m)"
    if an["duration"] == "auto":
        duration = f"{duration_s(case):.4f} s (auto: until the last wheelset has left the bridge)"
    else:
        duration = f"{duration_s(case):.4f} s"
    return [
        ("speed", f"{an['speed_kmh']:g} km/h = {speed_ms(case):.4f} m/s"),
        ("cars", str(case["train"]["n_cars"])),
        ("wheelsets", str(n_wheelsets(case))),
        ("train length (first to last wheelset)", f"{train_length(case):.3f} m"),
        ("bridge length (beam end to beam end)", bridge),
        ("duration", duration),
        ("time steps", f"{n_steps(case)} (dt = {an['dt']:g} s)"),
        ("excitation band", f"{f_lo:.4g} - {f_hi:.4g} Hz (wavelengths {tr['wavelength_min']:g} - "
                            f"{tr['wavelength_max']:g} m, {tr['n_frequencies']} frequencies, "
                            f"{tr['frequency_spacing']}"
                            + (f", knee {tr['wavelength_knee']:g} m" if tr["frequency_spacing"] == "loglinear" else "")
                            + ")"),
        ("limits", case["limits"]["name"]),
    ]


def schema_markdown() -> str:
    """The schema as a Markdown table (key, type, unit, allowed, description), for the README."""
    kinds = {"float": "float", "int": "int", "bool": "bool", "str": "string", "path": "path",
             "float2": "[float, float]", "duration": 'float or "auto"'}
    rows = ["| key | type | unit | allowed | description |", "|---|---|---|---|---|"]
    for table, fields in SCHEMA.items():
        for key, f in fields.items():
            allowed = f.range_text() or "any finite"
            if f.even:
                allowed += ", even"
            if f.kind == "bool":
                allowed = "true, false"
            rows.append(f"| `{table}.{key}` | {kinds[f.kind]} | {f.unit} | {allowed} | {f.description} |")
    return "\n".join(rows) + "\n"

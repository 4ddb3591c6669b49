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
* Consist: ``[vehicle]`` and ``train.n_cars`` give a train of identical cars
  ``train.car_length`` apart (the short form).  A mixed consist lists its vehicle
  types in ``[[train.vehicles]]`` tables, in order from the front (schema
  :data:`VEHICLE_TABLE`): each a ``count`` of consecutive cars, optionally a
  ``name``, a ``car_length`` and any ``[vehicle]`` key but
  :data:`SHARED_VEHICLE_KEYS`; a key a table does not give comes from
  ``[vehicle]`` (``car_length`` from ``train.car_length``), so a trailer table
  can be just ``count = 6``.  ``train.n_cars`` is then the sum of the counts (a
  given ``train.n_cars`` must equal it).  Example, a power car at each end of six
  trailers (the trailers are the ``[vehicle]`` car)::

      [[train.vehicles]]
      name = "power car"
      count = 1
      car_body_mass = 48000.0
      car_length = 26.0

      [[train.vehicles]]
      name = "trailer"
      count = 6

      [[train.vehicles]]
      name = "power car"
      count = 1
      car_body_mass = 48000.0
      car_length = 26.0

  :func:`vehicle_types` and :func:`cars` give the consist of either form.
* Types: numbers are floats unless stated otherwise; an integer is accepted
  where a float is expected (``speed_kmh = 300``) but a float is not accepted
  where an integer is expected (``n_cars = 2.5``); booleans are ``true`` /
  ``false`` and are never accepted as numbers; NaN and infinities are rejected
  everywhere.  ``analysis.duration`` is a number of seconds or the string
  ``"auto"``; ``bridge.rayleigh_frequencies`` is a list of two numbers.
* Ranges: every number has a lower and an upper bound in :data:`SCHEMA`, what a
  railway vehicle, bridge or track can physically be (the counts of spans and
  elements: what the dense bridge model affords); keys that depend on each other
  are then checked together (:func:`validate_case`), e.g. the span frequencies
  against the span length (:func:`span_frequency_bounds`).  Every check runs
  before anything is computed.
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
  ``+-half_bogie_spacing +- half_wheelbase`` from its centre; car i's centre
  trails car i - 1's by ``(car_length_{i-1} + car_length_i) / 2``, so cars of
  one length are ``car_length`` apart (:func:`car_centres`).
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
:func:`speed_ms`, :func:`n_wheelsets`, :class:`VehicleType`, :data:`VEHICLE_TABLE`,
:func:`vehicle_types`, :func:`cars`, :func:`car_centres`, :func:`consist_text`, :func:`train_length`,
:func:`bridge_length`, :func:`span_layout`, :func:`span_frequencies_of`, :func:`duration_s`, :func:`n_steps`,
:func:`excitation_band_hz`, :func:`case_summary`, :func:`paper_text`,
:func:`builtin_cases`, :func:`schema_markdown`, :func:`format_value`,
:func:`span_frequency_bounds`.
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

from .bridge_layout import SpanLayout, girders_of
from .closed_forms import SECTION_FREQUENCY, SECTION_KEYS, span_frequencies
from .deck import span_cutoff

__all__ = [
    "CaseError",
    "ParameterError",
    "Field",
    "deck_cutoff",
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
    "reported_span",
    "n_wheelsets",
    "VehicleType",
    "VEHICLE_TABLE",
    "SHARED_VEHICLE_KEYS",
    "vehicle_types",
    "cars",
    "car_centres",
    "consist_text",
    "train_length",
    "bridge_length",
    "span_layout",
    "span_frequencies_of",
    "duration_s",
    "window_step_s",
    "n_steps",
    "excitation_band_hz",
    "case_summary",
    "schema_markdown",
    "format_value",
    "span_frequency_bounds",
]

DATA_DIR = Path(__file__).resolve().parent / "data"
PAPER_PATH = DATA_DIR / "paper.toml"

#: Minimum number of time steps per period of the highest excitation frequency.
STEPS_PER_PERIOD = 8
#: Most time steps of one analysis (duration / dt): every output is kept at every step.
MAX_STEPS = 1_000_000


class CaseError(ValueError):
    """An invalid case: the message is one line naming the key, the value and what is allowed."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class ParameterError(CaseError):
    """A bad argument of a library function, named as the function names it
    (``"n_samples = 1: must be >= 2"``); an application names its own option instead
    (:meth:`for_options`).

    ``arguments``: (parameter, value shown) pairs, the value None for a switch;
    ``requirement``: what is allowed."""

    def __init__(self, arguments: Sequence[tuple[str, str | None]], requirement: str):
        self.arguments, self.requirement = tuple(arguments), str(requirement)
        super().__init__(self._text({p: f"{p} = {v}" if v is not None else p for p, v in self.arguments}))

    def _text(self, shown: dict) -> str:
        return ", ".join(shown[p] for p, _ in self.arguments) + ": " + self.requirement

    def for_options(self, options: Mapping[str, str]) -> str:
        """The message with each parameter that ``options`` maps (parameter -> option, e.g.
        ``{"n_samples": "--samples"}``) named as that option: ``"--samples 1: must be >= 2"``."""
        shown = {}
        for p, v in self.arguments:
            name = options.get(p)
            shown[p] = (f"{p} = {v}" if v is not None else p) if name is None else \
                (f"{name} {v}" if v is not None else name)
        return " ".join(self._text(shown).split())


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class Field:
    """Schema of one case key.

    kind: ``"float"``, ``"int"``, ``"bool"``, ``"str"``, ``"float2"`` (list of two
    numbers), ``"floats"`` (list of numbers, as many as ``bridge.n_spans`` allows, or none),
    ``"continuity"`` (one of ``choices`` or a list of positive integers), ``"section"`` (inline
    table of numbers keyed by :data:`pem.closed_forms.SECTION_KEYS`) or ``"duration"`` (number of
    seconds or ``"auto"``).
    lo / hi: bounds (None: unbounded; every number key has both); lo_open / hi_open: exclusive
    bounds.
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


def _between(unit: str, description: str, lo: float, hi: float) -> Field:
    """A float key allowed in the closed range [lo, hi]."""
    return Field("float", unit, description, lo=lo, hi=hi)


def _count(description: str, lo: int, hi: int, even: bool = False) -> Field:
    """An integer key allowed in [lo, hi]."""
    return Field("int", "-", description, lo=lo, hi=hi, even=even)


# Every range holds what a railway vehicle, a railway bridge or a track can physically be, with a
# margin of several times beyond the lightest / heaviest, shortest / longest built (the paper case
# sits well inside): a value outside is a typo or a unit mix-up (kN for N, mm for m, t for kg).
# Where the physically possible value of a key depends on others (the span frequencies on the span
# length, the piers' strength on the deck's weight, ...), the cross-key checks of
# :func:`_check_consistency` narrow it further.  The counts of spans and elements are bounded by
# the model's cost: the bridge's FE matrices are dense and its calibration solves them some twenty
# times (twenty spans of 16 elements: about 2,600 DOFs), so a longer viaduct is the model of a
# window of spans (bridge.window_spans, pem.viaduct), whose count is bounded by the steps of a
# crossing; 16 elements resolve a span's low modes (mesh convergence test).

#: The most spans of a model of every span (``bridge.window_spans = 0``): its finite-element
#: matrices are dense.
FULL_MODEL_SPANS = 20

#: Schema of every case key, by table, in the order of ``paper.toml``.
SCHEMA: dict[str, dict[str, Field]] = {
    "vehicle": {
        # car bodies of 10 t (light rail) to 130 t (loaded heavy-haul wagon); bogies 2 to 12 t;
        # wheelsets 0.5 to 3 t; inertias from radii of gyration of 0.3 m to half the car length
        "car_body_mass": _between("kg", "car body mass", 1e3, 2e5),
        "car_body_roll_inertia": _between("kg*m^2", "car body moment of inertia about x", 1e2, 1e7),
        "car_body_pitch_inertia": _between("kg*m^2", "car body moment of inertia about y", 1e3, 1e8),
        "car_body_yaw_inertia": _between("kg*m^2", "car body moment of inertia about z", 1e3, 1e8),
        "bogie_mass": _between("kg", "bogie mass", 1e2, 3e4),
        "bogie_roll_inertia": _between("kg*m^2", "bogie moment of inertia about x", 10.0, 1e5),
        "bogie_pitch_inertia": _between("kg*m^2", "bogie moment of inertia about y", 10.0, 1e5),
        "bogie_yaw_inertia": _between("kg*m^2", "bogie moment of inertia about z", 10.0, 1e5),
        "wheelset_mass": _between("kg", "wheelset mass", 1e2, 1e4),
        "wheelset_roll_inertia": _between("kg*m^2", "wheelset moment of inertia about x", 10.0, 1e4),
        # wheel diameters 0.33 to 1.25 m; bogie wheelbases 1.5 to 4 m; bogie centres up to 19 m apart;
        # lateral and vertical offsets within a loading gauge of about 3.4 m by 5 m
        "wheel_radius": _between("m", "wheel rolling radius", 0.1, 1.0),
        "half_wheelbase": _between("m", "bogie centre to wheelset, longitudinal (d1)", 0.3, 5.0),
        "half_bogie_spacing": _between("m", "car body centre to bogie centre, longitudinal", 0.5, 25.0),
        "half_primary_spacing": _between("m", "track centre to primary spring, lateral (b1)", 0.2, 2.5),
        "half_secondary_spacing": _between("m", "track centre to secondary spring, lateral (b2)", 0.2, 2.5),
        "car_body_cg_to_secondary": _between(
            "m", "vertical, car body centre of mass down to secondary suspension", 0.0, 5.0),
        "secondary_to_bogie_cg": _between(
            "m", "vertical, secondary suspension down to bogie centre of mass", 0.0, 2.0),
        "bogie_cg_to_primary": _between(
            "m", "vertical, bogie centre of mass down to primary suspension", 0.0, 2.0),
        "primary_above_axle": _between("m", "vertical, axle up to primary suspension", 0.0, 1.0),
        # suspension stiffnesses of 0.1 to 100 MN/m (primary; secondary air springs from 10 kN/m),
        # dampers up to 1 MN*s/m (zero: no damper)
        "primary_stiffness_x": _between("N/m", "primary stiffness, longitudinal, per axle box", 1e4, 1e9),
        "primary_stiffness_y": _between("N/m", "primary stiffness, lateral, per axle box", 1e4, 1e9),
        "primary_stiffness_z": _between("N/m", "primary stiffness, vertical, per axle box (k1)", 1e4, 1e9),
        "primary_damping_x": _between("N*s/m", "primary damping, longitudinal, per axle box", 0.0, 1e7),
        "primary_damping_y": _between("N*s/m", "primary damping, lateral, per axle box", 0.0, 1e7),
        "primary_damping_z": _between("N*s/m", "primary damping, vertical, per axle box (c1)", 0.0, 1e7),
        "secondary_stiffness_x": _between(
            "N/m", "secondary stiffness, longitudinal, per side of each bogie", 1e3, 1e8),
        "secondary_stiffness_y": _between(
            "N/m", "secondary stiffness, lateral, per side of each bogie", 1e3, 1e8),
        "secondary_stiffness_z": _between(
            "N/m", "secondary stiffness, vertical, per side of each bogie", 1e3, 1e8),
        "secondary_damping_x": _between(
            "N*s/m", "secondary damping, longitudinal, per side of each bogie", 0.0, 1e7),
        "secondary_damping_y": _between(
            "N*s/m", "secondary damping, lateral, per side of each bogie", 0.0, 1e7),
        "secondary_damping_z": _between(
            "N*s/m", "secondary damping, vertical, per side of each bogie", 0.0, 1e7),
        # track gauges 0.6 to 1.676 m; Kalker's f22 is about 1e7 N for a wheel load of 70 kN
        "contact_spacing": _between(
            "m", "lateral distance between the two wheel-rail contact points (g0)", 0.5, 2.5),
        "lateral_creep_coefficient": _between(
            "N", "lateral Kalker creep coefficient f22 per wheel; creep damping c_c = f22/V", 1e5, 1e9),
    },
    "train": {
        # up to two coupled 16-car sets; cars of 5 m (short wagons) to 50 m
        "n_cars": _count("number of cars (derived from the [[train.vehicles]] tables when they are given)", 1, 32),
        "car_length": _between("m", "car centre to car centre", 5.0, 50.0),
    },
    "bridge": {
        "rigid": Field("bool", "-", "true: no bridge, the whole track is rigid"),
        "source": Field("str", "-", "where the bridge's modes come from: fe = the built-in finite-element model of "
                        "the keys below, modal = the modal file bridge.modal_file (its frequencies, damping ratios and "
                        "shapes; the case's span geometry must describe its spans)", choices=("fe", "modal")),
        "modal_file": Field("path", "-", 'modal file of the bridge (netCDF, written by pemvbi bridge export), read '
                            'with bridge.source = "modal"; "" for none'),
        # simply supported spans of 5 to 200 m (steel trusses), girders of 1 to 100 t/m, E*A of
        # 30 GPa x 0.03 m^2 to 210 GPa x 50 m^2, span frequencies 0.3 to 200 Hz (narrowed by
        # the span length, see _check_consistency)
        "n_spans": _count("number of spans (on n_spans - 1 piers); more than "
                          f"{FULL_MODEL_SPANS} need bridge.window_spans", 1, 2000),
        "span_length": _between("m", "span length, bearing to bearing", 5.0, 200.0),
        "overhang": _between("m", "beam end to bearing", 0.0, 5.0),
        "gap": _between("m", "gap between adjacent beam ends", 0.0, 2.0),
        "span_lengths": Field("floats", "m", "unequal spans, bearing to bearing, from the first; [] for "
                              "bridge.n_spans spans of bridge.span_length (a list sets bridge.n_spans to its count "
                              "and bridge.span_length to its longest span)", lo=5.0, hi=200.0),
        "continuity": Field("continuity", "-", 'the girders: "simple" (every span simply supported), "continuous" '
                            '(one girder continuous over every pier) or the spans of each girder from the first, '
                            'e.g. [3, 2]', choices=("simple", "continuous")),
        "section": Field("section", "N*m^2", "span stiffnesses given instead of calibrated to the frequency "
                         "targets: an inline table of any of " + ", ".join(SECTION_KEYS)
                         + "; {} calibrates all three", lo=1e4, hi=1e17),
        "mass_per_length": _between("kg/m", "span mass per length, with secondary load", 1e3, 1e5),
        "torsional_inertia_per_length": _between(
            "kg*m^2/m", "span mass moment of inertia about x per length", 1e2, 3e7),
        "axial_stiffness": _between("N", "axial stiffness E*A of the span", 1e9, 1e13),
        "vertical_frequency": _between("Hz", "first vertical span mode (calibration target)", 0.3, 100.0),
        "torsional_frequency": _between("Hz", "first torsional span mode (calibration target)", 0.3, 200.0),
        "lateral_frequency": _between("Hz", "first lateral span mode (calibration target)", 0.3, 200.0),
        # structural damping ratios are 0.5 to 5 %
        "damping_ratio": _between("-", "Rayleigh damping ratio at the two reference frequencies", 0.0, 0.2),
        "rayleigh_frequencies": Field("float2", "Hz", "the two reference frequencies of Rayleigh damping",
                                      lo=0.1, hi=500.0),
        # piers of 1 to 150 m, 0.3 to 20 m across, of concrete to steel (E 1 to 300 GPa,
        # 1000 to 10000 kg/m^3)
        "pier_height": _between("m", "pier base (fixed) to bearing level", 1.0, 150.0),
        "pier_diameter": _between("m", "diameter of the solid circular pier section", 0.3, 20.0),
        "pier_youngs_modulus": _between("Pa", "Young's modulus of the piers", 1e9, 3e11),
        "pier_poisson_ratio": Field("float", "-", "Poisson's ratio of the piers",
                                    lo=0.0, hi=0.5, hi_open=True),
        "pier_density": _between("kg/m^3", "density of the piers", 1e3, 1e4),
        "elements_per_span": _count("beam elements along each span (between beam ends)", 2, 32, even=True),
        "elements_per_pier": _count("beam elements along each pier", 1, 16),
        "mode_cutoff": _between("Hz", "modal reduction: keep every bridge mode below this frequency",
                                1.0, 1000.0),
        "window_spans": _count("a long viaduct of equal simply supported spans is the model of a window of spans "
                               "that moves with the train: the spans the wheels load and window_spans more on "
                               "each side (pem.viaduct); 0: every span is in the model", 0, 50),
    },
    "track": {
        # the track centre within a deck of up to 20 m each side; irregularity wavelengths of
        # 0.1 m (short-wave defects) to 1 km
        "eccentricity": _between(
            "m", "lateral offset of the track centre from the section centre, + to the left (e)", -10.0, 10.0),
        "height": _between("m", "height of the rail top above the section centre (h)", -10.0, 10.0),
        "load_spread": _between("m", "half-width of the triangular longitudinal distribution of a wheel load by the rail (EN 1991-2 6.3.6.1); 0: point load (A4)", 0.0, 5.0),
        "wavelength_min": _between("m", "shortest irregularity wavelength", 0.1, 1000.0),
        "wavelength_max": _between("m", "longest irregularity wavelength", 0.1, 1000.0),
        # a frequency band needs at least its two end points
        "n_frequencies": _count("points of the shared spatial-frequency grid", 2, 10000),
        "frequency_spacing": Field("str", "-", "spacing of the spatial-frequency grid (loglinear: log cells above the knee wavelength, equal cells in n below it)",
                                   choices=("log", "uniform", "loglinear")),
        "wavelength_knee": _between("m", "knee of the loglinear grid: wavelength where the log cells turn into equal cells in n", 0.1, 1000.0),
        "profile_psd_file": Field("path", "-", 'CSV table (n in 1/m, S in m^2/(1/m)) replacing the TB/T 3352 profile spectrum; "" = the standard'),
        "cross_level_psd_file": Field("path", "-", 'CSV table (n, S of the cross-level c in m^2/(1/m)) replacing the standard; ""= the standard'),
        "alignment_psd_file": Field("path", "-", 'CSV table (n, S in m^2/(1/m)) replacing the TB/T 3352 alignment spectrum; "" = the standard'),
    },
    "analysis": {
        # wheel-rail speeds up to the 575 km/h record; gravity on the Earth's surface
        # (9.78 at the equator to 9.83 m/s^2 at the poles)
        "speed_kmh": _between("km/h", "constant train speed", 1.0, 600.0),
        "dt": _between("s", "time step", 1e-5, 0.1),
        "integrator": Field("str", "-", "time-integration scheme: Newmark with beta = 1/12 and the bridge modes "
                            "pre-warped (fourth-order period error), or the trapezoidal rule (docs/theory.md, Integrator)",
                            choices=("fox-goodwin", "average-acceleration")),
        "mean_substeps": _count("steps of the deterministic run (the mean) per analysis.dt: the point loads "
                                "stepping onto each beam end excite the bridge impulsively, which the mean "
                                "resolves at the finer step (docs/convergence.md)", 1, 16),
        "window_step": Field("duration", "s", "a viaduct's window (bridge.window_spans) moves on at the multiples "
                             "of this step, a whole multiple of analysis.dt, or \"auto\": analysis.dt (the error "
                             "estimate's run at half the step keeps it, so it moves the window at the same instants)",
                             lo=0.0, hi=0.1, lo_open=True),
        "precision": Field("str", "-", "floating-point precision of the PEM and Monte Carlo columns "
                           "(the deterministic command runs in float64)", choices=("float32", "float64")),
        "duration": Field("duration", "s", 'analysis duration, or "auto": until the last wheelset has left the bridge',
                          lo=0.0, hi=3600.0, lo_open=True),
        "approach_length": _between("m", "rigid track between the first wheelset at t = 0 and the bridge",
                                    0.0, 2000.0),
        "gravity": _between("m/s^2", "gravitational acceleration", 9.7, 9.9),
    },
    "limits": {
        # limits in use: Q/P 0.8 to 1.2, lateral force factor 0.85 to 1, car body 0.1 to 0.3 g
        "name": Field("str", "-", "name of the set of running-safety limits (reported)"),
        "derailment_coefficient": _between("-", "limit of the derailment coefficient Q/P", 0.1, 3.0),
        "wheel_unloading_rate": Field("float", "-", "limit of the wheel unloading rate 1 - P/P0",
                                      lo=0.0, hi=1.0, lo_open=True),
        "lateral_axle_force_factor": _between(
            "-", "lateral wheel-axle force limit = factor * (15 kN + P_st/3), P_st the static axle load",
            0.1, 3.0),
        "car_body_acc_vertical": _between("m/s^2", "limit of the vertical car body acceleration", 0.05, 10.0),
        "car_body_acc_lateral": _between("m/s^2", "limit of the lateral car body acceleration", 0.05, 10.0),
        # EN 1990 A2.4.4.2.1(4)P: 3.5 m/s^2 on ballasted track, 5 m/s^2 on direct-fastened decks
        "deck_acceleration": _between(
            "m/s^2", "limit of the peak vertical deck acceleration under the track (EN 1990 A2.4.4.2.1(4)P: "
            "3.5 ballasted, 5 direct-fastened)", 0.1, 50.0),
    },
    "outputs": {
        "span": _count("span whose mid-span is reported (1 = first); 0 = the middle span", 0, 2000),
        "wheelset": _count("wheelset whose safety factors Table 6 and the envelopes show (1 = front)",
                           1, 128),
        "deck_filter_cutoff": Field("float", "Hz", "cut-off of the low-pass filter of the deck accelerations; "
                                    "0 = the code's: the greatest of 30 Hz, 1.5 f1 and f3 of the shortest span (pem.deck)",
                                    lo=0.0, hi=1000.0),
        "deck_filter_order": _count("order of the Butterworth low-pass filter of the deck accelerations", 2, 8),
    },
}


#: The tables of a case, in order.
TABLES: tuple[str, ...] = tuple(SCHEMA)

#: Keys of ``[vehicle]`` that every car shares: the lateral distance g0 between the two
#: wheel-rail contact points belongs to the track's contact geometry, and the cross-level
#: spectrum is converted to roll with it (:mod:`pem.spectra`).
SHARED_VEHICLE_KEYS: tuple[str, ...] = ("contact_spacing",)

#: Schema of a ``[[train.vehicles]]`` table (one vehicle type of a mixed consist): its name, its
#: count of consecutive cars, its car length and any ``[vehicle]`` key but
#: :data:`SHARED_VEHICLE_KEYS`.  A key it does not give comes from ``[vehicle]`` (``car_length``:
#: from ``train.car_length``; ``name``: ``"vehicle K"`` for the K-th table); ``count`` is required.
VEHICLE_TABLE: dict[str, Field] = {
    "name": Field("str", "-", 'name of the vehicle type, e.g. "power car" (reported)'),
    "count": _count("number of consecutive cars of this type", 1, SCHEMA["train"]["n_cars"].hi),
    "car_length": _between("m", "car centre to car centre, as train.car_length (the car's length over "
                           "its couplers)", SCHEMA["train"]["car_length"].lo, SCHEMA["train"]["car_length"].hi),
    **{k: f for k, f in SCHEMA["vehicle"].items() if k not in SHARED_VEHICLE_KEYS},
}
#: The keys of a table that are not ``[vehicle]`` keys.
CONSIST_KEYS: tuple[str, ...] = ("name", "count", "car_length")


# --------------------------------------------------------------------------- formatting


def _num(x: float, digits: int = 6) -> str:
    """x in `digits` significant digits, as TOML reads it back: ``31.5``, ``200000``, ``1e9``,
    ``1e-5``."""
    text = f"{x:.{digits}g}"
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if e and abs(int(exponent)) >= 5 else text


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


def format_value(value: Any) -> str:
    """A case value as the messages show it (TOML-like: ``31.5``, ``"log"``, ``[7.0, 15.0]``)."""
    return _fmt(value)


def _fmt_up(x: float, digits: int = 6) -> str:
    """x rounded *up* to `digits` significant digits (a lower bound the user can copy)."""
    return _rounded(x, digits, up=True)


def _fmt_down(x: float, digits: int = 6) -> str:
    """x rounded *down* to `digits` significant digits (an upper bound the user can copy)."""
    return _rounded(x, digits, up=False)


def _rounded(x: float, digits: int, up: bool) -> str:
    if x <= 0 or not math.isfinite(x):
        return _num(x)
    q = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    # the factor keeps a value that is already round from moving by one digit
    k = math.ceil(x / q * (1 - 1e-15)) if up else math.floor(x / q * (1 + 1e-15))
    return _num(k * q, digits)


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


def _table_keys(table: str) -> list[str]:
    """The keys a case file may give in ``[table]``: its schema's, and ``vehicles`` in ``[train]``
    (the ``[[train.vehicles]]`` tables)."""
    return list(SCHEMA[table]) + (["vehicles"] if table == "train" else [])


def _unknown_key(table: str, key: str, value: Any) -> CaseError:
    allowed = _table_keys(table)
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
            if key not in _table_keys(table):
                raise _unknown_key(table, key, value)
            base[table][key] = copy.deepcopy(value)


def _parse_override(item: str) -> tuple[str, str, Any]:
    """``"TABLE.KEY=VALUE"``: VALUE parsed as TOML, else taken as a bare string."""
    if not isinstance(item, str) or "=" not in item:
        raise CaseError(f"override {item!r}: must be KEY=VALUE, e.g. analysis.speed_kmh=300")
    key, _, text = item.partition("=")
    key, text = key.strip(), text.strip()
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    return _override(key, value, repr(item))


def _override(key: Any, value: Any, shown: str) -> tuple[str, str, Any]:
    """The (table, key, value) of an override of ``"TABLE.KEY"`` (``shown`` in messages)."""
    parts = key.split(".") if isinstance(key, str) else ()
    if len(parts) != 2 or not all(parts):
        raise CaseError(f"override {shown}: KEY must be TABLE.KEY, e.g. analysis.speed_kmh=300")
    table, name = parts
    if table not in SCHEMA:
        raise _unknown_table(table, value, name)
    if name not in _table_keys(table):
        raise _unknown_key(table, name, value)
    return table, name, value


def _overrides(overrides: Mapping[str, Any] | Sequence[str] | str) -> list[tuple[str, str, Any]]:
    """The overrides as (table, key, value): a mapping ``{"TABLE.KEY": value}`` (values as
    Python objects), or ``"TABLE.KEY=VALUE"`` strings (one or a sequence)."""
    if isinstance(overrides, Mapping):
        return [_override(k, v, f"{k!r}: {v!r}") for k, v in overrides.items()]
    if isinstance(overrides, str):
        overrides = [overrides]
    return [_parse_override(item) for item in overrides]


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
            raise CaseError(f"{name}: must be a file path (string), or \"\" for none")
        try:
            found = not value or Path(value).is_file()
        except OSError as exc:  # e.g. a name too long for the file system
            raise CaseError(f"{name}: not a usable file path ({exc.strerror}); \"\" for none") from None
        if not found:
            raise CaseError(f"{name}: file not found (paths are relative to the "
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

    if f.kind == "floats":
        most = int(SCHEMA["bridge"]["n_spans"].hi)
        if (not isinstance(value, list) or len(value) > most
                or not all(_is_number(v) and math.isfinite(v) and _in_range(f, v) for v in value)):
            raise CaseError(f"{name}: must be a list of at most {most} numbers, each {rng}{unit}, or []")
        return [float(v) for v in value]

    if f.kind == "continuity":
        if isinstance(value, str) and value in f.choices:
            return value
        if (not isinstance(value, list) or not value
                or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value)):
            raise CaseError(f"{name}: must be {rng} or a list of positive integers (the spans of each girder)")
        return list(value)

    if f.kind == "section":
        if not isinstance(value, Mapping):
            raise CaseError(f"{name}: must be an inline table of any of {', '.join(SECTION_KEYS)}, e.g. "
                            f"{{EI_vertical = 2.0e11}}, or {{}}")
        for sub, v in value.items():
            if sub not in SECTION_KEYS:
                raise CaseError(f"{table}.{key}.{sub} = {_fmt(v)}: unknown stiffness; allowed: "
                                f"{', '.join(SECTION_KEYS)}")
            if not _is_number(v) or not math.isfinite(v) or not _in_range(f, v):
                raise CaseError(f"{table}.{key}.{sub} = {_fmt(v)}: must be a number {rng}{unit}")
        return {sub: float(value[sub]) for sub in SECTION_KEYS if sub in value}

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

    tables = trn.get("vehicles")
    shapes = ([("vehicle", veh, "train", trn)] if tables is None else
              [(f"train.vehicles[{i}]", t, f"train.vehicles[{i}]", t) for i, t in enumerate(tables, 1)])
    for where, v, where_length, length in shapes:
        _check_car(where, v, where_length, length["car_length"])

    if isinstance(br["continuity"], list) and sum(br["continuity"]) != br["n_spans"]:
        raise CaseError(f"bridge.continuity = {_fmt(br['continuity'])}: the spans of the girders must sum to "
                        f"bridge.n_spans = {br['n_spans']}" + (" (the count of bridge.span_lengths)"
                                                                if br["span_lengths"] else ""))

    if not br["rigid"]:
        _check_bridge(br, an["gravity"])
    if br["source"] == "modal" and not br["modal_file"]:
        raise CaseError('bridge.source = "modal": needs bridge.modal_file, the path of a modal file '
                        '(pemvbi bridge export writes one)')
    if br["source"] == "fe" and br["modal_file"]:
        raise CaseError(f'bridge.modal_file = {_fmt(br["modal_file"])}: read only with bridge.source = "modal" '
                        f'(bridge.source = "fe" builds the finite-element bridge); "" for none')

    if out["span"] > br["n_spans"]:
        raise CaseError(
            f"outputs.span = {out['span']}: must be in [0, bridge.n_spans] = [0, {br['n_spans']}] "
            f"(1 = first span, 0 = the middle span)")

    if not br["rigid"]:
        cutoff = deck_cutoff(c)
        nyquist = 0.5 / an["dt"]
        given = (f"outputs.deck_filter_cutoff = {_fmt(out['deck_filter_cutoff'])}" if out["deck_filter_cutoff"]
                 else f"outputs.deck_filter_cutoff = 0 (the code's cut-off of the shortest span, {cutoff:.6g} Hz)")
        if not cutoff < nyquist:
            raise CaseError(
                f"{given}: must be below the Nyquist frequency 1 / (2 analysis.dt) = {nyquist:.6g} Hz "
                f"(analysis.dt = {_fmt(an['dt'])})")
        if br["mode_cutoff"] < cutoff:
            raise CaseError(
                f"{given}: must not exceed bridge.mode_cutoff = {_fmt(br['mode_cutoff'])} Hz (the deck check "
                f"counts the modes below its cut-off, so the model must keep them)")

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

    if an["window_step"] != "auto":
        ratio = an["window_step"] / an["dt"]
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise CaseError(f"analysis.window_step = {_fmt(an['window_step'])}: must be a whole multiple of "
                            f"analysis.dt = {_fmt(an['dt'])} s (or \"auto\")")

    if an["duration"] != "auto" and not an["duration"] > an["dt"]:
        raise CaseError(f"analysis.duration = {_fmt(an['duration'])}: must be > analysis.dt = "
                        f"{_fmt(an['dt'])} s (or \"auto\")")

    steps = n_steps(c)
    if steps > MAX_STEPS:
        raise CaseError(
            f"analysis.dt = {_fmt(an['dt'])}: {steps} time steps over the duration of {duration_s(c):.6g} s "
            f"(analysis.duration = {_fmt(an['duration'])}, analysis.speed_kmh = {_fmt(an['speed_kmh'])}); "
            f"at most {MAX_STEPS} allowed: dt must be >= {_fmt_up(duration_s(c) / MAX_STEPS)} s")


def _check_car(where: str, veh: Mapping, where_length: str, car_length: float) -> None:
    """A car's geometry: its wheelsets inside its length, its bogies apart (``where``: the table of
    the vehicle keys, ``where_length`` that of ``car_length``, as the messages name them)."""
    reach = veh["half_bogie_spacing"] + veh["half_wheelbase"]
    if not reach < car_length / 2:
        raise CaseError(
            f"{where}.half_bogie_spacing + {where}.half_wheelbase = {_fmt(veh['half_bogie_spacing'])} + "
            f"{_fmt(veh['half_wheelbase'])} = {_num(reach)} m: must be < {where_length}.car_length / 2 = "
            f"{_num(car_length / 2)} m (the wheelsets must lie inside the car)")
    if not veh["half_wheelbase"] < veh["half_bogie_spacing"]:
        raise CaseError(
            f"{where}.half_wheelbase = {_fmt(veh['half_wheelbase'])}: must be < {where}.half_bogie_spacing = "
            f"{_fmt(veh['half_bogie_spacing'])} m (the two bogies of a car must not overlap)")


#: E/rho and G/rho of steel (m^2/s^2), the stiffest structural material per mass: a girder's
#: EI/m <= E/rho r^2 and GJ/I_m <= G/rho, whatever its section (m includes the secondary load).
STEEL_E_PER_RHO = 2.1e11 / 7850.0
STEEL_G_PER_RHO = 8.1e10 / 7850.0
#: Bounds of a railway girder: depth at most a quarter of the span (radius of gyration of
#: bending L/8), sag under its own weight at most L/100, radius of gyration about x
#: sqrt(I_m/m) from 0.5 m (a narrow plate girder) to 15 m (half the widest deck).
GIRDER_DEPTH_PER_SPAN = 0.25
GIRDER_SAG_PER_SPAN = 0.01
GIRDER_RADIUS = (0.5, 15.0)
#: Shortest overhang (m) that is not 0: the beam element over a bearing's plinth.
OVERHANG_MIN = 0.1


def _check_between(what: str, value: float, lo: float, hi: float, unit: str, why: str) -> None:
    """Raise CaseError ``WHAT: must be in [lo, hi] UNIT (WHY)`` unless lo <= value <= hi."""
    if not lo <= value <= hi:
        raise CaseError(f"{what}: must be in [{_fmt_up(lo)}, {_fmt_down(hi)}] {unit} ({why})")


def span_frequency_bounds(bridge: Mapping, gravity: float) -> dict[str, tuple[float, float]]:
    """The first span frequencies (Hz) that a girder of the bridge's span length can have.

    Simply supported girder of span L (bearing to bearing): f_vertical = pi / (2 L^2) sqrt(EI/m),
    f_lateral likewise with the lateral EI, f_torsion = sqrt(GJ / I_m) / (2 L).  Upper bounds: a
    section of steel (:data:`STEEL_E_PER_RHO`, :data:`STEEL_G_PER_RHO`), a depth of at most
    L / 4 (vertical), a lateral radius of gyration of at most ``GIRDER_RADIUS[1]`` (lateral);
    lower bound of the vertical frequency: the sag under its own weight,
    5 m g L^4 / (384 EI), at most L / 100.  The other bounds are the keys' own.

    Returns ``{"vertical_frequency": (lo, hi), "torsional_frequency": ..., "lateral_frequency": ...}``.
    """
    L = float(bridge["span_length"])
    sag = GIRDER_SAG_PER_SPAN * L
    radius = GIRDER_DEPTH_PER_SPAN * L / 2.0  # all of the section at its top and bottom
    vertical = (0.5 * math.pi * math.sqrt(5.0 * gravity / (384.0 * sag)),
                math.pi * math.sqrt(STEEL_E_PER_RHO) * radius / (2.0 * L * L))
    torsional = (0.0, math.sqrt(STEEL_G_PER_RHO) / (2.0 * L))
    lateral = (0.0, math.pi * math.sqrt(STEEL_E_PER_RHO) * GIRDER_RADIUS[1] / (2.0 * L * L))
    out = {}
    for key, (lo, hi) in (("vertical_frequency", vertical), ("torsional_frequency", torsional),
                          ("lateral_frequency", lateral)):
        f = SCHEMA["bridge"][key]
        out[key] = (max(lo, f.lo), min(hi, f.hi))
    return out


def _check_window(br: Mapping) -> None:
    """More spans than :data:`FULL_MODEL_SPANS` need the viaduct's window, which needs equal
    simply supported spans of the finite-element bridge."""
    w = br["window_spans"]
    if not w:
        if br["n_spans"] > FULL_MODEL_SPANS and br["source"] == "fe":
            raise CaseError(f"bridge.n_spans = {br['n_spans']}: more than {FULL_MODEL_SPANS} spans need "
                            f"bridge.window_spans >= 1 (a window of spans that moves with the train; the model "
                            f"of every span is dense)")
        return
    why = ('bridge.source = "modal" (the window is built from the finite-element bridge)' if br["source"] == "modal"
           else f"bridge.continuity = {_fmt(br['continuity'])} (it needs simply supported spans)"
           if set(girders_of(br["continuity"], br["n_spans"])) != {1}
           else f"bridge.span_lengths = {_fmt(br['span_lengths'])} (it needs equal spans)"
           if len(set(br["span_lengths"])) > 1 else None)
    if why:
        raise CaseError(f"bridge.window_spans = {w}: a viaduct's window cannot be used with {why}; 0 models "
                        f"every span")


def _check_bridge(br: Mapping, gravity: float) -> None:
    """Cross-key checks of a (not rigid) bridge: geometry, girder, piers and the viaduct's window."""
    _check_window(br)
    L, o = br["span_length"], br["overhang"]
    shortest = min(br["span_lengths"] or [L])
    span_key = "the shortest of bridge.span_lengths" if br["span_lengths"] else "bridge.span_length"
    if 0.0 < o < OVERHANG_MIN:
        raise CaseError(f"bridge.overhang = {_fmt(o)}: must be 0 or in [{_num(OVERHANG_MIN)}, "
                        f"{_num(SCHEMA['bridge']['overhang'].hi)}] m (an overhang is one beam element)")
    _check_between(f"bridge.overhang = {_fmt(o)}", o, 0.0, shortest / 4, "m",
                   f"at most a quarter of {span_key} = {_fmt(shortest)} m")
    if o > 0 and br["elements_per_span"] < 4:
        raise CaseError(f"bridge.elements_per_span = {br['elements_per_span']}: must be >= 4 with "
                        f"bridge.overhang = {_fmt(o)} m > 0 (one element per overhang, two at least "
                        f"between the bearings)")

    radius = math.sqrt(br["torsional_inertia_per_length"] / br["mass_per_length"])
    _check_between(f"bridge.torsional_inertia_per_length = {_fmt(br['torsional_inertia_per_length'])}",
                   br["torsional_inertia_per_length"], GIRDER_RADIUS[0] ** 2 * br["mass_per_length"],
                   GIRDER_RADIUS[1] ** 2 * br["mass_per_length"], "kg*m^2/m",
                   f"a radius of gyration sqrt(I_m / bridge.mass_per_length) = {radius:.4g} m; allowed "
                   f"{_num(GIRDER_RADIUS[0])} to {_num(GIRDER_RADIUS[1])} m")

    longest = "the longest of bridge.span_lengths" if br["span_lengths"] else "bridge.span_length"
    frequencies = span_frequencies_of(br, "longest")
    stiffness_of = {key: name for name, key in SECTION_FREQUENCY.items()}
    for key, (lo, hi) in span_frequency_bounds(br, gravity).items():
        name = stiffness_of[key]
        if name not in br["section"]:
            _check_between(f"bridge.{key} = {_fmt(br[key])}", br[key], lo, hi, "Hz",
                           f"what a simply supported girder of {longest} = {_fmt(L)} m can have")
        elif not lo <= frequencies[key] <= hi:
            raise CaseError(f"bridge.section.{name} = {_fmt(br['section'][name])}: out of reach (a simply supported "
                            f"girder of {longest} = {_fmt(L)} m with it has {frequencies[key]:.6g} Hz, which must be "
                            f"in [{_fmt_up(lo)}, {_fmt_down(hi)}] Hz)")

    if br["n_spans"] > 1:
        # the heaviest pier load (pem.bridge_layout.SpanLayout.pier_loads: half of each adjacent
        # span, 1.25 times that under a continuous girder) against the Euler load of a column
        # fixed at its base and free at its top
        weight = float(_layout_of(br).pier_loads(br["mass_per_length"] * gravity).max())
        D, H = br["pier_diameter"], br["pier_height"]
        euler = math.pi ** 2 * br["pier_youngs_modulus"] * (math.pi * D ** 4 / 64.0) / (4.0 * H * H)
        if not weight < euler:
            d_min = (weight * 4.0 * H * H * 64.0 / (math.pi ** 3 * br["pier_youngs_modulus"])) ** 0.25
            raise CaseError(
                f"bridge.pier_diameter = {_fmt(D)}: the piers would buckle under the weight of the girder "
                f"({weight:.4g} N of bridge.mass_per_length = {_fmt(br['mass_per_length'])} kg/m on the most "
                f"loaded pier > the Euler load {euler:.4g} N of a pier of "
                f"bridge.pier_height = {_fmt(H)} m, bridge.pier_youngs_modulus = "
                f"{_fmt(br['pier_youngs_modulus'])} Pa): must be > {_fmt_up(d_min)} m, or the pier "
                f"shorter or stiffer, or the span lighter")


def validate_case(case: Mapping) -> dict:
    """Validate a complete case (every table and key) and return a normalised deep copy.

    Normalisation: integers given for float keys become floats, lists of two numbers
    become lists of two floats; with ``bridge.span_lengths`` given, ``bridge.n_spans`` and
    ``bridge.span_length`` become its count and its longest span.  Raises :class:`CaseError` on the first problem.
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
            if key not in _table_keys(table):
                raise _unknown_key(table, key, value)
        out[table] = {}
        for key, f in fields.items():
            if key not in content:
                raise CaseError(f"{table}.{key}: missing key ({f.description})")
            out[table][key] = _check_value(table, key, f, content[key])
    br = out["bridge"]
    if br["span_lengths"]:
        br["n_spans"], br["span_length"] = len(br["span_lengths"]), max(br["span_lengths"])
    if "vehicles" in case["train"]:
        out["train"]["vehicles"] = _check_vehicles(case["train"]["vehicles"], out["vehicle"], out["train"])
    _check_consistency(out)
    return out


def _check_vehicles(tables: Any, vehicle: Mapping, train: Mapping) -> list[dict]:
    """The ``[[train.vehicles]]`` tables checked and completed (every key of
    :data:`VEHICLE_TABLE`, the missing ones from ``[vehicle]`` and ``train.car_length``), and
    ``train.n_cars`` against the sum of their counts."""
    if not isinstance(tables, list) or not tables:
        raise CaseError(f"train.vehicles = {_fmt(tables)}: must be one or more [[train.vehicles]] tables "
                        f"(each a vehicle type: count, car_length, name and [vehicle] keys), in order from the front")
    out = []
    for i, table in enumerate(tables, 1):
        where = f"train.vehicles[{i}]"
        if not isinstance(table, Mapping):
            raise CaseError(f"{where} = {_fmt(table)}: must be a table [[train.vehicles]] (a vehicle type)")
        for key, value in table.items():
            if key in SHARED_VEHICLE_KEYS:
                raise CaseError(f"{where}.{key} = {_fmt(value)}: not a key of a vehicle type: every car shares "
                                f"vehicle.{key} (the track's contact geometry; the cross-level spectrum is "
                                f"converted with it)")
            if key not in VEHICLE_TABLE:
                close = difflib.get_close_matches(key, list(VEHICLE_TABLE), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise CaseError(f"{where}.{key} = {_fmt(value)}: unknown key{hint}; allowed keys in "
                                f"[[train.vehicles]]: {', '.join(VEHICLE_TABLE)}")
        if "count" not in table:
            raise CaseError(f"{where}.count: missing key ({VEHICLE_TABLE['count'].description})")
        given = {"name": f"vehicle {i}", "car_length": train["car_length"], **vehicle, **table}
        out.append({key: _check_value(where, key, f, given[key]) for key, f in VEHICLE_TABLE.items()})
    total, n_cars = sum(t["count"] for t in out), train["n_cars"]
    if total > SCHEMA["train"]["n_cars"].hi:
        raise CaseError(f"train.vehicles = {total} cars (the sum of the counts): must be at most "
                        f"{SCHEMA['train']['n_cars'].hi} (the bound of train.n_cars)")
    if n_cars != total:
        raise CaseError(f"train.n_cars = {n_cars}: must equal the sum of the train.vehicles counts, {total} "
                        f"(or be left out: it is derived from them)")
    return out


def _build(data: Mapping | None, origin: str, overrides) -> dict:
    case = _paper_data()
    if data is not None:
        _merge(case, data, origin)
    changes = _overrides(overrides)
    for table, key, value in changes:
        case[table][key] = value
    given = [k for t, k, _ in changes if t == "train"] + list((data or {}).get("train", {}))
    _derive_n_cars(case["train"], "n_cars" in given)
    _check_derived_spans(case["bridge"], [k for t, k, _ in changes if t == "bridge"] + list((data or {}).get("bridge", {})))
    return validate_case(case)


def _check_derived_spans(bridge: Mapping, given) -> None:
    """With ``bridge.span_lengths`` a list of numbers, a ``bridge.n_spans`` or ``bridge.span_length``
    given by the case file or an override must be its count and its longest span (they are
    derived from it: :func:`validate_case`)."""
    spans = bridge.get("span_lengths")
    if not (isinstance(spans, list) and spans and all(_is_number(v) for v in spans)):
        return
    for key, derived, what in (("n_spans", len(spans), "its count"), ("span_length", max(spans), "its longest span")):
        if key in given and bridge[key] != derived:
            raise CaseError(f"bridge.{key} = {_fmt(bridge[key])}: must be {what}, {_fmt(derived)}, with "
                            f"bridge.span_lengths = {_fmt(spans)} given (or be left out: it is derived from it)")


def _derive_n_cars(train: dict, given: bool) -> None:
    """With ``[[train.vehicles]]`` tables whose counts are integers, and ``train.n_cars`` not given
    by the case file or an override, set ``train.n_cars`` to the sum of the counts (a given
    ``train.n_cars`` must equal it: :func:`validate_case`)."""
    tables = train.get("vehicles")
    if given or not isinstance(tables, list):
        return
    f, hi = VEHICLE_TABLE["count"], SCHEMA["train"]["n_cars"].hi
    counts = [t.get("count") for t in tables if isinstance(t, Mapping)]
    if counts and all(isinstance(c, int) and not isinstance(c, bool) and _in_range(f, c) for c in counts) \
            and sum(counts) <= hi:  # else the tables' own check names the count
        train["n_cars"] = sum(counts)


def load_case(source: str | os.PathLike = "paper",
              overrides: Mapping[str, Any] | Sequence[str] = ()) -> dict:
    """Read, merge and validate a case.

    Parameters
    ----------
    source : str or path-like
        ``"paper"`` (or the name of any built-in case ``pem/data/<name>.toml``) or the path of
        a TOML case file, read on top of ``paper.toml`` (table by table).
    overrides : mapping or sequence of str
        Values that replace the file's, applied in order: a mapping ``{"TABLE.KEY": value}``
        (e.g. ``{"train.n_cars": 2, "analysis.speed_kmh": 300.0}``), or strings
        ``"TABLE.KEY=VALUE"`` with VALUE parsed as TOML, else taken as a bare string.

    Returns
    -------
    dict
        A plain nested dict ``{table: {key: value}}`` in SI units (the keys' units are in the
        case reference, docs/case_reference.md).

    Raises
    ------
    CaseError
        For a missing file, bad TOML, an unknown table or key, a wrong type, a value out of
        range or inconsistent values.
    """
    path = _resolve(source)
    shown = os.fsdecode(os.fspath(source))
    # the paper case is the base every case is read on: as a source it gives no key of its own
    data = None if Path(path).resolve() == Path(PAPER_PATH).resolve() else _read_file(path, shown)
    return _build(data, f"case file {shown!r}", overrides)


def loads_case(text: str, overrides: Mapping[str, Any] | Sequence[str] = (), *, name: str = "<string>") -> dict:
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
            if table == "train":
                lines += _vehicle_tables(case["train"].get("vehicles", ()), ending)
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


def _vehicle_tables(tables: Sequence[Mapping], ending: str) -> list[str]:
    """The lines of the ``[[train.vehicles]]`` tables, each key with its unit as a comment, a blank
    line after each table."""
    lines = []
    for t in tables:
        lines.append("[[train.vehicles]]" + ending)
        for key, f in VEHICLE_TABLE.items():
            unit = f"  # {f.unit}" if f.unit != "-" else ""
            lines.append(f"{key} = {_fmt(t[key])}{unit}{ending}")
        lines.append(ending)
    return lines


# --------------------------------------------------------------------------- derived values


def case_hash(case: Mapping) -> str:
    """First 16 hex characters of the sha256 of the case as canonical JSON (sorted keys), and of
    the content of every file the case names (its ``path`` keys: a PSD table, a modal file), so
    that a changed file is another case. A file that cannot be read counts by its name only."""
    text = json.dumps(case, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    h = hashlib.sha256(text.encode("utf-8"))
    for table, fields in SCHEMA.items():
        for key, f in fields.items():
            path = case.get(table, {}).get(key) if f.kind == "path" else None
            if path:
                try:
                    h.update(f"\x1f{table}.{key}\x1f".encode() + hashlib.sha256(Path(path).read_bytes()).digest())
                except OSError:
                    h.update(f"\x1f{table}.{key}\x1fnot read".encode())
    return h.hexdigest()[:16]


def speed_ms(case: Mapping) -> float:
    """Train speed V in m/s."""
    return case["analysis"]["speed_kmh"] / 3.6


def n_wheelsets(case: Mapping) -> int:
    """Number of wheelsets of the train (4 per car)."""
    return 4 * case["train"]["n_cars"]


@dataclass(frozen=True)
class VehicleType:
    """One vehicle type of a train's consist: ``count`` consecutive cars of ``car_length`` (m, car
    centre to car centre) with the ``[vehicle]`` keys ``parameters`` (SI units, every key of
    ``[vehicle]``; :data:`SHARED_VEHICLE_KEYS` the case's own)."""

    name: str
    count: int
    car_length: float
    parameters: Mapping[str, float]

    @property
    def reach(self) -> float:
        """Car centre to its outermost wheelset, m: half_bogie_spacing + half_wheelbase."""
        return self.parameters["half_bogie_spacing"] + self.parameters["half_wheelbase"]


def vehicle_types(case: Mapping) -> tuple[VehicleType, ...]:
    """The consist's vehicle types in order from the front: one per ``[[train.vehicles]]`` table,
    or for the short form (``[vehicle]`` and ``train.n_cars``) one type of ``train.n_cars`` cars of
    ``train.car_length``, named ``"vehicle"``."""
    tr, veh = case["train"], case["vehicle"]
    tables = tr.get("vehicles")
    if tables is None:
        return (VehicleType("vehicle", int(tr["n_cars"]), float(tr["car_length"]), dict(veh)),)
    return tuple(VehicleType(t["name"], int(t["count"]), float(t["car_length"]),
                             {k: (veh[k] if k in SHARED_VEHICLE_KEYS else t[k]) for k in SCHEMA["vehicle"]})
                 for t in tables)


def cars(case: Mapping) -> tuple[VehicleType, ...]:
    """The vehicle type of every car, front car first (the cars of one type share one object)."""
    return tuple(t for t in vehicle_types(case) for _ in range(t.count))


def car_centres(case: Mapping) -> list[float]:
    """Distance of every car's centre behind the first car's, m, front car first.

    Convention: car i's centre trails car i - 1's by (L_{i-1} + L_i) / 2, L the cars'
    ``car_length`` (car centre to car centre, i.e. each car's length over its couplers), so cars of
    one length are that length apart.  Each distance is the correctly rounded sum of the gaps
    (``math.fsum``): for cars of one length L it is exactly ``i * L`` rounded."""
    lengths = [c.car_length for c in cars(case)]
    gaps = [0.5 * (a + b) for a, b in zip(lengths[:-1], lengths[1:])]
    return [math.fsum(gaps[:i]) for i in range(len(lengths))]


def train_length(case: Mapping) -> float:
    """Distance from the first to the last wheelset, m: the last car's centre behind the first's
    (:func:`car_centres`) plus the reach of the first and the last car (:attr:`VehicleType.reach`)."""
    train = cars(case)
    return car_centres(case)[-1] + (train[0].reach + train[-1].reach)


def deck_cutoff(case: Mapping) -> float:
    """Cut-off of the deck accelerations' low-pass filter, Hz: ``outputs.deck_filter_cutoff``, or
    where that is 0 the code's cut-off of the shortest span (:func:`span_frequencies_of`, the
    highest over the spans; :func:`pem.deck.span_cutoff`, EN 1990 A2.4.4.2.1(4)P)."""
    f = span_frequencies_of(case["bridge"])
    return float(case["outputs"]["deck_filter_cutoff"]) or span_cutoff(
        f["vertical_frequency"], f["lateral_frequency"], f["torsional_frequency"])


def span_frequencies_of(bridge: Mapping, span: str = "shortest") -> dict[str, float]:
    """The first vertical, lateral and torsional frequencies (Hz) of the ``"shortest"`` or the
    ``"longest"`` span of the case's ``bridge`` table, simply supported: the section is the
    targets' on the longest span or the stiffnesses given in ``bridge.section``
    (:func:`pem.closed_forms.span_frequencies`). The shortest span's are the highest, from which
    the deck accelerations' filter takes its cut-off (:func:`deck_cutoff`)."""
    longest = float(bridge["span_length"])
    length = min(bridge["span_lengths"] or [longest]) if span == "shortest" else longest
    return span_frequencies(length, bridge, bridge, bridge["section"], longest)


def span_layout(case: Mapping) -> SpanLayout:
    """Where the case's spans, girders, bearings and piers are (:class:`pem.bridge_layout.SpanLayout`)."""
    return _layout_of(case["bridge"])


def _layout_of(bridge: Mapping) -> SpanLayout:
    """The :class:`pem.bridge_layout.SpanLayout` of a validated ``bridge`` table."""
    n = len(bridge["span_lengths"]) or int(bridge["n_spans"])
    return SpanLayout.from_keys(n, bridge["span_length"], bridge["span_lengths"],
                                girders_of(bridge["continuity"], n), bridge["overhang"], bridge["gap"])


def bridge_length(case: Mapping) -> float:
    """Deck length from the first to the last beam end, m (0 for a rigid bridge)."""
    b = case["bridge"]
    if b["rigid"]:
        return 0.0
    return span_layout(case).deck_length


def window_step_s(case: Mapping) -> float:
    """The step of a viaduct window's moves, s: ``analysis.window_step``, or ``analysis.dt``
    for ``"auto"``."""
    an = case["analysis"]
    return float(an["dt"] if an["window_step"] == "auto" else an["window_step"])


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


def reported_span(case: Mapping) -> int:
    """The span whose mid-span is reported (1-based): ``outputs.span``, or the middle span for 0."""
    return int(case["outputs"]["span"]) or (int(case["bridge"]["n_spans"]) + 1) // 2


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
        bridge = f"{bridge_length(case):.3f} m ({span_layout(case).describe()})"
    if an["duration"] == "auto":
        duration = f"{duration_s(case):.4f} s (auto: until the last wheelset has left the bridge)"
    else:
        duration = f"{duration_s(case):.4f} s"
    return [
        ("speed", f"{an['speed_kmh']:g} km/h = {speed_ms(case):.4f} m/s"),
        ("cars", consist_text(case)),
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


def consist_text(case: Mapping) -> str:
    """The number of cars, and with ``[[train.vehicles]]`` tables the consist from the front:
    ``"8 (1 power car of 22 m, 6 trailer of 25 m, 1 power car of 22 m)"``."""
    n = str(case["train"]["n_cars"])
    if "vehicles" not in case["train"]:
        return n
    return n + " (" + ", ".join(f"{t.count} {t.name} of {t.car_length:g} m" for t in vehicle_types(case)) + ")"


def schema_markdown() -> str:
    """The schema as a Markdown table (key, type, unit, allowed, description), for the case reference
    (docs/case_reference.md)."""
    kinds = {"float": "float", "int": "int", "bool": "bool", "str": "string", "path": "path",
             "float2": "[float, float]", "duration": 'float or "auto"', "floats": "[float, ...]",
             "continuity": "string or [int, ...]", "section": "inline table"}
    rows = ["| key | type | unit | allowed | description |", "|---|---|---|---|---|"]
    extra = {"float2": ", distinct", "duration": ', or "auto"', "floats": ", or []",
             "continuity": ", or positive integers summing to bridge.n_spans", "section": " each, or {}"}
    for table, fields in SCHEMA.items():
        for key, f in fields.items():
            allowed = f.range_text() or "any finite"
            allowed += (", even" if f.even else "") + extra.get(f.kind, "")
            if f.kind == "bool":
                allowed = "true, false"
            elif f.kind == "path":
                allowed = '"" or a file path'
            elif f.kind == "str" and not f.choices:
                allowed = "non-empty"
            rows.append(f"| `{table}.{key}` | {kinds[f.kind]} | {f.unit} | {allowed} | {f.description} |")
        if table == "train":
            for key in CONSIST_KEYS:
                f = VEHICLE_TABLE[key]
                allowed = "non-empty" if f.kind == "str" else f.range_text()
                rows.append(f"| `train.vehicles[].{key}` | {kinds[f.kind]} | {f.unit} | {allowed} | "
                            f"{f.description} |")
            rows.append("| `train.vehicles[].<vehicle key>` | float | as in `[vehicle]` | as in `[vehicle]` | any "
                        "key of `[vehicle]` but " + ", ".join(f"`{k}`" for k in SHARED_VEHICLE_KEYS)
                        + " (every car shares it); a key a table does not give comes from `[vehicle]` |")
    return "\n".join(rows) + "\n"

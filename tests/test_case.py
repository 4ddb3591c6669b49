"""Tests of pem.case (case files) and pem.io (atomic writes)."""

from __future__ import annotations

import math
import os
import tomllib

import numpy as np
import pytest
import xarray as xr

from pem import case as pc
from pem import io as pio
from pem.case import (CaseError, SCHEMA, bridge_length, case_hash, case_summary, duration_s,
                      excitation_band_hz, load_case, loads_case, n_steps, n_wheelsets, render_case,
                      speed_ms, train_length, validate_case)


@pytest.fixture(scope="module")
def paper_raw() -> dict:
    return tomllib.loads(pc.paper_text())


@pytest.fixture(scope="module")
def paper() -> dict:
    return load_case()


# --------------------------------------------------------------------------- paper case


def test_paper_case_equals_paper_toml(paper, paper_raw):
    assert paper == paper_raw
    assert load_case("paper") == paper
    assert load_case(pc.PAPER_PATH) == paper
    assert "paper" in pc.builtin_cases()


def test_schema_keys_equal_paper_keys(paper_raw):
    assert list(SCHEMA) == list(paper_raw)  # same tables, same order
    for table in SCHEMA:
        assert list(SCHEMA[table]) == list(paper_raw[table]), table


def test_schema_entries_complete_and_paper_values_in_schema(paper_raw):
    kinds = {"float", "int", "bool", "str", "path", "float2", "duration", "floats", "continuity", "section"}
    for table, fields in SCHEMA.items():
        for key, f in fields.items():
            assert f.kind in kinds, (table, key)
            assert f.unit and f.description, (table, key)
            # the paper value passes the per-key check unchanged (type and range)
            assert pc._check_value(table, key, f, paper_raw[table][key]) == paper_raw[table][key]


def test_load_case_returns_plain_independent_dicts():
    c = load_case()
    assert type(c) is dict and all(type(t) is dict for t in c.values())
    c["analysis"]["speed_kmh"] = 1.0
    assert load_case()["analysis"]["speed_kmh"] == 350.0


# --------------------------------------------------------------------------- summary by hand


def test_paper_summary_numbers_by_hand(paper):
    v = 350 / 3.6
    assert speed_ms(paper) == pytest.approx(97.2222, rel=1e-5)
    assert n_wheelsets(paper) == 32
    assert train_length(paper) == pytest.approx(7 * 25.0 + 2 * (8.75 + 1.25))  # 195.0 m
    assert train_length(paper) == pytest.approx(195.0)
    assert bridge_length(paper) == pytest.approx(5 * (31.5 + 2 * 0.55) + 4 * 0.10)  # 163.4 m
    assert bridge_length(paper) == pytest.approx(163.4)
    assert duration_s(paper) == pytest.approx((100 + 163.4 + 195.0) / v)
    assert duration_s(paper) == pytest.approx(4.715, abs=5e-4)
    assert n_steps(paper) == math.ceil((100 + 163.4 + 195.0) / v / 0.001) == 4715
    lo, hi = excitation_band_hz(paper)
    assert lo == pytest.approx(v / 80) and hi == pytest.approx(v / 1.0)  # paper: 1.2 - 97.2 Hz
    summary = dict(case_summary(paper))
    assert "350 km/h" in summary["speed"] and "97.2222 m/s" in summary["speed"]
    assert summary["cars"] == "8" and summary["wheelsets"] == "32"
    assert summary["train length (first to last wheelset)"].startswith("195.000 m")
    assert summary["bridge length (beam end to beam end)"].startswith("163.400 m")
    assert summary["duration"].startswith("4.7150 s (auto")
    assert summary["time steps"].startswith("4715")
    assert summary["excitation band"].startswith("1.215 - 97.22 Hz")
    assert summary["limits"] == "TB 10621-2014"
    assert all(isinstance(a, str) and isinstance(b, str) for a, b in case_summary(paper))


def test_rigid_bridge_duration_uses_zero_bridge_length():
    c = load_case(overrides=["bridge.rigid=true"])
    assert bridge_length(c) == 0.0
    assert duration_s(c) == pytest.approx((100 + 195.0) / (350 / 3.6))
    assert "rigid" in dict(case_summary(c))["bridge length (beam end to beam end)"]


def test_n_steps_no_spurious_extra_step():
    c = load_case(overrides=["analysis.duration=3.0", "analysis.dt=0.001"])
    assert n_steps(c) == 3000
    c = load_case(overrides=["analysis.duration=0.3", "analysis.dt=0.001"])
    assert n_steps(c) == 300
    c = load_case(overrides=["analysis.duration=0.0015", "analysis.dt=0.001"])
    assert n_steps(c) == 2


# --------------------------------------------------------------------------- overrides


V350 = 350 / 3.6

OVERRIDES = [
    ("analysis.speed_kmh=300", lambda c: speed_ms(c) == pytest.approx(300 / 3.6)
     and duration_s(c) == pytest.approx(458.4 / (300 / 3.6))),
    ("analysis.dt=0.0005", lambda c: c["analysis"]["dt"] == 0.0005 and n_steps(c) == 9430),
    ("analysis.duration=2.5", lambda c: duration_s(c) == 2.5 and n_steps(c) == 2500),
    ("analysis.duration=3", lambda c: c["analysis"]["duration"] == 3.0
     and isinstance(c["analysis"]["duration"], float)),
    ("analysis.duration=auto", lambda c: duration_s(c) == pytest.approx(458.4 / V350)),
    ('analysis.duration="auto"', lambda c: c["analysis"]["duration"] == "auto"),
    ("analysis.approach_length=0", lambda c: duration_s(c) == pytest.approx(358.4 / V350)),
    ("analysis.approach_length=50.5", lambda c: duration_s(c) == pytest.approx(408.9 / V350)),
    ("train.n_cars=2", lambda c: n_wheelsets(c) == 8 and train_length(c) == pytest.approx(45.0)),
    ("train.n_cars=1", lambda c: n_wheelsets(c) == 4 and train_length(c) == pytest.approx(20.0)),
    ("bridge.n_spans=3", lambda c: bridge_length(c) == pytest.approx(3 * 32.6 + 2 * 0.1)),
    ("bridge.span_length=24", lambda c: bridge_length(c) == pytest.approx(5 * 25.1 + 0.4)
     and c["bridge"]["span_length"] == 24.0),
    ("bridge.rigid=true", lambda c: c["bridge"]["rigid"] is True and bridge_length(c) == 0.0),
    ("track.wavelength_min=2", lambda c: excitation_band_hz(c)[1] == pytest.approx(V350 / 2)),
    ("track.wavelength_max=120.0", lambda c: excitation_band_hz(c)[0] == pytest.approx(V350 / 120)),
    ("track.n_frequencies=64", lambda c: c["track"]["n_frequencies"] == 64),
    ("track.frequency_spacing=uniform", lambda c: c["track"]["frequency_spacing"] == "uniform"),
    ("bridge.rayleigh_frequencies=[6,14]", lambda c: c["bridge"]["rayleigh_frequencies"] == [6.0, 14.0]),
    ("limits.name=EN 14363", lambda c: c["limits"]["name"] == "EN 14363"),
    ("outputs.span=5", lambda c: c["outputs"]["span"] == 5),
    (" analysis.speed_kmh = 250 ", lambda c: c["analysis"]["speed_kmh"] == 250.0),
]


@pytest.mark.parametrize("override, check", OVERRIDES, ids=[o for o, _ in OVERRIDES])
def test_override(override, check):
    c = load_case("paper", [override])
    assert check(c)
    # an override changes only its own key
    key = override.split("=")[0].strip()
    table, name = key.split(".")
    ref = load_case()
    for t in ref:
        for k in ref[t]:
            if (t, k) != (table, name):
                assert c[t][k] == ref[t][k], (t, k)


def test_int_normalised_to_float():
    c = load_case(overrides=["analysis.speed_kmh=300"])
    assert c["analysis"]["speed_kmh"] == 300.0 and isinstance(c["analysis"]["speed_kmh"], float)
    assert case_hash(c) == case_hash(load_case(overrides=["analysis.speed_kmh=300.0"]))


def test_later_override_wins_and_single_string_accepted():
    c = load_case(overrides=["analysis.speed_kmh=300", "analysis.speed_kmh=250"])
    assert c["analysis"]["speed_kmh"] == 250.0
    assert load_case(overrides="analysis.speed_kmh=250") == c


# --------------------------------------------------------------------------- user files


def test_user_file_overrides_a_few_keys(tmp_path):
    f = tmp_path / "fast.toml"
    f.write_text('[analysis]\nspeed_kmh = 300\nduration = 3.0\n\n[bridge]\nn_spans = 3\n'
                 '[track]\nfrequency_spacing = "uniform"\n', encoding="utf-8")
    c = load_case(f)
    assert c["analysis"]["speed_kmh"] == 300.0
    assert c["analysis"]["duration"] == 3.0
    assert c["bridge"]["n_spans"] == 3
    assert c["track"]["frequency_spacing"] == "uniform"
    ref = load_case()
    changed = {("analysis", "speed_kmh"), ("analysis", "duration"), ("bridge", "n_spans"),
               ("track", "frequency_spacing")}
    for t in ref:
        for k in ref[t]:
            if (t, k) not in changed:
                assert c[t][k] == ref[t][k]
    # overrides are applied after the file; str path works too
    c2 = load_case(str(f), ["bridge.n_spans=4"])
    assert c2["bridge"]["n_spans"] == 4 and c2["analysis"]["speed_kmh"] == 300.0


def test_empty_user_file_is_paper(tmp_path):
    f = tmp_path / "empty.toml"
    f.write_text("# nothing changes\n", encoding="utf-8")
    assert load_case(f) == load_case()


# --------------------------------------------------------------------------- render round trip


def test_render_paper_is_paper_text(paper):
    assert render_case(paper) == pc.paper_text()


@pytest.mark.parametrize("overrides", [
    [],
    ["analysis.speed_kmh=300"],
    ["bridge.rigid=true", "track.frequency_spacing=uniform", "bridge.rayleigh_frequencies=[6,14]",
     "analysis.duration=2.25", "train.n_cars=3", "vehicle.car_body_mass=41234.5678901234"],
    ['limits.name="odd \\"name\\" # with hash\\tand tab"', "track.eccentricity=-2.5",
     "vehicle.primary_damping_z=1e-7", "bridge.axial_stiffness=3.21987654321e12"],
])
def test_render_round_trip(overrides, tmp_path):
    c = load_case("paper", overrides)
    text = render_case(c)
    assert loads_case(text) == c
    f = tmp_path / "rendered.toml"
    f.write_text(text, encoding="utf-8")
    assert load_case(f) == c
    assert case_hash(load_case(f)) == case_hash(c)
    # layout is kept: the same number of lines, comments unchanged
    paper_lines = pc.paper_text().splitlines()
    lines = text.splitlines()
    assert len(lines) == len(paper_lines)
    for a, b in zip(lines, paper_lines):
        if "#" in b and not b.lstrip().startswith("#") and "name" not in b:
            assert a[a.index("#"):] == b[b.index("#"):]


def test_render_keeps_comment_column():
    text = render_case(load_case(overrides=["analysis.speed_kmh=300"]))
    line = next(ln for ln in text.splitlines() if ln.startswith("speed_kmh"))
    assert line == "speed_kmh = 300.0                       # km/h, constant train speed"


# --------------------------------------------------------------------------- hash


def test_case_hash(paper):
    h = case_hash(paper)
    assert len(h) == 16 and all(ch in "0123456789abcdef" for ch in h)
    assert case_hash(load_case()) == h
    assert case_hash(load_case(overrides=["analysis.speed_kmh=300"])) != h
    reordered = {t: dict(reversed(list(paper[t].items()))) for t in reversed(list(paper))}
    assert case_hash(reordered) == h


def test_case_hash_follows_the_content_of_the_files_it_names(tmp_path, monkeypatch):
    """A PSD table rewritten with other values makes another hash (a resumed run does not take
    the old results); the same content under the same name the same hash."""
    monkeypatch.chdir(tmp_path)
    table = "n,S\n0.005,1e-2\n0.5,1e-5\n2.0,1e-7\n"
    (tmp_path / "profile.csv").write_text(table, encoding="utf-8")
    case = load_case("paper", ["track.profile_psd_file=profile.csv"])
    h = case_hash(case)
    (tmp_path / "profile.csv").write_text(table, encoding="utf-8")
    assert case_hash(case) == h
    (tmp_path / "profile.csv").write_text(table.replace("1e-5", "2e-5"), encoding="utf-8")
    assert case_hash(case) != h
    assert case_hash(load_case("paper")) != h


# --------------------------------------------------------------------------- errors


ERRORS = [
    # (overrides, substrings of the message)
    (["analysis.speed_kmh=-5"], ["analysis.speed_kmh = -5", "in [1, 600]", "km/h"]),
    (["analysis.speed_kmh=0"], ["analysis.speed_kmh = 0", "in [1, 600]"]),
    (["analysis.speed_kmh=true"], ["analysis.speed_kmh = true", "number"]),
    (["analysis.speed_kmh=fast"], ["analysis.speed_kmh", '"fast"', "number"]),
    (["vehicle.car_body_mass=-40000"], ["vehicle.car_body_mass = -40000", "in [1000, 200000]", "kg"]),
    (["vehicle.bogie_mass=nan"], ["vehicle.bogie_mass = nan", "finite"]),
    (["vehicle.bogie_mass=inf"], ["vehicle.bogie_mass = inf", "finite"]),
    (["vehicle.primary_damping_z=-1"], ["vehicle.primary_damping_z = -1", "in [0, 1e7]"]),
    (["bridge.damping_ratio=1.0"], ["bridge.damping_ratio = 1.0", "[0, 0.2]"]),
    (["bridge.damping_ratio=-0.01"], ["bridge.damping_ratio = -0.01", "[0, 0.2]"]),
    (["train.n_cars=2.5"], ["train.n_cars = 2.5", "integer"]),
    (["train.n_cars=0"], ["train.n_cars = 0", "in [1, 32]"]),
    (["train.n_cars=true"], ["train.n_cars = true", "integer"]),
    (["bridge.rigid=3"], ["bridge.rigid = 3", "true or false"]),
    (["bridge.rigid=yes"], ["bridge.rigid", "yes", "true or false"]),
    (["bridge.elements_per_span=15"], ["bridge.elements_per_span = 15", "even"]),
    (["bridge.elements_per_span=0"], ["bridge.elements_per_span = 0", "in [2, 32]"]),
    (["bridge.rayleigh_frequencies=[7,7]"], ["bridge.rayleigh_frequencies = [7, 7]", "distinct"]),
    (["bridge.rayleigh_frequencies=[7]"], ["bridge.rayleigh_frequencies = [7]", "two"]),
    (["bridge.rayleigh_frequencies=[0,7]"], ["bridge.rayleigh_frequencies = [0, 7]", "in [0.1, 500]"]),
    (["bridge.rayleigh_frequencies=[nan,7]"], ["bridge.rayleigh_frequencies = [nan, 7]"]),
    (["bridge.pier_poisson_ratio=0.5"], ["bridge.pier_poisson_ratio = 0.5", "[0, 0.5)"]),
    (["track.frequency_spacing=linear"], ["track.frequency_spacing", "linear", '"log", "uniform"']),
    (["track.n_frequencies=1"], ["track.n_frequencies = 1", "in [2, 10000]"]),
    (["track.wavelength_knee=0.5"], ["track.wavelength_knee = 0.5", "track.wavelength_min = 1.0",
                                     "track.wavelength_max = 80.0", "loglinear"]),
    (["track.wavelength_knee=0"], ["track.wavelength_knee = 0", "in [0.1, 1000]"]),
    (["analysis.duration=-1"], ["analysis.duration = -1", '"auto"']),
    (["analysis.duration=forever"], ["analysis.duration", "forever", '"auto"']),
    (["analysis.duration=0.0005"], ["analysis.duration = 0.0005", "> analysis.dt"]),
    (["analysis.dt=0.01"], ["analysis.dt = 0.01", "too coarse", "<= 0.00128571 s"]),
    (["analysis.speed_kmh=400", "analysis.dt=0.0012"], ["analysis.dt = 0.0012", "<= 0.001125 s"]),
    (["track.wavelength_min=80"], ["track.wavelength_min = 80.0", "track.wavelength_max = 80.0"]),
    (["track.wavelength_min=90"], ["track.wavelength_min = 90.0", "<"]),
    (["outputs.span=6"], ["outputs.span = 6", "bridge.n_spans", "[0, 5]"]),
    (["outputs.span=-1"], ["outputs.span = -1", "in [0, 2000]"]),
    (["train.car_length=20"], ["vehicle.half_bogie_spacing + vehicle.half_wheelbase", "train.car_length",
                              "10"]),
    (["limits.name="], ["limits.name", "non-empty"]),
    (["bridge.colour=red"], ["bridge.colour", '"red"', "unknown key", "n_spans"]),
    (["bridge.spans=3"], ["bridge.spans = 3", "did you mean 'n_spans'"]),
    (["wind.speed=20"], ["wind.speed = 20", "unknown table", "vehicle"]),
    (["analysis.speed_kmh"], ["analysis.speed_kmh", "KEY=VALUE"]),
    (["speed_kmh=300"], ["speed_kmh=300", "TABLE.KEY"]),
    (["a.b.c=1"], ["a.b.c=1", "TABLE.KEY"]),
]


#: Keys checked against each other (the cross-key checks).
CROSS = [
    (["bridge.overhang=0.01"], ["bridge.overhang = 0.01", "must be 0 or in [0.1, 5] m"]),
    (["bridge.span_length=5", "bridge.overhang=2", "bridge.vertical_frequency=30"],
     ["bridge.overhang = 2.0", "in [0, 1.25] m", "bridge.span_length = 5.0"]),
    (["bridge.elements_per_span=2"], ["bridge.elements_per_span = 2", ">= 4", "bridge.overhang = 0.55"]),
    (["bridge.torsional_inertia_per_length=2e7"],
     ["bridge.torsional_inertia_per_length = 20000000.0", "in [10500, 9.45e6] kg*m^2/m", "21.82 m"]),
    (["bridge.span_length=200"], ["bridge.vertical_frequency = 7.0", "in [0.396971, 5.07778] Hz",
                                  "bridge.span_length = 200.0"]),
    (["bridge.vertical_frequency=0.5"], ["bridge.vertical_frequency = 0.5", "in [1.00028, 32.2399] Hz"]),
    (["bridge.span_length=150", "bridge.vertical_frequency=3"],
     ["bridge.torsional_frequency = 15.0", "in [0.3, 10.7074] Hz"]),
    (["bridge.span_length=100", "bridge.vertical_frequency=3", "bridge.torsional_frequency=8"],
     ["bridge.lateral_frequency = 25.0", "in [0.3, 12.1866] Hz"]),
    (["bridge.pier_diameter=0.5", "bridge.pier_height=60"],
     ["bridge.pier_diameter = 0.5", "bridge.pier_height = 60.0", "buckle", "bridge.mass_per_length"]),
    (["vehicle.half_wheelbase=3", "vehicle.half_bogie_spacing=2.5"],
     ["vehicle.half_wheelbase = 3.0", "< vehicle.half_bogie_spacing = 2.5", "overlap"]),
    (["analysis.dt=1e-5", "analysis.duration=20", "analysis.speed_kmh=100"],
     ["analysis.dt = 1e-05", "2000000 time steps", "at most 1000000", ">= 2e-5 s"]),
]


@pytest.mark.parametrize("overrides, parts", ERRORS + CROSS, ids=[" ".join(o) for o, _ in ERRORS + CROSS])
def test_invalid_override(overrides, parts):
    with pytest.raises(CaseError) as info:
        load_case("paper", overrides)
    msg = str(info.value)
    assert "\n" not in msg
    for part in parts:
        assert part in msg, (part, msg)


def test_dt_limit_is_copyable():
    # the largest allowed dt in the message is itself accepted
    with pytest.raises(CaseError) as info:
        load_case(overrides=["analysis.dt=0.01"])
    dt = str(info.value).rsplit("<= ", 1)[1].split()[0]
    assert load_case(overrides=[f"analysis.dt={dt}"])["analysis"]["dt"] == float(dt)


FILE_ERRORS = [
    ('[bridge]\ncolour = "red"\n', ["bridge.colour", "red", "unknown key"]),
    ("[wind]\nspeed = 20.0\n", ["[wind]", "unknown table"]),
    ("speed_kmh = 300\n", ["speed_kmh = 300", "top-level"]),
    ("bridge = 3\n", ["bridge = 3", "must be a table"]),
    ("[bridge.piers]\nn = 4\n", ["bridge.piers", "unknown key"]),
    ("[train]\nn_cars = 2.5\n", ["train.n_cars = 2.5", "integer"]),
    ("[analysis]\nspeed_kmh = -5.0\n", ["analysis.speed_kmh = -5.0: must be in [1, 600] (km/h)"]),
    ("[bridge\nn_spans = 5\n", ["bad.toml", "invalid TOML", "line 1"]),
    ("[analysis]\nspeed_kmh = 300\nspeed_kmh = 250\n", ["bad.toml", "invalid TOML"]),
    # truncated or garbage
    ('[bridge]\nn_spans = 3\nspan_len', ["bad.toml", "invalid TOML", "at end of document"]),
    ('[limits]\nname = "TB 106', ["bad.toml", "invalid TOML", "Unterminated string"]),
    ('[bridge]\nrayleigh_frequencies = [7.0, 1', ["bad.toml", "invalid TOML"]),
    ('[bri', ["bad.toml", "invalid TOML", "at end of document"]),
    ('\x00\x01garbage', ["bad.toml", "invalid TOML"]),
]


@pytest.mark.parametrize("text, parts", FILE_ERRORS, ids=[t.splitlines()[0] for t, _ in FILE_ERRORS])
def test_invalid_file(text, parts, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(CaseError) as info:
        load_case(f)
    msg = str(info.value)
    assert "\n" not in msg
    for part in parts:
        assert part in msg, (part, msg)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(CaseError, match=r"case file 'x\.toml' not found"):
        load_case("x.toml")
    with pytest.raises(CaseError, match=r"case file 'nosuchcase' not found \(built-in cases: paper"):
        load_case("nosuchcase")
    with pytest.raises(CaseError, match="is a directory"):
        load_case(tmp_path)
    f = tmp_path / "latin1.toml"
    f.write_bytes(b'[limits]\nname = "caf\xe9"\n')
    with pytest.raises(CaseError, match="not UTF-8"):
        load_case(f)


def test_validate_case_rejects_missing_and_extra_keys(paper):
    broken = {t: dict(v) for t, v in paper.items()}
    del broken["train"]["n_cars"]
    with pytest.raises(CaseError, match=r"train\.n_cars: missing key"):
        validate_case(broken)
    broken = {t: dict(v) for t, v in paper.items() if t != "outputs"}
    with pytest.raises(CaseError, match=r"\[outputs\]: missing table"):
        validate_case(broken)
    with pytest.raises(CaseError, match="unknown table"):
        validate_case({**paper, "wind": {}})


# --------------------------------------------------------------------------- physical ranges

NUMERIC = [(t, k, f) for t, fields in SCHEMA.items() for k, f in fields.items()
           if f.kind in ("float", "int", "float2", "duration")]


@pytest.mark.parametrize("table, key, f", NUMERIC, ids=[f"{t}.{k}" for t, k, _ in NUMERIC])
def test_every_number_has_a_lower_and_an_upper_bound(table, key, f):
    assert f.lo is not None and f.hi is not None, (table, key)
    assert f.lo < f.hi
    # the paper value lies inside, and the message names the key, the value and the range
    paper_value = tomllib.loads(pc.paper_text())[table][key]
    for value in ([paper_value] if not isinstance(paper_value, list) else paper_value):
        if isinstance(value, (int, float)):
            assert f.lo <= value <= f.hi, (table, key, value)
    outside = f.hi + 1 if f.kind == "int" else f.hi * 10
    bad = f"[{outside}, {outside * 2}]" if f.kind == "float2" else repr(outside)
    with pytest.raises(CaseError) as info:
        load_case("paper", [f"{table}.{key}={bad}"])
    msg = str(info.value)
    assert msg.startswith(f"{table}.{key} = ") and f.range_text() in msg, msg


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e400", '""', "{a = 1}", '"abc"', "true"])
@pytest.mark.parametrize("table, key, f", NUMERIC, ids=[f"{t}.{k}" for t, k, _ in NUMERIC])
def test_no_number_key_takes_a_non_number(table, key, f, text):
    with pytest.raises(CaseError) as info:
        load_case("paper", [f"{table}.{key}={text}"])
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{table}.{key} = ") and f.range_text() in msg, msg


def test_the_range_bounds_read_back_as_the_same_number():
    for f in (SCHEMA["bridge"]["axial_stiffness"], SCHEMA["analysis"]["dt"], SCHEMA["train"]["car_length"]):
        text = f.range_text()
        lo, hi = (float(x) for x in text[4:-1].split(", "))
        assert (lo, hi) == (f.lo, f.hi), text
    assert SCHEMA["bridge"]["axial_stiffness"].range_text() == "in [1e9, 1e13]"


def test_bounds_of_a_cross_check_are_copyable():
    """The bounds that a cross-check message gives are accepted (rounded inwards)."""
    with pytest.raises(CaseError) as info:
        load_case(overrides=["bridge.span_length=200"])
    lo, hi = str(info.value).split("must be in [", 1)[1].split("]", 1)[0].split(", ")
    for f in (lo, hi):
        case = load_case(overrides=["bridge.span_length=200", f"bridge.vertical_frequency={f}",
                                    "bridge.torsional_frequency=8", "bridge.lateral_frequency=3"])
        assert case["bridge"]["vertical_frequency"] == float(f)


def test_bridge_cross_checks_do_not_apply_on_rigid_track():
    case = load_case(overrides=["bridge.rigid=true", "bridge.span_length=200", "bridge.overhang=0.01"])
    assert case["bridge"]["span_length"] == 200.0


def test_one_span_has_no_pier_to_buckle():
    case = load_case(overrides=["bridge.n_spans=1", "bridge.pier_diameter=0.5", "bridge.pier_height=60",
                                "outputs.span=1"])
    assert case["bridge"]["pier_height"] == 60.0


def test_path_that_cannot_be_a_file_is_one_line():
    with pytest.raises(CaseError, match=r"track\.profile_psd_file = .*not a usable file path"):
        load_case(overrides=[f'track.profile_psd_file="{"x" * 5000}"'])
    with pytest.raises(CaseError, match=r"^track\.alignment_psd_file = 3: must be a file path"):
        load_case(overrides=["track.alignment_psd_file=3"])


def test_truncated_inside_a_number_is_the_case_written(tmp_path):
    f = tmp_path / "cut.toml"
    f.write_text("[analysis]\nspeed_kmh = 3", encoding="utf-8")  # from 300: TOML cannot tell
    assert load_case(f)["analysis"]["speed_kmh"] == 3.0


def test_truncated_utf8_case_file(tmp_path):
    f = tmp_path / "cut.toml"
    f.write_bytes('[limits]\nname = "Gotthard–Basis"\n'.encode("utf-8")[:26])  # inside the dash
    with pytest.raises(CaseError, match="not UTF-8"):
        load_case(f)


def test_schema_markdown_lists_every_key():
    md = pc.schema_markdown()
    for table, fields in SCHEMA.items():
        for key in fields:
            assert f"`{table}.{key}`" in md


# --------------------------------------------------------------------------- pem.io


def test_atomic_write_text_and_bytes(tmp_path):
    p = tmp_path / "a.txt"
    pio.atomic_write_text(p, "hello\nworld\n")
    assert p.read_text(encoding="utf-8") == "hello\nworld\n"
    pio.atomic_write_bytes(p, b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    assert sorted(os.listdir(tmp_path)) == ["a.txt"]
    mode = os.stat(p).st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


def test_atomic_save_npz_and_write_csv(tmp_path):
    t = np.linspace(0, 1, 7)
    y = np.sin(t) * 1e-7 + 1 / 3
    pio.atomic_save_npz(tmp_path / "r.npz", t=t, y=y)
    with np.load(tmp_path / "r.npz") as z:
        assert np.array_equal(z["t"], t) and np.array_equal(z["y"], y)
    pio.write_csv(tmp_path / "r.csv", {"t_s": t, "y_m": y, "n": np.arange(7)})
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == "t_s,y_m,n"
    assert len(lines) == 8
    back = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(back[:, 1], y, rtol=1e-9)
    assert lines[2].split(",")[1] == "%.10g" % y[1]
    assert sorted(os.listdir(tmp_path)) == ["r.csv", "r.npz"]


def test_write_csv_numeric_fast_path_matches_pandas(tmp_path):
    """Numeric columns take a per-row format path: the file must be byte for byte what pandas
    writes (and NaN, text and booleans, which take pandas' path, stay as before)."""
    import pandas as pd

    rng = np.random.default_rng(3)
    cols = {"time": np.arange(50) * 1e-3, "n": np.arange(50, dtype=np.int64) - 7,
            "u8": np.arange(50, dtype=np.uint8), "f32": rng.standard_normal(50).astype(np.float32)}
    for k in range(6):
        cols[f"c{k}"] = rng.standard_normal(50) * 10.0 ** rng.integers(-300, 300)
    cols["inf"] = np.where(np.arange(50) % 2, np.inf, -np.inf)
    cols["zero"] = np.zeros(50) * -1.0
    pio.write_csv(tmp_path / "a.csv", cols)
    frame = pd.DataFrame({k: (v if v.dtype.kind in "iu" else v.astype(float)) for k, v in cols.items()})
    assert (tmp_path / "a.csv").read_text() == frame.to_csv(index=False, float_format=pio.CSV_FORMAT,
                                                            lineterminator="\n")
    pio.write_csv(tmp_path / "b.csv", {"x": np.array([1.0, np.nan, 2.5]), "b": np.array([True, False, True])})
    assert (tmp_path / "b.csv").read_text() == "x,b\n1,True\n,False\n2.5,True\n"


def test_write_csv_rejects_bad_columns(tmp_path):
    with pytest.raises(ValueError, match="unequal"):
        pio.write_csv(tmp_path / "x.csv", {"a": np.zeros(3), "b": np.zeros(4)})
    with pytest.raises(ValueError, match="complex"):
        pio.write_csv(tmp_path / "x.csv", {"a": np.zeros(3, complex)})
    with pytest.raises(ValueError, match="1-D"):
        pio.write_csv(tmp_path / "x.csv", {"a": np.zeros((3, 2))})
    with pytest.raises(ValueError, match="name"):
        pio.write_csv(tmp_path / "x.csv", {"a,b": np.zeros(3)})
    assert os.listdir(tmp_path) == []


class _Explodes:
    """Pickling this object fails, i.e. np.savez fails after it has started writing."""

    def __reduce__(self):
        raise RuntimeError("boom while writing")


def test_failure_during_write_leaves_no_partial_file(tmp_path):
    target = tmp_path / "r.npz"
    bad = np.array([1, _Explodes()], dtype=object)
    with pytest.raises(RuntimeError, match="boom"):
        pio.atomic_save_npz(target, ok=np.arange(1000.0), bad=bad)
    assert os.listdir(tmp_path) == []  # neither the target nor a temporary file

    # an existing file survives a failed rewrite untouched
    pio.atomic_write_text(target, "old")
    with pytest.raises(RuntimeError, match="boom"):
        pio.atomic_save_npz(target, ok=np.arange(1000.0), bad=bad)
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["r.npz"]


def test_failure_at_replace_leaves_no_temporary(tmp_path, monkeypatch):
    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pio.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        pio.write_csv(tmp_path / "r.csv", {"a": np.arange(3.0)})
    assert os.listdir(tmp_path) == []


def test_ensure_dir(tmp_path):
    d = pio.ensure_dir(tmp_path / "a" / "b")
    assert d.is_dir()
    assert pio.ensure_dir(d) == d
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(NotADirectoryError):
        pio.ensure_dir(f)
    with pytest.raises(FileNotFoundError):
        pio.atomic_write_text(tmp_path / "missing" / "x.txt", "x")


def test_read_netcdf_round_trip_and_damaged_files(tmp_path):
    path = tmp_path / "r.nc"
    pio.atomic_save_netcdf(path, xr.Dataset({"x": ("t", np.arange(500.0))}, attrs={"kind": "test"}))
    total = lambda ds: (float(ds["x"].sum()), ds.attrs["kind"])
    assert pio.read_netcdf(path, total) == (124750.0, "test")
    data = path.read_bytes()
    assert pio.read_netcdf(data, total) == (124750.0, "test")
    damaged = {"truncated.nc": data[: len(data) // 2], "head.nc": data[:64], "empty.nc": b"",
               "text.nc": b"time,x\n0,1\n"}
    for name, content in damaged.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(CaseError, match=rf"^'.*{name}': not a readable netCDF-4 file \(.+\)$"):
            pio.read_netcdf(tmp_path / name, total)
    with pytest.raises(CaseError, match=r"^netCDF data: not a readable netCDF-4 file"):
        pio.read_netcdf(data[:100], total)
    with pytest.raises(CaseError, match=r"^'.*missing\.nc': file not found$"):
        pio.read_netcdf(tmp_path / "missing.nc", total)
    # a netCDF file of another kind: the reader's KeyError or ValueError is the file's fault
    with pytest.raises(CaseError, match=r"^pem\.nc: not a result file of this kind \(No variable named 'y'"):
        pio.read_netcdf(path, lambda ds: ds["y"], name="pem.nc")
    with pytest.raises(CaseError, match=r"not a result file of this kind \(bad shape\)"):
        pio.read_netcdf(path, lambda ds: (_ for _ in ()).throw(ValueError("bad shape")))
    # ... and anything else is not
    with pytest.raises(ZeroDivisionError):
        pio.read_netcdf(path, lambda ds: 1 / 0)

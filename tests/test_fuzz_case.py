"""Property-based test: no value of any case key makes ``pemvbi case check`` crash.

For every key of :data:`pem.case.SCHEMA`, values of every type and magnitude (NaN, infinities,
signed zeros, subnormal and huge floats, integers, booleans, strings, lists, inline tables, text
that is not TOML, the key's own bounds and the numbers just outside and inside them) are given as
``pemvbi case check paper --set KEY=VALUE``, in-process.  ``case check`` builds what the case's
values can make fail (the calibrated bridge modes, the PSD tables), so each draw must end in
exit status 0, or in exit status 2 with exactly one stderr line ``pemvbi: error: ...``; any
exception escaping :func:`reliability.cli.main` fails the test.  Pairs of keys that are checked against
each other are drawn together.

The draws are reproducible (``derandomize``) and bounded in number.  Every draw that changes the
bridge calibrates it again, so the bridge is the paper bridge with two spans and a coarse mesh
(:data:`CHEAP`), except for the key under test.
"""

from __future__ import annotations

import contextlib
import io
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from reliability import cli
from pem.closed_forms import SECTION_KEYS
from pem.case import SCHEMA, Field, format_value as toml

#: Overrides that make the bridge cheap to calibrate (two spans, a coarse mesh); the key under
#: test keeps its drawn value.
CHEAP = {"bridge.n_spans": 2, "bridge.elements_per_span": 8, "bridge.elements_per_pier": 2}

KEYS = [f"{table}.{key}" for table, fields in SCHEMA.items() for key in fields]

#: Keys whose allowed values depend on each other (the cross-key checks and the calibration), and
#: whether the pair needs the bridge: the others run on rigid track, which skips its build.
PAIRS = [
    ("bridge.span_length", "bridge.overhang", True),
    ("bridge.span_length", "bridge.gap", True),
    ("bridge.span_length", "bridge.vertical_frequency", True),
    ("bridge.mass_per_length", "bridge.vertical_frequency", True),
    ("bridge.mass_per_length", "bridge.torsional_inertia_per_length", True),
    ("bridge.torsional_inertia_per_length", "bridge.torsional_frequency", True),
    ("bridge.pier_diameter", "bridge.lateral_frequency", True),
    ("bridge.pier_height", "bridge.pier_diameter", True),
    ("bridge.overhang", "bridge.elements_per_span", True),
    ("bridge.span_lengths", "bridge.continuity", True),
    ("bridge.span_lengths", "bridge.overhang", True),
    ("bridge.section", "bridge.span_lengths", True),
    ("bridge.section", "bridge.mass_per_length", True),
    ("bridge.n_spans", "outputs.span", False),
    ("bridge.span_lengths", "outputs.span", False),
    ("train.n_cars", "outputs.wheelset", False),
    ("train.car_length", "vehicle.half_bogie_spacing", False),
    ("vehicle.half_wheelbase", "vehicle.half_bogie_spacing", False),
    ("analysis.speed_kmh", "analysis.dt", False),
    ("analysis.dt", "analysis.duration", False),
    ("track.wavelength_min", "track.wavelength_max", False),
    ("track.wavelength_knee", "track.wavelength_min", False),
]

FUZZ = settings(derandomize=True, database=None, deadline=None, max_examples=15,
                suppress_health_check=[HealthCheck.too_slow])


SCALARS = st.one_of(
    st.floats(),  # NaN, infinities, signed zeros, subnormals, huge
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-30, 1e30, 5e-324, 1.7976931348623157e308]),
    st.integers(min_value=-2**64, max_value=2**64),
    st.booleans(),
    st.text(max_size=12),
)

#: Values of any type, as TOML text; and text that is not TOML (taken as a bare string).
ANY_VALUE = st.one_of(
    SCALARS.map(toml),
    st.lists(SCALARS, max_size=3).map(toml),
    st.dictionaries(st.from_regex(r"[a-z]{1,4}", fullmatch=True), SCALARS, max_size=2).map(toml),
    st.sampled_from(["1e400", "-1e400", "", "''", '""', "[]", "{}", "[[1]]", "+inf", "0x10", "1_000",
                     "2026-01-01", "auto", "log", "float32", "true"]),
    st.text(max_size=12),
)


def edges(f: Field) -> list:
    """The field's bounds, and the numbers just outside and just inside them."""
    out = []
    for b in (f.lo, f.hi):
        if b is None:
            continue
        if f.kind == "int":
            out += [int(b) - 1, int(b), int(b) + 1]
        else:
            b = float(b)
            out += [b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf),
                    b * (1 - 1e-9) if b else 1e-300, b * (1 + 1e-9) if b else -1e-300]
    return out


def key_values(f: Field, psd_files: list[str]) -> st.SearchStrategy:
    """Values near and inside what the key allows, as TOML text."""
    if f.kind == "bool":
        return st.sampled_from(["true", "false"])
    if f.kind == "path":
        return st.sampled_from([toml(p) for p in psd_files] + ['""', '"missing.csv"', '"."'])
    if f.kind == "str":
        near = [c for choice in f.choices for c in (choice, choice.upper(), choice + " ", choice[:-1])]
        return st.sampled_from([toml(c) for c in near] or ['"x"', '" "', '"EN 14363"'])
    if f.kind == "int":
        inside = st.integers(int(f.lo), int(f.hi))
        return st.one_of(st.sampled_from(edges(f)), inside).map(toml)
    numbers = st.one_of(st.sampled_from(edges(f)),
                        st.floats(f.lo if f.lo is not None else -1e3, f.hi if f.hi is not None else 1e3))
    if f.kind == "float2":
        return st.lists(numbers, min_size=2, max_size=2).map(toml)
    if f.kind == "floats":
        return st.lists(numbers, max_size=4).map(toml)
    if f.kind == "continuity":
        counts = st.lists(st.one_of(st.integers(-1, 4), st.sampled_from([True, 1.0])), min_size=1, max_size=3)
        return st.one_of(st.sampled_from(['"simple"', '"continuous"', '"Continuous"', "[]"]), counts.map(toml))
    if f.kind == "section":
        names = st.sampled_from(list(SECTION_KEYS) + ["EI", "ei_vertical"])
        return st.dictionaries(names, numbers, max_size=3).map(toml)
    if f.kind == "duration":
        return st.one_of(numbers.map(toml), st.just('"auto"'))
    return numbers.map(toml)


def field(key: str) -> Field:
    table, name = key.split(".")
    return SCHEMA[table][name]


def check(sets: dict) -> None:
    """``pemvbi case check paper`` with the CHEAP overrides and `sets` (key -> TOML text): exit
    status 0 with nothing on stderr, or 2 with one line ``pemvbi: error: ...``."""
    overrides = {**{k: str(v) for k, v in CHEAP.items()}, **sets}
    argv = ["case", "check", "paper"]
    for key, text in overrides.items():
        argv += ["--set", f"{key}={text}"]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main(argv)
    lines = err.getvalue().splitlines()
    assert status in (0, 2), (argv, status, err.getvalue())
    if status == 0:
        assert err.getvalue() == "", (argv, err.getvalue())
        assert "first span vertical mode" in out.getvalue() or "rigid track" in out.getvalue(), argv
    else:
        assert len(lines) == 1 and lines[0].startswith("pemvbi: error: "), (argv, err.getvalue())
        assert out.getvalue() == "", argv


@pytest.fixture(scope="module")
def psd_files(tmp_path_factory) -> list[str]:
    """PSD tables: one that covers the paper band, and damaged ones."""
    folder = tmp_path_factory.mktemp("psd")
    n = np.geomspace(0.005, 2.0, 8)
    good = "n,S\n" + "".join(f"{a!r},{1e-6 / a**2!r}\n" for a in n)
    tables = {
        "good.csv": good,
        "nan.csv": good.replace(repr(n[3]), "nan"),
        "unsorted.csv": "n,S\n0.005,1e-2\n0.5,1e-5\n0.2,1e-5\n2,1e-7\n",
        "negative.csv": good.replace(repr(1e-6 / n[2] ** 2), "-1e-4"),
        "short.csv": "n,S\n0.005,1e-2\n",
        "empty.csv": "",
        "text.csv": "n,S\n0.005,abc\n2,1e-7\n",
        "narrow.csv": "n,S\n0.1,1e-4\n0.5,1e-5\n",
    }
    for name, text in tables.items():
        (folder / name).write_text(text, encoding="utf-8")
    return [str(folder / name) for name in tables]


@pytest.mark.slow
@pytest.mark.parametrize("key", KEYS)
@FUZZ
@given(data=st.data())
def test_any_value_of_a_key_is_accepted_or_one_line_error(key, data, psd_files):
    near = key_values(field(key), psd_files)
    strategy = st.one_of(ANY_VALUE, near, near)  # two thirds of the draws near what the key allows
    check({key: data.draw(strategy, label=key)})


@pytest.mark.slow
@pytest.mark.parametrize("a, b, bridge", PAIRS, ids=[f"{a}+{b}" for a, b, _ in PAIRS])
@FUZZ
@given(data=st.data())
def test_interacting_keys_are_accepted_or_one_line_error(a, b, bridge, data, psd_files):
    sets = {} if bridge else {"bridge.rigid": "true"}
    check(sets | {key: data.draw(key_values(field(key), psd_files), label=key) for key in (a, b)})


def test_the_cheap_bridge_is_a_valid_case():
    """The base of every draw builds (else every draw would be the same error)."""
    check({})

"""reliability.units: the one conversion from SI to the units a page shows."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import pem
from cases import small
from reliability.factors import FACTORS
from reliability.units import ENGINEERING, FACTOR_UNITS, engineering, factor_unit, labelled, shown, shown_by_factor


def test_every_conversion_is_the_units_definition():
    """Each scale is the ratio of the SI unit to the unit shown, from the units' definitions
    (1 km/h = 1000 m / 3600 s), not from the table itself."""
    definition = {"mm": 1e-3, "mrad": 1e-3, "km/h": 1000 / 3600, "kN": 1e3, "m/s²": 1.0, "rad/s²": 1.0,
                  "s": 1.0, "-": 1.0}
    for si_unit, (unit, scale) in ENGINEERING.items():
        assert scale * definition[unit] == pytest.approx(1.0, rel=1e-15), si_unit
    assert engineering("m s-1") == ("km/h", 3.6)
    assert engineering("furlong") == ("furlong", 1.0)  # an unknown unit is shown as it is


def test_every_output_and_factor_has_a_shown_unit():
    """Every named output's SI unit and every factor's is in the table: no page shows raw SI by
    omission."""
    units = set(pem.build_model(pem.load_case("paper", small(20))).outputs.units)
    assert units <= set(ENGINEERING), units - set(ENGINEERING)
    assert set(FACTORS) <= set(FACTOR_UNITS)
    assert {FACTOR_UNITS[f] for f in FACTOR_UNITS} <= set(ENGINEERING)
    assert factor_unit("lateral_axle_force") == ("kN", 1e-3)
    assert factor_unit("derailment_coefficient") == ("-", 1.0)


def test_shown_scales_renames_and_leaves_the_input():
    df = pd.DataFrame({"speed": [250 / 3.6, 350 / 3.6], "disp": [1e-3, 2e-3], "n": [1, 2]})
    out = shown(df, {"speed": "m s-1", "disp": "m"})
    assert list(out.columns) == ["speed [km/h]", "disp [mm]", "n"]
    np.testing.assert_allclose(out["speed [km/h]"], [250, 350], rtol=1e-14)
    np.testing.assert_allclose(out["disp [mm]"], [1.0, 2.0], rtol=1e-14)
    assert list(df.columns) == ["speed", "disp", "n"] and df["disp"].iloc[0] == 1e-3
    assert labelled("lateral force", "N") == ("lateral force [kN]", 1e-3)


def test_shown_by_factor_converts_row_by_row():
    """A table of factors: each row in its factor's unit, the unit named in a column after the
    factor. Power check: the force row at scale 1 (a missed conversion) would differ by 1000."""
    df = pd.DataFrame({"factor": ["lateral_axle_force", "derailment_coefficient", "car_body_acc_vertical"],
                       "speed": [350 / 3.6] * 3, "limit": [4.76e4, 0.8, 1.3], "time": [1.0, 2.0, 3.0]})
    out = shown_by_factor(df, ["limit"])
    assert list(out.columns) == ["factor", "unit", "speed [km/h]", "limit", "time [s]"]
    assert out["unit"].tolist() == ["kN", "-", "m/s²"]
    np.testing.assert_allclose(out["limit"], [47.6, 0.8, 1.3], rtol=1e-14)
    assert not np.isclose(out["limit"].iloc[0], df["limit"].iloc[0], rtol=0.1)

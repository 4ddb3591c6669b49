"""reliability.safety and the pemvbi_safety fixture: a design's safety as numbers to assert, each
naming what governs it."""

from __future__ import annotations

import numpy as np
import pytest

import pem
from cases import small
from reliability.crossings import first_passage_table
from reliability.safety import Governing, safety_check
from reliability.verdict import LABELS

SMALL = small(24)


@pytest.fixture(scope="module")
def check():
    return safety_check(pem.load_case("paper", SMALL), "250:350:100", n_jobs=1)


def test_rows_are_the_first_passage_tables_of_each_speed(check):
    """Per speed one row per factor, the first-passage table's scope-max row of a PEM at that
    speed; the utilisation is the extreme value over the limit."""
    t = check.to_dataframe()
    assert sorted(set(np.round(t["speed"] * 3.6, 9))) == [250.0, 350.0]
    case = pem.load_case("paper", [*SMALL, "analysis.speed_kmh=350"])
    ref = first_passage_table(pem.run_pem(case, psd_outputs=()), case)
    ref = ref[ref["scope"] == "max"].reset_index(drop=True)
    mine = t[np.isclose(t["speed"], 350 / 3.6)].reset_index(drop=True)
    assert mine["factor"].tolist() == ref["factor"].tolist()
    for column in ("first_passage", "extreme_value", "limit"):
        np.testing.assert_array_equal(mine[column], ref[column])
    np.testing.assert_allclose(t["utilisation"], t["extreme_value"] / t["limit"], rtol=1e-15)


def test_largest_numbers_name_what_governs_them(check):
    t = check.to_dataframe()
    fp = check.first_passage_max()
    assert isinstance(fp, Governing) and float(fp) == t["first_passage"].max()
    u = check.utilisation_max(["lateral_axle_force"])
    assert float(u) == t[t["factor"] == "lateral_axle_force"]["utilisation"].max()
    text = u.explain()
    assert LABELS["lateral_axle_force"] in text and "km/h" in text and "kN" in text and "against the limit" in text
    assert repr(u).startswith(repr(float(u)))
    assert len(check.report().splitlines()) == len(t)
    with pytest.raises(ValueError, match="not checked"):
        check.first_passage_max(["wind_speed"])


def test_safety_fixture_passes_a_safe_design_and_reports_an_unsafe_one(pytester):
    """The fixture at two speeds: a bound every design meets passes; a bound no design meets
    fails with the governing factor, its speed, its extreme value against the limit, and every
    factor at every speed."""
    pytester.makepyfile("""
        import pickle

        def test_meets_a_loose_bound(pemvbi_safety):
            t = pemvbi_safety.to_dataframe()
            assert len(t) == 2 * t["factor"].nunique() and t["factor"].nunique() == 6
            u = pemvbi_safety.utilisation_max()
            assert u < 10.0 and pickle.loads(pickle.dumps(u)).explain() == u.explain()

        def test_fails_a_bound_no_design_meets(pemvbi_safety):
            assert pemvbi_safety.utilisation_max() < 1e-9
    """)
    opts = ["--pemvbi-speeds", "250", "350", "--pemvbi-jobs", "1"]
    for s in SMALL:
        opts += ["--pemvbi-set", s]
    result = pytester.runpytest_subprocess(*opts)
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "fails for the utilisation" in out and "against the limit" in out, out
    assert "every factor at every speed" in out and "350 km/h" in out and "250 km/h" in out, out

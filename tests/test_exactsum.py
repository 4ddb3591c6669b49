"""Binned integer sums (pem.exactsum): the same bits for any grouping and order, accurate to the
digits they keep, NaN-safe."""

import math

import numpy as np
import pytest

from pem.exactsum import BIN_BITS, FLOOR, MAX_TERMS, BinnedSum


def _binned(values: np.ndarray) -> BinnedSum:
    b = BinnedSum.zeros((1, values.shape[1]))
    b.deposit(0, np.ascontiguousarray(values, dtype=np.float64))
    return b


@pytest.fixture(scope="module")
def values():
    """25 values per column over 300 decades of magnitude between columns and 16 within one,
    of both signs; a zero column and a column of zeros but one."""
    rng = np.random.default_rng(1)
    v = (rng.standard_normal((25, 400)) * 10.0 ** rng.uniform(-8, 8, size=(25, 1))
         * 10.0 ** rng.uniform(-150, 150, size=(1, 400)))
    v[:, 3] = 0.0
    v[:, 4] = 0.0
    v[7, 4] = -2.5e-300
    return v


def test_any_grouping_and_order_gives_the_same_bits(values):
    one = _binned(values).value()[0]
    rng = np.random.default_rng(2)
    for _ in range(30):
        cuts = np.sort(rng.choice(np.arange(1, len(values)), size=rng.integers(1, 8), replace=False))
        groups = np.split(rng.permutation(len(values)), cuts)  # any subsets, in any order
        total = None
        for g in groups:
            part = _binned(values[g])
            total = part if total is None else (total.merge(part) if rng.random() < 0.5 else part.merge(total))
        assert np.array_equal(total.value()[0], one)
    # power: plain double-precision sums of the same groups differ in the last bits
    a = values[:12].sum(axis=0) + values[12:].sum(axis=0)
    b = values[:5].sum(axis=0) + values[5:].sum(axis=0)
    assert not np.array_equal(a, b)


def test_sum_is_accurate_to_the_digits_kept(values):
    """Each value loses less than max(2^-46 of the largest value, FLOOR); the sum is rounded once."""
    got = _binned(values).value()[0]
    exact = np.array([math.fsum(values[:, j]) for j in range(values.shape[1])])
    lost = np.maximum(2.0**-BIN_BITS * np.abs(values).max(axis=0), FLOOR)
    assert np.all(np.abs(got - exact) <= len(values) * lost + np.abs(exact) * 2.0**-52)
    assert got[3] == 0.0 and abs(got[4] + 2.5e-300) < FLOOR


def test_more_values_than_one_group_of_digits():
    """Over 128 values the digits go to the integers a group at a time: still exact, and the
    same for any grouping."""
    rng = np.random.default_rng(5)
    v = rng.standard_normal((300, 50)) * 10.0 ** rng.uniform(-3, 3, size=(300, 1))
    one = _binned(v).value()[0]
    exact = np.array([math.fsum(v[:, j]) for j in range(v.shape[1])])
    assert np.all(np.abs(one - exact) <= len(v) * 2.0**-BIN_BITS * np.abs(v).max(axis=0) + np.abs(exact) * 2.0**-51)
    parts = [_binned(v[a:a + 70]) for a in range(0, 300, 70)]
    for order in (parts, parts[::-1]):
        acc = BinnedSum(*(a.copy() for a in order[0].arrays().values()))
        for p in order[1:]:
            assert acc.merge_into(p) is acc
        assert np.array_equal(acc.value()[0], one)
    assert np.array_equal(parts[0].merge(parts[1]).value(), _binned(v[:140]).value())


def test_non_finite_values_give_nan_and_stay_nan_through_merges(values):
    v = values.copy()
    v[3, 10] = np.nan
    v[5, 11] = np.inf
    b = _binned(v)
    got = b.merge(_binned(values)).value()[0]
    assert np.isnan(got[10]) and np.isnan(got[11])
    assert np.isfinite(np.delete(got, [10, 11])).all()


def test_capacity_is_checked():
    b = BinnedSum.zeros((1, 1))
    with pytest.raises(ValueError, match="at most"):
        b.deposit(0, np.zeros((MAX_TERMS + 1, 1)))

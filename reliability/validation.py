"""Argument checks of the reliability functions, in one dialect.

Every check converts its argument to a float array and raises :class:`ValueError` with one line
that names the argument, the first offending value (with its index in an array) and what is
allowed, e.g. ``std = -0.5 (at index (1,)): must be >= 0 (a standard deviation)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["real", "nonnegative", "positive", "probability", "correlation", "first_bad", "number",
           "at_index"]


def first_bad(mask: np.ndarray) -> tuple:
    """Index (tuple, or () for a scalar) of the first True in ``mask``."""
    flat = int(np.flatnonzero(mask.ravel())[0])
    return np.unravel_index(flat, mask.shape) if mask.ndim else ()


def number(value) -> str:
    """A numpy scalar as plain Python text (0.5, nan, inf)."""
    return repr(float(value))


def at_index(a: np.ndarray, idx: tuple) -> str:
    """`` (at index (i, j))`` for an array, nothing for a scalar."""
    return f" (at index {tuple(int(i) for i in idx)})" if a.ndim else ""


def _fail(name: str, a: np.ndarray, bad: np.ndarray, allowed: str):
    i = first_bad(bad)
    raise ValueError(f"{name} = {number(a[i])}{at_index(a, i)}: must be {allowed}")


def real(name: str, value, *, allow_inf: bool = False) -> np.ndarray:
    """``value`` as a float array, not empty, without NaN and (unless ``allow_inf``) finite."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be a real number or an array of real "
                         "numbers") from None
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape}): must hold at least one value")
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if bad.any():
        _fail(name, a, bad, "a number or ±inf (no NaN)" if allow_inf else "finite (no NaN or inf)")
    return a


def _what(what: str) -> str:
    return f" ({what})" if what else ""


def nonnegative(name: str, value, what: str = "") -> np.ndarray:
    """A finite float array >= 0; ``what`` says what the argument is."""
    a = real(name, value)
    if (a < 0).any():
        _fail(name, a, a < 0, ">= 0" + _what(what))
    return a


def positive(name: str, value, what: str = "") -> np.ndarray:
    """A finite float array > 0; ``what`` says what the argument is."""
    a = real(name, value)
    if (a <= 0).any():
        _fail(name, a, a <= 0, "> 0" + _what(what))
    return a


def probability(name: str, value, *, open_interval: bool = True) -> np.ndarray:
    """A float array in (0, 1), or in [0, 1] with ``open_interval=False``."""
    a = real(name, value)
    bad = (a <= 0) | (a >= 1) if open_interval else (a < 0) | (a > 1)
    if bad.any():
        _fail(name, a, bad, "in (0, 1)" if open_interval else "in [0, 1]")
    return a


def correlation(name: str, value, *, closed: bool = False, slack: float = 0.0) -> np.ndarray:
    """A correlation coefficient: in (-1, 1), or in [-1, 1] with ``closed=True``; ``slack``
    widens the closed interval for round-off (the caller clips)."""
    a = real(name, value)
    bad = np.abs(a) > 1 + slack if closed else np.abs(a) >= 1
    if bad.any():
        _fail(name, a, bad, ("in [-1, 1]" if closed else "in (-1, 1)") + " (a correlation coefficient)")
    return a

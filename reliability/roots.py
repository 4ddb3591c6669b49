"""Vectorised root finding for the quantiles of the reliability functions.

:func:`increasing_root` solves g(y) = 0 elementwise for functions increasing in y, from a
bracket; :func:`gumbel_gap` is the scale on which a maximum's CDF becomes nearly linear in the
level, so that quantiles of maxima (:mod:`reliability.first_passage`,
:mod:`reliability.crossings`) take a few steps.
"""

from __future__ import annotations

import numpy as np

__all__ = ["gumbel_gap", "increasing_root"]


def gumbel_gap(cdf, p):
    """ln(-ln p) - ln(-ln cdf): increasing in cdf, zero at cdf = p, and for a maximum's CDF
    exp(-E(y)) (E the expected exceedances) the difference of ln E, nearly quadratic in the level
    where cdf itself is a double exponential: the scale on which :func:`increasing_root` finds
    quantiles of a maximum in a few steps. -inf at cdf = 0, +inf at cdf = 1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(-np.log(p)) - np.log(-np.log(cdf))


def increasing_root(g, lo, hi, tol, max_iter=200):
    """Vectorised bracketed root of a function increasing in y: a y with g(y) = 0 per element.

    ``g(lo) < 0 <= g(hi)`` elementwise on entry. Illinois false position (the end kept twice
    in a row has its value halved), with a bisection step wherever a bracket has not halved in
    three iterations, so the work is at most three times bisection's; the new point stays tol/4
    inside the bracket, so a converged estimate closes it. Returns ``hi`` once every bracket is
    at most ``tol`` wide: g(hi) >= 0 and the root lies in [hi - tol, hi].
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    tol = np.broadcast_to(np.asarray(tol, dtype=float), lo.shape)
    glo, ghi = g(lo), g(hi)
    side = np.zeros(lo.shape, dtype=np.int8)  # -1: lo moved last, +1: hi moved last
    width = hi - lo
    for it in range(max_iter):
        open_ = (hi - lo) > tol
        if not open_.any():
            break
        with np.errstate(divide="ignore", invalid="ignore"):
            x = hi - ghi * (hi - lo) / (ghi - glo)
        x = np.where(np.isfinite(x) & np.isfinite(glo) & np.isfinite(ghi), x, 0.5 * (lo + hi))
        if it % 3 == 2:  # bisect where three steps did not halve the bracket
            slow = (hi - lo) > 0.5 * width
            x = np.where(slow, 0.5 * (lo + hi), x)
            width = hi - lo
        x = np.minimum(np.maximum(x, lo + 0.25 * tol), hi - 0.25 * tol)
        gx = g(x)
        below = open_ & (gx < 0)
        above = open_ & ~(gx < 0)
        ghi = np.where(below & (side == -1), 0.5 * ghi, ghi)
        glo = np.where(above & (side == 1), 0.5 * glo, glo)
        lo, glo = np.where(below, x, lo), np.where(below, gx, glo)
        hi, ghi = np.where(above, x, hi), np.where(above, gx, ghi)
        side = np.where(below, -1, np.where(above, 1, side)).astype(np.int8)
    return hi

"""The empirical distribution of Monte Carlo maxima, with distribution-free confidence limits:
the checks of the first-passage estimates (:mod:`reliability.first_passage`).

:func:`empirical_maximum_cdf` gives the empirical CDF of Monte Carlo maxima with either exact
pointwise Clopper–Pearson intervals (Clopper & Pearson (1934), Biometrika 26:404–413; the default:
the CDF is read at a few levels, each with its own guaranteed coverage) or the simultaneous
Dvoretzky–Kiefer–Wolfowitz band (Ann. Math. Statist. 27:642–669, 1956) with Massart's constant,
ε = √(ln(2/α)/(2n)) (Massart (1990), Ann. Probab. 18:1269–1283).  :func:`empirical_quantile_ci`
gives the distribution-free order-statistic interval for a quantile (David & Nagaraja, "Order
Statistics", 3rd ed., Wiley 2003, Ch. 7).

Maxima are along ``axis`` (default 0, the samples).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import stats

from . import validation
from .validation import real

__all__ = ["EmpiricalCDF", "QuantileInterval", "empirical_maximum_cdf", "empirical_quantile_ci"]


class EmpiricalCDF(NamedTuple):
    """Empirical CDF of sample maxima at the given levels, with its confidence band."""

    cdf: np.ndarray    #: k/n, k = #{maxima <= level}
    lower: np.ndarray  #: lower confidence limit
    upper: np.ndarray  #: upper confidence limit


class QuantileInterval(NamedTuple):
    """Empirical quantile of sample maxima and its distribution-free confidence interval."""

    estimate: np.ndarray  #: order statistic X_(⌈n p⌉) (inverse of the empirical CDF)
    lower: np.ndarray     #: X_(r), −inf if the sample is too small for a lower limit
    upper: np.ndarray     #: X_(s), +inf if the sample is too small for an upper limit


def _samples(sample_maxima, axis):
    x = real("sample_maxima", sample_maxima)
    if x.ndim == 0:
        x = x[None]
    try:
        return np.moveaxis(x, axis, 0)
    except np.exceptions.AxisError:
        raise ValueError(f"axis = {axis!r}: must be an axis of sample_maxima "
                         f"(shape {x.shape})") from None


def _confidence(confidence):
    c = validation.probability("confidence", confidence)
    if c.ndim:
        raise ValueError(f"confidence = {confidence!r}: must be a single number in (0, 1)")
    return float(c)


def empirical_maximum_cdf(sample_maxima, levels, *, confidence=0.95, band="pointwise", axis=0):
    r"""Empirical CDF of Monte Carlo maxima with a confidence band.

    F_n(y) = k/n, k = #{M_i <= y}.  Bands:

    * ``band="pointwise"`` (default): exact Clopper–Pearson interval for the binomial proportion
      at each level, [B⁻¹(α/2; k, n−k+1), B⁻¹(1−α/2; k+1, n−k)] with B the beta distribution
      (Clopper & Pearson 1934); each level has coverage >= ``confidence``.
    * ``band="simultaneous"``: the DKW band F_n ± ε, ε = √(ln(2/α)/(2n)) (Dvoretzky, Kiefer &
      Wolfowitz 1956 with Massart's 1990 constant), clipped to [0, 1]; the whole curve is covered
      with probability >= ``confidence``.

    Parameters
    ----------
    sample_maxima : array_like
        Independent sample maxima (one per Monte Carlo history), samples along ``axis``
        (axis 0 as in ``montecarlo.runner``'s extremes (n_samples, n_outputs)).
    levels : array_like
        Levels y (unit of X) at which to evaluate.
    confidence : float
        1 − α, in (0, 1).
    band : {"pointwise", "simultaneous"}
    axis : int
        Sample axis of ``sample_maxima``.

    Returns
    -------
    EmpiricalCDF
        ``cdf``, ``lower``, ``upper``, each of shape levels.shape + (other axes of the sample).
    """
    if band not in ("pointwise", "simultaneous"):
        raise ValueError(f"band = {band!r}: must be 'pointwise' or 'simultaneous'")
    x = np.sort(_samples(sample_maxima, axis), axis=0)
    y = real("levels", levels, allow_inf=True)
    alpha = 1.0 - _confidence(confidence)
    n = x.shape[0]
    rest = x.shape[1:]
    flat = x.reshape(n, -1)
    k = np.stack([np.searchsorted(flat[:, j], y.ravel(), side="right")
                  for j in range(flat.shape[1])], axis=-1).reshape(y.shape + rest).astype(float)
    cdf = k / n
    if band == "simultaneous":
        eps = np.sqrt(np.log(2.0 / alpha) / (2.0 * n))
        return EmpiricalCDF(cdf, np.clip(cdf - eps, 0.0, 1.0), np.clip(cdf + eps, 0.0, 1.0))
    with np.errstate(invalid="ignore"):
        lower = np.where(k > 0, stats.beta.ppf(alpha / 2, np.maximum(k, 1), n - k + 1), 0.0)
        upper = np.where(k < n, stats.beta.ppf(1 - alpha / 2, k + 1, np.maximum(n - k, 1)), 1.0)
    return EmpiricalCDF(cdf, lower, upper)


def empirical_quantile_ci(sample_maxima, p, confidence=0.95, *, axis=0):
    r"""Empirical p-quantile of Monte Carlo maxima and its order-statistic confidence interval.

    With X_(1) <= ... <= X_(n) and K ~ Binomial(n, p), P(X_(r) <= ξ_p < X_(s)) >=
    P(r <= K < s) = B(s−1) − B(r−1) for any continuous distribution (David & Nagaraja 2003,
    Ch. 7; B the binomial CDF).  Equal tails: r − 1 = the largest k with B(k) <= α/2 and s − 1 =
    the smallest k with B(k) >= 1 − α/2, so each tail misses with probability <= α/2 and the
    coverage is >= ``confidence`` (exactly B(s−1) − B(r−1), a little above it, as K is discrete).
    If no r >= 1 (s <= n) exists, the limit is −inf (+inf): the sample is too small, e.g. an upper
    limit of the 0.9985 quantile needs n >= 2000 or so at 95 %.

    Parameters
    ----------
    sample_maxima : array_like
        Independent sample maxima, samples along ``axis``.
    p : array_like
        Probabilities in (0, 1).
    confidence : float
        1 − α, in (0, 1).
    axis : int
        Sample axis.

    Returns
    -------
    QuantileInterval
        ``estimate`` (X_(⌈np⌉), the inverse of the empirical CDF), ``lower``, ``upper``, each of
        shape p.shape + (other axes of the sample).
    """
    x = np.sort(_samples(sample_maxima, axis), axis=0)
    pr = validation.probability("p", p)
    alpha = 1.0 - _confidence(confidence)
    n = x.shape[0]
    ks = np.arange(n + 1)
    cum = stats.binom.cdf(ks[:, None], n, pr.ravel()[None, :])          # (n+1, m): B(k)
    # r - 1 = #{k: B(k) <= α/2} - 1 (B increasing in k) -> r = #{k: B(k) <= α/2}
    r = (cum <= alpha / 2 * (1 + 1e-12)).sum(axis=0)
    # s - 1 = #{k: B(k) < 1 - α/2} -> s = that + 1
    s = (cum < (1 - alpha / 2) * (1 - 1e-12)).sum(axis=0) + 1
    est_rank = np.clip(np.ceil(n * pr.ravel() - 1e-9).astype(int), 1, n)

    def pick(rank, fill):
        out = np.take(x, np.clip(rank, 1, n) - 1, axis=0)               # (m, *rest)
        bad = (rank < 1) | (rank > n)
        return np.where(bad.reshape((-1,) + (1,) * (x.ndim - 1)), fill, out)

    shape = pr.shape + x.shape[1:]
    return QuantileInterval(pick(est_rank, np.nan).reshape(shape),
                            pick(r, -np.inf).reshape(shape),
                            pick(s, np.inf).reshape(shape))

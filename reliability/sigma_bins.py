"""The ten bins of Zhang et al. (2021), Table 6, and a test of them that is valid in time.

Bins
----
For OL and FAY (Gaussian) bin i spans [mu + k_i sigma, mu + k_{i+1} sigma), for DR
[F^-1(Phi(k_i)), F^-1(Phi(k_{i+1}))) with F the ratio cdf (Eq. (27)), k = (-inf, -4, ..., 4, inf).
By construction every time step puts probability p_i = Phi(k_{i+1}) - Phi(k_i) in bin i, so the
theoretical count of a pooled table is p_i * n_samples * n_steps (the paper's 10 / 395 / 6,420 /
40,770 / 102,390 for 300,000; the paper rounded p_i to four decimals first).

The paper's comparison and why it is not a test
-----------------------------------------------
Pooling 100 runs x 3000 steps and comparing the counts with a chi^2 test treats 300,000 strongly
autocorrelated values as independent; such a test rejects a correct model most of the time
(docs/statistics.md, section 2). :func:`table6` still reports it (``pooled_chi2_p``) beside the valid test.

The valid test
--------------
The samples are independent across histories. Let c_{s,i} be the number of steps of history s
in bin i (over the m steps of the window). Then E c_{s,i} = p_i m under the PEM, and

    z_i = (cbar_i - p_i m) / (sd_s(c_{s,i}) / sqrt(n))

is asymptotically N(0, 1) across n independent histories (central limit theorem), whatever the
correlation in time. A series (factor, side) passes when |z_i| <= Phi^-1(1 - alpha / (2 n_tested))
for every tested bin (Bonferroni). A bin is tested only when at least ``min_nonzero`` histories
have a count in it (otherwise sd_s is not estimable: the far tails at n = 100). The ratio
m^2 p_i (1 - p_i) / var_s(c_{s,i}) is reported as the effective number of independent steps per
history (m if the steps were independent).

The test also sees the marginal distribution: harmonic superposition with few grid points is not
Gaussian (a sum of few random-phase cosines has lighter tails), and with 24 points on the small
test case the far bins are rejected; with 200 points they pass.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import special, stats

__all__ = ["K_EDGES", "bin_probabilities", "theoretical_counts", "bin_counts", "table6"]

#: Standardised bin edges k_i of Table 6 (lower edge of bin 1 to upper edge of bin 10).
K_EDGES = np.array([-np.inf, -4, -3, -2, -1, 0, 1, 2, 3, 4, np.inf], dtype=float)


def bin_probabilities() -> np.ndarray:
    """p_i = Phi(k_{i+1}) - Phi(k_i) of the ten bins."""
    return np.diff(special.ndtr(K_EDGES))


def theoretical_counts(n_total: int) -> np.ndarray:
    """Expected counts of the ten bins for ``n_total`` pooled values (Table 6, last column)."""
    return bin_probabilities() * float(n_total)


def bin_counts(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Counts per history and bin.

    values: (n_samples, m) samples of the factor over the window; edges: (9, m) inner edges
    (the values at Phi(k), k = -4..4) at each step. Returns (n_samples, 10) integer counts.
    """
    values = np.asarray(values, float)
    b = (values[:, None, :] >= edges[None, :, :]).sum(axis=1)  # bin index 0..9 per (s, t)
    n = values.shape[0]
    out = np.zeros((n, 10), dtype=np.int64)
    for s in range(n):
        out[s] = np.bincount(b[s], minlength=10)
    return out


def table6(series: dict, alpha: float = 0.01, min_nonzero: int = 10) -> pd.DataFrame:
    """Table 6 with the valid test, for several series.

    Parameters
    ----------
    series : mapping (factor, side) -> (values, edges)
        values (n_samples, m) from the Monte Carlo histories over the window, edges (9, m) the
        PEM's inner bin edges at the same steps (:meth:`FactorDistribution.standard_quantiles`).
    alpha : float
        Family-wise level of each series' Bonferroni test.
    min_nonzero : int
        Histories with a count in a bin needed to test it.

    Returns
    -------
    DataFrame with one row per series and bin: factor, side, bin (1..10), lower, upper
    (standardised edges k), probability, expected, observed, z, n_eff, tested, passed (the
    series' verdict), pooled_chi2_p (the paper-style pooled test, not valid).
    """
    p = bin_probabilities()
    rows = []
    for (factor, side), (values, edges) in series.items():
        c = bin_counts(values, edges)
        n, m = values.shape
        expected = p * n * m
        observed = c.sum(axis=0)
        sd = c.std(axis=0, ddof=1) if n > 1 else np.zeros(10)
        nonzero = (c > 0).sum(axis=0)
        tested = (nonzero >= min_nonzero) & (sd > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(tested, (c.mean(axis=0) - p * m) / (sd / np.sqrt(n)), np.nan)
            n_eff = np.where(tested, m * m * p * (1 - p) / sd**2, np.nan)
        n_tested = max(int(tested.sum()), 1)
        z_lim = stats.norm.ppf(1 - alpha / (2 * n_tested))
        passed = bool(np.all(np.abs(z[tested]) <= z_lim))
        chi2 = float(((observed - expected) ** 2 / expected).sum())
        pooled_p = float(stats.chi2.sf(chi2, df=9))
        for i in range(10):
            rows.append({
                "factor": factor, "side": side, "bin": i + 1,
                "lower": K_EDGES[i], "upper": K_EDGES[i + 1],
                "probability": p[i], "expected": expected[i], "observed": int(observed[i]),
                "z": z[i], "z_limit": z_lim, "n_eff": n_eff[i], "tested": bool(tested[i]),
                "passed": passed, "pooled_chi2_p": pooled_p,
            })
    return pd.DataFrame(rows)

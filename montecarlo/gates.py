"""Statistical accuracy gates: does the Monte Carlo ensemble agree with the PEM?

docs/statistics.md, section 2. The samples of one run are strongly autocorrelated in time, so pooled
counts over time steps are not valid; every gate here is built on independent histories.

Pointwise gates (every time step, Bonferroni over the m steps where the PEM sigma is
significant, family-wise level alpha):

* mean: z(t) = (ybar(t) - mu(t)) / (sigma(t) / sqrt(n)) ~ N(0, 1), |z| <= Phi^-1(1 - alpha/(2m));
* variance: X(t) = (n - 1) s^2(t) / sigma^2(t) ~ chi^2_{n-1} (Gaussian response), inside
  [chi^2_{n-1}(alpha/(2m)), chi^2_{n-1}(1 - alpha/(2m))].

Bonferroni keeps the false-alarm rate at most alpha whatever the correlation between steps, but
a pointwise band at n = 100 cannot see a 10 % error in sigma. The history gates have that power:
per sample s, over the significant steps,

    q_s = mean_t ((y_s(t) - mu(t)) / sigma(t))^2,      d_s = mean_t (y_s(t) - mu(t)) / sigma(t),

are independent across samples, with E q = 1 and E d = 0 when the PEM is right; the z-tests
(qbar - 1)/(sd(q)/sqrt(n)) and dbar/(sd(d)/sqrt(n)) are asymptotically N(0, 1) (central limit
theorem across histories). A 10 % error in sigma moves E q by 21 %, several standard errors
at n = 100. The gate of an output passes when all four tests pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["GateResult", "pointwise_gates", "history_gates", "accuracy_gates"]


@dataclass(frozen=True)
class GateResult:
    """Verdict of one output: statistics, thresholds and pass/fail of each test."""

    output: str
    n_samples: int
    n_steps: int
    mean_z_max: float
    mean_z_limit: float
    var_chi2_range: tuple[float, float]
    var_chi2_band: tuple[float, float]
    frac_outside_var_band: float
    history_q_z: float
    history_d_z: float
    history_z_limit: float

    @property
    def passed(self) -> bool:
        lo, hi = self.var_chi2_range
        blo, bhi = self.var_chi2_band
        return (self.mean_z_max <= self.mean_z_limit and blo <= lo and hi <= bhi
                and abs(self.history_q_z) <= self.history_z_limit
                and abs(self.history_d_z) <= self.history_z_limit)

    def as_dict(self) -> dict:
        """The fields as one flat row of plain numbers (each (low, high) pair as ``_lo``, ``_hi``)."""
        d = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            if isinstance(v, tuple):
                d[f"{k}_lo"], d[f"{k}_hi"] = float(v[0]), float(v[1])
            else:
                d[k] = v
        d["passed"] = self.passed
        return d


def _significant(sigma, floor):
    return sigma > floor * sigma.max()


def pointwise_gates(mu, sigma, mc_mean, mc_std, n, alpha=1e-3, floor=0.05):
    """Pointwise mean and variance tests (Bonferroni over the significant steps).

    Returns (z_max, z_limit, (X_min, X_max), (band_lo, band_hi), fraction of steps outside the
    pointwise 1 - alpha band, m).
    """
    m_mask = _significant(sigma, floor)
    m = int(m_mask.sum())
    z = np.abs(mc_mean[m_mask] - mu[m_mask]) / (sigma[m_mask] / np.sqrt(n))
    z_lim = stats.norm.ppf(1 - alpha / (2 * m))
    X = (n - 1) * mc_std[m_mask] ** 2 / sigma[m_mask] ** 2
    band = (stats.chi2.ppf(alpha / (2 * m), n - 1), stats.chi2.ppf(1 - alpha / (2 * m), n - 1))
    point = (stats.chi2.ppf(alpha / 2, n - 1), stats.chi2.ppf(1 - alpha / 2, n - 1))
    outside = float(np.mean((X < point[0]) | (X > point[1])))
    return float(z.max()), float(z_lim), (float(X.min()), float(X.max())), band, outside, m


def history_gates(mu, sigma, histories, alpha=1e-3, floor=0.05):
    """History z-tests of q_s and d_s (module docstring); returns (z_q, z_d, z_limit)."""
    mask = _significant(sigma, floor)
    u = (histories[:, mask].astype(float) - mu[mask]) / sigma[mask]  # (n, m)
    q = (u**2).mean(axis=1)
    d = u.mean(axis=1)
    n = len(q)
    z_q = (q.mean() - 1.0) / (q.std(ddof=1) / np.sqrt(n))
    z_d = d.mean() / (d.std(ddof=1) / np.sqrt(n))
    # two tests per output at family-wise alpha
    return float(z_q), float(z_d), float(stats.norm.ppf(1 - alpha / 4))


def accuracy_gates(pem, mc, outputs=None, alpha=1e-3, floor=0.05, sigma_scale=1.0):
    """Gate every output with a kept history (default) of a PEMResult against an MCResult.

    ``sigma_scale`` multiplies the PEM sigma (1.1 for the power check: the gates must fail).
    """
    outputs = list(outputs or mc.history_names)
    out = []
    for name in outputs:
        i, k, h = pem.index(name), mc.index(name), mc.history_names.index(name)
        mu, sigma = pem.mean[i], pem.std[i] * sigma_scale
        z, zl, xr, band, frac, m = pointwise_gates(mu, sigma, mc.mean[k], mc.std[k], mc.n_samples, alpha, floor)
        zq, zd, zhl = history_gates(mu, sigma, mc.histories[:, h, :], alpha, floor)
        out.append(GateResult(name, mc.n_samples, m, z, zl, xr, band, frac, zq, zd, zhl))
    return out

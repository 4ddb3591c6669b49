"""Three-sigma envelopes of the safety factors: PEM against Monte Carlo (Zhang et al. (2021),
Figs. 19-23).

PEM: mu +- 3 sigma for the Gaussian factors (OL, FAY), the quantiles F^-1(Phi(-3)) and
F^-1(Phi(3)) of the ratio distribution for DR: a band holding 1 - 2 Phi(-3) = 99.73 % of the
values at every step. Monte Carlo: the minimum and maximum over the histories at each step and
the mean +- 3 sigma across histories.

The fraction of Monte Carlo values outside the PEM band estimates 2 Phi(-3) = 0.27 %. Its
standard error is taken across histories (fraction per history, independent across histories;
docs/statistics.md, section 2), not from the pooled count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import special

__all__ = ["Envelope", "three_sigma_envelope", "THREE_SIGMA_OUTSIDE"]

#: Probability outside the three-sigma band, 2 Phi(-3).
THREE_SIGMA_OUTSIDE = float(2 * special.ndtr(-3.0))


@dataclass(frozen=True)
class Envelope:
    """PEM band and Monte Carlo statistics of one factor series over time (SI units)."""

    time: np.ndarray
    pem_mean: np.ndarray
    pem_lower: np.ndarray
    pem_upper: np.ndarray
    mc_min: np.ndarray
    mc_max: np.ndarray
    mc_mean: np.ndarray
    mc_std: np.ndarray
    outside_fraction: float  # of the MC values in the window
    outside_stderr: float  # across histories
    window: np.ndarray  # bool mask of the steps counted

    @property
    def expected_outside(self) -> float:
        return THREE_SIGMA_OUTSIDE

    def to_dataframe(self):
        return pd.DataFrame({
            "time": self.time, "pem_mean": self.pem_mean, "pem_lower": self.pem_lower,
            "pem_upper": self.pem_upper, "mc_min": self.mc_min, "mc_max": self.mc_max,
            "mc_mean": self.mc_mean, "mc_lower": self.mc_mean - 3 * self.mc_std,
            "mc_upper": self.mc_mean + 3 * self.mc_std, "in_window": self.window,
        })


def three_sigma_envelope(time, pem_mean, pem_quantiles, samples, window=None) -> Envelope:
    """Envelope of one series.

    time (n_t,); pem_mean (n_t,) the PEM mean of the factor (for DR the ratio of means);
    pem_quantiles (2, n_t): the values at Phi(-3) and Phi(3); samples (n_samples, n_t) the
    Monte Carlo values; window (n_t,) bool: steps that count towards the outside fraction
    (default all).
    """
    samples = np.asarray(samples, float)
    lo, hi = np.asarray(pem_quantiles[0]), np.asarray(pem_quantiles[1])
    window = np.ones(len(time), bool) if window is None else np.asarray(window, bool)
    out = (samples < lo) | (samples > hi)
    per_history = out[:, window].mean(axis=1)
    n = len(per_history)
    return Envelope(
        time=np.asarray(time), pem_mean=np.asarray(pem_mean), pem_lower=lo, pem_upper=hi,
        mc_min=samples.min(axis=0), mc_max=samples.max(axis=0), mc_mean=samples.mean(axis=0),
        mc_std=samples.std(axis=0, ddof=1) if n > 1 else np.zeros(len(time)),
        outside_fraction=float(per_history.mean()),
        outside_stderr=float(per_history.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
        window=window,
    )

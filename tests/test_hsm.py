"""Harmonic-superposition irregularity samples (montecarlo/hsm.py)."""

import subprocess
import sys

import numpy as np
import pytest
from scipy import signal, stats

from montecarlo.hsm import HarmonicSuperposition, sample_rng
from pem.case import load_case
from pem.spectra import IRREGULARITY_TYPES, TBT3352, FrequencyGrid, frequency_grid, track_spectra


@pytest.fixture(scope="module")
def gen():
    case = load_case("paper")
    return HarmonicSuperposition(frequency_grid(case), track_spectra(case, roll=False))


def test_same_seed_same_sample_whatever_the_order(gen):
    a = gen.sample(7, 3)
    for k in range(5):  # drawing other samples first changes nothing
        gen.sample(7, k)
    b = gen.sample(7, 3)
    assert np.array_equal(a.phase, b.phase)
    assert not np.array_equal(gen.sample(7, 4).phase, a.phase)
    assert not np.array_equal(gen.sample(8, 3).phase, a.phase)
    r1, r2 = sample_rng(7, 3).uniform(size=4), sample_rng(7, 3).uniform(size=4)
    assert np.array_equal(r1, r2)


def _ensemble(gen, M, x=(0.0, 37.3)):
    return np.stack([gen.sample(11, k)(np.array(x)) for k in range(M)])  # (M, 3, len(x))


def test_ensemble_variance_equals_grid_variance(gen):
    """Across M independent samples the variance at a point is sum S dn. Gate: +-4.5 standard
    errors of a sample variance, sqrt(2/(M-1)) relative (false alarm ~1e-5 per check); a 10 %
    error in sigma (21 % in variance) exceeds it (power check)."""
    M = 3000
    r = _ensemble(gen, M)
    target = gen.variance()
    band = 4.5 * np.sqrt(2 / (M - 1))
    s2 = r.var(axis=0, ddof=1)  # (3, n_x)
    ratio = s2 / target[:, None]
    assert np.all(np.abs(ratio - 1) < band), ratio
    assert np.all(np.abs(ratio / 1.1**2 - 1) > band)  # the same gate rejects a 10 % sigma error


def test_gaussian_marginals(gen):
    """KS test of the standardised ensemble at a point against N(0, 1) (fixed seed, p > 0.001).

    This checks the shape; the scale is gated (with its power check) by the variance test above:
    a 10 % scale error moves the KS distance by only ~0.022, below the KS resolution at this M.
    """
    M = 5000
    r = _ensemble(gen, M, x=(12.5,))[:, :, 0] / np.sqrt(gen.variance())
    for t in range(3):
        assert stats.kstest(r[:, t], "norm").pvalue > 1e-3, IRREGULARITY_TYPES[t]


@pytest.mark.slow
def test_welch_psd_of_a_long_sample_matches_the_spectrum():
    """One long profile sample (random offsets on an 8x denser grid): Welch PSD averaged in
    bands of 20 % in n against S(n). Gate per band: 4 / sqrt(K m), K the effective number of
    averaged segments and m the Welch bins in the band (chi-square spread of the estimate)."""
    base = FrequencyGrid.make(1 / 80, 1.0, 200, "log").refined(8)
    S = TBT3352["profile"]
    gen = HarmonicSuperposition(base, {t: TBT3352[t] for t in IRREGULARITY_TYPES}, random_offsets=True)
    dx, L = 0.05, 4000.0
    x = np.arange(0, L, dx)
    sample = gen.sample(5, 0)
    r = np.concatenate([sample(x[i:i + 8000])[0] for i in range(0, len(x), 8000)])
    nper = 4096
    f, P = signal.welch(r, fs=1 / dx, nperseg=nper, noverlap=nper // 2, window="hann")
    K = 2 * len(x) / nper / 1.9  # Hann with 50 % overlap: ~1.9 overlapping segments per independent one
    edges = np.geomspace(0.03, 0.8, 18)
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (f >= lo) & (f < hi)
        est, tgt = P[m].mean(), S(f[m]).mean()
        tol = 4 / np.sqrt(K * m.sum())
        assert abs(est / tgt - 1) < tol, (lo, hi, est / tgt, tol)
    # power check on the pooled band 0.1-0.8 1/m (about 140 Welch bins): its power is within
    # the gate, and the same gate rejects a spectrum 21 % high (a 10 % error in sigma)
    m = (f >= 0.1) & (f < 0.8)
    est, tgt = np.trapezoid(P[m], f[m]), np.trapezoid(S(f[m]), f[m])
    tol = 4 / np.sqrt(K * m.sum())
    assert abs(est / tgt - 1) < tol
    assert abs(est / (1.21 * tgt) - 1) > tol


@pytest.mark.slow
def test_irregularity_command(tmp_path):
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "irregularity", "--case", "paper",
                        "--length", "2000", "--seed", "4", "--out", str(tmp_path / "i")],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    import pandas as pd

    df = pd.read_csv(tmp_path / "i" / "irregularity.csv")
    assert list(df.columns) == ["x", "profile", "alignment", "cross_level"]
    assert df.x.iloc[-1] == pytest.approx(2000.0)
    # metres: rms of a 2 km sample is of the order of the grid's rms (1-80 m band)
    sd = TBT3352["profile"].variance(1 / 80, 1.0) ** 0.5
    assert 0.5 * sd < df.profile.std() < 1.5 * sd

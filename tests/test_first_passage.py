"""First passage and maximum distributions (reliability.first_passage) against closed forms,
direct quadrature and seeded Monte Carlo simulation.

Statistical comparisons use a band of Z = 4 standard errors (two-sided false-alarm rate 6e-5 per
comparison for a correct formula; the seeds are fixed, so every run is identical).  Each one comes
with a power check: the same comparison with a deliberate 10 % error in σ must fall outside the
band.  Monte Carlo "truth" is exact for the simulated process: Gaussian spectral representation
with Gaussian (Rayleigh-amplitude, random-phase) coefficients, whose formulas use the discrete
spectral moments, and the exact discretisation of an oscillator driven by white noise.
"""

import numpy as np
import pytest
from scipy import integrate, linalg, stats

from reliability.first_passage import (
    bandwidth_factor,
    crossing_rate,
    downcrossing_rate,
    first_passage_probability,
    maximum_cdf,
    maximum_quantile,
    rate_correlation,
    upcrossing_rate,
)
from reliability.empirical import empirical_maximum_cdf, empirical_quantile_ci
from reliability.roots import gumbel_gap, increasing_root

Z = 4.0          # width of every Monte Carlo band, in standard errors
N_PATHS = 4000   # Monte Carlo histories per process: binomial se <= 0.008 for any P_f
DT = 1 / 64      # s; ω dt <= 0.1 rad at the highest frequency of every simulated process


# --------------------------------------------------------------------------------------------
# simulation helpers
# --------------------------------------------------------------------------------------------

def _lowpass(rng, n_paths, n_freq=128, omega_c=2 * np.pi, n_time=8192, batch=500):
    """Ideal low-pass Gaussian noise of unit variance, sum of n_freq cosines on ω_k = kΔω.

    X(t) = Σ_k a_k cos ω_k t + b_k sin ω_k t with a_k, b_k ~ N(0, 1/n_freq) i.i.d. (random phase
    and Rayleigh amplitude: exactly Gaussian and stationary; equal amplitudes would be Gaussian
    only as n_freq -> ∞, and bias a 3σ tail by about −1.9/n_freq).  Evaluated by FFT on one
    period T0 = 2π/Δω = 128 s with dt = T0/n_time = 1/64 s.  Yields (t, X, Ẋ) batches.
    """
    dw = omega_c / n_freq
    w = dw * np.arange(1, n_freq + 1)
    t = np.arange(n_time) * (2 * np.pi / dw) / n_time
    for start in range(0, n_paths, batch):
        m = min(batch, n_paths - start)
        a, b = rng.normal(scale=np.sqrt(1 / n_freq), size=(2, m, n_freq))
        c = np.zeros((m, n_time // 2 + 1), complex)
        c[:, 1:n_freq + 1] = (a - 1j * b) * n_time / 2
        x = np.fft.irfft(c, n=n_time, axis=1)
        c[:, 1:n_freq + 1] *= 1j * w
        yield t, x, np.fft.irfft(c, n=n_time, axis=1)


def _lowpass_moments(n_freq=128, omega_c=2 * np.pi):
    """λ0, λ1, λ2 of the discrete spectrum simulated by _lowpass."""
    w = omega_c / n_freq * np.arange(1, n_freq + 1)
    return [np.sum(w**k) / n_freq for k in range(3)]


def _sdof(zeta, omega, dt):
    """Exact discretisation of ẍ + 2ζωẋ + ω²x = w(t) (white noise scaled to σx = 1 stationary).

    z_{k+1} = Φ z_k + e_k, Φ = expm(A dt), e_k ~ N(0, Q), Q = P∞ − Φ P∞ Φᵀ, P∞ = diag(1, ω²)
    (the stationary covariance: σẋ² = ω² σx² for white-noise input).  Exact in distribution at
    the grid points, with no time-step error.
    """
    a = np.array([[0.0, 1.0], [-omega**2, -2 * zeta * omega]])
    phi = linalg.expm(a * dt)
    p_inf = np.diag([1.0, omega**2])
    return phi, p_inf - phi @ p_inf @ phi.T, p_inf


def _simulate_sdof(rng, n_paths, n_steps, phi, q, p0):
    l0 = np.linalg.cholesky(p0) if p0.any() else np.zeros((2, 2))
    lq = np.linalg.cholesky(q)
    z = l0 @ rng.normal(size=(2, n_paths))
    x = np.empty((n_paths, n_steps + 1))
    x[:, 0] = z[0]
    for k in range(n_steps):
        z = phi @ z + lq @ rng.normal(size=(2, n_paths))
        x[:, k + 1] = z[0]
    return x


def _sdof_moments(zeta, omega):
    """λ0, λ1, λ2 of the one-sided displacement spectrum G = 2 S0 |H|², S0 = 2ζω³/π (σx = 1)."""
    s0 = 2 * zeta * omega**3 / np.pi

    def g(w, k):
        return w**k * 2 * s0 / ((omega**2 - w**2) ** 2 + (2 * zeta * omega * w) ** 2)

    return [integrate.quad(g, 0, 2 * omega, args=(k,), points=[omega], limit=500, epsabs=0,
                           epsrel=1e-11)[0]
            + integrate.quad(g, 2 * omega, np.inf, args=(k,), limit=500, epsabs=0,
                             epsrel=1e-11)[0]
            for k in range(3)]


def _sample_max(x):
    """Maximum along the last axis, refined by a parabola through the largest sample and its
    neighbours: the error falls from O((ω dt)²) ≈ 1e-3 σ to O((ω dt)⁴), far below the MC band."""
    j = np.argmax(x, axis=-1)[..., None]
    n = x.shape[-1]
    y0 = np.take_along_axis(x, j, -1)[..., 0]
    ym = np.take_along_axis(x, np.clip(j - 1, 0, n - 1), -1)[..., 0]
    yp = np.take_along_axis(x, np.clip(j + 1, 0, n - 1), -1)[..., 0]
    den = 2 * y0 - ym - yp
    inner = (j[..., 0] > 0) & (j[..., 0] < n - 1) & (den > 0)
    return np.where(inner, y0 + (yp - ym) ** 2 / (8 * np.where(inner, den, 1.0)), y0)


def _z(p_est, p_mc, n=N_PATHS):
    """Binomial z-score of an estimate against an MC proportion."""
    return (p_est - p_mc) / np.sqrt(p_mc * (1 - p_mc) / n)


# --------------------------------------------------------------------------------------------
# Monte Carlo ensembles, simulated once per module
# --------------------------------------------------------------------------------------------

WIDE_T = 32.0  # s: ν0 T ≈ 19 zero up-crossings


@pytest.fixture(scope="module")
def wide_band():
    """Low-pass noise: up-crossings of 1.5σ over a period, maxima of X, |X| and of a modulated
    nonstationary process with a moving mean over [0, WIDE_T]."""
    rng = np.random.default_rng(20240601)
    n_win = int(round(WIDE_T / DT)) + 1
    tw = np.arange(n_win) * DT
    env = np.sin(np.pi * tw / WIDE_T) ** 2
    mean = 0.5 * np.sin(2 * np.pi * tw / WIDE_T)
    counts, mx, mabs, mod_max, mod_min = [], [], [], [], []
    for t, x, _ in _lowpass(rng, N_PATHS):
        b = 1.5
        counts.append(np.sum((x < b) & (np.roll(x, -1, axis=1) >= b), axis=1))  # periodic path
        xw = x[:, :n_win]
        mx.append(_sample_max(xw))
        mabs.append(_sample_max(np.abs(xw)))
        y = mean + env * xw
        mod_max.append(_sample_max(y))
        mod_min.append(-_sample_max(-y))
    return dict(period=t[-1] + t[1], counts=np.concatenate(counts), max=np.concatenate(mx),
                absmax=np.concatenate(mabs), mod_max=np.concatenate(mod_max),
                mod_min=np.concatenate(mod_min), time=tw, envelope=env, mean=mean)


NARROW_T = 20.0  # s: 20 cycles of a 1 Hz oscillator, ζ = 0.02 (correlation time 8 s)


@pytest.fixture(scope="module")
def narrow_band():
    zeta, omega = 0.02, 2 * np.pi
    phi, q, p_inf = _sdof(zeta, omega, DT)
    rng = np.random.default_rng(7)
    x = _simulate_sdof(rng, N_PATHS, int(round(NARROW_T / DT)), phi, q, p_inf)
    return dict(max=_sample_max(x), absmax=_sample_max(np.abs(x)),
                q=bandwidth_factor(*_sdof_moments(zeta, omega)), omega=omega)


# --------------------------------------------------------------------------------------------
# Rice's rate: closed forms and quadrature
# --------------------------------------------------------------------------------------------

def test_rice_rate_matches_stationary_closed_form_for_known_spectra():
    # SDOF-filtered white noise: quadrature moments vs the closed forms λ0 = πS0/(2ζω³) = 1,
    # λ2 = πS0/(2ζω) = ω² (quad relative accuracy 1e-11, asserted to 1e-9).
    zeta, omega = 0.05, 2 * np.pi * 3.0
    l0, l1, l2 = _sdof_moments(zeta, omega)
    np.testing.assert_allclose([l0, l2], [1.0, omega**2], rtol=1e-9)
    # ... and band-limited white noise G = 1 on [ω1, ω2]: λk = (ω2^(k+1) − ω1^(k+1))/(k+1).
    w1, w2 = 2.0, 9.0
    band = [integrate.quad(lambda w, k=k: w**k, w1, w2)[0] for k in range(3)]
    np.testing.assert_allclose(band, [(w2 ** (k + 1) - w1 ** (k + 1)) / (k + 1) for k in range(3)],
                               rtol=1e-12)
    levels = np.array([-1.0, 0.3, 1.7, 3.0, 5.0])[:, None]
    mean = 0.3
    for lam0, lam2 in ((l0, l2), (band[0], band[2])):
        sx, sv = np.sqrt(lam0), np.sqrt(lam2)
        closed = sv / sx / (2 * np.pi) * np.exp(-((levels - mean) ** 2) / (2 * lam0))
        got = upcrossing_rate(levels, mean, sx, 0.0, sv, 0.0)
        np.testing.assert_allclose(got, closed, rtol=1e-13)         # same formula, round-off only
        np.testing.assert_allclose(downcrossing_rate(levels, mean, sx, 0.0, sv, 0.0), closed,
                                   rtol=1e-13)                      # stationary: ν⁻ = ν⁺


def test_bandwidth_factor_known_values():
    # Oscillator: closed-form λ1 = σ² ω/√(1−ζ²) [1 − (2/π) arctan(ζ/√(1−ζ²))] (e.g. Lutes &
    # Sarkani 2004) against quadrature; q ≈ √(4ζ/π) for small ζ (to O(ζ)).
    zeta, omega = 0.02, 2 * np.pi
    lam = _sdof_moments(zeta, omega)
    zd = np.sqrt(1 - zeta**2)
    l1 = omega / zd * (1 - 2 / np.pi * np.arctan(zeta / zd))
    np.testing.assert_allclose(lam[1], l1, rtol=1e-9)
    q = bandwidth_factor(*lam)
    np.testing.assert_allclose(q, bandwidth_factor(1.0, l1, omega**2), rtol=1e-7)
    assert abs(q - np.sqrt(4 * zeta / np.pi)) < zeta
    # ideal low-pass white noise on [0, ωc]: q² = 1 − (ωc²/2)²/(ωc · ωc³/3) = 1/4
    np.testing.assert_allclose(bandwidth_factor(1.0, 1 / 2, 1 / 3), 0.5, rtol=1e-14)
    # pure sine (λk = ω^k σ²) has q = 0; no response (λ0 = 0) or no velocity (λ2 = 0) gives 1,
    # the end at which Vanmarcke's correction of the crossing rate is least
    np.testing.assert_allclose(bandwidth_factor([2.0, 0.0, 1.0], [2.0 * 5, 0.0, 0.0], [2.0 * 25, 0.0, 0.0]),
                               [0.0, 1.0, 1.0], atol=1e-7)


PARAMS = [  # (b, μ, σX, μ̇, σẊ, ρ): nonstationary-looking, including b below the mean
    (1.3, 0.2, 0.7, -0.4, 2.1, 0.6),
    (0.1, 0.5, 1.0, 3.0, 1.0, -0.8),
    (-0.4, 0.3, 0.5, -1.5, 4.0, 0.3),
    (2.5, -0.1, 1.2, 0.0, 0.8, -0.95),
]


@pytest.mark.parametrize("b, mu, sx, mud, sv, rho", PARAMS)
def test_crossing_rates_match_direct_integration(b, mu, sx, mud, sv, rho):
    # ν⁺ = ∫₀^∞ ẋ p(b, ẋ) dẋ and ν⁻ = ∫_{−∞}^0 (−ẋ) p(b, ẋ) dẋ with the bivariate normal density,
    # by adaptive quadrature to relative 1e-11 (asserted to 1e-9).
    cov = [[sx**2, rho * sx * sv], [rho * sx * sv, sv**2]]
    pdf = stats.multivariate_normal([mu, mud], cov).pdf
    up = integrate.quad(lambda v: v * pdf([b, v]), 0, np.inf, epsabs=0, epsrel=1e-11)[0]
    down = integrate.quad(lambda v: -v * pdf([b, v]), -np.inf, 0, epsabs=0, epsrel=1e-11)[0]
    np.testing.assert_allclose(upcrossing_rate(b, mu, sx, mud, sv, rho), up, rtol=1e-9)
    np.testing.assert_allclose(downcrossing_rate(b, mu, sx, mud, sv, rho), down, rtol=1e-9)
    # two-sided and asymmetric bands are sums of the one-sided rates
    lo = b - 1.0
    two = crossing_rate(abs(b), mu, sx, mud, sv, rho, two_sided=True)
    np.testing.assert_allclose(two, upcrossing_rate(abs(b), mu, sx, mud, sv, rho)
                               + downcrossing_rate(-abs(b), mu, sx, mud, sv, rho), rtol=1e-14)
    band = crossing_rate(None, mu, sx, mud, sv, rho, lower=lo, upper=b)
    np.testing.assert_allclose(band, up + downcrossing_rate(lo, mu, sx, mud, sv, rho), rtol=1e-9)
    np.testing.assert_allclose(crossing_rate(b, mu, sx, mud, sv, rho), up, rtol=1e-9)


def test_rates_limits_and_broadcasting():
    # |ρ| = 1 (s = 0): ν⁺ = φ(u)/σ · max(μ̇ + ρσẊu, 0), the limit of the general formula
    b, mu, sx, mud, sv = 1.0, 0.2, 0.8, 0.3, 2.0
    u = (b - mu) / sx
    exact = stats.norm.pdf(u) / sx * max(mud + sv * u, 0.0)
    np.testing.assert_allclose(upcrossing_rate(b, mu, sx, mud, sv, 1.0), exact, rtol=1e-14)
    np.testing.assert_allclose(upcrossing_rate(b, mu, sx, mud, sv, 1 - 1e-12), exact, rtol=1e-5)
    # σX = 0 (at rest) and infinite barriers give 0, never NaN
    assert upcrossing_rate(b, mu, 0.0, mud, sv, 0.0) == 0.0
    assert upcrossing_rate(np.inf, mu, sx, mud, sv, 0.5) == 0.0
    assert downcrossing_rate(-np.inf, mu, sx, mud, sv, 0.5) == 0.0
    # levels (n, 1) against statistics (n_time,) -> (n, n_time)
    t = np.linspace(0, 1, 7)
    got = upcrossing_rate(np.array([1.0, 2.0])[:, None], 0.0, 1 + t, 0.0, 2.0, 0.0)
    assert got.shape == (2, 7)


def test_expected_upcrossings_from_simulation(wide_band):
    # Mean number of up-crossings of 1.5σ over one period (T0 = 128 s) of 4000 Gaussian paths
    # vs Rice × T0 (discrete moments).  Band: Z × (sample sd of the counts)/√n, ≈ 0.8 % of the
    # mean.  Counting sign changes at dt = 1/64 s misses crossing pairs within one step: a bias of
    # O((ω dt)²) in relative terms, < 0.1 %, well inside the band.
    l0, _, l2 = _lowpass_moments()
    counts = wide_band["counts"]
    se = counts.std(ddof=1) / np.sqrt(counts.size)

    def z(sigma_error):
        rate = upcrossing_rate(1.5, 0.0, np.sqrt(l0) * sigma_error, 0.0, np.sqrt(l2), 0.0)
        return (counts.mean() - rate * wide_band["period"]) / se

    assert abs(z(1.0)) < Z, z(1.0)          # measured: z = −1.2 (24.06 vs 24.13 crossings)
    assert abs(z(1.1)) > Z, z(1.1)          # power: σX 10 % too large, rate +10 %: z = −44


# --------------------------------------------------------------------------------------------
# first passage against Monte Carlo
# --------------------------------------------------------------------------------------------

def test_poisson_first_passage_wide_band(wide_band):
    # Low-pass noise (q = 0.5) over 32 s: Poisson within the MC binomial band for barriers with
    # P_f between 4 % and 35 %, one- and two-sided.  Power: σX 10 % too large fails every time.
    l0, _, l2 = _lowpass_moments()
    t = np.linspace(0.0, WIDE_T, 201)   # ν is constant: the trapezoid rule is exact
    levels = np.array([3.0, 3.5])
    for two_sided, maxima in ((False, wide_band["max"]), (True, wide_band["absmax"])):
        p_mc = (maxima[:, None] > levels).mean(axis=0)
        for err in (1.0, 1.1):
            p = first_passage_probability(levels, t, 0.0, np.sqrt(l0) * err, 0.0, np.sqrt(l2), 0.0,
                                          two_sided=two_sided)
            z = _z(p, p_mc)
            if err == 1.0:   # measured z: one-sided −0.3, 0.6; two-sided 1.4, 1.9 (err 1.1: > 21)
                assert (np.abs(z) < Z).all(), (two_sided, p, p_mc)
            else:
                assert (np.abs(z) > Z).all(), (two_sided, p, p_mc)


def test_narrow_band_poisson_conservative_vanmarcke_closer(narrow_band):
    # SDOF, ζ = 0.02 (q = 0.158), stationary start, 20 cycles.  Clumped crossings make Poisson
    # strongly conservative; Vanmarcke's correction is much closer but still conservative for
    # this (short, stationary-start) case: measured at u = 3 one-sided MC 0.102, Vanmarcke 0.128,
    # Poisson 0.200; two-sided MC 0.130, Vanmarcke 0.150, Poisson 0.361 (Vanmarcke/MC = 1.01–1.28
    # over u = 2.5–3.5).  Asserted: Poisson above the MC band, Vanmarcke closer to MC than
    # Poisson, and Vanmarcke inside [MC − Z se, 1.35 MC + Z se] (its known conservatism, <= 28 %
    # measured).  Power: a 10 % error in σ either way moves Vanmarcke out of that window (e.g.
    # u = 3 one-sided: 0.054 and 0.231 against the window [0.082, 0.156]).
    t = np.linspace(0.0, NARROW_T, 401)
    sv = narrow_band["omega"]
    for two_sided, maxima in ((False, narrow_band["max"]), (True, narrow_band["absmax"])):
        for level in (2.5, 3.0, 3.5):
            p_mc = np.mean(maxima > level)
            se = np.sqrt(p_mc * (1 - p_mc) / maxima.size)

            def est(method, err=1.0):
                return first_passage_probability(level, t, 0.0, err, 0.0, sv, 0.0,
                                                 two_sided=two_sided, method=method,
                                                 bandwidth=narrow_band["q"])

            poisson, vanmarcke = est("poisson"), est("vanmarcke")
            assert poisson > p_mc + Z * se, (two_sided, level, poisson, p_mc)
            assert abs(vanmarcke - p_mc) < abs(poisson - p_mc)
            assert p_mc - Z * se < vanmarcke < 1.35 * p_mc + Z * se, (two_sided, level, vanmarcke)
            for err in (0.9, 1.1):
                wrong = est("vanmarcke", err)
                assert not (p_mc - Z * se < wrong < 1.35 * p_mc + Z * se), (two_sided, level, err)
            # the empirical exponent 1.2 beats the theoretical q_e = q here
            plain = first_passage_probability(level, t, 0.0, 1.0, 0.0, sv, 0.0,
                                              two_sided=two_sided, method="vanmarcke",
                                              bandwidth=narrow_band["q"], bandwidth_exponent=1.0)
            assert abs(vanmarcke - p_mc) < abs(plain - p_mc)


def test_nonstationary_modulated_process(wide_band):
    # X(t) = μ(t) + a(t) Y(t), a = sin²(πt/T), μ = 0.5 sin(2πt/T), Y low-pass noise, σY = 1:
    # σX = a, σẊ² = ȧ² + a² λ2, cov(X, Ẋ) = a ȧ (Y ⟂ Ẏ), μ̇ = π/T cos(2πt/T) — closed forms,
    # with ρ -> ±1 and σX -> 0 at both ends.  Poisson (wide band) within the MC band for one-sided
    # barriers and asymmetric bands; a 10 % error in σ is detected.
    l0, _, l2 = _lowpass_moments()
    t, a = wide_band["time"], wide_band["envelope"]
    a_dot = np.pi / WIDE_T * np.sin(2 * np.pi * t / WIDE_T)
    mean = wide_band["mean"]
    mean_rate = np.pi / WIDE_T * np.cos(2 * np.pi * t / WIDE_T)
    sx = a * np.sqrt(l0)
    sv = np.sqrt(a_dot**2 * l0 + a**2 * l2)
    rho = rate_correlation(a * a_dot * l0, sx, sv)
    mx, mn = wide_band["mod_max"], wide_band["mod_min"]
    cases = [(dict(barrier=2.5), mx > 2.5),                     # measured P_f 0.19, z = 0.4
             (dict(barrier=3.0), mx > 3.0),                     # 0.044, z = −0.03
             (dict(barrier=None, lower=-2.0, upper=2.5), (mx > 2.5) | (mn < -2.0)),   # 0.62, 0.8
             (dict(barrier=None, lower=-2.5, upper=3.0), (mx > 3.0) | (mn < -2.5))]   # 0.21, 1.6
    # σ 10 % too large: z = 14 to 21
    for kw, hit in cases:
        p_mc = hit.mean()
        barrier = kw.pop("barrier")
        good = first_passage_probability(barrier, t, mean, sx, mean_rate, sv, rho, **kw)
        wrong = first_passage_probability(barrier, t, mean, 1.1 * sx, mean_rate, sv, rho, **kw)
        assert abs(_z(good, p_mc)) < Z, (kw, good, p_mc)
        assert abs(_z(wrong, p_mc)) > Z, (kw, wrong, p_mc)


def test_sdof_from_rest_lyapunov():
    # Oscillator ζ = 0.05, 1 Hz, starting at rest under stationary white noise: σX(t), σẊ(t),
    # cov(X, Ẋ)(t) from the exact discrete Lyapunov recursion P_{k+1} = Φ P_k Φᵀ + Q (exact at the
    # grid points).  Measured: Poisson conservative (one-sided u = 2.5: 0.263 vs MC 0.193, z = 11;
    # u = 3: 0.069 vs 0.053, z = 4.5; two-sided z = 28, 13), Vanmarcke with the stationary
    # q = 0.246 within 2 se of MC (z = 0.8, 0.1, −1.9, −1.7).  Asserted: MC variance at the end in
    # its χ² band (z = 1.2), Poisson above the MC band, Vanmarcke inside it; σ 10 % too large
    # fails (z >= 13).
    zeta, omega, t_end = 0.05, 2 * np.pi, 10.0
    phi, q, _ = _sdof(zeta, omega, DT)
    n = int(round(t_end / DT))
    cov = np.empty((n + 1, 2, 2))
    cov[0] = 0.0
    for k in range(n):
        cov[k + 1] = phi @ cov[k] @ phi.T + q
    t = DT * np.arange(n + 1)
    sx, sv = np.sqrt(cov[:, 0, 0]), np.sqrt(cov[:, 1, 1])
    rho = rate_correlation(cov[:, 0, 1], sx, sv)
    x = _simulate_sdof(np.random.default_rng(11), N_PATHS, n, phi, q, np.zeros((2, 2)))
    # (n−1) s²/σ² ~ χ²_{n−1}: z ≈ (s²/σ² − 1)/√(2/n)
    assert abs((x[:, -1].var(ddof=1) / sx[-1] ** 2 - 1) / np.sqrt(2 / N_PATHS)) < Z
    q_band = bandwidth_factor(*_sdof_moments(zeta, omega))
    maxima = {False: _sample_max(x), True: _sample_max(np.abs(x))}
    for two_sided in (False, True):
        for level in (2.5, 3.0):
            p_mc = np.mean(maxima[two_sided] > level)

            def est(method, err=1.0):
                return first_passage_probability(level, t, 0.0, err * sx, 0.0, sv, rho,
                                                 two_sided=two_sided, method=method,
                                                 bandwidth=q_band)

            assert _z(est("poisson"), p_mc) > Z, (two_sided, level)
            assert abs(_z(est("vanmarcke"), p_mc)) < Z, (two_sided, level, est("vanmarcke"), p_mc)
            assert abs(_z(est("vanmarcke", 1.1), p_mc)) > Z


def test_first_passage_edge_cases():
    t = np.linspace(0.0, 10.0, 101)
    # deterministic process (σ ≡ 0): exceedance iff the mean path exceeds the barrier (P.3)
    mean = np.sin(t)
    p = first_passage_probability([0.5, 1.5], t, mean, 0.0, np.cos(t), 0.0, 0.0)
    np.testing.assert_array_equal(p, [1.0, 0.0])
    # starting outside: P_f >= P(X(t0) > b); stationary Poisson closed form
    p = first_passage_probability(1.0, t, 0.0, 1.0, 0.0, 2.0, 0.0)
    closed = 1 - stats.norm.cdf(1.0) * np.exp(-10.0 * 2.0 / (2 * np.pi) * np.exp(-0.5))
    np.testing.assert_allclose(p, closed, rtol=1e-13)
    # Vanmarcke with q = 1 and a high barrier has the Poisson hazard (f = 1 + O(e^{−u²/2}));
    # starting at rest (σ(t0) = 0) both start inside with probability 1
    rest = np.where(t > 0, 1.0, 0.0)
    pv = first_passage_probability(5.0, t, 0.0, rest, 0.0, 2.0, 0.0, method="vanmarcke",
                                   bandwidth=1.0)
    pp = first_passage_probability(5.0, t, 0.0, rest, 0.0, 2.0, 0.0)
    assert abs(pv / pp - 1) < 1e-5
    # shapes: barriers (3,) with statistics (n_time,) -> (3,); outputs (2, n_time) -> (2,)
    assert first_passage_probability([1.0, 2.0, 3.0], t, 0, 1, 0, 1, 0).shape == (3,)
    sx = np.stack([np.ones_like(t), 2 * np.ones_like(t)])
    assert first_passage_probability(3.0, t, 0.0, sx, 0.0, 1.0, 0.0).shape == (2,)
    # P_f decreases with the barrier above the mean, to 0
    levels = np.linspace(0.0, 12.0, 121)
    p = first_passage_probability(levels, t, 0.3 * np.sin(t), 1 + 0.5 * np.sin(t) ** 2,
                                  0.3 * np.cos(t), 2.0, 0.1)
    assert (np.diff(p) <= 0).all() and p[-1] < 1e-10


# --------------------------------------------------------------------------------------------
# maximum distribution and quantiles
# --------------------------------------------------------------------------------------------

def test_maximum_quantile_inverts_maximum_cdf():
    t = np.linspace(0.0, 5.0, 251)
    shape = np.array([[1.0], [2.0], [0.5]])                       # three outputs at once
    env = np.sin(np.pi * t / 5.0) ** 2
    mean = shape * 0.2 * np.sin(2 * np.pi * t / 5.0)
    sx = shape * env
    sv = np.sqrt((np.pi / 5.0 * np.sin(2 * np.pi * t / 5.0)) ** 2 + (8.0 * env) ** 2) * shape
    rho = rate_correlation(shape**2 * env * np.pi / 5.0 * np.sin(2 * np.pi * t / 5.0), sx, sv)
    mean_rate = shape * 0.2 * 2 * np.pi / 5.0 * np.cos(2 * np.pi * t / 5.0)
    p = np.array([0.5, 0.9, 0.9985])[:, None]                     # (3, 1) x outputs (3,) -> (3, 3)
    for kw in (dict(), dict(two_sided=True), dict(method="vanmarcke", bandwidth=0.3),
               dict(two_sided=True, method="vanmarcke", bandwidth=0.3)):
        y = maximum_quantile(p, t, mean, sx, mean_rate, sv, rho, **kw)
        assert y.shape == (3, 3)
        cdf = maximum_cdf(y, t, mean, sx, mean_rate, sv, rho, **kw)
        # root to 1e-10 σ: |ΔF| <= pdf · 1e-10 σ, far below 1e-9
        np.testing.assert_allclose(cdf, np.broadcast_to(p, (3, 3)), atol=1e-9)
        assert (np.diff(y, axis=0) > 0).all()                                   # increasing in p
    # stationary one-sided closed form: F(y) = Φ(y) exp(−ν0 T e^{−y²/2}) at the returned y
    y = maximum_quantile(0.9985, t, 0.0, 1.0, 0.0, 3.0, 0.0)
    np.testing.assert_allclose(stats.norm.cdf(y) * np.exp(-5.0 * 3.0 / (2 * np.pi)
                                                           * np.exp(-y**2 / 2)), 0.9985, atol=1e-9)


def _counted(g):
    calls = []

    def f(y):
        calls.append(1)
        return g(y)
    return f, calls


@pytest.mark.parametrize("kind", ["linear", "steep", "step", "gumbel"])
def test_increasing_root_brackets_every_root(kind):
    """Per element: g(hi) >= 0 and the root in [hi - tol, hi], for smooth, steep and step-like
    increasing functions, all at once; never more than three times bisection's evaluations, and
    at most half of them where g is smooth, as on the Gumbel scale of a maximum's CDF (the case
    it serves)."""
    a = np.array([-3.0, 0.1, 0.77, 2.5, 4.0 - 1e-9])                 # the roots
    lo, hi, tol = np.full(5, -5.0), np.full(5, 4.0), 1e-8
    funcs = {
        "linear": lambda y: 2.0 * (y - a),
        "steep": lambda y: np.tanh(1e3 * (y - a)),
        "step": lambda y: np.where(y >= a, 1.0, -1.0),
        # P(max <= y) = exp(-N exp(-y^2/2)), the stationary Poisson form on y > 0, at p = 0.9985
        "gumbel": lambda y: gumbel_gap(np.exp(-N * np.exp(-0.5 * y**2)), 0.9985),
    }
    if kind == "gumbel":  # roots 1 .. 5 on the bracket [0.5, 6]
        a = np.arange(1.0, 6.0)
        N = -np.log(0.9985) * np.exp(0.5 * a**2)
        lo, hi = np.full(5, 0.5), np.full(5, 6.0)
    g, calls = _counted(funcs[kind])
    y = increasing_root(g, lo, hi, tol)
    assert (g(y) >= 0).all()
    assert ((y - tol <= a + 1e-12) & (a <= y + 1e-12)).all()
    bisection = np.ceil(np.log2((hi - lo).max() / tol))
    assert len(calls) - 1 <= 3 * bisection + 2
    if kind in ("linear", "gumbel"):  # superlinear: at most half of bisection's steps
        assert len(calls) - 2 <= bisection / 2, len(calls)


def test_gumbel_gap_is_zero_at_p_and_increasing():
    p = 0.9985
    c = np.array([0.0, 1e-300, 0.3, p, 0.99999, 1.0])
    g = gumbel_gap(c, p)
    assert g[3] == 0.0 and g[0] == -np.inf and g[-1] == np.inf
    assert (np.diff(g) > 0).all()


def test_maximum_quantile_against_mc_order_statistics(wide_band):
    # The Poisson 0.9 quantile of max X over 32 s lies inside the 95 % order-statistic CI of the
    # 4000 simulated maxima (CI half-width ≈ 0.03 σ), and a 10 % error in σ puts it outside.
    l0, _, l2 = _lowpass_moments()
    t = np.linspace(0.0, WIDE_T, 201)
    ci = empirical_quantile_ci(wide_band["max"], 0.9, confidence=0.95)
    for err, inside in ((1.0, True), (1.1, False)):
        y = maximum_quantile(0.9, t, 0.0, err * np.sqrt(l0), 0.0, np.sqrt(l2), 0.0)
        assert (ci.lower <= y <= ci.upper) == inside, (err, y, ci)
    # the empirical CDF's Clopper–Pearson band covers the Poisson max-CDF at levels 3.0, 3.5
    levels = np.array([3.0, 3.5])
    band = empirical_maximum_cdf(wide_band["max"], levels)
    f = maximum_cdf(levels, t, 0.0, np.sqrt(l0), 0.0, np.sqrt(l2), 0.0)
    assert ((band.lower <= f) & (f <= band.upper)).all(), (band, f)


# --------------------------------------------------------------------------------------------
# empirical bands: coverage experiments
# --------------------------------------------------------------------------------------------

def _coverage_band(c_exact, reps):
    return Z * np.sqrt(c_exact * (1 - c_exact) / reps)


def test_clopper_pearson_coverage():
    # 400 samples of n = 2000 standard normals; CDF at y = 1.5 (F = 0.933).  The exact coverage
    # Σ_k Bin(k; n, F) 1[F ∈ CI(k)] is >= 0.95 (Clopper–Pearson is conservative) and the
    # experiment matches it within Z binomial se (±0.041 at 400 repetitions; measured exact 0.956,
    # experiment 0.958).  Power: the F of a σ 10 % too large (0.914, 3.5 se away) is covered in
    # 12 % of the repetitions.
    n, reps, y = 2000, 400, 1.5
    x = np.random.default_rng(5).normal(size=(n, reps))
    band = empirical_maximum_cdf(x, y, confidence=0.95)
    assert band.cdf.shape == (reps,)
    f_true = stats.norm.cdf(y)
    k = np.arange(n + 1)
    # exact coverage, with the function's own CI(k) for every count k
    lo_k, hi_k = _cp_limits(n, 0.95)
    c_exact = np.sum(stats.binom.pmf(k, n, f_true) * ((lo_k <= f_true) & (f_true <= hi_k)))
    assert c_exact >= 0.95
    covered = (band.lower <= f_true) & (f_true <= band.upper)
    assert abs(covered.mean() - c_exact) < _coverage_band(c_exact, reps), (covered.mean(), c_exact)
    f_wrong = stats.norm.cdf(y / 1.1)
    wrong = ((band.lower <= f_wrong) & (f_wrong <= band.upper)).mean()
    assert wrong < c_exact - _coverage_band(c_exact, reps), wrong


def _cp_limits(n, confidence):
    """The function's Clopper–Pearson limits for every count k = 0..n (one sample per k)."""
    x = np.where(np.arange(n)[:, None] < np.arange(n + 1)[None, :], 0.0, 1.0)  # column k: k zeros
    b = empirical_maximum_cdf(x, 0.5, confidence=confidence)
    return b.lower, b.upper


def test_dkw_simultaneous_coverage():
    # The DKW band must cover the whole CDF with probability >= 0.95; its sup over a fine level
    # grid (a slight under-estimate of the sup, i.e. coverage slightly over-estimated, by
    # O(grid step · pdf) = 2.5e-3 in F against ε = 0.030) is checked in 400 repetitions of
    # n = 2000: coverage >= 0.95 − Z se (measured 0.950: DKW–Massart is nearly exact for large n).
    # Power: the CDF of σ 10 % too large is covered in 33 % of the repetitions.
    n, reps = 2000, 400
    x = np.random.default_rng(6).normal(size=(n, reps))
    levels = np.linspace(-4.0, 4.0, 801)
    band = empirical_maximum_cdf(x, levels, band="simultaneous")
    assert band.cdf.shape == (801, reps)
    eps = np.sqrt(np.log(2 / 0.05) / (2 * n))
    np.testing.assert_allclose((band.upper - band.cdf)[band.upper < 1], eps, rtol=1e-12)
    f = stats.norm.cdf(levels)[:, None]
    coverage = ((band.lower <= f) & (f <= band.upper)).all(axis=0).mean()
    assert coverage >= 0.95 - _coverage_band(0.95, reps), coverage
    f_wrong = stats.norm.cdf(levels / 1.1)[:, None]
    wrong = ((band.lower <= f_wrong) & (f_wrong <= band.upper)).all(axis=0).mean()
    assert wrong < 0.95 - _coverage_band(0.95, reps), wrong


def test_quantile_ci_coverage():
    # Order-statistic CI of the 0.9 quantile, n = 2000, 400 repetitions.  From the returned limits
    # the ranks (r, s) are recovered; the exact coverage B(s−1) − B(r−1) must be >= 0.95 with each
    # tail <= 0.025, and the experiment must match it within Z binomial se.  Power: the quantile of
    # σ 10 % too large (1.41 vs 1.28, CI half-width ≈ 0.08) is covered far less often.  Measured:
    # ranks (1773, 1827), exact coverage 0.956, experiment 0.965, wrong quantile 0.095.
    n, reps, p = 2000, 400, 0.9
    x = np.random.default_rng(8).normal(size=(n, reps))
    ci = empirical_quantile_ci(x, p)
    xs = np.sort(x, axis=0)
    r = int(np.flatnonzero(xs[:, 0] == ci.lower[0])[0]) + 1
    s = int(np.flatnonzero(xs[:, 0] == ci.upper[0])[0]) + 1
    assert ci.estimate[0] == xs[int(np.ceil(n * p)) - 1, 0]
    b = stats.binom(n, p).cdf
    assert b(r - 1) <= 0.025 and 1 - b(s - 1) <= 0.025
    c_exact = b(s - 1) - b(r - 1)
    assert c_exact >= 0.95
    xi = stats.norm.ppf(p)
    covered = ((ci.lower <= xi) & (xi < ci.upper)).mean()
    assert abs(covered - c_exact) < _coverage_band(c_exact, reps), (covered, c_exact)
    xi_wrong = 1.1 * xi
    wrong = ((ci.lower <= xi_wrong) & (xi_wrong < ci.upper)).mean()
    assert wrong < c_exact - _coverage_band(c_exact, reps), wrong
    # too small a sample for the 0.9985 quantile: the upper limit is +inf, not an order statistic
    small = empirical_quantile_ci(x[:100, 0], 0.9985)
    assert np.isinf(small.upper) and np.isfinite(small.lower)


# --------------------------------------------------------------------------------------------
# input validation
# --------------------------------------------------------------------------------------------

T3 = np.array([0.0, 1.0, 2.0])
ONE = np.ones(3)


@pytest.mark.parametrize("call, match", [
    (lambda: upcrossing_rate(1.0, 0.0, [1.0, -0.5, 1.0], 0.0, 1.0, 0.0), r"std = -0\.5"),
    (lambda: upcrossing_rate(1.0, 0.0, 1.0, 0.0, -2.0, 0.0), r"std_rate = -2\.0"),
    (lambda: upcrossing_rate(1.0, [0.0, np.nan], 1.0, 0.0, 1.0, 0.0), r"mean = nan"),
    (lambda: upcrossing_rate(np.nan, 0.0, 1.0, 0.0, 1.0, 0.0), r"barrier = nan"),
    (lambda: upcrossing_rate(1.0, 0.0, 1.0, 0.0, 1.0, 1.2), r"corr_rate = 1\.2"),
    (lambda: upcrossing_rate([], 0.0, 1.0, 0.0, 1.0, 0.0), r"barrier is empty"),
    (lambda: first_passage_probability(1.0, [0.0, 2.0, 1.0], 0, ONE, 0, 1, 0),
     r"time\[2\] = 1\.0 .*strictly increasing"),
    (lambda: first_passage_probability(1.0, [], 0, 1, 0, 1, 0), r"time is empty"),
    (lambda: first_passage_probability(1.0, T3, 0, np.ones(4), 0, 1, 0), r"std has shape \(4,\)"),
    (lambda: first_passage_probability(1.0, T3, 0, ONE, 0, 1, 0, method="gumbel"),
     r"method = 'gumbel'"),
    (lambda: first_passage_probability(1.0, T3, 0, ONE, 0, 1, 0, method="vanmarcke"),
     r"bandwidth = None"),
    (lambda: first_passage_probability(1.0, T3, 0, ONE, 0, 1, 0, method="vanmarcke",
                                       bandwidth=1.5), r"bandwidth = 1\.5"),
    (lambda: first_passage_probability(-1.0, T3, 0, ONE, 0, 1, 0, two_sided=True),
     r"barrier = -1\.0.*two_sided"),
    (lambda: first_passage_probability(None, T3, 0, ONE, 0, 1, 0, lower=2.0, upper=1.0),
     r"lower = 2\.0 >= upper = 1\.0"),
    (lambda: first_passage_probability([1.0, 2.0], T3, 0, np.ones((3, 3)), 0, 1, 0),
     r"barrier has shape \(2,\)"),
    (lambda: maximum_quantile(1.0, T3, 0, ONE, 0, 1, 0), r"probability = 1\.0"),
    (lambda: bandwidth_factor(-1.0, 0.0, 1.0), r"lambda0 = -1\.0"),
    (lambda: rate_correlation(0.1, -1.0, 1.0), r"std = -1\.0"),
    (lambda: empirical_maximum_cdf([1.0, np.inf], 0.5), r"sample_maxima = inf"),
    (lambda: empirical_maximum_cdf([1.0, 2.0], 0.5, confidence=95), r"confidence = 95\.0"),
    (lambda: empirical_maximum_cdf([1.0, 2.0], 0.5, band="bonferroni"), r"band = 'bonferroni'"),
    (lambda: empirical_quantile_ci([1.0, 2.0], 0.0), r"p = 0\.0"),
])
def test_bad_input_raises_value_error_naming_the_argument(call, match):
    with pytest.raises(ValueError, match=match) as info:
        call()
    assert "\n" not in str(info.value)  # one line

"""Distributions of the safety factors: the normal ratio Q/P (Hinkley 1969; Zhang et al. (2021),
Eq. (27)), its exact cdf via the bivariate normal, quantiles, and the Gaussian factors of
Eqs. (25)-(26).

References are independent of the implementation under test: adaptive quadrature (scipy quad,
double precision, epsrel stated per test) of the defining integrals, scipy's bivariate normal
(Genz's algorithm), the literal Hinkley formula, and Monte Carlo samples.
"""

from itertools import pairwise

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.special import ndtr

from reliability.distributions import (
    bivariate_normal_cdf,
    lateral_axle_force_moments,
    normal_exceedance,
    ratio_normal_cdf,
    ratio_normal_exceedance,
    ratio_normal_pdf,
    ratio_normal_ppf,
    ratio_normal_sf,
    unloading_rate_moments,
)

# (mean_num, std_num, mean_den, std_den, rho): Q and P in N or dimensionless
CASES = {
    # wheel loads of the practical regime: muP = 66 kN, muP/sP = 13.2 and 6.6
    "wheel": (1.0e3, 2.0e3, 66.0e3, 5.0e3, 0.3),
    "wheel_light": (0.5e3, 1.0e3, 66.0e3, 10.0e3, -0.45),
    # muP/sP = 3.3: heavy (Cauchy-like) tails become visible
    "low_snr": (1.0, 2.0, 10.0, 3.0, 0.5),
    # muP/sP = 1.5: bimodal (modes near -2.9 and 0.72) and heavy-tailed
    "bimodal": (2.0, 1.0, 1.5, 1.0, -0.3),
    # negative denominator mean (the ratio is invariant under (Q, P) -> (-Q, -P))
    "neg_den": (-1.0, 1.0, -2.0, 1.0, 0.4),
    # zero means: a Cauchy-type ratio, closed-form branch
    "cauchy": (0.0, 1.0, 0.0, 1.0, 0.2),
}
IDS = list(CASES)
QUAD = {"epsabs": 0.0, "epsrel": 1e-12, "limit": 400}


def _mass(lo, hi, pars):
    """quad of the pdf over (lo, hi); (value, summed error estimate).

    Split at the features of the density (0 and the ratio of the means) and at +-B, B a
    multiple of the spread; beyond B (heavy tails, up to |y| = inf) in the variable v = 1/y,
    integral of f(1/v)/v^2 dv, which is smooth through v = 0.
    """
    mq, sq, mp, sp, _ = pars
    B = 10.0 * (sq / sp + abs(mq / mp if mp else mq / sp))
    pts = sorted({lo, hi, *[b for b in (-B, 0.0, mq / mp if mp else 0.0, B) if lo < b < hi]})

    def f(y):
        return ratio_normal_pdf(y, *pars)

    def g(v):                               # v = 0 is an end point, never a quad node
        return ratio_normal_pdf(1.0 / v, *pars) / v**2

    total = err = 0.0
    for a, b in pairwise(pts):
        if b <= -B or a >= B:               # outside [-B, B]: y in (a, b) is v in (1/b, 1/a)
            v, e = integrate.quad(g, 1.0 / float(b), 1.0 / float(a), **QUAD)
        else:
            v, e = integrate.quad(f, a, b, **QUAD)
        total, err = total + v, err + e
    return total, err


def _phi2(q, p, mq, sq, mp, sp, rho):
    """Bivariate normal density of (Q, P), written out (test reference)."""
    zq, zp = (q - mq) / sq, (p - mp) / sp
    om = 1.0 - rho * rho
    quad_form = (zq * zq - 2 * rho * zq * zp + zp * zp) / om
    return np.exp(-0.5 * quad_form) / (2 * np.pi * sq * sp * np.sqrt(om))


def _hinkley_literal(x, mq, sq, mp, sp, rho):
    """Hinkley (1969) density exactly as printed in the module docstring (test reference)."""
    a = np.sqrt(x**2 / sq**2 - 2 * rho * x / (sq * sp) + 1 / sp**2)
    b = mq * x / sq**2 - rho * (mq + mp * x) / (sq * sp) + mp / sp**2
    c = mq**2 / sq**2 - 2 * rho * mq * mp / (sq * sp) + mp**2 / sp**2
    d = np.exp((b**2 - c * a**2) / (2 * (1 - rho**2) * a**2))
    u = b / (np.sqrt(1 - rho**2) * a)
    return (b * d / (np.sqrt(2 * np.pi) * sq * sp * a**3) * (ndtr(u) - ndtr(-u))
            + np.sqrt(1 - rho**2) / (np.pi * sq * sp * a**2) * np.exp(-c / (2 * (1 - rho**2))))


def _points(pars):
    """x values from the far lower tail to the far upper tail of each case (via quantiles)."""
    q = np.array([1e-9, 1e-5, 1e-2, 0.2, 0.5, 0.8, 0.99, 1 - 1e-5])
    return ratio_normal_ppf(q, *pars)


# --------------------------------------------------------------------------- bivariate normal


def test_bivariate_normal_cdf_matches_scipy_on_many_points():
    rng = np.random.default_rng(20210301)
    n = 1500
    h = rng.uniform(-7, 7, n)
    k = rng.uniform(-7, 7, n)
    r = rng.uniform(-0.999, 0.999, n)
    h[:100] = 0.0                                   # h = 0, k = 0, both, and |r| -> 1
    k[50:150] = 0.0
    r[150:300] = np.sign(r[150:300]) * (1 - 10 ** rng.uniform(-7, -3, 150))
    ours = bivariate_normal_cdf(h, k, r)
    ref = np.array([stats.multivariate_normal.cdf([a, b], mean=[0, 0], cov=[[1, c], [c, 1]])
                    for a, b, c in zip(h, k, r)])
    # scipy's 2-d case is Genz's bvnu, absolute accuracy ~1e-16 (it returns 0 below that):
    # both are double-precision algorithms, so the comparison is absolute at a few 1e-16
    assert np.max(np.abs(ours - ref)) < 1e-15


def _phi2_integrand(x, k, r):
    """Phi2(h, k; r) = integral over x < h of phi(x) Phi((k - r x)/sqrt(1 - r^2))."""
    return np.exp(-0.5 * x * x) / np.sqrt(2 * np.pi) * ndtr((k - r * x) / np.sqrt(1 - r * r))


def test_bivariate_normal_cdf_against_quadrature():
    rng = np.random.default_rng(7)
    for _ in range(60):
        h, k = rng.uniform(-8, 3, 2)
        r = rng.uniform(-0.95, 0.95)
        ref = integrate.quad(_phi2_integrand, -np.inf, h, args=(k, r),
                             epsabs=0, epsrel=1e-13, limit=200)[0]
        # Owen's formula sums terms no larger than the marginal tails Phi(-|h|), Phi(-|k|):
        # absolute error a few 1e-16 of the larger one or of the result (<= 4e-15 seen over
        # 1500 random points, owens_t's own 1e-16..1e-13 included); quad's 1e-13 on top
        scale = max(ndtr(-abs(h)), ndtr(-abs(k))) + ref
        assert abs(bivariate_normal_cdf(h, k, r) - ref) <= 1e-14 * scale


def test_bivariate_normal_cdf_special_values():
    r = np.array([-0.9, -0.3, 0.0, 0.5, 0.99])
    # Phi2(0, 0; r) = 1/4 + asin(r)/(2 pi); independence; symmetry in (h, k)
    np.testing.assert_allclose(bivariate_normal_cdf(0, 0, r), 0.25 + np.arcsin(r) / (2 * np.pi),
                               rtol=1e-15)
    np.testing.assert_allclose(bivariate_normal_cdf(-1.3, 0.7, 0.0), ndtr(-1.3) * ndtr(0.7),
                               rtol=1e-14)
    swapped = bivariate_normal_cdf(0.5, -2.0, r)
    assert bivariate_normal_cdf(-2.0, 0.5, r).tolist() == swapped.tolist()
    # infinite limits and the degenerate correlations rho = +-1
    assert bivariate_normal_cdf(-np.inf, 1.0, 0.3) == 0.0
    np.testing.assert_allclose(bivariate_normal_cdf(np.inf, 0.4, 0.3), ndtr(0.4), rtol=1e-15)
    np.testing.assert_allclose(bivariate_normal_cdf(0.2, 1.1, 1.0), ndtr(0.2), rtol=1e-15)
    np.testing.assert_allclose(bivariate_normal_cdf(1.0, 0.5, -1.0), ndtr(1.0) - ndtr(-0.5),
                               rtol=1e-15)
    assert bivariate_normal_cdf(-1.0, 0.5, -1.0) == 0.0
    # continuity as rho -> 1: Phi2(h, k; 1 - e) -> Phi(min(h, k)) with an O(sqrt(e)) gap
    gap = ndtr(-1.0) - bivariate_normal_cdf(-1.0, -1.0, 1 - 1e-12)
    assert 0 < gap < 1e-6


# --------------------------------------------------------------------------- the density


@pytest.mark.parametrize("name", IDS)
def test_pdf_integrates_to_one(name):
    pars = CASES[name]
    total, err = _mass(-np.inf, np.inf, pars)
    # quad at epsrel 1e-12 on <= 5 pieces; its own error estimate must be small too
    assert err < 1e-10
    assert abs(total - 1.0) < 1e-10


def _ratio_integrand(y, x, pars):
    return abs(y) * _phi2(x * y, y, *pars)


@pytest.mark.parametrize("name", IDS)
def test_pdf_equals_integral_of_bivariate_density(name):
    """f(x) = integral of |y| phi2(x y, y) dy over the real line."""
    pars = CASES[name]
    mq, sq, mp, sp, rho = pars
    for x in _points(pars):
        # the integrand is |y| times the density of P given W = Q - x P = 0, a normal of mean
        # m and std s (times f_W(0)); split at the kink y = 0 and at m, m +- 10 s
        sw2 = sq**2 - 2 * rho * sq * sp * x + sp**2 * x**2
        m = mp - (rho * sq * sp - x * sp**2) * (mq - x * mp) / sw2
        s = sq * sp * np.sqrt((1 - rho**2) / sw2)
        pts = sorted({m - 10 * s, m, m + 10 * s, *([0.0] if abs(m) < 10 * s else [])})
        core = sum(integrate.quad(_ratio_integrand, a, b, args=(x, pars), **QUAD)[0]
                   for a, b in pairwise(pts))
        # beyond m +- 10 s only ~1e-23 of the mass: absolute tolerance 1e-14 of the core
        wings = {"epsabs": 1e-14 * core, "epsrel": 1e-12, "limit": 400}
        low = [(-np.inf, min(0.0, pts[0]))] + ([(0.0, pts[0])] if pts[0] > 0 else [])
        high = [(max(0.0, pts[-1]), np.inf)] + ([(pts[-1], 0.0)] if pts[-1] < 0 else [])
        ref = core + sum(integrate.quad(_ratio_integrand, a, b, args=(x, pars), **wings)[0]
                         for a, b in low + high)
        # pieces of one sign, each to epsrel 1e-12: 1e-10 leaves a factor 100 of margin
        np.testing.assert_allclose(ratio_normal_pdf(x, *pars), ref, rtol=1e-10)


@pytest.mark.parametrize("name", IDS)
def test_pdf_equals_literal_hinkley_formula(name):
    pars = CASES[name]
    x = np.linspace(-3, 3, 61) * max(1.0, abs(pars[0] / pars[2] if pars[2] else 1.0))
    # the literal form subtracts b^2 - c a^2 (c/(1-rho^2) < 190 here): rounding of order
    # 1e-16 * c/(1 - rho^2) in the exponent, i.e. a few 1e-14 relative (4e-14 seen)
    np.testing.assert_allclose(ratio_normal_pdf(x, *pars), _hinkley_literal(x, *pars), rtol=1e-12)


def test_pdf_is_bimodal_for_small_den_snr_and_vanishes_at_infinity():
    pars = CASES["bimodal"]
    x = np.linspace(-10, 10, 20001)
    f = ratio_normal_pdf(x, *pars)
    peaks = x[1:-1][(f[1:-1] > f[:-2]) & (f[1:-1] > f[2:])]
    assert len(peaks) == 2 and peaks[0] < 0 < peaks[1]
    assert ratio_normal_pdf(np.inf, *pars) == 0.0 and ratio_normal_pdf(-np.inf, *pars) == 0.0
    # Cauchy-like tail: x^2 f(x) tends to a constant (1 % change from 1e3 to 1e6)
    tail = np.array([1e3, 1e6]) ** 2 * ratio_normal_pdf(np.array([1e3, 1e6]), *pars)
    assert abs(tail[0] / tail[1] - 1) < 1e-2


# --------------------------------------------------------------------------- the distribution


@pytest.mark.parametrize("name", IDS)
def test_cdf_and_sf_equal_quadrature_of_pdf(name):
    pars = CASES[name]
    x = _points(pars)                                    # ascending
    edges = np.concatenate([[-np.inf], x, [np.inf]])
    pieces = np.array([_mass(a, b, pars)[0] for a, b in pairwise(edges)])
    lower = np.cumsum(pieces)[:-1]                       # mass below each x
    upper = np.cumsum(pieces[::-1])[::-1][1:]            # mass above each x
    # each tail against its own quadrature, relatively: sums of positive pieces, each to quad
    # epsrel 1e-12 (<= 5 sub-pieces), so 1e-10 leaves a factor of 100
    np.testing.assert_allclose(ratio_normal_cdf(x, *pars), lower, rtol=1e-10)
    np.testing.assert_allclose(ratio_normal_sf(x, *pars), upper, rtol=1e-10)


@pytest.mark.parametrize("name", IDS)
def test_cdf_matches_the_bivariate_identity(name):
    """F(x) = Phi(h) + Phi(k) - 2 Phi2(h, k; r) with the public bivariate helper."""
    mq, sq, mp, sp, rho = pars = CASES[name]
    x = _points(pars)[2:-2]      # central points: the identity cancels in the tails
    sw = np.sqrt(sq**2 - 2 * rho * sq * sp * x + sp**2 * x**2)
    h, k, r = (x * mp - mq) / sw, -mp / sp, (rho * sq - x * sp) / sw
    ref = ndtr(h) + ndtr(k) - 2 * bivariate_normal_cdf(h, k, r)
    # absolute: the reference sums O(1) terms (Phi(k) = 0.5 in the Cauchy case), and
    # r = corr(W, P) -> 1 costs eps/sqrt(1 - r) in Phi2 (a few 1e-15 at q = 0.01)
    np.testing.assert_allclose(ratio_normal_cdf(x, *pars), ref, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", IDS)
def test_cdf_monotone_with_limits(name):
    pars = CASES[name]
    x = np.concatenate([-np.logspace(12, -6, 3000), [0.0], np.logspace(-6, 12, 3000)])
    F = ratio_normal_cdf(x, *pars)
    # non-decreasing up to rounding (relative 1e-15 of F)
    assert np.all(np.diff(F) >= -1e-15 * F[1:])
    assert ratio_normal_cdf(-np.inf, *pars) == 0.0 and ratio_normal_cdf(np.inf, *pars) == 1.0
    assert ratio_normal_sf(np.inf, *pars) == 0.0 and ratio_normal_sf(-np.inf, *pars) == 1.0
    # heavy tails: F(x) ~ C/|x| with C < 1 in these cases
    assert F[0] < 1e-12 and 1 - F[-1] < 1e-12
    # F and 1 - F are each rounded on their own: 2 ulp of 1
    np.testing.assert_allclose(F + ratio_normal_sf(x, *pars), 1.0, rtol=0, atol=4.5e-16)


@pytest.mark.parametrize("name", IDS)
def test_cdf_derivative_is_pdf(name):
    pars = CASES[name]
    x = _points(pars)[1:-1]
    step = 1e-5 * np.maximum(np.abs(x), 1e-3 * abs(pars[1] / pars[3]))
    fd = (ratio_normal_cdf(x + step, *pars) - ratio_normal_cdf(x - step, *pars)) / (2 * step)
    # central difference: truncation (step^2 f''/6 ~ 1e-10 f here) plus rounding
    # eps F / (step f) (< 1e-8 for these points, where F/(x f) stays below ~100)
    np.testing.assert_allclose(fd, ratio_normal_pdf(x, *pars), rtol=1e-7)


def _samples(pars, n, seed):
    mq, sq, mp, sp, rho = pars
    rng = np.random.default_rng(seed)
    z1, z2 = rng.standard_normal((2, n))
    q = mq + sq * z1
    p = mp + sp * (rho * z1 + np.sqrt(1 - rho * rho) * z2)
    return q / p


@pytest.mark.parametrize("name, seed", [("low_snr", 11), ("bimodal", 12), ("wheel", 13)])
def test_monte_carlo_ks_agrees_and_has_power(name, seed):
    pars = CASES[name]
    mq, sq, mp, sp, rho = pars
    ratio = _samples(pars, 200_000, seed)
    # the right distribution: p-value uniform, fixed seed, a false alarm below 1e-3 would need
    # a 1-in-1000 draw
    assert stats.kstest(ratio, lambda x: ratio_normal_cdf(x, *pars)).pvalue > 1e-3
    # power at n = 200 000: the KS critical distance at 1e-6 is ~ 2.8/sqrt(n) = 6e-3, below
    # the sup-distance to a 10 % wrong numerator std and to rho = 0 (seen: p < 1e-14)
    wrong_std = stats.kstest(ratio, lambda x: ratio_normal_cdf(x, mq, 1.1 * sq, mp, sp, rho))
    assert wrong_std.pvalue < 1e-6
    no_rho = stats.kstest(ratio, lambda x: ratio_normal_cdf(x, mq, sq, mp, sp, 0.0))
    assert no_rho.pvalue < 1e-6


# --------------------------------------------------------------------------- quantiles


@pytest.mark.parametrize("name", IDS)
def test_ppf_inverts_cdf_including_table6_bins_and_far_tails(name):
    pars = CASES[name]
    k = np.arange(-4, 5)
    q = np.concatenate([ndtr(k), [1e-10, 1e-6, 1 - 1e-6, 1 - 1e-10]])
    x = ratio_normal_ppf(q, *pars)
    lower = q <= 0.5
    # each tail probability relatively: F(x) has relative accuracy ~1e-15 in its tail
    np.testing.assert_allclose(ratio_normal_cdf(x[lower], *pars), q[lower], rtol=1e-13)
    np.testing.assert_allclose(ratio_normal_sf(x[~lower], *pars), 1 - q[~lower], rtol=1e-13)
    assert np.all(np.diff(x[np.argsort(q)]) > 0)
    assert ratio_normal_ppf(0.0, *pars) == -np.inf and ratio_normal_ppf(1.0, *pars) == np.inf


@pytest.mark.parametrize("name", IDS)
def test_ppf_of_cdf_returns_x(name):
    pars = CASES[name]
    x = _points(pars)
    F = ratio_normal_cdf(x, *pars)
    keep = F < 0.999    # above, the double F has lost the digits of 1 - F (use sf there)
    back = ratio_normal_ppf(F[keep], *pars)
    # 1e-12 relative (plus 1e-13 of the ratio's spread near x = 0)
    scale = abs(pars[1] / (abs(pars[2]) + pars[3]))
    np.testing.assert_allclose(back, x[keep], rtol=1e-12, atol=1e-13 * scale)


def test_ppf_broadcasts_time_steps_against_quantiles():
    rng = np.random.default_rng(2021)
    n = 5000                                        # time steps x Table 6 bins (k = -4..4)
    mean_Q = rng.uniform(0, 2e3, (n, 1))
    std_Q = rng.uniform(1e3, 3e3, (n, 1))
    mean_P = 66e3 + rng.normal(0, 1e3, (n, 1))
    std_P = rng.uniform(3e3, 10e3, (n, 1))
    rho = rng.uniform(-0.5, 0.5, (n, 1))
    q = ndtr(np.arange(-4, 5))
    x = ratio_normal_ppf(q, mean_Q, std_Q, mean_P, std_P, rho)
    assert x.shape == (n, 9)
    F = ratio_normal_cdf(x, mean_Q, std_Q, mean_P, std_P, rho)
    S = ratio_normal_sf(x, mean_Q, std_Q, mean_P, std_P, rho)
    lower = np.broadcast_to(q <= 0.5, x.shape)
    qq = np.broadcast_to(q, x.shape)
    np.testing.assert_allclose(F[lower], qq[lower], rtol=1e-13)
    np.testing.assert_allclose(S[~lower], 1 - qq[~lower], rtol=1e-13)
    # elementwise the same as one call per row
    i = 1234
    row = ratio_normal_ppf(q, mean_Q[i, 0], std_Q[i, 0], mean_P[i, 0], std_P[i, 0], rho[i, 0])
    np.testing.assert_array_equal(row, x[i])
    assert isinstance(ratio_normal_ppf(0.3, *CASES["wheel"]), float)


@pytest.mark.parametrize("snr", [1e2, 1e3, 1e4])
def test_large_den_snr_limit_is_normal(snr):
    """rho = 0, mu_Q = 0, mu_P/s_P -> inf: Q/P -> N(0, s_Q/mu_P)."""
    sq, mp = 2.0e3, 66.0e3
    sp = mp / snr
    z = np.arange(-4, 5, dtype=float)
    x = ratio_normal_ppf(ndtr(z), 0.0, sq, mp, sp, 0.0)
    normal = z * sq / mp
    # with Phi(-mu_P/s_P) = 0 the quantile is exact: h(x) = x mu_P / s_W(x) = z gives
    # x = z s_Q / sqrt(mu_P^2 - z^2 s_P^2), i.e. x/normal - 1 = z^2 / (2 snr^2) + O(snr^-4),
    # the next term 3 z^4 / (8 snr^4) being <= 1.2e-3 of the first (z = 4, snr = 100)
    np.testing.assert_allclose(x, z * sq / np.sqrt(mp**2 - z**2 * sp**2), rtol=1e-13, atol=1e-16)
    nz = z != 0
    np.testing.assert_allclose(x[nz] / normal[nz] - 1, z[nz] ** 2 / (2 * snr**2), rtol=2e-3)


# --------------------------------------------------------------------------- Gaussian factors


def test_unloading_rate_moments_follow_eq25():
    mean_P = np.array([60e3, 66e3, 72e3])
    std_P = np.array([3e3, 5e3, 8e3])
    P0 = 66e3
    mu, sd = unloading_rate_moments(mean_P, std_P, P0)
    np.testing.assert_array_equal(mu, 1 - mean_P / P0)
    np.testing.assert_array_equal(sd, std_P / P0)
    assert unloading_rate_moments(66e3, 5e3, 66e3) == (0.0, 5e3 / 66e3)


def test_lateral_axle_force_moments_follow_eq26():
    mu, sd = lateral_axle_force_moments(np.array([1e3, -2e3]), np.array([1.5e3, 2e3]))
    np.testing.assert_array_equal(mu, [2e3, -4e3])
    np.testing.assert_array_equal(sd, [3e3, 4e3])
    assert lateral_axle_force_moments(0.5, 0.25) == (1.0, 0.5)


def test_normal_exceedance_against_scipy_including_far_tails():
    mean, std = 0.2, 0.05
    limit = mean + std * np.array([-3.0, 0.0, 2.0, 8.0, 20.0, 35.0])
    # scipy.stats.norm.sf is computed from the complementary function: relative reference
    np.testing.assert_allclose(normal_exceedance(limit, mean, std), stats.norm.sf(limit, mean, std),
                               rtol=1e-13)
    L = np.array([0.0, 0.1, 0.3, 0.6, 1.5])
    two = stats.norm.sf(L, mean, std) + stats.norm.cdf(-L, mean, std)
    np.testing.assert_allclose(normal_exceedance(L, mean, std, two_sided=True), two, rtol=1e-13)
    assert normal_exceedance(-0.1, mean, std, two_sided=True) == 1.0
    assert normal_exceedance([0.1, 0.3], 0.2, 0.0).tolist() == [1.0, 0.0]


# --------------------------------------------------------------------------- exceedance of Q/P


@pytest.mark.parametrize("name", IDS)
def test_ratio_exceedance_is_sf_plus_cdf(name):
    pars = CASES[name]
    L = np.array([0.0, 0.05, 0.3, 0.8, 3.0])
    both = np.minimum(ratio_normal_sf(L, *pars) + ratio_normal_cdf(-L, *pars), 1)
    np.testing.assert_array_equal(ratio_normal_exceedance(L, *pars), both)
    np.testing.assert_array_equal(ratio_normal_exceedance(L, *pars, two_sided=False),
                                  ratio_normal_sf(L, *pars))
    assert ratio_normal_exceedance(-0.1, *pars) == 1.0


@pytest.mark.parametrize("name", ["wheel", "wheel_light", "low_snr", "bimodal"])
def test_ratio_exceedance_tail_accuracy(name):
    """Exceedance ~1e-10 against quad of the pdf from the limit to infinity."""
    pars = CASES[name]
    limit = ratio_normal_ppf(1 - 1e-10, *pars)
    up, _ = _mass(limit, np.inf, pars)
    down, _ = _mass(-np.inf, -limit, pars)
    # sf is evaluated directly (not 1 - F): relative accuracy, quad at epsrel 1e-12
    one = ratio_normal_exceedance(limit, *pars, two_sided=False)
    np.testing.assert_allclose(one, up, rtol=1e-10)
    np.testing.assert_allclose(ratio_normal_exceedance(limit, *pars), up + down, rtol=1e-10)
    assert 0.5e-10 < up < 2e-10


def test_ratio_symmetries():
    mq, sq, mp, sp, rho = CASES["low_snr"]
    x = np.linspace(-2, 2, 41)
    # (Q, P) -> (-Q, -P) leaves Q/P unchanged; Q -> -Q mirrors it (rho -> -rho)
    np.testing.assert_allclose(ratio_normal_cdf(x, -mq, sq, -mp, sp, rho),
                               ratio_normal_cdf(x, mq, sq, mp, sp, rho), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(ratio_normal_sf(-x, -mq, sq, mp, sp, -rho),
                               ratio_normal_cdf(x, mq, sq, mp, sp, rho), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(ratio_normal_pdf(-x, -mq, sq, mp, sp, -rho),
                               ratio_normal_pdf(x, mq, sq, mp, sp, rho), rtol=1e-14)


# --------------------------------------------------------------------------- input validation


@pytest.mark.parametrize("func", [ratio_normal_pdf, ratio_normal_cdf, ratio_normal_sf,
                                  ratio_normal_exceedance, ratio_normal_ppf])
@pytest.mark.parametrize("arg, value", [("std_num", 0.0), ("std_den", -1.0), ("rho", 1.0),
                                        ("rho", np.nan), ("mean_num", np.inf),
                                        ("mean_den", np.nan)])
def test_bad_ratio_parameters_raise(func, arg, value):
    kwargs = {"mean_num": 1.0, "std_num": 1.0, "mean_den": 5.0, "std_den": 1.0, "rho": 0.1}
    kwargs[arg] = [0.2, value] if arg != "rho" else value
    with pytest.raises(ValueError, match=arg) as info:
        func(0.3, **kwargs)
    message = str(info.value)
    assert "\n" not in message and repr(float(value)) in message


def test_bad_x_q_and_helper_inputs_raise():
    pars = CASES["low_snr"]
    with pytest.raises(ValueError, match=r"x = nan: must be a number or ±inf"):
        ratio_normal_cdf(np.nan, *pars)
    with pytest.raises(ValueError, match=r"q = 1\.5 \(at index \(1,\)\): must be in \[0, 1\]"):
        ratio_normal_ppf([0.5, 1.5], *pars)
    with pytest.raises(ValueError, match=r"limit = nan: must be a number or ±inf"):
        ratio_normal_exceedance(np.nan, *pars)
    with pytest.raises(ValueError, match=r"rho = 1\.5: must be in \[-1, 1\]"):
        bivariate_normal_cdf(0.0, 0.0, 1.5)
    with pytest.raises(ValueError, match=r"std = -1\.0: must be >= 0"):
        normal_exceedance(1.0, 0.0, -1.0)
    with pytest.raises(ValueError, match=r"static_wheel_load = 0\.0: must be > 0"):
        unloading_rate_moments(66e3, 5e3, 0.0)
    with pytest.raises(ValueError, match=r"std_Q = -2\.0: must be >= 0"):
        lateral_axle_force_moments(1.0, -2.0)

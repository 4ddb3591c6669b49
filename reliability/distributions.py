"""Distributions of the running-safety factors: the Gaussian ones and the normal ratio Q/P.

Units: wheel-rail forces Q (lateral) and P (vertical) in N (any consistent unit works, only
ratios of them enter); the derailment coefficient DR = Q/P and the wheel unloading rate are
dimensionless.

Gaussian factors (Zhang, Zhou, Wu (2021), "Safety evaluation of a vehicle-bridge interaction
system using the pseudo-excitation method", Railway Engineering Science 30(1):41-56,
Eqs. (25)-(26)): with P ~ N(mu_P, sigma_P^2) and Q ~ N(mu_Q, sigma_Q^2),

    unloading rate   OL = (P0 - P) / P0:   mu_OL = 1 - mu_P / P0,   sigma_OL = sigma_P / P0,
    lateral axle force H = 2 Q:            mu_H  = 2 mu_Q,          sigma_H  = 2 sigma_Q,

with P0 the static wheel load.

Ratio of correlated normals (Zhang et al. (2021), Eq. (27); Hinkley, D. V. (1969), "On the ratio
of two correlated normal random variables", Biometrika 56:635-639, correction Biometrika
57:683). Let (Q, P) be jointly normal with means mu_Q, mu_P, standard deviations s_Q, s_P and
correlation rho. Hinkley's density of X = Q/P is::

    a(x) = sqrt(x^2/s_Q^2 - 2 rho x/(s_Q s_P) + 1/s_P^2)
    b(x) = mu_Q x/s_Q^2 - rho (mu_Q + mu_P x)/(s_Q s_P) + mu_P/s_P^2
    c    = mu_Q^2/s_Q^2 - 2 rho mu_Q mu_P/(s_Q s_P) + mu_P^2/s_P^2
    d(x) = exp[(b^2 - c a^2) / (2 (1 - rho^2) a^2)]
    f(x) = b d / (sqrt(2 pi) s_Q s_P a^3) * [Phi(b/(sqrt(1-rho^2) a)) - Phi(-b/(sqrt(1-rho^2) a))]
           + sqrt(1 - rho^2) / (pi s_Q s_P a^2) * exp[-c / (2 (1 - rho^2))].

With rho = 0 this is Eq. (27) of Zhang et al. (2021), whose printed prefactor
1/sqrt(2 pi s_Q s_P) is a typesetting slip for 1/(sqrt(2 pi) s_Q s_P).

Form used here (algebraically identical, free of the cancellation in b^2 - c a^2, which for
mu_P/s_P = 1e4 subtracts two numbers of order 1e8). Put W = Q - x P, so that Q/P <= x is
{W <= 0, P > 0} or {W >= 0, P < 0}, and

    mu_W = mu_Q - x mu_P,   s_W^2 = s_Q^2 - 2 rho s_Q s_P x + s_P^2 x^2 = (s_Q s_P a)^2,
    h = -mu_W / s_W,        k = -mu_P / s_P,     r = corr(W, P) = (rho s_Q - x s_P) / s_W,
    sqrt(1 - r^2) = s_Q sqrt(1 - rho^2) / s_W,
    t = b / (sqrt(1 - rho^2) a) = N(x) / (s_Q s_P sqrt(1 - rho^2) s_W),
    N(x) = s_Q^2 s_P^2 b(x) = x s_P (s_P mu_Q - rho s_Q mu_P) + s_Q (s_Q mu_P - rho s_P mu_Q).

The identity b^2 - c a^2 = -(1 - rho^2) mu_W^2 / (s_Q s_P)^2 (below) gives d = exp(-h^2/2)
and c/(1 - rho^2) = h^2 + t^2, and Hinkley's f collapses to

    f(x) = s_Q s_P sqrt(1 - rho^2) / s_W^2 * phi(h) * [t erf(t/sqrt 2) + 2 phi(t)],

i.e. f(x) = f_W(0) E[|P| | W = 0]; the bracket is E|t + Z|, Z ~ N(0, 1), positive term by term.

Distribution function (derivation). With Z_W = (W - mu_W)/s_W, Z_P = (P - mu_P)/s_P standard
normals of correlation r, W <= 0 <=> Z_W <= h and P > 0 <=> Z_P > k, so

    F(x) = P(Z_W <= h, Z_P > k) + P(Z_W >= h, Z_P < k)
         = [Phi(h) - Phi2(h, k; r)] + [Phi(k) - Phi2(h, k; r)]
         = Phi(h) + Phi(k) - 2 Phi2(h, k; r),

exact for any x (Phi2 the standard bivariate normal cdf). Owen's (1956) formula
Phi2(h, k; r) = Phi(h)/2 + Phi(k)/2 - T(h, a_h) - T(k, a_k) - beta, with
a_h = (k - r h)/(h sqrt(1-r^2)), a_k = (h - r k)/(k sqrt(1-r^2)) and Owen's T function, together
with the identities (k - r h)/sqrt(1-r^2) = -t and (h - r k)/sqrt(1-r^2) = -g,

    g = (s_P mu_Q - rho s_Q mu_P) / (s_Q s_P sqrt(1 - rho^2))      (independent of x),

reduces it (for mu_P >= 0, so k <= 0; the ratio is unchanged by (Q, P) -> (-Q, -P)) to

    h <= 0:  F(x)     = 2 [T(|h|, t/|h|) + T(|k|, g/|k|)],
    h >  0:  1 - F(x) = 2 [T(|h|, t/|h|) - T(|k|, g/|k|)],

the second being the first for (-Q, P) at -x (mu_Q -> -mu_Q, rho -> -rho: t unchanged, g -> -g).
Every term is of the size of the tail it describes, so both tails keep their relative accuracy,
except far out in the Cauchy-like tails, where the two T terms cancel to a small fraction of
Phi(-mu_P/s_P) (a loss of 1e-8 relative at mu_P/s_P = 3 and a tail of 1e-10). Beyond a multiple
of the spread of the ratio the tail is therefore integrated directly, with v = 1/y::

    P(Q/P < x) = integral_{1/x}^{0} G(v) dv   (x < 0),   P(Q/P > x) = integral_0^{1/x} G(v) dv,
    G(v) = f(1/v)/v^2 = s_Q s_P sqrt(1-rho^2)/om^2 * phi((mu_P - mu_Q v)/om)
           * E|Z + (N_0 + N_1 v)/(s_Q s_P sqrt(1-rho^2) om)|,
    om(v) = sqrt((s_P - rho s_Q v)^2 + (1 - rho^2) s_Q^2 v^2),   N(x) = N_1 x + N_0,

G smooth through v = 0 (G(0) = lim x^2 f(x)), by 12-point Gauss-Legendre on the short interval.
The identities: (k - r h)/sqrt(1 - r^2) = -t and (h - r k)/sqrt(1 - r^2) = -g are direct algebra;
b^2 - c a^2 = -(1 - rho^2) mu_W^2/(s_Q s_P)^2 is the 2-d Binet-Cauchy (Lagrange) identity for
the quadratic form of the inverse covariance. T(0, +-inf) = +-1/4; mu_Q = mu_P = 0 (a
Cauchy-type ratio) is evaluated in closed form,
F(x) = atan2(s_Q sqrt(1-rho^2), rho s_Q - x s_P) / pi.

Owen, D. B. (1956), "Tables for computing bivariate normal probabilities", Ann. Math. Statist.
27:1075-1090 (T function and the formula for Phi2).

Quantiles: the lower tail is solved as F(x) = q (the upper one as the lower tail of (-Q)/P)
by safeguarded Newton steps on ln F in the variable u, x = x_c + s sinh(u) (sinh makes the
algebraic tails linear in u), with a bisection fallback on a bracket in u. The start value is
the exact root of Phi(h(x)) = q (Fieller's quadratic), which is the answer whenever
Phi(k) is negligible; in the heavy-tailed regime the start is the tail asymptote
F ~ G(0)/|x|. Converged where the Newton step is below 1e-13 |x| + 1e-14 (spread).
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf, ndtr, ndtri, owens_t

from .validation import correlation, nonnegative, positive, probability, real

__all__ = [
    "bivariate_normal_cdf",
    "lateral_axle_force_moments",
    "normal_exceedance",
    "ratio_normal_cdf",
    "ratio_normal_exceedance",
    "ratio_normal_pdf",
    "ratio_normal_ppf",
    "ratio_normal_sf",
    "unloading_rate_moments",
]

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
_SQRT_HALF = np.sqrt(0.5)
# Th = T(H, t/H) equals Phi(-H)/2 to within a relative 2 exp(-(t^2 - H^2)/2) (Mills ratio is
# decreasing); past 41 in the exponent that is below 4e-18 and owens_t is skipped.
_SKIP_T_EXPONENT = 82.0
_U_MAX = 300.0           # ppf bracket in u = asinh((x - x_c)/s): |x - x_c| < 1e130 s
_MAX_ITER = 100
_RTOL_PPF = 1e-13        # Newton step tolerance, relative to |x| ...
_STOL_PPF = 1e-14        # ... plus this fraction of the scale of the ratio


def _out(a):
    """0-d results as Python floats, arrays otherwise."""
    a = np.asarray(a, dtype=float)
    return float(a) if a.ndim == 0 else a


# --------------------------------------------------------------------------- the ratio: core


_GL_X, _GL_W = np.polynomial.legendre.leggauss(12)
_FIELDS = ("mq", "sq", "mp", "sp", "rho", "sr", "c1", "c0", "st", "K", "g", "TK", "cauchy",
           "x_tail")


class _Ratio:
    """Validated, sign-normalised (mu_P >= 0) parameters and their x-independent terms.

    Attributes are flat arrays of the broadcast size of x and the parameters: x, mq, sq, mp,
    sp, rho, sr = sqrt(1 - rho^2), c1, c0 (N(x) = c1 x + c0), st = s_Q s_P sqrt(1 - rho^2),
    K = |k| = mu_P/s_P, g, TK = T(K, g/K), the Cauchy-type mask (mu_Q = mu_P = 0) and x_tail
    (beyond it the tail quadrature is used). The x-independent terms are computed on the
    broadcast shape of the parameters alone (e.g. once per time step, not per quantile).
    """

    def __init__(self, x, mean_num, std_num, mean_den, std_den, rho, *, x_name="x"):
        x = real(x_name, x, allow_inf=True)
        mq = real("mean_num", mean_num)
        sq = positive("std_num", std_num)
        mp = real("mean_den", mean_den)
        sp = positive("std_den", std_den)
        r = correlation("rho", rho)
        mq, sq, mp, sp, r = np.broadcast_arrays(mq, sq, mp, sp, r)
        mq = np.where(mp < 0, -mq, mq)      # (Q, P) -> (-Q, -P) leaves Q/P unchanged
        mp = np.abs(mp)
        sr = np.sqrt((1.0 - r) * (1.0 + r))
        st = sq * sp * sr
        K = mp / sp
        c1 = sp * (sp * mq - r * sq * mp)
        c0 = sq * (sq * mp - r * sp * mq)
        g = c1 / (st * sp)                  # (s_P mu_Q - rho s_Q mu_P) / (s_Q s_P sqrt(1-rho^2))
        cauchy = (mq == 0) & (mp == 0)
        TK = np.zeros(K.shape)
        live = (K < 40.0) & ~cauchy         # Phi(-40) < 1e-349: T(K, .) underflows to 0
        with np.errstate(divide="ignore"):
            TK[live] = _owens_t(K[live], g[live] / K[live])     # K = 0: T(0, +-inf) = +-1/4
        # Beyond x_tail the tail quadrature replaces the T-function form, whose two terms there
        # cancel to a fraction of Phi(-K). Design estimate, D^2 = c/(1 - rho^2) = h^2 + t^2:
        # over [0, 1/x] the arguments of G (size <= D) move by about 2/(D + 1) and the zeros of
        # omega stay >= 5 interval lengths away. Checked against adaptive quadrature over random
        # parameters: 12-point Gauss-Legendre within 1e-14 down to 0.4 x_tail, and the T form
        # within 6e-14 relative up to x_tail.
        D = np.hypot(K, g)
        x_tail = np.maximum(5.0 * sq / sp, 0.5 * (D + 1.0) * (np.abs(mq) + (K + 1.0) * sq) / sp)
        self.shape = np.broadcast_shapes(x.shape, K.shape)
        self.x = np.broadcast_to(x, self.shape).ravel()
        local = {"mq": mq, "sq": sq, "mp": mp, "sp": sp, "rho": r, "sr": sr, "c1": c1, "c0": c0,
                 "st": st, "K": K, "g": g, "TK": TK, "cauchy": cauchy, "x_tail": x_tail}
        for name in _FIELDS:
            setattr(self, name, np.broadcast_to(local[name], self.shape).ravel())

    def mirror(self, mask):
        """In place at ``mask``: the parameters of (-Q)/P (mu_Q -> -mu_Q, rho -> -rho).

        Then c1, g and T(K, g/K) change sign; c0, K and the rest are unchanged.
        """
        sign = np.where(mask, -1.0, 1.0)
        for name in ("mq", "rho", "c1", "g", "TK"):
            setattr(self, name, sign * getattr(self, name))

    def take(self, idx):
        """The parameters at flat indices ``idx`` (a new, smaller _Ratio)."""
        m = object.__new__(_Ratio)
        m.shape, m.x = (len(idx),), self.x[idx]
        for name in _FIELDS:
            setattr(m, name, getattr(self, name)[idx])
        return m

    # ----- evaluation at finite x (same length as the parameter arrays)

    def geometry(self, x):
        """(h, t, s_W) at finite x."""
        sw = np.hypot(x * self.sp - self.rho * self.sq, self.sr * self.sq)
        h = (x * self.mp - self.mq) / sw
        t = (self.c1 * x + self.c0) / sw / self.st
        return h, t, sw

    def pdf(self, x, geometry=None):
        h, t, sw = self.geometry(x) if geometry is None else geometry
        return (self.st / sw) / sw * _phi(h) * _psi(t)

    def cdf_sf(self, x, geometry=None):
        """(F, 1 - F), each accurate in its own tail, at finite x."""
        h, t, _ = self.geometry(x) if geometry is None else geometry
        F = np.empty_like(x)
        S = np.empty_like(x)
        tail = (np.abs(x) > self.x_tail) & ~self.cauchy
        if tail.all():
            cl = np.zeros(0, dtype=np.intp)
        else:
            cl = np.flatnonzero(~tail)
            h, t = h[cl], t[cl]
            H = np.abs(h)
            Th = np.empty_like(H)
            # T(H, t/H) is Phi(-H)/2 to double precision when t^2 - H^2 is large (constant)
            easy = (t > H) & ((t - H) * (t + H) > _SKIP_T_EXPONENT)
            Th[easy] = 0.5 * ndtr(-H[easy])
            hard = ~easy
            with np.errstate(divide="ignore", invalid="ignore"):
                Th[hard] = _owens_t(H[hard], t[hard] / H[hard])  # H = 0: T(0, +-inf) = +-1/4
            TK = self.TK[cl]
            lower = h <= 0
            F[cl] = np.where(lower, 2.0 * (Th + TK), 1.0 - 2.0 * (Th - TK))
            S[cl] = np.where(lower, 1.0 - 2.0 * (Th + TK), 2.0 * (Th - TK))
        if tail.any():
            it = np.flatnonzero(tail)
            P = self.take(it)._tail_integral(x[it])
            neg = x[it] < 0
            F[it] = np.where(neg, P, 1.0 - P)
            S[it] = np.where(neg, 1.0 - P, P)
        if self.cauchy.any():
            c = self.cauchy
            y = self.rho[c] * self.sq[c] - x[c] * self.sp[c]
            X = self.sr[c] * self.sq[c]
            F[c] = np.arctan2(X, y) / np.pi
            S[c] = np.arctan2(X, -y) / np.pi
        return np.clip(F, 0.0, 1.0), np.clip(S, 0.0, 1.0)

    def _tail_integral(self, x):
        """Tail probability beyond x (below x < 0, above x > 0), |x| large.

        With v = 1/y, P(Q/P < x) = integral over [1/x, 0] of G(v) dv (x < 0) and
        P(Q/P > x) = the integral over [0, 1/x] (x > 0), G(v) = f(1/v)/v^2 =
        s_Q s_P sqrt(1-rho^2)/omega^2 phi((mu_P - mu_Q v)/omega) psi((c1 + c0 v)/(st omega)),
        omega(v) = |(s_P - rho s_Q v, sqrt(1-rho^2) s_Q v)|, smooth through v = 0; 12-point
        Gauss-Legendre on the short interval (no cancellation, unlike the T-function form).
        """
        w = 1.0 / x
        v = w[:, None] * (0.5 * (1.0 - _GL_X))[None, :]
        sp, mp, mq, c1, c0, st, rsq, srsq = (a[:, None] for a in (
            self.sp, self.mp, self.mq, self.c1, self.c0, self.st, self.rho * self.sq,
            self.sr * self.sq))
        om = np.hypot(sp - rsq * v, srsq * v)
        G = st / om / om * _phi((mp - mq * v) / om) * _psi((c1 + c0 * v) / (st * om))
        return 0.5 * np.abs(w) * (G @ _GL_W)


def _phi(z):
    return _INV_SQRT_2PI * np.exp(-0.5 * z * z)


def _psi(t):
    """E|t + Z| = t erf(t/sqrt 2) + 2 phi(t), Z ~ N(0, 1)."""
    return t * erf(t * _SQRT_HALF) + 2.0 * _phi(t)


def _ratio_pdf(R):
    out = np.zeros_like(R.x)
    fin = np.isfinite(R.x)
    if fin.all():
        out = R.pdf(R.x)
    elif fin.any():
        out[fin] = R.take(np.flatnonzero(fin)).pdf(R.x[fin])
    return out.reshape(R.shape)


def _ratio_cdf_sf(R):
    F = np.where(R.x > 0, 1.0, 0.0)     # x = -inf: F = 0; x = +inf: F = 1
    S = 1.0 - F
    fin = np.isfinite(R.x)
    if fin.all():
        F, S = R.cdf_sf(R.x)
    elif fin.any():
        F[fin], S[fin] = R.take(np.flatnonzero(fin)).cdf_sf(R.x[fin])
    return F.reshape(R.shape), S.reshape(R.shape)


# --------------------------------------------------------------------------- the ratio: public


_RATIO_PARAMS = """
    mean_num, std_num : float or array_like
        Mean and standard deviation (> 0) of the numerator Q (e.g. the lateral wheel-rail force,
        N).
    mean_den, std_den : float or array_like
        Mean and standard deviation (> 0) of the denominator P (e.g. the vertical wheel-rail
        force, N; same unit as Q).
    rho : float or array_like, optional
        Correlation coefficient of Q and P, -1 < rho < 1 (default 0).
"""


def ratio_normal_pdf(x, mean_num, std_num, mean_den, std_den, rho=0.0):
    """Probability density of Q/P for jointly normal (Q, P).

    Hinkley (1969) density, of which Zhang et al. (2021), Eq. (27) (with its prefactor corrected
    to 1/(sqrt(2 pi) s_Q s_P)) is the case rho = 0; evaluated in the cancellation-free form of
    the module docstring.

    Parameters
    ----------
    x : float or array_like
        Value(s) of the ratio (dimensionless); +-inf allowed (density 0).
    {params}

    Returns
    -------
    float or ndarray
        Density of the dimensionless ratio at ``x`` (per unit of x); broadcast shape of all
        arguments, a float if all are scalars.

    Raises
    ------
    ValueError
        If a standard deviation is not > 0, |rho| >= 1, a parameter is not finite, or x is NaN.
    """
    return _out(_ratio_pdf(_Ratio(x, mean_num, std_num, mean_den, std_den, rho)))


def ratio_normal_cdf(x, mean_num, std_num, mean_den, std_den, rho=0.0):
    """Distribution function P(Q/P <= x) for jointly normal (Q, P), exact.

    F(x) = Phi(h) + Phi(k) - 2 Phi2(h, k; r) with W = Q - x P, h = -mu_W/s_W, k = -mu_P/s_P,
    r = corr(W, P), evaluated through Owen's T function (module docstring). Relative accuracy
    is kept in the lower tail; use :func:`ratio_normal_sf` for the upper one.

    Parameters
    ----------
    x : float or array_like
        Value(s) of the ratio (dimensionless); +-inf allowed.
    {params}

    Returns
    -------
    float or ndarray
        Probability in [0, 1]; broadcast shape of all arguments, a float if all are scalars.

    Raises
    ------
    ValueError
        If a standard deviation is not > 0, |rho| >= 1, a parameter is not finite, or x is NaN.
    """
    return _out(_ratio_cdf_sf(_Ratio(x, mean_num, std_num, mean_den, std_den, rho))[0])


def ratio_normal_sf(x, mean_num, std_num, mean_den, std_den, rho=0.0):
    """Survival function P(Q/P > x) = 1 - F(x), accurate in the upper tail.

    Computed directly as the lower tail of (-Q)/P at -x (mu_Q -> -mu_Q, rho -> -rho), not as
    1 - F, so that tail probabilities of 1e-10 and below keep their relative accuracy.

    Parameters
    ----------
    x : float or array_like
        Value(s) of the ratio (dimensionless); +-inf allowed.
    {params}

    Returns
    -------
    float or ndarray
        Probability in [0, 1]; broadcast shape of all arguments, a float if all are scalars.

    Raises
    ------
    ValueError
        If a standard deviation is not > 0, |rho| >= 1, a parameter is not finite, or x is NaN.
    """
    return _out(_ratio_cdf_sf(_Ratio(x, mean_num, std_num, mean_den, std_den, rho))[1])


def ratio_normal_exceedance(limit, mean_num, std_num, mean_den, std_den, rho=0.0, two_sided=True):
    """Probability that the ratio exceeds a limit: P(|Q/P| > limit) or P(Q/P > limit).

    Two-sided (default, for the derailment coefficient whose sign follows the lateral force):
    sf(limit) + cdf(-limit) for limit >= 0, and 1 for limit < 0. One-sided: sf(limit). Both
    tails are evaluated directly, so small exceedance probabilities keep relative accuracy.

    Parameters
    ----------
    limit : float or array_like
        Limit value of the ratio (dimensionless, e.g. 0.8 for the derailment coefficient).
    {params}
    two_sided : bool, optional
        P(|Q/P| > limit) if True (default), P(Q/P > limit) otherwise.

    Returns
    -------
    float or ndarray
        Exceedance probability in [0, 1]; broadcast shape of all arguments (float if scalar).

    Raises
    ------
    ValueError
        If a standard deviation is not > 0, |rho| >= 1, a parameter is not finite, or limit is NaN.
    """
    R = _Ratio(limit, mean_num, std_num, mean_den, std_den, rho, x_name="limit")
    limit = R.x.reshape(R.shape)
    _, upper = _ratio_cdf_sf(R)                  # P(Q/P > limit)
    if not two_sided:
        return _out(upper)
    R.x = -R.x
    lower, _ = _ratio_cdf_sf(R)                  # P(Q/P <= -limit)
    return _out(np.where(limit < 0, 1.0, np.minimum(upper + lower, 1.0)))


def ratio_normal_ppf(q, mean_num, std_num, mean_den, std_den, rho=0.0):
    """Quantile function (inverse of :func:`ratio_normal_cdf`) of Q/P for jointly normal (Q, P).

    Vectorised safeguarded Newton iteration on ln F (lower half; the upper half is solved as
    the lower tail of (-Q)/P), in u = asinh((x - x_c)/s), bisection on a bracket in u as
    fallback, started at the root of Fieller's quadratic Phi(h(x)) = q (exact when
    Phi(-mu_P/s_P) is negligible). Converged to a Newton step below
    1e-13 |x| + 1e-14 s (s the spread of the ratio), limited in practice by the relative
    accuracy of F (about 1e-15, see the module docstring). Quantiles are searched within
    |x - x_c| < 1e130 s (x_c the centre of the ratio); one farther out, i.e. a tail probability
    below about 1e-130 in Cauchy-type cases (far less when mu_P/s_P is large), is returned as
    -inf or +inf.

    Parameters
    ----------
    q : float or array_like
        Probabilities in [0, 1]; 0 and 1 give -inf and +inf.
    {params}

    Returns
    -------
    float or ndarray
        The ratio x (dimensionless) with P(Q/P <= x) = q; broadcast shape of all arguments.

    Raises
    ------
    ValueError
        If q is outside [0, 1] or NaN, a standard deviation is not > 0, |rho| >= 1 or a
        parameter is not finite.
    """
    R = _Ratio(probability("q", q, open_interval=False), mean_num, std_num, mean_den, std_den, rho, x_name="q")
    shape, q = R.shape, R.x
    x = np.where(q > 0.5, np.inf, -np.inf)
    inner = np.flatnonzero((q > 0) & (q < 1))
    if inner.size:
        R = R.take(inner)
        upper = R.x > 0.5
        p = np.where(upper, 1.0 - R.x, R.x)      # exact for q >= 1/2 (Sterbenz)
        R.mirror(upper)                          # upper half: lower tail of (-Q)/P at -x
        y = _solve_lower(R, p)
        x[inner] = np.where(upper, -y, y)
    return _out(x.reshape(shape))


def _solve_lower(R, p):
    """x with F(x) = p for p in (0, 1/2], all parameter arrays of R flat and of len(p)."""
    z = ndtri(p)
    # centre and scale of the ratio for the map x = x_c + s sinh(u)
    e2 = R.mp * R.mp + R.sp * R.sp
    x_c = (R.mq * R.mp + R.rho * R.sq * R.sp) / e2
    s = np.hypot(x_c * R.sp - R.rho * R.sq, R.sr * R.sq) / np.sqrt(e2)
    # start: Fieller's root of (x mu_P - mu_Q)^2 = z^2 s_W(x)^2 on the branch h(x) = z <= 0,
    # real when mu_P > |z| s_P; the discriminant is z^2 s_Q^2 s_P^2 (c - z^2 (1 - rho^2))
    z2 = z * z
    A = R.mp * R.mp - z2 * R.sp * R.sp
    B = R.mp * R.mq - z2 * R.rho * R.sq * R.sp
    C = R.mq * R.mq - z2 * R.sq * R.sq
    S = R.st * np.sqrt(np.maximum(R.K * R.K + R.g * R.g - z2, 0.0))  # K^2 + g^2 = c/(1-rho^2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x0 = np.where(B <= 0, (B + z * S) / A, C / (B - z * S))
        heavy = ~((A > 0) & np.isfinite(x0))
        if heavy.any():     # heavy-tailed start: F(x) ~ G(0)/|x| as x -> -inf
            i = np.flatnonzero(heavy)
            G0 = R.st[i] / (R.sp[i] * R.sp[i]) * _phi(R.K[i]) * _psi(R.g[i])
            x0[i] = x_c[i] - G0 / p[i]
        x0 = np.where(np.isfinite(x0), x0, x_c)
        u = np.clip(np.arcsinh((x0 - x_c) / s), -_U_MAX, _U_MAX)
    x_out = np.empty_like(p)
    # compact working arrays of the unconverged entries (idx: their place in x_out)
    idx = np.arange(p.size)
    lo = np.full(p.size, -_U_MAX)
    hi = np.full(p.size, _U_MAX)
    x = x_c + s * np.sinh(u)
    log_p = np.log(p)
    Ra = R
    for _ in range(_MAX_ITER):
        geo = Ra.geometry(x)
        F, _ = Ra.cdf_sf(x, geo)
        f = Ra.pdf(x, geo)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            G = np.where(F > 0, np.log(F) - log_p, -np.inf)
            lo = np.where(G < 0, u, lo)
            hi = np.where(G > 0, u, hi)
            un = u - G * F / (f * s * np.cosh(u))          # Newton on ln F in u
            newton = np.isfinite(un) & (un >= lo) & (un <= hi)
            un = np.where(newton, un, 0.5 * (lo + hi))
            xn = x_c + s * np.sinh(un)
        exact = G == 0
        xn = np.where(exact, x, xn)
        done = exact | (newton & (np.abs(xn - x) <= _RTOL_PPF * np.abs(xn) + _STOL_PPF * s))
        # a root beyond the bracket (|x - x_c| > 1e130 s) drives hi down to its lower edge
        beyond = hi <= -_U_MAX + 1e-9
        done |= beyond | (hi - lo <= 1e-15)
        x_out[idx[done]] = np.where(beyond[done], -np.inf, xn[done])
        keep = np.flatnonzero(~done)
        if not keep.size:
            break
        idx, u, x, lo, hi = idx[keep], un[keep], xn[keep], lo[keep], hi[keep]
        x_c, s, log_p = x_c[keep], s[keep], log_p[keep]
        Ra = Ra.take(keep)
    else:
        x_out[idx] = x      # _MAX_ITER reached (not seen in the tests): best estimate
    return x_out


# --------------------------------------------------------------------------- bivariate normal


def bivariate_normal_cdf(h, k, rho):
    """Standard bivariate normal distribution function Phi2(h, k; rho) = P(X <= h, Y <= k).

    X, Y standard normal with correlation rho. Owen's (1956) formula (Owen, D. B., "Tables for
    computing bivariate normal probabilities", Ann. Math. Statist. 27:1075-1090)

        Phi2(h, k; rho) = Phi(h)/2 + Phi(k)/2 - T(h, a_h) - T(k, a_k) - beta,
        a_h = (k - rho h) / (h sqrt(1 - rho^2)),  a_k = (h - rho k) / (k sqrt(1 - rho^2)),

    with Owen's T (:func:`scipy.special.owens_t`), applied to the lower orthant with h, k <= 0
    (beta = 0; the limits h -> 0-, k -> 0- give the terms 0, and Phi2(0, 0; rho) =
    1/4 + asin(rho)/(2 pi)). Other quadrants follow from Phi2(h, k; rho) =
    Phi(h) - Phi2(h, -k; -rho), so that small probabilities keep their relative accuracy.
    k - rho h is formed as (k - h) + h (1 - rho) for rho > 0, accurate as |rho| -> 1;
    rho = +-1 gives the degenerate limits Phi(min(h, k)) and max(0, Phi(h) + Phi(k) - 1).
    Each term Phi(-H)/2 - T(H, a) (H = |h| or |k|) with a > 1 is rewritten by Owen's identity
    for T(H, a) + T(a H, 1/a), so that the terms that cancel are of the size of Phi(-a H). Absolute error below 1e-14 * (Phi2 + max(Phi(-|h|), Phi(-|k|))) and
    typically far smaller (median relative error 6e-15 against quadrature for h, k in [-8, 3]);
    relative accuracy is lost only deep in a joint tail, Phi2 far below both marginal tails.

    Parameters
    ----------
    h, k : float or array_like
        Upper limits (standardised, dimensionless); +-inf allowed.
    rho : float or array_like
        Correlation coefficient, -1 <= rho <= 1.

    Returns
    -------
    float or ndarray
        Probability in [0, 1], broadcast shape of the arguments.

    Raises
    ------
    ValueError
        If h or k is NaN, or rho is not finite or |rho| > 1.
    """
    h = real("h", h, allow_inf=True)
    k = real("k", k, allow_inf=True)
    r = correlation("rho", rho, closed=True)
    h, k, r = (np.array(a, dtype=float) for a in np.broadcast_arrays(h, k, r))
    shape = h.shape
    h, k, r = h.ravel(), k.ravel(), r.ravel()
    hp, kp = h > 0, k > 0
    # reflect each argument to <= 0: Phi2(h, k; r) = Phi(h) - Phi2(h, -k; -r), etc.
    a = np.where(hp, -h, h)
    b = np.where(kp, -k, k)
    rr = np.where(hp != kp, -r, r)
    L = _lower_orthant(a, b, rr)
    out = np.select(
        [~hp & ~kp, ~hp & kp, hp & ~kp],
        [L, ndtr(h) - L, ndtr(k) - L],
        default=(1.0 - ndtr(-h) - ndtr(-k)) + L,   # h, k > 0
    )
    return _out(np.clip(out, 0.0, 1.0).reshape(shape))


def _lower_orthant(a, b, r):
    """Phi2(a, b; r) for a, b <= 0 (Owen's formula with beta = 0)."""
    sr = np.sqrt((1.0 - r) * (1.0 + r))
    out = np.zeros_like(a)
    both0 = (a == 0) & (b == 0)
    out[both0] = 0.25 + np.arctan2(r[both0], sr[both0]) / (2 * np.pi)
    deg = (sr == 0) & ~both0
    # r = 1: Phi(min(a, b)); r = -1 with a, b <= 0: P(-b <= X <= a) = 0
    out[deg] = np.where(r[deg] > 0, ndtr(np.minimum(a[deg], b[deg])), 0.0)
    go = ~both0 & ~deg & np.isfinite(a) & np.isfinite(b)
    a, b, r, sr = a[go], b[go], r[go], sr[go]
    one_minus = 1.0 - r
    pos = r > 0
    num_a = np.where(pos, (b - a) + a * one_minus, b - r * a)   # k - rho h
    num_b = np.where(pos, (a - b) + b * one_minus, a - r * b)   # h - rho k
    term = np.zeros_like(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        ia = a < 0
        term[ia] += _wedge(-a[ia], num_a[ia] / (a[ia] * sr[ia]))
        ib = b < 0
        term[ib] += _wedge(-b[ib], num_b[ib] / (b[ib] * sr[ib]))
    out[go] = term
    return out                                   # a or b = -inf: 0


def _owen_w(H, A):
    """T(H, inf) - T(H, A) = Phi(-H)/2 - T(H, A) for H >= 0, A > 1, without cancellation.

    Owen's identity T(H, A) + T(A H, 1/A) = [Phi(H) + Phi(A H)]/2 - Phi(H) Phi(A H) (H, A >= 0)
    gives T(H, inf) - T(H, A) = T(A H, 1/A) - Phi(-A H) (1/2 - Phi(-H)): terms of the size of
    Phi(-A H), not of Phi(-H). A = inf gives 0.
    """
    with np.errstate(invalid="ignore"):
        t = np.where(H == 0, 0.0, A * H)
    return owens_t(t, 1.0 / A) - ndtr(-t) * (0.5 - ndtr(-H))


def _owens_t(H, A):
    """Owen's T(H, A) for H >= 0, as sign(A) [Phi(-H)/2 - _owen_w(H, |A|)] for large |A| H.

    There the leading term Phi(-H)/2 carries the value to full relative accuracy and the
    owens_t call only a correction smaller by ~exp(-(A^2 - 1) H^2 / 2) (scipy's owens_t is
    itself good to 1e-13..1e-16 relative, depending on the region). The switch requires a
    gain of at least 100: (A^2 - 1) H^2 > 2 ln 100.
    """
    out = np.empty_like(H)
    with np.errstate(invalid="ignore"):
        big = (A * A - 1.0) * H * H > 9.21
    Ab = np.abs(A[big])
    out[big] = np.sign(A[big]) * (0.5 * ndtr(-H[big]) - _owen_w(H[big], Ab))
    out[~big] = owens_t(H[~big], A[~big])
    return out


def _wedge(H, A):
    """Phi(-H)/2 - T(H, A) for H > 0 (= T(H, inf) - T(H, A)); _owen_w for A > 1."""
    out = np.empty_like(H)
    big = A > 1
    out[big] = _owen_w(H[big], A[big])
    out[~big] = 0.5 * ndtr(-H[~big]) - owens_t(H[~big], A[~big])
    return out


# --------------------------------------------------------------------------- Gaussian factors


def unloading_rate_moments(mean_P, std_P, static_wheel_load):
    """Mean and standard deviation of the wheel unloading rate, Zhang et al. (2021), Eq. (25).

    OL = (P0 - P)/P0 with P ~ N(mu_P, sigma_P^2): mu_OL = 1 - mu_P/P0, sigma_OL = sigma_P/P0.

    Parameters
    ----------
    mean_P, std_P : float or array_like
        Mean and standard deviation (>= 0) of the vertical wheel-rail force P (N).
    static_wheel_load : float or array_like
        Static wheel load P0 (> 0, N, same unit as P).

    Returns
    -------
    (mean, std) : tuple of float or ndarray
        Moments of the dimensionless unloading rate.

    Raises
    ------
    ValueError
        If a value is not finite, std_P < 0 or static_wheel_load <= 0.
    """
    mu = real("mean_P", mean_P)
    sd = nonnegative("std_P", std_P)
    p0 = positive("static_wheel_load", static_wheel_load)
    return _out(1.0 - mu / p0), _out(sd / p0 + np.zeros_like(mu))


def lateral_axle_force_moments(mean_Q, std_Q):
    """Mean and standard deviation of the lateral axle force, Zhang et al. (2021), Eq. (26).

    H = 2 Q (both wheels of the axle taken equal): mu_H = 2 mu_Q, sigma_H = 2 sigma_Q.

    Parameters
    ----------
    mean_Q, std_Q : float or array_like
        Mean and standard deviation (>= 0) of the lateral wheel-rail force Q (N).

    Returns
    -------
    (mean, std) : tuple of float or ndarray
        Moments of the lateral axle force (N).

    Raises
    ------
    ValueError
        If a value is not finite or std_Q < 0.
    """
    mu = real("mean_Q", mean_Q)
    sd = nonnegative("std_Q", std_Q)
    return _out(2.0 * mu), _out(2.0 * sd)


def normal_exceedance(limit, mean, std, two_sided=False):
    """Exceedance probability of a normal variable: P(X > limit) or P(|X| > limit).

    X ~ N(mean, std^2). Evaluated as Phi((mean - limit)/std) (+ Phi((-limit - mean)/std) when
    two-sided) with :func:`scipy.special.ndtr` of the (typically negative) arguments, so tail
    probabilities keep relative accuracy down to the underflow limit. Two-sided with
    limit < 0 gives 1; std = 0 gives the deterministic answer.

    Parameters
    ----------
    limit : float or array_like
        Limit value (unit of X, e.g. N for a force, dimensionless for a rate).
    mean, std : float or array_like
        Mean and standard deviation (>= 0) of X, unit of X.
    two_sided : bool, optional
        P(|X| > limit) if True, P(X > limit) if False (default).

    Returns
    -------
    float or ndarray
        Probability in [0, 1].

    Raises
    ------
    ValueError
        If a value is not finite or std < 0.
    """
    lim = real("limit", limit)
    mu = real("mean", mean)
    sd = nonnegative("std", std)
    lim, mu, sd = np.broadcast_arrays(lim, mu, sd)
    zero = sd == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(zero, (mu > lim).astype(float), ndtr((mu - lim) / sd))
        if not two_sided:
            return _out(up)
        down = np.where(zero, (mu < -lim).astype(float), ndtr((-lim - mu) / sd))
    return _out(np.where(lim < 0, 1.0, np.minimum(up + down, 1.0)))


for _f in (ratio_normal_pdf, ratio_normal_cdf, ratio_normal_sf, ratio_normal_ppf,
           ratio_normal_exceedance):
    _f.__doc__ = _f.__doc__.replace("    {params}\n", _RATIO_PARAMS.lstrip("\n"))
del _f

r"""First passage of a Gaussian response over a barrier during the crossing, and the distribution
of the maximum.

The nonstationary PEM gives, for every output X(t) (a Gaussian process) on a time grid t (s), its
mean μ(t), mean rate μ̇(t), standard deviation σ(t) (= σX), the standard deviation σ̇(t) (= σẊ)
of dX/dt and the correlation ρ(t) = cov(X, Ẋ)/(σX σẊ) (:func:`rate_correlation` turns the
PEM's ``cov_rate`` into ρ).  This module turns them into the probability that X leaves a safe
band at ANY time of the crossing, and into the distribution of max_t X(t) (or max_t |X(t)|).
Units: X in its own unit (m, m/s², a safety factor, ...), t in s, rates in 1/s.

Rice's crossing rate (nonstationary Gaussian process)
-----------------------------------------------------
Rice, S.O. (1944/45), "Mathematical analysis of random noise", Bell Syst. Tech. J. 23–24;
Madsen, Krenk & Lind, "Methods of Structural Safety", Prentice-Hall 1986 (out-crossing chapter);
Lutes & Sarkani, "Random Vibrations", Elsevier 2004 (chapter on crossings).  The mean rate of
up-crossings of a level b is ν⁺(b, t) = ∫₀^∞ ẋ p_XẊ(b, ẋ; t) dẋ.  For a Gaussian pair, X(t) = b
has density φ(u)/σX with u = (b − μX)/σX, and Ẋ given X = b is normal with

    mean m = μ̇X + ρ σẊ u,        standard deviation s = σẊ √(1 − ρ²),

so that ∫₀^∞ ẋ N(ẋ; m, s²) dẋ = s φ(m/s) + m Φ(m/s) and                                   (R.1)

    ν⁺(b, t) = (s/σX) φ(u) [φ(η) + η Φ(η)],      η = m/s = (μ̇X + ρ σẊ u)/s,

with φ, Φ the standard normal pdf and cdf.  For s → 0 (|ρ| = 1 or σẊ = 0), s [φ(η) + η Φ(η)]
tends to max(m, 0), which is used there.  Where σX = 0 the process is deterministic at that
instant; the rate is taken as 0 there (a deterministic exceedance is still caught by the
point-in-time bound (F.2) below).  For ρ = 0 and μ̇ = 0 this is the stationary form
ν⁺ = (1/2π)(σẊ/σX) e^{−u²/2}.

Down-crossings of a lower level a follow from X → −X (which keeps σX, σẊ and ρ):

    ν⁻(a, t) = (φ(u_a)/σX) [s φ(m_a/s) − m_a Φ(−m_a/s)],                                (R.2)
    u_a = (a − μX)/σX,  m_a = μ̇X + ρ σẊ u_a.

The safe domain here is a band  lower < X < upper  (either side may be ±∞).  Its out-crossing
rate is ν(t) = ν⁺(upper, t) + ν⁻(lower, t).  ``two_sided=True`` with ``barrier = b`` means the
band −b < X < b (the event |X| > b); ``two_sided=False`` means X < b.  Barriers are levels: for
a time-varying barrier b(t) pass the margin X − b(t) (mean μ − b, mean rate μ̇ − ḃ) with b = 0.

Poisson first-passage estimate
------------------------------
Assuming out-crossings form a (nonhomogeneous) Poisson stream (Madsen et al. 1986; Lutes &
Sarkani 2004, chapter on failure analysis), and that the process has to start inside the band to
fail by crossing,

    P_f(T) ≈ 1 − (1 − P₀) exp(−∫_{t₀}^{T} ν(t) dt),     P₀ = P(X(t₀) ∉ band).               (F.1)

The integral is the trapezoidal rule on the given grid.  Starting outside is *combined* with the
crossings as an independent first event (the survival is the product); this is exact when
crossings are rare and is what most references write.  Because every first-passage estimate must
be at least the largest point-in-time exceedance probability, the returned value is

    P_f = max( (F.1), max_t P(X(t) ∉ band) ).                                              (F.2)

The bound (F.2) costs nothing, is never wrong, makes the estimate exact for a deterministic
process (σ ≡ 0) and keeps max-CDFs from rising above the marginal CDFs at low levels, where the
Poisson assumption (and Vanmarcke's formula) breaks down.

Vanmarcke's clumping correction (narrow-band processes)
--------------------------------------------------------
Vanmarcke, E.H. (1975), "On the distribution of the first-passage time for normal stationary
random processes", J. Appl. Mech. 42:215–220; also Lutes & Sarkani (2004).  The crossings
of a narrow-band process come in clumps, one per excursion of its envelope, so (F.1) is
conservative.  With the spectral moments λ_k = ∫₀^∞ ω^k G(ω) dω of the one-sided spectrum G and
the bandwidth factor

    q = √(1 − λ1²/(λ0 λ2))   (0 for a pure sine, ≈ √(4ζ/π) for a lightly damped oscillator),   (F.3)

the (Cramér–Leadbetter) envelope up-crosses level u σX at the rate ν_A = √(2π) q u ν₀ e^{−u²/2},
ν₀ = (1/2π)√(λ2/λ0), i.e. √(2π) q u times the one-sided Rice rate ν⁺(b).  Vanmarcke's two-state
(Markov) model counts only the crossings that are the first of a clump ("qualified" envelope
crossings) and conditions on being inside the band; the hazard rate is

    h = ν_b [1 − exp(−x)] / [1 − exp(−u²/2)],                                              (F.4)

    one-sided barrier (X > b):          ν_b = ν⁺(b),         x = √(2π) q_e u,
    two-sided barrier (|X| > b, μ = 0):  ν_b = 2 ν⁺(b),      x = √(π/2) q_e u,

and P_f(T) = 1 − A exp(−h T) with A = 1 − exp(−u²/2) the probability that the envelope starts
below the barrier.  x = ν_A / ν_b is the ratio of envelope crossings to barrier crossings, so the
two-sided x is half the one-sided one (one envelope excursion serves both barriers).  Vanmarcke
fitted the empirical q_e = q^{1.2} (``bandwidth_exponent``) to simulations of the *two-sided*
(double-barrier) problem; using it for the one-sided problem as well is common practice, and the
narrow-band MC check in ``tests/test_first_passage.py`` supports it (for an oscillator with
ζ = 0.02 it is clearly closer to simulation than q_e = q, one- and two-sided).  For q → 1 and
high u, (F.4) tends to the Poisson rate.  (F.4) assumes a stationary zero-mean narrow-band
process and a high barrier (u ≳ 1.5); it is an approximation.
For wide-band processes it over-corrects: for ideal low-pass noise (q = 0.5), two-sided, u = 3, it
was measured 11 % below the simulated P_f, while Poisson was within 3 %; keep Poisson there.

Nonstationary generalisation used here (in the spirit of Corotis, Vanmarcke & Cornell (1972),
"First passage of nonstationary random processes", J. Eng. Mech. Div. ASCE 98:401–414): the
hazard is evaluated instant by instant,

    h(t) = ν(t) · f(t),     f = [1 − exp(−x(t))] / [1 − exp(−u_e(t)²/2)],                    (F.5)
    u_up = (upper − μ)/σX,  u_lo = (μ − lower)/σX,  u_e = min(u_up, u_lo),
    x = √(2π) q_e(t) u_e · e^{−u_e²/2} / (e^{−u_up²/2} + e^{−u_lo²/2}),

with ν(t) the full nonstationary Rice rate (R.1)+(R.2) and q(t) the (time-varying) bandwidth
factor.  The share e^{−u_e²/2}/(…) of the crossings due to the nearer barrier makes x = √(π/2) q_e u
for a symmetric band about the mean and x = √(2π) q_e u when the other barrier is far, so (F.5)
reduces exactly to (F.4) in both stationary cases.  f = ∞ (immediate failure) when the mean is
outside the band (u_e ≤ 0).  Then P_f = 1 − A exp(−∫ h dt) with A = 1 − exp(−u_e(t₀)²/2)
(A = 1 for a process starting at rest inside the band), again bounded below by (F.2).  For a
nonstationary output the PEM's instantaneous spectral moments (e.g. Michaelov, Sarkani & Lutes
(1999), Structural Safety 21:223–244) give q(t); the stationary q of the dominant mode is a
common, cruder choice.

Maximum over the crossing
-------------------------
P(max_t X ≤ y) = 1 − P_f(y) with the one-sided barrier y (``two_sided=True``: max_t |X| with the
band ±y).  :func:`maximum_quantile` inverts it by bracketing and a vectorised root
(:func:`reliability.roots.increasing_root`: false position safeguarded by bisection), e.g. at
p = 0.9985 (the EN 14363 estimate of a maximum).

The empirical checks of these estimates against Monte Carlo maxima are in
:mod:`reliability.empirical`.

All functions are numpy-vectorised; statistics carry time on the LAST axis.
"""

from __future__ import annotations


import numpy as np
from scipy import special

from .roots import gumbel_gap, increasing_root
from . import validation
from .validation import at_index, correlation, first_bad, nonnegative, number, real

__all__ = [
    "upcrossing_rate",
    "downcrossing_rate",
    "crossing_rate",
    "rate_correlation",
    "bandwidth_factor",
    "first_passage_probability",
    "maximum_cdf",
    "maximum_quantile",
]

_SQRT_2PI = np.sqrt(2.0 * np.pi)
_METHODS = ("poisson", "vanmarcke")
_CORR_SLACK = 1e-9  # |ρ| up to 1 + this (round-off of cov/(σ σ̇)) is clipped to 1


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------

def _statistics(mean, std, mean_rate, std_rate, corr_rate):
    """Validated float arrays (μ, σ, μ̇, σ̇, ρ), not yet broadcast."""
    mu = real("mean", mean)
    sd = nonnegative("std", std, "a standard deviation")
    mu_dot = real("mean_rate", mean_rate)
    sd_dot = nonnegative("std_rate", std_rate, "the standard deviation of dX/dt")
    rho = correlation("corr_rate", corr_rate, closed=True, slack=_CORR_SLACK)
    return mu, sd, mu_dot, sd_dot, np.clip(rho, -1.0, 1.0)


def _time_grid(time):
    t = real("time", time)
    if t.ndim != 1:
        raise ValueError(f"time has shape {t.shape}: must be a 1-D array of instants (s)")
    if t.size > 1 and not (np.diff(t) > 0).all():
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise ValueError(f"time[{i + 1}] = {number(t[i + 1])} after time[{i}] = {number(t[i])}: "
                         "must be strictly increasing (s)")
    return t


def _time_statistics(time, mean, std, mean_rate, std_rate, corr_rate):
    """Time grid and the statistics broadcast to a common shape (..., n_time)."""
    t = _time_grid(time)
    arrays = _statistics(mean, std, mean_rate, std_rate, corr_rate)
    names = ("mean", "std", "mean_rate", "std_rate", "corr_rate")
    for name, a in zip(names, arrays):
        if a.ndim and a.shape[-1] not in (1, t.size):
            raise ValueError(f"{name} has shape {a.shape}: its last axis must be the time axis "
                             f"(length {t.size}, as time) or 1")
    try:
        shape = np.broadcast_shapes(*(a.shape for a in arrays), (t.size,))
    except ValueError:
        raise ValueError("mean, std, mean_rate, std_rate, corr_rate have shapes "
                         f"{[a.shape for a in arrays]}: must broadcast together") from None
    return t, tuple(np.broadcast_to(a, shape) for a in arrays)


def _band(barrier, two_sided, lower, upper):
    """(lower, upper) level arrays of the safe band lower < X < upper (±inf for no barrier)."""
    if barrier is not None:
        if lower is not None or upper is not None:
            raise ValueError("barrier and lower=/upper= were both given: give either barrier "
                             "(with two_sided) or the band lower=/upper=, not both")
        b = real("barrier", barrier, allow_inf=True)
        if two_sided:
            if (b < 0).any():
                i = first_bad(b < 0)
                raise ValueError(f"barrier = {number(b[i])}{at_index(b, i)}: must be >= 0 when "
                                 "two_sided=True (the band is -barrier < X < barrier)")
            return -b, b
        return np.full_like(b, -np.inf), b
    if lower is None and upper is None:
        raise ValueError("barrier = None: give a barrier, or lower= and/or upper=")
    if two_sided:
        raise ValueError("two_sided=True with lower=/upper=: the band is already given; "
                         "leave two_sided=False")
    lo = np.asarray(-np.inf) if lower is None else real("lower", lower, allow_inf=True)
    up = np.asarray(np.inf) if upper is None else real("upper", upper, allow_inf=True)
    lo, up = np.broadcast_arrays(lo, up)
    if (lo >= up).any():
        i = first_bad(lo >= up)
        raise ValueError(f"lower = {number(lo[i])} >= upper = {number(up[i])}{at_index(lo, i)}: "
                         "must be lower < upper")
    return lo, up


# --------------------------------------------------------------------------------------------
# crossing rates
# --------------------------------------------------------------------------------------------

def _expected_positive_part(m, s):
    """E[max(V, 0)] for V ~ N(m, s²): s φ(m/s) + m Φ(m/s), and max(m, 0) for s = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = m / s
        g = s * np.exp(-0.5 * eta**2) / _SQRT_2PI + m * special.ndtr(eta)
    return np.where(s > 0, g, np.maximum(m, 0.0))


def _upcrossing(level, mu, sd, mu_dot, sd_dot, rho):
    """Rice rate (R.1) on validated, broadcastable arrays; 0 where σ = 0 or the level is ±inf."""
    level, mu, sd, mu_dot, sd_dot, rho = np.broadcast_arrays(level, mu, sd, mu_dot, sd_dot, rho)
    ok = (sd > 0) & np.isfinite(level)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(ok, (level - mu) / np.where(ok, sd, 1.0), 0.0)
        s = sd_dot * np.sqrt(np.maximum(1.0 - rho**2, 0.0))
        m = mu_dot + rho * sd_dot * u
        nu = np.exp(-0.5 * u**2) / _SQRT_2PI / np.where(ok, sd, 1.0) * _expected_positive_part(m, s)
    return np.where(ok, nu, 0.0)


def upcrossing_rate(barrier, mean, std, mean_rate, std_rate, corr_rate):
    r"""Rice's mean rate of up-crossings of ``barrier`` by a (nonstationary) Gaussian process.

    ν⁺(b, t) = (s/σX) φ(u) [φ(η) + η Φ(η)],  u = (b − μ)/σX,  s = σẊ √(1 − ρ²),
    η = (μ̇ + ρ σẊ u)/s  — Eq. (R.1) of the module docstring (Rice 1944/45; Madsen, Krenk &
    Lind 1986; Lutes & Sarkani 2004).

    Parameters
    ----------
    barrier : array_like
        Level b (unit of X); ±inf gives 0.  Plain numpy broadcasting against the statistics
        (which have time on the last axis), e.g. ``barrier[:, None]`` for several levels.
    mean, std : array_like
        μX(t) and σX(t) >= 0 (unit of X).  Where σX = 0 the rate is 0.
    mean_rate, std_rate : array_like
        μ̇X(t) and σẊ(t) >= 0 (unit of X per s).
    corr_rate : array_like
        ρ(t) = cov(X, Ẋ)/(σX σẊ) in [−1, 1] (see :func:`rate_correlation`).

    Returns
    -------
    numpy.ndarray
        ν⁺ (1/s), the broadcast shape of the inputs.

    Raises
    ------
    ValueError
        For empty or non-finite statistics, NaN barriers, negative ``std``/``std_rate`` or
        |``corr_rate``| > 1.
    """
    b = real("barrier", barrier, allow_inf=True)
    return _upcrossing(b, *_statistics(mean, std, mean_rate, std_rate, corr_rate))


def downcrossing_rate(barrier, mean, std, mean_rate, std_rate, corr_rate):
    r"""Rice's mean rate of down-crossings of ``barrier`` (Eq. (R.2)): ν⁺ of −X at −barrier.

    Same parameters and units as :func:`upcrossing_rate`; −inf gives 0.
    """
    b = real("barrier", barrier, allow_inf=True)
    mu, sd, mu_dot, sd_dot, rho = _statistics(mean, std, mean_rate, std_rate, corr_rate)
    return _upcrossing(-b, -mu, sd, -mu_dot, sd_dot, rho)


def crossing_rate(barrier, mean, std, mean_rate, std_rate, corr_rate, *, two_sided=False,
                  lower=None, upper=None):
    r"""Mean rate (1/s) at which X leaves the safe band, pointwise in time.

    ν(t) = ν⁺(upper, t) + ν⁻(lower, t) (Eqs. (R.1), (R.2)).  The band is

    * ``two_sided=False``: X < ``barrier`` (up-crossings of the barrier only);
    * ``two_sided=True``: −``barrier`` < X < ``barrier`` (up-crossings of +b plus down-crossings
      of −b, the event |X| > b, e.g. for a safety factor about zero); ``barrier`` >= 0;
    * ``barrier=None, lower=a, upper=b``: a < X < b, asymmetric (either may be omitted or ±inf:
      ``lower`` alone counts down-crossings of ``lower`` only).

    Parameters and broadcasting as in :func:`upcrossing_rate`.
    """
    lo, up = _band(barrier, two_sided, lower, upper)
    mu, sd, mu_dot, sd_dot, rho = _statistics(mean, std, mean_rate, std_rate, corr_rate)
    return (_upcrossing(up, mu, sd, mu_dot, sd_dot, rho)
            + _upcrossing(-lo, -mu, sd, -mu_dot, sd_dot, rho))


def rate_correlation(cov_rate, std, std_rate):
    r"""ρ = cov(X, Ẋ)/(σX σẊ) from the PEM's ``cov_rate``; 0 where σX σẊ = 0.

    Parameters
    ----------
    cov_rate : array_like
        cov(X, Ẋ) (unit of X² per s).
    std, std_rate : array_like
        σX (unit of X) and σẊ (unit of X per s), >= 0.

    Returns
    -------
    numpy.ndarray
        ρ clipped to [−1, 1] (round-off of the PEM sums can give |ρ| slightly above 1).
    """
    c = real("cov_rate", cov_rate)
    sd = nonnegative("std", std, "a standard deviation")
    sd_dot = nonnegative("std_rate", std_rate, "the standard deviation of dX/dt")
    den = sd * sd_dot
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(den > 0, c / np.where(den > 0, den, 1.0), 0.0)
    return np.clip(rho, -1.0, 1.0)


def bandwidth_factor(lambda0, lambda1, lambda2):
    r"""Vanmarcke's bandwidth factor q = √(1 − λ1²/(λ0 λ2)) (Vanmarcke 1975; Eq. (F.3) above).

    Parameters
    ----------
    lambda0, lambda1, lambda2 : array_like
        Spectral moments λ_k = ∫₀^∞ ω^k G(ω) dω of the one-sided spectrum G(ω) (ω in rad/s;
        λ0 = σX², units X², X²/s, X²/s²), or the instantaneous moments of a nonstationary output.
        λ0, λ2 >= 0.

    Returns
    -------
    numpy.ndarray
        q in [0, 1] (0: pure sine, ≈ √(4ζ/π) for an oscillator of damping ratio ζ ≪ 1, 0.5 for
        ideal low-pass white noise).  Where λ0 λ2 = 0 (no response yet, or no velocity: no
        crossings) q = 1, the end at which Vanmarcke's correction of the crossing rate is least.
    """
    l0 = nonnegative("lambda0", lambda0, "a spectral moment of order 0")
    l1 = real("lambda1", lambda1)
    l2 = nonnegative("lambda2", lambda2, "a spectral moment of order 2")
    den = l0 * l2
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(den > 0, l1**2 / np.where(den > 0, den, 1.0), 0.0)
    return np.sqrt(np.clip(1.0 - ratio, 0.0, 1.0))


# --------------------------------------------------------------------------------------------
# first passage
# --------------------------------------------------------------------------------------------

def _margins(lo, up, mu, sd):
    """Standardised distances u_up = (upper − μ)/σ, u_lo = (μ − lower)/σ; ±inf where σ = 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = sd > 0
        den = np.where(pos, sd, 1.0)
        u_up = np.where(pos, (up - mu) / den, np.where(up >= mu, np.inf, -np.inf))
        u_lo = np.where(pos, (mu - lo) / den, np.where(mu >= lo, np.inf, -np.inf))
        # an infinite barrier with σ > 0 gives ±inf already (inf − inf cannot occur: μ is finite)
    return u_up, u_lo


def _trapezoid(y, t):
    if t.size < 2:
        return np.zeros(y.shape[:-1])
    return 0.5 * np.sum((y[..., 1:] + y[..., :-1]) * np.diff(t), axis=-1)


def _vanmarcke_factor(u_up, u_lo, q_e):
    """Clumping factor f of Eq. (F.5) (inf where u_e <= 0)."""
    u_e = np.minimum(u_up, u_lo)
    u_o = np.maximum(u_up, u_lo)
    ok = (u_e > 0) & np.isfinite(u_e)
    ue = np.where(ok, u_e, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        share = 1.0 / (1.0 + np.exp(-0.5 * (u_o - ue) * (u_o + ue)))   # inf u_o -> 1
        x = _SQRT_2PI * q_e * ue * np.where(ok, share, 1.0)
        f = -np.expm1(-x) / -np.expm1(-0.5 * ue**2)
    return np.where(ok, f, np.where(u_e > 0, 0.0, np.inf))   # u_e = +inf: no crossing possible


def first_passage_probability(barrier, time, mean, std, mean_rate, std_rate, corr_rate, *,
                              two_sided=False, lower=None, upper=None, bandwidth=None,
                              method="poisson", bandwidth_exponent=1.2):
    r"""Probability that X(t) leaves the safe band at least once during ``time``.

    ``method="poisson"``: Eq. (F.1); ``method="vanmarcke"``: Eq. (F.5) with Vanmarcke's clumping
    correction (needs ``bandwidth``); both bounded below by max_t P(X(t) outside), Eq. (F.2).
    See the module docstring for the derivations, the treatment of the start (P₀ for Poisson,
    the envelope probability A for Vanmarcke) and when each applies.

    Parameters
    ----------
    barrier : array_like or None
        Barrier level(s) b (unit of X), constant in time.  Its shape broadcasts against the
        leading (non-time) shape of the statistics, e.g. shape (n_levels,) with 1-D statistics,
        or (n_outputs,) with statistics (n_outputs, n_time).  ``None`` with ``lower=``/``upper=``.
    time : array_like
        Strictly increasing 1-D time grid (s) of the crossing.
    mean, std, mean_rate, std_rate, corr_rate : array_like
        μX, σX, μ̇X, σẊ, ρ on the grid (time on the last axis; see :func:`upcrossing_rate`).
    two_sided : bool
        False: the band X < b; True: |X| < b (b >= 0).
    lower, upper : array_like, optional
        An asymmetric band lower < X < upper instead of ``barrier`` (same broadcasting).
    bandwidth : array_like, optional
        Vanmarcke's q in [0, 1] (:func:`bandwidth_factor`), broadcasting against the statistics
        (time last; a scalar for a stationary process).  Required for ``method="vanmarcke"``.
    method : {"poisson", "vanmarcke"}
        Poisson: independent crossings, conservative for narrow-band processes, good for
        wide-band ones at high barriers; Vanmarcke: clumping-corrected, for narrow-band processes
        (q ≲ 0.3, e.g. a lightly damped mode) and high barriers (u ≳ 1.5).
    bandwidth_exponent : float
        q_e = q ** bandwidth_exponent; Vanmarcke's empirical 1.2 by default, 1 for the
        theoretical value.

    Returns
    -------
    numpy.ndarray
        P_f in [0, 1], shape broadcast(barrier shape, statistics shape without time).
    """
    if method not in _METHODS:
        raise ValueError(f"method = {method!r}: must be one of {_METHODS}")
    t, (mu, sd, mu_dot, sd_dot, rho) = _time_statistics(time, mean, std, mean_rate, std_rate,
                                                        corr_rate)
    lo, up = _band(barrier, two_sided, lower, upper)
    lo, up = lo[..., None], up[..., None]              # constant in time
    try:
        lead = np.broadcast_shapes(lo.shape, mu.shape)
    except ValueError:
        raise ValueError(f"barrier has shape {lo.shape[:-1]}: must broadcast against the "
                         f"leading (non-time) shape {mu.shape[:-1]} of the statistics") from None
    nu = (_upcrossing(up, mu, sd, mu_dot, sd_dot, rho)
          + _upcrossing(-lo, -mu, sd, -mu_dot, sd_dot, rho))
    u_up, u_lo = _margins(lo, up, mu, sd)
    u_up, u_lo = np.broadcast_to(u_up, lead), np.broadcast_to(u_lo, lead)
    outside = special.ndtr(-u_up) + special.ndtr(-u_lo)   # P(X(t) outside the band)
    if method == "poisson":
        with np.errstate(divide="ignore"):
            log_start = np.log1p(-np.minimum(outside[..., 0], 1.0))  # log(1 - P0), exact for tiny P0
        exponent = _trapezoid(nu, t)
    else:
        if bandwidth is None:
            raise ValueError("bandwidth = None: method='vanmarcke' needs the bandwidth factor q "
                             "in [0, 1] (see bandwidth_factor)")
        q = validation.probability("bandwidth", bandwidth, open_interval=False)
        e = real("bandwidth_exponent", bandwidth_exponent)
        if e.ndim or e <= 0:
            raise ValueError(f"bandwidth_exponent = {bandwidth_exponent!r}: must be a number > 0")
        try:
            q_e = np.broadcast_to(q**e, np.broadcast_shapes(q.shape, lead))
        except ValueError:
            raise ValueError(f"bandwidth has shape {q.shape}: must broadcast against the "
                             f"statistics (shape {lead}, time last)") from None
        with np.errstate(invalid="ignore"):
            hazard = np.where(nu > 0, nu * _vanmarcke_factor(u_up, u_lo, q_e), 0.0)  # 0·inf -> 0
        u_e0 = np.minimum(u_up, u_lo)[..., 0]
        start_inside = np.where(u_e0 > 0, -np.expm1(-0.5 * np.where(u_e0 > 0, u_e0, 0.0) ** 2), 0.0)
        with np.errstate(divide="ignore"):
            log_start = np.log(start_inside)
        with np.errstate(invalid="ignore"):
            exponent = _trapezoid(hazard, t)
    with np.errstate(over="ignore", invalid="ignore"):
        # 1 - (start inside) exp(-integral), with expm1 so that probabilities below 1e-16 survive
        p_f = -np.expm1(log_start - exponent)
    return np.clip(np.maximum(p_f, outside.max(axis=-1)), 0.0, 1.0)


def maximum_cdf(level, time, mean, std, mean_rate, std_rate, corr_rate, *, two_sided=False,
                bandwidth=None, method="poisson", bandwidth_exponent=1.2):
    r"""P(max_t X(t) <= level) = 1 − P_f(level) (``two_sided=True``: P(max_t |X(t)| <= level)).

    Parameters as in :func:`first_passage_probability` (``level`` in place of ``barrier``; with
    ``two_sided=True`` a negative level gives 0).

    Returns
    -------
    numpy.ndarray
        CDF values, shape broadcast(level shape, statistics shape without time).
    """
    y = real("level", level, allow_inf=True)
    if two_sided:
        neg = y < 0
        p_f = first_passage_probability(np.where(neg, 0.0, y), time, mean, std, mean_rate,
                                        std_rate, corr_rate, two_sided=True, bandwidth=bandwidth,
                                        method=method, bandwidth_exponent=bandwidth_exponent)
        return np.where(np.broadcast_to(neg, p_f.shape), 0.0, 1.0 - p_f)
    return 1.0 - first_passage_probability(y, time, mean, std, mean_rate, std_rate, corr_rate,
                                           bandwidth=bandwidth, method=method,
                                           bandwidth_exponent=bandwidth_exponent)


def maximum_quantile(probability, time, mean, std, mean_rate, std_rate, corr_rate, *,
                     two_sided=False, bandwidth=None, method="poisson", bandwidth_exponent=1.2,
                     rtol=1e-10, max_iter=200):
    r"""Level y with P(max_t X <= y) = ``probability`` (e.g. 0.9985), for many outputs at once.

    Bracketing then a vectorised bracketed root (:func:`reliability.roots.increasing_root`) of y ↦
    :func:`maximum_cdf` (y) − p: the bracket starts at [max_t μ, max_t μ + max_t σ] (two-sided:
    [0, max_t |μ| + max_t σ]) and is widened by doubling until the CDF changes sign across it;
    it is then narrowed for every output at once until its width is below ``rtol`` · max_t σ.
    The CDF estimates are monotone in y above the mean path (the case of interest, p > 0.5), and
    the root finder returns a root inside the bracket in any case.

    Parameters
    ----------
    probability : array_like
        p in (0, 1); broadcasts against the leading (non-time) shape of the statistics.
    time, mean, std, mean_rate, std_rate, corr_rate
        As in :func:`maximum_cdf`.
    two_sided, bandwidth, method, bandwidth_exponent
        As in :func:`maximum_cdf`.
    rtol : float
        Bracket width at convergence, relative to max_t σ (or to max(|max_t μ|, 1) when σ ≡ 0).
    max_iter : int
        Bound on the doubling and bisection steps.

    Returns
    -------
    numpy.ndarray
        The quantile of the maximum (unit of X), shape broadcast(p shape, statistics shape
        without time).
    """
    p = validation.probability("probability", probability)
    t, (mu, sd, mu_dot, sd_dot, rho) = _time_statistics(time, mean, std, mean_rate, std_rate,
                                                        corr_rate)
    shape = np.broadcast_shapes(p.shape, mu.shape[:-1])
    p = np.broadcast_to(p, shape)
    kw = dict(two_sided=two_sided, bandwidth=bandwidth, method=method,
              bandwidth_exponent=bandwidth_exponent)

    def cdf(y):
        return maximum_cdf(y, t, mu, sd, mu_dot, sd_dot, rho, **kw)

    centre = (np.abs(mu) if two_sided else mu).max(axis=-1)
    scale = sd.max(axis=-1)
    scale = np.where(scale > 0, scale, np.maximum(np.abs(centre), 1.0))
    centre, scale = np.broadcast_to(centre, shape), np.broadcast_to(scale, shape)
    lo = np.zeros(shape) if two_sided else centre.copy()
    hi = centre + scale
    step = scale.copy()
    for _ in range(max_iter):                      # widen upwards until cdf(hi) >= p
        short = cdf(hi) < p
        if not short.any():
            break
        step = np.where(short, 2 * step, step)
        hi = np.where(short, centre + step, hi)
    else:
        raise ValueError(f"probability = {number(p.max())}: no level found with a CDF that high "
                         f"within {max_iter} doublings")
    step = scale.copy()
    for _ in range(max_iter):                      # widen downwards until cdf(lo) < p
        over = cdf(lo) >= p
        if two_sided:
            over &= lo > 0                         # cdf(0-) = 0: the root is 0 if cdf(0) >= p
        if not over.any():
            break
        lo = np.where(over, np.maximum(centre - step, 0.0) if two_sided else centre - step, lo)
        step = np.where(over, 2 * step, step)
    else:
        raise ValueError(f"probability = {number(p.min())}: no level found with a CDF that low "
                         f"within {max_iter} doublings")
    if two_sided:
        hi = np.where((lo == 0) & (cdf(lo) >= p), 0.0, hi)   # the root is 0: a closed bracket
    return increasing_root(lambda y: gumbel_gap(cdf(y), p), lo, hi, rtol * scale, max_iter)

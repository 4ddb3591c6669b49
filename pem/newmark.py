"""The time-integration schemes of the coupled system: Newmark's rule, its modal pre-warping
and its step limit.

Newmark's rule with gamma = 1/2 in its acceleration form, with the matrices evaluated at
t_{n+1}: with the predictors

    x~ = x_n + dt v_n + (1/2 - beta) dt^2 a_n,    v~ = v_n + dt/2 a_n,
    (M + dt/2 C + beta dt^2 K) a_{n+1} = F_{n+1} - C v~ - K x~,                              (S.3)
    x_{n+1} = x~ + beta dt^2 a_{n+1},     v_{n+1} = v~ + dt/2 a_{n+1}.

The scheme (``scheme`` of :class:`pem.system.TrainBridgeSystem`, the case key
``analysis.integrator``) sets beta:

* ``"fox-goodwin"`` (the default), beta = 1/12. For gamma = 1/2 Newmark's rule is the
  three-term recurrence x_{n+1} - 2 x_n + x_{n-1} = dt^2 (beta a_{n+1} + (1 - 2 beta) a_n +
  beta a_{n-1}). So a harmonic of circular frequency W has, in its discrete steady state,
  a = -W_e^2 x and v = i W_v x, with

      W_e^2 = (4/dt^2) sin^2(W dt/2) / (1 - 4 beta sin^2(W dt/2)),
      W_v = W_e^2 / ((2/dt) tan(W dt/2)).                                                  (S.5)

  With beta = 1/12, W_e = W (1 + O((W dt)^4)): the period error is fourth order, against
  (W dt)^2/12 for beta = 1/4. The velocity relation stays second order, W_v = W (1 - (W dt)^2/12
  + ...). Each bridge mode is therefore given the modal stiffness and damping of the scheme,
  w'^2 = W_e^2(w) and c' = c w / W_v(w) (:func:`prewarped_modes`). Its discrete response
  1/(w'^2 - W_e^2 + i c' W_v) then equals the continuous one, 1/(w^2 - W^2 + i c W), at W = w:
  the resonance lies where it should, with its peak and half-power width, and near it the
  error is of fourth order (the peak and width are exact only as w dt -> 0: at w dt = 2.3 the
  width is 60 % too large, which is why the step is limited). Newmark's rule with beta = 1/12
  is conditionally stable, for w_max dt < sqrt(6); a pre-warped mode stays within it for any
  w dt < pi, and the system limits the step so that a bound on the coupled system's highest
  frequency stays within 90 % of it (:func:`max_time_step`: about 2.5 ms for the paper bridge).
* ``"average-acceleration"``, beta = 1/4: the trapezoidal rule, unconditionally stable and of
  second order. It has no modal pre-warping: it is the textbook scheme, kept as a reference.
"""

from __future__ import annotations

import numpy as np

from .vehicle import VehicleUnit

__all__ = ["SCHEMES", "DEFAULT_SCHEME", "STABILITY_SHARE", "TimeStepError", "newmark_harmonic", "prewarped_modes",
           "frequency_bound", "max_time_step", "check_time_step"]

#: Newmark's beta of each time-integration scheme (gamma = 1/2 in both; module docstring).
SCHEMES = {"fox-goodwin": 1.0 / 12.0, "average-acceleration": 0.25}
DEFAULT_SCHEME = "fox-goodwin"
#: Share of Newmark's stability limit w_max dt < 1 / sqrt(gamma/2 - beta) that the time step may
#: use (:func:`max_time_step`): the bound of :func:`frequency_bound` holds for the system frozen
#: at each time, and the margin covers its variation in time and the pre-warping's distortion of
#: the highest modes.
STABILITY_SHARE = 0.9


class TimeStepError(ValueError):
    """The time step exceeds the step limit of a conditionally stable scheme
    (:func:`max_time_step`); ``f_top``: the highest mode it is set by (Hz)."""

    def __init__(self, dt: float, dt_max: float, f_top: float, scheme: str):
        self.dt, self.dt_max, self.f_top, self.scheme = dt, dt_max, f_top, scheme
        super().__init__(f"dt = {dt:g} s: beyond the {scheme} scheme's step limit {dt_max:.6g} s "
                         f"for the highest mode ({f_top:.6g} Hz)")


def newmark_harmonic(omega, dt: float, beta: float):
    """(W_e^2, W_v) of Newmark's rule (gamma = 1/2, ``beta``) for a harmonic of circular frequency
    ``omega`` (rad/s) advanced at step ``dt``: in the discrete steady state a = -W_e^2 x and
    v = i W_v x (module docstring, Eq. (S.5)). Requires 0 < omega dt < pi."""
    w = np.asarray(omega, dtype=float)
    s2 = np.sin(w * dt / 2) ** 2
    we2 = (4.0 / dt**2) * s2 / (1.0 - 4.0 * beta * s2)
    return we2, we2 / ((2.0 / dt) * np.tan(w * dt / 2))


def prewarped_modes(omega, damping, dt: float, beta: float):
    """Modal stiffness w'^2 (rad^2/s^2) and damping c' (1/s) that Newmark's rule (gamma = 1/2,
    ``beta``) at step ``dt`` integrates so that each mode q'' + c q' + w^2 q = f responds at its
    natural frequency w exactly as the continuous mode: w'^2 = W_e^2(w), c' = c w / W_v(w)
    (Eq. (S.5)). ``omega`` (rad/s, > 0) and ``damping`` c = 2 zeta w (1/s) per mode."""
    w = np.asarray(omega, dtype=float)
    if not np.all((w > 0) & (w * dt < np.pi)):
        raise ValueError(f"prewarped_modes: every omega must be in (0, pi / dt) = (0, {np.pi / dt:.6g}) rad/s")
    we2, wv = newmark_harmonic(w, dt, beta)
    return we2, np.asarray(damping, dtype=float) * w / wv


def frequency_bound(unit: VehicleUnit, omega2_max: float, shape_sq_max: float, n_axles: int) -> float:
    """Upper bound of the highest natural frequency (rad/s) of the coupled undamped system frozen
    at any time.

    With lumped masses, M(t) >= M0 = diag(M_ff, I) (the wheelsets only add mass to the modes)
    and K(t) = P^T K_u P + diag(0, w^2), P = diag(I, Gamma) (Eq. (S.2)). Rayleigh's quotient and
    Weyl's inequality give w_max^2 <= max w_i^2 + lambda_max(K_u, diag(M_ff, I / g^2)), where
    g^2 >= ||Gamma||^2 is bounded by n_axles * max_x sum over modes and contact components of
    phi^2 (``shape_sq_max``; the Frobenius norm of Gamma with every axle at the worst point).
    """
    nf = unit.n_free
    d = np.concatenate([1.0 / np.diag(unit.M)[:nf], np.full(unit.n_prescribed, n_axles * shape_sq_max)])
    lam = np.abs(np.linalg.eigvals(d[:, None] * unit.K)).max(initial=0.0)
    return float(np.sqrt(omega2_max + lam))


def max_time_step(unit: VehicleUnit, bridge, n_axles: int, scheme: str) -> float:
    """The largest step (s) that ``scheme`` accepts for a train of ``n_axles`` wheelsets of
    ``unit`` on ``bridge`` (modes with ``frequencies_hz`` and ``track_shapes``, or None for
    rigid track); inf for the trapezoidal rule.

    For the Fox-Goodwin scheme the bound of :func:`frequency_bound` on the modes as the scheme
    integrates them (:func:`prewarped_modes`) may reach :data:`STABILITY_SHARE` of the stability
    limit 1 / sqrt(1/4 - beta) = sqrt(6). A pre-warped mode alone stays within sqrt(6) for any
    w dt < pi, but as w dt grows towards pi its integrated stiffness W_e^2 departs from w^2 (its
    static flexibility 2 % off at w dt = 1.5, 15 % at 2.3) and the suspension's share takes it
    over the limit, so the rule limits how coarsely the bridge's highest mode may be stepped
    (w dt <= 2.39 without the suspension's share). dt * bound grows with dt, so the limit is
    found by bisection. The shapes are sampled every 5 cm along the deck."""
    beta = SCHEMES[scheme]
    if beta >= 0.25:
        return np.inf  # unconditionally stable
    limit = STABILITY_SHARE / np.sqrt(0.25 - beta)  # the largest admissible w_bound dt
    w_top = _top_mode(unit, bridge, n_axles)
    if bridge is None or not len(bridge.frequencies_hz):
        return limit / w_top if w_top > 0 else np.inf
    x = np.arange(bridge.deck_start, bridge.deck_end + 0.05, 0.05)
    share = frequency_bound(unit, 0.0, float((bridge.track_shapes(x) ** 2).sum(axis=(0, 2)).max()), n_axles) ** 2

    def excess(dt):
        return dt * np.sqrt(newmark_harmonic(w_top, dt, beta)[0] + share) - limit

    lo, hi = 0.0, np.pi / w_top * (1 - 1e-12)  # beyond the Nyquist frequency the pre-warping aliases
    if excess(hi) <= 0:  # pragma: no cover (W_e dt -> sqrt(6) as w dt -> pi)
        return hi
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) <= 0 else (lo, mid)
    return lo


def _top_mode(unit: VehicleUnit, bridge, n_axles: int) -> float:
    """The highest mode that sets the step limit (rad/s): the bridge's, or on rigid track the
    bound of the vehicle's (:func:`frequency_bound`)."""
    if bridge is not None and len(bridge.frequencies_hz):
        return 2 * np.pi * float(np.max(bridge.frequencies_hz))
    return frequency_bound(unit, 0.0, 0.0, n_axles)


def check_time_step(unit, bridge, n_axles: int, dt: float, scheme: str) -> None:
    """Raise :class:`TimeStepError` if ``dt`` exceeds :func:`max_time_step`; ``unit``: a
    :class:`pem.vehicle.VehicleUnit`, or a sequence of them (the unit types of a mixed train: the
    smallest of their limits)."""
    units = (unit,) if isinstance(unit, VehicleUnit) else tuple(unit)
    limits = [max_time_step(u, bridge, n_axles, scheme) for u in units]
    k = int(np.argmin(limits))
    if dt > limits[k]:
        raise TimeStepError(dt, limits[k], _top_mode(units[k], bridge, n_axles) / (2 * np.pi), scheme)

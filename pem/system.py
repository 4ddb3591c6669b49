"""Coupled train–bridge system and its many-column Newmark integrator.

Zhang et al. (2021), Eqs. (2)-(8); corrections of docs/paper_corrections.md, section 1.

Coupling (assumptions A1-A4)
----------------------------
The train is ``n_units`` identical vehicle units (:mod:`pem.vehicle`) moving at constant speed V.
The bridge is represented by its mass-normalised modes q (:mod:`pem.bridge`):

    q'' + diag(c_i) q' + diag(w_i^2) q = f_q.

The prescribed contact coordinates of wheelset j, X_p,j = [z_w, r_x,w, y_rail], follow the
rail plus the irregularity s_j = [delta, beta, eps] at the wheelset's position x_j(t):

    X_p,j(t) = Gamma_j(t) q(t) + s_j(t),    Gamma_j = [phi_z(x_j); phi_rx(x_j); phi_y(x_j)],   (S.1)

with phi the mode shapes at the track (vertical at the track centre, roll, lateral at the rail
top; zero where the wheelset is off the bridge, i.e. on rigid track). As in Eqs. (5)-(8), the
rail velocity and acceleration under a wheel are Gamma q' and Gamma q'' (the weights p, q of A4
are frozen within a time step; convective terms V dGamma/dx are neglected). Substituting (S.1)
into the units' extended equations (V.3) gives the coupled, time-variant system in
x = [x_f (vehicle free DOFs); q]:

    M(t) x'' + C(t) x' + K(t) x = F(t),
    A(t) = [[A_ff, A_fp Gamma], [Gamma^T A_pf, A_b + Gamma^T A_pp Gamma]],   A in {M, C, K},
    F(t) = -[[I], [Gamma^T]] (M_:p s'' + C_:p s' + K_:p s + g lambda_0),                      (S.2)

where A_ff, A_fp, ... are block-diagonal over units and constant, and g = 1 for a column
that carries the train's weight (the deterministic run) and 0 for a pure irregularity column.
The three irregularity terms of (S.2) are the pseudo-excitations of Eqs. (12)-(14), applied to
every wheelset through its own coupling (Eqs. (5)-(8)).

Time integration
----------------
Newmark's rule with gamma = 1/2 in its acceleration form, with the matrices evaluated at
t_{n+1}: with the predictors

    x~ = x_n + dt v_n + (1/2 - beta) dt^2 a_n,    v~ = v_n + dt/2 a_n,
    (M + dt/2 C + beta dt^2 K) a_{n+1} = F_{n+1} - C v~ - K x~,                              (S.3)
    x_{n+1} = x~ + beta dt^2 a_{n+1},     v_{n+1} = v~ + dt/2 a_{n+1}.

The scheme (``scheme``, the case key ``analysis.integrator``) sets beta:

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

It is algebraically the displacement form K^ x_{n+1} = F + M u + C w (K^ = M^ / (beta dt^2)) but
solves for the acceleration directly, so no acceleration is recovered as the small difference
a0 x_{n+1} - u_n of two large numbers: the state keeps its relative precision, which makes
single precision (``dtype=np.float32``) usable (see :meth:`TrainBridgeSystem.integrate`).
The state is carried as (x~, v~, a) of the last step; x and v are formed when asked for, and
the next predictors follow from it in one product, for any beta: x~' = x~ + dt v~ + dt^2 a,
v~' = v~ + dt a.

The system is linear, so every right-hand side shares one factorisation per step: the
deterministic run, every pseudo-excitation (real and imaginary parts), every Monte Carlo
sample are *columns* of one array advanced together. The factorisation exploits the structure:
with M^ = M + dt/2 C + beta dt^2 K, the vehicle block M^_ff is constant and block-diagonal, so
eliminating the vehicle's accelerations leaves the bridge Schur complement

    S(t) = diag(1 + dt/2 c' + beta dt^2 w'^2) + Gamma^T (M^_pp - M^_pf M^_ff^-1 M^_fp) Gamma,     (S.4)

whose inner matrix is constant per unit. Per step either S (n_modes square) is inverted
(Cholesky, in double precision), or, when few wheels are on the bridge (r prescribed rows,
r^2 < 0.6 n_modes^2), the Woodbury identity turns the solve into products with Gamma and an
r x r solve (:meth:`TrainBridgeSystem._step_operators`). Per column and step the work is a few
products with Gamma and with the units' small constant matrices.

Column slabs
------------
The columns are kept as slabs of ``slab_width`` W columns: every array with a column axis has
the shape (n_slabs, ..., W), column c = s W + w (the vehicle's work rows (n_slabs, rows,
n_units, W), the modes' (n_slabs, 3, n_modes, W), the contact forces (n_slabs, n_prescribed,
n_units, W)). Every matrix product runs as a stacked product with one item per slab, whose
shape, strides and BLAS call are the same for every slab and every number of slabs; the
start-up solves slab by slab; BLAS runs on one thread; and the compiled passes do not
reassociate. So a column's arithmetic depends on its own slab's columns only: an integration
of slabs gives the same bits for each slab whatever the other slabs, their number, or the
process they run in. (The PEM and the Monte Carlo runner rely on this for results that do not
depend on chunks, batches or jobs; another CPU's BLAS kernels round otherwise.)

Organisation of a step (all columns at once; most work is matrix products, and the elementwise
passes over the slabs' rows are fused in compiled kernels, :mod:`pem.kernels`):

* the vehicle work rows z = [a_f; x~_f; v~_f; X~; V~; g; s''] (X~ = Gamma x~_q + s,
  V~ = Gamma v~_q + s' at every wheelset, g the gravity weight) sit in one of two buffers
  that alternate between steps; the predictors [x~_f; v~_f] of a step were written by the
  step before (see the last item);
* the right-hand side and the elimination of a_f are one product, [R_p; y_f] = L z, per group
  of uncoupled planes of the unit (vertical; lateral and roll: L and [Shat; -W] are
  block-diagonal over them, so the rows are kept grouped, :class:`_PlaneLayout`);
* the bridge solve gives a_q = S^-1 D d0 + S^-1 Gamma^T R_p, with d0 = -D^-1 (c v~_q + w^2 x~_q)
  from the step before, and A = Gamma a_q;
* one product [Shat; -W] A, then one pass (kernels.vehicle_finish) gives a_f = y_f - W A, the
  contact forces lambda = Shat A - R_p (Eq. (V.3) with the Newmark relations substituted; Shat
  is the unit's inner matrix of (S.4)) and the next step's predictors x~' = x~ + dt v~ + dt^2 a,
  v~' = v~ + dt a; kernels.bridge_finish does the same for the modes, with the next d0.

Harmonic excitation (the PEM's pseudo-excitations, :class:`HarmonicColumns`) is written into
the work rows analytically: column pair k sees s_j = A_k exp(i kappa_k (x_j(t) - x_ref)) in one
contact component at every wheelset j, i.e. s_j = base_jk exp(i omega_k t) with base_jk fixed,
s' = i omega_k s and s'' = -omega_k^2 s; per step this is one phase per pair (in double
precision) and updates of the excited entries only (a third of the rows, kernels.harmonic_rows),
instead of evaluating the trigonometric functions of every column and copying full
irregularity arrays.

Units before the bridge (harmonic columns): the units are identical, start from rest and, until
they reach the bridge, run on rigid track, each an uncoupled time-invariant system. Under pair k
unit u sees s_j = base_jk exp(i omega_k t) with base_j,u,k = base_j,v,k exp(i kappa_k (x_u - x_v)),
x_u the units' positions, so its complex response is unit v's times that phase. The integrator
therefore advances only the units up to the last one on the bridge and one more (the front-most
unit still off it, :meth:`TrainBridgeSystem.units_needed`); the rows of the units behind are the
mirror image of that one (:func:`pem.kernels.mirror_units`: a complex product per column pair,
copies on the other columns), written when a reader asks for them (:class:`_Mirror`), and a unit
starts to be advanced from its mirrored predictors. For the paper case a third of the vehicle's
unit-steps are mirrored. A reader that needs only phase-invariant sums (the PEM's) can skip the
mirrored units (``StepState.mirrored_from``, :meth:`StepState.advanced`). Exact up to round-off
(tests/test_pem.py); Monte Carlo columns (random irregularity, not a phase) and runs from a given
initial state advance every unit.

Column blocks: integrations of several column blocks of one system can run in lockstep (one step
of each in turn, as :mod:`pem.pseudo_excitation` does to keep a block's working set in cache,
and to integrate its mean in double precision beside its single-precision columns); the rail
map and the Schur inverse of the last steps are kept, in double precision and rounded per
dtype, so each step is factorised once.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Iterator, Protocol

import numpy as np
import scipy.linalg as sla
from scipy.sparse.csgraph import connected_components
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from . import kernels
from .coupling import RailShapes
from .vehicle import VehicleUnit

__all__ = ["TrainBridgeSystem", "Excitation", "HarmonicColumns", "StepState", "to_columns", "to_slabs",
           "LOW_RANK_LIMIT", "SCHEMES", "DEFAULT_SCHEME", "TimeStepError", "newmark_harmonic",
           "prewarped_modes", "frequency_bound", "max_time_step", "check_time_step"]


def _spd_inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix by Cholesky (LAPACK potrf + potri).

    For many right-hand sides one explicit inverse and a matrix product is several times faster
    than triangular solves; S here is well conditioned (its diagonal carries 1/(beta dt^2)).
    """
    # S is symmetric: its transpose is the Fortran-ordered array LAPACK works on in place
    c, info = sla.lapack.dpotrf(S.T, lower=False, overwrite_a=True)
    if info:
        raise np.linalg.LinAlgError(f"Schur complement not positive definite (potrf info {info})")
    inv, info = sla.lapack.dpotri(c, lower=False, overwrite_c=True)
    if info:
        raise np.linalg.LinAlgError(f"Schur complement singular (potri info {info})")
    lower = _strict_lower(inv.shape[0])
    inv[lower] = inv.T[lower]  # potri leaves the upper triangle: mirror it
    return inv


#: Default of ``TrainBridgeSystem.low_rank_limit`` (see there).
LOW_RANK_LIMIT = 0.6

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


def check_time_step(unit: VehicleUnit, bridge, n_axles: int, dt: float, scheme: str) -> None:
    """Raise :class:`TimeStepError` if ``dt`` exceeds :func:`max_time_step`."""
    dt_max = max_time_step(unit, bridge, n_axles, scheme)
    if dt > dt_max:
        raise TimeStepError(dt, dt_max, _top_mode(unit, bridge, n_axles) / (2 * np.pi), scheme)


#: Steps whose operators a system keeps, and the lock that guards them: integrations of column
#: chunks in threads share the system and reuse each other's operators while they stay within
#: this many steps of each other.
_OPS_KEPT = 32
_OPS_BATCH = 16
_OPS_LOCK = threading.Lock()


@functools.lru_cache(maxsize=8)
def _strict_lower(n: int):
    return np.tril_indices(n, -1)


class Excitation(Protocol):
    """Irregularity seen by every wheelset, one column per right-hand side.

    ``excitation(t, x)`` takes the time (s) and the wheelsets' positions x (m, shape
    (n_axles,)) and returns ``(s, s_dot, s_ddot)``, each of shape (n_axles, 3, n_columns):
    the [vertical (m), roll (rad), lateral (m)] irregularity at each wheelset and its first and
    second time derivatives.

    An excitation may also have an attribute ``harmonic`` (a :class:`HarmonicColumns`, or
    None): then the integrator uses it instead of calling the excitation at every step.
    """

    def __call__(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class HarmonicColumns:
    """Columns excited by track-fixed complex harmonics (the PEM's pseudo-excitations, Eq. (P.1)).

    Column pair k is columns ``columns[k]`` (real part) and ``columns[k] + 1`` (imaginary part)
    of s_j(t) = amplitude_k exp(i kappa_k (x_j(t) - x_ref)) in contact component
    ``component_k`` (0 vertical, 1 roll, 2 lateral) at every wheelset j; the other columns have
    no irregularity. A pair lies within one slab (``columns[k] % slab_width < slab_width - 1``).

    kappa : (K,) wavenumbers 2 pi n (rad/m); amplitude : (K,) m or rad; component : (K,) int;
    x_ref : phase reference (m); columns : (K,) int, the column of each pair's real part.
    """

    kappa: np.ndarray
    amplitude: np.ndarray
    component: np.ndarray
    x_ref: float
    columns: np.ndarray


def to_columns(a: np.ndarray) -> np.ndarray:
    """An array in the slab layout (n_slabs, ..., slab_width) with the columns last,
    (..., n_slabs * slab_width), column c = s * slab_width + w: a view for one slab, else a copy."""
    if a.shape[0] == 1:
        return a[0]
    return np.moveaxis(a, 0, -2).reshape(a.shape[1:-1] + (-1,))


def to_slabs(a: np.ndarray, slab_width: int) -> np.ndarray:
    """The inverse of :func:`to_columns`: (..., n_columns) -> (n_slabs, ..., slab_width) (a copy)."""
    a = np.asarray(a)
    shape = a.shape[:-1] + (a.shape[-1] // slab_width, slab_width)
    return np.ascontiguousarray(np.moveaxis(a.reshape(shape), -2, 0))


class StepState:
    """State of all columns at one time.

    The integrator keeps the columns as slabs (:class:`TrainBridgeSystem`): arrays of shape
    (n_slabs, ..., slab_width), column c = s * slab_width + w. The properties give them with the
    columns last:

    xf, vf, af: (n_free, n_units, n_columns) vehicle free coordinates, velocities, accelerations
    (component-major, so that each unit-level product is one matrix product over all units);
    xq, vq, aq: (n_modes, n_columns) bridge modal coordinates; lam: (n_axles, 3, n_columns)
    generalized contact forces [P_L + P_R (N), (g0/2)(P_L - P_R) (N m), 2 Q (N)] of Eq. (V.3).
    They are views for one slab (lam: a copy) and copies for several; :meth:`af_slabs`,
    :meth:`lam_slabs`, :attr:`aq_slabs` and :meth:`project_q` give the slab layout itself
    (lam's component-major: (n_slabs, n_prescribed, n_units, slab_width), prescribed
    coordinate 3 a + component of axle a of each unit).

    The integrator keeps the Newmark predictors (x~, v~) and the accelerations; displacements
    and velocities, x = x~ + beta dt^2 a and v = v~ + dt/2 a, are formed when first asked for
    (the vehicle's from its work rows, ``pred_f = (Z, (rows of x~, rows of v~))``).
    The arrays are reused by the next step: copy what you keep.
    """

    def __init__(self, step, t, af, Q, lam, pred_f, beta_dt2, gamma_dt, mirror=None):
        self.step, self.t = step, t
        self._af, self._lam = af, lam
        self._Q = Q  # (n_slabs, 3, n_modes, W): [a_q; x~_q; v~_q]
        self.aq_slabs = Q[:, 0]
        pred_q = (Q[:, 1], Q[:, 2])
        self._pred = {"f": pred_f, "q": pred_q}  # (x~, v~) per part
        self._coef = (beta_dt2, gamma_dt)
        self._cache = {}
        self._mirror = mirror  # fills the mirrored units' rows when first asked for (_Mirror)
        #: first unit whose rows are the mirror image of the unit before it (None: every unit
        #: advanced); readers that only need rotation-invariant sums may skip those units
        self.mirrored_from = None if mirror is None else mirror.first

    @property
    def n_slabs(self) -> int:
        return self.aq_slabs.shape[0]

    def advanced(self) -> tuple[np.ndarray, np.ndarray]:
        """(af, lam) in the slab layout as the integrator left them: exact for the units before
        ``mirrored_from``, the mirrored units' rows not written."""
        return self._af, self._lam

    def af_slabs(self, rows=None) -> np.ndarray:
        """af in the slab layout (n_slabs, n_free, n_units, slab_width); ``rows``: at least these
        free coordinates (of a unit) complete, the cheaper read when a few are needed."""
        if self._mirror is not None:
            self._mirror("af", rows)
        return self._af

    def lam_slabs(self) -> np.ndarray:
        """lam in the slab layout (n_slabs, n_prescribed, n_units, slab_width)."""
        if self._mirror is not None:
            self._mirror("lam")
        return self._lam

    @property
    def af(self) -> np.ndarray:
        return to_columns(self.af_slabs())

    @property
    def lam(self) -> np.ndarray:
        lam = self.lam_slabs()
        S, npu, U, W = lam.shape  # wheelset u * n_axles_unit + a, component c <- row 3 a + c of unit u
        return lam.reshape(S, npu // 3, 3, U, W).transpose(3, 1, 2, 0, 4).reshape(U * npu // 3, 3, S * W)

    @property
    def aq(self) -> np.ndarray:
        return to_columns(self.aq_slabs)

    def _corrected(self, part: str, which: int) -> np.ndarray:
        key = (part, which)
        if key not in self._cache:
            if part == "f":  # (work rows, (rows of x~, rows of v~)): see _PlaneLayout
                if self._mirror is not None:
                    self._mirror("pred")
                Z, rows = self._pred["f"]
                base = Z[:, rows[which]]
                acc = self.af_slabs()
            else:
                base = self._pred[part][which]
                acc = self.aq_slabs
            self._cache[key] = base + self._coef[which] * acc
        return self._cache[key]

    def project_q(self, shapes: np.ndarray, n_displaced: int) -> tuple[np.ndarray, np.ndarray]:
        """(M @ xq, shapes @ aq) in the slab layout (n_slabs, rows, slab_width), M the first
        ``n_displaced`` rows of ``shapes`` (rows, n_modes), from two products per slab (on a_q and
        on x~_q) without forming xq = x~_q + beta dt^2 a_q."""
        acc = shapes @ self._Q[:, 0]
        m = int(n_displaced)
        return shapes[:m] @ self._Q[:, 1] + self._coef[0] * acc[:, :m], acc

    @property
    def xf(self) -> np.ndarray:
        return to_columns(self._corrected("f", 0))

    @property
    def vf(self) -> np.ndarray:
        return to_columns(self._corrected("f", 1))

    @property
    def xq(self) -> np.ndarray:
        return to_columns(self._corrected("q", 0))

    @property
    def vq(self) -> np.ndarray:
        return to_columns(self._corrected("q", 1))


class _Mirror:
    """The rows of the units ``first`` .. U - 1 of one step, as the mirror image of unit
    ``first - 1`` (:func:`pem.kernels.mirror_units`), written when a reader first asks for them:
    "af" (accelerations: all, or the given free coordinates), "lam" (contact forces) or "pred"
    (predictors)."""

    def __init__(self, first, Z, rows_f, lam, U, phase, pairs, other):
        self.first, self.Z, self.rows_f, self.lam, self.U = first, Z, rows_f, lam, U
        self.phase, self.pairs, self.other = phase, pairs, other
        self.done = set()  # parts, and ("af", row) for the rows of af written

    def __call__(self, part: str, rows=None) -> None:
        if part in self.done:
            return
        if part == "af":
            want = range(len(self.rows_f[0])) if rows is None else (int(i) for i in rows)
            todo = [i for i in want if ("af", i) not in self.done]
            if not todo:
                return
            self.done.update(("af", i) for i in todo)
            if rows is None:
                self.done.add(part)
            A, rows = self.Z, self.rows_f[0][todo]
        elif part == "pred":
            A, rows = self.Z, self.rows_f[1]
            self.done.add(part)
        else:  # (S, n_prescribed, U, W)
            A = self.lam
            rows = np.arange(A.shape[1])
            self.done.add(part)
        kernels.mirror_units(A, rows, self.first - 1, self.first, self.U, self.phase, self.pairs, self.other)


@dataclass(frozen=True)
class _StepOps:
    """Operators of one step (:meth:`TrainBridgeSystem._step_operators`): ``rows`` of the wheels on
    the bridge (unit-major), ``idx`` the same rows component-major (sorted), G = Gamma (r x
    n_modes) in that order; then either SG (the full solve) or H, W1 = [I - M H | -M] and
    GtD = D^-1 Gamma^T (the low-rank solve)."""

    rows: np.ndarray
    idx: np.ndarray
    G: np.ndarray | None = None
    SG: np.ndarray | None = None
    H: np.ndarray | None = None
    W1: np.ndarray | None = None
    GtD: np.ndarray | None = None

    def astype(self, dtype) -> "_StepOps":
        """The same operators in ``dtype`` (computed in double precision, then rounded)."""
        cast = {k: getattr(self, k) for k in ("G", "SG", "H", "W1", "GtD")}
        return _StepOps(self.rows, self.idx, **{k: None if v is None else v.astype(dtype) for k, v in cast.items()})


class _PlaneLayout:
    """The work rows of a unit grouped by uncoupled planes (vertical; lateral and roll).

    A unit whose coordinates split into groups that no mass, damping or stiffness term couples
    (the symmetric car: car body and bogies' z and pitch with the wheels' z; the rest) has L and
    B block-diagonal over the groups, so the vehicle products run group by group on contiguous
    rows, 44 % fewer operations for the paper's car. Internally the work rows are
    [a_f (unit order); then per group: x~, v~, X~, V~ (, g), s''] and the products' rows
    [per group: R_p, y_f]; the index arrays map the logical coordinates to them:

    * ``zx``, ``zv`` (n_free,): rows of x~_f, v~_f; ``zX``, ``zV``, ``zS`` (n_p,): rows of X~, V~,
      s'' of prescribed coordinate p (= 3 axle + component); ``zg``: the gravity row;
    * ``oR`` (n_p,), ``oy`` (n_free,): rows of R_p and y_f in [R_p; y_f] (and of [Shat A; -W A]);
    * ``aP`` (n_p,): row of p in the rail accelerations A (grouped);
    * ``groups``: per group (L, L without its s'' columns, B, Z rows, Z rows without s'',
      product rows, A rows) as slices.

    A unit without such a split is one group.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @classmethod
    def of(cls, unit, L, B, tol: float = 1e-9):
        nf, npu = unit.n_free, unit.n_prescribed
        E = np.abs(unit.M) + np.abs(unit.C) + np.abs(unit.K)
        adj = E > tol * E.max(initial=0.0)
        n_comp, label = connected_components(adj, directed=False)
        reaction = np.abs(np.asarray(unit.static_reaction, dtype=float))
        comps = [(np.nonzero(label[:nf] == c)[0], np.nonzero(label[nf:] == c)[0]) for c in range(n_comp)]
        comps = [c for c in comps if c[0].size or c[1].size]
        g_of = [float(reaction[P].max(initial=0.0)) for _, P in comps]
        gmax = max(g_of, default=0.0)
        heavy = [k for k, gk in enumerate(g_of) if gk > tol * gmax]
        if len(heavy) > 1 or not comps or any(F.size == 0 for F, _ in comps):  # no split
            comps = [(np.arange(nf), np.arange(npu))]
            g_group = 0
        else:
            g_group = heavy[0] if heavy else 0
        col_x, col_v = np.arange(nf), nf + np.arange(nf)
        col_X, col_V = 2 * nf + np.arange(npu), 2 * nf + npu + np.arange(npu)
        col_g, col_S = 2 * nf + 2 * npu, 2 * nf + 2 * npu + 1 + np.arange(npu)
        zx, zv = np.zeros(nf, int), np.zeros(nf, int)
        zX, zV, zS = (np.zeros(npu, int) for _ in range(3))
        oR, oy, aP = np.zeros(npu, int), np.zeros(nf, int), np.zeros(npu, int)
        groups = []
        Lk, Bk = np.zeros_like(L), np.zeros_like(B)  # what the groups keep of L and B
        z, o, a = nf, 0, 0
        for k, (F, P) in enumerate(comps):
            z0, o0, a0 = z, o, a
            cols = []
            for rows, zmap, colmap in ((F, zx, col_x), (F, zv, col_v), (P, zX, col_X), (P, zV, col_V)):
                zmap[rows] = z + np.arange(rows.size)
                cols.append(colmap[rows])
                z += rows.size
            if k == g_group:
                z_g = z
                cols.append(np.array([col_g]))
                z += 1
            z_plain = z
            zS[P] = z + np.arange(P.size)
            cols.append(col_S[P])
            z += P.size
            oR[P] = o + np.arange(P.size)
            oy[F] = o + P.size + np.arange(F.size)
            out = np.concatenate([P, npu + F])
            o += out.size
            aP[P] = a + np.arange(P.size)
            a += P.size
            cols = np.concatenate(cols)
            Lg = L[np.ix_(out, cols)]
            groups.append(dict(L=np.ascontiguousarray(Lg), L_plain=np.ascontiguousarray(Lg[:, :z_plain - z0]),
                               B=np.ascontiguousarray(B[np.ix_(out, P)]), z=slice(z0, z), z_plain=slice(z0, z_plain),
                               o=slice(o0, o), a=slice(a0, a)))
            Lk[np.ix_(out, cols)] = Lg
            Bk[np.ix_(out, P)] = B[np.ix_(out, P)]
        # the groups must carry all of L and B (what they drop is round-off)
        for full, kept, name in ((L, Lk, "L"), (B, Bk, "B")):
            if np.abs(full - kept).max(initial=0.0) > 1e-9 * np.abs(full).max(initial=1.0):
                raise RuntimeError(f"plane groups drop a coupling of {name}")  # pragma: no cover
        return cls(zx=zx, zv=zv, zX=zX, zV=zV, zS=zS, zg=z_g, oR=oR, oy=oy, aP=aP, groups=groups,
                   n_rows=z)


class TrainBridgeSystem:
    """A train of identical units crossing a modal bridge at constant speed.

    ``mirror_units``: under harmonic columns, advance only the units that have met the bridge
    and the first one that has not, the others mirroring it (see the module docstring; exact,
    so on by default; False advances every unit, for checks).

    ``low_rank_limit``: the bridge solve of a step takes the low-rank (Woodbury) form when
    r^2 < low_rank_limit * n_modes^2, r the number of prescribed rows on the bridge
    (:meth:`_step_operators`). Per column the two forms cost the same at r^2 = n_modes^2 / 3;
    the full form's per-step inverse moves the balance up, and 0.6 is the faster of 0.6 and 1/3
    for a 1200-column chunk of the paper case in alternating runs.

    Parameters
    ----------
    unit : VehicleUnit
        Extended matrices of one unit (car or moving loads).
    unit_positions : (n_units,) array
        x of each unit's reference point at t = 0, m, front unit first.
    speed : float
        Train speed V, m/s.
    dt : float
        Time step, s.
    bridge : BridgeModes or None
        The bridge modes; None for rigid track everywhere.
    load_spread : float
        Half-width of the rail's longitudinal load distribution, m (:mod:`pem.coupling`);
        0 for the paper's point load.
    mirror_units : bool
        See above (attribute of the same name).
    low_rank_limit : float
        See above (attribute of the same name).
    scheme : {"fox-goodwin", "average-acceleration"}
        Time-integration scheme (module docstring): Newmark's beta = 1/12 with the bridge's
        modes pre-warped (default), or the trapezoidal rule. Raises :class:`TimeStepError` if
        ``dt`` is beyond the Fox-Goodwin scheme's step limit (:func:`max_time_step`).
    """

    def __init__(self, unit: VehicleUnit, unit_positions, speed: float, dt: float, bridge=None,
                 load_spread: float = 0.0, mirror_units: bool = True, low_rank_limit: float = LOW_RANK_LIMIT,
                 scheme: str = DEFAULT_SCHEME):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme = {scheme!r}: must be one of {', '.join(map(repr, SCHEMES))}")
        self.scheme = scheme
        self.mirror_units = bool(mirror_units)
        self.low_rank_limit = float(low_rank_limit)
        if speed <= 0:
            raise ValueError(f"speed = {speed}: must be > 0 (m/s)")
        if dt <= 0:
            raise ValueError(f"dt = {dt}: must be > 0 (s)")
        self.unit = unit
        self.unit_positions = np.asarray(unit_positions, dtype=float)
        self.speed = float(speed)
        self.dt = float(dt)
        self.bridge = bridge
        self.n_units = len(self.unit_positions)
        self.axle_positions0 = (self.unit_positions[:, None] + unit.axle_offsets[None, :]).ravel()
        self.rail = None if bridge is None else RailShapes(bridge, load_spread)
        if bridge is None:
            self.n_modes = 0
            self._omega2 = np.zeros(0)
            self._cb = np.zeros(0)
        else:
            self.n_modes = len(bridge.frequencies_hz)
            w = 2 * np.pi * np.asarray(bridge.frequencies_hz, dtype=float)
            self._omega2, self._cb = w**2, np.asarray(bridge.damping, dtype=float)
            if scheme == "fox-goodwin" and self.n_modes:
                self._omega2, self._cb = prewarped_modes(w, self._cb, self.dt, SCHEMES[scheme])
        check_time_step(unit, bridge, len(self.axle_positions0), self.dt, scheme)
        self._prepare()

    # ------------------------------------------------------------------ geometry
    @property
    def n_axles(self) -> int:
        return len(self.axle_positions0)

    @property
    def n_free(self) -> int:
        """Number of vehicle free DOFs of the whole train."""
        return self.n_units * self.unit.n_free

    @property
    def n_dofs(self) -> int:
        return self.n_free + self.n_modes

    def axle_positions(self, t: float) -> np.ndarray:
        """x of every wheelset at time t (m), front first."""
        return self.axle_positions0 + self.speed * t

    def rail_map(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Gamma(t) of Eq. (S.1) for the wheelsets on the bridge.

        Returns ``(G, rows)``: G (3 n_on, n_modes) and the rows of the flattened prescribed
        coordinates (unit-major, axle, component) that G belongs to.
        """
        if self.rail is None:
            return np.zeros((0, 0)), np.zeros(0, dtype=int)
        x = self.axle_positions(t)
        on = np.nonzero(self.rail.on_track(x))[0]
        if on.size == 0:
            return np.zeros((0, self.n_modes)), np.zeros(0, dtype=int)
        G = self.rail(x[on]).reshape(3 * on.size, self.n_modes)
        rows = (3 * on[:, None] + np.arange(3)[None, :]).ravel()
        return G, rows

    def units_needed(self, rows: np.ndarray) -> int:
        """Units the integrator must advance when the prescribed rows ``rows`` (of
        :meth:`rail_map`) are on the bridge, while the others mirror one (``mirror_units``):
        every unit up to the last one on the bridge, and the next (the mirror's source, which
        has not met the bridge yet). Units enter front first, so this only grows."""
        return min(self.n_units, 2 + (int(self._p_unit[rows[-1]]) if rows.size else -1))

    # ------------------------------------------------------------------ operators
    def _prepare(self) -> None:
        u = self.unit
        nf, npu = u.n_free, u.n_prescribed
        dt = self.dt
        beta, gamma = SCHEMES[self.scheme], 0.5
        self._coef = (beta * dt**2, gamma * dt)
        Mh = u.M + gamma * dt * u.C + beta * dt**2 * u.K  # M^ of Eq. (S.3)
        Mhff, Mhfp, Mhpf, Mhpp = Mh[:nf, :nf], Mh[:nf, nf:], Mh[nf:, :nf], Mh[nf:, nf:]
        Mff_inv = np.linalg.inv(Mhff) if nf else np.zeros((0, 0))
        W = Mff_inv @ Mhfp
        Shat = Mhpp - Mhpf @ W
        self._Shat = sla.block_diag(*([Shat] * self.n_units)) if self.n_units else np.zeros((0, 0))
        if np.abs(u.M - np.diag(np.diag(u.M))).max(initial=0.0) > 0:
            raise ValueError("the unit mass matrix must be diagonal (lumped rigid bodies)")
        self._m = np.diag(u.M).copy()
        self._op_cache = OrderedDict()  # the recent steps' operators (_step_operators)
        self._rows_cache = {}  # per set of wheels on the bridge (_wheel_rows)
        self._Db = 1.0 + gamma * dt * self._cb + beta * dt**2 * self._omega2
        # Work rows z = [a_f; x~_f; v~_f; X~; V~; g; s''] per unit and column (X~ = Gamma x~_q + s,
        # V~ = Gamma v~_q + s' at the wheelsets, g the gravity weight). The right-hand side of
        # the extended coordinates is h = A z = -K [x~_f; X~] - C [v~_f; V~] - M_:p s''
        # (- lambda_0 g on the prescribed rows), and eliminating a_f: y_f = M^_ff^-1 h_f,
        # R_p = h_p - M^_pf y_f; L stacks [R_p; y_f] = L z (a_f has no column: z's first
        # block only carries the state). B = [Shat; -W] maps A = Gamma a_q to the contact forces
        # lambda = Shat A - R_p and to a_f = y_f - W A.
        sizes = (("a", nf), ("x", nf), ("v", nf), ("X", npu), ("V", npu), ("g", 1), ("sdd", npu))
        lay, pos = {}, 0
        for key, size in sizes:
            lay[key] = slice(pos, pos + size)
            pos += size
        lay["n"] = pos
        A = np.zeros((nf + npu, pos))
        A[:, lay["x"]], A[:, lay["X"]] = -u.K[:, :nf], -u.K[:, nf:]
        A[:, lay["v"]], A[:, lay["V"]] = -u.C[:, :nf], -u.C[:, nf:]
        A[:, lay["sdd"]] = -u.M[:, nf:]
        A[nf:, lay["g"]] = -np.asarray(u.static_reaction, dtype=float)[:, None]
        Yf = Mff_inv @ A[:nf]
        L = np.vstack([A[nf:] - Mhpf @ Yf, Yf])[:, nf:]  # over the logical rows after a_f
        B = np.vstack([Shat, -W])
        self._layout = _PlaneLayout.of(u, L, B)
        # rows of the flattened prescribed coordinates (unit-major) -> (component row, unit)
        p = np.arange(self.n_units * npu)
        self._p_row, self._p_unit = p % npu, p // npu
        self._axle_in_unit = self._p_row // 3

    def _harmonic_columns(self, h: HarmonicColumns, W: int):
        """The pairs of ``h`` for :func:`pem.kernels.harmonic_rows`, on slabs of W columns.

        Returns (pairs, runs, offset, omega, base): per pair k its [slab, column] of the real
        part; the runs of consecutive pairs of one contact component (rows [k0, k1, component]);
        each pair's offset s * rows * U * W + column in the flattened work rows; omega_k = kappa_k V
        (rad/s), and base (n_axles per unit, n_units, K) = A_k exp(i kappa_k (x_j(0) - x_ref)),
        so that at step time t the pair's irregularity is s = base exp(i omega t),
        s' = i omega s, s'' = -omega^2 s (real part in the pair's first column, imaginary part
        in the second)."""
        u = self.unit
        kappa = np.asarray(h.kappa, float)
        x0 = (self.unit_positions[:, None] + u.axle_offsets[None, :]).T - float(h.x_ref)  # (na, U)
        base = np.exp(1j * kappa[None, None, :] * x0[:, :, None]) * np.asarray(h.amplitude, float)
        comp = np.asarray(h.component, dtype=np.int64)
        slab, col = np.divmod(np.asarray(h.columns, dtype=np.int64), W)
        if np.any(col >= W - 1):
            raise ValueError(f"harmonic column pairs must lie within slabs of {W} columns")
        pairs = np.ascontiguousarray(np.stack([slab, col], axis=1))
        offset = np.ascontiguousarray(slab * (self._layout.n_rows * self.n_units * W) + col)
        cut = np.flatnonzero(np.diff(comp) != 0) + 1  # runs of pairs exciting one component
        k0 = np.concatenate([[0], cut]).astype(np.int64)
        k1 = np.concatenate([cut, [kappa.size]]).astype(np.int64)
        runs = np.zeros((0, 3), np.int64)
        if kappa.size:
            runs = np.ascontiguousarray(np.stack([k0, k1, comp[k0]], axis=1))
        return pairs, runs, offset, kappa * self.speed, np.ascontiguousarray(base)

    def unit_phases(self, h: HarmonicColumns) -> np.ndarray:
        """(n_units, K) exp(i kappa_k (x_u - x_0)), x_u the units' positions: on rigid track from
        rest, unit u's response to pair k is unit v's times phase[u, k] conj(phase[v, k])."""
        dx = self.unit_positions - self.unit_positions[0]
        return np.ascontiguousarray(np.exp(1j * dx[:, None] * np.asarray(h.kappa, float)[None, :]))

    def dense_matrices(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full M(t), C(t), K(t) of Eq. (S.2) over x = [x_f (unit-major); q] (for checks and start-up),
        with the bridge's modal damping and stiffness as the scheme integrates them
        (:func:`prewarped_modes` for the Fox-Goodwin scheme)."""
        u = self.unit
        nf, npu, U, nm = u.n_free, u.n_prescribed, self.n_units, self.n_modes
        G, rows = self.rail_map(t)
        Gfull = np.zeros((U * npu, nm))
        if rows.size:
            Gfull[rows] = G

        def blk(S):
            return sla.block_diag(*([S] * U)) if U else np.zeros((0, 0))

        out = []
        for A, diag_b in ((u.M, np.ones(nm)), (u.C, self._cb), (u.K, self._omega2)):
            Aff, Afp, Apf, App = (blk(A[:nf, :nf]), blk(A[:nf, nf:]), blk(A[nf:, :nf]), blk(A[nf:, nf:]))
            top = np.hstack([Aff, Afp @ Gfull]) if nf else np.zeros((0, U * nf + nm))
            bottom = np.hstack([Gfull.T @ Apf, np.diag(diag_b) + Gfull.T @ App @ Gfull])
            out.append(np.vstack([top, bottom]))
        return tuple(out)

    def _excitation(self, excitation, t, S, W):
        """(s, s', s'') at time t, each (n_slabs, n_prescribed, n_units, slab_width)."""
        if excitation is None:
            return None
        U, npu = self.n_units, self.unit.n_prescribed
        arrays = excitation(t, self.axle_positions(t))
        return tuple(a.reshape(U, npu, S, W).transpose(2, 1, 0, 3) for a in arrays)

    # ------------------------------------------------------------------ integration
    def integrate(
        self,
        n_steps: int,
        *,
        n_columns: int = 1,
        slab_width: int | None = None,
        excitation: Excitation | None = None,
        gravity_weights=None,
        x0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        progress: bool = False,
        blas_threads: int | None = 1,
        dtype=np.float64,
    ) -> Iterator[StepState]:
        """Advance all columns through ``n_steps`` steps; yields the state at t = 0, dt, ... .

        Parameters
        ----------
        n_steps : int
            Number of time steps; ``n_steps + 1`` states are yielded (t = 0 first).
        n_columns : int
            Number of right-hand-side columns.
        slab_width : int, optional
            Columns per slab (default: all columns in one slab); ``n_columns`` must be a
            multiple of it. Every product and pass runs on whole slabs of this width (see the
            module docstring), so a column's arithmetic depends on its slab's columns only.
        excitation : Excitation, optional
            Irregularity per column; None for smooth track.
        gravity_weights : (n_columns,) array, optional
            Weight of the train's static loads in each column (default: 1 for every column when
            there is no excitation, i.e. deterministic runs; 0 for every irregularity column).
        x0, v0 : (n_dofs, n_columns) arrays, optional
            Initial displacement and velocity over x = [x_f (unit-major); q] (default: rest at
            static equilibrium on undeformed track). The initial acceleration satisfies Eq. (S.2).
        progress : bool
            Show a tqdm progress bar over the steps (after 2 s).
        blas_threads : int or None
            BLAS threads while integrating (default 1: the step's matrix products are too small
            to gain from threads, parallel work is split by columns across processes, and one
            thread keeps a product's rounding independent of how threads split it). None leaves
            the BLAS setting alone.
        dtype : numpy float dtype
            Precision of the state and of the step's products (default float64). float32 halves
            the memory traffic and doubles the product rate; the start-up and the Schur
            complement's inverse stay in double precision, and the acceleration form (S.3) keeps
            the state's relative precision (single-precision sigma agrees with double precision to
            about 1e-6 relative: tests/test_precision.py).

        The yielded :class:`StepState` arrays are reused by the next step: copy what you keep.
        """
        C = int(n_columns)
        W = C if slab_width is None else int(slab_width)
        if W < 1 or C % W:
            raise ValueError(f"n_columns = {C}: must be a positive multiple of slab_width = {W}")
        limit = nullcontext() if blas_threads is None else threadpool_limits(blas_threads, "blas")
        with limit:
            yield from self._integrate(n_steps, C, W, excitation, gravity_weights, x0, v0, progress,
                                       np.dtype(dtype))

    def _integrate(self, n_steps, C, W, excitation, gravity_weights, x0, v0, progress, dtype):
        u = self.unit
        U, nf, npu, nm = self.n_units, u.n_free, u.n_prescribed, self.n_modes
        ne = nf + npu
        S, UW = C // W, U * W
        dt = self.dt
        bdt2, gdt = self._coef
        if dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise ValueError(f"dtype = {dtype}: must be float64 or float32")
        if gravity_weights is None:
            gw = np.zeros(C) if excitation is not None else np.ones(C)
        else:
            gw = np.asarray(gravity_weights, dtype=float).reshape(C)
        harmonic = getattr(excitation, "harmonic", None) if excitation is not None else None
        generic = excitation is not None and harmonic is None

        # ---- start-up (double precision): M(0) a = F(0) - C(0) v - K(0) x with the dense matrices
        xf, vf, af, xq, vq, aq, lam_start = self._start(S, W, excitation, gw, x0, v0)

        # ---- work arrays, slab-major (see the module docstring and _PlaneLayout for the layout)
        lay = self._layout
        plain = excitation is None
        groups = [(g["L_plain" if plain else "L"].astype(dtype), g["z_plain" if plain else "z"], g["o"],
                   g["B"].astype(dtype), g["a"]) for g in lay.groups]
        Zb = [np.zeros((S, lay.n_rows, U, W), dtype) for _ in range(2)]  # see _PlaneLayout
        for Z in Zb:
            Z[:, lay.zg] = gw.reshape(S, 1, W)
        Qb = [np.zeros((S, 3, nm, W), dtype) for _ in range(2)]  # [a_q; x~_q; v~_q]
        Z, Qz = Zb[0], Qb[0]
        Z[:, :nf], Z[:, lay.zx], Z[:, lay.zv] = af, xf - bdt2 * af, vf - gdt * af
        Qz[:, 0], Qz[:, 1], Qz[:, 2] = aq, xq - bdt2 * aq, vq - gdt * aq
        lam = np.empty((S, npu, U, W), dtype)  # contact forces of the yielded states
        lam[...] = lam_start
        rows_f = (lay.zx, lay.zv)
        yield StepState(0, 0.0, Z[:, :nf], Qz, lam, (Z, rows_f), bdt2, gdt)

        steps = range(1, n_steps + 1)
        if progress:
            steps = tqdm(steps, desc="time steps", unit="step", leave=False, delay=2.0)
        # the modal constants repeated over a slab's columns, for the slab-long passes of bridge_finish
        cb, w2, inv_db = (np.repeat(c, W).astype(dtype) for c in (self._cb, self._omega2, 1.0 / self._Db))
        sdt, sdt2 = dtype.type(dt), dtype.type(dt * dt)
        n_rail = npu * U  # prescribed rows of the train (component-major: row * U + unit)
        O = np.empty((S, ne, U, W), dtype)  # [R_p; y_f] per group
        Of = O.reshape(S, ne * U, W)
        T = np.empty((S, ne, U, W), dtype)  # [Shat A; -W A] per group
        RQ = np.empty((S, nm + n_rail, W), dtype)  # [d0; R_p of the wheels on the bridge] (full solve)
        d0 = RQ[:, :nm]  # -D^-1 (c v~_q + w^2 x~_q), from the last step (kernels.bridge_finish)
        RU = np.empty((S, 2 * n_rail, W), dtype)  # [R_p; Gamma d0] (low-rank solve)
        tq = np.empty((S, nm, W), dtype)
        P2 = np.empty((S, 2, n_rail, W), dtype)
        Acc = np.zeros((S, n_rail, W), dtype)  # Gamma a_q at the wheels, grouped (rows off the bridge stay 0)
        if harmonic is not None:
            pairs, runs, offset, omega, base = self._harmonic_columns(harmonic, W)
            phase = np.empty(omega.size, np.complex128)
            on_mask = np.zeros((u.n_axles, U), dtype)  # 1 where the wheelset is on the bridge
        # Units that have not reached the bridge yet, from rest, under harmonic columns, differ by
        # a phase only: they are integrated as one (the first of them, "ref"); the others' rows
        # are its mirror image (_Mirror). Units 0 .. n_act - 1 are advanced.
        mirror = (self.mirror_units and harmonic is not None and x0 is None and v0 is None and U > 1)
        n_act = 1 if mirror else U
        if mirror:
            unit_phase = self.unit_phases(harmonic)
            paired = np.zeros(C, bool)
            paired[np.asarray(harmonic.columns)] = paired[np.asarray(harmonic.columns) + 1] = True
            other = np.ascontiguousarray(np.stack(np.divmod(np.flatnonzero(~paired), W), axis=1))
            rows_mirror = (np.arange(nf), np.concatenate([lay.zx, lay.zv]))
        # views with a slab's row flat: unit-major, units 0 .. n_act - 1 are its first n_act W entries
        Zflat = [Zk.reshape(S, lay.n_rows, UW) for Zk in Zb]
        Oflat, Tflat, lamflat = O.reshape(S, ne, UW), T.reshape(S, ne, UW), lam.reshape(S, npu, UW)
        Qflat = [Qk.reshape(S, 3, nm * W) for Qk in Qb]
        RQflat, tqflat = RQ.reshape(S, -1), tq.reshape(S, -1)
        # predictors of step 1 (later steps get theirs at the end of the step before)
        kernels.predict_rows(Zflat[0], Zflat[1], lay.zx, lay.zv, sdt, sdt2)
        kernels.bridge_finish(Qflat[0], Qflat[1], cb, w2, inv_db, RQflat, tqflat, 0, sdt, sdt2)
        on_prev = None
        for n in steps:
            t = n * dt
            cur = Zb[n % 2]
            curf = cur.reshape(S, lay.n_rows * U, W)
            qcur = Qb[n % 2]
            ops = self._step_operators(n, dtype)
            rows, idx, Gc = ops.rows, ops.idx, ops.G
            r = rows.size
            if n_act < U:
                need = self.units_needed(rows)
                while n_act < need:  # the new unit starts from the mirror image of the last one
                    kernels.mirror_units(cur, rows_mirror[1], n_act - 1, n_act, n_act + 1, unit_phase, pairs,
                                         other)
                    n_act += 1
            nW = n_act * W
            if on_prev is None or not np.array_equal(on_prev, idx):
                for Zk in Zb:  # rows of wheels off the bridge stay zero
                    Zk[:, lay.zX] = 0.0
                    Zk[:, lay.zV] = 0.0
                Acc.fill(0.0)
                on_prev = idx
                # the wheels on the bridge (component-major p U + u) in the grouped layouts
                p_on, u_on = idx // U, idx % U
                zX_on, zV_on = lay.zX[p_on] * U + u_on, lay.zV[p_on] * U + u_on
                oR_on, aP_on = lay.oR[p_on] * U + u_on, lay.aP[p_on] * U + u_on
                if harmonic is not None:
                    on_mask.fill(0.0)
                    on_mask.reshape(-1)[np.unique(self._axle_in_unit[rows] * U + self._p_unit[rows])] = 1.0
            if generic:  # X~ = s + Gamma x~_q, V~ = s' + Gamma v~_q, and s''
                for zr, a in zip((lay.zX, lay.zV, lay.zS), self._excitation(excitation, t, S, W)):
                    cur[:, zr] = a
            if r:  # rail under the wheels: Gamma x~_q, Gamma v~_q
                Pr = P2[:, :, :r]
                np.matmul(Gc, qcur[:, 1:], out=Pr)
                if generic:
                    curf[:, zX_on] += Pr[:, 0]
                    curf[:, zV_on] += Pr[:, 1]
                else:
                    curf[:, zX_on] = Pr[:, 0]
                    curf[:, zV_on] = Pr[:, 1]
            if harmonic is not None:  # the excited entries: X~ += s, V~ += s', and s''
                kernels.harmonic_rows(cur, lay.zX, lay.zV, lay.zS, on_mask, runs, offset, omega, base, t, phase,
                                      n_act)
            # vehicle elimination: [R_p; y_f] = L z, one product per plane group (see _prepare)
            zcur = Zflat[n % 2]
            for Lg, zr, orows, _, _ in groups:
                np.matmul(Lg, zcur[:, zr, :nW], out=Oflat[:, orows, :nW])
            a_mode = 0  # how kernels.bridge_finish completes a_q (0: done here)
            if nm:  # bridge: a_q = S^-1 D d0 + S^-1 Gamma^T R_p (_step_operators)
                Ar = P2[:, 0, :r]
                if r and ops.SG is not None:
                    np.take(Of, oR_on, axis=1, out=RQ[:, nm:nm + r])
                    np.matmul(ops.SG, RQ[:, :nm + r], out=qcur[:, 0])
                    np.matmul(Gc, qcur[:, 0], out=Ar)
                elif r:
                    Ru, u_r = RU[:, :2 * r], RU[:, r:2 * r]
                    np.take(Of, oR_on, axis=1, out=RU[:, :r])
                    np.matmul(Gc, d0, out=u_r)
                    E = P2[:, 1, :r]
                    np.matmul(ops.W1, Ru, out=E)
                    np.matmul(ops.GtD, E, out=tq)  # a_q = d0 + tq, in kernels.bridge_finish
                    a_mode = 1
                    np.matmul(ops.H, E, out=Ar)
                    Ar += u_r
                else:
                    a_mode = 2  # a_q = d0
                if r:
                    Acc[:, aP_on] = Ar
            # [Shat A; -W A] per group; then in one pass lambda = Shat A - R_p, a_f = y_f - W A and
            # the next step's predictors (vehicle and bridge) and modal right-hand side
            for _, _, orows, Bg, arows in groups:
                np.matmul(Bg, Acc[:, arows.start * U:arows.stop * U].reshape(S, -1, UW)[:, :, :nW],
                          out=Tflat[:, orows, :nW])
            kernels.vehicle_finish(Oflat, Tflat, lay.oR, lay.oy, zcur, Zflat[(n + 1) % 2], lay.zx, lay.zv, lamflat,
                                   sdt, sdt2, nW)
            kernels.bridge_finish(Qflat[n % 2], Qflat[(n + 1) % 2], cb, w2, inv_db, RQflat, tqflat, a_mode, sdt, sdt2)
            fill = None if n_act == U else _Mirror(n_act, cur, rows_mirror, lam, U, unit_phase, pairs, other)
            yield StepState(n, t, cur[:, :nf], qcur, lam, (cur, rows_f), bdt2, gdt, fill)

    def _step_operators(self, n: int, dtype) -> "_StepOps":
        """The bridge solve of step n for the wheels on the bridge (:class:`_StepOps`).

        With D = diag(1 + dt/2 c + beta dt^2 omega^2), d0 = -D^-1 (c v~_q + omega^2 x~_q) and
        S = D + Gamma^T Shat Gamma (Eq. (S.4)), the modal accelerations are
        a_q = S^-1 D d0 + S^-1 Gamma^T R_p. Two equivalent forms, whichever costs fewer
        operations per column:

        * full: SG = [S^-1 D | S^-1 Gamma^T] (n_modes x (n_modes + r)), one product;
        * low rank (r^2 < ``low_rank_limit`` n_modes^2, few wheels on the bridge): by the Woodbury identity,
          with H = Gamma D^-1 Gamma^T and M = (Shat^-1 + H)^-1 (r x r, by Cholesky; Shat^-1 is
          kept per set of wheels; M = (I + Shat H)^-1 Shat where Shat is singular),
          u = Gamma d0 and E = (I - M H) R_p - M u, a_q = d0 + D^-1 Gamma^T E and
          Gamma a_q = u + H E: 8 r n_modes + 6 r^2 operations per column instead of
          2 n_modes^2 + 8 r n_modes, and an r x r solve per step instead of the n_modes x
          n_modes inverse.

        The operators are computed in double precision and rounded to ``dtype`` per request.
        Those of the last few steps are kept (thread-safe), so that integrations advanced in
        lockstep (the PEM's pseudo columns in single precision beside its mean in double,
        pem.pseudo_excitation), or in threads of one process (a dask worker with several
        threads), factorise once per step. They are computed ``_OPS_BATCH`` steps at a time:
        between two steps' passes over the columns their small matrices would be evicted from
        the cache, computed together they stay in it.
        """
        dtype = np.dtype(dtype)
        with _OPS_LOCK:  # integrations in threads of one process may share one system
            entry = self._op_cache.get(n)
            if entry is None:  # this step and the next few (see above)
                for m in range(n, n + _OPS_BATCH):
                    if m not in self._op_cache:
                        self._op_cache[m] = {np.dtype(np.float64): self._make_step_operators(m)}
                while len(self._op_cache) > _OPS_KEPT:
                    self._op_cache.popitem(last=False)
                entry = self._op_cache[n]
            out = entry.get(dtype)
            if out is None:
                out = entry[dtype] = entry[np.dtype(np.float64)].astype(dtype)
        return out

    def _make_step_operators(self, n: int) -> "_StepOps":
        nm = self.n_modes
        G, rows = self.rail_map(n * self.dt)
        r = rows.size
        if r:
            order, idx, Shat, Shat_inv = self._wheel_rows(rows)
            G64 = G[order]
            if r * r < self.low_rank_limit * nm * nm:
                GtD = G64.T / self._Db[:, None]
                H = G64 @ GtD
                if Shat_inv is not None:  # (Shat^-1 + H)^-1, both SPD
                    M = _spd_inverse(Shat_inv + H)
                else:
                    M = np.linalg.solve(np.eye(r) + Shat @ H, Shat)
                W1 = np.hstack([np.eye(r) - M @ H, -M])
                out = _StepOps(rows, idx, G64, H=H, W1=W1, GtD=GtD)
            else:
                S = G64.T @ Shat @ G64
                S[np.diag_indices(nm)] += self._Db
                Si = _spd_inverse(S)
                SG = np.empty((nm, nm + r))
                np.multiply(Si, self._Db[None, :], out=SG[:, :nm])
                np.matmul(Si, G64.T, out=SG[:, nm:])
                out = _StepOps(rows, idx, G64, SG=SG)
        else:
            out = _StepOps(rows, np.zeros(0, dtype=int))
        return out

    def _wheel_rows(self, rows: np.ndarray):
        """For the prescribed rows of the wheels on the bridge (unit-major, from :meth:`rail_map`):
        their order by the component-major numbering, that numbering (p U + u), the inner
        matrix Shat of (S.4) over them and its inverse (Shat is a principal block of the Schur
        complement of M^, SPD when the wheels have mass; None when not, e.g. moving loads); kept
        per set of wheels (a few dozen sets per crossing)."""
        key = rows.tobytes()
        hit = self._rows_cache.get(key)
        if hit is None:
            U = self.n_units
            cm = self._p_row[rows] * U + self._p_unit[rows]
            order = np.argsort(cm, kind="stable")
            Shat = self._Shat[np.ix_(rows[order], rows[order])]
            try:
                Shat_inv = _spd_inverse(Shat.copy())
            except np.linalg.LinAlgError:  # a massless moving load: Shat = 0
                Shat_inv = None
            hit = (order, cm[order], Shat, Shat_inv)
            self._rows_cache[key] = hit
        return hit

    def _start(self, S, W, excitation, gw, x0, v0):
        """Initial state (double precision, slab layout): x, v from x0, v0, the accelerations from
        Eq. (S.2) with the dense matrices, and the contact forces of Eq. (V.3),
        lambda = lambda_0 + m_p A_p + C_p: [v_f; V_p] + K_p: [x_f; X_p]. Every product runs per
        slab (stacked), as in the integration."""
        u = self.unit
        U, nf, npu, nm = self.n_units, u.n_free, u.n_prescribed, self.n_modes
        ne, UW, Unf = nf + npu, U * W, U * nf
        lam0 = np.asarray(u.static_reaction, float)[None, :, None, None] * gw.reshape(S, 1, 1, W)
        xf = np.zeros((S, nf, U, W))
        vf = np.zeros_like(xf)
        xq = np.zeros((S, nm, W))
        vq = np.zeros_like(xq)
        for x, full in ((xf, x0), (vf, v0)):
            if full is not None:
                x[...] = np.asarray(full, float)[:Unf].reshape(U, nf, S, W).transpose(2, 1, 0, 3)
        for x, full in ((xq, x0), (vq, v0)):
            if full is not None:
                x[...] = np.asarray(full, float)[Unf:].reshape(nm, S, W).transpose(1, 0, 2)
        e = self._excitation(excitation, 0.0, S, W)
        s, sd, sdd = (np.zeros((S, npu, U, W)),) * 3 if e is None else e
        G, rows = self.rail_map(0.0)
        jr, ur = self._p_row[rows], self._p_unit[rows]
        sd2, s2 = sd.reshape(S, npu, UW), s.reshape(S, npu, UW)
        m_p = self._m[nf:, None, None]
        Ff = -(u.C[:nf, nf:] @ sd2 + u.K[:nf, nf:] @ s2).reshape(S, nf, U, W)
        Fp = -(m_p * sdd) - (u.C[nf:, nf:] @ sd2 + u.K[nf:, nf:] @ s2).reshape(S, npu, U, W) - lam0
        F = np.zeros((S, Unf + nm, W))
        F[:, :Unf] = Ff.transpose(0, 2, 1, 3).reshape(S, Unf, W)
        if rows.size:
            F[:, Unf:] += G.T @ Fp[:, jr, ur]
        Md, Cd, Kd = self.dense_matrices(0.0)
        xfull = np.concatenate([xf.transpose(0, 2, 1, 3).reshape(S, Unf, W), xq], axis=1)
        vfull = np.concatenate([vf.transpose(0, 2, 1, 3).reshape(S, Unf, W), vq], axis=1)
        afull = np.zeros((S, Unf + nm, W))
        if Md.size:
            lu = sla.lu_factor(Md)
            rhs = F - Cd @ vfull - Kd @ xfull
            for k in range(S):
                afull[k] = sla.lu_solve(lu, rhs[k])
        af = afull[:, :Unf].reshape(S, U, nf, W).transpose(0, 2, 1, 3).copy()
        aq = afull[:, Unf:].copy()
        Xp, Vp, Ap = (np.zeros((S, npu, U, W)) for _ in range(3))
        if rows.size:
            Xp[:, jr, ur] = G @ xq
            Vp[:, jr, ur] = G @ vq
            Ap[:, jr, ur] = G @ aq
        lam = m_p * (Ap + sdd) + lam0
        E = np.empty((S, ne, U, W))
        E[:, :nf], E[:, nf:] = vf, Vp + sd
        lam += (u.C[nf:] @ E.reshape(S, ne, UW)).reshape(S, npu, U, W)
        E[:, :nf], E[:, nf:] = xf, Xp + s
        lam += (u.K[nf:] @ E.reshape(S, ne, UW)).reshape(S, npu, U, W)
        return xf, vf, af, xq, vq, aq, lam

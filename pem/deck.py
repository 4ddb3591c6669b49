"""The deck-acceleration check: a low-pass filter on the deck's vertical acceleration.

EN 1990 Annex A2, A2.4.4.2.1(4)P limits the peak vertical acceleration of a railway bridge deck,
calculated along each track, to 3.5 m/s^2 on ballasted track and 5 m/s^2 on direct-fastened
decks, counting frequencies up to the greatest of

    30 Hz,   1.5 f_1,   f_3,                                                            (D.1)

with f_1 the fundamental frequency of the member and f_3 the frequency of its third mode.  Here
the member is a span, as a simply supported beam with the case's calibrated span frequencies:
its modes are the vertical and lateral bending modes n^2 f_v, n^2 f_l and the torsional modes
n f_t (n = 1, 2, ...); f_1 = f_v and f_3 is the third lowest of them all.

The frequencies beyond the cut-off f_c are removed by the analog Butterworth low-pass filter of
order N,

    |H_a(f)|^2 = 1 / (1 + (f / f_c)^(2 N)),                                            (D.2)

in the state space x' = A x + b u, y = c^T x (the companion form of its denominator, in the
scaled time tau = omega_c t, omega_c = 2 pi f_c, where a step is h = omega_c dt).  It is applied
exactly to the acceleration u interpolated linearly between the integrator's steps (first-order
hold; Franklin, Powell & Workman, Digital Control of Dynamic Systems, Section 6.3): with
Phi = exp(A h), g_0 = int_0^h exp(A s) ds b and g_1 = int_0^h exp(A (h - s)) s ds b / h (all three
from one matrix exponential of an augmented matrix),

    x_{n+1} = Phi x_n + (g_0 - g_1) u_n + g_1 u_{n+1}.                                  (D.3)

The linear interpolation loses (pi f dt)^2 / 3 of each frequency f (the factor sinc^2(f dt) of
its kernel, below).  The output corrects it to fourth order: y = (1 - dt^2/12 d^2/dt^2) c^T x
multiplies frequency f by 1 + (2 pi f dt)^2 / 12, and y'' = c^T A^2 x + (c^T A b) u for N >= 2
(c^T b = 0), so in the scaled step h = omega_c dt

    y_n = c~^T x_n - (h^2/12) (c^T A b) u_n,   c~ = (I - (h^2/12) A^2)^T c.

In the state xi_n = x_n - g_1 u_n this is the recursion

    y_n = c~^T xi_n + d u_n,   xi_{n+1} = Phi xi_n + e u_n,
    d = c~^T g_1 - (h^2/12) c^T A b,   e = Phi g_1 + g_0 - g_1.                         (D.4)

An input that jumps at a step's instant t_n, from u_n^- (the value the recursion took there)
to u_n^+ (the right-hand limit, the start of the interpolation to u_{n+1}), leaves the analog
state x_n as it is and changes the next one by (g_0 - g_1)(u_n^+ - u_n^-), so

    xi_{n+1} <- xi_{n+1} + (g_0 - g_1) (u_n^+ - u_n^-)                                   (D.6)

keeps the filter exact for the piecewise linear input with that jump.

No frequency is warped: the discrete filter is the analog one acting on the interpolated input,
whose spectrum holds the input's frequency f and its images f + k/dt, each weighted by the
interpolation kernel's transform sinc^2, and then the output's correction.  Its response to a
sampled exp(i 2 pi f t) is therefore

    H(f) = sum_k sinc^2(f dt + k) (1 + (2 pi (f dt + k))^2 / 12) H_a(f + k/dt),          (D.5)

sinc(x) = sin(pi x) / (pi x); it tends to H_a(f) as dt -> 0: in the pass band the term k = 0 is
1 - (pi f dt)^4 / 15 of it, and the images add about 2 (pi f dt)^2 (f_c dt)^N.

The filter is linear and time-invariant, so the filtered output of every column (pseudo-
excitation or Monte Carlo sample) is the same linear map of its own unfiltered history: the PEM's
sigma of the filtered output is the sigma of the filtered process, exactly as for the other
outputs.  It is at rest before t = 0: x_0 = 0, i.e. xi_0 = -g_1 u_0, whatever the first value.
The recursion is elementwise over the signals, in a fixed order, so a column's bits do not depend
on how many columns are filtered beside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = ["LowPassFilter", "FilterState", "butterworth_denominator", "code_cutoff", "span_cutoff", "bridge_cutoff",
           "span_mode_frequencies", "DEFAULT_ORDER",
           "CODE_FLOOR_HZ"]

#: The frequency below which every mode counts, whatever the span (Eq. (D.1)), Hz.
CODE_FLOOR_HZ = 30.0

#: The filter's order by default: a fourth-order Butterworth passes 93 % of the amplitude at
#: 0.8 f_c and 6 % at 2 f_c (Eq. (D.2)).
DEFAULT_ORDER = 4


def span_mode_frequencies(vertical: float, lateral: float, torsional: float, n_modes: int = 3) -> np.ndarray:
    """The lowest ``n_modes`` natural frequencies (Hz, ascending) of a simply supported span with
    first vertical, lateral and torsional frequencies ``vertical``, ``lateral``, ``torsional``:
    the bending modes n^2 f_v, n^2 f_l and the torsional modes n f_t."""
    n = np.arange(1, n_modes + 1, dtype=float)
    f = np.concatenate([n**2 * float(vertical), n**2 * float(lateral), n * float(torsional)])
    return np.sort(f)[:n_modes]


def code_cutoff(fundamental: float, third: float) -> float:
    """The cut-off frequency of EN 1990 A2.4.4.2.1(4)P, Eq. (D.1): the greatest of 30 Hz, 1.5 times
    the member's fundamental frequency and the frequency of its third mode (Hz)."""
    return float(max(CODE_FLOOR_HZ, 1.5 * float(fundamental), float(third)))


def span_cutoff(vertical: float, lateral: float, torsional: float) -> float:
    """:func:`code_cutoff` of a simply supported span with first vertical, lateral and torsional
    frequencies ``vertical``, ``lateral``, ``torsional`` (Hz; :func:`span_mode_frequencies`): f_1 the
    vertical one."""
    return code_cutoff(vertical, span_mode_frequencies(vertical, lateral, torsional)[2])


def bridge_cutoff(bridge) -> float:
    """:func:`code_cutoff` of a bridge's span: from its span parameters where it has them
    (:class:`pem.bridge_fe.BridgeParameters`, :func:`span_cutoff`), else from its own modes (f_1 and
    f_3 its first and third natural frequencies, or its highest where it has fewer: a bridge of
    one member)."""
    p = getattr(bridge, "parameters", None)
    if p is not None:
        f = p.span_frequencies
        return span_cutoff(f["vertical_frequency"], f["lateral_frequency"], f["torsional_frequency"])
    f = np.sort(np.asarray(bridge.frequencies_hz, float))
    return code_cutoff(f[0], f[min(2, len(f) - 1)])


def butterworth_denominator(order: int) -> np.ndarray:
    """Coefficients of the normalised Butterworth denominator (omega_c = 1), highest power first:
    prod_k (s^2 + 2 sin((2 k + 1) pi / (2 N)) s + 1), times (s + 1) for odd N."""
    den = np.array([1.0])
    for k in range(order // 2):
        den = np.polymul(den, [1.0, 2.0 * np.sin((2 * k + 1) * np.pi / (2 * order)), 1.0])
    if order % 2:
        den = np.polymul(den, [1.0, 1.0])
    return den


@dataclass(frozen=True)
class LowPassFilter:
    """The Butterworth low-pass filter of ``order`` (>= 2) with cut-off ``cutoff`` (Hz), applied
    exactly to the input interpolated linearly between steps of ``dt`` (s), its output corrected
    for the interpolation's loss: Eqs. (D.2)-(D.4).

    ``phi`` (N, N), ``e``, ``c`` (N,) and ``d`` are the recursion's coefficients (D.4); ``g1``
    (N,) gives its start at rest, xi_0 = -g_1 u_0; ``jump`` (N,), g_0 - g_1, the state's change
    per unit jump of the input at a step's instant (D.6).
    """

    order: int
    cutoff: float
    dt: float
    phi: np.ndarray
    e: np.ndarray
    c: np.ndarray
    d: float
    g1: np.ndarray
    jump: np.ndarray

    @classmethod
    def butterworth(cls, order: int, cutoff: float, dt: float) -> "LowPassFilter":
        """The filter of Eqs. (D.2)-(D.4); ``cutoff`` below the Nyquist frequency 1 / (2 dt)."""
        order, cutoff, dt = int(order), float(cutoff), float(dt)
        if order < 2:
            raise ValueError(f"order = {order}: must be >= 2")
        if not 0.0 < cutoff < 0.5 / dt:
            raise ValueError(f"cutoff = {cutoff:g} Hz: must be in (0, {0.5 / dt:g}) Hz, below the Nyquist "
                             f"frequency of dt = {dt:g} s")
        den = butterworth_denominator(order)
        N = order
        A = np.zeros((N, N))  # companion form in the scaled time omega_c t: x_1 = y, x_k' = x_k+1
        A[:-1, 1:] = np.eye(N - 1)
        A[-1] = -den[:0:-1]
        b = np.zeros(N)
        b[-1] = 1.0
        c = np.zeros(N)
        c[0] = 1.0
        h = 2.0 * np.pi * cutoff * dt  # the step in scaled time
        M = np.zeros((N + 2, N + 2))  # d/dt [x; u; w] with u' = w (the input's slope), w' = 0
        M[:N, :N] = A * h
        M[:N, N] = b * h
        M[N, N + 1] = 1.0
        E = scipy.linalg.expm(M)
        phi, g0, g1 = E[:N, :N], E[:N, N], E[:N, N + 1]
        k = h * h / 12.0  # the output's correction (1 - dt^2/12 d^2/dt^2), in scaled time
        c_out = c - k * (A @ A).T @ c
        return cls(order, cutoff, dt, phi, phi @ g1 + g0 - g1, c_out, float(c_out @ g1 - k * (c @ A @ b)), g1,
                   g0 - g1)

    def analog_magnitude(self, frequency) -> np.ndarray:
        """|H_a| of the analog filter at ``frequency`` (Hz), Eq. (D.2)."""
        r = np.asarray(frequency, float) / self.cutoff
        return 1.0 / np.sqrt(1.0 + r ** (2 * self.order))

    def analog_response(self, frequency) -> np.ndarray:
        """H_a(i 2 pi f) of the analog filter (complex)."""
        s = 1j * np.asarray(frequency, float) / self.cutoff
        return 1.0 / np.polyval(butterworth_denominator(self.order), s)

    def response(self, frequency, n_images: int = 200) -> np.ndarray:
        """H(f) of the discrete filter from the series (D.5), summed over |k| <= ``n_images``."""
        f = np.asarray(frequency, float)[..., None]
        k = np.arange(-n_images, n_images + 1)
        x = f * self.dt + k
        return np.sum(np.sinc(x) ** 2 * (1 + (2 * np.pi * x) ** 2 / 12) * self.analog_response(f + k / self.dt),
                      axis=-1)

    def transfer(self, frequency) -> np.ndarray:
        """H(f) = d + c^T (z I - Phi)^-1 e at z = exp(i 2 pi f dt), from the recursion (complex)."""
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(frequency, float)) * self.dt)
        N = self.order
        H = np.array([self.d + self.c @ np.linalg.solve(zi * np.eye(N) - self.phi, self.e) for zi in z])
        return H.reshape(np.shape(frequency))

    def state(self, shape, dtype=np.float64) -> "FilterState":
        """A state at rest for signals of ``shape`` (one filter per element)."""
        return FilterState(self, shape, dtype)


class FilterState:
    """The running state of a :class:`LowPassFilter` for an array of signals, Eq. (D.4).

    :meth:`step` takes the signals' values at the next step (an array of the state's shape, of up
    to three axes) and overwrites them with the filtered values; the steps must come in order,
    each once, from t = 0 (the first call sets the start at rest, xi_0 = -g_1 u_0). The arithmetic
    is elementwise in a fixed order (:func:`pem.kernels.lowpass_step`), so a signal's bits do not
    depend on the others.
    """

    def __init__(self, lowpass: LowPassFilter, shape, dtype=np.float64):
        self.dtype = np.dtype(dtype)
        self.shape = tuple(shape)
        if len(self.shape) > 3:
            raise ValueError(f"shape {self.shape}: at most three axes")
        self._view = (1,) * (3 - len(self.shape)) + self.shape  # the kernel's three axes
        cast = lambda a: np.ascontiguousarray(a, self.dtype)
        self._phi, self._e, self._c, self._g1 = cast(lowpass.phi), cast(lowpass.e), cast(lowpass.c), cast(lowpass.g1)
        self._jump = cast(lowpass.jump)
        self._d = self.dtype.type(lowpass.d)
        self._xi = np.zeros((lowpass.order,) + self._view, self.dtype)
        self._started = False
        # numba is a slow import: not at module level, where the case validation reads the
        # cut-off rule without filtering anything
        from .kernels import lowpass_step

        self._kernel = lowpass_step

    def shift(self, axis: int, count: int) -> None:
        """Move the signals along ``axis`` (of the state's shape) by ``count`` >= 0: signal j
        takes the state of signal j + count, and the last ``count`` signals are at rest with
        zero input."""
        count = int(count)
        if count < 0:
            raise ValueError(f"count = {count}: must be >= 0")
        if not count:
            return
        xi = np.moveaxis(self._xi, 1 + axis + 3 - len(self.shape), 0)  # the signals' axis first
        n = xi.shape[0]
        xi[:max(n - count, 0)] = xi[count:]
        xi[max(n - count, 0):] = 0.0

    def input_jump(self, delta: np.ndarray) -> None:
        """The signals' inputs jump at the instant of the last step filtered, by ``delta`` (the
        state's shape): from the value filtered then to ``delta`` more, from which the input runs
        on to the next step's value (Eq. (D.6))."""
        if not self._started:
            raise ValueError("input_jump before the first step: the filter starts at rest from its first value")
        delta = np.asarray(delta, self.dtype).reshape(self._view)
        self._xi += self._jump.reshape((-1,) + (1,) * 3) * delta

    def step(self, x: np.ndarray) -> None:
        """Filter one step in place: ``x`` (the state's shape) becomes the filtered value."""
        if x.shape != self.shape or x.dtype != self.dtype:
            raise ValueError(f"signals of shape {x.shape} and {x.dtype}: the state holds {self.shape}, "
                             f"{self.dtype}")
        self._kernel(x[(None,) * (3 - x.ndim)], self._xi, self._phi, self._e, self._c, self._d, self._g1,
                     not self._started)
        self._started = True

"""The columns of the integrator (:mod:`pem.integrator`): what drives them, their slab layout,
and what a reader sees at each step.

Every right-hand side of the coupled system is a column: the deterministic run, each
pseudo-excitation's real and imaginary parts, each Monte Carlo sample. An :class:`Excitation`
gives the irregularity of every column at every wheelset; :class:`HarmonicColumns` describes
track-fixed harmonics, which the integrator writes analytically instead. The integrator keeps
the columns as slabs of ``slab_width`` columns, arrays of shape (n_slabs, ..., slab_width),
column c = s * slab_width + w (:func:`to_columns`, :func:`to_slabs`), and yields a
:class:`StepState` per step. Under harmonic columns the units that have not yet reached the
bridge may be the mirror image of one that is advanced; :class:`MirroredUnits` writes their rows
when a reader first asks for them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from . import kernels

__all__ = ["Excitation", "HarmonicColumns", "to_columns", "to_slabs", "StepState", "MirroredUnits"]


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

    The integrator keeps the columns as slabs (:mod:`pem.integrator`): arrays of shape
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

    ``aq_restart`` (n_slabs, n_modes, slab_width): on a step at whose start a viaduct's window
    moved on, the modal accelerations at that start in the new window (Eq. (W.4) of
    :mod:`pem.viaduct`), the right-hand limit of the accelerations there; None on other steps.
    """

    def __init__(self, step, t, af, Q, lam, pred_f, beta_dt2, gamma_dt, mirror=None, aq_restart=None):
        self.step, self.t = step, t
        self.aq_restart = aq_restart
        self._af, self._lam = af, lam
        self._Q = Q  # (n_slabs, 3, n_modes, W): [a_q; x~_q; v~_q]
        self.aq_slabs = Q[:, 0]
        pred_q = (Q[:, 1], Q[:, 2])
        self._pred = {"f": pred_f, "q": pred_q}  # (x~, v~) per part
        self._coef = (beta_dt2, gamma_dt)
        self._cache = {}
        self._mirror = mirror  # fills the mirrored units' rows when first asked for (:class:`MirroredUnits`)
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
            if part == "f":  # (work rows, (rows of x~, rows of v~)): see pem.integrator.PlaneLayout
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


class MirroredUnits:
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

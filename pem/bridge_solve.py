"""The bridge solve of a time step: the modal accelerations from the Schur complement.

With M^ = M + dt/2 C + beta dt^2 K (:mod:`pem.integrator`, Eq. (S.3)), eliminating the vehicle's
accelerations leaves the bridge's Schur complement

    S(t) = D + Gamma^T Shat Gamma,   D = diag(1 + dt/2 c' + beta dt^2 w'^2),
    Shat = M^_pp - M^_pf M^_ff^-1 M^_fp,                                                    (S.4)

whose inner matrix Shat is constant per unit (block-diagonal over the units). With
d0 = -D^-1 (c v~_q + w^2 x~_q) and R_p the prescribed rows' right-hand side, the modal
accelerations are a_q = S^-1 D d0 + S^-1 Gamma^T R_p. :class:`BridgeSolve` gives each step's
operators in the form that costs fewer operations per column:

* full: SG = [S^-1 D | S^-1 Gamma^T] (n_modes x (n_modes + r)), one product, with S inverted by
  Cholesky in double precision (:func:`spd_inverse`);
* low rank (r^2 < ``low_rank_limit`` n_modes^2, r the prescribed rows of the wheels on the
  bridge): by the Woodbury identity, with H = Gamma D^-1 Gamma^T and M = (Shat^-1 + H)^-1
  (r x r, by Cholesky; Shat^-1 is kept per set of wheels; M = (I + Shat H)^-1 Shat where Shat
  is singular), u = Gamma d0 and E = (I - M H) R_p - M u, a_q = d0 + D^-1 Gamma^T E and
  Gamma a_q = u + H E: 8 r n_modes + 6 r^2 operations per column instead of
  2 n_modes^2 + 8 r n_modes, and an r x r solve per step instead of the n_modes x n_modes
  inverse.

Per column the two forms cost the same at r^2 = n_modes^2 / 3; the full form's per-step inverse
moves the balance up, and :data:`LOW_RANK_LIMIT` is the faster of 0.6 and 1/3 for a
1200-column chunk of the paper case in alternating runs.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

__all__ = ["BridgeSolve", "StepOperators", "spd_inverse", "LOW_RANK_LIMIT"]

#: Default of ``low_rank_limit`` (module docstring).
LOW_RANK_LIMIT = 0.6

#: Steps whose operators a solve keeps, and the lock that guards them: integrations of column
#: chunks in threads share the system and reuse each other's operators while they stay within
#: this many steps of each other.
_OPS_KEPT = 32
_OPS_BATCH = 16
_OPS_LOCK = threading.Lock()


@functools.lru_cache(maxsize=8)
def strict_lower(n: int):
    """Indices of the strict lower triangle of an n x n matrix (kept for the last few n)."""
    return np.tril_indices(n, -1)


def spd_inverse(S: np.ndarray) -> np.ndarray:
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
    lower = strict_lower(inv.shape[0])
    inv[lower] = inv.T[lower]  # potri leaves the upper triangle: mirror it
    return inv


@dataclass(frozen=True)
class StepOperators:
    """Operators of one step (:meth:`BridgeSolve.operators`): ``rows`` of the wheels on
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

    def astype(self, dtype) -> "StepOperators":
        """The same operators in ``dtype`` (computed in double precision, then rounded)."""
        cast = {k: getattr(self, k) for k in ("G", "SG", "H", "W1", "GtD")}
        return StepOperators(self.rows, self.idx, **{k: None if v is None else v.astype(dtype) for k, v in cast.items()})


class BridgeSolve:
    """The operators of every step's bridge solve (module docstring), computed once per step.

    Parameters
    ----------
    rail_map : callable
        ``rail_map(t) -> (G, rows)``: Gamma(t) of the wheels on the bridge and their prescribed
        rows, unit-major (:meth:`pem.system.TrainBridgeSystem.rail_map`).
    dt : float
        Time step, s.
    diagonal : (n_modes,) array
        D of (S.4).
    inner : (n_units n_prescribed, n_units n_prescribed) array
        Shat of (S.4) over every unit, unit-major.
    n_prescribed : int
        Prescribed coordinates per unit.
    n_units : int
    low_rank_limit : float
        The low-rank form is taken when r^2 < low_rank_limit * n_modes^2.
    """

    def __init__(self, rail_map: Callable, dt: float, diagonal: np.ndarray, inner: np.ndarray, n_prescribed: int,
                 n_units: int, low_rank_limit: float = LOW_RANK_LIMIT):
        self.rail_map, self.dt = rail_map, float(dt)
        self.diagonal, self.inner = np.asarray(diagonal, float), np.asarray(inner, float)
        self.n_modes, self.n_units = len(self.diagonal), int(n_units)
        self.low_rank_limit = float(low_rank_limit)
        p = np.arange(self.n_units * n_prescribed)
        self.p_row, self.p_unit = p % n_prescribed, p // n_prescribed
        self._cache = OrderedDict()  # the recent steps' operators
        self._rows = {}  # per set of wheels on the bridge (wheel_rows)

    def __getstate__(self):
        """Pickled without the operators and rows it keeps: a worker process computes its own,
        and a task that holds this solve may be pickled for a worker (by the pool's feeder
        thread) while this process integrates on it and fills them."""
        state = dict(self.__dict__)
        state["_cache"], state["_rows"] = OrderedDict(), {}
        return state

    def operators(self, n: int, dtype) -> StepOperators:
        """The operators of step n (t = n dt) in ``dtype``.

        They are computed in double precision and rounded to ``dtype`` per request. Those of
        the last few steps are kept (thread-safe), so that integrations advanced in lockstep (the
        PEM's pseudo columns in single precision beside its mean in double,
        :mod:`pem.pseudo_excitation`), or in threads of one process (a dask worker with several
        threads), factorise once per step. They are computed ``_OPS_BATCH`` steps at a time:
        between two steps' passes over the columns their small matrices would be evicted from
        the cache, computed together they stay in it.
        """
        dtype = np.dtype(dtype)
        with _OPS_LOCK:  # integrations in threads of one process may share one system
            entry = self._cache.get(n)
            if entry is None:  # this step and the next few (see above)
                for m in range(n, n + _OPS_BATCH):
                    if m not in self._cache:
                        self._cache[m] = {np.dtype(np.float64): self._compute(m)}
                while len(self._cache) > _OPS_KEPT:
                    self._cache.popitem(last=False)
                entry = self._cache[n]
            out = entry.get(dtype)
            if out is None:
                out = entry[dtype] = entry[np.dtype(np.float64)].astype(dtype)
        return out

    def _compute(self, n: int) -> StepOperators:
        nm, Db = self.n_modes, self.diagonal
        G, rows = self.rail_map(n * self.dt)
        r = rows.size
        if not r:
            return StepOperators(rows, np.zeros(0, dtype=int))
        order, idx, Shat, Shat_inv = self.wheel_rows(rows)
        G64 = G[order]
        if r * r < self.low_rank_limit * nm * nm:
            GtD = G64.T / Db[:, None]
            H = G64 @ GtD
            if Shat_inv is not None:  # (Shat^-1 + H)^-1, both SPD
                M = spd_inverse(Shat_inv + H)
            else:
                M = np.linalg.solve(np.eye(r) + Shat @ H, Shat)
            W1 = np.hstack([np.eye(r) - M @ H, -M])
            return StepOperators(rows, idx, G64, H=H, W1=W1, GtD=GtD)
        S = G64.T @ Shat @ G64
        S[np.diag_indices(nm)] += Db
        Si = spd_inverse(S)
        SG = np.empty((nm, nm + r))
        np.multiply(Si, Db[None, :], out=SG[:, :nm])
        np.matmul(Si, G64.T, out=SG[:, nm:])
        return StepOperators(rows, idx, G64, SG=SG)

    def wheel_rows(self, rows: np.ndarray):
        """For the prescribed rows of the wheels on the bridge (unit-major, from ``rail_map``):
        their order by the component-major numbering, that numbering (p U + u), the inner
        matrix Shat of (S.4) over them and its inverse (Shat is a principal block of the Schur
        complement of M^, SPD when the wheels have mass; None when not, e.g. moving loads); kept
        per set of wheels (a few dozen sets per crossing)."""
        key = rows.tobytes()
        hit = self._rows.get(key)
        if hit is None:
            cm = self.p_row[rows] * self.n_units + self.p_unit[rows]
            order = np.argsort(cm, kind="stable")
            Shat = self.inner[np.ix_(rows[order], rows[order])]
            try:
                Shat_inv = spd_inverse(Shat.copy())
            except np.linalg.LinAlgError:  # a massless moving load: Shat = 0
                Shat_inv = None
            hit = (order, cm[order], Shat, Shat_inv)
            self._rows[key] = hit
        return hit

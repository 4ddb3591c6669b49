"""Coupled train–bridge system and its many-column Newmark integrator.

Zhang et al. (2021), Eqs. (2)-(8); corrections of NOTES.md section 1.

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
Newmark's average-acceleration rule (gamma = 1/2, beta = 1/4), with a0 = 4/dt^2, a1 = 2/dt,
a2 = 4/dt and the matrices evaluated at t_{n+1}:

    u_n = a0 x_n + a2 v_n + a_n,    w_n = a1 x_n + v_n,
    (K + a1 C + a0 M) x_{n+1} = F_{n+1} + M u_n + C w_n,                                     (S.3)
    a_{n+1} = a0 x_{n+1} - u_n,     v_{n+1} = a1 x_{n+1} - w_n.

The system is linear, so every right-hand side shares one factorisation per step: the
deterministic run, every pseudo-excitation (real and imaginary parts), every Monte Carlo
sample are *columns* of one array advanced together. The factorisation exploits the structure:
with K^ = K + a1 C + a0 M, the vehicle block K^_ff is constant and block-diagonal, so
eliminating x_f leaves the bridge Schur complement

    S(t) = diag(w^2 + a1 c + a0) + Gamma^T (K^_pp - K^_pf K^_ff^-1 K^_fp) Gamma,             (S.4)

whose inner matrix is constant per unit; only S (n_modes square) is factorised (Cholesky) at
each step. Per column and step the work is a few products with Gamma and with the units'
small constant matrices.

Organisation of a step (all columns at once; the loop is bound by memory traffic, so passes
over the (rows, n_units, n_columns) arrays are few and most work is matrix products):

* the state is stored stacked, vehicle rows [v_f; a_f; x_f] and bridge rows [v_q; a_q; x_q],
  so that the predictors [u; w] of (S.3) and the updates [v; a] = [a1 x - w; a0 x - u] are
  each one tiny product (2 x 3) that streams the arrays once;
* the vehicle work rows z = [u_f; w_f; W_p; s'; U_p; s''; s; g] (W_p = Gamma w_q,
  U_p = Gamma u_q for the wheels on the bridge, in one product with Gamma; g the gravity
  weight) give the right-hand side and the elimination of x_f in one product,
  [R_p; y_f] = L z, with R_p the prescribed rows' residual and y_f = K^_ff^-1 (...) ;
* the bridge solve is x_q = S^-1 (u_q + diag(c) w_q) + (S^-1 Gamma^T) R_p, one product;
* with X_q = Gamma x_q, one product [Shat; -W] X_q gives x_f = y_f - W X_q and the contact
  forces lambda = Shat X_q - R_p (Eq. (V.3) with the Newmark relations substituted; Shat is
  the unit's inner matrix of (S.4)).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Iterator, Protocol

import numpy as np
import scipy.linalg as sla

from .coupling import RailShapes
from .vehicle import VehicleUnit

__all__ = ["TrainBridgeSystem", "Excitation", "StepState"]


def _spd_inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix by Cholesky (LAPACK potrf + potri).

    For many right-hand sides one explicit inverse and a matrix product is several times faster
    than triangular solves; S here is well conditioned (its diagonal carries 4/dt^2).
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


@functools.lru_cache(maxsize=8)
def _strict_lower(n: int):
    return np.tril_indices(n, -1)


class Excitation(Protocol):
    """Irregularity seen by every wheelset, one column per right-hand side.

    ``excitation(t, x)`` takes the time (s) and the wheelsets' positions x (m, shape
    (n_axles,)) and returns ``(s, s_dot, s_ddot)``, each of shape (n_axles, 3, n_columns):
    the [vertical (m), roll (rad), lateral (m)] irregularity at each wheelset and its first and
    second time derivatives.
    """

    def __call__(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@dataclass
class StepState:
    """State of all columns at one time: arrays with the column axis last.

    xf, vf, af: (n_free, n_units, n_columns) vehicle free coordinates, velocities, accelerations
    (component-major, so that each unit-level product is one matrix product over all units);
    xq, vq, aq: (n_modes, n_columns) bridge modal coordinates; lam: (n_axles, 3, n_columns)
    generalized contact forces [P_L + P_R (N), (g0/2)(P_L - P_R) (N m), 2 Q (N)] of Eq. (V.3).
    """

    step: int
    t: float
    xf: np.ndarray
    vf: np.ndarray
    af: np.ndarray
    xq: np.ndarray
    vq: np.ndarray
    aq: np.ndarray
    lam: np.ndarray


class TrainBridgeSystem:
    """A train of identical units crossing a modal bridge at constant speed.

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
    """

    def __init__(self, unit: VehicleUnit, unit_positions, speed: float, dt: float, bridge=None,
                 load_spread: float = 0.0):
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
            self._omega2 = (2 * np.pi * np.asarray(bridge.frequencies_hz)) ** 2
            self._cb = np.asarray(bridge.damping, dtype=float)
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

    # ------------------------------------------------------------------ operators
    def _prepare(self) -> None:
        u = self.unit
        nf, npu = u.n_free, u.n_prescribed
        dt = self.dt
        self._a = (4.0 / dt**2, 2.0 / dt, 4.0 / dt)
        a0, a1, a2 = self._a
        Kh = u.K + a1 * u.C + a0 * u.M
        Khff, Khfp, Khpf, Khpp = Kh[:nf, :nf], Kh[:nf, nf:], Kh[nf:, :nf], Kh[nf:, nf:]
        self._Kff_inv = np.linalg.inv(Khff) if nf else np.zeros((0, 0))
        self._W = self._Kff_inv @ Khfp
        self._Khpf = Khpf
        Shat = Khpp - Khpf @ self._W
        self._Shat = sla.block_diag(*([Shat] * self.n_units)) if self.n_units else np.zeros((0, 0))
        # the units' mass matrix is diagonal for cars and moving loads: applied elementwise
        self._m = np.diag(u.M).copy()
        if np.abs(u.M - np.diag(self._m)).max(initial=0.0) > 0:
            raise ValueError("the unit mass matrix must be diagonal (lumped rigid bodies)")
        self._Ce = u.C
        self._Kp = u.K[:, nf:]
        self._Cp_rows = u.C[nf:]
        self._Kp_rows = u.K[nf:]
        self._Db = self._omega2 + a1 * self._cb + a0
        # One product for the vehicle side of a step. With the work rows
        # z = [u_f; w_f; W_p; s'; U_p; s''; s; g] (per unit and column; W_p, U_p the rail's
        # Gamma w_q, Gamma u_q, g the gravity weight), the right-hand side of the extended
        # coordinates is h = A z = C [w_f; W_p - s'] + M [u_f; U_p - s''] - K_:p s (- lambda_0
        # on the prescribed rows), and eliminating x_f: y_f = K^_ff^-1 h_f, R_p = h_p - K^_pf y_f.
        # L stacks [R_p; y_f] = L z. B = [Shat; -W] maps X_q = Gamma x_q to the contact forces
        # lambda = Shat X_q - R_p (Eq. V.3 with the Newmark relations) and to x_f = y_f - W X_q.
        sizes = (("E1f", nf), ("E2f", nf), ("W", npu), ("sd", npu), ("U", npu), ("sdd", npu),
                 ("s", npu), ("g", 1))
        lay, pos = {}, 0
        for key, size in sizes:
            lay[key] = slice(pos, pos + size)
            pos += size
        lay["n"] = pos
        Md = np.diag(self._m)
        A = np.zeros((nf + npu, pos))
        A[:, lay["E2f"]] = u.C[:, :nf]
        A[:, lay["W"]] = u.C[:, nf:]
        A[:, lay["sd"]] = -u.C[:, nf:]
        A[:, lay["E1f"]] = Md[:, :nf]
        A[:, lay["U"]] = Md[:, nf:]
        A[:, lay["sdd"]] = -Md[:, nf:]
        A[:, lay["s"]] = -u.K[:, nf:]
        A[nf:, lay["g"]] = -np.asarray(u.static_reaction, dtype=float)[:, None]
        Yf = self._Kff_inv @ A[:nf]
        self._z = lay
        self._L = np.ascontiguousarray(np.vstack([A[nf:] - Khpf @ Yf, Yf]))
        self._B = np.ascontiguousarray(np.vstack([Shat, -self._W]))
        # Newmark (Eq. S.3) on stacked rows [v; a; x; u; w]: [u; w] = N0 [v; a; x] and
        # [v; a] = N1 [x; u; w] (tiny products that stream the state once)
        self._newmark = (np.array([[a2, 1.0, a0], [1.0, 0.0, a1]]),
                         np.array([[a1, 0.0, -1.0], [a0, -1.0, 0.0]]))
        # rows of the flattened prescribed coordinates (unit-major) -> (component row, unit)
        p = np.arange(self.n_units * npu)
        self._p_row, self._p_unit = p % npu, p // npu

    def dense_matrices(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Full M(t), C(t), K(t) of Eq. (S.2) over x = [x_f (unit-major); q] (for checks and start-up)."""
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

    def _excitation(self, excitation, t, C):
        """(s, s', s'') at time t, each (n_prescribed, n_units, C) (component-major layout)."""
        U, npu = self.n_units, self.unit.n_prescribed
        if excitation is None:
            return None
        arrays = excitation(t, self.axle_positions(t))
        return tuple(a.reshape(U, npu, C).transpose(1, 0, 2) for a in arrays)

    # ------------------------------------------------------------------ integration
    def integrate(
        self,
        n_steps: int,
        *,
        n_columns: int = 1,
        excitation: Excitation | None = None,
        gravity_weights=None,
        x0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        progress: bool = False,
        blas_threads: int | None = 1,
    ) -> Iterator[StepState]:
        """Advance all columns through ``n_steps`` steps; yields the state at t = 0, dt, ... .

        Parameters
        ----------
        n_steps : int
            Number of time steps; ``n_steps + 1`` states are yielded (t = 0 first).
        n_columns : int
            Number of right-hand-side columns.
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
            to gain from threads, and parallel work is split by columns across processes).
            None leaves the BLAS setting alone.

        The yielded :class:`StepState` arrays are reused by the next step: copy what you keep.
        """
        from contextlib import nullcontext

        from threadpoolctl import threadpool_limits

        limit = nullcontext() if blas_threads is None else threadpool_limits(blas_threads, "blas")
        with limit:
            yield from self._integrate(n_steps, int(n_columns), excitation, gravity_weights,
                                       x0, v0, progress)

    def _integrate(self, n_steps, C, excitation, gravity_weights, x0, v0, progress):
        u = self.unit
        U, nf, npu, nm = self.n_units, u.n_free, u.n_prescribed, self.n_modes
        ne = nf + npu
        UC = U * C
        a0, a1, a2 = self._a
        dt = self.dt
        if gravity_weights is None:
            gw = np.zeros(C) if excitation is not None else np.ones(C)
        else:
            gw = np.asarray(gravity_weights, dtype=float).reshape(C)
        # static contact forces of every column: (npu, U, C)
        lam0 = np.broadcast_to(u.static_reaction[:, None, None] * gw[None, None, :], (npu, U, C))
        m_p = self._m[nf:, None, None]

        # state, component-major: vehicle (nf, U, C), bridge (nm, C)
        xf = np.zeros((nf, U, C))
        vf = np.zeros_like(xf)
        xq = np.zeros((nm, C))
        vq = np.zeros_like(xq)
        if x0 is not None:
            xf[...] = np.asarray(x0)[: U * nf].reshape(U, nf, C).transpose(1, 0, 2)
            xq[...] = np.asarray(x0)[U * nf:]
        if v0 is not None:
            vf[...] = np.asarray(v0)[: U * nf].reshape(U, nf, C).transpose(1, 0, 2)
            vq[...] = np.asarray(v0)[U * nf:]

        zeros_p = np.zeros((npu, U, C))

        def excite(t):
            e = self._excitation(excitation, t, C)
            return (zeros_p, zeros_p, zeros_p) if e is None else e

        # ---- start-up: M(0) a = F(0) - C(0) v - K(0) x with the dense matrices (once)
        t = 0.0
        s, sd, sdd = excite(t)
        G, rows = self.rail_map(t)
        jr, ur = self._p_row[rows], self._p_unit[rows]
        sd2, s2 = sd.reshape(npu, UC), s.reshape(npu, UC)
        Ff = -(self._Ce[:nf, nf:] @ sd2 + self._Kp[:nf] @ s2).reshape(nf, U, C)
        Fp = -(m_p * sdd) - (self._Ce[nf:, nf:] @ sd2 + self._Kp[nf:] @ s2).reshape(npu, U, C) - lam0
        F = np.concatenate([Ff.transpose(1, 0, 2).reshape(U * nf, C), np.zeros((nm, C))])
        if rows.size:
            F[U * nf:] += G.T @ Fp[jr, ur]
        Md, Cd, Kd = self.dense_matrices(t)
        xfull = np.concatenate([xf.transpose(1, 0, 2).reshape(U * nf, C), xq])
        vfull = np.concatenate([vf.transpose(1, 0, 2).reshape(U * nf, C), vq])
        afull = np.linalg.solve(Md, F - Cd @ vfull - Kd @ xfull) if Md.size else np.zeros((0, C))
        af = afull[: U * nf].reshape(U, nf, C).transpose(1, 0, 2).copy()
        aq = afull[U * nf:].copy()
        Xp = np.zeros((npu, U, C))
        Vp = np.zeros_like(Xp)
        Ap = np.zeros_like(Xp)
        if rows.size:
            Xp[jr, ur] = G @ xq
            Vp[jr, ur] = G @ vq
            Ap[jr, ur] = G @ aq
        E = np.empty((ne, U, C))  # extended work array
        lam = np.empty((npu, U, C))
        yield self._state(0, t, xf, vf, af, xq, vq, aq, Xp + s, Vp + sd, Ap + sdd, lam0, E, lam)

        steps = range(1, n_steps + 1)
        if progress:
            from tqdm.auto import tqdm

            steps = tqdm(steps, desc="time steps", unit="step", leave=False, delay=2.0)
        # ---- time stepping (see _prepare for the work arrays' layout)
        lay, L, B, N2 = self._z, self._L, self._B, self._newmark
        cb = self._cb[:, None]
        Db = self._Db[:, None]
        n_rail = npu * U  # prescribed rows of the train (component-major)
        # vehicle work rows: [v_f; a_f; x_f | u_f; w_f; W_p; s'; U_p; s''; s; g] (rows, U, C)
        Zall = np.zeros((3 * nf + lay["n"], U, C))
        Zall[:nf], Zall[nf:2 * nf], Zall[2 * nf:3 * nf] = vf, af, xf
        Z = Zall[3 * nf:]
        Z[lay["g"]] = gw[None, None, :]
        vf, af, xf = Zall[:nf], Zall[nf:2 * nf], Zall[2 * nf:3 * nf]
        Zs = Zall[: 5 * nf].reshape(5, nf * UC)  # [v_f; a_f; x_f; u_f; w_f] as 5 rows
        Z2 = Z.reshape(lay["n"], UC)
        Zu, Zw = Z[lay["U"]].reshape(n_rail, C), Z[lay["W"]].reshape(n_rail, C)
        # bridge work rows [v_q; a_q; x_q; u_q; w_q]
        Q = np.empty((5, nm, C))
        Q[0], Q[1], Q[2] = vq, aq, xq
        vq, aq, xq, uq, wq = Q
        Qs = Q.reshape(5, nm * C)
        O = np.empty((ne, U, C))  # [R_p; y_f]
        Rp = O[:npu].reshape(n_rail, C)
        T = np.empty((ne, U, C))  # [Shat X_q; -W X_q]
        RQ = np.empty((nm + n_rail, C))
        P2 = np.empty((2, n_rail, C))
        Xq = np.zeros((n_rail, C))
        lam_axles = np.empty((self.n_axles, 3, C))  # contact forces of the yielded states
        lam_cm = lam_axles.reshape(U, npu, C).transpose(1, 0, 2)
        on_prev = None
        for n in steps:
            t = n * dt
            G, rows = self.rail_map(t)
            r = rows.size
            if r:
                # the wheels' rows in the component-major order of the unit arrays
                cm = self._p_row[rows] * U + self._p_unit[rows]
                order = np.argsort(cm, kind="stable")
                idx = cm[order]
                Gc = np.ascontiguousarray(G[order])
                S = G.T @ self._Shat[np.ix_(rows, rows)] @ G
                S[np.diag_indices(nm)] += self._Db
                Si = _spd_inverse(S)
                SG = np.empty((nm, nm + r))  # [S^-1 | S^-1 Gamma^T]
                SG[:, :nm] = Si
                np.matmul(Si, Gc.T, out=SG[:, nm:])
            else:
                idx = np.zeros(0, dtype=int)
            if on_prev is None or not np.array_equal(on_prev, idx):
                Zu.fill(0.0)  # rows of wheels off the bridge stay zero
                Zw.fill(0.0)
                Xq.fill(0.0)
                on_prev = idx
            # Newmark predictors (Eq. S.3): u = a0 x + a2 v + a, w = a1 x + v, one product each
            np.matmul(N2[0], Zs[:3], out=Zs[3:])
            np.matmul(N2[0], Qs[:3], out=Qs[3:])
            if r:  # rail under the wheels: Gamma u_q, Gamma w_q
                Pr = P2[:, :r]
                np.matmul(Gc, Q[3:], out=Pr)
                Zu[idx] = Pr[0]
                Zw[idx] = Pr[1]
            if excitation is not None:
                for key, a in zip(("s", "sd", "sdd"), excitation(t, self.axle_positions(t))):
                    np.copyto(Z[lay[key]], a.reshape(U, npu, C).transpose(1, 0, 2))
            # vehicle elimination: [R_p; y_f] = L z, one product (see _prepare)
            np.matmul(L, Z2, out=O.reshape(ne, UC))
            if nm:  # bridge: x_q = S^-1 (u_q + c w_q) + S^-1 Gamma^T R_p
                rq = RQ[:nm]
                np.multiply(wq, cb, out=rq)
                rq += uq
                if r:
                    np.take(Rp, idx, axis=0, out=RQ[nm:nm + r])
                    np.matmul(SG, RQ[:nm + r], out=xq)
                    Xr = P2[0, :r]
                    np.matmul(Gc, xq, out=Xr)
                    Xq[idx] = Xr
                else:
                    np.divide(rq, Db, out=xq)
                # v = a1 x_new - w, a = a0 x_new - u
                np.matmul(N2[1], Qs[2:], out=Qs[:2])
            # [Shat X_q; -W X_q]: lambda = Shat X_q - R_p, x_f = y_f - W X_q
            np.matmul(B, Xq.reshape(npu, UC), out=T.reshape(ne, UC))
            np.subtract(T[:npu], O[:npu], out=lam_cm)
            np.add(O[npu:], T[npu:], out=xf)
            np.matmul(N2[1], Zs[2:], out=Zs[:2])
            yield StepState(n, t, xf, vf, af, xq, vq, aq, lam_axles)

    def _state(self, n, t, xf, vf, af, xq, vq, aq, Xp, Vp, Ap, lam0, E, lam):
        """StepState with the contact forces of Eq. (V.3):
        lambda = lambda_0 + m_p A_p + C_p: [v_f; V_p] + K_p: [x_f; X_p]."""
        u = self.unit
        nf, npu, U = u.n_free, u.n_prescribed, self.n_units
        C = xf.shape[-1]
        ne, UC = nf + npu, U * C
        np.multiply(Ap, self._m[nf:, None, None], out=lam)
        lam += lam0
        E[:nf] = vf
        E[nf:] = Vp
        lam += (self._Cp_rows @ E.reshape(ne, UC)).reshape(npu, U, C)
        E[:nf] = xf
        E[nf:] = Xp
        lam += (self._Kp_rows @ E.reshape(ne, UC)).reshape(npu, U, C)
        lam_axles = lam.reshape(u.n_axles, 3, U, C).transpose(2, 0, 1, 3).reshape(self.n_axles, 3, C)
        return StepState(n, t, xf, vf, af, xq, vq, aq, lam_axles)

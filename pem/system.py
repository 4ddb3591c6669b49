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
Newmark's rule with gamma = 1/2 (:mod:`pem.newmark`: the schemes, Eqs. (S.3) and (S.5), the
bridge modes' pre-warping and the step limit), in its acceleration form. It is
algebraically the displacement form K^ x_{n+1} = F + M u + C w (K^ = M^ / (beta dt^2)) but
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
r x r solve (:mod:`pem.bridge_solve`). Per column and step the work is a few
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
  block-diagonal over them, so the rows are kept grouped, :class:`PlaneLayout`);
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
copies on the other columns), written when a reader asks for them (:class:`pem.columns.MirroredUnits`), and a unit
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

from contextlib import nullcontext
from typing import Iterator

import numpy as np
import scipy.linalg as sla
from scipy.sparse.csgraph import connected_components
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from . import kernels
from .bridge_solve import LOW_RANK_LIMIT, BridgeSolve
from .columns import Excitation, HarmonicColumns, MirroredUnits, StepState
from .coupling import RailShapes
from .newmark import DEFAULT_SCHEME, SCHEMES, check_time_step, prewarped_modes
from .vehicle import VehicleUnit

__all__ = ["TrainBridgeSystem", "PlaneLayout"]


class PlaneLayout:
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
    (:mod:`pem.bridge_solve`).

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
    bridge : pem.bridge.ModalBridge or None
        The bridge's modes (:class:`pem.bridge.BridgeModes`, or any other
        :class:`pem.bridge.ModalBridge`); None for rigid track everywhere.
    load_spread : float
        Half-width of the rail's longitudinal load distribution, m (:mod:`pem.coupling`);
        0 for the paper's point load.
    mirror_units : bool
        See above (a read-only attribute of the same name).
    low_rank_limit : float
        See above (a read-only attribute of the same name).
    scheme : {"fox-goodwin", "average-acceleration"}
        Time-integration scheme (module docstring): Newmark's beta = 1/12 with the bridge's
        modes pre-warped (default), or the trapezoidal rule (:mod:`pem.newmark`). Raises
        :class:`pem.newmark.TimeStepError` if ``dt`` is beyond the Fox-Goodwin scheme's step
        limit (:func:`pem.newmark.max_time_step`).
    """

    def __init__(self, unit: VehicleUnit, unit_positions, speed: float, dt: float, bridge=None,
                 load_spread: float = 0.0, mirror_units: bool = True, low_rank_limit: float = LOW_RANK_LIMIT,
                 scheme: str = DEFAULT_SCHEME):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme = {scheme!r}: must be one of {', '.join(map(repr, SCHEMES))}")
        self.scheme = scheme
        self._mirror_units = bool(mirror_units)
        self._low_rank_limit = float(low_rank_limit)
        self._arguments = dict(unit=unit, unit_positions=unit_positions, speed=speed, dt=dt, bridge=bridge,
                               load_spread=load_spread, mirror_units=mirror_units, low_rank_limit=low_rank_limit,
                               scheme=scheme)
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

    def replaced(self, **changes) -> "TrainBridgeSystem":
        """A new system with the same arguments but ``changes`` (e.g. ``mirror_units=False``)."""
        return TrainBridgeSystem(**{**self._arguments, **changes})

    @property
    def mirror_units(self) -> bool:
        """Whether harmonic columns advance only the units that have met the bridge (and one more)."""
        return self._mirror_units

    @property
    def low_rank_limit(self) -> float:
        """The bridge solve's switch to the low-rank form (:mod:`pem.bridge_solve`)."""
        return self._low_rank_limit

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
        if np.abs(u.M - np.diag(np.diag(u.M))).max(initial=0.0) > 0:
            raise ValueError("the unit mass matrix must be diagonal (lumped rigid bodies)")
        self._m = np.diag(u.M).copy()
        self._Db = 1.0 + gamma * dt * self._cb + beta * dt**2 * self._omega2
        inner = sla.block_diag(*([Shat] * self.n_units)) if self.n_units else np.zeros((0, 0))
        self._solve = BridgeSolve(self.rail_map, dt, self._Db, inner, npu, self.n_units, self._low_rank_limit)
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
        self.layout = PlaneLayout.of(u, L, B)
        # rows of the flattened prescribed coordinates (unit-major) -> (component row, unit)
        self._p_row, self._p_unit = self._solve.p_row, self._solve.p_unit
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
        offset = np.ascontiguousarray(slab * (self.layout.n_rows * self.n_units * W) + col)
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

        # ---- work arrays, slab-major (see the module docstring and PlaneLayout for the layout)
        lay = self.layout
        plain = excitation is None
        groups = [(g["L_plain" if plain else "L"].astype(dtype), g["z_plain" if plain else "z"], g["o"],
                   g["B"].astype(dtype), g["a"]) for g in lay.groups]
        Zb = [np.zeros((S, lay.n_rows, U, W), dtype) for _ in range(2)]  # see PlaneLayout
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
        # are its mirror image (MirroredUnits). Units 0 .. n_act - 1 are advanced.
        mirror = (self._mirror_units and harmonic is not None and x0 is None and v0 is None and U > 1)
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
            ops = self._solve.operators(n, dtype)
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
            if nm:  # bridge: a_q = S^-1 D d0 + S^-1 Gamma^T R_p (pem.bridge_solve)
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
            fill = None if n_act == U else MirroredUnits(n_act, cur, rows_mirror, lam, U, unit_phase, pairs, other)
            yield StepState(n, t, cur[:, :nf], qcur, lam, (cur, rows_f), bdt2, gdt, fill)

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

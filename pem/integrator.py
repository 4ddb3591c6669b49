"""Newmark integration of the coupled train-bridge system, every column at once.

The system of Eq. (S.2) (:mod:`pem.system`) is advanced by :func:`integrate_columns`, which
:meth:`pem.system.TrainBridgeSystem.integrate` calls: :class:`StepConstants` are the operators
that do not change between steps, :class:`PlaneLayout` is the vehicle's work-row layout, and a
:class:`ColumnStepper` holds the work arrays of one integration and advances them a step at a
time, each step in the stages listed below (its methods of the same names).

Time integration
----------------
Newmark's rule with gamma = 1/2 (:mod:`pem.newmark`: the schemes, Eqs. (S.3) and (S.5), the
bridge modes' pre-warping and the step limit), in its acceleration form. It is
algebraically the displacement form K^ x_{n+1} = F + M u + C w (K^ = M^ / (beta dt^2)) but
solves for the acceleration directly, so no acceleration is recovered as the small difference
a0 x_{n+1} - u_n of two large numbers: the state keeps its relative precision, which makes
single precision (``dtype=np.float32``) usable (see :meth:`pem.system.TrainBridgeSystem.integrate`).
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

Mixed consists: the units share their coordinates (:class:`PlaneLayout`) but each type has its
own L, B and Shat; the products run once per run of consecutive units of one type
(:attr:`pem.system.TrainBridgeSystem.unit_runs`), a single run, the same calls, for identical units.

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

Units before the bridge (harmonic columns): units of one type are identical, start from rest and,
until they reach the bridge, run on rigid track, each an uncoupled time-invariant system. Under pair k
unit u sees s_j = base_jk exp(i omega_k t) with base_j,u,k = base_j,v,k exp(i kappa_k (x_u - x_v)),
x_u the units' positions, so its complex response is unit v's times that phase. The integrator
therefore advances only the units up to the last one on the bridge and one more (the front-most
unit still off it, :meth:`pem.system.TrainBridgeSystem.units_needed`); the rows of the units behind are the
mirror image of that one (:func:`pem.kernels.mirror_units`: a complex product per column pair,
copies on the other columns), written when a reader asks for them (:class:`pem.columns.MirroredUnits`), and a unit
starts to be advanced from its mirrored predictors. Only the last run of units of one type is
mirrored (in a mixed consist whose rear car is of another type than the car before it, every unit
is advanced). For the paper case a third of the vehicle's unit-steps are mirrored. A reader that needs only phase-invariant sums (the PEM's) can skip the
mirrored units (``StepState.mirrored_from``, :meth:`StepState.advanced`). Exact up to round-off
(tests/test_pem.py); Monte Carlo columns (random irregularity, not a phase) and runs from a given
initial state advance every unit.

A viaduct's window (:mod:`pem.viaduct`): at a step whose start is an instant where the window
moves on (its start a function of t alone), the modal state of the step's start in every
column is carried into the new window and restarted there (Eq. (W.4)): x_q and v_q by P
(Eq. (W.3)), a_q from the new window's modal equations with the contact forces of that
instant; the predictors and d0 follow from them. The step then runs on the constants of the
new window's kind (its modes' c_i, omega_i^2 and D_i, and its bridge solve), and the rail map
gives Gamma in the window's coordinates.

Column blocks: integrations of several column blocks of one system can run in lockstep (one step
of each in turn, as :mod:`pem.pseudo_excitation` does to keep a block's working set in cache,
and to integrate its mean in double precision beside its single-precision columns); the rail
map and the Schur inverse of the last steps are kept, in double precision and rounded per
dtype, so each step is factorised once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np
import scipy.linalg as sla
from scipy.sparse.csgraph import connected_components
from tqdm.auto import tqdm

from . import kernels
from .bridge_solve import BridgeSolve
from .columns import HarmonicColumns, MirroredUnits, StepState

__all__ = ["StepConstants", "step_constants", "PlaneLayout", "ColumnStepper", "integrate_columns"]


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
    * ``groups``: per group (L, L without its s'' columns, B: each a list with one matrix per
      unit type; Z rows, Z rows without s'', product rows, A rows as slices).

    A unit without such a split is one group. The units of a mixed train share one layout: two
    coordinates are in one group when any type's matrices couple them.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    @classmethod
    def of(cls, units, Ls, Bs, tol: float = 1e-9):
        """The layout of the unit types ``units`` (which share their coordinates) with their
        products L and B (``Ls``, ``Bs``, one per type, :func:`step_constants`)."""
        nf, npu = units[0].n_free, units[0].n_prescribed
        E = sum(np.abs(u.M) + np.abs(u.C) + np.abs(u.K) for u in units)
        adj = E > tol * E.max(initial=0.0)
        n_comp, label = connected_components(adj, directed=False)
        reaction = np.max([np.abs(np.asarray(u.static_reaction, dtype=float)) for u in units], axis=0)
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
        kept = [(np.zeros_like(L), np.zeros_like(B)) for L, B in zip(Ls, Bs)]  # what the groups keep of L and B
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
            Lg = [L[np.ix_(out, cols)] for L in Ls]
            groups.append(dict(L=[np.ascontiguousarray(x) for x in Lg],
                               L_plain=[np.ascontiguousarray(x[:, :z_plain - z0]) for x in Lg],
                               B=[np.ascontiguousarray(B[np.ix_(out, P)]) for B in Bs], z=slice(z0, z),
                               z_plain=slice(z0, z_plain), o=slice(o0, o), a=slice(a0, a)))
            for (Lk, Bk), L, B in zip(kept, Ls, Bs):
                Lk[np.ix_(out, cols)] = L[np.ix_(out, cols)]
                Bk[np.ix_(out, P)] = B[np.ix_(out, P)]
        # the groups must carry all of L and B (what they drop is round-off)
        for (Lk, Bk), L, B in zip(kept, Ls, Bs):
            for full, part, name in ((L, Lk, "L"), (B, Bk, "B")):
                if np.abs(full - part).max(initial=0.0) > 1e-9 * np.abs(full).max(initial=1.0):
                    raise RuntimeError(f"plane groups drop a coupling of {name}")  # pragma: no cover
        return cls(zx=zx, zv=zv, zX=zX, zV=zV, zS=zS, zg=z_g, oR=oR, oy=oy, aP=aP, groups=groups,
                   n_rows=z)


@dataclass(frozen=True)
class StepConstants:
    """The operators of the Newmark step that do not change between steps (Eqs. (S.3), (S.4)).

    Attributes
    ----------
    beta_dt2, gamma_dt : float
        Newmark's beta dt^2 (s^2) and gamma dt (s), gamma = 1/2.
    layout : PlaneLayout
        The vehicle's work rows and its products L and B per group of planes.
    solve : pem.bridge_solve.BridgeSolve
        The bridge solve of every step.
    modal_damping, modal_stiffness : (n_modes,) arrays
        c_i = 2 zeta_i omega_i (1/s) and omega_i^2 (1/s^2) of the bridge's modes as the scheme
        integrates them (pre-warped for the Fox-Goodwin scheme).
    modal_diagonal : (n_modes,) array
        D_i = 1 + gamma dt c_i + beta dt^2 omega_i^2 of (S.4).
    masses : (n_free + n_prescribed, n_units) array
        Each unit's lumped masses and inertias (kg, kg m^2).
    """

    beta_dt2: float
    gamma_dt: float
    layout: PlaneLayout
    solve: BridgeSolve
    modal_damping: np.ndarray
    modal_stiffness: np.ndarray
    modal_diagonal: np.ndarray
    masses: np.ndarray


def step_constants(units, unit_type, dt: float, beta: float, modal_damping, modal_stiffness, rail_map,
                   low_rank_limit: float) -> StepConstants:
    """The :class:`StepConstants` of a train of units on a modal bridge.

    Parameters
    ----------
    units : sequence of pem.vehicle.VehicleUnit
        Extended matrices of each unit type (sharing their coordinates); each mass matrix must be
        diagonal.
    unit_type : (n_units,) int array
        The type (index into ``units``) of every unit, front first.
    dt : float
        Time step, s.
    beta : float
        Newmark's beta (:data:`pem.newmark.SCHEMES`).
    modal_damping, modal_stiffness : (n_modes,) arrays
        c_i (1/s) and omega_i^2 (1/s^2) as integrated.
    rail_map : callable
        ``rail_map(t) -> (G, rows)`` (:meth:`pem.system.TrainBridgeSystem.rail_map`).
    low_rank_limit : float
        The bridge solve's switch to the low-rank form (:mod:`pem.bridge_solve`).
    """
    gamma = 0.5
    products = [_unit_products(u, dt, beta, gamma) for u in units]
    unit_type = np.asarray(unit_type, dtype=int)
    cb, w2 = np.asarray(modal_damping, float), np.asarray(modal_stiffness, float)
    Db = 1.0 + gamma * dt * cb + beta * dt**2 * w2
    inner = sla.block_diag(*[products[k][2] for k in unit_type]) if unit_type.size else np.zeros((0, 0))
    solve = BridgeSolve(rail_map, dt, Db, inner, units[0].n_prescribed, unit_type.size, low_rank_limit)
    masses = np.stack([np.diag(units[k].M) for k in unit_type], axis=1) if unit_type.size else \
        np.zeros((units[0].M.shape[0], 0))
    layout = PlaneLayout.of(units, [L for L, _, _ in products], [B for _, B, _ in products])
    return StepConstants(beta * dt**2, gamma * dt, layout, solve, cb, w2, Db, masses)


def _unit_products(unit, dt: float, beta: float, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L, B, Shat) of one unit type (Eqs. (S.3), (S.4)): the elimination of its free
    accelerations, the map of the rail accelerations to its contact forces and free accelerations,
    and its inner matrix of the bridge's Schur complement."""
    nf, npu = unit.n_free, unit.n_prescribed
    Mh = unit.M + gamma * dt * unit.C + beta * dt**2 * unit.K  # M^ of Eq. (S.3)
    Mhff, Mhfp, Mhpf, Mhpp = Mh[:nf, :nf], Mh[:nf, nf:], Mh[nf:, :nf], Mh[nf:, nf:]
    Mff_inv = np.linalg.inv(Mhff) if nf else np.zeros((0, 0))
    W = Mff_inv @ Mhfp
    Shat = Mhpp - Mhpf @ W
    if np.abs(unit.M - np.diag(np.diag(unit.M))).max(initial=0.0) > 0:
        raise ValueError("the unit mass matrix must be diagonal (lumped rigid bodies)")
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
    A = np.zeros((nf + npu, pos))
    A[:, lay["x"]], A[:, lay["X"]] = -unit.K[:, :nf], -unit.K[:, nf:]
    A[:, lay["v"]], A[:, lay["V"]] = -unit.C[:, :nf], -unit.C[:, nf:]
    A[:, lay["sdd"]] = -unit.M[:, nf:]
    A[nf:, lay["g"]] = -np.asarray(unit.static_reaction, dtype=float)[:, None]
    Yf = Mff_inv @ A[:nf]
    L = np.vstack([A[nf:] - Mhpf @ Yf, Yf])[:, nf:]  # over the logical rows after a_f
    B = np.vstack([Shat, -W])
    return L, B, Shat


def harmonic_pairs(system, h: HarmonicColumns, W: int):
    """The pairs of ``h`` for :func:`pem.kernels.harmonic_rows`, on slabs of W columns.

    Returns (pairs, runs, offset, omega, base): per pair k its [slab, column] of the real
    part; the runs of consecutive pairs of one contact component (rows [k0, k1, component]);
    each pair's offset s * rows * U * W + column in the flattened work rows; omega_k = kappa_k V
    (rad/s), and base (n_axles per unit, n_units, K) = A_k exp(i kappa_k (x_j(0) - x_ref)),
    so that at step time t the pair's irregularity is s = base exp(i omega t),
    s' = i omega s, s'' = -omega^2 s (real part in the pair's first column, imaginary part
    in the second)."""
    kappa = np.asarray(h.kappa, float)
    x0 = system.axle_positions0.reshape(system.n_units, -1).T - float(h.x_ref)  # (na, U)
    base = np.exp(1j * kappa[None, None, :] * x0[:, :, None]) * np.asarray(h.amplitude, float)
    comp = np.asarray(h.component, dtype=np.int64)
    slab, col = np.divmod(np.asarray(h.columns, dtype=np.int64), W)
    if np.any(col >= W - 1):
        raise ValueError(f"harmonic column pairs must lie within slabs of {W} columns")
    pairs = np.ascontiguousarray(np.stack([slab, col], axis=1))
    offset = np.ascontiguousarray(slab * (system.constants.layout.n_rows * system.n_units * W) + col)
    cut = np.flatnonzero(np.diff(comp) != 0) + 1  # runs of pairs exciting one component
    k0 = np.concatenate([[0], cut]).astype(np.int64)
    k1 = np.concatenate([cut, [kappa.size]]).astype(np.int64)
    runs = np.zeros((0, 3), np.int64)
    if kappa.size:
        runs = np.ascontiguousarray(np.stack([k0, k1, comp[k0]], axis=1))
    return pairs, runs, offset, kappa * system.speed, np.ascontiguousarray(base)


def excitation_slabs(system, excitation, t: float, S: int, W: int):
    """(s, s', s'') of ``excitation`` at time t, each (n_slabs, n_prescribed, n_units, slab_width);
    None for no excitation."""
    if excitation is None:
        return None
    U, npu = system.n_units, system.unit.n_prescribed
    arrays = excitation(t, system.axle_positions(t))
    return tuple(a.reshape(U, npu, S, W).transpose(2, 1, 0, 3) for a in arrays)


def initial_state(system, S: int, W: int, excitation, gravity_weights, x0, v0):
    """Initial state (double precision, slab layout): x, v from x0, v0, the accelerations from
    Eq. (S.2) with the dense matrices, and the contact forces of Eq. (V.3),
    lambda = lambda_0 + m_p A_p + C_p: [v_f; V_p] + K_p: [x_f; X_p]. Every product runs per
    slab (stacked), as in the integration.

    Returns (xf, vf, af, xq, vq, aq, lam) in the slab layout: the vehicle's (n_slabs, n_free,
    n_units, W), the modes' (n_slabs, n_modes, W), lam (n_slabs, n_prescribed, n_units, W).
    """
    u = system.unit
    U, nf, npu, nm = system.n_units, u.n_free, u.n_prescribed, system.n_modes
    ne, Unf = nf + npu, U * nf
    solve = system.constants.solve
    reactions = np.stack([np.asarray(v.static_reaction, float) for v in system.units], axis=1) if U else \
        np.zeros((npu, 0))
    lam0 = reactions[None, :, :, None] * gravity_weights.reshape(S, 1, 1, W)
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
    e = excitation_slabs(system, excitation, 0.0, S, W)
    s, sd, sdd = (np.zeros((S, npu, U, W)),) * 3 if e is None else e
    G, rows = system.rail_map(0.0)
    jr, ur = solve.p_row[rows], solve.p_unit[rows]
    m_p = system.constants.masses[nf:, :, None]
    Ff = -(by_type(system, lambda v: v.C[:nf, nf:], sd) + by_type(system, lambda v: v.K[:nf, nf:], s))
    Fp = -(m_p * sdd) - (by_type(system, lambda v: v.C[nf:, nf:], sd) + by_type(system, lambda v: v.K[nf:, nf:], s)) \
        - lam0
    F = np.zeros((S, Unf + nm, W))
    F[:, :Unf] = Ff.transpose(0, 2, 1, 3).reshape(S, Unf, W)
    if rows.size:
        F[:, Unf:] += G.T @ Fp[:, jr, ur]
    Md, Cd, Kd = system.dense_matrices(0.0)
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
    lam += by_type(system, lambda v: v.C[nf:], E)
    E[:, :nf], E[:, nf:] = xf, Xp + s
    lam += by_type(system, lambda v: v.K[nf:], E)
    return xf, vf, af, xq, vq, aq, lam


def by_type(system, block, X: np.ndarray) -> np.ndarray:
    """``block(unit) @ X`` of every unit in the slab layout, X (n_slabs, rows, n_units, W): one
    stacked product per run of units of one type (:attr:`pem.system.TrainBridgeSystem.unit_runs`)."""
    S, rows, U, W = X.shape
    Xf = X.reshape(S, rows, U * W)
    out = np.empty((S, block(system.unit).shape[0], U * W))
    for k, a, b in system.unit_runs:
        out[:, :, a * W:b * W] = block(system.unit_types[k]) @ Xf[:, :, a * W:b * W]
    return out.reshape(S, -1, U, W)


@dataclass
class WheelRows:
    """Where the wheels on the bridge sit in the work arrays (component-major rows p U + u of
    the train's prescribed coordinates): their rows of X~ and V~ in the work rows, of R_p in
    the products, and of A in the rail accelerations; ``bridge`` the wheels' indices (of
    :meth:`pem.bridge_solve.BridgeSolve.operators`) these rows were made for."""

    bridge: np.ndarray
    X: np.ndarray
    V: np.ndarray
    R: np.ndarray
    A: np.ndarray


class ColumnStepper:
    """The work arrays of one integration and its Newmark step (module docstring).

    Built at t = 0 (the start-up in double precision, then the predictors of step 1);
    :attr:`state` is the state at t = 0, and :meth:`step` advances every column from step
    n - 1 to step n and returns the state there. The arrays of a returned state are reused by
    the next step. Arguments as :meth:`pem.system.TrainBridgeSystem.integrate`.
    """

    def __init__(self, system, n_columns: int, slab_width: int, excitation, gravity_weights, x0, v0, dtype):
        C, W = int(n_columns), int(slab_width)
        dtype = np.dtype(dtype)
        if dtype not in (np.dtype(np.float64), np.dtype(np.float32)):
            raise ValueError(f"dtype = {dtype}: must be float64 or float32")
        self.system, self.constants, self.dtype = system, system.constants_at(0.0), dtype
        u, U, nm = system.unit, system.n_units, system.n_modes
        nf, npu = u.n_free, u.n_prescribed
        ne = nf + npu
        S = C // W
        self.shape = (S, U, W)  # slabs, units, columns per slab
        if gravity_weights is None:
            gw = np.zeros(C) if excitation is not None else np.ones(C)
        else:
            gw = np.asarray(gravity_weights, dtype=float).reshape(C)
        self.excitation = excitation
        self.harmonic = getattr(excitation, "harmonic", None) if excitation is not None else None
        self.generic = excitation is not None and self.harmonic is None  # called at every step

        xf, vf, af, xq, vq, aq, lam_start = initial_state(system, S, W, excitation, gw, x0, v0)

        lay = self.layout = self.constants.layout
        plain = excitation is None
        #: per plane group (L, rows of z it reads, rows of [R_p; y_f] it writes, B, rows of A)
        self.groups = [([L.astype(dtype) for L in g["L_plain" if plain else "L"]], g["z_plain" if plain else "z"],
                        g["o"], [B.astype(dtype) for B in g["B"]], g["a"]) for g in lay.groups]
        self.work = [np.zeros((S, lay.n_rows, U, W), dtype) for _ in range(2)]  # alternate between steps
        for Z in self.work:
            Z[:, lay.zg] = gw.reshape(S, 1, W)
        self.modes = [np.zeros((S, 3, nm, W), dtype) for _ in range(2)]  # [a_q; x~_q; v~_q]
        Z, Q = self.work[0], self.modes[0]
        bdt2, gdt = self.constants.beta_dt2, self.constants.gamma_dt
        Z[:, :nf], Z[:, lay.zx], Z[:, lay.zv] = af, xf - bdt2 * af, vf - gdt * af
        Q[:, 0], Q[:, 1], Q[:, 2] = aq, xq - bdt2 * aq, vq - gdt * aq
        self.contact = np.empty((S, npu, U, W), dtype)  # contact forces of the returned states
        self.contact[...] = lam_start
        self.rows_f = (lay.zx, lay.zv)
        self.state = StepState(0, 0.0, Z[:, :nf], Q, self.contact, (Z, self.rows_f), bdt2, gdt)

        self.modal = self.modal_constants()
        self.dt, self.dt2 = dtype.type(system.dt), dtype.type(system.dt * system.dt)
        n_rail = npu * U  # prescribed rows of the train (component-major: row * U + unit)
        self.eliminated = np.empty((S, ne, U, W), dtype)  # [R_p; y_f] per group
        self.coupled = np.empty((S, ne, U, W), dtype)  # [Shat A; -W A] per group
        self.bridge_rhs = np.empty((S, nm + n_rail, W), dtype)  # [d0; R_p of the wheels on the bridge] (full solve)
        self.d0 = self.bridge_rhs[:, :nm]  # -D^-1 (c v~_q + w^2 x~_q), from the last step (kernels.bridge_finish)
        self.low_rank_rhs = np.empty((S, 2 * n_rail, W), dtype)  # [R_p; Gamma d0] (low-rank solve)
        self.modal_increment = np.empty((S, nm, W), dtype)
        self.rail_products = np.empty((S, 2, n_rail, W), dtype)
        self.rail_acc = np.zeros((S, n_rail, W), dtype)  # Gamma a_q at the wheels, grouped (rows off the bridge stay 0)
        if self.harmonic is not None:
            self.pairs, self.runs, self.offset, self.omega, self.base = harmonic_pairs(system, self.harmonic, W)
            self.phase = np.empty(self.omega.size, np.complex128)
            self.on_mask = np.zeros((u.n_axles, U), dtype)  # 1 where the wheelset is on the bridge
        # Units that have not reached the bridge yet, from rest, under harmonic columns, differ by
        # a phase only: they are integrated as one (the first of them); the others' rows are its
        # mirror image (MirroredUnits). Units 0 .. n_advanced - 1 are advanced.
        self.mirror = (system.mirror_units and self.harmonic is not None and x0 is None and v0 is None
                       and system.units_needed(np.zeros(0, dtype=int)) < U)
        self.n_advanced = system.units_needed(np.zeros(0, dtype=int)) if self.mirror else U
        if self.mirror:
            self.unit_phase = system.unit_phases(self.harmonic)
            paired = np.zeros(C, bool)
            paired[np.asarray(self.harmonic.columns)] = paired[np.asarray(self.harmonic.columns) + 1] = True
            self.other = np.ascontiguousarray(np.stack(np.divmod(np.flatnonzero(~paired), W), axis=1))
            self.rows_mirror = (np.arange(nf), np.concatenate([lay.zx, lay.zv]))
        # views with a slab's row flat: unit-major, units 0 .. n_advanced - 1 are its first n_advanced W entries
        self.work_flat = [Zk.reshape(S, lay.n_rows, U * W) for Zk in self.work]
        self.modes_flat = [Qk.reshape(S, 3, nm * W) for Qk in self.modes]
        self.wheels = None
        self.window = system.window_start(0.0)  # the viaduct window's start (pem.viaduct)
        self.restart = None  # a_q at the start of a step where the window moved, in the new window
        # predictors of step 1 (later steps get theirs at the end of the step before)
        kernels.predict_rows(self.work_flat[0], self.work_flat[1], lay.zx, lay.zv, self.dt, self.dt2)
        kernels.bridge_finish(self.modes_flat[0], self.modes_flat[1], *self.modal, self.bridge_rhs.reshape(S, -1),
                              self.modal_increment.reshape(S, -1), 0, self.dt, self.dt2)

    def step(self, n: int) -> StepState:
        """Advance every column to step n (t = n dt) and return the state there."""
        t = n * self.system.dt
        moved = self.system.viaduct is not None and self.move_window(n, t)
        ops = self.constants.solve.operators(n, self.dtype)
        self.advance_units(ops.rows, n)
        self.locate_wheels(ops)
        self.rail_rows(ops, n, t)
        self.eliminate_vehicle(n)
        mode = self.solve_bridge(ops, n)
        self.finish(n, mode)
        cur, U = self.work[n % 2], self.shape[1]
        fill = None if self.n_advanced == U else MirroredUnits(self.n_advanced, cur, self.rows_mirror,
                                                               self.contact, U, self.unit_phase, self.pairs,
                                                               self.other)
        c = self.constants
        return StepState(n, t, cur[:, :self.system.unit.n_free], self.modes[n % 2], self.contact,
                         (cur, self.rows_f), c.beta_dt2, c.gamma_dt, fill, self.restart if moved else None)

    def advance_units(self, rows: np.ndarray, n: int) -> None:
        """Start to advance the units that the wheels on the bridge (prescribed ``rows``) need
        (:meth:`pem.system.TrainBridgeSystem.units_needed`), each from the mirror image of the
        last unit advanced."""
        if self.n_advanced == self.shape[1]:
            return
        need = self.system.units_needed(rows)
        while self.n_advanced < need:
            k = self.n_advanced
            kernels.mirror_units(self.work[n % 2], self.rows_mirror[1], k - 1, k, k + 1, self.unit_phase, self.pairs,
                                 self.other)
            self.n_advanced += 1

    def modal_constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """c_i, w_i^2 and 1 / D_i of the modes repeated over a slab's columns, in the columns'
        dtype (the slab-long passes of kernels.bridge_finish)."""
        c, W = self.constants, self.shape[2]
        return tuple(np.repeat(a, W).astype(self.dtype) for a in (c.modal_damping, c.modal_stiffness,
                                                                  1.0 / c.modal_diagonal))

    def move_window(self, n: int, t: float) -> bool:
        """When the viaduct's window moves on at the start of step n (:mod:`pem.viaduct`): the
        modal state of t_{n-1} restarted in the new window (Eq. (W.4)), kept in :attr:`restart`;
        the predictors of step n from it, x~' = P x~ + (1/2 - beta) dt^2 (a' - P a) and v~' =
        P v~ + dt/2 (a' - P a), and their d0 = -(c v~ + w^2 x~) / D. Returns whether the window
        moved."""
        system = self.system
        k = system.window_start(t)
        if k == self.window:
            return False
        dt = float(system.dt)
        P = np.ascontiguousarray(system.viaduct.shift(self.window, k), self.dtype)
        Q, a = self.modes[n % 2], self.modes[(n - 1) % 2][:, 0]  # [a; x~; v~] of step n, a of step n - 1
        old = self.constants
        hx, hv = 0.5 * dt * dt - old.beta_dt2, old.gamma_dt  # x~ = x + dt v + hx a, v~ = v + hv a (every kind's)
        v = Q[:, 2] - hv * a
        x = Q[:, 1] - dt * v - hx * a
        Q[:, 1:] = P @ Q[:, 1:]
        constants = system.window_constants[system.viaduct.kind(k)]
        if constants is not self.constants:  # another kind of window
            self.constants = constants
            self.modal = self.modal_constants()
        restart = self.restarted_accelerations(t - dt, k, P, x, v, a)
        jump = restart - P @ a
        Q[:, 1] += hx * jump
        Q[:, 2] += hv * jump
        self.restart = restart
        nm, W = system.n_modes, self.shape[2]
        cb, w2, inv_db = (a.reshape(nm, W) for a in self.modal)
        self.d0[...] = -(cb * Q[:, 2] + w2 * Q[:, 1]) * inv_db
        self.window = k
        return True

    def restarted_accelerations(self, t: float, start: int, P, x, v, a) -> np.ndarray:
        """a' of Eq. (W.4): the modal accelerations at time t (the last step's) in the viaduct's
        window that starts at ``start``, for the modal state ``x``, ``v``, ``a`` of the window the
        last step ran in carried over by ``P``. The rail under the wheels (the prescribed
        coordinates X_p = Gamma x, V_p = Gamma v, A_p = Gamma a) goes over to Gamma' P x, ...,
        which changes the contact forces of Eq. (V.3) by K_pp dX_p + C_pp dV_p + M_p dA_p (the
        vehicle's free coordinates keep their state), so that with lambda the last step's

            (I + Gamma'^T M_p Gamma') a' = -Gamma'^T (lambda + K_pp dX_p + C_pp dV_p - M_p Gamma a)
                                           - c' P v - w'^2 P x,

        the coupled system's accelerations at t for that state (as the start-up,
        :func:`initial_state`, would find them). (n_slabs, n_modes, W), in the columns' dtype."""
        system, new = self.system, self.constants
        nf = system.unit.n_free
        x1, v1 = P @ x, P @ v
        elastic = new.modal_damping[:, None] * v1 + new.modal_stiffness[:, None] * x1
        G, rows = system.rail_map(t, start)
        if not rows.size:
            return (-elastic).astype(self.dtype)
        G0, rows0 = system.rail_map(t, self.window)
        solve = new.solve

        def wheels(Gk, rk, q):  # Gamma q at the wheels on the bridge, in the prescribed layout
            out = np.zeros(self.contact.shape)
            out[:, solve.p_row[rk], solve.p_unit[rk]] = Gk @ q
            return out

        m_p = new.masses[nf:, :, None]
        lam = (self.contact + by_type(system, lambda u: u.K[nf:, nf:], wheels(G, rows, x1) - wheels(G0, rows0, x))
               + by_type(system, lambda u: u.C[nf:, nf:], wheels(G, rows, v1) - wheels(G0, rows0, v))
               - m_p * wheels(G0, rows0, a))
        jr, ur = solve.p_row[rows], solve.p_unit[rows]
        lhs = np.eye(system.n_modes) + G.T @ (new.masses[nf:][jr, ur][:, None] * G)
        return np.linalg.solve(lhs, -(G.T @ lam[:, jr, ur]) - elastic).astype(self.dtype)

    def locate_wheels(self, ops) -> None:
        """When the set of wheels on the bridge changes: clear the rail rows of wheels that left it
        and find the rows of those on it (:class:`WheelRows`)."""
        if self.wheels is not None and np.array_equal(self.wheels.bridge, ops.idx):
            return
        lay, U = self.layout, self.shape[1]
        for Zk in self.work:  # rows of wheels off the bridge stay zero
            Zk[:, lay.zX] = 0.0
            Zk[:, lay.zV] = 0.0
        self.rail_acc.fill(0.0)
        idx = ops.idx
        p_on, u_on = idx // U, idx % U
        self.wheels = WheelRows(idx, lay.zX[p_on] * U + u_on, lay.zV[p_on] * U + u_on, lay.oR[p_on] * U + u_on,
                                lay.aP[p_on] * U + u_on)
        if self.harmonic is not None:
            solve = self.constants.solve
            self.on_mask.fill(0.0)
            self.on_mask.reshape(-1)[np.unique(solve.p_row[ops.rows] // 3 * U + solve.p_unit[ops.rows])] = 1.0

    def rail_rows(self, ops, n: int, t: float) -> None:
        """The rail under the wheels in the work rows: X~ = s + Gamma x~_q, V~ = s' + Gamma v~_q
        and s'' (an excitation called per step, or the harmonic columns written analytically)."""
        lay, (S, U, W) = self.layout, self.shape
        cur = self.work[n % 2]
        curf = cur.reshape(S, lay.n_rows * U, W)
        if self.generic:
            for zr, a in zip((lay.zX, lay.zV, lay.zS), excitation_slabs(self.system, self.excitation, t, S, W)):
                cur[:, zr] = a
        r = ops.rows.size
        if r:  # Gamma x~_q, Gamma v~_q
            Pr = self.rail_products[:, :, :r]
            np.matmul(ops.G, self.modes[n % 2][:, 1:], out=Pr)
            if self.generic:
                curf[:, self.wheels.X] += Pr[:, 0]
                curf[:, self.wheels.V] += Pr[:, 1]
            else:
                curf[:, self.wheels.X] = Pr[:, 0]
                curf[:, self.wheels.V] = Pr[:, 1]
        if self.harmonic is not None:  # the excited entries: X~ += s, V~ += s', and s''
            kernels.harmonic_rows(cur, lay.zX, lay.zV, lay.zS, self.on_mask, self.runs, self.offset, self.omega,
                                  self.base, t, self.phase, self.n_advanced)

    def eliminate_vehicle(self, n: int) -> None:
        """[R_p; y_f] = L z, one product per plane group (:func:`step_constants`)."""
        S, U, W = self.shape
        z = self.work_flat[n % 2]
        out = self.eliminated.reshape(S, -1, U * W)
        for Ls, zrows, orows, _, _ in self.groups:
            for k, a, b in self.runs_advanced():
                np.matmul(Ls[k], z[:, zrows, a:b], out=out[:, orows, a:b])

    def runs_advanced(self) -> list[tuple[int, int, int]]:
        """(type, first, stop) of the runs of units of one type among the advanced units, as
        column ranges of a slab's flat row (unit u's columns u W .. (u + 1) W - 1)."""
        W, m = self.shape[2], self.n_advanced
        return [(k, a * W, min(b, m) * W) for k, a, b in self.system.unit_runs if a < m]

    def solve_bridge(self, ops, n: int) -> int:
        """a_q = S^-1 D d0 + S^-1 Gamma^T R_p (:mod:`pem.bridge_solve`) and A = Gamma a_q at the
        wheels. Returns how :func:`pem.kernels.bridge_finish` completes a_q: 0 done here, 1 as
        d0 plus the low-rank solve's increment, 2 as d0 (no wheel on the bridge)."""
        if not self.system.n_modes:
            return 0
        S, nm, r = self.shape[0], self.system.n_modes, ops.rows.size
        if not r:
            return 2
        Of = self.eliminated.reshape(S, -1, self.shape[2])
        aq = self.modes[n % 2][:, 0]
        Ar = self.rail_products[:, 0, :r]
        mode = 0
        if ops.SG is not None:  # the full solve
            np.take(Of, self.wheels.R, axis=1, out=self.bridge_rhs[:, nm:nm + r])
            np.matmul(ops.SG, self.bridge_rhs[:, :nm + r], out=aq)
            np.matmul(ops.G, aq, out=Ar)
        else:  # the low-rank solve
            Ru, u_r = self.low_rank_rhs[:, :2 * r], self.low_rank_rhs[:, r:2 * r]
            np.take(Of, self.wheels.R, axis=1, out=self.low_rank_rhs[:, :r])
            np.matmul(ops.G, self.d0, out=u_r)
            E = self.rail_products[:, 1, :r]
            np.matmul(ops.W1, Ru, out=E)
            np.matmul(ops.GtD, E, out=self.modal_increment)  # a_q = d0 + increment, in kernels.bridge_finish
            mode = 1
            np.matmul(ops.H, E, out=Ar)
            Ar += u_r
        self.rail_acc[:, self.wheels.A] = Ar
        return mode

    def finish(self, n: int, mode: int) -> None:
        """[Shat A; -W A] per group; then in one pass lambda = Shat A - R_p, a_f = y_f - W A and
        the next step's predictors (vehicle and bridge) and modal right-hand side."""
        S, U, W = self.shape
        nW = self.n_advanced * W
        coupled = self.coupled.reshape(S, -1, U * W)
        for _, _, orows, Bs, arows in self.groups:
            acc = self.rail_acc[:, arows.start * U:arows.stop * U].reshape(S, -1, U * W)
            for k, a, b in self.runs_advanced():
                np.matmul(Bs[k], acc[:, :, a:b], out=coupled[:, orows, a:b])
        lay = self.layout
        kernels.vehicle_finish(self.eliminated.reshape(S, -1, U * W), coupled, lay.oR, lay.oy, self.work_flat[n % 2],
                               self.work_flat[(n + 1) % 2], lay.zx, lay.zv, self.contact.reshape(S, -1, U * W),
                               self.dt, self.dt2, nW)
        kernels.bridge_finish(self.modes_flat[n % 2], self.modes_flat[(n + 1) % 2], *self.modal,
                              self.bridge_rhs.reshape(S, -1), self.modal_increment.reshape(S, -1), mode, self.dt,
                              self.dt2)


def integrate_columns(system, n_steps: int, n_columns: int, slab_width: int, excitation=None, gravity_weights=None,
                      x0=None, v0=None, progress: bool = False, dtype=np.float64) -> Iterator[StepState]:
    """Advance every column of ``system`` through ``n_steps`` steps; yields the state at t = 0, dt, ...
    (the arguments and the yielded states as :meth:`pem.system.TrainBridgeSystem.integrate`)."""
    stepper = ColumnStepper(system, n_columns, slab_width, excitation, gravity_weights, x0, v0, dtype)
    yield stepper.state
    steps = range(1, n_steps + 1)
    if progress:
        steps = tqdm(steps, desc="time steps", unit="step", leave=False, delay=2.0)
    for n in steps:
        yield stepper.step(n)

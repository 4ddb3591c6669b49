"""Coupled train–bridge system and its many-column Newmark integrator.

Zhang et al. (2021), Eqs. (2)-(8); corrections of docs/paper_corrections.md, section 1.

Coupling (assumptions A1-A4)
----------------------------
The train is ``n_units`` vehicle units (:mod:`pem.vehicle`) moving at constant speed V: identical,
or of several types (a mixed consist) that share their coordinates.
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

where A_ff, A_fp, ... are block-diagonal over units (each unit's own blocks) and constant, and g = 1 for a column
that carries the train's weight (the deterministic run) and 0 for a pure irregularity column.
The three irregularity terms of (S.2) are the pseudo-excitations of Eqs. (12)-(14), applied to
every wheelset through its own coupling (Eqs. (5)-(8)).

Time integration
----------------
Newmark's rule with gamma = 1/2 (:mod:`pem.newmark`), every right-hand side a column of one
array advanced together under one factorisation per step: :mod:`pem.integrator` (the step, the
column slabs and the mirrored units), :mod:`pem.bridge_solve` (the bridge's Schur complement),
:mod:`pem.columns` (what drives the columns and what a reader sees at each step).
"""

from __future__ import annotations

import math
from contextlib import nullcontext
from typing import Iterator, Sequence

import numpy as np
import scipy.linalg as sla
from threadpoolctl import threadpool_limits

from .bridge_solve import LOW_RANK_LIMIT
from .columns import Excitation, HarmonicColumns, StepState
from .coupling import RailShapes
from .integrator import integrate_columns, step_constants
from .newmark import DEFAULT_SCHEME, SCHEMES, check_time_step, prewarped_modes
from .vehicle import VehicleUnit
from .viaduct import Viaduct

__all__ = ["TrainBridgeSystem"]


class TrainBridgeSystem:
    """A train of units crossing a modal bridge at constant speed.

    ``mirror_units``: under harmonic columns, advance only the units that have met the bridge
    and the first one that has not, the others mirroring it (see :mod:`pem.integrator`; exact,
    so on by default; False advances every unit, for checks).

    ``low_rank_limit``: the bridge solve of a step takes the low-rank (Woodbury) form when
    r^2 < low_rank_limit * n_modes^2, r the number of prescribed rows on the bridge
    (:mod:`pem.bridge_solve`).

    Parameters
    ----------
    unit : VehicleUnit or sequence of VehicleUnit
        Extended matrices of one unit (car or moving loads), every unit's; or one per unit, front
        first (a mixed consist: the units of one type are one object). The units must share their
        coordinates (free labels, axles, contact spacing); their matrices and axle offsets may
        differ.
    unit_positions : (n_units,) array
        x of each unit's reference point at t = 0, m, front unit first.
    speed : float
        Train speed V, m/s.
    dt : float
        Time step, s.
    bridge : pem.bridge.ModalBridge, pem.viaduct.Viaduct or None
        The bridge's modes (:class:`pem.bridge.BridgeModes`, or any other
        :class:`pem.bridge.ModalBridge`); a :class:`pem.viaduct.Viaduct`, whose window of spans
        moves with the train (:attr:`viaduct`); None for rigid track everywhere.
    load_spread : float
        Half-width of the rail's longitudinal load distribution, m (:mod:`pem.coupling`);
        0 for the paper's point load.
    mirror_units : bool
        See above (a read-only attribute of the same name).
    low_rank_limit : float
        See above (a read-only attribute of the same name).
    scheme : {"fox-goodwin", "average-acceleration"}
        Time-integration scheme (:mod:`pem.newmark`): Newmark's beta = 1/12 with the bridge's
        modes pre-warped (default), or the trapezoidal rule (:mod:`pem.newmark`). Raises
        :class:`pem.newmark.TimeStepError` if ``dt`` is beyond the Fox-Goodwin scheme's step
        limit (:func:`pem.newmark.max_time_step`).
    window_step : float, optional
        The instants at which a viaduct's window may move on (:meth:`window_start`) are the
        multiples of ``window_step`` (s), a whole multiple of ``dt`` (default ``dt``): systems
        at several steps that share it (the mean's substeps and the analysis step) move the
        window at the same instants.
    """

    def __init__(self, unit: VehicleUnit | Sequence[VehicleUnit], unit_positions, speed: float, dt: float, bridge=None,
                 load_spread: float = 0.0, mirror_units: bool = True, low_rank_limit: float = LOW_RANK_LIMIT,
                 scheme: str = DEFAULT_SCHEME, window_step: float | None = None):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme = {scheme!r}: must be one of {', '.join(map(repr, SCHEMES))}")
        self.scheme = scheme
        self._mirror_units = bool(mirror_units)
        self._low_rank_limit = float(low_rank_limit)
        self._arguments = dict(unit=unit, unit_positions=unit_positions, speed=speed, dt=dt, bridge=bridge,
                               load_spread=load_spread, mirror_units=mirror_units, low_rank_limit=low_rank_limit,
                               scheme=scheme, window_step=window_step)
        if speed <= 0:
            raise ValueError(f"speed = {speed}: must be > 0 (m/s)")
        if dt <= 0:
            raise ValueError(f"dt = {dt}: must be > 0 (s)")
        self.unit_positions = np.asarray(unit_positions, dtype=float)
        self.n_units = len(self.unit_positions)
        #: the unit of every position, front first
        self.units = (unit,) * self.n_units if isinstance(unit, VehicleUnit) else tuple(unit)
        if len(self.units) != self.n_units:
            raise ValueError(f"{len(self.units)} units for {self.n_units} unit positions: must be one per position")
        #: the distinct unit types (by identity), in order of first appearance, and each unit's type
        self.unit_types = tuple({id(u): u for u in self.units}.values()) or (unit,)
        where = {id(u): k for k, u in enumerate(self.unit_types)}
        self.unit_type = np.array([where[id(u)] for u in self.units], dtype=int)
        #: the front unit: its coordinates (free labels, axles, contact spacing) are every unit's
        self.unit = self.unit_types[0]
        for u in self.unit_types[1:]:
            if (u.free_labels, u.n_axles, u.contact_spacing) != (self.unit.free_labels, self.unit.n_axles,
                                                                   self.unit.contact_spacing):
                raise ValueError("the units must share their coordinates: free labels, axles and contact spacing")
        cut = np.flatnonzero(np.diff(self.unit_type)) + 1
        starts, stops = np.r_[0, cut], np.r_[cut, self.n_units]
        #: (type, first unit, stop) of each run of consecutive units of one type, front first
        self.unit_runs = tuple((int(self.unit_type[a]), int(a), int(b))
                               for a, b in zip(starts, stops) if b > a)
        self.speed = float(speed)
        self.dt = float(dt)
        self.window_step = self.dt if window_step is None else float(window_step)
        ratio = self.window_step / self.dt
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"window_step = {window_step}: must be a whole multiple of dt = {dt} s")
        self.bridge = bridge
        #: the viaduct whose window moves with the train (:mod:`pem.viaduct`), or None
        self.viaduct = bridge if isinstance(bridge, Viaduct) else None
        #: the modes the integrator carries: the bridge's, or each kind of the viaduct's window
        self.windows = (bridge,) if self.viaduct is None else self.viaduct.windows
        if self.viaduct is not None and float(load_spread) != self.viaduct.load_spread:
            raise ValueError(f"load_spread = {load_spread}: must be the viaduct's, {self.viaduct.load_spread} m")
        self.axle_positions0 = np.concatenate(
            [p + u.axle_offsets for p, u in zip(self.unit_positions, self.units)]) if self.n_units else np.zeros(0)
        self.rails = None if bridge is None else tuple(RailShapes(w, load_spread) for w in self.windows)
        self.rail = None if bridge is None else self.rails[0]
        self.n_modes = 0 if bridge is None else len(self.windows[0].frequencies_hz)
        #: the step's constant operators (:class:`pem.integrator.StepConstants`), per kind of window
        self.window_constants = tuple(self._constants(w, scheme) for w in self.windows)
        self.constants = self.window_constants[0]

    def _constants(self, modes, scheme: str):
        """The step's constants on the modes ``modes`` (None: rigid track), their step limit checked."""
        if modes is None:
            omega2, cb = np.zeros(0), np.zeros(0)
        else:
            w = 2 * np.pi * np.asarray(modes.frequencies_hz, dtype=float)
            omega2, cb = w**2, np.asarray(modes.damping, dtype=float)
            if scheme == "fox-goodwin" and self.n_modes:
                omega2, cb = prewarped_modes(w, cb, self.dt, SCHEMES[scheme])
        check_time_step(self.unit_types, modes, len(self.axle_positions0), self.dt, scheme)
        return step_constants(self.unit_types, self.unit_type, self.dt, SCHEMES[scheme], cb, omega2,
                              self.rail_map, self._low_rank_limit)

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

    def rail_map(self, t: float, start: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Gamma(t) of Eq. (S.1) for the wheelsets on the bridge; on a viaduct in the coordinates
        of the window that starts at ``start`` (default: the window of the step ending at t,
        :meth:`window_start`).

        Returns ``(G, rows)``: G (3 n_on, n_modes) and the rows of the flattened prescribed
        coordinates (unit-major, axle, component) that G belongs to.
        """
        if self.rail is None:
            return np.zeros((0, 0)), np.zeros(0, dtype=int)
        x, rail = self.axle_positions(t), self.rail
        if self.viaduct is not None:  # in the window's coordinates
            k = self.window_start(t) if start is None else int(start)
            x, rail = x - self.viaduct.offset(k), self.rails[self.viaduct.kind(k)]
        on = np.nonzero(rail.on_track(x))[0]
        if on.size == 0:
            return np.zeros((0, self.n_modes)), np.zeros(0, dtype=int)
        G = rail(x[on]).reshape(3 * on.size, self.n_modes)
        rows = (3 * on[:, None] + np.arange(3)[None, :]).ravel()
        return G, rows

    @property
    def modal_frequencies_hz(self) -> np.ndarray:
        """(n_modes,) the frequencies of the modal coordinates, Hz: the bridge's, or those of the
        viaduct's window between two piers (padded, :class:`pem.viaduct.WindowModes`)."""
        if self.bridge is None:
            return np.zeros(0)
        return np.asarray(self.windows[1 if self.viaduct is not None else 0].frequencies_hz, float)

    def window_start(self, t: float) -> int:
        """The start of the viaduct's window over the step that ends at time t (0 for any other
        bridge): k of Eq. (W.2) (:meth:`pem.viaduct.Viaduct.start`) at the last instant
        t_m = m ``window_step`` before the step, t_m <= t - dt/2 (t_0 = 0 for t = 0), so the window
        moves at the start of a step, at a multiple of ``window_step``."""
        if self.viaduct is None:
            return 0
        G = self.window_step
        return self.viaduct.start(self.axle_positions(max(G * math.floor((t - 0.5 * self.dt) / G), 0.0)))

    def constants_at(self, t: float):
        """The step's constants at time t: those of the viaduct's window there (:meth:`window_start`)."""
        return self.constants if self.viaduct is None else \
            self.window_constants[self.viaduct.kind(self.window_start(t))]

    def units_needed(self, rows: np.ndarray) -> int:
        """Units the integrator must advance when the prescribed rows ``rows`` (of
        :meth:`rail_map`) are on the bridge, while the others mirror one (``mirror_units``):
        every unit up to the last one on the bridge, and the next (the mirror's source, which
        has not met the bridge yet); and at least every unit up to the first of the last run of
        one type (:attr:`unit_runs`), since only a unit of the mirror's type can mirror it. Units
        enter front first, so this only grows."""
        last_run = self.unit_runs[-1][1] if self.unit_runs else 0
        on = 2 + (int(self.constants.solve.p_unit[rows[-1]]) if rows.size else -1)
        return min(self.n_units, max(on, last_run + 1))

    # ------------------------------------------------------------------ operators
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

        def blk(name, r, c):
            return sla.block_diag(*[getattr(v, name)[r, c] for v in self.units]) if U else np.zeros((0, 0))

        out = []
        f, p = slice(None, nf), slice(nf, None)
        c = self.constants_at(t)
        for name, diag_b in (("M", np.ones(nm)), ("C", c.modal_damping), ("K", c.modal_stiffness)):
            Aff, Afp, Apf, App = (blk(name, f, f), blk(name, f, p), blk(name, p, f), blk(name, p, p))
            top = np.hstack([Aff, Afp @ Gfull]) if nf else np.zeros((0, U * nf + nm))
            bottom = np.hstack([Gfull.T @ Apf, np.diag(diag_b) + Gfull.T @ App @ Gfull])
            out.append(np.vstack([top, bottom]))
        return tuple(out)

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
            multiple of it. Every product and pass runs on whole slabs of this width (see
            :mod:`pem.integrator`), so a column's arithmetic depends on its slab's columns only.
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
            yield from integrate_columns(self, n_steps, C, W, excitation, gravity_weights, x0, v0, progress, dtype)

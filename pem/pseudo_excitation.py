"""Nonstationary pseudo-excitation method (PEM) for the time-variant train–bridge system.

Zhang et al. (2021), Eqs. (1), (9)-(14), with the corrections of docs/paper_corrections.md,
sections 1-2.

Pseudo-excitation
-----------------
For each irregularity type r in {profile delta, cross-level roll beta, alignment eps} (independent
processes) and each point n_k of the shared grid (:class:`pem.spectra.FrequencyGrid`), every
wheelset j sees the same track-fixed harmonic, delayed by its distance a_j behind the first
wheelset (V t - a_j = x_j(t) - x_1(0)):

    r~_j(t) = sqrt(S_r(n_k) dn_k) exp(i kappa_k (x_j(t) - x_1(0))),   kappa_k = 2 pi n_k,     (P.1)
    r~_j' = i omega_k r~_j,   r~_j'' = -omega_k^2 r~_j,   omega_k = kappa_k V,

which is Eqs. (12)-(14) with S(omega) d omega = S(n) dn (Eqs. (9)-(11)). It enters the model
through the wheelsets' contact coordinates (:mod:`pem.system`, Eq. (S.2)), i.e. through the
coupling terms of Eqs. (5)-(8). The real and imaginary parts of every (r, k) are two real columns
of one many-column integration. The deterministic run (the mean: smooth track, the train's
weight) is integrated in double precision beside them, at ``analysis.mean_substeps`` steps per
analysis step (:func:`pem.model.mean_outputs`). The system starts from rest at t = 0, so the
response is nonstationary.

Statistics
----------
For an output y with pseudo-responses y~_{r,k}(t) (Eq. (1) on the grid):

    mu(t) = y_det(t),
    sigma_r^2(t) = sum_k |y~_{r,k}(t)|^2,        sigma^2 = sum_r sigma_r^2,
    S_y(omega_k, t) = sum_r |y~_{r,k}(t)|^2 / d omega_k      (per rad/s; d omega = 2 pi V dn),
    cov(y, z)(t) = sum_{r,k} Re(conj(y~) z~),

with the time derivative y~' by central differences of the pseudo-responses (O(dt^2)), giving
sigma_y' and cov(y, y') for first-passage analysis:

    sigma_y'^2(t_i) = sum_k |y~_k(t_i+1) - y~_k(t_i-1)|^2 / (2 dt)^2,
    cov(y, y')(t_i) = sum_k Re(conj(y~_k(t_i)) (y~_k(t_i+1) - y~_k(t_i-1))) / (2 dt),

summed from the differences themselves (no cancellation), with one-sided differences at the
first and last steps. The wheel forces' cross-covariance cov(P, Q) of each wheel, and those of
P, Q and their rates, feed the correlated ratio distribution of the derailment coefficient.

Slabs, chunks and reproducibility
---------------------------------
The grid points are cut into slabs of :data:`SLAB_POINTS` points (the last slab padded with
points of zero amplitude); a slab is the 6 :data:`SLAB_POINTS` columns of its points (three types,
real and imaginary parts, type-major), integrated as one slab of :mod:`pem.integrator`, so its
arithmetic is the same in whatever run it takes part. Per step, each slab's sums are formed in a
fixed order (:func:`pem.kernels.pem_step_sums`, in double precision: the products of float32
numbers are exact there), and the sums over the slabs are added exactly
(:class:`pem.exactsum.BinnedSum`). The slabs are grouped into chunks (joblib tasks on loky or
dask) and, within a chunk, into blocks advanced in lockstep (``block_columns``); neither the
grouping nor the number of jobs changes a bit of the result. A run of one chunk rounds each
step's exact sums as soon as they are formed: the numbers the sum over chunks would give, in
half the memory.

On a viaduct (:mod:`pem.viaduct`) a step's sums are those of its window's outputs (the step
layout, :meth:`pem.outputs.OutputSet.step_rows`); the window's start at each step places them in
the spans' rows at the end.

Run folder
----------
With an output folder (:func:`plan_pem` ``out_dir``) each finished chunk's partial sums are saved
to ``pem_chunks/chunk_<first>-<last>_<key>.npz`` (its first and last slab) with a checksum record
(:mod:`pem.runfolder`); the key is the digest of the case hash, the chunk's slabs and the
settings, so a different case or chunking never reads it. :meth:`PEMPlan.save` writes ``pem.nc``
(and ``pem_stats.csv``) with its record, whose key is the case's and the settings' (not the
chunking's: it changes no bit), and then removes the chunk files; with ``resume`` a verified
``pem.nc`` of the same case and settings is read back, else the verified chunks are.

Precision: the pseudo columns and the outputs evaluated from them run in ``analysis.precision``
(float32 by default; the integrator's acceleration form keeps single precision within ~1e-6 of
double for sigma); the mean runs in double precision.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from . import __version__
from . import case as case_mod
from . import runfolder
from .discretisation import ErrorEstimate, estimate_errors, refined_cases
from .exactsum import MAX_TERMS, BinnedSum
from .io import ensure_dir, write_csv
from .kernels import OUTPUT_SUMS, WHEEL_SUMS, mirror_units, pem_step_sums, psd_step
from .model import Model, build_model, mean_outputs
from .outputs import stats_dataframe
from .results import Result, case_attrs, case_of
from .parallel import run_tasks, runs_here
from .columns import HarmonicColumns
from .spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES, FrequencyGrid, frequency_grid, track_spectra

__all__ = ["PseudoExcitation", "PEMResult", "PEMPlan", "plan_pem", "run_pem", "DEFAULT_PSD_OUTPUTS",
           "SLAB_POINTS"]

#: Outputs whose evolutionary PSD is kept (the paper's Figs. 12-15, and the filtered deck acceleration).
DEFAULT_PSD_OUTPUTS = (
    "bridge_disp_z", "bridge_disp_y", "bridge_rot_x", "bridge_acc_z", "bridge_acc_y", "bridge_acc_rx",
    "bridge_deck_acc_z", "car1_acc_z", "car1_acc_y", "car1_acc_rx", "ws1_force_z_left", "ws1_force_z_right",
    "ws1_force_y",
)

#: Grid points per slab: 6 * SLAB_POINTS columns (three types, real and imaginary parts).
SLAB_POINTS = 8


class PseudoExcitation:
    """Columns of the pseudo-excitations (P.1): for each type and grid point a real and an
    imaginary part.

    Default layout: [deterministic?] + for each type, each grid point: real part, imaginary
    part. With ``slab_points`` = P: slabs of P points, slab s holding points s P .. s P + P - 1
    of every type in its 6 P columns, type-major (no deterministic column; the number of points
    a multiple of P).

    Parameters
    ----------
    n, amplitude : (n_types, n_points) arrays
        Spatial frequencies (1/m) and sqrt(S dn) (m or rad) per type and point.
    components : sequence of int
        Contact component excited by each type (0 vertical, 1 roll, 2 lateral).
    x_ref : float
        Phase reference: x of the first wheelset at t = 0 (m).
    speed : float
        V (m/s).
    deterministic : bool
        Whether column 0 is the (unexcited) deterministic column (default layout only).
    slab_points : int, optional
        Points per slab (the slab layout).
    """

    def __init__(self, n, amplitude, components, x_ref, speed, deterministic=True, slab_points=None):
        self.kappa = 2 * np.pi * np.atleast_2d(np.asarray(n, float))
        self.amp = np.atleast_2d(np.asarray(amplitude, float))
        self.comp = tuple(int(c) for c in components)
        self.x_ref, self.V = float(x_ref), float(speed)
        self.n_types, self.n_points = self.kappa.shape
        t, k = np.meshgrid(np.arange(self.n_types), np.arange(self.n_points), indexing="ij")
        if slab_points is None:
            self.offset = 1 if deterministic else 0
            self.slab_width = None
            cols = self.offset + 2 * (t * self.n_points + k)
        else:
            P = int(slab_points)
            if deterministic or self.n_points % P:
                raise ValueError(f"slab layout: no deterministic column and a multiple of {P} points")
            self.offset = 0
            self.slab_width = 2 * self.n_types * P
            cols = (k // P) * self.slab_width + 2 * (t * P + k % P)
        self.columns = cols  # (n_types, n_points): column of each real part
        self.n_columns = self.offset + 2 * self.kappa.size
        # types on the same points share one cos/sin evaluation per step
        self._same_n = all(np.array_equal(self.kappa[0], kr) for kr in self.kappa[1:])
        self._buf = None  # output arrays, reused between calls (same entries written each time)
        # the same columns as track-fixed harmonics: the integrator's fast path (pem.integrator)
        self.harmonic = HarmonicColumns(
            kappa=self.kappa.ravel(), amplitude=self.amp.ravel(),
            component=np.repeat(np.asarray(self.comp, dtype=int), self.n_points),
            x_ref=self.x_ref, columns=cols.ravel())

    def column(self, type_index: int, point: int, imaginary: bool = False) -> int:
        return int(self.columns[type_index, point]) + int(imaginary)

    def __call__(self, t, x):
        n_ax = len(x)
        shape = (n_ax, 3, self.n_columns)
        if self._buf is None or self._buf[0].shape != shape:
            self._buf = (np.zeros(shape), np.zeros(shape), np.zeros(shape))
        s, sd, sdd = self._buf
        ph = None
        for r in range(self.n_types):
            if ph is None or not self._same_n:
                ph = np.outer(x - self.x_ref, self.kappa[r])  # (n_ax, n_points)
                cos, sin = np.cos(ph), np.sin(ph)
            c, sn = self.amp[r] * cos, self.amp[r] * sin
            w = self.kappa[r] * self.V
            re, im = self.columns[r], self.columns[r] + 1
            k = self.comp[r]
            s[:, k, re], s[:, k, im] = c, sn
            sd[:, k, re], sd[:, k, im] = -w * sn, w * c
            sdd[:, k, re], sdd[:, k, im] = -(w**2) * c, -(w**2) * sn
        return s, sd, sdd


@dataclass
class PEMResult(Result):
    """PEM statistics of every named output (SI units; see the module docstring).

    Arrays: ``mean``, ``std``, ``std_rate`` (sigma of dy/dt), ``cov_rate`` (cov(y, dy/dt)),
    ``mean_rate`` (d mu/dt) of shape (n_outputs, n_time); ``std_by_type`` (n_outputs, 3, n_time);
    ``psd`` (n_psd, n_frequencies, n_time_psd) float32, S(omega, t) per rad/s; ``pq_cov``
    (n_wheelsets, 2, n_time): cov(P_left, Q), cov(P_right, Q); ``pq_rate_cov``
    (n_wheelsets, 2, 3, n_time): cov(P, dQ/dt), cov(dP/dt, Q), cov(dP/dt, dQ/dt) of each wheel
    (the crossing rate of the derailment coefficient Q/P); ``spectral_moments`` (n_outputs, 2,
    n_time): lambda_1, lambda_2 = sum_k omega_k^m |y~_k|^2 (rad/s per unit, m = 1, 2), the
    evolutionary spectral moments for Vanmarcke's bandwidth q = sqrt(1 - lambda_1^2/(lambda_0 lambda_2)).
    ``errors``: the discretisation error estimate (:mod:`pem.discretisation`), if it was made.
    """

    time: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]
    long_names: tuple[str, ...]
    mean: np.ndarray
    std: np.ndarray
    std_by_type: np.ndarray
    std_rate: np.ndarray
    cov_rate: np.ndarray
    mean_rate: np.ndarray
    psd_names: tuple[str, ...]
    psd: np.ndarray
    psd_time: np.ndarray
    pq_cov: np.ndarray
    pq_rate_cov: np.ndarray
    spectral_moments: np.ndarray
    grid: FrequencyGrid
    speed: float
    case: dict = field(repr=False, default_factory=dict)
    timings: dict = field(default_factory=dict)
    errors: ErrorEstimate | None = field(default=None, repr=False)

    kind = "pem"

    def to_dataframe(self):
        """Columns ``time``, then ``<output>_mean`` and ``<output>_std``."""

        return stats_dataframe(self.time, self.names, self.mean, self.std)

    def to_dataset(self):
        """xarray Dataset (dims time, frequency, output, ...) with units and long names."""
        # a slow import, kept off the command line's start-up and error path
        import xarray as xr

        f = self.speed * self.grid.n
        n_ws = self.pq_cov.shape[0]
        ds = xr.Dataset(
            {
                "mean": (("output", "time"), self.mean, {"long_name": "mean (deterministic run)"}),
                "std": (("output", "time"), self.std, {"long_name": "standard deviation, Eq. (1)"}),
                "std_by_type": (("output", "irregularity", "time"), self.std_by_type,
                                {"long_name": "standard deviation per irregularity type"}),
                "std_rate": (("output", "time"), self.std_rate,
                             {"long_name": "standard deviation of the time derivative"}),
                "cov_rate": (("output", "time"), self.cov_rate,
                             {"long_name": "covariance of the output and its time derivative"}),
                "mean_rate": (("output", "time"), self.mean_rate,
                              {"long_name": "time derivative of the mean"}),
                "psd": (("psd_output", "frequency", "psd_time"), self.psd,
                        {"long_name": "evolutionary PSD S(omega, t), one-sided, per rad/s (Eq. (1))"}),
                "pq_cov": (("wheelset", "side", "time"), self.pq_cov,
                           {"long_name": "covariance of the vertical force P and lateral force Q of a wheel",
                            "units": "N2"}),
                "spectral_moments": (("output", "moment", "time"), self.spectral_moments,
                                     {"long_name": "evolutionary spectral moments sum omega^m S d omega, m = 1, 2"}),
                "pq_rate_cov": (("wheelset", "side", "rate_pair", "time"), self.pq_rate_cov,
                                {"long_name": "covariances of P, Q and their time derivatives of a wheel",
                                 "units": "N2 s-1 (first two), N2 s-2 (third)"}),
            },
            coords={
                "time": ("time", self.time, {"units": "s", "long_name": "time"}),
                "psd_time": ("psd_time", self.psd_time, {"units": "s", "long_name": "time of the PSD"}),
                "frequency": ("frequency", f, {"units": "Hz", "long_name": "temporal frequency f = V n"}),
                "spatial_frequency": ("frequency", self.grid.n, {"units": "m-1", "long_name": "spatial frequency n"}),
                "spatial_frequency_weight": ("frequency", self.grid.dn, {"units": "m-1", "long_name": "grid weight dn"}),
                "output": ("output", list(self.names)),
                "output_units": ("output", list(self.units)),
                "output_long_name": ("output", list(self.long_names)),
                "psd_output": ("psd_output", list(self.psd_names)),
                "irregularity": ("irregularity", list(IRREGULARITY_TYPES)),
                "wheelset": ("wheelset", np.arange(1, n_ws + 1)),
                "side": ("side", ["left", "right"]),
                "rate_pair": ("rate_pair", ["P,dQ/dt", "dP/dt,Q", "dP/dt,dQ/dt"]),
                "moment": ("moment", [1, 2]),
            },
            attrs={
                "title": "pemvbi nonstationary PEM statistics",
                "references": "Zhang, Zhou, Wu (2021), Railway Engineering Science 30(1):41-56",
                "speed_m_s": self.speed,
                **case_attrs(self.kind, self.case),
                "grid_spacing": self.grid.spacing,
                "grid_knee_m-1": float(self.grid.knee) if self.grid.knee is not None else np.nan,
                "timings_s": str(self.timings),
            },
        )
        if self.errors is not None:
            ds = ds.assign(self.errors.to_variables())
        units = dict(zip(self.names, self.units))
        ds["mean"].attrs["units"] = ds["std"].attrs["units"] = "see output_units"
        ds.attrs["output_units"] = str(units)
        return ds

    @classmethod
    def from_dataset(cls, ds) -> "PEMResult":
        """The result back from :meth:`to_dataset` (e.g. ``xarray.open_dataset("pem.nc")``)."""
        f = ds["spatial_frequency"].values
        knee = float(ds.attrs.get("grid_knee_m-1", np.nan))
        grid = FrequencyGrid(np.asarray(f, float), np.asarray(ds["spatial_frequency_weight"].values, float),
                             str(ds.attrs.get("grid_spacing", "log")), None if np.isnan(knee) else knee)
        case = case_of(ds)
        arr = lambda k: np.asarray(ds[k].values)
        return cls(
            time=arr("time"), names=tuple(str(x) for x in ds["output"].values),
            units=tuple(str(x) for x in ds["output_units"].values),
            long_names=tuple(str(x) for x in ds["output_long_name"].values),
            mean=arr("mean"), std=arr("std"), std_by_type=arr("std_by_type"), std_rate=arr("std_rate"),
            cov_rate=arr("cov_rate"), mean_rate=arr("mean_rate"),
            psd_names=tuple(str(x) for x in ds["psd_output"].values), psd=arr("psd"),
            psd_time=arr("psd_time"), pq_cov=arr("pq_cov"), pq_rate_cov=arr("pq_rate_cov"),
            spectral_moments=arr("spectral_moments"), grid=grid,
            speed=float(ds.attrs["speed_m_s"]),
            case=case, timings={"loaded": True}, errors=ErrorEstimate.from_dataset(ds),
        )


# --------------------------------------------------------------------------- chunk work
#: Columns per block of a chunk (rounded down to whole slabs, at least one): the blocks advance
#: in lockstep, one step each in turn, which bounds the working set a step streams through; the
#: step's rail map and Schur inverse are shared (pem.integrator). Blocks only reorder the work: the
#: result is the same to the bit.
BLOCK_COLUMNS = 1200

_N_T = len(IRREGULARITY_TYPES)
_N_O = _N_T + len(OUTPUT_SUMS)  # sums per output and step: the types' variances, then OUTPUT_SUMS
_N_W = 2 * len(WHEEL_SUMS)  # sums per wheelset and step: WHEEL_SUMS of the left and right wheel
#: The per-slab sums a step forms: the central ones, and the one-sided ones of the first and
#: last steps (forward and backward differences).
_PARTS = ("central", "first", "last")
CENTRAL, FIRST, LAST = range(len(_PARTS))


def _slab_points(slabs: np.ndarray) -> np.ndarray:
    """The grid points of slabs, in order (the last slab's may run past the grid: padding)."""
    return (np.asarray(slabs)[:, None] * SLAB_POINTS + np.arange(SLAB_POINTS)[None, :]).ravel()


class _Block:
    """Slabs of a chunk integrated as one: their pseudo-excitation columns and per-step sums.

    ``parts``: the chunk's per-slab sums of a step, (3, n_slabs of the chunk, n_sums) as
    (output sums, wheel sums) views: the central sums, and the one-sided sums of the first and
    last steps. ``psd``: the chunk's PSD array; ``first``: the chunk's first slab.
    """

    def __init__(self, model, grid, spectra, slabs, first, parts, psd, psd_idx, psd_every, dtype):
        sys_, outs = model.system, model.outputs
        N = len(grid)
        pts = _slab_points(slabs)
        real = pts < N
        at = np.minimum(pts, N - 1)  # padding points: the last point's frequency, zero amplitude
        n = grid.n[at]
        amp = np.array([np.sqrt(spectra[r](n) * grid.dn[at]) * real for r in IRREGULARITY_TYPES])
        self.exc = PseudoExcitation(np.tile(n, (_N_T, 1)), amp, [CONTACT_COMPONENT[r] for r in IRREGULARITY_TYPES],
                                    x_ref=sys_.axle_positions0[0], speed=sys_.speed, deterministic=False,
                                    slab_points=SLAB_POINTS)
        self.C, self.W, self.S = self.exc.n_columns, self.exc.slab_width, len(slabs)
        lo = int(slabs[0]) - int(first)
        self.rows = slice(lo, lo + self.S)  # this block's slabs in the chunk's sums
        self.part_o = [p[self.rows] for p in parts[0]]
        self.part_w = [p[self.rows] for p in parts[1]]
        self.outs, self.n_steps = outs, model.n_steps
        self.stream = outs.stream()  # this block's outputs, step by step (their filters' state)
        self.n_real = int(real.sum())
        self.psd, self.psd_idx, self.psd_every = psd, psd_idx, psd_every
        self.psd_slots = slice(lo * SLAB_POINTS, lo * SLAB_POINTS + self.n_real)  # in the chunk's PSD
        V = sys_.speed
        self.dw = np.where(real, 2 * np.pi * V * grid.dn[at], 1.0).reshape(self.S, SLAB_POINTS)
        w = (2 * np.pi * V * n).reshape(self.S, SLAB_POINTS)
        self.w_col = np.ascontiguousarray(np.tile(np.repeat(w, 2, axis=1), (1, _N_T)))  # (S, W), type-major
        # the outputs of the last three steps by column (OutputStream.evaluate_by_column), in the
        # columns' precision (zeros before the first step: the central sums of the first two
        # steps, which the rates do not use, stay finite)
        self.ring = [tuple(np.zeros(shape, dtype) for shape in outs.by_column_shapes(self.S, self.W))
                     for _ in range(3)]
        self.n_ax = sys_.n_axles
        self._psd_plan = {}  # mirrored_from -> the PSD rows in T and Tw (_psd_rows)
        self.U = sys_.n_units
        self.unit_phase = sys_.unit_phases(self.exc.harmonic)  # mirrored units (pem.integrator)
        self.pairs = np.ascontiguousarray(np.stack(np.divmod(self.exc.columns.ravel(), self.W), axis=1))
        self.other = np.zeros((0, 2), np.int64)  # every column is a pair's
        self.mirrored = [None, None]  # mirrored_from of the last two steps (None: all advanced)
        self.row_map = None  # output rows -> the rows they mirror at this step
        self._map_of = None

    def _mirror_map(self, m: int) -> np.ndarray:
        """Output row -> itself, or for the rows of units m .. U - 1 the same row of unit m - 1."""
        if self._map_of != m:
            rows = np.arange(self.outs.n_step)
            for b in self.outs.unit_blocks(rows, self.U):  # (rows per unit, U)
                b[:, m:] = b[:, m - 1:m]
            self.row_map, self._map_of = rows, m
        return self.row_map

    def _sums(self, k: int, T0, T1, T2, m) -> None:
        """Per-slab sums (pem.kernels.pem_step_sums) into part k: of the advanced units' rows,
        the mirrored units' copied from the unit they mirror."""
        po, pw = self.part_o[k], self.part_w[k]
        n_rows, n_wheels = self.outs.n_other, self.n_ax
        if m is not None:
            n_rows -= 3 * (self.U - m) * bool(self.outs.car_dofs.size)
            n_wheels = m * self.n_ax // self.U
        pem_step_sums(*T0, *T1, *T2, _N_T, self.w_col, n_rows, n_wheels, po, pw)
        if m is not None:
            po[...] = po[:, self._mirror_map(m)]
            ws = pw.reshape(self.S, self.U, -1, *pw.shape[2:])
            ws[:, m:] = ws[:, m - 1:m]

    def _unit_views(self, T, Tw) -> list:
        """The outputs by column of each unit as (n_slabs, rows per unit, U, W) views (for
        pem.kernels.mirror_units): the cars' rows in T, and each of the three rows of Tw."""
        S, W, U, n_ax = self.S, self.W, self.U, self.n_ax
        nc = 3 * U * bool(self.outs.car_dofs.size)
        i = self.outs.n_other - nc
        views = [T.transpose(0, 2, 1)[:, i:i + nc].reshape(S, U, 3, W).swapaxes(1, 2)] if nc else []
        views += [Tw[:, :, c].transpose(0, 2, 1).reshape(S, U, n_ax // U, W).swapaxes(1, 2) for c in range(3)]
        return views

    def step(self, st) -> None:
        """This block's sums of step i (see _chunk_stats), its PSD at the step.

        Units that mirror another (``st.mirrored_from``, pem.integrator) have the sums of the unit
        they mirror: a pair's |y~|^2 and its differences' products are invariant under the
        phase factor. Their outputs are not evaluated; when a unit starts to be advanced, its
        outputs of the two steps before are written as the mirror image of the unit it mirrored
        then, so that its difference sums are exact. When a viaduct's window moves on, the deck
        rows of the two steps before move with it (:meth:`pem.outputs.OutputSet.shift_deck_rows`),
        so that each difference is a span's own."""
        i = st.step
        m = st.mirrored_from
        T0, T1, T2 = (self.ring[(i - lag) % 3] for lag in range(3))
        self.stream.evaluate_by_column(st, *T0, n_units=m)
        if self.stream.moved:
            for T, _ in (T1, T2):
                self.outs.shift_deck_rows(T, self.stream.moved, axis=2)
        for Tl, ml, lag in zip((T1, T2), self.mirrored, (1, 2)):
            if ml is not None and i - lag >= 0 and (m is None or m > ml):
                stop = self.U if m is None else m  # units advanced now that were mirrored then
                for v in self._unit_views(*Tl):
                    mirror_units(v, np.arange(v.shape[1]), ml - 1, ml, stop, self.unit_phase, self.pairs, self.other)
        self.mirrored = [m, self.mirrored[0]]
        self._sums(CENTRAL, T0, T1, T2, m)
        if i == 1:  # forward differences at t = 0: (y_1 - y_0)
            self._sums(FIRST, T0, T1, T1, m)
        if i == self.n_steps and i >= 1:  # backward differences at the end: (y_n - y_n-1)
            self._sums(LAST, T0, T0, T1, m)
        if i % self.psd_every == 0 and self.psd_idx.size:
            views = (T0[0].transpose(0, 2, 1), T0[1].reshape(self.S, self.W, -1).transpose(0, 2, 1))
            for X, (rows, places, buf) in zip(views, self._psd_rows(m)):
                if rows.size:
                    psd_step(X, _N_T, rows, self.dw, buf)
                    self.psd[places, self.psd_slots, i // self.psd_every] = \
                        buf.reshape(rows.size, -1)[:, :self.n_real]

    def _psd_rows(self, m) -> list:
        """For T and Tw: the places of the PSD outputs there (those they mirror at this step) as
        (n_slabs, n_out, W)-shaped rows, their places in ``psd_idx`` and a buffer for
        pem.kernels.psd_step; kept per ``m``."""
        if m not in self._psd_plan:
            rows = self.psd_idx if m is None else self._mirror_map(m)[self.psd_idx]
            n_o = self.outs.n_other
            j, c = np.divmod(rows - n_o, 3)
            wheel_row = c * self.n_ax + j  # in Tw viewed as (n_slabs, 3 n_ax, W)
            plan = []
            for sel, r in ((rows < n_o, rows), (rows >= n_o, wheel_row)):
                r = np.ascontiguousarray(r[sel])
                plan.append((r, np.flatnonzero(sel), np.empty((r.size, self.S, SLAB_POINTS))))
            self._psd_plan[m] = plan
        return self._psd_plan[m]


def _chunk_stats(case: dict, slabs: np.ndarray, deterministic: bool, psd_outputs, psd_every: int,
                 progress: bool = False, block_columns: int = BLOCK_COLUMNS, model=None, whole: bool = False) -> dict:
    """Integrate the slabs ``slabs`` (consecutive) and reduce them to exact partial sums.

    The slabs run as blocks of about ``block_columns`` columns advanced in lockstep. Per step
    each block writes the sums of each of its slabs over the slab's columns k: sum |y~_k|^2 per
    type, the spectral moments sum omega_k^m |y~_k|^2, the wheels' sum P~ Q~, and the
    difference sums that give the rates (:func:`_statistics`); the chunk adds them over its
    slabs exactly (:class:`pem.exactsum.BinnedSum`), in rows 0 .. n of its sums, and the
    one-sided difference sums of the first and last steps in rows n + 1 and n + 2.
    ``deterministic``: also integrate the mean (double precision; the plan gives it to its last
    chunk, the smallest of a default split). ``model``: the case's built
    model (the parent's, so that workers do not rebuild the bridge's modes). The outputs are
    those of the step layout (:meth:`pem.outputs.OutputSet.step_rows`).

    Returns a dict: ``sums_idx``, ``sums_hi``, ``sums_lo`` (a BinnedSum of shape
    (n_steps + 3, n_sums)), or with ``whole`` (the chunk is every slab of the grid) ``sums_value``,
    their values (the exact sums of the only chunk, rounded once: the same numbers, in half the
    memory); ``starts`` (the viaduct window's start at each step, zero on other bridges),
    ``psd`` (float32, the chunk's grid points), ``mean`` (if ``deterministic``), ``wall_s``,
    ``n_columns``.
    """
    if model is None:
        model = build_model(case)
    sys_, outs = model.system, model.outputs
    grid = frequency_grid(case)
    spectra = track_spectra(case)
    n_out, n_t, n_ax, n = outs.n_step, model.n_steps + 1, sys_.n_axles, model.n_steps
    slabs = np.asarray(slabs, dtype=int)
    psd_idx = np.array([outs.step_index(p) for p in psd_outputs], dtype=int)
    n_real = int(np.count_nonzero(_slab_points(slabs) < len(grid)))
    # results filled a step at a time are allocated with np.full, which touches their pages in
    # order now (cheaper than page faults spread over the steps)
    psd = np.full((len(psd_idx), n_real, (n_t - 1) // psd_every + 1), 0.0, dtype=np.float32)
    n_sums = n_out * _N_O + n_ax * _N_W
    part = np.zeros((len(_PARTS), len(slabs), n_sums))  # per slab: a step's sums (_PARTS)
    parts = (part[:, :, :n_out * _N_O].reshape(len(_PARTS), len(slabs), n_out, _N_O),
             part[:, :, n_out * _N_O:].reshape(len(_PARTS), len(slabs), n_ax, 2, len(WHEEL_SUMS)))
    # rows: the steps, then FIRST's and LAST's; with ``whole`` each row's exact sum is rounded
    # as soon as it is formed
    sums = BinnedSum.zeros((1 if whole else n_t + 2, n_sums))
    values = np.full((n_t + 2, n_sums), 0.0) if whole else None
    starts = np.full(n_t, 0, np.int64)

    def deposit(row, step_sums):
        sums.deposit(0 if whole else row, step_sums)
        if whole:
            values[row] = sums.value()[0]
    dtype = np.dtype(case["analysis"]["precision"])
    per_block = max(1, int(block_columns) // (6 * SLAB_POINTS))
    blocks = [_Block(model, grid, spectra, slabs[a:a + per_block], slabs[0], parts, psd, psd_idx, psd_every,
                     dtype) for a in range(0, len(slabs), per_block)]
    t0 = time.perf_counter()
    # one BLAS thread for the whole lockstep (pem.system.TrainBridgeSystem.integrate): the generators are left
    # unfinished when the first one ends, so none of them holds the setting itself
    runs = [sys_.integrate(n, n_columns=b.C, slab_width=b.W, excitation=b.exc, progress=progress and k == 0,
                           dtype=dtype, blas_threads=None) for k, b in enumerate(blocks)]
    mean = None
    if deterministic:  # the mean's run, in lockstep: its substeps between two analysis steps
        mean = np.full((len(outs.names), n_t), 0.0)
        runs.append(y for _, y, _ in mean_outputs(model, blas_threads=None))
    with threadpool_limits(1, "blas"):
        for states in zip(*runs):  # one step of every block in turn
            for b, st in zip(blocks, states):
                b.step(st)
            i = states[0].step
            starts[i] = blocks[0].stream.start
            deposit(i, part[CENTRAL])
            if i == 1:
                deposit(n_t, part[FIRST])
            if i == n and i >= 1:
                deposit(n_t + 1, part[LAST])
            if deterministic:
                mean[:, i] = states[-1]
    res = {**({"sums_value": values} if whole else {f"sums_{k}": v for k, v in sums.arrays().items()}),
           "starts": starts, "psd": psd, "wall_s": time.perf_counter() - t0,
           "n_columns": sum(b.C for b in blocks) + int(deterministic)}
    if deterministic:
        res["mean"] = mean
    return res


def _statistics(values: np.ndarray, n_out: int, n_ax: int, dt: float) -> dict:
    """The PEM statistics from the sums over all slabs (rows 0 .. n: per step, then the
    one-sided difference sums of the first and last steps), in the step layout; arrays of their
    own (none is a view of ``values``, which the caller may then let go).

    Rates by central differences inside, one-sided differences at the first and last steps
    (the module docstring)."""
    n_t = values.shape[0] - 2
    n = n_t - 1
    o = values[:, :n_out * _N_O].reshape(-1, n_out, _N_O)
    w = values[:, n_out * _N_O:].reshape(-1, n_ax, 2, len(WHEEL_SUMS))
    col = {name: _N_T + k for k, name in enumerate(OUTPUT_SUMS)}
    D, X = o[:, :, col["D"]].T, o[:, :, col["X"]].T  # (n_out, n_t + 2)
    rate_sums = [WHEEL_SUMS.index(k) for k in ("PdQ", "dPQ", "dPdQ")]
    wr = w[..., rate_sums].transpose(1, 2, 3, 0)  # (n_ax, 2, 3, n_t + 2): P dQ, dP Q, dP dQ
    power = np.array([1, 1, 2])[None, None, :, None]  # each one's number of differences (powers of dt)
    var_rate, cov_rate = np.zeros((n_out, n_t)), np.zeros((n_out, n_t))
    pq_rate = np.zeros((n_ax, 2, 3, n_t))
    if n >= 1:
        h = 2 * dt
        var_rate[:, 1:n] = D[:, 2:n + 1] / h**2
        cov_rate[:, 1:n] = X[:, 2:n + 1] / h
        pq_rate[..., 1:n] = wr[..., 2:n + 1] / h**power
        for i, row in ((0, n_t), (n, n_t + 1)):
            var_rate[:, i] = D[:, row] / dt**2
            cov_rate[:, i] = X[:, row] / dt
            pq_rate[..., i] = wr[..., row] / dt ** power[..., 0]
    var_type = o[:n_t, :, :_N_T].transpose(1, 2, 0).copy()
    moments = [col["lambda1"], col["lambda2"]]
    return {"var_type": var_type, "spectral_moments": o[:n_t, :, moments].transpose(1, 2, 0),
            "var_rate": var_rate, "cov_rate": cov_rate,
            "pq_cov": w[:n_t, ..., WHEEL_SUMS.index("PQ")].transpose(1, 2, 0).copy(),
            "pq_rate_cov": pq_rate}


def _mean_rate(mean: np.ndarray, dt: float) -> np.ndarray:
    """The mean's rate (n_out, n_t): central differences inside, one-sided at the ends."""
    n = mean.shape[1] - 1
    mean_rate = np.zeros_like(mean)
    if n >= 2:
        mean_rate[:, 1:n] = (mean[:, 2:] - mean[:, :-2]) / (2 * dt)
    if n >= 1:
        mean_rate[:, 0] = (mean[:, 1] - mean[:, 0]) / dt
        mean_rate[:, n] = (mean[:, n] - mean[:, n - 1]) / dt
    return mean_rate


#: The chunk files' subfolder of a run folder.
CHUNK_FOLDER = "pem_chunks"


@dataclass(frozen=True)
class PEMPlan:
    """A PEM run cut into chunk tasks (:func:`plan_pem`): ``tasks()`` lists the chunks still to
    compute as ``(function, arguments)`` for :func:`pem.parallel.run_tasks` (or any executor), and
    ``combine(results)`` adds their exact partial sums, with the chunks read back, into the
    :class:`PEMResult` (in any order and grouping: the same bits). ``chunks``: the slabs of each
    chunk.

    ``folder``: the run folder (None: nothing is stored); ``keys``: the chunks' record keys and
    ``key`` the plan's (:mod:`pem.runfolder`); ``loaded``: the chunks read back, verified;
    ``result``: the verified ``pem.nc`` of this plan read back (then nothing is left to compute)."""

    case: dict
    model: object
    grid: FrequencyGrid
    chunks: tuple
    psd_outputs: tuple
    psd_every: int
    block_columns: int
    started: float
    folder: Path | None = None
    keys: tuple = ()
    key: str = ""
    loaded: dict = field(default_factory=dict)
    result: PEMResult | None = None

    @property
    def todo(self) -> tuple:
        """The indices of the chunks still to compute."""
        if self.result is not None:
            return ()
        return tuple(i for i in range(len(self.chunks)) if i not in self.loaded)

    def chunk_path(self, i: int) -> Path | None:
        """The file of chunk i in the run folder (None without one)."""
        if self.folder is None:
            return None
        slabs = self.chunks[i]
        return self.folder / CHUNK_FOLDER / f"chunk_{slabs[0]:05d}-{slabs[-1]:05d}_{self.keys[i][:16]}.npz"

    def tasks(self, progress: bool = False) -> list:
        """One task per chunk still to compute, its result saved to its file (if a run folder is
        given); ``progress``: a step bar in the first of them (serial runs)."""
        todo = self.todo
        return [(runfolder.run_stored, (i, self.chunk_path(i), self.keys[i], _chunk_stats, self.case,
                                        self.chunks[i], i == len(self.chunks) - 1, self.psd_outputs, self.psd_every,
                                        progress and i == todo[0], self.block_columns, self.model,
                                        len(self.chunks) == 1))
                for i in todo]

    def combine(self, results) -> PEMResult:
        """The PEM result: the one read back, or the chunks' exact partial sums added
        (``results``: the (chunk, partial sums) pairs of the tasks, any iterable, taken one at
        a time). Each chunk's sums are merged into one running sum as it comes (after the
        chunks read back) and taken out of its result, so that the combination holds at most
        two chunks' sums whatever their number; the chunks read back are left as they are."""
        if self.result is not None:
            return self.result
        total, values, kept = None, None, {}
        loaded = ((i, dict(part), False) for i, part in self.loaded.items())
        for i, part, own in itertools.chain(loaded, ((i, part, True) for i, part in results)):
            if i in kept:
                raise ValueError(f"PEM chunk {i} came twice")
            if "sums_value" in part:  # the only chunk's sums, already rounded
                values = part.pop("sums_value")
            else:
                sums = BinnedSum(*(part.pop(f"sums_{k}") for k in ("idx", "hi", "lo")))
                if total is None:  # the running sum starts as the first chunk's (a copy of one read back)
                    total = sums if own else BinnedSum(*(a.copy() for a in sums.arrays().values()))
                else:
                    total.merge_into(sums)
                del sums
            kept[i] = part
        parts = runfolder.in_order({}, kept.items(), len(self.chunks), "PEM chunks")
        if values is None:
            values, total = total.value(), None
        outs, times = self.model.outputs, self.model.times
        sys_ = self.model.system
        mean = parts[-1]["mean"]
        st = _statistics(values, outs.n_step, sys_.n_axles, sys_.dt)
        del values  # the statistics own their arrays
        # the step layout's statistics in the named outputs' (on a viaduct each step's in its
        # window's rows; a rate's at t_i from the sums of step i + 1, one-sided ones at the ends)
        starts = parts[0]["starts"]
        rate_starts = starts[np.minimum(np.arange(starts.size) + 1, starts.size - 1)]
        named = outs.named
        var_type = st.pop("var_type")  # each statistic is let go once it is placed
        std = named(np.sqrt(var_type.sum(axis=1)), starts)
        std_by_type = named(np.sqrt(var_type), starts)
        del var_type
        std_rate = named(np.sqrt(st.pop("var_rate")), rate_starts)
        cov_rate = named(st.pop("cov_rate"), rate_starts)
        moments = named(st.pop("spectral_moments"), starts)
        return PEMResult(
            time=times, names=outs.names, units=outs.units, long_names=outs.long_names,
            mean=mean, std=std, std_by_type=std_by_type, std_rate=std_rate, cov_rate=cov_rate,
            mean_rate=_mean_rate(mean, sys_.dt), psd_names=self.psd_outputs, psd=np.concatenate([p["psd"] for p in parts], axis=1),
            psd_time=times[::self.psd_every], pq_cov=st["pq_cov"], pq_rate_cov=st["pq_rate_cov"],
            spectral_moments=moments, grid=self.grid, speed=sys_.speed,
            case=self.case,
            timings={"wall_s": round(time.perf_counter() - self.started, 3),
                     "integration_s": [round(p["wall_s"], 3) for p in parts],
                     "columns": [p["n_columns"] for p in parts], "computed": len(self.todo)},
        )

    def save(self, res: PEMResult, stats: bool = True) -> None:
        """Write ``pem_stats.csv`` (if ``stats``: ``time``, ``<output>_mean``, ``<output>_std``)
        and ``pem.nc`` with its record (key: :attr:`key`) into the run folder, then remove the
        chunk files, which ``pem.nc`` holds."""
        if stats:
            df = res.to_dataframe()
            write_csv(self.folder / "pem_stats.csv", {c: df[c].to_numpy() for c in df.columns})
        runfolder.save_netcdf(self.folder / "pem.nc", res.to_dataset(), self.key)
        self.discard_chunks()

    def discard(self) -> None:
        """Remove this plan's files and its run folder (a refined run's of an error estimate,
        whose result the checked run's ``pem.nc`` holds), and the parent folder if that leaves
        it empty."""
        self.discard_chunks()
        for name in ("pem.nc", "pem_stats.csv"):
            runfolder.discard(self.folder / name)
        with contextlib.suppress(OSError):
            self.folder.rmdir()
            self.folder.parent.rmdir()

    def discard_chunks(self) -> None:
        """Remove the chunk files of this plan, and their folder if that leaves it empty."""
        for i in range(len(self.chunks)):
            runfolder.discard(self.chunk_path(i))
        with contextlib.suppress(OSError):  # left if it holds other files
            (self.folder / CHUNK_FOLDER).rmdir()


def _parse_pem(data: bytes) -> PEMResult:
    """The PEMResult of the bytes of a ``pem.nc``."""
    import xarray as xr  # a slow import: only where a netCDF file is read

    with xr.open_dataset(io.BytesIO(data), engine="h5netcdf") as ds:
        return PEMResult.from_dataset(ds.load())


def _stored_chunks(plan: PEMPlan, resume: bool) -> dict:
    """The plan's verified chunks read back on ``resume`` ({index: partial sums}); removes the
    chunk files of other plans from the run folder."""
    paths = [plan.chunk_path(i) for i in range(len(plan.chunks))]
    store = ensure_dir(plan.folder / CHUNK_FOLDER)
    names = {p.name for p in paths} | {p.name + runfolder.RECORD_SUFFIX for p in paths}
    for other in store.glob("chunk_*"):
        if other.name not in names:
            other.unlink()
    if not resume:
        return {}
    loaded = {}
    for i, (slabs, path) in enumerate(zip(plan.chunks, paths)):
        res = runfolder.load_npz(path, plan.keys[i], f"PEM chunk {i} (slabs {slabs[0]}-{slabs[-1]})")
        if res is not None:
            loaded[i] = res
    return loaded


#: With the default split on loky, the parent integrates the first chunk while n_jobs - 1 workers
#: take the others; its chunk is larger by what a worker spends starting and sending its result
#: back (a fraction of the slabs, set from the paper case on 2 cores), so that all end together.
PARENT_SHARE_EXTRA = 0.04


def plan_pem(case: dict | Model, *, chunk_size: int | None = None, n_jobs: int = 1, psd_outputs=None,
             psd_every: int = 1, block_columns: int = BLOCK_COLUMNS, first_share: float | None = None,
             out_dir=None, resume: bool = False) -> PEMPlan:
    """The chunks of a PEM run (arguments as :func:`run_pem`); builds the model once.
    Chunks are whole slabs of :data:`SLAB_POINTS` grid points. ``first_share``: the first chunk
    takes this fraction of the slabs (rounded up), the rest is split by ``chunk_size`` (grid
    points, rounded up to whole slabs; default: into ``n_jobs - 1`` equal chunks). ``out_dir``:
    the run folder (module docstring), where ``resume`` reads back this case's verified
    ``pem.nc`` or else the plan's verified chunks."""
    t0 = time.perf_counter()
    if psd_every < 1:
        raise ValueError(f"psd_every = {psd_every}: must be >= 1")
    if block_columns < 1:
        raise ValueError(f"block_columns = {block_columns}: must be >= 1")
    model = case if isinstance(case, Model) else build_model(case)
    case = model.case
    outs = model.outputs
    grid = frequency_grid(case)
    NS = -(-len(grid) // SLAB_POINTS)
    if NS > MAX_TERMS:  # the exact sums' capacity (track.n_frequencies is bounded far below)
        raise ValueError(f"{NS} slabs: at most {MAX_TERMS}")
    first = 0
    if first_share is not None:
        if not 0 < first_share <= 1:
            raise ValueError(f"first_share = {first_share}: must be in (0, 1]")
        first = min(int(np.ceil(NS * first_share)), NS)
    rest = NS - first
    if chunk_size is None:
        k = max(n_jobs - (1 if first else 0), 1)
        per = max(int(np.ceil(rest / k)), 1)
    elif chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size}: must be >= 1")
    else:
        per = -(-int(chunk_size) // SLAB_POINTS)
    if psd_outputs is None:
        psd_outputs = [p for p in DEFAULT_PSD_OUTPUTS if p in outs.names]
    unknown = [p for p in psd_outputs if p not in outs.names]
    if unknown:
        raise ValueError(f"psd_outputs: unknown output(s) {unknown}; allowed: {list(outs.names)}")
    for p in psd_outputs:
        outs.step_index(p)  # a ValueError for a row that moves with a viaduct's window
    chunks = (((np.arange(first),) if first else ())
              + tuple(np.arange(a, min(a + per, NS)) for a in range(first, NS, per)))
    settings = [case_mod.case_hash(case), list(psd_outputs), int(psd_every), __version__]
    keys = tuple(runfolder.key_of("pem chunk", settings, slabs.tolist(), i == len(chunks) - 1)
                 for i, slabs in enumerate(chunks))
    plan = PEMPlan(case, model, grid, chunks, tuple(psd_outputs), int(psd_every), int(block_columns), t0,
                   keys=keys, key=runfolder.key_of("pem.nc", settings))
    if out_dir is None:
        if resume:
            raise ValueError("resume needs out_dir")
        return plan
    folder = Path(ensure_dir(out_dir))
    plan = replace(plan, folder=folder)
    result = runfolder.load(folder / "pem.nc", plan.key, "PEM result", _parse_pem) if resume else None
    if result is not None:
        plan.discard_chunks()  # left by a run killed after its pem.nc was recorded
        return replace(plan, result=result)
    return replace(plan, loaded=_stored_chunks(plan, resume))


def run_pem(case: dict | Model, *, chunk_size: int | None = None, n_jobs: int = 1, backend: str = "loky",
            psd_outputs=None, psd_every: int = 1, progress: bool = False,
            block_columns: int = BLOCK_COLUMNS, out_dir=None, resume: bool = False,
            error_estimate: bool = False) -> PEMResult:
    """Nonstationary PEM statistics of a validated case (see the module docstring).

    The result is the same to the bit for any ``chunk_size``, ``n_jobs``, ``backend`` and
    ``block_columns`` (the module docstring: slabs, chunks and reproducibility).

    Parameters
    ----------
    case : dict or Model
        A validated case (:func:`pem.case.load_case`), or its built model
        (:func:`pem.model.build_model`), which is then not built again.
    chunk_size : int, optional
        Grid points per integration (all three types each; rounded up to whole slabs of
        :data:`SLAB_POINTS`); default: all in one pass when ``n_jobs == 1``; else on loky a
        first chunk of (1/n_jobs + :data:`PARENT_SHARE_EXTRA`) of the slabs for this process
        and n_jobs - 1 equal chunks, on dask n_jobs equal chunks.
    n_jobs : int
        Processes for the chunks (one BLAS thread each): with loky, this one and n_jobs - 1
        workers, the first (by default a larger) chunk integrated here.
    backend : {"loky", "dask"}
        joblib backend; "dask" needs a running dask.distributed Client.
    psd_outputs : sequence of str, optional
        Outputs whose S(omega, t) is kept (float32); default :data:`DEFAULT_PSD_OUTPUTS` that
        the model has (no bridge outputs on rigid track).
    psd_every : int
        Keep the PSD every ``psd_every`` steps (memory).
    block_columns : int
        Columns per block within a chunk, rounded down to whole slabs of 6 :data:`SLAB_POINTS`
        columns, at least one (:data:`BLOCK_COLUMNS`; the working set only).
    out_dir : path, optional
        Run folder: the finished chunks are saved there, then ``pem.nc`` and ``pem_stats.csv``
        (:meth:`PEMPlan.save`); required for ``resume``.
    resume : bool
        Read back this case's verified ``pem.nc`` from ``out_dir``, or else the plan's verified
        chunks.
    error_estimate : bool
        Also estimate the discretisation errors (:mod:`pem.discretisation`) from a run at half
        the step and a run on twice the grid points, and on a viaduct a run of a window one span
        longer at each end (their chunks in the same queue, in
        ``out_dir/error_estimate/{time,grid,window}`` while they run), into ``result.errors`` and
        ``pem.nc``. The refined runs cost about twice and twice the run itself (more with their
        means, at half the mean's step and at its step), the window's a little more than once.
    """
    serial = runs_here(n_jobs, backend)
    # this process integrates the first chunk meanwhile; not with the error estimate's three runs,
    # whose chunks all jobs take as they come
    here = not serial and backend == "loky" and not error_estimate
    share = min(1.0, 1.0 / n_jobs + PARENT_SHARE_EXTRA) if here and chunk_size is None else None
    plan = plan_pem(case, chunk_size=chunk_size, n_jobs=n_jobs, psd_outputs=psd_outputs,
                    psd_every=psd_every, block_columns=block_columns, first_share=share,
                    out_dir=out_dir, resume=resume)
    if plan.result is not None and (plan.result.errors is not None or not error_estimate):
        return plan.result
    plans = [plan] + (error_plans(plan, n_jobs=n_jobs, block_columns=block_columns, first_share=share,
                                  resume=resume) if error_estimate else [])
    tasks = [t for p in plans for t in p.tasks(progress=progress and serial)]
    parts = run_tasks(tasks, n_jobs, backend, progress=progress and not serial, desc="PEM chunks",
                      unit="chunk", here_first=here)
    results = [p.combine(itertools.islice(parts, len(p.todo))) for p in plans]
    res = results[0]
    if error_estimate:
        res = replace(res, errors=estimate_errors(*results))
    if plan.folder is not None:
        plan.save(res)
        for p in plans[1:]:
            p.discard()
    return res


#: The run folder's subfolder of the error estimate's refined runs (``time``, ``grid``).
ERROR_FOLDER = "error_estimate"


def error_plans(plan: PEMPlan, *, n_jobs: int = 1, block_columns: int = BLOCK_COLUMNS,
                first_share: float | None = None, resume: bool = False) -> list[PEMPlan]:
    """The plans of the refined runs of ``plan``'s error estimate (:func:`pem.discretisation.refined_cases`:
    the step's, the grid's and on a viaduct the window's), without PSDs, in ``ERROR_FOLDER/time``,
    ``/grid`` and ``/window`` of its run folder (if it has one)."""
    via = plan.model.system.viaduct
    section = None if via is None else via.section.stiffnesses()
    return [plan_pem(c, n_jobs=n_jobs, psd_outputs=(), block_columns=block_columns, first_share=first_share,
                     out_dir=None if plan.folder is None else plan.folder / ERROR_FOLDER / part, resume=resume)
            for part, c in refined_cases(plan.case, window_section=section).items()]

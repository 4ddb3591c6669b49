"""Nonstationary pseudo-excitation method (PEM) for the time-variant train–bridge system.

Zhang et al. (2021), Eqs. (1), (9)-(14), with the corrections of NOTES.md sections 1-2.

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
of the one many-column integration, beside the deterministic column (the mean, smooth track,
with the train's weight). The system starts from rest at t = 0, so the response is nonstationary.

Statistics
----------
For an output y with pseudo-responses y~_{r,k}(t) (Eq. (1) on the grid):

    mu(t) = y_det(t),
    sigma_r^2(t) = sum_k |y~_{r,k}(t)|^2,        sigma^2 = sum_r sigma_r^2,
    S_y(omega_k, t) = sum_r |y~_{r,k}(t)|^2 / d omega_k      (per rad/s; d omega = 2 pi V dn),
    cov(y, z)(t) = sum_{r,k} Re(conj(y~) z~),

with the time derivative y~' by central differences of the pseudo-responses (O(dt^2)), giving
sigma_y' and cov(y, y') for first-passage analysis. The wheel forces' cross-covariance cov(P, Q)
of each wheel feeds the correlated ratio distribution of the derailment coefficient.

Parallel chunks
---------------
The grid points are cut into chunks of ``chunk_size``; each chunk is one integration with its own
columns (the first chunk also carries the deterministic column). Chunks can run as joblib tasks
(loky or dask). Partial sums are added in chunk order, so the result does not depend on
``n_jobs``; it depends on the chunking only at round-off level (BLAS blocking), ~1e-15.
Within a chunk the columns run as blocks of :data:`BLOCK_COLUMNS` advanced in lockstep (one step
of each block in turn, sharing the step's Schur inverse), which bounds the working set a step
streams through memory.

Run folder
----------
With an output folder (:func:`plan_pem` ``out_dir``) each finished chunk's partial sums are saved
to ``pem_chunks/chunk_<first>-<last>_<key>.npz`` with a checksum record (:mod:`pem.runfolder`);
the key is the digest of the case hash, the chunk's grid points and the settings, so a different
case or chunking never reads it. :meth:`PEMPlan.save` writes ``pem.nc`` (and ``pem_stats.csv``)
with its record, the key of the whole plan, and then removes the chunk files; with ``resume`` a
verified ``pem.nc`` of the same plan is read back, else the verified chunks are.

Precision: the columns and the outputs evaluated from them run in ``analysis.precision``
(float32 by default; the integrator's acceleration form keeps single precision within ~1e-6 of
double for sigma), while every sum over the columns forms its products and accumulates them in
double precision (one fused pass per step, :func:`pem.kernels.pem_step_sums`).
"""

from __future__ import annotations

import contextlib
import io
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import __version__
from . import case as case_mod
from . import runfolder
from .io import ensure_dir, write_csv
from .kernels import OUTPUT_SUMS, WHEEL_SUMS, mirror_units, pem_step_sums, psd_step
from .system import HarmonicColumns
from .spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES, FrequencyGrid, frequency_grid, track_spectra

__all__ = ["PseudoExcitation", "PEMResult", "PEMPlan", "plan_pem", "run_pem", "DEFAULT_PSD_OUTPUTS"]

#: Outputs whose evolutionary PSD is kept (the paper's Figs. 12-15).
DEFAULT_PSD_OUTPUTS = (
    "bridge_disp_z", "bridge_disp_y", "bridge_rot_x", "bridge_acc_z", "bridge_acc_y", "bridge_acc_rx",
    "car1_acc_z", "car1_acc_y", "car1_acc_rx", "ws1_force_z_left", "ws1_force_z_right", "ws1_force_y",
)


class PseudoExcitation:
    """Columns [deterministic?] + for each type, each grid point: real part, imaginary part.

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
        Whether column 0 is the (unexcited) deterministic column.
    """

    def __init__(self, n, amplitude, components, x_ref, speed, deterministic=True):
        self.kappa = 2 * np.pi * np.atleast_2d(np.asarray(n, float))
        self.amp = np.atleast_2d(np.asarray(amplitude, float))
        self.comp = tuple(int(c) for c in components)
        self.x_ref, self.V = float(x_ref), float(speed)
        self.offset = 1 if deterministic else 0
        self.n_types, self.n_points = self.kappa.shape
        self.n_columns = self.offset + 2 * self.kappa.size
        # types on the same points share one cos/sin evaluation per step
        self._same_n = all(np.array_equal(self.kappa[0], kr) for kr in self.kappa[1:])
        self._buf = None  # output arrays, reused between calls (same entries written each time)
        # the same columns as track-fixed harmonics: the integrator's fast path (pem.system)
        self.harmonic = HarmonicColumns(
            kappa=self.kappa.ravel(), amplitude=self.amp.ravel(),
            component=np.repeat(np.asarray(self.comp, dtype=int), self.n_points),
            x_ref=self.x_ref, first=self.offset)

    def column(self, type_index: int, point: int, imaginary: bool = False) -> int:
        return self.offset + 2 * (type_index * self.n_points + point) + int(imaginary)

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
            lo = self.offset + 2 * r * self.n_points
            re = slice(lo, lo + 2 * self.n_points, 2)
            im = slice(lo + 1, lo + 2 * self.n_points, 2)
            k = self.comp[r]
            s[:, k, re], s[:, k, im] = c, sn
            sd[:, k, re], sd[:, k, im] = -w * sn, w * c
            sdd[:, k, re], sdd[:, k, im] = -(w**2) * c, -(w**2) * sn
        return s, sd, sdd


@dataclass
class PEMResult:
    """PEM statistics of every named output (SI units; see the module docstring).

    Arrays: ``mean``, ``std``, ``std_rate`` (sigma of dy/dt), ``cov_rate`` (cov(y, dy/dt)),
    ``mean_rate`` (d mu/dt) of shape (n_outputs, n_time); ``std_by_type`` (n_outputs, 3, n_time);
    ``psd`` (n_psd, n_frequencies, n_time_psd) float32, S(omega, t) per rad/s; ``pq_cov``
    (n_wheelsets, 2, n_time): cov(P_left, Q), cov(P_right, Q); ``pq_rate_cov``
    (n_wheelsets, 2, 3, n_time): cov(P, dQ/dt), cov(dP/dt, Q), cov(dP/dt, dQ/dt) of each wheel
    (the crossing rate of the derailment coefficient Q/P); ``spectral_moments`` (n_outputs, 2,
    n_time): lambda_1, lambda_2 = sum_k omega_k^m |y~_k|^2 (rad/s per unit, m = 1, 2), the
    evolutionary spectral moments for Vanmarcke's bandwidth q = sqrt(1 - lambda_1^2/(lambda_0 lambda_2)).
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

    def index(self, name: str) -> int:
        return self.names.index(name)

    def to_dataframe(self):
        """Columns ``time``, then ``<output>_mean`` and ``<output>_std``."""
        from pem.outputs import stats_dataframe

        return stats_dataframe(self.time, self.names, self.mean, self.std)

    def to_dataset(self):
        """xarray Dataset (dims time, frequency, output, ...) with units and long names."""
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
                "case_toml": case_mod.render_case(self.case) if self.case else "",
                "case_hash": case_mod.case_hash(self.case) if self.case else "",
                "grid_spacing": self.grid.spacing,
                "grid_knee_m-1": float(self.grid.knee) if self.grid.knee is not None else np.nan,
                "timings_s": str(self.timings),
            },
        )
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
        text = ds.attrs.get("case_toml", "")
        case = case_mod.loads_case(text, name="pem.nc") if text else {}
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
            case=case, timings={"loaded": True},
        )


# --------------------------------------------------------------------------- chunk work
#: Columns per block of a chunk: the blocks advance in lockstep, one step each in turn, so that a
#: block's working set (~16 kB per single-precision column) stays in the core's cache; the step's
#: rail map and Schur inverse are shared (pem.system). Blocks only reorder the work.
BLOCK_COLUMNS = 1200


class _Block:
    """One block of grid points of a chunk: its pseudo-excitation columns and per-step sums."""

    def __init__(self, model, grid, spectra, points, offset, deterministic, acc, psd_idx, psd_every,
                 dtype=np.float64):
        sys_, outs = model.system, model.outputs
        n = grid.n[points]
        amp = np.array([np.sqrt(spectra[r](n) * grid.dn[points]) for r in IRREGULARITY_TYPES])
        self.exc = PseudoExcitation(np.tile(n, (3, 1)), amp, [CONTACT_COMPONENT[r] for r in IRREGULARITY_TYPES],
                                    x_ref=sys_.axle_positions0[0], speed=sys_.speed, deterministic=deterministic)
        self.C = self.exc.n_columns
        self.gw = np.zeros(self.C)
        if deterministic:
            self.gw[0] = 1.0
        self.deterministic, self.off = deterministic, self.exc.offset
        self.acc, self.outs = acc, outs
        self.np_pts = len(points)
        self.psd_slots = slice(offset, offset + self.np_pts)  # this block's points in the chunk's PSD
        self.psd_idx, self.psd_every = psd_idx, psd_every
        self.dw = 2 * np.pi * sys_.speed * grid.dn[points]
        self.w_col = np.tile(np.repeat(2 * np.pi * sys_.speed * n, 2), 3)
        n_out = len(outs.names)
        # the last three outputs, in the columns' precision (zeros: the lagged sums of the first
        # two steps, which the rates do not use, stay finite)
        self.ring = [np.zeros((n_out, self.C), dtype) for _ in range(3)]
        self.psd_buf = np.empty((len(psd_idx), self.np_pts))
        self.n_ax = sys_.n_axles
        self.f0 = _first_force_row(outs, self.n_ax)
        self.U = sys_.n_units
        self.unit_phase = sys_.unit_phases(self.exc.harmonic)  # mirrored units (pem.system)
        self.other = np.arange(self.off, dtype=np.int64)  # the columns that are not pairs
        self.mirrored = [None, None]  # mirrored_from of the last two steps (None: all advanced)
        self.row_map = None  # output rows -> the rows they mirror at this step
        self._map_of = None

    def _mirror_map(self, m: int) -> np.ndarray:
        """Output row -> itself, or for the rows of units m .. U - 1 the same row of unit m - 1."""
        if self._map_of != m:
            rows = np.arange(len(self.outs.names))
            for b in self.outs.unit_blocks(rows, self.U):  # (rows per unit, U)
                b[:, m:] = b[:, m - 1:m]
            self.row_map, self._map_of = rows, m
        return self.row_map

    def step(self, st) -> None:
        """Add this block's sums at step i (see _chunk_stats) to the chunk's accumulators.

        Units that mirror another (``st.mirrored_from``, pem.system) have the sums of the unit
        they mirror: a pair's |y~|^2 and lagged products are invariant under the phase factor.
        Their outputs are not evaluated; when a unit starts to be advanced, its outputs of the
        two steps before are written as the mirror image of the unit it mirrored then, so that
        its lagged sums are exact."""
        i, acc, off = st.step, self.acc, self.off
        m = st.mirrored_from
        Y = self.outs.evaluate(st, out=self.ring[i % 3], n_units=m)
        Y1, Y2 = self.ring[(i - 1) % 3], self.ring[(i - 2) % 3]
        for lag, (Yl, ml) in enumerate(zip((Y1, Y2), self.mirrored), start=1):
            if ml is not None and i - lag >= 0 and (m is None or m > ml):
                stop = self.U if m is None else m  # units advanced now that were mirrored then
                for blk in self.outs.unit_blocks(Yl, self.U):
                    mirror_units(blk, np.arange(blk.shape[0]), ml - 1, ml, stop, self.unit_phase, off,
                                 self.other)
        self.mirrored = [m, self.mirrored[0]]
        out_s, wheel_s = acc["out_sums"][i], acc["wheel_sums"][i]
        pem_step_sums(Y, Y1, Y2, off, 3, self.w_col, self.f0, self.n_ax, out_s, wheel_s)
        rows = slice(None) if m is None else self._mirror_map(m)
        if m is not None:
            out_s[...] = out_s[rows]
            ws = wheel_s.reshape(self.U, -1, *wheel_s.shape[1:])
            ws[m:] = ws[m - 1]
        if i % self.psd_every == 0 and self.psd_idx.size:
            psd_step(Y, off, 3, self.psd_idx if m is None else rows[self.psd_idx], self.dw, self.psd_buf)
            acc["psd"][:, self.psd_slots, i // self.psd_every] = self.psd_buf
        if self.deterministic:
            acc["mean"][:, i] = Y[rows, 0]


def _first_force_row(outs, n_ax: int) -> int:
    """Row of ws1_force_z_left; the wheel forces of a wheelset are consecutive [P_L, P_R, Q]."""
    if not n_ax:
        return 0
    f0 = outs.index("ws1_force_z_left")
    names = [f"ws{j + 1}_{c}" for j in range(n_ax) for c in ("force_z_left", "force_z_right", "force_y")]
    if [outs.index(nm) for nm in names] != list(range(f0, f0 + 3 * n_ax)):
        raise RuntimeError("wheel-force outputs are not consecutive [P_L, P_R, Q] per wheelset")
    return f0


def _chunk_stats(case: dict, points: np.ndarray, deterministic: bool, psd_outputs, psd_every: int,
                 progress: bool = False, block_columns: int = BLOCK_COLUMNS, model=None) -> dict:
    """Integrate one chunk of grid points (all three types) and reduce it to partial sums.

    The chunk runs as blocks of about ``block_columns`` columns advanced in lockstep. Per step
    each block adds its sums over its pseudo columns k: sum |y~_k|^2 per type, the spectral
    moments sum omega_k^m |y~_k|^2, the wheels' sum P~ Q~, and the lagged sums that give the
    rates (:func:`_rates_from_lagged_sums`). ``model``: the case's built model (the parent's, so
    that workers do not rebuild the bridge's modes)."""
    from .model import build_model

    if model is None:
        model = build_model(case)
    sys_, outs = model.system, model.outputs
    grid = frequency_grid(case)
    spectra = track_spectra(case)
    n_out, n_t, n_ax = len(outs.names), model.n_steps + 1, sys_.n_axles
    psd_idx = np.array([outs.index(p) for p in psd_outputs], dtype=int)
    acc = {
        "mean": np.zeros((n_out, n_t)), "var_type": np.zeros((n_out, 3, n_t)),
        "var_rate": np.zeros((n_out, n_t)), "cov_rate": np.zeros((n_out, n_t)),
        "mean_rate": np.zeros((n_out, n_t)), "pq_cov": np.zeros((n_ax, 2, n_t)),
        "spectral_moments": np.zeros((n_out, 2, n_t)),
        "pq_rate_cov": np.zeros((n_ax, 2, 3, n_t)),
        "psd": np.zeros((len(psd_idx), len(points), (n_t - 1) // psd_every + 1), dtype=np.float32),
        # per step (time-major, filled by pem.kernels.pem_step_sums): per output the variance of
        # each type, the spectral moments and the lagged sums c1_i = sum_k y_i y_i-1,
        # c2_i = sum_k y_i y_i-2; per wheel sum P Q and its lagged forms
        "out_sums": np.zeros((n_t, n_out, 3 + len(OUTPUT_SUMS))),
        "wheel_sums": np.zeros((n_t, n_ax, 2, len(WHEEL_SUMS))),
    }
    per_block = max(1, int(block_columns) // 6)
    dtype = np.dtype(case["analysis"]["precision"])
    blocks = [_Block(model, grid, spectra, points[a:a + per_block], a, deterministic and a == 0, acc,
                     psd_idx, psd_every, dtype) for a in range(0, len(points), per_block)]
    t0 = time.perf_counter()
    runs = [sys_.integrate(model.n_steps, n_columns=b.C, excitation=b.exc, gravity_weights=b.gw,
                           progress=progress and k == 0, dtype=dtype) for k, b in enumerate(blocks)]
    for states in zip(*runs):  # one step of every block in turn
        for b, st in zip(blocks, states):
            b.step(st)
    _unpack_step_sums(acc)
    _rates_from_lagged_sums(acc, sys_.dt, deterministic)
    res = {k: acc[k] for k in ("mean", "var_type", "var_rate", "cov_rate", "mean_rate", "pq_cov",
                               "spectral_moments", "pq_rate_cov", "psd")}
    res["wall_s"] = time.perf_counter() - t0
    res["n_columns"] = sum(b.C for b in blocks)
    return res


def _unpack_step_sums(acc: dict) -> None:
    """The named (..., time) arrays from the time-major sums of pem.kernels.pem_step_sums."""
    o, w = acc.pop("out_sums"), acc.pop("wheel_sums")
    acc["var_type"] += o[:, :, :3].transpose(1, 2, 0)
    acc["spectral_moments"] += o[:, :, 3:5].transpose(1, 2, 0)
    for k, name in enumerate(OUTPUT_SUMS[2:]):
        acc[name] = np.ascontiguousarray(o[:, :, 5 + k].T)
    acc["pq_cov"] += w[..., 0].transpose(1, 2, 0)
    for k, name in enumerate(WHEEL_SUMS[1:]):
        acc[name] = np.ascontiguousarray(w[..., 1 + k].transpose(1, 2, 0))


def _rates_from_lagged_sums(res: dict, dt: float, deterministic: bool) -> None:
    """var_rate, cov_rate, pq_rate_cov (and mean_rate) from the lagged sums of _chunk_stats:
    central differences inside, one-sided differences at the first and last steps."""
    s = res["var_type"].sum(axis=1)  # sum_k y_i^2
    c1, c2 = res["c1"], res["c2"]
    p0 = res["pq_cov"]
    PQm1, PmQ, PQm2, Pm2Q = (res[k] for k in ("PQm1", "Pm1Q", "PQm2", "Pm2Q"))
    n = s.shape[-1] - 1
    vr, cr, pr = res["var_rate"], res["cov_rate"], res["pq_rate_cov"]
    if n >= 2:
        h = 2 * dt
        vr[:, 1:n] = (s[:, 2:] - 2 * c2[:, 2:] + s[:, :-2]) / h**2
        cr[:, 1:n] = (c1[:, 2:] - c1[:, 1:-1]) / h
        pr[:, :, 0, 1:n] = (PmQ[..., 2:] - PQm1[..., 1:-1]) / h  # cov(P, Q')
        pr[:, :, 1, 1:n] = (PQm1[..., 2:] - PmQ[..., 1:-1]) / h  # cov(P', Q)
        pr[:, :, 2, 1:n] = (p0[..., 2:] - PQm2[..., 2:] - Pm2Q[..., 2:] + p0[..., :-2]) / h**2
    if n >= 1:
        for i, j, sign in ((0, 1, 1.0), (n, n, -1.0)):  # forward at the start, backward at the end
            a, b = (i, j) if sign > 0 else (j - 1, j)  # the two steps differenced: b - a
            vr[:, i] = (s[:, b] - 2 * c1[:, j] + s[:, a]) / dt**2
            cr[:, i] = sign * (c1[:, j] - s[:, i]) / dt  # sum y_i (y_b - y_a) / dt
            if sign > 0:
                pr[:, :, 0, i] = (PmQ[..., j] - p0[..., i]) / dt
                pr[:, :, 1, i] = (PQm1[..., j] - p0[..., i]) / dt
            else:
                pr[:, :, 0, i] = (p0[..., i] - PQm1[..., j]) / dt
                pr[:, :, 1, i] = (p0[..., i] - PmQ[..., j]) / dt
            pr[:, :, 2, i] = (p0[..., b] - PQm1[..., j] - PmQ[..., j] + p0[..., a]) / dt**2
    if deterministic:
        m = res["mean"]
        mr = res["mean_rate"]
        if n >= 2:
            mr[:, 1:n] = (m[:, 2:] - m[:, :-2]) / (2 * dt)
        if n >= 1:
            mr[:, 0] = (m[:, 1] - m[:, 0]) / dt
            mr[:, n] = (m[:, n] - m[:, n - 1]) / dt


#: The chunk files' subfolder of a run folder.
CHUNK_FOLDER = "pem_chunks"


@dataclass(frozen=True)
class PEMPlan:
    """A PEM run cut into chunk tasks (:func:`plan_pem`): ``tasks()`` lists the chunks still to
    compute as ``(function, arguments)`` for :func:`pem.parallel.run_tasks` (or any executor), and
    ``combine(results)`` adds their partial sums, with the chunks read back, in chunk order into
    the :class:`PEMResult`.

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
        pts = self.chunks[i]
        return self.folder / CHUNK_FOLDER / f"chunk_{pts[0]:05d}-{pts[-1]:05d}_{self.keys[i][:16]}.npz"

    def tasks(self, progress: bool = False) -> list:
        """One task per chunk still to compute, its result saved to its file (if a run folder is
        given); ``progress``: a step bar in the first of them (serial runs)."""
        todo = self.todo
        return [(runfolder.run_stored, (i, self.chunk_path(i), self.keys[i], _chunk_stats, self.case,
                                        self.chunks[i], i == 0, self.psd_outputs, self.psd_every,
                                        progress and i == todo[0], self.block_columns, self.model))
                for i in todo]

    def combine(self, results) -> PEMResult:
        """The PEM result: the one read back, or the chunks' partial sums added in chunk order
        (``results``: the (chunk, partial sums) pairs of the tasks)."""
        if self.result is not None:
            return self.result
        parts = runfolder.in_order(self.loaded, results, len(self.chunks), "PEM chunks")
        tot = {k: parts[0][k].copy() for k in ("mean", "var_type", "var_rate", "cov_rate", "mean_rate",
                                                "pq_cov", "pq_rate_cov", "spectral_moments")}
        for p in parts[1:]:
            for k in ("var_type", "var_rate", "cov_rate", "pq_cov", "pq_rate_cov", "spectral_moments"):
                tot[k] += p[k]
        outs, times = self.model.outputs, self.model.times
        return PEMResult(
            time=times, names=outs.names, units=outs.units, long_names=outs.long_names,
            mean=tot["mean"], std=np.sqrt(tot["var_type"].sum(axis=1)), std_by_type=np.sqrt(tot["var_type"]),
            std_rate=np.sqrt(tot["var_rate"]), cov_rate=tot["cov_rate"], mean_rate=tot["mean_rate"],
            psd_names=self.psd_outputs, psd=np.concatenate([p["psd"] for p in parts], axis=1),
            psd_time=times[::self.psd_every], pq_cov=tot["pq_cov"], pq_rate_cov=tot["pq_rate_cov"],
            spectral_moments=tot["spectral_moments"], grid=self.grid, speed=self.model.system.speed,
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

    def discard_chunks(self) -> None:
        """Remove the chunk files of this plan, and their folder if that leaves it empty."""
        for i in range(len(self.chunks)):
            runfolder.discard(self.chunk_path(i))
        with contextlib.suppress(OSError):  # left if it holds other files
            (self.folder / CHUNK_FOLDER).rmdir()


def _parse_pem(data: bytes) -> PEMResult:
    """The PEMResult of the bytes of a ``pem.nc``."""
    import xarray as xr  # 0.4 s to import (measured): only where a netCDF file is read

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
    for i, (pts, path) in enumerate(zip(plan.chunks, paths)):
        res = runfolder.load_npz(path, plan.keys[i], f"PEM chunk {i} (points {pts[0]}-{pts[-1]})")
        if res is not None:
            loaded[i] = res
    return loaded


#: With the default split on loky, the parent integrates the first chunk while n_jobs - 1 workers
#: take the others; its chunk is larger by what a worker spends starting and sending its result
#: back (about 1.1 s, some 8 % of a chunk of the paper case's 100 points on 2 cores, measured),
#: so that all end together.
PARENT_SHARE_EXTRA = 0.04


def plan_pem(case: dict, *, chunk_size: int | None = None, n_jobs: int = 1, psd_outputs=None,
             psd_every: int = 1, block_columns: int = BLOCK_COLUMNS, first_share: float | None = None,
             out_dir=None, resume: bool = False) -> PEMPlan:
    """The chunks of a PEM run (arguments as :func:`run_pem`); builds the model once.
    ``first_share``: the first chunk takes this fraction of the grid (rounded up), the rest is
    split by ``chunk_size`` (default: into ``n_jobs - 1`` equal chunks). ``out_dir``: the run
    folder (module docstring), where ``resume`` reads back this plan's verified ``pem.nc`` or
    else its verified chunks."""
    from .model import build_model

    t0 = time.perf_counter()
    if psd_every < 1:
        raise ValueError(f"psd_every = {psd_every}: must be >= 1")
    if block_columns < 1:
        raise ValueError(f"block_columns = {block_columns}: must be >= 1")
    model = build_model(case)
    outs = model.outputs
    grid = frequency_grid(case)
    N = len(grid)
    first = 0
    if first_share is not None:
        if not 0 < first_share <= 1:
            raise ValueError(f"first_share = {first_share}: must be in (0, 1]")
        first = min(int(np.ceil(N * first_share)), N)
    rest = N - first
    if chunk_size is None:
        k = max(n_jobs - (1 if first else 0), 1)
        chunk_size = max(int(np.ceil(rest / k)), 1)
    if chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size}: must be >= 1")
    if psd_outputs is None:
        psd_outputs = [p for p in DEFAULT_PSD_OUTPUTS if p in outs.names]
    unknown = [p for p in psd_outputs if p not in outs.names]
    if unknown:
        raise ValueError(f"psd_outputs: unknown output(s) {unknown}; allowed: {list(outs.names)}")
    chunks = (((np.arange(first),) if first else ())
              + tuple(np.arange(a, min(a + chunk_size, N)) for a in range(first, N, chunk_size)))
    settings = [case_mod.case_hash(case), list(psd_outputs), int(psd_every), int(block_columns), __version__]
    keys = tuple(runfolder.key_of("pem chunk", settings, pts.tolist(), i == 0) for i, pts in enumerate(chunks))
    plan = PEMPlan(case, model, grid, chunks, tuple(psd_outputs), int(psd_every), int(block_columns), t0,
                   keys=keys, key=runfolder.key_of("pem.nc", keys))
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


def run_pem(case: dict, *, chunk_size: int | None = None, n_jobs: int = 1, backend: str = "loky",
            psd_outputs=None, psd_every: int = 1, progress: bool = False,
            block_columns: int = BLOCK_COLUMNS, out_dir=None, resume: bool = False) -> PEMResult:
    """Nonstationary PEM statistics of a validated case (see the module docstring).

    Parameters
    ----------
    case : dict
        A validated case (:func:`pem.case.load_case`).
    chunk_size : int, optional
        Grid points per integration (all three types each); default: all in one pass when
        ``n_jobs == 1``; else on loky a first chunk of N (1/n_jobs + :data:`PARENT_SHARE_EXTRA`)
        points for this process and n_jobs - 1 equal chunks, on dask n_jobs equal chunks.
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
        Columns per block within a chunk (:data:`BLOCK_COLUMNS`; cache use only, results equal
        to round-off).
    out_dir : path, optional
        Run folder: the finished chunks are saved there, then ``pem.nc`` and ``pem_stats.csv``
        (:meth:`PEMPlan.save`); required for ``resume``.
    resume : bool
        Read back this plan's verified ``pem.nc`` from ``out_dir``, or else its verified chunks.
    """
    from .parallel import run_tasks, runs_here

    serial = runs_here(n_jobs, backend)
    here = not serial and backend == "loky"  # this process integrates the first chunk meanwhile
    share = min(1.0, 1.0 / n_jobs + PARENT_SHARE_EXTRA) if here and chunk_size is None else None
    plan = plan_pem(case, chunk_size=chunk_size, n_jobs=n_jobs, psd_outputs=psd_outputs,
                    psd_every=psd_every, block_columns=block_columns, first_share=share,
                    out_dir=out_dir, resume=resume)
    if plan.result is not None:
        return plan.result
    parts = run_tasks(plan.tasks(progress=progress and serial), n_jobs, backend,
                      progress=progress and not serial, desc="PEM chunks", unit="chunk", here_first=here)
    res = plan.combine(parts)
    if plan.folder is not None:
        plan.save(res)
    return res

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
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import case as case_mod
from .system import HarmonicColumns
from .spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES, FrequencyGrid, frequency_grid, track_spectra

__all__ = ["PseudoExcitation", "PEMResult", "run_pem", "DEFAULT_PSD_OUTPUTS"]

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
        grid = FrequencyGrid(np.asarray(f, float), np.asarray(ds["spatial_frequency_weight"].values, float),
                             str(ds.attrs.get("grid_spacing", "log")))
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
def _chunk_stats(case: dict, points: np.ndarray, deterministic: bool, psd_outputs, psd_every: int,
                 progress: bool = False) -> dict:
    """Integrate one chunk of grid points (all three types) and reduce it to partial sums."""
    from .model import build_model

    model = build_model(case)
    sys_, outs = model.system, model.outputs
    grid = frequency_grid(case)
    spectra = track_spectra(case)
    n = grid.n[points]
    amp = np.array([np.sqrt(spectra[r](n) * grid.dn[points]) for r in IRREGULARITY_TYPES])
    exc = PseudoExcitation(np.tile(n, (3, 1)), amp, [CONTACT_COMPONENT[r] for r in IRREGULARITY_TYPES],
                           x_ref=sys_.axle_positions0[0], speed=sys_.speed, deterministic=deterministic)
    C = exc.n_columns
    gw = np.zeros(C)
    if deterministic:
        gw[0] = 1.0
    n_out, n_t = len(outs.names), model.n_steps + 1
    off = exc.offset
    psd_idx = np.array([outs.index(p) for p in psd_outputs], dtype=int)
    ws_P = np.array([[outs.index(f"ws{j + 1}_force_z_left"), outs.index(f"ws{j + 1}_force_z_right")]
                     for j in range(sys_.n_axles)])
    ws_Q = np.array([outs.index(f"ws{j + 1}_force_y") for j in range(sys_.n_axles)])
    dt = sys_.dt
    np_pts = len(points)
    res = {
        "mean": np.zeros((n_out, n_t)), "var_type": np.zeros((n_out, 3, n_t)),
        "var_rate": np.zeros((n_out, n_t)), "cov_rate": np.zeros((n_out, n_t)),
        "mean_rate": np.zeros((n_out, n_t)), "pq_cov": np.zeros((sys_.n_axles, 2, n_t)),
        "spectral_moments": np.zeros((n_out, 2, n_t)),
        "pq_rate_cov": np.zeros((sys_.n_axles, 2, 3, n_t)),
        "psd": np.zeros((len(psd_idx), np_pts, (n_t - 1) // psd_every + 1), dtype=np.float32),
    }
    dw = 2 * np.pi * sys_.speed * grid.dn[points]
    n_ax = sys_.n_axles
    n_pk = 3 * np_pts * 2  # pseudo columns (type-major, then point, then real/imaginary)
    # sum_k over the pseudo columns as one product: per type (3 indicator columns) and the
    # spectral moments sum_k omega_k^m |y~_k|^2, m = 1, 2
    w_col = np.tile(np.repeat(2 * np.pi * sys_.speed * grid.n[points], 2), 3)
    W_sum = np.zeros((n_pk, 5))
    W_sum[np.arange(n_pk), np.arange(n_pk) // (2 * np_pts)] = 1.0
    W_sum[:, 3], W_sum[:, 4] = w_col, w_col**2
    # wheel forces of one wheelset are consecutive outputs [P_L, P_R, Q] (pem.outputs): views
    f0 = int(ws_P[0, 0]) if n_ax else 0
    if n_ax and not np.array_equal(np.stack([ws_P[:, 0], ws_P[:, 1], ws_Q], axis=1),
                                   f0 + np.arange(3 * n_ax).reshape(n_ax, 3)):
        raise AssertionError("wheel-force outputs are not consecutive [P_L, P_R, Q] per wheelset")
    sq = np.empty((n_out, n_pk))

    def forces(A):
        return A[f0:f0 + 3 * n_ax].reshape(n_ax, 3, n_pk)

    def reduce_value(i, Y):
        Yp = Y[:, off:]  # (n_out, n_pk)
        np.multiply(Yp, Yp, out=sq)
        sums = sq @ W_sum
        res["var_type"][:, :, i] = sums[:, :3]
        res["spectral_moments"][:, :, i] = sums[:, 3:]
        if i % psd_every == 0:
            Ps = sq[psd_idx].reshape(len(psd_idx), 3, np_pts, 2)
            res["psd"][:, :, i // psd_every] = Ps.sum(axis=(1, 3)) / dw
        if n_ax:
            F = forces(Yp)
            res["pq_cov"][:, :, i] = np.einsum("jsk,jk->js", F[:, :2], F[:, 2])
        if deterministic:
            res["mean"][:, i] = Y[:, 0]

    def reduce_rate(i, Y, d, h):
        """Rates from the difference d = Y(t + ..) - Y(t - ..) over the time h."""
        P, D = Y[:, off:], d[:, off:]
        res["var_rate"][:, i] = np.einsum("ok,ok->o", D, D) / h**2
        res["cov_rate"][:, i] = np.einsum("ok,ok->o", P, D) / h
        if n_ax:  # cov(P, Q'), cov(P', Q), cov(P', Q') of every wheel
            FP, FD = forces(P), forces(D)
            res["pq_rate_cov"][:, :, 0, i] = np.einsum("jsk,jk->js", FP[:, :2], FD[:, 2]) / h
            res["pq_rate_cov"][:, :, 1, i] = np.einsum("jsk,jk->js", FD[:, :2], FP[:, 2]) / h
            res["pq_rate_cov"][:, :, 2, i] = np.einsum("jsk,jk->js", FD[:, :2], FD[:, 2]) / h**2
        if deterministic:
            res["mean_rate"][:, i] = d[:, 0] / h

    # the last three outputs, for central differences of the pseudo-responses (ring of buffers)
    ring = [np.empty((n_out, C)) for _ in range(3)]
    diff = np.empty((n_out, C))
    t0 = time.perf_counter()
    dtype = np.dtype(case["analysis"]["precision"])
    for st in sys_.integrate(model.n_steps, n_columns=C, excitation=exc, gravity_weights=gw,
                             progress=progress, dtype=dtype):
        i = st.step
        Y = outs.evaluate(st, out=ring[i % 3])
        reduce_value(i, Y)
        if i == 1:
            reduce_rate(0, ring[0], np.subtract(ring[1], ring[0], out=diff), dt)
        elif i >= 2:
            reduce_rate(i - 1, ring[(i - 1) % 3], np.subtract(Y, ring[(i - 2) % 3], out=diff), 2 * dt)
    i = model.n_steps
    if i >= 1:
        reduce_rate(i, ring[i % 3], np.subtract(ring[i % 3], ring[(i - 1) % 3], out=diff), dt)
    res["wall_s"] = time.perf_counter() - t0
    res["n_columns"] = C
    return res


def run_pem(case: dict, *, chunk_size: int | None = None, n_jobs: int = 1, backend: str = "loky",
            psd_outputs=None, psd_every: int = 1, progress: bool = False) -> PEMResult:
    """Nonstationary PEM statistics of a validated case (see the module docstring).

    Parameters
    ----------
    case : dict
        A validated case (:func:`pem.case.load_case`).
    chunk_size : int, optional
        Grid points per integration (all three types each); default: all in one pass when
        ``n_jobs == 1``, else split evenly into ``n_jobs`` chunks.
    n_jobs : int
        Parallel joblib workers for the chunks (one BLAS thread each).
    backend : {"loky", "dask"}
        joblib backend; "dask" needs a running dask.distributed Client.
    psd_outputs : sequence of str, optional
        Outputs whose S(omega, t) is kept (float32); default :data:`DEFAULT_PSD_OUTPUTS` that
        the model has (no bridge outputs on rigid track).
    psd_every : int
        Keep the PSD every ``psd_every`` steps (memory).
    """
    from .model import build_model

    t0 = time.perf_counter()
    model = build_model(case)
    outs = model.outputs
    grid = frequency_grid(case)
    N = len(grid)
    if chunk_size is None:
        chunk_size = N if n_jobs <= 1 else int(np.ceil(N / n_jobs))
    if chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size}: must be >= 1")
    if psd_every < 1:
        raise ValueError(f"psd_every = {psd_every}: must be >= 1")
    if psd_outputs is None:
        psd_outputs = [p for p in DEFAULT_PSD_OUTPUTS if p in outs.names]
    unknown = [p for p in psd_outputs if p not in outs.names]
    if unknown:
        raise ValueError(f"psd_outputs: unknown output(s) {unknown}; allowed: {list(outs.names)}")
    chunks = [np.arange(a, min(a + chunk_size, N)) for a in range(0, N, chunk_size)]
    tasks = [(case, pts, i == 0, tuple(psd_outputs), psd_every) for i, pts in enumerate(chunks)]
    if n_jobs <= 1 and backend == "loky":
        parts = [_chunk_stats(*t, progress=progress) for t in tasks]
    else:
        from joblib import Parallel, delayed, parallel_config

        # parallel_config registers joblib's external "dask" backend on first use
        with parallel_config(backend=backend, n_jobs=n_jobs):
            results = Parallel(return_as="generator")(delayed(_chunk_stats)(*t) for t in tasks)
            if progress:
                from tqdm.auto import tqdm

                results = tqdm(results, total=len(tasks), desc="PEM chunks", unit="chunk", delay=2.0)
            parts = list(results)
    # add partial sums in chunk order (independent of n_jobs)
    tot = {k: parts[0][k].copy() for k in ("mean", "var_type", "var_rate", "cov_rate", "mean_rate", "pq_cov",
                                            "pq_rate_cov", "spectral_moments")}
    for p in parts[1:]:
        for k in ("var_type", "var_rate", "cov_rate", "pq_cov", "pq_rate_cov", "spectral_moments"):
            tot[k] += p[k]
    psd = np.concatenate([p["psd"] for p in parts], axis=1)
    var = tot["var_type"].sum(axis=1)
    std = np.sqrt(var)
    std_rate = np.sqrt(tot["var_rate"])
    times = model.times
    res = PEMResult(
        time=times, names=outs.names, units=outs.units, long_names=outs.long_names,
        mean=tot["mean"], std=std, std_by_type=np.sqrt(tot["var_type"]), std_rate=std_rate,
        cov_rate=tot["cov_rate"], mean_rate=tot["mean_rate"], psd_names=tuple(psd_outputs), psd=psd,
        psd_time=times[::psd_every], pq_cov=tot["pq_cov"], pq_rate_cov=tot["pq_rate_cov"],
        spectral_moments=tot["spectral_moments"], grid=grid,
        speed=model.system.speed,
        case=case,
        timings={"wall_s": round(time.perf_counter() - t0, 3),
                 "integration_s": [round(p["wall_s"], 3) for p in parts],
                 "columns": [p["n_columns"] for p in parts]},
    )
    return res

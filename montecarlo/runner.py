"""Parallel Monte Carlo runner: batches of HSM samples as columns of one integration.

Zhang et al. (2021), Section 3 (validation by Monte Carlo simulation). Every sample is a full
run: the train's weight plus one irregularity sample (:mod:`montecarlo.hsm`), on the PEM's
frequency grid by default, so that MC and PEM differ by sampling error only.

Batches and reproducibility
---------------------------
Sample k always draws from ``SeedSequence(seed, spawn_key=(k,))``. A batch is a run of
consecutive samples solved as columns of one time-stepping pass in slabs of :data:`BLOCK` (16)
columns (:mod:`pem.system`), padded with empty columns to whole slabs, so that every sample's
arithmetic is the same whatever the batch it is in: every product and pass of the integration
and of the excitation runs on whole slabs of one shape. Statistics across samples are reduced
per slab, i.e. in blocks of :data:`BLOCK` consecutive samples (mean and sum of squared
deviations, in a fixed order: :func:`pem.kernels.slab_moments`), and blocks are combined in
sample order (Chan et al. 1979), so results are identical -- to the bit -- for any ``n_jobs``,
any batch size (a multiple of the block; other sizes are rounded up) and either backend.

Output folder
-------------
``manifest.json`` (case hash, seed, samples, batch size, code version), then one
``batch_NNNNN.npz`` per finished batch, written atomically with its checksum record
(:mod:`pem.runfolder`, key: the manifest and the code): per-block statistics, per-sample extremes
(max and min of every output) and float32 time histories of the history outputs. With ``resume``
a batch whose file verifies is read, not recomputed; a batch missing, truncated or corrupt is
recomputed, one line on stderr each.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pem import __version__
from pem import case as case_mod
from pem import runfolder
from pem.io import atomic_write_text, ensure_dir, write_csv
from pem.kernels import slab_moments
from pem.model import Model, build_model
from pem.outputs import stats_dataframe
from pem.parallel import run_tasks
from pem.results import Result, case_attrs, case_of
from pem.spectra import frequency_grid, track_spectra

from .excitation import SampleColumns
from .hsm import HarmonicSuperposition

__all__ = ["BLOCK", "MCResult", "MCPlan", "plan_mc", "run_mc", "save_mc", "DEFAULT_HISTORY_OUTPUTS"]

BLOCK = 16

#: Outputs whose time histories are kept per sample (float32).
DEFAULT_HISTORY_OUTPUTS = (
    "bridge_disp_z", "bridge_disp_y", "bridge_rot_x", "bridge_acc_z", "bridge_acc_y", "bridge_acc_rx",
    "bridge_deck_acc_z", "car1_acc_z", "car1_acc_y", "car1_acc_rx", "ws1_force_z_left", "ws1_force_z_right",
    "ws1_force_y",
)


@dataclass
class MCResult(Result):
    """Monte Carlo statistics: mean and std across samples (n_outputs, n_time), SI units, of
    the validated ``case`` (:class:`pem.results.Result`)."""

    time: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]
    n_samples: int
    seed: int
    mean: np.ndarray
    std: np.ndarray
    extremes: np.ndarray  # (n_samples, n_outputs, 2): max, min over time
    history_names: tuple[str, ...]
    histories: np.ndarray  # (n_samples, n_history, n_time) float32
    timings: dict = field(default_factory=dict)
    case: dict = field(repr=False, default_factory=dict)

    kind = "mc"

    def to_dataframe(self):
        """Columns ``time``, then ``<output>_mean`` and ``<output>_std``."""

        return stats_dataframe(self.time, self.names, self.mean, self.std)

    def to_dataset(self):
        """xarray Dataset: mean and std (output, time), per-sample extremes and histories."""
        # a slow import, kept off the command line's start-up and error path
        import xarray as xr

        return xr.Dataset(
            {
                "mean": (("output", "time"), self.mean, {"long_name": "mean across samples"}),
                "std": (("output", "time"), self.std,
                        {"long_name": "standard deviation across samples (n - 1)"}),
                "extremes": (("sample", "output", "extreme"), self.extremes,
                             {"long_name": "maximum and minimum over time of each sample"}),
                "history": (("sample", "history_output", "time"), self.histories,
                            {"long_name": "time histories (float32)"}),
            },
            coords={
                "time": ("time", self.time, {"units": "s"}),
                "output": ("output", list(self.names)),
                "output_units": ("output", list(self.units)),
                "history_output": ("history_output", list(self.history_names)),
                "sample": ("sample", np.arange(self.n_samples)),
                "extreme": ("extreme", ["max", "min"]),
            },
            attrs={"title": "pemvbi Monte Carlo statistics", "seed": self.seed, "n_samples": self.n_samples,
                   **case_attrs(self.kind, self.case), "timings_s": str(self.timings)},
        )

    @classmethod
    def from_dataset(cls, ds) -> "MCResult":
        """The result back from :meth:`to_dataset` (e.g. ``xarray.open_dataset("mc.nc")``)."""
        arr = lambda k: np.asarray(ds[k].values)
        return cls(time=arr("time"), names=tuple(str(x) for x in ds["output"].values),
                   units=tuple(str(x) for x in ds["output_units"].values),
                   n_samples=int(ds.attrs["n_samples"]), seed=int(ds.attrs["seed"]), mean=arr("mean"),
                   std=arr("std"), extremes=arr("extremes"),
                   history_names=tuple(str(x) for x in ds["history_output"].values),
                   histories=arr("history"), timings={"loaded": True}, case=case_of(ds))


def _fold(state, blocks):
    """Chan's combination of (n, mean, M2) blocks, in order, into ``state`` (the (n, mean, M2)
    of the blocks before them, updated in place; None before the first block, which is copied)."""
    for nb, mb, m2b in blocks:
        if state is None:
            state = (nb, mb.copy(), m2b.copy())
            continue
        n, mean, m2 = state
        tot = n + nb
        delta = mb - mean
        mean += delta * (nb / tot)
        m2 += m2b + delta**2 * (n * nb / tot)
        state = (tot, mean, m2)
    return state


def _run_batch(case: dict, seed: int, first: int, count: int, history_outputs, random_offsets: bool,
               model=None):
    """Samples first .. first + count - 1 as columns of one integration, in slabs of
    :data:`BLOCK` (``model``: the case's built model, passed on by the parent so that workers do
    not rebuild the bridge's modes)."""
    if model is None:
        model = build_model(case)
    sys_, outs = model.system, model.outputs
    gen = HarmonicSuperposition(frequency_grid(case), track_spectra(case), random_offsets=random_offsets)
    samples = [gen.sample(seed, k) for k in range(first, first + count)]
    n_blocks = -(-count // BLOCK)
    C = n_blocks * BLOCK
    dtype = np.dtype(case["analysis"]["precision"])
    exc = SampleColumns(samples, sys_.axle_positions0, sys_.speed, n_columns=C, dt=sys_.dt, dtype=dtype,
                        slab_width=BLOCK)
    gw = np.zeros(C)
    gw[:count] = 1.0  # every sample carries the train's weight; padding columns stay at rest
    hist_idx = np.array([outs.index(h) for h in history_outputs], dtype=int)
    n_t = model.n_steps + 1
    n_out = len(outs.names)
    block_n = np.array([min(BLOCK, count - b * BLOCK) for b in range(n_blocks)])
    # filled a step at a time: np.full touches the pages now, in order (cheaper than page faults
    # spread over the steps)
    block_mean = np.full((n_blocks, n_out, n_t), 0.0)
    block_m2 = np.full((n_blocks, n_out, n_t), 0.0)
    hi = np.full((count, n_out), -np.inf)
    lo = np.full((count, n_out), np.inf)
    hist = np.full((count, len(hist_idx), n_t), 0.0, dtype=np.float32)
    Y = np.empty((n_blocks, n_out, BLOCK))
    mean, m2 = np.empty((n_blocks, n_out)), np.empty((n_blocks, n_out))
    stream = outs.stream()
    t0 = time.perf_counter()
    for st in sys_.integrate(model.n_steps, n_columns=C, slab_width=BLOCK, excitation=exc, gravity_weights=gw,
                             dtype=dtype):
        stream.evaluate_slabs(st, out=Y)
        i = st.step
        slab_moments(Y, block_n, mean, m2)  # per block of samples, in a fixed order
        block_mean[:, :, i] = mean
        block_m2[:, :, i] = m2
        per_sample = Y.transpose(0, 2, 1).reshape(C, n_out)[:count]
        np.maximum(hi, per_sample, out=hi)
        np.minimum(lo, per_sample, out=lo)
        hist[:, :, i] = per_sample[:, hist_idx]
    return {
        "first": first, "count": count, "block_n": block_n,
        "block_mean": block_mean, "block_m2": block_m2,
        "extremes": np.stack([hi, lo], axis=-1), "histories": hist,
        "wall_s": np.array(time.perf_counter() - t0),
    }


@dataclass(frozen=True)
class MCPlan:
    """A Monte Carlo run cut into batch tasks (:func:`plan_mc`): ``tasks()`` lists the batches
    still to compute as ``(function, arguments)`` for :func:`pem.parallel.run_tasks`;
    ``combine(results)`` reduces them, with the batches read back on resume, into the
    :class:`MCResult`. ``loaded``: the finished batches found in the output folder and verified;
    ``key``: their record key (:mod:`pem.runfolder`), None without an output folder."""

    case: dict
    model: object
    n_samples: int
    seed: int
    history_outputs: tuple
    random_offsets: bool
    starts: tuple
    todo: tuple  # (batch, first sample, count, path or None) still to compute
    loaded: dict
    started: float
    key: str | None = None

    def tasks(self) -> list:
        """One task per batch still to compute: the batch, written with its record to its file."""
        return [(runfolder.run_stored, (b, path, self.key, _run_batch, self.case, self.seed, first, count,
                                        self.history_outputs, self.random_offsets, self.model))
                for b, first, count, path in self.todo]

    def combine(self, results) -> MCResult:
        """The statistics over every sample; ``results``: the (batch, result) pairs of the tasks,
        any iterable, taken one at a time. The batches are folded in in their order as they come
        (a batch that comes before those ahead of it waits for them), and each one's per-block
        moments are let go once folded, so that the combination holds the running moments and
        the batches not yet folded; the batches read back are left as they are. A batch that
        comes twice is refused (ValueError)."""
        pending = {b: dict(p) for b, p in self.loaded.items()}
        results = iter(results)
        state, parts = None, []
        for b in range(len(self.starts)):
            while b not in pending:
                got = next(results, None)
                if got is None:
                    missing = [k for k in range(b, len(self.starts)) if k not in pending]
                    raise ValueError(f"Monte Carlo batches {missing} have no result")
                if got[0] < b or got[0] in pending:
                    raise ValueError(f"Monte Carlo batch {got[0]} came twice")
                pending[got[0]] = got[1]
            p = pending.pop(b)
            means, m2s = p.pop("block_mean"), p.pop("block_m2")
            state = _fold(state, [(int(n), means[i], m2s[i]) for i, n in enumerate(p["block_n"])])
            del means, m2s
            parts.append(p)
        n, mean, m2 = state
        std = np.sqrt(m2 / (n - 1)) if n > 1 else np.zeros_like(mean)
        outs = self.model.outputs
        return MCResult(
            time=self.model.times, names=outs.names, units=outs.units, n_samples=self.n_samples,
            seed=self.seed, mean=mean, std=std,
            extremes=np.concatenate([p["extremes"] for p in parts]),
            history_names=self.history_outputs,
            histories=np.concatenate([p["histories"] for p in parts]),
            timings={"wall_s": round(time.perf_counter() - self.started, 3), "batches": len(self.starts),
                     "computed": len(self.todo)},
            case=self.case,
        )


def plan_mc(case: dict | Model, n_samples: int, seed: int = 0, *, batch_size: int | None = None, n_jobs: int = 1,
            out_dir=None, resume: bool = False, history_outputs=None,
            random_offsets: bool = False, model=None) -> MCPlan:
    """The batches of a Monte Carlo run (arguments as :func:`run_mc`): writes the manifest and
    reads the finished batches back on resume. ``model``: ``build_model(case)`` if already built
    (the report shares the PEM's); ``case`` may be the built model itself."""
    if isinstance(case, Model):
        case, model = case.case, case
    t0 = time.perf_counter()
    if n_samples < 1:
        raise ValueError(f"n_samples = {n_samples}: must be >= 1")
    if batch_size is None:
        batch_size = min(256, -(-n_samples // max(1, n_jobs)))
    if batch_size < 1:
        raise ValueError(f"batch_size = {batch_size}: must be >= 1")
    batch_size = -(-batch_size // BLOCK) * BLOCK
    if model is None:
        model = build_model(case)
    outs = model.outputs
    if history_outputs is None:
        history_outputs = [h for h in DEFAULT_HISTORY_OUTPUTS if h in outs.names]
    unknown = [h for h in history_outputs if h not in outs.names]
    if unknown:
        raise ValueError(f"history_outputs: unknown output(s) {unknown}")
    manifest = {"case_hash": case_mod.case_hash(case), "seed": int(seed), "n_samples": int(n_samples),
                "batch_size": int(batch_size), "random_offsets": bool(random_offsets),
                "history_outputs": list(history_outputs), "code_version": __version__}
    out = key = None
    if out_dir is not None:
        out = Path(ensure_dir(out_dir))
        mpath = out / "manifest.json"
        if resume and mpath.exists():
            old = _read_manifest(mpath)
            if old is not None and old != manifest:
                diff = sorted(k for k in manifest if old.get(k) != manifest[k])
                raise case_mod.ParameterError([("resume", None)], f"{out} holds another run (differs in {', '.join(diff)})")
        atomic_write_text(mpath, json.dumps(manifest, indent=2) + "\n")
        key = runfolder.key_of("mc batch", manifest)
    elif resume:
        raise ValueError("resume needs out_dir")
    starts = tuple(range(0, n_samples, batch_size))
    todo, loaded = [], {}
    for b, first in enumerate(starts):
        count = min(batch_size, n_samples - first)
        path = out / f"batch_{b:05d}.npz" if out is not None else None
        res = runfolder.load_npz(path, key, f"batch {b}") if resume and path is not None else None
        if res is not None:
            loaded[b] = res
        else:
            todo.append((b, first, count, path))
    return MCPlan(case, model, int(n_samples), int(seed), tuple(history_outputs), bool(random_offsets),
                  starts, tuple(todo), loaded, t0, key)


def _read_manifest(path: Path) -> dict | None:
    """The manifest at `path`, or None (said on stderr) if it does not parse: the batches' records
    still name the run they belong to."""
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        runfolder.notice(f"{path}: unreadable ({type(exc).__name__}), written again")
        return None
    return manifest if isinstance(manifest, dict) else None


def run_mc(case: dict | Model, n_samples: int, seed: int = 0, *, batch_size: int | None = None, n_jobs: int = 1,
           backend: str = "loky", out_dir=None, resume: bool = False,
           history_outputs=None, random_offsets: bool = False, progress: bool = False) -> MCResult:
    """Monte Carlo statistics of a validated case over ``n_samples`` HSM samples.

    Parameters
    ----------
    case : dict or Model
        A validated case (:func:`pem.case.load_case`), or its built model
        (:func:`pem.model.build_model`), which is then not built again.
    n_samples : int
        Number of samples; sample k draws from ``SeedSequence(seed, spawn_key=(k,))``.
    seed : int
        Root seed of the samples.
    batch_size : int, optional
        Samples per integration (rounded up to a multiple of :data:`BLOCK`; default: the samples
        split evenly over the jobs, at most 256).
    n_jobs, backend
        joblib workers and backend ("loky" or "dask" with a running dask.distributed Client).
    out_dir : path, optional
        Folder for the manifest and the batch files (atomic); required for ``resume``.
    resume : bool
        Read finished batches from ``out_dir`` instead of recomputing them.
    """
    plan = plan_mc(case, n_samples, seed, batch_size=batch_size, n_jobs=n_jobs, out_dir=out_dir,
                   resume=resume, history_outputs=history_outputs, random_offsets=random_offsets)
    return plan.combine(run_tasks(plan.tasks(), n_jobs, backend, progress=progress,
                                  desc="MC batches", unit="batch"))


def save_mc(res: MCResult, folder) -> None:
    """``folder/mc_stats.csv`` (``time``, ``<output>_mean``, ``<output>_std``) and ``folder/mc.nc``
    (:meth:`MCResult.to_dataset`) with its checksum record (:mod:`pem.runfolder`)."""
    folder = Path(folder)
    df = res.to_dataframe()
    write_csv(folder / "mc_stats.csv", {c: df[c].to_numpy() for c in df.columns})
    runfolder.save_netcdf(folder / "mc.nc", res.to_dataset(),
                          runfolder.key_of("mc.nc", case_mod.case_hash(res.case), res.seed, res.n_samples))

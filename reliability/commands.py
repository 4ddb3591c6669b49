"""The commands of the command line (:mod:`reliability.cli`): each takes a validated case and an
output folder, and writes its files atomically (:mod:`pem.io`). SI units in every file.

With ``backend="dask"`` a command runs on the dask.distributed cluster at ``scheduler``, else
on the one that dask's configuration names (``DASK_SCHEDULER_ADDRESS``), else on a local
cluster of ``n_jobs`` workers (:func:`pem.parallel.dask_client`).
"""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path

import numpy as np

from montecarlo.hsm import HarmonicSuperposition
from montecarlo.runner import run_mc, save_mc
from pem import case as case_mod
from pem import runfolder
from pem.bridges.modal_file import write_modal_file
from pem.bridges.opensees import modal_file_from_script
from pem.io import ensure_dir, write_csv
from pem.model import build_model, case_bridge, case_vehicle_units, run_deterministic as _run_deterministic
from pem.parallel import dask_client
from pem.pseudo_excitation import run_pem
from pem.spectra import frequency_grid, track_spectra
from pem.vehicle import vehicle_modes
from pem.viaduct import Viaduct

from .report import Report, run_report
from .sweep import run_sweep

__all__ = ["run_modes", "run_bridge_export", "run_bridge_from_opensees", "run_deterministic", "modes_table", "run_pem_command", "run_irregularity",
           "run_mc_command", "run_report_command", "run_sweep_command"]


def _cluster(backend: str, scheduler: str | None, n_jobs: int):
    """The dask client of a command on ``backend="dask"``; nothing to open on loky."""
    return dask_client(scheduler, n_workers=n_jobs) if backend == "dask" else nullcontext()


def modes_table(case: dict) -> tuple[np.ndarray, list[str]]:
    """Natural frequencies (Hz) and descriptions: bridge modes kept by the modal reduction,
    then the modes of one car of each vehicle type on rigid track."""
    freqs, desc = [], []
    bm = case_bridge(case)
    if bm is not None:
        freqs.extend(bm.frequencies_hz)
        desc.extend(f"bridge: {d}" for d in bm.descriptions)
    types = case_vehicle_units(case)
    for k, (t, unit) in enumerate(types, 1):
        f, d = vehicle_modes(unit)
        freqs.extend(f)
        of = f"vehicle type {k} ({t.name})" if "vehicles" in case["train"] else "vehicle"
        desc.extend(f"{of}: {x}" for x in d)
    return np.asarray(freqs), desc


def run_modes(case: dict, out_dir) -> None:
    """Write ``out_dir/modes.csv``: mode, frequency_hz, description."""
    out = ensure_dir(out_dir)
    f, d = modes_table(case)
    write_csv(Path(out) / "modes.csv",
              {"mode": np.arange(1, len(f) + 1), "frequency_hz": f, "description": np.array(d, dtype=object)})


def run_bridge_export(case: dict, out_dir) -> Path:
    """Write ``out_dir/bridge_modes.nc``, the modal file (:mod:`pem.bridges.modal_file`) of the
    case's bridge: its modes below ``bridge.mode_cutoff`` at the deck's stations, named by the
    case, with the case's hash as its source hash. Returns the file's path."""
    bridge = case_bridge(case)
    if bridge is None:
        raise case_mod.CaseError("bridge.rigid = true: there is no bridge to export")
    if isinstance(bridge, Viaduct):
        raise case_mod.CaseError(f"bridge.window_spans = {case['bridge']['window_spans']}: a viaduct's moving window "
                                 f"is no modal file; 0 exports the model of every span (at most "
                                 f"{case_mod.FULL_MODEL_SPANS} spans)")
    source = ("pemvbi finite-element bridge" if case["bridge"]["source"] == "fe"
              else f"modal file {case['bridge']['modal_file']}")
    return write_modal_file(Path(ensure_dir(out_dir)) / "bridge_modes.nc", bridge,
                            name=f"{case_mod.bridge_length(case):g} m, {case['bridge']['n_spans']} spans",
                            source=source, source_hash=case_mod.case_hash(case))


def run_bridge_from_opensees(script, out_dir, **options) -> Path:
    """Write ``out_dir/bridge_modes.nc``, the modal file of the OpenSeesPy model that ``script``
    builds (:func:`pem.bridges.opensees.modal_file_from_script` with ``options``). Returns the
    file's path."""
    return modal_file_from_script(script, Path(ensure_dir(out_dir)) / "bridge_modes.nc", **options)


def run_deterministic(case: dict, out_dir) -> None:
    """One time history on smooth track: ``deterministic.csv`` (time, then every named output)
    and ``deterministic.nc`` (:class:`pem.model.DeterministicResult`: the outputs, the vehicle's
    and the bridge's coordinates, the case; ``DeterministicResult.load`` reads it back)."""
    out = Path(ensure_dir(out_dir))
    res = _run_deterministic(build_model(case), progress=True)
    df = res.to_dataframe()
    write_csv(out / "deterministic.csv", {c: df[c].to_numpy() for c in df.columns})
    res.save(out / "deterministic.nc")


def run_pem_command(case: dict, out_dir, *, n_jobs: int = 1, chunk_size=None, psd_every: int = 1,
                    backend: str = "loky", resume: bool = False, error_estimate: bool = False,
                    scheduler: str | None = None) -> None:
    """Nonstationary PEM in the run folder ``out_dir`` (locked, :mod:`pem.runfolder`): the chunk
    files while it runs, then ``pem.nc`` (xarray Dataset, h5netcdf) and ``pem_stats.csv``
    (``time``, then ``<output>_mean`` and ``<output>_std``). ``resume``: keep the verified
    ``pem.nc`` or chunks of the same plan. ``error_estimate``: also the discretisation error
    estimate (:mod:`pem.discretisation`) in ``pem.nc``. ``scheduler``: the address of a running
    dask.distributed cluster (backend "dask"; default a local one of ``n_jobs`` workers)."""
    with runfolder.locked(out_dir, "pem") as out, _cluster(backend, scheduler, n_jobs):
        run_pem(case, chunk_size=chunk_size, n_jobs=n_jobs, psd_every=psd_every, progress=True, out_dir=out,
                resume=resume, error_estimate=error_estimate, backend=backend)


def run_irregularity(case: dict, out_dir, *, length: float, seed: int = 0, index: int = 0,
                     dx: float | None = None) -> None:
    """``irregularity.csv``: columns x, profile, alignment, cross_level (m), one HSM sample on the
    case's frequency grid (:mod:`montecarlo.hsm`); cross-level is the rails' height difference."""
    out = Path(ensure_dir(out_dir))
    dx = float(dx) if dx else float(case["track"]["wavelength_min"]) / 20
    n_points = int(np.floor(length / dx)) + 1
    if n_points > 20_000_000:
        raise case_mod.ParameterError([("length", f"{length:g} m"), ("dx", f"{dx:g} m")],
                                      f"{n_points} points; allowed at most 20,000,000")
    x = dx * np.arange(n_points)
    gen = HarmonicSuperposition(frequency_grid(case), track_spectra(case, roll=False))
    sample = gen.sample(seed, index)
    r = np.concatenate([sample(x[i:i + 20000]) for i in range(0, n_points, 20000)], axis=1)
    write_csv(out / "irregularity.csv",
              {"x": x, "profile": r[0], "alignment": r[2], "cross_level": r[1]})


def run_mc_command(case: dict, out_dir, *, n_samples: int, seed: int = 0, n_jobs: int = 1,
                   batch_size=None, resume: bool = False, backend: str = "loky", scheduler=None,
                   random_offsets: bool = False) -> None:
    """Monte Carlo in the run folder ``out_dir`` (locked, :mod:`pem.runfolder`): batch files and
    manifest, ``mc_stats.csv`` (``time``, ``<output>_mean``, ``<output>_std``) and ``mc.nc``
    (statistics, per-sample extremes and histories)."""
    with runfolder.locked(out_dir, "mc") as out, _cluster(backend, scheduler, n_jobs):
        res = run_mc(case, n_samples, seed, batch_size=batch_size, n_jobs=n_jobs, out_dir=out, resume=resume,
                     random_offsets=random_offsets, progress=True, backend=backend)
        save_mc(res, out)


def run_report_command(case: dict, out_dir, speeds_kmh, *, n_samples: int = 100, seed: int = 0,
                       n_jobs: int = 1, resume: bool = False, case_name: str = "", sweep_speeds=None,
                       error_estimate: bool = False, backend: str = "loky", scheduler=None) -> Report:
    """The report (:func:`reliability.report.run_report`) in ``out_dir``: PEM and Monte Carlo at
    each speed (km/h), ``index.html`` and its tables."""
    with _cluster(backend, scheduler, n_jobs):
        return run_report(case, speeds_kmh, out_dir, n_samples=n_samples, seed=seed, n_jobs=n_jobs,
                          resume=resume, case_name=case_name, sweep_speeds=sweep_speeds,
                          error_estimate=error_estimate, backend=backend)


def run_sweep_command(case: dict, out_dir, speeds_kmh, *, n_jobs: int = 1, resume: bool = False,
                      backend: str = "loky", scheduler=None) -> None:
    """The speed sweep (:func:`reliability.sweep.run_sweep`) in ``out_dir``."""
    with _cluster(backend, scheduler, n_jobs):
        run_sweep(case, speeds_kmh, out_dir, n_jobs=n_jobs, resume=resume, backend=backend)

"""Speed sweep: the PEM at many speeds, and the running-safety answers against speed.

For each speed the nonstationary PEM runs (:func:`pem.pseudo_excitation.run_pem`) and is reduced
to, per factor (:mod:`reliability.crossings`): the largest pointwise probability of exceeding the
limit, the first-passage probability over the crossing (Poisson; Rice's rate) and the extreme
value not exceeded with probability 99.85 %, each the largest over wheelsets (cars; for the deck
acceleration, spans).

Speeds run in parallel as joblib tasks (loky or dask), one PEM per task; each finished speed is
written atomically to ``DIR/v<kmh>/pem.nc`` (with its checksum record, after its PEM chunk files,
:mod:`pem.pseudo_excitation`) and ``first_passage.csv``. ``DIR`` is a run folder
(:mod:`pem.runfolder`), locked for the sweep; ``resume`` keeps the speeds whose ``pem.nc`` (or
chunks) of the same PEM plan verify. ``DIR/sweep.csv`` (speed in m/s, factor,
wheelset, car, span, side, limit, pointwise_max, first_passage, extreme_value, extreme_probability),
``DIR/sweep.png`` and ``DIR/index.html`` summarise (the page in engineering units,
:mod:`reliability.units`); resonance speeds v = f d / i of the first vertical span frequency f
and each distinct car length d of the consist (i = 1, 2, ...) are marked.
"""

from __future__ import annotations

import html
import time
from pathlib import Path

import pandas as pd

from pem import case as case_mod
from pem import runfolder
from pem.io import atomic_write_text, ensure_dir
from pem.model import case_bridge
from pem.parallel import run_tasks
from pem.pseudo_excitation import plan_pem

from . import plots
from .crossings import first_passage_table
from .html import html_table, page
from .speeds import case_at_speed, parse_speeds, speed_folder
from .units import shown_by_factor

__all__ = ["car_lengths", "first_vertical_frequency", "resonance_speeds", "run_sweep", "sweep_speed"]


def first_vertical_frequency(case: dict) -> float:
    """The first vertical span frequency, Hz: the bridge's first mode of class span_vertical (of
    the built-in model, or of a modal file that classifies its modes), else the case's target
    ``bridge.vertical_frequency``."""
    bridge = case_bridge(case)
    idx = bridge.modes_of_class("span_vertical")
    if len(idx):
        return float(bridge.frequencies_hz[idx[0]])
    return float(case["bridge"]["vertical_frequency"])


def car_lengths(case: dict) -> list[float]:
    """The distinct car lengths of the consist (m), in order from the front
    (:func:`pem.case.vehicle_types`)."""
    return list(dict.fromkeys(t.car_length for t in case_mod.vehicle_types(case)))


def resonance_speeds(case: dict, speeds_kmh) -> list[tuple[int, float, float]]:
    """(i, v in km/h, d in m) with v = f d / i inside the range of ``speeds_kmh``, fastest first
    (f: first vertical span frequency; d: each distinct car length of the consist,
    :func:`car_lengths`: the cars of one length load the span every d / v)."""
    if case["bridge"]["rigid"]:
        return []
    f = first_vertical_frequency(case)
    lo, hi = min(speeds_kmh), max(speeds_kmh)
    out = []
    for d in car_lengths(case):
        for i in range(1, 100):
            v = 3.6 * f * d / i
            if v < lo:
                break
            if v <= hi:
                out.append((i, v, d))
    return sorted(out, key=lambda r: -r[1])


def sweep_speed(case: dict, folder, resume: bool = False) -> pd.DataFrame:
    """PEM at the case's speed in the run folder ``folder`` (chunk files, then ``pem.nc``; no PSD,
    no statistics CSV); returns its first-passage table."""
    folder = Path(ensure_dir(folder))
    plan = plan_pem(case, psd_outputs=[], out_dir=folder, resume=resume)
    pem = plan.combine(run_tasks(plan.tasks()))
    if plan.result is None:
        plan.save(pem, stats=False)
    table = first_passage_table(pem, case)
    table.insert(0, "speed", pem.speed)
    atomic_write_text(folder / "first_passage.csv", table.to_csv(index=False))
    return table


def run_sweep(case: dict, speeds_kmh, out_dir, *, n_jobs: int = 1, backend: str = "loky",
              resume: bool = False, progress: bool = True) -> pd.DataFrame:
    """Run the sweep (module docstring) in the run folder ``out_dir``, locked for the run; returns
    the summary table (scope "max" rows)."""
    speeds_kmh = parse_speeds(speeds_kmh)
    if not speeds_kmh:
        raise case_mod.ParameterError([("speeds_kmh", "[]")], "give at least one speed (km/h)")
    cases = [case_at_speed(case, v) for v in speeds_kmh]
    with runfolder.locked(out_dir, "sweep") as out:
        return _run_sweep(case, cases, speeds_kmh, out, n_jobs, backend, resume, progress)


def _run_sweep(case, cases, speeds_kmh, out: Path, n_jobs, backend, resume, progress) -> pd.DataFrame:
    """:func:`run_sweep` in the locked run folder ``out``, the speeds' cases validated."""
    t0 = time.perf_counter()
    tasks = [(sweep_speed, (c, out / speed_folder(v), resume)) for v, c in zip(speeds_kmh, cases)]
    results = run_tasks(tasks, n_jobs, backend, progress=progress, desc="sweep speeds", unit="speed")
    tables = list(results)
    full = pd.concat(tables, ignore_index=True)
    summary = full[full["scope"] == "max"].drop(columns="scope").reset_index(drop=True)
    atomic_write_text(out / "sweep.csv", summary.to_csv(index=False))
    atomic_write_text(out / "sweep_all.csv", full.to_csv(index=False))
    wall = time.perf_counter() - t0
    res = resonance_speeds(case, speeds_kmh)
    plots.save_figure(plots.plot_sweep(summary, res), out / "sweep.png")
    _write_html(out, summary, res, case, speeds_kmh, wall)
    return summary


def _write_html(out: Path, summary: pd.DataFrame, res, case, speeds_kmh, wall) -> None:
    df = shown_by_factor(summary, ["limit", "extreme_value"])
    lengths = car_lengths(case)
    several = len(lengths) > 1
    f_text = "none: rigid track" if case["bridge"]["rigid"] else f"{first_vertical_frequency(case):.4g} Hz"
    res_txt = ", ".join(f"{v:.1f} km/h (i = {i}" + (f", d = {d:g} m)" if several else ")")
                        for i, v, d in res) or "none in the range"
    body = ("<h1>Speed sweep</h1>"
            f"<p>{len(speeds_kmh)} speeds, {min(speeds_kmh):g}-{max(speeds_kmh):g} km/h, case hash "
            f"{case_mod.case_hash(case)}, limits {html.escape(case['limits']['name'])}, "
            f"{wall:.1f} s. Resonance speeds v = f d / i (f = {f_text}, the first vertical span mode; "
            f"d = {', '.join(f'{d:g}' for d in lengths)} m"
            + (", the consist's car lengths" if several else "") + f"): {res_txt}.</p>"
            "<p>Per factor, the largest over wheelsets (cars, spans): pointwise exceedance probability, first-passage "
            "probability over the crossing (Rice, Poisson) and the 99.85 % extreme value; all rows in "
            "<a href='sweep_all.csv'>sweep_all.csv</a>, this table in <a href='sweep.csv'>sweep.csv</a>.</p>"
            "<figure><img src='sweep.png' alt='sweep'></figure>"
            + html_table(df))
    atomic_write_text(out / "index.html", page("pemvbi speed sweep", body))

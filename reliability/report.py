"""The comparison and reliability report: PEM and Monte Carlo at several speeds.

:func:`run_report` runs, for each speed, the nonstationary PEM (:func:`pem.pseudo_excitation.run_pem`)
and the Monte Carlo runner (:func:`montecarlo.runner.run_mc`), compares them
(:func:`reliability.comparison.analyse`) and writes into ``out_dir``:

* ``index.html``: one self-contained page (no scripts, no network) that opens with the verdict per
  speed (:mod:`reliability.verdict`), then the figures of the
  case study of Zhang et al. (2021) regenerated from these runs (Figs. 4-23), the tables of
  exceedance probabilities, PEM-vs-MC agreement, gate verdicts, Table 6 (paper-style pooled
  counts beside the valid test across histories) and a provenance block;
* ``table6.csv`` (speed, factor, side, bin, lower, upper, expected, observed, ...),
  ``exceedance.csv`` (speed, factor, scope, wheelset, car, side, limit, probability, time),
  ``first_passage.csv`` (first passage over the crossing and 99.85 % extreme values),
  ``agreement.csv``, ``gates.csv``, ``verdict.csv`` and ``findings.csv`` (the dominant frequency
  of each output a statement of the paper is about, in every reading, :mod:`reliability.findings`),
  on a viaduct's moving window ``chain.csv`` (:func:`chain_table`: how far its piers carry the
  spans' motion, and by what factor it comes back from the window's ends), SI units (speed in
  m/s; the page's tables show engineering units, :mod:`reliability.units`: kN, mm, m/s², km/h,
  each named in its header or, where the rows differ, in a column ``unit``);
* ``provenance.json`` (version, case hashes, seed, grid, limits, timings);
* ``figures/*.png`` and, per speed, ``v<kmh>/pem.nc``, ``pem_stats.csv``, ``mc.nc``,
  ``mc_stats.csv`` and the Monte Carlo batch folder ``v<kmh>/mc/``.

``out_dir`` is a run folder (:mod:`pem.runfolder`): locked while the report runs; each finished
PEM chunk (``v<kmh>/pem_chunks/``, until the speed's ``pem.nc`` is written), Monte Carlo batch,
``pem.nc`` and ``mc.nc`` has a checksum record. With ``resume`` a speed's verified ``pem.nc`` of
the same PEM plan is read back, else its verified chunks, and the verified Monte Carlo batches are
kept; what is damaged is recomputed. Every file is written atomically.

Scheduling: the PEM chunks (:func:`pem.pseudo_excitation.plan_pem`) and Monte Carlo batches
(:func:`montecarlo.runner.plan_mc`) of every speed go to the joblib workers as one queue
(:func:`pem.parallel.run_tasks`), the reference speed first. Each speed's results are combined,
written, analysed and drawn in this process as soon as its tasks are done, while the workers go on
with the next speeds; so no worker waits for another job's chunk, for the analysis or for the
figures. Results do not depend on the order (each task is deterministic).
"""

from __future__ import annotations

import html
import itertools
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from montecarlo.runner import plan_mc, save_mc
from pem import __version__
from pem import case as case_mod
from pem import runfolder
from pem.chain_waves import PLANES, chain_waves
from pem.discretisation import FLAG_LEVEL, estimate_errors
from pem.io import atomic_write_text, ensure_dir
from pem.model import case_bridge
from pem.parallel import run_tasks, runs_here
from pem.pseudo_excitation import DEFAULT_PSD_OUTPUTS, error_plans, plan_pem
from pem.spectra import frequency_grid
from pem.viaduct import Viaduct

from . import plots
from .comparison import SpeedAnalysis, analyse, history_outputs_for
from .envelopes import THREE_SIGMA_OUTSIDE
from .factors import FACTORS
from . import findings
from .html import html_table, page
from .speeds import case_at_speed, speed_folder
from .sweep import run_sweep
from .sigma_bins import theoretical_counts
from .units import engineering, factor_unit, shown, shown_by_factor, shown_per_row
from .verdict import LABELS, verdict_table

__all__ = ["run_report", "write_report", "Report"]


@dataclass
class Report:
    """The analyses of every speed, the tables as written, and the timings (s)."""

    out_dir: Path
    analyses: list
    tables: dict
    timings: dict = field(default_factory=dict)
    sweep_dir: str | None = None


def _psd_outputs(case):

    w = int(case["outputs"]["wheelset"])
    c = (w - 1) // 4 + 1
    names = list(DEFAULT_PSD_OUTPUTS)
    if case["bridge"]["rigid"]:
        names = [n for n in names if not n.startswith("bridge_")]
    for n in (f"car{c}_acc_z", f"car{c}_acc_y", f"car{c}_acc_rx",
              f"ws{w}_force_z_left", f"ws{w}_force_z_right", f"ws{w}_force_y"):
        if n not in names:
            names.append(n)
    return names


@dataclass
class _SpeedRun:
    """What one speed of the report computes: the PEM plan (its result read back on resume, or
    chunks to compute) and the MC plan."""

    index: int
    speed_kmh: float
    case: dict
    folder: Path
    pem_plan: object
    mc_plan: object
    error_plans: list  # the refined runs of the PEM's error estimate (none if not asked or read back)


def _plan_speed(i, v, cv, out: Path, n_samples, seed, n_jobs, resume, error_estimate) -> _SpeedRun:

    folder = Path(ensure_dir(out / speed_folder(v)))
    pem_plan = plan_pem(cv, n_jobs=n_jobs, psd_outputs=_psd_outputs(cv), out_dir=folder, resume=resume)
    mc_plan = plan_mc(cv, n_samples, seed, n_jobs=n_jobs, out_dir=folder / "mc", resume=resume,
                      history_outputs=history_outputs_for(cv), model=pem_plan.model)
    loaded = pem_plan.result
    refine = error_estimate and (loaded is None or loaded.errors is None)
    return _SpeedRun(i, v, cv, folder, pem_plan, mc_plan,
                     error_plans(pem_plan, n_jobs=n_jobs, resume=resume) if refine else [])


def run_report(case: dict, speeds_kmh, out_dir, *, n_samples: int = 100, seed: int = 0, n_jobs: int = 1,
               backend: str = "loky", resume: bool = False, progress: bool = True,
               case_name: str = "", sweep_speeds=None, error_estimate: bool = False) -> Report:
    """Run PEM and Monte Carlo at each speed (km/h) and write the report (module docstring);
    with ``sweep_speeds`` also the speed sweep (:mod:`reliability.sweep`) into ``out_dir/sweep``,
    linked from the page; with ``error_estimate`` also each PEM's discretisation error estimate
    (:mod:`pem.discretisation`: ``errors.csv``, a table and the figures' captions). ``out_dir``
    is locked for the run (:func:`pem.runfolder.locked`)."""
    speeds_kmh = [float(v) for v in speeds_kmh]
    if not speeds_kmh:
        raise case_mod.ParameterError([("speeds_kmh", "[]")], "give at least one speed (km/h)")
    if len(set(speeds_kmh)) != len(speeds_kmh):
        raise case_mod.ParameterError([("speeds_kmh", " ".join(f"{v:g}" for v in speeds_kmh))],
                                      "speeds must be distinct")
    if n_samples < 2:
        raise case_mod.ParameterError([("n_samples", f"{n_samples}")],
                                      "must be >= 2 (standard deviations across samples)")
    cases = [case_at_speed(case, v) for v in speeds_kmh]
    for cv in cases:  # before anything runs
        findings.require_span_window(cv, np.arange(case_mod.n_steps(cv) + 1) * cv["analysis"]["dt"])
    with runfolder.locked(out_dir, "report") as out:
        return _run_report(case, cases, speeds_kmh, out, n_samples=n_samples, seed=seed, n_jobs=n_jobs,
                           backend=backend, resume=resume, progress=progress, case_name=case_name,
                           sweep_speeds=sweep_speeds, error_estimate=error_estimate)


def _run_report(case, cases, speeds_kmh, out: Path, *, n_samples, seed, n_jobs, backend, resume, progress,
                case_name, sweep_speeds, error_estimate) -> Report:
    """:func:`run_report` in the locked run folder ``out``, the speeds' cases validated."""

    fig_dir = Path(ensure_dir(out / "figures"))
    t_start = time.perf_counter()
    # Every speed's PEM chunks and Monte Carlo batches go to the workers as one queue, the
    # reference speed (the paper's Figs. 4-15) first; each speed is analysed, written and drawn
    # here as soon as its tasks are done, while the workers go on with the next speeds.
    ref = _reference_index(speeds_kmh, case)
    order = [ref] + [i for i in range(len(cases)) if i != ref]
    runs = [_plan_speed(i, speeds_kmh[i], cases[i], out, n_samples, seed, n_jobs, resume, error_estimate)
            for i in order]
    serial = runs_here(n_jobs, backend)
    tasks = []
    for run in runs:
        tasks += run.pem_plan.tasks(progress=progress and serial)
        for p in run.error_plans:
            tasks += p.tasks(progress=progress and serial)
        tasks += run.mc_plan.tasks()
    results = run_tasks(tasks, n_jobs, backend, progress=progress and not serial, desc="report tasks")
    by_index, timings, figures = {}, {}, {}
    t_fig = 0.0
    for run in runs:
        t0 = time.perf_counter()
        plan = run.pem_plan
        pem = plan.combine(itertools.islice(results, len(plan.todo)))
        if run.error_plans:
            refined = [p.combine(itertools.islice(results, len(p.todo))) for p in run.error_plans]
            pem = replace(pem, errors=estimate_errors(pem, *refined))
        if plan.result is None or run.error_plans:
            plan.save(pem)
        for p in run.error_plans:
            p.discard()
        t1 = time.perf_counter()
        mc = run.mc_plan.combine(itertools.islice(results, len(run.mc_plan.todo)))
        save_mc(mc, run.folder)
        t2 = time.perf_counter()
        a = analyse(run.case, pem, mc)
        t3 = time.perf_counter()
        # waiting for the workers counts to the stage whose results were awaited
        a.timings = {"pem_s": round(t1 - t0, 2), "pem_loaded": plan.result is not None,
                     "pem_chunks_computed": len(plan.todo), "mc_s": round(t2 - t1, 2),
                     "mc_batches_computed": mc.timings.get("computed"), "analysis_s": round(t3 - t2, 2)}
        timings[f"{run.speed_kmh:g} km/h"] = a.timings
        by_index[run.index] = a
        figures[run.index] = _speed_figures(a, fig_dir, reference=run.index == ref)
        t_fig += time.perf_counter() - t3
    analyses = [by_index[i] for i in range(len(cases))]
    sweep_dir = None
    if sweep_speeds is not None:
        t_sw = time.perf_counter()
        run_sweep(case, sweep_speeds, out / "sweep", n_jobs=n_jobs, backend=backend, resume=resume,
                  progress=progress)
        timings["sweep_s"] = round(time.perf_counter() - t_sw, 2)
        sweep_dir = "sweep"
    return _finish(out, fig_dir, analyses, figures, ref, case, case_name, n_jobs, timings, t_fig, t_start,
                   sweep_dir)


def _finish(out: Path, fig_dir: Path, analyses, figures, ref: int, case, case_name, n_jobs, timings, t_fig,
            t_start, sweep_dir=None) -> Report:
    """The figures over all speeds, the tables, the page and the provenance, from the analyses
    and the figures of each speed (``figures``: speed index -> :func:`_speed_figures`)."""
    t4 = time.perf_counter()
    final = _final_figures(analyses, analyses[ref], fig_dir)
    timings["figures_s"] = round(t_fig + time.perf_counter() - t4, 2)
    ordered = _figure_order(figures, final, len(analyses))
    tables = _write_tables(analyses, out)
    timings["total_s"] = round(time.perf_counter() - t_start, 2)
    rep = Report(out, analyses, tables, timings, sweep_dir)
    n_samples, seed = analyses[0].mc.n_samples, analyses[0].mc.seed
    _write_html(rep, ordered, case, case_name, n_samples, seed, n_jobs)
    _write_provenance(rep, case, case_name, n_samples, seed, n_jobs)
    return rep


def write_report(analyses, out_dir, *, case: dict | None = None, case_name: str = "") -> Report:
    """The report (module docstring) of analyses made before
    (:func:`reliability.comparison.analyse`, one per speed, of distinct speeds), written
    into the run folder ``out_dir`` (locked for the writing): the figures, the tables, the page
    and the provenance, without running anything. ``case``: the case whose speed is the reference
    of Figs. 4-15 (default: the first analysis's)."""
    analyses = list(analyses)
    if not analyses:
        raise case_mod.ParameterError([("analyses", "[]")], "give at least one speed's analysis")
    speeds = [a.speed_kmh for a in analyses]
    if len(set(speeds)) != len(speeds):
        raise case_mod.ParameterError([("analyses", " ".join(f"{v:g} km/h" for v in speeds))],
                                      "speeds must be distinct")
    case = analyses[0].case if case is None else case
    t_start = time.perf_counter()
    with runfolder.locked(out_dir, "report") as out:
        fig_dir = Path(ensure_dir(out / "figures"))
        ref = _reference_index(speeds, case)
        figures = {i: _speed_figures(a, fig_dir, reference=i == ref) for i, a in enumerate(analyses)}
        timings = {f"{a.speed_kmh:g} km/h": a.timings for a in analyses if a.timings}
        return _finish(out, fig_dir, analyses, figures, ref, case, case_name, None, timings,
                       time.perf_counter() - t_start, t_start)


def _write_provenance(rep: Report, case, case_name, n_samples, seed, n_jobs) -> None:
    """``provenance.json``: what was run, with which code and settings, and how long it took."""

    grid = frequency_grid(case)
    info = {
        "pemvbi_version": __version__, "case": case_name, "case_hash": case_mod.case_hash(case),
        "speeds_m_s": [a.speed for a in rep.analyses],
        "case_hash_per_speed": [case_mod.case_hash(a.case) for a in rep.analyses],
        "n_samples": n_samples, "seed": seed, "n_jobs": n_jobs,
        "grid": {"n_points": len(grid), "spacing": grid.spacing}, "dt_s": case["analysis"]["dt"],
        "limits": case["limits"], "wheelset": rep.analyses[0].wheelset, "timings_s": rep.timings,
    }
    atomic_write_text(rep.out_dir / "provenance.json", json.dumps(info, indent=2, default=float) + "\n")


# --------------------------------------------------------------------------- tables


def _with_speed(df: pd.DataFrame, a: SpeedAnalysis) -> pd.DataFrame:
    df = df.copy()
    df.insert(0, "speed", a.speed)
    return df


def _write_tables(analyses, out: Path) -> dict:

    tables = {
        "verdict": verdict_table(analyses),
        "table6": pd.concat([_with_speed(a.table6, a) for a in analyses], ignore_index=True),
        "exceedance": pd.concat([_with_speed(a.exceedance, a) for a in analyses], ignore_index=True),
        "agreement": pd.concat([_with_speed(a.agreement, a) for a in analyses], ignore_index=True),
        "gates": pd.concat([_with_speed(pd.DataFrame([g.as_dict() for g in a.gates]), a) for a in analyses],
                           ignore_index=True),
        "first_passage": pd.concat([_with_speed(a.first_passage, a) for a in analyses], ignore_index=True),
        "envelopes": pd.DataFrame([
            {"speed": a.speed, "factor": f, "side": s, "outside_fraction": e.outside_fraction,
             "outside_stderr": e.outside_stderr, "expected": THREE_SIGMA_OUTSIDE}
            for a in analyses for (f, s), e in a.envelopes.items()]),
    }
    tables["findings"] = pd.concat([_with_speed(findings.dominant_frequencies(a.case, a.pem, a.mc), a)
                                    for a in analyses], ignore_index=True)
    chain = chain_table(analyses[0].case)
    if chain is not None:
        tables["chain"] = chain
    estimated = [a for a in analyses if a.pem.errors is not None]
    if estimated:
        tables["errors"] = pd.concat([_with_speed(a.pem.errors.to_dataframe(), a) for a in estimated],
                                     ignore_index=True)
    for name, df in tables.items():
        atomic_write_text(out / f"{name}.csv", df.to_csv(index=False))
    return tables


def _findings_side_by_side(rows: pd.DataFrame) -> pd.DataFrame:
    """One speed's rows of ``findings.csv`` as the page shows them: per statement and output the
    paper's words (on the statement's first row), the band, the dominant frequency of each
    reading (Hz), the readings that reproduce the statement and the mode at the random
    response's peak."""
    quotes = {st.key: st.quote for st in findings.STATEMENTS}
    out, seen = [], set()
    for (key, output), g in rows.groupby(["statement", "output"], sort=False):
        by = g.set_index("reading")
        mode = by["mode"].get("random response", "")
        out.append({"the paper": "" if key in seen else f"“{quotes[key]}”",
                    "band [Hz]": f"{g['band_lo_hz'].iloc[0]:.3g}–{g['band_hi_hz'].iloc[0]:.3g}",
                    "output": output,
                    **{f"{r} [Hz]": by["dominant_hz"].get(r, np.nan) for r in findings.READINGS},
                    "reproduced by": ", ".join(r for r in findings.READINGS if r in by.index and by.loc[r, "reproduced"])
                    or "none",
                    "mode at the random response's peak": (f"{mode}, {by['mode_hz']['random response']:.2f} Hz"
                                                           if mode else "")})
        seen.add(key)
    return pd.DataFrame(out)


#: The share r(w) of a wave that the chain table's last column asks the window's ends to return.
CHAIN_SHARE = 0.01


def chain_table(case) -> pd.DataFrame | None:
    """On a viaduct's moving window (:mod:`pem.viaduct`), per plane the least attenuated wave of
    its chain of piers (:func:`pem.chain_waves.chain_waves`): its attenuation per span (nepers;
    per metre, divided by the span pitch ``pitch_m``), frequency (Hz) and reach (spans), the
    window's ``window_spans`` w, the factor r(w) by which the wave comes back from the window's
    ends (Eq. (C.5)) and the least w for which that is at most :data:`CHAIN_SHARE`; None on any
    other bridge."""
    bridge = case_bridge(case)
    if not isinstance(bridge, Viaduct):
        return None
    waves, w = chain_waves(bridge.parameters, bridge.section), bridge.window_spans
    return pd.DataFrame([{"plane": plane, "attenuation_per_span": waves.least[plane][0],
                          "pitch_m": bridge.pitch, "frequency_hz": waves.least[plane][1],
                          "reach_spans": waves.reach(plane), "window_spans": w,
                          "returned": float(waves.returned(plane, w)),
                          "window_spans_for_1_percent": waves.window_spans_for(plane, CHAIN_SHARE)}
                         for plane in PLANES])


def _chain_section(chain: pd.DataFrame) -> str:
    """The page's paragraph and table of the viaduct's chain of piers (:func:`chain_table`)."""
    shown_rows = pd.DataFrame({
        "waves": chain["plane"], "attenuation [Np/span]": chain["attenuation_per_span"],
        "at [Hz]": chain["frequency_hz"], "reach [spans]": chain["reach_spans"],
        "returned by the window's ends, r(w) [%]": 100 * chain["returned"],
        f"w for r(w) ≤ {100 * CHAIN_SHARE:g} %": chain["window_spans_for_1_percent"]})
    w = int(chain["window_spans"].iloc[0])
    return ("<h3>The window and the viaduct's chain of piers</h3><p>The piers carry the spans' motion "
            "along the viaduct as waves (<code>pem.chain_waves</code>). Per plane, the least attenuated "
            "of them falls by e over its reach, and it comes back from the ends of the window, "
            f"<code>bridge.window_spans</code> = {w} spans beside the loaded ones, diminished by "
            "r(w) = exp(−2 w / reach). Where r(w) is not small, the outputs such waves carry (out of plane: "
            "the deck's lateral and torsional motion and, through the track's eccentricity, its vertical "
            "acceleration under the track; in plane: its vertical motion) have a window error, which the "
            "estimate's window one span longer may show only in part. In <code>chain.csv</code>.</p>"
            + html_table(shown_rows))


def _error_kinds(errors) -> pd.DataFrame:
    """Per output kind (every car, wheelset and span one kind), the output of the largest
    estimated error and its estimates, in per cent."""
    df = errors.to_dataframe()
    df["kind"] = df["output"].str.replace(r"^(car|ws|span)\d+_", r"\1*_", regex=True)
    df["worst"] = errors.worst
    rows = df.loc[df.groupby("kind", sort=False)["worst"].idxmax()]
    out = pd.DataFrame({"output kind": rows["kind"], "worst output": rows["output"]})
    for col, label in (("std_error", "σ [%]"), ("std_error_time", "σ, step [%]"),
                       ("std_error_grid", "σ, grid [%]"), ("std_error_window", "σ, window [%]"),
                       ("mean_error", "mean [%]")):
        if col in rows:  # the window's on a viaduct only
            out[label] = 100 * rows[col].to_numpy()
    out["above 1 %"] = np.where(rows["worst"].to_numpy() > FLAG_LEVEL, "FLAG", "")
    return out


def _error_caption(a: SpeedAnalysis, outs) -> str:
    """The caption's note of the PEM's estimated discretisation error over the outputs ``outs``."""
    e = a.pem.errors
    if e is None:
        return ""
    idx = [e.names.index(o) for o in outs if o in e.names]
    if not idx:
        return ""
    return (f"; estimated discretisation error of the PEM: σ {100 * e.std_error[idx].max():.2f} %, "
            f"mean {100 * e.mean_error[idx].max():.2f} %")


# --------------------------------------------------------------------------- figures


def _reference_index(speeds_kmh, case) -> int:
    """The speed whose time histories and PSDs are drawn (Figs. 4-15): the case's own speed if it
    is one of the report's, else the highest."""
    v = float(case["analysis"]["speed_kmh"])
    if v in speeds_kmh:
        return speeds_kmh.index(v)
    return int(np.argmax(speeds_kmh))


def _figure_groups(a: SpeedAnalysis):
    w = a.wheelset
    c = (w - 1) // 4 + 1
    groups = []
    if "bridge_disp_z" in a.pem.names:
        groups += [("bridge_disp", ["bridge_disp_z", "bridge_disp_y", "bridge_rot_x"], "mid-span displacements", 4),
                   ("bridge_acc", ["bridge_acc_z", "bridge_acc_y", "bridge_acc_rx"], "mid-span accelerations", 6)]
    groups += [("car_acc", [f"car{c}_acc_z", f"car{c}_acc_y", f"car{c}_acc_rx"], f"car-body accelerations (car {c})", 8),
               ("wheel_force", [f"ws{w}_force_z_left", f"ws{w}_force_z_right", f"ws{w}_force_y"],
                f"wheel-rail forces (wheelset {w})", 10)]
    return groups


def _save(fig_dir: Path, fig, name, caption) -> tuple[str, str]:
    plots.save_figure(fig, fig_dir / name)
    return (f"figures/{name}", caption)


def _speed_figures(a: SpeedAnalysis, fig_dir: Path, reference: bool) -> dict:
    """The figures of one speed, as lists of (file, caption): ``"reference"`` the time histories
    and PSDs (Figs. 4-15; only for the reference speed), ``"table6"`` its Table 6 distributions
    (the paper's Figs. 16-18, one figure per speed) and ``"maxima"``."""
    figs = {"reference": [], "table6": [], "maxima": []}
    v = f"{a.speed_kmh:g} km/h"
    if reference:
        groups = _figure_groups(a)
        for key, outs, what, num in groups:
            for k, stat in enumerate(("mean", "std")):
                label = "Mean values" if stat == "mean" else "Standard deviations"
                cap = (f"Fig. {num + k}: {label} of the {what}, {v} (black: PEM; red: Monte Carlo)"
                       + _error_caption(a, outs))
                figs["reference"].append(_save(fig_dir, plots.plot_statistics(a.pem, a.mc, outs, stat, cap),
                                               f"fig{num + k:02d}_{key}_{stat}.png", cap))
        psd_num = {"bridge_disp": 12, "bridge_acc": 13, "car_acc": 14, "wheel_force": 15}
        for key, outs, what, _ in groups:
            outs = [o for o in outs if o in a.pem.psd_names]
            if outs:
                cap = f"Fig. {psd_num[key]}: evolutionary PSD of the {what}, {v}" + _error_caption(a, outs)
                figs["reference"].append(_save(fig_dir, plots.plot_psd(a.pem, outs, cap),
                                               f"fig{psd_num[key]}_{key}_psd.png", cap))
    cap = (f"Figs. 16-18: distributions of the safety factors (Table 6 bins), {v}, "
           f"wheelset {a.wheelset}, {a.mc.n_samples} samples x {int(a.window.sum())} steps")
    figs["table6"].append(_save(fig_dir, plots.plot_table6(a.table6, cap),
                                f"fig16_table6_{speed_folder(a.speed_kmh)}.png", cap))
    cap = (f"Distribution of the maximum over the crossing, wheelset {a.wheelset}, {v}: "
           f"PEM (Rice, Poisson) against {a.mc.n_samples} MC maxima")
    figs["maxima"].append(_save(fig_dir, plots.plot_maxima(a.maxima, cap),
                                f"maxima_{speed_folder(a.speed_kmh)}.png", cap))
    return figs


def _final_figures(analyses, ref: SpeedAnalysis, fig_dir: Path) -> dict:
    """The figures over all speeds: ``"envelopes"`` (Figs. 19-23) and ``"exceedance"``."""
    figs = {"envelopes": [], "exceedance": []}
    speeds = [a.speed_kmh for a in analyses]
    num = 19
    for name, (sym, units, sides, _, label) in FACTORS.items():
        for side in sides:
            cap = (f"Fig. {num}: three-sigma limits of the {label}" + (f", {side} wheel" if side != "axle" else "")
                   + f" of wheelset {ref.wheelset} (black: PEM; blue: MC max/min; red: MC mean ± 3σ)")
            env = [a.envelopes[(name, side)] for a in analyses]
            figs["envelopes"].append(_save(fig_dir, plots.plot_envelopes(env, speeds, f"{sym}", units, cap),
                                           f"fig{num:02d}_envelope_{sym}_{side}.png", cap))
            num += 1
    cap = "Pointwise probability of exceeding the limits, largest over wheelsets (cars, spans) and sides"
    figs["exceedance"].append(_save(fig_dir, plots.plot_exceedance(analyses, cap), "exceedance.png", cap))
    return figs


def _figure_order(per_speed: dict, final: dict, n_speeds: int) -> list[tuple[str, str]]:
    """(file, caption) in page order: Figs. 4-15, Table 6 per speed, envelopes, maxima per speed,
    exceedance (``per_speed``: speed index -> :func:`_speed_figures`)."""
    speeds = [per_speed[i] for i in range(n_speeds)]
    return ([f for s in speeds for f in s["reference"]] + [f for s in speeds for f in s["table6"]]
            + final["envelopes"] + [f for s in speeds for f in s["maxima"]] + final["exceedance"])


# --------------------------------------------------------------------------- HTML

def _gate_summary(a: SpeedAnalysis) -> pd.DataFrame:
    rows = []
    for g in a.gates:
        rows.append({"output": g.output, "steps": g.n_steps, "mean |z| max": g.mean_z_max,
                     "z limit": g.mean_z_limit, "chi2 min": g.var_chi2_range[0], "chi2 max": g.var_chi2_range[1],
                     "band lo": g.var_chi2_band[0], "band hi": g.var_chi2_band[1],
                     "history z_q": g.history_q_z, "history z_d": g.history_d_z,
                     "verdict": "pass" if g.passed else "FAIL"})
    return pd.DataFrame(rows)


def _table6_side_by_side(a: SpeedAnalysis) -> pd.DataFrame:
    t = a.table6
    rows = []
    for (factor, side), g in t.groupby(["factor", "side"], sort=False):
        row = {"factor": f"{FACTORS[factor][0]} {side}"}
        for _, r in g.iterrows():
            row[f"bin {int(r['bin'])}"] = f"{int(r['observed'])} / {r['expected']:.0f}"
        row["pooled chi2 p (invalid)"] = f"{g['pooled_chi2_p'].iloc[0]:.2g}"
        tested = g[g["tested"]]
        row["valid test: max |z| / limit"] = (f"{np.nanmax(np.abs(tested['z'])):.2f} / {g['z_limit'].iloc[0]:.2f}"
                                              if len(tested) else "n/a")
        row["bins tested"] = int(g["tested"].sum())
        row["verdict"] = "pass" if bool(g["passed"].iloc[0]) else "FAIL"
        rows.append(row)
    return pd.DataFrame(rows)


def _verdict_html(rep: Report) -> list[str]:
    """The page's opening: per speed the governing factor, its probabilities, its extreme value
    against the limit, pass or fail, and whether PEM and Monte Carlo agree."""
    v = rep.tables["verdict"]
    parts = ["<h2>Verdict</h2><p>Per speed, the factor of largest utilisation (its 99.85 % extreme value over "
             "the crossing against its limit), its largest pointwise exceedance probability and its "
             "first-passage probability; the limits hold when every factor's extreme value is within its "
             "limit; PEM and Monte Carlo agree when every accuracy gate and every valid Table 6 test passes. "
             "SI values in <code>verdict.csv</code>.</p><ul>"]
    speed_unit, speed_scale = engineering("m s-1")
    for _, r in v.iterrows():
        label = LABELS[r["governing"]]
        unit, scale = factor_unit(r["governing"])
        unit_txt = "" if unit == "-" else f" {unit}"
        limits = ("<span class='pass'>limits hold</span>" if r["limits_hold"]
                  else "<span class='fail'>LIMIT EXCEEDED</span> by the "
                  + html.escape(", ".join(LABELS[f] for f in r["beyond_limits"].split())))
        agree = ("<span class='pass'>PEM and Monte Carlo agree</span>" if r["pem_mc_agree"] else
                 "<span class='fail'>PEM and Monte Carlo DISAGREE</span> (gates: "
                 f"{html.escape(r['gates_failed'] or 'pass')}; Table 6: {html.escape(r['table6_failed'] or 'pass')})")
        parts.append(f"<li><b>{speed_scale * r['speed']:g} {speed_unit}</b>: governed by the {html.escape(label)}"
                     f" ({html.escape(str(r['side']))}): extreme value {scale * r['extreme_value']:.3g}{unit_txt} against "
                     f"the limit {scale * r['limit']:.3g}{unit_txt} ({100 * r['utilisation']:.0f} %); pointwise "
                     f"exceedance probability {r['pointwise_max']:.2g}, first passage {r['first_passage']:.2g}. "
                     f"{limits}; {agree}.</li>")
    parts.append("</ul>")
    return parts


def _timings_html(timings: dict) -> str:
    """The run's timings as a small table: one row per speed (PEM, Monte Carlo, analysis), then
    the totals."""
    per_speed = [(k, t) for k, t in timings.items() if isinstance(t, dict)]
    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{t.get('pem_s', 0):.1f}</td><td>{t.get('mc_s', 0):.1f}</td>"
                   f"<td>{t.get('analysis_s', 0):.1f}</td></tr>" for k, t in per_speed)
    totals = "".join(f"<tr><td>{html.escape(k.removesuffix('_s'))}</td><td colspan='3'>{t:.1f}</td></tr>"
                     for k, t in timings.items() if not isinstance(t, dict))
    return ("<table><tr><th>speed</th><th>PEM [s]</th><th>Monte Carlo [s]</th><th>analysis [s]</th></tr>"
            + rows + totals + "</table>")


def _write_html(rep: Report, figures, case, case_name, n_samples, seed, n_jobs) -> None:
    an = rep.analyses
    grid = frequency_grid(case)
    tr = case["track"]
    parts = ["<h1>PEM and Monte Carlo: running safety of the train on the bridge</h1>",
             "<p>Method: Zhang, Zhou, Wu (2021), <i>Railway Engineering Science</i> 30(1):41-56, with the "
             "corrections of docs/paper_corrections.md in the pemvbi repository. Every figure and table is computed "
             "from the runs of this report.</p>", *_verdict_html(rep)]
    # provenance
    summary = dict(case_mod.case_summary(case))
    prov = {
        "pemvbi version": __version__, "case": case_name, "case hash (at the case speed)": case_mod.case_hash(case),
        "bridge": html.escape(summary["bridge length (beam end to beam end)"]
                              + (f", modes from {case['bridge']['modal_file']}" if case["bridge"]["source"] == "modal"
                                 else "")),
        "cars": html.escape(summary["cars"]),
        "speeds [km/h]": ", ".join(f"{a.speed_kmh:g}" for a in an),
        "Monte Carlo": f"{n_samples} samples per speed, seed {seed}, harmonic superposition on the PEM grid",
        "frequency grid": f"{len(grid)} points, {grid.spacing} spacing, wavelengths {tr['wavelength_min']:g}-{tr['wavelength_max']:g} m",
        "time step": f"{case['analysis']['dt']:g} s",
        "limits": f"{case['limits']['name']}",
        **({} if case["bridge"]["rigid"] else {"deck acceleration check": (
            f"limit {case['limits']['deck_acceleration']:g} m/s² (EN 1990 A2.4.4.2.1(4)P), vertical acceleration "
            f"under the track at every mid-span, Butterworth low-pass of order {case['outputs']['deck_filter_order']} "
            f"at {case_mod.deck_cutoff(case):.4g} Hz")}),
        "reported wheelset (Table 6, envelopes)": str(an[0].wheelset),
        **({} if n_jobs is None else {"jobs": str(n_jobs)}),
    }
    parts.append("<h2>Provenance</h2><table>" + "".join(
        f"<tr><th style='text-align:left'>{html.escape(k)}</th><td style='text-align:left'>{v}</td></tr>"
        for k, v in prov.items()) + "</table>")
    parts.append("<h3>Timings</h3>" + _timings_html(rep.timings))
    # exceedance
    ex = rep.tables["exceedance"]
    mx = shown_by_factor(ex[ex["scope"] == "max"], ["limit"])
    parts.append("<h2>Probability of exceeding the limits</h2><p>Largest pointwise probability while the "
                 "wheelset (car) is on the bridge, over the whole run for a span's deck, largest over wheelsets (cars, spans) and sides; "
                 "per wheelset in <code>exceedance.csv</code>. "
                 "Limits: " + html.escape(case["limits"]["name"]) + ".</p>")
    parts.append(html_table(mx[["speed [km/h]", "factor", "unit", "wheelset", "car", "span", "side", "limit",
                                 "probability", "time [s]"]]))
    fpt = rep.tables["first_passage"]
    fpm = shown_by_factor(fpt[fpt["scope"] == "max"], ["limit", "extreme_value"])
    parts.append("<h2>First passage over the crossing and extreme values</h2><p>Probability that the factor "
                 "exceeds its limit at some time while the wheelset (car) is on the bridge, from Rice's crossing "
                 "rate of the PEM statistics (Poisson; Vanmarcke's clumping correction with the bandwidth of the evolutionary "
                 "spectrum beside it for the Gaussian factors), beside the largest pointwise probability; and the 99.85 % "
                 "value of the maximum over the crossing. Largest over wheelsets (cars; for the deck, the worst span); all in "
                 "<code>first_passage.csv</code>.</p>")
    parts.append(html_table(fpm[["speed [km/h]", "factor", "unit", "wheelset", "car", "span", "side", "limit",
                                  "pointwise_max", "first_passage", "first_passage_vanmarcke", "extreme_value"]]))
    if rep.sweep_dir is not None:
        parts.append(f"<p>Speed sweep: <a href='{rep.sweep_dir}/index.html'>{rep.sweep_dir}/index.html</a> "
                     f"(<a href='{rep.sweep_dir}/sweep.csv'>sweep.csv</a>).</p>")
    # discretisation error
    parts.append("<h2>Discretisation error of the PEM</h2>")
    if "errors" not in rep.tables:
        parts.append("<p>Not estimated: <code>pemvbi report --error-estimate</code> estimates each output's error "
                     "from a run at half the time step and one on twice the grid points.</p>")
    else:
        parts.append("<p>Estimated from a run at half the time step and one on twice the grid points (Richardson, "
                     "<code>pem.discretisation</code>): the largest relative error of σ(t) where σ exceeds 5 % of its "
                     "maximum, from the step and from the grid, and of the mean (relative to the mean, or to a tenth "
                     f"of the output's σ scale where the mean is near zero). Flagged above {100 * FLAG_LEVEL:g} %. "
                     "The output of the largest estimate of each kind; all in <code>errors.csv</code>.</p>")
        for a in an:
            if a.pem.errors is None:
                continue
            flagged = a.pem.errors.flagged()
            parts.append(f"<p><b>{a.speed_kmh:g} km/h</b>: " + (
                f"{len(flagged)} outputs above {100 * FLAG_LEVEL:g} %: " + html.escape(", ".join(flagged))
                if flagged else f"no output above {100 * FLAG_LEVEL:g} %") + ".</p>")
            parts.append(html_table(_error_kinds(a.pem.errors)).replace(">FLAG<", " class='fail'>FLAG<"))
    if "chain" in rep.tables:
        parts.append(_chain_section(rep.tables["chain"]))
    # agreement
    parts.append("<h2>PEM against Monte Carlo</h2><p>The largest PEM and Monte Carlo σ over the run, in the "
                 "row's unit; over the steps where the PEM σ exceeds 5 % of its maximum: "
                 "largest relative σ difference, mean σ ratio, fraction of steps inside the pointwise 95 % χ² band "
                 "(0.95 expected). All outputs in <code>agreement.csv</code>.</p>")
    ag = rep.tables["agreement"]
    keep = set(an[0].mc.history_names)
    sel = ag[ag["output"].isin(keep)]
    sel = shown_per_row(sel, ["pem_std_max", "mc_std_max"], sel["units"].tolist(), after="output")
    parts.append(html_table(sel[["speed [km/h]", "output", "unit", "pem_std_max", "mc_std_max", "n_steps",
                                  "max_rel_std_diff", "mean_std_ratio", "frac_in_chi2_band"]]))
    parts.append("<h3>Accuracy gates</h3><p>Pointwise mean (z) and variance (χ²) tests, Bonferroni over the "
                 "significant steps, and history tests across independent samples (<code>montecarlo.gates</code>).</p>")
    for a in an:
        gs = _gate_summary(a)
        n_pass = int((gs["verdict"] == "pass").sum())
        parts.append(f"<p><b>{a.speed_kmh:g} km/h</b>: {n_pass} of {len(gs)} outputs pass.</p>")
        parts.append(html_table(gs).replace(">FAIL<", " class='fail'>FAIL<"))
    # table 6
    parts.append("<h2>Table 6: distributions of the safety factors</h2>"
                 f"<p>Each cell: Monte Carlo count / PEM expected count over the steps while wheelset {an[0].wheelset} "
                 "is on the bridge. The paper's pooled comparison treats autocorrelated steps as independent (its χ² "
                 "p-value is shown, but it is not a valid test); the valid test compares per-history counts across "
                 "independent histories (Bonferroni over the bins with enough data; <code>reliability.sigma_bins</code>). "
                 f"Paper's theoretical counts for 300,000 values: "
                 + ", ".join(f"{x:.0f}" for x in theoretical_counts(300_000)[:5]) + ", ... (symmetric).</p>")
    for a in an:
        parts.append(f"<h3>{a.speed_kmh:g} km/h</h3>" + html_table(_table6_side_by_side(a)))
    env = shown(rep.tables["envelopes"], {"speed": "m s-1"})
    parts.append("<h2>Three-sigma envelopes</h2><p>Fraction of Monte Carlo values outside the PEM band "
                 f"(expected {100 * THREE_SIGMA_OUTSIDE:.2f} %), with its standard error across histories.</p>")
    parts.append(html_table(env[["speed [km/h]", "factor", "side", "outside_fraction", "outside_stderr", "expected"]]))
    parts.append("<h2>The paper's findings</h2><p>What the paper states about the dominant frequencies of "
                 "its PSD figures (Zhang et al. (2021), Section 4), beside the dominant frequency of each output in "
                 "every reading of such a figure: by excitation frequency (the PEM's evolutionary PSD averaged while "
                 "a wheel is on the reported span) and by response frequency (the spectrum of the Monte Carlo "
                 "histories' random part, of the mean and of the total response over the same window). A reading "
                 "reproduces the statement when its dominant frequency lies in the statement's band on this model. "
                 "Frequencies in Hz; all rows, with the level in the band, in <code>findings.csv</code>; the study "
                 "of the paper case and its variants is <code>docs/against_the_paper.md</code>.</p>")
    for a in an:
        rows = rep.tables["findings"]
        parts.append(f"<h3>{a.speed_kmh:g} km/h</h3>"
                     + html_table(_findings_side_by_side(rows[rows["speed"] == a.speed]), floatfmt="{:.2f}"))
    parts.append("<h2>Figures</h2>")
    for src, cap in figures:
        parts.append(f"<figure><img src='{html.escape(src)}' alt='{html.escape(cap)}'>"
                     f"<figcaption>{html.escape(cap)}</figcaption></figure>")
    parts.append("<h2>Data</h2><ul>" + "".join(
        f"<li><a href='{n}.csv'>{n}.csv</a></li>" for n in rep.tables)
                 + "<li><a href='provenance.json'>provenance.json</a></li>"
                 + "".join(f"<li><a href='{speed_folder(a.speed_kmh)}/pem.nc'>{speed_folder(a.speed_kmh)}/pem.nc</a>, "
                           f"<a href='{speed_folder(a.speed_kmh)}/mc.nc'>mc.nc</a></li>" for a in an) + "</ul>")
    atomic_write_text(rep.out_dir / "index.html", page(f"pemvbi report: {case_name}", "\n".join(parts)))

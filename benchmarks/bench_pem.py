"""Benchmark: the PEM of the paper case at 350 km/h, against the machine and a per-frequency loop.

Measures
  * the machine's double-precision matrix-multiply rate (1 thread and all threads);
  * the paper case with its default grid: wall time (n_jobs = 1 and 2; with 2 jobs also with the
    model built from nothing, the bridge's calibration and modes included), peak memory (n_jobs = 1),
    and the sustained GFLOP/s of the time-stepping loop (operation count of the step's matrix
    products, from the system's dimensions and the wheelsets on the bridge at each step);
  * the ratio against a per-frequency loop (one (type, frequency) per time-stepping pass, two
    real columns, as in the literature) at equal grid, measured on a reduced grid and, since a
    pass costs the same whatever the grid, extrapolated to the default grid;
  * the default scheme (Fox-Goodwin, the mean at ``analysis.mean_substeps`` = 2 steps per dt)
    against the textbook trapezoidal rule with the mean at dt (``analysis.integrator =
    "average-acceleration"``, ``analysis.mean_substeps = 1``), serial and with 2 jobs,
    alternated in one process, best of two each;
  * the discretisation error estimate (``error_estimate=True``: the run, one at dt/2 and one on
    twice the grid points) against the run alone, with 2 jobs;
  * the cost of the fixed-shape slabs: the time stepping of the default grid's pseudo columns
    alone (no outputs or sums), in slabs of 48 columns against one slab of all columns,
    alternated in one process.

Usage: python benchmarks/bench_pem.py [--reduced 6] [--skip-serial]
Writes benchmarks/results/pem.json.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from _results import gemm_rate, machine, save

from pem.case import load_case
from pem.model import build_model, clear_caches, run_deterministic
from pem.pseudo_excitation import SLAB_POINTS, PseudoExcitation, run_pem
from pem.spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES, frequency_grid, track_spectra


def loop_flops(model, n_columns):
    """Floating-point operations of the matrix products of all steps (Eqs. S.3-S.4, V.3):
    per column and unit the vehicle products L and B (per plane group) and the predictors; per
    column the bridge's gathers Gamma x~, Gamma v~ and the solve, in the form the step takes (pem.bridge_solve): full, [S^-1 D | S^-1 Gamma^T] and
    Gamma a (2 n_m^2 + 4 r n_m), or low rank, Gamma d0, [I - MH | -M], D^-1 Gamma^T and H
    (4 r n_m + 6 r^2); per step the operators (Schur complement and inverse, or H and the
    r x r solve). The vehicle's work counts the units the step advances (the others, not yet
    on the bridge, mirror one: TrainBridgeSystem.mirror_units)."""
    s, u = model.system, model.system.unit
    nf, nm, U = u.n_free, s.n_modes, s.n_units
    # the vehicle products L and B, per plane group of the unit (pem.integrator.PlaneLayout)
    per_col_unit = 2 * sum(g["L"][0].size + g["B"][0].size for g in s.constants.layout.groups) + 12 * nf
    total = 0.0
    n_act = 1 if s.mirror_units else U
    for n in range(1, model.n_steps + 1):
        _, rows = s.rail_map(n * s.dt)
        r = rows.size
        n_act = max(n_act, s.units_needed(rows))
        per_col = n_act * per_col_unit + 12 * nm
        if r and r * r < s.low_rank_limit * nm * nm:
            per_col += 4 * r * nm + 4 * r * nm + 6 * r * r
            total += 2 * r * r * nm + 2 * r * nm + 6 * r**3
        elif r:
            per_col += 4 * r * nm + 2 * nm * nm + 4 * r * nm
            total += 2 * (r * r * nm + r * nm * nm) + nm**3 + 2 * nm * nm * r
        total += n_columns * per_col
    return total


def per_frequency_pass(case, rtype, point):
    """One time-stepping pass for a single (type, grid point): two real columns."""
    model = build_model(case)
    sys_, outs = model.system, model.outputs
    grid, spectra = frequency_grid(case), track_spectra(case)
    n = grid.n[point]
    amp = np.sqrt(spectra[rtype](n) * grid.dn[point])
    exc = PseudoExcitation([[n]], [[amp]], [CONTACT_COMPONENT[rtype]], sys_.axle_positions0[0],
                           sys_.speed, deterministic=False)
    acc = 0.0
    ev = outs.stream()
    for st in sys_.integrate(model.n_steps, n_columns=2, excitation=exc,
                             dtype=np.dtype(case["analysis"]["precision"])):
        y = ev.evaluate(st)
        acc += float((y * y).sum())
    return acc


def stepping_only(case, slab_width):
    """Time-stepping of the default grid's pseudo columns (slab layout) with no outputs: s."""
    model = build_model(case)
    sys_ = model.system
    grid, spectra = frequency_grid(case), track_spectra(case)
    N = -(-len(grid) // SLAB_POINTS) * SLAB_POINTS
    n = np.resize(grid.n, N)
    amp = np.array([np.sqrt(spectra[r](n) * np.resize(grid.dn, N)) for r in IRREGULARITY_TYPES])
    exc = PseudoExcitation(np.tile(n, (3, 1)), amp, [CONTACT_COMPONENT[r] for r in IRREGULARITY_TYPES],
                           sys_.axle_positions0[0], sys_.speed, deterministic=False, slab_points=SLAB_POINTS)
    dtype = np.dtype(case["analysis"]["precision"])
    t = time.perf_counter()
    for _ in sys_.integrate(model.n_steps, n_columns=exc.n_columns, slab_width=slab_width or exc.n_columns,
                            excitation=exc, dtype=dtype):
        pass
    return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reduced", type=int, default=6, help="grid points of the reduced comparison")
    ap.add_argument("--skip-serial", action="store_true", help="only the n_jobs = 2 run")
    args = ap.parse_args(argv)
    res = {"gemm_gflops_1_thread": round(gemm_rate(1, dtype=np.float64), 1),
           "gemm_gflops_all_threads": round(gemm_rate(None, dtype=np.float64), 1),
           "sgemm_gflops_1_thread": round(gemm_rate(1, dtype=np.float32), 1),
           "sgemm_gflops_all_threads": round(gemm_rate(None, dtype=np.float32), 1)}
    info = machine(res["sgemm_gflops_1_thread"])
    case = load_case("paper")
    model = build_model(case)
    N = len(frequency_grid(case))
    cols = 1 + 6 * (-(-N // SLAB_POINTS) * SLAB_POINTS)
    res.update({"speed_kmh": case["analysis"]["speed_kmh"], "n_steps": model.n_steps, "n_frequencies": N, "columns": cols,
                "precision": case["analysis"]["precision"],
                "n_dofs": model.system.n_dofs, "n_modes": model.system.n_modes})
    flops = loop_flops(model, cols)
    t = time.perf_counter()
    run_deterministic(model)  # one column: the mean, as the PEM integrates it (its substeps)
    res["deterministic_s"] = round(time.perf_counter() - t, 2)
    if not args.skip_serial:
        r1 = run_pem(case, n_jobs=1)
        res["serial_wall_s"] = r1.timings["wall_s"]
        res["serial_integration_s"] = r1.timings["integration_s"][0]
        res["serial_peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        res["loop_gflops_serial"] = round(flops / r1.timings["integration_s"][0] / 1e9, 2)
    t = time.perf_counter()
    run_pem(case, n_jobs=2)
    res["jobs2_wall_s"] = round(time.perf_counter() - t, 2)  # the bridge's modes computed above
    clear_caches()  # the model built from nothing: calibration, modes, rail table
    t = time.perf_counter()
    run_pem(case, n_jobs=2)
    res["jobs2_with_model_build_wall_s"] = round(time.perf_counter() - t, 2)
    res["loop_gflop_total"] = round(flops / 1e9, 1)
    # per-frequency loop against one pass, on a reduced grid
    red = load_case("paper", [f"track.n_frequencies={args.reduced}"])
    t = time.perf_counter()
    for rtype in IRREGULARITY_TYPES:
        for k in range(args.reduced):
            per_frequency_pass(red, rtype, k)
    t_loop = time.perf_counter() - t
    t = time.perf_counter()
    run_pem(red, n_jobs=1)
    t_one = time.perf_counter() - t
    res.update({
        "reduced_grid": args.reduced,
        "reduced_per_frequency_loop_s": round(t_loop, 2),
        "reduced_one_pass_s": round(t_one, 2),
        "reduced_speedup": round(t_loop / t_one, 1),
        "per_pass_s": round(t_loop / (3 * args.reduced), 3),
        "default_grid_per_frequency_loop_s_extrapolated": round(t_loop / (3 * args.reduced) * 3 * N, 1),
    })
    # the default scheme against the trapezoidal rule with the mean at dt, alternated
    trapezoidal = load_case("paper", ['analysis.integrator="average-acceleration"', "analysis.mean_substeps=1"])
    for jobs in (1, 2):
        walls = {"default": [], "trapezoidal": []}
        for _ in range(2):
            for label, c in (("default", case), ("trapezoidal", trapezoidal)):
                t = time.perf_counter()
                run_pem(c, n_jobs=jobs)
                walls[label].append(time.perf_counter() - t)
        res[f"scheme_jobs{jobs}_default_s"] = round(min(walls["default"]), 2)
        res[f"scheme_jobs{jobs}_trapezoidal_s"] = round(min(walls["trapezoidal"]), 2)
        res[f"scheme_jobs{jobs}_cost_ratio"] = round(min(walls["default"]) / min(walls["trapezoidal"]), 3)
    # the error estimate against the run alone (2 jobs)
    t = time.perf_counter()
    run_pem(case, n_jobs=2, error_estimate=True)
    res["error_estimate_jobs2_wall_s"] = round(time.perf_counter() - t, 2)
    res["error_estimate_cost_ratio"] = round(res["error_estimate_jobs2_wall_s"] / res["scheme_jobs2_default_s"], 2)
    # slabs of 48 columns against one slab, alternated (the host's speed drifts)
    width = 6 * SLAB_POINTS
    times = {width: [], None: []}
    for _ in range(2):
        for w in (width, None):
            times[w].append(stepping_only(case, w))
    res["stepping_slabs_48_s"] = round(min(times[width]), 2)
    res["stepping_one_slab_s"] = round(min(times[None]), 2)
    res["slab_cost_ratio"] = round(min(times[width]) / min(times[None]), 3)
    loop = res["default_grid_per_frequency_loop_s_extrapolated"]
    for key in ("serial_wall_s", "jobs2_wall_s"):
        if key in res:
            res[key.replace("wall_s", "speedup_vs_loop")] = round(loop / res[key], 1)
    save("pem", res, info)

if __name__ == "__main__":
    main()

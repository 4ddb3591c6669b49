"""Shared by the benchmark scripts: the machine's description, saving a result, and the tables of
the documentation read from the saved results.

Every result file ``benchmarks/results/<name>.json`` holds ``{"machine": ..., "results": ...}``:
the commit (and whether the work tree differed from it), the date, the CPU model, the cores this
process may use, the BLAS libraries as threadpoolctl reports them (library, version, kernel,
threads) and the one-thread SGEMM rate measured in the same run, so that the timings beside it
can be read as ratios to the machine's speed.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

RESULTS = Path(__file__).parent / "results"
REPO = Path(__file__).resolve().parents[1]


def gemm_rate(threads, n: int = 2000, reps: int = 3, dtype=np.float32) -> float:
    """GEMM rate (GFLOP/s) of an n x n product on ``threads`` BLAS threads (None: the default)."""
    a = np.random.default_rng(0).normal(size=(n, n)).astype(dtype)
    with threadpool_limits(threads, "blas"):
        a @ a
        t = time.perf_counter()
        for _ in range(reps):
            a @ a
        dt = (time.perf_counter() - t) / reps
    return 2 * n**3 / dt / 1e9


def _git(*args) -> str:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=30).stdout.strip()
    except OSError:
        return ""


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine(sgemm_gflops_1_thread: float | None = None) -> dict:
    """The machine and the code of this run (module docstring); the one-thread SGEMM rate is
    measured here unless the caller measured it."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    blas = [{k: lib.get(k) for k in ("internal_api", "version", "architecture", "threading_layer", "num_threads")}
            for lib in threadpool_info() if lib.get("user_api") == "blas"]
    return {
        "commit": _git("rev-parse", "HEAD"), "work_tree_modified": bool(_git("status", "--porcelain", "--untracked-files=no")),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu": _cpu_model(), "cores": cores, "python": platform.python_version(), "numpy": np.__version__,
        "blas": blas,
        "sgemm_gflops_1_thread": round(gemm_rate(1) if sgemm_gflops_1_thread is None else sgemm_gflops_1_thread, 1),
    }


def save(name: str, result: dict, machine_info: dict | None = None) -> Path:
    """Write ``benchmarks/results/<name>.json`` (the machine, then the results) and print the
    results, one aligned line per key."""
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    data = {"machine": machine_info if machine_info is not None else machine(), "results": result}
    path.write_text(json.dumps(data, indent=2) + "\n")
    width = max(len(k) for k in result)
    for k, v in result.items():
        print(f"{k:>{width}}: {v}")
    return path


def load(name: str) -> dict:
    """The saved ``{"machine": ..., "results": ...}`` of benchmark ``name``."""
    return json.loads((RESULTS / f"{name}.json").read_text())


def performance_markdown(pem: dict) -> str:
    """The performance table of the documentation from the saved ``pem`` benchmark: PEM against
    the per-frequency loop, against one deterministic column and against the trapezoidal rule,
    the loop's rate against the machine's SGEMM rate, all from one run, with the machine."""
    m, r = pem["machine"], pem["results"]
    blas = ", ".join(f"{b['internal_api']} {b['version']} ({b['architecture']})" for b in m["blas"]) or "unknown"
    rows = [
        ("PEM, serial", f"{r['serial_wall_s']:.1f} s", "1"),
        ("PEM, 2 jobs", f"{r['jobs2_wall_s']:.1f} s", f"{r['jobs2_wall_s'] / r['serial_wall_s']:.2f}"),
        ("PEM, serial, later in the run (best of two)", f"{r['scheme_jobs1_default_s']:.1f} s",
         f"{r['scheme_jobs1_default_s'] / r['serial_wall_s']:.2f}"),
        ("one deterministic column (the mean, serial)", f"{r['deterministic_s']:.2f} s",
         f"{r['deterministic_s'] / r['serial_wall_s']:.3f}"),
        ("per-frequency loop (extrapolated from a reduced grid)",
         f"{r['default_grid_per_frequency_loop_s_extrapolated']:.0f} s",
         f"{r['default_grid_per_frequency_loop_s_extrapolated'] / r['serial_wall_s']:.1f}"),
    ]
    lines = ["| run | wall time | / PEM serial |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    lines += ["", "| ratio, measured side by side in the run above | value |", "|---|---|",
              f"| per-frequency loop / PEM, serial | {r['serial_speedup_vs_loop']:.0f} |",
              f"| per-frequency loop / PEM, 2 jobs | {r['jobs2_speedup_vs_loop']:.0f} |",
              f"| PEM / one deterministic column, serial | {r['serial_wall_s'] / r['deterministic_s']:.0f} |",
              f"| PEM's integration rate / one-thread SGEMM rate | {r['loop_gflops_serial'] / m['sgemm_gflops_1_thread']:.2f} |",
              f"| defaults / trapezoidal rule with the mean at dt, serial | {r['scheme_jobs1_cost_ratio']:.2f} |",
              f"| defaults / trapezoidal rule with the mean at dt, 2 jobs | {r['scheme_jobs2_cost_ratio']:.2f} |",
              f"| with the error estimate / without, 2 jobs | {r['error_estimate_cost_ratio']:.1f} |",
              f"| slabs of 48 columns / one slab (stepping only) | {r['slab_cost_ratio']:.2f} |",
              "", f"Machine: {m['cpu']}, {m['cores']} cores, {blas}; one-thread SGEMM "
              f"{m['sgemm_gflops_1_thread']:.0f} GFLOP/s in the same run. Commit {m['commit'][:10]}"
              f"{' (work tree modified)' if m['work_tree_modified'] else ''}, {m['date'][:10]}; the paper case at "
              f"{r['speed_kmh']:g} km/h, {r['n_frequencies']} grid points, {r['columns']} columns, "
              f"{r['n_steps']} steps, {r['precision']}."]
    return "\n".join(lines) + "\n"


def viaduct_markdown(viaduct: dict) -> str:
    """The long-viaduct table of the documentation from the saved ``viaduct`` benchmark: per
    number of spans the spans in the model, the wall time, the time per simulated second and its
    ratios to the first row's and to the model of every span of the window's length, and the
    peak memory; with the machine."""
    m, r = viaduct["machine"], viaduct["results"]
    lines = ["| spans | in the model | modes | steps | simulated | wall time | PEM per simulated second "
             "| / first row | / every span of the window's length | peak memory |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in r["rows"]:
        model = f"window of {row['window']}" if row["window"] else "every span"
        own = f"{row['ratio_to_window_length']:.2f}" if "ratio_to_window_length" in row else "–"
        lines.append(f"| {row['n_spans']} | {model} | {row['n_modes']} | {row['n_steps']} | "
                     f"{row['duration_s']:.2f} s | {row['wall_s']:.1f} s | {row['s_per_simulated_s']:.2f} s | "
                     f"{row['ratio_to_first']:.2f} | {own} | {row['peak_mb'] / 1024:.2f} GB |")
    lines += ["",
              f"Machine: {m['cpu']}, {m['cores']} cores; one-thread SGEMM {m['sgemm_gflops_1_thread']:.0f} GFLOP/s "
              f"in the same run. Commit {m['commit'][:10]}{' (work tree modified)' if m['work_tree_modified'] else ''}, "
              f"{m['date'][:10]}; the paper's train at {r['speed_kmh']:g} km/h, {r['n_frequencies']} grid points, "
              f"bridge.window_spans = {r['window_spans']} (every span where the window would not be shorter), serial, each run in a fresh process "
              f"(the model's build included in the wall time)."]
    return "\n".join(lines) + "\n"

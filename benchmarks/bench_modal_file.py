"""A bridge from a modal file against the built-in bridge: the same PEM cost, and the file's load.

The paper case at 350 km/h: the built-in bridge is written to a modal file
(:mod:`pem.bridges.modal_file`), and the PEM runs serially on each bridge, alternately, ``--reps``
times each (the models built before the clock starts, so that the times are the integration's).
The file's load (read, check and deck line) is timed cold, in a fresh process, apart from the
imports before it (xarray and the package). Reports the
median wall times, their ratio and the load time, beside the machine's one-thread SGEMM rate.

Usage: python benchmarks/bench_modal_file.py [--reps N]. Writes benchmarks/results/modal_file.json.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import pem
from pem.model import build_model
from reliability.commands import run_bridge_export

from _results import REPO, gemm_rate, machine, save

SPEED_KMH = 350.0
LOAD = """
import time, sys
t0 = time.perf_counter()
import xarray
from pem.bridges.modal_file import read_modal_file
t1 = time.perf_counter()
b = read_modal_file(sys.argv[1], eccentricity=2.5, track_height=1.5)
print(t1 - t0, time.perf_counter() - t1, b.n_modes)
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    sgemm = gemm_rate(1)
    case = pem.load_case("paper", {"analysis.speed_kmh": SPEED_KMH})
    with tempfile.TemporaryDirectory() as tmp:
        path = run_bridge_export(case, tmp)
        modal_case = pem.load_case("paper", {"analysis.speed_kmh": SPEED_KMH, "bridge.source": "modal",
                                             "bridge.modal_file": str(path)})
        models = {"built-in": build_model(case), "modal file": build_model(modal_case)}
        times = {k: [] for k in models}
        results = {}
        for _ in range(args.reps):
            for k, m in models.items():
                t = time.perf_counter()
                results[k] = pem.run_pem(m, n_jobs=1, psd_outputs=())
                times[k].append(time.perf_counter() - t)
        r = subprocess.run([sys.executable, "-c", LOAD, str(path)], capture_output=True, text=True, check=True,
                           cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
        import_s, load_s, n_modes = r.stdout.split()
        size = Path(path).stat().st_size
    a, b = results["built-in"], results["modal file"]
    wall = {k: float(np.median(v)) for k, v in times.items()}
    data = dict(speed_kmh=SPEED_KMH, reps=args.reps, n_modes=int(n_modes), file_bytes=size,
                wall_s=wall, wall_all_s=times, ratio_modal_to_builtin=wall["modal file"] / wall["built-in"],
                load_s_fresh_process=float(load_s), import_s_fresh_process=float(import_s),
                max_rel_std_difference=float(np.max(np.abs(a.std - b.std) / np.maximum(np.abs(a.std), 1e-300))))
    save("modal_file", data, machine(sgemm))
    print(f"PEM serial, median of {args.reps}: built-in {wall['built-in']:.2f} s, modal file {wall['modal file']:.2f} s "
          f"(ratio {data['ratio_modal_to_builtin']:.3f}); modal file of {n_modes} modes, {size / 1e6:.2f} MB, "
          f"loads in {float(load_s):.3f} s in a fresh process (after {float(import_s):.2f} s of imports); SGEMM {sgemm:.0f} GFLOP/s one thread")


if __name__ == "__main__":
    main()

"""Benchmark: one deterministic paper-case run at 350 km/h, alone and with extra columns.

The integrator advances every right-hand side with one factorisation per time step
(:mod:`pem.system`), so extra columns (PEM frequencies, MC samples) should cost far less than
a run each. Extra columns here carry harmonic irregularities of random wavelength and type
(1-80 m), which is exactly the work of a pseudo-excitation column.

Usage: python benchmarks/bench_deterministic.py [--extra 1000] [--speed 350]
Writes benchmarks/results/deterministic.json and prints a summary.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time

import numpy as np
from _results import save

from pem.case import load_case
from pem.model import build_model


class HarmonicColumns:
    """Column c: a cosine irregularity of wavenumber k_c (rad/m) in direction type_c."""

    def __init__(self, k, types, speed, amplitude=1e-3):
        self.k, self.types, self.V, self.A = np.asarray(k), np.asarray(types), speed, amplitude

    def __call__(self, t, x):
        C = len(self.k)
        arg = np.outer(x, self.k)  # (n_axles, C)
        s = np.zeros((len(x), 3, C))
        sd = np.zeros_like(s)
        sdd = np.zeros_like(s)
        cols = np.arange(C)
        s[:, self.types, cols] = self.A * np.cos(arg)
        sd[:, self.types, cols] = -self.A * self.k * self.V * np.sin(arg)
        sdd[:, self.types, cols] = -self.A * (self.k * self.V) ** 2 * np.cos(arg)
        return s, sd, sdd


def run(model, n_columns):
    sys_ = model.system
    if n_columns == 1:
        exc, gw = None, None
    else:
        rng = np.random.default_rng(0)
        k = 2 * np.pi / rng.uniform(1.0, 80.0, n_columns)
        types = rng.integers(0, 3, n_columns)
        exc, gw = HarmonicColumns(k, types, sys_.speed), np.r_[1.0, np.zeros(n_columns - 1)]
    t0 = time.perf_counter()
    peak = None
    ev = model.outputs.stream()
    for st in sys_.integrate(model.n_steps, n_columns=n_columns, excitation=exc, gravity_weights=gw):
        y = ev.evaluate(st)
        peak = y if peak is None else np.maximum(peak, y)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--extra", type=int, default=1000, help="extra columns (default 1000)")
    ap.add_argument("--speed", type=float, default=350.0, help="km/h")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    model = build_model(load_case("paper", [f"analysis.speed_kmh={args.speed}"]))
    t_build = time.perf_counter() - t0
    t1 = run(model, 1)
    tn = run(model, 1 + args.extra)
    res = {
        "case": "paper", "speed_kmh": args.speed, "n_steps": model.n_steps,
        "n_dofs": model.system.n_dofs, "n_modes": model.system.n_modes,
        "build_s": round(t_build, 3),
        "one_column_s": round(t1, 3),
        f"{1 + args.extra}_columns_s": round(tn, 3),
        "cost_ratio": round(tn / t1, 2),
        "ratio_vs_separate_runs": round(tn / (t1 * (1 + args.extra)), 5),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
    }
    save("deterministic", res)

if __name__ == "__main__":
    main()

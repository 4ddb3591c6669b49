"""Study: first passage over the crossing, PEM (Rice, Poisson) against Monte Carlo maxima.

The paper case at 350 km/h (grid ``--grid`` points), 2000 Monte Carlo samples; barriers lowered
to the MC quantiles 0.5, 0.8, 0.95, 0.99 of the maxima over the crossing of wheelset 1 (DR, OL
per wheel, FAY) and car 1 (vertical and lateral body acceleration).

Usage: python benchmarks/study_first_passage.py [--grid 100] [--samples 2000]
Writes benchmarks/results/first_passage.json.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _results import save

from montecarlo.runner import run_mc
from pem.case import load_case
from pem.pseudo_excitation import run_pem
from reliability.crossings import first_passage_series

HIST = ("ws1_force_z_left", "ws1_force_z_right", "ws1_force_y", "car1_acc_z", "car1_acc_y")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=100)
    ap.add_argument("--samples", type=int, default=2000)
    args = ap.parse_args()
    case = load_case("paper", [f"track.n_frequencies={args.grid}"])
    t0 = time.perf_counter()
    pem = run_pem(case, n_jobs=2)
    t1 = time.perf_counter()
    mc = run_mc(case, args.samples, seed=21, n_jobs=2, history_outputs=HIST, progress=True)
    t2 = time.perf_counter()
    series = first_passage_series(pem, case, mc)
    rows = []
    for name, (m, pf) in series.items():
        for q in (0.5, 0.8, 0.95, 0.99):
            L = float(np.quantile(m, q))
            p_mc = float(np.mean(m > L))
            se = float(np.sqrt(p_mc * (1 - p_mc) / len(m)))
            p = pf(L)
            rows.append({"series": name, "level": L, "mc": p_mc, "mc_se": se, "poisson": p, "ratio": p / p_mc})
            print(f"{name:24s} level {L:10.4g}  MC {p_mc:.4f} +- {se:.4f}  Poisson {p:.4f}  ratio {p / p_mc:.2f}")
    save("first_passage", {"grid": args.grid, "samples": args.samples, "pem_s": t1 - t0, "mc_s": t2 - t1,
                           "rows": rows})


if __name__ == "__main__":
    main()

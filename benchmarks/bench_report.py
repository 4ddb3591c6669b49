"""Benchmark: the full paper report and a speed sweep on this machine.

``report``: ``run_report`` of the paper case at 250, 300, 350 km/h with 100 Monte Carlo samples
each and 2 jobs (the issue's target: <= 2 minutes), with the time of each stage.
``sweep``: ``run_sweep`` of the paper case over ``--sweep`` (default 200:400:10, 21 speeds) with
2 jobs (target: <= 5 minutes). Peak memory of the parent process (children run in loky workers).

Usage: python benchmarks/bench_report.py [--skip-report] [--skip-sweep] [--sweep 200:400:10]
Writes benchmarks/results/report.json.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time

from _results import save

from pem.case import load_case
from reliability.report import run_report
from reliability.speeds import parse_speeds
from reliability.sweep import run_sweep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-report", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--sweep", default="200:400:10")
    args = ap.parse_args(argv)
    case = load_case("paper")
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_report:
            t = time.perf_counter()
            rep = run_report(case, [250, 300, 350], f"{tmp}/report", n_samples=100, seed=1, n_jobs=2,
                             progress=False, case_name="paper")
            result["report_wall_s"] = round(time.perf_counter() - t, 1)
            result["report_stages_s"] = rep.timings
        if not args.skip_sweep:
            speeds = parse_speeds(args.sweep)
            t = time.perf_counter()
            run_sweep(case, speeds, f"{tmp}/sweep", n_jobs=2, progress=False)
            result["sweep_speeds"] = len(speeds)
            result["sweep_wall_s"] = round(time.perf_counter() - t, 1)
    result["peak_rss_parent_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 3)
    save("report", result)


if __name__ == "__main__":
    main()

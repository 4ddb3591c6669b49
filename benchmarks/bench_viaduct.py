"""Long viaducts: the PEM's cost per second of crossing and its peak memory from 5 to 100 spans.

The paper's train at 300 km/h on the paper's spans: 5, 10 and 11 spans as the model of every span,
20, 50 and 100 spans in the window that moves with the train (``bridge.window_spans``, default
2), which for this train is 11 spans long: so a windowed row's cost is compared with the model of
every span of the window's length as well as with the first row's. Each run is a serial ``run_pem`` in a fresh process (its peak resident memory is the
process's), on a coarse frequency grid (``--n-frequencies``, the cost is linear in it), timed from
the case to the result, the model's build included. The 5-span case runs twice more, with this
code and with the code at ``--against`` (a git revision, default ``main``), alternately, for
their ratio in one run. Reports the wall time, the simulated duration, the time per simulated
second and its ratios to the first row's and to the model of the window's length, the peak memory, beside the machine's one-thread
SGEMM rate.

Usage: python benchmarks/bench_viaduct.py [--spans 5 10 11 20 50 100] [--n-frequencies 32]
[--window-spans 2] [--against main]. Writes benchmarks/results/viaduct.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _results import REPO, gemm_rate, machine, save

SPEED_KMH = 300.0
RUN = """
import json, resource, sys, time
t0 = time.perf_counter()
import pem
from pem.model import build_model, case_bridge
case = pem.load_case("paper", json.loads(sys.argv[1]))
model = build_model(case)
t1 = time.perf_counter()
result = pem.run_pem(model, n_jobs=1, psd_outputs=())
t2 = time.perf_counter()
bridge = case_bridge(case)
print(json.dumps(dict(wall_s=t2 - t0, build_s=t1 - t0, pem_s=t2 - t1, n_steps=model.n_steps,
                      duration_s=model.n_steps * model.system.dt, n_modes=int(model.system.n_modes),
                      window=int(getattr(bridge, "n_window", 0)),
                      peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""


def run(overrides: dict, root: Path) -> dict:
    """One PEM in a fresh process on the code under ``root``."""
    r = subprocess.run([sys.executable, "-c", RUN, json.dumps(overrides)], capture_output=True, text=True,
                       check=True, cwd=root, env={**os.environ, "PYTHONPATH": str(root)})
    return json.loads(r.stdout.splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spans", type=int, nargs="+", default=[5, 10, 11, 20, 50, 100])
    ap.add_argument("--n-frequencies", type=int, default=32)
    ap.add_argument("--window-spans", type=int, default=2)
    ap.add_argument("--against", default="main")  # a git revision
    args = ap.parse_args(argv)
    sgemm = gemm_rate(1)
    base = {"analysis.speed_kmh": SPEED_KMH, "track.n_frequencies": args.n_frequencies}
    rows = []
    for n in args.spans:
        # every span is modelled where the window would not be shorter than the bridge
        row = run({**base, "bridge.n_spans": n, "bridge.window_spans": args.window_spans}, REPO)
        row.update(n_spans=n, window_spans=args.window_spans, s_per_simulated_s=row["pem_s"] / row["duration_s"])
        rows.append(row)
        print(f"{n:4d} spans ({row['window'] or n} in the model, {row['n_modes']} modes): "
              f"{row['wall_s']:.1f} s ({row['build_s']:.1f} s build), {row['duration_s']:.2f} s simulated, "
              f"{row['s_per_simulated_s']:.2f} s per simulated s, peak {row['peak_mb']:.0f} MB", flush=True)
    first = rows[0]["s_per_simulated_s"]
    full = {row["n_spans"]: row["s_per_simulated_s"] for row in rows if not row["window"]}
    for row in rows:
        row["ratio_to_first"] = row["s_per_simulated_s"] / first
        if row["window"] in full:  # against the model of every span of the window's length
            row["ratio_to_window_length"] = row["s_per_simulated_s"] / full[row["window"]]
    # the 5-span case with this code and the other, alternately
    against = {}
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "against"
        subprocess.run(["git", "worktree", "add", "--detach", str(other), args.against], cwd=REPO, check=True,
                       capture_output=True)
        try:
            five = {**base, "bridge.n_spans": 5}
            for code, root in (("this", REPO), ("against", other), ("this", REPO), ("against", other)):
                against.setdefault(code, []).append(run(five, root)["pem_s"])
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(other)], cwd=REPO, capture_output=True)
    ratio = min(against["this"]) / min(against["against"])
    print(f"5 spans, PEM: this code {min(against['this']):.2f} s, {args.against} {min(against['against']):.2f} s "
          f"(ratio {ratio:.3f}); SGEMM {sgemm:.0f} GFLOP/s one thread")
    save("viaduct", dict(speed_kmh=SPEED_KMH, n_frequencies=args.n_frequencies, window_spans=args.window_spans,
                         rows=rows, five_spans_pem_s=against, against=args.against, ratio_to_against=ratio),
         machine(sgemm))


if __name__ == "__main__":
    main()

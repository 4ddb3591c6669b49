"""Convergence study of the PEM in the time step and in the frequency grid, for every output.

For each speed the paper case is run at the default settings (time step dt0, grid of N points),
on a ladder of time steps dt0, dt0/2, dt0/4 (grid N), on a ladder of grids N, 2N, 4N (step dt0),
and once at the finest step on the finest grid (the reference). Per named output:

* the error of sigma(t): max_t |sigma(t) / sigma_ref(t) - 1| over the steps where sigma_ref
  exceeds 5 % of its maximum (elsewhere a ratio means nothing, e.g. the bridge before the train
  arrives), and the error of max_t sigma(t);
* the error of the mean: max_t |mu(t) - mu_ref(t)| / max(|mu_ref(t)|, 0.1 max_t sigma_ref), i.e.
  1 % of the mean, or 1e-3 of the output's sigma scale where the mean is near zero;
* the observed order of convergence in dt, p = log2(e(dt0, dt0/2) / e(dt0/2, dt0/4)) with e the
  sigma difference of successive steps (relative, on the masked steps), and the Richardson
  limit sigma_R = sigma(dt0/4) + (sigma(dt0/4) - sigma(dt0/2)) / (2^2 - 1) of the scheme's
  formal order 2, against which every rung of the ladder is measured too.

Times are matched on the common grid t_k = k dt0 (the finer runs' every 2nd or 4th step).

Usage: python benchmarks/study_convergence.py [--speeds 250 300 350] [--cars 8] [--jobs 2]
       [--set KEY=VALUE ...] [--markdown docs/convergence.md]
Writes benchmarks/results/convergence.json (every output) and, with ``--markdown``, the summary
table (per output kind: the worst bridge output, car and wheelset of each kind).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import numpy as np

from pem.case import load_case
from pem.pseudo_excitation import run_pem

FLOOR = 0.05  # sigma(t) is compared where it exceeds this share of its maximum
MEAN_SCALE = 0.1  # the mean's error is relative to max(|mu|, MEAN_SCALE * max sigma)


def _aligned(res, stride, n):
    return res.std[:, ::stride][:, :n], res.mean[:, ::stride][:, :n]


def sigma_errors(std, ref):
    """Pointwise relative error of sigma (masked where ref is significant) and the error of its
    maximum over time, per output (rows)."""
    point, peak = np.zeros(len(ref)), np.zeros(len(ref))
    for i, (a, b) in enumerate(zip(std, ref)):
        if b.max() <= 0:
            continue
        mask = b > FLOOR * b.max()
        point[i] = np.max(np.abs(a[mask] / b[mask] - 1))
        peak[i] = a.max() / b.max() - 1
    return point, peak


def mean_errors(mean, mean_ref, std_ref):
    scale = np.maximum(np.abs(mean_ref), MEAN_SCALE * std_ref.max(axis=1, keepdims=True))
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(scale > 0, np.abs(mean - mean_ref) / scale, 0.0)
    return e.max(axis=1)


def kind(name):
    """Output kind: 'bridge_acc_z', 'car*_acc_z', 'ws*_force_y', 'span*_deck_acc_z', ..."""
    return re.sub(r"^(car|ws|span)\d+_", r"\1*_", name)


def study_speed(speed, cars, jobs, dts, factors, extra=()):
    base = [f"train.n_cars={cars}", f"analysis.speed_kmh={speed}", *extra]
    case0 = load_case("paper", base)
    dt0, n0 = case0["analysis"]["dt"], case0["track"]["n_frequencies"]
    runs, walls = {}, {}
    plan = [(dt, 1) for dt in dts] + [(dts[0], f) for f in factors[1:]] + [(dts[-1], factors[-1])]
    for dt, f in plan:
        if (dt, f) in runs:
            continue
        case = load_case("paper", base + [f"analysis.dt={dt}", f"track.n_frequencies={f * n0}"])
        t = time.perf_counter()
        runs[(dt, f)] = run_pem(case, n_jobs=jobs, psd_outputs=())
        walls[(dt, f)] = time.perf_counter() - t
        print(f"  {speed:.0f} km/h dt={dt * 1e3:g} ms N={f * n0}: {walls[(dt, f)]:.1f} s", flush=True)
    names = runs[(dt0, 1)].names
    n = min(len(r.time[:: int(round(dt0 / dt))]) for (dt, _), r in runs.items())
    al = {k: _aligned(r, int(round(dt0 / k[0])), n) for k, r in runs.items()}
    ref_s, ref_m = al[(dts[-1], factors[-1])]
    # Richardson limit in dt on the default grid (formal order 2), plus the grid's increment
    s2, s4 = al[(dts[-2], 1)][0], al[(dts[-1], 1)][0]
    rich = s4 + (s4 - s2) / 3.0 + (al[(dt0, factors[-1])][0] - al[(dt0, 1)][0])
    out = {"speed_kmh": speed, "dt0": dt0, "n_frequencies": n0, "names": list(names),
           "wall_s": {f"dt={k[0]:g},N={k[1] * n0}": round(v, 1) for k, v in walls.items()},
           "against_reference": {}, "against_richardson": {}}
    for k, (s, m) in al.items():
        label = f"dt={k[0]:g},N={k[1] * n0}"
        if k == (dts[-1], factors[-1]):
            continue
        point, peak = sigma_errors(s, ref_s)
        out["against_reference"][label] = {"sigma": point.tolist(), "sigma_max": peak.tolist(),
                                           "mean": mean_errors(m, ref_m, ref_s).tolist()}
        point, peak = sigma_errors(s, rich)
        out["against_richardson"][label] = {"sigma": point.tolist(), "sigma_max": peak.tolist()}
    # observed order in dt, per output
    e01, _ = sigma_errors(al[(dts[0], 1)][0], al[(dts[1], 1)][0])
    e12, _ = sigma_errors(al[(dts[1], 1)][0], al[(dts[2], 1)][0])
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where((e01 > 0) & (e12 > 0), np.log2(e01 / e12), np.nan)
    out["observed_order_dt"] = p.tolist()
    return out


HEADER = """# Convergence of the PEM in the time step and the frequency grid

Generated by `python benchmarks/study_convergence.py --markdown docs/convergence.md` (the paper
case, {cars} cars; every output's numbers are in `benchmarks/results/convergence.json`).

Reference: the PEM at a quarter of the default time step on a grid four times finer. Columns:

* *σ(t) error*: max over time of |σ(t)/σ_ref(t) − 1| where σ_ref exceeds 5 % of its maximum,
  at the default settings, for the worst output of the kind (every car, every wheelset);
* *max σ error*: the signed error of max_t σ(t) of that output;
* *mean error*: max over time of |μ − μ_ref| / max(|μ_ref|, 0.1 max_t σ_ref) over the kind;
* *dt/2*, *dt/4*: the σ(t) error with the step halved and quartered on the default grid (so
  *dt/4* is the grid's share of the error); *4N grid*: the default step on the grid four times
  finer (the time step's share);
* *observed order in dt*: log2 of the ratio of successive σ(t) differences of the dt ladder
  (median over the kind; the Newmark rule's formal order is 2).
"""


def markdown(results, cars):
    """The docs page: the method, then per speed and output kind the worst output of the kind."""
    lines = [HEADER.format(cars=cars)]
    for r in results:
        d = f"dt={r['dt0']:g},N={r['n_frequencies']}"
        e = r["against_reference"][d]
        names = r["names"]
        finest = max((k for k in r["against_reference"] if k.startswith(f"dt={r['dt0']:g},")),
                     key=lambda k: int(k.split("N=")[1]))
        lines += [f"### {r['speed_kmh']:.0f} km/h (default dt = {r['dt0'] * 1e3:g} ms, N = "
                  f"{r['n_frequencies']})", "",
                  "| output kind | σ(t) error | max σ error | mean error | σ(t) error, dt/2 | "
                  "σ(t) error, dt/4 | σ(t) error, 4N grid | observed order in dt |",
                  "|---|---|---|---|---|---|---|---|"]
        kinds = {}
        for i, nm in enumerate(names):
            kinds.setdefault(kind(nm), []).append(i)
        dts = sorted({float(k.split(",")[0][3:]) for k in r["against_reference"]}, reverse=True)
        for kd, idx in kinds.items():
            worst = max(idx, key=lambda i: e["sigma"][i])
            cells = [f"{100 * e['sigma'][worst]:.2f} %", f"{100 * e['sigma_max'][worst]:+.2f} %",
                     f"{100 * max(e['mean'][i] for i in idx):.2f} %"]
            for dt in dts[1:]:
                key = f"dt={dt:g},N={r['n_frequencies']}"
                cells.append(f"{100 * max(r['against_reference'][key]['sigma'][i] for i in idx):.2f} %"
                             if key in r["against_reference"] else "—")
            cells.append(f"{100 * max(r['against_reference'][finest]['sigma'][i] for i in idx):.2f} %")
            cells.append(f"{np.nanmedian([r['observed_order_dt'][i] for i in idx]):.2f}")
            lines.append(f"| `{kd}` | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[250.0, 300.0, 350.0])
    ap.add_argument("--cars", type=int, default=8)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--dt-divisors", type=int, nargs=3, default=[1, 2, 4])
    ap.add_argument("--grid-factors", type=int, nargs=3, default=[1, 2, 4])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="case overrides for every run (e.g. a smaller grid for a quick look)")
    ap.add_argument("--markdown", type=Path, help="write the summary table to this file")
    args = ap.parse_args(argv)
    dt0 = load_case("paper", args.set)["analysis"]["dt"]
    dts = [dt0 / d for d in args.dt_divisors]
    results = []
    for v in args.speeds:
        results.append(study_speed(v, args.cars, args.jobs, dts, args.grid_factors, args.set))
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "convergence.json").write_text(json.dumps(results, indent=1) + "\n")
    table = markdown(results, args.cars)
    print(table)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(table + "\n")


if __name__ == "__main__":
    main()

"""A viaduct's window against the model of every span, as the window grows.

A viaduct of ``--spans`` equal spans on the paper's piers (two cars after a 5 m approach, on a
coarse grid) is run as the model of every span and as the window that moves with the train at
each ``bridge.window_spans`` w of ``--window-spans``. Every run has the section of the model of
every span given, so that they differ by the window alone. Per output, while its span is in
the window (outside it a windowed output is zero by definition):

* sigma: max_t |sigma_w(t) - sigma(t)| / max_t sigma(t) (the measure of tests/test_viaduct.py);
* mean: max_t |mu_w(t) - mu(t)| / max_t sqrt(mu(t)^2 + sigma(t)^2);
* peak: |max_t sigma_w / max_t sigma - 1| over the whole run, the largest sigma a report reads;
* envelope: |max_t (|mu_w| + 3 sigma_w) / max_t (|mu| + 3 sigma) - 1|, the three-sigma envelope's
  largest value.

The outputs are grouped (:data:`GROUPS`) and each group's largest value is reported with the
output it belongs to, beside the factor r(w) by which the least attenuated wave of the
viaduct's chain of piers in the group's plane comes back from the window's ends
(:mod:`pem.chain_waves`, Eq. (C.5); the wheel forces and the car bodies, which read the deck
through the rail, are given none). Beside each window, the same measures of the run at w against the run at
w + 1 (where w + 1 is in the study): what the error estimate's window part
(:mod:`pem.discretisation`, one more span on each side) sees of the window's error. Each run's
wall time is serial in this process, as a ratio to the model of every span's.

Usage: python benchmarks/study_window.py [--spans 20] [--window-spans 1 2 3 4 6 8]
[--markdown docs/error_estimate.md]. Writes benchmarks/results/window.json and, with ``--markdown``,
the table between the page's ``<!-- window:begin -->`` and ``<!-- window:end -->``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from _results import load, machine, save
from pem import model as model_mod
from pem.case import load_case
from pem.chain_waves import PLANES, chain_waves
from pem.pseudo_excitation import run_pem

#: The output groups of the table: (title, a test on the output's name, the plane of the chain's
#: waves that carry it or None; a deck acceleration under the track takes the torsion through the
#: track's eccentricity, and the out-of-plane waves travel further).
GROUPS = (
    ("wheel-rail forces", lambda n: n.startswith("ws"), None),
    ("car bodies", lambda n: n.startswith("car"), None),
    ("bridge, vertical", lambda n: n in ("bridge_disp_z", "bridge_acc_z"), "in-plane"),
    ("bridge, lateral and torsional", lambda n: n in ("bridge_disp_y", "bridge_rot_x", "bridge_acc_y",
                                                       "bridge_acc_rx"), "out-of-plane"),
    ("deck accelerations", lambda n: n.endswith("deck_acc_z"), "out-of-plane"),
)
MEASURES = ("sigma", "mean", "peak", "envelope")


def errors(run, ref, inside) -> dict:
    """Per output, the measures of the module docstring of ``run`` against ``ref``; ``inside``
    (name -> boolean mask over the steps) where ``run`` is compared."""
    out = {}
    for i, name in enumerate(ref["names"]):
        sw, sf, mw, mf = run["std"][i], ref["std"][i], run["mean"][i], ref["mean"][i]
        m = inside[name]
        scale = np.sqrt(mf**2 + sf**2).max()
        out[name] = {"sigma": float(np.abs(sw - sf)[m].max() / sf.max()),
                     "mean": float(np.abs(mw - mf)[m].max() / scale),
                     "peak": float(abs(sw.max() / sf.max() - 1)),
                     "envelope": float(abs((np.abs(mw) + 3 * sw).max() / (np.abs(mf) + 3 * sf).max() - 1))}
    return out


def worst(per_output: dict) -> dict:
    """Per group and measure, the largest value and its output."""
    out = {}
    for title, member, _ in GROUPS:
        names = [n for n in per_output if member(n)]
        out[title] = {k: max(((per_output[n][k], n) for n in names), default=(0.0, "")) for k in MEASURES}
    return out


def run(case: dict) -> tuple[dict, float]:
    """(the PEM's names, sigma and mean; its serial wall time)."""
    t0 = time.perf_counter()
    r = run_pem(case, n_jobs=1, psd_outputs=())
    return {"names": list(r.names), "std": np.asarray(r.std), "mean": np.asarray(r.mean)}, time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spans", type=int, default=20)
    ap.add_argument("--window-spans", type=int, nargs="+", default=[1, 2, 3, 4, 6, 8])
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args(argv)
    base = [f"bridge.n_spans={args.spans}", "train.n_cars=2", "analysis.approach_length=5", "track.n_frequencies=32"]
    bridge = model_mod.case_bridge(load_case("paper", base))
    sec = bridge.section
    waves = chain_waves(bridge.parameters, sec)
    given = f"bridge.section={{EI_vertical={sec.EI_vertical!r}, EI_lateral={sec.EI_lateral!r}, GJ={sec.GJ!r}}}"
    info = machine()
    ref, ref_s = run(load_case("paper", [*base, given]))
    runs, rows = {}, []
    for w in sorted(args.window_spans):
        case = load_case("paper", [*base, given, f"bridge.window_spans={w}"])
        res, wall = run(case)
        model = model_mod.build_model(case)
        via = model.system.viaduct
        starts = np.array([model.system.window_start(t) for t in model.times])
        inside = {n: model.outputs.in_window(n, starts) for n in ref["names"]}
        runs[w] = (res, inside)
        rows.append({"window_spans": w, "n_window": via.n_window, "wall_s": wall, "cost_ratio": wall / ref_s,
                     "errors": worst(errors(res, ref, inside))})
        print(f"w = {w}: window of {via.n_window} spans, {wall:.0f} s", flush=True)
    for row in rows:  # what one more span on each side sees
        w = row["window_spans"]
        if w + 1 in runs:
            res, inside = runs[w]
            row["indicator"] = worst(errors(res, runs[w + 1][0], inside))
    for row in rows:
        row["returned"] = {plane: float(waves.returned(plane, row["window_spans"])) for plane in PLANES}
    chain = {plane: {"attenuation_per_span": waves.least[plane][0], "frequency_hz": waves.least[plane][1]}
             for plane in PLANES}
    result = {"n_spans": args.spans, "n_cars": 2, "n_frequencies": 32, "full_wall_s": ref_s, "rows": rows,
              "chain": chain}
    save("window", result, info)
    if args.markdown:
        page = args.markdown.read_text(encoding="utf-8")
        args.markdown.write_text(replace_block(page, markdown(load("window"))), encoding="utf-8")


def _pct(value: float) -> str:
    """A relative error as a percentage, to two figures."""
    v = 100 * value
    return "< 0.01 %" if v < 0.01 else f"{v:.0f} %" if v >= 10 else f"{v:.2g} %"


def markdown(data: dict) -> str:
    """The window table of the documentation from the saved study: per window and group, the
    sigma, mean, peak and envelope errors against the model of every span, and what one more
    span on each side sees of the sigma error; with the machine."""
    m, r = data["machine"], data["results"]
    head = ("| w | window | cost | output | σ(t) | mean | peak σ | envelope | σ(t), w against w + 1 | r(w) |\n"
            "|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for row in r["rows"]:
        for k, (title, _, plane) in enumerate(GROUPS):
            e = row["errors"][title]
            ind = row.get("indicator", {}).get(title)
            first = (f"| {row['window_spans']} | {row['n_window']} spans | {row['cost_ratio']:.2f} "
                     if k == 0 else "| | | ")
            lines.append(first + f"| {title} | {_pct(e['sigma'][0])} | {_pct(e['mean'][0])} | {_pct(e['peak'][0])} "
                         f"| {_pct(e['envelope'][0])} | {_pct(ind['sigma'][0]) if ind else '–'} "
                         f"| {_pct(row['returned'][plane]) if plane else '–'} |")
    chain = "; ".join(f"{plane} {c['attenuation_per_span']:.3g} Np per span at {c['frequency_hz']:.3g} Hz "
                      f"(reach {1 / c['attenuation_per_span']:.3g} spans)" for plane, c in r["chain"].items())
    lines += ["", f"Each value is the group's largest (σ(t) and the mean as tests/test_viaduct.py "
              f"measures them; `benchmarks/study_window.py`). {r['n_spans']} spans of the paper's piers, {r['n_cars']} cars "
              f"after a 5 m approach, {r['n_frequencies']} grid points; cost: the windowed run's serial wall "
              f"time over the model of every span's ({r['full_wall_s']:.0f} s); r(w): the factor by which the least "
              f"attenuated wave of the chain of piers in the group's plane comes back from the window's ends, "
              f"exp(−2 α w), α of `pem.chain_waves` ({chain}). Machine: {m['cpu']}, "
              f"{m['cores']} cores. Commit {m['commit'][:10]}{' (work tree modified)' if m['work_tree_modified'] else ''}, "
              f"{m['date'][:10]}."]
    return "\n".join(lines) + "\n"


def replace_block(page: str, block: str) -> str:
    """``page`` with its window block replaced by ``block``."""
    begin, end = "<!-- window:begin -->\n", "<!-- window:end -->"
    head, rest = page.split(begin)
    return head + begin + block + end + rest.split(end, 1)[1]


if __name__ == "__main__":
    main()

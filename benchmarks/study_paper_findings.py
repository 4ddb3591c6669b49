"""The paper's findings against this implementation (docs/against_the_paper.md).

For the paper case at 350 km/h (Zhang et al. (2021), Section 4), the study computes:

* the dominant frequency of each output that a statement of the paper is about, in every reading
  of its PSD figures (:mod:`reliability.findings`: by excitation frequency from the PEM, by
  response frequency from the Monte Carlo histories of the random part, of the mean, and of the
  total response), and whether it falls in the statement's band;
* the same on variants of the case, one per plausible cause of a difference: the lateral span mode
  at the paper's 25 Hz on the assembled bridge (stiffer piers), the damping (0.5 % and 2 %), a
  point load instead of the rail's load spread, the track on the bridge's centre line, and a
  single car instead of a train of cars a car length apart;
* the normality of the wheel unloading rate and the lateral axle force at their peak steps
  (Shapiro-Wilk on the Monte Carlo samples), the test's power against sums of few random-phase
  cosines at the same sample size, and the same test on a Monte Carlo run with few harmonics;
* the share of Monte Carlo values outside the PEM's three-sigma band per factor against 0.27 %.

Usage: python benchmarks/study_paper_findings.py [--jobs N] [--samples N] [--markdown docs/against_the_paper.md]
Writes benchmarks/results/paper_findings.json and, with ``--markdown``, replaces the block between
the page's markers with the tables of :func:`markdown`.
"""

from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path

import numpy as np

import montecarlo
import pem
import reliability
from pem.model import case_bridge
from reliability import findings
from reliability.factors import FACTORS

from _results import save

SPEED_KMH = 350.0
SEED = 1
ALPHA = 0.01  # level of the normality tests
#: Each variant: a name, what it tests, its overrides of the paper case.
VARIANTS = (
    ("paper case", "the case as built", {}),
    ("stiffer piers", "lateral span mode at the paper's 25 Hz on the assembled bridge (pier E = 100 GPa)",
     {"bridge.pier_youngs_modulus": 1.0e11}),
    ("damping 0.5 %", "half the paper's damping ratio", {"bridge.damping_ratio": 0.005}),
    ("damping 2 %", "twice the paper's damping ratio", {"bridge.damping_ratio": 0.02}),
    ("point load", "the paper's point wheel load (A4) instead of the rail's load spread", {"track.load_spread": 0.0}),
    ("centred track", "the track on the bridge's centre line", {"track.eccentricity": 0.0}),
    ("one car", "a single car: no train of cars a car length apart", {"train.n_cars": 1}),
)
#: The non-Gaussian run of the power check: harmonic superposition on a grid this coarse.
FEW_HARMONICS = 2
POWER_TERMS = (1, 2, 3, 5, 10)
BEGIN, END = "<!-- findings:begin -->", "<!-- findings:end -->"


def _modes(case: dict) -> dict:
    b = case_bridge(case)
    return {cls: float(b.frequencies_hz[b.modes_of_class(cls)[0]])
            for cls in ("span_vertical", "span_torsion", "span_lateral")}


def run_variant(overrides: dict, n_samples: int, jobs: int) -> tuple[dict, object, object]:
    case = pem.load_case("paper", {"analysis.speed_kmh": SPEED_KMH, **overrides})
    res = pem.run_pem(case, n_jobs=jobs)
    mc = montecarlo.run_mc(case, n_samples=n_samples, seed=SEED, n_jobs=jobs)
    return case, res, mc


def factor_claims(case: dict, res, mc) -> tuple[list, list]:
    """Normality at the peak steps, and the common range, from one speed's analysis."""
    a = reliability.analyse(case, res, mc)
    normal, common = [], []
    for (name, side), env in a.envelopes.items():
        common.append(dict(factor=name, side=side, outside_fraction=env.outside_fraction,
                           outside_stderr=env.outside_stderr, expected=findings.GAUSSIAN_OUTSIDE))
        if name == "derailment_coefficient":  # a ratio of normals (Eq. (27)), not claimed Gaussian
            continue
        width = np.where(a.window, env.pem_upper - env.pem_lower, -np.inf)
        k = int(np.argmax(width))
        s = list(FACTORS[name][2]).index(side)
        x = a.samples[name][:, s, k]
        p = findings.normality(x)
        normal.append(dict(factor=name, side=side, time_s=float(res.time[k]), n=int(x.size), p_value=p,
                           rejected=bool(p < ALPHA)))
    return normal, common


def study(jobs: int, n_samples: int) -> dict:
    t0 = time.perf_counter()
    variants, claims = [], {}
    for name, what, overrides in VARIANTS:
        t = time.perf_counter()
        case, res, mc = run_variant(overrides, n_samples, jobs)
        rows = findings.dominant_frequencies(case, res, mc)
        window = findings.span_window(case, res.time)
        variants.append(dict(name=name, tests=what, overrides=overrides, modes_hz=_modes(case),
                             window_s=float(np.ptp(res.time[window])),
                             bands={k: list(v["band"]) for k, v in findings.statement_bands(case).items()},
                             band_names={k: v["names"] for k, v in findings.statement_bands(case).items()},
                             rows=rows.to_dict(orient="records"), wall_s=round(time.perf_counter() - t, 1)))
        if not overrides:
            claims["normality"], claims["common_range"] = factor_claims(case, res, mc)
    few, _ = factor_claims(*run_variant({"track.n_frequencies": FEW_HARMONICS}, n_samples, jobs))
    claims["normality_few_harmonics"] = few
    claims["power"] = [dict(n_terms=k, n=n_samples,
                            power=findings.normality_power(n_samples, k, ALPHA, seed=SEED + k))
                       for k in POWER_TERMS]
    return dict(speed_kmh=SPEED_KMH, n_samples=n_samples, jobs=jobs, seed=SEED, alpha=ALPHA, few_harmonics=FEW_HARMONICS,
                statements=[dict(key=s.key, outputs=list(s.outputs), quote=s.quote) for s in findings.STATEMENTS],
                variants=variants, **claims, wall_s=round(time.perf_counter() - t0, 1))


def _hz(x: float) -> str:
    return "–" if x != x else f"{x:.1f}"


def markdown(data: dict) -> str:
    """The tables of docs/against_the_paper.md from the study's results (``results`` of the JSON)."""
    r = data
    base = r["variants"][0]
    readings = list(findings.READINGS)
    lines = [f"Paper case at {r['speed_kmh']:g} km/h, {r['n_samples']} Monte Carlo samples (seed {r['seed']}); "
             "dominant frequencies in Hz, in bold where they fall in the statement's band on this model, "
             f"marked † where they lie within {100 * findings.BAND:g} % of the frequency the paper names; the bridge mode that "
             "carries the random response's peak in the last column.", ""]
    lines += ["| statement | band | output | " + " | ".join(readings)
              + " | in-band level, excitation | mode at the random response's peak |",
              "|---|---|---|" + "---|" * (len(readings) + 2)]
    quotes = {s["key"]: s["quote"] for s in r["statements"]}
    for s in r["statements"]:
        for j, out in enumerate(s["outputs"]):
            cells = []
            for reading in readings:
                row = next((x for x in base["rows"] if x["output"] == out and x["reading"] == reading), None)
                if row is None:
                    cells.append("–")
                else:
                    v = _hz(row["dominant_hz"]) + ("†" if row["at_paper_hz"] else "")
                    cells.append(f"**{v}**" if row["reproduced"] else v)
            exc = next((x for x in base["rows"] if x["output"] == out and x["reading"] == "excitation"), None)
            cells.append(f"{100 * exc['level_in_band']:.0f} %" if exc else "–")
            rnd = next((x for x in base["rows"] if x["output"] == out and x["reading"] == "random response"), None)
            cells.append(f"{rnd['mode']}, {rnd['mode_hz']:.2f} Hz" if rnd and rnd["mode"] else "–")
            lo, hi = base["bands"][s["key"]]
            said = f"“{quotes[s['key']]}” | {base['band_names'][s['key']]} ({lo:.1f}–{hi:.1f} Hz)" if j == 0 else " | "
            lines.append(f"| {said} | `{out}` | " + " | ".join(cells) + " |")
    lines += ["", "Variants: in how many readings each output's dominant frequency falls in the statement's "
              "band (of the readings that exist for it), then the dominant frequency by excitation frequency "
              "and by response frequency of the random part, in Hz. The window is the time T a wheel is on the "
              "reported span; the response readings resolve frequencies above 2 / T.", "",
              "| variant | what it tests | lateral / torsional mode [Hz] | window [s] | " + " | ".join(
                  f"`{o}`" for s in r["statements"] for o in s["outputs"]) + " |",
              "|---|---|---|---|" + "---|" * sum(len(s["outputs"]) for s in r["statements"])]
    for v in r["variants"]:
        cells = []
        for s in r["statements"]:
            for out in s["outputs"]:
                rows = [x for x in v["rows"] if x["output"] == out]
                hit = sum(x["reproduced"] for x in rows)
                f = {x["reading"]: _hz(x["dominant_hz"]) for x in rows}
                cells.append(f"{hit}/{len(rows)}: {f.get('excitation', '–')} / {f.get('random response', '–')}")
        m = v["modes_hz"]
        lines.append(f"| {v['name']} | {v['tests']} | {m['span_lateral']:.1f} / {m['span_torsion']:.1f} | "
                     f"{v['window_s']:.2f} | " + " | ".join(cells) + " |")
    lines += ["", f"Normality at the peak step (Shapiro–Wilk, rejected below p = {r['alpha']:g}):", "",
              "| factor | side | t [s] | n | p, paper case | p, "
              f"{r['few_harmonics']}-point grid |", "|---|---|---|---|---|---|"]
    few = {(x["factor"], x["side"]): x for x in r["normality_few_harmonics"]}
    for x in r["normality"]:
        y = few[(x["factor"], x["side"])]
        lines.append(f"| {x['factor'].replace('_', ' ')} | {x['side']} | {x['time_s']:.3f} | {x['n']} | "
                     f"{x['p_value']:.3f} | {y['p_value']:.2g} |")
    lines += ["", f"Power of the test at n = {r['n_samples']} against a sum of K random-phase cosines:", "",
              "| K | " + " | ".join(str(p["n_terms"]) for p in r["power"]) + " |",
              "|---|" + "---|" * len(r["power"]),
              "| power | " + " | ".join(f"{p['power']:.2f}" for p in r["power"]) + " |"]
    lines += ["", "The common range: Monte Carlo values outside the PEM's three-sigma band while the wheelset is "
              "on the bridge:", "", "| factor | side | outside | standard error | Gaussian |", "|---|---|---|---|---|"]
    for x in r["common_range"]:
        lines.append(f"| {x['factor'].replace('_', ' ')} | {x['side']} | {100 * x['outside_fraction']:.3f} % | "
                     f"{100 * x['outside_stderr']:.3f} % | {100 * x['expected']:.2f} % |")
    lines += ["", f"The study took {r['wall_s']:.0f} s with {r['jobs']} jobs."]
    return "\n".join(lines)


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between the page's markers replaced by ``block``."""
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise ValueError(f"the page lacks the markers {BEGIN} ... {END}")
    return pattern.sub(lambda _: f"{BEGIN}\n{block}\n{END}", text)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args(argv)
    data = study(args.jobs, args.samples)
    save("paper_findings", data)
    if args.markdown:
        args.markdown.write_text(replace_block(args.markdown.read_text(), markdown(data)))


if __name__ == "__main__":
    main()

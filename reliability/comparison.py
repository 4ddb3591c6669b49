"""PEM against Monte Carlo at one speed: agreement, safety-factor distributions, exceedance,
Table 6 and the three-sigma envelopes (Zhang et al. (2021), Section 3).

:func:`analyse` takes a PEM result and a Monte Carlo result of the same case and returns a
:class:`SpeedAnalysis`, whose tables are pandas DataFrames in SI units:

* ``agreement``: per named output, the largest PEM and Monte Carlo sigma over the run (in the
  output's ``units``) and, over the steps where the PEM sigma exceeds 5 % of its maximum, the
  largest relative difference |sigma_MC - sigma_PEM| / sigma_PEM, the mean ratio, and the
  fraction of those steps where (n - 1) s^2 / sigma^2 lies inside the pointwise 95 % chi^2_{n-1}
  band (0.95 expected when the PEM is right);
* ``gates``: the accuracy gates of :mod:`montecarlo.gates` for the outputs with kept histories;
* ``exceedance``: the largest pointwise probability over the crossing (while the wheelset or car
  is on the bridge; a span's deck over the whole run) of each factor beyond its limit, per
  wheelset (car, span) and side and the largest over them (:mod:`reliability.factors`);
* ``table6`` and ``envelopes`` for the reported wheelset (``outputs.wheelset``), over the steps
  while it is on the bridge (every step after t = 0 on rigid track);
* ``first_passage``: per factor and wheelset, the probability of exceeding the limit at some time
  of the crossing and the 99.85 % extreme value (:mod:`reliability.crossings`), and ``maxima``:
  the distribution of the maximum over the crossing, PEM against the MC per-sample maxima.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

from montecarlo.gates import accuracy_gates
from montecarlo.runner import DEFAULT_HISTORY_OUTPUTS

from .envelopes import three_sigma_envelope
from .factors import FACTORS, sample_factors, static_loads
from .crossings import factor_model, first_passage_table, maximum_comparison
from .sigma_bins import table6 as _table6

__all__ = ["SpeedAnalysis", "analyse", "agreement_table", "exceedance_table", "history_outputs_for"]

SIGNIFICANT = 0.05  # sigma above this fraction of its maximum counts as significant


def history_outputs_for(case: dict, base=None) -> tuple[str, ...]:
    """Monte Carlo history outputs needed by the report: ``base`` (default the runner's) plus the
    forces of the reported wheelset."""
    w = int(case["outputs"]["wheelset"])
    names = list(base or DEFAULT_HISTORY_OUTPUTS)
    if case["bridge"]["rigid"]:
        names = [n for n in names if not n.startswith("bridge_")]
    for c in ("force_z_left", "force_z_right", "force_y"):
        if f"ws{w}_{c}" not in names:
            names.append(f"ws{w}_{c}")
    return tuple(names)


def agreement_table(pem, mc, floor: float = SIGNIFICANT) -> pd.DataFrame:
    """Per output: the largest PEM and MC sigma, max relative sigma difference, mean sigma ratio
    and the fraction of significant steps inside the pointwise 95 % chi^2 band (see the module
    docstring)."""
    n = mc.n_samples
    lo, hi = stats.chi2.ppf([0.025, 0.975], n - 1)
    rows = []
    for name in mc.names:
        i, k = pem.index(name), mc.index(name)
        s_pem, s_mc = pem.std[i], mc.std[k]
        mask = s_pem > floor * s_pem.max() if s_pem.max() > 0 else np.zeros(len(s_pem), bool)
        if not mask.any():
            continue
        r = s_mc[mask] / s_pem[mask]
        X = (n - 1) * r**2
        rows.append({"output": name, "units": mc.units[k], "n_samples": n, "n_steps": int(mask.sum()),
                     "pem_std_max": float(s_pem.max()), "mc_std_max": float(s_mc.max()),
                     "max_rel_std_diff": float(np.abs(r - 1).max()), "mean_std_ratio": float(r.mean()),
                     "frac_in_chi2_band": float(np.mean((X >= lo) & (X <= hi))), "band_level": 0.95})
    return pd.DataFrame(rows)


def exceedance_table(dists: dict, time: np.ndarray, windows: dict | None = None) -> pd.DataFrame:
    """Largest pointwise exceedance probability over the crossing, per wheelset (car, span) and
    side, then the largest over the rows (scope "max"; between equal probabilities, such as all 0
    where the limit is far, the row of the largest three-sigma value |F^-1(Phi(+-3))| over its
    steps). ``windows`` ("wheelset", "car", "span": bool (n, n_t),
    :func:`reliability.crossings.crossing_windows`) limits each row to its steps (a wheelset or car
    while it is on the bridge); default every step."""
    rows = []
    for name, d in dists.items():
        p = d.exceedance()  # (n_rows, n_sides, n_t)
        win = np.ones(p[:, 0].shape, bool) if windows is None else windows[d.rows]
        p = np.where(win[:, None, :], p, 0.0)

        def three_sigma(j, s):
            q = d.select(j + 1).standard_quantiles([-3.0, 3.0])[0, s][:, win[j]]
            return float(np.abs(q).max()) if q.size else 0.0

        best = best_at = best_level = None
        for j in range(p.shape[0]):
            for s, side in enumerate(d.sides):
                it = int(np.argmax(p[j, s]))
                row = {"factor": name, "scope": "each", **d.row_labels(j), "side": side, "limit": d.limit,
                       "probability": float(p[j, s, it]), "time": float(time[it])}
                rows.append(row)
                if best is None or row["probability"] > best["probability"]:
                    best, best_at, best_level = row, (j, s), None
                elif row["probability"] == best["probability"]:
                    if best_level is None:
                        best_level = three_sigma(*best_at)
                    level = three_sigma(j, s)
                    if level > best_level:
                        best, best_at, best_level = row, (j, s), level
        rows.append(dict(best, scope="max"))
    return pd.DataFrame(rows)


@dataclass
class SpeedAnalysis:
    """Everything the report shows for one speed (SI units)."""

    speed: float
    case: dict
    pem: object
    mc: object
    wheelset: int
    window: np.ndarray
    distributions: dict
    acceleration_distributions: dict
    samples: dict
    envelopes: dict
    agreement: pd.DataFrame
    gates: list
    exceedance: pd.DataFrame
    table6: pd.DataFrame
    first_passage: pd.DataFrame
    maxima: dict
    timings: dict = field(default_factory=dict)

    @property
    def speed_kmh(self) -> float:
        return float(self.case["analysis"]["speed_kmh"])


def _series():
    for name, (_, _, sides, _, _) in FACTORS.items():
        for s, side in enumerate(sides):
            yield name, s, side


def analyse(case: dict, pem, mc, *, sigma_scale: float = 1.0) -> SpeedAnalysis:
    """Compare a PEM and a Monte Carlo result of the same case (module docstring).

    ``sigma_scale`` multiplies every PEM sigma of the factor distributions and the gates (1.1 for
    a power check: Table 6 and the gates must then fail)."""
    w = int(case["outputs"]["wheelset"])
    need = [f"ws{w}_force_z_left", f"ws{w}_force_z_right", f"ws{w}_force_y"]
    missing = [h for h in need if h not in mc.history_names]
    if missing:
        raise ValueError(f"Monte Carlo histories lack {missing}; run it with history_outputs "
                         "= reliability.comparison.history_outputs_for(case)")
    time = pem.time
    model = factor_model(pem, case)  # every factor's distribution and process, built once
    window = model.windows["wheelset"][w - 1]
    dists = {k: d for k, d in model.distributions.items() if k in FACTORS}
    accelerations = {k: d for k, d in model.distributions.items() if k not in FACTORS}
    if sigma_scale != 1.0:
        dists = {k: _scaled(d, sigma_scale) for k, d in dists.items()}
    P0, _ = static_loads(case)
    h = [mc.history_names.index(x) for x in need]
    samples = sample_factors(mc.histories[:, h[0]], mc.histories[:, h[1]], mc.histories[:, h[2]], P0[w - 1])
    envelopes, series = {}, {}
    for name, s, side in _series():
        d = dists[name].select(w)
        q = d.standard_quantiles(np.arange(-4, 5))[0, s]  # (9, n_t)
        x = samples[name][:, s]  # (n, n_t)
        series[(name, side)] = (x[:, window], q[:, window])
        mean = d.point_value()[0, s]
        envelopes[(name, side)] = three_sigma_envelope(time, mean, q[[1, 7]], x, window)
    t6 = _table6(series)
    return SpeedAnalysis(
        speed=float(pem.speed), case=case, pem=pem, mc=mc, wheelset=w, window=window,
        distributions=dists, acceleration_distributions=accelerations,
        samples=samples, envelopes=envelopes, agreement=agreement_table(pem, mc),
        gates=accuracy_gates(pem, mc, sigma_scale=sigma_scale),
        exceedance=exceedance_table({**dists, **accelerations}, time, model.windows),
        table6=t6, first_passage=first_passage_table(pem, case, model=model),
        maxima=maximum_comparison(pem, case, samples, w, model=model),
    )


def _scaled(d, k):
    p = dict(d.params)
    for key in ("std", "std_num", "std_den"):
        if key in p:
            p[key] = p[key] * k
    return d.with_params(**p)

"""First passage of the safety factors over the crossing, and their extreme values.

Zhang et al. (2021), end of Section 3: the probability of a factor exceeding its limit at *some*
time grows with the duration, which the pointwise probabilities of :mod:`reliability.factors` do
not answer. Here the PEM's mean mu(t), its rate, sigma(t), sigma of the time derivative and
cov(X, X') (:class:`pem.pseudo_excitation.PEMResult`) feed Rice's crossing rate and the Poisson
(or Vanmarcke) first-passage estimate of :mod:`reliability.first_passage` (docs/statistics.md,
section 3).

Gaussian factors are affine in one output, X = a + b Y, so their statistics follow from those of
Y: mu_X = a + b mu_Y, sigma_X = |b| sigma_Y, mu_X' = b mu_Y', sigma_X' = |b| sigma_Y',
cov(X, X') = b^2 cov(Y, Y'). OL = 1 - P/P0 (b = -1/P0), FAY = 2Q (b = 2), car-body
accelerations (b = 1).

Derailment coefficient. With P > 0 (the wheel is loaded: P/sigma_P ~ 10-20 here), DR = Q/P
crosses a level L upwards exactly when the margin W_L = Q - L P crosses 0 upwards, and crosses
-L downwards when W_-L = Q + L P crosses 0 downwards. W is Gaussian with

    mu_W = mu_Q - L mu_P,    sigma_W^2 = sigma_Q^2 - 2 L c_PQ + L^2 sigma_P^2,
    mu_W' = mu_Q' - L mu_P',  sigma_W'^2 = sigma_Q'^2 - 2 L c_P'Q' + L^2 sigma_P'^2,
    cov(W, W') = c_QQ' - L (c_QP' + c_PQ') + L^2 c_PP',

all from the PEM (``pq_cov``, ``pq_rate_cov``, ``cov_rate``, ``std_rate``); the two streams of
crossings are combined as independent Poisson streams, P_f = 1 - (1 - P_f+)(1 - P_f-). Each is
bounded below by its largest pointwise probability P(W_L(t) > 0) = Phi(mu_W / sigma_W), which is
the exact ratio probability P(DR(t) > L) up to Phi(-mu_P / sigma_P) (a wheel lifting off).

Windows: a wheelset's factors count while it is on the bridge, a car body while any of its
wheelsets is (every step after t = 0 on rigid track).

Vanmarcke's clumping correction (``method="vanmarcke"``, Gaussian factors; ``first_passage_vanmarcke``
in the table) takes the bandwidth q(t) = sqrt(1 - lambda_1^2 / (lambda_0 lambda_2)) of the
evolutionary spectrum (the PEM's ``spectral_moments``); it matters for narrow-band responses such
as the car body.

Extreme values: P(max_t X <= y) = 1 - P_f(y); its quantile (for example 99.85 %, the level of
EN 14363-style assessments) by a bracketed root in y (:func:`reliability.roots.increasing_root`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pem.model import wheelset_windows

from . import first_passage as fp
from .empirical import empirical_maximum_cdf
from .roots import gumbel_gap, increasing_root
from .factors import (FACTORS, acceleration_distributions, deck_outputs, factor_distributions, factor_limits,
                      sample_factors, static_loads)

__all__ = ["ProcessStats", "FactorModel", "factor_model", "output_process", "factor_processes", "derailment_margin",
           "derailment_first_passage", "derailment_maximum_quantile", "crossing_windows",
           "first_passage_table", "maximum_comparison", "MaximumComparison", "first_passage_series",
           "EXTREME_PROBABILITY"]

#: Non-exceedance probability of the reported extreme value (EN 14363-style 99.85 %).
EXTREME_PROBABILITY = 0.9985


@dataclass(frozen=True)
class ProcessStats:
    """Gaussian process statistics, arrays (..., n_time) in the unit of X (rates per s)."""

    time: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    mean_rate: np.ndarray
    std_rate: np.ndarray
    cov_rate: np.ndarray
    bandwidth: np.ndarray | None = None  # Vanmarcke's q(t) in [0, 1], unchanged by affine maps

    @property
    def corr_rate(self) -> np.ndarray:
        return fp.rate_correlation(self.cov_rate, self.std, self.std_rate)

    def affine(self, a, b) -> "ProcessStats":
        """Statistics of a + b X (a, b broadcast against the leading axes)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        q = None if self.bandwidth is None else np.broadcast_to(self.bandwidth, np.broadcast_shapes(
            self.bandwidth.shape, (a + b * self.mean).shape))
        return ProcessStats(self.time, a + b * self.mean, np.abs(b) * self.std, b * self.mean_rate,
                            np.abs(b) * self.std_rate, b * b * self.cov_rate, q)

    def window(self, mask) -> "ProcessStats":
        """The statistics over the contiguous span of steps where ``mask`` is true."""
        idx = np.nonzero(mask)[0]
        sl = slice(idx[0], idx[-1] + 1)
        q = None if self.bandwidth is None else self.bandwidth[..., sl]
        return ProcessStats(self.time[sl], *(getattr(self, k)[..., sl] for k in
                                             ("mean", "std", "mean_rate", "std_rate", "cov_rate")), q)

    def row(self, *index) -> "ProcessStats":
        """The statistics of one series (leading indices), arrays (n_time,)."""
        q = None if self.bandwidth is None else self.bandwidth[index]
        return ProcessStats(self.time, *(getattr(self, k)[index] for k in
                                         ("mean", "std", "mean_rate", "std_rate", "cov_rate")), q)

    def _args(self):
        return self.time, self.mean, self.std, self.mean_rate, self.std_rate, self.corr_rate

    def first_passage(self, barrier, two_sided=False, method: str = "poisson", **kw) -> np.ndarray:
        """P(X beyond the barrier at some time), :func:`reliability.first_passage.first_passage_probability`
        (``method="vanmarcke"`` uses the bandwidth q(t) from the PEM's spectral moments)."""
        if method == "vanmarcke":
            kw["bandwidth"] = self.bandwidth
        return fp.first_passage_probability(barrier, *self._args(), two_sided=two_sided, method=method, **kw)

    def maximum_quantile(self, probability=EXTREME_PROBABILITY, two_sided=False, **kw) -> np.ndarray:
        """Level not exceeded by max_t X (|X| if two-sided) with the given probability."""
        return fp.maximum_quantile(probability, *self._args(), two_sided=two_sided, **kw)


def output_process(pem, names) -> ProcessStats:
    """Statistics of named outputs, stacked in the order given (leading axis of ``names``' shape)."""
    names = np.asarray(names)
    idx = np.vectorize(pem.index, otypes=[int])(names)
    # Vanmarcke's bandwidth of the evolutionary spectrum
    q = fp.bandwidth_factor(pem.std[idx] ** 2, pem.spectral_moments[idx, 0], pem.spectral_moments[idx, 1])
    return ProcessStats(pem.time, pem.mean[idx], pem.std[idx], pem.mean_rate[idx], pem.std_rate[idx],
                        pem.cov_rate[idx], q)


def _wheel_names(n_ws):
    P = np.array([[f"ws{j + 1}_force_z_left", f"ws{j + 1}_force_z_right"] for j in range(n_ws)])
    Q = np.array([[f"ws{j + 1}_force_y"] for j in range(n_ws)])
    return P, Q


def factor_processes(pem, case) -> dict[str, ProcessStats]:
    """Wheel unloading rate (n_ws, 2, n_t), lateral wheel-axle force (n_ws, 1, n_t), car-body
    accelerations (n_cars, 1, n_t) and deck accelerations (n_spans, 1, n_t; not on rigid track), as
    affine maps of the PEM outputs (module docstring)."""
    P0, _ = static_loads(case)
    P, Q = _wheel_names(len(P0))
    n_cars = int(case["train"]["n_cars"])
    deck = deck_outputs(case)
    return {
        "wheel_unloading_rate": output_process(pem, P).affine(1.0, -1.0 / P0[:, None, None]),
        "lateral_axle_force": output_process(pem, Q).affine(0.0, 2.0),
        "car_body_acc_vertical": output_process(pem, [[f"car{c + 1}_acc_z"] for c in range(n_cars)]),
        "car_body_acc_lateral": output_process(pem, [[f"car{c + 1}_acc_y"] for c in range(n_cars)]),
        **({"deck_acceleration": output_process(pem, [[n] for n in deck])} if deck else {}),
    }


@dataclass(frozen=True)
class _WheelForces:
    """P of both wheels and Q of one wheelset, and their cross-covariances, over a window: the
    ingredients of the margins W_L = Q - L P (module docstring), gathered once per wheelset."""

    P: ProcessStats  # (2, n_t)
    Q: ProcessStats  # (1, n_t)
    c_pq: np.ndarray  # (2, n_t) cov(P, Q)
    c_pdq: np.ndarray  # cov(P, Q')
    c_pqd: np.ndarray  # cov(P', Q)
    c_pdqd: np.ndarray  # cov(P', Q')

    @classmethod
    def of(cls, pem, wheelset: int) -> "_WheelForces":
        """One wheelset (1-based) over the whole time: arrays (2, n_t)."""
        j = wheelset - 1
        P = output_process(pem, [f"ws{wheelset}_force_z_left", f"ws{wheelset}_force_z_right"])
        Q = output_process(pem, [f"ws{wheelset}_force_y"])
        covs = (pem.pq_cov[j], *(pem.pq_rate_cov[j, :, m] for m in range(3)))  # (P,Q), (P,Q'), (P',Q), (P',Q')
        return cls(P, Q, *covs)

    @classmethod
    def windowed(cls, pem, wheelsets, masks) -> list[tuple[list[int], "_WheelForces"]]:
        """Wheelsets (1-based) over their windows, stacked in groups of equal window length:
        [(positions in ``wheelsets``, statistics with arrays (n_group, 2, n_window))]."""
        names = np.array([[f"ws{w}_force_z_left", f"ws{w}_force_z_right", f"ws{w}_force_y"] for w in wheelsets])
        F = output_process(pem, names)  # (n, 3, n_t)
        j = np.asarray(wheelsets, dtype=int) - 1
        covs = (pem.pq_cov[j], *(pem.pq_rate_cov[j, :, m] for m in range(3)))
        out = []
        for pos, slices in _window_groups(masks):
            def st(a):
                return np.stack([a[p, ..., sl] for p, sl in zip(pos, slices)])

            P, Q = _stack_rows(F, pos, slices, (slice(0, 2),)), _stack_rows(F, pos, slices, (slice(2, 3),))
            out.append((pos, cls(P, Q, *(st(c) for c in covs))))
        return out

    def margin(self, level) -> ProcessStats:
        """Statistics of W = Q - level P of both wheels: arrays (..., 2, n_t), ``level``
        broadcastable to (..., 2)."""
        P, Q = self.P, self.Q
        L = np.asarray(level, float)[..., None]
        var = Q.std**2 - 2 * L * self.c_pq + L**2 * P.std**2
        var_rate = Q.std_rate**2 - 2 * L * self.c_pdqd + L**2 * P.std_rate**2
        cov = Q.cov_rate - L * (self.c_pqd + self.c_pdq) + L**2 * P.cov_rate
        shape = np.broadcast_shapes(var.shape, P.mean.shape)

        def b(x):
            return np.broadcast_to(x, shape)

        return ProcessStats(P.time, b(Q.mean - L * P.mean), b(np.sqrt(np.maximum(var, 0.0))),
                            b(Q.mean_rate - L * P.mean_rate), b(np.sqrt(np.maximum(var_rate, 0.0))), b(cov))


def derailment_margin(pem, level, wheelset: int) -> ProcessStats:
    """Statistics of W = Q - level P of both wheels of a wheelset (1-based): arrays (..., 2, n_t),
    ``level`` broadcastable to (..., 2)."""
    return _WheelForces.of(pem, wheelset).margin(level)


def _window_groups(masks) -> list[tuple[list[int], list[slice]]]:
    """Rows of ``masks`` (n, n_t) grouped by the length of their (contiguous) window: the
    groups' rows and each row's window, so that equal-length windows are evaluated together."""
    groups: dict[int, list[int]] = {}
    spans = []
    for r, m in enumerate(masks):
        idx = np.nonzero(m)[0]
        spans.append(slice(idx[0], idx[-1] + 1))
        groups.setdefault(idx[-1] + 1 - idx[0], []).append(r)
    return [(rows, [spans[r] for r in rows]) for rows in groups.values()]


def _stack_rows(proc: ProcessStats, rows, slices, inner=()) -> ProcessStats:
    """Rows of ``proc`` (leading axis), each over its own window of equal length, stacked:
    arrays (len(rows), ..., n_window) on the first row's time grid (uniform steps, so every
    window's grid has the same spacing). ``inner``: an index applied after the row."""
    def st(a):
        return np.stack([a[(r, *inner, Ellipsis, sl)] for r, sl in zip(rows, slices)])

    q = None if proc.bandwidth is None else st(proc.bandwidth)
    return ProcessStats(proc.time[slices[0]], *(st(getattr(proc, k)) for k in
                                                 ("mean", "std", "mean_rate", "std_rate", "cov_rate")), q)


def _wheel_forces(pem, case, window, wheelsets):
    win = crossing_windows(case, pem.time)["wheelset"] if window is None else window
    sel = list(range(1, pem.pq_cov.shape[0] + 1)) if wheelsets is None else [int(w) for w in wheelsets]
    return _WheelForces.windowed(pem, sel, win[np.asarray(sel) - 1])


def derailment_first_passage(pem, case, level, window=None, method: str = "poisson",
                             wheelsets=None, *, forces=None) -> np.ndarray:
    """P(|DR| > level at some time in the window) for every wheel, shape (..., n_ws, 2).

    ``level`` broadcastable to (..., n_ws, 2); ``window`` (n_ws, n_t) bool per wheelset (default
    :func:`crossing_windows`); ``wheelsets`` (1-based) restricts the result to those wheelsets.
    ``forces``: the wheelsets' windowed statistics from an earlier call (``_wheel_forces``), for
    repeated evaluation at new levels."""
    if forces is None:
        forces = _wheel_forces(pem, case, window, wheelsets)
    n_sel = sum(len(pos) for pos, _ in forces)
    level = np.asarray(level, float)
    lv = np.broadcast_to(level, np.broadcast_shapes(level.shape, (n_sel, 2)))
    out = np.zeros(lv.shape)
    for pos, wf in forces:  # wheelsets with windows of equal length together
        L = lv[..., pos, :]
        up, dn = wf.margin(L), wf.margin(-L)
        p_up = fp.first_passage_probability(None, *up._args(), lower=-np.inf, upper=0.0, method=method)
        p_dn = fp.first_passage_probability(None, *dn._args(), lower=0.0, upper=np.inf, method=method)
        out[..., pos, :] = p_up + p_dn - p_up * p_dn  # 1 - (1 - p+)(1 - p-), exact for tiny values
    return out


def derailment_maximum_quantile(pem, case, probability=EXTREME_PROBABILITY, window=None,
                                rtol: float = 1e-6, *, model: "FactorModel | None" = None) -> np.ndarray:
    """Level y of every wheel with P(max_t |DR| <= y) = probability, (n_ws, 2): bracketed by
    doubling from the largest pointwise quantile, then :func:`reliability.roots.increasing_root`
    to ``rtol`` of the level. ``model``: the :class:`FactorModel` of ``pem`` (its windows)."""
    if model is not None and window is None:
        win, dist, forces = model.windows["wheelset"], model.distributions["derailment_coefficient"], model.forces
    else:
        win = crossing_windows(case, pem.time)["wheelset"] if window is None else window
        dist = factor_distributions(pem, case)["derailment_coefficient"]
        forces = _wheel_forces(pem, case, win, None)
    # the quantile of the maximum is at least the largest pointwise quantile of |DR|
    q = np.maximum(dist.ppf(0.5 + 0.5 * probability), -dist.ppf(0.5 - 0.5 * probability))
    lo = np.where(win[:, None], q, 0.0).max(axis=-1)
    hi = 2.0 * lo + 1e-9
    for _ in range(60):
        short = 1.0 - derailment_first_passage(pem, case, hi, forces=forces) < probability
        if not short.any():
            break
        hi = np.where(short, 2.0 * hi, hi)
    def gap(y):  # the maximum's CDF is 1 - P_f
        return gumbel_gap(1.0 - derailment_first_passage(pem, case, y, forces=forces), probability)

    return increasing_root(gap, lo, hi, rtol * hi, 60)


def crossing_windows(case, time) -> dict[str, np.ndarray]:
    """Bool masks (n, n_t): ``"wheelset"`` while each wheelset is on the bridge, ``"car"`` while any
    wheelset of each car is (every step after t = 0 on rigid track), ``"span"`` every step after
    t = 0 for each span (its deck vibrates before the train arrives and after it has left)."""
    time = np.asarray(time)
    ws = wheelset_windows(case, time)
    car = ws.reshape(-1, 4, len(time)).any(axis=1)
    span = np.broadcast_to(time > 0, (len(deck_outputs(case)), len(time))).copy()
    return {"wheelset": ws, "car": car, "span": span}


@dataclass(frozen=True, eq=False)
class FactorModel:
    """The safety factors of one PEM result, built once: every factor's pointwise distribution
    (:func:`reliability.factors.factor_distributions` and ``acceleration_distributions``), its
    process (:func:`factor_processes`), the crossing windows (:func:`crossing_windows`) and the
    wheelsets' forces over their windows (the derailment coefficient's first passage). Exceedance,
    first passage, extreme values and the maxima's distribution of a speed derive from it."""

    distributions: dict
    processes: dict
    windows: dict
    forces: list


def factor_model(pem, case) -> FactorModel:
    """The :class:`FactorModel` of a PEM result of ``case``."""
    win = crossing_windows(case, pem.time)
    return FactorModel({**factor_distributions(pem, case), **acceleration_distributions(pem, case)},
                       factor_processes(pem, case), win, _wheel_forces(pem, case, win["wheelset"], None))


def first_passage_table(pem, case, probability: float = EXTREME_PROBABILITY, *,
                        model: FactorModel | None = None) -> pd.DataFrame:
    """Per factor, wheelset (car, span) and side: the limit, the largest pointwise exceedance
    probability, the first-passage probability over the crossing (Poisson) and the extreme value
    not exceeded with ``probability``; then the largest over the rows (scope "max": for the deck,
    the worst span). ``model``: the :class:`FactorModel` of ``pem`` (default: built here)."""
    lim = factor_limits(case)
    model = factor_model(pem, case) if model is None else model
    win, dists, procs = model.windows, model.distributions, model.processes
    rows = []
    for name, d in dists.items():
        w = win[d.rows]
        pointwise = np.where(w[:, None], d.exceedance(), 0.0).max(axis=-1)
        if name == "derailment_coefficient":
            # never below the exact pointwise ratio probability (it equals the margin's to ~Phi(-mu_P/sigma_P))
            pf = np.maximum(derailment_first_passage(pem, case, lim[name], forces=model.forces), pointwise)
            ev = derailment_maximum_quantile(pem, case, probability, model=model)
            pv = np.full(pf.shape, np.nan)  # no bandwidth for the ratio process
        else:
            pf = np.zeros(pointwise.shape)
            pv = np.zeros(pointwise.shape)
            ev = np.zeros(pointwise.shape)
            for grp, slices in _window_groups(w):  # series with windows of equal length together
                sub = _stack_rows(procs[name], grp, slices)
                pf[grp] = sub.first_passage(lim[name], two_sided=d.two_sided)
                pv[grp] = sub.first_passage(lim[name], two_sided=d.two_sided, method="vanmarcke")
                ev[grp] = sub.maximum_quantile(probability, two_sided=d.two_sided, rtol=1e-6)
        best = None
        for j in range(pf.shape[0]):
            for s, side in enumerate(d.sides):
                row = {"factor": name, "scope": "each", **d.row_labels(j), "side": side, "limit": lim[name],
                       "pointwise_max": float(pointwise[j, s]), "first_passage": float(pf[j, s]),
                       "first_passage_vanmarcke": float(pv[j, s]),
                       "extreme_value": float(ev[j, s]), "extreme_probability": probability}
                rows.append(row)
                key = (row["first_passage"], row["extreme_value"])  # ties (e.g. all 0): the larger extreme
                if best is None or key > (best["first_passage"], best["extreme_value"]):
                    best = row
        rows.append(dict(best, scope="max", extreme_value=max(r["extreme_value"] for r in rows
                                                              if r["factor"] == name and r["scope"] == "each")))
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class MaximumComparison:
    """Distribution of the maximum over the crossing of one factor series: PEM (Poisson) against
    the Monte Carlo per-sample maxima (Clopper-Pearson band)."""

    levels: np.ndarray
    pem_cdf: np.ndarray
    mc_maxima: np.ndarray
    mc_cdf: np.ndarray
    mc_lower: np.ndarray
    mc_upper: np.ndarray

    def to_dataframe(self):
        return pd.DataFrame({"level": self.levels, "pem_cdf": self.pem_cdf, "mc_cdf": self.mc_cdf,
                             "mc_lower": self.mc_lower, "mc_upper": self.mc_upper})


def maximum_comparison(pem, case, samples: dict, wheelset: int, n_levels: int = 40, *,
                       model: FactorModel | None = None) -> dict:
    """For the reported wheelset: P(max over its crossing of |DR|, OL, |FAY| <= y), PEM against the
    Monte Carlo maxima of ``samples`` (:func:`reliability.factors.sample_factors`). ``model``: the
    :class:`FactorModel` of ``pem`` (its windows and processes)."""
    w = crossing_windows(case, pem.time)["wheelset"] if model is None else model.windows["wheelset"]
    win = w[wheelset - 1]
    procs = factor_processes(pem, case) if model is None else model.processes
    out = {}
    for name, (_, _, sides, two_sided, _) in FACTORS.items():
        for s, side in enumerate(sides):
            x = samples[name][:, s][:, win]
            m = (np.abs(x) if two_sided else x).max(axis=1)
            span = m.max() - m.min()
            levels = np.linspace(m.min() - 0.1 * span, m.max() + 0.1 * span, n_levels)
            if two_sided:
                levels = np.maximum(levels, 0.0)
            if name == "derailment_coefficient":
                L = np.repeat(levels[:, None, None], 2, axis=2)
                cdf = 1.0 - derailment_first_passage(pem, case, L, w, wheelsets=[wheelset])[:, 0, s]
            else:
                sub = procs[name].window(win).row(wheelset - 1, s)
                cdf = 1.0 - sub.first_passage(levels, two_sided=two_sided)
            emp = empirical_maximum_cdf(m, levels)
            out[(name, side)] = MaximumComparison(levels, cdf, m, emp.cdf, emp.lower, emp.upper)
    return out


def _wheel_series(procs, name, row, side, mask):
    return procs[name].window(mask).row(row, side)


def first_passage_series(pem, case, mc, wheelset: int = 1) -> dict:
    """Monte Carlo maxima over the crossing and the PEM first-passage function of each factor of a
    wheelset (DR and OL per wheel, FAY), of its car body (vertical, lateral acceleration) and, where
    the Monte Carlo kept ``bridge_deck_acc_z``, of the reported span's deck acceleration.

    ``mc`` must keep the histories of ``ws<w>_force_z_left``, ``_right``, ``_y`` and
    ``car<c>_acc_z``, ``_y``. Returns {series: (maxima (n_samples,), P_f(level) -> float)}."""
    w, c = int(wheelset), (int(wheelset) - 1) // 4 + 1
    names = [f"ws{w}_force_z_left", f"ws{w}_force_z_right", f"ws{w}_force_y", f"car{c}_acc_z", f"car{c}_acc_y"]
    H = [mc.histories[:, mc.history_names.index(n)].astype(float) for n in names]
    P0, _ = static_loads(case)
    win = crossing_windows(case, pem.time)
    ww, wc = win["wheelset"][w - 1], win["car"][c - 1]
    f = sample_factors(H[0], H[1], H[2], P0[w - 1])
    procs = factor_processes(pem, case)
    out = {}
    for s, side in enumerate(("left", "right")):
        out[f"DR {side}"] = (np.abs(f["derailment_coefficient"][:, s][:, ww]).max(axis=1),
                             lambda L, s=s: float(derailment_first_passage(pem, case, L, wheelsets=[w])[0, s]))
        so = _wheel_series(procs, "wheel_unloading_rate", w - 1, s, ww)
        out[f"OL {side}"] = (f["wheel_unloading_rate"][:, s][:, ww].max(axis=1),
                             lambda L, so=so: float(so.first_passage(L)))
    sf = _wheel_series(procs, "lateral_axle_force", w - 1, 0, ww)
    out["FAY"] = (np.abs(f["lateral_axle_force"][:, 0][:, ww]).max(axis=1),
                  lambda L: float(sf.first_passage(L, two_sided=True)))
    for k, key in ((3, "car_body_acc_vertical"), (4, "car_body_acc_lateral")):
        sc = _wheel_series(procs, key, c - 1, 0, wc)
        m = np.abs(H[k][:, wc]).max(axis=1)
        out[key] = (m, lambda L, sc=sc: float(sc.first_passage(L, two_sided=True)))
        out[f"{key} (Vanmarcke)"] = (m, lambda L, sc=sc: float(sc.first_passage(L, two_sided=True,
                                                                                  method="vanmarcke")))
    if "bridge_deck_acc_z" in mc.history_names:  # the deck of the reported span, over the whole run
        later = win["span"][0]  # a span's window (every span's is the same)
        sd = output_process(pem, [["bridge_deck_acc_z"]]).window(later).row(0, 0)
        m = np.abs(mc.histories[:, mc.history_names.index("bridge_deck_acc_z")].astype(float)[:, later]).max(axis=1)
        out["deck_acceleration"] = (m, lambda L: float(sd.first_passage(L, two_sided=True)))
    return out

"""Discretisation error estimates of a PEM result: in the time step, in the frequency grid and,
on a viaduct, in its moving window.

A PEM result carries two discretisation errors besides the float rounding: the time step's (the
integrator, :mod:`pem.integrator`) and the frequency grid's (the midpoint rule of the grid,
:class:`pem.spectra.FrequencyGrid`). Each is estimated by Richardson's rule from one run refined
in that parameter alone, with the other held:

    e_dt(t) = (sigma_dt(t) / sigma_dt/2(t) - 1) * 2^p / (2^p - 1),    p = 2
    e_N(t)  = (sigma_N(t) / sigma_2N(t) - 1) * 2^p / (2^p - 1),       p = 2

the estimated relative error of sigma(t) at the run's settings. Both rules are of second order:
Newmark's rule in the step (the velocity update; the pre-warped modes leave no period error of
that order), the midpoint rule in the cell width of the grid coordinate, whose cells the grid of
2N points halves (its edges are nested, :meth:`pem.spectra.FrequencyGrid.make`). The observed
orders of the paper case are 2.0 for the outputs whose error is not negligible
(docs/convergence.md). Refining, not coarsening, keeps the estimate insensitive to the order:
the factor 2^p / (2^p - 1) is 4/3 at p = 2 and 8/7 at p = 3.

The mean (the deterministic run) is estimated from the same step-refined run, whose mean takes
half the mean's step:

    e_mu(t) = (mu_dt(t) - mu_dt/2(t)) * 2^p / (2^p - 1),    p = 1

at first order, since the point loads stepping onto each beam end excite the bridge impulsively
(the smooth part of the mean converges faster, so this errs on the large side).

The scalars per output are the convergence criteria of docs/convergence.md:

* ``std_error``: max over the steps where sigma exceeds 5 % of its maximum of |e_dt + e_N|
  (``std_error_time`` and ``std_error_grid`` the same of each part);
* ``mean_error``: max over time of |e_mu| / max(|mu|, 0.1 max_t sigma), i.e. relative to the
  mean, or to a tenth of the output's sigma scale where the mean is near zero.

An output is flagged where either exceeds :data:`FLAG_LEVEL` (1 %).

A viaduct's moving window (:mod:`pem.viaduct`, ``bridge.window_spans`` = w) is a third
discretisation, of the bridge's extent. Its part is the difference to a run whose window has one
more span on each side (w + 1), with the step and the grid held:

    e_w(t) = sigma_w(t) / sigma_w+1(t) - 1,        e_mu,w(t) = mu_w(t) - mu_w+1(t),

without a Richardson factor: the window's error follows no power law in w (on flexible piers it
need not even decrease, docs/theory.md, *Long viaducts*), so e_w is what one more span on each
side changes, an indicator rather than a bound.  Where the piers carry waves far along the
viaduct (:mod:`pem.chain_waves`: the factor r(w) of Eq. (C.5) by which they come back from the
window's ends is near 1), e_w can be a fraction of the error (docs/error_estimate.md).  It
enters ``std_error`` as |e_dt + e_N| + |e_w| and ``mean_error`` as |e_mu| + |e_mu,w|, and alone as
``std_error_window``.

Cost: the two refined runs are two PEMs of the case, at twice the steps and at twice the grid
points, and each integrates its mean too (at half the mean's step, and at its step): about five
times the run they check with its own cost included; :func:`pem.pseudo_excitation.run_pem` makes
them with ``error_estimate=True`` (the chunks of all three runs in one queue). A viaduct's
window run is one more, of a window two spans longer.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from . import case as case_mod

__all__ = ["ErrorEstimate", "FLAG_LEVEL", "refined_cases", "estimate_errors"]

#: An output whose sigma or mean error estimate exceeds this is flagged.
FLAG_LEVEL = 0.01
#: sigma(t) is assessed where it exceeds this share of its maximum.
SIGMA_FLOOR = 0.05
#: The mean's error is relative to max(|mu|, MEAN_SCALE * max sigma).
MEAN_SCALE = 0.1
#: Orders of convergence of the estimates (module docstring).
SIGMA_ORDER, MEAN_ORDER = 2, 1


def _richardson(order: int) -> float:
    return 2.0**order / (2.0**order - 1.0)


def refined_cases(case: dict, window_section: dict | None = None) -> dict[str, dict]:
    """The validated cases of the refined runs: ``"time"`` at half of ``analysis.dt`` (the
    mean's substeps as they are, so the mean's step halves too; a viaduct's window moving at the
    same instants, ``analysis.window_step`` kept), ``"grid"`` with twice
    ``track.n_frequencies``, and with ``window_section`` (the case's bridge is a viaduct's
    moving window, whose span section this is: ``bridge.section``'s keys) ``"window"`` with one
    more ``bridge.window_spans`` and that section given, so that the two windows differ by
    their length alone (a window calibrates its section on a bridge of its own length)."""
    refine = {  # part -> (table, key, value) of each change
        "time": [("analysis", "dt", float(case["analysis"]["dt"]) / 2)],
        "grid": [("track", "n_frequencies", 2 * int(case["track"]["n_frequencies"]))],
    }
    if window_section is not None:
        refine["time"].append(("analysis", "window_step", case_mod.window_step_s(case)))
        w, most = int(case["bridge"]["window_spans"]), case_mod.SCHEMA["bridge"]["window_spans"].hi
        if w >= most:
            raise case_mod.ParameterError(
                [("bridge.window_spans", str(w)), ("error_estimate", None)],
                f"the window's error estimate runs a window of one more span on each side, so "
                f"bridge.window_spans must be at most {most - 1}")
        refine["window"] = [("bridge", "window_spans", w + 1), ("bridge", "section", dict(window_section))]
    out = {}
    for part, changes in refine.items():
        c = copy.deepcopy(case)
        for table, key, value in changes:
            c[table][key] = value
        out[part] = case_mod.validate_case(c)
    return out


@dataclass(frozen=True)
class ErrorEstimate:
    """Estimated discretisation errors of a PEM result (module docstring), per output.

    Arrays (n_outputs, n_time): ``std_time``, ``std_grid`` (relative errors of sigma(t) from the
    step and from the grid), ``mean_time`` (the mean's error from the step, in the output's
    units). Per output (n_outputs,): ``std_error``, ``std_error_time``, ``std_error_grid``,
    ``mean_error`` (dimensionless, see the module docstring). On a viaduct's window also
    ``std_window`` and ``mean_window`` (n_outputs, n_time), and ``std_error_window``
    (n_outputs,); None elsewhere."""

    names: tuple[str, ...]
    std_time: np.ndarray
    std_grid: np.ndarray
    mean_time: np.ndarray
    std_error: np.ndarray
    std_error_time: np.ndarray
    std_error_grid: np.ndarray
    mean_error: np.ndarray
    std_window: np.ndarray | None = None
    mean_window: np.ndarray | None = None
    std_error_window: np.ndarray | None = None

    @property
    def worst(self) -> np.ndarray:
        """max(std_error, mean_error) per output."""
        return np.maximum(self.std_error, self.mean_error)

    def flagged(self, level: float = FLAG_LEVEL) -> tuple[str, ...]:
        """The outputs whose sigma or mean error estimate exceeds ``level``."""
        return tuple(n for n, w in zip(self.names, self.worst) if w > level)

    def to_dataframe(self):
        """One row per output: ``output``, ``std_error``, ``std_error_time``, ``std_error_grid``,
        (on a viaduct's window) ``std_error_window``, ``mean_error`` (fractions) and ``flagged``
        (above :data:`FLAG_LEVEL`)."""
        # a slow import, kept off the command line's start-up and error path
        import pandas as pd

        window = {} if self.std_error_window is None else {"std_error_window": self.std_error_window}
        return pd.DataFrame({"output": list(self.names), "std_error": self.std_error,
                             "std_error_time": self.std_error_time, "std_error_grid": self.std_error_grid,
                             **window, "mean_error": self.mean_error, "flagged": self.worst > FLAG_LEVEL})

    # ------------------------------------------------------------------ netCDF
    _SERIES = {"std_time": "estimated relative error of std from the time step",
               "std_grid": "estimated relative error of std from the frequency grid",
               "mean_time": "estimated error of the mean from the time step (units of the output)",
               "std_window": "relative change of std with one more window span on each side",
               "mean_window": "change of the mean with one more window span on each side (units of the output)"}
    _SCALARS = {"std_error": "estimated relative error of std (time step, grid and window), max over time",
                "std_error_time": "estimated relative error of std from the time step, max over time",
                "std_error_grid": "estimated relative error of std from the frequency grid, max over time",
                "mean_error": "estimated error of the mean relative to max(|mean|, 0.1 max std), max over time",
                "std_error_window": "relative change of std with one more window span on each side, max over time"}

    def to_variables(self) -> dict:
        """The estimate as xarray variables ``error_<field>`` (dims output[, time]; the
        window's only on a viaduct's window)."""
        out = {f"error_{k}": (("output", "time"), getattr(self, k).astype(np.float32), {"long_name": v})
               for k, v in self._SERIES.items() if getattr(self, k) is not None}
        out.update({f"error_{k}": (("output",), getattr(self, k), {"long_name": v, "units": "1"})
                    for k, v in self._SCALARS.items() if getattr(self, k) is not None})
        return out

    @classmethod
    def from_dataset(cls, ds) -> "ErrorEstimate | None":
        """The estimate from a dataset of :meth:`to_variables` (None if it holds none)."""
        if "error_std_error" not in ds:
            return None
        arr = lambda k: np.asarray(ds[f"error_{k}"].values, dtype=float) if f"error_{k}" in ds else None
        return cls(names=tuple(str(x) for x in ds["output"].values),
                   **{k: arr(k) for k in (*cls._SERIES, *cls._SCALARS)})


def _on_times(a: np.ndarray, stride: int, n_t: int) -> np.ndarray:
    """Columns 0, stride, 2 stride, ... of a, n_t of them (the last repeated where a is shorter)."""
    b = a[:, ::stride][:, :n_t]
    if b.shape[1] < n_t:
        b = np.concatenate([b, np.repeat(b[:, -1:], n_t - b.shape[1], axis=1)], axis=1)
    return b


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b > 0, a / b - 1.0, 0.0)


def _masked_max(e: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return np.where(mask.any(axis=1), np.max(np.where(mask, np.abs(e), 0.0), axis=1), 0.0)


def estimate_errors(result, time_refined, grid_refined, window_refined=None) -> ErrorEstimate:
    """The error estimate of ``result`` from its step-refined and grid-refined runs, and on a
    viaduct's window from its window-refined run (PEM results of :func:`refined_cases`; module
    docstring)."""
    n_t = result.std.shape[1]
    refined = [r for r in (time_refined, grid_refined, window_refined) if r is not None]
    if any(tuple(r.names) != tuple(result.names) for r in refined):
        raise ValueError("the refined runs must have the outputs of the result")
    stride = int(round((result.time[1] - result.time[0]) / (time_refined.time[1] - time_refined.time[0]))) \
        if n_t > 1 else 2
    sigma, mu = result.std, result.mean
    std_time = _relative(sigma, _on_times(time_refined.std, stride, n_t)) * _richardson(SIGMA_ORDER)
    std_grid = _relative(sigma, _on_times(grid_refined.std, 1, n_t)) * _richardson(SIGMA_ORDER)
    mean_time = (mu - _on_times(time_refined.mean, stride, n_t)) * _richardson(MEAN_ORDER)
    peak = sigma.max(axis=1, keepdims=True)
    mask = (sigma > SIGMA_FLOOR * peak) & (peak > 0)
    scale = np.maximum(np.abs(mu), MEAN_SCALE * peak)
    window = {}
    std_all, mean_all = np.abs(std_time + std_grid), np.abs(mean_time)
    if window_refined is not None:
        if window_refined.std.shape != sigma.shape:
            raise ValueError("the window-refined run must have the steps of the result")
        std_window = _relative(sigma, window_refined.std)
        mean_window = mu - window_refined.mean
        window = {"std_window": std_window, "mean_window": mean_window,
                  "std_error_window": _masked_max(std_window, mask)}
        std_all, mean_all = std_all + np.abs(std_window), mean_all + np.abs(mean_window)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_rel = np.where(scale > 0, mean_all / scale, 0.0)
    return ErrorEstimate(
        names=tuple(result.names), std_time=std_time, std_grid=std_grid, mean_time=mean_time,
        std_error=_masked_max(std_all, mask), std_error_time=_masked_max(std_time, mask),
        std_error_grid=_masked_max(std_grid, mask), mean_error=mean_rel.max(axis=1), **window)

"""Figures of the case study (Zhang et al. (2021), Figs. 4-23), from our own runs.

Every function takes results and returns a :class:`matplotlib.figure.Figure` built without a
display (Agg canvas, no pyplot state); the report (:mod:`reliability.report`) saves them. Data are
SI inside; labels use engineering units (mm, kN, m/s^2, km/h: :mod:`reliability.units`).
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter

from pem.io import atomic_write_bytes
from pem.spectra import loglinear_coordinate

from .units import factor_unit, labelled

__all__ = ["plot_statistics", "plot_psd", "plot_table6", "plot_envelopes", "plot_exceedance",
           "plot_sweep", "plot_maxima", "label_of", "save_figure", "frequency_ticks"]

PEM_STYLE = dict(color="black", lw=1.0, label="PEM")
MC_STYLE = dict(color="tab:red", lw=0.8, label="Monte Carlo")


def _figure(n_panels: int, width=10.0, height=2.3, sharex=True):
    fig = Figure(figsize=(width, height * n_panels))
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_panels, 1, sharex=sharex, squeeze=False)[:, 0]
    # fixed margins: constrained layout costs about as much as the drawing
    top = 1 - 0.55 / (height * n_panels)
    fig.subplots_adjust(left=0.11, right=0.95, bottom=0.45 / (height * n_panels) + 0.02, top=top,
                        hspace=0.55)
    return fig, axes


def label_of(long_name: str, units: str) -> tuple[float, str]:
    """The scale from SI to the unit shown and the label ``"long_name [unit]"``
    (:func:`reliability.units.labelled`) of values in the SI unit ``units``."""
    text, scale = labelled(long_name, units)
    return scale, text


def plot_statistics(pem, mc, outputs, statistic: str = "mean", title: str = ""):
    """PEM against Monte Carlo mean or standard deviation over time (Figs. 4-11)."""
    fig, axes = _figure(len(outputs))
    for ax, name in zip(axes, outputs):
        i, k = pem.index(name), mc.index(name)
        scale, lab = label_of(pem.long_names[i].split(" (span")[0], pem.units[i])
        y_pem = (pem.mean if statistic == "mean" else pem.std)[i]
        y_mc = (mc.mean if statistic == "mean" else mc.std)[k]
        ax.plot(pem.time, y_pem * scale, **PEM_STYLE)
        ax.plot(mc.time, y_mc * scale, **MC_STYLE)
        ax.set_ylabel(("mean of\n" if statistic == "mean" else "std of\n") + lab, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_psd(pem, outputs, title: str = ""):
    """Evolutionary PSD S(f, t) of named outputs as time-frequency maps (Figs. 12-15)."""
    fig, axes = _figure(len(outputs), height=2.6)
    f = pem.speed * pem.grid.n  # Hz
    for ax, name in zip(axes, outputs):
        j = pem.psd_names.index(name)
        i = pem.index(name)
        scale, lab = label_of(pem.long_names[i].split(" (span")[0], pem.units[i])
        S = pem.psd[j].astype(float) * 2 * np.pi * scale**2  # per Hz, display units
        t = pem.psd_time
        step = max(1, len(t) // 600)  # average over blocks of steps: ~600 columns are plenty to see
        n = len(t) // step * step
        if step > 1:
            S = S[:, :n].reshape(len(f), -1, step).mean(axis=2)
            t = t[:n].reshape(-1, step).mean(axis=1)
        with np.errstate(divide="ignore"):
            L = np.log10(np.maximum(S, S.max() * 1e-8 if S.max() > 0 else 1e-300))
        m = _frequency_map(ax, t, f, L, pem.grid, pem.speed)
        ax.set_ylabel("f [Hz]")
        ax.set_title(lab, fontsize=8)
        fig.colorbar(m, ax=ax, label="log10 PSD [unit²/Hz]", pad=0.01)
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


#: Labelled ticks of a frequency axis are at least this fraction of the axis apart.
TICK_GAP = 0.1


def frequency_ticks(f_lo: float, f_hi: float, coord) -> tuple[list[float], list[float]]:
    """Labelled and unlabelled ticks (Hz) of a frequency axis from ``f_lo`` to ``f_hi`` drawn in
    the coordinate ``coord(f)`` (log f, or the grid's log-linear coordinate).

    The candidates are k 10^d, k = 1..9. They are labelled in order of roundness (1, 5, 2, then
    the other k; the larger first within a kind) wherever a label keeps :data:`TICK_GAP` of the
    axis from every label already placed, so that labels never crowd where the coordinate is
    logarithmic and still mark the part where it is linear; the other candidates are minor ticks.
    """
    decades = np.arange(np.floor(np.log10(f_lo)), np.ceil(np.log10(f_hi)) + 1)
    cand = [k * 10.0**d for d in decades for k in range(1, 10) if f_lo <= k * 10.0**d <= f_hi]
    span = float(coord(f_hi) - coord(f_lo))
    rank = {1: 0, 5: 1, 2: 2}

    def priority(f):
        k = int(round(f / 10.0 ** np.floor(np.log10(f) + 1e-9)))
        return rank.get(k, 3), -f

    major, placed = [], []
    for f in sorted(cand, key=priority):
        y = float(coord(f))
        if all(abs(y - p) >= TICK_GAP * span for p in placed):
            major.append(f)
            placed.append(y)
    return sorted(major), [f for f in cand if f not in major]


def _frequency_map(ax, t, f, values, grid, speed: float):
    """values (len(f), len(t)) as a time-frequency image on the grid's cells (f = speed n, Hz; speed in m/s).

    The cells are equal in the grid's coordinate (log f, f, or the log-linear u(f)), so the map
    is an image with equal pixels on that axis (``imshow``, several times faster to draw than a
    mesh of quadrilaterals), labelled in Hz at 1, 2, 5 x 10^k (log and log-linear grids)."""
    if len(f) < 2 or len(t) < 2 or grid.spacing not in ("log", "uniform", "loglinear"):
        m = ax.pcolormesh(t, f, values, shading="nearest", cmap="viridis", rasterized=True)
        ax.set_yscale("log")
        return m
    if grid.spacing == "uniform":
        coord = inv = None
    elif grid.spacing == "log":
        coord, inv = np.log10, lambda y: 10.0**y
    else:
        u, u_inv = loglinear_coordinate(grid.knee * speed)  # the same coordinate in f (Hz)
        coord, inv = u, u_inv
    y = np.asarray(f, float) if coord is None else coord(f)
    dt = (t[-1] - t[0]) / (len(t) - 1)
    dy = (y[-1] - y[0]) / (len(y) - 1)
    lo, hi = y[0] - dy / 2, y[-1] + dy / 2
    m = ax.imshow(values, origin="lower", aspect="auto", cmap="viridis", interpolation="nearest",
                  extent=(t[0] - dt / 2, t[-1] + dt / 2, lo, hi))
    if coord is not None:
        major, minor = frequency_ticks(float(inv(lo)), float(inv(hi)), coord)
        ax.yaxis.set_major_locator(FixedLocator([float(coord(f)) for f in major]))
        ax.yaxis.set_minor_locator(FixedLocator([float(coord(f)) for f in minor]))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{float(inv(v)):.3g}"))
    return m


def plot_table6(table, title: str = ""):
    """Expected and observed counts of the ten bins per factor series (Figs. 16-18)."""
    keys = list(dict.fromkeys(zip(table["factor"], table["side"])))
    fig, axes = _figure(len(keys), height=2.0, sharex=False)
    x = np.arange(1, 11)
    for ax, (factor, side) in zip(axes, keys):
        t = table[(table["factor"] == factor) & (table["side"] == side)]
        ax.bar(x - 0.2, t["expected"], width=0.4, color="0.6", label="PEM (expected)")
        ax.bar(x + 0.2, t["observed"], width=0.4, color="tab:red", label="Monte Carlo")
        for xi, o in zip(x, t["observed"]):
            ax.annotate(f"{int(o)}", (xi + 0.2, max(o, 1)), ha="center", va="bottom", fontsize=6)
        ax.set_yscale("log")
        ax.set_ylim(0.5, None)
        verdict = "pass" if bool(t["passed"].iloc[0]) else "FAIL"
        ax.set_title(f"{factor.replace('_', ' ')} ({side}): valid test {verdict}", fontsize=8)
        ax.set_xticks(x)
        ax.set_ylabel("count")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("bin (Table 6)")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_envelopes(envelopes, speeds_kmh, factor_label: str, units: str = "-", title: str = ""):
    """PEM three-sigma band against Monte Carlo min/max and mean +- 3 sigma, one panel per speed
    (Figs. 19-23). ``envelopes``: list of :class:`reliability.envelopes.Envelope`."""
    fig, axes = _figure(len(envelopes), height=2.4, sharex=False)
    scale, lab = label_of(factor_label, units)
    for ax, env, v in zip(axes, envelopes, speeds_kmh):
        t = env.time
        ax.plot(t, env.pem_mean * scale, color="black", lw=0.8, label="PEM mean")
        ax.plot(t, env.pem_lower * scale, color="black", lw=0.8, ls="--", label="PEM 3σ band")
        ax.plot(t, env.pem_upper * scale, color="black", lw=0.8, ls="--")
        ax.plot(t, env.mc_max * scale, color="tab:blue", lw=0.6, label="MC max / min")
        ax.plot(t, env.mc_min * scale, color="tab:blue", lw=0.6)
        ax.plot(t, env.mc_mean * scale, color="tab:red", lw=0.6, label="MC mean ± 3σ")
        ax.plot(t, (env.mc_mean + 3 * env.mc_std) * scale, color="tab:red", lw=0.5, ls=":")
        ax.plot(t, (env.mc_mean - 3 * env.mc_std) * scale, color="tab:red", lw=0.5, ls=":")
        w = np.nonzero(env.window)[0]
        if w.size:
            ax.set_xlim(t[w[0]], t[w[-1]])
        ax.set_title(f"{v:g} km/h: {100 * env.outside_fraction:.3f} % of MC values outside the PEM band "
                     f"(expected {100 * env.expected_outside:.2f} %)", fontsize=8)
        ax.set_ylabel(lab, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_exceedance(analyses, title: str = ""):
    """Pointwise exceedance probability over time, largest over wheelsets and sides, per factor
    and speed (log scale)."""
    names = list(analyses[0].distributions) + list(analyses[0].acceleration_distributions)
    fig, axes = _figure(len(names), height=2.0)
    for ax, name in zip(axes, names):
        for a in analyses:
            d = {**a.distributions, **a.acceleration_distributions}[name]
            p = d.exceedance().max(axis=(0, 1))
            ax.semilogy(a.pem.time, np.maximum(p, 1e-300), lw=0.8, label=f"{a.speed_kmh:g} km/h")
        ax.set_ylim(1e-12, 1)
        ax.set_ylabel("P(exceed)", fontsize=8)
        unit, scale = factor_unit(name)
        ax.set_title(f"{name.replace('_', ' ')} (limit {scale * d.limit:.4g}{'' if unit == '-' else ' ' + unit})",
                     fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_sweep(summary, resonances=(), title: str = ""):
    """Against speed, per factor: pointwise and first-passage exceedance probabilities (left) and
    the extreme value with the limit (right); resonance speeds dashed."""
    factors = list(dict.fromkeys(summary["factor"]))
    fig = Figure(figsize=(11, 2.3 * len(factors)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(factors), 2, squeeze=False, sharex=True)
    fig.subplots_adjust(left=0.08, right=0.97, top=1 - 0.5 / (2.3 * len(factors)), bottom=0.06, hspace=0.5,
                        wspace=0.25)
    speed_label, speed_scale = labelled("speed", "m s-1")
    for row, name in zip(axes, factors):
        t = summary[summary["factor"] == name].sort_values("speed")
        v = t["speed"].to_numpy() * speed_scale
        row[0].semilogy(v, np.maximum(t["pointwise_max"], 1e-300), "o-", ms=3, label="pointwise (max over t)")
        row[0].semilogy(v, np.maximum(t["first_passage"], 1e-300), "s-", ms=3, label="first passage (crossing)")
        row[0].set_ylim(1e-12, 1)
        row[0].set_ylabel("P(exceed)", fontsize=8)
        lab, scale = factor_unit(name)
        row[1].plot(v, t["extreme_value"] * scale, "o-", ms=3, color="tab:green",
                    label=f"{100 * t['extreme_probability'].iloc[0]:.2f} % extreme value")
        row[1].axhline(t["limit"].iloc[0] * scale, color="tab:red", lw=0.8, label="limit")
        row[1].set_ylabel(lab, fontsize=8)
        for ax in row:
            ax.set_title(name.replace("_", " "), fontsize=8)
            ax.grid(alpha=0.3)
            for _, vr, _ in resonances:
                ax.axvline(vr, color="0.5", ls="--", lw=0.7)
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel(speed_label)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_maxima(comparisons, title: str = ""):
    """Distribution of the maximum over the crossing per factor series: PEM (Rice/Poisson) against
    the empirical distribution of the Monte Carlo maxima with its 95 % Clopper-Pearson band."""
    keys = list(comparisons)
    fig, axes = _figure(len(keys), height=2.0, sharex=False)
    for ax, key in zip(axes, keys):
        c = comparisons[key]
        unit, scale = factor_unit(key[0])
        ax.fill_between(c.levels * scale, c.mc_lower, c.mc_upper, color="tab:red", alpha=0.2, step="post",
                        label="MC 95 % band")
        ax.step(c.levels * scale, c.mc_cdf, where="post", color="tab:red", lw=0.8, label="MC maxima")
        ax.plot(c.levels * scale, c.pem_cdf, color="black", lw=1.0, label="PEM (Rice, Poisson)")
        ax.set_ylabel("P(max ≤ y)", fontsize=8)
        ax.set_title(f"{key[0].replace('_', ' ')} ({key[1]}) [{unit}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def save_figure(fig, path) -> None:
    """Write a figure as PNG atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())

r"""The paper's findings, checked: dominant frequencies in every reading, Gaussian factors, and
the common range.

Zhang et al. (2021), Section 4 and conclusions (2)-(3), state what the PSDs of Figs. 12-15 show
and how the safety factors are distributed. Each spectral statement is a :class:`Statement`: an
output, the paper's words, and the frequency band that reads as the statement on this case's
model (the loading frequency V / car length, the model's first lateral or torsional span mode,
the 10-20 Hz band, the car body's first modes). The paper's figures do not say which spectrum
they show, so each statement is checked in every reading its text allows.

Readings
--------
Over the window while a wheel is on the reported span, t in [t_a, t_b] (T = t_b - t_a):

* excitation frequency: the PEM's evolutionary PSD by the excitation frequency f = V n at
  which the track excites the system, averaged over the window,

      S_e(f_k) = (2 pi / T) integral S(omega_k, t) dt,    omega_k = 2 pi V n_k;            (A.1)

* response frequency, the random part: the expected one-sided periodogram of the random part
  r = y - mu over the window, estimated from the Monte Carlo histories,

      S_r(f) = 2 E |integral w(t) r(t) exp(-2 pi i f t) dt|^2 / integral w^2 dt,          (A.2)

  with w a Hann taper and E the average over the samples; the moving loads' modulation of the
  bridge's transfer shows here, and not in (A.1);
* response frequency, the mean: (A.2) of the deterministic response mu(t) (one history);
* response frequency, the total response: (A.2) of y = mu + r.

Each history is detrended over the window (a straight line is removed: the static deflection
under the train is no frequency), and the dominant frequency is the frequency of the largest
density between 2 / T (the periodogram's resolution) and the top of the excitation band.

A statement is reproduced in a reading when that reading's dominant frequency lies in the
statement's band: +-10 % about a named frequency, or the paper's 10-20 Hz, or for the car body
("around the first-order natural frequency") from half the car body's first vertical mode to
twice its second.

Factors
-------
* Gaussianity (conclusion (3)): the Monte Carlo samples of the wheel unloading rate and the
  lateral axle force at the step of their largest PEM sigma in the window, tested by
  Shapiro-Wilk (:func:`normality`). Its power against a non-Gaussian alternative of the kind
  harmonic superposition makes (a sum of K random-phase cosines, excess kurtosis -3 / (2K)) is
  measured at the same sample size (:func:`normality_power`).
* The common range: the share of Monte Carlo values outside the PEM's three-sigma band
  (:mod:`reliability.envelopes`) against 0.27 % of a Gaussian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import signal, stats

from pem import case as case_mod
from pem.model import axle_positions0, case_bridge, case_vehicle_units
from pem.vehicle import vehicle_modes

__all__ = ["Statement", "STATEMENTS", "READINGS", "MODE_TOLERANCE", "CARRIES", "SECTION_COMPONENT", "bridge_mode", "statement_bands", "span_window", "require_span_window", "excitation_spectrum",
           "response_spectrum", "dominant_frequency", "dominant_frequencies", "normality", "normality_power",
           "cosine_sum_sample", "GAUSSIAN_OUTSIDE"]

#: Share of a Gaussian outside mu +- 3 sigma.
GAUSSIAN_OUTSIDE = float(2 * stats.norm.sf(3.0))

#: The readings of a PSD figure (module docstring), in the order of the tables.
READINGS = ("excitation", "random response", "mean response", "total response")

#: Relative half-width of the band about a named frequency.
BAND = 0.10


@dataclass(frozen=True)
class Statement:
    """One finding of the paper on a dominant frequency.

    ``key`` names the band (:func:`statement_bands`), ``outputs`` the outputs it is checked on,
    ``quote`` is the paper's sentence (Zhang et al. (2021), Section 4 or the conclusions) and
    ``paper_hz`` the frequency it names (Hz; None where it names a band or no number)."""

    key: str
    outputs: tuple[str, ...]
    quote: str
    paper_hz: float | None = None


#: The paper's statements on dominant frequencies (Section 4; conclusion (2)).
STATEMENTS = (
    Statement("loading", ("bridge_disp_z", "bridge_acc_z"),
              "For vertical direction, the dominant frequency of bridge is the loading frequency of 3.9 Hz", 3.9),
    Statement("lateral_mode", ("bridge_disp_y", "bridge_acc_y"),
              "the dominant frequencies of the bridge are the lateral natural frequency of 25 Hz", 25.0),
    Statement("torsional_mode", ("bridge_rot_x", "bridge_acc_rx"),
              "[and] the torsional natural frequency of 15 Hz", 15.0),
    Statement("lateral_force", ("ws1_force_y",),
              "the lateral wheel-rail force has a peak in the frequency range 10-20 Hz"),
    Statement("car_body", ("car1_acc_z",),
              "the dominant frequency of the vehicle response is around the first-order natural frequency"),
)

#: Relative distance within which a bridge mode can carry a peak (:func:`bridge_mode`): a few
#: half-power widths 2 zeta of a mode with the paper's 1 % damping.
MODE_TOLERANCE = 0.03

#: A mode carries an output when its shape there is at least this share of the largest mode's.
CARRIES = 0.05

#: Section component (of :meth:`pem.bridge.BridgeModes.section_shapes`: ux, uy, uz, rx, ry, rz)
#: of each mid-span bridge output.
SECTION_COMPONENT = {"bridge_disp_z": 2, "bridge_acc_z": 2, "bridge_disp_y": 1, "bridge_acc_y": 1,
                     "bridge_rot_x": 3, "bridge_acc_rx": 3}


def statement_bands(case: dict) -> dict[str, dict]:
    """Per statement key: ``{"frequency": Hz or None, "band": (lo, hi) Hz, "names": text}``, the
    band that reads as the statement on this case's model (module docstring)."""
    v = case_mod.speed_ms(case)
    out = {}
    lengths = [c.car_length for c in case_mod.cars(case)]
    d = max(dict.fromkeys(lengths), key=lengths.count)  # the length of most cars (the first of a tie)
    f_load = v / d
    out["loading"] = dict(frequency=f_load, names=f"V / car length = {f_load:.2f} Hz")
    bridge = case_bridge(case)
    for key, cls, what in (("lateral_mode", "span_lateral", "first lateral span mode"),
                           ("torsional_mode", "span_torsion", "first torsional span mode")):
        idx = [] if bridge is None else bridge.modes_of_class(cls)
        f = float(bridge.frequencies_hz[idx[0]]) if len(idx) else None
        out[key] = dict(frequency=f, names=f"the model's {what}" + ("" if f is None else f" = {f:.2f} Hz"))
    out["lateral_force"] = dict(frequency=None, band=(10.0, 20.0), names="10-20 Hz")
    vertical = sorted(float(f) for _, unit in case_vehicle_units(case) for f, n in zip(*vehicle_modes(unit))
                      if n in ("car body bounce", "car body pitch"))
    lo, hi = vertical[0] / 2, 2 * vertical[-1]
    out["car_body"] = dict(frequency=vertical[0], band=(lo, hi),
                           names=f"car body bounce and pitch, {vertical[0]:.2f} and {vertical[-1]:.2f} Hz")
    for b in out.values():
        if "band" not in b:
            f = b["frequency"]
            b["band"] = (np.nan, np.nan) if f is None else ((1 - BAND) * f, (1 + BAND) * f)
    return out


def span_window(case: dict, time: np.ndarray) -> np.ndarray:
    """Steps while any wheelset is on the reported span (``outputs.span``), bool (n_time,)."""
    time = np.asarray(time, float)
    if case["bridge"]["rigid"]:
        return time > 0
    start, end = case_mod.span_layout(case).span_extent(case_mod.reported_span(case))
    x = axle_positions0(case)[:, None] + case_mod.speed_ms(case) * time[None, :]
    return np.any((x >= start) & (x <= end), axis=0)


def require_span_window(case: dict, time: np.ndarray) -> np.ndarray:
    """:func:`span_window`, which must hold two steps at least: the findings read the response
    while the train is on the reported span. Else a :class:`pem.case.CaseError` naming
    ``analysis.duration`` and ``outputs.span``, and when the first wheelset reaches the span."""
    window = span_window(case, time)
    if np.count_nonzero(window) >= 2:
        return window
    span = case_mod.reported_span(case)
    start = case_mod.span_layout(case).span_extent(span)[0]
    arrival = (start - float(axle_positions0(case).max())) / case_mod.speed_ms(case)
    raise case_mod.CaseError(
        f"analysis.duration = {case['analysis']['duration']}, outputs.span = {case['outputs']['span']}: the "
        f"findings read the response while the train is on the reported span {span}, which the first wheelset "
        f"reaches at {arrival:.3g} s, and the run ends at {float(np.max(time)):.3g} s; give a longer "
        f"analysis.duration or an earlier outputs.span")


def excitation_spectrum(pem, output: str, window: np.ndarray):
    """(f, S_e) of Eq. (A.1): the excitation frequencies f_k = V n_k (Hz) and the PEM's PSD
    averaged over the window (per Hz, SI units squared)."""
    j = pem.psd_names.index(output)
    t = np.asarray(pem.psd_time, float)
    inside = np.interp(t, pem.time, window.astype(float)) > 0.5
    S = np.asarray(pem.psd[j], float)[:, inside]
    return pem.speed * pem.grid.n, 2 * np.pi * S.mean(axis=1)


def response_spectrum(time: np.ndarray, histories: np.ndarray, window: np.ndarray, pad: int = 8):
    """(f, S) of Eq. (A.2): the one-sided periodogram (per Hz) of ``histories`` (n, n_time) over
    the window with a Hann taper after a linear detrend, averaged over the n histories;
    zero-padded ``pad`` times for the location of the peak."""
    time = np.asarray(time, float)
    dt = float(time[1] - time[0])
    x = signal.detrend(np.atleast_2d(np.asarray(histories, float))[:, window], axis=-1, type="linear")
    w = signal.windows.hann(x.shape[-1], sym=False)
    n_fft = pad * x.shape[-1]
    X = np.fft.rfft(x * w, n=n_fft, axis=-1) * dt
    S = 2 * np.mean(np.abs(X) ** 2, axis=0) / (np.sum(w**2) * dt)
    return np.fft.rfftfreq(n_fft, dt), S


def dominant_frequency(f: np.ndarray, S: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """(frequency of the largest S in [lo, hi], that largest S)."""
    inside = (f >= lo) & (f <= hi)
    if not inside.any() or not np.any(S[inside] > 0):
        return float("nan"), 0.0
    k = np.flatnonzero(inside)[np.argmax(S[inside])]
    return float(f[k]), float(S[k])


def level_at(f: np.ndarray, S: np.ndarray, band: tuple[float, float], peak: float) -> float:
    """Largest S in ``band`` relative to the peak (0 where the band holds no point)."""
    inside = (f >= band[0]) & (f <= band[1])
    return float(S[inside].max() / peak) if inside.any() and peak > 0 else 0.0


def bridge_mode(case: dict, output: str, f_hz: float) -> tuple[str, float] | None:
    """The bridge mode that carries a mid-span output's peak at ``f_hz``.

    Of the modes within :data:`MODE_TOLERANCE` of ``f_hz`` that carry the output (:data:`CARRIES`),
    the one of largest |phi_m(output)| |H_m(omega)|, with phi_m the mode's shape at the reported
    mid-span in the output's section component and H_m = 1 / (omega_m^2 - omega^2 + i c_m omega)
    its modal receptance at omega = 2 pi f (c_m the modal damping coefficient). ``f_hz`` is a
    response frequency: by excitation frequency (Eq. (A.1)) a peak is no mode's, since the moving
    loads carry an excitation frequency to others.

    Returns
    -------
    (description, frequency in Hz) of that mode, or None: ``output`` is no mid-span bridge output,
    the case has no bridge, or no mode is that close (a peak set by the load, not by a mode).
    """
    bridge = case_bridge(case)
    if output not in SECTION_COMPONENT or bridge is None or not np.isfinite(f_hz):
        return None
    f_m = np.asarray(bridge.frequencies_hz, float)
    phi = bridge.section_shapes(np.array([bridge.midspan(case_mod.reported_span(case))]))
    phi = np.abs(phi[SECTION_COMPONENT[output], 0])
    near = np.flatnonzero((np.abs(f_m - f_hz) <= MODE_TOLERANCE * f_hz) & (phi >= CARRIES * phi.max()))
    if not near.size:
        return None
    phi = phi[near]
    w, w_m = 2 * np.pi * f_hz, 2 * np.pi * f_m[near]
    k = near[np.argmax(phi / np.abs(w_m**2 - w**2 + 1j * np.asarray(bridge.damping)[near] * w))]
    return bridge.descriptions[k], float(f_m[k])


def dominant_frequencies(case: dict, pem, mc=None, *, statements=STATEMENTS) -> pd.DataFrame:
    """Per statement, output and reading: the dominant frequency (Hz), the level in the
    statement's band relative to the peak, whether the reading reproduces the statement (its
    dominant frequency in the statement's band on this model), whether it lies within
    :data:`BAND` of the frequency the paper names (``at_paper_hz``), and in the response readings
    the bridge mode that carries the peak (:func:`bridge_mode`; empty where none).

    ``pem``: a :class:`pem.PEMResult` with the statements' outputs among its PSD outputs (their
    mean gives the mean reading); ``mc``: a :class:`montecarlo.MCResult` with their histories
    (the random and total readings; None leaves them out). Frequencies in Hz, SI throughout."""
    bands = statement_bands(case)
    window = require_span_window(case, pem.time)
    f_lo, f_hi = case_mod.excitation_band_hz(case)
    T = float(np.ptp(np.asarray(pem.time)[window]))
    rows = []
    for st in statements:
        b = bands[st.key]
        for out in st.outputs:
            if out not in pem.names:  # a bridge output on rigid track
                continue
            spectra = {}
            if out in pem.psd_names:
                spectra["excitation"] = excitation_spectrum(pem, out, window)
            i = pem.index(out)
            mean = np.asarray(pem.mean[i], float)
            spectra["mean response"] = response_spectrum(pem.time, mean[None, :], window)
            if mc is not None and out in mc.history_names:
                h = np.asarray(mc.histories[:, mc.history_names.index(out)], float)
                spectra["random response"] = response_spectrum(mc.time, h - mean[None, :], window)
                spectra["total response"] = response_spectrum(mc.time, h, window)
            for reading in READINGS:
                if reading not in spectra:
                    continue
                f, S = spectra[reading]
                lo = f_lo if reading == "excitation" else max(2.0 / T, 0.0)
                fd, peak = dominant_frequency(f, S, lo, f_hi)
                mode = None if reading == "excitation" else bridge_mode(case, out, fd)
                rows.append(dict(statement=st.key, output=out, reading=reading, dominant_hz=fd,
                                 band_lo_hz=b["band"][0], band_hi_hz=b["band"][1],
                                 level_in_band=level_at(f, S, b["band"], peak),
                                 reproduced=bool(b["band"][0] <= fd <= b["band"][1]),
                                 at_paper_hz=bool(st.paper_hz is not None
                                                  and abs(fd - st.paper_hz) <= BAND * st.paper_hz),
                                 mode="" if mode is None else mode[0],
                                 mode_hz=float("nan") if mode is None else mode[1]))
    return pd.DataFrame(rows)


def normality(samples: np.ndarray) -> float:
    """Shapiro-Wilk p-value of a sample (small: not Gaussian)."""
    x = np.asarray(samples, float).ravel()
    if x.size < 3 or np.ptp(x) == 0:
        return float("nan")
    return float(stats.shapiro(x).pvalue)


def cosine_sum_sample(n: int, n_terms: int, rng: np.random.Generator) -> np.ndarray:
    """n draws of sum_k cos(theta_k), K = ``n_terms`` independent uniform phases: the value of a
    harmonic superposition of K equal harmonics at one time (excess kurtosis -3 / (2K))."""
    return np.cos(rng.uniform(0.0, 2 * np.pi, size=(n, int(n_terms)))).sum(axis=1)


def normality_power(n: int, n_terms: int, alpha: float, seed: int, trials: int = 400) -> float:
    """Rejection rate of :func:`normality` at level ``alpha`` on ``trials`` samples of size n of
    :func:`cosine_sum_sample` (its power against that alternative; a generator per trial from
    ``SeedSequence(seed)``)."""
    children = np.random.SeedSequence(seed).spawn(trials)
    p = [normality(cosine_sum_sample(n, n_terms, np.random.default_rng(c))) for c in children]
    return float(np.mean(np.asarray(p) < alpha))

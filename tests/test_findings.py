"""reliability.findings: the readings of a PSD figure, the statements' bands, the normality test
and its power, each against a closed form or an independent construction."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal, stats

from montecarlo.runner import run_mc
from pem import case as case_mod
from pem.model import axle_positions0, case_bridge
from pem.pseudo_excitation import run_pem
from reliability import findings
from reliability.comparison import history_outputs_for

DT = 1e-3


def test_periodogram_of_a_sine_peaks_at_its_frequency_and_holds_its_power():
    """A sine of amplitude A at f0: the peak at f0 (to half a zero-padded bin), and Parseval: the
    one-sided density integrates (its end bins once) to sum (w d)^2 / sum w^2 of the tapered,
    detrended history d, which is A^2 / 2 to the detrend's share of a sine over whole periods."""
    t = np.arange(0, 2.0, DT)
    A, f0 = 3.0, 7.0
    x = A * np.sin(2 * np.pi * f0 * t)
    f, S = findings.response_spectrum(t, x[None, :], np.ones(t.size, bool))
    fd, _ = findings.dominant_frequency(f, S, 1.0, 50.0)
    assert abs(fd - f0) <= 0.5 * (f[1] - f[0])
    power = (S.sum() - 0.5 * (S[0] + S[-1])) * (f[1] - f[0])
    d = signal.detrend(x)
    w = signal.windows.hann(t.size, sym=False)
    assert power == pytest.approx(np.sum((w * d) ** 2) / np.sum(w**2), rel=1e-9)
    assert power == pytest.approx(A**2 / 2, rel=0.01)


def test_linear_trend_is_no_frequency():
    """A ramp plus a small sine: the detrended periodogram finds the sine, not the ramp's leakage."""
    t = np.arange(0, 2.0, DT)
    x = 5.0 * t + 0.01 * np.sin(2 * np.pi * 4.0 * t)
    f, S = findings.response_spectrum(t, x[None, :], np.ones(t.size, bool))
    assert findings.dominant_frequency(f, S, 1.0, 50.0)[0] == pytest.approx(4.0, abs=0.1)


def test_random_part_spectrum_of_white_noise_is_flat_at_its_density():
    """White noise of variance s^2 sampled at dt has the one-sided density 2 s^2 dt: the
    sample-averaged periodogram (A.2) gives it to its sampling error (64 histories, each bin a
    chi^2 of 2 x 64 degrees of freedom, averaged over 200 bins)."""
    rng = np.random.default_rng(np.random.SeedSequence(5))
    t = np.arange(0, 1.0, DT)
    x = rng.normal(0.0, 2.0, size=(64, t.size))
    f, S = findings.response_spectrum(t, x, np.ones(t.size, bool), pad=1)
    band = (f > 50) & (f < 450)
    assert S[band].mean() == pytest.approx(2 * 4.0 * DT, rel=0.03)


def test_excitation_spectrum_is_the_window_mean_of_S_per_hz():
    """(A.1) on a made-up result: the mean over the window's PSD steps, times 2 pi (per Hz)."""
    time = np.arange(0, 1.0, 0.01)
    rng = np.random.default_rng(np.random.SeedSequence(3))
    S = rng.uniform(size=(1, 4, 50)).astype(np.float32)
    psd_time = time[::2]
    res = SimpleNamespace(psd_names=("y",), psd=S, psd_time=psd_time, time=time, speed=50.0,
                          grid=SimpleNamespace(n=np.array([0.1, 0.2, 0.3, 0.4])))
    window = (time > 0.3) & (time < 0.7)
    f, Se = findings.excitation_spectrum(res, "y", window)
    inside = (psd_time > 0.3) & (psd_time < 0.7)
    assert np.allclose(f, 50.0 * res.grid.n)
    assert np.allclose(Se, 2 * np.pi * S[0][:, inside].astype(float).mean(axis=1))


def test_span_window_is_the_time_a_wheel_is_on_the_reported_span(small_case):
    case = small_case(8)
    bridge = case_bridge(case)
    span = case_mod.reported_span(case)
    half = 0.5 * case["bridge"]["span_length"] + case["bridge"]["overhang"]
    mid = bridge.midspan(span)
    V = case_mod.speed_ms(case)
    x0 = axle_positions0(case)
    t_on = (mid - half - x0.max()) / V  # the front wheelset reaches the span
    t_off = (mid + half - x0.min()) / V  # the last one leaves it
    time = np.arange(0, case_mod.duration_s(case), DT)
    w = findings.span_window(case, time)
    assert time[w].min() == pytest.approx(t_on, abs=DT)
    assert time[w].max() == pytest.approx(t_off, abs=DT)
    assert np.array_equal(findings.require_span_window(case, time), w)
    short = time[time <= 0.9 * t_on]
    with pytest.raises(case_mod.CaseError, match=rf"the run ends at {short.max():.3g} s") as info:
        findings.require_span_window(case, short)
    assert f"reaches at {t_on:.3g} s" in str(info.value) and "outputs.span" in str(info.value)


def test_statement_bands_name_the_model_frequencies():
    case = case_mod.load_case("paper", {"analysis.speed_kmh": 350.0})
    bands = findings.statement_bands(case)
    V = 350 / 3.6
    assert bands["loading"]["frequency"] == pytest.approx(V / 25.0)
    bridge = case_bridge(case)
    for key, cls in (("lateral_mode", "span_lateral"), ("torsional_mode", "span_torsion")):
        f = bridge.frequencies_hz[bridge.modes_of_class(cls)[0]]
        assert bands[key]["band"] == pytest.approx(((1 - findings.BAND) * f, (1 + findings.BAND) * f))
    assert bands["lateral_force"]["band"] == (10.0, 20.0)
    lo, hi = bands["car_body"]["band"]
    assert lo < 0.5 < 1.5 < hi < 2.0  # half the bounce mode (0.68 Hz) to twice the pitch mode (0.84 Hz)


def test_cosine_sum_has_its_closed_form_kurtosis():
    """sum of K random-phase cosines: variance K / 2, excess kurtosis -3 / (2K); checked to
    five standard errors of the sample kurtosis (sqrt(24 / n))."""
    n = 40_000
    for K in (1, 2, 5):
        x = findings.cosine_sum_sample(n, K, np.random.default_rng(np.random.SeedSequence(K)))
        assert x.var() == pytest.approx(K / 2, rel=5 * np.sqrt(2 / n) * 1.5)
        assert abs(stats.kurtosis(x) + 3 / (2 * K)) < 5 * np.sqrt(24 / n)


def test_normality_test_keeps_its_level_and_has_power():
    """Gaussian samples are rejected at about the level (200 samples of n = 128 at 1 %: at most
    the binomial 99.9 % bound); one cosine (the arcsine law) is rejected nearly always, two well above the level, and the power
    falls as the sum of cosines grows Gaussian."""
    n, alpha = 128, 0.01
    children = np.random.SeedSequence(9).spawn(200)
    p = [findings.normality(np.random.default_rng(c).normal(size=n)) for c in children]
    assert np.sum(np.asarray(p) < alpha) <= stats.binom.ppf(0.999, 200, alpha)
    power = [findings.normality_power(n, K, alpha, seed=K, trials=100) for K in (1, 2, 10)]
    assert power[0] > 0.99 and power[1] > 3 * alpha
    assert power[0] >= power[1] >= power[2]


@pytest.fixture(scope="module")
def small_runs(small_case):
    case = small_case(24)
    res = run_pem(case)
    mc = run_mc(case, 16, seed=2, history_outputs=history_outputs_for(case))
    return case, res, mc


def test_dominant_frequencies_reads_every_available_reading(small_runs):
    """Every statement's output that the runs hold gets each reading; the excitation reading's
    frequency is a grid frequency V n_k, the response readings' lie in the analysed band."""
    case, res, mc = small_runs
    df = findings.dominant_frequencies(case, res, mc)
    f_lo, f_hi = case_mod.excitation_band_hz(case)
    for st in findings.STATEMENTS:
        for out in st.outputs:
            rows = df[df.output == out]
            expect = {"mean response"}
            if out in res.psd_names:
                expect.add("excitation")
            if out in mc.history_names:
                expect |= {"random response", "total response"}
            assert set(rows.reading) == expect, out
    exc = df[df.reading == "excitation"]
    assert np.all(np.isin(np.round(exc.dominant_hz, 9), np.round(res.speed * res.grid.n, 9)))
    assert np.all((df.dominant_hz <= f_hi) & (df.dominant_hz > 0))
    assert np.array_equal(df.reproduced, (df.band_lo_hz <= df.dominant_hz) & (df.dominant_hz <= df.band_hi_hz))


def test_total_reading_is_the_mean_plus_the_random_part(small_runs):
    """The readings are consistent: with r_i = y_i - mu the random parts and rbar their sample mean,
    E|X(mu + r)|^2 = E|X(r)|^2 + |X(mu + rbar)|^2 - |X(rbar)|^2 exactly (the transform, the
    detrend and the taper are linear), so S_total = S_random + S(mu + rbar) - S(rbar)."""
    case, res, mc = small_runs
    out = "bridge_disp_z"
    w = findings.span_window(case, res.time)
    h = mc.histories[:, mc.history_names.index(out)].astype(float)
    mu = res.mean[res.index(out)]
    r = h - mu
    rbar = r.mean(axis=0, keepdims=True)
    _, S_random = findings.response_spectrum(mc.time, r, w)
    _, S_total = findings.response_spectrum(mc.time, h, w)
    _, S_cross = findings.response_spectrum(mc.time, mu + rbar, w)
    _, S_rbar = findings.response_spectrum(mc.time, rbar, w)
    assert np.max(np.abs(S_total - S_random)) > 0.1 * S_total.max()  # the mean shows
    assert np.allclose(S_total, S_random + S_cross - S_rbar, rtol=1e-9, atol=1e-12 * S_total.max())


def test_bridge_mode_names_the_mode_that_carries_the_output(small_case):
    """At each span mode's own frequency the mode is found for the output it carries and not for
    one it does not; a frequency far from every mode, an output of the vehicle and the
    excitation reading get none."""
    case = small_case(24)
    bridge = case_bridge(case)
    shapes = bridge.section_shapes(np.array([bridge.midspan(case_mod.reported_span(case))]))[:, 0]
    for cls, output in (("span_vertical", "bridge_disp_z"), ("span_lateral", "bridge_acc_y"),
                        ("span_torsion", "bridge_rot_x")):
        carried = [k for k in bridge.modes_of_class(cls)
                   if abs(shapes[findings.SECTION_COMPONENT[output], k])
                   >= findings.CARRIES * np.abs(shapes[findings.SECTION_COMPONENT[output]]).max()]
        k = carried[0]
        f = float(bridge.frequencies_hz[k])
        assert findings.bridge_mode(case, output, f) == (bridge.descriptions[k], f), cls
    vertical = bridge.modes_of_class("span_vertical")[0]
    other = findings.bridge_mode(case, "bridge_disp_y", float(bridge.frequencies_hz[vertical]))
    assert other is None or other[0] != bridge.descriptions[vertical]
    f_all = np.asarray(bridge.frequencies_hz)
    gap = np.argmax(np.diff(f_all) / f_all[1:])  # the widest relative gap between two modes
    assert findings.bridge_mode(case, "bridge_disp_z", float(np.sqrt(f_all[gap] * f_all[gap + 1]))) is None
    assert findings.bridge_mode(case, "car1_acc_z", 1.0) is None


def test_rows_flag_the_paper_frequency_and_modes_of_response_readings_only(small_runs):
    case, res, mc = small_runs
    df = findings.dominant_frequencies(case, res, mc)
    assert (df[df.reading == "excitation"]["mode"] == "").all()
    paper = {s.key: s.paper_hz for s in findings.STATEMENTS}
    for _, r in df.iterrows():
        p = paper[r.statement]
        assert r.at_paper_hz == (p is not None and abs(r.dominant_hz - p) <= findings.BAND * p)
        if r["mode"]:
            assert abs(r.mode_hz - r.dominant_hz) <= findings.MODE_TOLERANCE * r.dominant_hz

"""The deck-acceleration check (pem.deck): the filter against its closed form and an independent
discretisation, the code's cut-off, and the filtered outputs of the model."""

import numpy as np
import pytest
from scipy import signal

from cases import small
from pem.case import CaseError, deck_cutoff, load_case
from pem.closed_forms import ss_beam_frequency
from pem.deck import LowPassFilter, bridge_cutoff, code_cutoff, span_cutoff, span_mode_frequencies
from pem.model import build_model, case_bridge, run_deterministic

DT = 1e-3
SMALL = small()
# the deterministic run at the analysis step itself, so that its outputs are the filter's input
AT_DT = SMALL + ["analysis.mean_substeps=1"]


def _scipy_foh(order, cutoff, dt):
    """An independent construction: scipy's analog Butterworth in its state space, with the
    output y - dt^2/12 y'' = (C - dt^2/12 C A^2) x - dt^2/12 C A B u, discretised with scipy's
    first-order hold."""
    b, a = signal.butter(order, 2 * np.pi * cutoff, analog=True)
    A, B, C, _ = signal.tf2ss(b, a)
    k = dt * dt / 12
    return signal.cont2discrete((A, B, C - k * C @ A @ A, -k * C @ A @ B), dt, method="foh")[:4]


@pytest.mark.parametrize("order", range(2, 9))
@pytest.mark.parametrize("cutoff", [5.0, 30.0, 63.0, 240.0])
def test_filter_response_is_the_closed_form(order, cutoff):
    """The recursion's transfer function equals the series (D.5) of the analog Butterworth on the
    linearly interpolated input with the output's correction, and scipy's first-order-hold
    discretisation of the same continuous system; in the pass band it is the analog response
    within (pi f dt)^4 / 15 and the images' share."""
    lp = LowPassFilter.butterworth(order, cutoff, DT)
    f = np.linspace(0.0, 0.499 / DT, 400)
    H = lp.transfer(f)
    # the series' tail beyond n images: (f_c dt)^2 2 / (3 n) at order 2, far less above
    n = 400
    assert np.allclose(H, lp.response(f, n_images=n), rtol=1e-9, atol=(cutoff * DT) ** 2 / n + 1e-12)
    Ad, Bd, Cd, Dd = _scipy_foh(order, cutoff, DT)
    z = np.exp(2j * np.pi * f * DT)
    H_ref = np.array([(Cd @ np.linalg.solve(zi * np.eye(order) - Ad, Bd) + Dd)[0, 0] for zi in z])
    # scipy's state space is in unscaled time (coefficients up to omega_c^N ~ 1e22): at orders 7-8
    # its own gain at f = 0 is off by up to 1e-6, so it checks the construction (a slip in it is of
    # order 1), while the series above is the tight reference
    assert np.allclose(H, H_ref, rtol=0, atol=1e-5)
    band = f <= cutoff
    x = np.pi * f[band] * DT
    loss = x**4 / 15 + 2 * x**2 * (cutoff * DT) ** order  # the hold's residue, and the images' share (sum 1/k^N <= 1.65)
    assert np.all(np.abs(H[band] / lp.analog_response(f[band]) - 1) <= 1.1 * loss + 1e-12)
    assert np.allclose(np.abs(lp.analog_response(f)), lp.analog_magnitude(f), rtol=1e-12)
    assert lp.analog_magnitude(cutoff) == pytest.approx(2**-0.5, rel=1e-12)  # -3 dB at the cut-off


def test_filter_converges_to_the_analog_filter():
    """As dt halves, the discrete response approaches the analog one at fourth order, in the stop
    band too (no frequency is warped)."""
    f = np.array([10.0, 30.0, 60.0, 100.0, 150.0])
    err = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        lp = LowPassFilter.butterworth(4, 30.0, dt)
        err.append(np.abs(lp.transfer(f) / lp.analog_response(f) - 1))
    assert np.all(err[0] / err[1] > 12) and np.all(err[1] / err[2] > 14)
    assert err[0][3] < 1e-3  # 100 Hz at dt = 1 ms


def test_shifted_signals_keep_their_own_filters():
    """Shifting a state's signals by two along an axis (a viaduct's deck rows moving with its
    window) gives signal j the filter of signal j + 2 and the last two a filter at rest: the same
    bits as filtering every signal alone, the two new ones zero until the shift."""
    lp = LowPassFilter.butterworth(4, 30.0, DT)
    x = np.random.default_rng(2).standard_normal((3, 8, 400))
    x[:, 6:, :150] = 0.0  # signals 6 and 7 enter at the shift
    alone = lp.state((3, 8))
    ref = x.copy()
    for i in range(x.shape[-1]):
        alone.step(ref[..., i])
    shifted = lp.state((3, 6))
    got = np.empty((3, 6, 400))
    for i in range(x.shape[-1]):
        if i == 150:
            shifted.shift(1, 2)
        got[..., i] = x[:, :6, i] if i < 150 else x[:, 2:, i]
        shifted.step(got[..., i])
    assert np.array_equal(got[..., :150], ref[:, :6, :150])
    assert np.array_equal(got[..., 150:], ref[:, 2:, 150:])
    with pytest.raises(ValueError, match="count = -1"):
        shifted.shift(1, -1)


def test_an_input_jump_is_the_filter_started_from_the_right_hand_value():
    """Eq. (D.6): a filter at rest under zero input whose input jumps at step m by delta and runs
    on linearly from there is the filter started at rest from delta (its first value is the
    right-hand limit of a jump from rest), to rounding; and, the filter being linear, on top of a
    history the jump adds that response to the history's own (its input running on from its
    last value to zero)."""
    lp = LowPassFilter.butterworth(4, 30.0, DT)
    rng = np.random.default_rng(3)
    m, n = 60, 300
    delta, after = rng.standard_normal((2, 5)), rng.standard_normal((2, 5, n))
    fresh = lp.state((2, 5))
    ref = np.concatenate([delta[..., None], after], axis=-1)
    for i in range(n + 1):
        fresh.step(ref[..., i])
    scale = np.abs(ref).max()
    for before in (np.zeros((2, 5, m + 1)), rng.standard_normal((2, 5, m + 1))):
        jumped, alone = lp.state((2, 5)), lp.state((2, 5))
        y = np.concatenate([before, after], axis=-1)
        z = np.concatenate([before, np.zeros_like(after)], axis=-1)
        for i in range(m + n + 1):
            if i == m + 1:
                jumped.input_jump(delta)
            jumped.step(y[..., i])
            alone.step(z[..., i])
        np.testing.assert_allclose(y[..., m + 1:] - z[..., m + 1:], ref[..., 1:], rtol=0, atol=1e-12 * scale)
    with pytest.raises(ValueError, match="before the first step"):
        lp.state((2, 5)).input_jump(delta)


def test_filter_state_is_the_recursion_of_the_discretised_system():
    """Stepped through a random signal (a batch of signals in one state), the state gives scipy's
    simulation of its own first-order-hold system, in float64 to rounding and float32 to its
    precision."""
    lp = LowPassFilter.butterworth(4, 30.0, DT)
    x = np.random.default_rng(1).standard_normal((3, 5, 4000))
    x[..., 0] = 0.0  # scipy's simulation starts its state at zero, which is at rest for u_0 = 0
    sys_ = _scipy_foh(4, 30.0, DT) + (DT,)
    ref = np.array([[signal.dlsim(sys_, xi)[1][:, 0] for xi in row] for row in x])
    for dtype, tol in ((np.float64, 1e-10), (np.float32, 2e-5)):
        st = lp.state((3, 5), dtype)
        y = np.empty_like(x)
        for i in range(x.shape[-1]):
            xi = x[..., i].astype(dtype)
            st.step(xi)
            y[..., i] = xi
        assert np.max(np.abs(y - ref)) < tol * np.max(np.abs(ref)), dtype


@pytest.mark.parametrize("order", [2, 4, 7])
def test_filter_starts_at_rest(order):
    """A unit step from t = 0 (the input 1 at the first step already) gives the analog filter's
    step response from rest, within the output's correction dt^2/12 |y''| (y'' <= omega_c^2 here)
    and the hold's second-order error."""
    lp = LowPassFilter.butterworth(order, 30.0, DT)
    st = lp.state((1,))
    y = np.empty(400)
    for i in range(len(y)):
        v = np.array([1.0])
        st.step(v)
        y[i] = v[0]
    b, a = signal.butter(order, 2 * np.pi * 30.0, analog=True)
    _, ref = signal.step((b, a), T=np.arange(len(y)) * DT)
    assert abs(y[0]) < 1e-12 if order > 2 else abs(y[0]) < 0.01
    tol = (2 * np.pi * 30.0 * DT) ** 2 / 12 * 1.5
    assert np.max(np.abs(y - ref)) < tol, (np.max(np.abs(y - ref)), tol)


def test_stream_takes_every_step_once_in_order(deterministic):
    """The deck rows' state needs every step once, in order: a repeated step is refused."""
    case, model, _ = deterministic
    ev = model.outputs.stream()
    states = model.system.integrate(3)
    st = next(states)
    ev.evaluate(st)
    with pytest.raises(ValueError, match="every step once, in order"):
        ev.evaluate(st)


@pytest.mark.parametrize("f", [3.0, 30.0, 60.0])
def test_filtered_sinusoid_has_the_closed_form_amplitude(f):
    """A sampled sinusoid, once the start transient has died out, comes out scaled and delayed by
    the series (D.5)."""
    lp = LowPassFilter.butterworth(4, 30.0, DT)
    t = np.arange(20000) * DT
    x = np.cos(2 * np.pi * f * t)
    st = lp.state((1,))
    y = np.empty_like(x)
    for i, xi in enumerate(x):
        v = np.array([xi])
        st.step(v)
        y[i] = v[0]
    H = complex(lp.response(f))
    tail = slice(10000, None)
    assert np.allclose(y[tail], np.abs(H) * np.cos(2 * np.pi * f * t[tail] + np.angle(H)), atol=1e-9)


def test_filter_refuses_a_cutoff_at_or_above_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        LowPassFilter.butterworth(4, 500.0, DT)
    with pytest.raises(ValueError, match="order"):
        LowPassFilter.butterworth(1, 30.0, DT)


@pytest.mark.parametrize("fv, fl, ft, f3, fc", [
    (7.0, 25.0, 15.0, 25.0, 30.0),     # the paper's span: 7, 15, 25 Hz -> the 30 Hz floor
    (25.0, 45.0, 15.0, 30.0, 37.5),    # modes 15, 25, 30 (torsion n = 2): 1.5 f1 governs
    (12.0, 80.0, 70.0, 70.0, 70.0),    # modes 12, 48, 70: the third mode governs
    (3.0, 100.0, 100.0, 27.0, 30.0),   # modes 3, 12, 27 (bending n = 1, 2, 3)
])
def test_code_cutoff(fv, fl, ft, f3, fc):
    """EN 1990 A2.4.4.2.1(4)P: the greatest of 30 Hz, 1.5 f1 and f3, f3 the third of the span's
    bending (n^2 f) and torsional (n f) modes."""
    assert span_mode_frequencies(fv, fl, ft)[2] == pytest.approx(f3)
    assert span_cutoff(fv, fl, ft) == pytest.approx(fc)
    assert code_cutoff(fv, f3) == pytest.approx(fc)


def test_cutoff_of_unequal_spans_is_the_shortest_spans():
    """Spans of 20, 32 and 20 m with the paper's targets on the 32 m span: the 20 m spans have
    the same section, so their modes are 7 (32/20)^2 = 17.92 Hz vertical, 15 (32/20) = 24 Hz
    torsional and 25 (32/20)^2 = 64 Hz lateral; the third is the second torsional, 48 Hz, which is
    the cut-off; the model's filter takes the same."""
    case = load_case("paper", ["bridge.span_lengths=[20, 32, 20]"])
    assert deck_cutoff(case) == pytest.approx(48.0)
    assert bridge_cutoff(case_bridge(case)) == pytest.approx(48.0)
    given = load_case("paper", ["bridge.span_lengths=[20, 32, 20]", "bridge.section={EI_vertical=1e12}"])
    f1 = ss_beam_frequency(1, 20.0, 1e12, 42000.0)
    assert deck_cutoff(given) == pytest.approx(max(30.0, 1.5 * f1, sorted([f1, 4 * f1, 24.0, 48.0, 64.0])[2]))


def test_case_cutoff_and_its_check():
    case = load_case("paper")
    assert deck_cutoff(case) == 30.0
    assert deck_cutoff(load_case("paper", ["outputs.deck_filter_cutoff=45"])) == 45.0
    with pytest.raises(CaseError, match=r"outputs.deck_filter_cutoff = 600(\.0)?: must be below the Nyquist"):
        load_case("paper", ["outputs.deck_filter_cutoff=600"])
    with pytest.raises(CaseError, match=r"outputs.deck_filter_cutoff = 0 \(the code's cut-off of the shortest span, 30 Hz\)"):
        load_case("paper", ["analysis.dt=0.02", "analysis.speed_kmh=10", "track.wavelength_min=5"])
    with pytest.raises(CaseError, match=r"must not exceed bridge.mode_cutoff = 25"):
        load_case("paper", ["bridge.mode_cutoff=25"])
    assert deck_cutoff(load_case("paper", ["bridge.mode_cutoff=25", "outputs.deck_filter_cutoff=20"])) == 20.0


@pytest.fixture(scope="module")
def deterministic():
    case = load_case("paper", AT_DT)
    model = build_model(case)
    return case, model, run_deterministic(model)


def test_deck_outputs_are_the_filtered_acceleration_under_the_track(deterministic):
    """At the reported span's mid-span, the deck row is the filter (scipy's simulation) of the unfiltered
    vertical acceleration under the track, acc_z + e acc_rx, from the section-centre outputs;
    every span has its row, and the reported span's equals its span row."""
    case, model, res = deterministic
    o = model.outputs
    e = case["track"]["eccentricity"]
    y = res.values.T
    raw = y[:, o.index("bridge_acc_z")] + e * y[:, o.index("bridge_acc_rx")]
    ref = signal.dlsim(_scipy_foh(4, 30.0, case["analysis"]["dt"]) + (case["analysis"]["dt"],), raw)[1][:, 0]
    got = y[:, o.index("bridge_deck_acc_z")]
    assert np.max(np.abs(got - ref)) < 1e-9 * np.max(np.abs(ref))
    span = (case["bridge"]["n_spans"] + 1) // 2
    # the same shapes in two rows of one product: equal to rounding (BLAS may round rows alike or not)
    np.testing.assert_allclose(got, y[:, o.index(f"span{span}_deck_acc_z")], rtol=0, atol=1e-12 * np.abs(got).max())
    assert [n for n in o.names if n.endswith("_deck_acc_z")] == ["bridge_deck_acc_z", "span1_deck_acc_z",
                                                                 "span2_deck_acc_z"]
    # the filter takes out content the unfiltered acceleration has (the wheels' passing above 30 Hz)
    assert np.max(np.abs(got)) < np.max(np.abs(raw))

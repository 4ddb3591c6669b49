"""Coupled system and many-column Newmark integrator, checked on a closed-form bridge.

The bridge here is the exact modal model of a simply supported span
(:class:`pem.closed_forms.SimplySupportedModes`), independent of the finite-element bridge.
"""

import functools
import pickle

import numpy as np
import pytest

from pem.closed_forms import SimplySupportedModes, fryba_midspan, ss_beam_frequency
from pem.outputs import build_outputs
from pem.bridge_solve import LOW_RANK_LIMIT
from pem.newmark import SCHEMES, TimeStepError, check_time_step, max_time_step, newmark_harmonic, prewarped_modes
from pem.system import TrainBridgeSystem
from pem.vehicle import VehicleParameters, car_unit, moving_load_unit

L, EI, M_BAR = 31.5, 1.0e11, 42000.0


def _beam(n_modes=12, zeta=0.0):
    return SimplySupportedModes(length=L, EI=EI, m=M_BAR, n_modes=n_modes, damping_ratio=zeta)


class SineExcitation:
    """Columns of single harmonic irregularities (one type per column), phase-delayed per wheelset."""

    def __init__(self, wavenumbers, types, amplitude=1e-3):
        self.k = np.asarray(wavenumbers, float)  # rad/m
        self.types = np.asarray(types)
        self.A = amplitude

    def __call__(self, t, x):
        C = len(self.k)
        s = np.zeros((len(x), 3, C))
        sd = np.zeros_like(s)
        sdd = np.zeros_like(s)
        ph = np.outer(x, self.k)
        for c in range(C):
            s[:, self.types[c], c] = self.A * np.sin(ph[:, c])
        return s, sd, sdd


class MovingSine(SineExcitation):
    def __init__(self, speed, *a, **kw):
        super().__init__(*a, **kw)
        self.V = speed

    def __call__(self, t, x):
        C = len(self.k)
        s = np.zeros((len(x), 3, C))
        sd, sdd = np.zeros_like(s), np.zeros_like(s)
        for c in range(C):
            arg = x * self.k[c]
            s[:, self.types[c], c] = self.A * np.sin(arg)
            sd[:, self.types[c], c] = self.A * self.k[c] * self.V * np.cos(arg)
            sdd[:, self.types[c], c] = -self.A * (self.k[c] * self.V) ** 2 * np.sin(arg)
        return s, sd, sdd


def _dense_newmark(system, n_steps, excitation, gw, C):
    """Textbook Newmark (gamma = 1/2, the system's beta) in its displacement form, on the dense
    matrices of Eq. (S.2) (the bridge's modes as the system's scheme integrates them)."""
    u = system.unit
    U, nf, npu, nm = system.n_units, u.n_free, u.n_prescribed, system.n_modes
    p = slice(nf, nf + npu)
    dt = system.dt
    beta, gamma = SCHEMES[system.scheme], 0.5

    def force(t):
        s, sd, sdd = excitation(t, system.axle_positions(t))
        s, sd, sdd = (a.reshape(U, npu, C) for a in (s, sd, sdd))
        f_ext = -(u.M[:, p] @ sdd + u.C[:, p] @ sd + u.K[:, p] @ s)  # (U, ne, C)
        f_ext[:, nf:] -= u.static_reaction[None, :, None] * gw[None, None, :]
        G, rows = system.rail_map(t)
        Gfull = np.zeros((U * npu, nm))
        if rows.size:
            Gfull[rows] = G
        return np.concatenate([f_ext[:, :nf].reshape(U * nf, C), Gfull.T @ f_ext[:, nf:].reshape(U * npu, C)])

    n = system.n_dofs
    x = np.zeros((n, C))
    v = np.zeros((n, C))
    M, Cm, K = system.dense_matrices(0.0)
    a = np.linalg.solve(M, force(0.0))
    xs = [x.copy()]
    a0, a1 = 1 / (beta * dt**2), gamma / (beta * dt)
    for k in range(1, n_steps + 1):
        t = k * dt
        M, Cm, K = system.dense_matrices(t)
        Kh = K + a1 * Cm + a0 * M
        R = (force(t) + M @ (a0 * x + v / (beta * dt) + (1 / (2 * beta) - 1) * a)
             + Cm @ (a1 * x + (gamma / beta - 1) * v + dt * (gamma / (2 * beta) - 1) * a))
        x_new = np.linalg.solve(Kh, R)
        a_new = a0 * (x_new - x) - v / (beta * dt) - (1 / (2 * beta) - 1) * a
        v = v + dt * ((1 - gamma) * a + gamma * a_new)
        x, a = x_new, a_new
        xs.append(x.copy())
    return np.array(xs)


@functools.lru_cache(maxsize=1)
def _fe_bridge():
    """The paper's FE bridge cut to two spans (vertical and lateral-torsional modes)."""
    from pem.case import load_case
    from pem.model import build_model

    return build_model(load_case("paper", ["train.n_cars=1", "bridge.n_spans=2"])).system.bridge


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("bridge", ["beam", "fe"])
@pytest.mark.parametrize("low_rank_limit", [0.0, np.inf, LOW_RANK_LIMIT],
                         ids=["full-solve", "low-rank-solve", "default"])
def test_structured_solver_equals_dense_newmark(low_rank_limit, bridge, scheme):
    """Schur-complement solve (S.4) with many columns == dense Newmark, to round-off, with the
    bridge solve in its full form, in its low-rank (Woodbury) form at every step, and mixed;
    on a vertical beam and on the FE bridge (vertical and lateral-torsional modes, all three
    contact components coupled); for both schemes."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    b = _beam(8, 0.02) if bridge == "beam" else _fe_bridge()
    sys_ = TrainBridgeSystem(unit, unit_positions=[5.0, -20.0], speed=V, dt=1.5e-3, bridge=b,
                             low_rank_limit=low_rank_limit, scheme=scheme)
    exc = MovingSine(V, [0.5, 1.3, 0.9, 2.0], [0, 1, 2, 0])
    C = 4
    gw = np.array([1.0, 0.0, 0.0, 0.5])
    n_steps = 300
    ref = _dense_newmark(sys_, n_steps, exc, gw, C)
    got = np.array([np.concatenate([st.xf.transpose(1, 0, 2).reshape(-1, C), st.xq])
                    for st in sys_.integrate(n_steps, n_columns=C, excitation=exc, gravity_weights=gw)])
    scale = np.abs(ref).max(axis=(0, 1))
    np.testing.assert_allclose(got / scale, ref / scale, atol=1e-9)


def test_a_pickled_system_leaves_its_solves_kept_operators_behind():
    """A task sent to a worker holds the system, and the pool's feeder thread pickles it while
    this process may integrate on the same system, filling the operators and wheel rows its
    bridge solve keeps: they are not pickled (the pickle of a system that has run is the
    pickle of a fresh one, byte for byte), and the system read back integrates to the same
    bits."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    sys_ = TrainBridgeSystem(unit, unit_positions=[5.0, -20.0], speed=V, dt=1.5e-3, bridge=_beam(8, 0.02))
    exc = MovingSine(V, [0.5, 1.3], [0, 1])

    def run(system):
        return np.array([st.xq.copy() for st in system.integrate(40, n_columns=2, excitation=exc)])

    fresh = pickle.dumps(sys_)
    ref = run(sys_)
    used = pickle.dumps(sys_)
    assert used == fresh
    assert np.array_equal(run(pickle.loads(used)), ref)


def test_columns_are_independent():
    """A column's result does not depend on the other columns (linearity of the many-RHS solve)."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    sys_ = TrainBridgeSystem(unit, [10.0], V, 2e-3, _beam(8, 0.02))
    both = MovingSine(V, [0.5, 1.3], [0, 1])
    one = MovingSine(V, [1.3], [1])
    xa = [st.xq[:, 1].copy() for st in sys_.integrate(200, n_columns=2, excitation=both)]
    xb = [st.xq[:, 0].copy() for st in sys_.integrate(200, n_columns=1, excitation=one)]
    np.testing.assert_allclose(np.array(xa), np.array(xb), rtol=0, atol=1e-14 * np.abs(xb).max())


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.5])
def test_moving_force_against_fryba(alpha):
    """Max mid-span deflection under a moving constant force against Frýba (1972).

    The issue asks for 1 %; the numerics allow far less: 15 modes leave out odd terms from
    j = 17 on (relative size < 1/17^4 = 1.2e-5) and 4000 steps per crossing give a Newmark
    period error (w1 dt)^2/12 < 1e-6 in the dominant mode, so the gate is 1e-3.
    """
    beam = _beam(n_modes=15)
    f1 = beam.frequencies_hz[0]
    V = alpha * 2 * f1 * L
    P = 100e3
    unit = moving_load_unit([P], [0.0])
    dt = (L / V) / 4000
    sys_ = TrainBridgeSystem(unit, [0.0], V, dt, beam)
    out = build_outputs(sys_)
    n = int(round((L / V) / dt))
    ev = out.stream()
    w = np.array([ev.evaluate(st)[out.index("bridge_disp_z"), 0] for st in sys_.integrate(n)])
    tau = np.arange(n + 1) * dt * V / L
    v0 = 2 * P * L**3 / (np.pi**4 * EI)
    ref = -v0 * fryba_midspan(tau, alpha)
    assert np.min(w) == pytest.approx(np.min(ref), rel=1e-3)
    # the whole history, not only its peak
    assert np.max(np.abs(w - ref)) < 1e-3 * np.max(np.abs(ref))


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_undamped_force_free_energy_is_conserved(scheme):
    """Newmark's rule with gamma = 1/2 conserves the discrete energy of an undamped LTI system,
    E_n = [d'(M + beta dt^2 K) d / dt^2 + x_{n+1}' K x_n] / 2 with d = x_{n+1} - x_n (the
    invariant of the recurrence x_{n+1} - 2 x_n + x_{n-1} = dt^2 (beta a_{n+1} + (1 - 2 beta) a_n
    + beta a_{n-1})); for beta = 1/4 also v'Mv/2 + x'Kx/2.

    A car standing (V -> 0) on the bridge with all dampers and creep removed, started from a
    displaced state without gravity.
    """
    p = VehicleParameters(primary_damping_x=0, primary_damping_y=0, primary_damping_z=0,
                          secondary_damping_x=0, secondary_damping_y=0, secondary_damping_z=0,
                          lateral_creep_coefficient=0.0)
    V = 1e-9
    unit = car_unit(p, V)
    dt = 2e-3
    sys_ = TrainBridgeSystem(unit, [L / 2 + 1.0], V, dt, _beam(6, 0.0), scheme=scheme)
    beta = SCHEMES[scheme]
    rng = np.random.default_rng(3)
    n = sys_.n_dofs
    x0 = 1e-3 * rng.normal(size=(n, 1))
    v0 = 1e-3 * rng.normal(size=(n, 1))
    M, C, K = sys_.dense_matrices(0.0)
    assert np.abs(C).max() == 0.0
    xs, vs = [], []
    for st in sys_.integrate(2000, excitation=None, gravity_weights=[0.0], x0=x0, v0=v0):
        xs.append(np.concatenate([st.xf.transpose(1, 0, 2).ravel(), st.xq.ravel()]))
        vs.append(np.concatenate([st.vf.transpose(1, 0, 2).ravel(), st.vq.ravel()]))
    xs, vs = np.array(xs), np.array(vs)
    d = np.diff(xs, axis=0)
    e = 0.5 * (np.einsum("ni,ij,nj->n", d, M + beta * dt**2 * K, d) / dt**2
               + np.einsum("ni,ij,nj->n", xs[1:], K, xs[:-1]))
    assert np.ptp(e) < 1e-9 * e[0]
    classic = 0.5 * np.einsum("ni,ij,nj->n", vs, M, vs) + 0.5 * np.einsum("ni,ij,nj->n", xs, K, xs)
    if beta == 0.25:
        assert np.ptp(classic) < 1e-9 * classic[0]
    else:  # the classic energy is not the invariant of this scheme: it oscillates (a power check)
        assert np.ptp(classic) > 1e-6 * classic[0]


@functools.lru_cache(maxsize=1)
def _convergence_errors():
    """Per scheme, the max error of (bridge_disp_z, bridge_acc_z, car1_acc_z) at dt = 1, 0.5,
    0.25 ms against dt = 0.125 ms (a car crossing a beam of 8 modes, 1 % damping)."""
    V = 80.0
    unit = car_unit(VehicleParameters(), V)
    T = 0.6
    errors = {}
    for sch in SCHEMES:
        res = {}
        for dt in (1e-3, 5e-4, 2.5e-4, 1.25e-4):
            sys_ = TrainBridgeSystem(unit, [-2.0], V, dt, _beam(8, 0.01), scheme=sch)
            out = build_outputs(sys_)
            n = int(round(T / dt))
            ev = out.stream()
            ys = [ev.evaluate(st)[[out.index("bridge_disp_z"), out.index("bridge_acc_z"), out.index("car1_acc_z")], 0]
                  for st in sys_.integrate(n)]
            res[dt] = np.array(ys)[:: int(round(1e-3 / dt))]
        ref = res[1.25e-4]
        errors[sch] = np.array([np.max(np.abs(res[dt] - ref), axis=0) for dt in (1e-3, 5e-4, 2.5e-4)])
    return errors


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.slow
def test_time_step_convergence(scheme):
    """Halving dt reduces the error more than three-fold (both schemes are of second order; the
    asymptotic ratio against the dt/8 reference is about 4); the Fox-Goodwin scheme's bridge
    acceleration error is below half the trapezoidal rule's at every step size."""
    errors = _convergence_errors()
    e = errors[scheme]
    # the trapezoidal rule's bridge acceleration is not yet asymptotic at 1 ms (w dt ~ 1 for the
    # top modes: a ratio of 2.9), which is why it is not the default
    for k in (range(3) if scheme == "fox-goodwin" else (0, 2)):  # the outputs
        assert e[0][k] / e[1][k] > 3.0
        assert e[1][k] / e[2][k] > 2.5  # (ratio vs the dt/4 reference: 4 -> 3 asymptotically)
    if scheme == "fox-goodwin":
        assert np.all(errors["fox-goodwin"][:, 1] < 0.5 * errors["average-acceleration"][:, 1])


def test_prewarped_mode_responds_as_the_continuous_mode_at_resonance():
    """One mode, q'' + c q' + w^2 q = cos(W t), advanced by a plain textbook Newmark recurrence
    (gamma = 1/2, beta = 1/12) with the pre-warped stiffness and damping: the discrete steady-state
    amplitude and phase (fitted exactly on the sampled sequence) equal the continuous
    1/(w^2 - W^2 + i c W) at W = w to round-off, and near it within the fourth-order error; the
    trapezoidal rule without pre-warping misses the resonance peak by more than 10 % (power)."""
    dt, zeta = 1e-3, 0.01
    w = 2 * np.pi * 97.0  # omega dt = 0.61, the top of the band at 350 km/h

    def steady(W, w2, c, beta):
        n = 6000  # about 50 decay times of the transient
        t = np.arange(n + 1) * dt
        f = np.cos(W * t)
        x, v = 0.0, 0.0
        a = f[0]
        xs = np.empty(n + 1)
        xs[0] = x
        for k in range(1, n + 1):  # displacement form, as in a textbook
            k_eff = w2 + 0.5 * c / (beta * dt) + 1 / (beta * dt**2)
            r = (f[k] + (x / (beta * dt**2) + v / (beta * dt) + (1 / (2 * beta) - 1) * a)
                 + c * (0.5 * x / (beta * dt) + (0.5 / beta - 1) * v + dt * (0.25 / beta - 1) * a))
            xn = r / k_eff
            an = (xn - x) / (beta * dt**2) - v / (beta * dt) - (1 / (2 * beta) - 1) * a
            v += dt * 0.5 * (a + an)
            x, a = xn, an
            xs[k] = x
        tail = slice(n - 2000, n + 1)
        A = np.column_stack([np.cos(W * t[tail]), -np.sin(W * t[tail])])
        (re, im), *_ = np.linalg.lstsq(A, xs[tail], rcond=None)
        return re + 1j * im

    c = 2 * zeta * w
    w2p, cp = prewarped_modes(w, c, dt, 1 / 12)
    exact = 1 / (w**2 - w**2 + 1j * c * w)
    got = steady(w, w2p, cp, 1 / 12)
    assert abs(got / exact - 1) < 1e-8
    for r in (0.98, 0.99, 1.01, 1.02):  # within the half-power band
        W = r * w
        exact = 1 / (w**2 - W**2 + 1j * c * W)
        assert abs(abs(steady(W, w2p, cp, 1 / 12)) / abs(exact) - 1) < 0.01
    trap = steady(w, w**2, c, 0.25)
    assert abs(abs(trap) / abs(1 / (1j * c * w)) - 1) > 0.10


def test_newmark_harmonic_relations():
    """(S.5) against its series: W_e = W (1 + O((W dt)^4)) for beta = 1/12 and the trapezoidal
    rule's W_e = (2/dt) tan(W dt/2); W_v = W (1 - (W dt)^2/12 + O((W dt)^4)) for beta = 1/12."""
    dt = 1e-3
    W = 2 * np.pi * np.array([1.0, 10.0, 30.0])
    we2, wv = newmark_harmonic(W, dt, 1 / 12)
    h = W * dt
    assert np.all(np.abs(np.sqrt(we2) / W - 1) <= 0.01 * h**4 + 1e-15)
    assert np.all(np.abs(wv / W - 1 + h**2 / 12) <= h**4)
    we2, wv = newmark_harmonic(W, dt, 0.25)
    np.testing.assert_allclose(np.sqrt(we2), 2 / dt * np.tan(h / 2), rtol=1e-12)
    np.testing.assert_allclose(wv, 2 / dt * np.tan(h / 2), rtol=1e-12)


def test_time_step_limit_of_fox_goodwin():
    """The step limit is where the bound on the coupled system's highest frequency, with the
    top mode pre-warped at that step, reaches 90 % of sqrt(6): the limit itself is accepted and
    1.001 times it refused (TimeStepError naming the physical top mode); the bound lies above
    the pre-warped top mode by the suspension's share only (< 1 %); the trapezoidal rule accepts
    any step."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    beam = _beam(8, 0.0)
    w_top = 2 * np.pi * beam.frequencies_hz[-1]
    dt_max = max_time_step(unit, beam, 4, "fox-goodwin")
    check_time_step(unit, beam, 4, dt_max, "fox-goodwin")
    with pytest.raises(TimeStepError) as err:
        TrainBridgeSystem(unit, [L / 2], V, 1.001 * dt_max, beam)
    assert err.value.f_top == pytest.approx(beam.frequencies_hz[-1], rel=1e-12)
    assert err.value.dt_max == dt_max
    w_int = np.sqrt(newmark_harmonic(w_top, dt_max, 1 / 12)[0])  # the top mode as integrated
    assert w_int * dt_max < 0.9 * np.sqrt(6) < 1.01 * w_int * dt_max
    assert max_time_step(unit, beam, 4, "average-acceleration") == np.inf
    TrainBridgeSystem(unit, [L / 2], V, 10 * dt_max, beam, scheme="average-acceleration")


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_system_integrates_the_schemes_modes(scheme):
    """The bridge's modal stiffness and damping in the system's matrices are the pre-warped ones
    for the Fox-Goodwin scheme and the physical ones for the trapezoidal rule."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    beam = _beam(8, 0.02)
    dt = 1e-3
    sys_ = TrainBridgeSystem(unit, [-30.0], V, dt, beam, scheme=scheme)  # off the bridge at t = 0
    _, C, K = sys_.dense_matrices(0.0)
    nm = sys_.n_modes
    w = 2 * np.pi * np.asarray(beam.frequencies_hz)
    want_k, want_c = prewarped_modes(w, beam.damping, dt, 1 / 12) if scheme == "fox-goodwin" else (w**2, beam.damping)
    np.testing.assert_allclose(np.diag(K[-nm:, -nm:]), want_k, rtol=1e-12)
    np.testing.assert_allclose(np.diag(C[-nm:, -nm:]), want_c, rtol=1e-12)
    if scheme == "fox-goodwin":  # and they differ from the physical ones where w dt is not small
        assert abs(want_c[-1] / beam.damping[-1] - 1) > 0.05


def test_wheel_loads_sum_to_train_weight_on_rigid_track():
    V = 50.0
    unit = car_unit(VehicleParameters(), V)
    sys_ = TrainBridgeSystem(unit, [0.0, -25.0, -50.0], V, 1e-3, bridge=None)
    out = build_outputs(sys_)
    zl = [i for i, n in enumerate(out.names) if n.endswith("force_z_left") or n.endswith("force_z_right")]
    ev = out.stream()
    for st in sys_.integrate(50):
        total = ev.evaluate(st)[zl, 0].sum()
        assert total == pytest.approx(3 * unit.weight, rel=1e-12)


def test_closed_form_beam_frequency_helper():
    assert ss_beam_frequency(1, L, EI, M_BAR) == pytest.approx(np.pi / (2 * L**2) * np.sqrt(EI / M_BAR))


def test_car_work_rows_split_into_vertical_and_lateral_planes():
    """The symmetric car's L and [Shat; -W] are block-diagonal over its vertical (z, pitch; wheel z)
    and lateral (y, roll, yaw; wheel roll and lateral) coordinates: the integrator runs the two
    blocks apart (the dense-Newmark test above checks the result)."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    lay = TrainBridgeSystem(unit, [0.0], V, 2e-3, _beam(8, 0.02)).constants.layout
    shapes = sorted((g["L"][0].shape, g["B"][0].shape) for g in lay.groups)  # the one unit type's
    assert shapes == [((10, 25), (10, 4)), ((21, 50), (21, 8))]
    # every logical work row has exactly one place (the a_f rows first)
    rows = np.concatenate([np.arange(unit.n_free), lay.zx, lay.zv, lay.zX, lay.zV, [lay.zg], lay.zS])
    assert np.array_equal(np.sort(rows), np.arange(lay.n_rows))
    assert np.array_equal(np.sort(np.concatenate([lay.oR, lay.oy])), np.arange(unit.n_free + unit.n_prescribed))

"""Coupled system and many-column Newmark integrator, checked on a closed-form bridge.

The bridge here is the exact modal model of a simply supported span
(:class:`pem.closed_forms.SimplySupportedModes`), independent of the finite-element bridge.
"""

import functools

import numpy as np
import pytest

from pem.closed_forms import SimplySupportedModes, fryba_midspan, ss_beam_frequency
from pem.outputs import build_outputs
from pem.system import LOW_RANK_LIMIT, TrainBridgeSystem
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
    """Textbook Newmark (average acceleration) on the dense matrices of Eq. (S.2)."""
    u = system.unit
    U, nf, npu, nm = system.n_units, u.n_free, u.n_prescribed, system.n_modes
    p = slice(nf, nf + npu)
    dt = system.dt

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
    for k in range(1, n_steps + 1):
        t = k * dt
        M, Cm, K = system.dense_matrices(t)
        Kh = K + 2 / dt * Cm + 4 / dt**2 * M
        R = force(t) + M @ (4 / dt**2 * x + 4 / dt * v + a) + Cm @ (2 / dt * x + v)
        x_new = np.linalg.solve(Kh, R)
        a_new = 4 / dt**2 * (x_new - x) - 4 / dt * v - a
        v = v + dt / 2 * (a + a_new)
        x, a = x_new, a_new
        xs.append(x.copy())
    return np.array(xs)


@functools.lru_cache(maxsize=1)
def _fe_bridge():
    """The paper's FE bridge cut to two spans (vertical and lateral-torsional modes)."""
    from pem.case import load_case
    from pem.model import build_model

    return build_model(load_case("paper", ["train.n_cars=1", "bridge.n_spans=2"])).system.bridge


@pytest.mark.parametrize("bridge", ["beam", "fe"])
@pytest.mark.parametrize("low_rank_limit", [0.0, np.inf, LOW_RANK_LIMIT],
                         ids=["full-solve", "low-rank-solve", "default"])
def test_structured_solver_equals_dense_newmark(low_rank_limit, bridge):
    """Schur-complement solve (S.4) with many columns == dense Newmark, to round-off, with the
    bridge solve in its full form, in its low-rank (Woodbury) form at every step, and mixed;
    on a vertical beam and on the FE bridge (vertical and lateral-torsional modes, all three
    contact components coupled)."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    b = _beam(8, 0.02) if bridge == "beam" else _fe_bridge()
    sys_ = TrainBridgeSystem(unit, unit_positions=[5.0, -20.0], speed=V, dt=2e-3, bridge=b,
                             low_rank_limit=low_rank_limit)
    exc = MovingSine(V, [0.5, 1.3, 0.9, 2.0], [0, 1, 2, 0])
    C = 4
    gw = np.array([1.0, 0.0, 0.0, 0.5])
    n_steps = 300
    ref = _dense_newmark(sys_, n_steps, exc, gw, C)
    got = np.array([np.concatenate([st.xf.transpose(1, 0, 2).reshape(-1, C), st.xq])
                    for st in sys_.integrate(n_steps, n_columns=C, excitation=exc, gravity_weights=gw)])
    scale = np.abs(ref).max(axis=(0, 1))
    np.testing.assert_allclose(got / scale, ref / scale, atol=1e-9)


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
    w = np.array([out.evaluate(st)[out.index("bridge_disp_z"), 0] for st in sys_.integrate(n)])
    tau = np.arange(n + 1) * dt * V / L
    v0 = 2 * P * L**3 / (np.pi**4 * EI)
    ref = -v0 * fryba_midspan(tau, alpha)
    assert np.min(w) == pytest.approx(np.min(ref), rel=1e-3)
    # the whole history, not only its peak
    assert np.max(np.abs(w - ref)) < 1e-3 * np.max(np.abs(ref))


def test_undamped_force_free_energy_is_conserved():
    """Average-acceleration Newmark conserves E = v'Mv/2 + x'Kx/2 of an undamped LTI system.

    A car standing (V -> 0) on the bridge with all dampers and creep removed, started from a
    displaced state without gravity.
    """
    p = VehicleParameters(primary_damping_x=0, primary_damping_y=0, primary_damping_z=0,
                          secondary_damping_x=0, secondary_damping_y=0, secondary_damping_z=0,
                          lateral_creep_coefficient=0.0)
    V = 1e-9
    unit = car_unit(p, V)
    sys_ = TrainBridgeSystem(unit, [L / 2 + 1.0], V, 5e-3, _beam(6, 0.0))
    rng = np.random.default_rng(3)
    n = sys_.n_dofs
    x0 = 1e-3 * rng.normal(size=(n, 1))
    v0 = 1e-3 * rng.normal(size=(n, 1))
    M, C, K = sys_.dense_matrices(0.0)
    assert np.abs(C).max() == 0.0
    energies = []
    for st in sys_.integrate(2000, excitation=None, gravity_weights=[0.0], x0=x0, v0=v0):
        x = np.concatenate([st.xf.transpose(1, 0, 2).ravel(), st.xq.ravel()])
        v = np.concatenate([st.vf.transpose(1, 0, 2).ravel(), st.vq.ravel()])
        energies.append(0.5 * v @ M @ v + 0.5 * x @ K @ x)
    energies = np.array(energies)
    assert np.ptp(energies) < 1e-9 * energies[0]


def test_time_step_convergence_second_order():
    """Halving dt reduces the error about four-fold (Newmark is second-order accurate)."""
    V = 80.0
    unit = car_unit(VehicleParameters(), V)
    T = 0.6
    res = {}
    for dt in (4e-3, 2e-3, 1e-3, 5e-4):
        sys_ = TrainBridgeSystem(unit, [-2.0], V, dt, _beam(8, 0.01))
        out = build_outputs(sys_)
        n = int(round(T / dt))
        ys = [out.evaluate(st)[[out.index("bridge_disp_z"), out.index("car1_acc_z")], 0]
              for st in sys_.integrate(n)]
        res[dt] = np.array(ys)[:: int(round(4e-3 / dt))]
    ref = res[5e-4]
    e = [np.max(np.abs(res[dt] - ref), axis=0) for dt in (4e-3, 2e-3, 1e-3)]
    for k in range(2):  # both outputs
        assert e[0][k] / e[1][k] > 3.0
        assert e[1][k] / e[2][k] > 2.5  # (ratio vs the dt/2 reference: 4 -> 3 asymptotically)


def test_wheel_loads_sum_to_train_weight_on_rigid_track():
    V = 50.0
    unit = car_unit(VehicleParameters(), V)
    sys_ = TrainBridgeSystem(unit, [0.0, -25.0, -50.0], V, 1e-3, bridge=None)
    out = build_outputs(sys_)
    zl = [i for i, n in enumerate(out.names) if n.endswith("force_z_left") or n.endswith("force_z_right")]
    for st in sys_.integrate(50):
        total = out.evaluate(st)[zl, 0].sum()
        assert total == pytest.approx(3 * unit.weight, rel=1e-12)


def test_closed_form_beam_frequency_helper():
    assert ss_beam_frequency(1, L, EI, M_BAR) == pytest.approx(np.pi / (2 * L**2) * np.sqrt(EI / M_BAR))


def test_car_work_rows_split_into_vertical_and_lateral_planes():
    """The symmetric car's L and [Shat; -W] are block-diagonal over its vertical (z, pitch; wheel z)
    and lateral (y, roll, yaw; wheel roll and lateral) coordinates: the integrator runs the two
    blocks apart (the dense-Newmark test above checks the result)."""
    V = 60.0
    unit = car_unit(VehicleParameters(), V)
    lay = TrainBridgeSystem(unit, [0.0], V, 2e-3, _beam(8, 0.02))._layout
    shapes = sorted((g["L"].shape, g["B"].shape) for g in lay.groups)
    assert shapes == [((10, 25), (10, 4)), ((21, 50), (21, 8))]
    # every logical work row has exactly one place (the a_f rows first)
    rows = np.concatenate([np.arange(unit.n_free), lay.zx, lay.zv, lay.zX, lay.zV, [lay.zg], lay.zS])
    assert np.array_equal(np.sort(rows), np.arange(lay.n_rows))
    assert np.array_equal(np.sort(np.concatenate([lay.oR, lay.oy])), np.arange(unit.n_free + unit.n_prescribed))

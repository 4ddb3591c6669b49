"""Vehicle model: static loads and natural frequencies against hand calculations."""

import numpy as np
import pytest
import scipy.linalg as sla

from pem.vehicle import VehicleParameters, car_unit, point_map

G = 9.81


@pytest.fixture(scope="module")
def unit():
    return car_unit(VehicleParameters(), speed=350 / 3.6, gravity=G)


def test_point_map_is_small_rotation_cross_product():
    rng = np.random.default_rng(1)
    q = rng.normal(size=5)
    r = rng.normal(size=3)
    theta = q[2:]
    expected = np.array([0.0, q[0], q[1]]) + np.cross(theta, r)
    np.testing.assert_allclose(point_map(*r) @ q, expected, rtol=1e-14, atol=1e-14)


def test_static_wheelset_load(unit):
    """G = (m_c/4 + m_b/2 + m_w) g per wheelset (docs/paper_corrections.md section 3), no static roll or lateral force."""
    p = VehicleParameters()
    lam0 = unit.static_reaction.reshape(4, 3)
    g_ws = (p.car_body_mass / 4 + p.bogie_mass / 2 + p.wheelset_mass) * G
    np.testing.assert_allclose(lam0[:, 0], g_ws, rtol=1e-10)
    np.testing.assert_allclose(lam0[:, 1:], 0.0, atol=1e-6)
    assert g_ws == pytest.approx(132.4e3, rel=1e-3)
    np.testing.assert_allclose(lam0[:, 0].sum(), unit.weight, rtol=1e-12)


def test_matrices_symmetric_and_semidefinite(unit):
    for A in (unit.M, unit.C, unit.K):
        np.testing.assert_allclose(A, A.T, atol=1e-9 * np.abs(A).max())
        assert np.linalg.eigvalsh(A).min() > -1e-9 * np.abs(A).max()


def _free_frequencies(unit):
    nf = unit.n_free
    w2 = sla.eigh(unit.K[:nf, :nf], unit.M[:nf, :nf], eigvals_only=True)
    return np.sqrt(np.clip(w2, 0, None)) / (2 * np.pi)


def _vertical_plane_hand_frequencies(p: VehicleParameters):
    """Bounce and pitch families derived by hand (fore-aft symmetry split).

    Even: car z and bogies' z in phase -> M = diag(m_c, 2 m_b), K = [[4ks, -4ks], [-4ks, 4ks + 8kp]].
    Odd: car pitch th, bogie z anti-phase zeta, bogie pitch in phase phi, with potential energy
      V = 2 ks (zeta + l2 th)^2 + 2 ksx (hb phi + hc th)^2 + 4 kp zeta^2 + (4 kp d1^2 + 4 kpx hp^2) phi^2,
    hc = car_body_cg_to_secondary, hb = secondary_to_bogie_cg, hp = bogie_cg_to_primary.
    """
    ks, kp, ksx, kpx = (p.secondary_stiffness_z, p.primary_stiffness_z,
                        p.secondary_stiffness_x, p.primary_stiffness_x)
    l2, d1 = p.half_bogie_spacing, p.half_wheelbase
    hc, hb, hp = p.car_body_cg_to_secondary, p.secondary_to_bogie_cg, p.bogie_cg_to_primary
    Me = np.diag([p.car_body_mass, 2 * p.bogie_mass])
    Ke = np.array([[4 * ks, -4 * ks], [-4 * ks, 4 * ks + 8 * kp]])
    # odd family, coordinates (th, zeta, phi): K = Hessian of V
    Ko = np.array([
        [4 * ks * l2**2 + 4 * ksx * hc**2, 4 * ks * l2, 4 * ksx * hb * hc],
        [4 * ks * l2, 4 * ks + 8 * kp, 0.0],
        [4 * ksx * hb * hc, 0.0, 4 * ksx * hb**2 + 8 * kp * d1**2 + 8 * kpx * hp**2],
    ])
    Mo = np.diag([p.car_body_pitch_inertia, 2 * p.bogie_mass, 2 * p.bogie_pitch_inertia])
    f_even = np.sqrt(sla.eigh(Ke, Me, eigvals_only=True)) / (2 * np.pi)
    f_odd = np.sqrt(sla.eigh(Ko, Mo, eigvals_only=True)) / (2 * np.pi)
    return f_even, f_odd


def test_bounce_and_pitch_against_hand_calculation(unit):
    p = VehicleParameters()
    f_model = _free_frequencies(unit)
    f_even, f_odd = _vertical_plane_hand_frequencies(p)
    for f in np.concatenate([f_even, f_odd]):
        assert np.min(np.abs(f_model - f)) < 1e-9 * f, f
    # textbook single-DOF estimates: secondary in series with primary, bogie mass neglected
    k_bounce = 1 / (1 / (4 * p.secondary_stiffness_z) + 1 / (8 * p.primary_stiffness_z))
    f_bounce = np.sqrt(k_bounce / p.car_body_mass) / (2 * np.pi)
    assert f_even[0] == pytest.approx(f_bounce, rel=0.02)
    k_pitch = 4 * p.secondary_stiffness_z * p.half_bogie_spacing**2
    k_pitch = 1 / (1 / k_pitch + 1 / (8 * p.primary_stiffness_z * p.half_bogie_spacing**2))
    f_pitch = np.sqrt(k_pitch / p.car_body_pitch_inertia) / (2 * np.pi)
    assert f_odd[0] == pytest.approx(f_pitch, rel=0.05)
    assert 0.5 < f_even[0] < 1.0  # car-body bounce of a high-speed coach


def test_one_lateral_drift_mode(unit):
    """A3 gives no lateral stiffness to the rail: exactly one zero-frequency (lateral drift) mode."""
    f = _free_frequencies(unit)
    assert np.sum(f < 1e-6) == 1
    assert f[1] > 1e-2  # the next one is a slow car yaw mode (about 0.08 Hz)


def test_creep_damping_scales_with_inverse_speed():
    p = VehicleParameters()
    u1, u2 = car_unit(p, 50.0), car_unit(p, 100.0)
    i, j = u1.free_index("ws1.y"), u1.n_free + 2
    assert u1.C[i, j] == pytest.approx(-2 * p.lateral_creep_coefficient / 50.0)
    assert u2.C[i, j] == pytest.approx(0.5 * u1.C[i, j])

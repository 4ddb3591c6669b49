"""The compiled kernels of pem.kernels against plain numpy references.

The kernels form products in double precision and leave the order of the additions to the
compiler, so they agree with a float64 numpy evaluation of the same sums to double-precision
round-off (bound: 1e-12 relative to the sum of absolute terms)."""

import numpy as np
import pytest

from pem.kernels import OUTPUT_SUMS, WHEEL_SUMS, mirror_units, pem_step_sums, psd_step, rail_interp, wheel_forces

RTOL = 1e-12


def _close(got, ref, scale):
    np.testing.assert_array_less(np.abs(got - ref), RTOL * scale + 1e-300)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("off,n_ax", [(1, 4), (0, 3), (1, 0)])
def test_pem_step_sums_match_numpy(dtype, off, n_ax):
    rng = np.random.default_rng(7)
    n_types, n_pts = 3, 17
    n_pk = n_types * 2 * n_pts
    f0 = 5
    n_out = f0 + 3 * n_ax + 2
    Y = [rng.normal(size=(n_out, off + n_pk)).astype(dtype) for _ in range(3)]
    w = rng.uniform(1, 600, n_pk)
    out_o = rng.normal(size=(n_out, n_types + len(OUTPUT_SUMS)))  # kernels add to what is there
    out_w = rng.normal(size=(n_ax, 2, len(WHEEL_SUMS)))
    start_o, start_w = out_o.copy(), out_w.copy()
    pem_step_sums(*Y, off, n_types, w, f0, n_ax, out_o, out_w)

    y0, y1, y2 = (a[:, off:].astype(np.float64) for a in Y)
    per_type = (y0**2).reshape(n_out, n_types, -1)
    ref_o = np.column_stack([per_type.sum(-1), (w * y0**2).sum(1), (w**2 * y0**2).sum(1),
                             (y0 * y1).sum(1), (y0 * y2).sum(1)])
    scale_o = np.column_stack([per_type.sum(-1), (w * y0**2).sum(1), (w**2 * y0**2).sum(1),
                               np.abs(y0 * y1).sum(1), np.abs(y0 * y2).sum(1)])
    _close(out_o - start_o, ref_o, scale_o)

    ref_w = np.zeros_like(out_w)
    scale_w = np.zeros_like(out_w)
    for j in range(n_ax):
        q = [a[f0 + 3 * j + 2] for a in (y0, y1, y2)]
        for s in range(2):
            p = [a[f0 + 3 * j + s] for a in (y0, y1, y2)]
            terms = [p[0] * q[0], p[0] * q[1], p[1] * q[0], p[0] * q[2], p[2] * q[0]]
            ref_w[j, s] = [t.sum() for t in terms]
            scale_w[j, s] = [np.abs(t).sum() for t in terms]
    _close(out_w - start_w, ref_w, scale_w)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_psd_step_matches_numpy(dtype):
    rng = np.random.default_rng(3)
    n_types, n_pts, off = 3, 11, 1
    Y = rng.normal(size=(9, off + n_types * 2 * n_pts)).astype(dtype)
    rows = np.array([0, 4, 8])
    dw = rng.uniform(0.1, 2.0, n_pts)
    out = np.empty((rows.size, n_pts))
    psd_step(Y, off, n_types, rows, dw, out)
    yp = Y[rows, off:].astype(np.float64).reshape(rows.size, n_types, n_pts, 2)
    ref = (yp**2).sum(axis=(1, 3)) / dw
    _close(out, ref, ref)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_wheel_forces_invert_the_generalized_forces(dtype):
    """lam = [P_L + P_R, (g0/2)(P_L - P_R), 2 Q] back to [P_L, P_R, Q] (Eqs. (19)-(21))."""
    rng = np.random.default_rng(5)
    g0 = 1.5
    P = rng.normal(7e4, 5e3, size=(6, 2, 13))
    Q = rng.normal(0, 3e3, size=(6, 13))
    lam = np.stack([P[:, 0] + P[:, 1], g0 / 2 * (P[:, 0] - P[:, 1]), 2 * Q], axis=1).astype(dtype)
    out = np.empty_like(lam)
    scalar = lam.dtype.type
    wheel_forces(lam, scalar(0.5), scalar(1 / g0), out)
    ref = np.stack([P[:, 0], P[:, 1], Q], axis=1)
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(out, ref, rtol=0, atol=8 * eps * 8e4)
    assert out.dtype == dtype


def test_rail_interp_matches_numpy():
    """Linear interpolation of the rail table, the indices clipped to the table at both ends."""
    rng = np.random.default_rng(9)
    table = rng.normal(size=(40, 3, 7))
    table.setflags(write=False)  # as RailShapes keeps it
    x0, dx = -1.5, 0.25
    x = np.concatenate([rng.uniform(x0, x0 + 39 * dx, 25), [x0, x0 + 39 * dx, x0 - 0.1, x0 + 40 * dx]])
    out = np.empty((x.size, 3, 7))
    rail_interp(table, x0, dx, x, out)
    u = (x - x0) / dx
    i = np.clip(np.floor(u).astype(int), 0, len(table) - 2)
    f = (u - i)[:, None, None]
    ref = (1.0 - f) * table[i] + f * table[i + 1]
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-14 * np.abs(table).max())


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_mirror_units_matches_numpy(dtype):
    """Units first..stop-1 become rho * unit ref on the column pairs (complex product with
    rho = phase[u] conj(phase[ref])) and copies of it on the other columns; other units and rows
    stay as they were. A is a strided view, as the integrator passes the contact forces."""
    rng = np.random.default_rng(4)
    R, U, K, c0 = 5, 6, 7, 2
    C = c0 + 2 * K + 1  # columns 0, 1 and the last are not pairs
    base = rng.normal(size=(U, R, C)).astype(dtype)
    A = base.copy().transpose(1, 0, 2)  # (R, U, C), not contiguous
    phase = np.exp(1j * rng.uniform(0, 2 * np.pi, size=(U, K)))
    rows, ref, first, stop = np.array([0, 2, 3]), 1, 3, 5
    other = np.array([0, 1, C - 1])
    ref_out = base.transpose(1, 0, 2).astype(np.float64).copy()
    src = ref_out[rows, ref]
    z = src[:, c0:c0 + 2 * K:2] + 1j * src[:, c0 + 1:c0 + 2 * K:2]
    for u in range(first, stop):
        w = z * (phase[u] * np.conj(phase[ref]))[None, :]
        ref_out[rows, u, c0:c0 + 2 * K:2] = w.real
        ref_out[rows, u, c0 + 1:c0 + 2 * K:2] = w.imag
        ref_out[rows[:, None], u, other[None, :]] = src[:, other]
    mirror_units(A, rows, ref, first, stop, phase, c0, other)
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(A, ref_out, rtol=0, atol=4 * eps * np.abs(base).max())

"""The compiled kernels of pem.kernels against plain numpy references.

The kernels form products in double precision and add in a fixed order of their own, so they
agree with a float64 numpy evaluation of the same sums to double-precision round-off (bound:
1e-12 relative to the sum of absolute terms). The order is fixed by the source alone: a slab's
sums are the same bits whatever the other slabs hold and whatever the arrays' strides."""

import numpy as np
import pytest

from pem.kernels import (OUTPUT_SUMS, WHEEL_SUMS, lowpass_step, mirror_units, pem_step_sums, psd_step,
                         rail_interp, slab_moments, wheel_forces)

RTOL = 1e-12


def _close(got, ref, scale):
    np.testing.assert_array_less(np.abs(got - ref), RTOL * scale + 1e-300)


def _by_column(Y, n_ax):
    """Outputs Y (n_slabs, n_out, W), the wheel forces last ([P_L, P_R, Q] per wheelset), by
    column as OutputStream.evaluate_by_column writes them: T (n_slabs, W, n_other) and Tw
    (n_slabs, W, 3, n_ax)."""
    S, n_out, W = Y.shape
    n_o = n_out - 3 * n_ax
    T = np.ascontiguousarray(Y[:, :n_o].transpose(0, 2, 1))
    Tw = np.ascontiguousarray(Y[:, n_o:].reshape(S, n_ax, 3, W).transpose(0, 3, 2, 1))
    return T, Tw


def _step_sums(Y, w, f0, n_ax, n_types=3, n_rows=None, n_wheels=None):
    """pem_step_sums on outputs Y (n_slabs, n_out, W) whose wheel forces are rows f0.. (last)."""
    S, n_out, W = Y[0].shape
    assert f0 + 3 * n_ax == n_out
    T = [_by_column(y, n_ax) for y in Y]
    po = np.full((S, n_out, n_types + len(OUTPUT_SUMS)), np.nan)  # overwritten
    pw = np.full((S, n_ax, 2, len(WHEEL_SUMS)), np.nan)
    pem_step_sums(*T[0], *T[1], *T[2], n_types, w, f0 if n_rows is None else n_rows,
                  n_ax if n_wheels is None else n_wheels, po, pw)
    return po, pw


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n_ax,per", [(4, 16), (3, 12), (0, 8)])
def test_pem_step_sums_match_numpy(dtype, n_ax, per):
    rng = np.random.default_rng(7)
    n_types, S = 3, 3
    W = n_types * per
    f0 = 5
    n_out = f0 + 3 * n_ax
    Y = [rng.normal(size=(S, n_out, W)).astype(dtype) for _ in range(3)]
    w = rng.uniform(1, 600, (S, W))
    po, pw = _step_sums(Y, w, f0, n_ax)

    y0, y1, y2 = (a.astype(np.float64) for a in Y)
    d = y0 - y2
    per_type = (y0**2).reshape(S, n_out, n_types, -1)
    wb = w[:, None, :]
    terms = [wb * y0**2, wb**2 * y0**2, d**2, y1 * d]
    ref_o = np.concatenate([per_type.sum(-1), np.stack([t.sum(-1) for t in terms], axis=-1)], axis=-1)
    scale_o = np.concatenate([per_type.sum(-1), np.stack([np.abs(t).sum(-1) for t in terms], axis=-1)], axis=-1)
    _close(po, ref_o, scale_o)

    ref_w = np.zeros_like(pw)
    scale_w = np.zeros_like(pw)
    for j in range(n_ax):
        q = [a[:, f0 + 3 * j + 2] for a in (y0, y1, y2)]
        for side in range(2):
            p = [a[:, f0 + 3 * j + side] for a in (y0, y1, y2)]
            dp, dq = p[0] - p[2], q[0] - q[2]
            t = [p[0] * q[0], p[1] * dq, dp * q[1], dp * dq]
            ref_w[:, j, side] = np.stack([x.sum(-1) for x in t], axis=-1)
            scale_w[:, j, side] = np.stack([np.abs(x).sum(-1) for x in t], axis=-1)
    _close(pw, ref_w, scale_w)


def test_pem_step_sums_need_groups_of_four_columns():
    Y = [np.zeros((1, 5, 30), np.float32)] * 3  # 10 columns per type
    with pytest.raises(ValueError, match="multiple of 4"):
        _step_sums(Y, np.ones((1, 30)), 5, 0)


def test_pem_step_sums_of_the_leading_rows_only():
    """n_rows, n_wheels: the sums of the first outputs and wheelsets (the advanced units') are
    those of the full call, the others' are not written."""
    rng = np.random.default_rng(12)
    n_ax, f0, W = 4, 7, 48
    Y = [rng.normal(size=(2, f0 + 3 * n_ax, W)).astype(np.float32) for _ in range(3)]
    w = rng.uniform(1, 600, (2, W))
    po, pw = _step_sums(Y, w, f0, n_ax)
    qo, qw = _step_sums(Y, w, f0, n_ax, n_rows=4, n_wheels=2)
    wheel_rows = f0 + np.arange(3 * 2)
    kept = np.concatenate([np.arange(4), wheel_rows])
    assert np.array_equal(qo[:, kept], po[:, kept]) and np.array_equal(qw[:, :2], pw[:, :2])
    assert np.isnan(np.delete(qo, kept, axis=1)).all() and np.isnan(qw[:, 2:]).all()


def test_pem_step_sums_of_a_slab_depend_on_its_columns_only():
    """The same slab, alone or among other slabs: the same bits (the order of the additions is
    the kernel's own); a different order of the same terms (numpy's pairwise sum) does not give
    those bits everywhere, so the check has power."""
    rng = np.random.default_rng(11)
    n_ax, f0, W = 4, 8, 48
    n_out = f0 + 3 * n_ax
    Y = [rng.normal(size=(5, n_out, W)).astype(np.float32) for _ in range(3)]
    w = rng.uniform(1, 600, (5, W))
    po, pw = _step_sums(Y, w, f0, n_ax)
    one_o, one_w = _step_sums([y[3:4] for y in Y], np.ascontiguousarray(w[3:4]), f0, n_ax)
    assert np.array_equal(one_o[0], po[3]) and np.array_equal(one_w[0], pw[3])
    pairwise = (Y[0][3].astype(np.float64) ** 2).reshape(n_out, 3, -1).sum(-1)
    assert not np.array_equal(pairwise, po[3][:, :3])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_psd_step_matches_numpy(dtype):
    rng = np.random.default_rng(3)
    n_types, n_pts, S = 3, 8, 2
    Y = rng.normal(size=(S, 9, n_types * 2 * n_pts)).astype(dtype)
    rows = np.array([0, 4, 8])
    dw = rng.uniform(0.1, 2.0, (S, n_pts))
    out = np.empty((rows.size, S, n_pts))
    psd_step(Y, n_types, rows, dw, out)
    yp = Y[:, rows].astype(np.float64).reshape(S, rows.size, n_types, n_pts, 2)
    ref = ((yp**2).sum(axis=(2, 4)) / dw[:, None, :]).transpose(1, 0, 2)
    _close(out, ref, ref)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_wheel_forces_invert_the_generalized_forces(dtype):
    """lam = [P_L + P_R, (g0/2)(P_L - P_R), 2 Q] back to [P_L, P_R, Q] (Eqs. (19)-(21))."""
    rng = np.random.default_rng(5)
    g0 = 1.5
    S, U, nau, W = 2, 3, 4, 13  # wheelset j = u nau + a
    P = rng.normal(7e4, 5e3, size=(S, U * nau, 2, W))
    Q = rng.normal(0, 3e3, size=(S, U * nau, W))
    lam_ws = np.stack([P[:, :, 0] + P[:, :, 1], g0 / 2 * (P[:, :, 0] - P[:, :, 1]), 2 * Q], axis=2)
    lam = np.ascontiguousarray(lam_ws.reshape(S, U, nau, 3, W).transpose(0, 2, 3, 1, 4)
                               .reshape(S, 3 * nau, U, W)).astype(dtype)  # the integrator's layout
    store = np.full((S, W, 3, U * nau), np.nan, dtype)
    out = store.transpose(0, 3, 2, 1)  # (S, n_ax, 3, W), strided, as the PEM writes by column
    scalar = lam.dtype.type
    wheel_forces(lam, U - 1, scalar(0.5), scalar(1 / g0), out)  # the last unit not written
    ref = np.stack([P[:, :, 0], P[:, :, 1], Q], axis=2)
    eps = np.finfo(dtype).eps
    n = (U - 1) * nau
    np.testing.assert_allclose(out[:, :n], ref[:, :n], rtol=0, atol=8 * eps * 8e4)
    assert np.isnan(out[:, n:]).all() and out.dtype == dtype


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_slab_moments_match_numpy(dtype):
    """Mean and sum of squared deviations of the first count[s] columns of each slab."""
    rng = np.random.default_rng(8)
    Y = rng.normal(3.0, 2.0, size=(3, 7, 16)).astype(dtype)
    count = np.array([16, 16, 5])
    mean, m2 = np.empty((3, 7)), np.empty((3, 7))
    slab_moments(Y, count, mean, m2)
    for s, n in enumerate(count):
        y = Y[s, :, :n].astype(np.float64)
        _close(mean[s], y.mean(axis=1), np.abs(y).mean(axis=1))
        _close(m2[s], ((y - y.mean(axis=1, keepdims=True)) ** 2).sum(axis=1), (y**2).sum(axis=1))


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
    stay as they were. Pairs spread over two slabs; A is a strided view, as the integrator
    passes the contact forces."""
    rng = np.random.default_rng(4)
    S, R, U, W = 2, 5, 6, 9
    pairs = np.array([[0, 2], [0, 4], [0, 6], [1, 0], [1, 3], [1, 5], [1, 7]])  # [slab, column]
    other = np.array([[0, 0], [0, 1], [0, 8], [1, 2]])
    K = len(pairs)
    base = rng.normal(size=(S, U, R, W)).astype(dtype)
    A = base.copy().transpose(0, 2, 1, 3)  # (S, R, U, W), not contiguous
    phase = np.exp(1j * rng.uniform(0, 2 * np.pi, size=(U, K)))
    rows, ref, first, stop = np.array([0, 2, 3]), 1, 3, 5
    ref_out = base.transpose(0, 2, 1, 3).astype(np.float64).copy()
    for k, (sl, c) in enumerate(pairs):
        z = ref_out[sl, rows, ref, c] + 1j * ref_out[sl, rows, ref, c + 1]
        for u in range(first, stop):
            v = z * phase[u, k] * np.conj(phase[ref, k])
            ref_out[sl, rows, u, c], ref_out[sl, rows, u, c + 1] = v.real, v.imag
    for sl, c in other:
        for u in range(first, stop):
            ref_out[sl, rows, u, c] = ref_out[sl, rows, ref, c]
    mirror_units(A, rows, ref, first, stop, phase, pairs, other)
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(A, ref_out, rtol=0, atol=4 * eps * np.abs(base).max())


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_lowpass_step_matches_numpy(dtype):
    """Eq. (D.4) of pem.deck, y = d u + c . xi and xi <- Phi xi + e u, with the start at rest
    (xi = -g1 u) on the first step, against numpy over a strided (transposed) view, as the PEM
    passes its outputs by column; a few steps in sequence."""
    rng = np.random.default_rng(5)
    N, S, R, W = 4, 3, 5, 7
    phi, e, c, g1 = rng.normal(size=(N, N)) * 0.3, rng.normal(size=N), rng.normal(size=N), rng.normal(size=N)
    d = float(rng.normal())
    cast = lambda a: np.ascontiguousarray(a, dtype)
    xi = np.zeros((N, S, R, W), dtype)
    xi_ref = np.zeros((N, S, R, W))
    for n in range(4):
        base = rng.normal(size=(S, W, R)).astype(dtype)
        x = base.copy().transpose(0, 2, 1)  # (S, R, W), not contiguous
        u = x.astype(np.float64)
        if n == 0:
            xi_ref = -g1[:, None, None, None] * u[None]
        y_ref = d * u + np.tensordot(c, xi_ref, axes=1)
        xi_ref = np.tensordot(phi, xi_ref, axes=1) + e[:, None, None, None] * u[None]
        lowpass_step(x, xi, cast(phi), cast(e), cast(c), dtype(d), cast(g1), n == 0)
        eps = np.finfo(dtype).eps
        scale = np.abs(y_ref).max() + np.abs(xi_ref).max()
        np.testing.assert_allclose(x, y_ref, rtol=0, atol=32 * eps * scale)
        np.testing.assert_allclose(xi, xi_ref, rtol=0, atol=32 * eps * scale)

"""Compiled (numba) kernels for the memory-bound passes of a time step.

The integrator's matrix products run in BLAS; what is left of a step is elementwise work over
arrays of (rows x columns) that numpy can only do one pass at a time. A pass over a
1,200-column state streams it through memory and costs about as much as a matrix product on it,
so the kernels here fuse such passes. ``pem_step_sums``, ``psd_step``, ``wheel_forces``,
``slab_moments``, ``mirror_units``, ``rail_interp`` and ``lowpass_step`` each have a plain numpy
reference in ``tests/test_kernels.py`` that they must match; the integrator's passes
(``predict_rows``, ``vehicle_finish``, ``bridge_finish``, ``harmonic_rows``) are checked through
the integrator, against the dense Newmark step (``tests/test_system.py``).

Layout: every array with a column axis carries the columns as slabs, ``(n_slabs, ...,
slab_width)`` (see :mod:`pem.integrator`; the PEM's outputs also by column, (n_slabs, slab_width,
rows), for its sums).

Reproducibility: no kernel reassociates or contracts floating-point operations (no
``fastmath``), so each column's arithmetic is fixed by the source alone: the same whatever the
slab's neighbours, the array's strides or the SIMD width the compiler picks. The only sums over
columns, those of :func:`pem_step_sums` (in groups of four columns, (c0 + c1) + (c2 + c3), added
group after group, vectorised across the outputs) and :func:`slab_moments` (``LANES``
interleaved partial sums, added in lane order), run within one slab in a fixed order, so that a
slab's sum depends on its own columns only.

* :func:`pem_step_sums`: the PEM's per-slab sums over the pseudo columns k
  (:mod:`pem.pseudo_excitation`): sum_k y_k^2 per irregularity type, the spectral moments
  sum_k omega_k^m y_k^2 (m = 1, 2), the central-difference sums sum_k (y_k(t_i) - y_k(t_i-2))^2
  and sum_k y_k(t_i-1) (y_k(t_i) - y_k(t_i-2)) from which the rates follow, and the same sums
  for each wheel's P and Q, in one pass. Products and differences are formed and accumulated
  in double precision (a product of two float32 numbers is exact in float64, and so is their
  difference unless their exponents differ by more than 29, when it is rounded once), so
  single-precision columns lose nothing in the sums.
* :func:`psd_step`: the evolutionary PSD of the named outputs at one time,
  S(omega_k, t) = sum_r |y~_r,k(t)|^2 / d omega_k (Zhang et al. (2021), Eq. (1)).
* :func:`wheel_forces`: [P_L, P_R, Q] of every wheelset from the generalized contact forces
  [P_L + P_R, (g0/2)(P_L - P_R), 2Q] (Zhang et al. (2021), Eqs. (19)-(21)).
* :func:`slab_moments`: the mean and the sum of squared deviations of the first columns of each
  slab (the Monte Carlo statistics of a block of samples).

The integrator (:mod:`pem.integrator`, Newmark's acceleration form (S.3)):

* :func:`vehicle_finish`: the end of a step for the vehicle rows in one pass: the accelerations
  a_f = y_f - W A, the contact forces lambda = Shat A - R_p (into the wheelset-major layout of
  the yielded state) and the next step's predictors x~' = x~ + dt v~ + dt^2 a,
  v~' = v~ + dt a;
* :func:`bridge_finish`: the modal accelerations (the low-rank solve's last sum), the same
  predictors for the modal coordinates, and the next step's modal accelerations without the
  wheels, d0 = -(c v~' + omega^2 x~') / D;
* :func:`predict_rows`: the predictors alone (the start-up);
* :func:`harmonic_rows`: the PEM's pseudo-excitations (Eq. (P.1) of :mod:`pem.pseudo_excitation`)
  written into the excited work rows: s = base_k exp(i omega_k t), s' = i omega_k s,
  s'' = -omega_k^2 s, with the phase evaluated in double precision;
* :func:`mirror_units`: the states of the units that have not yet reached the bridge, from the
  one unit of them that is integrated (the PEM's units on rigid track differ by a phase only);
* :func:`rail_interp`: the rail shapes Gamma at the wheels, interpolated in the table of
  :class:`pem.coupling.RailShapes` (per step; numpy's version is a dozen small passes).

The outputs:

* :func:`lowpass_step`: one step of the deck accelerations' low-pass filter (:mod:`pem.deck`,
  Eq. (D.4)) for every signal, in place (numpy's version is a pass per coefficient).

Loops index slices from 0 so that numba can prove the indices non-negative (a possibly
negative index costs a wrap-around branch that stops vectorisation). Kernels are compiled on
first use and cached on disk (``cache=True``): later processes, joblib workers included, load
them in a fraction of a second.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["pem_step_sums", "psd_step", "wheel_forces", "slab_moments", "vehicle_finish", "bridge_finish",
           "predict_rows", "harmonic_rows", "mirror_units", "rail_interp", "OUTPUT_SUMS", "WHEEL_SUMS", "LANES"]

#: Per-output sums of :func:`pem_step_sums` after the n_types variances: the spectral moments
#: and the central-difference sums D = sum (y_i - y_i-2)^2, X = sum y_i-1 (y_i - y_i-2).
OUTPUT_SUMS = ("lambda1", "lambda2", "D", "X")
#: Its per-wheel sums (P of the wheel, Q of its wheelset; dP = P_i - P_i-2, dQ likewise):
#: sum P_i Q_i, P_i-1 dQ, dP Q_i-1, dP dQ.
WHEEL_SUMS = ("PQ", "PdQ", "dPQ", "dPdQ")
#: Interleaved partial sums per sum over columns (a fixed order that still vectorises).
LANES = 8


@njit(cache=True, nogil=True)
def _column_sums(X0, X1, X2, n, s, n_types, w, A):  # pragma: no cover (compiled)
    """The per-output sums of slab s over its columns (see pem_step_sums) for rows j < n of
    each block b of X0, X1, X2 (n_slabs, W, n_blocks, rows), added to A (n_types + 4, n_blocks,
    >= n); W // n_types a multiple of 4."""
    W, nb = X0.shape[1], X0.shape[2]
    per = W // n_types
    for b in range(nb):
        for t in range(n_types):
            for k in range(t * per, (t + 1) * per, 4):
                w0, w1, w2, w3 = w[s, k], w[s, k + 1], w[s, k + 2], w[s, k + 3]
                for o in range(n):
                    e0, e1 = np.float64(X0[s, k, b, o]), np.float64(X0[s, k + 1, b, o])
                    e2, e3 = np.float64(X0[s, k + 2, b, o]), np.float64(X0[s, k + 3, b, o])
                    p0, p1, p2, p3 = e0 * e0, e1 * e1, e2 * e2, e3 * e3
                    d0, d1 = e0 - np.float64(X2[s, k, b, o]), e1 - np.float64(X2[s, k + 1, b, o])
                    d2, d3 = e2 - np.float64(X2[s, k + 2, b, o]), e3 - np.float64(X2[s, k + 3, b, o])
                    A[t, b, o] += (p0 + p1) + (p2 + p3)
                    A[n_types, b, o] += (w0 * p0 + w1 * p1) + (w2 * p2 + w3 * p3)
                    A[n_types + 1, b, o] += ((w0 * (w0 * p0) + w1 * (w1 * p1))
                                             + (w2 * (w2 * p2) + w3 * (w3 * p3)))
                    A[n_types + 2, b, o] += (d0 * d0 + d1 * d1) + (d2 * d2 + d3 * d3)
                    A[n_types + 3, b, o] += ((np.float64(X1[s, k, b, o]) * d0 + np.float64(X1[s, k + 1, b, o]) * d1)
                                             + (np.float64(X1[s, k + 2, b, o]) * d2
                                                + np.float64(X1[s, k + 3, b, o]) * d3))


@njit(cache=True, nogil=True)
def pem_step_sums(T0, Tw0, T1, Tw1, T2, Tw2, n_types, w, n_rows, n_wheels, part_o, part_w):  # pragma: no cover (compiled)
    """One step's sums over the columns of each slab, written to ``part_o`` and ``part_w``.

    Parameters
    ----------
    T0, Tw0, T1, Tw1, T2, Tw2 : ndarray
        The outputs at t_i, t_i-1, t_i-2 by column
        (:meth:`pem.outputs.OutputStream.evaluate_by_column`; float32 or float64): T (n_slabs, W,
        n_other) the outputs before the wheel forces, Tw (n_slabs, W, 3, n_ax) the wheel forces,
        [P_L, P_R, Q] of every wheelset; a slab's columns are type-major, W // n_types per type.
    n_types : int
        Irregularity types (column groups per slab).
    w : ndarray
        (n_slabs, W) circular frequency omega_k of each column (rad/s).
    n_rows, n_wheels : int
        The sums are formed for the first n_rows outputs of T and the first n_wheels wheelsets
        of Tw (the others' are left as they are: the mirrored units'); a slab's columns per type
        are a multiple of 4.
    part_o : ndarray
        (n_slabs, n_out, n_types + 4), out: [sum_k y0^2 per type, sum_k w y0^2, sum_k w^2 y0^2,
        sum_k (y0 - y2)^2, sum_k y1 (y0 - y2)], outputs in the order of the output set (T's,
        then [P_L, P_R, Q] per wheelset).
    part_w : ndarray
        (n_slabs, n_ax, 2, 4), out: sum_k [P0 Q0, P1 (Q0 - Q2), (P0 - P2) Q1, (P0 - P2)(Q0 - Q2)]
        per wheel (P of the left and right wheel, Q of the wheelset).

    Notes
    -----
    Every sum runs over a slab's columns in a fixed order: in groups of four consecutive
    columns, (c0 + c1) + (c2 + c3) (the wheels' in pairs, c0 + c1), added to the running sum
    group after group. The loops run across outputs (the rows of T), which the compiler
    vectorises without reordering a sum.
    """
    S, W, n_o = T0.shape
    if W % n_types or (W // n_types) % 4:
        raise ValueError("pem_step_sums: a slab's columns per type must be a multiple of 4")
    n_ax = Tw0.shape[3]
    T0b, T1b, T2b = T0.reshape(S, W, 1, n_o), T1.reshape(S, W, 1, n_o), T2.reshape(S, W, 1, n_o)
    A = np.empty((n_types + 4, 1, n_o))
    Aw = np.empty((n_types + 4, 3, n_ax))
    B = np.empty((2, 4, n_ax))
    for s in range(S):
        A[:] = 0.0
        Aw[:] = 0.0
        B[:] = 0.0
        _column_sums(T0b, T1b, T2b, n_rows, s, n_types, w, A)
        _column_sums(Tw0, Tw1, Tw2, n_wheels, s, n_types, w, Aw)
        for side in range(2):
            b0, b1, b2, b3 = B[side, 0], B[side, 1], B[side, 2], B[side, 3]
            for k in range(0, W, 2):  # two columns: P of the wheel, Q of its wheelset
                for j in range(n_wheels):
                    P0, P1 = np.float64(Tw0[s, k, side, j]), np.float64(Tw0[s, k + 1, side, j])
                    Q0, Q1 = np.float64(Tw0[s, k, 2, j]), np.float64(Tw0[s, k + 1, 2, j])
                    dp0, dp1 = P0 - np.float64(Tw2[s, k, side, j]), P1 - np.float64(Tw2[s, k + 1, side, j])
                    dq0, dq1 = Q0 - np.float64(Tw2[s, k, 2, j]), Q1 - np.float64(Tw2[s, k + 1, 2, j])
                    b0[j] += P0 * Q0 + P1 * Q1
                    b1[j] += np.float64(Tw1[s, k, side, j]) * dq0 + np.float64(Tw1[s, k + 1, side, j]) * dq1
                    b2[j] += dp0 * np.float64(Tw1[s, k, 2, j]) + dp1 * np.float64(Tw1[s, k + 1, 2, j])
                    b3[j] += dp0 * dq0 + dp1 * dq1
        for o in range(n_rows):
            for m in range(n_types + 4):
                part_o[s, o, m] = A[m, 0, o]
        for j in range(n_wheels):
            for c in range(3):
                for m in range(n_types + 4):
                    part_o[s, n_o + 3 * j + c, m] = Aw[m, c, j]
            for side in range(2):
                for m in range(4):
                    part_w[s, j, side, m] = B[side, m, j]


@njit(cache=True, nogil=True)
def psd_step(Y, n_types, rows, dw, out):  # pragma: no cover (compiled)
    """out[p, s, j] = sum_r (re^2 + im^2) / dw[s, j] for output rows[p], point j of slab s
    (Zhang et al. (2021), Eq. (1)).

    Y : (n_slabs, n_out, W) outputs; a slab's columns type-major, pairs (real, imaginary) per
    point; dw : (n_slabs, n_points) d omega (rad/s); out : (len(rows), n_slabs, n_points).
    """
    S, _, W = Y.shape
    n_pts = dw.shape[1]
    per = W // n_types
    for p in range(rows.shape[0]):
        for s in range(S):
            y = Y[s, rows[p]]
            for k in range(n_pts):
                a = 0.0
                for t in range(n_types):
                    re = np.float64(y[t * per + 2 * k])
                    im = np.float64(y[t * per + 2 * k + 1])
                    a += re * re + im * im
                out[p, s, k] = a / dw[s, k]


@njit(cache=True, nogil=True)
def wheel_forces(lam, n_units, half, inv_g0, out):  # pragma: no cover (compiled)
    """[P_L, P_R, Q] per wheelset from lam = [P_L + P_R, (g0/2)(P_L - P_R), 2 Q] (Eqs. (19)-(21)).

    lam : (n_slabs, 3 n_axles_unit, U, W), prescribed coordinate 3 a + component of axle a of
    unit u (the integrator's layout); out : (n_slabs, n_ax, 3, W) (any strides), wheelset
    j = u n_axles_unit + a, for the units u < n_units; half = 0.5 and inv_g0 = 1 / g0 (1/m, g0
    the contact spacing) as scalars of lam's dtype, so that the arithmetic runs in the columns'
    precision.
    """
    S, npu, _, C = lam.shape
    nau = npu // 3
    for q in range(S):
        for u in range(n_units):
            for a in range(nau):
                j = u * nau + a
                for k in range(C):
                    s = lam[q, 3 * a, u, k]
                    d = lam[q, 3 * a + 1, u, k]
                    out[q, j, 0, k] = half * s + inv_g0 * d
                    out[q, j, 1, k] = half * s - inv_g0 * d
                    out[q, j, 2, k] = half * lam[q, 3 * a + 2, u, k]


@njit(cache=True, nogil=True)
def slab_moments(Y, count, mean, m2):  # pragma: no cover (compiled)
    """Mean and sum of squared deviations over the first ``count[s]`` columns of each slab.

    Y : (n_slabs, n_rows, W); count : (n_slabs,) int; mean, m2 : (n_slabs, n_rows) out (float64).
    Two passes in a fixed order (LANES interleaved partial sums, added in lane order).
    """
    S, R, _ = Y.shape
    acc = np.empty(LANES)
    for s in range(S):
        n = count[s]
        for r in range(R):
            y = Y[s, r]
            acc[:] = 0.0
            for k0 in range(0, n, LANES):
                for l in range(min(LANES, n - k0)):
                    acc[l] += np.float64(y[k0 + l])
            tot = 0.0
            for l in range(LANES):
                tot += acc[l]
            mu = tot / n
            acc[:] = 0.0
            for k0 in range(0, n, LANES):
                for l in range(min(LANES, n - k0)):
                    d = np.float64(y[k0 + l]) - mu
                    acc[l] += d * d
            tot = 0.0
            for l in range(LANES):
                tot += acc[l]
            mean[s, r] = mu
            m2[s, r] = tot


# ----------------------------------------------------------------------------- integrator
# The integrator's work arrays are (n_slabs, rows, U, W); these kernels take them as views
# (n_slabs, rows, U W), in which a slab's row holds the units' columns one after the other, so
# that each pass runs over the advanced units' n_units W entries at once.
@njit(cache=True, nogil=True)
def predict_rows(Z, Zn, zx, zv, dt, dt2):  # pragma: no cover (compiled)
    """Newmark predictors of the next step from the work rows (the start-up): with a = Z[:, i],
    x = Z[:, zx[i]], v = Z[:, zv[i]] (x~ and v~ of this step), Zn[:, zx[i]] = x + dt v + dt2 a
    and Zn[:, zv[i]] = v + dt a; Z, Zn (n_slabs, rows, U W); dt, dt2 = dt^2 as scalars of the
    arrays' dtype."""
    S, _, n = Z.shape
    for q in range(S):
        for i in range(zx.shape[0]):
            a, x, v = Z[q, i], Z[q, zx[i]], Z[q, zv[i]]
            nx, nv = Zn[q, zx[i]], Zn[q, zv[i]]
            for k in range(n):
                nx[k] = x[k] + dt * v[k] + dt2 * a[k]
            for k in range(n):
                nv[k] = v[k] + dt * a[k]


@njit(cache=True, nogil=True)
def vehicle_finish(O, T, oR, oy, Z, Zn, zx, zv, lam, dt, dt2, n):  # pragma: no cover (compiled)
    """End of a step for the vehicle rows (see :mod:`pem.integrator`).

    O, T : (n_slabs, n_p + n_f, U W): [R_p; y_f] and [Shat A; -W A], row oR[p] for prescribed
    coordinate p and oy[i] for free coordinate i; Z : (n_slabs, rows, U W) this step's work
    rows: out a_f = y_f - W A in rows 0 .. n_f - 1, reads x~, v~ in rows zx[i], zv[i]; Zn: the
    next step's work rows, out its predictors x~' = x~ + dt v~ + dt^2 a, v~' = v~ + dt a in the
    same rows; lam : (n_slabs, n_p, U W) out, lambda = Shat A - R_p; n : the first n entries of
    each row are written (the advanced units' n_units W: the others mirror one, see
    mirror_units).
    """
    S = O.shape[0]
    for q in range(S):
        for p in range(oR.shape[0]):
            src_t, src_o, dst = T[q, oR[p], :n], O[q, oR[p], :n], lam[q, p, :n]
            for k in range(n):
                dst[k] = src_t[k] - src_o[k]
        for i in range(oy.shape[0]):
            yo, wt = O[q, oy[i], :n], T[q, oy[i], :n]
            ai, xi, vi = Z[q, i, :n], Z[q, zx[i], :n], Z[q, zv[i], :n]
            nxi, nvi = Zn[q, zx[i], :n], Zn[q, zv[i], :n]
            for k in range(n):
                ai[k] = yo[k] + wt[k]
            for k in range(n):
                nxi[k] = xi[k] + dt * vi[k] + dt2 * ai[k]
            for k in range(n):
                nvi[k] = vi[k] + dt * ai[k]


@njit(cache=True, nogil=True)
def bridge_finish(Q, Qn, cb, w2, inv_db, RQ, tq, mode, dt, dt2):  # pragma: no cover (compiled)
    """The modal accelerations of a step, the next step's modal predictors and its modal
    accelerations without the wheels.

    Q, Qn : (n_slabs, 3, n_modes W) [a_q; x~_q; v~_q] of this step and (out, rows 1-2) of the
    next; cb, w2, inv_db : (n_modes W,) modal damping c_i, omega_i^2 and 1 / (1 + dt/2 c_i +
    beta dt^2 omega_i^2), each repeated over the slab's W columns (the arrays' dtype); RQ :
    (n_slabs, (n_modes + n_rail) W), whose first n_modes W entries are d0, in: this step's
    -(c v~ + omega^2 x~) / D_i, out: the next step's, -(c v~' + omega^2 x~') / D_i (the modal
    accelerations with no wheel on the bridge, Eq. (S.3)); mode: a_q = Q[:, 0] as given (0),
    a_q = d0 + tq written to Q[:, 0] (1, the low-rank solve's a_q = d0 + D^-1 Gamma^T E with tq
    its second term), a_q = d0 (2, no wheel on the bridge); tq : (n_slabs, n_modes W), read in
    mode 1 only.
    """
    S = Q.shape[0]
    n = cb.shape[0]
    for q in range(S):
        a, x, v = Q[q, 0], Q[q, 1], Q[q, 2]
        nx, nv = Qn[q, 1], Qn[q, 2]
        r = RQ[q, :n]
        if mode == 1:
            t = tq[q]
            for k in range(n):
                a[k] = r[k] + t[k]
        elif mode == 2:
            for k in range(n):
                a[k] = r[k]
        for k in range(n):
            nx[k] = x[k] + dt * v[k] + dt2 * a[k]
        for k in range(n):
            nv[k] = v[k] + dt * a[k]
        for k in range(n):
            r[k] = -(cb[k] * nv[k] + w2[k] * nx[k]) * inv_db[k]


@njit(inline="always")
def _phase(omega, t, phase, k):  # pragma: no cover (compiled)
    phase[k] = complex(np.cos(omega[k] * t), np.sin(omega[k] * t))


@njit(cache=True, nogil=True)
def harmonic_rows(Z, zX, zV, zS, mask, runs, offset, omega, base, t, phase, n_units):  # pragma: no cover (compiled)
    """Write the pseudo-excitations of step time t into the excited work rows.

    Z : (n_slabs, rows, U, W) work rows, C-contiguous; zX, zV, zS : (n_p,) rows of X~, V~ and
    s'' of prescribed coordinate p = 3 j + component of wheelset j of a unit. X~ and V~ get s
    and s' added to what is there times ``mask`` (1 on the bridge, where the rows hold
    Gamma x~_q, Gamma v~_q; 0 on rigid track), s'' is overwritten.
    mask : (n_axles_unit, U); runs : (n_runs, 3) int, [k0, k1, component]: pairs k0 .. k1 - 1
    excite one component; offset : (K,) int, pair k's real part at Z.flat[offset[k] +
    (row U + u) W] (slab s, column c: offset = s rows U W + c; imaginary part next to it);
    omega : (K,) rad/s; base : (n_axles_unit, U, K) complex128, s_j(0) of pair k; phase : (K,)
    complex128 work array; n_units: the rows of units 0 .. n_units - 1 are written.
    """
    K = omega.shape[0]
    n_a = mask.shape[0]
    _, R, U, W = Z.shape
    Zf = Z.reshape(-1)
    # the phases in groups of 8 pairs (a PEM slab's pairs of one type), so that each is computed
    # by the same code whatever the number of pairs (a vectorised cos/sin could differ between
    # a loop's body and its tail)
    full = K - K % 8
    for k0 in range(0, full, 8):
        for i in range(8):
            _phase(omega, t, phase, k0 + i)
    for k in range(full, K):
        _phase(omega, t, phase, k)
    for j in range(n_a):
        for u in range(n_units):
            m = mask[j, u]
            b = base[j, u]
            for q in range(runs.shape[0]):
                k0, k1, cmp = runs[q, 0], runs[q, 1], runs[q, 2]
                p = 3 * j + cmp
                ox, ov, os_ = (zX[p] * U + u) * W, (zV[p] * U + u) * W, (zS[p] * U + u) * W
                for k in range(k0, k1):
                    s = b[k] * phase[k]
                    w = omega[k]
                    sr, si = s.real, s.imag
                    c = offset[k]
                    Zf[ox + c] = m * Zf[ox + c] + sr
                    Zf[ox + c + 1] = m * Zf[ox + c + 1] + si
                    Zf[ov + c] = m * Zf[ov + c] - w * si
                    Zf[ov + c + 1] = m * Zf[ov + c + 1] + w * sr
                    Zf[os_ + c] = -w * w * sr
                    Zf[os_ + c + 1] = -w * w * si


@njit(cache=True, nogil=True)
def mirror_units(A, rows, ref, first, stop, phase, pairs, other):  # pragma: no cover (compiled)
    """Units first .. stop - 1 of A as the mirror image of unit ``ref`` (see :mod:`pem.integrator`):
    on every pair k of columns (pairs[k, 1], pairs[k, 1] + 1) of slab pairs[k, 0] = (real,
    imaginary part) A[:, r, u] = rho A[:, r, ref] with rho = phase[u, k] conj(phase[ref, k])
    (a complex product; rho formed in double precision, applied in A's), and
    A[s, r, u, c] = A[s, r, ref, c] on the ``other`` columns [s, c].

    A : (n_slabs, R, U, W) (any strides); rows : row indices; phase : (U, K) complex128;
    pairs : (K, 2) int; other : (n_other, 2) int."""
    K = phase.shape[1]
    rr = np.empty(K, A.dtype)
    ri = np.empty(K, A.dtype)
    for u in range(first, stop):
        for k in range(K):
            rho = phase[u, k] * np.conj(phase[ref, k])
            rr[k] = rho.real
            ri[k] = rho.imag
        for i in range(rows.shape[0]):
            for k in range(K):
                sl, c = pairs[k, 0], pairs[k, 1]
                src = A[sl, rows[i], ref]
                dst = A[sl, rows[i], u]
                re = src[c]
                im = src[c + 1]
                a = rr[k]
                b = ri[k]
                dst[c] = a * re - b * im
                dst[c + 1] = b * re + a * im
            for q in range(other.shape[0]):
                sl, c = other[q, 0], other[q, 1]
                A[sl, rows[i], u, c] = A[sl, rows[i], ref, c]


@njit(cache=True, nogil=True)
def rail_interp(table, x0, dx, x, out):  # pragma: no cover - compiled
    """Linear interpolation of the rail shape table (n, 3, n_modes) at positions x (m):
    out[j] = (1 - f) table[i] + f table[i + 1] with i + f = (x_j - x0) / dx, i clipped to the
    table (:class:`pem.coupling.RailShapes`)."""
    n = table.shape[0]
    for j in range(x.shape[0]):
        u = (x[j] - x0) / dx
        i = int(np.floor(u))
        if i < 0:
            i = 0
        if i > n - 2:
            i = n - 2
        f = u - i
        g = 1.0 - f
        for c in range(table.shape[1]):
            for m in range(table.shape[2]):
                out[j, c, m] = g * table[i, c, m] + f * table[i + 1, c, m]


@njit(cache=True, nogil=True)
def lowpass_step(x, xi, phi, e, c, d, g1, start):  # pragma: no cover (compiled)
    """Eq. (D.4) of :mod:`pem.deck` for each signal x[a, b, k] (any strides): y = d u + sum_j c_j
    xi_j, xi <- Phi xi + e u, x <- y; ``start``: first set xi = -g1 u (at rest before t = 0).
    ``xi`` (N, *x.shape), C-contiguous; the coefficients in x's dtype, each sum in the order of
    its index (the loops over k innermost, across signals, so that they vectorise)."""
    N = xi.shape[0]
    K = x.shape[2]
    u = np.empty(K, x.dtype)
    y = np.empty(K, x.dtype)
    nxt = np.empty((N, K), x.dtype)
    for a in range(x.shape[0]):
        for b in range(x.shape[1]):
            for k in range(K):
                u[k] = x[a, b, k]
            if start:
                for i in range(N):
                    for k in range(K):
                        xi[i, a, b, k] = -g1[i] * u[k]
            for k in range(K):
                y[k] = d * u[k]
            for j in range(N):
                cj = c[j]
                for k in range(K):
                    y[k] += cj * xi[j, a, b, k]
            for i in range(N):
                ei = e[i]
                for k in range(K):
                    nxt[i, k] = ei * u[k]
                for j in range(N):
                    p = phi[i, j]
                    for k in range(K):
                        nxt[i, k] += p * xi[j, a, b, k]
            for i in range(N):
                for k in range(K):
                    xi[i, a, b, k] = nxt[i, k]
            for k in range(K):
                x[a, b, k] = y[k]

"""Compiled (numba) kernels for the memory-bound passes of a time step.

The integrator's matrix products run in BLAS; what is left of a step is elementwise work over
arrays of (rows x columns) that numpy can only do one pass at a time. On this class of machine
(2 cores; about 30 GB/s from the core's cache, 9 GB/s from memory) a pass over a
1,200-column state costs about as much as a matrix product, so the kernels here fuse such
passes. Each has a plain numpy reference in ``tests/test_kernels.py`` that it must match.

* :func:`pem_step_sums`: the PEM's per-step sums over the pseudo columns k
  (:mod:`pem.pseudo_excitation`): sum_k y_k^2 per irregularity type, the spectral moments
  sum_k omega_k^m y_k^2 (m = 1, 2), the lagged sums sum_k y_k(t_i) y_k(t_i-l) (l = 1, 2) from
  which the rates follow, and the same sums for each wheel's P and Q, in one pass.
  Products are formed and accumulated in double precision (a product of two float32 numbers
  is exact in float64), so single-precision columns lose nothing in the sums; the order of
  the additions is left to the compiler (``reassoc``, so that the sums vectorise), which
  changes them by double-precision round-off only.
* :func:`psd_step`: the evolutionary PSD of the named outputs at one time,
  S(omega_k, t) = sum_r |y~_r,k(t)|^2 / d omega_k (Zhang et al. (2021), Eq. (1)).
* :func:`wheel_forces`: [P_L, P_R, Q] of every wheelset from the generalized contact forces
  [P_L + P_R, (g0/2)(P_L - P_R), 2Q] (Zhang et al. (2021), Eqs. (19)-(21)).

The integrator (:mod:`pem.system`, Newmark's acceleration form (S.3)):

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

Loops index slices from 0 so that numba can prove the indices non-negative (a possibly
negative index costs a wrap-around branch that stops vectorisation). Kernels are compiled on
first use and cached on disk (``cache=True``): later processes, joblib workers included, load
them in a fraction of a second.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["pem_step_sums", "psd_step", "wheel_forces", "vehicle_finish", "bridge_finish", "predict_rows",
           "harmonic_rows", "mirror_units", "rail_interp", "OUTPUT_SUMS", "WHEEL_SUMS"]

#: Columns of :func:`pem_step_sums`' per-output sums (after the n_types variances).
OUTPUT_SUMS = ("lambda1", "lambda2", "c1", "c2")
#: Columns of its per-wheel sums: sum P0 Q0, P0 Q1, P1 Q0, P0 Q2, P2 Q0 (index = time lag).
WHEEL_SUMS = ("pq_cov", "PQm1", "Pm1Q", "PQm2", "Pm2Q")

_FASTMATH = {"reassoc", "contract"}  # vectorised sums; no change to inf/nan semantics


@njit(cache=True, fastmath=_FASTMATH, nogil=True)
def pem_step_sums(Y0, Y1, Y2, off, n_types, w, f0, n_ax, out_o, out_w):  # pragma: no cover (compiled)
    """Add one step's sums over the pseudo columns to ``out_o`` and ``out_w`` (float64).

    Y0, Y1, Y2 : (n_out, C) outputs at t_i, t_i-1, t_i-2 (float32 or float64); columns
        ``off:`` are the pseudo columns, type-major, ``(C - off) // n_types`` per type.
    w : (C - off,) circular frequency omega_k of each pseudo column (rad/s).
    f0, n_ax : row of ws1's P_L and the number of wheelsets (rows f0 + 3 j + [0, 1, 2] are
        P_L, P_R, Q of wheelset j).
    out_o : (n_out, n_types + 4) += [sum_k y0^2 per type, sum_k w y0^2, sum_k w^2 y0^2,
        sum_k y0 y1, sum_k y0 y2].
    out_w : (n_ax, 2, 5) += sum_k [P0 Q0, P0 Q1, P1 Q0, P0 Q2, P2 Q0] per wheel (P of the left
        and right wheel, Q of the wheelset).
    """
    n_out, C = Y0.shape
    per = (C - off) // n_types
    for o in range(n_out):
        for t in range(n_types):
            lo = off + t * per
            y0 = Y0[o, lo:lo + per]
            y1 = Y1[o, lo:lo + per]
            y2 = Y2[o, lo:lo + per]
            wt = w[t * per:(t + 1) * per]
            v = 0.0
            l1 = 0.0
            l2 = 0.0
            s1 = 0.0
            s2 = 0.0
            for k in range(per):
                y = np.float64(y0[k])
                yy = y * y
                wk = wt[k]
                v += yy
                l1 += wk * yy
                l2 += wk * wk * yy
                s1 += y * np.float64(y1[k])
                s2 += y * np.float64(y2[k])
            out_o[o, t] += v
            out_o[o, n_types] += l1
            out_o[o, n_types + 1] += l2
            out_o[o, n_types + 2] += s1
            out_o[o, n_types + 3] += s2
    n = C - off
    for j in range(n_ax):
        q = f0 + 3 * j + 2
        q0 = Y0[q, off:]
        q1 = Y1[q, off:]
        q2 = Y2[q, off:]
        for side in range(2):
            p = f0 + 3 * j + side
            p0 = Y0[p, off:]
            p1 = Y1[p, off:]
            p2 = Y2[p, off:]
            a = 0.0
            b = 0.0
            c = 0.0
            d = 0.0
            e = 0.0
            for k in range(n):
                pk = np.float64(p0[k])
                qk = np.float64(q0[k])
                a += pk * qk
                b += pk * np.float64(q1[k])
                c += np.float64(p1[k]) * qk
                d += pk * np.float64(q2[k])
                e += np.float64(p2[k]) * qk
            out_w[j, side, 0] += a
            out_w[j, side, 1] += b
            out_w[j, side, 2] += c
            out_w[j, side, 3] += d
            out_w[j, side, 4] += e


@njit(cache=True, fastmath=_FASTMATH, nogil=True)
def psd_step(Y, off, n_types, rows, dw, out):  # pragma: no cover (compiled)
    """out[p, k] = sum_r (re^2 + im^2) / dw[k] for output rows[p] (Zhang et al. (2021), Eq. (1)).

    Y : (n_out, C) outputs; pseudo columns ``off:``, type-major, pairs (real, imaginary) per point.
    dw : (n_points,) d omega_k (rad/s); out : (len(rows), n_points).
    """
    n_pts = dw.shape[0]
    per = 2 * n_pts
    for p in range(rows.shape[0]):
        acc = np.zeros(n_pts)
        for t in range(n_types):
            seg = Y[rows[p], off + t * per:off + (t + 1) * per]
            for k in range(n_pts):
                re = np.float64(seg[2 * k])
                im = np.float64(seg[2 * k + 1])
                acc[k] += re * re + im * im
        for k in range(n_pts):
            out[p, k] = acc[k] / dw[k]


@njit(cache=True, nogil=True)
def wheel_forces(lam, half, inv_g0, out):  # pragma: no cover (compiled)
    """[P_L, P_R, Q] per wheelset from lam = [P_L + P_R, (g0/2)(P_L - P_R), 2 Q] (Eqs. (19)-(21)).

    lam, out : (n_ax, 3, C); half = 0.5 and inv_g0 = 1 / g0 (1/m, g0 the contact spacing) as
    scalars of lam's dtype, so that the arithmetic runs in the columns' precision.
    """
    n_ax, _, C = lam.shape
    for j in range(n_ax):
        s, d, y = lam[j, 0], lam[j, 1], lam[j, 2]
        left, right, lat = out[j, 0], out[j, 1], out[j, 2]
        for k in range(C):
            left[k] = half * s[k] + inv_g0 * d[k]
        for k in range(C):
            right[k] = half * s[k] - inv_g0 * d[k]
        for k in range(C):
            lat[k] = half * y[k]


# ----------------------------------------------------------------------------- integrator
@njit(cache=True, nogil=True)
def predict_rows(Z, Zn, zx, zv, dt, dt2):  # pragma: no cover (compiled)
    """Newmark predictors of the next step from the work rows (the start-up): with a = Z[i],
    x = Z[zx[i]], v = Z[zv[i]] (x~ and v~ of this step), Zn[zx[i]] = x + dt v + dt2 a and
    Zn[zv[i]] = v + dt a; Z, Zn (rows, U, C); dt, dt2 = dt^2 as scalars of the arrays' dtype."""
    _, U, C = Z.shape
    for i in range(zx.shape[0]):
        for u in range(U):
            a, x, v = Z[i, u], Z[zx[i], u], Z[zv[i], u]
            nx, nv = Zn[zx[i], u], Zn[zv[i], u]
            for k in range(C):
                nx[k] = x[k] + dt * v[k] + dt2 * a[k]
            for k in range(C):
                nv[k] = v[k] + dt * a[k]


@njit(cache=True, nogil=True)
def vehicle_finish(O, T, oR, oy, n_axles_unit, Z, Zn, zx, zv, lam, dt, dt2, n_units):  # pragma: no cover (compiled)
    """End of a step for the vehicle rows (see :mod:`pem.system`).

    O, T : (n_p + n_f, U, C): [R_p; y_f] and [Shat A; -W A], row oR[p] for prescribed coordinate
    p and oy[i] for free coordinate i; Z : (rows, U, C) this step's work rows: out a_f = y_f - W A
    in rows 0 .. n_f - 1, reads x~, v~ in rows zx[i], zv[i]; Zn: the next step's work rows, out
    its predictors x~' = x~ + dt v~ + dt^2 a, v~' = v~ + dt a in the same rows;
    lam : (U * n_axles_unit, 3, C) out, lambda = Shat A - R_p (prescribed coordinate p of unit u
    goes to wheelset u * n_axles_unit + p // 3, component p % 3);
    n_units : the units 0 .. n_units - 1 are advanced (the others mirror one, see mirror_units).
    """
    C = O.shape[2]
    U = n_units
    for p in range(oR.shape[0]):
        for u in range(U):
            src_t, src_o = T[oR[p], u], O[oR[p], u]
            dst = lam[u * n_axles_unit + p // 3, p % 3]
            for k in range(C):
                dst[k] = src_t[k] - src_o[k]
    for i in range(oy.shape[0]):
        for u in range(U):
            yo, wt = O[oy[i], u], T[oy[i], u]
            ai, xi, vi = Z[i, u], Z[zx[i], u], Z[zv[i], u]
            nxi, nvi = Zn[zx[i], u], Zn[zv[i], u]
            for k in range(C):
                ai[k] = yo[k] + wt[k]
            for k in range(C):
                nxi[k] = xi[k] + dt * vi[k] + dt2 * ai[k]
            for k in range(C):
                nvi[k] = vi[k] + dt * ai[k]


@njit(cache=True, nogil=True)
def bridge_finish(Q, Qn, cb, w2, inv_db, d0, tq, mode, dt, dt2):  # pragma: no cover (compiled)
    """The modal accelerations of a step, the next step's modal predictors and its modal
    accelerations without the wheels.

    Q, Qn : (3, n_modes, C) [a_q; x~_q; v~_q] of this step and (out, rows 1-2) of the next;
    cb, w2, inv_db : (n_modes,) modal damping c_i, omega_i^2 and 1 / (1 + dt/2 c_i + dt^2/4
    omega_i^2) (the arrays' dtype); d0 : (n_modes, C) in: this step's -(c v~ + omega^2 x~) / D_i,
    out: the next step's, -(c v~' + omega^2 x~') / D_i (the modal accelerations with no wheel on
    the bridge, Eq. (S.3)); mode: a_q = Q[0] as given (0), a_q = d0 + tq written to Q[0] (1,
    the low-rank solve's a_q = d0 + D^-1 Gamma^T E with tq its second term), a_q = d0 (2, no
    wheel on the bridge); tq : (n_modes, C), read in mode 1 only.
    """
    _, nm, C = Q.shape
    for m in range(nm):
        a, x, v = Q[0, m], Q[1, m], Q[2, m]
        nx, nv, r = Qn[1, m], Qn[2, m], d0[m]
        c, s, g = cb[m], w2[m], inv_db[m]
        if mode == 1:
            t = tq[m]
            for k in range(C):
                a[k] = r[k] + t[k]
        elif mode == 2:
            for k in range(C):
                a[k] = r[k]
        for k in range(C):
            nx[k] = x[k] + dt * v[k] + dt2 * a[k]
        for k in range(C):
            nv[k] = v[k] + dt * a[k]
        for k in range(C):
            r[k] = -(c * nv[k] + s * nx[k]) * g


@njit(cache=True, nogil=True)
def harmonic_rows(Z, zX, zV, zS, mask, runs, omega, base, t, phase, n_units):  # pragma: no cover (compiled)
    """Write the pseudo-excitations of step time t into the excited work rows.

    Z : (rows, U, C) work rows; zX, zV, zS : (n_p,) rows of X~, V~ and s'' of prescribed
    coordinate p = 3 j + component of wheelset j of a unit. X~ and V~ get s and s' added to what
    is there times ``mask`` (1 on the bridge, where the rows hold Gamma x~_q, Gamma v~_q; 0 on
    rigid track), s'' is overwritten.
    mask : (n_axles_unit, U); runs : (n_runs, 4) int, [k0, k1, component, column of k0]: pairs
    k0 .. k1 - 1 excite one component and have their real parts in columns c0, c0 + 2, ...
    (imaginary parts in the next column); omega : (K,) rad/s; base : (n_axles_unit, U, K)
    complex128, s_j(0) of pair k; phase : (K,) complex128 work array; n_units: the rows of units
    0 .. n_units - 1 are written.
    """
    K = omega.shape[0]
    n_a = mask.shape[0]
    for k in range(K):
        phase[k] = complex(np.cos(omega[k] * t), np.sin(omega[k] * t))
    for j in range(n_a):
        for u in range(n_units):
            m = mask[j, u]
            b = base[j, u]
            for q in range(runs.shape[0]):
                k0, k1, cmp, c0 = runs[q, 0], runs[q, 1], runs[q, 2], runs[q, 3]
                p = 3 * j + cmp
                rx, rv, rs = Z[zX[p], u], Z[zV[p], u], Z[zS[p], u]
                for i in range(k1 - k0):
                    k = k0 + i
                    c = c0 + 2 * i
                    s = b[k] * phase[k]
                    w = omega[k]
                    sr, si = s.real, s.imag
                    rx[c] = m * rx[c] + sr
                    rx[c + 1] = m * rx[c + 1] + si
                    rv[c] = m * rv[c] - w * si
                    rv[c + 1] = m * rv[c + 1] + w * sr
                    rs[c] = -w * w * sr
                    rs[c + 1] = -w * w * si


@njit(cache=True, nogil=True)
def mirror_units(A, rows, ref, first, stop, phase, c0, other):  # pragma: no cover (compiled)
    """Units first .. stop - 1 of A as the mirror image of unit ``ref`` (see :mod:`pem.system`):
    on every pair k of columns (c0 + 2 k, c0 + 2 k + 1) = (real, imaginary part)
    A[r, u] = rho A[r, ref] with rho = phase[u, k] conj(phase[ref, k]) (a complex product; rho
    formed in double precision, applied in A's), and A[r, u, c] = A[r, ref, c] on the ``other``
    columns.

    A : (R, U, C) (any strides); rows : row indices; phase : (U, K) complex128."""
    K = phase.shape[1]
    rr = np.empty(K, A.dtype)
    ri = np.empty(K, A.dtype)
    for u in range(first, stop):
        for k in range(K):
            rho = phase[u, k] * np.conj(phase[ref, k])
            rr[k] = rho.real
            ri[k] = rho.imag
        for i in range(rows.shape[0]):
            src = A[rows[i], ref]
            dst = A[rows[i], u]
            for k in range(K):
                re = src[c0 + 2 * k]
                im = src[c0 + 2 * k + 1]
                a = rr[k]
                b = ri[k]
                dst[c0 + 2 * k] = a * re - b * im
                dst[c0 + 2 * k + 1] = b * re + a * im
            for c in other:
                dst[c] = src[c]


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

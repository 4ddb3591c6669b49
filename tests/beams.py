"""Closed forms of beams for the tests: the exact natural frequencies of a continuous
Euler-Bernoulli beam on rigid or elastic supports, the discretised fixed-fixed torsion of each
span, and the static influence line of a continuous beam by the force method; with the girder
of tests/test_continuous.py and tests/test_opensees.py."""

from __future__ import annotations

import numpy as np
import scipy.optimize

#: The girder of the tests: spans (m), mass (kg/m), torsional mass (kg m^2/m), EI vertical and
#: lateral and GJ (N m^2).
SPANS = (24.0, 32.0, 24.0)
M, I_M = 42000.0, 6.0e5
EI_V, EI_L, GJ = 4.0e11, 5.0e12, 4.0e11


def continuous_beam_frequencies(spans, EI, m, f_max, support_stiffness=None) -> np.ndarray:
    """Natural frequencies (Hz) below f_max of a continuous Euler-Bernoulli beam pinned on rigid
    supports at both ends, and at the inner supports on rigid supports (``support_stiffness``
    None) or on springs of that stiffness (N/m).

    On each span w = A cos kx + B sin kx + C cosh kx + D sinh kx (k^4 = omega^2 m / EI, x from
    the span's start), with w = w'' = 0 at the two ends and over each inner support w' and w''
    continuous and either w = 0 on both sides or w continuous with the spring's force in the jump
    of the shear, EI (w3_right - w3_left) = -k w (w3 the third derivative). The 4n conditions are
    a matrix entire in k; its determinant's sign changes on a fine grid in k are bracketed and
    refined."""
    n = len(spans)

    def basis(k, x, d):  # d-th derivative of (cos, sin, cosh, sinh)(k x)
        c, s, ch, sh = np.cos(k * x), np.sin(k * x), np.cosh(k * x), np.sinh(k * x)
        return k**d * np.array([[c, s, ch, sh], [-s, c, sh, ch], [-c, -s, ch, sh], [s, -c, sh, ch]][d])

    def matrix(k):
        A = np.zeros((4 * n, 4 * n))
        rows = [(0, basis(k, 0.0, 0), None), (0, basis(k, 0.0, 2), None),
                (n - 1, basis(k, spans[-1], 0), None), (n - 1, basis(k, spans[-1], 2), None)]
        for i in range(n - 1):
            left = [basis(k, spans[i], d) for d in range(4)]
            right = [basis(k, 0.0, d) for d in range(4)]
            rows += [(i, left[1], -right[1]), (i, left[2], -right[2])]
            if support_stiffness is None:
                rows += [(i, left[0], None), (i + 1, right[0], None)]
            else:
                rows += [(i, left[0], -right[0]),
                         (i, -EI * left[3] + support_stiffness * left[0], EI * right[3])]
        for r, (i, a, b) in enumerate(rows):
            A[r, 4 * i:4 * i + 4] = a
            if b is not None:
                A[r, 4 * i + 4:4 * i + 8] = b
        return A / np.abs(A).max(axis=1, keepdims=True)

    def det(k):
        return np.linalg.det(matrix(k))

    k_max = (((2 * np.pi * f_max) ** 2) * m / EI) ** 0.25
    ks = np.linspace(1e-3, k_max, 4000)
    d = np.array([det(k) for k in ks])
    roots = [scipy.optimize.brentq(det, a, b, xtol=1e-15) for a, b, da, db in zip(ks[:-1], ks[1:], d[:-1], d[1:])
             if da * db < 0]
    return np.array([np.sqrt(EI / m) * k * k / (2 * np.pi) for k in roots])


def torsion_discrete_frequencies(spans, n_elements, GJ, I_m, f_max) -> np.ndarray:
    """Fixed-fixed torsion of each span on rigid supports, as the model discretises it: linear
    elements with consistent mass, whose n-th frequency on N equal elements of length h is exact,
    omega_n^2 = (6 c^2 / h^2) (1 - cos(n pi / N)) / (2 + cos(n pi / N)), c^2 = GJ / I_m."""
    out = []
    for L in spans:
        h = L / n_elements
        theta = np.arange(1, n_elements) * np.pi / n_elements
        w2 = 6 * GJ / I_m / h**2 * (1 - np.cos(theta)) / (2 + np.cos(theta))
        out.append(np.sqrt(w2) / (2 * np.pi))
    f = np.sort(np.concatenate(out))
    return f[f < f_max]


def ss_flexibility(x, a, length, EI):
    """Deflection (down) at x of a simply supported beam of ``length`` under a unit load at a."""
    x, a = np.broadcast_arrays(np.asarray(x, float), np.asarray(a, float))
    lo, hi = np.minimum(x, a), np.maximum(x, a)
    b = length - hi
    return b * lo * (length**2 - b**2 - lo**2) / (6 * EI * length)


def continuous_influence(c, a, spans, EI):
    """Deflection (down) at c of the continuous beam on rigid supports under a unit load at a:
    the simply supported beam over all spans with the inner supports' reactions R as the
    redundants, F R = delta(s; a) (the force method)."""
    s = np.cumsum(spans)[:-1]
    total = float(np.sum(spans))
    F = ss_flexibility(s[:, None], s[None, :], total, EI)
    a = np.atleast_1d(np.asarray(a, float))
    R = np.linalg.solve(F, ss_flexibility(s[:, None], a[None, :], total, EI))
    return ss_flexibility(c, a, total, EI) - ss_flexibility(np.full(len(s), c), s, total, EI) @ R

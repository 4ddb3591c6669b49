"""HSM samples as right-hand-side columns of the model's integrator (:mod:`pem.system`).

Column c of a batch is sample c: every wheelset j sees the sample's three irregularities at its
own position, r_jc(t) = sum_k a_k cos(kappa_k x_j(t) + phi_ck), x_j(t) = x_j(0) + V t, with
r' = V dr/dx and r'' = V^2 d^2r/dx^2. With theta = kappa x_j(0) + phi and omega = kappa V,

    r = sum_k (a cos theta) cos(omega t) - (a sin theta) sin(omega t),

so a step's values, velocities and accelerations of all wheelsets and samples are one real
matrix product [a cos theta | a sin theta] (n_axles C, 2N) @ [[cos, -w sin, -w^2 cos],
[-sin, -w cos, w^2 sin]](omega t) (2N, 3) per irregularity type. Done step by step this is a
matrix-vector product bound by memory; given the time step, the values of ``block`` steps are
computed at once, (3 block, 2N) @ (2N, n_axles W) per slab of W samples (the transposed
product, so that each step's values are contiguous), a matrix product that reuses B from
cache. With ``slab_width`` the products run slab by slab with one shape, so a sample's values
do not depend on the batch it is in.
Samples with random frequency offsets (each its own frequencies) are evaluated term by term
instead (slower).
"""

from __future__ import annotations

import numpy as np

from pem.spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES

__all__ = ["SampleColumns"]


class SampleColumns:
    """Excitation (``pem.columns.Excitation``) of a batch of :class:`IrregularitySample`.

    Parameters
    ----------
    samples : sequence of IrregularitySample
        One per column (model units: profile and alignment in m, cross-level as roll in rad).
    axle_x0 : (n_axles,) array
        Wheelset positions at t = 0, m.
    speed : float
        V, m/s.
    n_columns : int, optional
        Total columns (>= len(samples)); extra columns get no irregularity (padding).
    dt : float, optional
        Time step of the integration that calls this (t = n dt): enables blocks of steps.
    block : int
        Steps per block (with ``dt``).
    slab_width : int, optional
        Samples per slab of the products (default: all columns in one); ``n_columns`` must be
        a multiple of it.
    dtype : numpy float dtype
        Precision of the block products (float32 for single-precision integrations: the sums of
        harmonics then carry ~1e-7 relative round-off, below the integration's own).
    """

    def __init__(self, samples, axle_x0, speed, n_columns=None, dt=None, block=256, dtype=np.float64,
                 slab_width=None):
        self.samples = list(samples)
        self.x0 = np.asarray(axle_x0, dtype=float)
        self.V = float(speed)
        self.C = int(n_columns or len(self.samples))
        if self.C < len(self.samples):
            raise ValueError(f"n_columns = {self.C}: fewer than the {len(self.samples)} samples")
        self.W = self.C if slab_width is None else int(slab_width)
        if self.W < 1 or self.C % self.W:
            raise ValueError(f"n_columns = {self.C}: must be a positive multiple of slab_width = {self.W}")
        self.comp = [CONTACT_COMPONENT[t] for t in IRREGULARITY_TYPES]
        self.dtype = np.dtype(dtype)
        n = np.stack([s.n for s in self.samples]) if self.samples else np.zeros((0, 3, 0))
        self.shared = bool(len(self.samples)) and np.all(n == n[0:1])
        n_ax = len(self.x0)
        if self.shared:
            self.kappa = 2 * np.pi * n[0]  # (3, N)
            self.omega = self.kappa * self.V
            amp = self.samples[0].amplitude  # (3, N), the same for every sample on a shared grid
            B = []
            for t in range(3):
                phi = np.stack([s.phase[t] for s in self.samples])  # (n_samples, N)
                theta = self.kappa[t][None, None, :] * self.x0[:, None, None] + phi[None, :, :]
                full = np.zeros((n_ax, self.C, 2 * theta.shape[-1]))
                full[:, : len(self.samples), : theta.shape[-1]] = amp[t] * np.cos(theta)
                full[:, : len(self.samples), theta.shape[-1]:] = amp[t] * np.sin(theta)
                S = self.C // self.W  # (n_slabs, n_ax W, 2N): slab s holds samples s W .. s W + W - 1
                slabs = full.reshape(n_ax, S, self.W, -1).transpose(1, 0, 2, 3).reshape(S, n_ax * self.W, -1)
                B.append(np.ascontiguousarray(slabs, dtype=self.dtype))
            self.B = B
        self.dt, self.block = dt, int(block)
        self._cached = None  # (block index, [(n_slabs, block, 3, n_ax, W) per type])
        self._buf = None

    def _values(self, t):
        """Values, velocities, accelerations at the times t, per type: (n_slabs, len(t), 3, n_ax, W).

        Computed per slab as T^T B^T, so that one step's (n_ax, W) block of a slab is contiguous."""
        vals = []
        for r in range(3):
            w = self.omega[r][:, None]
            c, s = np.cos(w * t), np.sin(w * t)  # (N, len(t))
            T = np.concatenate([np.concatenate([c, -w * s, -(w**2) * c], axis=1),
                                np.concatenate([-s, -w * c, (w**2) * s], axis=1)])
            Tt = T.reshape(T.shape[0], 3, len(t)).transpose(2, 1, 0).reshape(3 * len(t), -1).astype(self.dtype)
            prod = Tt @ self.B[r].transpose(0, 2, 1)  # (n_slabs, 3 len(t), n_ax W), one shape per slab
            vals.append(prod.reshape(prod.shape[0], len(t), 3, len(self.x0), self.W))
        return vals

    def __call__(self, t, x):
        n_ax = len(x)
        shape = (n_ax, 3, self.C)
        if self._buf is None or self._buf[0].shape != shape:
            self._buf = tuple(np.zeros(shape, self.dtype) for _ in range(3))
        out = self._buf  # reused: the same entries are written at every call
        if not self.samples:
            return out
        if self.shared:
            if self.dt is None:
                vals, i = self._values(np.array([t])), 0
            else:
                b, i = divmod(int(round(t / self.dt)), self.block)
                if self._cached is None or self._cached[0] != b:
                    self._cached = (b, self._values((b * self.block + np.arange(self.block)) * self.dt))
                vals = self._cached[1]
            for r in range(3):
                k = self.comp[r]
                for d in range(3):  # (n_slabs, n_ax, W) -> (n_ax, C)
                    out[d][:, k, :] = vals[r][:, i, d].transpose(1, 0, 2).reshape(n_ax, self.C)
            return out
        for c, smp in enumerate(self.samples):  # per-sample frequencies (random offsets)
            for d in range(3):
                vals = smp(x, derivative=d) * self.V**d  # (3, n_ax)
                for r in range(3):
                    out[d][:, self.comp[r], c] = vals[r]
        return tuple(out)

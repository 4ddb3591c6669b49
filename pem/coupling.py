"""Wheel–rail coupling: the bridge mode shapes seen by a wheel (Gamma of Eq. (S.1)).

Zhang et al. (2021), assumption A4 distributes a wheel force to the two neighbouring bridge nodes;
with the mode shapes of :mod:`pem.bridge` this is the interpolated mode shape at the wheel,
phi(x) = [phi_z, phi_rx, phi_y](x) (vertical at the track centre, roll, lateral at the rail top).

Longitudinal load distribution by the rail
------------------------------------------
A point wheel load applied straight to the deck makes the load jump onto a beam end when a wheel
crosses an abutment or a joint. With the rigid wheel–rail contact of A2 that step excites every
bridge mode equally in acceleration, so wheel forces and bridge accelerations then depend on how
many modes are kept. The rail and its fastenings in fact spread a wheel load over a few supports:
EN 1991-2:2003, 6.3.6.1 distributes it over three sleepers (1/4, 1/2, 1/4) at spacing a. We use
its continuous counterpart, a triangular kernel of half-width a,

    Gamma(x) = integral phi(x + xi) w(xi) d xi,    w(xi) = (a - |xi|) / a^2,   |xi| <= a,      (C.1)

which has the same resultant and the same second moment as the three-sleeper rule up to a factor
(a^2/6 against a^2/2), and turns the load's arrival on a beam into a smooth ramp lasting 2a/V.
The same Gamma maps the bridge motion to the wheel (virtual work), so the coupled matrices stay
symmetric. ``spread = 0`` recovers the paper's point load (A4).

Evaluation: Gamma is tabulated once on a uniform grid (spacing ``dx``) over the deck and
interpolated linearly at the wheels at every step (the table is exact at its points; linear
interpolation errs by (k dx)^2/8 for a shape of wavenumber k: < 1e-4 for every kept mode at the
default dx = 0.05 m).
"""

from __future__ import annotations

import functools

import numpy as np

from .kernels import rail_interp

__all__ = ["RailShapes", "clear_cache"]


@functools.lru_cache(maxsize=8)
def _table(bridge, spread: float, dx: float):
    """(x0, dx, table) of Eq. (C.1) for a bridge (cached: Monte Carlo batches rebuild models)."""
    x0 = float(bridge.deck_start) - spread
    x1 = float(bridge.deck_end) + spread
    n = int(np.ceil((x1 - x0) / dx)) + 1
    step = (x1 - x0) / (n - 1)
    if spread > 0:
        # trapezoid rule for (C.1) on a grid twice finer than dx (the kernel's kinks are nodes)
        m = max(4, int(np.ceil(2 * spread / (step / 2))))
        xi = np.linspace(-spread, spread, 2 * (m // 2) + 1)
        w = (spread - np.abs(xi)) / spread**2
        w *= np.gradient(xi)
        w /= w.sum()
    else:
        xi, w = np.zeros(1), np.ones(1)
    x = x0 + step * np.arange(n)
    shapes = None
    for xk, wk in zip(xi, w):
        sh = wk * bridge.track_shapes(x + xk)  # (3, n, n_modes), a new array
        if shapes is None:
            shapes = sh
        else:
            shapes += sh
    # stored as (n, 3, n_modes) in the contact order [z, rx, y_rail], read-only (shared)
    table = np.ascontiguousarray(shapes[[0, 2, 1]].transpose(1, 0, 2))
    table.setflags(write=False)
    return x0, x1, step, table


class RailShapes:
    """Tabulated, load-spread mode shapes at the track, Eq. (C.1).

    Parameters
    ----------
    bridge : BridgeModes-like
        Anything with ``track_shapes(x) -> (3, len(x), n_modes)`` (vertical, lateral, roll),
        ``deck_start`` and ``deck_end``.
    spread : float
        Half-width a of the triangular load distribution, m (0: point load).
    dx : float
        Table spacing, m.
    """

    def __init__(self, bridge, spread: float = 0.0, dx: float = 0.05):
        if spread < 0:
            raise ValueError(f"spread = {spread}: must be >= 0 (m)")
        self.spread = float(spread)
        self.x0, self.x1, self.dx, self.table = _table(bridge, self.spread, float(dx))
        self.n_modes = self.table.shape[-1]

    def on_track(self, x: np.ndarray) -> np.ndarray:
        """Boolean mask of the wheel positions where Gamma is not identically zero."""
        return (x > self.x0) & (x < self.x1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Gamma at positions x (inside the table): (len(x), 3, n_modes), order [z, rx, y_rail]."""
        x = np.ascontiguousarray(x, dtype=float).reshape(-1)
        out = np.empty((x.size,) + self.table.shape[1:])
        rail_interp(self.table, self.x0, self.dx, x, out)
        return out


def clear_cache() -> None:
    """Forget the rail tables made so far (for timing a model built from nothing)."""
    _table.cache_clear()

r"""The deck line: mode shapes along the track from their values at stations.

A bridge's modes are known at stations x_j along the track, each on one deck piece (a girder
between two joints). Each station carries the six section-centre components of every mode:
translations ux, uy, uz and rotations rx, ry, rz (ry = −duz/dx, rz = duy/dx). Between two
stations of one piece the shapes are interpolated as on a beam element: uz and uy by cubic
Hermite polynomials from the two translations and slopes, ry and rz as their derivatives, ux and
rx linearly. Between the last station of one piece and the first of the next (a joint: the
girders' ends, and the gap between them) every component is interpolated linearly: the rail
bridges the gap. Outside [deck_start, deck_end] every shape is zero (rigid approach and exit
track).

The track point lies at (y, z) = (e, h) from the section centre (the track's eccentricity and
the rail-top height), so that, with u + θ × r (unless the stations carry the rail-top lateral
u_r, which then replaces uy − h rx at the stations, the difference linear between them),

    vertical at the track centre  w_t = uz + e rx,
    lateral at the rail top       v_t = uy − h rx,
    roll                          θ_t = rx.

:class:`DeckLine` holds the segments and evaluates both; the finite-element bridge
(:mod:`pem.bridge`, stations at its deck nodes) and a bridge from a modal file
(:mod:`pem.bridges.modal_file`) share it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DeckLine", "COMPONENTS"]

#: The six section-centre components of a station, in the order of the arrays.
COMPONENTS = ("ux", "uy", "uz", "rx", "ry", "rz")

#: Joints shorter than this (m) are no segment: the two pieces meet at one point.
JOINT_LENGTH = 1e-12


def _section_weights(xi: np.ndarray, Le: np.ndarray, herm: np.ndarray) -> np.ndarray:
    """(P, 6, 12) weights mapping the 12 values of a segment (6 components at its start station,
    then at its end station) to ux, uy, uz, rx, ry, rz at local coordinate xi ∈ [0, 1].

    Beam segments (herm True): cubic Hermite N1..N4 for uy (slope +rz) and uz (slope −ry), their
    derivatives for rz = duy/dx and ry = −duz/dx, linear for ux and rx.  Joint segments: linear
    for all six."""
    P = len(xi)
    W = np.zeros((P, 6, 12))
    x, L = xi, Le
    h = herm.astype(float)
    g = 1.0 - h
    x2 = x * x
    x3 = x2 * x
    a, b = 1.0 - x, x
    N1, N2, N3, N4 = 1 - 3 * x2 + 2 * x3, x - 2 * x2 + x3, 3 * x2 - 2 * x3, x3 - x2
    D1 = (6 * x2 - 6 * x) / L          # dN1/dx (per metre)
    D2, D4 = 1 - 4 * x + 3 * x2, 3 * x2 - 2 * x   # dN2/dξ, dN4/dξ (N2 L, N4 L multiply slopes)
    W[:, 0, 0], W[:, 0, 6] = a, b
    W[:, 3, 3], W[:, 3, 9] = a, b
    # uy (duy/dx = rz)
    W[:, 1, 1], W[:, 1, 5] = h * N1 + g * a, h * N2 * L
    W[:, 1, 7], W[:, 1, 11] = h * N3 + g * b, h * N4 * L
    # uz (duz/dx = -ry)
    W[:, 2, 2], W[:, 2, 4] = h * N1 + g * a, -h * N2 * L
    W[:, 2, 8], W[:, 2, 10] = h * N3 + g * b, -h * N4 * L
    # ry = -duz/dx
    W[:, 4, 2], W[:, 4, 4] = -h * D1, h * D2 + g * a
    W[:, 4, 8], W[:, 4, 10] = h * D1, h * D4 + g * b
    # rz = duy/dx
    W[:, 5, 1], W[:, 5, 5] = h * D1, h * D2 + g * a
    W[:, 5, 7], W[:, 5, 11] = -h * D1, h * D4 + g * b
    return W


def _per_segment(W: np.ndarray, s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """out[p] = W[p] @ values[s[p]] for weights W (P, k, 12) on segments s (P,), values
    (n_seg, 12, n_modes): one product per segment present, without gathering a (P, 12, n_modes)
    copy of the stations' values (the rail table asks for 10^5 points)."""
    P, k = W.shape[:2]
    out = np.empty((P, k, values.shape[-1]))
    order = np.argsort(s, kind="stable")
    for idx in np.split(order, np.flatnonzero(np.diff(s[order])) + 1):
        if idx.size:
            out[idx] = (W[idx].reshape(-1, W.shape[-1]) @ values[s[idx[0]]]).reshape(idx.size, k, -1)
    return out


@dataclass(frozen=True, eq=False)
class DeckLine:
    """Mode shapes along the deck, piecewise between stations (module docstring).

    Build it with :meth:`from_stations`; ``stations`` gives the stations back.
    """

    x0: np.ndarray        # (n_seg,) start of each segment, ascending
    length: np.ndarray    # (n_seg,)
    hermite: np.ndarray   # (n_seg,) bool: True within a piece, False across a joint
    values: np.ndarray    # (n_seg, 12, n_modes): 6 components at the start station, then at the end
    x: np.ndarray         # (n_station,) the stations
    piece: np.ndarray     # (n_station,) deck piece of each station, 0-based, non-decreasing
    shapes: np.ndarray    # (n_station, 6, n_modes) the components at the stations
    rail: np.ndarray | None = None          # (n_station, n_modes) the rail-top lateral, where given
    rail_values: np.ndarray | None = None   # (n_seg, 2, n_modes): rail at the start station, the end

    @classmethod
    def from_stations(cls, x, piece, shapes, rail=None) -> "DeckLine":
        """The deck line through stations ``x`` (m, ascending within each piece, the pieces in
        order along the track), ``piece`` (int, non-decreasing) and ``shapes`` (n_station, 6,
        n_modes): ux, uy, uz (m), rx, ry, rz (rad) of each mode at each station; ``rail``
        (n_station, n_modes, optional): the lateral displacement at the rail top (m), where it
        is not uy − h rx of the section (:meth:`track_shapes`)."""
        x = np.asarray(x, float)
        piece = np.asarray(piece, int)
        shapes = np.asarray(shapes, float)
        x0, length, herm, a_idx, b_idx = [], [], [], [], []
        for a in range(len(x) - 1):
            b = a + 1
            same = piece[a] == piece[b]
            if not same and x[b] - x[a] <= JOINT_LENGTH:
                continue
            x0.append(x[a]); length.append(x[b] - x[a]); herm.append(bool(same))
            a_idx.append(a); b_idx.append(b)
        values = np.ascontiguousarray(np.concatenate([shapes[a_idx], shapes[b_idx]], axis=1))
        rail_values = None
        if rail is not None:
            rail = np.asarray(rail, float)
            rail_values = np.ascontiguousarray(np.stack([rail[a_idx], rail[b_idx]], axis=1))
        for arr in (x, piece, shapes, values, rail, rail_values):
            if arr is not None:
                arr.flags.writeable = False
        return cls(np.array(x0), np.array(length), np.array(herm, dtype=bool), values, x, piece, shapes,
                   rail, rail_values)

    def select(self, modes) -> "DeckLine":
        """The deck line of the modes ``modes`` (indices or a boolean mask) only."""
        rail = None if self.rail is None else np.asarray(self.rail)[:, modes]
        return DeckLine.from_stations(self.x, self.piece, np.asarray(self.shapes)[:, :, modes], rail)

    @property
    def deck_start(self) -> float:
        """x of the first station, m."""
        return float(self.x[0])

    @property
    def deck_end(self) -> float:
        """x of the last station, m."""
        return float(self.x[-1])

    @property
    def n_modes(self) -> int:
        return self.values.shape[-1]

    def _locate(self, x):
        x = np.atleast_1d(np.asarray(x, dtype=float)).ravel()
        inside = (x >= self.deck_start) & (x <= self.deck_end)
        s = np.clip(np.searchsorted(self.x0, x, side="right") - 1, 0, len(self.x0) - 1)
        xi = np.clip((x - self.x0[s]) / self.length[s], 0.0, 1.0)
        return x, inside, s, xi

    def section_shapes(self, x) -> np.ndarray:
        """(6, len(x), n_modes): ux, uy, uz, rx, ry, rz at the section centre at deck position(s) x
        (zero outside [deck_start, deck_end])."""
        x, inside, s, xi = self._locate(x)
        W = _section_weights(xi, self.length[s], self.hermite[s])
        W[~inside] = 0.0
        return _per_segment(W, s, self.values).transpose(1, 0, 2)

    def track_shapes(self, x, eccentricity: float, track_height: float) -> np.ndarray:
        """(3, len(x), n_modes): the vertical displacement at the track centre uz + e rx, the
        lateral at the rail top uy − h rx and the roll rx, with e = ``eccentricity`` and
        h = ``track_height`` (m); zero outside [deck_start, deck_end].

        Where the stations carry the rail-top lateral u_r (``rail``), the lateral is u_r at the
        stations: uy − h rx of the section plus the difference u_r − (uy − h rx), linear
        between two stations."""
        x, inside, s, xi = self._locate(x)
        W = _section_weights(xi, self.length[s], self.hermite[s])
        e, h = eccentricity, track_height
        Wt = np.empty((len(x), 3, 12))
        Wt[:, 0] = W[:, 2] + e * W[:, 3]
        Wt[:, 1] = W[:, 1] - h * W[:, 3]
        Wt[:, 2] = W[:, 3]
        if self.rail is not None:  # less the linear part of uy - h rx; the rail's is added below
            a, b = 1.0 - xi, xi
            Wt[:, 1, 1] -= a
            Wt[:, 1, 7] -= b
            Wt[:, 1, 3] += h * a
            Wt[:, 1, 9] += h * b
        Wt[~inside] = 0.0
        out = _per_segment(Wt, s, self.values)
        if self.rail is not None:
            Wr = np.stack([1.0 - xi, xi], axis=1)[:, None, :]
            Wr[~inside] = 0.0
            out[:, 1] += _per_segment(Wr, s, self.rail_values)[:, 0]
        return out.transpose(1, 0, 2)

r"""Where a bridge's spans, girders, bearings and piers are along the track.

A bridge is a row of spans, bearing to bearing, of lengths L_1 … L_n, grouped from the first
into girders: a girder of one span is simply supported, a girder of several is continuous over
the piers between them.  Every girder reaches beyond its first and last bearing by the overhang
o, and the gap g separates the ends of adjacent girders.  Along the track (x from the first beam
end, m):

* girder j starts at s_j and ends at e_j = s_j + o + Σ_{spans of j} L_i + o, and s_{j+1} = e_j + g;
* span i's bearings are at b_i⁰ and b_i¹ = b_i⁰ + L_i; in a girder the next span's first bearing
  is this span's last (b_{i+1}⁰ = b_i¹);
* pier i (between spans i and i+1, i = 1 … n − 1) stands at the midpoint of b_i¹ and b_{i+1}⁰:
  under the common bearing inside a continuous girder, in the middle of the gap between two
  girders (when both overhangs are o).

So the girders of the paper (Zhang et al. (2021), Fig. 3) are ``girders = (1, 1, 1, 1, 1)``: five
simply supported spans of 31.5 m, o = 0.55 m, g = 0.10 m.  A girder continuous over three spans is
``girders = (3,)``.

The model (:mod:`pem.bridge_fe`), a modal file's check against the case (:mod:`pem.model`) and the
case's derived values (:mod:`pem.case`) all take the geometry from :class:`SpanLayout`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["SpanLayout", "girders_of"]


def girders_of(continuity, n_spans: int) -> tuple[int, ...]:
    """The spans of each girder from the case key ``bridge.continuity``.

    Parameters
    ----------
    continuity : str or sequence of int
        ``"simple"``: every span its own girder; ``"continuous"``: one girder over all spans; a
        list of positive integers summing to ``n_spans``: the spans of each girder from the first.
    n_spans : int
        The number of spans.

    Returns
    -------
    tuple of int
        Spans per girder, from the first, summing to ``n_spans``.
    """
    if continuity == "simple":
        return (1,) * int(n_spans)
    if continuity == "continuous":
        return (int(n_spans),)
    counts = tuple(int(c) for c in continuity)
    if any(c < 1 for c in counts) or sum(counts) != int(n_spans):
        raise ValueError(f"girders {list(counts)} must be positive and sum to the {n_spans} spans")
    return counts


@dataclass(frozen=True)
class SpanLayout:
    """The spans, girders and supports of a bridge along the track (see the module docstring).

    Parameters
    ----------
    spans : sequence of float
        Span lengths L_i bearing to bearing, m, from the first.
    girders : sequence of int
        Spans per girder, from the first; summing to ``len(spans)``.
    overhang : float
        o, beam end to the girder's first and last bearing, m.
    gap : float
        g, between the ends of adjacent girders, m.
    """

    spans: tuple[float, ...]
    girders: tuple[int, ...]
    overhang: float
    gap: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "spans", tuple(float(L) for L in self.spans))
        object.__setattr__(self, "girders", tuple(int(c) for c in self.girders))
        if not self.spans or min(self.spans) <= 0:
            raise ValueError("spans must be one or more positive lengths")
        if min(self.girders, default=0) < 1 or sum(self.girders) != len(self.spans):
            raise ValueError(f"girders {list(self.girders)} must be positive and sum to the {len(self.spans)} spans")
        if self.overhang < 0 or self.gap < 0:
            raise ValueError("overhang >= 0 and gap >= 0 required")

    @classmethod
    def from_keys(cls, n_spans: int, span_length: float, span_lengths: Sequence[float], girders: Sequence[int],
                  overhang: float, gap: float) -> "SpanLayout":
        """The layout of the bridge keys.

        Parameters
        ----------
        n_spans : int
            Number of spans where ``span_lengths`` is empty.
        span_length : float
            Their length bearing to bearing, m.
        span_lengths : sequence of float
            Unequal spans from the first, m; empty for ``n_spans`` of ``span_length``.
        girders : sequence of int
            Spans per girder from the first; empty for every span simply supported.
        overhang, gap : float
            m.
        """
        spans = tuple(span_lengths) or (float(span_length),) * int(n_spans)
        return cls(spans, tuple(girders) or (1,) * len(spans), overhang, gap)

    # ------------------------------------------------------------------ derived geometry
    @property
    def n_spans(self) -> int:
        """Number of spans."""
        return len(self.spans)

    @property
    def n_girders(self) -> int:
        """Number of girders."""
        return len(self.girders)

    @property
    def girder_of_span(self) -> np.ndarray:
        """(n_spans,) 0-based girder of each span."""
        return np.repeat(np.arange(self.n_girders), self.girders)

    def _walk(self) -> tuple[np.ndarray, np.ndarray]:
        """(girder ends (n_girders, 2), bearings (n_spans, 2)) by walking along the deck."""
        ends = np.zeros((self.n_girders, 2))
        bearings = np.zeros((self.n_spans, 2))
        x, i = 0.0, 0
        for j, count in enumerate(self.girders):
            ends[j, 0] = x
            x += self.overhang
            for _ in range(count):
                bearings[i] = (x, x + self.spans[i])
                x += self.spans[i]
                i += 1
            x += self.overhang
            ends[j, 1] = x
            x += self.gap
        return ends, bearings

    @property
    def girder_ends(self) -> np.ndarray:
        """(n_girders, 2) x of each girder's first and last beam end, m."""
        return self._walk()[0]

    @property
    def bearings(self) -> np.ndarray:
        """(n_spans, 2) x of each span's first and last bearing, m."""
        return self._walk()[1]

    @property
    def pier_x(self) -> np.ndarray:
        """(n_spans − 1,) x of the piers, m: between spans i and i + 1, the midpoint of their
        adjacent bearings."""
        b = self.bearings
        return 0.5 * (b[:-1, 1] + b[1:, 0])

    @property
    def pitch(self) -> float:
        """From the first span's first bearing to the second span's, m (a span's length plus
        two overhangs and the gap where every span is simply supported)."""
        if self.n_spans > 1:
            b = self.bearings
            return float(b[1, 0] - b[0, 0])
        return self.spans[0] + 2.0 * self.overhang + self.gap

    @property
    def continuous_at_pier(self) -> np.ndarray:
        """(n_spans − 1,) True where pier i carries a girder continuous over it (one bearing),
        False where two girders end on it (two bearings, one each side)."""
        g = self.girder_of_span
        return g[:-1] == g[1:]

    @property
    def deck_length(self) -> float:
        """First to last beam end, m."""
        return float(self.girder_ends[-1, 1])

    @property
    def longest_span(self) -> float:
        """The longest span bearing to bearing, m."""
        return max(self.spans)

    @property
    def shortest_span(self) -> float:
        """The shortest span bearing to bearing, m."""
        return min(self.spans)

    def span_extent(self, span: int) -> tuple[float, float]:
        """x of the ends of ``span`` (1-based), m: its bearings, and the beam end beyond a bearing
        that ends a girder."""
        i = int(span) - 1
        b = self.bearings[i]
        g = self.girder_of_span
        first = i == 0 or g[i - 1] != g[i]
        last = i == self.n_spans - 1 or g[i + 1] != g[i]
        return float(b[0] - (self.overhang if first else 0.0)), float(b[1] + (self.overhang if last else 0.0))

    def pier_loads(self, weight_per_length: float) -> np.ndarray:
        """(n_spans − 1,) the static load on each pier of a girder of ``weight_per_length`` (N/m),
        N: half of each adjacent span and its overhangs where two girders end on it, and 1.25
        times the half spans on either side under a continuous girder (the inner support of two
        equal continuous spans carries 1.25 w L; more spans carry less)."""
        L = np.asarray(self.spans)
        half = 0.5 * (L[:-1] + L[1:])
        return weight_per_length * np.where(self.continuous_at_pier, 1.25 * half, half + 2.0 * self.overhang)

    def midspan(self, span: int) -> float:
        """x of mid-span of ``span`` (1-based), m."""
        if not 1 <= int(span) <= self.n_spans:
            raise ValueError(f"span must be in 1..{self.n_spans}")
        b = self.bearings[int(span) - 1]
        return float(0.5 * (b[0] + b[1]))

    def describe(self) -> str:
        """One line: ``5 simply supported spans of 31.5 m``, ``3 spans of 24, 32, 24 m, continuous``."""
        same = len(set(self.spans)) == 1
        lengths = f"{self.spans[0]:g} m" if same else ", ".join(f"{L:g}" for L in self.spans) + " m"
        n = self.n_spans
        what = "span" if n == 1 else "spans"
        if all(c == 1 for c in self.girders):
            return f"{n} simply supported {what} of {lengths}"
        if self.n_girders == 1:
            return f"{n} {what} of {lengths}, one continuous girder"
        return f"{n} {what} of {lengths}, girders of {'+'.join(str(c) for c in self.girders)} spans"

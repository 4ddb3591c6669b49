"""Closed-form references for verification (docs/paper_corrections.md, section 4).

* :func:`fryba_midspan` -- moving constant force on a simply supported beam (Frýba 1972):

      w(L/2, t)/v0 = sum_{j odd} sin(j pi/2) / (j^2 (j^2 - alpha^2)) [sin(j pi tau) - (alpha/j) sin(j^2 pi tau/alpha)],

  v0 = 2 P L^3 / (pi^4 EI), alpha = V / (2 f1 L), tau = V t / L, 0 <= tau <= 1 (undamped).
* :func:`ss_beam_frequency` -- f_n = (n^2 pi / (2 L^2)) sqrt(EI/m) (bending) and
  f_n = (n / (2L)) sqrt(GJ/I_m) (torsion).
* :func:`span_frequencies` -- the first vertical, lateral and torsional frequencies of a span:
  the targets, or :func:`ss_beam_frequency` of the stiffnesses given instead.
* :func:`ss_midspan_influence` -- static mid-span deflection of a simply supported beam with
  overhangs under a unit downward load at x (bearing-to-bearing coordinate).
* :class:`SimplySupportedModes` -- exact modes of a simply supported Euler-Bernoulli span
  (vertical bending only), with the interface of :class:`pem.bridge.BridgeModes`, so the
  integrator can be checked independently of the finite-element bridge.

Frýba, L. (1972). Vibration of Solids and Structures under Moving Loads. Noordhoff, Ch. 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "fryba_midspan",
    "ss_beam_frequency",
    "span_frequencies",
    "SECTION_FREQUENCY",
    "SECTION_KEYS",
    "ss_midspan_influence",
    "SimplySupportedModes",
]


def fryba_midspan(tau, alpha: float, n_terms: int = 2001) -> np.ndarray:
    """w(L/2)/v0 under a moving constant force, undamped, for tau = V t / L in [0, 1]."""
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    j = np.arange(1, n_terms + 1, 2, dtype=float)[:, None]
    if np.any(np.isclose(j, alpha)):
        raise ValueError(f"alpha = {alpha}: resonant (alpha = j); choose another speed")
    terms = np.sin(j * np.pi / 2) / (j**2 * (j**2 - alpha**2)) * (
        np.sin(j * np.pi * tau) - (alpha / j) * np.sin(j**2 * np.pi * tau / alpha)
    )
    return terms.sum(axis=0)


def ss_beam_frequency(n, length: float, stiffness: float, inertia: float, kind: str = "bending"):
    """n-th natural frequency (Hz) of a simply supported span.

    ``kind="bending"``: stiffness EI (N m^2), inertia m (kg/m).
    ``kind="torsion"``: stiffness GJ (N m^2), inertia I_m (kg m^2/m).
    """
    n = np.asarray(n, dtype=float)
    if kind == "bending":
        return n**2 * np.pi / (2 * length**2) * np.sqrt(stiffness / inertia)
    if kind == "torsion":
        return n / (2 * length) * np.sqrt(stiffness / inertia)
    raise ValueError(f"kind = {kind!r}: must be 'bending' or 'torsion'")


#: Section stiffness -> the span frequency it decides.
SECTION_FREQUENCY = {"EI_vertical": "vertical_frequency", "EI_lateral": "lateral_frequency",
                     "GJ": "torsional_frequency"}
#: The span stiffnesses (N m^2) that can be given instead of calibrated (the case key
#: ``bridge.section``).
SECTION_KEYS = tuple(SECTION_FREQUENCY)
#: Section stiffness -> (the inertia that goes with it, the kind of :func:`ss_beam_frequency`).
_SECTION_INERTIA = {"EI_vertical": ("mass_per_length", "bending"), "EI_lateral": ("mass_per_length", "bending"),
                    "GJ": ("torsional_inertia_per_length", "torsion")}


def span_frequencies(span_length: float, targets, inertias, section, target_span: float | None = None
                     ) -> dict[str, float]:
    """First vertical, lateral and torsional frequencies (Hz) of a simply supported span of
    ``span_length`` (m).

    ``targets``: a mapping with ``vertical_frequency``, ``lateral_frequency``,
    ``torsional_frequency`` (Hz), the calibration's targets for a span of ``target_span`` (m;
    default ``span_length``), whose closed-form section the span has: its bending frequencies
    scale as (target_span / span_length)^2 and its torsional one as target_span / span_length.
    ``inertias``: ``mass_per_length`` (kg/m) and ``torsional_inertia_per_length`` (kg m^2/m);
    ``section``: the stiffnesses given instead of calibrated, any of ``EI_vertical``,
    ``EI_lateral``, ``GJ`` (N m^2), whose frequency is :func:`ss_beam_frequency`.
    """
    ratio = (float(span_length) if target_span is None else float(target_span)) / float(span_length)
    out = {}
    for name, key in SECTION_FREQUENCY.items():
        inertia, kind = _SECTION_INERTIA[name]
        if name in section:
            out[key] = float(ss_beam_frequency(1, float(span_length), float(section[name]),
                                               float(inertias[inertia]), kind))
        else:
            out[key] = float(targets[key]) * (ratio ** 2 if kind == "bending" else ratio)
    return out


def ss_midspan_influence(x, length: float, EI: float) -> np.ndarray:
    """Static mid-span deflection (m, + up) under a unit downward force (1 N) at x.

    x is measured from the first bearing; 0 <= x <= L gives the simply supported span,
    x < 0 or x > L a load on an overhang (which lifts mid-span: w = a L^2 / (16 EI), a the
    distance beyond the bearing).
    """
    x = np.asarray(x, dtype=float)
    L = length
    xi = np.clip(x, 0.0, L)
    b = np.minimum(xi, L - xi)
    inside = -b * (3 * L**2 - 4 * b**2) / (48 * EI)
    a = np.where(x < 0, -x, np.where(x > L, x - L, 0.0))
    return np.where((x >= 0) & (x <= L), inside, a * L**2 / (16 * EI))


@dataclass(frozen=True)
class SimplySupportedModes:
    """Exact vertical modes of one simply supported span, bearings at x = 0 and x = L.

    phi_n(x) = sqrt(2 / (m L)) sin(n pi x / L) (mass-normalised), w_n = (n pi / L)^2 sqrt(EI/m).
    Lateral and roll shapes are zero. ``damping_ratio`` gives modal damping c_n = 2 zeta w_n.
    A :class:`pem.bridge.ModalBridge`: the integrator runs on it as on the FE bridge.
    """

    length: float
    EI: float
    m: float
    n_modes: int = 20
    damping_ratio: float = 0.0

    @property
    def frequencies_hz(self) -> np.ndarray:
        return ss_beam_frequency(np.arange(1, self.n_modes + 1), self.length, self.EI, self.m)

    @property
    def damping(self) -> np.ndarray:
        return 2 * self.damping_ratio * 2 * np.pi * self.frequencies_hz

    @property
    def deck_start(self) -> float:
        return 0.0

    @property
    def deck_end(self) -> float:
        return self.length

    @property
    def n_spans(self) -> int:
        return 1

    def _phi(self, x):
        x = np.atleast_1d(np.asarray(x, dtype=float))
        n = np.arange(1, self.n_modes + 1)
        phi = np.sqrt(2 / (self.m * self.length)) * np.sin(np.pi * np.outer(x, n) / self.length)
        inside = (x >= 0) & (x <= self.length)
        return phi * inside[:, None]

    def track_shapes(self, x) -> np.ndarray:
        phi = self._phi(x)
        z = np.zeros_like(phi)
        return np.stack([phi, z, z])

    def section_shapes(self, x) -> np.ndarray:
        phi = self._phi(x)
        z = np.zeros_like(phi)
        return np.stack([z, z, phi, z, z, z])

    def midspan(self, span: int = 1) -> float:
        return self.length / 2

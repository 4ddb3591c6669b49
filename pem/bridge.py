r"""The bridge as the integrator sees it: mass-normalised modes, modal damping and the shapes
along the track.

:class:`ModalBridge` is what the coupled system (:mod:`pem.system`), the rail coupling
(:mod:`pem.coupling`) and the outputs (:mod:`pem.outputs`) read from a bridge. :class:`BridgeModes`
(from the finite-element bridge, :mod:`pem.bridge_fe`, calibrated by :mod:`pem.bridge_calibration`)
and :class:`pem.closed_forms.SimplySupportedModes` (one span's exact modes) implement it.

Modes and damping
-----------------
K φ = ω² M φ on the reduced DOFs (dense, scipy.linalg.eigh), all modes with f < ``mode_cutoff``,
mass-normalised φᵀMφ = 1; each mode's sign is fixed so that its largest full-DOF component is
positive.  Rayleigh damping C = a0 M + a1 K with damping ratio ζ at the two frequencies
``rayleigh_frequencies`` f1, f2 (ω = 2πf):

    a0 = 2ζ ω1 ω2 / (ω1 + ω2),   a1 = 2ζ / (ω1 + ω2),   ζ(ω) = a0/(2ω) + a1 ω/2,

and in modal coordinates (unit modal mass) c_i = a0 + a1 ω_i² [1/s], ζ_i = c_i/(2ω_i).
Zhang et al. (2021) use Rayleigh damping "from the first two frequencies" with ζ = 0.01 (Table 3);
the case file reads them as the first vertical and torsional span modes, 7 and 15 Hz.

Track shapes
------------
At a deck position x within a beam, uz and uy are interpolated by cubic Hermite polynomials from
the nodal translations and bending rotations (duz/dx = −ry, duy/dx = +rz), ux and rx linearly;
ry = −duz/dx, rz = duy/dx of the same cubics.  Across a gap between two beam ends, every quantity
is interpolated linearly between the two beam-end values (the rail bridges the gap).  Outside
[deck_start, deck_end] everything is zero (rigid approach and exit track).  The track point is at
(y, z) = (e, h) relative to the section centre, so with u + θ × r:

    vertical at the track centre  w_t = uz + e rx,
    lateral at the rail top       v_t = uy − h rx,
    roll                          θ_t = rx.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from threadpoolctl import threadpool_limits

from .bridge_calibration import calibrate
from .bridge_fe import (CLASS_NAMES, CLASSES, DOMINANCE, BridgeModelError, BridgeParameters, FEModel, SpanSection,
                        build_fe, eigenmodes_by_plane, rayleigh_coefficients, strain_energy_fractions)

__all__ = ["ModalBridge", "BridgeModes", "bridge_modes"]


@runtime_checkable
class ModalBridge(Protocol):
    """What the integrator, the rail coupling and the outputs need from a bridge.

    Units SI; x along the track (m), the deck between ``deck_start`` and ``deck_end`` and rigid
    track outside it, where every shape is zero.
    """

    @property
    def frequencies_hz(self) -> np.ndarray:
        """(n_modes,) natural frequencies, Hz, ascending."""

    @property
    def damping(self) -> np.ndarray:
        """(n_modes,) modal damping c_i = 2 zeta_i omega_i, 1/s (unit modal mass)."""

    @property
    def deck_start(self) -> float:
        """x of the first beam end, m."""

    @property
    def deck_end(self) -> float:
        """x of the last beam end, m."""

    def track_shapes(self, x) -> np.ndarray:
        """(3, len(x), n_modes): the vertical displacement at the track centre (m), the lateral
        at the rail top (m) and the roll (rad) of each mass-normalised mode at positions x."""

    def section_shapes(self, x) -> np.ndarray:
        """(6, len(x), n_modes): ux, uy, uz, rx, ry, rz of the section centre at positions x."""

    def midspan(self, span: int) -> float:
        """x of mid-span of span ``span`` (1-based), m."""

# --------------------------------------------------------------------------------------------
# modes and deck interpolation
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _DeckSegments:
    """Piecewise description of the deck line: beam elements (Hermite) and gaps (linear)."""

    x0: np.ndarray        # (n_seg,) start of each segment, ascending
    length: np.ndarray    # (n_seg,)
    hermite: np.ndarray   # (n_seg,) bool: True within a beam, False across a gap
    values: np.ndarray    # (n_seg, 12, n_modes): the 6 DOFs of the start node then of the end node


def _per_segment(W: np.ndarray, s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """out[p] = W[p] @ values[s[p]] for weights W (P, k, 12) on segments s (P,), values
    (n_seg, 12, n_modes): one product per segment present, without gathering a (P, 12, n_modes)
    copy of the nodal values (the rail table asks for 10^5 points)."""
    P, k = W.shape[:2]
    out = np.empty((P, k, values.shape[-1]))
    order = np.argsort(s, kind="stable")
    for idx in np.split(order, np.flatnonzero(np.diff(s[order])) + 1):
        if idx.size:
            out[idx] = (W[idx].reshape(-1, 12) @ values[s[idx[0]]]).reshape(idx.size, k, -1)
    return out


def _section_weights(xi: np.ndarray, Le: np.ndarray, herm: np.ndarray) -> np.ndarray:
    """(P, 6, 12) weights mapping the 12 nodal values of a segment (6 DOFs of its start node, then
    of its end node) to ux, uy, uz, rx, ry, rz at local coordinate xi ∈ [0, 1].

    Beam segments (herm True): cubic Hermite N1..N4 for uy (slope +rz) and uz (slope −ry), their
    derivatives for rz = duy/dx and ry = −duz/dx, linear for ux and rx.  Gap segments: linear for
    all six."""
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


@dataclass(frozen=True, eq=False)
class BridgeModes:
    """Modal model of the bridge (mass-normalised modes below ``parameters.mode_cutoff``).

    Extra fields beyond the public contract: ``energy_fractions`` (n_modes, len(CLASSES)) strain
    energy fractions per class, ``dominant`` (n_modes,) 1-based span (or pier, for pier modes)
    with the largest strain energy, ``shapes_full`` (n_full, n_modes) the modes on all FE DOFs,
    ``fe`` the FE model, ``calibration`` the calibration report.
    """

    parameters: BridgeParameters
    section: SpanSection
    frequencies_hz: np.ndarray   # (n_modes,)
    damping: np.ndarray          # (n_modes,) modal damping coefficients c_i = a0 + a1 ω_i², 1/s
    descriptions: tuple[str, ...]
    deck_start: float            # x of the first beam end (0.0)
    deck_end: float              # x of the last beam end
    energy_fractions: np.ndarray = field(default=None, repr=False)
    dominant: np.ndarray = field(default=None, repr=False)
    shapes_full: np.ndarray = field(default=None, repr=False)
    fe: FEModel = field(default=None, repr=False)
    calibration: dict = field(default=None, repr=False)
    _segments: _DeckSegments = field(default=None, repr=False)

    def __getstate__(self):
        """Pickled without ``fe`` (None after unpickling; ``bridge_modes(parameters)`` has it):
        its dense FE matrices are two thirds of a model sent to a worker process, which uses the
        modes only."""
        state = dict(self.__dict__)
        state["fe"] = None
        return state

    @property
    def n_modes(self) -> int:
        return len(self.frequencies_hz)

    @property
    def omegas(self) -> np.ndarray:
        """Circular frequencies ω_i = 2π f_i (rad/s)."""
        return 2.0 * math.pi * self.frequencies_hz

    @property
    def damping_ratios(self) -> np.ndarray:
        """ζ_i = c_i / (2 ω_i)."""
        return self.damping / (2.0 * self.omegas)

    def _locate(self, x):
        x = np.atleast_1d(np.asarray(x, dtype=float)).ravel()
        seg = self._segments
        inside = (x >= self.deck_start) & (x <= self.deck_end)
        s = np.clip(np.searchsorted(seg.x0, x, side="right") - 1, 0, len(seg.x0) - 1)
        xi = np.clip((x - seg.x0[s]) / seg.length[s], 0.0, 1.0)
        return x, inside, s, xi

    def section_shapes(self, x) -> np.ndarray:
        """(6, len(x), n_modes): ux, uy, uz, rx, ry, rz at the section centre at deck position(s) x
        (same interpolation as :meth:`track_shapes`; zero outside [deck_start, deck_end])."""
        x, inside, s, xi = self._locate(x)
        seg = self._segments
        W = _section_weights(xi, seg.length[s], seg.hermite[s])
        W[~inside] = 0.0
        return _per_segment(W, s, seg.values).transpose(1, 0, 2)

    def track_shapes(self, x) -> np.ndarray:
        """Mode shapes at the track above deck position(s) x: array (3, len(x), n_modes):
        [0] vertical displacement at the track centre  = uz + e*rx,
        [1] lateral displacement at the rail top       = uy - h*rx,
        [2] roll (rotation about x)                    = rx.
        Zero outside [deck_start, deck_end]. Within a beam: cubic Hermite interpolation of uz, uy
        from the nodal translations and bending rotations (sign-consistent: duz/dx = -ry, duy/dx = rz),
        linear interpolation of rx. Across a gap between two beam ends: linear interpolation between
        the two beam-end values (the rail bridges the gap)."""
        x, inside, s, xi = self._locate(x)
        seg = self._segments
        W = _section_weights(xi, seg.length[s], seg.hermite[s])
        e, h = self.parameters.eccentricity, self.parameters.track_height
        Wt = np.empty((len(x), 3, 12))
        Wt[:, 0] = W[:, 2] + e * W[:, 3]
        Wt[:, 1] = W[:, 1] - h * W[:, 3]
        Wt[:, 2] = W[:, 3]
        Wt[~inside] = 0.0
        return _per_segment(Wt, s, seg.values).transpose(1, 0, 2)

    def midspan(self, span: int) -> float:
        """x of mid-span of ``span`` (1-based)."""
        p = self.parameters
        if not 1 <= int(span) <= p.n_spans:
            raise ValueError(f"span must be in 1..{p.n_spans}")
        return p.span_start(int(span) - 1) + p.overhang + 0.5 * p.span_length

    def bearings(self) -> np.ndarray:
        """x of all bearings, ascending (2 per span)."""
        p = self.parameters
        return np.array([p.span_start(k) + p.overhang + j * p.span_length
                         for k in range(p.n_spans) for j in (0, 1)])

    def modes_of_class(self, cls: str) -> np.ndarray:
        """Indices of the modes whose dominant strain-energy class is ``cls`` (a key of CLASSES)."""
        j = CLASSES.index(cls)
        fr = self.energy_fractions
        return np.nonzero((fr.argmax(axis=1) == j) & (fr[:, j] > DOMINANCE))[0]


def _deck_segments(fe: FEModel, shapes_full: np.ndarray) -> _DeckSegments:
    x0, length, herm, a_nodes, b_nodes = [], [], [], [], []
    for k, idx in enumerate(fe.span_nodes):
        xs = fe.nodes[idx, 0]
        for a, b, xa, xb in zip(idx[:-1], idx[1:], xs[:-1], xs[1:]):
            x0.append(xa); length.append(xb - xa); herm.append(True)
            a_nodes.append(a); b_nodes.append(b)
        if k + 1 < len(fe.span_nodes):
            nxt = fe.span_nodes[k + 1]
            xa, xb = xs[-1], fe.nodes[nxt[0], 0]
            if xb - xa > 1e-12:
                x0.append(xa); length.append(xb - xa); herm.append(False)
                a_nodes.append(idx[-1]); b_nodes.append(nxt[0])
    a_nodes, b_nodes = np.array(a_nodes), np.array(b_nodes)
    d = np.arange(6)
    dofs = np.concatenate([6 * a_nodes[:, None] + d, 6 * b_nodes[:, None] + d], axis=1)
    values = np.ascontiguousarray(shapes_full[dofs])            # (n_seg, 12, n_modes)
    values.flags.writeable = False
    return _DeckSegments(np.array(x0), np.array(length), np.array(herm, dtype=bool), values)


def _describe(fe: FEModel, fractions: np.ndarray, shapes_full: np.ndarray):
    # per-element strain energy -> dominant span / pier
    phi_e = shapes_full[fe.element_dofs]                         # (n_el, 12, n_modes)
    E_el = np.einsum("eim,eij,ejm->em", phi_e, fe.element_K, phi_e)
    p = fe.parameters
    n_sp, n_pi = p.n_spans, max(p.n_spans - 1, 0)
    E_span = np.zeros((n_sp, shapes_full.shape[1]))
    E_pier = np.zeros((max(n_pi, 1), shapes_full.shape[1]))
    np.add.at(E_span, fe.element_owner[fe.element_kind == 0], E_el[fe.element_kind == 0])
    if n_pi:
        np.add.at(E_pier, fe.element_owner[fe.element_kind == 1], E_el[fe.element_kind == 1])
    descriptions, dominant = [], []
    for i in range(shapes_full.shape[1]):
        j = int(fractions[i].argmax())
        cls = CLASSES[j]
        if cls == "pier":
            where = int(E_pier[:, i].argmax()) + 1
        else:
            where = int(E_span[:, i].argmax()) + 1
        if fractions[i, j] > DOMINANCE:
            tag = f"{CLASS_NAMES[cls]} ({'pier' if cls == 'pier' else 'span'} {where})"
        else:
            where = int(E_span[:, i].argmax()) + 1
            tag = f"mixed (span {where})"
        descriptions.append(tag)
        dominant.append(where)
    return tuple(descriptions), np.array(dominant)


@functools.lru_cache(maxsize=16)
def bridge_modes(p: BridgeParameters, calibration: str = "assembled") -> BridgeModes:
    """Calibrate the span section (:func:`pem.bridge_calibration.calibrate_section` with ``basis=calibration``), solve the
    eigenproblem of the assembled model, keep the modes below ``p.mode_cutoff`` (mass-normalised),
    classify them and add Rayleigh modal damping.

    Pure function of its arguments (cached); the returned arrays are read-only. It runs on one
    BLAS thread, so that the modes are the same bits in every process (a worker of any pool
    or this one): a threaded product or eigensolver rounds by how its threads split the work."""
    with threadpool_limits(1, "blas"):
        return _bridge_modes(p, calibration)


def _bridge_modes(p: BridgeParameters, calibration: str) -> BridgeModes:
    section, info = calibrate(p, 1e-8, 30, calibration)
    fe = build_fe(p, section)
    f, phi = eigenmodes_by_plane(fe, fe.K, p.mode_cutoff)
    keep = f < p.mode_cutoff
    if not keep.any():
        lowest = float(eigenmodes_by_plane(fe, fe.K, None)[0][0])
        raise BridgeModelError(("mode_cutoff",), f"no bridge mode below the cutoff: it must be > the "
                                                 f"lowest mode, {lowest:.6g} Hz")
    f, phi = f[keep], phi[:, keep]
    shapes_full = fe.T @ phi
    # deterministic sign: largest |component| positive
    imax = np.abs(shapes_full).argmax(axis=0)
    sgn = np.sign(shapes_full[imax, np.arange(len(f))])
    sgn[sgn == 0] = 1.0
    phi, shapes_full = phi * sgn, shapes_full * sgn
    fractions = strain_energy_fractions(fe.K_components, phi)
    descriptions, dominant = _describe(fe, fractions, shapes_full)
    a0, a1 = rayleigh_coefficients(p.damping_ratio, *p.rayleigh_frequencies)
    w = 2.0 * math.pi * f
    damping = a0 + a1 * w**2
    for arr in (f, damping, fractions, dominant, shapes_full):
        arr.flags.writeable = False
    segments = _deck_segments(fe, shapes_full)
    x_first = fe.nodes[fe.span_nodes[0][0], 0]
    x_last = fe.nodes[fe.span_nodes[-1][-1], 0]
    return BridgeModes(
        parameters=p, section=section, frequencies_hz=f, damping=damping,
        descriptions=descriptions, deck_start=float(x_first), deck_end=float(x_last),
        energy_fractions=fractions, dominant=dominant, shapes_full=shapes_full, fe=fe,
        calibration=info, _segments=segments,
    )

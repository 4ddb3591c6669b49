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
Along the deck the shapes are interpolated between the FE deck nodes by :mod:`pem.deck_line`
(cubic Hermite within a beam, linear across the gap between two beam ends, zero outside
[deck_start, deck_end]); the track point at (y, z) = (e, h) from the section centre gives the
vertical w_t = uz + e rx at the track centre, the lateral v_t = uy − h rx at the rail top and the
roll θ_t = rx.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from threadpoolctl import threadpool_limits

from .bridge_calibration import calibrate
from .deck_line import DeckLine
from .bridge_fe import (CLASS_NAMES, CLASSES, DOMINANCE, BridgeModelError, BridgeParameters, FEModel, SpanSection,
                        build_fe, eigenmodes_by_plane, rayleigh_coefficients, strain_energy_fractions)

__all__ = ["ModalBridge", "ModalQuantities", "BridgeModes", "bridge_modes"]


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

    @property
    def n_spans(self) -> int:
        """Number of spans, each with its mid-span (:meth:`midspan`)."""

    def midspan(self, span: int) -> float:
        """x of mid-span of span ``span`` (1-based), m."""

# --------------------------------------------------------------------------------------------
# modes and deck interpolation
# --------------------------------------------------------------------------------------------

class ModalQuantities:
    """What follows from a bridge's ``frequencies_hz`` and modal ``damping`` c_i (unit modal
    mass): the mode count, the circular frequencies and the damping ratios."""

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


@dataclass(frozen=True, eq=False)
class BridgeModes(ModalQuantities):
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
    deck: DeckLine = field(default=None, repr=False)

    def __getstate__(self):
        """Pickled without ``fe`` (None after unpickling; ``bridge_modes(parameters)`` has it):
        its dense FE matrices are two thirds of a model sent to a worker process, which uses the
        modes only."""
        state = dict(self.__dict__)
        state["fe"] = None
        return state

    @property
    def n_spans(self) -> int:
        return self.parameters.n_spans

    def section_shapes(self, x) -> np.ndarray:
        """(6, len(x), n_modes): ux, uy, uz, rx, ry, rz at the section centre at deck position(s) x
        (:meth:`pem.deck_line.DeckLine.section_shapes`; zero outside [deck_start, deck_end])."""
        return self.deck.section_shapes(x)

    def track_shapes(self, x) -> np.ndarray:
        """Mode shapes at the track above deck position(s) x: array (3, len(x), n_modes):
        [0] vertical displacement at the track centre  = uz + e*rx,
        [1] lateral displacement at the rail top       = uy - h*rx,
        [2] roll (rotation about x)                    = rx.
        Zero outside [deck_start, deck_end]; interpolated along the deck line between the FE deck
        nodes (:class:`pem.deck_line.DeckLine`: cubic Hermite within a beam, linear across the
        gap between two beam ends, where the rail bridges the gap)."""
        return self.deck.track_shapes(x, self.parameters.eccentricity, self.parameters.track_height)

    def midspan(self, span: int) -> float:
        """x of mid-span of ``span`` (1-based)."""
        return self.parameters.layout.midspan(span)

    def bearings(self) -> np.ndarray:
        """x of all bearings, ascending (2 per span; a continuous girder's inner bearing twice)."""
        return self.parameters.layout.bearings.ravel()

    def modes_of_class(self, cls: str) -> np.ndarray:
        """Indices of the modes whose dominant strain-energy class is ``cls`` (a key of CLASSES)."""
        j = CLASSES.index(cls)
        fr = self.energy_fractions
        return np.nonzero((fr.argmax(axis=1) == j) & (fr[:, j] > DOMINANCE))[0]


def _deck_line(fe: FEModel, shapes_full: np.ndarray) -> DeckLine:
    """The deck line through the deck nodes of every girder, in order, each girder a piece."""
    nodes = np.concatenate([np.asarray(idx) for idx in fe.girder_nodes])
    piece = np.concatenate([np.full(len(idx), k) for k, idx in enumerate(fe.girder_nodes)])
    dofs = 6 * nodes[:, None] + np.arange(6)
    return DeckLine.from_stations(fe.nodes[nodes, 0], piece, shapes_full[dofs])


def _describe(fe: FEModel, fractions: np.ndarray, shapes_full: np.ndarray):
    # per-element strain energy -> dominant span / pier
    phi_e = shapes_full[fe.element_dofs]                         # (n_el, 12, n_modes)
    E_el = np.einsum("eim,eij,ejm->em", phi_e, fe.element_K, phi_e)
    p = fe.parameters
    n_sp, n_pi = p.n_spans, len(fe.pier_nodes)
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
    deck = _deck_line(fe, shapes_full)
    return BridgeModes(
        parameters=p, section=section, frequencies_hz=f, damping=damping,
        descriptions=descriptions, deck_start=deck.deck_start, deck_end=deck.deck_end,
        energy_fractions=fractions, dominant=dominant, shapes_full=shapes_full, fe=fe,
        calibration=info, deck=deck,
    )

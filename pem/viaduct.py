r"""A long viaduct of equal simply supported spans, integrated in a window of spans that moves
with the train.

A viaduct of many equal simply supported spans couples its spans only through the piers
that carry two adjacent bearings.  :class:`Viaduct` represents it by the modes of a *window*: a
bridge of ``n_window`` spans of the same geometry and section (the finite-element model of
:mod:`pem.bridge_fe`, its modes below ``mode_cutoff``, :mod:`pem.bridge`), placed over spans
k + 1 … k + n_window of the viaduct (1-based), k = 0 … n_spans − n_window the window's start.
A window ends on a pier where the viaduct goes on (``BridgeParameters.end_piers``) and on the
abutment where it ends, so there are three kinds (:data:`KINDS`): on the first abutment and a
pier (k = 0), on two piers, on a pier and the last abutment (the last start).  The window covers
every span a wheel load reaches and ``window_spans`` spans on each side of them:

    n_window = n_reach + 2 w,   n_reach = ceil((L_train + 2 a) / p) + 1,               (W.1)

L_train the distance from the first to the last wheelset, a the rail's load spread
(:mod:`pem.coupling`), p the span pitch (bearing to bearing of the next span) and w =
``window_spans``; n_reach is the most spans an interval of L_train + 2a can touch.  The start
follows the last wheelset, x_rear(t):

    k(t) = min(max(s(x_rear(t) - a) - w, 0), n_spans - n_window),   s(x) = floor(x / p)
    clipped to 0 … n_spans - 1,                                                        (W.2)

never decreasing.  The window moves at the start of a step, at an instant of a fixed grid:
the step that ends at t runs on the window k(t_m), t_m the last multiple of
``analysis.window_step`` (by default the analysis step) before it
(:meth:`pem.system.TrainBridgeSystem.window_start`).  So k is a function of t alone
(every column, chunk and process moves the window at the same step), and the mean at its
substeps moves it at the same instants as the columns at the analysis step.  A wheel at x sees
the window's rail shapes at x − k p.

Moving the window
-----------------
When k grows by one, the modal state (displacements and velocities) is carried to the next
window by the mass-weighted projection of its displacement field: with Φ
the window's modes on its reduced finite-element DOFs (ΦᵀMΦ = I) and E the shift that gives
each DOF of the next window the value of the DOF one pitch further along in this one, and to
the new last span and the new last pier (which the wheels have not reached) their static
extension, the deflection they take without load when the shared DOFs are held,
u_n = -K_nn^-1 K_ns u_s (:func:`carried_shapes`),

    q' = Φᵀ M E Φ q = P q.                                                             (W.3)

Spans shared by the two windows keep their motion (up to the modes above the cut-off, which
neither basis holds), and so do the piers between them; the span left behind is dropped, and
the span ahead and its pier follow the shared pier's displacement and velocity
quasi-statically, so the move does not stretch the new span's bearings.  The model changes at
that instant t_m: the pier at the window's rear loses the dropped span's bearings and the pier
at its front gains the new span's, so the accelerations jump there.  The integrator restarts
the modal state in the new window (:meth:`pem.integrator.ColumnStepper.move_window`): with x, v, a the modal displacements,
velocities and accelerations of t_m in the old window and lambda the contact forces there,

    x' = P x,   v' = P v,   a' = -Gamma'^T lambda' - c' v' - w'^2 x',                   (W.4)

Gamma' the rail map of t_m in the new window, c' and w'^2 its modal damping and stiffness, and
lambda' the contact forces of the vehicle's state at t_m on the rail Gamma' x', Gamma' v',
Gamma' a' (Eq. (V.3); solved with a' for the wheelsets' inertia,
:meth:`pem.integrator.ColumnStepper.restarted_accelerations`): the accelerations that the
coupled system of the new window has in that state, so Newmark's rule starts its next step
from their right-hand limit.  The vehicle's free coordinates keep their accelerations, which
the rail's small change under the wheels (w spans from the window's ends) would change.
Carrying the predictors alone (Newmark's next step from the old window's accelerations) or
moving at a step that depends on the step size would each make the jump's response converge at
first order in the step; with (W.4) on the fixed grid it converges at second order
(tests/test_viaduct.py).  P depends only on the kinds of the two windows, since every window
is one of three models displaced by whole pitches.  The kinds differ by an end pier, so by a
few modes: the integrator carries as many coordinates as the window between two piers has
modes, and a window with fewer has padding coordinates with no shape (:class:`WindowModes`).

Outputs
-------
A named output of span s (its mid-span, :mod:`pem.outputs`) is the window's shape at
x − k p while span s is in the window (k < s <= k + n_window) and zero outside it: at rest
before the window reaches it, and its free vibration after the train has left, once the window
has moved on, is not followed.  A step evaluates the deck rows of the window's spans and of the
span just behind it, whose low-pass filter (:mod:`pem.deck`) decays freely from its last input
until the window moves on again; from then on that row is zero, a cut of the filter's free decay
over one span's passage, ||Φ_f^k|| with k = p / (V dt) steps (1.3e-10 for the paper's filter at
300 km/h).  At a move the deck rows' inputs jump to the restarted accelerations (W.4) (the span
left behind to zero), which the filter takes exactly (Eq. (D.6) of :mod:`pem.deck`).  The PEM
keeps each step's sums in the window's rows and places them in the spans' rows at the end, so a
step's work and memory do not grow with the viaduct's length.

Accuracy
--------
Where the piers barely move, the spans are uncoupled and the window is exact up to the modal
truncation.  Flexible piers carry motion along the viaduct, and how far depends on the
quantity: the vehicle's response and the vertical deflection of the spans are local, while the
lateral and torsional motion of the deck travels along the chain of piers (their sway modes
form a band in which a lightly damped viaduct passes waves from span to span), so a window of a
few spans misses part of it.  :func:`pem.chain_waves.chain_waves` of the viaduct's
``parameters`` and ``section`` says how far: the attenuation of the chain's waves per span, and
the factor r(w) = exp(−2 α_min w) by which the least attenuated one comes back from the
window's ends.  And the span the window drops still vibrates after the train
has left it: the pier that carried it loses its reaction at once, an impulse that the spans
near the window's ends feel (a model error of the window, which (W.4) integrates at second
order but does not remove).  tests/test_viaduct.py measures the window against the model of
every span; a run with one more span on each side estimates a run's window error.

The window's section is calibrated on a bridge of ``n_window`` spans (:func:`pem.bridge.bridge_modes`),
or given (``BridgeParameters.EI_vertical`` …), and is every kind of window's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from .bridge import BridgeModes, bridge_modes
from .bridge_fe import BridgeParameters

__all__ = ["Viaduct", "WindowModes", "KINDS", "viaduct", "window_size", "shift_operator", "carried_shapes"]


def window_size(train_extent: float, pitch: float, window_spans: int, load_spread: float = 0.0) -> int:
    """n_window of Eq. (W.1): the spans a train whose first and last wheelsets are
    ``train_extent`` (m) apart can load at once (with the rail's ``load_spread``, m), plus
    ``window_spans`` on each side; ``pitch`` the span pitch (m)."""
    if window_spans < 0:
        raise ValueError(f"window_spans = {window_spans}: must be >= 0")
    reach = math.ceil((float(train_extent) + 2.0 * float(load_spread)) / float(pitch)) + 1
    return reach + 2 * int(window_spans)


def shift_operator(source: BridgeModes, target: BridgeModes, pitch: float) -> np.ndarray:
    """P of Eq. (W.3): the coordinates in the window ``target``, one span further along, of the
    motion whose coordinates in the window ``source`` are q, q' = P q; (target modes, source
    modes)."""
    return target.shapes_full[target.fe.master_dofs].T @ (target.fe.M @ carried_shapes(source, target, pitch))


def carried_shapes(source: BridgeModes, target: BridgeModes, pitch: float) -> np.ndarray:
    """E Φ of Eq. (W.3): the source window's modes on the reduced DOFs of the window ``target``
    one span further along, (target reduced DOFs, source modes). A DOF the two windows share
    takes the source's value one pitch along; the DOFs of the span ahead and of its pier, which
    the source does not hold, take the static extension of the shared ones (no load on them:
    K_nn u_n = -K_ns u_s, K the target's stiffness)."""
    if source.fe is None or target.fe is None:
        raise ValueError("the window's shift needs the windows' finite-element models (bridge_modes(parameters))")
    src, tgt = source.fe, target.fe
    # the reduced DOF of the source one pitch along from each reduced DOF of the target (-1: none)
    node_at = {tuple(k): n for n, k in enumerate(np.round(src.nodes / _TOL).astype(np.int64))}
    reduced_of = -np.ones(src.n_full, dtype=int)
    reduced_of[src.master_dofs] = np.arange(src.master_dofs.size)
    key = np.round((tgt.nodes + [float(pitch), 0.0, 0.0]) / _TOL).astype(np.int64)
    found = np.array([node_at.get(tuple(k), -1) for k in key])
    n, d = np.divmod(tgt.master_dofs, 6)
    source_dof = np.where(found[n] >= 0, reduced_of[6 * found[n] + d], -1)
    kept = source_dof >= 0
    phi_s = source.shapes_full[src.master_dofs]
    field = np.zeros((tgt.master_dofs.size, phi_s.shape[1]))
    field[kept] = phi_s[source_dof[kept]]
    K, new = tgt.K.tocsc(), ~kept
    field[new] = -spla.spsolve(K[new][:, new].tocsc(), (K[new][:, kept] @ field[kept])).reshape(new.sum(), -1)
    return field


#: Node positions of two windows match to this (m).
_TOL = 1e-6

#: The kinds of window, by where it stands: at the viaduct's first abutment (start 0), between
#: two piers, at its last abutment (the last start).
KINDS = ("first", "middle", "last")


@dataclass(frozen=True, eq=False)
class WindowModes:
    """The lowest ``n_modes`` modes of one kind of window (:data:`KINDS`), padded where it has
    fewer: the kinds differ by an end pier, so by a few modes below the cut-off, and the
    integrator carries as many coordinates as the window between two piers has modes.  A
    padding coordinate has zero shapes (the wheels, the outputs and the window's shift never
    reach it) and the frequency and damping of the window's highest mode. The
    :class:`pem.bridge.ModalBridge` surface of the window, in its own x (from its first beam
    end)."""

    modes: BridgeModes
    n_modes: int

    def _padded(self, a: np.ndarray, fill: float = 0.0) -> np.ndarray:
        n = min(a.shape[-1], self.n_modes)
        out = np.full(a.shape[:-1] + (self.n_modes,), fill)
        out[..., :n] = a[..., :n]
        return out

    @property
    def frequencies_hz(self) -> np.ndarray:
        f = self.modes.frequencies_hz
        return self._padded(f, f[-1])

    @property
    def damping(self) -> np.ndarray:
        c = self.modes.damping
        return self._padded(c, c[-1])

    @property
    def deck_start(self) -> float:
        return float(self.modes.deck_start)

    @property
    def deck_end(self) -> float:
        return float(self.modes.deck_end)

    def track_shapes(self, x) -> np.ndarray:
        return self._padded(self.modes.track_shapes(x))

    def section_shapes(self, x) -> np.ndarray:
        return self._padded(self.modes.section_shapes(x))


@dataclass(frozen=True, eq=False)
class Viaduct:
    """A viaduct of ``parameters.n_spans`` equal simply supported spans as the modes of a window
    of ``n_window`` spans that moves with the train (module docstring).

    It has the surface of :class:`pem.bridge.ModalBridge` for the viaduct (``n_spans``,
    :meth:`midspan`, ``deck_start``, ``deck_end``; ``frequencies_hz``, ``damping``,
    ``descriptions`` and :meth:`modes_of_class` are those of the window between two piers) with
    the shapes of a window given by its start (by default the window centred on the position);
    :class:`pem.system.TrainBridgeSystem` moves the window (:meth:`start`, :meth:`offset`,
    :meth:`kind`, :meth:`shift`).

    Attributes
    ----------
    parameters : pem.bridge_fe.BridgeParameters
        The viaduct.
    windows : tuple of WindowModes
        The modes of each kind of window (:data:`KINDS`): on the first abutment and a pier, on
        two piers, on a pier and the last abutment; all of ``n_window`` spans of the viaduct's
        geometry and section.
    window_spans : int
        w of Eq. (W.1).
    load_spread : float
        The rail's load spread a, m.
    pitch : float
        Span pitch p, m.
    shifts : dict
        P of Eq. (W.3) from a kind of window to the next one along, keyed by their kinds'
        indices (padded to ``n_modes``).
    """

    parameters: BridgeParameters
    windows: tuple[WindowModes, ...]
    window_spans: int
    load_spread: float
    pitch: float
    shifts: dict = field(repr=False)

    # the viaduct's ModalBridge surface ------------------------------------------------------
    @property
    def n_spans(self) -> int:
        return self.parameters.n_spans

    @property
    def modes(self) -> BridgeModes:
        """The modes of the window between two piers."""
        return self.windows[1].modes

    @property
    def n_window(self) -> int:
        """Spans of the window."""
        return self.modes.parameters.n_spans

    @property
    def n_modes(self) -> int:
        """Modal coordinates the integrator carries: the modes of the window between two piers."""
        return self.modes.n_modes

    @property
    def frequencies_hz(self) -> np.ndarray:
        """The modes of the window between two piers, Hz."""
        return self.modes.frequencies_hz

    @property
    def damping(self) -> np.ndarray:
        """Their modal damping, 1/s."""
        return self.modes.damping

    @property
    def deck_start(self) -> float:
        return 0.0

    @property
    def deck_end(self) -> float:
        return float(self.parameters.layout.deck_length)

    def midspan(self, span: int) -> float:
        """x of mid-span of ``span`` (1-based) of the viaduct, m."""
        return self.parameters.layout.midspan(span)

    # the window between two piers, as the viaduct's modes for tables and findings ---------------
    @property
    def descriptions(self) -> tuple[str, ...]:
        """The modes of the window between two piers (:attr:`pem.bridge.BridgeModes.descriptions`;
        spans and piers numbered within the window)."""
        return self.modes.descriptions

    @property
    def calibration(self) -> dict:
        """The calibration report of the section (of a bridge of ``n_window`` spans)."""
        return self.modes.calibration

    @property
    def section(self):
        """The span section (:class:`pem.bridge_fe.SpanSection`)."""
        return self.modes.section

    def modes_of_class(self, cls: str) -> np.ndarray:
        """The window's modes whose dominant strain-energy class is ``cls``
        (:meth:`pem.bridge.BridgeModes.modes_of_class`)."""
        return self.modes.modes_of_class(cls)

    def centred(self, span: int) -> int:
        """The start of the window whose middle is ``span`` (1-based), clipped to the viaduct."""
        return min(max(int(span) - 1 - (self.n_window - 1) // 2, 0), self.last_start)

    # the window --------------------------------------------------------------------------------
    @property
    def last_start(self) -> int:
        """The window's last start, n_spans − n_window."""
        return self.n_spans - self.n_window

    def span_at(self, x: float) -> int:
        """s(x) of Eq. (W.2): the 0-based span of position x (m), clipped to the viaduct."""
        return min(max(math.floor(float(x) / self.pitch), 0), self.n_spans - 1)

    def start(self, axle_x) -> int:
        """k of Eq. (W.2) for wheelsets at ``axle_x`` (m): the window covers spans k + 1 …
        k + n_window (1-based)."""
        span = self.span_at(float(np.min(axle_x)) - self.load_spread)
        return min(max(span - self.window_spans, 0), self.last_start)

    def kind(self, start: int) -> int:
        """The index in :data:`KINDS` of the window that starts at ``start``."""
        return 0 if start == 0 else 2 if start == self.last_start else 1

    def window(self, start: int) -> WindowModes:
        """The modes of the window that starts at ``start``."""
        return self.windows[self.kind(start)]

    def offset(self, start: int) -> float:
        """x of the window's first beam end when it starts at ``start``, m."""
        return int(start) * self.pitch

    def in_window(self, span: int, start):
        """Whether ``span`` (1-based) is in the window that starts at ``start`` (an int, or an
        array of starts: a boolean array)."""
        start = np.asarray(start)
        return (start < int(span)) & (int(span) <= start + self.n_window)

    def _start_at(self, x, start: int | None) -> int:
        """``start``, or the start of the window centred on the span of the first of ``x``."""
        if start is not None:
            return int(start)
        return self.centred(self.span_at(np.ravel(x)[0]) + 1)

    def track_shapes(self, x, start: int | None = None) -> np.ndarray:
        """(3, len(x), n_modes): the track shapes (:meth:`pem.bridge.BridgeModes.track_shapes`)
        of the window that starts at ``start`` (None: the window centred on the span of x[0]),
        at the viaduct's positions x (m); zero outside the window."""
        k = self._start_at(x, start)
        return self.window(k).track_shapes(np.asarray(x, float) - self.offset(k))

    def section_shapes(self, x, start: int | None = None) -> np.ndarray:
        """(6, len(x), n_modes): the section shapes (:meth:`pem.bridge.BridgeModes.section_shapes`)
        of the window that starts at ``start`` (None: the window centred on the span of x[0]),
        at the viaduct's positions x (m); zero outside the window."""
        k = self._start_at(x, start)
        return self.window(k).section_shapes(np.asarray(x, float) - self.offset(k))

    def shift(self, start: int, new_start: int) -> np.ndarray:
        """The coordinates' map from the window at ``start`` to the one at ``new_start`` (>=
        start): the product of Eq. (W.3) over each span moved."""
        P = np.eye(self.n_modes)
        for k in range(int(start), int(new_start)):
            P = self.shifts[self.kind(k), self.kind(k + 1)] @ P
        return P


def viaduct(parameters: BridgeParameters, train_extent: float, window_spans: int,
            load_spread: float = 0.0) -> Viaduct:
    """The :class:`Viaduct` of ``parameters`` for a train whose first and last wheelsets are
    ``train_extent`` (m) apart, with ``window_spans`` spans beside the loaded ones (Eq. (W.1)).

    The section is calibrated on a bridge of ``n_window`` spans (or given in ``parameters``) and
    given to every kind of window. Raises ValueError unless the spans are equal and simply supported
    and the window is shorter than the viaduct."""
    p = parameters
    lay = p.layout
    if p.girders:
        raise ValueError(f"a viaduct's window needs simply supported spans: the girders are {list(p.girders)}")
    if len(set(lay.spans)) > 1:
        raise ValueError(f"a viaduct's window needs equal spans: they are {list(lay.spans)} m")
    if p.n_spans < 2 or any(p.end_piers):
        raise ValueError("a viaduct's window needs at least two spans between two abutments")
    pitch = lay.pitch
    n = window_size(train_extent, pitch, window_spans, load_spread)
    if n >= p.n_spans:
        raise ValueError(f"the window of {n} spans (window_spans = {window_spans}) is not shorter than the "
                         f"viaduct's {p.n_spans} spans: the whole bridge is the model")
    # the section of a bridge of n spans (calibrated, or as given), given to every kind of window
    sec = bridge_modes(dataclasses.replace(p, n_spans=n, span_lengths=())).section
    given = sec.stiffnesses()
    first, middle, last = (bridge_modes(dataclasses.replace(p, n_spans=n, span_lengths=(), end_piers=ends, **given))
                           for ends in ((False, True), (True, True), (True, False)))
    kinds = (first, middle, last)
    n_modes = middle.n_modes
    windows = tuple(WindowModes(m, n_modes) for m in kinds)
    shifts = {}
    for a, b in ((0, 1), (1, 1), (1, 2), (0, 2)):
        P = np.zeros((n_modes, n_modes))
        na, nb = min(kinds[a].n_modes, n_modes), min(kinds[b].n_modes, n_modes)
        P[:nb, :na] = shift_operator(kinds[a], kinds[b], pitch)[:nb, :na]
        P.flags.writeable = False
        shifts[a, b] = P
    return Viaduct(p, windows, int(window_spans), float(load_spread), pitch, shifts)

"""Named outputs of a train–bridge run (SI units).

Each output is a linear function of the state of a column (:class:`pem.columns.StepState`):

* ``bridge_disp_z``, ``bridge_disp_y`` (m), ``bridge_rot_x`` (rad) and the accelerations
  ``bridge_acc_z``, ``bridge_acc_y`` (m/s^2), ``bridge_acc_rx`` (rad/s^2): the section centre at
  mid-span of the reported span (``outputs.span``; default the middle span);
* ``span{s}_deck_acc_z`` (m/s^2): the vertical deck acceleration under the track centre,
  uz + e rx, at mid-span of span s, low-pass filtered for the deck-acceleration check
  (:mod:`pem.deck`); ``bridge_deck_acc_z`` is the same at the reported span;
* ``car{c}_acc_z``, ``car{c}_acc_y`` (m/s^2), ``car{c}_acc_rx`` (rad/s^2): car body c at its
  centre of mass;
* ``ws{j}_force_z_left``, ``ws{j}_force_z_right`` (N): vertical contact forces P of the left and
  right wheel of wheelset j (Eqs. (20)-(21)); ``ws{j}_force_y`` (N): lateral force Q of the rail
  on one wheel, + to the left (Eq. (19) with velocities). Wheelsets are numbered from the front.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import numpy as np

from .deck import DEFAULT_ORDER, LowPassFilter, bridge_cutoff
from .kernels import wheel_forces
from .columns import StepState, to_columns
from .system import TrainBridgeSystem

__all__ = ["OutputSet", "OutputStream", "WindowRows", "build_outputs", "deck_output_names", "stats_dataframe"]

_BRIDGE = (
    ("bridge_disp_z", "m", "mid-span vertical displacement"),
    ("bridge_disp_y", "m", "mid-span lateral displacement"),
    ("bridge_rot_x", "rad", "mid-span torsional rotation"),
    ("bridge_acc_z", "m s-2", "mid-span vertical acceleration"),
    ("bridge_acc_y", "m s-2", "mid-span lateral acceleration"),
    ("bridge_acc_rx", "rad s-2", "mid-span torsional acceleration"),
)
_DECK = ("deck_acc_z", "m s-2", "filtered vertical deck acceleration under the track")
#: The row of ``bridge_deck_acc_z`` (after the section centre's) and of the first span's deck row.
_REPORTED_DECK = len(_BRIDGE)
_FIRST_DECK = _REPORTED_DECK + 1
_CAR = (
    ("acc_z", "m s-2", "car body vertical acceleration"),
    ("acc_y", "m s-2", "car body lateral acceleration"),
    ("acc_rx", "rad s-2", "car body roll acceleration"),
)
_WS = (
    ("force_z_left", "N", "vertical wheel-rail force, left wheel"),
    ("force_z_right", "N", "vertical wheel-rail force, right wheel"),
    ("force_y", "N", "lateral wheel-rail force on one wheel"),
)


class WindowRows(NamedTuple):
    """The bridge rows of a viaduct's outputs: the system's ``start(t)`` of the window
    (:meth:`pem.system.TrainBridgeSystem.window_start`), the viaduct, and the x of the deck rows
    (m)."""

    start: Callable[[float], int]
    viaduct: Any
    deck_x: np.ndarray


@dataclass(frozen=True)
class OutputSet:
    """The named outputs of one system, and their evaluation from a step state."""

    names: tuple[str, ...]
    units: tuple[str, ...]
    long_names: tuple[str, ...]
    bridge_shapes: np.ndarray | None  # (3, n_modes): uz, uy, rx at the section centre
    deck_shapes: np.ndarray | None  # (n_spans, n_modes): uz + e rx under the track at each mid-span
    deck_filter: LowPassFilter | None  # the low-pass filter of the deck rows
    deck_span: int  # the reported span's place among the deck rows (bridge_deck_acc_z repeats it)
    car_dofs: np.ndarray  # indices of body.z, body.y, body.rx in a unit's free coordinates
    contact_spacing: float
    midspan_x: float | None
    n_wheelsets: int
    #: on a viaduct whose window moves (:mod:`pem.viaduct`), where its rows come from; the shapes
    #: above are then a window's (:meth:`projection` takes each start's)
    window: "WindowRows | None" = None

    def index(self, name: str) -> int:
        return self.names.index(name)

    def span_of(self, name: str) -> int | None:
        """The span (1-based) whose motion output ``name`` is: a span's deck row its own, the
        other bridge outputs the reported span's, None for the vehicle's outputs (and on a rigid
        bridge). On a viaduct an output is its span's while the span is in the window
        (:meth:`pem.viaduct.Viaduct.in_window`)."""
        i = self.index(name)
        if self.bridge_shapes is None or i >= _FIRST_DECK + len(self.deck_shapes):
            return None
        return i - _FIRST_DECK + 1 if i >= _FIRST_DECK else self.deck_span + 1

    def in_window(self, name: str, starts) -> np.ndarray:
        """Over steps whose window starts are ``starts`` (:meth:`window_start` of each), where
        output ``name`` is its span's (:meth:`span_of`): every step for the vehicle's outputs and
        without a window, else the steps whose window holds the span."""
        span, starts = self.span_of(name), np.asarray(starts)
        if self.window is None or span is None:
            return np.ones(starts.shape, bool)
        return self.window.viaduct.in_window(span, starts)

    # the step layout -------------------------------------------------------------------------
    @property
    def deck_slots(self) -> int:
        """The deck rows evaluated at each step: every span's, or on a viaduct (:attr:`window`)
        those of the window's spans and of the span just behind it (:meth:`deck_first`)."""
        if self.deck_shapes is None:
            return 0
        return len(self.deck_shapes) if self.window is None else self.window.viaduct.n_window + 1

    def deck_first(self, start: int) -> int:
        """The 0-based span of the first deck row of a step whose window starts at ``start``
        (-1 at the viaduct's first window: a row of no span, always zero); 0 without a window."""
        return 0 if self.window is None else int(start) - 1

    def _deck_spans(self, start: int) -> tuple[np.ndarray, np.ndarray]:
        """The 0-based spans of a step's deck rows at window start ``start``, and which of them
        are spans of the bridge."""
        spans = self.deck_first(start) + np.arange(self.deck_slots)
        return spans, (spans >= 0) & (spans < len(self.deck_shapes))

    @property
    def n_step(self) -> int:
        """Outputs of a step in the step layout (:meth:`step_rows`): the named outputs with the
        deck rows cut to :attr:`deck_slots`."""
        n_deck = 0 if self.deck_shapes is None else len(self.deck_shapes)
        return len(self.names) - n_deck + self.deck_slots

    @property
    def n_other(self) -> int:
        """Outputs of the step layout before the wheel forces (the bridge's and the cars')."""
        return self.n_step - 3 * self.n_wheelsets

    @property
    def n_bridge(self) -> int:
        """The bridge's outputs of the step layout (its first rows): six at the section centre,
        then ``bridge_deck_acc_z`` and the :attr:`deck_slots` deck rows."""
        if self.bridge_shapes is None:
            return 0
        return len(_BRIDGE) + (0 if self.deck_shapes is None else 1 + self.deck_slots)

    def step_rows(self, start: int = 0) -> np.ndarray:
        """(n_step,) int: the index in :attr:`names` of each output of the step layout at window
        start ``start``, -1 for a deck row of no span. Without a window the step layout is the
        named outputs' (the identity)."""
        rows = np.arange(self.n_step)
        if self.window is None or self.deck_shapes is None:
            return rows
        spans, some = self._deck_spans(start)
        a, b = _FIRST_DECK, _FIRST_DECK + self.deck_slots
        rows[a:b] = np.where(some, a + spans, -1)
        rows[b:] += len(self.deck_shapes) - self.deck_slots
        return rows

    def step_index(self, name: str) -> int:
        """The row of output ``name`` in the step layout; a ValueError for a span's deck row of a
        viaduct, whose row there moves with the window."""
        i = self.index(name)
        if self.window is not None and _FIRST_DECK <= i < _FIRST_DECK + len(self.deck_shapes):
            raise ValueError(f"{name}: a span's deck row of a viaduct has no fixed row at each step; "
                             f"bridge_deck_acc_z is that of the reported span (outputs.span)")
        return int(np.flatnonzero(self.step_rows() == i)[0])

    def named(self, a: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Statistics ``a`` (n_step, ..., n_t) of the step layout, step i's in the rows of window
        start ``starts[i]``, in the named outputs' layout (n_outputs, ..., n_t): zero where a
        span's deck row is not among its step's rows. Without a window, ``a`` itself."""
        if self.window is None:
            return a
        out = np.zeros((len(self.names),) + a.shape[1:], a.dtype)
        cuts = np.flatnonzero(np.diff(starts)) + 1
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(starts)]):
            rows = self.step_rows(starts[lo])
            ok = rows >= 0
            out[rows[ok], ..., lo:hi] = a[ok, ..., lo:hi]
        return out

    def shift_deck_rows(self, y: np.ndarray, count: int, axis: int) -> None:
        """Move the deck rows of outputs ``y`` of the step layout (rows along ``axis``) on with a
        window that moved ``count`` >= 0 spans, in place: row j takes row j + count, the last
        ``count`` rows (spans the window enters) are zero."""
        a, n, count = _FIRST_DECK, self.deck_slots, int(count)
        rows = np.moveaxis(y, axis, 0)
        keep = max(n - count, 0)
        rows[a:a + keep] = rows[a + count:a + count + keep]
        rows[a + keep:a + n] = 0.0

    def expand(self, y: np.ndarray, rows: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Outputs ``y`` of the step layout whose rows are ``rows`` (:meth:`step_rows`; along
        axis 1) into ``out``, the named outputs' layout: the deck rows of spans outside the step's
        rows zero."""
        ok = rows >= 0
        out[:, _FIRST_DECK:_FIRST_DECK + len(self.deck_shapes)] = 0.0
        out[:, rows[ok]] = y[:, ok]
        return out

    def stream(self) -> "OutputStream":
        """An evaluator of these outputs for one integration, step by step (:class:`OutputStream`)."""
        return OutputStream(self)

    def unit_blocks(self, Y: np.ndarray, n_units: int, axis: int = 0) -> list[np.ndarray]:
        """Views of the per-unit rows of outputs Y (rows along ``axis``): the cars' rows and the
        wheelsets' rows, each with that axis split into (rows per unit, n_units) (for
        :func:`pem.kernels.mirror_units`, with ``axis=1`` on the slab layout)."""
        i = self.n_bridge
        nc = 3 * n_units if self.car_dofs.size else 0
        rows = [slice(i, i + nc), slice(i + nc, Y.shape[axis])]
        blocks = [Y[(slice(None),) * axis + (r,)] for r in rows]
        return [b.reshape(b.shape[:axis] + (n_units, -1) + b.shape[axis + 1:]).swapaxes(axis, axis + 1)
                for b in blocks if b.shape[axis]]

    def by_column_shapes(self, n_slabs: int, slab_width: int) -> tuple[tuple, tuple]:
        """Shapes of the outputs by column (:meth:`OutputStream.evaluate_by_column`): T (n_slabs,
        W, n_other) and Tw (n_slabs, W, 3, n_wheelsets)."""
        return (n_slabs, slab_width, self.n_other), (n_slabs, slab_width, 3, self.n_wheelsets)

    def window_start(self, t: float) -> int:
        """The start of the viaduct's window at time t (0 for any other bridge)."""
        return 0 if self.window is None else self.window.start(t)

    def projection(self, dtype, start: int = 0) -> np.ndarray | None:
        """The bridge rows' shapes for :meth:`pem.columns.StepState.project_q`, in ``dtype``: the
        section-centre shapes (uz, uy, rx), whose displacements and accelerations are outputs,
        then the deck shapes of the step layout's spans (:meth:`step_rows`), whose accelerations
        are (None without a bridge); on a viaduct those of its window at ``start`` (zero for the
        spans outside it)."""
        if self.bridge_shapes is None:
            return None
        if self.window is not None:
            via, x = self.window.viaduct, self.window.deck_x
            sec = via.section_shapes(np.array([self.midspan_x]), start)[[2, 1, 3], 0, :]
            spans, some = self._deck_spans(start)
            deck = via.track_shapes(x[np.clip(spans, 0, x.size - 1)], start)[0] * some[:, None]
            rows = [sec, deck]
        else:
            rows = [self.bridge_shapes] + ([] if self.deck_shapes is None else [self.deck_shapes])
        return np.ascontiguousarray(np.concatenate(rows, axis=0), dtype)


class OutputStream:
    """The outputs of one integration, evaluated step by step: it holds the state of the deck
    rows' low-pass filter (:mod:`pem.deck`), so every step must be evaluated once, in order, from
    step 0 (one stream per integration; the columns' layout fixed by the first call).

    The three methods write the same values in three layouts: :meth:`evaluate` by column (n_outputs,
    n_columns), :meth:`evaluate_slabs` in the slab layout and :meth:`evaluate_by_column` for the
    PEM's sums over columns, in the step layout (:meth:`OutputSet.step_rows` at :attr:`start`).

    On a viaduct the deck rows of a step are those of the window's spans and of the span just
    behind it; when the window moves on, the rows move with it: the span it leaves keeps its
    row (its input zero, its filtered acceleration decaying) until the window moves again, the
    span it enters starts with its filter at rest. So a span's filtered deck acceleration is
    that of every span's filters to within the decay of the filter over one span's passage, and
    zero after.
    At the move's instant the deck rows' inputs jump to the accelerations the state restarts
    from in the new window (``StepState.aq_restart``; Eq. (D.6) of :mod:`pem.deck`).
    """

    def __init__(self, outputs: OutputSet):
        self.outputs = outputs
        self._shapes = None  # OutputSet.projection in the columns' precision
        #: the viaduct window's start of the last step evaluated (0 on any other bridge), and the
        #: spans it moved on at that step
        self.start, self.moved = 0, 0
        self._deck = None
        self._deck_input = None  # on a viaduct: the deck rows' inputs of the last step, unfiltered
        self._scratch = None  # a step's outputs in the step layout (on a viaduct)
        self._rows = None  # OutputSet.step_rows at self.start (on a viaduct)
        self._next = 0  # the step expected next

    def evaluate(self, st: StepState) -> np.ndarray:
        """Outputs of every column, shape (n_outputs, n_columns), float64 (a view of the slab
        layout for one slab, see :func:`pem.columns.to_columns`)."""
        return to_columns(self.evaluate_slabs(st))

    def evaluate_slabs(self, st: StepState, out: np.ndarray | None = None,
                       n_units: int | None = None) -> np.ndarray:
        """Outputs in the slab layout, shape (n_slabs, n_outputs, slab_width) (written into
        ``out`` if given, else a new float64 array). ``n_units``: only the rows of cars and
        wheelsets of units 0 .. n_units - 1 are written (with ``st.mirrored_from``: the advanced
        units)."""
        o = self.outputs
        S, W = st.aq_slabs.shape[0], st.aq_slabs.shape[-1]
        shape = (S, len(o.names), W)
        if out is None:
            out = np.empty(shape)
        elif out.shape != shape:
            raise ValueError(f"out has shape {out.shape}: must be {shape}")
        step = out
        if o.window is not None:
            if n_units is not None:  # expand would copy the mirrored units' stale rows
                raise ValueError("n_units on a viaduct's window: evaluate_by_column writes the advanced "
                                 "units' rows alone")
            if self._scratch is None:
                self._scratch = np.empty((S, o.n_step, W))
            step = self._scratch
        i = o.n_other
        self._evaluate(st, step[:, :i], step[:, i:].reshape(S, -1, 3, W), n_units)
        return out if step is out else o.expand(step, self._rows, out)

    def evaluate_by_column(self, st: StepState, T: np.ndarray, Tw: np.ndarray,
                           n_units: int | None = None) -> None:
        """The outputs by column, for the PEM's sums over columns (:func:`pem.kernels.pem_step_sums`),
        in the step layout: into T (n_slabs, W, n_other) the bridge's and the cars' outputs, row
        per output; into
        Tw (n_slabs, W, 3, n_wheelsets) the wheel forces [P_L, P_R, Q]. ``n_units`` as for
        :meth:`evaluate_slabs`."""
        self._evaluate(st, T.transpose(0, 2, 1), Tw.transpose(0, 3, 2, 1), n_units)

    def _evaluate(self, st, other, wheels, n_units) -> None:
        """The outputs of ``st`` into views of the slab layout: ``other`` (n_slabs, n_other, W),
        ``wheels`` (n_slabs, n_wheelsets, 3, W); ``n_units`` as for :meth:`evaluate_slabs`."""
        o = self.outputs
        if st.step != self._next:
            raise ValueError(f"step {st.step}: an output stream takes every step once, in order "
                             f"(expected step {self._next})")
        self._next += 1
        af, lam = st.advanced() if n_units is not None else (st.af_slabs(o.car_dofs), st.lam_slabs())
        S, W = lam.shape[0], lam.shape[3]
        i = o.n_bridge
        if i:  # displacements, accelerations and the spans' deck accelerations
            start = o.window_start(st.t)
            self.moved = start - self.start if self._shapes is not None else 0
            if self._shapes is None or self.moved:
                if self._deck is not None:  # the deck rows move on with the window
                    self._deck.shift(1, self.moved)
                self._shapes, self.start = o.projection(st.aq_slabs.dtype, start), start
                self._rows = o.step_rows(start)
            other[:, 0:3], acc = st.project_q(self._shapes, 3)
            other[:, 3:6] = acc[:, :3]
            if o.deck_shapes is not None:
                deck = other[:, _FIRST_DECK:i]
                deck[...] = acc[:, 3:]
                if self._deck is None:
                    self._deck = o.deck_filter.state(deck.shape, deck.dtype)
                if o.window is not None:
                    self._restart_deck(st)
                    self._deck_input[...] = deck
                self._deck.step(deck)
                slot = o.deck_span - o.deck_first(start)
                other[:, _REPORTED_DECK] = deck[:, slot] if 0 <= slot < o.deck_slots else 0.0
        n_u = af.shape[2]
        n = n_u if n_units is None else n_units
        if o.car_dofs.size:
            cars = other[:, i:i + 3 * n_u].reshape(S, n_u, 3, W)
            for d, dof in enumerate(o.car_dofs):
                cars[:, :n, d] = af[:, dof, :n]
        # [P_L, P_R, Q] per wheelset (Eqs. (19)-(21)), one pass over the contact forces
        scalar = lam.dtype.type
        wheel_forces(lam, n, scalar(0.5), scalar(1.0 / o.contact_spacing), wheels)

    def _restart_deck(self, st: StepState) -> None:
        """On a viaduct: where the window moved on at the start of this step, the deck rows'
        inputs of that instant (the last step's, moved with the rows; the new span's zero) jump
        to those of the state restarted in the new window."""
        if self._deck_input is None:
            self._deck_input = np.zeros(self._deck.shape, self._deck.dtype)
            return
        if not self.moved:
            return
        if st.aq_restart is None:
            raise ValueError(f"step {st.step}: the window moved on but the state carries no restarted "
                             f"accelerations: the outputs and the integration must move the window together")
        u = self._deck_input
        m = min(self.moved, u.shape[1])
        u[:, :u.shape[1] - m] = u[:, m:].copy()
        u[:, u.shape[1] - m:] = 0.0
        self._deck.input_jump(self._shapes[3:] @ st.aq_restart - u)


def build_outputs(system: TrainBridgeSystem, span: int = 0, deck_cutoff: float = 0.0,
                  deck_order: int = DEFAULT_ORDER) -> OutputSet:
    """Named outputs for ``system``; ``span`` (1-based) picks the reported span, 0 the middle one.

    The deck rows' low-pass filter (:mod:`pem.deck`) has order ``deck_order`` and cut-off
    ``deck_cutoff`` (Hz; 0: the code's cut-off of the bridge's span, :func:`pem.deck.bridge_cutoff`)."""
    names, units, long_names = [], [], []
    shapes = deck = lowpass = None
    midspan_x = None
    if system.bridge is not None:
        n_spans = system.bridge.n_spans
        span = span or (n_spans + 1) // 2
        midspan_x = system.bridge.midspan(span)
        sec = system.bridge.section_shapes(np.array([midspan_x]))  # (6, 1, n_modes)
        shapes = sec[[2, 1, 3], 0, :]
        for n, u, ln in _BRIDGE:
            names.append(n)
            units.append(u)
            long_names.append(f"{ln} (span {span})")
        spans = range(1, n_spans + 1)
        deck = system.bridge.track_shapes(np.array([system.bridge.midspan(s) for s in spans]))[0]
        names += [f"bridge_{_DECK[0]}"] + deck_output_names(n_spans)
        units += [_DECK[1]] * (1 + n_spans)
        long_names += [f"{_DECK[2]}, mid-span of span {s}" for s in [span, *spans]]
        cutoff = float(deck_cutoff) or bridge_cutoff(system.bridge)
        lowpass = LowPassFilter.butterworth(deck_order, cutoff, system.dt)
    unit = system.unit
    car_dofs = np.zeros(0, dtype=int)
    if unit.n_free:
        car_dofs = np.array([unit.free_index(f"body.{d}") for d in ("z", "y", "rx")])
        for c in range(system.n_units):
            for n, u, ln in _CAR:
                names.append(f"car{c + 1}_{n}")
                units.append(u)
                long_names.append(f"{ln}, car {c + 1}")
    for j in range(system.n_axles):
        for n, u, ln in _WS:
            names.append(f"ws{j + 1}_{n}")
            units.append(u)
            long_names.append(f"{ln}, wheelset {j + 1}")
    deck_span = span - 1 if deck is not None else 0
    window = None
    if system.viaduct is not None:
        window = WindowRows(system.window_start, system.viaduct, np.array([system.bridge.midspan(s) for s in spans]))
    return OutputSet(tuple(names), tuple(units), tuple(long_names), shapes, deck, lowpass, deck_span, car_dofs,
                     unit.contact_spacing, midspan_x, system.n_axles, window)


def deck_output_names(n_spans: int) -> list[str]:
    """The names of the spans' filtered deck accelerations, ``span1_deck_acc_z`` ..."""
    return [f"span{s}_{_DECK[0]}" for s in range(1, int(n_spans) + 1)]


def stats_dataframe(time, names, mean, std):
    """The statistics table shared by PEM and MC: ``time``, then ``<output>_mean`` and
    ``<output>_std`` for each output (``pem_stats.csv``, ``mc_stats.csv``)."""
    # a slow import, kept off the command line's start-up and error path
    import pandas as pd

    data = {"time": time}
    for i, n in enumerate(names):
        data[f"{n}_mean"] = mean[i]
        data[f"{n}_std"] = std[i]
    return pd.DataFrame(data)

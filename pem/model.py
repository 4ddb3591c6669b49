"""Build the train–bridge model of a case, and run it deterministically.

``build_model(case)`` assembles the pieces (Zhang et al. (2021), Section 2 and Fig. 1):
the bridge modes (:mod:`pem.bridge`), the cars (:mod:`pem.vehicle`), the coupled
time-variant system (:mod:`pem.system`) and the named outputs (:mod:`pem.outputs`).

Train placement: at t = 0 the first wheelset is ``analysis.approach_length`` before the first
beam end of the bridge (x = 0), on rigid track; the train runs in +x at ``analysis.speed_kmh``;
the cars follow the consist (:func:`pem.case.cars`) at the centres of :func:`pem.case.car_centres`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
from threadpoolctl import threadpool_limits

from . import bridge_calibration, coupling
from . import case as case_mod
from .bridge import BridgeModes, bridge_modes
from .bridge_fe import BridgeModelError, BridgeParameters
from .bridges.modal_file import ModalFileBridge, read_modal_file
from .outputs import OutputSet, build_outputs
from .results import Result, case_attrs, case_of
from .spectra import track_spectra
from .newmark import TimeStepError, check_time_step
from .system import TrainBridgeSystem
from .vehicle import VehicleParameters, VehicleUnit, car_unit
from .viaduct import Viaduct, viaduct, window_size

__all__ = ["Model", "build_model", "case_bridge", "case_car", "case_units", "case_vehicle_units", "check_inputs", "check_case_time_step",
           "axle_positions0", "clear_caches", "wheelset_windows", "wheelset_window", "mean_outputs", "run_deterministic", "DeterministicResult"]


@dataclass(frozen=True)
class Model:
    """A case turned into a system ready to integrate.

    ``system`` and ``outputs`` step at ``analysis.dt`` (the PEM's and the Monte Carlo runner's
    columns); ``mean_system`` and ``mean_outputs`` are the same train on the same bridge at
    ``analysis.dt / analysis.mean_substeps``, for the deterministic run (the mean,
    :func:`mean_outputs`). Both move a viaduct's window at the multiples of
    ``analysis.window_step`` (``window_step`` of :class:`pem.system.TrainBridgeSystem`), so at
    the same instants."""

    case: dict
    system: TrainBridgeSystem
    outputs: OutputSet
    n_steps: int
    mean_system: TrainBridgeSystem
    mean_outputs: OutputSet

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_steps + 1) * self.system.dt

    @property
    def mean_substeps(self) -> int:
        """Steps of the deterministic run per analysis step."""
        return int(round(self.system.dt / self.mean_system.dt))


def case_car(case: dict) -> VehicleUnit:
    """The front car's unit (:func:`pem.vehicle.car_unit`) of a validated case, at the case's speed
    (every car's for the short form; :func:`case_units` gives each car's)."""
    return case_units(case)[0]


def case_vehicle_units(case: dict) -> list[tuple[case_mod.VehicleType, VehicleUnit]]:
    """Each vehicle type of the consist (:func:`pem.case.vehicle_types`, front first) with its car
    unit at the case's speed; types of equal parameters share one unit object."""
    speed, gravity = case_mod.speed_ms(case), float(case["analysis"]["gravity"])
    made: dict[VehicleParameters, VehicleUnit] = {}
    out = []
    for t in case_mod.vehicle_types(case):
        p = VehicleParameters.of(t.parameters)
        if p not in made:
            made[p] = car_unit(p, speed, gravity=gravity)
        out.append((t, made[p]))
    return out


def case_units(case: dict) -> tuple[VehicleUnit, ...]:
    """The unit of every car (:func:`case_vehicle_units`), front car first."""
    return tuple(u for t, u in case_vehicle_units(case) for _ in range(t.count))


def case_bridge(case: dict) -> BridgeModes | Viaduct | ModalFileBridge | None:
    """The bridge modes of a validated case, cached: with ``bridge.source = "fe"`` the calibrated
    finite-element bridge (:func:`pem.bridge.bridge_modes`), or with ``bridge.window_spans``
    >= 1, where the window is shorter than the bridge, the viaduct's window that moves with the
    train (:func:`pem.viaduct.viaduct`); with ``"modal"`` the modal file's
    (:func:`_modal_bridge`); None on rigid track.

    A bridge that the model cannot realise (:class:`pem.bridge_fe.BridgeModelError`: a span frequency
    target that the calibration cannot reach, no mode below the cutoff) is a failure of the case's
    input: it is raised as a :class:`pem.case.CaseError` naming the bridge keys that decide it, with
    their values.  Any other exception is a fault of the code and propagates.
    """
    if case["bridge"]["rigid"]:
        return None
    if case["bridge"]["source"] == "modal":
        return _modal_bridge(case)
    try:
        p = BridgeParameters.from_case(case)
        w = int(case["bridge"]["window_spans"])
        if w:
            x = axle_positions0(case)
            extent, spread = float(x.max() - x.min()), float(case["track"]["load_spread"])
            if window_size(extent, p.layout.pitch, w, spread) < p.n_spans:
                return _viaduct(p, extent, w, spread)
        return bridge_modes(p)
    except BridgeModelError as exc:
        bridge = case["bridge"]
        # the span's length is the case's span_lengths where it gives them, with the girders
        keys = [("span_lengths" if k == "span_length" and bridge["span_lengths"] else k) for k in exc.keys]
        if bridge["continuity"] != "simple" and {"span_length", "span_lengths"} & set(keys):
            keys.append("continuity")
        first, *others = keys
        message = f"bridge.{first} = {case_mod.format_value(bridge[first])}: {exc.reason}"
        if others:
            message += ("; it depends on " + ", ".join(f"bridge.{k} = {case_mod.format_value(bridge[k])}"
                                                       for k in others)
                        + ": another target, or other values of these keys, are needed")
        raise case_mod.CaseError(message) from None


@functools.lru_cache(maxsize=8)
def _viaduct(p: BridgeParameters, extent: float, window_spans: int, spread: float) -> Viaduct:
    """The viaduct's window (:func:`pem.viaduct.viaduct`), cached."""
    return viaduct(p, extent, window_spans, spread)


def _modal_bridge(case: dict) -> ModalFileBridge:
    """The bridge of ``bridge.modal_file`` (:mod:`pem.bridges.modal_file`), its modes below
    ``bridge.mode_cutoff``, checked against the case's span geometry: as many spans, each span's
    bearings where the case's :func:`pem.case.span_layout` puts them and the deck from x = 0 to
    its last beam end (to 1 mm)."""
    b = case["bridge"]
    path = Path(b["modal_file"])
    stat = path.stat()
    track = case["track"]
    bridge, lowest = _read_modal(str(path.resolve()), stat.st_mtime_ns, stat.st_size,
                                 float(track["eccentricity"]), float(track["height"]), float(b["mode_cutoff"]))
    name = f"bridge.modal_file = {case_mod.format_value(b['modal_file'])}"
    if bridge.n_modes == 0:
        raise case_mod.CaseError(f"bridge.mode_cutoff = {case_mod.format_value(b['mode_cutoff'])}: must be > the "
                                 f"lowest mode of {name}, {lowest:.6g} Hz")
    layout = case_mod.span_layout(case)
    expected = layout.bearings
    deck = (0.0, layout.deck_length)
    if bridge.bearings_x.shape != expected.shape or not np.allclose(bridge.bearings_x, expected, rtol=0, atol=1e-3) \
            or not np.allclose((bridge.deck_start, bridge.deck_end), deck, rtol=0, atol=1e-3):
        found = ", ".join(f"{a:g}-{c:g}" for a, c in bridge.bearings_x)
        raise case_mod.CaseError(
            f"{name}: its {bridge.n_spans} spans (bearings at {found} m, deck {bridge.deck_start:g} to "
            f"{bridge.deck_end:g} m) are not those of the case, {layout.describe()} (bridge.n_spans = {b['n_spans']}, "
            f"bridge.span_length = {case_mod.format_value(b['span_length'])}, bridge.span_lengths = "
            f"{case_mod.format_value(b['span_lengths'])}, bridge.continuity = {case_mod.format_value(b['continuity'])}, "
            f"bridge.overhang = {case_mod.format_value(b['overhang'])}, bridge.gap = {case_mod.format_value(b['gap'])} m): "
            f"the case's span geometry must describe the file's")
    return bridge


@functools.lru_cache(maxsize=8)
def _read_modal(path: str, mtime_ns: int, size: int, eccentricity: float, track_height: float,
                cutoff_hz: float) -> tuple[ModalFileBridge, float]:
    """The file's bridge below ``cutoff_hz`` (:func:`pem.bridges.modal_file.read_modal_file`) and its
    lowest frequency, cached by the file's path, time and size and the cut-off: one bridge object
    per file, whose rail tables (:mod:`pem.coupling`) are then built once."""
    bridge = read_modal_file(path, eccentricity=eccentricity, track_height=track_height)
    return bridge.below(cutoff_hz), float(bridge.frequencies_hz[0])


def check_inputs(case: dict) -> None:
    """Build what the model of a validated case reads besides the case's own values, so that a
    failure shows before anything is computed or written: the bridge modes (:func:`case_bridge`),
    the track spectra (the user's PSD tables read and checked against the case's band,
    :func:`pem.spectra.track_spectra`) and the time step against the scheme's step limit
    (:func:`check_case_time_step`).  Raises :class:`pem.case.CaseError`."""
    bridge = case_bridge(case)
    track_spectra(case)
    check_case_time_step(case, bridge)


def check_case_time_step(case: dict, bridge: BridgeModes | None) -> None:
    """Raise :class:`pem.case.CaseError` if ``analysis.dt`` is beyond the step limit of
    ``analysis.integrator`` for the case's train on ``bridge`` (:func:`case_bridge`;
    :func:`pem.newmark.max_time_step`)."""
    try:
        check_time_step([u for _, u in case_vehicle_units(case)], bridge, len(axle_positions0(case)),
                        float(case["analysis"]["dt"]), case["analysis"]["integrator"])
    except TimeStepError as exc:
        raise _time_step_error(case, exc) from None


def _time_step_error(case: dict, exc: TimeStepError) -> "case_mod.CaseError":
    """The one-line error of a time step beyond the scheme's step limit, naming the keys."""
    a, fmt = case["analysis"], case_mod.format_value
    if case["bridge"]["rigid"]:
        source, remedy = "the vehicle's highest mode", ""
    else:
        source = f"the bridge's highest mode, from bridge.mode_cutoff = {fmt(case['bridge']['mode_cutoff'])}"
        remedy = ", or a lower bridge.mode_cutoff"
    return case_mod.CaseError(
        f"analysis.dt = {fmt(a['dt'])}: beyond the step limit of analysis.integrator = "
        f"{fmt(a['integrator'])} for {source} ({exc.f_top:.6g} Hz): dt must be <= "
        f"{exc.dt_max:.6g} s{remedy}, or analysis.integrator = \"average-acceleration\"")


def _train(case: dict):
    """The unit of every car and the x of each car's reference point at t = 0 (m), front car first:
    the front car's first wheelset at -analysis.approach_length, car i's centre
    :func:`pem.case.car_centres` behind the front car's."""
    units = case_units(case)
    front = -float(case["analysis"]["approach_length"])
    return units, front - units[0].axle_offsets[0] - np.array(case_mod.car_centres(case))


def axle_positions0(case: dict) -> np.ndarray:
    """x of every wheelset at t = 0 (m), front first (as ``build_model(case).system``), without
    building the bridge."""
    units, unit_positions = _train(case)
    return np.concatenate([p + u.axle_offsets for p, u in zip(unit_positions, units)])


def clear_caches() -> None:
    """Forget the cached bridge calibrations, bridge modes and rail tables, so that the next
    model is built from nothing (for timing the model's build)."""
    bridge_calibration.clear_cache()
    bridge_modes.cache_clear()
    _read_modal.cache_clear()
    _viaduct.cache_clear()
    coupling.clear_cache()


def wheelset_windows(case: dict, time: np.ndarray) -> np.ndarray:
    """(n_wheelsets, n_time) bool: steps while each wheelset is on the bridge, 0 <= x <= the
    bridge's length (every step after t = 0 on rigid track)."""
    time = np.asarray(time)
    if case["bridge"]["rigid"]:
        return np.broadcast_to(time > 0, (4 * int(case["train"]["n_cars"]), len(time))).copy()
    x = axle_positions0(case)[:, None] + case_mod.speed_ms(case) * time[None, :]
    return (x >= 0.0) & (x <= case_mod.bridge_length(case))


def wheelset_window(case: dict, time: np.ndarray, wheelset: int) -> np.ndarray:
    """Steps while the wheelset (1-based) is on the bridge (every step after t = 0 on rigid track)."""
    return wheelset_windows(case, time)[wheelset - 1]


def build_model(case: dict) -> Model:
    """Assemble the model of a validated case (see :func:`pem.case.load_case`).

    On one BLAS thread, like the integration (:mod:`pem.integrator`), so that the model is the
    same bits in whatever process builds it."""
    a, o = case["analysis"], case["outputs"]
    speed = case_mod.speed_ms(case)
    dt, substeps = float(a["dt"]), int(a["mean_substeps"])
    window_step = case_mod.window_step_s(case)
    with threadpool_limits(1, "blas"):
        unit, unit_positions = _train(case)
        bridge = case_bridge(case)

        def assemble(step: float) -> tuple[TrainBridgeSystem, OutputSet]:
            try:
                system = TrainBridgeSystem(unit, unit_positions, speed, step, bridge,
                                           load_spread=float(case["track"]["load_spread"]),
                                           scheme=a["integrator"], window_step=window_step)
            except TimeStepError as exc:
                raise _time_step_error(case, exc) from None
            return system, build_outputs(system, int(o["span"]), deck_cutoff=case_mod.deck_cutoff(case),
                                         deck_order=int(o["deck_filter_order"]))

        system, outputs = assemble(dt)
        mean_system, mean_outs = (system, outputs) if substeps == 1 else assemble(dt / substeps)
    return Model(case, system, outputs, case_mod.n_steps(case), mean_system, mean_outs)


@dataclass(frozen=True)
class DeterministicResult(Result):
    """One time history on smooth track (:class:`pem.results.Result`), SI units: ``values``
    (n_outputs, n_time); ``vehicle_dofs`` (n_free, n_time), the vehicle's free coordinates
    (unit-major, labelled ``vehicle_dof_labels``); ``modal_coordinates`` (n_modes, n_time), the
    bridge's modal coordinates (their frequencies ``modal_frequencies_hz``)."""

    time: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]
    vehicle_dofs: np.ndarray
    vehicle_dof_labels: tuple[str, ...]
    modal_coordinates: np.ndarray
    modal_frequencies_hz: np.ndarray
    case: dict = field(repr=False, default_factory=dict)

    kind: ClassVar[str] = "deterministic"

    def column(self, name: str) -> np.ndarray:
        """The history of output ``name`` (n_time,)."""
        return self.values[self.index(name)]

    def to_dataframe(self):
        """Columns ``time``, then every output."""
        # a slow import, kept off the command line's start-up and error path
        import pandas as pd

        df = pd.DataFrame(self.values.T, columns=list(self.names))
        df.insert(0, "time", self.time)
        return df

    def to_dataset(self):
        """xarray Dataset: ``value`` (output, time), ``vehicle_dofs``, ``modal_coordinates``."""
        # a slow import, kept off the command line's start-up and error path
        import xarray as xr

        return xr.Dataset(
            {"value": (("output", "time"), self.values, {"long_name": "output on smooth track"}),
             "vehicle_dofs": (("vehicle_dof", "time"), self.vehicle_dofs,
                              {"long_name": "vehicle free coordinates (m, rad)"}),
             "modal_coordinates": (("mode", "time"), self.modal_coordinates,
                                   {"long_name": "bridge modal coordinates (mass-normalised modes)"})},
            coords={"time": ("time", self.time, {"units": "s"}), "output": ("output", list(self.names)),
                    "output_units": ("output", list(self.units)),
                    "vehicle_dof": ("vehicle_dof", list(self.vehicle_dof_labels)),
                    "mode": ("mode", np.arange(1, len(self.modal_frequencies_hz) + 1)),
                    "modal_frequency": ("mode", self.modal_frequencies_hz, {"units": "Hz"})},
            attrs={"title": "pemvbi deterministic run (smooth track)", **case_attrs(self.kind, self.case)})

    @classmethod
    def from_dataset(cls, ds) -> "DeterministicResult":
        arr = lambda k: np.asarray(ds[k].values)
        return cls(time=arr("time"), values=arr("value"), names=tuple(str(x) for x in ds["output"].values),
                   units=tuple(str(x) for x in ds["output_units"].values), vehicle_dofs=arr("vehicle_dofs"),
                   vehicle_dof_labels=tuple(str(x) for x in ds["vehicle_dof"].values),
                   modal_coordinates=arr("modal_coordinates"),
                   modal_frequencies_hz=np.asarray(ds["modal_frequency"].values, float), case=case_of(ds))


def mean_outputs(model: Model, progress: bool = False, blas_threads: int | None = 1):
    """Integrate the smooth-track run (the mean response, Zhang et al. (2021), Section 2) in
    double precision at the mean's step, ``analysis.dt / analysis.mean_substeps``.

    Yields ``(i, y, state)`` at every analysis step t_i = i dt, i = 0 .. n_steps: the outputs y
    (n_outputs,) and the :class:`pem.columns.StepState` of that instant (reused by the next step:
    copy what you keep). Every substep is evaluated, so that the deck filter's state
    (:mod:`pem.deck`) advances at the finer step too."""
    k = model.mean_substeps
    stream = model.mean_outputs.stream()
    for st in model.mean_system.integrate(model.n_steps * k, progress=progress, blas_threads=blas_threads):
        y = stream.evaluate(st)
        if st.step % k == 0:
            yield st.step // k, y[:, 0], st


def run_deterministic(model: Model, progress: bool = False) -> DeterministicResult:
    """The smooth-track run (the mean response, Zhang et al. (2021), Section 2) at the analysis
    steps (:func:`mean_outputs`)."""
    sys_ = model.mean_system
    n = model.n_steps
    out = np.empty((len(model.outputs.names), n + 1))
    xf = np.empty((sys_.n_free, n + 1))
    xq = np.empty((sys_.n_modes, n + 1))
    for i, y, st in mean_outputs(model, progress=progress):
        out[:, i] = y
        xf[:, i] = st.xf[..., 0].T.ravel()  # unit-major, as the labels
        xq[:, i] = st.xq[:, 0]
    labels = tuple(f"car{c + 1}.{lab}" for c in range(sys_.n_units) for lab in sys_.unit.free_labels)
    freqs = sys_.modal_frequencies_hz
    return DeterministicResult(model.times, out, model.outputs.names, model.outputs.units, xf, labels, xq, freqs,
                               model.case)

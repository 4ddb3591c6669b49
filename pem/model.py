"""Build the train–bridge model of a case, and run it deterministically.

``build_model(case)`` assembles the pieces (Zhang et al. (2021), Section 2 and Fig. 1):
the bridge modes (:mod:`pem.bridge`), the cars (:mod:`pem.vehicle`), the coupled
time-variant system (:mod:`pem.system`) and the named outputs (:mod:`pem.outputs`).

Train placement: at t = 0 the first wheelset is ``analysis.approach_length`` before the first
beam end of the bridge (x = 0), on rigid track; the train runs in +x at ``analysis.speed_kmh``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import case as case_mod
from .bridge import BridgeParameters, bridge_modes
from .outputs import OutputSet, build_outputs
from .system import TrainBridgeSystem
from .vehicle import VehicleParameters, car_unit

__all__ = ["Model", "build_model", "axle_positions0", "run_deterministic", "DeterministicResult"]


@dataclass(frozen=True)
class Model:
    """A case turned into a system ready to integrate."""

    case: dict
    system: TrainBridgeSystem
    outputs: OutputSet
    n_steps: int

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_steps + 1) * self.system.dt


def _train(case: dict):
    """The car unit and the x of each car's reference point at t = 0 (m), front car first."""
    a = case["analysis"]
    unit = car_unit(VehicleParameters.from_case(case), case_mod.speed_ms(case), gravity=float(a["gravity"]))
    car_length = float(case["train"]["car_length"])
    front = -float(a["approach_length"])
    return unit, front - unit.axle_offsets[0] - car_length * np.arange(int(case["train"]["n_cars"]))


def axle_positions0(case: dict) -> np.ndarray:
    """x of every wheelset at t = 0 (m), front first (as ``build_model(case).system``), without
    building the bridge."""
    unit, unit_positions = _train(case)
    return (unit_positions[:, None] + unit.axle_offsets[None, :]).ravel()


def build_model(case: dict) -> Model:
    """Assemble the model of a validated case (see :func:`pem.case.load_case`)."""
    a = case["analysis"]
    speed = case_mod.speed_ms(case)
    unit, unit_positions = _train(case)
    bridge = None if case["bridge"]["rigid"] else bridge_modes(BridgeParameters.from_case(case))
    system = TrainBridgeSystem(unit, unit_positions, speed, float(a["dt"]), bridge,
                               load_spread=float(case["track"]["load_spread"]))
    outputs = build_outputs(system, int(case["outputs"]["span"]))
    return Model(case, system, outputs, case_mod.n_steps(case))


@dataclass(frozen=True)
class DeterministicResult:
    """One time history on smooth track: outputs (n_steps + 1, n_outputs) in SI units."""

    time: np.ndarray
    outputs: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]
    vehicle_dofs: np.ndarray  # (n_steps + 1, n_free) vehicle free coordinates
    modal_coordinates: np.ndarray  # (n_steps + 1, n_modes)

    def column(self, name: str) -> np.ndarray:
        return self.outputs[:, self.names.index(name)]

    def to_dataframe(self):
        import pandas as pd

        df = pd.DataFrame(self.outputs, columns=list(self.names))
        df.insert(0, "time", self.time)
        return df


def run_deterministic(model: Model, progress: bool = False) -> DeterministicResult:
    """Integrate the smooth-track run (the mean response, Zhang et al. (2021), Section 2)."""
    sys_ = model.system
    n = model.n_steps
    out = np.empty((n + 1, len(model.outputs.names)))
    xf = np.empty((n + 1, sys_.n_free))
    xq = np.empty((n + 1, sys_.n_modes))
    for st in sys_.integrate(n, progress=progress):
        out[st.step] = model.outputs.evaluate(st)[:, 0]
        xf[st.step] = st.xf[..., 0].T.ravel()  # unit-major, as vehicle_dof_labels
        xq[st.step] = st.xq[:, 0]
    return DeterministicResult(model.times, out, model.outputs.names, model.outputs.units, xf, xq)

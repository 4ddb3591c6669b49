"""Monte Carlo checks of the PEM: harmonic-superposition irregularity samples solved as extra
columns of the model's integrator (:mod:`pem.system`).

The public API, re-exported here: :func:`run_mc`, :func:`plan_mc`, :class:`MCResult` and
:func:`save_mc` (:mod:`montecarlo.runner`); the sample generator
:class:`HarmonicSuperposition` (:mod:`montecarlo.hsm`); the PEM-against-MC accuracy gates
:func:`accuracy_gates` and :class:`GateResult` (:mod:`montecarlo.gates`).
"""

from .gates import GateResult, accuracy_gates
from .hsm import HarmonicSuperposition
from .runner import MCResult, plan_mc, run_mc, save_mc

__all__ = ["run_mc", "plan_mc", "MCResult", "save_mc", "HarmonicSuperposition", "accuracy_gates", "GateResult"]

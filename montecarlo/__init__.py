"""Monte Carlo checks of the PEM: harmonic-superposition irregularity samples solved as extra
columns of the model's integrator (:mod:`pem.system`).

The public API, re-exported here: :func:`run_mc`, :func:`plan_mc`, :class:`MCResult` and
:func:`save_mc` (:mod:`montecarlo.runner`); the sample generator
:class:`HarmonicSuperposition` (:mod:`montecarlo.hsm`); the PEM-against-MC accuracy gates
:func:`accuracy_gates` and :class:`GateResult` (:mod:`montecarlo.gates`).
"""

from pem.exports import lazy_exports

#: Public name -> the module that defines it, imported on first use (:mod:`pem.exports`).
EXPORTS = {
    "run_mc": "runner", "plan_mc": "runner", "MCResult": "runner", "save_mc": "runner",
    "HarmonicSuperposition": "hsm", "accuracy_gates": "gates", "GateResult": "gates",
}

__all__ = list(EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, globals(), EXPORTS)

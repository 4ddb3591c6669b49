"""pemvbi: the train–bridge model and the nonstationary pseudo-excitation method (PEM).

The public API, re-exported here from the modules that define it:

* cases: :func:`load_case`, :func:`loads_case`, :class:`CaseError` (:mod:`pem.case`);
* the model: :func:`build_model`, :class:`Model` (:mod:`pem.model`), the deterministic run
  :func:`run_deterministic` and its :class:`DeterministicResult`;
* the PEM: :func:`run_pem`, :func:`plan_pem` and :class:`PEMResult`
  (:mod:`pem.pseudo_excitation`);
* the track spectra and the frequency grid: :func:`track_spectra`, :func:`frequency_grid`,
  :class:`FrequencyGrid` (:mod:`pem.spectra`).

Example
-------
>>> import pem
>>> case = pem.load_case("paper", {"train.n_cars": 2, "analysis.speed_kmh": 300.0})
>>> model = pem.build_model(case)
>>> res = pem.run_pem(model, n_jobs=2)  # doctest: +SKIP
"""

from importlib.metadata import PackageNotFoundError, version

from .exports import lazy_exports

try:
    __version__ = version("pemvbi")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0"

#: Public name -> the module that defines it, imported on first use (:mod:`pem.exports`).
EXPORTS = {
    "CaseError": "case", "ParameterError": "case", "load_case": "case", "loads_case": "case",
    "Model": "model", "build_model": "model", "run_deterministic": "model", "DeterministicResult": "model",
    "PEMResult": "pseudo_excitation", "plan_pem": "pseudo_excitation", "run_pem": "pseudo_excitation",
    "FrequencyGrid": "spectra", "frequency_grid": "spectra", "track_spectra": "spectra",
}

__all__ = ["__version__", *EXPORTS]
__getattr__, __dir__ = lazy_exports(__name__, globals(), EXPORTS)

"""Running safety from the PEM and Monte Carlo results (Zhang et al. (2021), Sections 2.3 and 3).

Modules, one per concept:

* :mod:`reliability.distributions` -- the ratio-normal distribution of Q/P (Eq. (27), corrected)
  and the Gaussian factor moments (Eqs. (25)-(26));
* :mod:`reliability.factors` -- DR, OL, FAY and car-body accelerations as distributions at every
  wheelset, side and time, and their exceedance of the case's limits;
* :mod:`reliability.sigma_bins` -- the paper's Table 6 bins with a test valid across histories;
* :mod:`reliability.envelopes` -- three-sigma envelopes (Figs. 19-23);
* :mod:`reliability.first_passage` -- Rice's crossing rate, Poisson and Vanmarcke first passage,
  distribution of the maximum;
* :mod:`reliability.crossings` -- first passage and extreme values of the safety factors;
* :mod:`reliability.comparison` -- PEM against Monte Carlo at one speed;
* :mod:`reliability.findings` -- the paper's findings checked: dominant frequencies in every
  reading of its PSD figures, the factors' normality, the common range;
* :mod:`reliability.safety` -- a design's safety as numbers to assert (first passage and
  utilisation over factors and speeds), the fixture ``pemvbi_safety`` of
  :mod:`reliability.pytest_plugin`;
* :mod:`reliability.verdict` -- the verdict of one speed: the governing factor, the limits, PEM
  against Monte Carlo;
* :mod:`reliability.plots`, :mod:`reliability.report`, :mod:`reliability.sweep` -- figures, the
  HTML report and the speed sweep, with :mod:`reliability.html` (the pages' pieces),
  :mod:`reliability.units` (the engineering units they show) and :mod:`reliability.speeds` (a
  case at another speed, speed lists);
* :mod:`reliability.commands` and :mod:`reliability.cli` -- the ``pemvbi`` command line, the
  application layer on top of the three packages.

The public API, re-exported here: :func:`analyse` and :class:`SpeedAnalysis` (PEM against
Monte Carlo at one speed), :func:`run_report` and :func:`run_sweep` (the HTML report and the
speed sweep), :func:`write_report` (the report of analyses made before), :func:`factor_distributions` (the safety factors' distributions from a PEM result),
:func:`three_sigma_envelope`, :func:`table6` and :func:`dominant_frequencies` (the paper's
statements on dominant frequencies, checked) and :func:`safety_check` (first passage and
extreme values of every factor at every speed).
"""

from pem.exports import lazy_exports

#: Public name -> the module that defines it, imported on first use (:mod:`pem.exports`).
EXPORTS = {
    "analyse": "comparison", "SpeedAnalysis": "comparison", "run_report": "report", "write_report": "report",
    "run_sweep": "sweep", "factor_distributions": "factors", "three_sigma_envelope": "envelopes",
    "table6": "sigma_bins", "dominant_frequencies": "findings", "safety_check": "safety",
}

__all__ = list(EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, globals(), EXPORTS)

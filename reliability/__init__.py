"""Running safety from the PEM and Monte Carlo results (Zhang et al. (2021), Sections 2.3 and 3).

Modules, one per concept:

* :mod:`reliability.distributions` -- the ratio-normal distribution of Q/P (Eq. (27), corrected)
  and the Gaussian factor moments (Eqs. (25)-(26));
* :mod:`reliability.factors` -- DR, OL, FAY and car-body accelerations as distributions at every
  wheelset, side and time, and their exceedance of the case's limits;
* :mod:`reliability.table6` -- the paper's Table 6 bins with a test valid across histories;
* :mod:`reliability.envelopes` -- three-sigma envelopes (Figs. 19-23);
* :mod:`reliability.first_passage` -- Rice's crossing rate, Poisson and Vanmarcke first passage,
  distribution of the maximum;
* :mod:`reliability.crossings` -- first passage and extreme values of the safety factors;
* :mod:`reliability.comparison` -- PEM against Monte Carlo at one speed;
* :mod:`reliability.plots`, :mod:`reliability.report`, :mod:`reliability.sweep` -- figures, the
  HTML report and the speed sweep.
"""

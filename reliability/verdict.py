"""The verdict of one speed: which factor governs, whether the limits hold, whether PEM and
Monte Carlo agree.

From a :class:`reliability.comparison.SpeedAnalysis`, per factor (the safety factors DR, OL and
FAY at every wheelset, the car-body accelerations at every car, the deck acceleration at every
span), the row of largest first-passage probability (:func:`reliability.crossings.first_passage_table`,
scope "max") gives the utilisation

    u = y_99.85 / limit,

y_99.85 the value that the maximum over the crossing does not exceed with probability 99.85 %
(for DR, FAY and the accelerations of the absolute value). The governing factor is the one of
largest u. The limits hold when u <= 1 for every factor. PEM and Monte Carlo agree when every
accuracy gate (:mod:`montecarlo.gates`) and every valid Table 6 test (:mod:`reliability.sigma_bins`)
passes.

Values are SI in :func:`verdict_table`; :data:`LABELS` names each factor on the page, which
shows it in the unit of :func:`reliability.units.factor_unit`.
"""

from __future__ import annotations

import pandas as pd

__all__ = ["LABELS", "speed_verdict", "verdict_table"]

#: Factor -> its label on the page.
LABELS = {
    "derailment_coefficient": "derailment coefficient Q/P",
    "wheel_unloading_rate": "wheel unloading rate",
    "lateral_axle_force": "lateral wheel-axle force",
    "car_body_acc_vertical": "car-body vertical acceleration",
    "car_body_acc_lateral": "car-body lateral acceleration",
    "deck_acceleration": "deck vertical acceleration",
}


def speed_verdict(analysis) -> dict:
    """The verdict of one speed (module docstring), SI units: ``speed`` (m/s), ``governing``
    (the factor), its ``limit``, ``extreme_value``, ``utilisation``, ``pointwise_max`` (largest
    pointwise exceedance probability) and ``first_passage``; ``limits_hold`` and the factors
    ``beyond_limits``; ``pem_mc_agree``, the ``gates_failed`` and ``table6_failed``."""
    fp = analysis.first_passage
    worst = fp[fp["scope"] == "max"].assign(utilisation=lambda d: d["extreme_value"] / d["limit"])
    gov = worst.loc[worst["utilisation"].idxmax()]
    beyond = worst.loc[worst["utilisation"] > 1.0, "factor"].tolist()
    gates_failed = [g.output for g in analysis.gates if not g.passed]
    t6 = analysis.table6.groupby(["factor", "side"], sort=False)["passed"].first()
    table6_failed = [f"{f} {s}" for (f, s), ok in t6.items() if not ok]
    return {"speed": analysis.speed, "governing": gov["factor"], "side": gov["side"], "limit": float(gov["limit"]),
            "extreme_value": float(gov["extreme_value"]), "utilisation": float(gov["utilisation"]),
            "pointwise_max": float(gov["pointwise_max"]), "first_passage": float(gov["first_passage"]),
            "limits_hold": not beyond, "beyond_limits": " ".join(beyond),
            "pem_mc_agree": not gates_failed and not table6_failed,
            "gates_failed": " ".join(gates_failed), "table6_failed": "; ".join(table6_failed)}


def verdict_table(analyses) -> pd.DataFrame:
    """:func:`speed_verdict` of each analysis, one row per speed (SI)."""
    return pd.DataFrame([speed_verdict(a) for a in analyses])

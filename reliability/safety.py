r"""A design's safety as numbers to assert: the first-passage probabilities and extreme values of
every factor at every speed, from the PEM alone.

:func:`safety_check` runs the PEM (:func:`pem.pseudo_excitation.run_pem`) of a case at each
speed and keeps, per factor, the row of :func:`reliability.crossings.first_passage_table` of
scope "max": the largest first-passage probability over the crossing among the factor's
wheelsets (cars, spans) and sides, P_f = 1 - exp(-integral nu^+(t) dt) (Rice's crossing rate,
Poisson), and the 99.85 % extreme value against the limit. The utilisation is that extreme value
over the limit (u <= 1: the limit holds). The result, :class:`SafetyCheck`, answers the
questions a design gate asks:

* :meth:`SafetyCheck.first_passage_max` -- the largest P_f over factors and speeds;
* :meth:`SafetyCheck.utilisation_max` -- the largest utilisation;

each as a :class:`Governing`, a float that names its factor, speed, wheelset (car, span) and
side, and the extreme value against the limit, so that a failing ``assert`` says what exceeded
what. The pytest plugin :mod:`reliability.pytest_plugin` gives it as the fixture
``pemvbi_safety``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pem.parallel import available_cores
from pem.pseudo_excitation import run_pem

from .crossings import first_passage_table
from .speeds import case_at_speed, parse_speeds
from .units import factor_unit
from .verdict import LABELS

__all__ = ["Governing", "SafetyCheck", "safety_check"]


class Governing(float):
    """A float (a probability or a utilisation) with the row that governs it: ``row`` (factor,
    speed in m/s, wheelset, car, span, side, limit, first_passage, extreme_value, ...), ``what``
    (what the number is) and ``context`` (lines on every factor at every speed)."""

    row: dict
    what: str
    context: tuple[str, ...]

    def __new__(cls, value: float, what: str, row: dict, context=()):
        self = super().__new__(cls, value)
        self.what, self.row, self.context = what, dict(row), tuple(context)
        return self

    def __reduce__(self):
        return (Governing, (float(self), self.what, self.row, self.context))

    def explain(self) -> str:
        """One line: the number, its factor, speed, place, and the extreme value against the limit."""
        r = self.row
        unit, scale = factor_unit(r["factor"])
        unit = "" if unit == "-" else f" {unit}"
        place = ", ".join(f"{k} {int(r[k])}" for k in ("wheelset", "car", "span")
                          if k in r and r[k] == r[k] and r[k] is not None)
        return (f"{self.what} {float(self):.3g}: {LABELS[r['factor']]} at {3.6 * r['speed']:g} km/h"
                f"{' (' + place + ', ' + str(r['side']) + ')' if place else ' (' + str(r['side']) + ')'}"
                f", first passage {r['first_passage']:.3g}, extreme value {scale * r['extreme_value']:.4g}{unit} "
                f"against the limit {scale * r['limit']:.4g}{unit}")

    def __repr__(self) -> str:
        return f"{float(self)!r} ({self.explain()})"


@dataclass(frozen=True)
class SafetyCheck:
    """Per speed and factor the governing row of the first-passage table (module docstring);
    ``table`` is SI (speed in m/s), with a column ``utilisation``."""

    table: pd.DataFrame

    def to_dataframe(self) -> pd.DataFrame:
        return self.table.copy()

    def _rows(self, factors):
        t = self.table
        if factors is not None:
            unknown = sorted(set(factors) - set(t["factor"]))
            if unknown:
                raise ValueError(f"factors {unknown}: not checked; the factors are {sorted(set(t['factor']))}")
            t = t[t["factor"].isin(list(factors))]
        return t

    def _largest(self, column: str, what: str, factors) -> Governing:
        t = self._rows(factors)
        row = t.loc[t[column].idxmax()].to_dict()
        return Governing(float(row[column]), what, row, self.report().splitlines())

    def first_passage_max(self, factors=None) -> Governing:
        """The largest first-passage probability over the crossing, over ``factors`` (default
        every factor) and every speed."""
        return self._largest("first_passage", "first-passage probability", factors)

    def utilisation_max(self, factors=None) -> Governing:
        """The largest utilisation (99.85 % extreme value over the limit), over ``factors``
        (default every factor) and every speed."""
        return self._largest("utilisation", "utilisation", factors)

    def report(self) -> str:
        """Every factor at every speed, one line each, the governing one first."""
        order = self.table.sort_values("first_passage", ascending=False)
        return "\n".join(Governing(r["first_passage"], "first-passage probability", r).explain()
                         for r in order.to_dict(orient="records"))


def safety_check(case: dict, speeds_kmh=None, *, n_jobs: int | None = None) -> SafetyCheck:
    """The :class:`SafetyCheck` of ``case`` at ``speeds_kmh`` (km/h: numbers or
    ``"START:STOP:STEP"``; default the case's own speed), one PEM per speed with ``n_jobs``
    workers (default every core)."""
    speeds = [float(case["analysis"]["speed_kmh"])] if speeds_kmh is None else parse_speeds(speeds_kmh)
    parts = []
    for v in speeds:
        c = case_at_speed(case, v)
        res = run_pem(c, n_jobs=available_cores() if n_jobs is None else n_jobs, psd_outputs=())
        t = first_passage_table(res, c)
        t = t[t["scope"] == "max"].copy()
        t.insert(0, "speed", res.speed)
        parts.append(t)
    table = pd.concat(parts, ignore_index=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        table["utilisation"] = table["extreme_value"] / table["limit"]
    return SafetyCheck(table)

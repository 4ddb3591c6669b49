"""Units: SI inside and in every file, engineering units on the pages and in the figures.

:data:`ENGINEERING` is the one conversion from SI to what a reader sees: an SI unit, spelled as
the outputs spell it (:mod:`pem.outputs`), to the unit shown and the scale from SI to it (mm for
displacements, mrad for rotations, kN for forces, km/h for speeds; accelerations stay m/s²,
factors stay dimensionless). :data:`FACTOR_UNITS` gives the SI unit of each checked factor, so
that a table of factors converts row by row (:func:`shown_by_factor`, and
:func:`shown_per_row` for any table whose rows have units of their own); :func:`shown` converts
the columns of one unit each and names the unit in the header.
"""

from __future__ import annotations

import pandas as pd

from .factors import FACTORS

__all__ = ["ENGINEERING", "FACTOR_UNITS", "engineering", "factor_unit", "labelled", "shown", "shown_by_factor",
           "shown_per_row"]

#: SI unit -> (unit shown, scale from SI to it). An SI unit not listed is shown as it is.
ENGINEERING = {
    "m": ("mm", 1e3),
    "rad": ("mrad", 1e3),
    "m s-1": ("km/h", 3.6),
    "m s-2": ("m/s²", 1.0),
    "rad s-2": ("rad/s²", 1.0),
    "N": ("kN", 1e-3),
    "s": ("s", 1.0),
    "-": ("-", 1.0),
}

#: Factor -> its SI unit: the safety factors of :data:`reliability.factors.FACTORS`, the
#: car-body and the deck accelerations.
FACTOR_UNITS = {
    **{name: spec[1] for name, spec in FACTORS.items()},
    "car_body_acc_vertical": "m s-2",
    "car_body_acc_lateral": "m s-2",
    "deck_acceleration": "m s-2",
}


def engineering(si_unit: str) -> tuple[str, float]:
    """The unit shown for ``si_unit`` and the scale from SI to it (:data:`ENGINEERING`).

    Parameters
    ----------
    si_unit : str
        An SI unit as the outputs spell it ("m", "N", "m s-2", ...).

    Returns
    -------
    unit : str
        The unit shown; ``si_unit`` itself if it is not in :data:`ENGINEERING`.
    scale : float
        What multiplies a value in SI to give it in ``unit``.
    """
    return ENGINEERING.get(si_unit, (si_unit, 1.0))


def factor_unit(factor: str) -> tuple[str, float]:
    """:func:`engineering` of a factor's SI unit (:data:`FACTOR_UNITS`).

    Parameters
    ----------
    factor : str
        A factor's name ("lateral_axle_force", "deck_acceleration", ...).

    Returns
    -------
    unit : str
        The unit shown ("-" for a dimensionless factor).
    scale : float
        What multiplies the factor's SI value to give it in ``unit``.
    """
    return engineering(FACTOR_UNITS[factor])


def labelled(label: str, si_unit: str) -> tuple[str, float]:
    """A header or an axis label naming the unit shown, and the scale to it.

    Parameters
    ----------
    label : str
        What the values are ("speed", "vertical displacement", ...).
    si_unit : str
        Their SI unit.

    Returns
    -------
    text : str
        ``"label [unit]"``, the unit shown by :func:`engineering`.
    scale : float
        What multiplies a value in SI to give it in that unit.
    """
    unit, scale = engineering(si_unit)
    return f"{label} [{unit}]", scale


def shown(df: pd.DataFrame, columns: dict) -> pd.DataFrame:
    """A copy of ``df`` with each of ``columns`` in the unit shown, its header naming it.

    Parameters
    ----------
    df : pandas.DataFrame
        A table in SI units.
    columns : dict
        Column -> its SI unit; the column is scaled and renamed ``"column [unit]"``
        (:func:`labelled`), in place among the others.

    Returns
    -------
    pandas.DataFrame
        The converted copy; ``df`` is left as it is.
    """
    out = df.copy()
    names = {}
    for col, si_unit in columns.items():
        names[col], scale = labelled(col, si_unit)
        out[col] = out[col] * scale
    return out.rename(columns=names)


def shown_per_row(df: pd.DataFrame, columns, si_units, after: str) -> pd.DataFrame:
    """A copy of a table whose rows have units of their own, in the units shown.

    Parameters
    ----------
    df : pandas.DataFrame
        A table in SI units, with a column ``speed`` (m/s) and maybe ``time`` (s).
    columns : sequence of str
        The columns in each row's unit: scaled row by row (:func:`engineering`).
    si_units : sequence of str
        Each row's SI unit, in the order of the rows.
    after : str
        The column after which a column ``unit`` names each row's unit shown.

    Returns
    -------
    pandas.DataFrame
        The converted copy, the speed as ``"speed [km/h]"`` and the time, if any, as
        ``"time [s]"``; ``df`` is left as it is.
    """
    out = df.copy()
    units = [engineering(u) for u in si_units]
    scale = [u[1] for u in units]
    for col in columns:
        out[col] = out[col].to_numpy() * scale
    out.insert(out.columns.get_loc(after) + 1, "unit", [u[0] for u in units])
    return shown(out, {c: u for c, u in (("speed", "m s-1"), ("time", "s")) if c in out.columns})


def shown_by_factor(df: pd.DataFrame, columns) -> pd.DataFrame:
    """:func:`shown_per_row` of a table of factors, one factor per row (column ``factor``), each
    row in its factor's unit (:data:`FACTOR_UNITS`), the column ``unit`` after ``factor``.

    Parameters
    ----------
    df : pandas.DataFrame
        A table in SI units with the columns ``factor`` and ``speed`` (m/s).
    columns : sequence of str
        The columns in the factor's unit (a limit, an extreme value).

    Returns
    -------
    pandas.DataFrame
        The converted copy.
    """
    return shown_per_row(df, columns, df["factor"].map(FACTOR_UNITS).tolist(), after="factor")

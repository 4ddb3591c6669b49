"""The small case of the tests, defined once: one car on two spans after a 5 m approach, on a
coarse frequency grid. :func:`small` gives its overrides (``KEY=VALUE``, the grid last),
:func:`cli_sets` the command line's ``--set`` options of them; the ``small_case`` fixture of
``conftest.py`` builds the validated case."""

from __future__ import annotations

#: One car on two spans after a 5 m approach.
BASE = ("train.n_cars=1", "bridge.n_spans=2", "analysis.approach_length=5")


def small(n_frequencies: int | None = None, *extra: str) -> list[str]:
    """The small case's overrides, then ``extra``, then ``track.n_frequencies`` if given (last)."""
    grid = [] if n_frequencies is None else [f"track.n_frequencies={int(n_frequencies)}"]
    return [*BASE, *extra, *grid]


def cli_sets(overrides) -> list[str]:
    """``["--set", KEY=VALUE, ...]`` of the overrides."""
    return [x for s in overrides for x in ("--set", s)]

"""The results of a run: one base for the deterministic run, the PEM and the Monte Carlo statistics.

Every result holds ``time`` (n_time,) in s, the outputs' ``names`` and ``units`` (SI), arrays with
the output first and time last, e.g. (n_outputs, n_time), and the validated ``case`` it was
computed from. All of them have

* ``index(name)``: the row of an output;
* ``to_dataset()``: an xarray Dataset whose attributes carry the case (``case_toml``) and its
  hash (``case_hash``), and ``from_dataset(ds)`` back;
* ``to_dataframe()``: a pandas DataFrame with a ``time`` column;
* ``save(path)``: netCDF-4 (h5netcdf), written atomically, and ``load(path)`` back.

A dataset names its kind (attribute ``result_kind``), so that ``load`` refuses another kind's
file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import ClassVar

from . import case as case_mod
from .io import atomic_save_netcdf

__all__ = ["Result", "case_attrs", "case_of"]


def case_attrs(kind: str, case: dict) -> dict:
    """The dataset attributes of a result of ``kind`` and its case: ``result_kind``,
    ``case_toml`` (the full case, commented TOML) and ``case_hash`` (empty without a case)."""
    return {"result_kind": kind, "case_toml": case_mod.render_case(case) if case else "",
            "case_hash": case_mod.case_hash(case) if case else ""}


def case_of(ds) -> dict:
    """The validated case of a dataset's ``case_toml`` attribute ({} if it has none)."""
    text = ds.attrs.get("case_toml", "")
    return case_mod.loads_case(text, name="result") if text else {}


class Result:
    """The shared surface of the result types (module docstring). A subclass sets ``kind`` and
    defines ``to_dataset``, ``from_dataset`` and ``to_dataframe``; ``time``, ``names``, ``units``
    and ``case`` are its fields."""

    kind: ClassVar[str] = ""

    def index(self, name: str) -> int:
        """The row of output ``name``."""
        return self.names.index(name)

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_dataset` to ``path`` (netCDF-4, atomically); returns the path."""
        return atomic_save_netcdf(path, self.to_dataset())

    @classmethod
    def load(cls, path: str | os.PathLike):
        """The result saved at ``path`` (:meth:`save`, or a run's ``pem.nc`` / ``mc.nc``)."""
        import xarray as xr  # only where a netCDF file is read

        with xr.open_dataset(path, engine="h5netcdf") as ds:
            kind = ds.attrs.get("result_kind", cls.kind)
            if kind != cls.kind:
                raise ValueError(f"{os.fspath(path)}: holds a {kind} result, not a {cls.kind} result")
            return cls.from_dataset(ds.load())

"""Atomic output helpers.

Every result file that pemvbi writes goes through this module, so that a run
that fails or is interrupted never leaves a truncated file behind: the data are
written to a temporary file in the *same directory* as the target (hidden name
``.<name>.<random>.tmp``), flushed and fsync'ed, and then moved onto the target
with :func:`os.replace`, which is atomic on POSIX and Windows.  Either the old
file (or no file) or the complete new file is present, never a partial one.
On any error the temporary file is removed and the exception propagates.

The target's parent directory must exist (use :func:`ensure_dir`); the helpers
do not create directories, so a mistyped output path is an error rather than a
new directory.  New files get the usual permissions (0666 minus the umask).

CSV convention (:func:`write_csv`): one header row with the column names, then
one row per sample, comma-separated, numbers written with ``%.10g``; values in
SI units (the column name should say which quantity, e.g. ``t_s``).

Reading a result back as input (:func:`read_netcdf`): a file that is missing, truncated,
not netCDF-4, or of other content than the reader expects is the user's input failure, raised
as :class:`pem.case.CaseError` (one line naming the file).
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import BinaryIO, TypeVar

import numpy as np

from .case import CaseError

__all__ = ["ensure_dir", "atomic_write_bytes", "atomic_write_text", "atomic_save_npz",
           "atomic_save_netcdf", "read_netcdf", "write_csv"]

T = TypeVar("T")

CSV_FORMAT = "%.10g"


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def ensure_dir(path: str | os.PathLike) -> Path:
    """Create directory `path` (and its parents) if needed; return it as a Path.

    Raises NotADirectoryError if `path` exists and is not a directory.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise NotADirectoryError(f"{os.fspath(p)!r} exists and is not a directory")
    p.mkdir(parents=True, exist_ok=True)
    return p


@contextlib.contextmanager
def _replacing(path: str | os.PathLike):
    """Yield a temporary file name next to `path`; on success move it onto `path`, else delete it."""
    target = Path(path)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        yield tmp_name
        os.chmod(tmp_name, 0o666 & ~_UMASK)
        os.replace(tmp_name, target)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise


def _atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fileobj)`` on a temporary file next to `path`, then move it onto `path`."""
    with _replacing(path) as tmp_name:
        with open(tmp_name, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically; return the path."""
    data = bytes(data)
    return _atomic_write(path, lambda fh: fh.write(data))


def atomic_save_netcdf(path: str | os.PathLike, dataset) -> Path:
    """Write an xarray Dataset to netCDF-4 (h5netcdf engine) atomically; return the path.

    HDF5 writes through a file name (it reads back what it writes), so the temporary file is
    passed by name and renamed onto `path` when complete.
    """
    with _replacing(path) as tmp_name:
        dataset.to_netcdf(tmp_name, engine="h5netcdf")
    return Path(path)


def read_netcdf(source: str | os.PathLike | bytes, convert: Callable[[object], T], *,
                name: str | None = None) -> T:
    """Read a netCDF-4 file (h5netcdf engine) into memory and return ``convert(dataset)``, e.g.
    ``read_netcdf("pem.nc", PEMResult.from_dataset)``.

    Parameters
    ----------
    source
        The file's path, or its content (bytes).
    convert
        Turns the loaded :class:`xarray.Dataset` into the result.
    name
        The file as messages name it (default: the path; ``"netCDF data"`` for bytes).

    Returns
    -------
    What `convert` returns.

    Raises
    ------
    pem.case.CaseError
        One line naming the file, for what a damaged or foreign file gives: an OSError from
        opening or reading it (missing, truncated, not HDF5), and a KeyError (a variable or
        attribute missing) or ValueError (values of the wrong shape or kind) from reading it or
        from `convert`.  Any other exception propagates.
    """
    import xarray as xr  # a slow import: only the commands that read results back need it

    if isinstance(source, bytes):
        shown, target = name or "netCDF data", io.BytesIO(source)
    else:
        shown, target = name or repr(os.fspath(source)), source
    try:
        with xr.open_dataset(target, engine="h5netcdf") as ds:
            return convert(ds.load())
    except CaseError as exc:
        raise CaseError(f"{shown}: {exc}") from None
    except FileNotFoundError:
        raise CaseError(f"{shown}: file not found") from None
    except OSError as exc:
        reason = exc.strerror if exc.strerror and exc.filename is not None else str(exc)
        raise CaseError(f"{shown}: not a readable netCDF-4 file ({reason or type(exc).__name__})") from None
    except (KeyError, ValueError) as exc:
        reason = exc.args[0] if exc.args else type(exc).__name__
        raise CaseError(f"{shown}: not a result file of this kind ({reason})") from None


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write `text` to `path` atomically (UTF-8, newlines written as given); return the path."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_save_npz(path: str | os.PathLike, **arrays) -> Path:
    """Save `arrays` with :func:`numpy.savez` to exactly `path` (no suffix is added), atomically."""
    return _atomic_write(path, lambda fh: np.savez(fh, **arrays))


def write_csv(path: str | os.PathLike, columns: Mapping[str, np.ndarray]) -> Path:
    """Write equal-length 1-D columns to a CSV file atomically.

    A header row with the column names, then one row per index; real numbers as ``%.10g``,
    integers as integers, text columns as text (quoted where needed).
    Raises ValueError for no columns, unequal lengths, non-1-D or complex columns,
    or a column name containing a comma, quote or line break.
    """
    # a slow import, kept off the command line's start-up and error path
    import pandas as pd

    if not columns:
        raise ValueError("write_csv: no columns")
    names = list(columns)
    data = []
    for name in names:
        if not isinstance(name, str) or not name or any(c in name for c in ',"\r\n'):
            raise ValueError(f"write_csv: bad column name {name!r}")
        col = np.asarray(columns[name])
        if col.ndim != 1:
            raise ValueError(f"write_csv: column {name!r} has shape {col.shape}, expected 1-D")
        if np.iscomplexobj(col):
            raise ValueError(f"write_csv: column {name!r} is complex; write real and imaginary parts")
        if col.dtype.kind not in "iubOSU":
            col = col.astype(float)
        data.append(col)
    lengths = {len(c) for c in data}
    if len(lengths) != 1:
        raise ValueError("write_csv: columns of unequal lengths "
                         + ", ".join(f"{n}={len(c)}" for n, c in zip(names, data)))
    numeric = all(c.dtype.kind in "iuf" for c in data) and not any(
        c.dtype.kind == "f" and np.isnan(c).any() for c in data)
    if numeric:
        # numbers only: one C-level format per row (byte for byte what pandas writes, and faster)
        fmt = ",".join(CSV_FORMAT if c.dtype.kind == "f" else "%d" for c in data)
        rows = zip(*(c.tolist() for c in data))
        text = "\n".join([",".join(names)] + [fmt % row for row in rows]) + "\n"
    else:  # text, booleans or missing values: pandas' quoting and NaN handling
        frame = pd.DataFrame(dict(zip(names, data)), columns=names)
        text = frame.to_csv(index=False, float_format=CSV_FORMAT, lineterminator="\n")
    return atomic_write_text(path, text)

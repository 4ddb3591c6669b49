"""Run folders: one run at a time in a folder, and finished pieces reused only once verified.

A *run folder* is the ``--out`` directory of ``pemvbi mc``, ``pem``, ``report`` and ``sweep``.
Those four commands use this module, and only this module, for what follows.

Lock
----
:func:`locked` holds an exclusive :func:`fcntl.flock` on ``<folder>/.pemvbi.lock`` for the whole
run, and writes the holder into that file as one line of JSON (pid, host, command, start time).
A second run into the folder, or into a folder above or below it, fails at once with
:class:`FolderInUse`, a :class:`pem.case.CaseError` (the CLI's one-line ``pemvbi: error: ...``
naming the folder and the holder's pid, exit status 2), before it writes anything. The kernel releases a flock when its
holder ends, however it ends (SIGKILL too), so the lock of a dead process is simply taken; a
holder that ended without releasing the lock (which empties the file) left its line behind, and
the run that takes over names it on stderr. The lock's file descriptor is not inherited by
worker processes. flock coordinates the processes of one host; a folder on a network file system
shared by several hosts is not protected.

Stale temporary files
---------------------
The atomic writes of :mod:`pem.io` go through ``.<name>.<random>.tmp`` next to their target, and
a killed process leaves them behind. With the lock held (and no other run in a folder below),
:func:`locked` removes them from the folder and its subfolders, one line each on stderr.

Verified store
--------------
A finished piece of a run (a Monte Carlo batch, a PEM chunk, a speed's ``pem.nc`` or ``mc.nc``) is
written atomically, then *recorded*: ``<name>.sha256`` beside it, written atomically after the
file, holds one JSON object ``{"file", "bytes", "sha256", "key"}``. The writer of the file writes
its record, so workers that finish in any order share no file. ``key`` (:func:`key_of`) says what
the piece is: the digest of everything its content depends on (the case, the samples or grid
points, the settings, and the code: :func:`code_fingerprint`), so that no other run and no other code ever
reuses it.

A piece is reused (:func:`verified`, :func:`load_npz`) only when its record exists and names the
key asked for, and the file has the recorded size and sha256; the bytes hashed are the bytes then
parsed. Otherwise -- the file missing, no record (the writer was killed between the file and its
record), another key, the file truncated, a checksum mismatch, a file that does not parse -- the
piece is recomputed and the run says so in one line on stderr, e.g.
``pemvbi: batch 3 (DIR/batch_00003.npz): checksum mismatch, recomputing``. A piece with neither
file nor record is not finished, and is computed without a word.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import functools
import hashlib
import importlib.util
import io
import json
import os
import re
import socket
import sys
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import numba
import numpy as np
import scipy
import scipy.linalg  # noqa: F401 (loads scipy's BLAS, for code_fingerprint)
from threadpoolctl import threadpool_info
from tqdm.auto import tqdm

from .case import CaseError
from .io import atomic_save_netcdf, atomic_save_npz, atomic_write_text, ensure_dir

__all__ = ["LOCK_FILE", "RECORD_SUFFIX", "CODE_PACKAGES", "FolderInUse", "locked", "remove_stale_temporaries", "notice",
           "code_fingerprint", "key_of", "record", "save_npz", "save_netcdf", "verified", "load",
           "load_npz", "discard", "run_stored", "in_order"]

LOCK_FILE = ".pemvbi.lock"
RECORD_SUFFIX = ".sha256"

#: The temporary names of pem.io (tempfile.mkstemp: prefix ".<name>.", 8 random characters,
#: suffix ".tmp").
STALE_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")

#: How long a refused run waits for the holder to have written its line (it writes it right after
#: taking the lock), in seconds.
HOLDER_WAIT = 1.0


class FolderInUse(CaseError):
    """The run folder is locked by another run (a user error: exit status 2 on the command line)."""


def notice(message: str) -> None:
    """One line ``pemvbi: <message>`` on stderr, on a line of its own beside progress bars."""
    tqdm.write(f"pemvbi: {message}", file=sys.stderr)


# --------------------------------------------------------------------------- lock


def _holder_line(fd: int) -> dict | None:
    """The holder line of the lock file as a dict (``{"text": ...}`` if it is not JSON), None if
    the file is empty."""
    text = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
    if not text:
        return None
    try:
        holder = json.loads(text)
    except ValueError:
        return {"pid": "?", "text": text[:80]}
    return holder if isinstance(holder, dict) else {"pid": "?", "text": text[:80]}


def _describe(holder: dict | None) -> str:
    if holder is None:
        return "another process (pid not yet written)"
    if "text" in holder:
        return f"another process (lock file reads {holder['text']!r})"
    return (f"pid {holder.get('pid', '?')} on {holder.get('host', '?')} "
            f"(pemvbi {holder.get('command', '?')}, started {holder.get('started', '?')})")


#: The run folders (resolved) whose lock this process holds.
_HELD: set[Path] = set()


def _other_holder(folder: Path) -> str | None:
    """Who holds the lock of run folder `folder`, if another open file does (None if nobody, if
    this process does, or if `folder` has no lock file)."""
    if folder.resolve() in _HELD:
        return None
    try:
        fd = os.open(folder / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _describe(_holder_line(fd))
        return None
    finally:
        os.close(fd)  # closing releases a lock this probe took


def _nested_run(path: Path) -> tuple[Path, str] | None:
    """A run folder above or below `path` whose lock another run holds, and its holder."""
    below = (Path(d) for d, _, files in os.walk(path) if LOCK_FILE in files and Path(d) != path)
    for folder in (*path.resolve().parents, *below):
        holder = _other_holder(folder)
        if holder is not None:
            return folder, holder
    return None


def remove_stale_temporaries(folder) -> list[Path]:
    """Remove the temporary files of pem.io's atomic writes below `folder`, one line each on
    stderr; return the paths."""
    removed = []
    for dirpath, _, filenames in os.walk(folder):
        for name in sorted(filenames):
            if STALE_TEMPORARY.match(name):
                path = Path(dirpath) / name
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path)
                    notice(f"removed stale temporary file {path}")
    return removed


def _in_use(path: Path, holder: str, folder: Path | None = None) -> FolderInUse:
    where = path if folder is None else f"{path}: the run folder {folder}"
    return FolderInUse(f"{where} is in use by {holder}; wait for that run to end or choose another --out")


@contextlib.contextmanager
def locked(folder, command: str) -> Iterator[Path]:
    """Hold the lock of run folder `folder` (created if needed) for the ``with`` block.

    Raises :class:`FolderInUse`, writing nothing, if another run holds the lock of `folder` or of
    a run folder above or below it. Taking the lock, this writes the holder line (pid, host,
    ``command``, start time), names on stderr the holder that ended without releasing it, if any,
    and removes stale temporary files (:func:`remove_stale_temporaries`). Leaving the block
    empties the lock file and releases it. Yields the folder as a Path.
    """
    path = ensure_dir(folder)
    created = not (path / LOCK_FILE).exists()
    fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        waited = 0.0
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                # held: by a run (its holder line says so), or for a moment by another run's probe
                # (_other_holder) or by a run that has not written its line yet
                holder = _holder_line(fd)
                if holder is not None or waited >= HOLDER_WAIT:
                    raise _in_use(path, _describe(holder)) from None
                time.sleep(0.05)
                waited += 0.05
        _HELD.add(path.resolve())
        try:
            nested = _nested_run(path)  # with this folder held, so that two nested runs cannot both pass
            if nested is not None:
                if created:  # refused: nothing of this run stays behind
                    with contextlib.suppress(FileNotFoundError):
                        (path / LOCK_FILE).unlink()
                raise _in_use(path, nested[1], nested[0])
            left = _holder_line(fd)
            if left is not None:
                notice(f"{path}: taking over the lock of {_describe(left)}, which ended without releasing it")
            line = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                               "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds")})
            os.ftruncate(fd, 0)
            os.pwrite(fd, (line + "\n").encode(), 0)
            try:
                remove_stale_temporaries(path)
                yield path
            finally:
                os.ftruncate(fd, 0)
        finally:
            _HELD.discard(path.resolve())
    finally:
        os.close(fd)  # releases the lock


# --------------------------------------------------------------------------- verified store


#: The packages whose sources compute the pieces (:func:`code_fingerprint`).
CODE_PACKAGES = ("pem", "montecarlo")


@functools.cache
def code_fingerprint() -> str:
    """sha256 of the Python sources of :data:`CODE_PACKAGES` (names and contents, sorted) and of
    the numerical environment (numpy, scipy and numba versions; the BLAS library, its version and
    the kernel it runs on this CPU): part of every key, so that a piece written by other code,
    or rounded by other libraries or another CPU's kernels, is not reused."""
    h = hashlib.sha256()
    for package in CODE_PACKAGES:
        spec = importlib.util.find_spec(package)
        for root in spec.submodule_search_locations:
            for path in sorted(Path(root).rglob("*.py")):
                h.update(f"{package}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(path.read_bytes())
                h.update(b"\0")
    # numpy's and scipy's (scipy.linalg, imported above, has loaded its own)
    blas = sorted({(i.get("internal_api"), i.get("version"), i.get("architecture"))
                   for i in threadpool_info() if i.get("user_api") == "blas"}, key=str)
    h.update(json.dumps([np.__version__, scipy.__version__, numba.__version__, blas]).encode())
    return h.hexdigest()


def key_of(*parts) -> str:
    """The key of a piece: sha256 (hex) of ``parts`` (numbers, strings, lists, mappings) as
    canonical JSON and of :func:`code_fingerprint`."""
    text = json.dumps([parts, code_fingerprint()], sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _record_path(path: Path) -> Path:
    return path.with_name(path.name + RECORD_SUFFIX)


def record(path, key: str) -> Path:
    """Write the record of the finished file `path` (its size and sha256 as it is now, and
    `key`) atomically beside it; return the record's path."""
    path = Path(path)
    with open(path, "rb") as fh:
        digest = hashlib.file_digest(fh, "sha256").hexdigest()
        size = os.fstat(fh.fileno()).st_size
    rec = _record_path(path)
    atomic_write_text(rec, json.dumps({"file": path.name, "bytes": size, "sha256": digest, "key": key}) + "\n")
    return rec


def save_npz(path, arrays: Mapping, key: str) -> Path:
    """Save a dict of arrays and scalars to `path` (npz, atomic), then its record."""
    atomic_save_npz(path, **arrays)
    record(path, key)
    return Path(path)


def save_netcdf(path, dataset, key: str) -> Path:
    """Write an xarray Dataset to `path` (netCDF-4, atomic), then its record."""
    atomic_save_netcdf(path, dataset)
    record(path, key)
    return Path(path)


def _damage(path: Path, key: str) -> tuple[bytes | None, str | None]:
    """(the verified bytes, None), or (None, why not); (None, None) if nothing is there."""
    rec_path = _record_path(path)
    if not rec_path.exists():
        return None, ("no checksum recorded" if path.exists() else None)
    try:
        rec = json.loads(rec_path.read_text(encoding="utf-8"))
        size, digest, rec_key = int(rec["bytes"]), str(rec["sha256"]), rec["key"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, "checksum record unreadable"
    if rec_key != key:
        return None, "recorded for another run or other code"
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None, "file missing"
    if len(data) < size:
        return None, f"truncated ({len(data)} of {size} bytes)"
    if len(data) != size:
        return None, f"{len(data)} bytes, recorded {size}"
    if hashlib.sha256(data).hexdigest() != digest:
        return None, "checksum mismatch"
    return data, None


def verified(path, key: str, what: str) -> bytes | None:
    """The bytes of `path` if its record names `key` and matches it, else None; a piece that is
    there but not usable (see the module docstring) is named on stderr as recomputed."""
    path = Path(path)
    data, why = _damage(path, key)
    if why is not None:
        notice(f"{what} ({path}): {why}, recomputing")
    return data


def load(path, key: str, what: str, parse: Callable[[bytes], object]):
    """``parse(bytes)`` of the verified file (:func:`verified`), or None; a file that does not
    parse (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) is named on stderr as
    recomputed."""
    data = verified(path, key, what)
    if data is None:
        return None
    try:
        return parse(data)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        notice(f"{what} ({path}): unreadable ({type(exc).__name__}: {' '.join(str(exc).split())}), recomputing")
        return None


def _parse_npz(data: bytes) -> dict:
    out = {}
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        for name in z.files:
            value = z[name]
            out[name] = value.item() if value.ndim == 0 else value
    return out


def load_npz(path, key: str, what: str) -> dict | None:
    """The dict saved by :func:`save_npz` (0-d arrays back as Python scalars) if verified, else
    None (:func:`load`)."""
    return load(path, key, what, _parse_npz)


def discard(path) -> None:
    """Remove the record of `path`, then the file (either may be absent)."""
    path = Path(path)
    for p in (_record_path(path), path):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def run_stored(index, path, key: str, fn: Callable, *args):
    """``(index, fn(*args))``; the result (a dict of arrays and scalars) saved to `path` with its
    record first, unless `path` is None. A task of :func:`pem.parallel.run_tasks`."""
    res = fn(*args)
    if path is not None:
        save_npz(path, res, key)
    return index, res


def in_order(loaded: Mapping, results, n: int, what: str) -> list:
    """The results of pieces 0 .. n-1, from the pieces read back (``{index: result}``) and the
    ``(index, result)`` pairs of :func:`run_stored`; ValueError naming the missing pieces."""
    parts = dict(loaded)
    parts.update(results)
    missing = [i for i in range(n) if i not in parts]
    if missing:
        raise ValueError(f"{what} {missing} have no result")
    return [parts[i] for i in range(n)]

r"""A bridge from a modal file: frequencies, damping and mode shapes at stations along the track.

The file is netCDF-4 (written and read with xarray, engine h5netcdf). It holds what the coupled
system reads from a bridge (:class:`pem.bridge.ModalBridge`), in SI units:

=================  ================  ==============  ===============================================
variable           dimensions        units           meaning
=================  ================  ==============  ===============================================
``frequency``      mode              Hz              natural frequencies f_i, > 0, ascending (equal for
                                                     degenerate modes)
``damping_ratio``  mode              1               modal damping ratios 0 <= zeta_i < 1
``x``              station           m               stations along the track, the deck's ends first
                                                     and last
``piece``          station           1               deck piece (girder) of each station: 0, 1, ...
                                                     in order; a piece has >= 2 stations
``uz``, ``uy``     mode, station     m kg-1/2        vertical and lateral displacement of the section
                                                     centre, unit modal mass (phi^T M phi = 1)
``rx``             mode, station     rad kg-1/2      rotation about the track axis (torsion)
``ry``, ``rz``     mode, station     rad kg-1/2      optional: bending rotations, ry = -duz/dx,
                                                     rz = duy/dx; estimated from uz, uy when absent
``ux``             mode, station     m kg-1/2        optional: longitudinal displacement
``uy_rail``        mode, station     m kg-1/2        optional: lateral displacement at the rail top,
                                                     where it is not uy - h rx (a model with its own
                                                     rail nodes); it replaces uy - h rx at the
                                                     stations, the difference linear between them
``bearings``       span, end         m               x of the two bearings of each span (end = 2)
``description``    mode              --              optional: each mode in words
``mode_class``     mode              --              optional: span_vertical, span_lateral,
                                                     span_torsion, span_axial, pier or mixed
=================  ================  ==============  ===============================================

Global attributes: ``format = "pemvbi-bridge-modes"``, ``format_version = 1``, ``name``,
``source`` and ``source_hash`` (what the modes were computed from, and its hash), and
``content_hash``, the SHA-256 of the variables above (:func:`content_hash`), by which a damaged
file is refused.

Between stations the shapes follow the deck line of :mod:`pem.deck_line`: cubic Hermite within a
piece, linear across a joint from one piece's last station to the next piece's first, where a
wheel load steps from one deck onto the next; zero outside the first and last station. Without
``ry`` and ``rz`` the slopes at the stations are the second-order finite differences of uz and uy
within each piece (:func:`numpy.gradient`). The track's position on the section, its
eccentricity e and rail-top height h, is the case's (``track.eccentricity``, ``track.height``):
w_t = uz + e rx, v_t = uy - h rx.

Modal damping is c_i = 2 zeta_i omega_i (1/s, unit modal mass), omega_i = 2 pi f_i.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..bridge import ModalQuantities
from ..bridge_fe import CLASSES, DOMINANCE
from ..case import CaseError
from ..deck_line import COMPONENTS, DeckLine
from ..io import atomic_save_netcdf, read_netcdf

__all__ = ["FORMAT", "FORMAT_VERSION", "UNITS", "ModalFileBridge", "content_hash", "modal_dataset", "dataset_of_arrays",
           "write_modal_file", "read_modal_file", "bridge_from_dataset"]

FORMAT = "pemvbi-bridge-modes"
FORMAT_VERSION = 1

#: Units of each numeric variable, as the file must spell them.
UNITS = {"frequency": "Hz", "damping_ratio": "1", "x": "m", "piece": "1", "bearings": "m",
         **{c: ("m kg-1/2" if c.startswith("u") else "rad kg-1/2") for c in COMPONENTS}, "uy_rail": "m kg-1/2"}
#: Variables that must be present.
REQUIRED = ("frequency", "damping_ratio", "x", "piece", "uz", "uy", "rx", "bearings")
#: Names of the mode classes (the built-in bridge's strain-energy classes, then "mixed").
MODE_CLASSES = tuple(CLASSES) + ("mixed",)


@dataclass(frozen=True, eq=False)
class ModalFileBridge(ModalQuantities):
    """A :class:`pem.bridge.ModalBridge` from a modal file (module docstring).

    ``frequencies_hz`` (Hz) and ``damping`` (c_i = 2 zeta_i omega_i, 1/s) per mode, ``deck`` the
    deck line through the stations, ``bearings`` (n_spans, 2) the bearings' x (m),
    ``eccentricity`` and ``track_height`` the track's position on the section (m).
    """

    name: str
    frequencies_hz: np.ndarray
    damping: np.ndarray
    deck: DeckLine
    bearings_x: np.ndarray
    eccentricity: float
    track_height: float
    descriptions: tuple[str, ...]
    mode_classes: tuple[str, ...]
    source: str = ""
    source_hash: str = ""
    content_hash: str = field(default="", repr=False)

    @property
    def n_spans(self) -> int:
        return len(self.bearings_x)

    @property
    def deck_start(self) -> float:
        return self.deck.deck_start

    @property
    def deck_end(self) -> float:
        return self.deck.deck_end

    def track_shapes(self, x) -> np.ndarray:
        """(3, len(x), n_modes): uz + e rx at the track centre, uy - h rx at the rail top (or
        the file's ``uy_rail``), rx."""
        return self.deck.track_shapes(x, self.eccentricity, self.track_height)

    def section_shapes(self, x) -> np.ndarray:
        """(6, len(x), n_modes): ux, uy, uz, rx, ry, rz of the section centre at positions x."""
        return self.deck.section_shapes(x)

    def midspan(self, span: int) -> float:
        """x of mid-span of ``span`` (1-based): halfway between its bearings, m."""
        if not 1 <= int(span) <= self.n_spans:
            raise ValueError(f"span must be in 1..{self.n_spans}")
        return float(self.bearings_x[int(span) - 1].mean())

    def bearings(self) -> np.ndarray:
        """x of all bearings, ascending (2 per span)."""
        return np.sort(self.bearings_x.ravel())

    def below(self, cutoff_hz: float) -> "ModalFileBridge":
        """The bridge of the modes below ``cutoff_hz`` (Hz) only."""
        keep = self.frequencies_hz < cutoff_hz
        if keep.all():
            return self
        f, c = self.frequencies_hz[keep], self.damping[keep]
        for arr in (f, c):
            arr.flags.writeable = False
        pick = np.flatnonzero(keep)
        return replace(self, frequencies_hz=f, damping=c, deck=self.deck.select(keep),
                       descriptions=tuple(self.descriptions[i] for i in pick),
                       mode_classes=tuple(self.mode_classes[i] for i in pick))

    def modes_of_class(self, cls: str) -> np.ndarray:
        """Indices of the modes of class ``cls`` (the file's ``mode_class``)."""
        return np.array([i for i, c in enumerate(self.mode_classes) if c == cls], dtype=int)


def content_hash(ds) -> str:
    """SHA-256 (hex) of a modal dataset's variables: each variable of :data:`UNITS`,
    ``description`` and ``mode_class`` present, in sorted order, as its name, shape and values
    (float64 little-endian, or UTF-8 text)."""
    h = hashlib.sha256()
    for name in sorted(set(UNITS) | {"description", "mode_class"}):
        if name not in ds.variables:
            continue
        v = ds[name].values
        h.update(name.encode() + repr(v.shape).encode())
        if v.dtype.kind in "OUS":
            h.update("\x1f".join(str(s) for s in v.ravel()).encode("utf-8"))
        else:
            h.update(np.ascontiguousarray(v, dtype="<f8").tobytes())
    return h.hexdigest()


def modal_dataset(bridge, *, name: str, source: str = "", source_hash: str = ""):
    """The modal file's dataset (module docstring) of a bridge with a deck line: the built-in
    :class:`pem.bridge.BridgeModes` (its FE deck nodes as the stations, all six components, its
    strain-energy classes) or a :class:`ModalFileBridge`."""
    deck = bridge.deck
    return dataset_of_arrays(
        frequency=bridge.frequencies_hz, damping_ratio=bridge.damping_ratios, x=deck.x, piece=deck.piece,
        shapes=deck.shapes, bearings=np.asarray(bridge.bearings(), float).reshape(-1, 2),
        descriptions=bridge.descriptions, mode_classes=_classes(bridge), name=name, source=source,
        source_hash=source_hash, rail=deck.rail)


def dataset_of_arrays(*, frequency, damping_ratio, x, piece, shapes, bearings, descriptions=None,
                      mode_classes=None, name: str, source: str = "", source_hash: str = "", rail=None):
    """The modal file's dataset from arrays: ``frequency`` and ``damping_ratio`` (n_modes,),
    ``x`` and ``piece`` (n_stations,), ``shapes`` (n_stations, 6, n_modes) with the components
    ux, uy, uz, rx, ry, rz, ``bearings`` (n_spans, 2), optional ``descriptions`` and
    ``mode_classes`` (n_modes,), optional ``rail`` (n_stations, n_modes), the rail-top lateral
    ``uy_rail``; the attributes; with its content hash."""
    import xarray as xr  # a slow import, kept off the command line's start-up and error path

    shapes = np.asarray(shapes, float)
    data = {
        "frequency": ("mode", np.asarray(frequency, float)),
        "damping_ratio": ("mode", np.asarray(damping_ratio, float)),
        "x": ("station", np.asarray(x, float)),
        "piece": ("station", np.asarray(piece, np.int64)),
        "bearings": (("span", "end"), np.asarray(bearings, float)),
        **{c: (("mode", "station"), shapes[:, k, :].T) for k, c in enumerate(COMPONENTS)},
    }
    if rail is not None:
        data["uy_rail"] = (("mode", "station"), np.asarray(rail, float).T)
    if descriptions is not None:
        data["description"] = ("mode", np.array(list(descriptions), dtype=object))
    if mode_classes is not None:
        data["mode_class"] = ("mode", np.array(list(mode_classes), dtype=object))
    ds = xr.Dataset(data)
    for k, unit in UNITS.items():
        if k in ds.variables:
            ds[k].attrs["units"] = unit
    ds.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, name=str(name), source=str(source),
                    source_hash=str(source_hash))
    ds.attrs["content_hash"] = content_hash(ds)
    return ds


def _classes(bridge) -> list[str]:
    if hasattr(bridge, "mode_classes"):
        return list(bridge.mode_classes)
    fr = bridge.energy_fractions
    j = fr.argmax(axis=1)
    return [CLASSES[k] if fr[i, k] > DOMINANCE else "mixed" for i, k in enumerate(j)]


def write_modal_file(path: str | os.PathLike, bridge, *, name: str, source: str = "",
                     source_hash: str = "") -> Path:
    """Write ``bridge``'s modal file (:func:`modal_dataset`) to ``path`` atomically; returns the
    path."""
    return atomic_save_netcdf(path, modal_dataset(bridge, name=name, source=source, source_hash=source_hash))


def read_modal_file(path: str | os.PathLike, *, eccentricity: float, track_height: float) -> ModalFileBridge:
    """The bridge of the modal file at ``path`` (:func:`bridge_from_dataset`).

    Raises
    ------
    pem.case.CaseError
        One line naming the file and what is wrong with it: missing, not netCDF, a variable
        missing or of other dimensions or units, values not finite, frequencies decreasing,
        damping ratios outside [0, 1), stations out of order, bearings off the deck, a content
        hash that does not match.
    """
    return read_netcdf(path, lambda ds: bridge_from_dataset(ds, eccentricity=eccentricity,
                                                            track_height=track_height))


def _fail(message: str):
    raise CaseError(message)


def bridge_from_dataset(ds, *, eccentricity: float, track_height: float) -> ModalFileBridge:
    """A :class:`ModalFileBridge` from a modal dataset, checked (see :func:`read_modal_file`)."""
    if ds.attrs.get("format") != FORMAT:
        _fail(f"attribute format = {ds.attrs.get('format')!r}: must be {FORMAT!r}")
    version = ds.attrs.get("format_version")
    if not (isinstance(version, (int, np.integer)) and int(version) == FORMAT_VERSION):
        shown = version.item() if isinstance(version, np.generic) else version
        _fail(f"attribute format_version = {shown!r}: must be the integer {FORMAT_VERSION}")
    missing = [v for v in REQUIRED if v not in ds.variables]
    if missing:
        _fail(f"variable {missing[0]} missing: a modal file has {', '.join(REQUIRED)}")
    dims = {"frequency": ("mode",), "damping_ratio": ("mode",), "x": ("station",), "piece": ("station",),
            "bearings": ("span", "end"), **{c: ("mode", "station") for c in COMPONENTS},
            "uy_rail": ("mode", "station"), "description": ("mode",), "mode_class": ("mode",)}
    for name, want in dims.items():
        if name not in ds.variables:
            continue
        if tuple(ds[name].dims) != want:
            _fail(f"variable {name} has dimensions {tuple(ds[name].dims)}: must be {want}")
        if name in UNITS and ds[name].attrs.get("units") != UNITS[name]:
            _fail(f"variable {name} in units {ds[name].attrs.get('units')!r}: must be {UNITS[name]!r}")
        if name in UNITS and not np.all(np.isfinite(np.asarray(ds[name].values, float))):
            _fail(f"variable {name} has values that are not finite (NaN or infinite)")
    if ds.sizes["end"] != 2:
        _fail(f"dimension end has size {ds.sizes['end']}: must be 2 (the two bearings of a span)")
    f = np.asarray(ds["frequency"].values, float)
    if f.size == 0:
        _fail("dimension mode has size 0: a bridge needs at least one mode")
    if f[0] <= 0 or np.any(np.diff(f) < 0):
        _fail("variable frequency: must be > 0 and ascending (equal only for degenerate modes)")
    zeta = np.asarray(ds["damping_ratio"].values, float)
    if np.any((zeta < 0) | (zeta >= 1)):
        k = int(np.flatnonzero((zeta < 0) | (zeta >= 1))[0])
        _fail(f"variable damping_ratio = {zeta[k]:g} at mode {k}: must be in [0, 1)")
    x = np.asarray(ds["x"].values, float)
    piece = np.asarray(ds["piece"].values)
    if x.size < 2:
        _fail(f"dimension station has size {x.size}: a deck needs at least 2 stations")
    if not np.array_equal(piece, np.round(piece)) or piece[0] != 0 or np.any(np.diff(piece) < 0) \
            or np.any(np.diff(piece) > 1):
        _fail("variable piece: must be integers 0, 1, ... in order along the stations")
    piece = piece.astype(int)
    counts = np.bincount(piece)
    if np.any(counts < 2):
        _fail(f"variable piece: piece {int(np.flatnonzero(counts < 2)[0])} has fewer than 2 stations")
    same = piece[1:] == piece[:-1]
    dx = np.diff(x)
    if np.any(dx[same] <= 0) or np.any(dx[~same] < 0):
        _fail("variable x: stations must increase within a piece and not decrease from one piece to the next")
    bearings = np.asarray(ds["bearings"].values, float)
    if bearings.shape[0] == 0 or np.any(bearings[:, 1] <= bearings[:, 0]) \
            or np.any(bearings < x[0]) or np.any(bearings > x[-1]) \
            or np.any(bearings[1:, 0] < bearings[:-1, 1]):
        _fail(f"variable bearings: each span's two bearings must lie on the deck [{x[0]:g}, {x[-1]:g}] m, "
              "the second after the first, each span after the one before")
    stored = ds.attrs.get("content_hash")
    if stored != content_hash(ds):
        _fail("attribute content_hash does not match the variables: the file is damaged or was changed "
              "without its hash")
    shapes = np.zeros((len(x), 6, len(f)))
    for k, c in enumerate(COMPONENTS):
        if c in ds.variables:
            shapes[:, k, :] = np.asarray(ds[c].values, float).T
    for c, u, sign in (("ry", "uz", -1.0), ("rz", "uy", 1.0)):
        if c not in ds.variables:
            shapes[:, COMPONENTS.index(c), :] = sign * _slopes(x, piece, shapes[:, COMPONENTS.index(u), :])
    rail = np.asarray(ds["uy_rail"].values, float).T if "uy_rail" in ds.variables else None
    names = ("description", "mode_class")
    desc, cls = (tuple(str(s) for s in ds[n].values) if n in ds.variables else None for n in names)
    if cls is not None and not set(cls) <= set(MODE_CLASSES):
        _fail(f"variable mode_class: {sorted(set(cls) - set(MODE_CLASSES))[0]!r} is not one of "
              f"{', '.join(MODE_CLASSES)}")
    w = 2.0 * math.pi * f
    for arr in (f, bearings):
        arr.flags.writeable = False
    damping = 2.0 * zeta * w
    damping.flags.writeable = False
    return ModalFileBridge(
        name=str(ds.attrs.get("name", "")), frequencies_hz=f, damping=damping,
        deck=DeckLine.from_stations(x, piece, shapes, rail), bearings_x=bearings,
        eccentricity=float(eccentricity), track_height=float(track_height),
        descriptions=desc or tuple(f"mode {i + 1}" for i in range(len(f))),
        mode_classes=cls or ("mixed",) * len(f), source=str(ds.attrs.get("source", "")),
        source_hash=str(ds.attrs.get("source_hash", "")), content_hash=str(stored))


def _slopes(x: np.ndarray, piece: np.ndarray, u: np.ndarray) -> np.ndarray:
    """du/dx at the stations (station, mode), by second-order differences within each piece."""
    out = np.empty_like(u)
    for k in range(int(piece.max()) + 1):
        i = piece == k
        out[i] = np.gradient(u[i], x[i], axis=0, edge_order=2 if i.sum() >= 3 else 1)
    return out

"""Track-irregularity spectra and the shared spatial-frequency grid.

TB/T 3352-2014 (PSD of ballastless track irregularities of high-speed railway), as used by
Zhang et al. (2021), Eq. (28) and Tables 4-5: one-sided power-law segments

    S(n) = A / n^k,     n the spatial frequency (cycles/m),

in mm^2/(1/m) in the standard; here in SI, m^2/(1/m) (A * 1e-6). Two values of the paper's
Table 4 are transposed (docs/paper_corrections.md, section 1): profile segment 2 has
k = 1.9271 and alignment segment 3 has A = 756.33e-6; with them every spectrum is continuous at its breakpoints (Table 5).
The gauge spectrum of the same standard is included for completeness (the model does not use it).

Directions and the model's irregularity types (:mod:`pem.system`, contact order [z, rx, y]):

* ``profile`` -- vertical irregularity delta (m), contact component 0;
* ``cross_level`` -- height difference c of the two rails (m); the roll irregularity is
  beta = c / g0 with g0 the contact-point spacing, S_beta = S_c / g0^2 (rad^2/(1/m)); component 1;
* ``alignment`` -- lateral irregularity eps (m), component 2.

Conventions (docs/paper_corrections.md, section 2): sigma^2 = integral S(n) dn; temporal
frequency f = V n (Hz), omega = 2 pi V n; a grid of points n_k with weights dn_k integrates sigma^2 = sum S(n_k) dn_k.

:class:`FrequencyGrid` is the one grid that the PEM and the Monte Carlo generator share, so that
on it their ensemble variances agree exactly and MC-vs-PEM differences are pure sampling error.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .case import CaseError, format_value

__all__ = [
    "PowerLawSpectrum",
    "TabulatedSpectrum",
    "TBT3352",
    "FrequencyGrid",
    "IRREGULARITY_TYPES",
    "CONTACT_COMPONENT",
    "track_spectra",
    "frequency_grid",
    "loglinear_coordinate",
]

#: The three irregularity types of the model, in the order of the PEM's columns.
IRREGULARITY_TYPES = ("profile", "cross_level", "alignment")
#: Contact component (of [z, rx, y_rail]) that each type excites.
CONTACT_COMPONENT = {"profile": 0, "cross_level": 1, "alignment": 2}


@dataclass(frozen=True)
class PowerLawSpectrum:
    """Piecewise power law S(n) = A_i / n^k_i for n in segment i (SI: m^2/(1/m)).

    ``breaks`` are the segment boundaries (cycles/m), ascending, len(A) - 1 of them; the first and
    last segments extend to 0 and infinity.
    """

    A: tuple[float, ...]
    k: tuple[float, ...]
    breaks: tuple[float, ...]
    name: str = ""

    def __call__(self, n) -> np.ndarray:
        n = np.asarray(n, dtype=float)
        seg = np.searchsorted(np.asarray(self.breaks), n, side="right")
        return np.asarray(self.A)[seg] / n ** np.asarray(self.k)[seg]

    def variance(self, n_min: float, n_max: float) -> float:
        """Exact integral of S over [n_min, n_max] (m^2)."""
        edges = [n_min] + [b for b in self.breaks if n_min < b < n_max] + [n_max]
        total = 0.0
        for lo, hi in zip(edges[:-1], edges[1:]):
            i = int(np.searchsorted(np.asarray(self.breaks), 0.5 * (lo + hi), side="right"))
            A, k = self.A[i], self.k[i]
            total += A * (np.log(hi / lo) if k == 1.0 else (hi ** (1 - k) - lo ** (1 - k)) / (1 - k))
        return float(total)


@dataclass(frozen=True)
class TabulatedSpectrum:
    """A user spectrum from a table of (n, S(n)), interpolated linearly in log-log (SI units)."""

    n: np.ndarray
    S: np.ndarray
    name: str = ""

    def __call__(self, n) -> np.ndarray:
        n = np.asarray(n, dtype=float)
        if np.any(n < self.n[0] * (1 - 1e-12)) or np.any(n > self.n[-1] * (1 + 1e-12)):
            raise ValueError(f"{self.name}: spatial frequency outside the table "
                             f"[{self.n[0]:g}, {self.n[-1]:g}] 1/m")
        return np.exp(np.interp(np.log(n), np.log(self.n), np.log(self.S)))

    @classmethod
    def from_csv(cls, path, name: str = "", label: str | None = None) -> "TabulatedSpectrum":
        """Read a CSV table: a header row (the two column names), then rows ``n, S``, n the spatial
        frequency (1/m) > 0, strictly increasing, and S(n) (m^2/(1/m), SI) > 0, both finite; at
        least two rows.  Blank lines and lines starting with ``#`` are skipped.

        A file that breaks any of this raises :class:`pem.case.CaseError`, one line starting with
        `label` (default: the path), naming the line and column and what is allowed.
        """
        path = Path(path)
        where = label or repr(str(path))
        try:
            with path.open(newline="", encoding="utf-8") as fh:
                rows = list(_csv_rows(fh))
        except OSError as exc:
            raise CaseError(f"{where}: cannot read: {exc.strerror or exc}") from None
        except UnicodeDecodeError as exc:
            raise CaseError(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except csv.Error as exc:
            raise CaseError(f"{where}: not a CSV table ({exc})") from None
        expected = f"2 columns: {_PSD_COLUMNS[0]}, {_PSD_COLUMNS[1]}"
        if not rows:
            raise CaseError(f"{where}: empty file; expected a header row and at least two rows of {expected}")
        line, header = rows[0]
        if len(header) != 2 or all(_is_number(v) for v in header):
            raise CaseError(f"{where}: line {line}: {_fields(header)}; expected a header row of the names "
                            f"of the {expected}")
        data = np.empty((len(rows) - 1, 2))
        for i, (line, row) in enumerate(rows[1:]):
            if len(row) != 2:
                raise CaseError(f"{where}: line {line}: {_fields(row)}; expected {expected}")
            for j, text in enumerate(row):
                column = f"line {line}, column {j + 1} ({_PSD_COLUMNS[j]})"
                try:
                    value = float(text)
                except ValueError:
                    raise CaseError(f"{where}: {column}: {text.strip()!r} is not a number") from None
                if not (np.isfinite(value) and value > 0):
                    raise CaseError(f"{where}: {column}: {text.strip()}: must be a finite number > 0")
                data[i, j] = value
            if i and not data[i, 0] > data[i - 1, 0]:
                what = "repeats" if data[i, 0] == data[i - 1, 0] else "is below"
                raise CaseError(f"{where}: line {line}, column 1 ({_PSD_COLUMNS[0]}): {row[0].strip()} "
                                f"{what} n = {data[i - 1, 0]:g} of the row before; n must increase "
                                f"strictly (sorted, no duplicates)")
        if len(data) < 2:
            raise CaseError(f"{where}: {len(data)} row{'s' if len(data) != 1 else ''} of data; at least 2 rows "
                            f"of {expected} needed")
        return cls(data[:, 0], data[:, 1], name or path.stem)


#: The columns of a PSD table, with their units.
_PSD_COLUMNS = ("n (1/m)", "S (m^2/(1/m))")


def _csv_rows(fh):
    """(line number, fields) of each CSV row that is neither blank nor a ``#`` comment."""
    reader = csv.reader(fh)
    for row in reader:
        if row and any(v.strip() for v in row) and not row[0].lstrip().startswith("#"):
            yield reader.line_num, row


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _fields(row) -> str:
    return f"{len(row)} column{'s' if len(row) != 1 else ''} ({', '.join(v.strip() for v in row)[:60]})"


def _mm(values):
    return tuple(v * 1e-6 for v in values)  # mm^2 -> m^2


#: TB/T 3352-2014 mean spectra (SI), with the corrections of docs/paper_corrections.md, section 1.
TBT3352 = {
    "profile": PowerLawSpectrum(_mm((1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4)),
                                (3.3891, 1.9271, 1.3643, 3.4516), (0.0187, 0.0474, 0.1533),
                                "TB/T 3352-2014 profile"),
    "alignment": PowerLawSpectrum(_mm((3.9513e-3, 1.1047e-2, 7.5633e-4)),
                                  (1.8670, 1.5354, 2.8171), (0.0450, 0.1234),
                                  "TB/T 3352-2014 alignment"),
    "cross_level": PowerLawSpectrum(_mm((3.6148e-3, 4.3685e-2, 4.5867e-3)),
                                    (1.7278, 1.0461, 2.0939), (0.0258, 0.1163),
                                    "TB/T 3352-2014 cross-level"),
    "gauge": PowerLawSpectrum(_mm((5.4978e-2, 5.0701e-3, 1.8778e-4)),
                              (0.8282, 1.9037, 4.5948), (0.1090, 0.2938),
                              "TB/T 3352-2014 gauge"),
}


def loglinear_coordinate(knee: float):
    """The coordinate u(n) of the log-linear grid and its inverse: u = ln n below the knee n_c,
    u = ln n_c + (n - n_c) / n_c above (continuous, with continuous slope 1/n)."""
    lk = np.log(knee)

    def u(n):
        n = np.asarray(n, float)
        return np.where(n <= knee, np.log(np.minimum(n, knee)), lk + (n - knee) / knee)

    def inv(v):
        v = np.asarray(v, float)
        return np.where(v <= lk, np.exp(np.minimum(v, lk)), knee * (1.0 + v - lk))

    return u, inv


SPACINGS = ("log", "uniform", "loglinear")


@dataclass(frozen=True)
class FrequencyGrid:
    """Spatial-frequency points n_k (cycles/m) with integration weights dn_k (1/m).

    The band [n_min, n_max] is cut into ``len(n)`` cells, equal in log n (``"log"``), in n
    (``"uniform"``), or in the log-linear coordinate u(n) = ln n below the knee n_c and
    ln n_c + (n - n_c)/n_c above it (``"loglinear"``: log cells at long wavelengths, equal cells
    of width n_c du at short ones); n_k is the cell's midpoint in that coordinate (geometric for
    log) and dn_k its width, so that sum dn_k = n_max - n_min and sum S(n_k) dn_k is the
    midpoint rule for sigma^2.

    Why log-linear: at short wavelengths the integrand |y~(n, t)|^2 S(n) of the bridge's
    accelerations oscillates in n on a scale of about 0.01 1/m on the paper case (the
    contributions of the wheelsets on the bridge interfere), a scale fixed in n, where a log
    grid's cells (dn = 0.011 n at 400 points) are too wide; at long wavelengths the car-body
    resonances need cells narrow in log n. The measured convergence is in docs/performance.md.
    """

    n: np.ndarray
    dn: np.ndarray
    spacing: str
    knee: float | None = None

    @classmethod
    def make(cls, n_min: float, n_max: float, n_points: int, spacing: str = "log",
             knee: float | None = None) -> "FrequencyGrid":
        """Grid of ``n_points`` cells over [n_min, n_max] (1/m); ``knee`` (1/m, inside the band)
        is n_c of the log-linear spacing."""
        if not 0 < n_min < n_max:
            raise ValueError(f"band [{n_min}, {n_max}]: need 0 < n_min < n_max (1/m)")
        if n_points < 1:
            raise ValueError(f"n_points = {n_points}: must be >= 1")
        if spacing == "log":
            edges = np.geomspace(n_min, n_max, n_points + 1)
            n = np.sqrt(edges[:-1] * edges[1:])
        elif spacing == "uniform":
            edges = np.linspace(n_min, n_max, n_points + 1)
            n = 0.5 * (edges[:-1] + edges[1:])
        elif spacing == "loglinear":
            if knee is None or not n_min < knee < n_max:
                raise ValueError(f"knee = {knee}: the log-linear spacing needs n_min < knee < n_max (1/m)")
            u, inv = loglinear_coordinate(float(knee))
            ue = np.linspace(u(n_min), u(n_max), n_points + 1)
            edges = inv(ue)
            edges[0], edges[-1] = n_min, n_max
            n = inv(0.5 * (ue[:-1] + ue[1:]))
        else:
            raise ValueError(f"spacing = {spacing!r}: must be one of {', '.join(map(repr, SPACINGS))}")
        return cls(n, np.diff(edges), spacing, None if spacing != "loglinear" else float(knee))

    def __len__(self) -> int:
        return len(self.n)

    def variance(self, spectrum) -> float:
        """sigma^2 = sum S(n_k) dn_k."""
        return float(np.sum(spectrum(self.n) * self.dn))

    def refined(self, factor: int) -> "FrequencyGrid":
        """The same band with ``factor`` times as many cells (for convergence studies)."""
        lo, hi = self.band
        return FrequencyGrid.make(lo, hi, factor * len(self), self.spacing, self.knee)

    @property
    def band(self) -> tuple[float, float]:
        """(n_min, n_max) of the grid's cells, 1/m."""
        return (self._lo, self._hi)

    def __post_init__(self):
        n, dn = np.asarray(self.n, float), np.asarray(self.dn, float)
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "dn", dn)
        if self.spacing == "uniform" or (self.spacing == "loglinear" and n[0] > self.knee):
            lo = n[0] - 0.5 * dn[0]
        else:
            # geometric midpoint n = sqrt(e0 e1) and width dn = e1 - e0  ->  e0 = (-dn + sqrt(dn^2 + 4 n^2)) / 2
            lo = 0.5 * (-dn[0] + np.sqrt(dn[0] ** 2 + 4 * n[0] ** 2))
        object.__setattr__(self, "_lo", float(lo))
        object.__setattr__(self, "_hi", float(lo + dn.sum()))


def track_spectra(case: dict, roll: bool = True) -> dict:
    """Spectra of the three irregularity types of a case, in the model's units.

    Returns ``{"profile": S_delta, "cross_level": S_beta, "alignment": S_eps}`` as callables of n;
    with ``roll`` (default) the cross-level spectrum is converted to roll, S_beta = S_c / g0^2
    (g0 = ``vehicle.contact_spacing``), else it stays the rails' height difference c (m).
    User tables (``track.<type>_psd_file``) replace the standard; a table that cannot be read
    (:meth:`TabulatedSpectrum.from_csv`) or does not cover the case's band
    [1 / track.wavelength_max, 1 / track.wavelength_min] raises :class:`pem.case.CaseError`.
    """
    tr = case["track"]
    g0 = float(case["vehicle"]["contact_spacing"])
    lo, hi = 1.0 / float(tr["wavelength_max"]), 1.0 / float(tr["wavelength_min"])
    out = {}
    for name in IRREGULARITY_TYPES:
        key = f"{name}_psd_file"
        path = tr.get(key, "")
        if path:
            label = f"track.{key} = {format_value(path)}"
            base = TabulatedSpectrum.from_csv(path, name, label=label)
            if base.n[0] > lo * (1 + 1e-12) or base.n[-1] < hi * (1 - 1e-12):
                raise CaseError(f"{label}: the table covers n = {base.n[0]:g} to {base.n[-1]:g} 1/m; the "
                                f"case's band needs {lo:g} to {hi:g} 1/m (1 / track.wavelength_max to "
                                f"1 / track.wavelength_min)")
        else:
            base = TBT3352[name]
        out[name] = _Scaled(base, 1.0 / g0**2) if (name == "cross_level" and roll) else base
    return out


@dataclass(frozen=True)
class _Scaled:
    base: object
    factor: float

    def __call__(self, n):
        return self.factor * self.base(n)


def frequency_grid(case: dict) -> FrequencyGrid:
    """The case's shared grid: band [1/wavelength_max, 1/wavelength_min], ``track.n_frequencies``
    points, ``track.frequency_spacing`` (log-linear: knee at 1/``track.wavelength_knee``)."""
    tr = case["track"]
    return FrequencyGrid.make(1.0 / float(tr["wavelength_max"]), 1.0 / float(tr["wavelength_min"]),
                              int(tr["n_frequencies"]), str(tr["frequency_spacing"]),
                              knee=1.0 / float(tr["wavelength_knee"]))

r"""Finite-element model of the case-study bridge: parameters, mesh, bearings and eigen-analysis.

By default the bridge of Zhang et al. (2021), Section 3, Table 3 and Fig. 3: ``n_spans`` simply supported
spans (31.5 m bearing to bearing, 0.55 m from beam end to bearing, 0.10 m gap) on circular column
piers (15 m high, 4 m diameter, E = 35.5 GPa), fixed at their bases, with rigid abutments.  The
paper gives the span mass (42 t/m) and target frequencies (first vertical 7 Hz, first torsional
15 Hz, first lateral 25 Hz) instead of a cross-section; the span stiffnesses are calibrated
(:mod:`pem.bridge_calibration`) so that the *assembled* model has these frequencies (docs/paper_corrections.md, section 3).

Units are SI (m, kg, s, N, rad, Hz where named ``*_hz``/``*frequency``).

Axes and signs (docs/paper_corrections.md, section 3): x along the track in the direction of
travel, y to the left (as seen in the direction of travel), z up; right-handed.  Rotations rx, ry, rz about x, y, z.

Geometry
--------
The spans, girders, bearings and piers are placed by :class:`pem.bridge_layout.SpanLayout`:
spans of lengths L_i bearing to bearing (``span_lengths``, or ``n_spans`` of ``span_length``),
grouped into girders (``girders``: spans per girder; one span each by default, the paper's simply
supported spans), each girder reaching the overhang o beyond its first and last bearing, the gap g
between adjacent girders.  The deck (section centre) is at z = 0.  Each girder is meshed by beam
elements between its two beam ends with nodes at the beam ends, at every bearing, and uniformly
between adjacent bearings with an even number of elements per span (so that mid-span is a node):
with o > 0, ``elements_per_span − 2`` between the bearings of a span (rounded up to even) and one
element per overhang; with o = 0, ``elements_per_span`` (rounded up to even).

Between spans i and i+1 stands one pier (:attr:`pem.bridge_layout.SpanLayout.pier_x`): under the
common bearing of a continuous girder, or at the midpoint of the two adjacent bearings where two
girders end (the middle of the gap; the rigid links are ±(o + g/2) long).  A pier is a vertical
circular column from z = −pier_height (fixed base) to its top node at z = 0, meshed with
``elements_per_pier`` elements.  ``end_piers`` puts a pier, at o + g/2 beyond the beam end,
instead of the abutment under the first or the last bearing: the ends of a window of a longer
viaduct (:mod:`pem.viaduct`), whose next pier carries them.
Pier section: A = πD²/4, I = πD⁴/64 (both axes), J = πD⁴/32, G = E/(2(1+ν)), mass ρA per length,
torsional mass moment ρJ per length.  For n_spans = 1 there are no piers.

Element matrices: :mod:`pem.beam` (3D Euler–Bernoulli, consistent mass; Przemieniecki 1968).

Bearings and constraints
------------------------
Each bearing node b is tied to its support point, eliminating DOFs by a transformation
u_full = T u_reduced (exact constraints, no stiff springs):

* abutment (the first bearing of the first span, the last bearing of the last span): tied to
  rigid ground;
* pier top node t, through a rigid horizontal link r = (x_b − x_p, 0, 0) (r = 0 under a
  continuous girder):
  u_b = u_t + θ_t × r, i.e. ux_b = ux_t, uy_b = uy_t + r_x rz_t, uz_b = uz_t − r_x ry_t, and
  rx_b = rx_t.

Tied at every bearing: uz, uy, rx (vertical, lateral, torsional support).
Tied at the first bearing (smaller x) of every girder only: ux (fixed bearing; the others slide).
Free at every bearing: ry, rz (the girder turns freely over its supports in bending).  So the
first girder is held longitudinally by the first abutment and a girder starting at pier k by
pier k.

Modelling assumptions (all stated here on purpose):

* the bearing height and the height of the pier cap are neglected: the bearing, the pier top and
  the section centre are all at z = 0, and the rigid links are horizontal;
* no pier cap mass; no bearing flexibility; no mass of the rigid links;
* span mass m acts in all three translations at the section centre (mass centre = shear centre =
  section centre), torsional mass moment I_m for rx, rotary inertia of bending neglected;
* the track (eccentricity e, rail-top height h) enters only through :meth:`pem.bridge.BridgeModes.track_shapes`,
  not through the mass or stiffness (the mass is not offset);
* every span has the same section; span EA is taken from the parameters (not calibrated); span
  EI_vertical, EI_lateral, GJ are given (``EI_vertical``, ``EI_lateral``, ``GJ``) or calibrated
  (:mod:`pem.bridge_calibration`).

Eigen-analysis
--------------
The model is symmetric about the x–z plane, so K and M are block diagonal in the in-plane DOFs
{ux, uz, ry} and the out-of-plane DOFs {uy, rx, rz}; both blocks are solved separately (exact).
Eigenvalues are refined by the Rayleigh quotient of the computed vectors (the LAPACK values carry an
absolute error ~ eps·‖M⁻¹K‖, ~1e-7 relative for the low modes of this stiff model).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from . import beam
from .bridge_layout import SpanLayout, girders_of
from .closed_forms import SECTION_FREQUENCY, SECTION_KEYS, span_frequencies


__all__ = ["BridgeParameters", "BridgeModelError", "SpanSection", "FEModel", "CLASSES", "CLASS_NAMES", "DOMINANCE",
           "span_closed_form_section", "rayleigh_coefficients", "build_fe", "girder_node_x", "eigenmodes",
           "eigenmodes_by_plane", "plane_partitions", "strain_energy_fractions", "first_of_class", "dense_block"]

#: Strain-energy classes (keys of :attr:`FEModel.K_components`), in this order everywhere.
CLASSES = ("span_axial", "span_torsion", "span_vertical", "span_lateral", "pier")
#: Human-readable class names, used in :attr:`BridgeModes.descriptions`.
CLASS_NAMES = {
    "span_axial": "span axial",
    "span_torsion": "span torsion",
    "span_vertical": "span vertical bending",
    "span_lateral": "span lateral bending",
    "pier": "pier",
}
_SPAN_COMPONENT_CLASS = {"axial": "span_axial", "torsion": "span_torsion",
                         "vertical": "span_vertical", "lateral": "span_lateral"}
#: Minimum strain-energy fraction for a mode to be named after a class (otherwise "mixed").
DOMINANCE = 0.5


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------

class BridgeModelError(RuntimeError):
    """Bridge parameters that the model cannot realise: a span frequency target that the
    calibration cannot reach, or no mode below the modal cutoff.

    Raised only where the parameters ask for what the model cannot give (a failure of the user's
    input, which :func:`pem.model.case_bridge` reports as a :class:`pem.case.CaseError`), never
    for a fault of the code.  ``keys``: the :class:`BridgeParameters` fields that decide it, the
    one to change first; ``reason``: what failed, one line.
    """

    def __init__(self, keys: tuple[str, ...], reason: str):
        super().__init__(f"{keys[0]}: {reason}")
        self.keys = tuple(keys)
        self.reason = reason


@dataclass(frozen=True)
class BridgeParameters:
    """Bridge of Zhang et al. (2021), Table 3 (defaults); values marked ASSUMPTION in the case file
    (torsional inertia, EA, pier ν and ρ, e, h, Rayleigh frequencies) are not in the paper."""

    n_spans: int = 5
    span_length: float = 31.5            # m, bearing to bearing
    overhang: float = 0.55               # m, beam end to bearing
    gap: float = 0.10                    # m, between adjacent beam ends
    mass_per_length: float = 42000.0     # kg/m
    torsional_inertia_per_length: float = 6.0e5   # kg m^2/m
    axial_stiffness: float = 3.2e11      # N, EA of the span
    vertical_frequency: float = 7.0      # Hz, target
    torsional_frequency: float = 15.0    # Hz, target
    lateral_frequency: float = 25.0      # Hz, target
    damping_ratio: float = 0.01
    rayleigh_frequencies: tuple[float, float] = (7.0, 15.0)   # Hz
    pier_height: float = 15.0            # m
    pier_diameter: float = 4.0           # m
    pier_youngs_modulus: float = 35.5e9  # Pa
    pier_poisson_ratio: float = 0.2
    pier_density: float = 2500.0         # kg/m^3
    elements_per_span: int = 16
    elements_per_pier: int = 6
    mode_cutoff: float = 150.0           # Hz
    eccentricity: float = 2.5     # e: track centre offset from section centre, + to the left (m)
    track_height: float = 1.5     # h: rail top above section centre (m)
    span_lengths: tuple[float, ...] = ()   # m, unequal spans from the first; () = n_spans of span_length
    girders: tuple[int, ...] = ()          # spans per girder from the first; () = every span simply supported (all ones become ())
    EI_vertical: float | None = None       # N m^2, given instead of calibrated to vertical_frequency
    EI_lateral: float | None = None        # N m^2, given instead of calibrated to lateral_frequency
    GJ: float | None = None                # N m^2, given instead of calibrated to torsional_frequency
    end_piers: tuple[bool, bool] = (False, False)  # a pier instead of the abutment under the first / last bearing

    def __post_init__(self) -> None:
        rf = tuple(float(f) for f in self.rayleigh_frequencies)
        if len(rf) != 2:
            raise ValueError("rayleigh_frequencies must have two entries")
        object.__setattr__(self, "rayleigh_frequencies", rf)
        object.__setattr__(self, "end_piers", tuple(bool(e) for e in self.end_piers))
        if len(self.end_piers) != 2:
            raise ValueError("end_piers must have two entries")
        if self.span_lengths:
            # the spans decide the count; span_length is the longest (the calibration's start)
            lengths = tuple(float(L) for L in self.span_lengths)
            object.__setattr__(self, "span_lengths", lengths)
            object.__setattr__(self, "n_spans", len(lengths))
            object.__setattr__(self, "span_length", max(lengths))
        girders = tuple(int(c) for c in self.girders)
        if int(self.n_spans) < 1:
            raise ValueError("n_spans must be >= 1")
        if min(self.span_lengths or (self.span_length,)) <= 0 or self.overhang < 0 or self.gap < 0:
            raise ValueError("span_length > 0, overhang >= 0, gap >= 0 required")
        if girders and (min(girders) < 1 or sum(girders) != int(self.n_spans)):
            raise ValueError(f"girders {list(girders)} must be positive and sum to n_spans = {self.n_spans}")
        # every span its own girder is the default, ()
        object.__setattr__(self, "girders", () if set(girders) == {1} else girders)
        for name in SECTION_KEYS:
            value = getattr(self, name)
            if value is not None:
                if not float(value) > 0:
                    raise ValueError(f"{name} must be > 0")
                object.__setattr__(self, name, float(value))
        if int(self.elements_per_pier) < 1:
            raise ValueError("elements_per_pier must be >= 1")
        if int(self.elements_per_span) < (4 if self.overhang > 0 else 2):
            raise ValueError("elements_per_span too small (>= 4 with overhangs, >= 2 without)")

    @classmethod
    def from_case(cls, case: Mapping[str, Any]) -> "BridgeParameters":
        """From a case dictionary (the TOML case file): ``case["bridge"]`` keys named as the fields
        (keys that are not fields, e.g. "rigid", are ignored), ``bridge.continuity`` (girders),
        ``bridge.section`` (the given stiffnesses) and ``case["track"]["eccentricity"]``,
        ``case["track"]["height"]``.  Missing keys keep their defaults."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        bridge = dict(case.get("bridge", {}) or {})
        kw: dict[str, Any] = {}
        for key, value in bridge.items():
            if key not in names or key in ("eccentricity", "track_height", "girders") + SECTION_KEYS:
                continue
            if key in ("rayleigh_frequencies", "span_lengths"):
                value = tuple(float(v) for v in value)
            elif key in ("n_spans", "elements_per_span", "elements_per_pier"):
                value = int(value)
            else:
                value = float(value)
            kw[key] = value
        n_spans = len(kw["span_lengths"]) if kw.get("span_lengths") else kw.get("n_spans", cls.n_spans)
        if "continuity" in bridge:
            kw["girders"] = girders_of(bridge["continuity"], n_spans)
        for key, value in dict(bridge.get("section", {}) or {}).items():
            kw[key] = float(value)
        track = dict(case.get("track", {}) or {})
        if "eccentricity" in track:
            kw["eccentricity"] = float(track["eccentricity"])
        if "height" in track:
            kw["track_height"] = float(track["height"])
        return cls(**kw)

    # geometry ---------------------------------------------------------------------------
    @property
    def layout(self) -> SpanLayout:
        """Where the spans, girders, bearings and piers are (:class:`pem.bridge_layout.SpanLayout`)."""
        return SpanLayout.from_keys(self.n_spans, self.span_length, self.span_lengths, self.girders,
                                    self.overhang, self.gap)

    @property
    def given_section(self) -> dict[str, float]:
        """The span stiffnesses given instead of calibrated: a subset of EI_vertical, EI_lateral, GJ."""
        return {k: getattr(self, k) for k in SECTION_KEYS if getattr(self, k) is not None}

    @property
    def span_frequencies(self) -> dict[str, float]:
        """The first vertical, lateral and torsional frequencies (Hz) of the shortest span, simply
        supported, with the section of the targets on the longest span or the given stiffnesses
        (:func:`pem.closed_forms.span_frequencies`): the highest of the spans', from which the
        deck accelerations' filter takes its cut-off (:func:`pem.deck.bridge_cutoff`)."""
        inertias = {"mass_per_length": self.mass_per_length,
                    "torsional_inertia_per_length": self.torsional_inertia_per_length}
        targets = {k: getattr(self, k) for k in SECTION_FREQUENCY.values()}
        lay = self.layout
        return span_frequencies(lay.shortest_span, targets, inertias, self.given_section, lay.longest_span)

    def one_span(self) -> "BridgeParameters":
        """The longest span alone on rigid bearings, with this bridge's section parameters."""
        return dataclasses.replace(self, n_spans=1, span_length=self.layout.longest_span,
                                   span_lengths=(), girders=())


@dataclass(frozen=True)
class SpanSection:
    """Span section properties (SI): EI_vertical (about y, N m²), EI_lateral (about z, N m²),
    GJ (N m²), EA (N), m (kg/m), I_m (kg m²/m)."""

    EI_vertical: float
    EI_lateral: float
    GJ: float
    EA: float
    m: float
    I_m: float

    def stiffnesses(self) -> dict[str, float]:
        """The stiffnesses a case can give instead of calibrating them (``bridge.section``'s
        keys, :data:`pem.closed_forms.SECTION_KEYS`)."""
        return {k: getattr(self, k) for k in SECTION_KEYS}


def span_closed_form_section(p: BridgeParameters) -> SpanSection:
    """Closed-form starting values from the target frequencies (docs/paper_corrections.md,
    section 4), L the longest span bearing to bearing:
    EI = m (2L² f/π)², GJ = I_m (2L f)²; a stiffness given in ``p`` (:attr:`BridgeParameters.given_section`)
    is taken as given."""
    L, m, Im = p.layout.longest_span, p.mass_per_length, p.torsional_inertia_per_length
    section = SpanSection(
        EI_vertical=m * (2.0 * L**2 * p.vertical_frequency / math.pi) ** 2,
        EI_lateral=m * (2.0 * L**2 * p.lateral_frequency / math.pi) ** 2,
        GJ=Im * (2.0 * L * p.torsional_frequency) ** 2,
        EA=p.axial_stiffness,
        m=m,
        I_m=Im,
    )
    return dataclasses.replace(section, **p.given_section)


def rayleigh_coefficients(zeta: float, f1: float, f2: float) -> tuple[float, float]:
    """(a0, a1) of C = a0 M + a1 K with damping ratio zeta at f1 and f2 (Hz):
    a0 = 2ζω1ω2/(ω1+ω2) [1/s], a1 = 2ζ/(ω1+ω2) [s]."""
    w1, w2 = 2.0 * math.pi * float(f1), 2.0 * math.pi * float(f2)
    if w1 <= 0 or w2 <= 0:
        raise ValueError("Rayleigh frequencies must be positive")
    return 2.0 * zeta * w1 * w2 / (w1 + w2), 2.0 * zeta / (w1 + w2)


# --------------------------------------------------------------------------------------------
# finite-element model
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class FEModel:
    """Assembled, constrained FE model.

    Full DOF of node n, component d (0..5 = ux, uy, uz, rx, ry, rz): 6n + d.
    ``T`` (sparse, n_full × n_reduced) maps reduced to full DOFs; ``master_dofs[j]`` is the full DOF
    that reduced DOF j is.  ``M``, ``K`` and ``K_components[c]`` (c in :data:`CLASSES`) are reduced
    and sparse (CSR; :func:`dense_block` takes a dense block of one): K = Σ_c K_components[c].
    Element data (global, full DOFs) allow per-element strain energies: ``element_K[e]``
    (12×12), ``element_dofs[e]`` (12 full DOF indices).
    """

    parameters: BridgeParameters
    section: SpanSection
    nodes: np.ndarray                 # (n_nodes, 3) coordinates
    elements: np.ndarray              # (n_el, 2) node indices
    element_kind: np.ndarray          # (n_el,) 0 = span element, 1 = pier element
    element_owner: np.ndarray         # (n_el,) span or pier index (0-based)
    element_dofs: np.ndarray          # (n_el, 12)
    element_K: np.ndarray             # (n_el, 12, 12) global element stiffness
    girder_nodes: tuple               # per girder: node indices sorted by x
    span_nodes: tuple                 # per span: node indices sorted by x (shared bearing nodes in a girder)
    pier_nodes: tuple                 # per pier: node indices base -> top
    bearing_nodes: np.ndarray         # (n_spans, 2) node indices of the two bearings
    T: sp.csr_matrix
    master_dofs: np.ndarray
    M: sp.csr_matrix
    K: sp.csr_matrix
    K_components: dict

    @property
    def n_full(self) -> int:
        return 6 * len(self.nodes)

    @property
    def n_reduced(self) -> int:
        return self.T.shape[1]

    @staticmethod
    def dof(node: int, d: int) -> int:
        """Full DOF index of component d (0..5 = ux, uy, uz, rx, ry, rz) of a node."""
        return 6 * int(node) + int(d)


def girder_node_x(p: BridgeParameters, girder: int) -> tuple[np.ndarray, np.ndarray]:
    """x of the nodes of girder ``girder`` (0-based), ascending, and the positions of its bearings
    among them: (first bearing, then each span's last bearing), one more than its spans."""
    lay = p.layout
    start, end = lay.girder_ends[girder]
    first = int(np.sum(lay.girders[:girder]))
    n_mid = int(p.elements_per_span) - (2 if p.overhang > 0 else 0)
    n_mid += n_mid % 2
    bearings = lay.bearings
    pieces = [np.array([start])] if p.overhang > 0 else []
    at = [len(pieces)]
    for n, i in enumerate(range(first, first + lay.girders[girder])):
        j = np.arange(0 if n == 0 else 1, n_mid + 1)
        pieces.append(bearings[i, 0] + lay.spans[i] * j / n_mid)
        at.append(at[-1] + n_mid)
    if p.overhang > 0:
        pieces.append(np.array([end]))
    return np.concatenate(pieces), np.array(at)


def build_fe(p: BridgeParameters, section: SpanSection) -> FEModel:
    """Assemble the constrained FE model of the bridge (see the module docstring)."""
    lay = p.layout
    ns = lay.n_spans
    coords: list[tuple[float, float, float]] = []
    elems: list[tuple[int, int]] = []
    kind: list[int] = []
    owner: list[int] = []
    girder_nodes, span_nodes = [], []
    bearing_nodes = np.zeros((ns, 2), dtype=int)
    first_span = np.concatenate([[0], np.cumsum(lay.girders)]).astype(int)
    for g in range(lay.n_girders):
        xs, at = girder_node_x(p, g)
        idx = np.arange(len(coords), len(coords) + len(xs))
        coords.extend((float(x), 0.0, 0.0) for x in xs)
        girder_nodes.append(idx)
        spans = range(first_span[g], first_span[g + 1])
        for n, k in enumerate(spans):
            bearing_nodes[k] = (idx[at[n]], idx[at[n + 1]])
            # a span's nodes: bearing to bearing, and the overhang where it ends a girder
            lo = 0 if n == 0 else at[n]
            hi = len(xs) - 1 if n == len(spans) - 1 else at[n + 1]
            span_nodes.append(idx[lo:hi + 1])
        # an element belongs to the span whose bearings enclose it (an overhang to the end span)
        span_of = np.searchsorted(at[1:-1], np.arange(len(xs) - 1), side="right")
        for e, (a, b) in enumerate(zip(idx[:-1], idx[1:])):
            elems.append((int(a), int(b)))
            kind.append(0)
            owner.append(int(spans[span_of[e]]))
    pier_nodes = []
    H, npe = p.pier_height, int(p.elements_per_pier)
    # the piers between spans, then the end piers; support[k, side]: the pier under the bearing
    # (-1: the abutment)
    reach = p.overhang + 0.5 * p.gap
    end_x = [x for x, on in zip((lay.bearings[0, 0] - reach, lay.bearings[-1, 1] + reach), p.end_piers) if on]
    support = np.stack([np.arange(-1, ns - 1), np.arange(ns)], axis=1)
    support[-1, 1] = -1
    n_inner = ns - 1
    if p.end_piers[0]:
        support[0, 0] = n_inner
    if p.end_piers[1]:
        support[-1, 1] = n_inner + int(p.end_piers[0])
    for k, xp in enumerate(np.concatenate([lay.pier_x, end_x])):
        zs = -H + H * np.arange(npe + 1) / npe
        idx = np.arange(len(coords), len(coords) + npe + 1)
        coords.extend((float(xp), 0.0, float(z)) for z in zs)
        pier_nodes.append(idx)
        for a, b in zip(idx[:-1], idx[1:]):
            elems.append((int(a), int(b)))
            kind.append(1)
            owner.append(k)
    nodes = np.array(coords, dtype=float)
    elements = np.array(elems, dtype=int)
    n_full = 6 * len(nodes)

    # pier section
    D, Ep = p.pier_diameter, p.pier_youngs_modulus
    Ap, Ip, Jp = math.pi * D**2 / 4.0, math.pi * D**4 / 64.0, math.pi * D**4 / 32.0
    Gp = Ep / (2.0 * (1.0 + p.pier_poisson_ratio))
    pier_props = dict(EA=Ep * Ap, GJ=Gp * Jp, EI_y=Ep * Ip, EI_z=Ep * Ip,
                      m=p.pier_density * Ap, I_m=p.pier_density * Jp)
    span_props = dict(EA=section.EA, GJ=section.GJ, EI_y=section.EI_vertical,
                      EI_z=section.EI_lateral, m=section.m, I_m=section.I_m)

    n_el = len(elements)
    el_dofs = (6 * elements[:, :, None] + np.arange(6)[None, None, :]).reshape(n_el, 12)
    el_K = np.zeros((n_el, 12, 12))
    el_M = np.zeros((n_el, 12, 12))
    el_C = {c: np.zeros((n_el, 12, 12)) for c in CLASSES}
    for e, (a, b) in enumerate(elements):
        props = span_props if kind[e] == 0 else pier_props
        Ke, Me, comps = beam.element_matrices(nodes[a], nodes[b], **props)
        el_K[e], el_M[e] = Ke, Me
        if kind[e] == 0:
            for c, Kc in comps.items():
                el_C[_SPAN_COMPONENT_CLASS[c]][e] = Kc
        else:
            el_C["pier"][e] = Ke

    rows = np.repeat(el_dofs, 12, axis=1).ravel()
    cols = np.tile(el_dofs, (1, 12)).ravel()

    def assemble(blocks: np.ndarray) -> sp.csr_matrix:
        return sp.coo_matrix((blocks.ravel(), (rows, cols)), shape=(n_full, n_full)).tocsr()

    # constraints --------------------------------------------------------------------
    # slave[d_full] = list of (master full dof, coefficient); fixed dofs -> empty list
    slave: dict[int, list[tuple[int, float]]] = {}
    for pn in pier_nodes:
        for d in range(6):
            slave[6 * int(pn[0]) + d] = []
    girder_start = set(first_span[:-1].tolist())
    for k in range(ns):
        for side in (0, 1):
            b = int(bearing_nodes[k, side])
            pier = int(support[k, side])             # supporting pier index, or abutment
            on_ground = pier < 0
            tied = [1, 2, 3] + ([0] if side == 0 and k in girder_start else [])
            if on_ground:
                for d in tied:
                    slave[6 * b + d] = []
                continue
            t = int(pier_nodes[pier][-1])
            rx = nodes[b, 0] - nodes[t, 0]
            for d in tied:
                if d == 0:
                    slave[6 * b] = [(6 * t, 1.0)]
                elif d == 1:   # uy_b = uy_t + r_x rz_t
                    slave[6 * b + 1] = [(6 * t + 1, 1.0), (6 * t + 5, rx)]
                elif d == 2:   # uz_b = uz_t - r_x ry_t
                    slave[6 * b + 2] = [(6 * t + 2, 1.0), (6 * t + 4, -rx)]
                else:          # rx_b = rx_t
                    slave[6 * b + 3] = [(6 * t + 3, 1.0)]
    master = np.array([i for i in range(n_full) if i not in slave], dtype=int)
    col_of = -np.ones(n_full, dtype=int)
    col_of[master] = np.arange(len(master))
    t_rows, t_cols, t_vals = list(master), list(range(len(master))), [1.0] * len(master)
    for i, terms in slave.items():
        for j, c in terms:
            if col_of[j] < 0:
                raise RuntimeError("constraint refers to an eliminated DOF")
            t_rows.append(i)
            t_cols.append(int(col_of[j]))
            t_vals.append(c)
    T = sp.coo_matrix((t_vals, (t_rows, t_cols)), shape=(n_full, len(master))).tocsr()

    def reduce(A: sp.csr_matrix) -> sp.csr_matrix:
        R = (T.T @ A @ T).tocsr()
        return ((R + R.T) * 0.5).tocsr()

    K_components = {c: reduce(assemble(el_C[c])) for c in CLASSES}
    K = sum(K_components.values())
    M = reduce(assemble(el_M))
    return FEModel(
        parameters=p, section=section, nodes=nodes, elements=elements,
        element_kind=np.array(kind), element_owner=np.array(owner), element_dofs=el_dofs,
        element_K=el_K, girder_nodes=tuple(girder_nodes), span_nodes=tuple(span_nodes), pier_nodes=tuple(pier_nodes),
        bearing_nodes=bearing_nodes, T=T, master_dofs=master, M=M, K=K,
        K_components=K_components,
    )


# --------------------------------------------------------------------------------------------
# eigen-analysis and classification
# --------------------------------------------------------------------------------------------

def dense_block(A, idx: np.ndarray) -> np.ndarray:
    """The dense block A[idx, idx] of a sparse (or dense) matrix A."""
    if sp.issparse(A):
        return A[idx][:, idx].toarray()
    return A[np.ix_(idx, idx)]


def eigenmodes(K: np.ndarray, M: np.ndarray, f_max: float | None, K_sparse=None, M_sparse=None
         ) -> tuple[np.ndarray, np.ndarray]:
    """Modes with f <= f_max (all if None), ascending, mass-normalised.  Optional sparse copies of
    K and M speed up the Rayleigh-quotient refinement."""
    if f_max is None or not np.isfinite(f_max):
        lam, phi = scipy.linalg.eigh(K, M)
    else:
        lam, phi = scipy.linalg.eigh(K, M, subset_by_value=(-1.0, (2.0 * math.pi * f_max) ** 2))
    # Rayleigh-quotient refinement: the LAPACK eigenvalues carry an absolute error ~ eps·‖M⁻¹K‖,
    # i.e. ~1e-7 relative for the low modes of this stiff model; the Rayleigh quotient of the
    # computed vector is accurate to second order in the vector error (~1e-12 here).
    Ks = K if K_sparse is None else K_sparse
    Ms = M if M_sparse is None else M_sparse
    mm = np.einsum("im,im->m", Ms @ phi, phi)
    phi = phi / np.sqrt(mm)
    lam = np.einsum("im,im->m", Ks @ phi, phi)
    order = np.argsort(lam, kind="stable")
    lam, phi = np.clip(lam[order], 0.0, None), phi[:, order]
    return np.sqrt(lam) / (2.0 * math.pi), phi


def strain_energy_fractions(K_components: Mapping[str, np.ndarray], phi: np.ndarray) -> np.ndarray:
    """(n_modes, len(CLASSES)) fractions φᵀK_cφ / φᵀKφ (reduced DOFs), rows sum to 1."""
    E = np.stack([np.einsum("im,im->m", K_components[c] @ phi, phi) for c in CLASSES], axis=1)
    tot = E.sum(axis=1, keepdims=True)
    return E / np.where(tot > 0, tot, 1.0)


def first_of_class(fractions: np.ndarray, cls: str) -> int | None:
    j = CLASSES.index(cls)
    hits = np.nonzero((fractions.argmax(axis=1) == j) & (fractions[:, j] > DOMINANCE))[0]
    return int(hits[0]) if len(hits) else None


_IN_PLANE = (0, 2, 4)      # ux, uz, ry: vertical plane x–z
_OUT_OF_PLANE = (1, 3, 5)  # uy, rx, rz


def plane_partitions(fe: FEModel) -> dict[str, np.ndarray]:
    """Reduced-DOF index sets of the two uncoupled subsystems.

    The model is symmetric about the vertical x–z plane (all nodes at y = 0, the constraints and
    element rotations map in-plane DOFs ux, uz, ry onto in-plane DOFs only), so K and M are block
    diagonal in {ux, uz, ry} and {uy, rx, rz}: vertical bending / axial / pier longitudinal modes
    never mix with torsion / lateral bending / pier lateral modes.  Solving the two blocks
    separately is exact, ~4× cheaper, and keeps the two families exactly uncoupled even where their
    frequencies nearly coincide.  If the blocks are not uncoupled (not the case for this geometry)
    a single partition "all" is returned."""
    comp = fe.master_dofs % 6
    inn = np.nonzero(np.isin(comp, _IN_PLANE))[0]
    out = np.nonzero(np.isin(comp, _OUT_OF_PLANE))[0]
    largest = lambda A: float(abs(A).max()) if A.nnz else 0.0
    if (largest(fe.K[inn][:, out]) <= 1e-14 * largest(fe.K)
            and largest(fe.M[inn][:, out]) <= 1e-14 * largest(fe.M)):
        return {"in": inn, "out": out}
    return {"all": np.arange(fe.n_reduced)}


def eigenmodes_by_plane(fe: FEModel, K, f_max: float | None):
    """Modes of (K, fe.M) below f_max from the uncoupled blocks (dense), merged in ascending order."""
    parts = plane_partitions(fe)
    fs, phis = [], []
    for idx in parts.values():
        f, phi_b = eigenmodes(dense_block(K, idx), dense_block(fe.M, idx), f_max)
        phi = np.zeros((fe.n_reduced, len(f)))
        phi[idx] = phi_b
        fs.append(f)
        phis.append(phi)
    f = np.concatenate(fs)
    phi = np.concatenate(phis, axis=1)
    order = np.argsort(f, kind="stable")
    return f[order], phi[:, order]

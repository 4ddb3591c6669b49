r"""Finite-element model of the case-study bridge, reduced to its modes.

The bridge of Zhang et al. (2021), Section 3, Table 3 and Fig. 3: ``n_spans`` simply supported
spans (31.5 m bearing to bearing, 0.55 m from beam end to bearing, 0.10 m gap) on circular column
piers (15 m high, 4 m diameter, E = 35.5 GPa), fixed at their bases, with rigid abutments.  The
paper gives the span mass (42 t/m) and target frequencies (first vertical 7 Hz, first torsional
15 Hz, first lateral 25 Hz) instead of a cross-section; the span stiffnesses are calibrated here so
that the *assembled* model has these frequencies (docs/paper_corrections.md, section 3).

Units are SI (m, kg, s, N, rad, Hz where named ``*_hz``/``*frequency``).

Axes and signs (docs/paper_corrections.md, section 3): x along the track in the direction of
travel, y to the left (as seen in the direction of travel), z up; right-handed.  Rotations rx, ry, rz about x, y, z.

Geometry
--------
Span k (0-based) occupies x ∈ [x_k, x_k + L + 2o], x_k = k (L + 2o + g), with L = span_length,
o = overhang, g = gap.  Its bearings are at x_k + o and x_k + o + L.  The deck (section centre) is
at z = 0.  Each span is meshed by beam elements between its two beam ends with nodes at the beam
ends, at both bearings, and uniformly between the bearings with an even number of elements
(so that mid-span is a node): with o > 0, one element per overhang and ``elements_per_span − 2``
between the bearings (rounded up to even); with o = 0, ``elements_per_span`` (rounded up to even).

Between spans k and k+1 stands one pier at the midpoint of the two adjacent bearings,
x_p = x_k + L + 2o + g/2 (which is also the middle of the gap; the rigid links are ±(o + g/2) long), a vertical circular column from
z = −pier_height (fixed base) to its top node at z = 0, meshed with ``elements_per_pier`` elements.
Pier section: A = πD²/4, I = πD⁴/64 (both axes), J = πD⁴/32, G = E/(2(1+ν)), mass ρA per length,
torsional mass moment ρJ per length.  For n_spans = 1 there are no piers.

Element matrices: :mod:`pem.beam` (3D Euler–Bernoulli, consistent mass; Przemieniecki 1968).

Bearings and constraints
------------------------
Each span-end bearing node b is tied to its support point, eliminating DOFs by a transformation
u_full = T u_reduced (exact constraints, no stiff springs):

* abutment (first bearing of span 1, last bearing of the last span): tied to rigid ground;
* pier top node t, through a rigid horizontal link r = (x_b − x_p, 0, 0):
  u_b = u_t + θ_t × r, i.e. ux_b = ux_t, uy_b = uy_t + r_x rz_t, uz_b = uz_t − r_x ry_t, and
  rx_b = rx_t.

Tied at both bearings of every span: uz, uy, rx (vertical, lateral, torsional support).
Tied at the first bearing (smaller x) of every span only: ux (fixed bearing; the other one slides).
Free at both bearings: ry, rz (simply supported in bending).  So span 1 is held longitudinally
by the first abutment and span k+1 by pier k.

Modelling assumptions (all stated here on purpose):

* the bearing height and the height of the pier cap are neglected: the bearing, the pier top and
  the section centre are all at z = 0, and the rigid links are horizontal;
* no pier cap mass; no bearing flexibility; no mass of the rigid links;
* span mass m acts in all three translations at the section centre (mass centre = shear centre =
  section centre), torsional mass moment I_m for rx, rotary inertia of bending neglected;
* the track (eccentricity e, rail-top height h) enters only through :meth:`BridgeModes.track_shapes`,
  not through the mass or stiffness (the mass is not offset);
* span EA is taken from the parameters (not calibrated); span EI_vertical, EI_lateral, GJ are
  calibrated (below).

Calibration of the span section
-------------------------------
Start (simply supported closed forms, docs/paper_corrections.md, section 4; L the
bearing-to-bearing span):

    f_n = (n²π / (2L²)) √(EI/m)   →   EI = m (2 L² f_1 / π)²
    f_n = (n / (2L)) √(GJ/I_m)    →   GJ = I_m (2 L f_1)²

A mode is assigned to a strain-energy class by its fractions φᵀK_cφ / φᵀKφ over the classes
"span axial", "span torsion", "span vertical bending", "span lateral bending" (the span
components, all spans together) and "pier" (all pier components together); it is "of class c" if
c has the largest fraction and that fraction exceeds ½.  The target mode of a class is the lowest
mode of that class.  The lowest modes of the assembled model are pier sway modes near 2.6 Hz
(strain energy in the piers): they are never taken as span modes.

Then EI_vertical, GJ, EI_lateral are scaled (EI ← s·EI) until the target mode of each class has
the target frequency to ``tol`` (relative) on the assembled model: Gauss–Seidel sweeps of 1-D
solves, each a secant iteration on ln f against ln s whose first step is the fixed point
EI ← EI (f_target/f_model)² (exponent ½ of an isolated span), safeguarded by bisection once the
target is bracketed.  The class frequency is piecewise continuous in s: it jumps where the lowest
mode of the class loses its majority of strain energy to the piers.  If a bracket closes on such a
jump, the target cannot be met on the assembled model by that definition ("infeasible"), and that
stiffness is calibrated instead on one span on rigid bearings (same mesh and overhangs), recorded
in :func:`calibration_report` (and shown by ``pemvbi case check``) rather than warned about.  For the paper bridge this happens for
the lateral class: with 15 m × 4 m piers the lowest lateral-bending mode is a coupled span–pier
mode (≈ 40 % of its strain energy in the piers) that saturates near 22 Hz as EI_lateral grows, and
then a pier-dominated mode takes its place.  ``basis="span"`` calibrates all three on the single
span.

The model is symmetric about the x–z plane, so K and M are block diagonal in the in-plane DOFs
{ux, uz, ry} and the out-of-plane DOFs {uy, rx, rz}; both blocks are solved separately (exact).
Eigenvalues are refined by the Rayleigh quotient of the computed vectors (the LAPACK values carry an
absolute error ~ eps·‖M⁻¹K‖, ~1e-7 relative for the low modes of this stiff model).

Modes and damping
-----------------
K φ = ω² M φ on the reduced DOFs (dense, scipy.linalg.eigh), all modes with f < ``mode_cutoff``,
mass-normalised φᵀMφ = 1; each mode's sign is fixed so that its largest full-DOF component is
positive.  Rayleigh damping C = a0 M + a1 K with damping ratio ζ at the two frequencies
``rayleigh_frequencies`` f1, f2 (ω = 2πf):

    a0 = 2ζ ω1 ω2 / (ω1 + ω2),   a1 = 2ζ / (ω1 + ω2),   ζ(ω) = a0/(2ω) + a1 ω/2,

and in modal coordinates (unit modal mass) c_i = a0 + a1 ω_i² [1/s], ζ_i = c_i/(2ω_i).
Zhang et al. (2021) use Rayleigh damping "from the first two frequencies" with ζ = 0.01 (Table 3);
the case file reads them as the first vertical and torsional span modes, 7 and 15 Hz.

Track shapes
------------
At a deck position x within a beam, uz and uy are interpolated by cubic Hermite polynomials from
the nodal translations and bending rotations (duz/dx = −ry, duy/dx = +rz), ux and rx linearly;
ry = −duz/dx, rz = duy/dx of the same cubics.  Across a gap between two beam ends, every quantity
is interpolated linearly between the two beam-end values (the rail bridges the gap).  Outside
[deck_start, deck_end] everything is zero (rigid approach and exit track).  The track point is at
(y, z) = (e, h) relative to the section centre, so with u + θ × r:

    vertical at the track centre  w_t = uz + e rx,
    lateral at the rail top       v_t = uy − h rx,
    roll                          θ_t = rx.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

from . import beam

__all__ = [
    "BridgeParameters",
    "BridgeModelError",
    "SpanSection",
    "FEModel",
    "BridgeModes",
    "CLASSES",
    "CLASS_NAMES",
    "span_closed_form_section",
    "build_fe",
    "calibrate_section",
    "calibration_report",
    "bridge_modes",
    "rayleigh_coefficients",
    "strain_energy_fractions",
]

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

    def __post_init__(self) -> None:
        rf = tuple(float(f) for f in self.rayleigh_frequencies)
        if len(rf) != 2:
            raise ValueError("rayleigh_frequencies must have two entries")
        object.__setattr__(self, "rayleigh_frequencies", rf)
        if int(self.n_spans) < 1:
            raise ValueError("n_spans must be >= 1")
        if self.span_length <= 0 or self.overhang < 0 or self.gap < 0:
            raise ValueError("span_length > 0, overhang >= 0, gap >= 0 required")
        if int(self.elements_per_pier) < 1:
            raise ValueError("elements_per_pier must be >= 1")
        if int(self.elements_per_span) < (4 if self.overhang > 0 else 2):
            raise ValueError("elements_per_span too small (>= 4 with overhangs, >= 2 without)")

    @classmethod
    def from_case(cls, case: Mapping[str, Any]) -> "BridgeParameters":
        """From a case dictionary (the TOML case file): ``case["bridge"]`` keys named as the fields
        (keys that are not fields, e.g. "rigid", are ignored) and ``case["track"]["eccentricity"]``,
        ``case["track"]["height"]``.  Missing keys keep their defaults."""
        names = {f.name: f for f in dataclasses.fields(cls)}
        kw: dict[str, Any] = {}
        for key, value in dict(case.get("bridge", {}) or {}).items():
            if key not in names or key in ("eccentricity", "track_height"):
                continue
            if key == "rayleigh_frequencies":
                value = tuple(float(v) for v in value)
            elif key in ("n_spans", "elements_per_span", "elements_per_pier"):
                value = int(value)
            else:
                value = float(value)
            kw[key] = value
        track = dict(case.get("track", {}) or {})
        if "eccentricity" in track:
            kw["eccentricity"] = float(track["eccentricity"])
        if "height" in track:
            kw["track_height"] = float(track["height"])
        return cls(**kw)

    # geometry helpers -------------------------------------------------------------------
    @property
    def span_pitch(self) -> float:
        """Distance between corresponding points of adjacent spans, L + 2o + g (32.7 m)."""
        return self.span_length + 2.0 * self.overhang + self.gap

    def span_start(self, k: int) -> float:
        """x of the first beam end of span k (0-based)."""
        return k * self.span_pitch

    def pier_x(self, k: int) -> float:
        """x of pier k (0-based), between spans k and k+1: midpoint of the adjacent bearings."""
        return self.span_start(k) + self.span_length + 2.0 * self.overhang + 0.5 * self.gap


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


def span_closed_form_section(p: BridgeParameters) -> SpanSection:
    """Closed-form starting values from the target frequencies (docs/paper_corrections.md,
    section 4), L bearing to bearing:
    EI = m (2L² f/π)², GJ = I_m (2L f)²."""
    L, m, Im = p.span_length, p.mass_per_length, p.torsional_inertia_per_length
    return SpanSection(
        EI_vertical=m * (2.0 * L**2 * p.vertical_frequency / math.pi) ** 2,
        EI_lateral=m * (2.0 * L**2 * p.lateral_frequency / math.pi) ** 2,
        GJ=Im * (2.0 * L * p.torsional_frequency) ** 2,
        EA=p.axial_stiffness,
        m=m,
        I_m=Im,
    )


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
    that reduced DOF j is.  ``M``, ``K`` and ``K_components[c]`` (c in :data:`CLASSES`) are dense and
    reduced: K = Σ_c K_components[c].  Element data (global, full DOFs) allow per-element strain
    energies: ``element_K[e]`` (12×12), ``element_dofs[e]`` (12 full DOF indices).
    """

    parameters: BridgeParameters
    section: SpanSection
    nodes: np.ndarray                 # (n_nodes, 3) coordinates
    elements: np.ndarray              # (n_el, 2) node indices
    element_kind: np.ndarray          # (n_el,) 0 = span element, 1 = pier element
    element_owner: np.ndarray         # (n_el,) span or pier index (0-based)
    element_dofs: np.ndarray          # (n_el, 12)
    element_K: np.ndarray             # (n_el, 12, 12) global element stiffness
    span_nodes: tuple                 # per span: node indices sorted by x
    pier_nodes: tuple                 # per pier: node indices base -> top
    bearing_nodes: np.ndarray         # (n_spans, 2) node indices of the two bearings
    T: sp.csr_matrix
    master_dofs: np.ndarray
    M: np.ndarray
    K: np.ndarray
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


def _span_node_x(p: BridgeParameters, k: int) -> np.ndarray:
    x0, L, o = p.span_start(k), p.span_length, p.overhang
    if o > 0:
        n_mid = int(p.elements_per_span) - 2
    else:
        n_mid = int(p.elements_per_span)
    n_mid += n_mid % 2
    mid = x0 + o + L * np.arange(n_mid + 1) / n_mid
    if o > 0:
        return np.concatenate([[x0], mid, [x0 + L + 2 * o]])
    return mid


def build_fe(p: BridgeParameters, section: SpanSection) -> FEModel:
    """Assemble the constrained FE model of the bridge (see the module docstring)."""
    ns = int(p.n_spans)
    coords: list[tuple[float, float, float]] = []
    elems: list[tuple[int, int]] = []
    kind: list[int] = []
    owner: list[int] = []
    span_nodes = []
    bearing_nodes = np.zeros((ns, 2), dtype=int)
    for k in range(ns):
        xs = _span_node_x(p, k)
        idx = np.arange(len(coords), len(coords) + len(xs))
        coords.extend((float(x), 0.0, 0.0) for x in xs)
        span_nodes.append(idx)
        for a, b in zip(idx[:-1], idx[1:]):
            elems.append((int(a), int(b)))
            kind.append(0)
            owner.append(k)
        off = 1 if p.overhang > 0 else 0
        bearing_nodes[k] = (idx[off], idx[len(xs) - 1 - off])
    pier_nodes = []
    H, npe = p.pier_height, int(p.elements_per_pier)
    for k in range(ns - 1):
        xp = p.pier_x(k)
        zs = -H + H * np.arange(npe + 1) / npe
        idx = np.arange(len(coords), len(coords) + npe + 1)
        coords.extend((xp, 0.0, float(z)) for z in zs)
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
    for k in range(ns):
        for side in (0, 1):
            b = int(bearing_nodes[k, side])
            pier = (k - 1) if side == 0 else k       # supporting pier index, or abutment
            on_ground = pier < 0 or pier >= ns - 1
            tied = [1, 2, 3] + ([0] if side == 0 else [])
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

    def reduce(A: sp.csr_matrix) -> np.ndarray:
        R = (T.T @ A @ T).toarray()
        return 0.5 * (R + R.T)

    K_components = {c: reduce(assemble(el_C[c])) for c in CLASSES}
    K = sum(K_components.values())
    M = reduce(assemble(el_M))
    return FEModel(
        parameters=p, section=section, nodes=nodes, elements=elements,
        element_kind=np.array(kind), element_owner=np.array(owner), element_dofs=el_dofs,
        element_K=el_K, span_nodes=tuple(span_nodes), pier_nodes=tuple(pier_nodes),
        bearing_nodes=bearing_nodes, T=T, master_dofs=master, M=M, K=K,
        K_components=K_components,
    )


# --------------------------------------------------------------------------------------------
# eigen-analysis and classification
# --------------------------------------------------------------------------------------------

def _eig(K: np.ndarray, M: np.ndarray, f_max: float | None, K_sparse=None, M_sparse=None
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


def _first_of_class(fractions: np.ndarray, cls: str) -> int | None:
    j = CLASSES.index(cls)
    hits = np.nonzero((fractions.argmax(axis=1) == j) & (fractions[:, j] > DOMINANCE))[0]
    return int(hits[0]) if len(hits) else None


_TARGETS = (("span_vertical", "EI_vertical", "vertical_frequency"),
            ("span_torsion", "GJ", "torsional_frequency"),
            ("span_lateral", "EI_lateral", "lateral_frequency"))
_SPAN_CLASSES = tuple(c for c, _, _ in _TARGETS)
#: The search for the lowest mode of a class stops at this multiple of the highest target.
_SEARCH_FACTOR = 8.0
#: The parameters besides its target that decide whether a class can be calibrated: the span
#: (its length, inertia and mesh) and the piers that it rests on.
_DECIDING = {
    "span_vertical": ("span_length", "mass_per_length", "elements_per_span", "pier_height",
                      "pier_diameter", "pier_youngs_modulus"),
    "span_torsion": ("span_length", "torsional_inertia_per_length", "elements_per_span", "pier_height",
                     "pier_diameter", "pier_youngs_modulus"),
    "span_lateral": ("span_length", "mass_per_length", "elements_per_span", "pier_height",
                     "pier_diameter", "pier_youngs_modulus"),
}


def _calibration_error(p: BridgeParameters, classes, reason: str) -> BridgeModelError:
    """The BridgeModelError of the bridge `p` whose classes (indices into _TARGETS) cannot be
    calibrated; the pier parameters are named only for a bridge with piers."""
    targets = tuple(_TARGETS[c][2] for c in classes)
    deciding = tuple(k for c in classes for k in _DECIDING[_SPAN_CLASSES[c]]
                     if p.n_spans > 1 or not k.startswith("pier_"))
    return BridgeModelError(tuple(dict.fromkeys(targets + deciding)), reason)


_IN_PLANE = (0, 2, 4)      # ux, uz, ry: vertical plane x–z
_OUT_OF_PLANE = (1, 3, 5)  # uy, rx, rz


def _partitions(fe: FEModel) -> dict[str, np.ndarray]:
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
    scale_K = np.abs(fe.K).max()
    scale_M = np.abs(fe.M).max()
    if (np.abs(fe.K[np.ix_(inn, out)]).max(initial=0.0) <= 1e-14 * scale_K
            and np.abs(fe.M[np.ix_(inn, out)]).max(initial=0.0) <= 1e-14 * scale_M):
        return {"in": inn, "out": out}
    return {"all": np.arange(fe.n_reduced)}


def _eig_partitioned(fe: FEModel, K: np.ndarray, f_max: float | None):
    """Modes of (K, fe.M) below f_max from the uncoupled blocks, merged in ascending order."""
    parts = _partitions(fe)
    fs, phis = [], []
    for idx in parts.values():
        f, phi_b = _eig(K[np.ix_(idx, idx)], fe.M[np.ix_(idx, idx)], f_max)
        phi = np.zeros((fe.n_reduced, len(f)))
        phi[idx] = phi_b
        fs.append(f)
        phis.append(phi)
    f = np.concatenate(fs)
    phi = np.concatenate(phis, axis=1)
    order = np.argsort(f, kind="stable")
    return f[order], phi[:, order]


# which partition holds each target class
_CLASS_PART = {"span_vertical": "in", "span_torsion": "out", "span_lateral": "out"}


class _Evaluator:
    """Class frequencies as a function of the log-scales u, solving only the partition that holds
    the class (memoised per partition and per relevant scale)."""

    def __init__(self, fe: FEModel, targets: np.ndarray, history: list, bridge: BridgeParameters,
                 label: str = "the assembled model"):
        self.fe, self.targets, self.history = fe, targets, history
        self.bridge, self.label = bridge, label  # the bridge calibrated, and what fe models of it
        self.parts = _partitions(fe)
        self.sub = {}
        for name, idx in self.parts.items():
            ix = np.ix_(idx, idx)
            comps = {c: fe.K_components[c][ix] for c in CLASSES}
            self.sub[name] = (comps, {c: sp.csr_matrix(v) for c, v in comps.items()},
                              fe.M[ix], sp.csr_matrix(fe.M[ix]))
        self._memo: dict = {}
        self.n_solves = 0

    def _part_of(self, c: int) -> str:
        return _CLASS_PART[_SPAN_CLASSES[c]] if "all" not in self.parts else "all"

    def _solve_part(self, name: str, u: np.ndarray) -> dict[int, tuple]:
        comps, comps_sp, M, M_sp = self.sub[name]
        s = np.exp(u)
        scaled = {"span_axial": comps["span_axial"], "pier": comps["pier"]}
        scaled_sp = {"span_axial": comps_sp["span_axial"], "pier": comps_sp["pier"]}
        for cls, si in zip(_SPAN_CLASSES, s):
            scaled[cls] = si * comps[cls]
            scaled_sp[cls] = si * comps_sp[cls]
        K = sum(scaled.values())
        K_sp = sum(scaled_sp.values())
        classes = [c for c in range(3) if self._part_of(c) == name]
        f_max = 3.0 * max(self.targets[c] for c in classes)
        while True:
            f, phi = _eig(K, M, f_max, K_sp, M_sp)
            self.n_solves += 1
            fr = strain_energy_fractions(scaled_sp, phi)
            idx = {c: _first_of_class(fr, _SPAN_CLASSES[c]) for c in classes}
            if all(i is not None for i in idx.values()) or f_max >= _SEARCH_FACTOR * self.targets.max():
                break
            f_max *= 2.0
        out = {}
        for c, i in idx.items():
            j = CLASSES.index(_SPAN_CLASSES[c])
            out[c] = (f[i], fr[i, j], i) if i is not None else (np.nan, np.nan, None)
        return out

    def value(self, u: np.ndarray, c: int) -> float:
        name = self._part_of(c)
        rel = [k for k in range(3) if self._part_of(k) == name]
        key = (name,) + tuple(float(np.round(u[k], 15)) for k in rel)
        if key not in self._memo:
            res = self._solve_part(name, u)
            self._memo[key] = res
            self.history.append(dict(partition=name, scale=np.exp(u).copy(),
                                     frequencies={_SPAN_CLASSES[k]: v[0] for k, v in res.items()},
                                     fractions={_SPAN_CLASSES[k]: v[1] for k, v in res.items()}))
        return self._memo[key][c][0]

    def fraction(self, u: np.ndarray, c: int) -> float:
        self.value(u, c)
        name = self._part_of(c)
        rel = [k for k in range(3) if self._part_of(k) == name]
        return self._memo[(name,) + tuple(float(np.round(u[k], 15)) for k in rel)][c][1]

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return np.array([self.value(u, c) for c in range(3)])


def _solve_1d(ev: _Evaluator, u: np.ndarray, c: int, tol: float, max_iter: int):
    """Solve f_c(u) = target_c for u[c] (others fixed): secant on ln f vs ln s, first step with the
    simply supported exponent ½ (the fixed point EI ← EI (f_t/f)²), bisection once bracketed and
    the secant leaves the bracket.  The class frequency can jump where the lowest mode of the class
    changes identity; if the bracket closes on such a jump the target is infeasible.
    Returns (u, status) with status "converged", "infeasible" or "not converged"."""
    u = u.copy()
    lt = math.log(ev.targets[c])
    lo = hi = prev = None
    for _ in range(max_iter):
        f = ev.value(u, c)
        if not np.isfinite(f):
            raise _calibration_error(
                ev.bridge, [c], f"no mode of {ev.label} below {_SEARCH_FACTOR * ev.targets.max():.4g} Hz has most of "
                     f"its strain energy in {CLASS_NAMES[_SPAN_CLASSES[c]]}, whose frequency the "
                     f"calibration sets")
        if abs(f / ev.targets[c] - 1.0) < tol:
            return u, "converged"
        g = math.log(f)
        if g < lt:
            lo = (u[c], g)
        else:
            hi = (u[c], g)
        slope = 0.5
        if prev is not None and abs(u[c] - prev[0]) > 0.0:
            slope = float(np.clip((g - prev[1]) / (u[c] - prev[0]), 0.05, 1.0))
        cand = u[c] + (lt - g) / slope
        if lo is not None and hi is not None:
            a, b = sorted((lo[0], hi[0]))
            width = b - a
            steep = (hi[1] - lo[1]) / width
            if steep > 20.0 and width < 0.05:
                return u, "infeasible"
            if not (a < cand < b) or steep > 2.0:
                cand = 0.5 * (a + b)
        prev = (u[c], g)
        u[c] = cand
    return u, "not converged"


def _solve_scales(ev: _Evaluator, active: list, u0: np.ndarray, tol: float, max_iter: int):
    """Gauss–Seidel sweeps of 1-D solves over the active classes (vertical bending is decoupled
    from torsion and lateral bending by the symmetry of the model about the x–z plane; torsion and
    lateral bending couple weakly through the piers).  Returns (u, status per class); on the first
    infeasible class it returns at once, with that class's scale unchanged."""
    u = u0.copy()
    status = {c: ("active" if a else "fixed") for c, a in enumerate(active)}

    def result():
        return u, [("converged" if s == "active" else s) for s in status.values()]

    for _ in range(max_iter):
        f = ev(u)
        todo = [c for c, s in status.items() if s == "active"
                and abs(f[c] / ev.targets[c] - 1.0) >= tol]
        if not todo:
            return result()
        for c in todo:
            u_new, st = _solve_1d(ev, u, c, tol, max_iter)
            if st == "infeasible":
                status[c] = "infeasible"
                return result()
            if st == "not converged":
                raise _calibration_error(ev.bridge, [c], f"the calibration on {ev.label} does not converge in "
                                              f"{max_iter} iterations")
            u = u_new
    raise _calibration_error(ev.bridge, [c for c, a in enumerate(active) if a],
                             f"the calibration sweeps on {ev.label} do not converge in {max_iter} sweeps")


def _calibrate(p: BridgeParameters, tol: float, max_iter: int, basis: str = "assembled"):
    if basis not in ("assembled", "span"):
        raise ValueError("basis must be 'assembled' or 'span'")
    sec0 = span_closed_form_section(p)
    targets = np.array([getattr(p, tf) for _, _, tf in _TARGETS], dtype=float)
    history: list = []
    fe = build_fe(p, sec0)
    ev = _Evaluator(fe, targets, history, p)
    f_closed_form = ev(np.zeros(3)).copy()
    ev1 = None
    u1 = np.zeros(3)

    def span_level(classes):
        nonlocal ev1, u1
        if ev1 is None:
            ev1 = _Evaluator(build_fe(dataclasses.replace(p, n_spans=1), sec0), targets, [], p,
                             label="one span on rigid bearings")
        u1, st1 = _solve_scales(ev1, classes, u1, tol, max_iter)
        failed = [c for c, (s, b) in enumerate(zip(st1, classes)) if b and s != "converged"]
        if failed:
            also = "" if basis == "span" or p.n_spans == 1 else " (as on the assembled model)"
            raise _calibration_error(
                p, failed, f"out of reach on one span on rigid bearings{also}: the frequency of the "
                        f"lowest mode of its class jumps past the target as the stiffness grows")
        return u1

    bad = [basis == "span"] * 3
    u = span_level(bad) if any(bad) else np.zeros(3)
    while True:
        u, status = _solve_scales(ev, [not b for b in bad], u, tol, max_iter)
        new = [s == "infeasible" for s in status]
        if not any(new):
            break
        # The lowest mode of this class cannot reach the target on the assembled model: calibrate
        # the class on one span on rigid bearings instead, then the others again.
        bad = [b or n for b, n in zip(bad, new)]
        u = np.where(bad, span_level(bad), u)
    fallback = {c: "single span on rigid bearings" for c, b in zip(_SPAN_CLASSES, bad) if b}
    status = ["span-level" + (" (assembled-model target infeasible)" if basis == "assembled" else "")
              if b else s for s, b in zip(status, bad)]
    s = np.exp(u)
    section = dataclasses.replace(sec0, EI_vertical=float(sec0.EI_vertical * s[0]),
                                  GJ=float(sec0.GJ * s[1]), EI_lateral=float(sec0.EI_lateral * s[2]))
    f_final = ev(u)
    frac_final = [ev.fraction(u, c) for c in range(3)]
    info = dict(
        basis=basis,
        iterations=len(history) + (len(ev1.history) if ev1 is not None else 0),
        eigen_solutions=ev.n_solves + (ev1.n_solves if ev1 is not None else 0),
        history=history,
        status=dict(zip(_SPAN_CLASSES, status)),
        fallback=fallback,
        closed_form=sec0,
        scale=dict(zip(_SPAN_CLASSES, s)),
        uncalibrated_frequencies=dict(zip(_SPAN_CLASSES, f_closed_form)),
        calibrated_frequencies=dict(zip(_SPAN_CLASSES, f_final)),
        calibrated_fractions=dict(zip(_SPAN_CLASSES, frac_final)),
    )
    # A fallback is part of the result: it is recorded in ``info["fallback"]`` (shown by
    # ``pemvbi case check``) rather than warned about on every run.
    return section, info


@functools.lru_cache(maxsize=32)
def _calibrate_cached(p: BridgeParameters, tol: float, max_iter: int, basis: str):
    try:
        return _calibrate(p, tol, max_iter, basis)
    except BridgeModelError as exc:  # as much a result of the parameters as a section: kept too
        return exc


def _calibrated(p: BridgeParameters, tol: float, max_iter: int, basis: str):
    """(section, report) of :func:`_calibrate`, cached; a BridgeModelError, cached, raised anew."""
    result = _calibrate_cached(p, float(tol), int(max_iter), str(basis))
    if isinstance(result, BridgeModelError):
        raise BridgeModelError(result.keys, result.reason)
    return result


def calibrate_section(p: BridgeParameters, tol: float = 1e-8, max_iter: int = 30,
                      basis: str = "assembled") -> SpanSection:
    """Span section whose model meets the three target frequencies to ``tol`` (relative).

    basis="assembled" (default): on the assembled bridge (the lowest mode of each strain-energy
    class); a class whose target cannot be reached that way is calibrated on one span on rigid
    bearings instead, recorded in :func:`calibration_report`.  basis="span": all
    three on one span on rigid bearings (the span-level reading of "frequencies are assigned to
    the span beams", Zhang et al. 2021, Section 3)."""
    return _calibrated(p, tol, max_iter, basis)[0]


def calibration_report(p: BridgeParameters, tol: float = 1e-8, max_iter: int = 30,
                       basis: str = "assembled") -> dict:
    """Details of :func:`calibrate_section`: number of eigen-solutions, history (scale factors on
    the closed-form stiffnesses and class frequencies/energy fractions per partition solve), status
    per class, fallbacks, the closed-form section, and the class frequencies of the assembled model
    with the closed-form section and after calibration."""
    return _calibrated(p, tol, max_iter, basis)[1]


# --------------------------------------------------------------------------------------------
# modes and deck interpolation
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _DeckSegments:
    """Piecewise description of the deck line: beam elements (Hermite) and gaps (linear)."""

    x0: np.ndarray        # (n_seg,) start of each segment, ascending
    length: np.ndarray    # (n_seg,)
    hermite: np.ndarray   # (n_seg,) bool: True within a beam, False across a gap
    values: np.ndarray    # (n_seg, 12, n_modes): the 6 DOFs of the start node then of the end node


def _per_segment(W: np.ndarray, s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """out[p] = W[p] @ values[s[p]] for weights W (P, k, 12) on segments s (P,), values
    (n_seg, 12, n_modes): one product per segment present, without gathering a (P, 12, n_modes)
    copy of the nodal values (the rail table asks for 10^5 points)."""
    P, k = W.shape[:2]
    out = np.empty((P, k, values.shape[-1]))
    order = np.argsort(s, kind="stable")
    for idx in np.split(order, np.flatnonzero(np.diff(s[order])) + 1):
        if idx.size:
            out[idx] = (W[idx].reshape(-1, 12) @ values[s[idx[0]]]).reshape(idx.size, k, -1)
    return out


def _section_weights(xi: np.ndarray, Le: np.ndarray, herm: np.ndarray) -> np.ndarray:
    """(P, 6, 12) weights mapping the 12 nodal values of a segment (6 DOFs of its start node, then
    of its end node) to ux, uy, uz, rx, ry, rz at local coordinate xi ∈ [0, 1].

    Beam segments (herm True): cubic Hermite N1..N4 for uy (slope +rz) and uz (slope −ry), their
    derivatives for rz = duy/dx and ry = −duz/dx, linear for ux and rx.  Gap segments: linear for
    all six."""
    P = len(xi)
    W = np.zeros((P, 6, 12))
    x, L = xi, Le
    h = herm.astype(float)
    g = 1.0 - h
    x2 = x * x
    x3 = x2 * x
    a, b = 1.0 - x, x
    N1, N2, N3, N4 = 1 - 3 * x2 + 2 * x3, x - 2 * x2 + x3, 3 * x2 - 2 * x3, x3 - x2
    D1 = (6 * x2 - 6 * x) / L          # dN1/dx (per metre)
    D2, D4 = 1 - 4 * x + 3 * x2, 3 * x2 - 2 * x   # dN2/dξ, dN4/dξ (N2 L, N4 L multiply slopes)
    W[:, 0, 0], W[:, 0, 6] = a, b
    W[:, 3, 3], W[:, 3, 9] = a, b
    # uy (duy/dx = rz)
    W[:, 1, 1], W[:, 1, 5] = h * N1 + g * a, h * N2 * L
    W[:, 1, 7], W[:, 1, 11] = h * N3 + g * b, h * N4 * L
    # uz (duz/dx = -ry)
    W[:, 2, 2], W[:, 2, 4] = h * N1 + g * a, -h * N2 * L
    W[:, 2, 8], W[:, 2, 10] = h * N3 + g * b, -h * N4 * L
    # ry = -duz/dx
    W[:, 4, 2], W[:, 4, 4] = -h * D1, h * D2 + g * a
    W[:, 4, 8], W[:, 4, 10] = h * D1, h * D4 + g * b
    # rz = duy/dx
    W[:, 5, 1], W[:, 5, 5] = h * D1, h * D2 + g * a
    W[:, 5, 7], W[:, 5, 11] = -h * D1, h * D4 + g * b
    return W


@dataclass(frozen=True, eq=False)
class BridgeModes:
    """Modal model of the bridge (mass-normalised modes below ``parameters.mode_cutoff``).

    Extra fields beyond the public contract: ``energy_fractions`` (n_modes, len(CLASSES)) strain
    energy fractions per class, ``dominant`` (n_modes,) 1-based span (or pier, for pier modes)
    with the largest strain energy, ``shapes_full`` (n_full, n_modes) the modes on all FE DOFs,
    ``fe`` the FE model, ``calibration`` the calibration report.
    """

    parameters: BridgeParameters
    section: SpanSection
    frequencies_hz: np.ndarray   # (n_modes,)
    damping: np.ndarray          # (n_modes,) modal damping coefficients c_i = a0 + a1 ω_i², 1/s
    descriptions: tuple[str, ...]
    deck_start: float            # x of the first beam end (0.0)
    deck_end: float              # x of the last beam end
    energy_fractions: np.ndarray = field(default=None, repr=False)
    dominant: np.ndarray = field(default=None, repr=False)
    shapes_full: np.ndarray = field(default=None, repr=False)
    fe: FEModel = field(default=None, repr=False)
    calibration: dict = field(default=None, repr=False)
    _segments: _DeckSegments = field(default=None, repr=False)

    def __getstate__(self):
        """Pickled without ``fe`` (None after unpickling; ``bridge_modes(parameters)`` has it):
        its dense FE matrices are two thirds of a model sent to a worker process, which uses the
        modes only."""
        state = dict(self.__dict__)
        state["fe"] = None
        return state

    @property
    def n_modes(self) -> int:
        return len(self.frequencies_hz)

    @property
    def omegas(self) -> np.ndarray:
        """Circular frequencies ω_i = 2π f_i (rad/s)."""
        return 2.0 * math.pi * self.frequencies_hz

    @property
    def damping_ratios(self) -> np.ndarray:
        """ζ_i = c_i / (2 ω_i)."""
        return self.damping / (2.0 * self.omegas)

    def _locate(self, x):
        x = np.atleast_1d(np.asarray(x, dtype=float)).ravel()
        seg = self._segments
        inside = (x >= self.deck_start) & (x <= self.deck_end)
        s = np.clip(np.searchsorted(seg.x0, x, side="right") - 1, 0, len(seg.x0) - 1)
        xi = np.clip((x - seg.x0[s]) / seg.length[s], 0.0, 1.0)
        return x, inside, s, xi

    def section_shapes(self, x) -> np.ndarray:
        """(6, len(x), n_modes): ux, uy, uz, rx, ry, rz at the section centre at deck position(s) x
        (same interpolation as :meth:`track_shapes`; zero outside [deck_start, deck_end])."""
        x, inside, s, xi = self._locate(x)
        seg = self._segments
        W = _section_weights(xi, seg.length[s], seg.hermite[s])
        W[~inside] = 0.0
        return _per_segment(W, s, seg.values).transpose(1, 0, 2)

    def track_shapes(self, x) -> np.ndarray:
        """Mode shapes at the track above deck position(s) x: array (3, len(x), n_modes):
        [0] vertical displacement at the track centre  = uz + e*rx,
        [1] lateral displacement at the rail top       = uy - h*rx,
        [2] roll (rotation about x)                    = rx.
        Zero outside [deck_start, deck_end]. Within a beam: cubic Hermite interpolation of uz, uy
        from the nodal translations and bending rotations (sign-consistent: duz/dx = -ry, duy/dx = rz),
        linear interpolation of rx. Across a gap between two beam ends: linear interpolation between
        the two beam-end values (the rail bridges the gap)."""
        x, inside, s, xi = self._locate(x)
        seg = self._segments
        W = _section_weights(xi, seg.length[s], seg.hermite[s])
        e, h = self.parameters.eccentricity, self.parameters.track_height
        Wt = np.empty((len(x), 3, 12))
        Wt[:, 0] = W[:, 2] + e * W[:, 3]
        Wt[:, 1] = W[:, 1] - h * W[:, 3]
        Wt[:, 2] = W[:, 3]
        Wt[~inside] = 0.0
        return _per_segment(Wt, s, seg.values).transpose(1, 0, 2)

    def midspan(self, span: int) -> float:
        """x of mid-span of ``span`` (1-based)."""
        p = self.parameters
        if not 1 <= int(span) <= p.n_spans:
            raise ValueError(f"span must be in 1..{p.n_spans}")
        return p.span_start(int(span) - 1) + p.overhang + 0.5 * p.span_length

    def bearings(self) -> np.ndarray:
        """x of all bearings, ascending (2 per span)."""
        p = self.parameters
        return np.array([p.span_start(k) + p.overhang + j * p.span_length
                         for k in range(p.n_spans) for j in (0, 1)])

    def modes_of_class(self, cls: str) -> np.ndarray:
        """Indices of the modes whose dominant strain-energy class is ``cls`` (a key of CLASSES)."""
        j = CLASSES.index(cls)
        fr = self.energy_fractions
        return np.nonzero((fr.argmax(axis=1) == j) & (fr[:, j] > DOMINANCE))[0]


def _deck_segments(fe: FEModel, shapes_full: np.ndarray) -> _DeckSegments:
    x0, length, herm, a_nodes, b_nodes = [], [], [], [], []
    for k, idx in enumerate(fe.span_nodes):
        xs = fe.nodes[idx, 0]
        for a, b, xa, xb in zip(idx[:-1], idx[1:], xs[:-1], xs[1:]):
            x0.append(xa); length.append(xb - xa); herm.append(True)
            a_nodes.append(a); b_nodes.append(b)
        if k + 1 < len(fe.span_nodes):
            nxt = fe.span_nodes[k + 1]
            xa, xb = xs[-1], fe.nodes[nxt[0], 0]
            if xb - xa > 1e-12:
                x0.append(xa); length.append(xb - xa); herm.append(False)
                a_nodes.append(idx[-1]); b_nodes.append(nxt[0])
    a_nodes, b_nodes = np.array(a_nodes), np.array(b_nodes)
    d = np.arange(6)
    dofs = np.concatenate([6 * a_nodes[:, None] + d, 6 * b_nodes[:, None] + d], axis=1)
    values = np.ascontiguousarray(shapes_full[dofs])            # (n_seg, 12, n_modes)
    values.flags.writeable = False
    return _DeckSegments(np.array(x0), np.array(length), np.array(herm, dtype=bool), values)


def _describe(fe: FEModel, fractions: np.ndarray, shapes_full: np.ndarray):
    # per-element strain energy -> dominant span / pier
    phi_e = shapes_full[fe.element_dofs]                         # (n_el, 12, n_modes)
    E_el = np.einsum("eim,eij,ejm->em", phi_e, fe.element_K, phi_e)
    p = fe.parameters
    n_sp, n_pi = p.n_spans, max(p.n_spans - 1, 0)
    E_span = np.zeros((n_sp, shapes_full.shape[1]))
    E_pier = np.zeros((max(n_pi, 1), shapes_full.shape[1]))
    np.add.at(E_span, fe.element_owner[fe.element_kind == 0], E_el[fe.element_kind == 0])
    if n_pi:
        np.add.at(E_pier, fe.element_owner[fe.element_kind == 1], E_el[fe.element_kind == 1])
    descriptions, dominant = [], []
    for i in range(shapes_full.shape[1]):
        j = int(fractions[i].argmax())
        cls = CLASSES[j]
        if cls == "pier":
            where = int(E_pier[:, i].argmax()) + 1
        else:
            where = int(E_span[:, i].argmax()) + 1
        if fractions[i, j] > DOMINANCE:
            tag = f"{CLASS_NAMES[cls]} ({'pier' if cls == 'pier' else 'span'} {where})"
        else:
            where = int(E_span[:, i].argmax()) + 1
            tag = f"mixed (span {where})"
        descriptions.append(tag)
        dominant.append(where)
    return tuple(descriptions), np.array(dominant)


@functools.lru_cache(maxsize=16)
def bridge_modes(p: BridgeParameters, calibration: str = "assembled") -> BridgeModes:
    """Calibrate the span section (:func:`calibrate_section` with ``basis=calibration``), solve the
    eigenproblem of the assembled model, keep the modes below ``p.mode_cutoff`` (mass-normalised),
    classify them and add Rayleigh modal damping.

    Pure function of its arguments (cached); the returned arrays are read-only. It runs on one
    BLAS thread, so that the modes are the same bits in every process (a worker of any pool
    or this one): a threaded product or eigensolver rounds by how its threads split the work."""
    with threadpool_limits(1, "blas"):
        return _bridge_modes(p, calibration)


def _bridge_modes(p: BridgeParameters, calibration: str) -> BridgeModes:
    section, info = _calibrated(p, 1e-8, 30, calibration)
    fe = build_fe(p, section)
    f, phi = _eig_partitioned(fe, fe.K, p.mode_cutoff)
    keep = f < p.mode_cutoff
    if not keep.any():
        lowest = float(_eig_partitioned(fe, fe.K, None)[0][0])
        raise BridgeModelError(("mode_cutoff",), f"no bridge mode below the cutoff: it must be > the "
                                                 f"lowest mode, {lowest:.6g} Hz")
    f, phi = f[keep], phi[:, keep]
    shapes_full = fe.T @ phi
    # deterministic sign: largest |component| positive
    imax = np.abs(shapes_full).argmax(axis=0)
    sgn = np.sign(shapes_full[imax, np.arange(len(f))])
    sgn[sgn == 0] = 1.0
    phi, shapes_full = phi * sgn, shapes_full * sgn
    fractions = strain_energy_fractions(fe.K_components, phi)
    descriptions, dominant = _describe(fe, fractions, shapes_full)
    a0, a1 = rayleigh_coefficients(p.damping_ratio, *p.rayleigh_frequencies)
    w = 2.0 * math.pi * f
    damping = a0 + a1 * w**2
    for arr in (f, damping, fractions, dominant, shapes_full):
        arr.flags.writeable = False
    segments = _deck_segments(fe, shapes_full)
    x_first = fe.nodes[fe.span_nodes[0][0], 0]
    x_last = fe.nodes[fe.span_nodes[-1][-1], 0]
    return BridgeModes(
        parameters=p, section=section, frequencies_hz=f, damping=damping,
        descriptions=descriptions, deck_start=float(x_first), deck_end=float(x_last),
        energy_fractions=fractions, dominant=dominant, shapes_full=shapes_full, fe=fe,
        calibration=info, _segments=segments,
    )

"""Tests of pem.beam and pem.bridge (the FE bridge of Zhang et al. (2021), Table 3, reduced to modes).

Closed forms: docs/paper_corrections.md, section 4 (simply supported beam frequencies) and the static mid-span deflection
P L³ / (48 EI).  Mesh tolerances: for the consistent-mass cubic Hermite beam element the relative
frequency error is ≈ (k h)⁴ / 1440 with k = nπ/L and h the element length (h⁴ convergence); for the
linear torsion element with consistent mass it is ≈ (k h)² / 24 (h² convergence).  The tests allow
1.5 × these estimates and check the convergence rate under mesh refinement.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from pem import beam
from pem import bridge_calibration
from pem.bridge import BridgeModes, ModalBridge, bridge_modes
from pem.bridge_calibration import calibrate_section, calibration_report
from pem.bridge_fe import (
    CLASSES,
    BridgeModelError,
    BridgeParameters,
    SpanSection,
    build_fe,
    eigenmodes,
    rayleigh_coefficients,
    span_closed_form_section,
    strain_energy_fractions,
)
from pem.closed_forms import SimplySupportedModes

CASE_FILE = Path(__file__).resolve().parents[1] / "pem" / "data" / "paper.toml"


def modes(p: BridgeParameters, **kw) -> BridgeModes:
    """bridge_modes without the (expected, documented) lateral-calibration fallback warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return bridge_modes(p, **kw)


@pytest.fixture(scope="module")
def paper() -> BridgeModes:
    return modes(BridgeParameters())


# ------------------------------------------------------------------------------------------
# beam element
# ------------------------------------------------------------------------------------------

def test_beam_element_rigid_body_and_symmetry():
    L = 2.5
    comps = beam.local_stiffness_components(L, 3.0e11, 5.0e11, 8.0e11, 1.0e13)
    K = beam.local_stiffness(L, 3.0e11, 5.0e11, 8.0e11, 1.0e13)
    assert np.allclose(sum(comps.values()), K)
    M = beam.local_mass(L, 42000.0, 6.0e5)
    assert np.allclose(K, K.T) and np.allclose(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0
    # six rigid-body motions u = u0 + θ × r give no nodal forces
    xs = np.array([[0.0, 0.0, 0.0], [L, 0.0, 0.0]])
    for v in np.eye(6):
        t, th = v[:3], v[3:]
        d = np.concatenate([np.concatenate([t + np.cross(th, x), th]) for x in xs])
        assert np.abs(K @ d).max() < 1e-6 * np.abs(K).max()
    # total mass of the element in each translation = m L
    for dof in (0, 1, 2):
        e = np.zeros(12)
        e[[dof, 6 + dof]] = 1.0
        assert e @ M @ e == pytest.approx(42000.0 * L)
    # pier element along +z: local x' = z, y' = y, z' = -x
    R = beam.local_axes([0, 0, -15.0], [0, 0, -12.5])
    assert np.allclose(R, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    assert np.allclose(beam.local_axes([0, 0, 0], [3.0, 0, 0]), np.eye(3))


# ------------------------------------------------------------------------------------------
# 1. single simply supported span against the closed forms (no calibration)
# ------------------------------------------------------------------------------------------

def _single_span_errors(n_el: int):
    p = BridgeParameters(n_spans=1, overhang=0.0, elements_per_span=n_el)
    sec = span_closed_form_section(p)
    fe = build_fe(p, sec)
    f, phi = eigenmodes(fe.K.toarray(), fe.M.toarray(), None)
    fr = strain_energy_fractions(fe.K_components, phi)
    h = p.span_length / n_el
    out = {}
    for cls, f1, n_modes, power in (("span_vertical", p.vertical_frequency, 3, 2),
                                   ("span_lateral", p.lateral_frequency, 2, 2),
                                   ("span_torsion", p.torsional_frequency, 2, 1)):
        j = CLASSES.index(cls)
        idx = np.nonzero(fr[:, j] > 0.99)[0][:n_modes]
        assert len(idx) == n_modes
        for n, i in enumerate(idx, start=1):
            exact = f1 * n**power       # f_n = n² f_1 (bending), n f_1 (torsion)
            kh = n * math.pi * h / p.span_length
            bound = kh**4 / 1440.0 if power == 2 else kh**2 / 24.0
            out[(cls, n)] = (f[i] / exact - 1.0, bound)
    return out


def test_single_span_frequencies_match_closed_forms():
    for (cls, n), (err, bound) in _single_span_errors(16).items():
        # FE (consistent mass) is stiffer: err >= 0, and within 1.5 x the mesh estimate
        assert -1e-10 <= err <= 1.5 * bound, (cls, n, err, bound)
    errs = _single_span_errors(16)
    assert errs[("span_vertical", 1)][0] < 1e-3 * 0.01        # < 0.001 % with 16 elements


def test_single_span_mesh_convergence():
    e8, e16, e32 = (_single_span_errors(n) for n in (8, 16, 32))
    for key in e8:
        rate = "h4" if key[0] != "span_torsion" else "h2"
        r1, r2 = e8[key][0] / e16[key][0], e16[key][0] / e32[key][0]
        expected = 16.0 if rate == "h4" else 4.0
        assert r1 > 0.85 * expected and r2 > 0.85 * expected, (key, r1, r2)


# ------------------------------------------------------------------------------------------
# 2. paper bridge: calibration, classification, orthonormality
# ------------------------------------------------------------------------------------------

def test_paper_bridge_calibrated_span_modes(paper):
    p = paper.parameters
    rep = calibration_report(p)
    # vertical and torsion: calibrated on the assembled model (lowest mode of the class)
    for cls, target in (("span_vertical", p.vertical_frequency),
                        ("span_torsion", p.torsional_frequency)):
        assert rep["status"][cls] == "converged"
        idx = paper.modes_of_class(cls)
        f_first = paper.frequencies_hz[idx[0]]
        assert f_first == pytest.approx(target, rel=1e-8)
        assert rep["calibrated_frequencies"][cls] == pytest.approx(target, rel=1e-8)
    # lateral: the lowest lateral-bending-dominated mode of the assembled model cannot reach
    # 25 Hz (pier coupling: it saturates near 22 Hz and then loses its lateral-bending majority);
    # the stiffness is calibrated on one span on rigid bearings instead, and this is reported.
    assert rep["fallback"] == {"span_lateral": "single span on rigid bearings"}
    lat = paper.modes_of_class("span_lateral")
    assert 18.0 < paper.frequencies_hz[lat[0]] < p.lateral_frequency
    # the span-level lateral frequency is the target
    p1 = dataclasses.replace(p, n_spans=1)
    fe1 = build_fe(p1, paper.section)
    f1, phi1 = eigenmodes(fe1.K.toarray(), fe1.M.toarray(), 60.0)
    fr1 = strain_energy_fractions(fe1.K_components, phi1)
    j = CLASSES.index("span_lateral")
    i = np.nonzero(fr1[:, j] > 0.5)[0][0]
    assert f1[i] == pytest.approx(p.lateral_frequency, rel=1e-8)


def test_paper_bridge_lowest_modes_are_pier_modes(paper):
    f, d = paper.frequencies_hz, paper.descriptions
    assert d[0].startswith("pier")
    assert 2.0 < f[0] < 4.5
    # every mode below the first span vertical mode is a pier mode
    first_vertical = paper.modes_of_class("span_vertical")[0]
    assert first_vertical >= 4
    assert all(s.startswith("pier") for s in d[:first_vertical])
    assert np.all(np.diff(f) >= 0)


def test_paper_bridge_mode_count_and_orthonormality(paper):
    fe = paper.fe
    n = len(paper.frequencies_hz)
    assert 60 <= n <= 250
    assert paper.frequencies_hz.max() < paper.parameters.mode_cutoff
    phi = paper.shapes_full[fe.master_dofs]           # reduced-DOF shapes
    assert np.allclose(fe.T @ phi, paper.shapes_full)
    # the reduced matrices are kept sparse: a beam or pier node couples to its neighbours only
    assert all(A.nnz < 40 * fe.n_reduced for A in (fe.M, fe.K, *fe.K_components.values()))
    G = phi.T @ fe.M @ phi
    assert np.abs(G - np.eye(n)).max() < 1e-10
    Kd = phi.T @ fe.K @ phi
    w2 = (2 * np.pi * paper.frequencies_hz) ** 2
    assert np.abs(Kd - np.diag(w2)).max() < 1e-8 * w2.max()
    assert np.allclose(paper.energy_fractions.sum(axis=1), 1.0)
    assert len(paper.descriptions) == n


def test_paper_bridge_is_cached():
    """A model is built once per set of parameters (the build's cost is in benchmarks/)."""
    p = dataclasses.replace(BridgeParameters(), mode_cutoff=149.0)
    assert modes(p) is modes(p)


def test_from_case_matches_defaults():
    case = tomllib.loads(CASE_FILE.read_text())
    p = BridgeParameters.from_case(case)
    assert p == BridgeParameters()
    case["bridge"]["n_spans"] = 3
    case["track"]["height"] = 1.2
    q = BridgeParameters.from_case(case)
    assert q.n_spans == 3 and q.track_height == 1.2 and isinstance(q.rayleigh_frequencies, tuple)


# ------------------------------------------------------------------------------------------
# 3. track shapes
# ------------------------------------------------------------------------------------------

def test_track_shapes_zero_outside_and_shape(paper):
    x = np.array([-10.0, -1e-9, paper.deck_end + 1e-9, paper.deck_end + 5.0])
    s = paper.track_shapes(x)
    assert s.shape == (3, 4, len(paper.frequencies_hz))
    assert np.all(s == 0.0)
    assert paper.deck_start == 0.0
    p = paper.parameters
    assert paper.deck_end == pytest.approx(p.n_spans * (p.span_length + 2 * p.overhang + p.gap) - p.gap)
    assert np.abs(paper.track_shapes([0.0, paper.deck_end])).max() > 0   # beam ends are on the deck


def test_track_shapes_continuity_at_nodes_and_gaps(paper):
    fe = paper.fe
    xn = np.unique(fe.nodes[np.concatenate(fe.span_nodes), 0])
    xn = xn[(xn > paper.deck_start) & (xn < paper.deck_end)]
    eps = 1e-7
    a, b = paper.track_shapes(xn - eps), paper.track_shapes(xn + eps)
    scale = np.abs(paper.track_shapes(xn)).max()
    assert np.abs(a - b).max() < 1e-4 * scale
    # nodal values are reproduced exactly at span nodes
    n = fe.span_nodes[2][4]
    sec = paper.section_shapes([fe.nodes[n, 0]])[:, 0, :]
    assert np.allclose(sec, paper.shapes_full[6 * n:6 * n + 6], atol=1e-14)
    # across the gap: linear between the two beam-end values
    p = paper.parameters
    x_end, x_next = p.layout.girder_ends[0, 1], p.layout.girder_ends[1, 0]
    assert x_next - x_end == pytest.approx(p.gap)
    mid = paper.track_shapes([0.5 * (x_end + x_next)])[:, 0]
    ends = paper.track_shapes([x_end, x_next])
    assert np.allclose(mid, 0.5 * (ends[:, 0] + ends[:, 1]), atol=1e-14)


def test_track_shapes_at_bearings_follow_supports(paper):
    fe, p = paper.fe, paper.parameters
    xb = paper.bearings()
    assert len(xb) == 2 * p.n_spans
    sec = paper.section_shapes(xb)
    track = paper.track_shapes(xb)
    for k in range(p.n_spans):
        for side in (0, 1):
            j = 2 * k + side
            pier = k - 1 if side == 0 else k
            if pier < 0 or pier >= p.n_spans - 1:
                support_uz = np.zeros(len(paper.frequencies_hz))
                support_rx = np.zeros_like(support_uz)
            else:
                t = fe.pier_nodes[pier][-1]
                dx = xb[j] - fe.nodes[t, 0]
                support_uz = paper.shapes_full[6 * t + 2] - dx * paper.shapes_full[6 * t + 4]
                support_rx = paper.shapes_full[6 * t + 3]
            assert np.allclose(sec[2, j], support_uz, atol=1e-14)
            assert np.allclose(track[0, j], support_uz + p.eccentricity * support_rx, atol=1e-14)


@pytest.fixture(scope="module")
def single_span_all_modes():
    return modes(BridgeParameters(n_spans=1, mode_cutoff=1.0e6))


def test_static_midspan_deflection_from_modes(single_span_all_modes):
    m = single_span_all_modes
    p = m.parameters
    x0 = m.midspan(1)
    w2 = (2 * np.pi * m.frequencies_hz) ** 2
    phi0 = m.section_shapes([x0])[2, 0]
    EI = m.section.EI_vertical
    exact = p.span_length**3 / (48 * EI)
    w = np.sum(phi0 * phi0 / w2)
    assert w == pytest.approx(exact, rel=1e-6)         # all modes: the FE static solution
    # with the paper cutoff (150 Hz) the truncated modal sum is within 0.5 %
    m150 = modes(dataclasses.replace(p, mode_cutoff=150.0))
    phi150 = m150.section_shapes([x0])[2, 0]
    w150 = np.sum(phi150**2 / (2 * np.pi * m150.frequencies_hz) ** 2)
    assert w150 == pytest.approx(exact, rel=5e-3)
    assert w150 < w


def test_influence_line_quarter_points(single_span_all_modes):
    m = single_span_all_modes
    p = m.parameters
    L, o, EI = p.span_length, p.overhang, m.section.EI_vertical
    x0 = m.midspan(1)
    w2 = (2 * np.pi * m.frequencies_hz) ** 2
    xs = np.array([o + L / 4, o + 3 * L / 4])
    phi = m.section_shapes(np.concatenate([[x0], xs]))[2]
    w = (phi[1:] * phi[0]) @ (1.0 / w2)
    a = L / 4
    exact = a * (3 * L**2 - 4 * a**2) / (48 * EI)         # = 11 L³ / (768 EI)
    assert np.allclose(w, exact, rtol=1e-6)
    # the track-centre line with e = 0 gives the same
    m0 = modes(dataclasses.replace(p, eccentricity=0.0, track_height=0.0))
    t = m0.track_shapes(np.concatenate([[x0], xs]))[0]
    assert np.allclose((t[1:] * t[0]) @ (1.0 / (2 * np.pi * m0.frequencies_hz) ** 2), exact, rtol=1e-6)


# ------------------------------------------------------------------------------------------
# 4. Rayleigh damping
# ------------------------------------------------------------------------------------------

def test_rayleigh_coefficients():
    a0, a1 = rayleigh_coefficients(0.01, 7.0, 15.0)
    for f in (7.0, 15.0):
        w = 2 * np.pi * f
        assert (a0 + a1 * w**2) / (2 * w) == pytest.approx(0.01, rel=1e-12)
    w = 2 * np.pi * 10.0
    assert (a0 + a1 * w**2) / (2 * w) < 0.01      # below ζ between the two frequencies


def test_modal_damping_at_reference_frequencies(paper):
    zeta = paper.damping / (2 * 2 * np.pi * paper.frequencies_hz)
    assert np.allclose(paper.damping_ratios, zeta)
    for cls in ("span_vertical", "span_torsion"):      # at 7 and 15 Hz after calibration
        i = paper.modes_of_class(cls)[0]
        assert zeta[i] == pytest.approx(paper.parameters.damping_ratio, rel=1e-6)
    assert np.all(paper.damping > 0)


# ------------------------------------------------------------------------------------------
# 5. symmetry: vertical and lateral/torsional families are uncoupled
# ------------------------------------------------------------------------------------------

def test_symmetry_vertical_vs_lateral():
    m = modes(dataclasses.replace(BridgeParameters(), eccentricity=0.0, track_height=0.0))
    x = np.linspace(m.deck_start, m.deck_end, 401)
    s = m.track_shapes(x)
    peak = np.abs(s).max(axis=1)                                   # (3, n_modes)
    vert = np.concatenate([m.modes_of_class("span_vertical"), m.modes_of_class("span_axial")])
    lat = np.concatenate([m.modes_of_class("span_lateral"), m.modes_of_class("span_torsion")])
    assert len(vert) and len(lat)
    assert np.all(peak[1:, vert] <= 1e-12 * peak[0, vert])
    assert np.all(peak[0, lat] <= 1e-12 * peak[1:, lat].max(axis=0))


# ------------------------------------------------------------------------------------------
# 6. any number of spans
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n_spans", [1, 2, 3, 5])
def test_any_number_of_spans(n_spans):
    p = BridgeParameters(n_spans=n_spans)
    m = modes(p)
    assert len(m.fe.pier_nodes) == n_spans - 1
    assert m.bearings().shape == (2 * n_spans,)
    assert m.midspan(n_spans) == pytest.approx(
        (n_spans - 1) * (p.span_length + 2 * p.overhang + p.gap) + p.overhang + p.span_length / 2)
    for cls, target in (("span_vertical", p.vertical_frequency),
                        ("span_torsion", p.torsional_frequency)):
        assert m.frequencies_hz[m.modes_of_class(cls)[0]] == pytest.approx(target, rel=1e-7)
    if n_spans == 1:   # no piers: all three targets on the assembled model
        assert m.frequencies_hz[m.modes_of_class("span_lateral")[0]] == pytest.approx(25.0, rel=1e-7)
        assert calibration_report(p)["fallback"] == {}
    # mid-span node exists and the shapes are finite
    xm = m.midspan((n_spans + 1) // 2)
    assert np.any(np.isclose(m.fe.nodes[:, 0], xm) & (m.fe.nodes[:, 2] == 0))
    assert np.all(np.isfinite(m.track_shapes(np.linspace(-1, m.deck_end + 1, 50))))


def test_calibrate_section_public():
    p = BridgeParameters(n_spans=1)
    sec = calibrate_section(p)
    assert isinstance(sec, SpanSection)
    cf = span_closed_form_section(p)
    assert sec.EA == cf.EA and sec.m == cf.m and sec.I_m == cf.I_m
    # with rigid supports the calibration only removes the small overhang/mesh effect
    assert sec.EI_vertical == pytest.approx(cf.EI_vertical, rel=1e-3)
    assert sec.GJ == pytest.approx(cf.GJ, rel=1e-2)


def test_pickled_modes_keep_the_modes_not_the_fe_model(paper):
    """A BridgeModes sent to a worker process carries its modes (rail shapes equal) and drops
    the dense FE matrices (``fe`` None)."""
    import pickle

    b = pickle.loads(pickle.dumps(paper))
    assert b.fe is None and paper.fe is not None
    x = np.linspace(paper.deck_start, paper.deck_end, 37)
    np.testing.assert_array_equal(b.track_shapes(x), paper.track_shapes(x))
    np.testing.assert_array_equal(b.frequencies_hz, paper.frequencies_hz)
    assert b.descriptions == paper.descriptions


# ------------------------------------------------------------------------------------------
# 7. parameters the model cannot realise
# ------------------------------------------------------------------------------------------

def test_no_mode_below_the_cutoff_is_a_bridge_model_error():
    with pytest.raises(BridgeModelError) as info:
        bridge_modes(BridgeParameters(n_spans=2, mode_cutoff=1.0))
    assert info.value.keys == ("mode_cutoff",)
    assert "lowest mode, 2.5" in info.value.reason
    assert isinstance(info.value, RuntimeError)


def test_target_out_of_reach_names_the_target_first_and_is_cached(monkeypatch):
    """A 0.1 m overhang and a 0.3 Hz torsion target: the class frequency of the lowest torsion mode
    jumps past the target on the assembled model and on the single span."""
    p = BridgeParameters(overhang=0.1, torsional_frequency=0.3)
    with pytest.raises(BridgeModelError):
        bridge_modes(p)
    builds = []
    real = bridge_calibration.build_fe
    monkeypatch.setattr(bridge_calibration, "build_fe", lambda *a, **k: builds.append(1) or real(*a, **k))
    with pytest.raises(BridgeModelError) as info:
        bridge_modes(p)
    assert builds == []  # the failure, too, is remembered: no model is built again
    keys = info.value.keys
    assert keys[0] == "torsional_frequency"
    assert {"span_length", "torsional_inertia_per_length", "pier_height", "pier_diameter"} <= set(keys)
    assert "vertical_frequency" not in keys and "out of reach" in info.value.reason
    with pytest.raises(BridgeModelError):
        calibrate_section(p)


def test_one_span_names_no_pier():
    with pytest.raises(BridgeModelError) as info:
        bridge_modes(BridgeParameters(n_spans=1, overhang=0.1, torsional_frequency=0.3))
    assert not any(k.startswith("pier_") for k in info.value.keys)


@pytest.mark.parametrize("kind", ["fe", "closed-form"])
def test_both_bridges_implement_the_modal_bridge_protocol(kind, paper):
    """The FE bridge's modes and the closed-form simply supported span are ModalBridges: the
    attributes the integrator reads, with the documented shapes, zero off the deck."""
    if kind == "fe":
        b = paper
    else:
        b = SimplySupportedModes(length=31.5, EI=3.1e11, m=4.2e4, n_modes=6, damping_ratio=0.01)
    assert isinstance(b, ModalBridge)
    f, c = np.asarray(b.frequencies_hz), np.asarray(b.damping)
    n = f.size
    assert n > 0 and c.shape == (n,) and (np.diff(f) > 0).all() and (c >= 0).all()
    x = np.array([b.deck_start - 1.0, 0.5 * (b.deck_start + b.deck_end), b.deck_end + 1.0])
    track, section = b.track_shapes(x), b.section_shapes(x)
    assert track.shape == (3, 3, n) and section.shape == (6, 3, n)
    assert not track[:, [0, 2]].any() and np.abs(track[:, 1]).max() > 0
    assert b.deck_start < b.midspan(1) < b.deck_end
    assert not isinstance(object(), ModalBridge)

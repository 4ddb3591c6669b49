"""Unequal spans and continuous girders in the built-in FE bridge (bridge.span_lengths,
bridge.continuity, bridge.section) against closed forms: the exact natural frequencies of a
continuous Euler-Bernoulli beam on rigid supports, the fixed-fixed torsion of each span, and the
static influence line of the continuous beam under a slow crossing."""

from __future__ import annotations

import numpy as np
import pytest

from pem.bridge import bridge_modes
from pem.bridge_fe import BridgeParameters, build_fe, span_closed_form_section
from pem.bridge_layout import SpanLayout, girders_of
from pem.case import CaseError, load_case, span_layout
from pem.closed_forms import ss_beam_frequency
from pem.model import case_bridge
from pem.outputs import build_outputs
from pem.system import TrainBridgeSystem
from pem.vehicle import moving_load_unit

from beams import (EI_L, EI_V, GJ, I_M, M, SPANS, continuous_beam_frequencies, continuous_influence,
                   torsion_discrete_frequencies)


def rigid_supports(**kw) -> BridgeParameters:
    """The three spans on the stiffest piers the case allows (1 m high, 20 m across, E = 300 GPa:
    an axial stiffness E A / H of 9.4e13 N/m against the long span's 48 EI / L^3 of 5.9e8 N/m),
    no overhangs, the track on the centre line and the given section (no calibration)."""
    base = dict(span_lengths=SPANS, girders=(3,), overhang=0.0, gap=0.0, mass_per_length=M,
                torsional_inertia_per_length=I_M, EI_vertical=EI_V, EI_lateral=EI_L, GJ=GJ,
                pier_height=1.0, pier_diameter=20.0, pier_youngs_modulus=3e11,
                eccentricity=0.0, track_height=0.0, mode_cutoff=400.0, elements_per_span=16)
    return BridgeParameters(**{**base, **kw})


# --------------------------------------------------------------------------- geometry


def test_layout_of_the_paper_and_of_a_continuous_girder():
    paper = SpanLayout.from_keys(5, 31.5, (), (), 0.55, 0.10)
    k = np.arange(5)
    np.testing.assert_allclose(paper.bearings, np.c_[k * 32.7 + 0.55, k * 32.7 + 32.05], rtol=0, atol=1e-12)
    np.testing.assert_allclose(paper.pier_x, k[:4] * 32.7 + 32.65, rtol=0, atol=1e-12)
    assert paper.deck_length == pytest.approx(163.4) and not paper.continuous_at_pier.any()
    np.testing.assert_allclose(paper.pier_loads(1.0), 31.5 + 1.1)  # a span and two overhangs
    cont = SpanLayout((24.0, 32.0, 24.0, 30.0), (3, 1), 0.5, 0.1)
    np.testing.assert_allclose(cont.bearings, [[0.5, 24.5], [24.5, 56.5], [56.5, 80.5], [81.6, 111.6]])
    np.testing.assert_allclose(cont.girder_ends, [[0.0, 81.0], [81.1, 112.1]])
    np.testing.assert_allclose(cont.pier_x, [24.5, 56.5, 81.05])
    assert list(cont.continuous_at_pier) == [True, True, False]
    assert cont.midspan(2) == pytest.approx(40.5)
    assert cont.span_extent(1) == pytest.approx((0.0, 24.5)) and cont.span_extent(2) == pytest.approx((24.5, 56.5))
    assert cont.span_extent(4) == pytest.approx((81.1, 112.1))
    np.testing.assert_allclose(cont.pier_loads(1.0), [1.25 * 28.0, 1.25 * 28.0, 27.0 + 1.0])
    assert girders_of("continuous", 4) == (4,) and girders_of("simple", 2) == (1, 1)
    assert girders_of([3, 1], 4) == (3, 1)
    with pytest.raises(ValueError):
        girders_of([2, 1], 4)


def test_fe_mesh_of_a_continuous_girder():
    """One deck piece with a node at every bearing and mid-span; the inner bearings sit on their
    piers with no link (x of the bearing = x of the pier); one fixed bearing per girder."""
    p = BridgeParameters(span_lengths=(24.0, 32.0, 24.0, 30.0), girders=(3, 1), overhang=0.5,
                         gap=0.1, EI_vertical=EI_V, EI_lateral=EI_L, GJ=GJ)
    fe = build_fe(p, span_closed_form_section(p))
    assert len(fe.girder_nodes) == 2 and len(fe.span_nodes) == 4 and len(fe.pier_nodes) == 3
    x = fe.nodes[:, 0]
    np.testing.assert_allclose(x[fe.bearing_nodes], p.layout.bearings, rtol=0, atol=1e-12)
    assert fe.bearing_nodes[0, 1] == fe.bearing_nodes[1, 0]  # one node over pier 1
    for s, span in enumerate(fe.span_nodes):
        assert np.isclose(x[span], p.layout.midspan(s + 1)).any()
    np.testing.assert_allclose([x[pn[-1]] for pn in fe.pier_nodes], p.layout.pier_x, rtol=0, atol=1e-12)
    # ux is a master DOF at one bearing per girder only: the others slide
    tied_ux = [b for b in fe.bearing_nodes.ravel() if 6 * b not in set(fe.master_dofs)]
    assert sorted(set(tied_ux)) == sorted({int(fe.bearing_nodes[0, 0]), int(fe.bearing_nodes[3, 0])})


# --------------------------------------------------------------------------- frequencies


@pytest.fixture(scope="module")
def rigid():
    return bridge_modes(rigid_supports())


def _of_class(bm, cls):
    return bm.frequencies_hz[bm.modes_of_class(cls)]


def _mesh_error(f, EI, h):
    """The cubic Hermite element's eigenvalue error (k h)^4 / 720 at frequency f (Hz) for
    elements of length h: twice the frequency's, so a bound on it."""
    k = ((2 * np.pi * np.asarray(f)) ** 2 * M / EI) ** 0.25
    return (k * h) ** 4 / 720


def test_continuous_girder_frequencies_against_the_continuous_beam(rigid):
    """Every span mode below 140 Hz of the 24 + 32 + 24 m girder against the exact continuous beam.

    * Vertical bending: on the piers' axial springs E A / H (the pier's top turns freely with the
      girder, so that is all it adds), to the element's error (k h)^4 / 720.
    * Lateral bending: between the beam on springs of the pier's softest lateral stiffness,
      3 E I / H^3 (a cantilever free to turn), and on rigid supports with the element's error (the
      girder's torsion restrains the pier top's turning, so its stiffness is between).
    * Torsion: at most the discretised fixed-fixed spans' exact frequencies (the piers' twist
      only lowers them) and at least those lowered by the first-order effect of the piers'
      torsional springs G J_p / H at both ends of the shortest span, 2 GJ / (k_t L) relative.
    """
    p = rigid.parameters
    A_p, I_p = np.pi * p.pier_diameter**2 / 4, np.pi * p.pier_diameter**4 / 64
    G_p = p.pier_youngs_modulus / (2 * (1 + p.pier_poisson_ratio))
    h = max(SPANS) / p.elements_per_span
    f_max = 140.0
    found = {c: _of_class(rigid, c) for c in ("span_vertical", "span_lateral", "span_torsion")}

    exact = continuous_beam_frequencies(SPANS, EI_V, M, f_max, p.pier_youngs_modulus * A_p / p.pier_height)
    fe = found["span_vertical"][:len(exact)]
    assert len(exact) >= 10
    assert np.all(np.abs(fe / exact - 1) <= _mesh_error(exact, EI_V, h)), fe / exact - 1

    soft = continuous_beam_frequencies(SPANS, EI_L, M, f_max, 3 * p.pier_youngs_modulus * I_p / p.pier_height**3)
    stiff = continuous_beam_frequencies(SPANS, EI_L, M, f_max)
    fe = found["span_lateral"][:len(stiff)]
    assert len(stiff) >= 4 and len(soft) == len(stiff)
    assert np.all((fe >= soft) & (fe <= stiff * (1 + _mesh_error(stiff, EI_L, h)))), (soft, fe, stiff)

    upper = torsion_discrete_frequencies(SPANS, p.elements_per_span, GJ, I_M, f_max)
    k_t = G_p * np.pi * p.pier_diameter**4 / 32 / p.pier_height
    fe = found["span_torsion"][:len(upper)]
    assert len(upper) >= 12
    assert np.all((fe <= upper * (1 + 1e-12)) & (fe >= upper * (1 - 2 * GJ / (k_t * min(SPANS))))), fe / upper - 1
    # continuity stiffens the long span: its first mode is above the simply supported span's
    assert found["span_vertical"][0] > 1.05 * ss_beam_frequency(1, 32.0, EI_V, M)


def test_frequency_error_is_fourth_order_in_the_element_length():
    """The first three vertical frequencies converge to the continuous beam's on the piers'
    springs as h^4: halving the elements divides the error by 16 (between 12 and 20)."""
    p = rigid_supports()
    k_p = p.pier_youngs_modulus * np.pi * p.pier_diameter**2 / 4 / p.pier_height
    exact = continuous_beam_frequencies(SPANS, EI_V, M, 60.0, k_p)[:3]
    err = {n: np.abs(_of_class(bridge_modes(rigid_supports(elements_per_span=n)), "span_vertical")[:3] / exact - 1)
           for n in (8, 16)}
    ratio = err[8] / err[16]
    assert np.all((ratio > 12) & (ratio < 20)), (err, ratio)


def test_unequal_simple_spans_have_their_own_span_frequencies():
    """Simply supported spans of 24, 32 and 24 m on rigid supports: the vertical modes are each
    span's closed form n^2 pi / (2 L^2) sqrt(EI / m), the two 24 m spans' twice."""
    bm = bridge_modes(rigid_supports(girders=()))
    found = _of_class(bm, "span_vertical")
    exact = np.sort([ss_beam_frequency(n, L, EI_V, M) for L in SPANS for n in (1, 2)])
    np.testing.assert_allclose(found[:len(exact)], exact, rtol=1e-4)


def test_calibration_on_a_continuous_girder_meets_the_targets():
    """With no section given, the lowest vertical, torsional and lateral span modes of the
    assembled continuous girder meet the targets; a given EI_vertical is kept as given."""
    p = BridgeParameters(span_lengths=SPANS, girders=(3,))
    bm = bridge_modes(p)
    report = bm.calibration
    assert report["status"]["span_vertical"] == "converged"
    assert _of_class(bm, "span_vertical")[0] == pytest.approx(7.0, rel=1e-7)
    given = bridge_modes(BridgeParameters(span_lengths=SPANS, girders=(3,), EI_vertical=EI_V))
    assert given.section.EI_vertical == EI_V and given.calibration["status"]["span_vertical"] == "given"
    assert given.section.GJ == pytest.approx(bm.section.GJ, rel=1e-6)


# --------------------------------------------------------------------------- slow crossing


def test_slow_crossing_follows_the_continuous_beam_influence_line():
    """A 100 kN load crossing at 0.25 m/s: the mid-span deflection of the first two spans follows
    the closed-form influence line of the continuous beam. Bound, 1e-3 of the peak: the modes
    below 1500 Hz leave out < 1e-4 of the static deflection (their modal flexibility against the
    closed form), and the load's entry onto the girder leaves a free vibration of the order of
    alpha = V / (2 f_1 L) = 4e-4 of the static response. The trapezoidal rule is exact in
    statics and unconditionally stable at the 40 ms step."""
    bm = bridge_modes(rigid_supports(mode_cutoff=1500.0))
    P, V, dt = 100e3, 0.25, 0.04
    sys_ = TrainBridgeSystem(moving_load_unit([P], [0.0]), [0.0], V, dt, bm, scheme="average-acceleration")
    n = int(round(sum(SPANS) / V / dt))
    x = np.arange(n + 1) * dt * V
    for span in (1, 2):
        out = build_outputs(sys_, span=span, deck_cutoff=1.0)
        ev = out.stream()
        w = np.array([ev.evaluate(st)[out.index("bridge_disp_z"), 0] for st in sys_.integrate(n)])
        ref = -P * continuous_influence(bm.midspan(span), x, SPANS, EI_V)
        assert np.abs(ref).max() > 3e-5  # P L^3 / (48 EI) of the long span alone is 1.7e-4 m
        assert np.abs(w - ref).max() < 1e-3 * np.abs(ref).max(), (span, np.abs(w - ref).max() / np.abs(ref).max())


# --------------------------------------------------------------------------- the case


def test_case_keys_build_the_continuous_girder():
    case = load_case("paper", ["bridge.span_lengths=[24, 32, 24]", 'bridge.continuity="continuous"'])
    assert case["bridge"]["n_spans"] == 3 and case["bridge"]["span_length"] == 32.0
    bridge = case_bridge(case)
    np.testing.assert_allclose(bridge.bearings(), span_layout(case).bearings.ravel())
    assert bridge.deck_end == pytest.approx(81.1)
    assert len(bridge.deck.x) == len(np.unique(bridge.deck.x))  # one piece: no station twice


@pytest.mark.parametrize("sets, needle", [
    (["bridge.continuity=[2, 2]"], "bridge.continuity = [2, 2]: the spans of the girders must sum to bridge.n_spans = 5"),
    (["bridge.span_lengths=[24, 32]", "bridge.continuity=[3]"], "(the count of bridge.span_lengths)"),
    (["bridge.continuity=[0, 5]"], "a list of positive integers"),
    (['bridge.continuity="continous"'], 'one of "simple", "continuous"'),
    (["bridge.span_lengths=[24, 3]"], "bridge.span_lengths = [24, 3]: must be a list of at most 2000 numbers, each in [5, 200] (m)"),
    (["bridge.span_lengths=[6, 32]", "bridge.overhang=2"], "at most a quarter of the shortest of bridge.span_lengths = 6.0 m"),
    (["bridge.section={EI=1e11}"], "bridge.section.EI = 100000000000.0: unknown stiffness; allowed: EI_vertical, EI_lateral, GJ"),
    (["bridge.section={GJ=-1.0}"], "bridge.section.GJ = -1.0: must be a number in [10000, 1e17] (N*m^2)"),
    (["bridge.section={EI_vertical=1e6}"], "bridge.section.EI_vertical = 1000000.0: out of reach"),
    (["bridge.section=3"], "bridge.section = 3: must be an inline table"),
])
def test_bad_span_keys_are_one_line_errors(sets, needle):
    with pytest.raises(CaseError) as exc:
        load_case("paper", sets)
    assert needle in str(exc.value) and "\n" not in str(exc.value), str(exc.value)

"""The waves of a viaduct's chain of piers (pem.chain_waves), against the finite-element model
they come from: a long chain's forced response, the modes of a finite bridge, reciprocity and the
first-order law of damping, and what they say of a window."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from pem import model as model_mod
from pem.bridge_fe import build_fe, plane_partitions, rayleigh_coefficients
from pem.case import load_case
from pem.chain_waves import PLANES, ChainWaves, ChainCell, chain_waves

#: Piers that barely move (tests/test_viaduct.py): the spans are uncoupled.
STIFF_PIERS = ("bridge.pier_height=1", "bridge.pier_diameter=20", "bridge.pier_youngs_modulus=3e11")


@pytest.fixture(scope="module")
def paper():
    """The paper's bridge: its parameters and calibrated section."""
    b = model_mod.case_bridge(load_case("paper", []))
    return b.parameters, b.section


def least_wave(cell: ChainCell, plane: str, f_hz: float):
    """The wave of least attenuation travelling to +x (|λ| < 1): (λ, φ), and the next
    attenuation of that direction."""
    lam, phi = cell.waves(plane, f_hz)
    ahead = np.flatnonzero(np.abs(lam) < 1)
    alpha = -np.log(np.abs(lam[ahead]))
    order = ahead[np.argsort(alpha)]
    return lam[order[0]], phi[:, order[0]], float(np.sort(alpha)[1])


def pier_tops_response(p, section, n_spans: int, pier: int, f_hz: float) -> np.ndarray:
    """(uy, rx, rz) of every pier top (by x) of a chain of ``n_spans`` spans between end piers
    under a unit lateral force at pier top ``pier`` (0-based) at ``f_hz`` (direct solve of
    (C.1)), (n_piers, 3)."""
    p = dataclasses.replace(p, n_spans=n_spans, end_piers=(True, True))
    fe = build_fe(p, section)
    a0, a1 = rayleigh_coefficients(p.damping_ratio, *p.rayleigh_frequencies)
    w = 2 * math.pi * f_hz
    D = ((1 + 1j * w * a1) * fe.K - (w * w - 1j * w * a0) * fe.M).tocsc()
    reduced = -np.ones(fe.n_full, int)
    reduced[fe.master_dofs] = np.arange(fe.master_dofs.size)
    tops = sorted((int(nodes[-1]) for nodes in fe.pier_nodes), key=lambda t: fe.nodes[t, 0])
    force = np.zeros(fe.n_reduced, complex)
    force[reduced[6 * tops[pier] + 1]] = 1.0
    u = spla.splu(D).solve(force)
    return np.array([[u[reduced[6 * t + d]] for d in (1, 3, 5)] for t in tops])


def test_a_forced_chain_falls_from_pier_to_pier_as_its_least_attenuated_wave(paper):
    """A viaduct of 80 spans driven laterally at its middle pier at 4 Hz (direct solve of the
    finite-element model, Eq. (C.1)): from pier to pier ahead of the force its pier tops' motion
    is the least attenuated wave of Eq. (C.3), λ and φ, once the faster-decaying waves are gone.
    The bound is what the model says is left of the others at pier k: the next wave's share,
    exp(-(α2 - α1) k), and the far end's reflection, exp(-2 α1 (40 - k)) (both with a factor 10
    for their amplitudes at the source and the end), and the solve's rounding."""
    p, section = paper
    zeta, f, n = 0.05, 4.0, 80  # the damping shortens the reflection: any damping obeys (C.3)
    p = dataclasses.replace(p, damping_ratio=zeta)
    source = n // 2
    U = pier_tops_response(p, section, n, source, f)
    lam, phi, alpha2 = least_wave(ChainCell(p, section, True), "out-of-plane", f)
    alpha1 = -math.log(abs(lam))
    for k in range(4, 13):
        bound = 10 * (math.exp(-(alpha2 - alpha1) * k) + math.exp(-2 * alpha1 * (n // 2 - k))) + 1e-6
        ratio = U[source + k + 1] / U[source + k]
        assert np.abs(ratio / lam - 1).max() < bound, (k, ratio, lam, bound)
        shape = U[source + k] / U[source + k, 0]
        assert np.abs(shape - phi / phi[0]).max() < bound * np.abs(phi / phi[0]).max(), (k, shape)


@pytest.mark.slow
def test_a_truncated_chains_error_falls_by_r1_per_span_on_each_side(paper):
    """Eq. (C.5) on a harmonic load: a chain cut w spans on each side of a pier driven laterally
    at 4 Hz (ζ = 0.05) differs there from an 80-span chain by the waves its ends send back,
    diminished by r(w): from w = 4 to w = 11 the difference falls by r(1)^7 = exp(-14 α). The
    two ends' reflections interfere with a phase that turns by 2θ per span, which moves the
    ratio of one span to the next between 0.67 and 0.74 about r(1) = 0.705, so each end of the
    range may be 10 % off: 15 % on the ratio over the range (an α 10 % off moves exp(-14 α) by
    28 %)."""
    p, section = paper
    p = dataclasses.replace(p, damping_ratio=0.05)
    f = 4.0
    alpha = least_wave(ChainCell(p, section, True), "out-of-plane", f)[0]
    alpha = -math.log(abs(alpha))
    ref = pier_tops_response(p, section, 80, 40, f)[40, 0]
    error = {w: abs(pier_tops_response(p, section, 2 * w, w, f)[w, 0] - ref) / abs(ref) for w in (4, 11)}
    assert error[4] > 0.3  # the ends' waves are most of the response at w = 4
    assert error[11] / error[4] == pytest.approx(math.exp(-14 * alpha), rel=0.15), (error, alpha)


@pytest.mark.parametrize("piers", [(), STIFF_PIERS], ids=["paper", "stiff"])
def test_each_plane_has_as_many_waves_as_its_bearings_tie_dofs(piers):
    """In plane a pier top reaches its neighbours through the bearings' vertical DOF alone (the
    spans slide on one pier each), out of plane through their lateral and torsional DOFs: one
    wave each way in plane and two out of plane at every frequency, the third infinite."""
    b = model_mod.case_bridge(load_case("paper", list(piers)))
    waves = chain_waves(b.parameters, b.section, frequencies_hz=[0.5, 3.0, 7.0, 15.0, 40.0, 140.0])
    finite = np.isfinite(waves.attenuation).sum(axis=2)
    assert np.all(finite[:, PLANES.index("in-plane")] == 1), waves.attenuation
    assert np.all(finite[:, PLANES.index("out-of-plane")] == 2), waves.attenuation


@pytest.mark.parametrize("f_hz", [0.5, 3.0, 7.0, 15.0, 40.0])
def test_waves_come_in_reciprocal_pairs(paper, f_hz):
    """Each wave has its counterpart going the other way: λ and 1/λ (the model is reciprocal).
    Compared for the waves below 5 nepers per span, every one a window could feel; a pair's
    product loses digits as exp(2 α) grows, the small member's rounding relative to the large."""
    cell = ChainCell(*paper, True)
    compared = 0
    for plane in PLANES:
        lam = cell.waves(plane, f_hz)[0]
        lam = lam[np.isfinite(lam) & (np.abs(np.log(np.abs(lam))) < 5)]
        compared += len(lam)
        for x in lam:
            assert np.min(np.abs(lam * x - 1)) < 1e-6, (plane, x, lam)
    assert compared >= 2


@pytest.mark.slow
def test_the_piers_of_a_finite_bridge_sway_in_the_pass_band_of_its_chain():
    """Without damping the chain passes out-of-plane waves in one band below 7 Hz and stops them
    outside it; the nine piers of a ten-span bridge sway out of plane in nine modes below 7 Hz,
    every one of them inside that band."""
    b = model_mod.case_bridge(load_case("paper", ["bridge.n_spans=10"]))
    f = np.linspace(1.0, 7.5, 1301)
    undamped = chain_waves(b.parameters, b.section, frequencies_hz=f, damped=False)
    passing = undamped.attenuation[:, PLANES.index("out-of-plane"), 0] < 1e-7
    edges = f[np.flatnonzero(np.diff(passing.astype(int))) + 1]
    assert len(edges) == 2, edges
    lo, hi = edges
    assert 2.4 < lo < 2.5 and 6.3 < hi < 6.6, edges  # docs/theory.md: "between about 2.4 and 6.5 Hz"
    out = plane_partitions(b.fe)["out"]
    phi = b.shapes_full[b.fe.master_dofs]
    share = (phi[out] ** 2).sum(axis=0) / (phi**2).sum(axis=0)
    swaying = b.frequencies_hz[(share > 0.5) & (b.frequencies_hz < 7.5)]
    assert len(swaying) == 9, swaying
    assert np.all((swaying > lo) & (swaying < hi)), (swaying, edges)


@pytest.mark.parametrize("f_hz", [3.0, 4.0, 5.0, 15.0])
def test_damping_attenuates_a_passing_wave_by_its_group_velocity(paper, f_hz):
    """Eq. (C.4): in a pass band the attenuation is c(ω) / (2 v_g), v_g = dω/dθ from the
    undamped phase (central difference), up to terms of second order in the damping: the gap
    falls by 4² = 16 when the damping ratio falls by 4 (between 12 and 20 allows the next
    order's share at these damping ratios)."""
    p, section = paper
    d = 1e-4 * f_hz
    undamped = ChainCell(p, section, False)
    theta = [undamped.attenuations("out-of-plane", x)[1][0] for x in (f_hz - d, f_hz + d)]
    v_g = 2 * math.pi * 2 * d / abs(theta[1] - theta[0])
    gaps = []
    for zeta in (0.01, 0.0025):
        pz = dataclasses.replace(p, damping_ratio=zeta)
        a0, a1 = rayleigh_coefficients(zeta, *pz.rayleigh_frequencies)
        w = 2 * math.pi * f_hz
        alpha = ChainCell(pz, section, True).attenuations("out-of-plane", f_hz)[0][0]
        gaps.append(alpha / ((a0 + a1 * w * w) / (2 * v_g)) - 1)
    assert abs(gaps[0]) < 0.01, gaps
    if f_hz < 6:  # the piers' sway band, docs/theory.md: "at 8 to 10 spans per second"
        assert 7.5 < v_g < 10.5, v_g
    assert 12 < gaps[0] / gaps[1] < 20, gaps


@pytest.mark.slow
def test_stiff_piers_return_nothing_and_the_papers_return_most_of_a_lateral_wave():
    """On the piers where tests/test_viaduct.py finds the window exact, no wave reaches two spans
    out and back (r(2) of Eq. (C.5) below 1e-9); on the paper's piers the out-of-plane waves come
    back from two spans with most of their amplitude, and the in-plane ones with less."""
    stiff = model_mod.case_bridge(load_case("paper", list(STIFF_PIERS)))
    waves = chain_waves(stiff.parameters, stiff.section)
    assert max(waves.returned(plane, 2) for plane in PLANES) < 1e-9, waves.least
    b = model_mod.case_bridge(load_case("paper", []))
    waves = chain_waves(b.parameters, b.section)
    assert waves.returned("out-of-plane", 2) > 0.8 > waves.returned("in-plane", 2), waves.least
    # docs/theory.md: "a lateral wave falls by e over about 30 spans", "in-plane within six spans"
    assert 25 < waves.reach("out-of-plane") < 35 and waves.reach("in-plane") < 6, waves.least
    f = waves.least["out-of-plane"][1]
    assert 2.4 < f < 6.6 or 14 < f < 16, f  # in the sway band or the spans' torsional one


def test_the_least_attenuation_is_the_least_of_a_fine_scan_around_it(paper):
    """``least`` is no larger than any grid point's attenuation, and no scan of 401 points
    over 2 % on each side of it finds less (to the minimiser's tolerance in frequency, 1e-6,
    which moves a smooth least by far less than 1e-9); window_spans_for inverts returned."""
    waves = chain_waves(*paper)
    for j, plane in enumerate(PLANES):
        alpha, f = waves.least[plane]
        assert alpha <= waves.attenuation[:, j, 0].min()
        fine = chain_waves(*paper, frequencies_hz=np.linspace(0.98 * f, 1.02 * f, 401))
        assert alpha <= fine.attenuation[:, j, 0].min() * (1 + 1e-9), (plane, alpha, fine.least[plane])
        assert waves.reach(plane) == pytest.approx(1 / alpha)
        for share in (0.5, 0.01, 1e-4):
            w = waves.window_spans_for(plane, share)
            assert waves.returned(plane, w) <= share < (waves.returned(plane, w - 1) if w > 0 else 1.0)
    df = waves.to_dataframe()
    assert len(df) == waves.attenuation.size
    assert set(df["plane"]) == set(PLANES)


def test_bad_arguments_are_refused(paper):
    p, section = paper
    with pytest.raises(ValueError, match="plane = 'vertical'"):
        ChainWaves(np.ones(1), np.ones((1, 2, 3)), np.ones((1, 2, 3)), {}).reach("vertical")
    with pytest.raises(ValueError, match="share = 1.5"):
        chain_waves(p, section, frequencies_hz=[4.0]).window_spans_for("in-plane", 1.5)
    with pytest.raises(ValueError, match="positive and increasing"):
        chain_waves(p, section, frequencies_hz=[0.0])
    with pytest.raises(ValueError, match="positive and increasing"):
        chain_waves(p, section, frequencies_hz=[4.0, 3.0])
    with pytest.raises(ValueError, match="equal simply supported"):
        chain_waves(dataclasses.replace(p, span_lengths=(30.0, 31.5)), section)

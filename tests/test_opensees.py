"""pem.bridges.opensees: the paper bridge modelled in OpenSeesPy (docs/examples), read through
its modal file, is the built-in bridge; the command's bad input is one line with exit status 2."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize

import pem
from pem.bridges.modal_file import read_modal_file
from pem.deck_line import DeckLine
from pem.bridges.opensees import rayleigh_ratios
from pem.model import case_bridge
from beams import EI_L, EI_V, GJ, I_M, M, continuous_beam_frequencies, continuous_influence, torsion_discrete_frequencies
from montecarlo.gates import accuracy_gates
from montecarlo.runner import run_mc
from pem.outputs import build_outputs
from pem.system import TrainBridgeSystem
from pem.vehicle import moving_load_unit

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "docs" / "examples" / "opensees_paper_bridge.py"
CONTINUOUS = REPO / "docs" / "examples" / "opensees_continuous_girder.py"
#: The case of the continuous girder of CONTINUOUS, built in: on piers 1 m high and 20 m across
#: (the stiffest the case allows: their axial and torsional compliance shifts a frequency by
#: < 5e-5, see tests/test_continuous.py), with the script's section.
GIRDER = {"bridge.span_lengths": [24.0, 32.0, 24.0], "bridge.continuity": "continuous", "bridge.overhang": 0.0,
          "bridge.gap": 0.0, "bridge.section": {"EI_vertical": 4.0e11, "EI_lateral": 5.0e12, "GJ": 4.0e11},
          "bridge.pier_height": 1.0, "bridge.pier_diameter": 20.0, "bridge.pier_youngs_modulus": 3e11,
          "bridge.damping_ratio": 0.01, "bridge.rayleigh_frequencies": [7.0, 15.0]}


def _pemvbi(*args, cwd):
    return subprocess.run([sys.executable, "-m", "reliability.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.fixture(scope="module")
def modal(tmp_path_factory):
    """``pemvbi bridge from-opensees`` of the example: its modes with Rayleigh damping of 1 % at
    7 and 15 Hz, the paper case's."""
    out = tmp_path_factory.mktemp("opensees")
    r = _pemvbi("bridge", "from-opensees", str(SCRIPT), "--modes", "130", "--damping-ratio", "0.01",
                "--rayleigh-frequencies", "7", "15", "--out", str(out), cwd=out)
    assert r.returncode == 0, r.stderr + r.stdout
    return out / "bridge_modes.nc"


@pytest.fixture(scope="module")
def continuous(tmp_path_factory):
    """``pemvbi bridge from-opensees`` of the continuous girder, Rayleigh damping as GIRDER's."""
    out = tmp_path_factory.mktemp("continuous")
    r = _pemvbi("bridge", "from-opensees", str(CONTINUOUS), "--modes", "160", "--damping-ratio", "0.01",
                "--rayleigh-frequencies", "7", "15", "--out", str(out), cwd=out)
    assert r.returncode == 0, r.stderr + r.stdout
    return out / "bridge_modes.nc"


def test_opensees_continuous_girder_against_the_continuous_beam(continuous):
    """Every mode below 140 Hz of the OpenSees girder on rigid supports is one of the closed
    forms: vertical and lateral bending of the continuous beam (to the element's error
    (k h)^4 / 720, tests/test_continuous.py), torsion of each fixed-fixed span exactly as linear elements
    with consistent mass discretise them (to 1e-9), and the girder's axial modes (fixed at the first
    support, free at the far end: (2n - 1) c / (4 L)) to the linear element's error (k h)^2 / 24
    (consistent mass above, lumped below)."""
    spans, f_max, h = (24.0, 32.0, 24.0), 140.0, 2.0   # h: the longest element, 32 m / 16
    bridge = read_modal_file(continuous, eccentricity=0.0, track_height=0.0)
    f = bridge.frequencies_hz[bridge.frequencies_hz < f_max]

    def bend(EI):
        exact = continuous_beam_frequencies(spans, EI, M, f_max)
        k = ((2 * np.pi * exact) ** 2 * M / EI) ** 0.25
        return exact, (k * h) ** 4 / 720

    c = np.sqrt(3.2e11 / M)  # the axial wave speed, sqrt(EA / m)
    axial = (2 * np.arange(1, 20) - 1) * c / (4 * 80.0)
    axial = axial[axial < f_max]
    torsion = torsion_discrete_frequencies(spans, 16, GJ, I_M, f_max)
    families = [bend(EI_V), bend(EI_L), (torsion, np.full(len(torsion), 1e-9)),
                (axial, (2 * np.pi * axial / c * h) ** 2 / 24)]
    exact = np.concatenate([e for e, _ in families])
    tol = np.concatenate([t for _, t in families])
    assert len(f) == len(exact), (f, exact)
    # each closed form has its own model mode within its tolerance: one to one, nearest in log f
    # per tolerance (the axial modes' larger error can change the order of the two lists)
    rows, cols = scipy.optimize.linear_sum_assignment(np.abs(np.log(f[None, :] / exact[:, None])) / tol[:, None])
    err = np.abs(f[cols] / exact[rows] - 1)
    assert np.all(err <= tol[rows]), np.c_[exact[rows], f[cols], err, tol[rows]]


RAIL_SCRIPT = """import runpy
import openseespy.opensees as ops
girder = runpy.run_path({example!r})
DECK_NODES, BEARINGS = girder["DECK_NODES"], girder["BEARINGS"]
RAIL_NODES = [[]]
for node in DECK_NODES[0]:  # the rail top at (e, h) = (2.5, 1.5) m, rigidly on the section
    ops.node(100000 + node, ops.nodeCoord(node)[0], 2.5, 1.5)
    ops.rigidLink("beam", node, 100000 + node)
    RAIL_NODES[0].append(100000 + node)
ops.constraints("Transformation")
"""


def test_opensees_rail_nodes_give_the_rail_top_lateral(tmp_path):
    """RAIL_NODES on rigid links at the rail top: the file's uy_rail is uy - h rx of the section
    at every station (to round-off), so the track's shapes are those of the section's."""
    script = tmp_path / "girder_with_rails.py"
    script.write_text(RAIL_SCRIPT.format(example=str(CONTINUOUS)), encoding="utf-8")
    r = _pemvbi("bridge", "from-opensees", str(script), "--modes", "20", "--out", str(tmp_path), cwd=tmp_path)
    assert r.returncode == 0, r.stderr + r.stdout
    bridge = read_modal_file(tmp_path / "bridge_modes.nc", eccentricity=2.5, track_height=1.5)
    uy, rx = bridge.deck.shapes[:, 1, :], bridge.deck.shapes[:, 3, :]
    scale = np.abs(uy - 1.5 * rx).max()
    np.testing.assert_allclose(bridge.deck.rail, uy - 1.5 * rx, rtol=0, atol=1e-12 * scale)
    x = np.linspace(0.0, 80.0, 801)
    assert bridge.deck.rail is not None
    np.testing.assert_allclose(bridge.track_shapes(x), _without_rail(bridge).track_shapes(x), rtol=0, atol=1e-12 * scale)


def _without_rail(bridge):
    """The bridge with the same stations and no rail-top lateral."""
    deck = bridge.deck
    return dataclasses.replace(bridge, deck=DeckLine.from_stations(deck.x, deck.piece, deck.shapes))


def test_slow_crossing_of_the_opensees_girder_follows_the_influence_line(continuous):
    """The OpenSees girder through its modal file (all 160 modes, to 2 kHz): a 100 kN load crossing at
    0.25 m/s deflects mid-span of spans 1 and 2 as the continuous beam's influence line, within
    1e-3 of the peak (tests/test_continuous.py states the bound: modal truncation and the load's
    entry)."""
    bridge = read_modal_file(continuous, eccentricity=0.0, track_height=0.0)
    assert bridge.frequencies_hz[-1] > 1000.0
    P, V, dt = 100e3, 0.25, 0.04
    system = TrainBridgeSystem(moving_load_unit([P], [0.0]), [0.0], V, dt, bridge, scheme="average-acceleration")
    n = int(round(80.0 / V / dt))
    x = np.arange(n + 1) * dt * V
    for span in (1, 2):
        out = build_outputs(system, span=span, deck_cutoff=1.0)
        ev = out.stream()
        w = np.array([ev.evaluate(st)[out.index("bridge_disp_z"), 0] for st in system.integrate(n)])
        ref = -P * continuous_influence(bridge.midspan(span), x, (24.0, 32.0, 24.0), EI_V)
        assert np.abs(w - ref).max() < 1e-3 * np.abs(ref).max(), (span, np.abs(w - ref).max() / np.abs(ref).max())


@pytest.mark.slow
def test_pem_against_monte_carlo_on_the_opensees_girder(continuous):
    """The PEM against 100 Monte Carlo histories (seed 11) with the OpenSees girder's modes below
    150 Hz, one car, a 24-point grid: every gate passes, and with the PEM sigma 10 % too large or
    too small at least half of them fail (power check)."""
    case = pem.load_case("paper", {"train.n_cars": 1, "analysis.approach_length": 5.0, "track.n_frequencies": 24,
                                   **GIRDER, "bridge.source": "modal", "bridge.modal_file": str(continuous)})
    result = pem.run_pem(case, n_jobs=2)
    mc = run_mc(case, 100, seed=11, n_jobs=2)
    gates = accuracy_gates(result, mc)
    assert all(g.passed for g in gates), [g.as_dict() for g in gates if not g.passed]
    for scale in (1.1, 0.9):
        failed = [g.output for g in accuracy_gates(result, mc, sigma_scale=scale) if not g.passed]
        assert len(failed) >= len(gates) // 2, (scale, failed)


def test_opensees_continuous_girder_is_the_built_in_one(continuous):
    """The built-in girder of the case keys (on the stiffest piers the case allows) has the
    OpenSees girder's span modes below 140 Hz within 0.1 %, and the case reads the OpenSees
    girder's modal file: its spans are the case's."""
    base = {"train.n_cars": 1, "analysis.approach_length": 5.0, **GIRDER}
    built = case_bridge(pem.load_case("paper", base))
    span_modes = np.sort(built.frequencies_hz[np.concatenate(
        [built.modes_of_class(c) for c in ("span_vertical", "span_lateral", "span_torsion", "span_axial")])])
    from_file = case_bridge(pem.load_case("paper", {**base, "bridge.source": "modal",
                                                    "bridge.modal_file": str(continuous)}))
    f = from_file.frequencies_hz[from_file.frequencies_hz < 140.0]
    np.testing.assert_allclose(span_modes[:len(f)], f, rtol=1e-3)
    np.testing.assert_allclose(from_file.bearings(), built.bearings(), rtol=0, atol=1e-9)


def test_opensees_paper_bridge_is_the_built_in_bridge(modal):
    """Every mode below the cut-off within 0.1 % in frequency (the issue's bound), the damping the
    same Rayleigh law, and the deck shapes mass-normalised alike. Two models that differ by a
    small relative change d of the operator (measured by the largest relative frequency
    difference) mix a mode with its neighbours by d over their relative frequency gap, to first
    order: each mode's shape error times its gap stays below 2 d (omega^2 changes by 2 d)."""
    built = case_bridge(pem.load_case("paper"))
    os_bridge = read_modal_file(modal, eccentricity=2.5, track_height=1.5).below(150.0)
    assert os_bridge.n_modes == built.n_modes
    f = built.frequencies_hz
    np.testing.assert_allclose(os_bridge.frequencies_hz, f, rtol=1e-3)
    np.testing.assert_allclose(os_bridge.damping_ratios, built.damping_ratios, rtol=1e-3)
    np.testing.assert_allclose(os_bridge.deck.x, built.deck.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(os_bridge.bearings(), built.bearings(), rtol=0, atol=1e-9)
    d = np.abs(os_bridge.frequencies_hz / f - 1).max()
    a, b = built.deck.shapes, os_bridge.deck.shapes  # (station, 6, mode)
    for m in range(built.n_modes):
        gap = np.min(np.abs(np.delete(f, m) / f[m] - 1))
        sign = 1.0 if np.sum(a[:, :, m] * b[:, :, m]) >= 0 else -1.0
        err = np.linalg.norm(sign * b[:, :, m] - a[:, :, m]) / np.linalg.norm(a[:, :, m])
        assert err * gap <= 2 * d, (m, f[m], err, gap, d)


def test_rayleigh_ratios_are_the_built_in_law():
    built = case_bridge(pem.load_case("paper"))
    np.testing.assert_allclose(rayleigh_ratios(built.frequencies_hz, 0.01, 7.0, 15.0), built.damping_ratios,
                               rtol=1e-12)


@pytest.mark.slow
def test_pem_through_the_opensees_modal_file_within_one_percent(modal):
    """The PEM at 300 km/h on the OpenSees bridge: every output's sigma(t) within 1 % of the
    built-in run at every step where sigma exceeds 5 % of its maximum."""
    base = {"train.n_cars": 2, "analysis.speed_kmh": 300.0, "track.n_frequencies": 50}
    ref = pem.run_pem(pem.load_case("paper", base), psd_outputs=())
    got = pem.run_pem(pem.load_case("paper", {**base, "bridge.source": "modal", "bridge.modal_file": str(modal)}),
                      psd_outputs=())
    assert got.names == ref.names
    mask = ref.std > 0.05 * ref.std.max(axis=1, keepdims=True)
    rel = np.abs(got.std[mask] / ref.std[mask] - 1)
    assert rel.max() < 0.01, rel.max()


@pytest.mark.parametrize("args, needle", [
    (["missing.py"], "OpenSees script 'missing.py': file not found"),
    ([str(SCRIPT), "--deck-nodes", "1:17", "999:1000"], "deck node 999: not a node of the OpenSees model"),
    ([str(SCRIPT), "--deck-nodes", "5"], "'5': a girder needs at least 2 deck nodes"),
    ([str(SCRIPT), "--bearings", "1.0"], "'1.0': must be X1,X2"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    """A bad script or node is one line ``pemvbi: error: ...``; a malformed option is argparse's
    usage error, as for every command; exit status 2 and no file either way."""
    r = _pemvbi("bridge", "from-opensees", *args, "--out", "o", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.startswith("pemvbi") and "error:" in x]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "o" / "bridge_modes.nc").exists()

"""The viaduct's moving window (pem.viaduct): where it stands at each step, its kinds of window,
the case's keys, and the windowed run against the model of every span.

The reference is the model of every span with the window's section given (the window calibrates
its section on a bridge of its own length), so that the two differ by the window alone.  The
windowed outputs are compared while their span is in the window (outside it they are zero by
definition); sigma(t) relative to the output's largest sigma, the mean relative to the output's
scale max_t sqrt(mean^2 + sigma^2), both within the 0.5 % the window is asked to keep.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import reliability
from montecarlo.gates import accuracy_gates
from montecarlo.runner import run_mc
from pem import model as model_mod
from pem.bridge import BridgeModes
from pem.bridge_fe import build_fe
from pem.chain_waves import PLANES, chain_waves
from pem.case import CaseError, ParameterError, load_case
from pem.discretisation import ErrorEstimate, refined_cases
from pem.outputs import build_outputs
from pem.pseudo_excitation import PseudoExcitation, run_pem
from pem.spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES, frequency_grid, track_spectra
from pem.summary import model_summary
from pem.viaduct import KINDS, Viaduct, carried_shapes, window_size
from reliability.commands import modes_table, run_bridge_export
from reliability.comparison import history_outputs_for
from reliability.report import chain_table
from reliability.sweep import first_vertical_frequency

#: Two cars on ten spans after a 5 m approach, on a coarse grid.
TEN = ("bridge.n_spans=10", "train.n_cars=2", "analysis.approach_length=5", "track.n_frequencies=32")
#: Piers that barely move (short, stout, stiff): the spans are uncoupled.
STIFF_PIERS = ("bridge.pier_height=1", "bridge.pier_diameter=20", "bridge.pier_youngs_modulus=3e11")
#: The window's bound on sigma(t) and the mean (module docstring).
BOUND = 0.005


def windowed_and_full(*extra: str, window_spans: int = 2):
    """(windowed case, the same case of every span with the window's section given)."""
    windowed = load_case("paper", [*TEN, *extra, f"bridge.window_spans={window_spans}"])
    sec = model_mod.case_bridge(windowed).modes.section
    given = f"bridge.section={{EI_vertical={sec.EI_vertical!r}, EI_lateral={sec.EI_lateral!r}, GJ={sec.GJ!r}}}"
    return windowed, load_case("paper", [*TEN, *extra, given])


def window_errors(windowed: dict, full: dict) -> dict[str, tuple[float, float]]:
    """Per output, (sigma error, mean error) of the windowed PEM against the full one while the
    output's span is in the window (module docstring)."""
    rw, rf = run_pem(windowed), run_pem(full)
    model = model_mod.build_model(windowed)
    starts = np.array([model.system.window_start(t) for t in model.times])
    out = {}
    for i, name in enumerate(rf.names):
        sw, sf, mw, mf = (np.asarray(a)[i] for a in (rw.std, rf.std, rw.mean, rf.mean))
        inside = model.outputs.in_window(name, starts)
        scale = np.sqrt(mf**2 + sf**2).max()
        out[name] = (np.abs(sw - sf)[inside].max() / sf.max(), np.abs(mw - mf)[inside].max() / scale)
    return out


@pytest.mark.parametrize("rigid", [False, True])
def test_an_output_names_the_span_whose_motion_it_is(rigid):
    """A span's deck row is its own span's, the other bridge outputs the reported span's
    (outputs.span), the vehicle's outputs no span's; on a rigid bridge none is a span's."""
    case = load_case("paper", ["bridge.n_spans=3", "train.n_cars=1", "analysis.approach_length=5", "outputs.span=3",
                               f"bridge.rigid={str(rigid).lower()}"])
    outs = model_mod.build_model(case).outputs
    spans = {n: outs.span_of(n) for n in outs.names}
    if rigid:
        assert set(spans.values()) == {None}
        return
    assert [spans[f"span{s}_deck_acc_z"] for s in (1, 2, 3)] == [1, 2, 3]
    assert {spans[n] for n in outs.names if n.startswith("bridge_")} == {3}
    assert {spans[n] for n in outs.names if n.startswith(("car", "ws"))} == {None}


def test_window_size_is_the_most_spans_a_train_can_load():
    """Eq. (W.1): an interval of length L' = L + 2a placed anywhere touches at most
    ceil(L' / p) + 1 spans of pitch p, and some placement touches that many."""
    p = 32.7
    rng = np.random.default_rng(np.random.SeedSequence(19))
    starts = rng.uniform(0.0, 3 * p, 20000)
    for extent, spread in ((0.0, 0.0), (42.5, 0.0), (195.0, 0.6), (65.4, 0.0), (32.1, 0.3)):
        touched = np.floor((starts + extent + 2 * spread) / p) - np.floor(starts / p) + 1
        assert window_size(extent, p, 0, spread) == touched.max()
        assert window_size(extent, p, 3, spread) == touched.max() + 6


def test_the_window_follows_the_train_and_covers_its_wheels():
    """Over a crossing the start never decreases, moves one span at a time, goes through the
    kinds first, middle, last, and every wheel load on the viaduct stays at least window_spans
    spans inside the window (except where the window meets an abutment)."""
    case = load_case("paper", [*TEN, "bridge.window_spans=2"])
    model = model_mod.build_model(case)
    system, via = model.system, model.system.viaduct
    assert isinstance(via, Viaduct) and via.n_window == 7 and via.last_start == 3
    starts = np.array([system.window_start(t) for t in model.times])
    assert starts[0] == 0 and starts[-1] == via.last_start
    assert set(np.diff(starts)) <= {0, 1}
    assert [KINDS[via.kind(k)] for k in np.unique(starts)] == ["first", "middle", "middle", "last"]
    a, w = via.load_spread, via.window_spans
    for t, k in zip(model.times, starts):
        x = system.axle_positions(t)
        on = (x + a > 0) & (x - a < via.deck_end)
        if not on.any():
            continue
        lo = int(np.clip(np.floor((x[on].min() - a) / via.pitch), 0, via.n_spans - 1))
        hi = int(np.clip(np.floor((x[on].max() + a) / via.pitch), 0, via.n_spans - 1))
        assert lo - k >= (w if k > 0 else 0)
        assert k + via.n_window - 1 - hi >= (w if k < via.last_start else 0)


def test_a_window_is_a_piece_of_the_viaduct():
    """Each kind of window, placed at a start of its kind, has the nodes and elements of the
    viaduct there: its spans, the piers between them, and its end piers where the viaduct's
    piers stand (what the shift of Eq. (W.3) matches)."""
    case = load_case("paper", [*TEN, "bridge.window_spans=2"])
    via = model_mod.case_bridge(case)
    full = build_fe(via.parameters, via.modes.section)
    key = lambda xyz: {tuple(k) for k in np.round(xyz / 1e-6).astype(np.int64)}
    for start in (0, 1, via.last_start):
        fe = via.window(start).modes.fe
        x0, x1 = fe.nodes[:, 0].min() + via.offset(start), fe.nodes[:, 0].max() + via.offset(start)
        inside = (full.nodes[:, 0] >= x0 - 1e-6) & (full.nodes[:, 0] <= x1 + 1e-6)
        assert key(fe.nodes + [via.offset(start), 0, 0]) == key(full.nodes[inside])
        assert len(fe.elements) == np.count_nonzero(inside[full.elements].all(axis=1))


def test_a_move_carries_the_shared_spans_and_extends_them_statically():
    """E Phi of Eq. (W.3) for each pair of kinds the window moves between: on the DOFs the two
    windows share, the source's modes one pitch along (exactly); on the span ahead and its pier,
    no load, K_nn u_n + K_ns u_s = 0 (to rounding), and not at rest."""
    case = load_case("paper", [*TEN, "bridge.window_spans=1"])
    via = model_mod.case_bridge(case)
    for a, b in ((0, 1), (1, 1), (1, 2)):
        src, tgt = via.windows[a].modes, via.windows[b].modes
        F = carried_shapes(src, tgt, via.pitch)
        s_fe, t_fe = src.fe, tgt.fe
        where = {tuple(k): n for n, k in enumerate(np.round(s_fe.nodes / 1e-6).astype(np.int64))}
        reduced = {dof: j for j, dof in enumerate(s_fe.master_dofs)}
        phi_s = src.shapes_full[s_fe.master_dofs]
        shared = np.zeros(t_fe.master_dofs.size, bool)
        for j, dof in enumerate(t_fe.master_dofs):
            node, d = divmod(int(dof), 6)
            n = where.get(tuple(np.round((t_fe.nodes[node] + [via.pitch, 0, 0]) / 1e-6).astype(np.int64)))
            if n is not None and 6 * n + d in reduced:
                shared[j] = True
                assert np.array_equal(F[j], phi_s[reduced[6 * n + d]])
        assert 0 < np.count_nonzero(~shared) < shared.size
        load = (t_fe.K @ F)[~shared]
        assert np.abs(load).max() < 1e-9 * np.abs(t_fe.K).max() * np.abs(F).max()
        assert np.abs(F[~shared]).max() > 1e-3 * np.abs(F).max()  # the span ahead moves with its pier


def test_a_window_as_long_as_the_bridge_is_the_model_of_every_span():
    """Where the window would not be shorter than the bridge, the case's bridge is the model of
    every span."""
    case = load_case("paper", ["bridge.n_spans=5", "train.n_cars=2", "bridge.window_spans=2"])
    assert isinstance(model_mod.case_bridge(case), BridgeModes)


@pytest.mark.parametrize("sets, message", [
    (["bridge.n_spans=30"], "bridge.n_spans = 30: more than 20 spans need bridge.window_spans >= 1"),
    (["bridge.n_spans=12", "bridge.window_spans=2", "bridge.continuity=\"continuous\""],
     'bridge.window_spans = 2: a viaduct\'s window cannot be used with bridge.continuity = "continuous"'),
    (["bridge.span_lengths=[30, 31, 30, 31, 30, 31, 30, 31, 30, 31, 30, 31]", "bridge.n_spans=12",
      "bridge.window_spans=2"], "bridge.window_spans = 2: a viaduct's window cannot be used with "
                                "bridge.span_lengths = [30.0, 31.0"),
    (["analysis.window_step=0.0015"], "analysis.window_step = 0.0015: must be a whole multiple of analysis.dt = "
                                      "0.001 s"),
    (["analysis.window_step=0.0005"], "analysis.window_step = 0.0005: must be a whole multiple"),
])
def test_window_keys_are_one_line_errors(sets, message):
    with pytest.raises(CaseError) as info:
        load_case("paper", sets)
    text = str(info.value)
    assert "\n" not in text and text.startswith(message), text


def test_equal_span_lengths_take_a_window():
    """Equal spans given as a list are equal spans."""
    case = load_case("paper", ["bridge.span_lengths=[31.5, 31.5, 31.5, 31.5, 31.5, 31.5, 31.5, 31.5, 31.5, 31.5]",
                               "bridge.n_spans=10", "train.n_cars=2", "bridge.window_spans=2"])
    assert isinstance(model_mod.case_bridge(case), Viaduct)


def test_windowed_pem_does_not_depend_on_chunks():
    """The window moves at steps fixed by t alone: chunks of the frequency grid give the same
    bits."""
    case = load_case("paper", [*TEN, "bridge.window_spans=2", "analysis.duration=1.2"])
    one, two = run_pem(case), run_pem(case, chunk_size=8)
    assert np.array_equal(np.asarray(one.std), np.asarray(two.std))
    assert np.array_equal(np.asarray(one.mean), np.asarray(two.mean))


@pytest.mark.slow
def test_window_on_uncoupled_spans_is_the_full_model():
    """On piers that barely move the spans are uncoupled, and every output, the bridge's
    included, follows the model of every span within the bound while its span is in the window
    (the window's shifts, its kinds and its outputs, measured where the physics is local)."""
    errors = window_errors(*windowed_and_full(*STIFF_PIERS))
    worst = {k: max(e) for k, e in errors.items()}
    assert max(worst.values()) < BOUND, sorted(worst.items(), key=lambda kv: -kv[1])[:5]


@pytest.mark.slow
def test_window_on_the_papers_piers_keeps_the_wheel_forces():
    """On the paper's piers the wheel-rail forces, from which the three safety factors follow,
    keep sigma(t) within the bound; so does the car bodies' vertical acceleration.  (The
    lateral and torsional motion of the deck travels along the piers beyond the window:
    pem.viaduct, Accuracy.)"""
    errors = window_errors(*windowed_and_full())
    for name, (sigma, _) in errors.items():
        if name.startswith("ws") or name.endswith("_acc_z") and name.startswith("car"):
            assert sigma < BOUND, (name, sigma)


def test_the_commands_read_a_viaduct():
    """``case check``'s summary names the window and how far its piers carry waves (pem.chain_waves),
    ``modes`` lists the window's modes, the sweep
    finds the first vertical span mode, and ``bridge export`` refuses the window in one line."""
    case = load_case("paper", [*TEN, "bridge.n_spans=30", "bridge.window_spans=2"])
    lines = dict(model_summary(case))
    assert lines["viaduct window"].startswith("7 of 30 spans")
    via = model_mod.case_bridge(case)
    waves = chain_waves(via.parameters, via.section)
    assert (f"out-of-plane waves fall by e over {waves.reach('out-of-plane'):.3g} spans"
            f" (at {waves.least['out-of-plane'][1]:.3g} Hz), back from the window's ends at r(w) = "
            f"{100 * float(waves.returned('out-of-plane', 2)):.2g} %") in lines["chain of piers"]
    f, d = modes_table(case)
    assert len(f) == len(d) and via.n_modes == len(via.frequencies_hz) <= len(f)
    assert 6.5 < first_vertical_frequency(case) < 7.5
    with pytest.raises(CaseError) as info:
        run_bridge_export(case, "unused")
    assert str(info.value).startswith("bridge.window_spans = 2: a viaduct's moving window is no modal file")


@pytest.mark.slow
def test_a_move_restarts_the_state_as_the_coupled_system_starts_from_it():
    """Eq. (W.4): at a move the modal accelerations the integrator restarts from are those the
    start-up's coupled solve (the dense mass, damping and stiffness of the train on the new
    window) finds for the carried state: the train placed where it is at the move's instant, the
    vehicle's state as it is, the bridge's modal displacements and velocities carried by P. To
    rounding, for every move of a crossing; and they differ from the carried accelerations P a,
    which is what the restart corrects."""
    case = load_case("paper", [*TEN, "bridge.window_spans=1", "analysis.precision=float64"])
    model = model_mod.build_model(case)
    system, via = model.system, model.system.viaduct
    U, nf = system.n_units, system.unit.n_free
    moves, last = 0, None
    for st in system.integrate(model.n_steps):
        if st.aq_restart is not None:
            t_m, k0, k1 = last["t"], system.window_start(last["t"]), system.window_start(st.t)
            P = via.shift(k0, k1)
            x0, v0 = (np.concatenate([f.transpose(1, 0, 2).reshape(U * nf, 1), P @ q])
                      for f, q in ((last["xf"], last["xq"]), (last["vf"], last["vq"])))
            placed = system.replaced(unit_positions=system.unit_positions + system.speed * t_m)
            assert placed.window_start(0.0) == k1
            start = next(iter(placed.integrate(0, x0=x0, v0=v0)))
            ref, carried = start.aq[:, 0], P @ last["aq"]
            got = st.aq_restart[0, :, 0]
            scale = np.abs(ref).max()
            assert np.abs(got - ref).max() < 1e-9 * scale, (t_m, np.abs(got - ref).max() / scale)
            assert np.abs(carried - ref).max() > 1e-3 * scale
            moves += 1
        last = {"t": st.t, "xf": st.xf.copy(), "vf": st.vf.copy(), "xq": st.xq.copy(), "vq": st.vq.copy(),
                "aq": st.aq[:, 0].copy()}
    assert moves == via.last_start


#: The outputs that the window's moves dominate in the mean's step error (the bridge's vertical
#: outputs' is dominated by the wheel loads entering each span, as in the model of every span).
MOVE_DOMINATED = ("bridge_disp_y", "bridge_rot_x", "bridge_acc_y", "bridge_acc_rx", "bridge_deck_acc_z",
                  "ws1_force_y", "ws4_force_y", "ws8_force_y")


def step_ratios(case: dict, own_grid: bool = False) -> dict[str, tuple[float, float]]:
    """Per output of MOVE_DOMINATED, (e_1, e_1 / e_2): e_k the largest difference of the mean
    at k and at 4 substeps, relative to its peak. With ``own_grid`` each substep system moves
    the window at its own steps instead of the analysis steps."""
    runs = {}
    for k in (1, 2, 4):
        model = model_mod.build_model(load_case("paper", [*case, f"analysis.mean_substeps={k}"]))
        if own_grid:
            system = model.mean_system.replaced(window_step=None)
            outs = model.mean_outputs
            model = dataclasses.replace(model, mean_system=system, mean_outputs=build_outputs(
                system, int(model.case["outputs"]["span"]), outs.deck_filter.cutoff, outs.deck_filter.order))
        runs[k] = model_mod.run_deterministic(model)
    out = {}
    for name in MOVE_DOMINATED:
        y = {k: r.column(name) for k, r in runs.items()}
        peak = np.abs(y[4]).max()
        e1, e2 = (np.abs(y[k] - y[4]).max() / peak for k in (1, 2))
        out[name] = (e1, e1 / e2)
    return out


@pytest.mark.slow
def test_the_window_moves_at_second_order_in_the_step():
    """Eq. (W.4) on the grid of analysis steps: where the window's moves dominate the mean's
    error in the step, it converges at second order, e_1 / e_2 = 2^p + 1 >= 4.25 (p >= 1.7; 5
    for p = 2, 3 for p = 1), with e_1 below 2 % of the output's peak. A rail load spread makes the
    wheel loads enter each span smoothly, so that the moves are the only jumps; below 1e-4 of its
    peak an output's step error is the model's own (the model of every span has 1e-5 to 1e-3
    here) and its order is not the moves'. Power check: the same run moving the window at each
    system's own steps (so the mean at its substeps moves it earlier than the analysis step
    does) fails for every one of those outputs."""
    case = [*TEN, "bridge.window_spans=1", "track.load_spread=0.5", "analysis.duration=3"]
    passes = lambda e1, ratio: e1 < 0.02 and (ratio > 4.25 or e1 < 1e-4)
    gridded = step_ratios(case)
    for name, (e1, ratio) in gridded.items():
        assert passes(e1, ratio), (name, e1, ratio)
    assert sum(e1 >= 1e-4 for e1, _ in gridded.values()) >= len(gridded) // 2
    own = step_ratios(case, own_grid=True)
    assert not any(passes(*r) for r in own.values()), own


@pytest.mark.slow
def test_pem_on_a_viaduct_is_the_sum_over_its_columns_of_every_spans_rows():
    """The PEM evaluates, at each step, only the deck rows of the window's spans and of the span
    behind it, and adds the sums of each step in its window's rows. The reference here keeps a
    row and a deck filter for every span at every step: the pseudo-excitation columns integrated
    one by one (double precision), the deck rows projected on every span's shape of the step's
    window and filtered (at a move their inputs jump to the accelerations restarted in the new
    window, Eq. (D.6) of pem.deck), then sigma, sigma' and cov(y, y') summed over the columns. They agree
    to round-off but for the filtered acceleration of a span the window has left twice, which
    the PEM sets to zero: the filter's free decay over one span's passage (bounded by
    ||Phi^k||, k the steps of that passage)."""
    case = load_case("paper", [*TEN, "track.n_frequencies=16", "bridge.window_spans=1",
                               "analysis.precision=float64", "analysis.duration=3"])
    res = run_pem(case)
    model = model_mod.build_model(case)
    sys_, outs = model.system, model.outputs
    via = sys_.viaduct
    grid, spectra = frequency_grid(case), track_spectra(case)
    amp = np.array([np.sqrt(spectra[r](grid.n) * grid.dn) for r in IRREGULARITY_TYPES])
    pe = PseudoExcitation(np.tile(grid.n, (3, 1)), amp, [CONTACT_COMPONENT[r] for r in IRREGULARITY_TYPES],
                          sys_.axle_positions0[0], sys_.speed, deterministic=False)
    deck = slice(outs.index("span1_deck_acc_z"), outs.index("span1_deck_acc_z") + via.n_spans)
    assert outs.n_step == len(outs.names) - via.n_spans + via.n_window + 1  # a step's rows: the window's
    x = np.array([via.midspan(s) for s in range(1, via.n_spans + 1)])
    stream, filt = outs.stream(), None
    Y, last = [], None  # the deck rows' inputs of the last step
    moves = 0
    for st in sys_.integrate(model.n_steps, n_columns=pe.n_columns, excitation=pe, dtype=np.float64):
        y = stream.evaluate(st).copy()
        shapes = via.track_shapes(x, sys_.window_start(st.t))[0]
        _, acc = st.project_q(shapes, 0)
        if filt is None:
            filt = outs.deck_filter.state(acc.shape)
        elif st.aq_restart is not None:
            filt.input_jump(shapes @ st.aq_restart - last)
            moves += 1
        last = acc.copy()
        filt.step(acc)
        y[deck] = acc[0]
        Y.append(y)
    Y = np.array(Y)  # (n_t, n_outputs, n_columns)
    dt = sys_.dt
    dY = np.empty_like(Y)
    dY[1:-1] = (Y[2:] - Y[:-2]) / (2 * dt)
    dY[0], dY[-1] = (Y[1] - Y[0]) / dt, (Y[-1] - Y[-2]) / dt
    ref = {"std": np.sqrt((Y**2).sum(-1)).T, "std_rate": np.sqrt((dY**2).sum(-1)).T,
           "cov_rate": (Y * dY).sum(-1).T}
    k = int(via.pitch / (sys_.speed * dt))
    decay = np.linalg.norm(np.linalg.matrix_power(outs.deck_filter.phi, k), 2)
    assert decay < 1e-6
    for name, r in ref.items():
        got = np.asarray(getattr(res, name))
        scale = np.abs(r).max(axis=1)
        err = np.abs(got - r).max(axis=1) / scale
        assert err[np.arange(len(err)) < deck.start].max() < 1e-9, name  # bridge, section centre
        assert err[deck.stop:].max() < 1e-9, name  # cars and wheels
        assert err[deck].max() < 1e-9 + decay, (name, err[deck].max(), decay)
    assert moves == len(set(sys_.window_start(t) for t in model.times)) - 1 > 0


@pytest.mark.slow
def test_error_estimate_of_a_window_adds_one_span_on_each_side(tmp_path):
    """On a viaduct's window the error estimate has a third refined run, of one more
    ``bridge.window_spans`` with the window's section given: its part is sigma_w / sigma_w+1 - 1
    of that run, computed on its own here, and it enters std_error and the report's table."""
    case = load_case("paper", [*TEN, "track.n_frequencies=8", "bridge.window_spans=1", "analysis.duration=1.2"])
    res = run_pem(case, error_estimate=True, out_dir=tmp_path)
    via = model_mod.case_bridge(case)
    refined = refined_cases(case, window_section=via.section.stiffnesses())
    assert refined["window"]["bridge"]["window_spans"] == 2
    time = refined["time"]["analysis"]  # at half the step, moving the window at the same instants
    assert time["dt"] == case["analysis"]["dt"] / 2 and time["window_step"] == case["analysis"]["dt"]
    assert model_mod.build_model(refined["time"]).system.window_step == model_mod.build_model(case).system.window_step
    wider = run_pem(refined["window"], psd_outputs=())
    assert model_mod.case_bridge(refined["window"]).n_window == via.n_window + 2
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(wider.std > 0, res.std / wider.std - 1, 0.0)
    e = res.errors
    np.testing.assert_allclose(e.std_window, rel, rtol=0, atol=1e-12)
    np.testing.assert_allclose(e.mean_window, res.mean - wider.mean, rtol=0, atol=1e-12 * np.abs(res.mean).max())
    assert np.all(e.std_error <= e.std_error_time + e.std_error_grid + e.std_error_window + 1e-15)
    assert e.std_error_window.max() > 1e-3  # one more span does change sigma here
    assert "std_error_window" in e.to_dataframe().columns
    back = pem_result_errors(tmp_path / "pem.nc")
    assert np.array_equal(back.std_error_window, e.std_error_window)


def pem_result_errors(path):
    """The error estimate read back from a ``pem.nc``."""
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ErrorEstimate.from_dataset(ds.load())


@pytest.mark.slow
@pytest.mark.parametrize("piers,bridge_outputs", [(STIFF_PIERS, True), ((), False)],
                         ids=["stiff-piers-every-output", "paper-piers-vehicle"])
def test_monte_carlo_on_a_window_passes_the_gates_and_they_have_power(piers, bridge_outputs):
    """Monte Carlo runs on the same window as the PEM (100 samples, fixed seed): its gates against
    the PEM pass for every output on piers that barely move, and for the vehicle's outputs on the
    paper's piers (where the bridge's accelerations carry the window's moves, pem.viaduct,
    Accuracy); with the PEM sigma 10 % too large or too small, at least half of them fail."""
    case = load_case("paper", [*TEN, *piers, "bridge.window_spans=2"])
    pem, mc = run_pem(case, n_jobs=2), run_mc(case, 100, seed=11, n_jobs=2)
    names = [n for n in mc.history_names if bridge_outputs or not n.startswith(("bridge_", "span"))]
    assert len(names) >= 6 and any(n.startswith("bridge_") for n in names) == bridge_outputs
    gates = accuracy_gates(pem, mc, outputs=names)
    assert all(g.passed for g in gates), [g.as_dict() for g in gates if not g.passed]
    for scale in (1.1, 0.9):
        failed = [g.output for g in accuracy_gates(pem, mc, outputs=names, sigma_scale=scale) if not g.passed]
        assert len(failed) >= len(gates) // 2, (scale, failed)


def test_the_window_estimate_needs_one_more_window_span_to_be_allowed():
    """The window's part of the error estimate runs w + 1: at the key's bound that is refused in
    one line naming the key and the estimate."""
    case = load_case("paper", ["bridge.n_spans=300", "bridge.window_spans=50"])
    with pytest.raises(ParameterError, match=r"^bridge\.window_spans = 50, error_estimate: .* at most 49$"):
        refined_cases(case, window_section={"EI_vertical": 1e11, "EI_lateral": 1e12, "GJ": 1e11})


@pytest.mark.slow
def test_a_viaducts_report_says_how_far_its_piers_carry_motion(tmp_path):
    """On a viaduct's window the report writes chain.csv and a table of it on the page: per
    plane the least attenuated wave of the viaduct's chain of piers (pem.chain_waves), and the
    factor r(w) = exp(-2 alpha w) by which it comes back from the window's ends; on the paper's
    piers most of an out-of-plane wave comes back from w = 2. A bridge of every span has no such
    table."""
    case = load_case("paper", [*TEN, "bridge.window_spans=2", "analysis.duration=1.2", "outputs.span=1"])
    mc = run_mc(case, 8, seed=3, history_outputs=history_outputs_for(case))
    reliability.write_report([reliability.analyse(case, run_pem(case, n_jobs=2), mc)], tmp_path / "r")
    chain = pd.read_csv(tmp_path / "r" / "chain.csv").set_index("plane")
    via = model_mod.case_bridge(case)
    waves = chain_waves(via.parameters, via.section)
    for plane in PLANES:
        row = chain.loc[plane]
        assert row["attenuation_per_span"] == pytest.approx(waves.least[plane][0], rel=1e-9)
        assert row["returned"] == pytest.approx(math.exp(-2 * 2 * waves.least[plane][0]), rel=1e-9)
        assert row["window_spans"] == 2
        assert row["window_spans_for_1_percent"] == waves.window_spans_for(plane, 0.01)
        assert row["pitch_m"] == pytest.approx(via.pitch)
    assert chain.loc["out-of-plane", "returned"] > 0.8
    text = (tmp_path / "r" / "index.html").read_text()
    assert "<h3>The window and the viaduct's chain of piers</h3>" in text and "chain.csv" in text
    assert chain_table(load_case("paper", list(TEN))) is None

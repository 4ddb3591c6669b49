"""The assembled paper model (FE bridge + cars) against closed forms, statics and convergence."""

import numpy as np
import pytest

from pem import model as model_mod
from pem.bridge import bridge_modes
from pem.bridge_fe import BridgeModelError, BridgeParameters
from pem.case import CaseError, load_case
from pem.closed_forms import fryba_midspan
from pem.coupling import RailShapes
from pem.model import build_model, case_bridge, check_inputs, run_deterministic
from pem.outputs import build_outputs
from pem.system import TrainBridgeSystem
from pem.vehicle import moving_load_unit


@pytest.mark.parametrize("alpha", [0.2, 0.4])
def test_fe_single_span_moving_force_against_fryba(alpha):
    """FE span (no overhang, undamped, track on the centre line) under a moving force."""
    p = BridgeParameters(n_spans=1, overhang=0.0, damping_ratio=0.0, eccentricity=0.0,
                         track_height=0.0, mode_cutoff=400.0)
    bm = bridge_modes(p)
    L, EI = p.span_length, bm.section.EI_vertical
    f1 = bm.frequencies_hz[bm.modes_of_class("span_vertical")[0]]
    V = alpha * 2 * f1 * L
    P = 100e3
    dt = (L / V) / 4000
    sys_ = TrainBridgeSystem(moving_load_unit([P], [0.0]), [0.0], V, dt, bm)
    out = build_outputs(sys_)
    n = 4000
    ev = out.stream()
    w = np.array([ev.evaluate(st)[out.index("bridge_disp_z"), 0] for st in sys_.integrate(n)])
    tau = np.arange(n + 1) * dt * V / L
    ref = -2 * P * L**3 / (np.pi**4 * EI) * fryba_midspan(tau, alpha)
    # FE Hermite beam: first-mode error ~1e-6; the 400 Hz cutoff leaves out terms < 1e-4
    assert np.min(w) == pytest.approx(np.min(ref), rel=1e-2)
    assert np.max(np.abs(w - ref)) < 1e-2 * np.max(np.abs(ref))


@pytest.fixture(scope="module")
def slow_crossing():
    """One car crossing the five-span paper bridge at 2 m/s (alpha = V/(2 f1 L) = 0.0045), with a
    10 ms step: beyond the Fox-Goodwin scheme's limit for the 150 Hz modes, so on the
    unconditionally stable trapezoidal rule (the modes respond quasi-statically)."""
    case = load_case("paper", ["analysis.speed_kmh=7.2", "analysis.dt=0.01", "train.n_cars=1",
                               "analysis.approach_length=2", 'analysis.integrator="average-acceleration"'])
    model = build_model(case)
    return model, run_deterministic(model)


@pytest.mark.slow
def test_slow_crossing_follows_static_influence_line(slow_crossing):
    """Mid-span deflection = sum of static axle loads x influence line (all modes, i.e. K^-1).

    The reference uses every mode of the FE model (modal flexibility = static flexibility) and
    the same rail load distribution; the run uses the 150 Hz modal reduction (static truncation
    error < 0.1 %) and is dynamic with alpha = 0.0045, so the gate is 1 % of the peak.
    """
    model, res = slow_crossing
    case = model.case
    p_all = BridgeParameters.from_case({**case, "bridge": {**case["bridge"], "mode_cutoff": 1e5}})
    bm = bridge_modes(p_all)
    rail = RailShapes(bm, case["track"]["load_spread"])
    mid = bm.section_shapes(np.array([bm.midspan(3)]))[2, 0]  # uz at mid-span of span 3
    unit = model.system.unit
    loads = unit.static_reaction[0::3]
    ref = np.zeros(len(res.time))
    for i, t in enumerate(res.time):
        x = model.system.axle_positions(t)
        on = rail.on_track(x)
        if on.any():
            gz = rail(x[on])[:, 0, :]  # vertical shapes at the wheels
            ref[i] = -(gz @ (mid / (2 * np.pi * bm.frequencies_hz) ** 2)) @ np.tile(loads, 1)[on]
    w = res.column("bridge_disp_z")
    assert np.min(ref) < -1e-4  # the car does load the span
    assert np.max(np.abs(w - ref)) < 1e-2 * np.max(np.abs(ref))


@pytest.mark.slow
def test_slow_crossing_wheel_loads_sum_to_weight(slow_crossing):
    model, res = slow_crossing
    cols = [i for i, n in enumerate(res.names) if "_force_z_" in n]
    total = res.values[cols].sum(axis=0)
    W = model.system.unit.weight * model.system.n_units
    # inertia forces of a car at 2 m/s over a 0.3 mm deflection are ~1e-6 W
    np.testing.assert_allclose(total, W, rtol=1e-4)


@pytest.mark.slow
def test_paper_case_time_step_convergence():
    """Deterministic paper model (2 cars): at the default step every output is within 1e-3 of
    its maximum of the dt/4 run (the moving loads' response is smooth, so the Fox-Goodwin
    scheme's fourth-order period error leaves little), and the error falls as dt halves; with the
    trapezoidal rule the bridge acceleration's error at the default step is more than 10 times
    larger (power check)."""
    outs = ("bridge_disp_z", "bridge_acc_z", "car1_acc_z", "ws1_force_z_left")
    base = ["train.n_cars=2", "analysis.approach_length=5", "analysis.duration=1.2"]

    def histories(dt, extra=()):
        r = run_deterministic(build_model(load_case("paper", base + [f"analysis.dt={dt}", *extra])))
        return np.array([r.column(n) for n in outs])[:, :: int(round(0.001 / dt))]

    res = {dt: histories(dt) for dt in (0.001, 0.0005, 0.00025)}
    trap = histories(0.001, ['analysis.integrator="average-acceleration"'])
    n = min(a.shape[1] for a in res.values())
    ref = res[0.00025][:, :n]
    scale = np.abs(ref).max(axis=1)
    e1 = np.abs(res[0.001][:, :n] - ref).max(axis=1) / scale
    e2 = np.abs(res[0.0005][:, :n] - ref).max(axis=1) / scale
    et = np.abs(trap[:, :n] - ref).max(axis=1) / scale
    assert np.all(e1 < 1e-3), e1
    assert np.all(e2 < e1), (e1, e2)
    assert et[1] > 10 * e1[1], (et, e1)


def test_mean_substeps_are_the_finer_run_at_the_analysis_steps():
    """With analysis.mean_substeps = k the deterministic run is the run at dt / k, read at every
    k-th step: the same bits as a case with that step (the same system, the same operations), on
    the analysis step's times."""
    base = ["train.n_cars=1", "bridge.n_spans=2", "analysis.approach_length=5", "analysis.duration=0.6"]
    for k in (2, 3):
        sub = build_model(load_case("paper", base + [f"analysis.mean_substeps={k}"]))
        fine = build_model(load_case("paper", base + [f"analysis.dt={0.001 / k}", "analysis.mean_substeps=1"]))
        assert sub.mean_substeps == k and sub.mean_system.dt == fine.system.dt
        a, b = run_deterministic(sub), run_deterministic(fine)
        assert a.values.shape == (len(sub.outputs.names), sub.n_steps + 1)
        np.testing.assert_array_equal(a.time, sub.times)
        n = sub.n_steps + 1
        assert np.array_equal(a.values, b.values[:, ::k][:, :n])
        assert np.array_equal(a.modal_coordinates, b.modal_coordinates[:, ::k][:, :n])
    one = build_model(load_case("paper", base + ["analysis.mean_substeps=1"]))
    assert one.mean_system is one.system and one.mean_outputs is one.outputs


@pytest.mark.slow
def test_mean_substeps_resolve_the_beam_end_impulses():
    """The point loads stepping onto each beam end excite the bridge impulsively: the mean's
    bridge accelerations at the default two substeps are closer to a run at an eighth of the step
    than a run at the analysis step itself by more than the factor 2 of a first-order error
    (the smooth part's second order gives 4; the impulses converge at first order)."""
    base = ["train.n_cars=2", "analysis.speed_kmh=300"]
    outs = ("bridge_acc_z", "bridge_acc_rx")

    def mean(extra):
        r = run_deterministic(build_model(load_case("paper", base + extra)))
        return np.array([r.column(o) for o in outs]), r

    ref, r_ref = mean(["analysis.dt=0.000125", "analysis.mean_substeps=1"])
    ref = ref[:, ::8]
    errs = {}
    for k in (1, 2):
        y, r = mean([f"analysis.mean_substeps={k}"])
        n = min(y.shape[1], ref.shape[1])
        errs[k] = np.abs(y[:, :n] - ref[:, :n]).max(axis=1) / np.abs(ref[:, :n]).max(axis=1)
    assert np.all(errs[2] * 2 < errs[1]), errs


@pytest.mark.slow
def test_mode_cutoff_convergence():
    """Results converge as the modal cutoff rises (the default 150 Hz against 400 Hz).

    Gates, relative to each output's range over the run: displacements and car-body
    acceleration 0.5 %, bridge vertical/lateral acceleration 2 %, wheel forces 5 % of their
    (small) dynamic range. Bridge torsional acceleration converges slowest (all torsion
    harmonics respond alike to an eccentric load): only its decrease is asserted.
    """
    outs = ("bridge_disp_z", "bridge_rot_x", "car1_acc_z", "bridge_acc_z", "bridge_acc_y",
            "ws1_force_z_left", "ws1_force_y", "bridge_acc_rx")
    gates = (0.005, 0.005, 0.005, 0.02, 0.02, 0.05, 0.05, None)
    res = {}
    for fc in (100, 150, 400):
        case = load_case("paper", [f"bridge.mode_cutoff={fc}", "train.n_cars=1", "analysis.dt=0.0005",
                                   "analysis.approach_length=5"])
        r = run_deterministic(build_model(case))
        res[fc] = np.array([r.column(n) for n in outs])
    ref = res[400]
    rng = np.ptp(ref, axis=1)
    e100 = np.abs(res[100] - ref).max(axis=1) / rng
    e150 = np.abs(res[150] - ref).max(axis=1) / rng
    for name, g, a, b in zip(outs, gates, e100, e150):
        if g is None:
            assert b < a, (name, a, b)
        else:
            assert b < g, (name, b)


@pytest.mark.slow
def test_point_load_transfer_is_what_makes_cutoff_matter():
    """Without the rail's load distribution (paper's A4 point load) the load steps onto each beam
    end and the wheel force's dynamic range grows with the cutoff; with it, it does not."""
    ranges = {}
    for spread in (0.0, 0.6):
        for fc in (150, 400):
            case = load_case("paper", [f"bridge.mode_cutoff={fc}", "train.n_cars=1", "analysis.dt=0.0005",
                                       "analysis.approach_length=5", f"track.load_spread={spread}",
                                       "analysis.duration=0.5"])
            r = run_deterministic(build_model(case))
            ranges[spread, fc] = np.ptp(r.column("ws1_force_z_left"))
    assert ranges[0.0, 400] > 1.3 * ranges[0.0, 150]
    assert ranges[0.6, 400] == pytest.approx(ranges[0.6, 150], rel=0.05)


# --------------------------------------------------------------------------- input failures


def test_bridge_model_error_becomes_a_case_error_naming_keys_and_values(monkeypatch):
    def refuse(p):
        raise BridgeModelError(("lateral_frequency", "span_length", "pier_diameter"), "out of reach here")

    monkeypatch.setattr(model_mod, "bridge_modes", refuse)
    case = load_case(overrides=["bridge.lateral_frequency=20"])
    for build in (case_bridge, build_model, check_inputs):
        with pytest.raises(CaseError) as info:
            build(case)
        assert str(info.value) == (
            "bridge.lateral_frequency = 20.0: out of reach here; it depends on bridge.span_length = 31.5, "
            "bridge.pier_diameter = 4.0: another target, or other values of these keys, are needed")


def test_other_failures_of_the_bridge_build_propagate(monkeypatch):
    """Only what the parameters ask is the user's failure; a fault of the code stays an exception."""
    def broken(p):
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(model_mod, "bridge_modes", broken)
    with pytest.raises(ZeroDivisionError):
        case_bridge(load_case())


def test_rigid_track_builds_no_bridge():
    assert case_bridge(load_case(overrides=["bridge.rigid=true", "bridge.overhang=0.1",
                                            "bridge.torsional_frequency=0.3"])) is None


def test_real_calibration_failure_is_a_case_error():
    with pytest.raises(CaseError, match=r"^bridge\.torsional_frequency = 0\.3: out of reach .* "
                                        r"bridge\.torsional_inertia_per_length = 600000\.0"):
        build_model(load_case(overrides=["bridge.overhang=0.1", "bridge.torsional_frequency=0.3"]))

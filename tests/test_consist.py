"""Mixed consists ([[train.vehicles]]): the case's tables and their errors, the static loads, each
car against a one-car run of its vehicle type, and the PEM against Monte Carlo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from montecarlo.gates import accuracy_gates
from montecarlo.runner import run_mc
from pem.case import CaseError, car_centres, cars, case_hash, load_case, loads_case, render_case, train_length
from pem.model import build_model
from pem.pseudo_excitation import run_pem
from reliability import cli
from reliability.factors import static_loads
from reliability.sweep import resonance_speeds

#: A power car at each end of one trailer (the [vehicle] car): the power cars heavier and longer.
POWER = 'name = "power car"\ncount = 1\ncar_body_mass = 52000.0\ncar_body_pitch_inertia = 2.6e6\ncar_length = 27.0\n'
PTP = f"[[train.vehicles]]\n{POWER}\n[[train.vehicles]]\nname = \"trailer\"\ncount = 1\n\n[[train.vehicles]]\n{POWER}"
#: A power car ahead of two trailers: the trailer behind the first mirrors it (pem.integrator).
PTT = f"[[train.vehicles]]\n{POWER}\n[[train.vehicles]]\nname = \"trailer\"\ncount = 2\n"
#: The small case of tests/cases.py without its train.n_cars (the consist gives it).
SMALL = ["bridge.n_spans=2", "analysis.approach_length=5"]
G = 9.81
EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "mixed_consist.toml"


def test_tables_complete_and_n_cars_derived():
    case = loads_case(PTP)
    tables = case["train"]["vehicles"]
    assert case["train"]["n_cars"] == 3 and [t["count"] for t in tables] == [1, 1, 1]
    assert tables[1]["car_body_mass"] == case["vehicle"]["car_body_mass"]  # from [vehicle]
    assert tables[1]["car_length"] == case["train"]["car_length"]  # from train.car_length
    assert tables[0]["car_body_mass"] == 52000.0 and tables[0]["car_length"] == 27.0
    assert "contact_spacing" not in tables[0]
    assert [c.name for c in cars(case)] == ["power car", "trailer", "power car"]
    assert loads_case(render_case(case)) == case  # the rendered file reads back as the case
    assert case_hash(case) != case_hash(loads_case(""))
    assert loads_case(PTP, ["train.n_cars=3"]) == case  # a given n_cars equal to the sum is accepted


def test_car_centres_and_train_length_by_hand():
    """Car i's centre trails car i - 1's by (L_{i-1} + L_i) / 2: 27 and 25 m cars are 26 m apart."""
    case = loads_case(PTP)
    assert car_centres(case) == [0.0, 26.0, 52.0]
    # the wheelsets reach half_bogie_spacing + half_wheelbase = 10 m from every car's centre
    assert train_length(case) == 52.0 + 2 * 10.0
    x = build_model(loads_case(PTP, SMALL)).system.axle_positions0
    assert x[0] == -5.0  # the front wheelset at -analysis.approach_length
    np.testing.assert_array_equal(x[0] - x[-1], train_length(case))
    np.testing.assert_array_equal(np.diff(x.reshape(3, 4)[:, 0]), [-26.0, -26.0])


def test_static_wheel_loads_sum_to_the_weight_of_the_train():
    """Each car's four axle loads sum to its own weight m g (the static solve of pem.vehicle, a
    least-squares solve of a 19 x 19 system: round-off of order 1e-15 relative), so the train's
    sum is that of the masses computed here from the tables' values."""
    case = loads_case(PTP)
    v = case["vehicle"]
    masses = [52000.0, v["car_body_mass"], 52000.0]
    car_weight = [G * (m + 2 * v["bogie_mass"] + 4 * v["wheelset_mass"]) for m in masses]
    wheel, axle = static_loads(case)
    assert axle.shape == (12,)
    np.testing.assert_allclose(axle.reshape(3, 4).sum(axis=1), car_weight, rtol=1e-12)
    assert abs(axle.sum() / sum(car_weight) - 1) < 1e-12
    np.testing.assert_array_equal(wheel, axle / 2)
    assert axle[0] > axle[4]  # the power car's wheels carry more than the trailer's


def test_resonance_speeds_of_each_car_length():
    """v = f d / i for each distinct car length (f = 7 Hz: 3.6 * 7 * 27 = 680.4, * 25 = 630 km/h)."""
    res = resonance_speeds(loads_case(PTP), [100.0, 700.0])
    assert (1, pytest.approx(680.4), 27.0) in res and (1, pytest.approx(630.0), 25.0) in res
    assert [v for _, v, _ in res] == sorted((v for _, v, _ in res), reverse=True)
    assert {d for _, _, d in resonance_speeds(loads_case(""), [100.0, 700.0])} == {25.0}


@pytest.fixture(scope="module")
def rigid_runs():
    """PEM on rigid track, in double precision: the power car and two trailers, and one car of
    each type (its table alone)."""
    common = ["bridge.rigid=true", "track.n_frequencies=16", "analysis.duration=0.6", "analysis.precision=float64"]
    train = run_pem(loads_case(PTT, common))
    one = {name: run_pem(loads_case(f"[[train.vehicles]]\n{text}", common))
           for name, text in (("power car", POWER), ("trailer", 'name = "trailer"\ncount = 1\n'))}
    return train, one


def test_every_car_on_rigid_track_is_a_one_car_run_of_its_type(rigid_runs):
    """On rigid track the cars are uncoupled, and a car's response to each pseudo-excitation differs
    from the one-car run's by a phase only, so every car's sigma(t) equals the one-car run's of its
    type (the trailer behind the first is a mirrored unit, pem.integrator). The runs' products
    have other shapes, so they agree to round-off: 1e-9 relative in double precision (the
    measured difference: 2e-15)."""
    train, one = rigid_runs
    types = ["power car", "trailer", "trailer"]
    worst = 0.0
    for c, kind in enumerate(types):
        ref = one[kind]
        pairs = [(f"car{c + 1}_{q}", f"car1_{q}") for q in ("acc_z", "acc_y", "acc_rx")]
        pairs += [(f"ws{4 * c + j}_{q}", f"ws{j}_{q}") for j in range(1, 5)
                  for q in ("force_z_left", "force_z_right", "force_y")]
        for mine, theirs in pairs:
            a, b = train.std[train.index(mine)], ref.std[ref.index(theirs)]
            late = slice(len(a) // 2, None)  # the stationary part, after the start from rest
            np.testing.assert_allclose(a[late], b[late], rtol=1e-9, err_msg=mine)
            worst = max(worst, float(np.max(np.abs(a[late] / b[late] - 1))))
    # the types differ: the power car's body acceleration is not the trailer's
    power, trailer = one["power car"], one["trailer"]
    assert not np.allclose(power.std[power.index("car1_acc_z")], trailer.std[trailer.index("car1_acc_z")],
                           rtol=1e-3)
    print(f"largest relative sigma difference, car against one-car run: {worst:.2e}")


@pytest.mark.slow
def test_mixed_consist_pem_against_monte_carlo():
    """The PEM against 100 Monte Carlo histories (fixed seed) on the small two-span bridge, power car,
    trailer and power car (no mirrored units: the last car's type is alone in its run), on a
    48-point grid: every gate of montecarlo.gates passes on the outputs of each car, and with the
    PEM sigma 10 % too large or too small most of them fail (power check). (On a 24-point grid the
    history mean test of ws5 fails for seeds 11 and 12, z_d = -4.2 and -2.7 against 3.48, for a
    short-form train of 26 m cars too: a property of the coarse grid at that spacing.)"""
    case = loads_case(PTP, [*SMALL, "track.n_frequencies=48"])
    outputs = [f"car{c}_acc_z" for c in (1, 2, 3)] + [f"ws{j}_force_z_left" for j in (1, 5, 9)] + \
        [f"ws{j}_force_y" for j in (1, 5, 12)]
    pem = run_pem(case)
    mc = run_mc(case, 100, seed=11, history_outputs=outputs)
    gates = accuracy_gates(pem, mc)
    assert [g.output for g in gates] == outputs
    assert all(g.passed for g in gates), [g.as_dict() for g in gates if not g.passed]
    print("largest |z| of the history tests:", max(max(abs(g.history_q_z), abs(g.history_d_z)) for g in gates))
    for scale in (1.1, 0.9):
        failed = [g.output for g in accuracy_gates(pem, mc, sigma_scale=scale) if not g.passed]
        assert len(failed) >= len(gates) // 2, (scale, failed)
        print(f"sigma x {scale}: {len(failed)} of {len(gates)} gates fail")


ERRORS = [
    ("not tables", "[train]\nvehicles = 3\n", "train.vehicles = 3: must be one or more [[train.vehicles]] tables"),
    ("no count", '[[train.vehicles]]\nname = "x"\n', "train.vehicles[1].count: missing key"),
    ("count 0", "[[train.vehicles]]\ncount = 0\n", "train.vehicles[1].count = 0: must be an integer in [1, 32]"),
    ("count float", "[[train.vehicles]]\ncount = 1.5\n", "train.vehicles[1].count = 1.5: must be an integer"),
    ("unknown key", "[[train.vehicles]]\ncount = 1\ncar_mass = 5.0\n",
     "train.vehicles[1].car_mass = 5.0: unknown key (did you mean 'car_body_mass'?)"),
    ("shared key", "[[train.vehicles]]\ncount = 1\ncontact_spacing = 1.4\n",
     "train.vehicles[1].contact_spacing = 1.4: not a key of a vehicle type"),
    ("out of range", "[[train.vehicles]]\ncount = 1\n[[train.vehicles]]\ncount = 1\ncar_body_mass = 5.0\n",
     "train.vehicles[2].car_body_mass = 5.0: must be in [1000, 200000] (kg)"),
    ("too short", "[[train.vehicles]]\ncount = 1\ncar_length = 15.0\n",
     "train.vehicles[1].half_bogie_spacing + train.vehicles[1].half_wheelbase = 8.75 + 1.25 = 10 m: must be < "
     "train.vehicles[1].car_length / 2 = 7.5 m"),
    ("conflict", "[train]\nn_cars = 4\n[[train.vehicles]]\ncount = 2\n",
     "train.n_cars = 4: must equal the sum of the train.vehicles counts, 2"),
    ("too many", "[[train.vehicles]]\ncount = 20\n[[train.vehicles]]\ncount = 20\n",
     "train.vehicles = 40 cars (the sum of the counts): must be at most 32"),
    ("name", '[[train.vehicles]]\ncount = 1\nname = " "\n', 'train.vehicles[1].name = " ": must be a non-empty string'),
    ("table of a number", "[train]\nvehicles = [1]\n", "train.vehicles[1] = 1: must be a table [[train.vehicles]]"),
]


@pytest.mark.parametrize("text, message", [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_every_bad_table_is_one_line(text, message):
    with pytest.raises(CaseError) as err:
        loads_case(text)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_bad_table_on_the_command_line_is_one_line(tmp_path, monkeypatch, capsys):
    """The command line's answer: ``pemvbi: error: KEY = VALUE: what is allowed``, status 2, no
    traceback (in-process, as tests/test_cli_errors.py)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_text("[[train.vehicles]]\ncount = 0\n", encoding="utf-8")
    capsys.readouterr()
    status = cli.main(["case", "check", "bad.toml"])
    out, err = capsys.readouterr()
    assert status == 2 and out == ""
    assert err == "pemvbi: error: train.vehicles[1].count = 0: must be an integer in [1, 32]\n", err


def test_docs_example_is_a_valid_consist():
    """docs/examples/mixed_consist.toml: a power car at each end of six trailers, 8 cars."""
    case = load_case(str(EXAMPLE))
    assert case["train"]["n_cars"] == 8 and [c.name for c in cars(case)] == ["power car"] + ["trailer"] * 6 + ["power car"]
    assert car_centres(case)[1:3] == [25.5, 50.5]


def test_a_consist_given_as_an_override_of_the_paper_case():
    """``train.vehicles`` set by an override on the paper case: ``train.n_cars`` is derived (the
    paper case's own value is no key the user gave)."""
    case = load_case("paper", ['train.vehicles=[{name = "power car", count = 1, car_body_mass = 52000.0}, '
                               '{name = "trailer", count = 2}]'])
    assert case["train"]["n_cars"] == 3 and [c.name for c in cars(case)] == ["power car", "trailer", "trailer"]
    with pytest.raises(CaseError, match="train.n_cars = 8: must equal the sum of the train.vehicles counts, 3"):
        load_case("paper", ['train.vehicles=[{name = "a", count = 3}]', "train.n_cars=8"])

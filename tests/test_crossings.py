"""First passage over the crossing and extreme values from the PEM, against Monte Carlo maxima;
the speed sweep against direct PEM runs."""

import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

import cases
from pages import numbers, page_tables
from montecarlo.runner import run_mc
from pem.case import load_case
from pem.pseudo_excitation import run_pem
from reliability.empirical import empirical_quantile_ci
from reliability.crossings import (crossing_windows, derailment_first_passage, derailment_margin,
                                   derailment_maximum_quantile, first_passage_series, first_passage_table)

SMALL = cases.small(200)
HISTORIES = ("ws1_force_z_left", "ws1_force_z_right", "ws1_force_y", "car1_acc_z", "car1_acc_y", "bridge_deck_acc_z")
N = 2000
LEVELS = (0.8, 0.95, 0.99)  # MC quantiles of the maxima: first-passage probabilities 20 %, 5 %, 1 %


def _runs(overrides):
    case = load_case("paper", overrides)
    pem = run_pem(case, n_jobs=2)
    mc = run_mc(case, N, seed=21, n_jobs=2, history_outputs=HISTORIES)
    return case, pem, mc


@pytest.fixture(scope="module")
def small():
    return _runs(SMALL)


def _check_first_passage(case, pem, mc, conservatism=0.0):
    """Wheel factors (wide band): the Poisson estimate within 4 binomial standard errors of the MC
    fraction of maxima above the level, plus ``conservatism`` (relative). Car-body accelerations
    (narrow band, the car's ~1 Hz modes): Poisson is conservative (independent crossings
    over-count clumps), never below the MC band. Returns {series: [(level, MC, PEM), ...]}."""
    seen = {}
    for name, (m, pf) in first_passage_series(pem, case, mc).items():
        rows = []
        for q in LEVELS:
            L = float(np.quantile(m, q))
            p_mc = float(np.mean(m > L))
            se = np.sqrt(p_mc * (1 - p_mc) / len(m))
            p = float(pf(L))
            rows.append((L, p_mc, p))
            assert p > p_mc - 4 * se, (name, q, p, p_mc)  # never unconservative
            if not name.startswith("car_body"):
                assert p < p_mc * (1 + conservatism) + 4 * se, (name, q, p, p_mc)
        seen[name] = rows
    return seen


@pytest.mark.slow
def test_first_passage_against_mc_maxima(small):
    seen = _check_first_passage(*small)
    assert "deck_acceleration" in seen  # the filtered deck acceleration of the reported span
    for key in ("car_body_acc_vertical", "car_body_acc_lateral"):
        assert seen[key][0][2] > seen[key][0][1]  # the stated conservatism of Poisson for the car body
    # Vanmarcke with the PEM's bandwidth q(t): the lateral car-body acceleration is the narrow-band
    # one here (its ~1 Hz modes), and the clumping correction brings the estimate closer to MC;
    # the vertical one has q ~ 0.7 (its acceleration spectrum is broad), and the correction is small
    dev = {k: sum(abs(p - mc) for _, mc, p in seen[k]) for k in seen}
    assert dev["car_body_acc_lateral (Vanmarcke)"] < dev["car_body_acc_lateral"]
    assert dev["car_body_acc_vertical (Vanmarcke)"] < dev["car_body_acc_vertical"] + 0.01


@pytest.mark.slow
def test_first_passage_gate_has_power(small):
    """The same comparison with every PEM sigma 10 % too large fails."""
    case, pem, mc = small
    import dataclasses

    wrong = dataclasses.replace(pem, std=pem.std * 1.1, std_rate=pem.std_rate * 1.1,
                                cov_rate=pem.cov_rate * 1.21, pq_cov=pem.pq_cov * 1.21,
                                pq_rate_cov=pem.pq_rate_cov * 1.21)
    with pytest.raises(AssertionError):
        _check_first_passage(case, wrong, mc)


def _margin_z(case, pem, mc):
    """Largest |z| of the MC estimates of sigma(W), sigma(dW/dt) and cov(W, W') against the PEM, for
    W = Q - L P (L = +-0.5) at steps across the crossing (dW/dt by central differences of the
    float32 histories)."""
    H = mc.histories.astype(float)
    win = crossing_windows(case, pem.time)["wheelset"][0]
    dt = case["analysis"]["dt"]
    steps = np.nonzero(win)[0][5:-5:60]
    z = []
    for L in (0.5, -0.5):
        W = H[:, 2] - L * H[:, 0]
        dW = (W[:, 2:] - W[:, :-2]) / (2 * dt)
        st = derailment_margin(pem, [L, L], 1)
        for i in steps:
            w, d = W[:, i], dW[:, i - 1]
            for est, ref in ((w.std(ddof=1), st.std[0, i]), (d.std(ddof=1), st.std_rate[0, i])):
                z.append((est / ref - 1) / np.sqrt(1 / (2 * (N - 1))))  # se of a sample std
            c = np.mean((w - w.mean()) * (d - d.mean()))
            ref = st.cov_rate[0, i]
            z.append((c - ref) / np.sqrt((st.std[0, i] ** 2 * st.std_rate[0, i] ** 2 + ref**2) / N))
    return np.abs(z).max(), len(z)


@pytest.mark.slow
def test_derailment_margin_statistics_against_mc(small):
    """sigma of W = Q - L P, of dW/dt and cov(W, W') from the PEM (pq_cov, pq_rate_cov) equal the
    MC estimates across 2000 histories within a Bonferroni band; a PEM sigma of the force rates
    10 % too large fails (power)."""
    import dataclasses

    from scipy import stats

    case, pem, mc = small
    zmax, m = _margin_z(case, pem, mc)
    limit = stats.norm.ppf(1 - 1e-3 / (2 * m))
    assert zmax < limit, (zmax, limit)
    wrong = dataclasses.replace(pem, std_rate=pem.std_rate * 1.1, cov_rate=pem.cov_rate * 1.1,
                                pq_rate_cov=pem.pq_rate_cov * np.array([1.1, 1.1, 1.21])[:, None])
    assert _margin_z(case, wrong, mc)[0] > limit


@pytest.mark.slow
def test_extreme_values_invert_and_match_mc(small):
    case, pem, mc = small
    q = derailment_maximum_quantile(pem, case, 0.9)
    pf = derailment_first_passage(pem, case, q)
    assert np.allclose(1 - pf, 0.9, atol=1e-5)
    m = first_passage_series(pem, case, mc)
    for s, side in enumerate(("left", "right")):
        # the 90 % value of the maximum: never below the MC order-statistic interval (99 %), and
        # above it by no more than the Poisson estimate's conservatism (measured: ~1-2 %)
        ci = empirical_quantile_ci(m[f"DR {side}"][0], 0.9, confidence=0.99)
        assert ci.lower <= q[0, s] <= ci.upper * 1.03, (side, q[0, s], ci)
    wrong = derailment_maximum_quantile(
        __import__("dataclasses").replace(pem, std=pem.std * 1.1, std_rate=pem.std_rate * 1.1,
                                          cov_rate=pem.cov_rate * 1.21, pq_cov=pem.pq_cov * 1.21,
                                          pq_rate_cov=pem.pq_rate_cov * 1.21), case, 0.9)
    assert np.all(wrong[0] > empirical_quantile_ci(m["DR left"][0], 0.9, confidence=0.99).upper * 1.03)
    tab = first_passage_table(pem, case)
    ev = tab[(tab["factor"] == "derailment_coefficient") & (tab["scope"] == "each")]
    assert np.all(ev["extreme_value"] >= 0) and np.all(ev["first_passage"] >= ev["pointwise_max"])
    assert set(tab["factor"]) == {"derailment_coefficient", "wheel_unloading_rate", "lateral_axle_force",
                                  "car_body_acc_vertical", "car_body_acc_lateral", "deck_acceleration"}


@pytest.mark.slow
def test_first_passage_paper_case_against_2000_samples():
    """The paper case at 350 km/h with its default grid (8 cars, 5 spans): first-passage
    probabilities of lowered barriers (MC 20 %, 5 %, 1 %) against 2000 MC maxima
    (benchmarks/study_first_passage.py gives the ratios per factor). Poisson's estimate is never
    unconservative, and the lateral force's crossings clump (its 10-20 Hz peak), so the band
    allows +100 %. On a coarse grid the HSM samples are lighter-tailed than Gaussian (few
    effective harmonics) and MC falls below the PEM: a property of the samples, not of the
    estimate."""
    seen = _check_first_passage(*_runs([]), conservatism=1.0)
    assert len(seen) == 10


@pytest.mark.slow
def test_sweep_pem_equals_direct_pem_run(tmp_path):
    sets = cases.cli_sets(cases.small(30))
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "sweep", *sets, "--speeds", "250:300:50", "--jobs", "2",
                        "--out", str(tmp_path / "sw")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "pem", *sets, "--speed", "300", "--out",
                        str(tmp_path / "direct")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    with xr.open_dataset(tmp_path / "sw" / "v300" / "pem.nc") as a, \
            xr.open_dataset(tmp_path / "direct" / "pem.nc") as b:
        for k in ("mean", "std", "std_rate", "cov_rate", "pq_cov", "pq_rate_cov"):
            assert np.array_equal(a[k].values, b[k].values), k
        assert a.attrs["case_hash"] == b.attrs["case_hash"]
    import pandas as pd

    sw = pd.read_csv(tmp_path / "sw" / "sweep.csv")
    assert sorted(set(np.round(sw["speed"] * 3.6, 6))) == [250.0, 300.0]
    assert {"factor", "pointwise_max", "first_passage", "extreme_value"} <= set(sw.columns)
    assert (sw["first_passage"] >= sw["pointwise_max"]).all()
    for name in ("index.html", "sweep.png", "sweep_all.csv"):
        assert (tmp_path / "sw" / name).stat().st_size > 0
    # the page in engineering units, the CSV in SI: the lateral axle force in kN (power check: not N)
    (page,) = page_tables((tmp_path / "sw" / "index.html").read_text())
    assert sorted(set(numbers(page["speed [km/h]"]))) == [250.0, 300.0]
    fay, fay_csv = page[page["factor"] == "lateral_axle_force"], sw[sw["factor"] == "lateral_axle_force"]
    assert (fay["unit"] == "kN").all() and (fay_csv["limit"] > 1e4).all()
    for column in ("limit", "extreme_value"):
        np.testing.assert_allclose(numbers(fay[column]), 1e-3 * fay_csv[column].to_numpy(), rtol=1e-3)
    # resume keeps the finished speeds
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "sweep", *sets, "--speeds", "250", "300", "--out",
                        str(tmp_path / "sw"), "--resume"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert pd.read_csv(tmp_path / "sw" / "sweep.csv").equals(sw)


@pytest.mark.parametrize("spec, needle", [("400:200:10", "START <= STOP"), ("a:b:c", "START:STOP:STEP"),
                                          ("0:100:10", "0 < START")])
def test_sweep_bad_speeds(tmp_path, spec, needle):
    r = subprocess.run([sys.executable, "-m", "reliability.cli", "sweep", "--speeds", spec, "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr

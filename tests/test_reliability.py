"""Safety factors, Table 6, envelopes and exceedance against Monte Carlo on a small case."""

import numpy as np
import pandas as pd
import pytest

from montecarlo.runner import run_mc
from pem.pseudo_excitation import run_pem
from pem.model import wheelset_window
from reliability.comparison import analyse, history_outputs_for
from reliability.envelopes import THREE_SIGMA_OUTSIDE
from reliability.factors import factor_distributions, factor_limits, sample_factors, static_loads
from reliability import comparison, crossings
from reliability.sigma_bins import bin_counts, bin_probabilities, theoretical_counts

# 200 grid points: with fewer the HSM marginal is visibly non-Gaussian in the far bins
N_SAMPLES = 256


@pytest.fixture(scope="module")
def runs(small_case):
    case = small_case(200)
    pem = run_pem(case)
    mc = run_mc(case, N_SAMPLES, seed=11, batch_size=128, history_outputs=history_outputs_for(case))
    return case, pem, mc


@pytest.fixture(scope="module")
def analysis(runs):
    return analyse(*runs)


def test_paper_theoretical_counts():
    """Table 6, last column: 10 / 395 / 6,420 / 40,770 / 102,390 of 300,000. The paper rounded the
    bin probabilities to four significant digits before multiplying; we reproduce that exactly
    and stay within that rounding (5e-5 relative of each p) without it."""
    paper = np.array([10, 395, 6420, 40770, 102390, 102390, 40770, 6420, 395, 10])
    p = bin_probabilities()
    assert np.isclose(p.sum(), 1.0, rtol=0, atol=1e-15)
    rounded = np.array([float(f"{x:.4g}") for x in p])
    assert np.array_equal(np.round(rounded * 300_000), paper)
    assert np.all(np.abs(theoretical_counts(300_000) - paper) <= 5e-4 * paper + 0.5)


def test_gaussian_factor_moments_follow_eqs_25_26(runs):
    case, pem, _ = runs
    d = factor_distributions(pem, case)
    P0, p_st = static_loads(case)
    assert np.allclose(P0, 0.5 * 9.81 * (40e3 + 2 * 3e3 + 4 * 2e3) / 4, rtol=1e-9)  # docs/paper_corrections.md 3: G/2
    j = 2  # wheelset 3
    for s, side in enumerate(("left", "right")):
        i = pem.index(f"ws{j + 1}_force_z_{side}")
        ol = d["wheel_unloading_rate"].params
        assert np.array_equal(ol["mean"][j, s], 1 - pem.mean[i] / P0[j])  # Eq. (25)
        assert np.array_equal(ol["std"][j, s], pem.std[i] / P0[j])
    iq = pem.index(f"ws{j + 1}_force_y")
    fay = d["lateral_axle_force"].params
    assert np.array_equal(fay["mean"][j, 0], 2 * pem.mean[iq])  # Eq. (26)
    assert np.array_equal(fay["std"][j, 0], 2 * pem.std[iq])
    # the Gaussian quantiles are mu + k sigma
    q = d["lateral_axle_force"].standard_quantiles([-1.0, 2.0])
    assert np.allclose(q[j, 0, 1], fay["mean"][j, 0] + 2 * fay["std"][j, 0], rtol=1e-12, atol=1e-9)
    # the limit of FAY: 0.85 (15 kN + P_st / 3) (docs/theory.md, Limits), about 50.3 kN for the paper's car
    assert factor_limits(case)["lateral_axle_force"] == pytest.approx(0.85 * (15e3 + p_st[0] / 3), rel=1e-12)
    assert factor_limits(case)["lateral_axle_force"] == pytest.approx(50.3e3, rel=2e-3)


def test_sample_factors_are_eqs_22_24():
    P_l, P_r, Q = np.array([[6e4, 5e4]]), np.array([[7e4, 6.5e4]]), np.array([[2e3, -1e3]])
    f = sample_factors(P_l, P_r, Q, 6.5e4)
    assert np.allclose(f["derailment_coefficient"][0], [[2e3 / 6e4, -1e3 / 5e4], [2e3 / 7e4, -1e3 / 6.5e4]])
    assert np.allclose(f["wheel_unloading_rate"][0], [[1 - 6e4 / 6.5e4, 1 - 5e4 / 6.5e4], [1 - 7e4 / 6.5e4, 0]])
    assert np.allclose(f["lateral_axle_force"][0, 0], [4e3, -2e3])


def test_bin_counts_against_direct_count():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(5, 300))
    edges = np.repeat(np.arange(-4.0, 5.0)[:, None], 300, axis=1)
    c = bin_counts(x, edges)
    direct = np.stack([np.histogram(row, bins=np.r_[-np.inf, np.arange(-4.0, 5.0), np.inf])[0] for row in x])
    assert np.array_equal(c, direct)


def test_table6_valid_test_passes_and_has_power(runs, analysis):
    """The MC counts of the small case pass the test across histories; a PEM sigma 10 % too large
    (bins too wide) fails it (power check, docs/statistics.md 2)."""
    t = analysis.table6
    assert set(t["factor"]) == {"derailment_coefficient", "wheel_unloading_rate", "lateral_axle_force"}
    assert len(t) == 5 * 10
    verdicts = t.groupby(["factor", "side"])["passed"].first()
    assert verdicts.all(), t[~t["passed"]][["factor", "side", "bin", "z", "z_limit"]]
    m = int(analysis.window.sum())
    assert np.allclose(t["expected"], np.tile(bin_probabilities(), 5) * N_SAMPLES * m)
    assert (t.groupby(["factor", "side"])["observed"].sum() == N_SAMPLES * m).all()
    assert t["tested"].sum() >= 5 * 6  # the central bins are testable at n = 256
    wrong = analyse(*runs, sigma_scale=1.1).table6
    failed = ~wrong.groupby(["factor", "side"])["passed"].first()
    assert failed.all(), wrong[["factor", "side", "bin", "z", "z_limit"]]


def test_envelope_outside_fraction(analysis):
    """About 0.27 % of the MC values fall outside the PEM three-sigma band: within 4 standard
    errors (across histories) of the theoretical value, for every series."""
    for key, env in analysis.envelopes.items():
        z = (env.outside_fraction - THREE_SIGMA_OUTSIDE) / env.outside_stderr
        assert abs(z) < 4, (key, env.outside_fraction, env.outside_stderr)
        assert np.all(env.pem_lower <= env.pem_upper)
        df = env.to_dataframe()
        assert len(df) == len(env.time) and df["in_window"].sum() == env.window.sum()


@pytest.mark.parametrize("factor, side", [("wheel_unloading_rate", 0), ("derailment_coefficient", 1),
                                          ("lateral_axle_force", 0)])
def test_pointwise_exceedance_against_monte_carlo(runs, analysis, factor, side):
    """With the limit lowered so that the probability is moderate, the PEM probability of exceeding
    it at a step equals the fraction of the 256 independent MC samples that do, within the
    binomial band (z < 4), at several steps; the probability with a 10 % wrong sigma differs."""
    case, pem, mc = runs
    w = analysis.wheelset
    d = analysis.distributions[factor].select(w)
    x = analysis.samples[factor][:, side]
    win = np.nonzero(analysis.window)[0]
    steps = win[:: max(1, len(win) // 8)]
    sd = d.params["std"] if d.kind == "normal" else d.params["std_num"]
    for it in steps:
        # a limit at the 90 % quantile of the MC values (away from the mean, both tails for two-sided)
        lim = float(np.quantile(np.abs(x[:, it]) if d.two_sided else x[:, it], 0.9))
        p = float(d.exceedance(lim)[0, side, it])
        obs = np.mean(np.abs(x[:, it]) > lim) if d.two_sided else np.mean(x[:, it] > lim)
        se = np.sqrt(p * (1 - p) / N_SAMPLES)
        assert abs(obs - p) < 4 * se, (it, lim, p, obs)
    assert np.all(sd[0, side, steps] > 0)


def test_exceedance_table(analysis):
    ex = analysis.exceedance
    assert set(ex["factor"]) == {"derailment_coefficient", "wheel_unloading_rate", "lateral_axle_force",
                                 "car_body_acc_vertical", "car_body_acc_lateral", "deck_acceleration"}
    for f, g in ex.groupby("factor"):
        best = g[g["scope"] == "max"]
        assert len(best) == 1
        assert best["probability"].iloc[0] == g[g["scope"] == "each"]["probability"].max()
        assert ((g["probability"] >= 0) & (g["probability"] <= 1)).all()
    ws = ex[(ex["factor"] == "wheel_unloading_rate") & (ex["scope"] == "each")]
    assert sorted(set(ws["wheelset"])) == [1, 2, 3, 4] and set(ws["side"]) == {"left", "right"}
    deck = ex[(ex["factor"] == "deck_acceleration") & (ex["scope"] == "each")]
    n_spans = analysis.case["bridge"]["n_spans"]
    assert sorted(deck["span"]) == list(range(1, n_spans + 1)) and deck["wheelset"].isna().all()
    # far below its limit every span's probability is 0: the worst span is the one of the largest
    # three-sigma value |mu| + 3 sigma
    assert (deck["probability"] == 0).all()
    d = analysis.acceleration_distributions["deck_acceleration"]
    level = (np.abs(d.params["mean"]) + 3 * d.params["std"])[:, 0, analysis.pem.time > 0].max(axis=1)
    worst = ex[(ex["factor"] == "deck_acceleration") & (ex["scope"] == "max")]["span"].iloc[0]
    assert worst == np.argmax(level) + 1 and len(set(np.round(level, 12))) == n_spans


def test_agreement_and_gates(analysis):
    ag = analysis.agreement
    assert len(ag) > 20
    sel = ag[ag["output"].isin(analysis.mc.history_names)]
    # 256 histories: sigma ratio within a few standard errors sqrt(1 / (2 n)) ~ 4.4 %
    assert (sel["mean_std_ratio"].sub(1).abs() < 0.05).all(), sel
    assert (sel["frac_in_chi2_band"] > 0.8).all()
    assert all(g.passed for g in analysis.gates)


def test_window_is_time_on_the_bridge(runs):
    case, pem, _ = runs
    win = wheelset_window(case, pem.time, 1)
    t_on = case["analysis"]["approach_length"] / (case["analysis"]["speed_kmh"] / 3.6)
    assert abs(pem.time[np.argmax(win)] - t_on) <= case["analysis"]["dt"] * 1.0001


def test_analysis_builds_each_factor_model_once(runs, monkeypatch):
    """analyse builds the factors' distributions, processes and windows once, and its first
    passage table equals the one built from nothing."""
    case, pem, mc = runs
    calls = []
    for name in ("factor_distributions", "factor_processes", "crossing_windows"):
        real = getattr(crossings, name)
        monkeypatch.setattr(crossings, name, lambda *a, _real=real, _name=name, **k: calls.append(_name) or _real(*a, **k))
    a = comparison.analyse(case, pem, mc)
    assert sorted(calls) == ["crossing_windows", "factor_distributions", "factor_processes"]
    monkeypatch.undo()
    pd.testing.assert_frame_equal(a.first_passage, crossings.first_passage_table(pem, case))

"""The discretisation error estimate (pem.discretisation) against the true error of a 2-car case:
the run at the defaults against one at a quarter of the step on a grid four times finer."""

import numpy as np
import pytest
import xarray as xr

import pem
from pem import discretisation, pseudo_excitation
from pem.discretisation import MEAN_SCALE, SIGMA_FLOOR, ErrorEstimate, refined_cases

BASE = {"train.n_cars": 2, "analysis.speed_kmh": 300.0, "analysis.approach_length": 20.0}
#: a coarse grid and a long step, whose errors are several per cent (the estimate's power check)
COARSE = {"track.n_frequencies": 48, "analysis.dt": 0.00125}
#: Below this the true error is compared against an upper bound only: float32 columns hold sigma
#: to about 1e-6 (tests/test_precision.py), two orders below it.
RESOLVED = 1e-4


def _true_errors(res, ref):
    """sigma and mean errors of ``res`` against ``ref`` by the estimate's own criteria."""
    stride = int(round((res.time[1] - res.time[0]) / (ref.time[1] - ref.time[0])))
    n = min(res.std.shape[1], ref.std[:, ::stride].shape[1])  # a step fewer where dt does not divide
    assert n >= res.std.shape[1] - 1
    rs, rm = ref.std[:, ::stride][:, :n], ref.mean[:, ::stride][:, :n]
    peak = rs.max(axis=1, keepdims=True)
    mask = rs > SIGMA_FLOOR * peak
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(mask, np.abs(res.std[:, :n] / rs - 1), 0.0)
    scale = np.maximum(np.abs(rm), MEAN_SCALE * peak)
    return e.max(axis=1), (np.abs(res.mean[:, :n] - rm) / scale).max(axis=1)


@pytest.fixture(scope="module")
def reference():
    case = pem.load_case("paper", {**BASE, "analysis.dt": 0.00025, "track.n_frequencies": 800})
    return pem.run_pem(case, n_jobs=2, psd_outputs=())


@pytest.fixture(scope="module")
def estimated(tmp_path_factory):
    out = tmp_path_factory.mktemp("estimated")
    res = pem.run_pem(pem.load_case("paper", BASE), n_jobs=2, error_estimate=True, out_dir=out)
    return res, out


def _assert_within_factor_two(est, true, floor):
    resolved = true >= floor
    ratio = est[resolved] / true[resolved]
    assert np.all((ratio >= 0.5) & (ratio <= 2.0)), (ratio.min(), ratio.max())
    assert np.all(est[~resolved] <= 2 * floor), est[~resolved].max()
    return resolved


@pytest.mark.slow
def test_sigma_estimate_within_a_factor_two_of_the_true_error(estimated, reference):
    """Every output's sigma estimate (step and grid together) lies within a factor 2 of its
    error against the dt/4, 4N run; at least ten outputs have an error above 0.1 %."""
    res, _ = estimated
    true, _ = _true_errors(res, reference)
    resolved = _assert_within_factor_two(res.errors.std_error, true, RESOLVED)
    assert np.count_nonzero(true[resolved] > 1e-3) >= 10


@pytest.mark.slow
def test_mean_estimate_within_a_factor_two_of_the_true_error(estimated, reference):
    """The mean's first-order rule overstates a faster convergence by at most 2 (its factor 2
    against 2^p / (2^p - 1)) and understates none faster than p = 0.59: within a factor 2 of the
    true error wherever that is resolved (1e-3: the mean's own scale of 1e-3 sigma)."""
    res, _ = estimated
    _, true = _true_errors(res, reference)
    resolved = _assert_within_factor_two(res.errors.mean_error, true, 1e-3)
    assert np.count_nonzero(resolved) >= 3


@pytest.mark.slow
def test_coarse_settings_are_estimated_and_flagged(reference):
    """Power check: on a grid of 48 points at 1.25 ms the errors reach several per cent; the
    estimate stays within a factor 2 and flags the outputs beyond 1 %."""
    res = pem.run_pem(pem.load_case("paper", {**BASE, **COARSE}), n_jobs=2, error_estimate=True)
    true, _ = _true_errors(res, reference)
    _assert_within_factor_two(res.errors.std_error, true, RESOLVED)
    beyond = {n for n, e in zip(res.names, true) if e > 0.015}
    assert beyond and beyond <= set(res.errors.flagged())


@pytest.mark.slow
def test_parts_come_from_their_own_refined_runs(estimated):
    """The time part is the step-refined run's, the grid part the grid-refined run's: each equals
    the Richardson rule of a separately computed refined run."""
    res, _ = estimated
    refined = refined_cases(res.case)
    assert refined["time"]["analysis"]["dt"] == res.case["analysis"]["dt"] / 2
    assert refined["grid"]["track"]["n_frequencies"] == 2 * res.case["track"]["n_frequencies"]
    grid = pem.run_pem(refined["grid"], n_jobs=2, psd_outputs=())
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(grid.std > 0, res.std / grid.std - 1, 0.0) * 4 / 3
    np.testing.assert_allclose(res.errors.std_grid, rel, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_pem_nc_holds_the_estimate_and_resume_reads_it(estimated, monkeypatch):
    res, out = estimated
    assert not (out / pseudo_excitation.ERROR_FOLDER).exists()  # the refined runs' files are gone
    with xr.open_dataset(out / "pem.nc", engine="h5netcdf") as ds:
        back = ErrorEstimate.from_dataset(ds.load())
    for k in ("std_error", "std_error_time", "std_error_grid", "mean_error"):
        assert np.array_equal(getattr(back, k), getattr(res.errors, k)), k
    np.testing.assert_allclose(back.std_time, res.errors.std_time, rtol=1e-6, atol=1e-9)
    monkeypatch.setattr(pseudo_excitation, "error_plans", lambda *a, **k: pytest.fail("recomputed"))
    again = pem.run_pem(res.case, n_jobs=2, error_estimate=True, out_dir=out, resume=True)
    assert np.array_equal(again.errors.std_error, res.errors.std_error)
    assert again.errors.flagged() == res.errors.flagged()


def test_estimate_added_to_a_finished_run_on_resume(tmp_path):
    """A run folder without the estimate gains it on resume: the refined runs only are computed,
    and the run's own statistics are those read back."""
    case = pem.load_case("paper", {"train.n_cars": 1, "bridge.n_spans": 2, "analysis.approach_length": 5.0,
                                   "track.n_frequencies": 16})
    first = pem.run_pem(case, out_dir=tmp_path)
    assert first.errors is None
    again = pem.run_pem(case, out_dir=tmp_path, resume=True, error_estimate=True)
    assert again.timings == {"loaded": True} and np.array_equal(again.std, first.std)
    assert again.errors is not None and again.errors.std_error.shape == (len(first.names),)
    table = again.errors.to_dataframe()
    assert list(table.columns) == ["output", "std_error", "std_error_time", "std_error_grid", "mean_error",
                                   "flagged"]
    assert list(table["output"]) == list(first.names)
    assert pem.run_pem(case, out_dir=tmp_path, resume=True).errors is not None


@pytest.mark.slow
def test_estimate_from_mismatched_runs_is_refused(estimated):
    res, _ = estimated
    other = pem.run_pem(pem.load_case("paper", {"train.n_cars": 1, "bridge.n_spans": 2,
                                               "analysis.approach_length": 5.0, "track.n_frequencies": 16}))
    with pytest.raises(ValueError, match="outputs of the result"):
        discretisation.estimate_errors(res, other, res)

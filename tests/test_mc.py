"""Monte Carlo runner: reproducibility, resume, backends, accuracy gates against the PEM."""

import json
import subprocess
import sys

import numpy as np
import pytest

import cases
from montecarlo import runner
from montecarlo.gates import accuracy_gates
from montecarlo.runner import run_mc
from pem.case import CaseError, load_case
from pem.pseudo_excitation import run_pem

SMALL = cases.small(24)
FIELDS = ("mean", "std", "extremes", "histories")


@pytest.fixture(scope="module")
def small(small_case):
    return small_case(24)


def _same(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)


@pytest.mark.slow
def test_identical_for_jobs_and_batch_sizes(small):
    a = run_mc(small, 40, seed=3, batch_size=16)
    assert _same(a, run_mc(small, 40, seed=3, batch_size=48))
    assert _same(a, run_mc(small, 40, seed=3, batch_size=16, n_jobs=2))
    assert not np.array_equal(a.std, run_mc(small, 40, seed=4, batch_size=16).std)


def test_combine_folds_each_batch_in_order_as_it_comes(small):
    """combine takes the batches one at a time and folds each in, in batch order, once those
    before it are in: a batch that comes early waits, and a folded batch's per-block moments
    are let go. In any order of arrival the result is the one-batch run's, bit for bit; a
    missing batch is named, and a batch that comes twice refused, whether it was folded or
    waits."""
    one = run_mc(small, 48, seed=5, batch_size=48)
    for order in ((0, 1, 2), (2, 0, 1)):
        plan = runner.plan_mc(small, 48, seed=5, batch_size=16)
        tasks = plan.tasks()
        assert len(tasks) == 3
        taken = {}

        def arriving():
            for b in order:
                folded = [k for k in taken if all(j in taken for j in range(k + 1))]
                assert all("block_mean" not in taken[k] for k in folded), (order, b)
                fn, args = tasks[b]
                got = fn(*args)
                taken[got[0]] = got[1]
                yield got

        assert _same(plan.combine(arriving()), one)
    plan = runner.plan_mc(small, 48, seed=5, batch_size=16)
    with pytest.raises(ValueError, match=r"^Monte Carlo batches \[1, 2\] have no result$"):
        plan.combine(fn(*args) for fn, args in plan.tasks()[:1])
    tasks = plan.tasks()
    for order, twice in (((0, 0, 1, 2), 0), ((1, 1, 0, 2), 1), ((0, 1, 0, 2), 0)):  # folded, waiting, folded
        with pytest.raises(ValueError, match=rf"^Monte Carlo batch {twice} came twice$"):
            plan.combine(tasks[b][0](*tasks[b][1]) for b in order)


def test_interrupted_run_resumes_to_identical_files(small, tmp_path, monkeypatch):
    full = run_mc(small, 48, seed=5, batch_size=16, out_dir=tmp_path / "full")
    calls = {"n": 0}
    real = runner._run_batch

    def flaky(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # the user stops the run during the second batch
        return real(*args, **kw)

    monkeypatch.setattr(runner, "_run_batch", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_mc(small, 48, seed=5, batch_size=16, out_dir=tmp_path / "part")
    monkeypatch.setattr(runner, "_run_batch", real)
    done = sorted(p.name for p in (tmp_path / "part").glob("batch_*.npz"))
    assert done == ["batch_00000.npz"]  # finished work kept, nothing half-written
    resumed = run_mc(small, 48, seed=5, batch_size=16, out_dir=tmp_path / "part", resume=True)
    assert resumed.timings["computed"] == 2
    assert _same(full, resumed)
    for name in ("batch_00000.npz", "batch_00001.npz", "batch_00002.npz"):
        with np.load(tmp_path / "full" / name) as x, np.load(tmp_path / "part" / name) as y:
            assert all(np.array_equal(x[k], y[k]) for k in x.files if k != "wall_s")
    with pytest.raises(CaseError, match="another run"):
        run_mc(small, 48, seed=6, batch_size=16, out_dir=tmp_path / "part", resume=True)


@pytest.mark.slow
def test_dask_local_cluster_equals_loky(small):
    from pem.parallel import dask_client

    loky = run_mc(small, 32, seed=7, batch_size=16, n_jobs=2)
    with dask_client(n_workers=2):
        dask = run_mc(small, 32, seed=7, batch_size=16, n_jobs=2, backend="dask")
    assert _same(loky, dask)


#: The small case on a girder continuous over three unequal spans.
CONTINUOUS = cases.small(24, "bridge.n_spans=3", "bridge.span_lengths=[24, 32, 24]", 'bridge.continuity="continuous"')


@pytest.mark.parametrize("extra", [SMALL, ["track.n_frequencies=100"], CONTINUOUS],
                         ids=["small", "paper-350", "continuous-3"])
@pytest.mark.slow
def test_accuracy_gates_pass_and_have_power(extra):
    """MC (100 samples, fixed seed) against the PEM on the same grid: every output's gate passes;
    with the PEM sigma 10 % too large or too small the gate fails (power check). The paper case
    runs at 350 km/h with a 100-point grid (the gate compares on a shared grid, whatever its size)."""
    case = load_case("paper", extra)
    pem = run_pem(case, n_jobs=2)
    mc = run_mc(case, 100, seed=11, n_jobs=2)
    gates = accuracy_gates(pem, mc)
    assert all(g.passed for g in gates), [g.as_dict() for g in gates if not g.passed]
    row = gates[0].as_dict()  # one flat row of plain numbers, as gates.csv holds it
    assert all(isinstance(v, (bool, int, float, str)) for v in row.values()), row
    assert row["var_chi2_band_lo"] < row["var_chi2_range_lo"] <= row["var_chi2_range_hi"] < row["var_chi2_band_hi"]
    assert "bridge_deck_acc_z" in {g.output for g in gates}  # the filtered output, PEM against MC
    for scale in (1.1, 0.9):
        failed = [g.output for g in accuracy_gates(pem, mc, sigma_scale=scale) if not g.passed]
        assert len(failed) >= len(gates) // 2, (scale, failed)
        assert "bridge_deck_acc_z" in failed, scale


@pytest.mark.slow
def test_mc_command_writes_stats_and_dataset(tmp_path):
    import pandas as pd
    import xarray as xr

    args = ["mc", "--case", "paper", "--samples", "20", "--seed", "2", "--jobs", "1", "--out", str(tmp_path / "m")]
    for s in SMALL:
        args += ["--set", s]
    r = subprocess.run([sys.executable, "-m", "reliability.cli", *args], capture_output=True, text=True, timeout=600,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(tmp_path / "m" / "mc_stats.csv")
    assert df.columns[0] == "time" and "ws1_force_y_std" in df.columns
    man = json.loads((tmp_path / "m" / "manifest.json").read_text())
    assert man["seed"] == 2 and man["n_samples"] == 20
    with xr.open_dataset(tmp_path / "m" / "mc.nc", engine="h5netcdf") as ds:
        assert ds["history"].shape[0] == 20
        np.testing.assert_allclose(ds["std"].sel(output="car1_acc_z").values, df["car1_acc_z_std"])
    # resuming with another seed is a one-line user error
    other = [("3" if a == "2" and args[i - 1] == "--seed" else a) for i, a in enumerate(args)]
    r = subprocess.run([sys.executable, "-m", "reliability.cli", *other, "--resume"],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "another run" in r.stderr


@pytest.mark.slow
def test_pytest_plugin_fixtures(pytester):
    pytester.makepyfile("""
        def test_gates(pemvbi_gates):
            assert pemvbi_gates and all(g.passed for g in pemvbi_gates)
    """)
    opts = ["--pemvbi-samples", "60", "--pemvbi-seed", "3"]
    for s in SMALL:
        opts += ["--pemvbi-set", s]
    result = pytester.runpytest_subprocess(*opts)
    result.assert_outcomes(passed=1)

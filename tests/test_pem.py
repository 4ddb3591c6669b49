"""Nonstationary PEM: identities, stationary limit, symmetry, chunking, CLI."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from cases import small
from pem.case import CaseError, load_case
from pem.io import read_netcdf
from pem.model import build_model, run_deterministic
from pem.pseudo_excitation import PEMResult, PseudoExcitation, plan_pem, run_pem
from pem.spectra import CONTACT_COMPONENT, IRREGULARITY_TYPES, frequency_grid, track_spectra

SMALL = small(12)


class PhasedCosines:
    """Columns m = 0..M-1: the cosine irregularity sqrt(2) A cos(kappa (x - x_ref) + 2 pi m / M)."""

    def __init__(self, kappa, amp, comp, x_ref, V, M=4):
        self.k, self.A, self.c, self.x0, self.V, self.M = kappa, amp, comp, x_ref, V, M

    def __call__(self, t, x):
        phi = 2 * np.pi * np.arange(self.M) / self.M
        arg = self.k * (x - self.x0)[:, None] + phi[None, :]
        s = np.zeros((len(x), 3, self.M))
        sd, sdd = np.zeros_like(s), np.zeros_like(s)
        w = self.k * self.V
        a = np.sqrt(2) * self.A
        s[:, self.c] = a * np.cos(arg)
        sd[:, self.c] = -a * w * np.sin(arg)
        sdd[:, self.c] = -a * w**2 * np.cos(arg)
        return s, sd, sdd


@pytest.mark.parametrize("rtype", IRREGULARITY_TYPES)
def test_pem_column_is_phase_average_of_cosine_runs(rtype):
    """|y~(t)|^2 of one grid point == mean over phases of y(t)^2 under the single cosine
    irregularity of that frequency (exact: M >= 3 equally spaced phases average cos^2 to 1/2),
    and likewise Re(conj(P~) Q~) == mean of P Q (the PEM cross-covariance)."""
    case = load_case("paper", SMALL + ["analysis.duration=0.9"])
    model = build_model(case)
    sys_, outs = model.system, model.outputs
    n, A = 0.21, 1e-3
    comp = CONTACT_COMPONENT[rtype]
    pe = PseudoExcitation([[n]], [[A]], [comp], sys_.axle_positions0[0], sys_.speed, deterministic=False)
    cos = PhasedCosines(2 * np.pi * n, A, comp, sys_.axle_positions0[0], sys_.speed)
    iP, iQ = outs.index("ws1_force_z_left"), outs.index("ws1_force_y")
    pem_pow, det_pow, pem_pq, det_pq = [], [], [], []
    ev = outs.stream()
    for st in sys_.integrate(model.n_steps, n_columns=2, excitation=pe):
        Y = ev.evaluate(st)
        pem_pow.append(Y[:, 0] ** 2 + Y[:, 1] ** 2)
        pem_pq.append(Y[iP, 0] * Y[iQ, 0] + Y[iP, 1] * Y[iQ, 1])
    ev = outs.stream()
    for st in sys_.integrate(model.n_steps, n_columns=4, excitation=cos):
        Y = ev.evaluate(st)
        det_pow.append((Y**2).mean(axis=1))
        det_pq.append((Y[iP] * Y[iQ]).mean())
    pem_pow, det_pow = np.array(pem_pow), np.array(det_pow)
    scale = pem_pow.max(axis=0) + 1e-300
    assert np.max(np.abs(pem_pow - det_pow) / scale) < 1e-9
    np.testing.assert_allclose(pem_pq, det_pq, rtol=0, atol=1e-9 * np.max(np.abs(pem_pq)))


def _frf_variance(case, rtype, names):
    """Stationary sigma^2 = sum_k |H(omega_k)|^2 S(n_k) dn_k of a car on rigid track, from the
    steady-state frequency response of the car's matrices (no time stepping)."""
    model = build_model(case)
    sys_, unit = model.system, model.system.unit
    nf = unit.n_free
    grid, spectra = frequency_grid(case), track_spectra(case)
    comp = CONTACT_COMPONENT[rtype]
    x0 = sys_.axle_positions0
    g0 = unit.contact_spacing
    var = np.zeros(len(names))
    for n, dn in zip(grid.n, grid.dn):
        kappa = 2 * np.pi * n
        w = kappa * sys_.speed
        D = -(w**2) * unit.M + 1j * w * unit.C + unit.K
        sp = np.zeros(unit.n_prescribed, complex)
        sp[comp::3] = np.sqrt(spectra[rtype](n) * dn) * np.exp(1j * kappa * (x0 - x0[0]))
        xf = np.linalg.solve(D[:nf, :nf], -D[:nf, nf:] @ sp)
        lam = D[nf:] @ np.concatenate([xf, sp])
        vals = {
            "car1_acc_z": -(w**2) * xf[unit.free_index("body.z")],
            "car1_acc_y": -(w**2) * xf[unit.free_index("body.y")],
            "ws1_force_z_left": lam[0] / 2 + lam[1] / g0,
            "ws1_force_y": lam[2] / 2,
        }
        var += np.abs([vals[k] for k in names]) ** 2
    return var


@pytest.mark.slow
def test_stationary_limit_matches_frequency_response():
    """Car on rigid track, long run: the PEM sigma at the end equals the FRF integral within 1 %."""
    case = load_case("paper", ["bridge.rigid=true", "train.n_cars=1", "analysis.duration=16",
                               "track.n_frequencies=40", "analysis.dt=0.0005"])
    res = run_pem(case)
    for rtype, names in (("profile", ["car1_acc_z", "ws1_force_z_left"]),
                         ("alignment", ["car1_acc_y", "ws1_force_y"])):
        ref = np.sqrt(_frf_variance(case, rtype, names))
        r = IRREGULARITY_TYPES.index(rtype)
        got = np.array([res.std_by_type[res.index(n), r, -1] for n in names])
        np.testing.assert_allclose(got, ref, rtol=1e-2)


def test_symmetric_setup_decouples_vertical_and_lateral():
    """Track on the centre line (e = h = 0): the profile excites no lateral response, alignment
    and cross-level no vertical car-body bounce or vertical bridge deflection."""
    res = run_pem(load_case("paper", SMALL + ["track.eccentricity=0", "track.height=0"]))
    r_pro, r_cl, r_al = (IRREGULARITY_TYPES.index(t) for t in ("profile", "cross_level", "alignment"))
    for name in ("car1_acc_y", "ws1_force_y", "bridge_disp_y", "bridge_rot_x"):
        i = res.index(name)
        assert res.std_by_type[i, r_pro].max() < 1e-9 * res.std_by_type[i, r_al].max(), name
    for name in ("car1_acc_z", "bridge_disp_z"):
        i = res.index(name)
        for r in (r_cl, r_al):
            assert res.std_by_type[i, r].max() < 1e-9 * res.std_by_type[i, r_pro].max(), name


def test_variance_is_sum_of_types_and_psd_integrates_to_variance():
    res = run_pem(load_case("paper", SMALL))
    np.testing.assert_allclose(res.std**2, (res.std_by_type**2).sum(axis=1), rtol=1e-12)
    # sum_k S(omega_k, t) d omega_k = sigma^2(t) (Eq. (1)); PSD stored in float32
    dw = 2 * np.pi * res.speed * res.grid.dn
    for j, name in enumerate(res.psd_names):
        i = res.index(name)
        var = (res.psd[j].astype(float) * dw[:, None]).sum(axis=0)
        np.testing.assert_allclose(var, res.std[i] ** 2, rtol=1e-5, atol=1e-6 * res.std[i].max() ** 2)
    # correlation coefficients are correlations
    i = res.index("ws1_force_z_left")
    j = res.index("ws1_force_y")
    rho = res.pq_cov[0, 0] / np.maximum(res.std[i] * res.std[j], 1e-300)
    assert np.all(np.abs(rho) <= 1 + 1e-9)


def test_wheel_force_rate_covariances():
    """cov(P, Q'), cov(P', Q), cov(P', Q') (for the crossing rate of Q/P): the product rule
    d cov(P, Q)/dt = cov(P', Q) + cov(P, Q') holds to the O(dt^2) of the central differences, and
    the covariance matrix of [P, Q, P', Q'] is positive semi-definite at every step."""
    case = load_case("paper", SMALL + ["track.eccentricity=0.0"])
    res = run_pem(case)
    dt = case["analysis"]["dt"]
    for j in (0, 3):
        for s, side in enumerate(("left", "right")):
            iP, iQ = res.index(f"ws{j + 1}_force_z_{side}"), res.index(f"ws{j + 1}_force_y")
            c = res.pq_rate_cov[j, s]
            lhs = (res.pq_cov[j, s, 2:] - res.pq_cov[j, s, :-2]) / (2 * dt)
            rhs = c[1, 1:-1] + c[0, 1:-1]
            scale = np.abs(rhs).max() + 1e-300
            assert np.abs(lhs - rhs).max() < 0.02 * scale + 1e-12, (j, side)
            V = np.zeros((res.time.size, 4, 4))
            V[:, 0, 0], V[:, 1, 1] = res.std[iP] ** 2, res.std[iQ] ** 2
            V[:, 2, 2], V[:, 3, 3] = res.std_rate[iP] ** 2, res.std_rate[iQ] ** 2
            V[:, 0, 1] = V[:, 1, 0] = res.pq_cov[j, s]
            V[:, 0, 2] = V[:, 2, 0] = res.cov_rate[iP]
            V[:, 1, 3] = V[:, 3, 1] = res.cov_rate[iQ]
            V[:, 0, 3] = V[:, 3, 0] = c[0]
            V[:, 1, 2] = V[:, 2, 1] = c[1]
            V[:, 2, 3] = V[:, 3, 2] = c[2]
            d = np.sqrt(np.maximum(np.einsum("tii->ti", V), 1e-300))
            R = V / d[:, :, None] / d[:, None, :]
            assert np.linalg.eigvalsh(R).min() > -1e-8


@pytest.mark.slow
def test_chunked_and_parallel_runs_equal_one_pass_bit_for_bit():
    """The slabs' arithmetic does not depend on the run they are in and their sums are added
    exactly, so chunks, jobs and lockstep blocks change no bit of any statistic."""
    case = load_case("paper", SMALL[:-1] + ["track.n_frequencies=30"])  # 4 slabs of 8 points, 2 padded
    one = run_pem(case)
    runs = {"chunks of 5 points (1 slab)": run_pem(case, chunk_size=5),
            "chunks of 16 points, 2 jobs": run_pem(case, chunk_size=16, n_jobs=2),
            "blocks of 1 slab in lockstep": run_pem(case, block_columns=48),
            "default split on 2 jobs": run_pem(case, n_jobs=2)}
    assert runs["chunks of 5 points (1 slab)"].timings["columns"] == [48, 48, 48, 48 + 1]
    # the first, larger chunk here (ceil(4 (1/2 + 0.04)) = 3 slabs), the other and the mean on a worker
    assert runs["default split on 2 jobs"].timings["columns"] == [3 * 48, 48 + 1]
    for name, other in runs.items():
        for a in ("mean", "std", "std_by_type", "std_rate", "cov_rate", "mean_rate", "pq_cov", "pq_rate_cov",
                  "spectral_moments", "psd"):
            assert np.array_equal(getattr(other, a), getattr(one, a)), (name, a)
    assert one.psd.shape[1] == 30  # the padding points are not reported
    with pytest.raises(ValueError, match="block_columns"):
        run_pem(case, block_columns=0)


@pytest.mark.slow
def test_mean_is_the_deterministic_run():
    """The PEM's mean is the smooth-track run in double precision, integrated beside the
    single-precision pseudo columns: the same bits as run_deterministic."""
    case = load_case("paper", SMALL)
    res = run_pem(case, n_jobs=2)
    det = run_deterministic(build_model(case))
    assert res.mean.dtype == np.float64
    assert np.array_equal(res.mean, det.values)


def _memory_root(a: np.ndarray) -> np.ndarray:
    """The array whose memory ``a`` keeps alive (the end of its chain of bases)."""
    while isinstance(a.base, np.ndarray):
        a = a.base
    return a


def test_combine_merges_each_chunk_as_it_comes_and_keeps_no_sums():
    """combine takes the chunks one at a time: when it asks for a chunk, every chunk before it
    has already been merged and its sums taken out of its result (so the combination holds two
    chunks' sums whatever their number); the result is the one-pass run's, bit for bit, and
    each of its arrays keeps only its own memory (none is a view of the sums)."""
    case = load_case("paper", SMALL[:-1] + ["track.n_frequencies=30", "analysis.duration=0.5"])
    plan = plan_pem(case, chunk_size=8)
    assert len(plan.tasks()) == 4
    taken = []

    def one_at_a_time():
        for fn, args in plan.tasks():
            assert all(not any(k.startswith("sums_") for k in part) for part in taken)
            i, part = fn(*args)
            taken.append(part)
            yield i, part

    res = plan.combine(one_at_a_time())
    one = run_pem(case)
    # two chunks as if read back: combined twice with the others, they are left as they were
    loaded = dataclasses.replace(plan, loaded=dict(fn(*args) for fn, args in plan.tasks()[:2]))
    assert len(loaded.tasks()) == 2
    again = [loaded.combine(fn(*args) for fn, args in loaded.tasks()) for _ in range(2)]
    fn, args = plan.tasks()[0]
    with pytest.raises(ValueError, match="^PEM chunk 0 came twice$"):
        plan.combine([fn(*args), fn(*args)])
    for f in dataclasses.fields(PEMResult):
        a = getattr(res, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, getattr(one, f.name)), f.name
            assert all(np.array_equal(getattr(r, f.name), a) for r in again), f.name
            assert _memory_root(a).nbytes == a.nbytes, f.name


def _where(i):
    import os

    return i, os.getpid()


def test_run_tasks_here_first_keeps_task_order():
    """here_first: the first task runs in this process, the others on workers; results in order."""
    import os

    from pem.parallel import run_tasks

    out = list(run_tasks([(_where, (i,)) for i in range(5)], n_jobs=2, here_first=True))
    assert [i for i, _ in out] == list(range(5))
    assert out[0][1] == os.getpid() and all(pid != os.getpid() for _, pid in out[1:])


@pytest.mark.slow
def test_rate_statistics_of_a_harmonic_column():
    """For a pseudo-response y~ = a e^{i w t} in steady state, sigma_y' = w sigma_y, cov(y, y') = 0;
    checked on the stationary car with a narrow band (two points within 0.2 % of 10 m) to the
    band width plus the O((w dt)^2) of the central difference."""
    case = load_case("paper", ["bridge.rigid=true", "train.n_cars=1", "analysis.duration=12",
                               "track.n_frequencies=2", "track.wavelength_min=9.99",
                               "track.wavelength_max=10.01", "analysis.dt=0.0005"])
    res = run_pem(case)
    i = res.index("car1_acc_z")
    w = 2 * np.pi * res.speed * res.grid.n.mean()
    assert res.std_rate[i, -2] == pytest.approx(w * res.std[i, -2], rel=2e-3 + (w * 0.0005) ** 2)
    assert abs(res.cov_rate[i, -2]) < 1e-3 * res.std[i, -2] * res.std_rate[i, -2]


@pytest.mark.slow
def test_pem_command_writes_dataset_and_stats(tmp_path):
    import pandas as pd
    import xarray as xr

    args = ["pem", "--case", "paper", "--speed", "300", "--out", str(tmp_path / "p")]
    for s in SMALL:
        args += ["--set", s]
    r = subprocess.run([sys.executable, "-m", "reliability.cli", *args], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    df = pd.read_csv(tmp_path / "p" / "pem_stats.csv")
    assert df.columns[0] == "time"
    assert {"bridge_disp_z_mean", "bridge_disp_z_std", "ws4_force_y_std"} <= set(df.columns)
    with xr.open_dataset(tmp_path / "p" / "pem.nc", engine="h5netcdf") as ds:
        assert set(ds.dims) >= {"time", "frequency", "output"}
        assert ds["frequency"].attrs["units"] == "Hz"
        assert ds.attrs["speed_m_s"] == pytest.approx(300 / 3.6)
        assert "speed_kmh = 300" in ds.attrs["case_toml"]
        np.testing.assert_allclose(ds["std"].sel(output="bridge_disp_z").values, df["bridge_disp_z_std"])
    # read back as a PEMResult; a truncated copy is a one-line CaseError naming the file
    back = read_netcdf(tmp_path / "p" / "pem.nc", PEMResult.from_dataset)
    assert back.case == load_case("paper", ["analysis.speed_kmh=300", *SMALL])
    np.testing.assert_allclose(back.std[back.names.index("bridge_disp_z")], df["bridge_disp_z_std"])
    cut = tmp_path / "cut.nc"
    cut.write_bytes((tmp_path / "p" / "pem.nc").read_bytes()[:4096])
    with pytest.raises(CaseError, match=r"cut\.nc': not a readable netCDF-4 file \(.*truncated"):
        read_netcdf(cut, PEMResult.from_dataset)


def _max_rel(a, b):
    """max over outputs and times (where sigma_ref > 5 % of its max) of |a/b - 1|."""
    err = 0.0
    for i in range(a.shape[0]):
        m = b[i] > 0.05 * b[i].max()
        if m.any():
            err = max(err, float(np.max(np.abs(a[i, m] / b[i, m] - 1))))
    return err


@pytest.mark.slow
def test_frequency_grid_convergence():
    """sigma(t) against a grid four times finer falls as the grid is refined.

    Vehicle outputs (smooth response spectra) converge fast already on these grids: the gate is
    a three-fold drop per doubling (measured: ten-fold). The lightly damped bridge resonances (zeta = 1 %) are
    resolved only once the log-grid spacing is below their half-power width 2 zeta, so on these
    coarse grids the bridge outputs' error only decreases (the paper-case numbers are in
    benchmarks/study_convergence.py).
    """
    base = ["train.n_cars=1", "bridge.n_spans=2", "analysis.approach_length=5"]
    runs = {N: run_pem(load_case("paper", base + [f"track.n_frequencies={N}"])) for N in (20, 40, 80, 160)}
    names = runs[20].names
    veh = [i for i, n in enumerate(names) if n.startswith(("car", "ws"))]
    brg = [i for i, n in enumerate(names) if n.startswith("bridge")]
    for idx, factor in ((veh, 0.35), (brg, 1.0)):
        e20 = _max_rel(runs[20].std[idx], runs[80].std[idx])
        e40 = _max_rel(runs[40].std[idx], runs[160].std[idx])
        assert e40 < factor * e20, (e20, e40)


def _worst_errors(res, ref, stride):
    """max over outputs and significant steps of |sigma/sigma_ref - 1| (sigma_ref above 5 % of its
    maximum) and of |mu - mu_ref| / max(|mu_ref|, 0.1 max sigma_ref) (1 % of the mean, or 1e-3 of
    the sigma scale where the mean is near zero), the reference at every ``stride``-th step."""
    rs, rm = ref.std[:, ::stride], ref.mean[:, ::stride]
    n = min(rs.shape[1], res.std.shape[1])
    s, m, rs, rm = res.std[:, :n], res.mean[:, :n], rs[:, :n], rm[:, :n]
    es, em = {}, {}
    for i, name in enumerate(res.names):
        if rs[i].max() <= 0:
            continue
        es[name] = _max_rel(s[i:i + 1], rs[i:i + 1])
        em[name] = float(np.max(np.abs(m[i] - rm[i]) / np.maximum(np.abs(rm[i]), 0.1 * rs[i].max())))
    return es, em


@pytest.mark.parametrize("speed", [250, 350])
@pytest.mark.slow
def test_default_time_step_is_converged(speed):
    """At the default dt every sigma(t) is within 1 % of a run at dt/4, and every mean within 1 %
    (or 1e-3 of its sigma scale near zero); with the trapezoidal rule (no pre-warping) at the
    same dt the bridge accelerations are several per cent off (power check). Errors fall more
    than three-fold from dt to dt/2 (second order: four-fold asymptotically)."""
    base = ["train.n_cars=1", "bridge.n_spans=2", "analysis.approach_length=5", "track.n_frequencies=40",
            f"analysis.speed_kmh={speed}"]
    run = {dt: run_pem(load_case("paper", base + [f"analysis.dt={dt}"])) for dt in (0.001, 0.0005, 0.00025)}
    es, em = _worst_errors(run[0.001], run[0.00025], 4)
    assert max(es.values()) < 0.01, sorted(es.items(), key=lambda kv: -kv[1])[:3]
    assert max(em.values()) < 0.01, sorted(em.items(), key=lambda kv: -kv[1])[:3]
    es2, _ = _worst_errors(run[0.0005], run[0.00025], 2)
    assert max(es.values()) / max(es2.values()) > 3.0
    trap = run_pem(load_case("paper", base + ['analysis.integrator="average-acceleration"']))
    et, _ = _worst_errors(trap, run[0.00025], 4)
    assert max(et[k] for k in ("bridge_acc_z", "bridge_acc_y", "bridge_acc_rx")) > 0.03, et


@pytest.mark.slow
def test_dask_backend_equals_loky():
    """Chunks on a dask.distributed LocalCluster (2 workers) give the loky result, bit for bit."""
    from pem.parallel import dask_client

    case = load_case("paper", SMALL)
    loky = run_pem(case, chunk_size=5, n_jobs=2)
    with dask_client(n_workers=2):
        dask = run_pem(case, chunk_size=5, n_jobs=2, backend="dask")
    for a in ("mean", "std", "std_by_type", "std_rate", "cov_rate", "mean_rate", "pq_cov", "pq_rate_cov",
              "spectral_moments", "psd"):
        assert np.array_equal(getattr(dask, a), getattr(loky, a)), a


@pytest.mark.parametrize("rigid", [False, True])
def test_units_before_the_bridge_are_integrated_as_one(rigid):
    """Under the PEM's harmonic columns, units that have not reached the bridge respond alike up
    to a phase (identical units, from rest, rigid track): the integrator advances one of them and
    mirrors the others (TrainBridgeSystem.mirror_units). Every array of every step state equals
    the full integration's to round-off, while units enter the bridge one after another (and on
    rigid track, where one unit stands for the whole run)."""
    case = load_case("paper", ["train.n_cars=3", "bridge.n_spans=2", "analysis.approach_length=30",
                               "analysis.duration=1.2", "track.n_frequencies=6", f"bridge.rigid={str(rigid).lower()}"])
    model = build_model(case)
    sys_ = model.system
    grid, spectra = frequency_grid(case), track_spectra(case)
    amp = np.array([np.sqrt(spectra[r](grid.n) * grid.dn) for r in IRREGULARITY_TYPES])
    pe = PseudoExcitation(np.tile(grid.n, (3, 1)), amp, [CONTACT_COMPONENT[r] for r in IRREGULARITY_TYPES],
                          sys_.axle_positions0[0], sys_.speed, deterministic=True)
    gw = np.zeros(pe.n_columns)
    gw[0] = 1.0

    def states(mirror):
        return [(st.mirrored_from is not None, [np.array(a) for a in (st.af, st.lam, st.xf, st.vf, st.aq, st.xq)])
                for st in sys_.replaced(mirror_units=mirror).integrate(model.n_steps, n_columns=pe.n_columns, excitation=pe,
                                         gravity_weights=gw)]

    mirrored = []
    for (m, a), (_, b) in zip(states(True), states(False)):
        mirrored.append(m)
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * np.abs(y).max(initial=1e-300))
    mirrored = np.array(mirrored)
    assert len(mirrored) == model.n_steps + 1
    if rigid:
        assert mirrored[1:].all()
    else:  # mirrored until the last unit meets the bridge, then all units advanced
        assert mirrored[1] and not mirrored[-1]


@pytest.mark.parametrize("rigid,chunk_size", [pytest.param(False, 8, marks=pytest.mark.slow), (True, 8),
                                              pytest.param(False, None, marks=pytest.mark.slow)],
                         ids=["bridge-2-chunks", "rigid-2-chunks", "bridge-1-chunk-2-blocks"])
def test_pem_statistics_with_mirrored_units_equal_the_full_integration(rigid, chunk_size):
    """The PEM sums of the mirrored units are copied from the unit they mirror (|y~|^2 and the
    products of its differences are invariant under the phase), their outputs not evaluated,
    and a unit that starts to be advanced gets its two earlier outputs as mirror images: every
    statistic, the PSD of outputs of mirrored units included, equals the full integration's to
    round-off, with two chunks and with two blocks in lockstep in one chunk."""
    case = load_case("paper", ["train.n_cars=3", "bridge.n_spans=2", "analysis.approach_length=30",
                               "analysis.duration=1.2", "track.n_frequencies=16", "analysis.precision=float64",
                               f"bridge.rigid={str(rigid).lower()}"])
    psd = ["car3_acc_y", "car2_acc_z", "ws12_force_y", "ws5_force_z_left", "car1_acc_z"]
    res = {}
    model = build_model(case)
    for mirror in (True, False):
        m = dataclasses.replace(model, system=model.system.replaced(mirror_units=mirror))
        plan = plan_pem(m, psd_outputs=psd, block_columns=48, chunk_size=chunk_size)  # blocks of 1 slab
        res[mirror] = plan.combine(fn(*args) for fn, args in plan.tasks())
    for a in ("mean", "std", "std_rate", "cov_rate", "mean_rate", "pq_cov", "pq_rate_cov", "spectral_moments",
              "psd"):
        x, y = getattr(res[False], a), getattr(res[True], a)
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-12 * np.abs(x).max() if a != "psd" else 1e-6 * np.abs(x).max(),
                                   err_msg=a)

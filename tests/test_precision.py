"""Single precision (``analysis.precision = "float32"``) against double precision.

The acceleration form of Newmark's rule (pem.system, Eq. (S.3)) keeps the state's relative
precision, so float32 columns should differ from float64 ones by round-off growth only: unit
round-off u = 6e-8, accumulated as a random walk over the ~1340 steps of these runs
(sqrt(1340) ~ 37) and multiplied by the condition of a step's sums, kappa. The deterministic
column sums static loads ~10x larger than their dynamic increments, and single columns (the PSD)
do not average their errors as sigma does, so we take kappa = 50: a bound of 1e-4 on relative
differences (observed: 1e-6 for sigma, 5e-6 for the Monte Carlo mean, 3e-5 for the PSD; the
PEM's mean runs in double precision). The same bound holds between the float32 results of two
CPUs, whose BLAS kernels round the products differently: each is within BOUND of the float64
result, so they agree within 2 BOUND. A displacement-form
integrator in float32 would miss it by orders of magnitude (accelerations recovered as
4/dt^2 (x_n+1 - x_n) - ... lose ~(omega dt)^-2 ~ 1e4 of the unit round-off).
"""

import numpy as np
import pytest

from montecarlo.excitation import SampleColumns
from montecarlo.hsm import HarmonicSuperposition
from montecarlo.runner import BLOCK, run_mc
from pem.case import load_case
from pem.model import build_model
from pem.pseudo_excitation import PseudoExcitation, run_pem
from pem.spectra import frequency_grid, track_spectra

CASE = ["train.n_cars=2", "bridge.n_spans=2", "analysis.approach_length=20", "track.n_frequencies=24"]
BOUND = 1e-4
# rates are central differences of float32 outputs over 2 dt: the difference of two nearby
# values loses a factor 1 / (2 omega dt) of relative precision; the slowest content here is the
# car-body motion near 1 Hz, 1 / (2 * 2 pi * 1 Hz * 1 ms) ~ 80 (observed: 7e-5)
BOUND_RATE = 80 * BOUND


def _rel(a, b):
    """Largest difference relative to the largest magnitude, per output row."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.abs(a).max(axis=-1, keepdims=True)
    return float((np.abs(a - b) / np.where(scale > 0, scale, 1.0)).max())


@pytest.fixture(scope="module")
def pem_pair():
    out = {}
    for p in ("float64", "float32"):
        out[p] = run_pem(load_case("paper", CASE + [f"analysis.precision={p}"]))
    return out


@pytest.mark.slow
def test_pem_single_precision_matches_double(pem_pair):
    a, b = pem_pair["float64"], pem_pair["float32"]
    for key in ("std", "mean"):
        assert _rel(getattr(a, key), getattr(b, key)) < BOUND, key
    for key in ("std_rate", "cov_rate"):
        assert _rel(getattr(a, key), getattr(b, key)) < BOUND_RATE, key
    assert _rel(a.pq_cov.reshape(-1, a.pq_cov.shape[-1]), b.pq_cov.reshape(-1, b.pq_cov.shape[-1])) < BOUND
    assert _rel(a.psd.reshape(-1, a.psd.shape[-1]), b.psd.reshape(-1, b.psd.shape[-1])) < BOUND


@pytest.mark.slow
def test_single_precision_really_is_single(pem_pair):
    """Power check: the difference is round-off of float32, not zero (both runs are not double)."""
    a, b = pem_pair["float64"], pem_pair["float32"]
    assert _rel(a.std, b.std) > 1e-9


def _outputs(sys_, outs, n_steps, exc, n_columns, slab_width, gravity_weights=None):
    """Every step's outputs (n_steps + 1, n_outputs, n_columns) of a float32 integration."""
    ev = outs.stream()
    return np.array([ev.evaluate(st).copy() for st in sys_.integrate(
        n_steps, n_columns=n_columns, slab_width=slab_width, excitation=exc, gravity_weights=gravity_weights,
        dtype=np.float32)])


@pytest.mark.slow
def test_other_product_rounding_agrees_within_twice_the_bound():
    """Another CPU's BLAS kernels round the float32 products otherwise. Every float32 result lies
    within BOUND of the float64 one, so two float32 results of different roundings agree within
    2 BOUND (rates 2 BOUND_RATE). Stand-in for another CPU: the same columns integrated in other
    slabs (other product shapes, so other kernels and blockings in BLAS; on some kernels the
    same bits), for the PEM's sigma and sigma of the rate and for Monte Carlo statistics."""
    case = load_case("paper", CASE)
    model = build_model(case)
    sys_, outs, dt = model.system, model.outputs, model.system.dt
    P = 4
    n = np.geomspace(0.02, 2.0, 3 * P)
    amp = np.sqrt(1e-7 * n**-2 * (n[1] / n[0] - 1) * n)  # sqrt(S dn) of a smooth spectrum
    exc = PseudoExcitation(np.tile(n, (3, 1)), np.tile(amp, (3, 1)), [0, 1, 2], sys_.axle_positions0[0], sys_.speed,
                           deterministic=False, slab_points=P)
    sig, rate = [], []
    for W in (exc.slab_width, exc.n_columns):
        y = _outputs(sys_, outs, model.n_steps, exc, exc.n_columns, W).astype(float)
        sig.append(np.sqrt((y**2).sum(axis=2)).T)
        rate.append(np.sqrt((((y[2:] - y[:-2]) / (2 * dt)) ** 2).sum(axis=2)).T)
    assert _rel(*sig) < 2 * BOUND and _rel(*rate) < 2 * BOUND_RATE
    assert _rel(1.1 * sig[0], sig[1]) > 2 * BOUND  # power: a 10 % error in sigma is seen
    # Monte Carlo: 32 samples in two slabs of 16 and in one slab of 32
    gen = HarmonicSuperposition(frequency_grid(case), track_spectra(case))
    samples = [gen.sample(3, k) for k in range(32)]
    stats = []
    for W in (BLOCK, 32):
        cols = SampleColumns(samples, sys_.axle_positions0, sys_.speed, n_columns=32, dt=dt, dtype=np.float32,
                             slab_width=W)
        y = _outputs(sys_, outs, model.n_steps, cols, 32, W, gravity_weights=np.ones(32)).astype(float)
        stats.append((y.mean(axis=2).T, y.std(axis=2, ddof=1).T))
    for a, b in zip(*stats):
        assert _rel(a, b) < 2 * BOUND


def test_integrator_state_dtype_follows_request():
    model = build_model(load_case("paper", CASE))
    sys_ = model.system
    exc = PseudoExcitation(np.array([[0.1]]), np.array([[1e-3]]), [0], sys_.axle_positions0[0], sys_.speed)
    for dtype in (np.float32, np.float64):
        for st in sys_.integrate(3, n_columns=exc.n_columns, excitation=exc, dtype=dtype):
            pass
        assert st.aq.dtype == dtype and st.af.dtype == dtype and st.lam.dtype == dtype
    with pytest.raises(ValueError, match="dtype"):
        next(sys_.integrate(3, dtype=np.float16))


def test_mc_single_precision_matches_double():
    res = {p: run_mc(load_case("paper", CASE + [f"analysis.precision={p}"]), 16, seed=3)
           for p in ("float64", "float32")}
    a, b = res["float64"], res["float32"]
    assert _rel(a.std, b.std) < BOUND
    assert _rel(a.mean, b.mean) < BOUND

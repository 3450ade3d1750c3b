"""``smcmc.bench.peers``: the bootstrap filter of Chopin's ``particles`` library on our model agrees
with the exact Kalman filter and with our own bootstrap filter, is reproducible without touching
numpy's global generator, and validates its input (src/smcmc/bench/peers.py)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

pytest.importorskip("particles")

from smcmc import Scenario, ScenarioConfig, simulate, track
from smcmc.bench import peers
from smcmc.bench.peers import (
    PeerResult,
    legacy_global_seed,
    particles_bootstrap,
    scan_log_likelihood,
)
from smcmc.filters import make_problem
from smcmc.metrics import position_rmse

# ---------------------------------------------------------------------------------------------
# Tolerances. A particle estimate of a posterior mean has standard error about sd / sqrt(n_e),
# with sd the posterior standard deviation and n_e the effective sample size. We assume
# n_e = ESS_ASSUMED = 20 at every scan, below everything measured beforehand:
#   * clutter-free 10-scan scenario below (seed 11), N = 2000, 8 seeds: weight ESS >= 101.8;
#     across 24 seeds the across-seed variance of the peer's mean gives an effective ESS of
#     78-493 per scan and component (median 187), so the weight ESS is an honest proxy;
#   * the same with irregular times and two empty scans, N = 2000, 12 seeds: weight ESS >= 26.9
#     (the scans after an empty one are the hard ones), hence N = 4000 in that test;
#   * the cluttered small_scenario of conftest, N = 2000, 10 seeds: weight ESS >= 57 for the
#     peer and >= 55 for ours.
# Every z-score must satisfy |z| <= Z_MAX = 4.5; P(|Z| > 4.5) = 6.8e-6, so with 40 z-scores
# (10 scans x 4 components) a correct filter fails by chance with probability <= 2.7e-4 (union
# bound), and much less in truth since the real ESS is 4-10x the assumed one. Measured max |z|:
# 0.61-1.27 (clutter-free), 0.62-1.51 (irregular times), 0.82-1.32 (peer vs ours in clutter).
# In absolute terms the Kalman allowance is 4.5 * 0.21 / sqrt(20) = 0.21 in position and
# 4.5 * 0.41 / sqrt(20) = 0.42 in velocity.
#
# Variances: a weighted variance from n_e = 20 draws is biased low by about 1/n_e = 0.05 and
# has relative sd sqrt(2 / n_e) = 0.32 per scan; averaged over 10 weakly correlated scans the
# sd is 0.10, so the scan-averaged ratio peer / Kalman must lie in 1 +- 0.3 per component
# (measured 0.90-1.13). The negative controls show that both checks have teeth.
N_PARTICLES = 2000
ESS_ASSUMED = 20.0
Z_MAX = 4.5
VAR_RATIO_TOL = 0.3


@pytest.fixture(scope="module")
def clutter_free_10() -> Scenario:
    """No clutter, 20 target points a scan, 10 scans: the Kalman filter is the exact posterior."""
    return simulate(ScenarioConfig(lambda_clutter=0.0, lambda_target=20.0, n_steps=10), seed=11)


@pytest.fixture(scope="module")
def peer_clutter_free(clutter_free_10) -> PeerResult:
    return particles_bootstrap(clutter_free_10, n_particles=N_PARTICLES, seed=0)


def kalman_disagreements(peer: PeerResult, kf) -> list[str]:
    """Every way in which ``peer`` disagrees with the Kalman posterior ``kf`` (see above)."""
    var_kf = np.einsum("tii->ti", kf.covariances)
    z = (peer.estimates - kf.estimates) / np.sqrt(var_kf / ESS_ASSUMED)
    out = [
        f"scan {k} component {c}: mean z = {z[k, c]:.2f}"
        for k, c in zip(*np.nonzero(np.abs(z) > Z_MAX), strict=True)
    ]
    ratio = (peer.variances / var_kf).mean(axis=0)
    out += [
        f"component {c}: scan-averaged variance ratio {ratio[c]:.3f}"
        for c in np.nonzero(np.abs(ratio - 1.0) > VAR_RATIO_TOL)[0]
    ]
    return out


def _kalman_on(scenario: Scenario, scans=None, **config_changes):
    """The Kalman filter on ``scenario``'s prior with other scans or model parameters."""
    cfg = scenario.config.replace(**config_changes)
    return track(
        method="kalman",
        scans=scenario.scans if scans is None else scans,
        model=cfg.model,
        prior_mean=scenario.prior_mean,
        prior_cov=scenario.prior_cov,
        times=scenario.times,
    )


def test_agrees_with_kalman_without_clutter(clutter_free_10, peer_clutter_free):
    kf = track(clutter_free_10, method="kalman")
    assert peer_clutter_free.estimates.shape == kf.estimates.shape == (10, 4)
    assert kalman_disagreements(peer_clutter_free, kf) == []


def test_kalman_check_catches_a_wrong_posterior(clutter_free_10, peer_clutter_free):
    """Negative controls: data shifted by 0.5 (2.4 posterior sd; measured max |z| 12.8) and a
    likelihood twice as sharp (Sigma / 2; measured position variance ratio 1.8-1.9)."""
    shifted = [z + 0.5 for z in clutter_free_10.scans]
    assert kalman_disagreements(peer_clutter_free, _kalman_on(clutter_free_10, scans=shifted))
    sharper = _kalman_on(clutter_free_10, meas_cov=0.5 * np.eye(2))
    assert any("variance ratio" in p for p in kalman_disagreements(peer_clutter_free, sharper))


def test_irregular_times_and_empty_scans(clutter_free_10):
    """Per-scan intervals (the first stays the model's dt) and empty scans, against the Kalman
    filter; with the times ignored the Kalman means would sit up to 9.9 allowances away."""
    s = clutter_free_10
    scans = list(s.scans)
    scans[3] = scans[7] = np.empty((0, 2))
    times = np.cumsum(np.linspace(0.5, 1.5, s.n_steps))
    irregular = Scenario(s.model, tuple(scans), s.prior_mean, s.prior_cov, s.truth, times)
    peer = particles_bootstrap(irregular, n_particles=2 * N_PARTICLES, seed=1)
    kf = track(irregular, method="kalman")
    assert kalman_disagreements(peer, kf) == []
    assert kalman_disagreements(peer, track(irregular, method="kalman", times=np.arange(10.0)))


def test_no_data_follows_the_prior_prediction_at_our_timing():
    """Every scan empty, irregular times: the estimates must be the prior pushed through the
    intervals, N(m_k, P_k) of the Kalman filter. This is the test of the timing convention (the
    first step predicts from x_0; scan k uses interval k), which data-rich scans hide: with 20
    points a scan, a PX0 equal to the prior of x_0, or PX using the previous interval, changes
    the posterior by far less than the allowances above.

    Tolerance: with no data the weights stay equal and the particles are i.i.d. draws of the
    prediction (measured: ESS = N exactly, z with Var = P_k / N of sd 1.05 and max 2.7 over 10
    seeds). We allow for an ESS of N / 2 anyway: |z| <= Z_MAX with Var = P_k / (N / 2), and
    |log(variance / P_k)| <= Z_MAX sqrt(2 / (N / 2)) = 0.09 (measured max 0.038). The mistakes
    above move the scan-0 mean by one position unit (z about 45), scan k's mean by
    dts[k] - dts[0] (up to 0.5; z up to 14), or the scan-0 velocity variance by a factor 3.5.
    """
    cfg = ScenarioConfig(n_steps=10, lambda_clutter=0.0)
    data = {
        "scans": [np.empty((0, 2))] * cfg.n_steps,
        "model": cfg.model,
        "prior_mean": cfg.prior_mean,
        "prior_cov": cfg.prior_cov,
        "times": np.cumsum(np.linspace(0.5, 1.5, cfg.n_steps)),
    }
    n = 10_000
    peer = particles_bootstrap(n_particles=n, seed=2, **data)
    kf = track(method="kalman", **data)
    var = np.einsum("tii->ti", kf.covariances)
    z = (peer.estimates - kf.estimates) / np.sqrt(var / (n / 2))
    assert np.abs(z).max() <= Z_MAX, np.round(z, 2)
    log_ratio = np.log(peer.variances / var)
    assert np.abs(log_ratio).max() <= Z_MAX * math.sqrt(2.0 / (n / 2)), np.round(log_ratio, 3)


def test_agrees_with_our_bootstrap_in_clutter(small_scenario):
    """The two filters estimate the same posterior, so their estimates differ by two independent
    Monte Carlo errors: sd sqrt(var (1/n_e + 1/n_e)) with n_e = ESS_ASSUMED each, var the
    posterior variance (the average of the two filters' estimates of it).

    Mean RMSE: to first order in the estimate difference d_k, RMSE_k changes by the projection
    of d_k / sqrt(2) on the direction of the position error, whose sd is at most
    sqrt(max_c var_kc / n_e); so the scan average changes with sd at most
    sqrt(sum_k max_c var_kc / n_e) / T (0.014 here), and the allowance is Z_MAX times that
    (0.06, against mean RMSEs of about 0.1). Measured over 10 seed pairs: |difference| <= 0.012.
    """
    peer = particles_bootstrap(small_scenario, n_particles=N_PARTICLES, seed=12)
    ours = track(small_scenario, method="bootstrap", seed=12, n_particles=N_PARTICLES)
    var = 0.5 * (peer.variances + np.einsum("tii->ti", ours.covariances))
    z = (peer.estimates - ours.estimates) / np.sqrt(var * 2.0 / ESS_ASSUMED)
    assert np.abs(z).max() <= Z_MAX, np.round(z, 2)
    t = small_scenario.n_steps
    tol = Z_MAX * math.sqrt(np.sum(var[:, :2].max(axis=1)) / ESS_ASSUMED) / t
    assert abs(peer.mean_rmse - ours.mean_rmse) <= tol, (peer.mean_rmse, ours.mean_rmse, tol)


def test_result_layout(small_scenario):
    res = particles_bootstrap(small_scenario, n_particles=50, seed=3)
    t = small_scenario.n_steps
    assert res.estimates.shape == res.variances.shape == (t, 4)
    assert res.ess.shape == (t,) and np.all((res.ess >= 1.0) & (res.ess <= 50.0 + 1e-9))
    np.testing.assert_array_equal(res.rmse, position_rmse(res.estimates, small_scenario.truth))
    assert res.mean_rmse == pytest.approx(float(np.mean(res.rmse)))
    assert res.n_particles == 50 and res.seconds > 0.0
    no_truth = particles_bootstrap(
        scans=small_scenario.scans,
        model=small_scenario.model,
        prior_mean=small_scenario.prior_mean,
        prior_cov=small_scenario.prior_cov,
        n_particles=50,
        seed=3,
    )
    assert no_truth.rmse is None and no_truth.mean_rmse is None
    np.testing.assert_array_equal(no_truth.estimates, res.estimates)


def test_accepts_a_problem(small_scenario):
    problem = make_problem(small_scenario, None, None, None, None, None, None)
    a = particles_bootstrap(problem, n_particles=50, seed=4)
    b = particles_bootstrap(small_scenario, n_particles=50, seed=4)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    with pytest.raises(ValueError, match="Problem"):
        particles_bootstrap(problem, scans=small_scenario.scans)


# ---------------------------------------------------------------------------------------------
# Reproducibility and numpy's global generator


def test_same_seed_same_estimates_other_seed_differs(small_scenario):
    a = particles_bootstrap(small_scenario, n_particles=100, seed=5)
    b = particles_bootstrap(small_scenario, n_particles=100, seed=5)
    c = particles_bootstrap(small_scenario, n_particles=100, seed=6)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    np.testing.assert_array_equal(a.ess, b.ess)
    assert not np.array_equal(a.estimates, c.estimates)
    # A SeedSequence is the same seed as its integer.
    d = particles_bootstrap(small_scenario, n_particles=100, seed=np.random.SeedSequence(5))
    np.testing.assert_array_equal(a.estimates, d.estimates)


def _global_state_equal(s1, s2) -> bool:
    return s1[0] == s2[0] and np.array_equal(s1[1], s2[1]) and tuple(s1[2:]) == tuple(s2[2:])


def test_global_generator_is_left_as_it_was(small_scenario):
    np.random.seed(2015)  # noqa: NPY002
    np.random.standard_normal()  # noqa: NPY002 - leave a cached Gaussian in the state too
    before = np.random.get_state()  # noqa: NPY002
    particles_bootstrap(small_scenario, n_particles=100, seed=5)
    assert _global_state_equal(np.random.get_state(), before)  # noqa: NPY002
    # ...and the caller's global seed does not leak into the run.
    np.random.seed(1)  # noqa: NPY002
    a = particles_bootstrap(small_scenario, n_particles=100, seed=5)
    np.random.seed(2)  # noqa: NPY002
    b = particles_bootstrap(small_scenario, n_particles=100, seed=5)
    np.testing.assert_array_equal(a.estimates, b.estimates)


def test_global_generator_is_restored_after_an_error():
    before = np.random.get_state()  # noqa: NPY002
    with pytest.raises(RuntimeError, match="boom"), legacy_global_seed(9):
        np.random.random(3)  # noqa: NPY002
        raise RuntimeError("boom")
    assert _global_state_equal(np.random.get_state(), before)  # noqa: NPY002


# ---------------------------------------------------------------------------------------------
# The likelihood, and input errors


@pytest.mark.parametrize("rates", [(40.0, 160.0), (20.0, 0.0)], ids=["clutter", "no_clutter"])
@pytest.mark.parametrize("chunk", [1, 7, peers.CHUNK_ELEMENTS])
def test_scan_log_likelihood_matches_the_model(rates, chunk, rng):
    cov = np.array([[2.0, 0.6], [0.6, 0.5]])
    cfg = ScenarioConfig(lambda_target=rates[0], lambda_clutter=rates[1], meas_cov=cov)
    model = cfg.model
    points = rng.uniform(-30.0, 30.0, size=(23, 2))
    positions = rng.uniform(-30.0, 30.0, size=(11, 2))
    got = scan_log_likelihood(positions, points, model.measurement.kernel_record, chunk=chunk)
    want = [model.log_likelihood(points, p) for p in positions]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    empty = scan_log_likelihood(positions, np.empty((0, 2)), model.measurement.kernel_record)
    np.testing.assert_array_equal(empty, np.zeros(11))


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_bad_n_particles_is_named(small_scenario, bad):
    with pytest.raises(ValueError, match="n_particles"):
        particles_bootstrap(small_scenario, n_particles=bad)


def test_bad_scenario_is_named():
    with pytest.raises(ValueError, match="scenario"):
        particles_bootstrap("not a scenario")


def test_missing_library_names_the_install(monkeypatch, small_scenario):
    peers._library.cache_clear()
    monkeypatch.setitem(sys.modules, "particles", None)  # makes `import particles` fail
    try:
        with pytest.raises(ImportError, match="pip install particles"):
            particles_bootstrap(small_scenario, n_particles=10)
    finally:
        peers._library.cache_clear()

"""``track``: correctness of the samplers against the exact Kalman filter, accuracy at the
paper's defaults, reproducibility, cost accounting, empty scans and input validation
(src/smcmc/filters/, src/smcmc/kalman.py and the kernels they call)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from smcmc import Scenario, ScenarioConfig, TrackResult, methods, simulate, track
from smcmc.kalman import kalman_scan

# ---------------------------------------------------------------------------------------------
# Correctness: with lambda_clutter = 0 the posterior is Gaussian and the Kalman filter on the
# scan mean is exact (DESIGN.md, "Mathematics that is easy to get wrong").
#
# Settings and tolerances, measured beforehand on the seed-11 scenario of
# ScenarioConfig(lambda_clutter=0, lambda_target=20) with 8 sampler seeds:
#   standard,  n_iter=2000, n_burn=500: effective sample size of the posterior mean, estimated
#     as KF variance / across-seed variance of the MCMC mean, median 57-107 per component and
#     minimum 12.7 over the 20 scans; scan-averaged variance ratio MCMC/KF 0.92-1.04
#     (per-component means 0.95-0.99); max |z| with ESS=10 over 80 z-scores: 1.0-1.95.
#   bootstrap, n_particles=2000: ESS median 107-227, minimum 36.1; variance ratios 0.94-1.05;
#     max |z| with ESS=10: 0.74-1.03.
# We assume ESS = 10 per scan (below every measured value) for both methods, so the standard
# error of a posterior-mean estimate is sqrt(var_kf / 10), and require every one of the
# 20 scans x 4 components = 80 z-scores to satisfy |z| <= 4.5. For a normal statistic
# P(|Z| > 4.5) = 6.8e-6, so by the union bound the test fails by chance with probability
# <= 80 * 6.8e-6 = 5.4e-4 (and much less in truth: the measured median ESS is 6-20x larger).
# In absolute terms the allowance is 4.5 * 0.21 / sqrt(10) = 0.30 in position and
# 4.5 * 0.40 / sqrt(10) = 0.57 in velocity.
#
# Variance: a sample variance from ESS n_e draws is biased low by about 1/n_e (0.1 at n_e = 10)
# and has relative sd sqrt(2 / n_e) = 0.45 per scan; averaged over 20 scans (errors only weakly
# correlated from scan to scan) the sd is about 0.45 / sqrt(20) = 0.10, so the scan-averaged
# ratio must lie in 1 +- 0.3 (bias plus 2 sd) per component. The negative control below shows
# 0.3 is tight enough to catch a likelihood scaled by a factor of 2 (measured ratio 0.51-0.53).
#
# Why 20 points per scan and not the paper's 500: at 500 target points the posterior is so
# narrow that the paper's sampler (independence joint draw from the predictive + a 0.01 I
# random walk) mixes poorly in velocity. Measured on the same seed-11 scenario with
# lambda_clutter = 0 and 8 seeds: at the paper's N = 500, N_burn = 125 the velocity ESS has
# median 4.4-5.2 (minimum 0.4) and the velocity variance ratio is 0.72-0.76; even at N = 2000
# the velocity ESS median is 15-20 (minimum 2.5) and the ratio 0.88-0.90. That is a property of
# the algorithm, not a bug, but it would force a tolerance too wide to catch anything; at 20
# points per scan the chain mixes and the test has teeth.
N_ITER, N_BURN = 2000, 500
N_PARTICLES = 2000
ESS_ASSUMED = 10.0
Z_MAX = 4.5
VAR_RATIO_TOL = 0.3


def kalman_disagreements(result: TrackResult, kf: TrackResult) -> list[str]:
    """Every way in which ``result`` disagrees with the Kalman posterior ``kf`` (see above)."""
    var_kf = np.einsum("tii->ti", kf.covariances)
    var_mc = np.einsum("tii->ti", result.covariances)
    z = (result.estimates - kf.estimates) / np.sqrt(var_kf / ESS_ASSUMED)
    out = []
    for k, c in zip(*np.nonzero(np.abs(z) > Z_MAX), strict=True):
        out.append(f"scan {k} component {c}: mean z = {z[k, c]:.2f}")
    ratio = (var_mc / var_kf).mean(axis=0)
    for c in np.nonzero(np.abs(ratio - 1.0) > VAR_RATIO_TOL)[0]:
        out.append(f"component {c}: scan-averaged variance ratio {ratio[c]:.3f}")
    return out


def _with_model(scenario: Scenario, scans=None, **config_changes) -> Scenario:
    """The same scans (or ``scans``) and prior under a model with some parameters changed."""
    cfg = scenario.config.replace(**config_changes)
    return Scenario(
        model=cfg.model,
        scans=tuple(scenario.scans if scans is None else scans),
        prior_mean=scenario.prior_mean,
        prior_cov=scenario.prior_cov,
        truth=scenario.truth,
        config=cfg,
    )


def _run(scenario, method, seed=0, **kw):
    if method == "bootstrap":
        kw.setdefault("n_particles", N_PARTICLES)
    return track(scenario, method=method, seed=seed, n_iter=N_ITER, n_burn=N_BURN, **kw)


@pytest.fixture(scope="module")
def kalman(clutter_free_scenario):
    return track(clutter_free_scenario, method="kalman")


@pytest.fixture(scope="module", params=["standard", "bootstrap"])
def sampler_run(request, clutter_free_scenario):
    return _run(clutter_free_scenario, request.param)


def test_kalman_filter_matches_information_form(clutter_free_scenario, kalman):
    """The oracle itself: an independent information-form filter on every point (not the
    scan mean, and no gain/Joseph algebra) must give the same posterior to rounding."""
    s = clutter_free_scenario
    a = s.model.motion.transition_matrix()
    q = s.model.motion.noise_covariance()
    r_inv = np.linalg.inv(s.model.measurement.meas_cov)
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    m, p = s.prior_mean, s.prior_cov
    for k, z in enumerate(s.scans):
        mp, pp = a @ m, a @ p @ a.T + q
        pp_inv = np.linalg.inv(pp)
        info = pp_inv + z.shape[0] * h.T @ r_inv @ h
        p = np.linalg.inv(info)
        m = p @ (pp_inv @ mp + h.T @ r_inv @ z.sum(axis=0))
        np.testing.assert_allclose(kalman.estimates[k], m, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(kalman.covariances[k], p, rtol=1e-8, atol=1e-12)
    assert kalman.particles is None and kalman.likelihood_evaluations == 0


def test_sampler_agrees_with_kalman(sampler_run, kalman):
    assert sampler_run.estimates.shape == kalman.estimates.shape == (20, 4)
    problems = kalman_disagreements(sampler_run, kalman)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    ("control", "changes"),
    [
        # Likelihood scaled wrongly (Sigma doubled = every log-term halved in curvature): the
        # means barely move (max |z| 1.0-1.6) but the position variance ratio is 0.51-0.53.
        ("meas_cov doubled", {"meas_cov": 2.0 * np.eye(2)}),
        # Likelihood too sharp (Sigma halved): position variance ratio 1.84-1.93.
        ("meas_cov halved", {"meas_cov": 0.5 * np.eye(2)}),
    ],
)
def test_negative_control_wrong_likelihood_scale(
    sampler_run, clutter_free_scenario, control, changes
):
    """The same sampler output must disagree with a Kalman filter run on a wrong model: the
    tolerances above are tight enough to catch a likelihood off by a factor of 2."""
    wrong = track(_with_model(clutter_free_scenario, **changes), method="kalman")
    assert kalman_disagreements(sampler_run, wrong), f"tolerance too loose to catch {control}"


def test_negative_control_biased_mean(sampler_run, clutter_free_scenario):
    """A Kalman filter on data shifted by 0.5 (2.4 posterior sd) must be told apart by the mean
    check alone (z about 0.5 / 0.066 = 7.6 > 4.5 on the x position of every scan)."""
    shifted = [z + np.array([0.5, 0.0]) for z in clutter_free_scenario.scans]
    wrong = track(_with_model(clutter_free_scenario, scans=shifted), method="kalman")
    problems = kalman_disagreements(sampler_run, wrong)
    assert sum("component 0: mean z" in p for p in problems) >= 10, problems


@pytest.mark.parametrize("method", ["standard", "bootstrap"])
def test_empty_scans_are_predicted_through(clutter_free_scenario, method):
    """Scans with M_k = 0 (first and middle) are pure predictions; still exact vs Kalman."""
    scans = list(clutter_free_scenario.scans)
    scans[0] = scans[9] = np.empty((0, 2))
    s = _with_model(clutter_free_scenario, scans=scans)
    kf = track(s, method="kalman")
    res = _run(s, method)
    assert np.all(np.isfinite(res.estimates)) and np.all(np.isfinite(res.covariances))
    assert res.n_points[0] == res.n_points[9] == 0
    problems = kalman_disagreements(res, kf)
    assert not problems, "\n".join(problems)


def test_empty_scans_with_clutter_model(small_scenario):
    scans = list(small_scenario.scans)
    scans[0] = scans[3] = np.empty((0, 2))
    for method in ("standard", "bootstrap"):
        res = track(
            scans=scans,
            model=small_scenario.model,
            prior_mean=small_scenario.prior_mean,
            prior_cov=small_scenario.prior_cov,
            truth=small_scenario.truth,
            method=method,
            seed=5,
        )
        assert np.all(np.isfinite(res.estimates)) and np.all(np.isfinite(res.covariances))
        assert np.all(np.isfinite(res.particles)) and np.all(np.isfinite(res.rmse))


def test_all_scans_empty_follow_the_prior_prediction():
    """No data at all: the standard sampler's samples are the predictive N(A^k m0, P_k).

    Tolerance: with M_k = 0 every joint draw is accepted and the refinement targets
    p(x_k | x_{k-1}) exactly, so given the previous scan's n = N - N_burn particles the kept
    samples are i.i.d. from the empirical predictive. The error e_k of the sample mean then obeys
    e_k = A e_{k-1} + eta_k with Var(eta_k) = P_k / n, e_0 ~ P_0 / n: we compute Var(e_k) exactly
    and require |z| <= 4.5 on all 80 components (union bound 5.4e-4; measured |z| sd 0.93,
    max 3.7 over 10 seeds).
    Covariance: the sample covariance inherits the genealogy's drift; measured sd of
    log(sample var / P_k) 0.17 (an ESS of about 2 / 0.17^2 = 69). Assuming ESS 20, sd(log) =
    sqrt(2/20) = 0.32 and 4.5 sd = 1.42: |log ratio| <= 1.42, while P_k grows 600-fold over the
    run, so a covariance that failed to grow would be caught.
    """
    cfg = ScenarioConfig()
    model = cfg.model
    n_iter, n_burn = 500, 125
    n = n_iter - n_burn
    res = track(
        scans=[np.empty((0, 2))] * cfg.n_steps,
        model=model,
        prior_mean=cfg.prior_mean,
        prior_cov=cfg.prior_cov,
        seed=0,
        n_iter=n_iter,
        n_burn=n_burn,
    )
    assert res.likelihood_evaluations == 0
    assert res.acceptance["joint"] == 1.0
    a, q = model.motion.transition_matrix(), model.motion.noise_covariance()
    m, p, v = cfg.prior_mean, cfg.prior_cov, cfg.prior_cov / n
    pos_var = []
    for k in range(cfg.n_steps):
        m, p = a @ m, a @ p @ a.T + q
        v = a @ v @ a.T + p / n
        np.testing.assert_allclose(a @ np.linalg.matrix_power(a, k) @ cfg.prior_mean, m)
        z = (res.estimates[k] - m) / np.sqrt(np.diag(v))
        assert np.all(np.abs(z) <= Z_MAX), f"scan {k}: z = {z}"
        log_ratio = np.log(np.diag(res.covariances[k]) / np.diag(p))
        assert np.all(np.abs(log_ratio) <= 1.42), f"scan {k}: log variance ratio {log_ratio}"
        pos_var.append(np.trace(res.covariances[k][:2, :2]))
    # Grows: the predictive variance per position coordinate rises 1.2 -> 13.9 -> 94 -> 305 ->
    # 708 at scans 1, 5, 10, 15, 20, each step far more than the sampling noise allowed above.
    assert np.all(np.diff(np.array(pos_var)[[0, 4, 9, 14, 19]]) > 0)
    kf = track(
        scans=[np.empty((0, 2))] * cfg.n_steps,
        model=cfg.replace(lambda_clutter=0.0).model,
        prior_mean=cfg.prior_mean,
        prior_cov=cfg.prior_cov,
        method="kalman",
    )
    np.testing.assert_allclose(kf.estimates[-1], m, rtol=1e-12)
    np.testing.assert_allclose(kf.covariances[-1], p, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Accuracy at the paper's defaults


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_paper_defaults_rmse_well_below_measurement_noise(seed):
    """Measured mean position RMSE (simulate seed = track seed = s, n_iter 500, n_burn 125):
    s=1: 0.0445, 2: 0.0454, 3: 0.0313, 4: 0.0502, 5: 0.0356 -- about the posterior sd
    (~0.045 with 500 target points in clutter). The bar 0.2 is 4x above every measured value
    and 5x below the measurement sd 1.0: a sampler locked on clutter, lagging a scan, or
    ignoring the data fails it."""
    s = simulate(ScenarioConfig(), seed=seed)
    res = track(s, method="standard", seed=seed)
    assert res.mean_rmse < 0.2
    want = np.sqrt(((res.estimates[:, :2] - s.truth[:, :2]) ** 2).mean(axis=1))
    np.testing.assert_allclose(res.rmse, want, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Reproducibility


def _assert_same_result(a: TrackResult, b: TrackResult):
    np.testing.assert_array_equal(a.estimates, b.estimates)
    np.testing.assert_array_equal(a.covariances, b.covariances)
    if a.particles is None:
        assert b.particles is None
    else:
        np.testing.assert_array_equal(a.particles, b.particles)
    assert a.likelihood_evaluations == b.likelihood_evaluations
    assert a.acceptance == b.acceptance
    assert a.subsample_fraction == b.subsample_fraction
    assert set(a.diagnostics) == set(b.diagnostics)
    for key, val in a.diagnostics.items():
        np.testing.assert_array_equal(val, b.diagnostics[key])


@pytest.mark.parametrize("method", ["standard", "bootstrap"])
def test_same_seed_same_result_different_seed_different(small_scenario, method):
    a = track(small_scenario, method=method, seed=3, n_iter=200, n_burn=50)
    # Something else in between (another scenario, another seed, another method).
    other = simulate(ScenarioConfig(n_steps=3, lambda_target=10.0, lambda_clutter=10.0), seed=0)
    track(other, method="standard", seed=99, n_iter=100, n_burn=10)
    track(other, method="bootstrap", seed=3)
    b = track(small_scenario, method=method, seed=3, n_iter=200, n_burn=50)
    _assert_same_result(a, b)
    _assert_same_result(
        a,
        track(small_scenario, method=method, seed=np.random.SeedSequence(3), n_iter=200, n_burn=50),
    )
    g1 = track(small_scenario, method=method, seed=np.random.default_rng(8), n_iter=200, n_burn=50)
    g2 = track(small_scenario, method=method, seed=np.random.default_rng(8), n_iter=200, n_burn=50)
    _assert_same_result(g1, g2)
    c = track(small_scenario, method=method, seed=4, n_iter=200, n_burn=50)
    assert not np.array_equal(a.estimates, c.estimates)
    assert not np.array_equal(a.particles, c.particles)


def test_result_does_not_depend_on_process(small_scenario, tmp_path):
    """A fresh interpreter computes bit-for-bit the same result from the same seed."""
    from smcmc import save_scenario

    path = tmp_path / "s.npz"
    out = tmp_path / "out.npz"
    save_scenario(path, small_scenario)
    code = (
        "import numpy as np, smcmc\n"
        f"s = smcmc.load_scenario({str(path)!r})\n"
        "r = smcmc.track(s, method='standard', seed=12, n_iter=150, n_burn=30)\n"
        "b = smcmc.track(s, method='bootstrap', seed=12, n_particles=100)\n"
        f"np.savez({str(out)!r}, e=r.estimates, p=r.particles, be=b.estimates, bp=b.particles)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
    here = track(small_scenario, method="standard", seed=12, n_iter=150, n_burn=30)
    boot = track(small_scenario, method="bootstrap", seed=12, n_particles=100)
    with np.load(out) as f:
        np.testing.assert_array_equal(f["e"], here.estimates)
        np.testing.assert_array_equal(f["p"], here.particles)
        np.testing.assert_array_equal(f["be"], boot.estimates)
        np.testing.assert_array_equal(f["bp"], boot.particles)


# ---------------------------------------------------------------------------------------------
# Result layout and cost accounting


def _user_scans_with_empty(small_scenario):
    scans = list(small_scenario.scans)
    scans.insert(2, np.empty((0, 2)))
    return scans


def test_standard_result_layout_and_counts(small_scenario):
    scans = _user_scans_with_empty(small_scenario)
    n_iter, n_burn = 120, 20
    res = track(
        scans=scans,
        model=small_scenario.model,
        prior_mean=small_scenario.prior_mean,
        prior_cov=small_scenario.prior_cov,
        method="standard",
        seed=1,
        n_iter=n_iter,
        n_burn=n_burn,
        index=False,
    )
    t = len(scans)
    m = np.array([len(z) for z in scans])
    assert res.method == "standard"
    assert res.estimates.shape == (t, 4)
    assert res.covariances.shape == (t, 4, 4)
    assert res.particles.shape == (t, n_iter - n_burn, 4)
    np.testing.assert_array_equal(res.n_points, m)
    # Cached current log-likelihood, no index: M_k evaluations per MH move, two moves per
    # iteration, plus one for the chain's starting state.
    assert res.likelihood_evaluations == int(np.sum(m * (2 * n_iter + 1)))
    assert res.subsample_fraction == 1.0
    assert set(res.acceptance) == {"joint", "refine"}
    assert all(0.0 < r < 1.0 for r in res.acceptance.values())
    np.testing.assert_allclose(res.estimates, res.particles.mean(axis=1), rtol=1e-12, atol=1e-12)
    for k in range(t):
        np.testing.assert_allclose(
            res.covariances[k], np.cov(res.particles[k], rowvar=False), rtol=1e-10, atol=1e-12
        )
    assert res.truth is None and res.rmse is None and res.mean_rmse is None
    json.dumps(res.summary())
    assert res.options["proposal_cov"].shape == (4, 4)


def test_bootstrap_result_layout_and_counts(small_scenario):
    scans = _user_scans_with_empty(small_scenario)
    n_particles = 300
    res = track(
        scans=scans,
        model=small_scenario.model,
        prior_mean=small_scenario.prior_mean,
        prior_cov=small_scenario.prior_cov,
        method="bootstrap",
        seed=1,
        n_particles=n_particles,
    )
    t = len(scans)
    m = np.array([len(z) for z in scans])
    assert res.estimates.shape == (t, 4)
    assert res.covariances.shape == (t, 4, 4)
    assert res.particles.shape == (t, n_particles, 4)
    assert res.likelihood_evaluations == n_particles * int(m.sum())
    assert res.subsample_fraction == 1.0
    assert res.acceptance == {}
    ess = res.diagnostics["ess"]
    assert ess.shape == (t,) and np.all((ess >= 1.0) & (ess <= n_particles * (1 + 1e-12)))
    assert ess[2] == pytest.approx(n_particles)  # the empty scan: uniform weights
    assert res.options == {"n_particles": n_particles}
    json.dumps(res.summary())


def test_progress_is_reported_per_scan(small_scenario):
    for method in methods():
        if method == "kalman":
            continue
        seen = []
        track(small_scenario, method=method, n_iter=20, n_burn=5, progress=seen.append)
        assert seen == list(range(1, small_scenario.n_steps + 1))


def test_methods_are_listed():
    assert {"standard", "bootstrap", "kalman"} <= set(methods())


# ---------------------------------------------------------------------------------------------
# User data


@pytest.mark.parametrize("method", ["standard", "bootstrap"])
def test_user_data_equals_scenario(small_scenario, method):
    s = small_scenario
    kw = {"n_particles": 200} if method == "bootstrap" else {"n_iter": 150, "n_burn": 30}
    want = track(s, method=method, seed=21, **kw)
    got = track(
        method=method,
        seed=21,
        scans=[np.array(z) for z in s.scans],  # plain writable copies
        model=s.model,
        prior_mean=list(s.prior_mean),
        prior_cov=np.array(s.prior_cov),
        truth=s.truth,
        times=7.0 + np.arange(s.n_steps) * s.model.motion.dt,  # evenly spaced: same intervals
        **kw,
    )
    _assert_same_result(got, want)
    np.testing.assert_array_equal(got.rmse, want.rmse)


def test_times_set_the_intervals(clutter_free_scenario):
    """Irregular times change A and Q per scan; the first interval stays the model's dt."""
    s = clutter_free_scenario
    times = np.cumsum(np.linspace(0.5, 2.0, s.n_steps))
    res = track(s, method="kalman", times=times)
    dts = np.concatenate([[s.model.motion.dt], np.diff(times)])
    m, p = s.prior_mean, s.prior_cov
    for k, z in enumerate(s.scans):
        a = s.model.motion.transition_matrix(dts[k])
        q = s.model.motion.noise_covariance(dts[k])
        m, p = kalman_scan(m, p, a, q, z, s.model.measurement.meas_cov)
        np.testing.assert_allclose(res.estimates[k], m, rtol=1e-12, atol=1e-12)
    assert not np.allclose(res.estimates, track(s, method="kalman").estimates)


# ---------------------------------------------------------------------------------------------
# Validation


def _user(s, **changes):
    kw = {
        "scans": list(s.scans),
        "model": s.model,
        "prior_mean": s.prior_mean,
        "prior_cov": s.prior_cov,
    }
    kw.update(changes)
    return kw


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda s: _user(s, scans=[np.array([[0.0, np.nan]])]), r"scans\[0\]"),
        (lambda s: _user(s, scans=[np.zeros((3, 2)), np.array([[np.inf, 0.0]])]), r"scans\[1\]"),
        (lambda s: _user(s, scans=[np.zeros((3, 3))]), r"scans\[0\]"),
        (lambda s: _user(s, scans=[np.zeros(4)]), r"scans\[0\]"),
        (lambda s: _user(s, scans=np.zeros((5, 2))), "scans"),
        (lambda s: _user(s, scans=[]), "scans"),
        (lambda s: _user(s, scans=None), "scans"),
        (lambda s: _user(s, model=None), "model"),
        (lambda s: _user(s, model=s.model.measurement), "model"),
        (lambda s: _user(s, prior_mean=None), "prior_mean"),
        (lambda s: _user(s, prior_mean=np.zeros(3)), "prior_mean"),
        (lambda s: _user(s, prior_mean=[0.0, 0.0, np.nan, 0.0]), "prior_mean"),
        (lambda s: _user(s, prior_cov=-np.eye(4)), "prior_cov"),
        (lambda s: _user(s, prior_cov=np.diag([1.0, 1.0, 1.0, 0.0])), "prior_cov"),
        (lambda s: _user(s, prior_cov=np.eye(4) + np.eye(4, k=1)), "prior_cov"),
        (lambda s: _user(s, truth=np.zeros((s.n_steps, 3))), "truth"),
        (lambda s: _user(s, truth=np.zeros((s.n_steps + 1, 4))), "truth"),
        (lambda s: _user(s, times=np.zeros(s.n_steps)), "times"),
        (lambda s: _user(s, times=np.arange(s.n_steps)[::-1].astype(float)), "times"),
        (lambda s: _user(s, times=np.arange(s.n_steps + 1.0)), "times"),
        (lambda s: {"scenario": s, "scans": list(s.scans)}, "scans"),
        (lambda s: {"scenario": s, "model": s.model}, "model"),
        (lambda s: {"scenario": s.scans}, "scenario"),
        (lambda s: {"scenario": s, "n_iter": 100, "n_burn": 100}, "n_burn"),
        (lambda s: {"scenario": s, "n_iter": 100, "n_burn": 150}, "n_burn"),
        (lambda s: {"scenario": s, "n_iter": 0}, "n_iter"),
        (lambda s: {"scenario": s, "n_iter": -5}, "n_iter"),
        (lambda s: {"scenario": s, "n_iter": 2.5}, "n_iter"),
        (lambda s: {"scenario": s, "n_burn": -1}, "n_burn"),
        (lambda s: {"scenario": s, "method": "subsampeld"}, "method"),
        (lambda s: {"scenario": s, "proposal_cov": -0.01}, "proposal_cov"),
        (lambda s: {"scenario": s, "proposal_cov": np.ones((4, 4))}, "proposal_cov"),
        (lambda s: {"scenario": s, "n_particle": 10}, "n_particle"),
        (lambda s: {"scenario": s, "method": "bootstrap", "proposal_cov": 0.1}, "proposal_cov"),
        (lambda s: {"scenario": s, "method": "bootstrap", "n_particles": 0}, "n_particles"),
        (lambda s: {"scenario": s, "method": "kalman"}, "lambda_clutter"),
        (lambda s: {"scenario": s, "seed": -1}, "seed"),
        (lambda s: {"scenario": s, "seed": 1.5}, "seed"),
    ],
)
def test_bad_input_names_the_parameter(small_scenario, make, name):
    with pytest.raises(ValueError, match=name):
        track(**make(small_scenario))


def test_unknown_option_is_named(small_scenario):
    with pytest.raises(ValueError, match=r"unknown option.*n_particle"):
        track(small_scenario, method="standard", n_particle=10)
    with pytest.raises(ValueError, match=r"unknown option.*foo"):
        track(_with_model(small_scenario, lambda_clutter=0.0), method="kalman", foo=1)


def test_kalman_with_clutter_is_refused_but_fine_without():
    s = simulate(ScenarioConfig(n_steps=2, lambda_target=5.0, lambda_clutter=1.0), seed=0)
    with pytest.raises(ValueError, match="lambda_clutter"):
        track(s, method="kalman")
    res = track(_with_model(s, lambda_clutter=0.0), method="kalman")
    assert np.all(np.isfinite(res.estimates))


def test_scenario_times_can_be_overridden_but_data_cannot(small_scenario):
    # Passing truth or times alongside a scenario overrides them; passing scans, model or a
    # prior is refused (see test_bad_input_names_the_parameter).
    times = np.arange(small_scenario.n_steps, dtype=float)
    res = track(small_scenario, method="bootstrap", n_particles=50, times=times)
    assert res.estimates.shape == (small_scenario.n_steps, 4)


def test_inputs_are_not_modified(small_scenario):
    scans = [np.array(z) for z in small_scenario.scans]
    copies = [z.copy() for z in scans]
    prior_mean = np.array(small_scenario.prior_mean)
    track(**_user(small_scenario, scans=scans, prior_mean=prior_mean), n_iter=30, n_burn=5)
    for z, c in zip(scans, copies, strict=True):
        np.testing.assert_array_equal(z, c)
    np.testing.assert_array_equal(prior_mean, small_scenario.prior_mean)


def test_estimates_are_finite_and_sensible_variance(small_scenario):
    """A cheap sanity check on a cluttered scenario: posterior sd below the measurement sd."""
    res = track(small_scenario, method="standard", seed=2)
    sd = np.sqrt(np.einsum("tii->ti", res.covariances)[:, :2])
    assert np.all(np.isfinite(sd)) and np.all(sd < 1.0)
    assert math.isfinite(res.mean_rmse) and res.mean_rmse < 1.0

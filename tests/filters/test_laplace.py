"""``method="laplace"``: the iterated Gaussian filter (src/smcmc/filters/laplace.py and
src/smcmc/kernels/filters/laplace.py): exactness without clutter, accuracy against the standard
sampler at the paper's defaults, empty scans, flat curvature, determinism, options and the command
line.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import smcmc
from smcmc import Scenario, ScenarioConfig, TrackingModel, cli, simulate, track
from smcmc.kernels.filters.laplace import INFO_UPDATED, LAPLACE_TOL, laplace_scan

#: Kalman vs Laplace without clutter: both are the same Gaussian update in two algebraic forms
#: (measured difference 1e-14); 1e-8 leaves room for other platforms' rounding while any real
#: error (a prior term lost, a wrong conditioning of the velocity) is 1e-3 or more.
EXACT_ATOL = 1e-8


def _replace_scans(s: Scenario, scans) -> Scenario:
    return dataclasses.replace(s, scans=tuple(scans))


def _assert_kalman(res, kf):
    np.testing.assert_allclose(res.estimates, kf.estimates, rtol=0, atol=EXACT_ATOL)
    np.testing.assert_allclose(res.covariances, kf.covariances, rtol=0, atol=EXACT_ATOL)


# ----------------------------------------------------------------------------------------------
# Exact without clutter


def test_equals_the_kalman_filter_without_clutter(clutter_free_scenario):
    res = track(clutter_free_scenario, method="laplace")
    _assert_kalman(res, track(clutter_free_scenario, method="kalman"))
    # A quadratic f: one pass at the start, one after the Newton step (whose decrement is then
    # zero), the same two for the grid candidate's start if it lies apart from the mode.
    assert np.all(res.diagnostics["passes_per_scan"] <= 4)
    assert res.diagnostics["kept_prediction"] == 0


def test_equals_the_kalman_filter_with_irregular_times(clutter_free_scenario):
    s = clutter_free_scenario
    times = np.cumsum(np.random.default_rng(4).uniform(0.2, 2.5, s.n_steps))
    res = track(s, method="laplace", times=times)
    _assert_kalman(res, track(s, method="kalman", times=times))
    # The intervals matter: evenly spaced times give another answer.
    even = track(s, method="laplace")
    assert np.abs(even.estimates - res.estimates).max() > 1e-2


def test_equals_the_kalman_filter_across_empty_scans(clutter_free_scenario):
    scans = list(clutter_free_scenario.scans)
    scans[0] = scans[9] = np.empty((0, 2))
    s = _replace_scans(clutter_free_scenario, scans)
    res = track(s, method="laplace")
    _assert_kalman(res, track(s, method="kalman"))
    assert res.diagnostics["passes_per_scan"][[0, 9]].tolist() == [0, 0]


def test_equals_the_kalman_filter_with_a_correlated_measurement_covariance():
    cfg = ScenarioConfig(n_steps=8, lambda_clutter=0.0, lambda_target=15.0,
                         meas_cov=np.array([[2.0, 0.6], [0.6, 0.5]]), sigma_x=1.5)
    s = simulate(cfg, seed=2)
    _assert_kalman(track(s, method="laplace"), track(s, method="kalman"))


# ----------------------------------------------------------------------------------------------
# Accuracy in clutter: the paper's scenario


@pytest.fixture(scope="module")
def paper_runs():
    """Laplace and the standard sampler on 10 scans of the paper's scenario, seeds 1-3."""
    out = []
    for seed in (1, 2, 3):
        s = simulate(ScenarioConfig(n_steps=10), seed=seed)
        out.append((s, track(s, method="laplace"), track(s, method="standard", seed=seed)))
    return out


def test_rmse_is_that_of_the_standard_sampler(paper_runs):
    """Measured on seeds 1-5 (10 scans, 500 target + 2000 clutter points): laplace / standard
    mean RMSE 0.92-1.10, position estimates 0.71 posterior sds apart at most over the 100
    coordinates. The standard sampler's own Monte Carlo error explains both: its position ESS
    per scan is of order 10 at these settings (test_filters.py), an error of ~0.3 sds. Bars:
    the RMSE ratio in [0.8, 1.25] and every position within 1.5 posterior sds (5 MC errors)."""
    for _, lap, std in paper_runs:
        assert 0.8 <= lap.mean_rmse / std.mean_rmse <= 1.25, (lap.mean_rmse, std.mean_rmse)
        sd = np.sqrt(np.einsum("tii->ti", lap.covariances)[:, :2])
        gap = np.abs(lap.estimates[:, :2] - std.estimates[:, :2]) / sd
        assert gap.max() <= 1.5, gap.max()
        assert lap.diagnostics["bimodal_scans"] == 0
        assert lap.diagnostics["kept_prediction"] == 0


def test_position_covariance_is_the_posterior_spread(paper_runs):
    """The sampler's position variance over Laplace's, averaged over 10 scans: measured
    0.89-1.00 on seeds 1-5. A sample variance from an ESS of 10 has relative sd 0.45, averaged
    over 10 scans 0.14; the bar 1 +- 0.3 is about 2 of those plus the 1/ESS bias."""
    for _, lap, std in paper_runs:
        ratio = (np.einsum("tii->ti", std.covariances) / np.einsum("tii->ti", lap.covariances))
        assert np.all(np.abs(ratio.mean(axis=0)[:2] - 1.0) <= 0.3), ratio.mean(axis=0)


def test_negative_control_no_search_loses_the_target(paper_runs):
    # newton=0 keeps the predicted mean (only the curvature there is used): a filter that
    # ignores where the points are must fail the RMSE bar above by far.
    s, lap, _ = paper_runs[0]
    frozen = track(s, method="laplace", newton=0)
    assert frozen.mean_rmse > 3.0 * lap.mean_rmse


def test_an_empty_scan_predicts_through(paper_runs):
    s, _, _ = paper_runs[0]
    scans = list(s.scans)
    scans[4] = np.empty((0, 2))
    res = track(_replace_scans(s, scans), method="laplace")
    a = s.model.motion.transition_matrix()
    q = s.model.motion.noise_covariance()
    # The prediction in two orders of operations: rounding of entries up to ~20, 1e-12.
    np.testing.assert_allclose(res.estimates[4], a @ res.estimates[3], rtol=0, atol=1e-12)
    want = a @ res.covariances[3] @ a.T + q
    np.testing.assert_allclose(res.covariances[4], want, rtol=0, atol=1e-12)
    assert res.diagnostics["passes_per_scan"][4] == 0
    # The next scan picks the target up again: position error back at the posterior sd level
    # (0.014-0.066 measured; 0.2 is the bar of test_filters' paper-default test).
    assert np.all(res.rmse[5:] < 0.2), res.rmse


# ----------------------------------------------------------------------------------------------
# The kernel on its own


def _flat_case():
    """A position posterior that is not concave at the predicted mean: 30 points two sds from
    it where w = 1/2, whose terms are convex there (w(1-w) 2^2 - w > 0), under a broad prior."""
    a_peak = 10.0 / (2 * np.pi)
    lik = smcmc.PoissonClutterLikelihood(10.0, a_peak * np.exp(-2.0), 1.0, np.eye(2))
    mean = np.array([0.0, 0.0, 1.0, 0.0])
    cov = np.diag([4.0, 4.0, 0.5, 0.5])
    zx, zy = np.full(30, 2.0), np.zeros(30)
    return lik, mean, cov, zx, zy


def test_a_curvature_that_is_not_positive_definite_keeps_the_prediction():
    lik, mean, cov, zx, zy = _flat_case()
    eye, zero = np.eye(4), np.zeros((4, 4))
    theta = lik.kernel_record
    m, c, passes, info = laplace_scan(mean, cov, eye, zero, zx, zy, theta, 0, LAPLACE_TOL)
    assert passes == 1 and info[INFO_UPDATED] == 0.0
    np.testing.assert_array_equal(m, mean)
    np.testing.assert_array_equal(c, cov)
    # With the search, the ascent climbs onto the points and the update applies.
    m, c, passes, info = laplace_scan(mean, cov, eye, zero, zx, zy, theta, 20, LAPLACE_TOL)
    assert info[INFO_UPDATED] == 1.0 and passes > 1
    assert m[0] == pytest.approx(2.0, abs=0.05)  # 30 coincident points; the prior pulls 0.02
    assert np.all(np.linalg.eigvalsh(c) > 0)


def test_the_velocity_follows_by_conditioning():
    """Against the joint Gaussian computed in numpy: with a Gaussian position likelihood
    N(zbar; p, R) (no clutter), the exact posterior of x is the Kalman update, whose velocity
    block is the predictive's conditional given the position posterior (1e-12: rounding)."""
    rng = np.random.default_rng(9)
    lik = smcmc.PoissonClutterLikelihood(20.0, 0.0, 1.0, np.eye(2))
    model = TrackingModel(smcmc.ConstantVelocity(dt=1.0, sigma_x=0.8), lik)
    a, q = model.motion.transition_matrix(), model.motion.noise_covariance()
    mean = np.array([1.0, -1.0, 0.5, 0.2])
    root = rng.normal(size=(4, 4))
    cov = root @ root.T + 0.5 * np.eye(4)  # correlated position and velocity
    z = rng.multivariate_normal(mean[:2] + 1.0, np.eye(2), size=20)
    m, c, _, info = laplace_scan(mean, cov, a, q, z[:, 0].copy(), z[:, 1].copy(),
                                 lik.kernel_record, 20, LAPLACE_TOL)
    pm, pc = a @ mean, a @ cov @ a.T + q
    s = pc[:2, :2] + np.eye(2) / 20
    gain = np.linalg.solve(s, pc[:2, :]).T
    np.testing.assert_allclose(m, pm + gain @ (z.mean(0) - pm[:2]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(c, pc - gain @ s @ gain.T, rtol=0, atol=1e-12)
    assert info[INFO_UPDATED] == 1.0


# ----------------------------------------------------------------------------------------------
# Result, determinism, options


def test_result_layout_and_counts(small_scenario):
    res = track(small_scenario, method="laplace")
    t = small_scenario.n_steps
    assert res.method == "laplace" and res.particles is None
    assert res.estimates.shape == (t, 4) and res.covariances.shape == (t, 4, 4)
    np.testing.assert_array_equal(res.covariances, np.swapaxes(res.covariances, 1, 2))
    assert np.all(np.linalg.eigvalsh(res.covariances) > 0)
    passes = res.diagnostics["passes_per_scan"]
    assert res.likelihood_evaluations == int((passes * res.n_points).sum())
    assert res.diagnostics["passes"] == passes.sum()
    assert res.diagnostics["mean_passes"] == pytest.approx(passes.mean())
    assert res.acceptance == {} and res.subsample_fraction == 1.0
    assert res.options == {"newton": 20}
    summary = json.loads(json.dumps(res.summary()))
    assert summary["passes"] == passes.sum() and "passes_per_scan" not in summary
    assert "laplace" in smcmc.methods()
    assert smcmc.filters.method_options("laplace") == frozenset({"newton"})


def test_deterministic_and_seed_free(small_scenario):
    a = track(small_scenario, method="laplace", seed=1)
    track(small_scenario, method="standard", seed=5, n_iter=50, n_burn=10)  # something between
    b = track(small_scenario, method="laplace", seed=2, n_iter=30, n_burn=3)
    np.testing.assert_array_equal(a.estimates, b.estimates)
    np.testing.assert_array_equal(a.covariances, b.covariances)
    assert a.likelihood_evaluations == b.likelihood_evaluations
    np.testing.assert_array_equal(a.diagnostics["gap"], b.diagnostics["gap"])


def test_newton_limits_the_ascent(small_scenario):
    one = track(small_scenario, method="laplace", newton=1)
    full = track(small_scenario, method="laplace", newton=20)
    assert one.options == {"newton": 1}
    assert one.diagnostics["passes"] < full.diagnostics["passes"]


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3", None])
def test_bad_newton_is_named(small_scenario, bad):
    with pytest.raises(ValueError, match=r"^newton must be a non-negative integer"):
        track(small_scenario, method="laplace", newton=bad)


def test_unknown_options_are_named(small_scenario):
    with pytest.raises(ValueError, match=r"unknown option\(s\) for this method: n_particles"):
        track(small_scenario, method="laplace", n_particles=10)
    with pytest.raises(ValueError, match=r"unknown option.*proposal_cov"):
        track(small_scenario, method="laplace", proposal_cov=0.01)


# ----------------------------------------------------------------------------------------------
# Command line

SCENARIO = ["--n-steps", "3", "--lambda-target", "20", "--lambda-clutter", "50"]


def _run(argv: list[str]) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)


def test_cli_track_and_compare(capsys):
    capsys.readouterr()
    assert _run(["track", *SCENARIO, "--method", "laplace", "--newton", "5", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["method"] == "laplace" and summary["options"] == {"newton": 5}
    assert summary["rmse"] < 1.0 and summary["passes"] >= 3
    argv = ["track", *SCENARIO, "--n-iter", "60", "--n-burn", "10", "--compare", "laplace"]
    assert _run(argv) == 0
    rows = {line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip()}
    assert {"standard", "laplace"} <= rows


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--newton", "-1"], "newton must be a non-negative integer"),
        (["--newton", "x"], "--newton"),
        (["--n-particles", "10"], "--n-particles does not apply"),
        (["--proposal-var", "0.1"], "--proposal-var does not apply"),
    ],
)
def test_cli_bad_input_is_one_line(capsys, args, fragment):
    capsys.readouterr()
    code = _run(["track", *SCENARIO, "--method", "laplace", *args])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smcmc: error: ") and fragment in lines[0]
    assert captured.out == ""

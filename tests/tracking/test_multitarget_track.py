"""``track`` with ``K`` targets: the result's layout and metrics (src/smcmc/tracking/result.py), the
per-target posterior against Kalman filters, the one-target result unchanged, GOSPA and label
swaps, input checks (src/smcmc/tracking/batch.py), and the figure and command-line output
(src/smcmc/figures/plotting.py, src/smcmc/cli/track.py)."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

import smcmc
from smcmc.cli import track as track_command
from smcmc.figures import plotting
from smcmc.kalman import kalman_scan
from smcmc.metrics import assigned_position_rmse, position_rmse
from smcmc.models import ConstantVelocity, PoissonClutterLikelihood, TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.tracking.batch import MULTI_TARGET_METHODS
from smcmc.tracking.result import GOSPA_CUTOFF_SDS

SIDE = 200.0  # the clutter square's side
PRIOR_COV = np.diag([1.0, 1.0, 0.25, 0.25])


def straight_targets(rng, n_targets, lambda_target, lambda_clutter, n_scans, gap=60.0):
    """``n_targets`` straight-line targets ``gap`` apart in x (no process noise), Poisson
    points around each (unit covariance) and uniform clutter over the square.

    Returns the truth ``(T, K, 4)``, the scans, each scan's points of each target apart (for
    the per-target Kalman filters) and the states at time 0 (the prior means).
    """
    a = ConstantVelocity().transition_matrix()
    state = np.array(
        [[gap * (t - (n_targets - 1) / 2), 10.0 * (-1) ** t, 1.0, 0.5 * (-1) ** t]
         for t in range(n_targets)]
    )
    start = state.copy()
    truth = np.empty((n_scans, n_targets, 4))
    scans, own = [], []
    for k in range(n_scans):
        state = state @ a.T
        truth[k] = state
        mine = [
            state[t, :2] + rng.standard_normal((rng.poisson(lambda_target), 2))
            for t in range(n_targets)
        ]
        clutter = rng.uniform(-SIDE / 2, SIDE / 2, (rng.poisson(lambda_clutter), 2))
        own.append(mine)
        scans.append(np.concatenate([*mine, clutter]))
    return truth, scans, own, start


def multi_model(n_targets, lambda_target, lambda_clutter, meas_cov=None):
    cov = np.eye(2) if meas_cov is None else meas_cov
    meas = MultiTargetLikelihood(
        np.full(n_targets, lambda_target), cov, lambda_clutter, SIDE**2
    )
    return TrackingModel(measurement=meas)


def run(model, scans, start, truth=None, **kw):
    kw = {"n_iter": 200, "n_burn": 50, "seed": 3, **kw}
    return smcmc.track(
        scans=scans, model=model, prior_mean=start, prior_cov=PRIOR_COV, truth=truth, **kw
    )


# ---------------------------------------------------------------------------------------------
# Correctness: two targets far apart (60 units, 60 measurement sds) and no clutter. Every point
# is then explained by its own target alone (the other's density there is ~exp(-1800)), the
# posterior factorises, and target t's posterior is the Kalman filter on the mean of its own
# points (DESIGN.md, "Mathematics that is easy to get wrong"). The per-target moves' product of
# stored marginals is exact here, since the targets are independent.
#
# 20 points per target and scan, not 100: at 100 the posterior is so narrow that the velocity
# mixes poorly (tests/filters/test_filters.py, same sampler), which would force a loose tolerance.
#
# Tolerance of the means, from the Monte Carlo error of the chain. Standard error of each
# posterior-mean estimate (scan, target, component): batch means of the scan's kept chain,
# 10 batches of 150 (BATCHES). The batches see the chain's own error only, not the error it
# inherits from the previous scan's samples, and 10 batches give a noisy estimate (relative sd
# about 1 / sqrt(18) = 0.24). Measured on 4 data sets (generator seeds 0-3) x 8 chain seeds
# of this configuration: the across-seed sd of an estimate is a median 1.18 and at most 2.3
# times its mean batch-means error, so we take the Monte Carlo error as INFLATION = 2.5 times
# the batch-means one and require |z| <= Z_MAX = 4 for all 5 x 2 x 4 = 40 estimates (normal
# tails: P(|Z| > 4) = 6.3e-5, 2.5e-3 over 40 by the union bound). Measured: the largest
# batch-means |z| of those 32 runs is 6.95, i.e. 2.8 in units of the inflated error; the KF on
# points shifted by 0.5 (2.2 posterior sds; negative control below) gives |z| >= 44.
#
# Variances: effective sample size of the estimates (KF variance / across-seed variance) at
# least 20, median 110 in the same runs; a sample variance from 20 effective draws has relative
# sd sqrt(2 / 20) = 0.32 per scan, about 0.14 averaged over 5 scans, plus a bias of about
# 1 / 20: the scan-averaged ratio MCMC / KF must lie in 1 +- VAR_RATIO_TOL = 0.3 per target
# and component (measured 0.86-1.14). A KF with twice the measurement covariance (negative
# control) gives position ratios near 0.5.
KF_N_ITER, KF_N_BURN, KF_SCANS, KF_LAMBDA = 2000, 500, 5, 20.0
BATCHES = 10
INFLATION = 2.5
Z_MAX = 4.0
VAR_RATIO_TOL = 0.3


def per_target_kalman(model, own, start, shift=0.0, cov_scale=1.0):
    """Target by target, the KF on that target's own points: ``(T, K, 4)``, ``(T, K, 4, 4)``."""
    a, q = model.motion.transition_matrix(), model.motion.noise_covariance()
    n_scans, n_targets = len(own), len(own[0])
    means, covs = np.empty((n_scans, n_targets, 4)), np.empty((n_scans, n_targets, 4, 4))
    for t in range(n_targets):
        m, p = start[t], PRIOR_COV
        for k in range(n_scans):
            m, p = kalman_scan(m, p, a, q, own[k][t] + shift, cov_scale * np.eye(2))
            means[k, t], covs[k, t] = m, p
    return means, covs


def batch_means_se(chain: np.ndarray) -> np.ndarray:
    """Standard error of the mean of ``chain`` (samples along axis 0) by batch means."""
    n = chain.shape[0] // BATCHES * BATCHES
    batches = chain[:n].reshape(BATCHES, -1, *chain.shape[1:]).mean(axis=1)
    return batches.std(axis=0, ddof=1) / np.sqrt(BATCHES)


def kalman_disagreements(result, means, covs) -> list[str]:
    se = np.stack([batch_means_se(p) for p in result.particles]) * INFLATION
    z = (result.estimates - means) / se
    out = [
        f"scan {k} target {t} component {c}: z = {z[k, t, c]:.2f}"
        for k, t, c in zip(*np.nonzero(np.abs(z) > Z_MAX), strict=True)
    ]
    ratio = (np.einsum("ktii->kti", result.covariances) / np.einsum("ktii->kti", covs)).mean(0)
    out += [
        f"target {t} component {c}: scan-averaged variance ratio {ratio[t, c]:.3f}"
        for t, c in zip(*np.nonzero(np.abs(ratio - 1.0) > VAR_RATIO_TOL), strict=True)
    ]
    return out


@pytest.fixture(scope="module")
def clutter_free():
    truth, scans, own, start = straight_targets(
        np.random.default_rng(2), 2, KF_LAMBDA, 0.0, KF_SCANS
    )
    model = multi_model(2, KF_LAMBDA, 0.0)
    res = run(model, scans, start, truth, n_iter=KF_N_ITER, n_burn=KF_N_BURN, seed=0)
    return model, own, start, res


def test_two_far_targets_without_clutter_match_their_kalman_filters(clutter_free):
    model, own, start, res = clutter_free
    means, covs = per_target_kalman(model, own, start)
    assert res.estimates.shape == means.shape
    assert kalman_disagreements(res, means, covs) == []


@pytest.mark.parametrize("control", [{"shift": 0.5}, {"cov_scale": 2.0}])
def test_negative_controls_are_told_apart(clutter_free, control):
    """The tolerances above catch a mean off by 0.5 and a likelihood off by a factor of 2."""
    model, own, start, res = clutter_free
    assert kalman_disagreements(res, *per_target_kalman(model, own, start, **control))


# ---------------------------------------------------------------------------------------------
# Layout and metrics for K = 2, 3 (100 points per target, 200 clutter points, 4 scans).


@pytest.fixture(scope="module", params=[2, 3])
def cluttered(request):
    k = request.param
    truth, scans, _, start = straight_targets(np.random.default_rng(10 + k), k, 100.0, 200.0, 4)
    model = multi_model(k, 100.0, 200.0)
    return k, truth, scans, start, run(model, scans, start, truth)


def test_shapes_of_k_targets(cluttered):
    k, _, scans, _, res = cluttered
    t, n_keep = len(scans), 200 - 50
    assert res.n_targets == k
    assert res.estimates.shape == (t, k, 4)
    assert res.covariances.shape == (t, k, 4, 4)
    assert res.particles.shape == (t, n_keep, k, 4)
    assert res.truth.shape == (t, k, 4)
    assert res.rmse.shape == (t,)
    assert set(res.acceptance) == {"joint", "block_draw", "refine"}
    np.testing.assert_allclose(res.estimates, res.particles.mean(axis=1), rtol=1e-12, atol=1e-12)
    gospa = res.gospa()
    assert set(gospa) == {"distance", "localisation", "missed", "false"}
    assert all(v.shape == (t,) for v in gospa.values())
    np.testing.assert_allclose(res.diagnostics["measurement_sd"], np.ones(k))


def test_k_targets_are_tracked_and_summarised(cluttered):
    k, _, _, _, res = cluttered
    s = res.summary()
    assert s["n_targets"] == k
    assert s["label_swaps"] == res.label_swaps == 0
    assert s["gospa"]["c"] == GOSPA_CUTOFF_SDS * 1.0
    g = res.gospa()
    for name in ("distance", "localisation", "missed", "false"):
        assert s["gospa"][name] == pytest.approx(float(np.mean(g[name])), rel=1e-12)
    # Tracked: no target missed, errors far below the measurement sd.
    assert s["gospa"]["missed"] == s["gospa"]["false"] == 0.0
    assert s["gospa"]["distance"] < 1.0
    assert len(s["assigned_rmse"]) == k and max(s["assigned_rmse"]) < 0.5
    assert s["rmse"] == pytest.approx(float(np.mean(res.rmse)), rel=1e-12)
    json.dumps(smcmc.tracking.result.to_jsonable(s, strict=True))  # JSON-ready


def test_rmse_is_after_the_optimal_assignment_per_scan(cluttered):
    k, truth, _, _, res = cluttered
    # Brute force over every permutation of the estimates, scan by scan.
    want = []
    for est, tru in zip(res.estimates, truth, strict=True):
        sq = min(
            float(((est[list(perm), :2] - tru[:, :2]) ** 2).sum())
            for perm in itertools.permutations(range(k))
        )
        want.append(np.sqrt(sq / (2 * k)))
    np.testing.assert_allclose(res.rmse, want, rtol=1e-12)
    # Swapping labels changes nothing.
    swapped = res.estimates[:, ::-1]
    np.testing.assert_allclose(assigned_position_rmse(swapped, truth), res.rmse, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# One target: the result of today.

ONE_TARGET_SUMMARY_KEYS = {
    "method", "rmse", "subsample_fraction", "likelihood_evaluations", "seconds", "acceptance",
    "n_steps", "mean_points_per_scan", "options", "mixing",
}


def _without_seconds(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "seconds"}


def test_one_target_result_unchanged():
    truth, scans, _, start = straight_targets(np.random.default_rng(5), 1, 100.0, 200.0, 4)
    one = TrackingModel(measurement=PoissonClutterLikelihood(100.0, 200.0, SIDE**2, np.eye(2)))
    multi = multi_model(1, 100.0, 200.0)
    kw = {"truth": truth[:, 0], "seed": 8}
    ref = run(one, scans, start[0], **kw)
    full = run(one, scans, start[0], index=False, **kw)  # Algorithm 1 on the full sums
    same_k1 = run(multi, scans, start[0], **kw)
    for other in (full, same_k1):
        for name in ("estimates", "covariances", "particles", "rmse", "n_points"):
            assert np.array_equal(getattr(ref, name), getattr(other, name)), name
        assert other.acceptance == ref.acceptance
    assert _without_seconds(same_k1.summary()) == _without_seconds(ref.summary())
    # The one-target layout, summary and RMSE as before.
    assert ref.estimates.shape == (4, 4) and ref.covariances.shape == (4, 4, 4)
    assert ref.particles.shape == (4, 150, 4)
    assert set(ref.summary()) == ONE_TARGET_SUMMARY_KEYS
    assert set(ref.acceptance) == {"joint", "refine"}
    assert set(ref.diagnostics) == {"mixing", "ess_position_scans", "ess_velocity_scans"}
    assert np.array_equal(ref.rmse, position_rmse(ref.estimates, ref.truth))
    assert ref.n_targets == 1 and ref.label_swaps == 0
    assert ref.gospa_cutoff is None
    g = ref.gospa(c=5.0)
    np.testing.assert_allclose(g["distance"], np.sqrt(2.0) * ref.rmse, rtol=1e-12)
    with pytest.raises(ValueError, match=r"^c: "):
        ref.gospa()


# ---------------------------------------------------------------------------------------------
# GOSPA and label swaps of constructed estimates.


@pytest.fixture(scope="module")
def anisotropic():
    """A two-target run whose largest measurement sd is 2 (cut-off c = 10)."""
    truth, scans, _, start = straight_targets(np.random.default_rng(7), 2, 100.0, 200.0, 4)
    model = multi_model(2, 100.0, 200.0, meas_cov=np.diag([4.0, 1.0]))
    return run(model, scans, start, truth, n_iter=20, n_burn=5)


def test_gospa_of_a_perfect_estimate_is_zero(anisotropic):
    perfect = dataclasses.replace(anisotropic, estimates=anisotropic.truth.copy())
    assert perfect.gospa_cutoff == 10.0
    for val in perfect.gospa().values():
        assert np.array_equal(val, np.zeros(4))
    assert perfect.label_swaps == 0
    assert perfect.summary()["gospa"] == {
        "distance": 0.0, "localisation": 0.0, "missed": 0.0, "false": 0.0, "c": 10.0
    }


def test_label_swap_costs_no_gospa_but_counts_once(anisotropic):
    swapped = anisotropic.truth.copy()
    swapped[2:] = swapped[2:, ::-1]  # labels exchanged from the third scan on
    res = dataclasses.replace(anisotropic, estimates=swapped)
    assert np.array_equal(res.gospa()["distance"], np.zeros(4))
    assert res.label_swaps == 1
    assert res.summary()["label_swaps"] == 1


def test_a_lost_target_counts_as_missed_and_false(anisotropic):
    est = anisotropic.truth.copy()
    est[-1, 0, 0] += 50.0  # far beyond c = 10
    g = dataclasses.replace(anisotropic, estimates=est).gospa()
    assert g["missed"][-1] == g["false"][-1] == 10.0**2 / 2
    assert g["distance"][-1] == pytest.approx(10.0)
    assert np.array_equal(g["distance"][:-1], np.zeros(3))
    assert dataclasses.replace(anisotropic, estimates=est).gospa(c=100.0)["distance"][-1] == (
        pytest.approx(50.0)
    )


def test_without_truth_no_gospa(anisotropic):
    res = dataclasses.replace(anisotropic, truth=None, rmse=None)
    assert res.gospa() is None and res.label_swaps is None
    s = res.summary()
    assert s["n_targets"] == 2
    assert s["gospa"] is None and s["label_swaps"] is None and s["assigned_rmse"] is None


# ---------------------------------------------------------------------------------------------
# Bad input.


@pytest.fixture(scope="module")
def two_targets():
    truth, scans, _, start = straight_targets(np.random.default_rng(3), 2, 50.0, 50.0, 2)
    return truth, scans, start, multi_model(2, 50.0, 50.0)


@pytest.mark.parametrize("bad", ["three", "one_flat", "one_axis"])
def test_truth_with_the_wrong_number_of_targets(two_targets, bad):
    truth, scans, start, model = two_targets
    wrong = {
        "three": np.concatenate([truth, truth[:, :1]], axis=1),
        "one_flat": truth[:, 0],
        "one_axis": truth[:, :1],
    }[bad]
    with pytest.raises(ValueError, match=r"^truth .*K = 2"):
        run(model, scans, start, wrong, n_iter=5, n_burn=1)


def test_one_target_truth_with_a_target_axis_of_two_is_refused():
    truth, scans, _, start = straight_targets(np.random.default_rng(4), 2, 50.0, 50.0, 2)
    one = TrackingModel(measurement=PoissonClutterLikelihood(50.0, 50.0, SIDE**2, np.eye(2)))
    with pytest.raises(ValueError, match=r"^truth .*K = 1"):
        run(one, scans, start[0], truth, n_iter=5, n_burn=1)


@pytest.mark.parametrize(
    "method", sorted(set(smcmc.methods()) - MULTI_TARGET_METHODS)
)
def test_one_target_methods_refuse_k_targets_before_running(two_targets, method):
    truth, scans, start, model = two_targets
    done = []
    allowed = ", ".join(sorted(MULTI_TARGET_METHODS))
    with pytest.raises(ValueError, match=f"^method '{method}' tracks one target; with K "
                                         f"targets use one of: {allowed}"):
        run(model, scans, start, truth, method=method, n_iter=5, n_burn=1,
            progress=done.append)
    assert done == []


@pytest.mark.parametrize(
    "method", sorted(set(smcmc.methods()) - MULTI_TARGET_METHODS)
)
def test_one_target_methods_refuse_the_superposition_model_of_one_target(method):
    truth, scans, _, start = straight_targets(np.random.default_rng(6), 1, 50.0, 0.0, 2)
    with pytest.raises(ValueError, match=f"^method '{method}' takes the one-target"):
        run(multi_model(1, 50.0, 0.0), scans, start[0], truth[:, 0], method=method, n_iter=5,
            n_burn=1)


def test_multi_target_methods_are_registered():
    assert "standard" in MULTI_TARGET_METHODS
    assert MULTI_TARGET_METHODS <= set(smcmc.methods())


# ---------------------------------------------------------------------------------------------
# Figure and command-line output.


def test_figure_of_k_targets(anisotropic, tmp_path):
    for name, res in (
        ("with_truth.png", anisotropic),
        ("no_truth.png", dataclasses.replace(anisotropic, truth=None, rmse=None)),
    ):
        path = plotting.plot_result(tmp_path / name, res, [np.zeros((3, 2)), np.ones((4, 2))])
        assert path.stat().st_size > 0
    with pytest.raises(ValueError, match="estimates"):
        plotting.plot_multi_track(tmp_path / "bad.png", [], anisotropic.estimates[:, 0])


def test_cli_output_of_k_targets(anisotropic):
    summary = json.loads(track_command._track_json([anisotropic], compare=False))
    assert summary["n_targets"] == 2 and summary["gospa"]["c"] == 10.0
    assert summary["label_swaps"] == anisotropic.label_swaps
    text = track_command._track_text([anisotropic], ratios=False)
    assert "targets (standard): K = 2, mean GOSPA" in text
    assert "label swaps" in text
    blind = dataclasses.replace(anisotropic, truth=None, rmse=None)
    assert "no truth, no GOSPA" in track_command._track_text([blind], ratios=False)

"""The cluster-then-track baseline (src/smcmc/bench/cluster_track.py): where it is good enough,
where it breaks, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from smcmc.bench.cluster_track import cluster_track
from smcmc.kalman import kalman_scan
from smcmc.metrics.target_sets import assigned_rmse, gospa_series
from smcmc.models import ConstantVelocity

MOTION = ConstantVelocity(dt=1.0, sigma_x=0.5)
PRIOR_COV = np.diag([1.0, 1.0, 0.1, 0.1])


def _scene(separation: float, lam_target: float, lam_clutter: float, seed: int, n_steps=15):
    """Two targets ``separation`` apart on parallel weaving paths (unit speed along x, a sine of
    amplitude 3 across, so that prediction alone loses them), Poisson target points with
    Sigma = I, uniform clutter over [-50, 50]^2."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, n_steps + 1, dtype=float)
    truth = np.zeros((n_steps, 2, 4))
    for i, y in enumerate((-separation / 2, separation / 2)):
        truth[:, i, 0] = -10.0 + t
        truth[:, i, 1] = y + 3.0 * np.sin(t / 3.0)
        truth[:, i, 2] = 1.0
        truth[:, i, 3] = np.cos(t / 3.0)
    scans = []
    for k in range(n_steps):
        parts = [truth[k, i, :2] + rng.normal(0, 1, (rng.poisson(lam_target), 2)) for i in range(2)]
        parts.append(rng.uniform(-50, 50, (rng.poisson(lam_clutter), 2)))
        scans.append(rng.permutation(np.vstack(parts)))
    prior = truth[0].copy()
    prior[:, :2] -= truth[0, :, 2:]  # x_0, one interval before the first scan
    return scans, truth, prior


def test_it_is_good_enough_for_separated_targets_in_light_clutter():
    """20 sigma apart, 100 points each, 500 clutter points over 10^4 area: the clusters are the
    targets. The centroid of n target points has sd 1/sqrt(n) = 0.1 per axis; the tolerance 0.3
    allows clutter in the clusters and the filter's lag."""
    scans, truth, prior = _scene(20.0, 100.0, 500.0, seed=1)
    res = cluster_track(scans, prior, PRIOR_COV, MOTION, np.eye(2))
    assert res.assigned[2:].all()
    assert np.all(assigned_rmse(truth[2:], res.estimates[2:]) < 0.3)
    assert np.all(res.n_clusters >= 2)


def test_it_agrees_with_the_kalman_filter_without_clutter():
    """No clutter, two clouds 30 sigma apart: k-means (K = 2) puts each target's points in its
    own cluster, every update is the exact Kalman update on the cluster mean (kalman_scan), and
    the tracks equal per-target Kalman filters to rounding."""
    scans, truth, prior = _scene(30.0, 50.0, 0.0, seed=2)
    res = cluster_track(scans, prior, PRIOR_COV, MOTION, np.eye(2), method="kmeans")
    assert res.assigned.all()
    for i in range(2):
        mean, cov = prior[i], PRIOR_COV
        for k, z in enumerate(scans):
            near = z[np.abs(z[:, 1] - truth[k, i, 1]) < 15.0]
            mean, cov = kalman_scan(mean, cov, MOTION.transition_matrix(),
                                    MOTION.noise_covariance(), near, np.eye(2))
            np.testing.assert_allclose(res.estimates[k, i], mean, rtol=1e-9, atol=1e-9)


def test_close_targets_merge_and_one_goes_unobserved():
    """1.5 sigma apart, DBSCAN's reach (eps = 2 sigma) joins the two point clouds into one
    cluster: at most one track is updated per scan, and GOSPA (c = 5) charges the loss. The
    same scene 20 sigma apart is tracked well; the contrast is the point."""
    c = 5.0
    close, truth_c, prior_c = _scene(1.5, 100.0, 500.0, seed=3)
    far, truth_f, prior_f = _scene(20.0, 100.0, 500.0, seed=3)
    res_c = cluster_track(close, prior_c, PRIOR_COV, MOTION, np.eye(2))
    res_f = cluster_track(far, prior_f, PRIOR_COV, MOTION, np.eye(2))
    assert np.median(res_c.n_clusters) == 1
    assert np.all(res_c.assigned.sum(axis=1) <= 1)
    g_close = gospa_series(truth_c, res_c.estimates, c=c)["distance"][5:].mean()
    g_far = gospa_series(truth_f, res_f.estimates, c=c)["distance"][5:].mean()
    assert g_far < 0.5 < g_close


def test_kmeans_splits_every_point_and_heavy_clutter_drags_it():
    """k-means with K known puts every clutter point into one of the K clusters: with 2000
    clutter points against 2 x 50 target points the centroids are pulled far from the targets
    (GOSPA near its cut-off), where DBSCAN still finds them."""
    scans, truth, prior = _scene(20.0, 50.0, 2000.0, seed=4)
    km = cluster_track(scans, prior, PRIOR_COV, MOTION, np.eye(2), method="kmeans")
    db = cluster_track(scans, prior, PRIOR_COV, MOTION, np.eye(2))
    g_km = gospa_series(truth, km.estimates, c=5.0)["distance"][5:].mean()
    g_db = gospa_series(truth, db.estimates, c=5.0)["distance"][5:].mean()
    assert g_db < 1.0 < g_km


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "mean-shift"}, "method must be 'dbscan' or 'kmeans'"),
        ({"eps": 0.0}, "eps must be > 0"),
        ({"min_samples": 0}, "min_samples must be an integer >= 1"),
        ({"gate": -1.0}, "gate must be > 0"),
        ({"prior_means": [[0.0, 0.0, 0.0]]}, "prior_means"),
        ({"meas_cov": [[1.0, 2.0], [2.0, 1.0]]}, "meas_cov"),
        ({"scans": [np.array([[np.nan, 0.0]])]}, r"scans\[0\]"),
    ],
)
def test_bad_input_is_refused_by_name(kwargs, match):
    args = {"scans": [np.zeros((3, 2))], "prior_means": np.zeros((2, 4)),
            "prior_cov": PRIOR_COV, "motion": MOTION, "meas_cov": np.eye(2)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        cluster_track(**args)

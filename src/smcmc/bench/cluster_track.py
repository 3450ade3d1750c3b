r"""The pipeline an engineer tries first for several targets: cluster, then Kalman-track the
centroids.

Each scan's points are clustered (scikit-learn's DBSCAN, or k-means with the number of targets
known); a cluster of ``n`` points whose centroid is ``zbar`` is read as one measurement of a
target's position with covariance :math:`\Sigma / n`, which is exact when every point of the
cluster is a target point (the clutter-free case of :mod:`smcmc.kalman`). The ``K`` tracks are
predicted with the near-constant-velocity model, the centroids are assigned to them by global
nearest neighbour (``scipy.optimize.linear_sum_assignment`` on the squared Mahalanobis distance
to each track's predicted position, pairs beyond the gate left out), and each assigned track is
updated on its cluster; a track without a centroid keeps its prediction.

Its weak points are those of its parts: clutter points that fall into a target's cluster bias
the centroid and shrink its covariance; two targets closer than the clustering's reach merge
into one cluster, so one of them goes unobserved (or, with k-means, both are split wrongly);
and every threshold (``eps``, ``min_samples``, the gate) changes the answer. It is the baseline
that the samplers, which weigh every point under the Poisson target + clutter likelihood, must
beat where it matters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from smcmc import _validation as v
from smcmc.kalman import kalman_scan
from smcmc.models.base import STATE_DIM, ConstantVelocity

#: 99 % quantile of the chi-square law with 2 degrees of freedom: the default gate.
GATE_99 = 9.2103


@dataclass(frozen=True)
class ClusterTrackResult:
    """What :func:`cluster_track` returns.

    Attributes
    ----------
    estimates : ndarray (T, K, 4)
        Each track's filtered mean per scan.
    covariances : ndarray (T, K, 4, 4)
    assigned : ndarray (T, K) bool
        The track was updated on a cluster at that scan.
    n_clusters : ndarray (T,) int64
        Clusters found per scan (before assignment).
    """

    estimates: np.ndarray
    covariances: np.ndarray
    assigned: np.ndarray
    n_clusters: np.ndarray


def _clusters(points: np.ndarray, method: str, k: int, eps: float, min_samples: int, seed: int):
    """The clusters of one scan as a list of ``(n_i, 2)`` arrays."""
    if points.shape[0] == 0:
        return []
    if method == "kmeans":
        from sklearn.cluster import KMeans

        if points.shape[0] < k:
            return [points]
        labels = KMeans(n_clusters=k, n_init=3, random_state=seed).fit_predict(points)
    else:
        from sklearn.cluster import DBSCAN

        labels = DBSCAN(eps=eps, min_samples=min_samples).fit_predict(points)
    return [points[labels == lab] for lab in np.unique(labels) if lab >= 0]


def cluster_track(
    scans, prior_means, prior_cov, motion: ConstantVelocity, meas_cov, *,
    method: str = "dbscan", eps: float | None = None, min_samples: int = 10,
    gate: float = GATE_99, seed: int = 0,
) -> ClusterTrackResult:
    """Track ``K`` targets by clustering each scan and Kalman-filtering the centroids (module
    docstring).

    Parameters
    ----------
    scans : sequence of array_like (M_k, 2)
    prior_means : array_like (K, 4)
        Each target's prior mean of ``x_0`` (one interval before the first scan, as
        :func:`smcmc.track`'s prior).
    prior_cov : array_like (4, 4)
        The prior covariance, the same for every target.
    motion : ConstantVelocity
        The motion model (one interval ``motion.dt`` between scans).
    meas_cov : array_like (2, 2)
        ``Sigma``, the covariance of a target point around the position.
    method : {"dbscan", "kmeans"}
        DBSCAN (``eps``, ``min_samples``) finds dense clusters and leaves sparse clutter out;
        k-means splits every point of the scan into ``K`` clusters.
    eps : float, optional
        DBSCAN's neighbourhood radius; default ``2 sigma_z`` (twice the largest measurement sd).
    min_samples : int
        DBSCAN's core-point count (default 10).
    gate : float
        Largest squared Mahalanobis distance of a centroid to a track's predicted position for
        an assignment (default: the chi-square 99 % point, 9.21).
    seed : int
        k-means's initialisation seed.

    Returns
    -------
    ClusterTrackResult
    """
    if method not in ("dbscan", "kmeans"):
        raise ValueError(f"method must be 'dbscan' or 'kmeans', got {method!r}")
    means = np.array(v.finite_array("prior_means", np.atleast_2d(prior_means), (None, STATE_DIM)))
    if means.shape[0] < 1:
        raise ValueError("prior_means must hold at least one target's prior mean")
    cov0 = v.spd_matrix("prior_cov", prior_cov, STATE_DIM)
    sigma = v.spd_matrix("meas_cov", meas_cov, 2)
    if not isinstance(motion, ConstantVelocity):
        raise ValueError(f"motion must be a ConstantVelocity, got {type(motion).__name__}")
    if eps is None:
        eps = 2.0 * math.sqrt(float(np.linalg.eigvalsh(sigma)[-1]))
    eps = v.positive_float("eps", eps)
    if isinstance(min_samples, bool) or not isinstance(min_samples, (int, np.integer)) or (
        min_samples < 1
    ):
        raise ValueError(f"min_samples must be an integer >= 1, got {min_samples!r}")
    gate = v.positive_float("gate", gate)
    pts = [v.points_array(f"scans[{k}]", s) for k, s in enumerate(scans)]
    n_t, k_targets = len(pts), means.shape[0]
    a, q = motion.transition_matrix(), motion.noise_covariance()
    eye, zero = np.eye(STATE_DIM), np.zeros((STATE_DIM, STATE_DIM))
    est = np.empty((n_t, k_targets, STATE_DIM))
    covs = np.empty((n_t, k_targets, STATE_DIM, STATE_DIM))
    assigned = np.zeros((n_t, k_targets), dtype=bool)
    n_clusters = np.zeros(n_t, dtype=np.int64)
    mean = means.copy()
    cov = np.repeat(cov0[None], k_targets, axis=0)
    for k, z in enumerate(pts):
        for t in range(k_targets):  # predict every track
            mean[t], cov[t] = kalman_scan(mean[t], cov[t], a, q, z[:0], sigma)
        clusters = _clusters(z, method, k_targets, eps, min_samples, seed)
        n_clusters[k] = len(clusters)
        if clusters:
            cost = np.empty((k_targets, len(clusters)))
            for t in range(k_targets):
                for j, c in enumerate(clusters):
                    d = c.mean(axis=0) - mean[t, :2]
                    s = cov[t, :2, :2] + sigma / c.shape[0]
                    cost[t, j] = float(d @ np.linalg.solve(s, d))
            rows, cols = linear_sum_assignment(np.minimum(cost, 2.0 * gate))
            for t, j in zip(rows, cols, strict=True):
                if cost[t, j] <= gate:
                    # Identity transition, no noise: kalman_scan then updates only.
                    mean[t], cov[t] = kalman_scan(mean[t], cov[t], eye, zero, clusters[j], sigma)
                    assigned[k, t] = True
        est[k], covs[k] = mean, cov
    return ClusterTrackResult(est, covs, assigned, n_clusters)

"""Exact Kalman filter for the clutter-free case.

With :math:`\\lambda_C = 0` every point is a target point, ``prod_i N(z_i; Hx, Sigma)`` is
proportional in ``x`` to ``N(zbar; Hx, Sigma / M_k)``, and the posterior is Gaussian: the Kalman
filter on the scan mean is the exact answer, the strongest check we have on the samplers.
"""

from __future__ import annotations

import numpy as np


def kalman_scan(
    mean: np.ndarray,
    cov: np.ndarray,
    a: np.ndarray,
    q: np.ndarray,
    points: np.ndarray,
    meas_cov: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Predict through one interval and update on the mean of ``points`` (``(M_k, 2)``).

    An empty scan (``M_k = 0``) is a pure prediction.
    """
    mean = a @ mean
    cov = a @ cov @ a.T + q
    m = points.shape[0]
    if m:
        s = cov[:2, :2] + meas_cov / m
        gain = np.linalg.solve(s, cov[:2, :]).T  # K = P H^T S^{-1}, with S symmetric
        mean = mean + gain @ (points.mean(axis=0) - mean[:2])
        # Joseph form keeps the covariance symmetric positive definite to rounding.
        i_kh = np.eye(4)
        i_kh[:, :2] -= gain
        cov = i_kh @ cov @ i_kh.T + gain @ (meas_cov / m) @ gain.T
    return mean, 0.5 * (cov + cov.T)

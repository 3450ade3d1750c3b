"""``method="kalman"``: the exact Kalman filter on the scan mean, without clutter only."""

from __future__ import annotations

import numpy as np

from smcmc.filters.registry import register
from smcmc.kalman import kalman_scan
from smcmc.models import STATE_DIM
from smcmc.problem import Problem


def _check_no_clutter(opts: dict, problem: Problem) -> None:
    if problem.model.measurement.lambda_clutter != 0.0:
        raise ValueError(
            "lambda_clutter must be 0 for method='kalman' (the scan-mean Kalman filter is exact "
            "only without clutter)"
        )


@register(
    "kalman", (), check=_check_no_clutter,
    summary="exact Kalman filter on the scan mean; only with `lambda_clutter = 0`",
)
def _run_kalman(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    t = problem.n_steps
    est = np.empty((t, STATE_DIM))
    covs = np.empty((t, STATE_DIM, STATE_DIM))
    mean, cov = problem.prior_mean.copy(), problem.prior_cov.copy()
    meas_cov = problem.model.measurement.meas_cov
    for k in range(t):
        a = problem.model.motion.transition_matrix(float(problem.dts[k]))
        q = problem.model.motion.noise_covariance(float(problem.dts[k]))
        mean, cov = kalman_scan(mean, cov, a, q, problem.points(k), meas_cov)
        est[k], covs[k] = mean, cov
        tick(k + 1)
    return {"estimates": est, "covariances": covs, "particles": None, "evaluations": 0}

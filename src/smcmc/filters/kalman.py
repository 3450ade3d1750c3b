"""``method="kalman"``: the exact Kalman filter on the scan mean, without clutter only."""

from __future__ import annotations

import numpy as np

from smcmc.filters.common import StepOut, Stepper
from smcmc.filters.registry import register
from smcmc.kalman import kalman_scan
from smcmc.models.base import STATE_DIM


def _check_no_clutter(opts: dict, problem) -> None:
    if problem.model.measurement.lambda_clutter != 0.0:
        raise ValueError(
            "lambda_clutter must be 0 for method='kalman' (the scan-mean Kalman filter is exact "
            "only without clutter)"
        )


class KalmanStepper(Stepper):
    """One scan of the Kalman filter on the scan mean (:func:`smcmc.kalman.kalman_scan`)."""

    def __init__(self, setup) -> None:
        self.setup = setup
        self.model = setup.model

    def initial(self, base) -> dict[str, np.ndarray]:
        return {"mean": self.setup.prior_mean.copy(), "cov": self.setup.prior_cov.copy()}

    def step(self, state, scan, rng):
        motion = self.model.motion
        a = motion.transition_matrix(scan.dt)
        q = motion.noise_covariance(scan.dt)
        points = np.column_stack([scan.zx, scan.zy])
        mean, cov = kalman_scan(
            state["mean"], state["cov"], a, q, points, self.model.measurement.meas_cov
        )
        return {"mean": mean, "cov": cov}, StepOut(mean, cov, None, None)

    def summarise(self, outs, n_points) -> dict:
        t = len(outs)
        est = np.empty((t, STATE_DIM))
        covs = np.empty((t, STATE_DIM, STATE_DIM))
        for k, o in enumerate(outs):
            est[k], covs[k] = o.mean, o.cov
        return {"estimates": est, "covariances": covs, "particles": None, "evaluations": 0}

    def scan_diagnostics(self, out, m: int) -> dict:
        return {"evaluations": 0}


@register(
    "kalman", (), check=_check_no_clutter,
    summary="exact Kalman filter on the scan mean; only with `lambda_clutter = 0`",
)
def _kalman(setup, n_iter: int, n_burn: int, opts: dict) -> KalmanStepper:
    return KalmanStepper(setup)

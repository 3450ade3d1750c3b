"""``method="laplace"``: the iterated Gaussian (Laplace) filter, the cheap baseline.

Per scan the filter predicts its Gaussian through the transition, finds the mode of the
position's log posterior (the scan's likelihood, paper eq. (genlik), times the Gaussian
predictive) by line-searched Newton/EM steps, takes the curvature there as the posterior
precision of the position and carries the velocity along by Gaussian conditioning on the
prediction (derivation in :mod:`smcmc.kernels.filters.laplace`). A step costs one pass over the
``M_k`` points, and a scan a few passes, against ``M_k (2N + 1)`` terms for the standard sampler.

Where the posterior is close to Gaussian (many target points, one mode) it is as accurate as
sampling; it cannot represent a posterior with several modes (a clutter cluster as dense as
the target, few target points), where it commits to one of them. ``diagnostics["bimodal_scans"]``
counts the scans where the mode search saw a second local maximum holding more than a
thousandth of the posterior mass.

Options: ``newton`` (default 20), the most ascent steps from each start of the mode search.
0 skips the search: the mean stays at the prediction and only the curvature there is used, a
degenerate filter that ignores where the points are (kept as a control).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from smcmc.filters.common import StepOut, Stepper
from smcmc.filters.registry import register
from smcmc.kernels.filters.laplace import (
    BIMODAL_GAP,
    INFO_GAP,
    INFO_TARGET,
    INFO_UPDATED,
    LAPLACE_TOL,
    laplace_scan,
)
from smcmc.models.base import STATE_DIM
from smcmc.options import Option

#: ``newton`` of ``method="laplace"``: as many ascent steps as the fast sampler's mode search;
#: a scan typically stops after 3-6.
NEWTON = Option(
    "newton", "int", 20,
    "the most ascent steps of the mode search per scan (0: no search, the mean stays at the "
    "prediction: a degenerate control that ignores where the points are)",
    range="nonnegative", metavar="K",
)
#: Defaults of ``method="laplace"`` (derived from its declaration).
LAPLACE_DEFAULTS = {"newton": NEWTON.default}


class LaplaceScanRecord(NamedTuple):
    """What the summary keeps of one scan of the Laplace filter."""

    passes: int
    updated: bool
    gap: float
    target: float


class LaplaceStepper(Stepper):
    """One scan of the iterated Gaussian filter
    (:func:`smcmc.kernels.filters.laplace.laplace_scan`).

    Deterministic: the seed, ``n_iter`` and ``n_burn`` are not used. ``evaluations`` counts
    ``passes x M_k`` (every term of every pass is computed)."""

    def __init__(self, setup, newton: int) -> None:
        self.setup, self.model, self.newton = setup, setup.model, newton

    def initial(self, base) -> dict[str, np.ndarray]:
        return {
            "mean": np.array(self.setup.prior_mean, dtype=np.float64),
            "cov": np.array(self.setup.prior_cov, dtype=np.float64),
        }

    def step(self, state, scan, rng):
        motion = self.model.motion
        a = motion.transition_matrix(scan.dt)
        q = motion.noise_covariance(scan.dt)
        res = laplace_scan(
            state["mean"], state["cov"], a, q, scan.zx, scan.zy, scan.record, self.newton,
            LAPLACE_TOL,
        )
        info = res.info
        rec = LaplaceScanRecord(
            res.passes, info[INFO_UPDATED] > 0.0, info[INFO_GAP], info[INFO_TARGET]
        )
        return {"mean": res.mean, "cov": res.cov}, StepOut(res.mean, res.cov, None, rec)

    def summarise(self, outs, n_points) -> dict:
        t = len(outs)
        est = np.empty((t, STATE_DIM))
        covs = np.empty((t, STATE_DIM, STATE_DIM))
        passes = np.zeros(t, dtype=np.int64)
        gaps = np.empty(t)
        target = np.empty(t)
        updated = np.zeros(t, dtype=bool)
        for k, o in enumerate(outs):
            est[k], covs[k] = o.mean, o.cov
            r = o.counters
            passes[k], updated[k], gaps[k], target[k] = r.passes, r.updated, r.gap, r.target
        nonempty = n_points > 0
        return {
            "estimates": est,
            "covariances": covs,
            "particles": None,
            "evaluations": int(np.dot(passes, n_points)),
            "diagnostics": {
                "passes": int(passes.sum()),
                "mean_passes": float(passes[nonempty].mean()) if nonempty.any() else 0.0,
                "passes_per_scan": passes,
                # Non-empty scans whose curvature was not positive definite: they kept the
                # prediction, which an empty scan does by design.
                "kept_prediction": int(np.count_nonzero(nonempty & ~updated)),
                "bimodal_scans": int(np.count_nonzero(gaps[nonempty] < BIMODAL_GAP)),
                "gap": gaps,
                "expected_target_points": target,
            },
        }

    def scan_diagnostics(self, out, m: int) -> dict:
        passes = int(out.counters.passes)
        return {"evaluations": passes * int(m), "passes": passes}


@register(
    "laplace", (NEWTON,),
    summary="iterated Gaussian (Laplace) filter: Newton steps to the mode, its curvature as "
    "the covariance",
)
def _laplace(setup, n_iter: int, n_burn: int, opts: dict) -> LaplaceStepper:
    """Filter every scan with :func:`smcmc.kernels.filters.laplace.laplace_scan`."""
    return LaplaceStepper(setup, opts["newton"])

"""``method="bootstrap"``: the bootstrap particle filter, the sampling baseline."""

from __future__ import annotations

import numpy as np

from smcmc import seeds
from smcmc.filters.registry import register
from smcmc.kernels.pf import bootstrap_scan
from smcmc.models import STATE_DIM
from smcmc.options import Option
from smcmc.problem import Problem, initial_particles, target_blocks

#: Default particle count of the bootstrap filter.
DEFAULT_N_PARTICLES = 500

N_PARTICLES = Option(
    "n_particles", "int", DEFAULT_N_PARTICLES, "particles of the bootstrap filter",
    range="positive", metavar="P",
)


@register("bootstrap", (N_PARTICLES,), summary="bootstrap particle filter")
def _run_bootstrap(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    t = problem.n_steps
    n = opts["n_particles"]
    particles = np.empty((t, n, STATE_DIM))
    est = np.empty((t, STATE_DIM))
    covs = np.empty((t, STATE_DIM, STATE_DIM))
    ess = np.empty(t)
    evaluations = 0
    prev = target_blocks(initial_particles(problem, base, n))
    for k in range(t):
        res = bootstrap_scan(
            prev, problem.zx[k], problem.zy[k], problem.motion_matrices(k), problem.records[k],
            seeds.generator(base, seeds.SCAN, k),
        )
        prev, covs[k], ess[k] = res.resampled, res.cov, res.ess
        est[k] = res.mean.reshape(STATE_DIM)  # one target block
        particles[k] = prev.reshape(n, STATE_DIM)
        evaluations += res.evaluations
        tick(k + 1)
    return {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": evaluations,
        "diagnostics": {"ess": ess, "min_ess": float(ess.min())},
    }

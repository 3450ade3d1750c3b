"""``method="bootstrap"``: the bootstrap particle filter, the sampling baseline."""

from __future__ import annotations

import numpy as np

from smcmc.filters.common import StepOut, Stepper
from smcmc.filters.registry import register
from smcmc.kernels.filters.pf import bootstrap_scan
from smcmc.models.base import STATE_DIM
from smcmc.options import Option
from smcmc.tracking.problem import _motion_matrices, initial_particles, target_blocks

#: Default particle count of the bootstrap filter.
DEFAULT_N_PARTICLES = 500

N_PARTICLES = Option(
    "n_particles", "int", DEFAULT_N_PARTICLES, "particles of the bootstrap filter",
    range="positive", metavar="P",
)


class BootstrapStepper(Stepper):
    """One scan of the bootstrap filter (:func:`smcmc.kernels.filters.pf.bootstrap_scan`)."""

    def __init__(self, setup, n: int) -> None:
        self.setup, self.model, self.n = setup, setup.model, n

    def initial(self, base) -> dict[str, np.ndarray]:
        return {"particles": target_blocks(initial_particles(self.setup, base, self.n))}

    def step(self, state, scan, rng):
        res = bootstrap_scan(
            state["particles"], scan.zx, scan.zy, _motion_matrices(self.model, scan.dt),
            scan.record, rng,
        )
        mean = res.mean.reshape(STATE_DIM)  # one target block
        samples = res.resampled.reshape(self.n, STATE_DIM)
        return {"particles": res.resampled}, StepOut(mean, res.cov, samples, res)

    def particles(self, state):
        return state["particles"].reshape(self.n, STATE_DIM)

    def summarise(self, outs, n_points) -> dict:
        t, n = len(outs), self.n
        particles = np.empty((t, n, STATE_DIM))
        est = np.empty((t, STATE_DIM))
        covs = np.empty((t, STATE_DIM, STATE_DIM))
        ess = np.empty(t)
        evaluations = 0
        for k, o in enumerate(outs):
            covs[k], ess[k] = o.cov, o.counters.ess
            est[k] = o.mean
            particles[k] = o.samples
            evaluations += o.counters.evaluations
        return {
            "estimates": est,
            "covariances": covs,
            "particles": particles,
            "evaluations": evaluations,
            "diagnostics": {"ess": ess, "min_ess": float(ess.min())},
        }

    def scan_diagnostics(self, out, m: int) -> dict:
        return {"evaluations": int(out.counters.evaluations), "ess": float(out.counters.ess)}


@register("bootstrap", (N_PARTICLES,), summary="bootstrap particle filter")
def _bootstrap(setup, n_iter: int, n_burn: int, opts: dict) -> BootstrapStepper:
    return BootstrapStepper(setup, opts["n_particles"])

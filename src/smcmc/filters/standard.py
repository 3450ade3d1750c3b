"""``method="standard"``: sequential MCMC on the full data (paper, Algorithm 1)."""

from __future__ import annotations

from smcmc.filters.common import PROPOSAL_COV, _acceptance, _chain, chain_settings
from smcmc.filters.registry import register
from smcmc.kernels.smcmc import standard_scan
from smcmc.problem import Problem


@register(
    "standard", (PROPOSAL_COV,),
    summary="sequential MCMC on the full data (Algorithm 1), current terms cached",
)
def _run_standard(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    chain = chain_settings(n_iter, n_burn, opts)

    def scan(k, prev, motion, rng):
        return standard_scan(
            prev, problem.zx[k], problem.zy[k], motion, chain, problem.records[k], rng
        )

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    accepted, evaluations = c["accepted"], c["evaluations"]
    return {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": int(evaluations.sum()),
        "acceptance": _acceptance(accepted, n_iter),
    }

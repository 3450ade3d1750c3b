"""``method="standard"``: sequential MCMC on the full data (paper, Algorithm 1); with several
targets, the moves of Septier et al. (2009) on cached intensities, and for any number of targets
the spatial index (option ``index``; :mod:`smcmc.filters.multitarget`)."""

from __future__ import annotations

from smcmc.filters.common import PROPOSAL_COV, _acceptance, _chain, chain_settings
from smcmc.filters.multitarget import INDEX, MOVES, is_multi, run_multi
from smcmc.filters.registry import register
from smcmc.kernels.smcmc import standard_scan
from smcmc.multitarget import indexable
from smcmc.problem import Problem


@register(
    "standard", (PROPOSAL_COV, INDEX, MOVES),
    summary="sequential MCMC on the full data (Algorithm 1), current terms cached; several "
    "targets; spatial index",
)
def _run_standard(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    if is_multi(problem) or (opts["index"] and indexable(problem.model.measurement)):
        return run_multi(problem, base, n_iter, n_burn, opts, tick, delayed=False)
    # One target without the index, or a measurement model the index does not know (whose
    # formulas only the measurement interface reaches): Algorithm 1 on every point.
    chain = chain_settings(n_iter, n_burn, opts)

    def scan(k, prev, motion, rng):
        return standard_scan(
            prev, problem.zx[k], problem.zy[k], motion, chain, problem.records[k], rng
        )

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    return {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": int(c["evaluations"].sum()),
        "acceptance": _acceptance(c["accepted"], n_iter),
    }

"""``method="standard"``: sequential MCMC on the full data (paper, Algorithm 1); with several
targets, the moves of Septier et al. (2009) on cached intensities (:mod:`smcmc.kernels.
multitarget`), and for any number of targets the spatial index (option ``index``)."""

from __future__ import annotations

from smcmc.filters.common import PROPOSAL_COV, _acceptance, _chain, chain_settings
from smcmc.filters.registry import register
from smcmc.kernels.multitarget import MIXES, acceptance_by_kind, multi_standard_scan, target_moves
from smcmc.kernels.smcmc import standard_scan
from smcmc.multitarget import targets_record
from smcmc.options import Option
from smcmc.problem import Problem

INDEX = Option(
    "index", "bool", True,
    "spatial index: a move visits only the points within the cut-off of the moved target's "
    "current or proposed position, beyond which no term changes by more than the sum's "
    "rounding (the decisions of the full sums); False sums over every point",
)
MOVES = Option(
    "moves", "choice", "per-target",
    "move mix with several targets: 'per-target' (all-block, per-target joint draws and "
    "refinements; previous posterior as the product of the stored per-target marginals) or "
    "'joint' (all-block draws from the stored joint particles and refinements)",
    choices=MIXES,
)


@register(
    "standard", (PROPOSAL_COV, INDEX, MOVES),
    summary="sequential MCMC on the full data (Algorithm 1), current terms cached",
)
def _run_standard(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    k_targets = problem.n_targets
    if k_targets == 1 and not opts["index"] and not _is_multi(problem):
        # Algorithm 1 as the paper writes it, through the one-target measurement interface.
        chain = chain_settings(n_iter, n_burn, opts)

        def scan(k, prev, motion, rng):
            return standard_scan(
                prev, problem.zx[k], problem.zy[k], motion, chain, problem.records[k], rng
            )

        particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
        acceptance = _acceptance(c["accepted"], n_iter)
    else:
        moves = target_moves(k_targets, opts["moves"])
        chain = chain_settings(n_iter, n_burn, opts, moves)
        meas = problem.model.measurement

        def scan(k, prev, motion, rng):
            zx, zy = problem.zx[k], problem.zy[k]
            rec = targets_record(meas, zx, zy, opts["index"])
            return multi_standard_scan(prev, zx, zy, motion, chain, rec, rng)

        particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
        acceptance = acceptance_by_kind(c["accepted"], moves, n_iter)
    return {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": int(c["evaluations"].sum()),
        "acceptance": acceptance,
    }


def _is_multi(problem: Problem) -> bool:
    return hasattr(problem.model.measurement, "n_targets")

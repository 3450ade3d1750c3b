"""``method="subsampled"``: adaptive subsampling, in two variants.

``variant="fast"`` (default) screens each proposal with a second-order Taylor surrogate (delayed
acceptance) and decides the correction by subsampling with an exactly summed stratum
(:mod:`smcmc.filters.screened`); ``variant="paper"`` is the paper's Algorithms 2 and 3 exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from smcmc.filters.common import (
    PROPOSAL_COV,
    _acceptance,
    _audit_summary,
    _chain,
    chain_settings,
    subsample_diagnostics,
)
from smcmc.filters.multitarget import MOVES, MULTI_INDEX, is_multi, run_multi
from smcmc.filters.registry import register
from smcmc.filters.screened import GUARD, KAPPA, NEWTON, ORDER, RHO, SETTLE, _run_screened
from smcmc.kernels.screened import ScreenConfig
from smcmc.kernels.smcmc import PaperConfig, subsampled_scan
from smcmc.kernels.subsample import BOUND_MODES
from smcmc.metrics import subsample_fraction
from smcmc.options import Option
from smcmc.problem import Problem

VARIANTS = ("fast", "paper")


def _fast(opt: Option) -> Option:
    return dataclasses.replace(opt, variants=("fast",))


OPTIONS: tuple[Option, ...] = (
    PROPOSAL_COV,
    Option(
        "variant", "choice", "fast",
        "`fast`: second-order proxies, delayed acceptance and strata; `paper`: the paper's "
        "Algorithms 2 and 3 exactly",
        choices=VARIANTS,
    ),
    Option(
        "delta", "float", 0.1, "error probability per decision (paper, Section 'Parameters')",
        range="open_unit", metavar="D",
    ),
    Option(
        "gamma", "float", 1.2, "batch growth factor: b <- min(M, ceil(gamma S))",
        range="greater_than_one", metavar="G",
    ),
    Option(
        "p", "float", 2.0, "exponent of the schedule delta_w = (p-1)/(p w^p) delta at look w",
        range="greater_than_one", metavar="P",
    ),
    Option(
        "bound", "choice", "taylor",
        "range bound: `taylor` (the paper's Taylor-Lagrange bound R <= Y(|H(x-x+)|^2 + "
        "|H(x*-x+)|^2)), `data-free` (every term lies in [log c, log(a + c)], plus the spread of "
        "the stored gradients) or `tighter` (the smaller of the two, per decision)",
        choices=tuple(BOUND_MODES), variants=("paper",),
    ),
    Option(
        "cache", "bool", True,
        "reuse the current state's terms while the chain stays (changes no decision)",
        cli_help="recompute current-state terms instead of reusing them (same decisions, "
        "more work)",
    ),
    Option(
        "audit", "bool", False,
        "also decide every move on the full data and count the disagreements (not counted as "
        "cost)",
    ),
    _fast(ORDER),
    Option(
        "delayed", "bool", True,
        "screen each proposal with the surrogate first (delayed acceptance)",
        variants=("fast",),
        cli_help="decide in one subsampled stage, without the surrogate screen",
    ),
    Option(
        "first_batch", "int", 1, "points in the first batch", range="positive",
        variants=("fast",), metavar="B",
    ),
    _fast(NEWTON),
    _fast(KAPPA),
    _fast(RHO),
    _fast(SETTLE),
    Option(
        "strata", "bool", True,
        "sum the points near the expansion point exactly (a stratum) and subsample the rest",
        variants=("fast",),
        cli_help="subsample every point with the global bound (no exactly summed stratum)",
    ),
    _fast(GUARD),
    _fast(MULTI_INDEX),
    _fast(MOVES),
)


@register(
    "subsampled", OPTIONS, variants=VARIANTS,
    summary="adaptive subsampling: `variant=\"fast\"` (surrogate screen, strata) or "
    "`\"paper\"` (Algorithms 2 and 3)",
)
def _run_subsampled(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    if opts["variant"] == "paper":
        if is_multi(problem):
            raise ValueError('variant="paper" tracks one target; with several use the default '
                             'variant="fast"')
        return _run_paper(problem, base, n_iter, n_burn, opts, tick)
    if is_multi(problem):
        if opts["order"] != 2 or not opts["delayed"]:
            raise ValueError("with several targets the fast variant screens with the "
                             "second-order surrogate: order must be 2 and delayed true")
        return run_multi(problem, base, n_iter, n_burn, opts, tick, delayed=True,
                         subsample=True)
    cfg = ScreenConfig(
        order=opts["order"], delayed=opts["delayed"], subsample=True, delta=opts["delta"],
        gamma=opts["gamma"], p=opts["p"], first_batch=opts["first_batch"],
        newton=opts["newton"], kappa=opts["kappa"], rho=opts["rho"], settle=opts["settle"],
        strata=opts["strata"], cache=opts["cache"], audit=opts["audit"], guard=opts["guard"],
    )
    return _run_screened(problem, base, n_iter, n_burn, opts, cfg, tick)


def _run_paper(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    meas = problem.model.measurement
    lo, hi = meas.term_bounds
    span = hi - lo  # infinite without clutter: the data-free bound then never stops early
    chain = chain_settings(n_iter, n_burn, opts)
    cfg = PaperConfig(
        hess_bound=meas.hessian_bound, span=span, delta=opts["delta"], gamma=opts["gamma"],
        p=opts["p"], bound_mode=BOUND_MODES[opts["bound"]], cache=opts["cache"],
        audit=opts["audit"],
    )

    def scan(k, prev, motion, rng):
        return subsampled_scan(
            prev, problem.zx[k], problem.zy[k], motion, chain, problem.records[k], cfg, rng
        )

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    accepted, sizes, looks, evaluations = c["accepted"], c["sizes"], c["looks"], c["evaluations"]
    gradient_evaluations, disagree = c["gradient_evaluations"], c["disagreements"]
    diagnostics = subsample_diagnostics(sizes, looks, problem.n_points, n_burn)
    diagnostics["gradient_evaluations"] = int(gradient_evaluations.sum())
    diagnostics["sample_sizes"] = sizes
    diagnostics["looks"] = looks
    if opts["audit"]:
        decisions = n_iter * int(np.count_nonzero(problem.n_points))
        diagnostics["audit"] = _audit_summary(disagree.sum(axis=0), 2 * decisions)
    return {
        "estimates": est, "covariances": covs, "particles": particles,
        "evaluations": int(evaluations.sum()),
        "subsample_fraction": subsample_fraction(sizes, problem.n_points),
        "acceptance": _acceptance(accepted, n_iter),
        "diagnostics": diagnostics,
    }

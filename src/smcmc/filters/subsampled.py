"""``method="subsampled"``: adaptive subsampling, in two variants.

``variant="fast"`` (default) screens each move with a second-order surrogate of the superposition
likelihood (delayed acceptance) and decides the correction by subsampling with an exactly summed
stratum (:mod:`smcmc.kernels.scans.fast`), for any number of targets, one target as
``K = 1``; ``variant="paper"`` is the paper's Algorithms 2 and 3 exactly, one target.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from smcmc.filters.common import (
    PROPOSAL_COV,
    ChainStepper,
    _acceptance,
    _audit_summary,
    chain_settings,
    scan_acceptance,
    scan_fraction,
    subsample_diagnostics,
)
from smcmc.filters.registry import register
from smcmc.filters.superposition import (
    DRAW,
    EXCHANGE,
    GUARD,
    INDEX,
    MOVES,
    SuperpositionStepper,
    require_superposition,
)
from smcmc.kernels.scans.paper import PaperConfig, subsampled_scan
from smcmc.kernels.subsampling.subsample import BOUND_MODES
from smcmc.metrics.accuracy import subsample_fraction
from smcmc.options import Option
from smcmc.tracking.problem import is_k_target_model

VARIANTS = ("fast", "paper")


def _fast(opt: Option) -> Option:
    return dataclasses.replace(opt, variants=("fast",))


OPTIONS: tuple[Option, ...] = (
    PROPOSAL_COV,
    Option(
        "variant", "choice", "fast",
        "`fast`: a second-order screen (delayed acceptance), subsampled corrections with "
        "strata, any K; `paper`: the paper's Algorithms 2 and 3 exactly, one target",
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
        "reuse the current state's terms while the chain stays (changes no decision; the "
        "fast variant always caches its intensities)",
        cli_help="recompute current-state terms instead of reusing them (same decisions, "
        "more work)",
        variants=("paper",),
    ),
    Option(
        "audit", "bool", False,
        "also decide every move on the full data and count the disagreements (not counted as "
        "cost)",
    ),
    Option(
        "first_batch", "int", 1, "points in the first batch", range="positive",
        variants=("fast",), metavar="B",
    ),
    Option(
        "strata", "bool", True,
        "sum the points near the expansion point exactly (a stratum) and subsample the rest",
        variants=("fast",),
        cli_help="subsample every point with the global bound (no exactly summed stratum)",
    ),
    _fast(GUARD),
    _fast(INDEX),
    _fast(MOVES),
    _fast(DRAW),
    _fast(EXCHANGE),
)


class PaperStepper(ChainStepper):
    """The paper's Algorithms 2 and 3 (:func:`smcmc.kernels.scans.paper.subsampled_scan`)."""

    def __init__(self, setup, n_iter: int, n_burn: int, kernel, audit: bool) -> None:
        super().__init__(setup, n_iter, n_burn, kernel)
        self.audit = audit

    def summarise(self, outs, n_points) -> dict:
        n_iter, n_burn = self.n_iter, self.n_burn
        particles, est, covs, c = self.chain_outputs(outs)
        accepted, sizes, looks = c["accepted"], c["sizes"], c["looks"]
        evaluations = c["evaluations"]
        gradient_evaluations, disagree = c["gradient_evaluations"], c["disagreements"]
        diagnostics = subsample_diagnostics(sizes, looks, n_points, n_burn)
        diagnostics["gradient_evaluations"] = int(gradient_evaluations.sum())
        diagnostics["sample_sizes"] = sizes
        diagnostics["looks"] = looks
        if self.audit:
            decisions = n_iter * int(np.count_nonzero(n_points))
            diagnostics["audit"] = _audit_summary(disagree.sum(axis=0), 2 * decisions)
        return {
            "estimates": est, "covariances": covs, "particles": particles,
            "evaluations": int(evaluations.sum()),
            "subsample_fraction": subsample_fraction(sizes, n_points),
            "acceptance": _acceptance(accepted, n_iter),
            "diagnostics": diagnostics,
        }

    def scan_diagnostics(self, out, m: int) -> dict:
        res = out.counters
        return {
            "acceptance": scan_acceptance(res.accepted, self.n_iter),
            "subsample_fraction": scan_fraction(res.sizes, m),
            "evaluations": int(res.evaluations),
        }


@register(
    "subsampled", OPTIONS, variants=VARIANTS,
    summary="adaptive subsampling: `variant=\"fast\"` (surrogate screen, strata) or "
    "`\"paper\"` (Algorithms 2 and 3)",
)
def _subsampled(setup, n_iter: int, n_burn: int, opts: dict):
    if opts["variant"] == "paper":
        if is_k_target_model(setup.model):
            raise ValueError('variant="paper" tracks a one-target model; with a K-target one '
                             'use the default variant="fast"')
        return _paper(setup, n_iter, n_burn, opts)
    require_superposition(setup, "subsampled")
    return SuperpositionStepper(setup, n_iter, n_burn, opts, delayed=True, subsample=True)


def _paper(setup, n_iter: int, n_burn: int, opts: dict) -> PaperStepper:
    meas = setup.model.measurement
    lo, hi = meas.term_bounds
    span = hi - lo  # infinite without clutter: the data-free bound then never stops early
    chain = chain_settings(n_iter, n_burn, opts)
    cfg = PaperConfig(
        hess_bound=meas.hessian_bound, span=span, delta=opts["delta"], gamma=opts["gamma"],
        p=opts["p"], bound_mode=BOUND_MODES[opts["bound"]], cache=opts["cache"],
        audit=opts["audit"],
    )

    def kernel(prev, scan, motion, rng):
        return subsampled_scan(prev, scan.zx, scan.zy, motion, chain, scan.record, cfg, rng)

    return PaperStepper(setup, n_iter, n_burn, kernel, opts["audit"])

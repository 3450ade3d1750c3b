"""The runners of several targets: the standard sampler and exact delayed acceptance on the
multi-target kernels (:mod:`smcmc.kernels.multitarget`, :mod:`smcmc.kernels.multidelayed`), with
the spatial index and the move mix as options. One target runs here too when the standard
sampler uses the index."""

from __future__ import annotations

import numpy as np

from smcmc.filters.common import _chain, chain_settings
from smcmc.kernels.multidelayed import multi_delayed_scan
from smcmc.kernels.multitarget import (
    MIXES,
    acceptance_by_kind,
    multi_standard_scan,
    target_moves,
)
from smcmc.multitarget import targets_record
from smcmc.options import Option
from smcmc.problem import Problem

INDEX = Option(
    "index", "bool", True,
    "spatial index: a move visits only the points within the cut-off of the moved target's "
    "current or proposed position, beyond which no term changes by more than the sum's "
    "rounding (the decisions of the full sums); False sums over every point, as does a "
    "measurement model of your own (the index knows uniform clutter, clutter maps and several "
    "targets)",
)
MOVES = Option(
    "moves", "choice", "per-target",
    "move mix with several targets: 'per-target' (all-block, per-target joint draws and "
    "refinements; previous posterior as the product of the stored per-target marginals) or "
    "'joint' (all-block draws from the stored joint particles and refinements)",
    choices=MIXES,
)


def run_multi(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick,
              delayed: bool) -> dict:
    """The standard sampler (``delayed=False``) or exact delayed acceptance on the multi-target
    kernels; options ``proposal_cov``, ``index``, ``moves``."""
    moves = target_moves(problem.n_targets, opts["moves"])
    chain = chain_settings(n_iter, n_burn, opts, moves)
    meas = problem.model.measurement

    def scan(k, prev, motion, rng):
        zx, zy = problem.zx[k], problem.zy[k]
        rec = targets_record(meas, zx, zy, opts["index"])
        if delayed:
            return multi_delayed_scan(prev, zx, zy, motion, chain, rec, opts["guard"], rng)
        return multi_standard_scan(prev, zx, zy, motion, chain, rec, rng)

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    out = {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": int(c["evaluations"].sum()),
        "acceptance": acceptance_by_kind(c["accepted"], moves, n_iter),
    }
    if delayed:
        # The paper's D: the exact ratios' terms per move over M_k, scans without points out.
        m = problem.n_points
        busy = m > 0
        per_move = c["corrected"][busy] / (n_iter * len(moves) * m[busy])
        out["subsample_fraction"] = float(per_move.mean()) if busy.any() else float("nan")
        screened = c["screened"].sum()
        guarded = c["guarded"]  # (T, K): 0, or why the target's screen was off
        out["diagnostics"] = {
            "screen_pass_fraction": float(screened / (n_iter * problem.n_steps * len(moves))),
            "stage2_acceptance": float(c["screen_accepted"].sum() / max(screened, 1)),
            "guard": {
                "few_target_points": int(np.count_nonzero(guarded == 1)),
                "second_stage_acceptance": int(np.count_nonzero(guarded == 2)),
                "target_scans": int(guarded.size),
            },
        }
    return out


def is_multi(problem: Problem) -> bool:
    """Whether the problem's model is a multi-target one (any ``K``)."""
    return hasattr(problem.model.measurement, "n_targets")


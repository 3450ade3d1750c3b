"""The runner of the superposition kernels (:mod:`smcmc.kernels.scans.standard`,
:mod:`smcmc.kernels.scans.delayed`, :mod:`smcmc.kernels.scans.fast`), which run the
standard sampler, exact delayed acceptance and the fast sampler for any number of targets, one
included, with the spatial index, the move mix and the screen's guard as options."""

from __future__ import annotations

import numpy as np

from smcmc.filters.common import ChainStepper, chain_settings
from smcmc.kernels.scans.delayed import (
    GUARD_BIMODAL,
    GUARD_FEW_POINTS,
    GUARD_STAGE2,
    multi_delayed_scan,
)
from smcmc.kernels.scans.fast import SubConfig, multi_subsampled_scan
from smcmc.kernels.scans.standard import (
    DRAWS,
    MIXES,
    MOVE_EXCHANGE,
    acceptance_by_kind,
    multi_standard_scan,
    target_moves,
)
from smcmc.models.superposition import indexable, targets_record
from smcmc.options import Option

INDEX = Option(
    "index", "bool", True,
    "spatial index: a move visits only the points within the cut-off of the moved target's "
    "current or proposed position, beyond which no term changes by more than the sum's "
    "rounding (the decisions of the full sums); False sums over every point. The index knows "
    "uniform clutter, clutter maps, clutter intensities of one's own and several targets; a "
    "measurement model with kernel formulas of its own needs False",
)
MOVES = Option(
    "moves", "choice", "per-target",
    "move mix with several targets: 'per-target' (all-block, per-target joint draws and "
    "refinements; previous posterior as the product of the stored per-target marginals) or "
    "'joint' (all-block draws from the stored joint particles and refinements)",
    choices=MIXES, scope="several",
)
DRAW = Option(
    "draw", "choice", "guided",
    "each target's joint draw: 'guided' (the ancestor and the state drawn together from the "
    "likelihood's Gaussian approximation at the screen's mode, with a 10 % share of the "
    "paper's draw, decided by its exact independence-sampler ratio; with moves='joint', all "
    "targets from one stored particle) or 'prior' (the paper's draw from the predictive)",
    choices=DRAWS,
)
EXCHANGE = Option(
    "exchange", "bool", False,
    "with several targets, a Gibbs step of the labels of each pair of targets whose "
    "predictions overlap (equal rates and covariances), their pasts and velocities given "
    "their positions, every 4 iterations, so that the posterior sample holds every labelling "
    "in its share; the estimates are then the labelled posterior means, which lie between "
    "targets whose labels the data cannot tell apart. False: the blocks keep their labels",
    scope="several",
)
GUARD = Option(
    "guard", "float", 0.5,
    "switch a target's screen off for the scan (exact MH for its moves) when its mode "
    "explains fewer than 10 points, or from mid burn-in on when its second stage accepted less "
    "than this fraction of the moves that passed the screen in the first half of burn-in "
    "(0: never)",
    range="unit", metavar="G",
)


def require_superposition(setup, method: str) -> None:
    """``ValueError`` unless the superposition kernels compute ``setup``'s likelihood: the
    screened samplers have no kernel for a measurement model of one's own."""
    meas = setup.model.measurement
    if not indexable(meas):
        raise ValueError(
            f"method={method!r} runs on the superposition kernels (uniform clutter, clutter "
            f"maps or intensities, K targets), which do not compute {type(meas).__name__}: "
            "track it with "
            "method='standard' (index=False), 'subsampled' (variant='paper'), 'laplace' or "
            "'bootstrap'"
        )


class SuperpositionStepper(ChainStepper):
    """The standard sampler (``delayed=False``), exact delayed acceptance (``delayed``) or the fast
    sampler (``subsample``: the screen with subsampled second stages) on the superposition kernels,
    one target as ``K = 1``; options ``proposal_cov``, ``index``, ``moves`` and the screen's and
    subsampling's. A scan's :class:`~smcmc.kernels.likelihoods.targets.Targets` record (the index's
    cut-offs depend on the scan) is built in the step."""

    def __init__(self, setup, n_iter: int, n_burn: int, opts: dict, delayed: bool,
                 subsample: bool = False) -> None:
        moves = target_moves(setup.n_targets, opts["moves"], opts.get("draw", "prior"),
                             opts["exchange"])
        chain = chain_settings(n_iter, n_burn, opts, moves)
        meas = setup.model.measurement
        index, guard = opts["index"], opts.get("guard")
        cfg = None
        if subsample:
            delayed = True
            cfg = SubConfig(opts["delta"], opts["gamma"], opts["p"], opts["first_batch"],
                            opts["strata"], opts["audit"], opts["guard"])

        def kernel(prev, scan, motion, rng):
            zx, zy = scan.zx, scan.zy
            rec = targets_record(meas, zx, zy, index)
            if cfg is not None:
                return multi_subsampled_scan(prev, zx, zy, motion, chain, rec, cfg, rng)
            if delayed:
                return multi_delayed_scan(prev, zx, zy, motion, chain, rec, guard, rng)
            return multi_standard_scan(prev, zx, zy, motion, chain, rec, rng)

        super().__init__(setup, n_iter, n_burn, kernel)
        self.moves, self.delayed, self.cfg = moves, delayed, cfg
        #: The rows that propose (the exchange's row switches a step on, it proposes nothing).
        self.n_proposals = int(np.count_nonzero(moves[:, 0] != MOVE_EXCHANGE))
        #: Whether the chain exchanges labels (``diagnostics["exchanges"]`` counts them).
        self.exchanges = self.n_proposals < len(moves)

    def summarise(self, outs, n_points) -> dict:
        n_iter, moves = self.n_iter, self.moves
        particles, est, covs, c = self.chain_outputs(outs)
        out = {
            "estimates": est,
            "covariances": covs,
            "particles": particles,
            "evaluations": int(c["evaluations"].sum()),
            "acceptance": acceptance_by_kind(c["accepted"], moves, n_iter, c.get("skipped")),
        }
        if self.delayed:
            # The paper's D: the exact ratios' terms per move over M_k, scans without points
            # out.
            m = n_points
            busy = m > 0
            per_move = c["corrected"][busy] / (n_iter * self.n_proposals * m[busy])
            out["subsample_fraction"] = float(per_move.mean()) if busy.any() else float("nan")
            screened = c["screened"].sum()
            guarded = c["guarded"]  # (T, K): 0, or why the target's screen was off
            out["diagnostics"] = {
                "screen_pass_fraction": float(
                    screened / (n_iter * len(outs) * self.n_proposals)),
                "stage2_acceptance": float(c["screen_accepted"].sum() / max(screened, 1)),
                "guard": {
                    "bimodal": int(np.count_nonzero(guarded == GUARD_BIMODAL)),
                    "few_target_points": int(np.count_nonzero(guarded == GUARD_FEW_POINTS)),
                    "second_stage_acceptance": int(np.count_nonzero(guarded == GUARD_STAGE2)),
                    "target_scans": int(guarded.size),
                },
            }
            if self.cfg is not None:
                out["diagnostics"].update(_subsample_summary(c, screened, self.cfg.audit))
        if self.exchanges:
            out.setdefault("diagnostics", {})["exchanges"] = int(c["exchanged"].sum())
        return out

    def scan_diagnostics(self, out, m: int) -> dict:
        res = out.counters
        diag = {
            "acceptance": acceptance_by_kind(
                np.asarray(res.accepted)[None], self.moves, self.n_iter,
                np.asarray(res.skipped)[None] if hasattr(res, "skipped") else None,
            ),
            "evaluations": int(res.evaluations),
        }
        if self.exchanges:
            diag["exchanges"] = int(res.exchanged)
        if self.delayed:
            diag["subsample_fraction"] = (
                float(res.corrected / (self.n_iter * self.n_proposals * m)) if m > 0
                else float("nan")
            )
        return diag


def _subsample_summary(c: dict, screened: int, audit: bool) -> dict:
    """The subsampled second stages of a run (:class:`~smcmc.kernels.scans.fast.
    MultiSubsampledScan`'s counters summed over the scans)."""
    n_sub = int(c["subsampled"].sum())
    scans = max(len(c["exact_points"]), 1)
    out = {
        "subsampled_fraction": float(n_sub / max(screened, 1)),
        "mean_drawn": float(c["drawn"].sum() / max(n_sub, 1)),
        "mean_exact_stratum": float(c["exact_points"].sum() / scans),
        "mean_sampled_population": float(c["sampled_points"].sum() / scans),
        "refreshes": int(c["refreshes"].sum()),
    }
    if audit:
        disagree = int(c["disagreements"].sum())
        out["audit"] = {
            "decisions": n_sub,
            "disagreements": disagree,
            "disagreement_fraction": float(disagree / max(n_sub, 1)),
        }
    return out


"""Pieces shared by the MCMC runners: the outer loop of Algorithm 1, sample moments,
acceptance rates, subsample and audit summaries, and the refinement proposal's option."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from smcmc import seeds
from smcmc.kernels.moves import Chain, default_moves
from smcmc.models import STATE_DIM
from smcmc.options import Option
from smcmc.problem import Problem, initial_particles, target_blocks

#: Default refinement random-walk covariance, ``Sigma_q = 0.01 I`` (paper, Section "Parameters").
DEFAULT_PROPOSAL_VAR = 0.01

PROPOSAL_COV = Option(
    "proposal_cov", "cov", DEFAULT_PROPOSAL_VAR,
    "refinement random-walk covariance Sigma_q: a variance V (Sigma_q = V I) or a 4x4 matrix "
    "(paper, Section 'Parameters')",
    flag="--proposal-var", metavar="V",
    cli_help="refinement random-walk variance, Sigma_q = V I",
)


def _sample_moments(kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of samples ``(n, 4)``; of ``(n, K, 4)``, per target ``(K, 4)`` and
    ``(K, 4, 4)``."""
    if kept.ndim == 3:
        moments = [_sample_moments(kept[:, t]) for t in range(kept.shape[1])]
        return np.stack([m for m, _ in moments]), np.stack([c for _, c in moments])
    if kept.shape[0] < 2:  # one kept sample: no spread to estimate
        return kept.mean(axis=0), np.zeros((STATE_DIM, STATE_DIM))
    return kept.mean(axis=0), np.cov(kept, rowvar=False)


def _chain(problem: Problem, base, n_keep: int, scan: Callable, tick) -> tuple:
    """The outer loop of Algorithm 1, shared by the MCMC runners.

    ``scan(k, prev, motion, rng)`` runs scan ``k`` from the particles ``prev`` (the kernels'
    layout, ``(n, K, 4)``) with the interval's :class:`~smcmc.kernels.moves.Motion` and returns
    a kernel's result record (a NamedTuple with a ``kept`` field); the kept samples become the
    next scan's particles. The public ones are ``(n, 4)`` for one target (a view of the
    kernels' ``(n, 1, 4)``) and ``(n, K, 4)`` for ``K``. Returns the particles, the estimates,
    the covariances (per target for ``K``) and a dict of every other field stacked over the
    scans (``(T, ...)`` arrays), by field name.
    """
    t = problem.n_steps
    blocks = () if problem.prior_mean.ndim == 1 else (problem.n_targets,)
    particles = np.empty((t, n_keep, *blocks, STATE_DIM))
    est = np.empty((t, *blocks, STATE_DIM))
    covs = np.empty((t, *blocks, STATE_DIM, STATE_DIM))
    outs = []
    prev = target_blocks(initial_particles(problem, base, n_keep))
    for k in range(t):
        res = scan(k, prev, problem.motion_matrices(k), seeds.generator(base, seeds.SCAN, k))
        prev = res.kept
        particles[k] = kept = prev.reshape(n_keep, *blocks, STATE_DIM)
        est[k], covs[k] = _sample_moments(kept)
        outs.append(res)
        tick(k + 1)
    names = [f for f in outs[0]._fields if f != "kept"]
    counters = {f: np.stack([np.asarray(getattr(o, f)) for o in outs]) for f in names}
    return particles, est, covs, counters


def chain_settings(n_iter: int, n_burn: int, opts: dict, moves: np.ndarray | None = None) -> Chain:
    """The kernels' :class:`~smcmc.kernels.moves.Chain` record: ``N``, ``N_burn``,
    ``chol(Sigma_q)`` of the refinement proposal (option ``proposal_cov``) and the move list,
    by default Algorithm 1's for one target (a joint draw, then a refinement)."""
    moves = default_moves(1) if moves is None else moves
    return Chain(n_iter, n_burn, np.linalg.cholesky(opts["proposal_cov"]), moves)


def _acceptance(accepted: np.ndarray, n_iter: int) -> dict[str, float]:
    """Acceptance rate per move type from the ``(T, 2)`` accepted counts."""
    rate = accepted.sum(axis=0) / float(n_iter * accepted.shape[0])
    return {"joint": float(rate[0]), "refine": float(rate[1])}


def subsample_diagnostics(
    sizes: np.ndarray, looks: np.ndarray, n_points: np.ndarray, n_burn: int
) -> dict[str, Any]:
    """Summaries of ``S`` and of the looks per decision, by move type and phase.

    ``S / M_k`` is summarised rather than ``S`` so that scans of different sizes are comparable;
    scans with no points are left out.
    """
    keep = n_points > 0
    frac = sizes[keep] / n_points[keep, None, None]
    out: dict[str, Any] = {}
    for move, name in enumerate(("joint", "refine")):
        for phase, sl in (("burn_in", slice(0, n_burn)), ("after", slice(n_burn, None))):
            f = frac[:, sl, move]
            key = f"{name}_{phase}"
            if f.size == 0:
                continue
            out[f"mean_fraction_{key}"] = float(f.mean())
            q = np.quantile(f, [0.1, 0.5, 0.9])
            out[f"quantiles_fraction_{key}"] = {"q10": q[0], "q50": q[1], "q90": q[2]}
        lk_ = looks[keep][:, :, move]
        if lk_.size:
            out[f"mean_looks_{name}"] = float(lk_.mean())
            out[f"exact_fraction_{name}"] = float(np.mean(frac[:, :, move] >= 1.0))
    return out


def _audit_summary(disagree: np.ndarray, decisions: int) -> dict[str, Any]:
    return {
        "decisions": decisions,
        "disagreements": {"joint": int(disagree[0]), "refine": int(disagree[1])},
        "disagreement_fraction": float(disagree.sum() / max(decisions, 1)),
    }

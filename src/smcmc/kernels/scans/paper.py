"""One scan of sequential MCMC: standard (paper, Algorithm 1) and subsampled (Algorithm 2).

States are arrays of target blocks: particles ``(N, K, 4)``, a state ``(K, 4)``, and the moves
of an iteration are the rows of ``chain.moves`` (:class:`~smcmc.kernels.chain.moves.Chain`). The
measurement interface (:mod:`smcmc.kernels.likelihoods.measurement`) scores one target's position,
so the likelihood sees block 0, at ``H x_0`` (``K = 1``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.moves import (
    Chain,
    Motion,
    accept,
    block_position,
    joint_draw,
    keep,
    new_walk,
    position,
    predict,
    propose,
)
from smcmc.kernels.likelihoods.measurement import loglik_sum
from smcmc.kernels.subsampling.subsample import (
    GEN,
    Decision,
    Stopping,
    decide,
    exact_gap,
    expansion_gradients,
    range_bound,
    subsample_work,
)


class PaperConfig(NamedTuple):
    """Settings of :func:`subsampled_scan` (validated by :mod:`smcmc.filters`).

    Attributes
    ----------
    hess_bound : float
        ``Y``, the sup of the per-point Hessian's spectral norm (Taylor range bound).
    span : float
        Width of the data-free interval of every term (``inf`` without clutter).
    delta, gamma, p : float
        The stopping rule's constants (:class:`~smcmc.kernels.subsampling.subsample.Stopping`).
    bound_mode : int
        :data:`~smcmc.kernels.subsampling.subsample.BOUND_TAYLOR`, ``BOUND_DATA_FREE`` or
        ``BOUND_TIGHTER`` (:func:`~smcmc.kernels.subsampling.subsample.range_bound`).
    cache : bool
        Reuse the current state's terms.
    audit : bool
        Count the decisions that differ from exact MH on the full data.
    """

    hess_bound: float
    span: float
    delta: float
    gamma: float
    p: float
    bound_mode: int
    cache: bool
    audit: bool


class StandardScan(NamedTuple):
    """What :func:`standard_scan` returns for one scan.

    Attributes
    ----------
    kept : (N - N_burn, K, 4) float64
        The kept samples of ``x_k``.
    accepted : (n_moves,) int64
        Accepted proposals of every row of the move list (joint draws and refinements).
    evaluations : int
        Terms ``l_i`` evaluated.
    """

    kept: np.ndarray
    accepted: np.ndarray
    evaluations: int


class SubsampledScan(NamedTuple):
    """What :func:`subsampled_scan` returns for one scan.

    Attributes
    ----------
    kept : (N - N_burn, K, 4) float64
        Kept samples.
    accepted : (n_moves,) int64
        Accepted proposals of every row of the move list.
    sizes : (N, n_moves) int64
        ``S`` of every move (joint draws and refinements).
    looks : (N, n_moves) int64
        Batches looked at per decision.
    evaluations : int
        Terms ``l_i`` computed (cache hits excluded).
    gradient_evaluations : int
        Per-point gradients computed for the proxies (``M`` per update).
    disagreements : (n_moves,) int64
        Decisions that differ from exact MH on the full data (``audit`` only; the audit's own
        full-data terms are not counted in ``evaluations``).
    """

    kept: np.ndarray
    accepted: np.ndarray
    sizes: np.ndarray
    looks: np.ndarray
    evaluations: int
    gradient_evaluations: int
    disagreements: np.ndarray


@njit(cache=True)
def standard_scan(
    prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, chain: Chain, rec, rng,
):
    """Run the ``N = n_iter`` MH iterations of one scan on the full data.

    Parameters
    ----------
    prev : (N_p, K, 4) particles of ``x_{k-1}`` (unweighted).
    zx, zy : (M_k,) coordinates of the scan's points.
    motion : :class:`~smcmc.kernels.chain.moves.Motion`, the transition of this interval.
    chain : :class:`~smcmc.kernels.chain.moves.Chain`: ``N``, ``N_burn`` (``N - N_burn`` samples
        are kept), the refinement's ``chol(Sigma_q)`` and the move list.
    rec : the scan's measurement-model record (:mod:`smcmc.kernels.likelihoods.measurement`).
    rng : numpy ``Generator``.

    Returns
    -------
    StandardScan

    Notes
    -----
    The chain starts from a joint draw taken as accepted. The current state's log-likelihood is
    cached, so each MH move evaluates exactly ``M_k`` terms: ``M_k (n_moves N + 1)`` per scan.
    """
    n_iter, n_burn, chol_prop, moves = chain.n_iter, chain.n_burn, chain.chol_prop, chain.moves
    h = motion.h
    m = zx.shape[0]
    kept = np.empty((n_iter - n_burn, prev.shape[1], 4))
    accepted = np.zeros(moves.shape[0], dtype=np.int64)
    walk = new_walk(prev.shape[1])
    x, xs = walk.x, walk.xs
    joint_draw(prev, motion, rng, walk.xprev, x, walk.work)
    p0, p1 = block_position(h, x, 0)
    cur = loglik_sum(rec, zx, zy, p0, p1)
    evaluations = m
    for it in range(n_iter):
        for mv in range(moves.shape[0]):
            kind = moves[mv, 0]
            threshold = propose(kind, moves[mv, 1], prev, motion, chol_prop, walk, rng)
            p0, p1 = block_position(h, xs, 0)
            prop = loglik_sum(rec, zx, zy, p0, p1)
            evaluations += m
            if prop - cur > threshold:
                accept(kind, walk)
                cur = prop
                accepted[mv] += 1
        if it >= n_burn:
            keep(kept, it - n_burn, x)
    return StandardScan(kept, accepted, evaluations)


@njit(cache=True)
def subsampled_scan(
    prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, chain: Chain, rec,
    cfg: PaperConfig, rng,
):
    """Run the ``N = n_iter`` iterations of one scan with adaptive subsampling (Algorithm 2).

    Both the joint draw and the refinement decide through :func:`subsample.decide` with
    ``psi_1`` and ``psi_2`` of Algorithm 2. The proxies' expansion point ``x+`` is set twice
    (paper, Section "Implementation Considerations"): to the predicted mean ``A mean(prev)`` at
    the start of the scan, and to the chain's state once burn-in is over.

    Parameters
    ----------
    prev, zx, zy, motion, chain, rec, rng :
        as :func:`standard_scan`.
    cfg : :class:`PaperConfig`.

    Returns
    -------
    SubsampledScan
    """
    hess_bound, span, bound_mode = cfg.hess_bound, cfg.span, cfg.bound_mode
    delta, gamma, p, use_cache, audit = cfg.delta, cfg.gamma, cfg.p, cfg.cache, cfg.audit
    n_iter, n_burn, chol_prop, moves = chain.n_iter, chain.n_burn, chain.chol_prop, chain.moves
    h = motion.h
    n_moves = moves.shape[0]
    m = zx.shape[0]
    kept = np.empty((n_iter - n_burn, prev.shape[1], 4))
    accepted = np.zeros(n_moves, dtype=np.int64)
    sizes = np.zeros((n_iter, n_moves), dtype=np.int64)
    looks = np.zeros((n_iter, n_moves), dtype=np.int64)
    disagreements = np.zeros(n_moves, dtype=np.int64)
    evaluations = 0
    gradient_evaluations = 0
    ws = subsample_work(m)
    perm, cache_val, cache_gen, prop_buf = ws.perm, ws.cache_val, ws.cache_gen, ws.prop_buf
    rule = Stopping(delta, gamma, p)
    gx = np.empty(m)
    gy = np.empty(m)
    gstat = np.zeros(4)
    walk = new_walk(prev.shape[1])
    x, xs = walk.x, walk.xs
    pred = np.empty(4)

    predict(motion.a, (prev.sum(axis=0) / prev.shape[0])[0], pred)
    e0, e1 = position(h, pred)
    expansion_gradients(rec, zx, zy, e0, e1, gx, gy, gstat)
    gradient_evaluations += m
    joint_draw(prev, motion, rng, walk.xprev, x, walk.work)
    for it in range(n_iter):
        if it == n_burn and n_burn > 0:
            e0, e1 = block_position(h, x, 0)
            expansion_gradients(rec, zx, zy, e0, e1, gx, gy, gstat)
            gradient_evaluations += m
        for move in range(n_moves):
            kind = moves[move, 0]
            threshold = propose(kind, moves[move, 1], prev, motion, chol_prop, walk, rng)
            if m == 0:
                # No data: the likelihood ratio is 1 and the decision is the prior's.
                acc = threshold < 0.0
            else:
                x0, x1 = block_position(h, x, 0)
                xs0, xs1 = block_position(h, xs, 0)
                psi = threshold / m
                r_bound = range_bound(bound_mode, hess_bound, span, (x0, x1), (xs0, xs1),
                                      (e0, e1), (gstat[2], gstat[3]))
                proxy_mean = (gstat[0] * (xs0 - x0) + gstat[1] * (xs1 - x1)) / m
                q = Decision(x0, x1, xs0, xs1, psi, r_bound, proxy_mean)
                verdict = decide(rec, zx, zy, gx, gy, q, rule, ws, use_cache, rng)
                acc, s, w, ev = verdict.accept, verdict.size, verdict.looks, verdict.evaluations
                sizes[it, move] = s
                looks[it, move] = w
                evaluations += ev
                if audit and (exact_gap(rec, zx, zy, x0, x1, xs0, xs1, psi) > 0.0) != acc:
                    disagreements[move] += 1
                if acc and use_cache:
                    # The proposal's terms just computed are the new state's: keep them.
                    ws.cursor[GEN] += 1
                    gen = ws.cursor[GEN]
                    for t in range(s):
                        cache_val[perm[t]] = prop_buf[t]
                        cache_gen[perm[t]] = gen
            if acc:
                accepted[move] += 1
                accept(kind, walk)
        if it >= n_burn:
            keep(kept, it - n_burn, x)
    return SubsampledScan(
        kept, accepted, sizes, looks, evaluations, gradient_evaluations, disagreements
    )

"""One scan of the bootstrap particle filter (Gordon et al. 1993), the paper's reference SMC."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.moves import Motion, affine_noise, position, predict
from smcmc.kernels.likelihoods.measurement import loglik_sum


class BootstrapScan(NamedTuple):
    """What :func:`bootstrap_scan` returns for one scan.

    Attributes
    ----------
    resampled : (N, K, 4) float64
        Equally weighted particles of ``x_k``, target blocks.
    mean : (K, 4) float64
        Weighted posterior mean before resampling.
    cov : (4K, 4K) float64
        Weighted posterior covariance of the stacked blocks before resampling.
    ess : float
        Effective sample size ``1 / sum w^2`` of the weights.
    evaluations : int
        ``N M_k`` terms.
    """

    resampled: np.ndarray
    mean: np.ndarray
    cov: np.ndarray
    ess: float
    evaluations: int


@njit(cache=True)
def bootstrap_scan(prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, rec, rng):
    """Propagate, weight by the full likelihood, estimate, and resample systematically.

    Parameters
    ----------
    prev : (N, K, 4) equally weighted particles of ``x_{k-1}``; the likelihood sees block 0
        (the measurement interface scores one target, ``K = 1``).
    zx, zy : (M_k,) the scan's points.
    motion : :class:`~smcmc.kernels.chain.moves.Motion` of the interval (``A`` and ``chol(Q)``).
    rec : the scan's measurement-model record (:mod:`smcmc.kernels.likelihoods.measurement`).
    rng : numpy ``Generator``.

    Returns
    -------
    BootstrapScan
    """
    a, chol_q, h = motion.a, motion.chol_q, motion.h
    n, n_targets = prev.shape[0], prev.shape[1]
    parts = np.empty((n, n_targets, 4))
    logw = np.empty(n)
    work = np.empty(4)
    for j in range(n):
        for t in range(n_targets):
            predict(a, prev[j, t], work)
            affine_noise(work, chol_q, rng, parts[j, t])
        p0, p1 = position(h, parts[j, 0])
        logw[j] = loglik_sum(rec, zx, zy, p0, p1)
    w = np.exp(logw - np.max(logw))
    w /= np.sum(w)
    mean = np.zeros((n_targets, 4))
    for j in range(n):
        mean += w[j] * parts[j]
    dim = 4 * n_targets
    cov = np.zeros((dim, dim))
    flat = mean.reshape(dim)
    for j in range(n):
        d = parts[j].reshape(dim) - flat
        cov += w[j] * np.outer(d, d)
    ess = 1.0 / np.sum(w * w)
    resampled = np.empty((n, n_targets, 4))
    u = rng.random() / n
    cum = w[0]
    src = 0
    for j in range(n):
        target = u + j / n
        while cum < target and src < n - 1:
            src += 1
            cum += w[src]
        resampled[j] = parts[src]
    return BootstrapScan(resampled, mean, cov, ess, n * zx.shape[0])

"""One scan of standard sequential MCMC (paper, Algorithm 1)."""

from __future__ import annotations

import numpy as np
from numba import njit

from smcmc.kernels.likelihood import loglik_sum
from smcmc.kernels.moves import affine_noise, joint_draw, predict, refine_threshold


@njit(cache=True)
def standard_scan(
    prev: np.ndarray,
    zx: np.ndarray,
    zy: np.ndarray,
    a: np.ndarray,
    chol_q: np.ndarray,
    q_prec: np.ndarray,
    chol_prop: np.ndarray,
    n_iter: int,
    n_burn: int,
    theta: np.ndarray,
    rng,
):
    """Run the ``N = n_iter`` MH iterations of one scan on the full data.

    Parameters
    ----------
    prev : (N_p, 4) particles of ``x_{k-1}`` (unweighted).
    zx, zy : (M_k,) coordinates of the scan's points.
    a, chol_q, q_prec : ``A``, ``chol(Q)`` and ``Q^{-1}`` of this interval.
    chol_prop : ``chol(Sigma_q)`` of the refinement random walk.
    n_iter, n_burn : ``N`` and ``N_burn``; ``N - N_burn`` samples are kept.
    theta : likelihood constants (:mod:`smcmc.kernels.likelihood`).
    rng : numpy ``Generator``.

    Returns
    -------
    kept : (N - N_burn, 4) the kept samples of ``x_k``.
    accepted : (2,) accepted joint draws and refinements.
    evaluations : number of terms ``l_i`` evaluated.

    Notes
    -----
    The chain starts from a joint draw taken as accepted. The current state's log-likelihood is
    cached, so each MH move evaluates exactly ``M_k`` terms: ``M_k (2N + 1)`` per scan.
    """
    m = zx.shape[0]
    kept = np.empty((n_iter - n_burn, 4))
    accepted = np.zeros(2, dtype=np.int64)
    xprev = np.empty(4)
    x = np.empty(4)
    xprev_s = np.empty(4)
    xs = np.empty(4)
    pred = np.empty(4)
    work = np.empty(4)
    joint_draw(prev, a, chol_q, rng, xprev, x, work)
    cur = loglik_sum(zx, zy, x[0], x[1], theta)
    evaluations = m
    for it in range(n_iter):
        joint_draw(prev, a, chol_q, rng, xprev_s, xs, work)
        prop = loglik_sum(zx, zy, xs[0], xs[1], theta)
        evaluations += m
        if prop - cur > np.log(rng.random()):
            xprev[:] = xprev_s
            x[:] = xs
            cur = prop
            accepted[0] += 1
        predict(a, xprev, pred)
        affine_noise(x, chol_prop, rng, xs)
        threshold = refine_threshold(x, xs, pred, q_prec, np.log(rng.random()))
        prop = loglik_sum(zx, zy, xs[0], xs[1], theta)
        evaluations += m
        if prop - cur > threshold:
            x[:] = xs
            cur = prop
            accepted[1] += 1
        if it >= n_burn:
            kept[it - n_burn] = x
    return kept, accepted, evaluations

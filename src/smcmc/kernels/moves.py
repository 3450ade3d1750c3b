"""Proposal and prior pieces shared by the sequential MCMC kernels (paper, Algorithm 1).

Joint draw: ``q_1`` picks a stored particle ``x_{k-1}`` uniformly and draws ``x_k`` from the
transition, an independence proposal from the predictive, so that prior and proposal cancel and
``psi_1 = log(u) / M_k``. Refinement: ``q_2 = N(x_k, Sigma_q)``, symmetric, so
``psi_2 = (log u + log p(x | x_{k-1}) - log p(x* | x_{k-1})) / M_k``.
The kernels work with ``M_k psi`` (no division, and defined for ``M_k = 0``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(inline="always")
def affine_noise(mean: np.ndarray, chol: np.ndarray, rng, out: np.ndarray) -> None:
    """``out = mean + chol @ eps`` with ``eps ~ N(0, I_4)`` drawn from ``rng``."""
    e0 = rng.standard_normal()
    e1 = rng.standard_normal()
    e2 = rng.standard_normal()
    e3 = rng.standard_normal()
    for r in range(4):
        out[r] = mean[r] + chol[r, 0] * e0 + chol[r, 1] * e1 + chol[r, 2] * e2 + chol[r, 3] * e3


@njit(inline="always")
def predict(a: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out = A x``."""
    for r in range(4):
        out[r] = a[r, 0] * x[0] + a[r, 1] * x[1] + a[r, 2] * x[2] + a[r, 3] * x[3]


@njit(inline="always")
def half_mahalanobis(x: np.ndarray, mean: np.ndarray, prec: np.ndarray) -> float:
    """``(x - mean)^T P (x - mean) / 2``: minus the log Gaussian density up to a constant."""
    s = 0.0
    for r in range(4):
        dr = x[r] - mean[r]
        for c in range(4):
            s += dr * prec[r, c] * (x[c] - mean[c])
    return 0.5 * s


@njit(inline="always")
def joint_draw(
    prev: np.ndarray,
    a: np.ndarray,
    chol_q: np.ndarray,
    rng,
    xprev_out: np.ndarray,
    x_out: np.ndarray,
    work: np.ndarray,
) -> None:
    """Draw ``(x_k*, x_{k-1}*)`` from ``q_1``: a uniform stored particle, then the transition."""
    j = rng.integers(0, prev.shape[0])
    for r in range(4):
        xprev_out[r] = prev[j, r]
    predict(a, xprev_out, work)
    affine_noise(work, chol_q, rng, x_out)


@njit(inline="always")
def refine_threshold(
    x: np.ndarray, xstar: np.ndarray, pred: np.ndarray, q_prec: np.ndarray, log_u: float
) -> float:
    """``M_k psi_2 = log u + log p(x | x_{k-1}) - log p(x* | x_{k-1})``, ``pred = A x_{k-1}``."""
    return log_u - half_mahalanobis(x, pred, q_prec) + half_mahalanobis(xstar, pred, q_prec)


@njit(inline="always")
def propose(
    move: int, prev: np.ndarray, a: np.ndarray, chol_q: np.ndarray, chol_prop: np.ndarray,
    q_prec: np.ndarray, x: np.ndarray, xprev: np.ndarray, rng, xprev_s: np.ndarray,
    xs: np.ndarray, pred: np.ndarray, work: np.ndarray,
) -> float:
    """Draw move ``move``'s proposal into ``xs`` (0: joint draw, also ``xprev_s``; 1:
    refinement of ``x``) and return its threshold ``M_k psi``."""
    if move == 0:
        joint_draw(prev, a, chol_q, rng, xprev_s, xs, work)
        return np.log(rng.random())
    predict(a, xprev, pred)
    affine_noise(x, chol_prop, rng, xs)
    return refine_threshold(x, xs, pred, q_prec, np.log(rng.random()))

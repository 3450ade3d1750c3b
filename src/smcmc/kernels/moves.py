"""Proposal and prior pieces shared by the sequential MCMC kernels (paper, Algorithm 1).

Joint draw: ``q_1`` picks a stored particle ``x_{k-1}`` uniformly and draws ``x_k`` from the
transition, an independence proposal from the predictive, so that prior and proposal cancel and
``psi_1 = log(u) / M_k``. Refinement: ``q_2 = N(x_k, Sigma_q)``, symmetric, so
``psi_2 = (log u + log p(x | x_{k-1}) - log p(x* | x_{k-1})) / M_k``.
The kernels work with ``M_k psi`` (no division, and defined for ``M_k = 0``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class Motion(NamedTuple):
    """The transition of one interval, ``x_k = A x_{k-1} + v``, ``v ~ N(0, Q)``, as the kernels
    use it (built by :meth:`smcmc.problem.Problem.motion_matrices`).

    Attributes
    ----------
    a : (4, 4) float64
        ``A``, the near-constant-velocity transition matrix.
    chol_q : (4, 4) float64
        ``chol(Q)``, lower triangular: draws of the joint proposal ``q_1``.
    q_prec : (4, 4) float64
        ``Q^{-1}``: the prior terms of the refinement's threshold ``psi_2``.
    """

    a: np.ndarray
    chol_q: np.ndarray
    q_prec: np.ndarray


class Chain(NamedTuple):
    """The MH chain of one scan (paper, Algorithm 1): its length and refinement proposal.

    Attributes
    ----------
    n_iter : int
        ``N``, the MH iterations per scan (each a joint draw and a refinement).
    n_burn : int
        ``N_burn``; the last ``N - N_burn`` states are kept.
    chol_prop : (4, 4) float64
        ``chol(Sigma_q)`` of the refinement random walk ``q_2``.
    """

    n_iter: int
    n_burn: int
    chol_prop: np.ndarray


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
    prev: np.ndarray, motion: Motion, rng, xprev_out: np.ndarray, x_out: np.ndarray,
    work: np.ndarray,
) -> None:
    """Draw ``(x_k*, x_{k-1}*)`` from ``q_1``: a uniform stored particle, then the transition."""
    j = rng.integers(0, prev.shape[0])
    for r in range(4):
        xprev_out[r] = prev[j, r]
    predict(motion.a, xprev_out, work)
    affine_noise(work, motion.chol_q, rng, x_out)


@njit(inline="always")
def refine_threshold(
    x: np.ndarray, xstar: np.ndarray, pred: np.ndarray, q_prec: np.ndarray, log_u: float
) -> float:
    """``M_k psi_2 = log u + log p(x | x_{k-1}) - log p(x* | x_{k-1})``, ``pred = A x_{k-1}``."""
    return log_u - half_mahalanobis(x, pred, q_prec) + half_mahalanobis(xstar, pred, q_prec)


@njit(inline="always")
def propose(
    move: int, prev: np.ndarray, motion: Motion, chol_prop: np.ndarray, x: np.ndarray,
    xprev: np.ndarray, rng, xprev_s: np.ndarray, xs: np.ndarray, pred: np.ndarray,
    work: np.ndarray,
) -> float:
    """Draw move ``move``'s proposal into ``xs`` (0: joint draw, also ``xprev_s``; 1:
    refinement of ``x``) and return its threshold ``M_k psi``."""
    if move == 0:
        joint_draw(prev, motion, rng, xprev_s, xs, work)
        return np.log(rng.random())
    predict(motion.a, xprev, pred)
    affine_noise(x, chol_prop, rng, xs)
    return refine_threshold(x, xs, pred, motion.q_prec, np.log(rng.random()))


@njit(cache=True)
def start_at(
    prev: np.ndarray, motion: Motion, e0: float, e1: float, rng, xprev_out: np.ndarray,
    x_out: np.ndarray,
) -> None:
    """A chain start with position ``e``: ``(x_{k-1}, velocity)`` drawn given the position.

    Under the joint proposal ``q_1`` the stored particle ``j`` and the velocity given the
    position ``e`` have the exact law ``P(j | e) ∝ N(e; (A x_j)_pos, Q_pp)`` and
    ``v | j, e ~ N(m_v - L_vv^{-1} L_vp (e - m_pos), L_vv^{-1})`` with ``m = A x_j`` and
    ``L = Q^{-1}``. A start with a random particle instead keeps an ancestor whose prediction
    misses ``e`` by the predictive's spread, and with a sharp posterior the joint draws that
    would replace it are almost never accepted, so the velocity stays biased all scan.
    """
    a, chol_q, q_prec = motion.a, motion.chol_q, motion.q_prec
    n = prev.shape[0]
    q00 = chol_q[0, 0] ** 2 + chol_q[0, 1] ** 2 + chol_q[0, 2] ** 2 + chol_q[0, 3] ** 2
    q01 = (chol_q[0, 0] * chol_q[1, 0] + chol_q[0, 1] * chol_q[1, 1]
           + chol_q[0, 2] * chol_q[1, 2] + chol_q[0, 3] * chol_q[1, 3])
    q11 = chol_q[1, 0] ** 2 + chol_q[1, 1] ** 2 + chol_q[1, 2] ** 2 + chol_q[1, 3] ** 2
    det = q00 * q11 - q01 * q01
    i00, i01, i11 = q11 / det, -q01 / det, q00 / det
    logw = np.empty(n)
    m = np.empty(4)
    top = -np.inf
    for j in range(n):
        predict(a, prev[j], m)
        d0, d1 = e0 - m[0], e1 - m[1]
        logw[j] = -0.5 * (i00 * d0 * d0 + 2.0 * i01 * d0 * d1 + i11 * d1 * d1)
        top = max(top, logw[j])
    total = 0.0
    for j in range(n):
        logw[j] = np.exp(logw[j] - top)
        total += logw[j]
    u = rng.random() * total
    pick = n - 1
    acc = 0.0
    for j in range(n):
        acc += logw[j]
        if u < acc:
            pick = j
            break
    for r in range(4):
        xprev_out[r] = prev[pick, r]
    predict(a, xprev_out, m)
    # Velocity block of the precision: v | pos ~ N(m_v - L_vv^{-1} L_vp (e - m_p), L_vv^{-1}).
    l00, l01, l11 = q_prec[2, 2], q_prec[2, 3], q_prec[3, 3]
    ldet = l00 * l11 - l01 * l01
    c00, c01, c11 = l11 / ldet, -l01 / ldet, l00 / ldet
    d0, d1 = e0 - m[0], e1 - m[1]
    b0 = q_prec[2, 0] * d0 + q_prec[2, 1] * d1
    b1 = q_prec[3, 0] * d0 + q_prec[3, 1] * d1
    mv0 = m[2] - (c00 * b0 + c01 * b1)
    mv1 = m[3] - (c01 * b0 + c11 * b1)
    s00 = np.sqrt(c00)
    s10 = c01 / s00
    s11 = np.sqrt(max(c11 - s10 * s10, 0.0))
    z0 = rng.standard_normal()
    z1 = rng.standard_normal()
    x_out[0], x_out[1] = e0, e1
    x_out[2] = mv0 + s00 * z0
    x_out[3] = mv1 + s10 * z0 + s11 * z1

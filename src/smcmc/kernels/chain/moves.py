"""Proposal and prior pieces shared by the sequential MCMC kernels (paper, Algorithm 1).

Joint draw: ``q_1`` picks a stored particle ``x_{k-1}`` uniformly and draws ``x_k`` from the
transition, an independence proposal from the predictive, so that prior and proposal cancel and
``psi_1 = log(u) / M_k``. Refinement: ``q_2 = N(x_k, Sigma_q)``, symmetric, so
``psi_2 = (log u + log p(x | x_{k-1}) - log p(x* | x_{k-1})) / M_k``.
The kernels work with ``M_k psi`` (no division, and defined for ``M_k = 0``).

States are arrays of target blocks, ready for several targets: particles ``(N, K, 4)``, a
state ``(K, 4)``, each block ``[x, y, v_x, v_y]`` seen at ``H x_t`` (:func:`position`). The
moves of one iteration are data, the rows ``(kind, block)`` of :attr:`Chain.moves`: a joint draw
of all blocks, or a refinement of one block; the multi-target kernels add the per-target joint
draws of Septier et al. 2009 (:mod:`smcmc.kernels.scans.standard`). For ``K = 1`` the default list
is Algorithm 1's (joint, refine).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class Motion(NamedTuple):
    """The transition of one interval, ``x_k = A x_{k-1} + v``, ``v ~ N(0, Q)``, as the kernels
    use it (built by :meth:`smcmc.tracking.problem.Problem.motion_matrices`).

    Attributes
    ----------
    a : (4, 4) float64
        ``A``, the near-constant-velocity transition matrix.
    chol_q : (4, 4) float64
        ``chol(Q)``, lower triangular: draws of the joint proposal ``q_1``.
    q_prec : (4, 4) float64
        ``Q^{-1}``: the prior terms of the refinement's threshold ``psi_2``.
    h : (2, 4) float64
        ``H``, the observation matrix: a target block ``x_t`` is seen at ``H x_t``
        (:func:`position`). The kernels read positions through it, never by index.

    Every target block follows the same transition, independently of the others.
    """

    a: np.ndarray
    chol_q: np.ndarray
    q_prec: np.ndarray
    h: np.ndarray


class Chain(NamedTuple):
    """The MH chain of one scan (paper, Algorithm 1): its length and refinement proposal.

    Attributes
    ----------
    n_iter : int
        ``N``, the MH iterations per scan (each a joint draw and a refinement).
    n_burn : int
        ``N_burn``; the last ``N - N_burn`` states are kept.
    chol_prop : (4, 4) float64
        ``chol(Sigma_q)`` of the refinement random walk ``q_2`` (of one block).
    moves : (n_moves, 2) int64
        The moves of one iteration, in order, one row ``(kind, block)`` each
        (:data:`MOVE_JOINT` with :data:`ALL_BLOCKS`, or :data:`MOVE_REFINE` with a block index):
        a new kind of move for one target is a new row, not a new code path. The kernels'
        per-move counters have one column per row. :func:`default_moves` gives Algorithm 1's.
    """

    n_iter: int
    n_burn: int
    chol_prop: np.ndarray
    moves: np.ndarray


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
def position(h: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """``H x`` of one target block ``x`` (4,): the position the likelihood sees.

    Written as dot products so that any observation matrix works; with ``H = [I 0]`` it gives
    the bits of ``(x[0], x[1])`` for a finite state (``1 x + 0 y = x``).
    """
    return (
        h[0, 0] * x[0] + h[0, 1] * x[1] + h[0, 2] * x[2] + h[0, 3] * x[3],
        h[1, 0] * x[0] + h[1, 1] * x[1] + h[1, 2] * x[2] + h[1, 3] * x[3],
    )


@njit(inline="always")
def block_position(h: np.ndarray, x: np.ndarray, t: int) -> tuple[float, float]:
    """:func:`position` of block ``t`` of a state ``x`` (K, 4), read in place: the per-move
    paths index the blocks rather than take views of them, whose reference counting cost 2 to
    7 % of the standard sampler's time at 2500 and 500 points (measured)."""
    return (
        h[0, 0] * x[t, 0] + h[0, 1] * x[t, 1] + h[0, 2] * x[t, 2] + h[0, 3] * x[t, 3],
        h[1, 0] * x[t, 0] + h[1, 1] * x[t, 1] + h[1, 2] * x[t, 2] + h[1, 3] * x[t, 3],
    )


@njit(inline="always")
def predict_block(a: np.ndarray, x: np.ndarray, t: int, out: np.ndarray) -> None:
    """``out = A x_t`` for block ``t`` of ``x`` (K, 4): :func:`predict`, indexed in place."""
    for r in range(4):
        out[r] = a[r, 0] * x[t, 0] + a[r, 1] * x[t, 1] + a[r, 2] * x[t, 2] + a[r, 3] * x[t, 3]


@njit(inline="always")
def noise_into_block(mean: np.ndarray, chol: np.ndarray, rng, out: np.ndarray, t: int) -> None:
    """Block ``t`` of ``out`` (K, 4) receives ``mean + chol @ eps``: :func:`affine_noise`,
    written in place."""
    e0 = rng.standard_normal()
    e1 = rng.standard_normal()
    e2 = rng.standard_normal()
    e3 = rng.standard_normal()
    for r in range(4):
        out[t, r] = (
            mean[r] + chol[r, 0] * e0 + chol[r, 1] * e1 + chol[r, 2] * e2 + chol[r, 3] * e3
        )


@njit(inline="always")
def joint_draw(
    prev: np.ndarray, motion: Motion, rng, xprev_out: np.ndarray, x_out: np.ndarray,
    work: np.ndarray,
) -> None:
    """Draw ``(x_k*, x_{k-1}*)`` from ``q_1`` for all target blocks at once: a uniform stored
    particle ``prev[j]`` (K, 4), then the transition of every block."""
    j = rng.integers(0, prev.shape[0])
    for t in range(prev.shape[1]):
        for r in range(4):
            xprev_out[t, r] = prev[j, t, r]
        predict_block(motion.a, xprev_out, t, work)
        noise_into_block(work, motion.chol_q, rng, x_out, t)


@njit(inline="always")
def refine_threshold(
    x: np.ndarray, xstar: np.ndarray, t: int, pred: np.ndarray, q_prec: np.ndarray,
    log_u: float,
) -> float:
    """``M_k psi_2 = log u + log p(x_t | x_{k-1}) - log p(x*_t | x_{k-1})`` for a refinement of
    block ``t`` of the states ``x``, ``x*`` (K, 4), ``pred = A x_{k-1,t}``."""
    return log_u - _half_mahalanobis_block(x, t, pred, q_prec) + _half_mahalanobis_block(
        xstar, t, pred, q_prec
    )


@njit(inline="always")
def _half_mahalanobis_block(x: np.ndarray, t: int, mean: np.ndarray, prec: np.ndarray) -> float:
    """``(x_t - mean)^T P (x_t - mean) / 2`` of block ``t`` of ``x`` (K, 4): minus the log
    Gaussian density up to a constant."""
    s = 0.0
    for r in range(4):
        dr = x[t, r] - mean[r]
        for c in range(4):
            s += dr * prec[r, c] * (x[t, c] - mean[c])
    return 0.5 * s


#: Move kinds, column 0 of a move list (:attr:`Chain.moves`): a joint draw of the blocks
#: (``q_1``), or a random-walk refinement of one block (``q_2``).
MOVE_JOINT, MOVE_REFINE = 0, 1
#: Column 1 of a joint draw's row: it draws every block.
ALL_BLOCKS = -1


def default_moves(n_targets: int = 1) -> np.ndarray:
    """The move list of Algorithm 1: a joint draw of all blocks, then a refinement of each
    block in turn; for one target ``[[MOVE_JOINT, ALL_BLOCKS], [MOVE_REFINE, 0]]``."""
    rows = [(MOVE_JOINT, ALL_BLOCKS)] + [(MOVE_REFINE, t) for t in range(n_targets)]
    return np.array(rows, dtype=np.int64)


class Walk(NamedTuple):
    """The chain's state and its proposal as target blocks, made by :func:`new_walk`.

    Attributes
    ----------
    x, xprev : (K, 4) float64
        The current state ``x_k`` and the stored particle ``x_{k-1}`` it was drawn from.
    xs, xprev_s : (K, 4) float64
        The proposal ``x_k*`` and (joint draws) its ``x_{k-1}*``.
    pred : (4,) float64
        ``A x_{k-1}`` of the refined block.
    work : (4,) float64
        Scratch.
    last : (1,) int64
        The block the last multi-target proposal wrote (-1: possibly every block):
        ``xs`` equals ``x`` elsewhere (:func:`smcmc.kernels.scans.standard.propose_move`).
    """

    x: np.ndarray
    xprev: np.ndarray
    xs: np.ndarray
    xprev_s: np.ndarray
    pred: np.ndarray
    work: np.ndarray
    last: np.ndarray


@njit(inline="always")
def new_walk(n_targets: int) -> Walk:
    """Fresh (uninitialised) buffers of a :class:`Walk` with ``n_targets`` blocks."""
    return Walk(
        np.empty((n_targets, 4)), np.empty((n_targets, 4)), np.empty((n_targets, 4)),
        np.empty((n_targets, 4)), np.empty(4), np.empty(4), np.full(1, -1, dtype=np.int64),
    )


@njit(inline="always")
def propose(
    kind: int, block: int, prev: np.ndarray, motion: Motion, chol_prop: np.ndarray, walk: Walk,
    rng,
) -> float:
    """Draw one move's proposal into ``walk.xs`` and return its threshold ``M_k psi``.

    ``kind`` :data:`MOVE_JOINT`: ``q_1`` for all blocks, also ``walk.xprev_s``, and ``psi_1 =
    log u``. :data:`MOVE_REFINE`: ``q_2`` on block ``block`` only, the others copied, and
    ``psi_2`` with that block's prior terms (the blocks move independently a priori, so the
    other blocks' terms cancel).
    """
    if kind == MOVE_JOINT:
        joint_draw(prev, motion, rng, walk.xprev_s, walk.xs, walk.work)
        return np.log(rng.random())
    x, xs, pred = walk.x, walk.xs, walk.pred
    for t in range(x.shape[0]):
        if t != block:
            for r in range(4):
                xs[t, r] = x[t, r]
    predict_block(motion.a, walk.xprev, block, pred)
    for r in range(4):
        walk.work[r] = x[block, r]
    noise_into_block(walk.work, chol_prop, rng, xs, block)
    return refine_threshold(x, xs, block, pred, motion.q_prec, np.log(rng.random()))


@njit(inline="always")
def keep(kept: np.ndarray, row: int, x: np.ndarray) -> None:
    """``kept[row] = x`` for a state ``x`` (K, 4), as plain loops: numba's generic 2-D slice
    assignment costs more per iteration than the copy itself."""
    for t in range(x.shape[0]):
        for r in range(4):
            kept[row, t, r] = x[t, r]


@njit(inline="always")
def accept(kind: int, walk: Walk) -> None:
    """Make the proposal the chain's state (and, for a joint draw, its ``x_{k-1}``)."""
    x, xs, xprev, xprev_s = walk.x, walk.xs, walk.xprev, walk.xprev_s
    for t in range(x.shape[0]):
        for r in range(4):
            x[t, r] = xs[t, r]
    if kind == MOVE_JOINT:
        for t in range(x.shape[0]):
            for r in range(4):
                xprev[t, r] = xprev_s[t, r]


@njit(cache=True)
def start_at(
    prev: np.ndarray, motion: Motion, e: np.ndarray, rng, xprev_out: np.ndarray,
    x_out: np.ndarray,
) -> None:
    """A chain start with positions ``e`` (K, 2): ``(x_{k-1}, velocities)`` drawn given them.

    Under the joint proposal ``q_1`` the stored particle ``j`` and the velocity of block ``t``
    given its position ``e_t`` have the exact law ``P(j | e) ∝ prod_t N(e_t; H A x_{j,t},
    H Q H^T)`` and ``v_t | j, e_t ~ N(m_v - L_vv^{-1} L_vp (e_t - H m), L_vv^{-1})`` with
    ``m = A x_{j,t}`` and ``L = Q^{-1}``. A start with a random particle instead keeps an
    ancestor whose prediction misses ``e`` by the predictive's spread, and with a sharp
    posterior the joint draws that would replace it are almost never accepted, so the
    velocity stays biased all scan.

    The velocity's conditional is written for ``H = [I 0]``: a block's entries 2 and 3 are what
    the position does not see.
    """
    a, chol_q, q_prec, h = motion.a, motion.chol_q, motion.q_prec, motion.h
    n, n_targets = prev.shape[0], prev.shape[1]
    # H chol(Q), so that H Q H^T = (H L)(H L)^T.
    hl = np.zeros((2, 4))
    for r in range(2):
        for c in range(4):
            hl[r, c] = (h[r, 0] * chol_q[0, c] + h[r, 1] * chol_q[1, c]
                        + h[r, 2] * chol_q[2, c] + h[r, 3] * chol_q[3, c])
    q00 = hl[0, 0] ** 2 + hl[0, 1] ** 2 + hl[0, 2] ** 2 + hl[0, 3] ** 2
    q01 = (hl[0, 0] * hl[1, 0] + hl[0, 1] * hl[1, 1]
           + hl[0, 2] * hl[1, 2] + hl[0, 3] * hl[1, 3])
    q11 = hl[1, 0] ** 2 + hl[1, 1] ** 2 + hl[1, 2] ** 2 + hl[1, 3] ** 2
    det = q00 * q11 - q01 * q01
    i00, i01, i11 = q11 / det, -q01 / det, q00 / det
    logw = np.empty(n)
    m = np.empty(4)
    top = -np.inf
    for j in range(n):
        lw = 0.0
        for t in range(n_targets):
            predict(a, prev[j, t], m)
            p0, p1 = position(h, m)
            d0, d1 = e[t, 0] - p0, e[t, 1] - p1
            lw += -0.5 * (i00 * d0 * d0 + 2.0 * i01 * d0 * d1 + i11 * d1 * d1)
        logw[j] = lw
        top = max(top, lw)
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
    # Velocity block of the precision: v | pos ~ N(m_v - L_vv^{-1} L_vp (e - m_p), L_vv^{-1}).
    l00, l01, l11 = q_prec[2, 2], q_prec[2, 3], q_prec[3, 3]
    ldet = l00 * l11 - l01 * l01
    c00, c01, c11 = l11 / ldet, -l01 / ldet, l00 / ldet
    s00 = np.sqrt(c00)
    s10 = c01 / s00
    s11 = np.sqrt(max(c11 - s10 * s10, 0.0))
    for t in range(n_targets):
        for r in range(4):
            xprev_out[t, r] = prev[pick, t, r]
        predict(a, xprev_out[t], m)
        p0, p1 = position(h, m)
        d0, d1 = e[t, 0] - p0, e[t, 1] - p1
        b0 = q_prec[2, 0] * d0 + q_prec[2, 1] * d1
        b1 = q_prec[3, 0] * d0 + q_prec[3, 1] * d1
        mv0 = m[2] - (c00 * b0 + c01 * b1)
        mv1 = m[3] - (c01 * b0 + c11 * b1)
        z0 = rng.standard_normal()
        z1 = rng.standard_normal()
        x_out[t, 0], x_out[t, 1] = e[t, 0], e[t, 1]
        x_out[t, 2] = mv0 + s00 * z0
        x_out[t, 3] = mv1 + s10 * z0 + s11 * z1


@njit(inline="always")
def predictive_position(prev: np.ndarray, motion: Motion, t: int) -> tuple:
    """Mean ``(m0, m1)`` and precision ``(v00, v01, v11)`` of the predictive of target ``t``'s
    position from its stored particles: ``N(H A mean, H (A C A^T + Q) H^T)``."""
    n = prev.shape[0]
    a, h = motion.a, motion.h
    mean = np.zeros(4)
    for j in range(n):
        for r in range(4):
            mean[r] += prev[j, t, r]
    mean /= n
    cov = np.zeros((4, 4))
    for j in range(n):
        for r in range(4):
            for c in range(4):
                cov[r, c] += (prev[j, t, r] - mean[r]) * (prev[j, t, c] - mean[c])
    cov /= max(n - 1, 1)
    q = motion.chol_q @ motion.chol_q.T
    ha = h @ a
    m = ha @ mean
    v = ha @ cov @ ha.T + h @ q @ h.T
    det = v[0, 0] * v[1, 1] - v[0, 1] * v[1, 0]
    return m[0], m[1], v[1, 1] / det, -v[0, 1] / det, v[0, 0] / det

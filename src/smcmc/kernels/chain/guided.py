r"""The guided joint draw: an independence proposal on ``(j, x_k)`` from the likelihood's local
Gaussian approximation, with a defensive share of the paper's joint draw.

**Target.** A joint draw of target ``t``'s block samples the extended-space target
:math:`\pi(j, x) \propto L(x)\, p(x \mid x^j_{k-1}) / N`, ``L`` the likelihood as a function of
the block (the other blocks held), ``j`` the stored particle.

**Proposal.** The screen's expansion at the mode :math:`\hat p` gives the log-likelihood's
gradient ``g`` and Hessian block ``H_tt`` there; where :math:`-H_{tt}` is positive definite,
completing the square gives the Gaussian approximation :math:`L(x) \approx C\, N(\hat m; Hx, S)`
with :math:`S = (-H_{tt})^{-1}` and :math:`\hat m = \hat p + S g`: a pseudo-measurement. The
Kalman update of each stored particle's prediction by it gives, with :math:`\Sigma_y = H Q H^T +
S` and the gain :math:`G = Q H^T \Sigma_y^{-1}`,

.. math:: q_G(j, x) = \hat w_j\, N(x; \mu_j, P), \quad
          \hat w_j = \frac{N(\hat m; H A x^j, \Sigma_y)}{Z}, \quad
          \mu_j = A x^j + G (\hat m - H A x^j), \quad P = Q - G H Q,

:math:`Z = \sum_j N(\hat m; H A x^j, \Sigma_y)`. The proposal is the mixture :math:`q = (1 -
\varepsilon) q_G + \varepsilon q_1` with the paper's joint draw :math:`q_1(j, x) = p(x \mid
x^j) / N` (:data:`DEFENSIVE`), so that second modes and heavy tails keep support.

**Ratio.** The product rule of Gaussians, :math:`p(x \mid x^j)\, N(\hat m; Hx, S) = N(\hat m;
HAx^j, \Sigma_y)\, N(x; \mu_j, P)`, gives :math:`q(j, x) = p(x \mid x^j) D(x) / N` with

.. math:: D(x) = (1 - \varepsilon) \frac{N}{Z} N(\hat m; Hx, S) + \varepsilon,

so the importance weight :math:`\pi / q \propto L(x) / D(x)` does not depend on ``j``, and the
Metropolis-Hastings ratio of the independence proposal is

.. math:: \alpha = \min\Big(1, \frac{L(x^*)}{L(x)} \frac{D(x)}{D(x^*)}\Big).

The kernels decide it as every move: accept when the log-likelihood ratio exceeds the threshold
:math:`\log u + \log D(x^*) - \log D(x)` (:func:`propose_guided`), which the screen, delayed
acceptance and the subsampled second stages take as they take any other threshold. Where the
approximation is exact, :math:`\log D` is the screen's quadratic surrogate up to a constant, the
first stage always passes and the second accepts with :math:`\min(1, e^{\Delta\ell -
\Delta\tilde\ell})`.

A target without a guide for the scan (guarded by the screen, or :math:`-H_{tt}` not positive
definite) draws as the paper's joint draw (``D = 1``); one with a guide and no neighbour
skips its refinement (:func:`smcmc.kernels.scans.delayed.refine_skips`).

**All targets at once** (:func:`propose_guided_joint`, for the joint mix whose target keeps one
stored particle for every block): the same with the product over the guided targets,
:math:`\hat w_j \propto \prod_t N(\hat m_t; H A x^j_t, \Sigma_{y,t})`, every guided block
from its conditional given the shared ``j`` and the others from the transition, and
:math:`D(x) = (1 - \varepsilon) (N / Z) \prod_t N(\hat m_t; H x_t, S_t) + \varepsilon`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.moves import Motion, Walk, block_position, noise_into_block, predict_block

#: The defensive share :math:`\varepsilon` of the paper's joint draw in the guided proposal.
DEFENSIVE = 0.1


class Guide(NamedTuple):
    """The guided proposal of every target for one scan (built by :func:`build_guide`).

    Attributes
    ----------
    active : (K,) bool
        Whether target ``t`` has a guide this scan (otherwise: the paper's joint draw).
    m : (K, 2)
        The pseudo-measurement :math:`\\hat m_t`.
    s_prec : (K, 3)
        :math:`S_t^{-1}` as ``(p00, p01, p11)``.
    log_norm : (K,)
        :math:`\\log(N / Z_t) + \\log N(\\hat m; Hx, S)` less the quadratic: ``0.5 log|Sigma_y|
        - 0.5 log|S| - log mean_j exp(lw_j)``.
    gain : (K, 4, 2)
        :math:`G_t`.
    chol_p : (K, 4, 4)
        ``chol(P_t)``, lower triangular.
    cdf : (K, N)
        The cumulative ancestor weights :math:`\\hat w_j` (the last is 1).
    joint_cdf : (N,)
        The cumulative ancestor weights of the all-target draw (product over the guided
        targets).
    joint_log_norm : float
        Its ``log_norm``: the guided targets' determinant terms less ``log mean_j exp(sum_t
        lw_tj)``.
    """

    active: np.ndarray
    m: np.ndarray
    s_prec: np.ndarray
    log_norm: np.ndarray
    gain: np.ndarray
    chol_p: np.ndarray
    cdf: np.ndarray
    joint_cdf: np.ndarray
    joint_log_norm: float


@njit(cache=True)
def build_guide(prev: np.ndarray, motion: Motion, pos: np.ndarray, g: np.ndarray,
                hess: np.ndarray, guarded: np.ndarray) -> Guide:
    """Every target's guide from the screen's expansion at the mode ``pos`` (K, 2): gradient
    ``g`` (K, 2) and Hessian ``hess`` (2K, 2K) of the log-likelihood (module docstring); a
    guarded target, or one whose ``-H_tt`` is not positive definite, gets none."""
    n, k = prev.shape[0], prev.shape[1]
    h = motion.h
    q = motion.chol_q @ motion.chol_q.T
    hq = h @ q
    hqh = hq @ h.T
    active = np.zeros(k, dtype=np.bool_)
    m = np.zeros((k, 2))
    s_prec = np.zeros((k, 3))
    log_norm = np.zeros(k)
    gain = np.zeros((k, 4, 2))
    chol_p = np.zeros((k, 4, 4))
    cdf = np.ones((k, n))
    lw = np.empty(n)
    joint_lw = np.zeros(n)
    joint_dets = 0.0
    for t in range(k):
        p00, p01, p11 = -hess[2 * t, 2 * t], -hess[2 * t, 2 * t + 1], -hess[2 * t + 1, 2 * t + 1]
        det_prec = p00 * p11 - p01 * p01
        if guarded[t] != 0 or not (p00 > 0.0 and det_prec > 0.0):
            continue
        s00, s01, s11 = p11 / det_prec, -p01 / det_prec, p00 / det_prec
        m0 = pos[t, 0] + s00 * g[t, 0] + s01 * g[t, 1]
        m1 = pos[t, 1] + s01 * g[t, 0] + s11 * g[t, 1]
        y00, y01, y11 = hqh[0, 0] + s00, 0.5 * (hqh[0, 1] + hqh[1, 0]) + s01, hqh[1, 1] + s11
        det_y = y00 * y11 - y01 * y01
        i00, i01, i11 = y11 / det_y, -y01 / det_y, y00 / det_y
        gt = np.empty((4, 2))
        for r in range(4):
            gt[r, 0] = hq[0, r] * i00 + hq[1, r] * i01
            gt[r, 1] = hq[0, r] * i01 + hq[1, r] * i11
        # Joseph's form of P = Q - G H Q: a sum of two positive (semi)definite terms, so it stays
        # positive definite where the likelihood is far sharper than the prediction and the
        # short form would lose it to cancellation.
        s_mat = np.empty((2, 2))
        s_mat[0, 0], s_mat[0, 1], s_mat[1, 0], s_mat[1, 1] = s00, s01, s01, s11
        i_gh = np.eye(4) - gt @ h
        p = i_gh @ q @ i_gh.T + gt @ s_mat @ gt.T
        p = 0.5 * (p + p.T)
        _ancestor_log_weights(prev, motion, t, m0, m1, i00, i01, i11, lw)
        for j in range(n):
            joint_lw[j] += lw[j]
        cdf[t], log_mean = _cumulative(lw)
        active[t] = True
        m[t, 0], m[t, 1] = m0, m1
        s_prec[t, 0], s_prec[t, 1], s_prec[t, 2] = p00, p01, p11
        dets = 0.5 * math.log(det_y) + 0.5 * math.log(det_prec)
        log_norm[t] = dets - log_mean
        joint_dets += dets
        gain[t] = gt
        chol_p[t] = np.linalg.cholesky(p)
    joint_cdf, joint_log_mean = _cumulative(joint_lw)
    return Guide(active, m, s_prec, log_norm, gain, chol_p, cdf, joint_cdf,
                 joint_dets - joint_log_mean)


@njit(inline="always")
def _ancestor_log_weights(prev: np.ndarray, motion: Motion, t: int, m0: float, m1: float,
                          i00: float, i01: float, i11: float, lw: np.ndarray) -> None:
    """``lw[j] = log N(m; H A x^j_t, Sigma_y)`` up to its constant, ``Sigma_y^{-1} = (i00, i01,
    i11)``."""
    a, h = motion.a, motion.h
    pred = np.empty(4)
    for j in range(prev.shape[0]):
        predict_block(a, prev[j], t, pred)
        e0 = m0 - (h[0, 0] * pred[0] + h[0, 1] * pred[1] + h[0, 2] * pred[2] + h[0, 3] * pred[3])
        e1 = m1 - (h[1, 0] * pred[0] + h[1, 1] * pred[1] + h[1, 2] * pred[2] + h[1, 3] * pred[3])
        lw[j] = -0.5 * (i00 * e0 * e0 + 2.0 * i01 * e0 * e1 + i11 * e1 * e1)


@njit(inline="always")
def reweigh(guide: Guide, prev: np.ndarray, motion: Motion, t: int) -> None:
    """Target ``t``'s ancestor weights and ``log_norm`` afresh from the stored particles
    ``prev[:, t]`` (after the label exchange of :mod:`smcmc.kernels.chain.labels` gave block
    ``t`` another target's); its pseudo-measurement, gain and ``P`` do not depend on them."""
    if not guide.active[t]:
        return
    h = motion.h
    hqh = h @ (motion.chol_q @ motion.chol_q.T) @ h.T
    p00, p01, p11 = guide.s_prec[t, 0], guide.s_prec[t, 1], guide.s_prec[t, 2]
    det_prec = p00 * p11 - p01 * p01
    s00, s01, s11 = p11 / det_prec, -p01 / det_prec, p00 / det_prec
    y00, y01, y11 = hqh[0, 0] + s00, 0.5 * (hqh[0, 1] + hqh[1, 0]) + s01, hqh[1, 1] + s11
    det_y = y00 * y11 - y01 * y01
    lw = np.empty(prev.shape[0])
    _ancestor_log_weights(prev, motion, t, guide.m[t, 0], guide.m[t, 1], y11 / det_y,
                          -y01 / det_y, y00 / det_y, lw)
    cdf, log_mean = _cumulative(lw)
    guide.cdf[t] = cdf
    guide.log_norm[t] = 0.5 * math.log(det_y) + 0.5 * math.log(det_prec) - log_mean


@njit(inline="always")
def _cumulative(lw: np.ndarray) -> tuple[np.ndarray, float]:
    """The cumulative normalised weights ``exp(lw)`` (the last exactly 1) and ``log mean_j
    exp(lw_j)``."""
    n = lw.shape[0]
    top = lw.max()
    cdf = np.empty(n)
    total = 0.0
    for j in range(n):
        total += math.exp(lw[j] - top)
        cdf[j] = total
    for j in range(n):
        cdf[j] /= total
    cdf[n - 1] = 1.0
    return cdf, top + math.log(total / n)


@njit(inline="always")
def _half_quad(guide: Guide, t: int, p0: float, p1: float) -> float:
    """``(m_t - p)^T S_t^{-1} (m_t - p) / 2`` at the position ``(p0, p1)``."""
    r0, r1 = guide.m[t, 0] - p0, guide.m[t, 1] - p1
    s = guide.s_prec
    return 0.5 * (s[t, 0] * r0 * r0 + 2.0 * s[t, 1] * r0 * r1 + s[t, 2] * r1 * r1)


@njit(inline="always")
def _log_mixture(log_g: float) -> float:
    """``log((1 - eps) e^{log_g} + eps)``."""
    a = math.log1p(-DEFENSIVE) + log_g
    b = math.log(DEFENSIVE)
    return max(a, b) + math.log1p(math.exp(-abs(a - b)))


@njit(inline="always")
def log_defensive(guide: Guide, t: int, p0: float, p1: float) -> float:
    """:math:`\\log D(x)` of target ``t`` at the position ``(p0, p1)`` (module docstring)."""
    return _log_mixture(guide.log_norm[t] - _half_quad(guide, t, p0, p1))


@njit(inline="always")
def log_defensive_joint(guide: Guide, h: np.ndarray, x: np.ndarray) -> float:
    """:math:`\\log D(x)` of the all-target draw at the state ``x`` (K, 4)."""
    log_g = guide.joint_log_norm
    for t in range(x.shape[0]):
        if guide.active[t]:
            p0, p1 = block_position(h, x, t)
            log_g -= _half_quad(guide, t, p0, p1)
    return _log_mixture(log_g)


@njit(inline="always")
def _ancestor(cdf: np.ndarray, rng) -> int:
    """A stored particle drawn with the cumulative weights ``cdf``."""
    return min(np.searchsorted(cdf, rng.random(), side="right"), cdf.shape[0] - 1)


@njit(inline="always")
def _block(guide: Guide, t: int, j: int, guided: bool, prev: np.ndarray, motion: Motion,
           walk: Walk, rng) -> None:
    """Block ``t`` of ``(x_k*, x_{k-1}*)`` from stored particle ``j``: from the Gaussian
    conditional given the pseudo-measurement (``guided``) or from the transition."""
    xs, xprev_s, work = walk.xs, walk.xprev_s, walk.work
    for r in range(4):
        xprev_s[t, r] = prev[j, t, r]
    predict_block(motion.a, xprev_s, t, work)
    if not guided:
        noise_into_block(work, motion.chol_q, rng, xs, t)
        return
    h = motion.h
    e0 = guide.m[t, 0] - (h[0, 0] * work[0] + h[0, 1] * work[1] + h[0, 2] * work[2]
                          + h[0, 3] * work[3])
    e1 = guide.m[t, 1] - (h[1, 0] * work[0] + h[1, 1] * work[1] + h[1, 2] * work[2]
                          + h[1, 3] * work[3])
    for r in range(4):
        work[r] += guide.gain[t, r, 0] * e0 + guide.gain[t, r, 1] * e1
    noise_into_block(work, guide.chol_p[t], rng, xs, t)


@njit(inline="always")
def propose_guided(guide: Guide, t: int, prev: np.ndarray, motion: Motion, walk: Walk,
                   rng) -> float:
    """Block ``t`` of the proposal ``(x_k*, x_{k-1}*)`` into ``walk`` (its other blocks already
    the state's) from the guided mixture, and the move's threshold ``log u + log D(x*) - log
    D(x)`` (module docstring); the paper's joint draw and ``log u`` without a guide."""
    defensive = not guide.active[t] or rng.random() < DEFENSIVE
    if defensive:
        _block(guide, t, rng.integers(0, prev.shape[0]), False, prev, motion, walk, rng)
    else:
        _block(guide, t, _ancestor(guide.cdf[t], rng), True, prev, motion, walk, rng)
    log_u = math.log(rng.random())
    if not guide.active[t]:
        return log_u
    c0, c1 = block_position(motion.h, walk.x, t)
    n0, n1 = block_position(motion.h, walk.xs, t)
    return log_u + log_defensive(guide, t, n0, n1) - log_defensive(guide, t, c0, c1)


@njit(inline="always")
def propose_guided_joint(guide: Guide, prev: np.ndarray, motion: Motion, walk: Walk,
                         rng) -> float:
    """Every block of the proposal ``(x_k*, x_{k-1}*)`` from one stored particle, drawn from the
    all-target guided mixture (module docstring), and the threshold ``log u + log D(x*) - log
    D(x)``; the paper's all-block draw and ``log u`` when no target has a guide."""
    any_active = guide.active.any()
    defensive = not any_active or rng.random() < DEFENSIVE
    j = rng.integers(0, prev.shape[0]) if defensive else _ancestor(guide.joint_cdf, rng)
    for t in range(prev.shape[1]):
        _block(guide, t, j, not defensive and guide.active[t], prev, motion, walk, rng)
    walk.last[0] = -1
    log_u = math.log(rng.random())
    if not any_active:
        return log_u
    return (log_u + log_defensive_joint(guide, motion.h, walk.xs)
            - log_defensive_joint(guide, motion.h, walk.x))

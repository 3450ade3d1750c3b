r"""The label exchange of ``K`` targets: a Gibbs move on which target's past each block of the
chain carries, so that a chain reaches the labelling that holds the mass.

**Target.** With per-target draws the K-target chain samples (the module docstring of
:mod:`smcmc.kernels.scans.standard`)

.. math:: \pi(x_k, x_{k-1}) \propto L(x_k) \prod_t p(x_{k,t} \mid x_{k-1,t})\,
          \hat p_t(x_{k-1,t}),

:math:`\hat p_t` the stored particles of target ``t``. When two targets' predictions overlap,
the data cannot tell which of two nearby blocks is which target: :math:`\pi` has a mode for
each labelling, and a chain whose moves change one block at a time does not cross between
them.

**Labels.** Write the chain's state as its blocks (*slots*) ``s``, each at a place in the
scan, with a label :math:`\ell(s)`: the target whose stored particles its past is one of. The
labelled chain samples :math:`\pi(x_k, x_{k-1}, \ell) \propto L(x_k) \prod_s p(x_{k,s} \mid
x_{k-1,s})\, \hat p_{\ell(s)}(x_{k-1,s})` and reports slot ``s``'s block as target
:math:`\ell(s)`'s; with the identity labelling this is :math:`\pi` above. The likelihood does
not depend on the labels when the two targets' rates and covariances are equal.

**The move** (:func:`exchange`), for a pair of slots ``(a, b)`` with such targets: given the
two positions :math:`p_s = H x_{k,s}`, draw the labels, both pasts and both blocks from their
joint conditional. With the pasts and the velocities integrated out, the labels' conditional is

.. math:: P(\ell) \propto f_{\ell(a)}(p_a)\, f_{\ell(b)}(p_b), \qquad
          f_t(p) = \frac1N \sum_j N(p;\, H A x^j_{k-1,t},\, H Q H^T),

over the two labellings of the pair (kept or exchanged); then each slot's past is the stored
particle ``j`` of its label drawn with probability :math:`\propto N(p_s; H A x^j, H Q H^T)`,
and its block from the transition's Gaussian conditional given its position (which keeps
:math:`H x_{k,s} = p_s`). All three are exact conditionals: the move is a Gibbs step, always
"accepted", and the likelihood is not evaluated (the positions stay where they are). It costs
four sums over the stored particles, so it runs only for the pairs whose predictions overlap
(:func:`label_pairs`, fixed for the scan before the chain starts) and every
:data:`EXCHANGE_EVERY` iterations.

The scans keep a copy of the stored particles whose target columns follow the labels, so that
every other move of slot ``s`` draws from :math:`\hat p_{\ell(s)}`, and write each kept sample
in label order (:func:`keep_labelled`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.moves import Motion, block_position, predictive_position
from smcmc.kernels.likelihoods.targets import Targets

#: Two targets whose predicted positions' squared Mahalanobis distance ``D^2`` (under their
#: summed predictive covariances) exceeds this are not exchanged. For Gaussian predictions of
#: equal covariance and the targets at their predicted positions, the exchanged labelling holds
#: ``exp(-2 D^2)`` of the mass (``e^-200`` here): the bound leaves room for positions that the
#: data pull far from the predictions.
EXCHANGE_D2 = 100.0
#: Iterations between two exchanges of a pair (each draws the labels afresh from their exact
#: conditional given the positions, so between two only the positions need to move).
EXCHANGE_EVERY = 4


@njit(cache=True)
def label_pairs(prev: np.ndarray, motion: Motion, rec: Targets, marginal: bool) -> np.ndarray:
    """The pairs of targets ``(P, 2)`` the scan's chain exchanges: equal rates and covariances
    and predictions within :data:`EXCHANGE_D2`; none unless the chain samples the product of
    the stored marginals (``marginal``: its target is the one of the module docstring)."""
    k = prev.shape[1]
    if not marginal or k < 2:
        return np.empty((0, 2), dtype=np.int64)
    mean = np.empty((k, 2))
    cov = np.empty((k, 3))
    for t in range(k):
        m0, m1, v00, v01, v11 = predictive_position(prev, motion, t)
        det = v00 * v11 - v01 * v01
        mean[t, 0], mean[t, 1] = m0, m1
        cov[t, 0], cov[t, 1], cov[t, 2] = v11 / det, -v01 / det, v00 / det
    out = np.empty((k * (k - 1) // 2, 2), dtype=np.int64)
    n = 0
    for a in range(k):
        for b in range(a + 1, k):
            same = rec.a[a] == rec.a[b]
            for r in range(3):
                same = same and rec.prec[a, r] == rec.prec[b, r]
            if not same:
                continue
            c00, c01, c11 = cov[a, 0] + cov[b, 0], cov[a, 1] + cov[b, 1], cov[a, 2] + cov[b, 2]
            det = c00 * c11 - c01 * c01
            d0, d1 = mean[a, 0] - mean[b, 0], mean[a, 1] - mean[b, 1]
            if (c11 * d0 * d0 - 2.0 * c01 * d0 * d1 + c00 * d1 * d1) / det < EXCHANGE_D2:
                out[n, 0], out[n, 1] = a, b
                n += 1
    return out[:n].copy()


@njit(inline="always")
def _log_transitions(prev: np.ndarray, t: int, p0: float, p1: float, ha: np.ndarray,
                     lab_prec: np.ndarray, out: np.ndarray) -> float:
    """``out[j] = log N(p; H A x^j_{k-1,t}, H Q H^T)`` up to the constant every slot shares, at
    the position ``p = (p0, p1)`` (``ha`` = ``H A``), and ``log sum_j exp(out[j])``."""
    i00, i01, i11 = lab_prec[0], lab_prec[1], lab_prec[2]
    top = -math.inf
    for j in range(prev.shape[0]):
        e0, e1 = p0, p1
        for c in range(4):
            e0 -= ha[0, c] * prev[j, t, c]
            e1 -= ha[1, c] * prev[j, t, c]
        out[j] = -0.5 * (i00 * e0 * e0 + 2.0 * i01 * e0 * e1 + i11 * e1 * e1)
        top = max(top, out[j])
    total = 0.0
    for j in range(prev.shape[0]):
        total += math.exp(out[j] - top)
    return top + math.log(total)


@njit(inline="always")
def _draw(lw: np.ndarray, log_total: float, rng) -> int:
    """A stored particle with probability ``exp(lw[j] - log_total)``."""
    u = rng.random()
    acc = 0.0
    for j in range(lw.shape[0]):
        acc += math.exp(lw[j] - log_total)
        if u < acc:
            return j
    return lw.shape[0] - 1


@njit(inline="always")
def _block_given_position(prev: np.ndarray, j: int, s: int, motion: Motion, lab,
                          x: np.ndarray, xprev: np.ndarray, rng) -> None:
    """Slot ``s``'s block from ``p(x | Hx, x^j_{k-1})`` (its position kept) and its past
    ``x^j``: ``x = mu + G (Hx - H mu) + (I - G H) chol(Q) e``, ``mu = A x^j``."""
    a, h = motion.a, motion.h
    mu = np.empty(4)
    for r in range(4):
        v = 0.0
        for c in range(4):
            v += a[r, c] * prev[j, s, c]
        mu[r] = v
    p0, p1 = block_position(h, x, s)
    e0 = p0 - (h[0, 0] * mu[0] + h[0, 1] * mu[1] + h[0, 2] * mu[2] + h[0, 3] * mu[3])
    e1 = p1 - (h[1, 0] * mu[0] + h[1, 1] * mu[1] + h[1, 2] * mu[2] + h[1, 3] * mu[3])
    z = np.empty(4)
    for r in range(4):
        z[r] = rng.standard_normal()
    for r in range(4):
        v = mu[r] + lab.gain[r, 0] * e0 + lab.gain[r, 1] * e1
        for c in range(4):
            v += lab.proj[r, c] * z[c]
        x[s, r] = v
        xprev[s, r] = prev[j, s, r]


@njit(inline="always")
def exchange(lab, a: int, b: int, x: np.ndarray, xprev: np.ndarray, motion: Motion,
             rng) -> bool:
    """The Gibbs step of slots ``a`` and ``b``'s labels, pasts and (given their positions)
    blocks (module docstring). ``lab.prev`` is the scan's labelled copy of the stored
    particles: an exchange swaps its columns ``a`` and ``b`` and ``lab.labels[a], [b]``.
    ``x`` and ``xprev`` (K, 4) get both slots' new blocks and pasts. Returns whether the
    labels were exchanged."""
    prev, scratch, ha = lab.prev, lab.scratch, lab.ha
    pa0, pa1 = block_position(motion.h, x, a)
    pb0, pb1 = block_position(motion.h, x, b)
    l_aa = _log_transitions(prev, a, pa0, pa1, ha, lab.y_prec, scratch[0])
    l_bb = _log_transitions(prev, b, pb0, pb1, ha, lab.y_prec, scratch[1])
    l_ab = _log_transitions(prev, b, pa0, pa1, ha, lab.y_prec, scratch[2])
    l_ba = _log_transitions(prev, a, pb0, pb1, ha, lab.y_prec, scratch[3])
    keep, swap = l_aa + l_bb, l_ab + l_ba
    top = max(keep, swap)
    swapped = rng.random() * (math.exp(keep - top) + math.exp(swap - top)) < math.exp(swap - top)
    if swapped:
        ja = _draw(scratch[2], l_ab, rng)
        jb = _draw(scratch[3], l_ba, rng)
        for j in range(prev.shape[0]):
            for r in range(4):
                prev[j, a, r], prev[j, b, r] = prev[j, b, r], prev[j, a, r]
        lab.labels[a], lab.labels[b] = lab.labels[b], lab.labels[a]
    else:
        ja = _draw(scratch[0], l_aa, rng)
        jb = _draw(scratch[1], l_bb, rng)
    _block_given_position(prev, ja, a, motion, lab, x, xprev, rng)
    _block_given_position(prev, jb, b, motion, lab, x, xprev, rng)
    return swapped


@njit(inline="always")
def keep_labelled(kept: np.ndarray, row: int, x: np.ndarray, labels: np.ndarray) -> None:
    """``kept[row, labels[s]] = x[s]``: the chain's blocks as the targets they carry."""
    for s in range(x.shape[0]):
        for r in range(4):
            kept[row, labels[s], r] = x[s, r]


class Labelled(NamedTuple):
    """A scan's labels (made by :func:`new_labelled`).

    Attributes
    ----------
    prev : (N, K, 4)
        The scan's copy of the stored particles, column ``s`` the label of slot ``s``'s.
    pairs : (P, 2) int64
        The slots exchanged (:func:`label_pairs`).
    labels : (K,) int64
        The target each slot carries.
    changed : (K,) bool
        The slots whose label the last :func:`exchange_pairs` changed.
    count : (1,) int64
        Exchanges so far.
    scratch : (4, N)
    y_prec : (3,)
        ``(H Q H^T)^{-1}`` as ``(p00, p01, p11)``.
    gain, proj : (4, 2), (4, 4)
        ``G = Q H^T (H Q H^T)^{-1}`` and ``(I - G H) chol(Q)``: a block given its position
        and past (:func:`exchange`).
    ha : (2, 4)
        ``H A``: a stored particle's predicted position.
    """

    prev: np.ndarray
    pairs: np.ndarray
    labels: np.ndarray
    changed: np.ndarray
    count: np.ndarray
    scratch: np.ndarray
    y_prec: np.ndarray
    gain: np.ndarray
    proj: np.ndarray
    ha: np.ndarray


@njit(inline="always")
def new_labelled(prev: np.ndarray, motion: Motion, rec: Targets, marginal: bool) -> Labelled:
    """The identity labelling of a scan, with its own copy of the stored particles (the
    caller's stay as they are)."""
    k = prev.shape[1]
    pairs = label_pairs(prev, motion, rec, marginal)
    n = prev.shape[0] if pairs.shape[0] > 0 else 0
    h = motion.h
    q = motion.chol_q @ motion.chol_q.T
    y = h @ q @ h.T
    det = y[0, 0] * y[1, 1] - y[0, 1] * y[1, 0]
    y_inv = np.empty((2, 2))
    y_inv[0, 0], y_inv[0, 1], y_inv[1, 0], y_inv[1, 1] = (
        y[1, 1] / det, -y[0, 1] / det, -y[1, 0] / det, y[0, 0] / det)
    gain = q @ h.T @ y_inv
    proj = (np.eye(4) - gain @ h) @ motion.chol_q
    y_prec = np.array([y_inv[0, 0], 0.5 * (y_inv[0, 1] + y_inv[1, 0]), y_inv[1, 1]])
    ha = np.zeros((2, 4))
    for c in range(4):
        for r in range(4):
            ha[0, c] += h[0, r] * motion.a[r, c]
            ha[1, c] += h[1, r] * motion.a[r, c]
    return Labelled(prev.copy(), pairs, np.arange(k), np.zeros(k, dtype=np.bool_),
                    np.zeros(1, dtype=np.int64), np.empty((4, n)), y_prec, gain, proj, ha)


@njit(inline="always")
def exchange_pairs(lab: Labelled, it: int, walk, motion: Motion, rng) -> bool:
    """Every :data:`EXCHANGE_EVERY` iterations, the exchange of every pair; whether a label
    changed (``lab.changed`` says which)."""
    if lab.pairs.shape[0] == 0 or it % EXCHANGE_EVERY != 0:
        return False
    lab.changed[:] = False
    # The exchanged blocks change: the next proposal must copy every block of the state.
    walk.last[0] = -1
    any_changed = False
    for p in range(lab.pairs.shape[0]):
        a, b = lab.pairs[p, 0], lab.pairs[p, 1]
        if exchange(lab, a, b, walk.x, walk.xprev, motion, rng):
            lab.changed[a] = True
            lab.changed[b] = True
            lab.count[0] += 1
            any_changed = True
    return any_changed

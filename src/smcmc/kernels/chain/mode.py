"""The mode of one scan's position posterior under a Gaussian predictive, found robustly.

The objective is the log posterior of the position ``e = Hx_k`` with the predictive
``N(e; m, C)`` and the scan's likelihood (paper eq. (genlik)),

    f(e) = sum_i l_i(e) - (e - m)^T C^{-1} (e - m) / 2.

The Laplace filter (:mod:`smcmc.kernels.filters.laplace`) stands on it (the screened samplers' mode
search, :func:`smcmc.kernels.scans.delayed.second_mode`, follows the same plan on the
superposition's cache), so it has to hold where a plain Newton iteration
does not: far from the mode the terms are not concave (a point at a few sigma is half target,
half clutter), and a target that manoeuvred sits several predictive sds from ``m``. Hence:

* **local ascent with a line search.** Each step is Newton's where ``-grad^2 f`` is positive
  definite and the EM step of the target/clutter mixture elsewhere,
  ``d = (C^{-1} + sum_i w_i Sigma^{-1})^{-1} grad f``, always an ascent direction (it is the
  MAP-EM update, which never decreases ``f``). Backtracking (Armijo) makes every accepted step
  increase ``f``, so the iteration cannot wander off as an undamped Newton step does from a
  non-concave start. It stops when the Newton decrement ``grad f^T d`` is below ``tol``.
* **a global candidate.** The points inside the predictive's gate are counted on a grid of
  cells one ``sigma_z`` wide (O(M), no ``exp``); the densest 3x3 block, when it lies away from
  the local mode, starts a second ascent, and the higher of the two local maxima is kept. The
  other one's Laplace mass is reported, so that a caller can tell a bimodal posterior.

Every evaluation of ``f`` is one :func:`~smcmc.kernels.subsampling.proxy.expand` pass, which also
leaves the points' gradient and Hessian rows at the evaluated point, so the rows at the returned
mode cost one more pass at most.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smcmc.kernels.likelihoods.measurement import precision
from smcmc.kernels.subsampling.proxy import ZX, ZY, expand

#: Gate of the global candidate search: predictive-plus-noise Mahalanobis radius.
GATE_SDS = 5.0
#: At most this many grid cells a side; wider gates get coarser cells.
MAX_CELLS_PER_AXIS = 64
#: A grid block needs this many points to start a second ascent.
MIN_BLOCK_POINTS = 3
#: Armijo's sufficient-increase constant and the number of step halvings allowed.
ARMIJO = 1e-4
MAX_HALVINGS = 30




@njit(inline="always")
def _prior_terms(
    e0: float, e1: float, m0: float, m1: float, i00: float, i01: float, i11: float
) -> tuple[float, float, float]:
    """``log N`` up to a constant, and its gradient, of the predictive at ``e``."""
    d0, d1 = e0 - m0, e1 - m1
    g0 = -(i00 * d0 + i01 * d1)
    g1 = -(i01 * d0 + i11 * d1)
    return 0.5 * (g0 * d0 + g1 * d1), g0, g1


@njit(cache=True)
def _evaluate(
    rec, pts: np.ndarray, e0: float, e1: float, pred: np.ndarray,
    prior_prec: np.ndarray, sums: np.ndarray, deriv: np.ndarray,
) -> float:
    """``f(e)``; writes ``[grad f (2), -grad^2 f (3), sum_i w_i]`` to ``deriv``."""
    lik, sw = expand(rec, pts, e0, e1, sums)
    lp, g0, g1 = _prior_terms(e0, e1, pred[0], pred[1], prior_prec[0], prior_prec[1],
                              prior_prec[2])
    deriv[0] = sums[0] + g0
    deriv[1] = sums[1] + g1
    deriv[2] = prior_prec[0] - sums[2]
    deriv[3] = prior_prec[1] - sums[3]
    deriv[4] = prior_prec[2] - sums[4]
    deriv[5] = sw
    return lik + lp


@njit(cache=True)
def _ascend(
    rec, pts: np.ndarray, s0: float, s1: float, pred: np.ndarray,
    prior_prec: np.ndarray, max_iter: int, tol: float, sums: np.ndarray, out: np.ndarray,
) -> tuple[int, bool]:
    """Line-searched Newton/EM ascent of ``f`` from ``(s0, s1)`` (module docstring).

    Writes ``[e_x, e_y, f, A_xx, A_xy, A_yy, _, sum_w]`` to ``out``, ``A = -grad^2 f`` and
    ``sum_i w_i`` at the end point.
    Returns the passes over the data and whether the rows in ``pts`` (and ``sums``) are those of
    the end point.
    """
    p00, p01, p11 = precision(rec)
    deriv = np.empty(6)
    trial = np.empty(6)
    e0, e1 = s0, s1
    f = _evaluate(rec, pts, e0, e1, pred, prior_prec, sums, deriv)
    passes = 1
    current = True
    for _ in range(max_iter):
        g0, g1 = deriv[0], deriv[1]
        a00, a01, a11 = deriv[2], deriv[3], deriv[4]
        det = a00 * a11 - a01 * a01
        if not (a00 > 0.0 and det > 0.0):
            # EM: C^{-1} + (sum w) Sigma^{-1}, positive definite whatever the point.
            sw = deriv[5]
            a00 = prior_prec[0] + sw * p00
            a01 = prior_prec[1] + sw * p01
            a11 = prior_prec[2] + sw * p11
            det = a00 * a11 - a01 * a01
        d0 = (a11 * g0 - a01 * g1) / det
        d1 = (a00 * g1 - a01 * g0) / det
        decrement = g0 * d0 + g1 * d1
        if not decrement > tol:  # also stops on NaN
            break
        t = 1.0
        moved = False
        for _h in range(MAX_HALVINGS):
            f_new = _evaluate(rec, pts, e0 + t * d0, e1 + t * d1, pred, prior_prec, sums, trial)
            passes += 1
            if f_new >= f + ARMIJO * t * decrement:
                e0 += t * d0
                e1 += t * d1
                f = f_new
                deriv[:] = trial
                moved = True
                break
            t *= 0.5
        current = moved
        if not moved:
            break
    out[0], out[1], out[2] = e0, e1, f
    out[3], out[4], out[5] = deriv[2], deriv[3], deriv[4]
    out[7] = deriv[5]
    return passes, current


@njit(inline="always")
def block_sum(counts: np.ndarray, sx: np.ndarray, sy: np.ndarray, c0: int, c1: int) -> tuple:
    """The points (or weights) of the 3x3 block of cells around ``(c0, c1)`` and their
    coordinates' sums."""
    n = counts[c0, c1] * 0
    bx = by = 0.0
    for u in range(c0 - 1, c0 + 2):
        for w in range(c1 - 1, c1 + 2):
            n += counts[u, w]
            bx += sx[u, w]
            by += sy[u, w]
    return n, bx, by


@njit(cache=True)
def _densest_block(rec, pts: np.ndarray, pred: np.ndarray, out: np.ndarray) -> int:
    """Mean of the points in the densest 3x3 block of cells inside the gate.

    Cells are ``sigma_z`` wide (the largest measurement sd), on the gate's bounding box, coarser
    if that would take more than :data:`MAX_CELLS_PER_AXIS` a side. Writes the block's mean to
    ``out`` and returns its number of points (0: no point in the gate).
    """
    p00, p01, p11 = precision(rec)
    pdet = p00 * p11 - p01 * p01
    m00, m01, m11 = p11 / pdet, -p01 / pdet, p00 / pdet  # Sigma
    s00 = pred[2] + m00
    s01 = pred[3] + m01
    s11 = pred[4] + m11
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        return 0
    j00, j01, j11 = s11 / det, -s01 / det, s00 / det
    g2 = GATE_SDS * GATE_SDS
    half0 = GATE_SDS * math.sqrt(s00)
    half1 = GATE_SDS * math.sqrt(s11)
    tr = 0.5 * (m00 + m11)
    lam = tr + math.sqrt(max(tr * tr - (m00 * m11 - m01 * m01), 0.0))
    if not (math.isfinite(half0) and math.isfinite(half1)):
        return 0
    h = max(math.sqrt(lam), 2.0 * max(half0, half1) / MAX_CELLS_PER_AXIS)
    n0 = int(math.ceil(2.0 * half0 / h))  # noqa: RUF046 (numba's ceil types as float here)
    n1 = int(math.ceil(2.0 * half1 / h))  # noqa: RUF046
    lo0, lo1 = pred[0] - half0, pred[1] - half1
    counts = np.zeros((n0 + 2, n1 + 2), dtype=np.int64)
    sx = np.zeros((n0 + 2, n1 + 2))
    sy = np.zeros((n0 + 2, n1 + 2))
    for i in range(pts.shape[0]):
        dx, dy = pts[i, ZX] - pred[0], pts[i, ZY] - pred[1]
        if j00 * dx * dx + 2.0 * j01 * dx * dy + j11 * dy * dy > g2:
            continue
        c0 = min(max(int((pts[i, ZX] - lo0) / h), 0), n0 - 1) + 1
        c1 = min(max(int((pts[i, ZY] - lo1) / h), 0), n1 - 1) + 1
        counts[c0, c1] += 1
        sx[c0, c1] += pts[i, ZX]
        sy[c0, c1] += pts[i, ZY]
    best = 0
    for c0 in range(1, n0 + 1):
        for c1 in range(1, n1 + 1):
            if counts[c0, c1] == 0:
                continue
            n, bx, by = block_sum(counts, sx, sy, c0, c1)
            if n > best:
                best = n
                out[0], out[1] = bx / n, by / n
    return best


@njit(inline="always")
def _log_mass(f: float, a00: float, a01: float, a11: float) -> float:
    """Laplace approximation of ``log int exp(f)`` around a local maximum (constants dropped)."""
    det = a00 * a11 - a01 * a01
    if not (a00 > 0.0 and det > 0.0):
        return f  # flat or saddle: no curvature to correct by
    return f - 0.5 * math.log(det)


@njit(cache=True)
def find_mode(
    rec, pts: np.ndarray, pred: np.ndarray, max_iter: int, tol: float,
    sums: np.ndarray, out: np.ndarray,
) -> int:
    """The mode of ``f`` (module docstring); leaves its gradient and Hessian rows in ``pts``.

    Parameters
    ----------
    rec : the measurement model's record (:mod:`smcmc.kernels.likelihoods.measurement`).
    pts : (M, W) packed points (:mod:`smcmc.kernels.subsampling.proxy`); rows rewritten.
    pred : ``[m_x, m_y, C_xx, C_xy, C_yy]``, the Gaussian predictive of the position.
    max_iter : ascent steps from each start (0: expand at ``m``, no search).
    tol : stop when the Newton decrement ``grad f^T d`` falls below it.
    sums : (5,) receives the column sums of the rows at the mode.
    out : (8,) receives ``[e_x, e_y, f, A_xx, A_xy, A_yy, gap, sum_w]``: the mode, ``f``
        there, the curvature ``A = -grad^2 f`` (the Laplace precision), ``gap``, the log Laplace
        mass of the mode minus that of the other local maximum found (``inf`` if none), and
        ``sum_i w_i`` at the mode, the expected number of target points.

    Returns
    -------
    The number of passes over the data.
    """
    p00, p01, p11 = precision(rec)
    c00, c01, c11 = pred[2], pred[3], pred[4]
    det = c00 * c11 - c01 * c01
    prior_prec = np.array([c11 / det, -c01 / det, c00 / det])
    out[6] = np.inf
    if max_iter == 0:
        lik, sw = expand(rec, pts, pred[0], pred[1], sums)
        out[0], out[1], out[2], out[7] = pred[0], pred[1], lik, sw
        out[3], out[4], out[5] = prior_prec[0] - sums[2], prior_prec[1] - sums[3], (
            prior_prec[2] - sums[4])
        return 1
    passes, current = _ascend(rec, pts, pred[0], pred[1], pred, prior_prec, max_iter, tol,
                              sums, out)
    start = np.empty(2)
    if _densest_block(rec, pts, pred, start) >= MIN_BLOCK_POINTS:
        # A block that lies within two measurement sds of the mode is the mode's own.
        d0, d1 = start[0] - out[0], start[1] - out[1]
        far = d0 * d0 * p00 + 2.0 * d0 * d1 * p01 + d1 * d1 * p11 > 4.0
        if far:
            other = np.empty(8)
            n2, current2 = _ascend(rec, pts, start[0], start[1], pred, prior_prec,
                                   max_iter, tol, sums, other)
            passes += n2
            e0, e1 = other[0] - out[0], other[1] - out[1]
            same = e0 * e0 * p00 + 2.0 * e0 * e1 * p01 + e1 * e1 * p11 < 1e-2
            if not same:
                mass_a = _log_mass(out[2], out[3], out[4], out[5])
                mass_b = _log_mass(other[2], other[3], other[4], other[5])
                if mass_b > mass_a:
                    out[:6] = other[:6]
                    out[7] = other[7]
                    out[6] = mass_b - mass_a
                    current = current2
                else:
                    out[6] = mass_a - mass_b
                    current = False
            else:
                out[:6] = other[:6]
                out[7] = other[7]
                current = current2
    if not current:
        _, sw = expand(rec, pts, out[0], out[1], sums)
        out[7] = sw
        passes += 1
    return passes


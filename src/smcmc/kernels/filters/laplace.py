r"""One scan of the iterated Gaussian (Laplace) filter on the Poisson target + clutter likelihood.

The filter keeps a Gaussian ``N(m, P)`` of the state ``x = [x, y, v_x, v_y]`` and, per scan,

1. **predicts** through the near-constant-velocity transition,
   ``m^- = A m``, ``P^- = A P A^T + Q``;
2. **finds the mode** ``e`` of the position's log posterior under the Gaussian predictive
   ``N(Hx; Hm^-, C)``, ``C = H P^- H^T``, with the likelihood of the paper's eq. (genlik),

   .. math::

       f(e) = \sum_{i=1}^{M_k} \ell_i(e) - \tfrac12 (e - Hm^-)^T C^{-1} (e - Hm^-),
       \qquad \ell_i(e) = \log\bigl(\lambda_X \mathcal N(z_i; e, \Sigma) + \lambda_C / A_C\bigr),

   by the robust line-searched Newton/EM ascent of :func:`smcmc.kernels.chain.mode.find_mode`, whose
   steps use the per-point gradients and Hessians of eqs. (gradient) and (Hessian),
   ``grad l_i = w_i Sigma^{-1}(z_i - e)``, ``grad^2 l_i = -w_i Sigma^{-1} + w_i (1 - w_i)
   g_i g_i^T`` with ``w_i`` the probability that point ``i`` is the target's;
3. **replaces the position posterior by its Laplace approximation** ``N(e, S)``,
   ``S = A^{-1}``, ``A = -grad^2 f(e) = C^{-1} - sum_i grad^2 l_i(e)`` (prior included), and
   carries the velocity along by Gaussian conditioning (below).

Velocity. The likelihood depends on the position ``p = Hx`` only, so the exact posterior
factorises as ``p(x | z) = p(p | z) p(v | p)``, with ``p(v | p)`` the predictive's conditional,
``N(v; m^-_v + K (p - m^-_p), P^-_{vv} - K P^-_{pv})``, ``K = P^-_{vp} (P^-_{pp})^{-1}``.
Putting ``N(e, S)`` for ``p(p | z)`` and integrating gives the Gaussian

.. math::

    \mathbb E[x] = \begin{bmatrix} e \\ m^-_v + K (e - m^-_p) \end{bmatrix}, \qquad
    \operatorname{Cov}[x] = \begin{bmatrix} S & S K^T \\ K S &
        P^-_{vv} - K P^-_{pv} + K S K^T \end{bmatrix}.

With ``lambda_C = 0`` every ``w_i = 1``, ``f`` is quadratic, one Newton step lands on its
maximum, ``A = C^{-1} + M_k \Sigma^{-1}`` and the update is exactly the Kalman filter on the
scan mean (:mod:`smcmc.kalman`): the filter's correctness test.

When the approximation does not exist. If the curvature ``A`` at the end point is not positive
definite (a flat or saddle point: where the ascent was not allowed to move, ``max_iter = 0``
with the predicted mean between target and clutter, or ran out of steps in a non-concave
region), no Gaussian is centred there and the scan keeps the prediction ``N(m^-, P^-)``, as an
empty scan does (``M_k = 0``: prediction only, no pass over the data). A scan without target
points in the gate needs no special case: there the clutter terms are flat, ``A`` is ``C^{-1}``
to rounding and the update returns the prediction by itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.mode import find_mode
from smcmc.kernels.likelihoods.measurement import pack_points

#: Stop the ascent when the Newton decrement ``grad f^T A^{-1} grad f`` (twice the expected gain
#: in ``f``) is below this: the mode is then within ``1e-5`` posterior sds, far below any
#: tracking error, at one extra pass at most thanks to Newton's quadratic convergence.
LAPLACE_TOL = 1e-10
#: A second local maximum whose Laplace mass is within this many nats of the chosen one's
#: (``log 1000``: it holds more than a thousandth of the posterior) marks a bimodal scan, where
#: the single Gaussian is a poor summary.
BIMODAL_GAP = math.log(1000.0)
#: Layout of the per-scan ``info`` vector returned by :func:`laplace_scan`.
INFO_UPDATED, INFO_GAP, INFO_TARGET = 0, 1, 2
INFO_WIDTH = 3


@njit(cache=True)
def _predict(
    mean: np.ndarray, cov: np.ndarray, a: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``A m`` and ``A P A^T + Q``, written out: 4x4 products need no BLAS."""
    pm = np.zeros(4)
    ap = np.zeros((4, 4))
    for r in range(4):
        for c in range(4):
            pm[r] += a[r, c] * mean[c]
            for t in range(4):
                ap[r, c] += a[r, t] * cov[t, c]
    pc = np.empty((4, 4))
    for r in range(4):
        for c in range(4):
            s = q[r, c]
            for t in range(4):
                s += ap[r, t] * a[c, t]
            pc[r, c] = s
    for r in range(4):
        for c in range(r + 1, 4):
            pc[r, c] = pc[c, r] = 0.5 * (pc[r, c] + pc[c, r])
    return pm, pc


@njit(cache=True)
def condition_on_position(
    pm: np.ndarray, pc: np.ndarray, e: np.ndarray, s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The Gaussian of ``x`` whose position is ``N(e, S)`` and whose velocity follows the
    predictive ``N(pm, pc)`` given the position (module docstring).

    Parameters
    ----------
    pm, pc : (4,), (4, 4) the predicted mean and covariance.
    e, s : (2,), (2, 2) the position's posterior mean and covariance.

    Returns
    -------
    mean : (4,) ``[e, m_v + K (e - m_p)]``.
    cov : (4, 4) ``[[S, S K^T], [K S, P_vv - K P_pv + K S K^T]]``, symmetric.
    """
    det = pc[0, 0] * pc[1, 1] - pc[0, 1] * pc[1, 0]
    i00, i01, i11 = pc[1, 1] / det, -pc[0, 1] / det, pc[0, 0] / det
    k = np.empty((2, 2))  # K = P_vp P_pp^{-1}, rows are velocity components
    for r in range(2):
        k[r, 0] = pc[2 + r, 0] * i00 + pc[2 + r, 1] * i01
        k[r, 1] = pc[2 + r, 0] * i01 + pc[2 + r, 1] * i11
    mean = np.empty(4)
    mean[0], mean[1] = e[0], e[1]
    d0, d1 = e[0] - pm[0], e[1] - pm[1]
    for r in range(2):
        mean[2 + r] = pm[2 + r] + k[r, 0] * d0 + k[r, 1] * d1
    ks = np.empty((2, 2))  # K S
    for r in range(2):
        for c in range(2):
            ks[r, c] = k[r, 0] * s[0, c] + k[r, 1] * s[1, c]
    cov = np.empty((4, 4))
    for r in range(2):
        for c in range(2):
            cov[r, c] = s[r, c]
            cov[2 + r, c] = ks[r, c]
            cov[c, 2 + r] = ks[r, c]
            # P_vv - K P_pv + K S K^T
            cov[2 + r, 2 + c] = (
                pc[2 + r, 2 + c]
                - (k[r, 0] * pc[0, 2 + c] + k[r, 1] * pc[1, 2 + c])
                + (ks[r, 0] * k[c, 0] + ks[r, 1] * k[c, 1])
            )
    for r in range(4):
        for c in range(r + 1, 4):
            cov[r, c] = cov[c, r] = 0.5 * (cov[r, c] + cov[c, r])
    return mean, cov


class LaplaceScan(NamedTuple):
    """What :func:`laplace_scan` returns for one scan.

    Attributes
    ----------
    mean : (4,) float64
        Mean of the Gaussian posterior of ``x_k``.
    cov : (4, 4) float64
        Its covariance.
    passes : int
        Passes over the scan's points (each computes all ``M`` terms).
    info : (3,) float64
        ``[updated, gap, expected target points]`` (:data:`INFO_UPDATED`, :data:`INFO_GAP`,
        :data:`INFO_TARGET`): 1.0 if the Laplace update was applied, 0.0 if the scan kept the
        prediction (empty scan, or a curvature that is not positive definite); the mode
        search's ``gap`` (log Laplace mass of the chosen mode minus that of the other local
        maximum found, ``inf`` if none); ``sum_i w_i`` at the mode.
    """

    mean: np.ndarray
    cov: np.ndarray
    passes: int
    info: np.ndarray


@njit(cache=True)
def laplace_scan(
    mean: np.ndarray, cov: np.ndarray, a: np.ndarray, q: np.ndarray, zx: np.ndarray,
    zy: np.ndarray, rec, max_iter: int, tol: float,
) -> LaplaceScan:
    """Predict ``N(mean, cov)`` through one interval and update it on one scan (module docstring).

    Parameters
    ----------
    mean, cov : (4,), (4, 4) the previous scan's posterior ``N(m, P)``.
    a, q : (4, 4) transition matrix ``A`` and process noise covariance ``Q`` of the interval.
    zx, zy : (M,) the scan's points; ``M = 0`` predicts only.
    rec : the scan's measurement-model record (:mod:`smcmc.kernels.likelihoods.measurement`).
    max_iter : ascent steps of the mode search from each start (0: no search, the curvature at
        the predicted mean).
    tol : stop the ascent when the Newton decrement is below it (:data:`LAPLACE_TOL`).

    Returns
    -------
    LaplaceScan
    """
    pm, pc = _predict(mean, cov, a, q)
    info = np.zeros(INFO_WIDTH)
    info[INFO_GAP] = np.inf
    m = zx.shape[0]
    if m == 0:
        return LaplaceScan(pm, pc, 0, info)
    pts = pack_points(rec, zx, zy)
    pred = np.array([pm[0], pm[1], pc[0, 0], 0.5 * (pc[0, 1] + pc[1, 0]), pc[1, 1]])
    sums = np.zeros(5)
    out = np.empty(8)
    passes = find_mode(rec, pts, pred, max_iter, tol, sums, out)
    info[INFO_GAP] = out[6]
    info[INFO_TARGET] = out[7]
    a00, a01, a11 = out[3], out[4], out[5]
    det = a00 * a11 - a01 * a01
    if not (a00 > 0.0 and det > 0.0):  # also catches NaN
        return LaplaceScan(pm, pc, passes, info)
    e = np.array([out[0], out[1]])
    s = np.empty((2, 2))
    s[0, 0], s[0, 1], s[1, 0], s[1, 1] = a11 / det, -a01 / det, -a01 / det, a00 / det
    post_mean, post_cov = condition_on_position(pm, pc, e, s)
    info[INFO_UPDATED] = 1.0
    return LaplaceScan(post_mean, post_cov, passes, info)

"""The superposition likelihood of ``K`` targets at kernel level (record and per-point pieces).

A scan's points are the superposition of ``K + 1`` Poisson processes (Gilholm et al. 2005):
``l_i = log S_i``, ``S_i = c_i + sum_t u_it``, ``u_it = a_t exp(-q_it / 2)``, ``a_t = lambda_t /
(2 pi sqrt|Sigma_t|)``, ``q_it`` the Mahalanobis distance of ``z_i`` from ``H x_t`` under
``Sigma_t`` (:mod:`smcmc.models.superposition_terms` is the numpy reference, with the derivatives).

A move of target ``t`` changes ``S_i`` by that target's share only, so the samplers cache ``S_i``,
``log S_i`` and every share ``u_it`` (:mod:`smcmc.kernels.scans.standard`).

**The cut-off.** A share is taken as 0 beyond ``q_it > cut2_t`` (:func:`share`). A point beyond
the cut-off of both the current and the proposed position of a moved target changes its term by
at most ``a_t e^{-cut2_t / 2} / c_min``; :func:`cutoffs` chooses ``cut2_t`` so that this, summed
over all ``M`` points of the scan, stays below ``2^-52``, one unit in the last place at
magnitude 1: below the rounding of a sum of ``M`` terms of which a typical one exceeds 1 in
magnitude. Without clutter (``c_min = 0``) no finite cut-off has that property, and the cut-off
is infinite (every point is visited).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

#: ``2^-52``: the neglected change of a scan's log-likelihood sum that the cut-off allows.
NEGLECTED = 2.0**-52


class Targets(NamedTuple):
    """The constants of ``K`` targets and one scan's clutter (built by
    :meth:`smcmc.models.MultiTargetLikelihood.scan_record`).

    Attributes
    ----------
    prec : (K, 3) float64
        ``Sigma_t^{-1}`` as ``(p00, p01, p11)`` per target.
    a : (K,) float64
        Peak intensities ``a_t``.
    radius : (K,) float64
        Euclidean radius of each target's cut-off disc, ``sqrt(cut2_t lambda_max(Sigma_t))``
        (``inf`` without a cut-off): a point with ``q_it <= cut2_t`` lies within it.
    cut2 : (K,) float64
        ``cut2_t`` (:func:`cutoffs`), ``inf`` for none.
    c : (M,) float64
        The clutter intensity ``c(z_i)`` at every point of the scan, in the scan's order.
    """

    prec: np.ndarray
    a: np.ndarray
    radius: np.ndarray
    cut2: np.ndarray
    c: np.ndarray


def cutoffs(a: np.ndarray, c_min: float, m: int) -> np.ndarray:
    """``cut2_t = 2 log(M a_t / (c_min 2^-52))``: beyond it the ``M`` points' neglected changes
    sum to at most ``2^-52`` (module docstring); ``inf`` when ``c_min = 0`` or ``M = 0``."""
    if not c_min > 0.0 or m == 0:
        return np.full(a.shape, math.inf)
    return np.array(
        [max(2.0 * (math.log(m) + math.log(at) - math.log(c_min) - math.log(NEGLECTED)), 0.0)
         for at in a]
    )


@njit(inline="always")
def quad(rec: Targets, t: int, dx: float, dy: float) -> float:
    """``q_it = (z_i - H x_t)^T Sigma_t^-1 (z_i - H x_t)`` for the offset ``(dx, dy)``."""
    return rec.prec[t, 0] * dx * dx + 2.0 * rec.prec[t, 1] * dx * dy + rec.prec[t, 2] * dy * dy


@njit(inline="always")
def share(rec: Targets, t: int, dx: float, dy: float) -> float:
    """``u_it = a_t e^{-q/2}`` of a point at offset ``(dx, dy) = z_i - H x_t``, 0 beyond the
    cut-off. The ``exp`` is taken for every point and the cut-off applied after it: a branch
    around it measured no faster (the points a move visits are mostly near ones)."""
    q = quad(rec, t, dx, dy)
    u = rec.a[t] * np.exp(-0.5 * q)
    return u if q <= rec.cut2[t] else 0.0

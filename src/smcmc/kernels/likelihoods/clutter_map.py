"""Poisson target + mapped clutter at kernel level: the clutter intensity varies in space.

The model is the paper's (Section "Target and Sensor Modelling") with the uniform intensity
``c = lambda_C / A_C`` replaced by a map ``c(z)`` (:class:`smcmc.models.ClutterMap`),
evaluated once per point when the scan is loaded, ``c_i = c(z_i)``:

* the term ``l_i(x) = log(lambda_X N(z_i; Hx, Sigma) + c_i)``;
* eq. (gradient) ``grad l_i = w_i Sigma^{-1} (z_i - Hx)``, ``w_i = a e^{-q_i/2} / (a e^{-q_i/2}
  + c_i)``;
* eq. (Hessian) ``H_i = -w_i Sigma^{-1} + w_i (1 - w_i) g_i g_i^T``.

Every formula is one of :mod:`smcmc.kernels.likelihoods.uniform`'s ``mixture_*`` functions, called
with the point's own ``c_i``: with every ``c_i`` equal to a uniform ``c``, each function here
performs the very operations of the uniform model's, in the same order, and gives the same bits.

The record :class:`MappedClutter` carries ``c_i`` and ``log c_i`` aligned with the scan's points
in their original order (for :func:`log_term`, :func:`grad_term`, :func:`loglik_sum`); the packed
rows (:func:`pack_points`) carry them in columns :data:`C` and :data:`LOG_C`, because the strata
step reorders the rows and the row functions must find each point's constants in its row.
"""

from __future__ import annotations

import sys
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.likelihoods import measurement
from smcmc.kernels.likelihoods.uniform import (
    FAR_EXPONENT,
    PACKED_WIDTH,
    ZX,
    ZY,
    mixture_expansion,
    mixture_gradient,
    mixture_point_bound,
    mixture_term,
    quad,
)

#: Columns of a packed row beyond the common ones: ``c_i`` and ``log c_i``.
C, LOG_C = PACKED_WIDTH, PACKED_WIDTH + 1
#: Width of this model's packed rows.
MAPPED_WIDTH = PACKED_WIDTH + 2


class MappedClutter(NamedTuple):
    """The mapped-clutter model's constants for one scan (built by
    :meth:`smcmc.models.MappedClutterLikelihood.scan_record`).

    Attributes
    ----------
    p00, p01, p11 : float
        ``Sigma^{-1}``.
    log_a : float
        ``log a``, ``a = lambda_X / (2 pi sqrt|Sigma|)`` the peak target intensity.
    c, log_c : ndarray of float64, shape (M,)
        The clutter intensity ``c(z_i)`` at each point of the scan, in the scan's order, and its
        log as :func:`smcmc.kernels.likelihoods.uniform.log_of` computes it (so that the far-point
        shortcut returns exactly what the full formula would).
    """

    p00: float
    p01: float
    p11: float
    log_a: float
    c: np.ndarray
    log_c: np.ndarray


# --- the interface of smcmc.kernels.likelihoods.measurement for MappedClutter ---------------------


@njit(inline="always")
def log_term(rec: MappedClutter, i: int, dx: float, dy: float) -> float:
    """``l_i`` for the offset ``(dx, dy) = z_i - Hx`` with the point's ``c_i``."""
    return mixture_term(
        quad(dx, dy, rec.p00, rec.p01, rec.p11), rec.log_a, rec.c[i], rec.log_c[i]
    )


@njit(inline="always")
def row_log_term(rec: MappedClutter, row: np.ndarray, dx: float, dy: float) -> float:
    """``l_i`` of a packed row, with the ``c_i`` stored in the row (rows are reordered)."""
    return mixture_term(quad(dx, dy, rec.p00, rec.p01, rec.p11), rec.log_a, row[C], row[LOG_C])


@njit(inline="always")
def grad_term(rec: MappedClutter, i: int, dx: float, dy: float) -> tuple[float, float, float]:
    """``(w_i, grad_x l_i, grad_y l_i)`` for the offset ``z_i - Hx`` (eq. (gradient))."""
    return mixture_gradient(dx, dy, rec.p00, rec.p01, rec.p11, rec.log_a, rec.log_c[i])


@njit(cache=True)
def loglik_sum(rec: MappedClutter, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> float:
    """``sum_i l_i(x)`` over all points; the hot loop of the full-data samplers.

    The uniform model's loop (:func:`smcmc.kernels.likelihoods.uniform.loglik_sum`) with the cut of
    the far-point shortcut computed per point, ``log a - log c_i + FAR_EXPONENT``: the same
    expression, so the same bits when every ``c_i`` is the uniform ``c``. A point with
    ``c_i = 0`` (which :class:`~smcmc.models.ClutterMap` refuses, but a hand-built record
    may hold) takes the closed form ``log a - q/2``, as the uniform model does without clutter.
    No fastmath, for the reason given there.
    """
    p00, p01, p11, log_a = rec.p00, rec.p01, rec.p11, rec.log_a
    cs, log_cs = rec.c, rec.log_c
    a = np.exp(log_a)
    s = 0.0
    for i in range(zx.shape[0]):
        dx = zx[i] - px
        dy = zy[i] - py
        h = 0.5 * quad(dx, dy, p00, p01, p11)
        c = cs[i]
        if c > 0.0:
            log_c = log_cs[i]
            cut = log_a - log_c + FAR_EXPONENT
            s += log_c if h > cut else np.log(a * np.exp(-h) + c)
        else:
            s += log_a - h
    return s


@njit(cache=True)
def pack_points(rec: MappedClutter, zx: np.ndarray, zy: np.ndarray) -> np.ndarray:
    """The ``(M, 10)`` packed array: coordinates, zeros, then ``c_i`` and ``log c_i``."""
    pts = np.zeros((zx.shape[0], MAPPED_WIDTH))
    for i in range(zx.shape[0]):
        pts[i, ZX] = zx[i]
        pts[i, ZY] = zy[i]
        pts[i, C] = rec.c[i]
        pts[i, LOG_C] = rec.log_c[i]
    return pts


@njit(inline="always")
def expansion_row(rec: MappedClutter, row: np.ndarray, dx: float, dy: float):
    """:func:`~smcmc.kernels.likelihoods.uniform.mixture_expansion` with the row's ``c_i``."""
    return mixture_expansion(
        dx, dy, rec.p00, rec.p01, rec.p11, row[C] > 0.0, row[LOG_C] - rec.log_a
    )


@njit(inline="always")
def point_bound(rec: MappedClutter, row: np.ndarray, d: float, rho: float, scale: float) -> float:
    """:func:`~smcmc.kernels.likelihoods.uniform.mixture_point_bound` with the row's ``c_i``; 0 for
    ``c_i = 0``, where the term is quadratic and its third derivatives vanish."""
    if row[C] <= 0.0:
        return 0.0
    return mixture_point_bound(d, rho, scale, row[LOG_C] - rec.log_a)


@njit(inline="always")
def precision(rec: MappedClutter) -> tuple[float, float, float]:
    """``Sigma^{-1}`` as ``(p00, p01, p11)``."""
    return rec.p00, rec.p01, rec.p11


@njit(cache=True)
def log_of_each(c: np.ndarray) -> np.ndarray:
    """``log c_i`` as the kernels compute it (:func:`smcmc.kernels.likelihoods.uniform.log_of`)."""
    out = np.empty(c.shape[0])
    for i in range(c.shape[0]):
        out[i] = np.log(c[i])
    return out


measurement.register(MappedClutter, sys.modules[__name__])

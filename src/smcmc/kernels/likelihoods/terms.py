"""Per-point arrays of the terms and their derivatives, for any registered measurement model.

These serve :class:`smcmc.models.TrackingModel`'s inspection methods and the tests; the samplers
use the per-point functions of :mod:`smcmc.kernels.likelihoods.measurement` inside their own loops.
The Hessian and the third derivatives are those of the family "Gaussian target points plus clutter"
(``l_i = phi_i(q_i / 2)``), whose weights ``w_i`` the models supply.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from smcmc.kernels.likelihoods.measurement import grad_term, log_term, loglik_sum, precision


@njit(cache=True)
def log_terms(rec, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> np.ndarray:
    """Every ``l_i(x)`` as an array of length ``M``."""
    out = np.empty(zx.shape[0])
    for i in range(zx.shape[0]):
        out[i] = log_term(rec, i, zx[i] - px, zy[i] - py)
    return out


@njit(cache=True)
def log_likelihood(rec, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> float:
    """``sum_i l_i(x)``, as the samplers compute it."""
    return loglik_sum(rec, zx, zy, px, py)


@njit(cache=True)
def gradients(rec, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> np.ndarray:
    """Per-point gradients ``grad_{Hx} l_i`` (paper eq. (gradient)) as an ``(M, 2)`` array."""
    out = np.empty((zx.shape[0], 2))
    for i in range(zx.shape[0]):
        _, out[i, 0], out[i, 1] = grad_term(rec, i, zx[i] - px, zy[i] - py)
    return out


@njit(cache=True)
def hessians(rec, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> np.ndarray:
    """Per-point Hessians ``d^2 l_i / d(Hx)^2`` (paper eq. (Hessian)) as an ``(M, 2, 2)`` array."""
    p00, p01, p11 = precision(rec)
    out = np.empty((zx.shape[0], 2, 2))
    for i in range(zx.shape[0]):
        dx = zx[i] - px
        dy = zy[i] - py
        w, _, _ = grad_term(rec, i, dx, dy)
        gx = p00 * dx + p01 * dy
        gy = p01 * dx + p11 * dy
        v = w * (1.0 - w)
        out[i, 0, 0] = -w * p00 + v * gx * gx
        out[i, 0, 1] = -w * p01 + v * gx * gy
        out[i, 1, 0] = out[i, 0, 1]
        out[i, 1, 1] = -w * p11 + v * gy * gy
    return out


@njit(cache=True)
def third_derivatives(rec, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> np.ndarray:
    """Per-point third derivatives ``d^3 l_i / d(Hx)^3`` as an ``(M, 2, 2, 2)`` array.

    ``l_i = phi(q/2)`` with ``phi' = -w``, ``phi'' = w(1-w)``, ``phi''' = -w(1-w)(1-2w)``, so
    with ``g = Sigma^{-1}(Hx - z)``: ``T_abc = phi''' g_a g_b g_c + phi'' (P_ab g_c + P_ac g_b
    + P_bc g_a)``. Used to test the bound of the second-order proxies' remainder.
    """
    p00, p01, p11 = precision(rec)
    p = np.empty((2, 2))
    p[0, 0], p[0, 1], p[1, 0], p[1, 1] = p00, p01, p01, p11
    out = np.empty((zx.shape[0], 2, 2, 2))
    g = np.empty(2)
    for i in range(zx.shape[0]):
        dx = px - zx[i]
        dy = py - zy[i]
        w, _, _ = grad_term(rec, i, -dx, -dy)
        d2 = w * (1.0 - w)
        d3 = -d2 * (1.0 - 2.0 * w)
        g[0] = p[0, 0] * dx + p[0, 1] * dy
        g[1] = p[1, 0] * dx + p[1, 1] * dy
        for a in range(2):
            for b in range(2):
                for c in range(2):
                    out[i, a, b, c] = d3 * g[a] * g[b] * g[c] + d2 * (
                        p[a, b] * g[c] + p[a, c] * g[b] + p[b, c] * g[a]
                    )
    return out

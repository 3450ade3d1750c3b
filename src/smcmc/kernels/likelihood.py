"""Per-measurement log-likelihood terms of the Poisson target + uniform clutter model.

Every function here owns one formula of the paper's Section "Target and Sensor Modelling":

* :func:`log_term`, the term ``l_i(x) = log(lambda_X N(z_i; Hx, Sigma) + lambda_C / A_C)``;
* :func:`gradients`, eq. (gradient) ``grad l_i = w_i Sigma^{-1} (z_i - Hx)``;
* :func:`hessians`, eq. (Hessian) ``H_i = -w_i Sigma^{-1} + w_i (1 - w_i) g_i g_i^T``,

with ``w_i = lambda_X N_i / (lambda_X N_i + c)`` the posterior probability that point ``i``
came from the target and ``g_i = Sigma^{-1}(z_i - Hx)``.

The model's constants travel as one float64 vector ``theta`` (see :data:`THETA_FIELDS`), built
once by :meth:`smcmc.models.PoissonClutterLikelihood.kernel_params`.  Positions are the first two
state components (``H = [I_2 0]``), so kernels take ``px, py`` rather than a state.

The term is evaluated as ``log(a exp(-q/2) + c)`` with ``a = lambda_X / (2 pi sqrt|Sigma|)``:
one ``exp`` and one ``log``.  For ``c > 0`` this is exact to rounding for every offset (a far
point underflows ``exp`` to 0 and gives ``log c``, which *is* its value to double precision);
for ``c = 0`` the kernels switch to the closed form ``log a - q/2``, so no ``log(0)`` appears.
A point so far that ``a e^{-q/2} + c`` rounds to ``c`` returns ``log c`` without computing the
``exp`` and the ``log`` (:data:`FAR_EXPONENT`): the same bits, at a fraction of the cost, for
most clutter points.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Order of the constants in ``theta``: precision matrix entries, ``log a``, ``c``, ``log c``.
THETA_FIELDS = ("p00", "p01", "p11", "log_a", "c", "log_c")


@njit(inline="always")
def quad(dx: float, dy: float, p00: float, p01: float, p11: float) -> float:
    """Squared Mahalanobis distance ``d^T Sigma^{-1} d`` of the offset ``d = (dx, dy)``."""
    return p00 * dx * dx + 2.0 * p01 * dx * dy + p11 * dy * dy


#: ``q/2`` beyond ``log a - log c + FAR_EXPONENT`` makes ``a e^{-q/2} < c 2^-54``: the sum
#: ``a e^{-q/2} + c`` then rounds to ``c`` and the term *is* ``log c``, bit for bit. Returning
#: ``log c`` there skips the ``exp``, whose underflow path costs twice a normal call, for most
#: clutter points. 54 ln 2 = 37.43, plus 1 of margin for the rounding of the constants.
FAR_EXPONENT = 54.0 * 0.6931471805599453 + 1.0


@njit(inline="always")
def log_term(dx: float, dy: float, theta: np.ndarray) -> float:
    """``l_i`` for the offset ``(dx, dy) = z_i - Hx`` (paper, eq. for ``l_i``)."""
    q = quad(dx, dy, theta[0], theta[1], theta[2])
    if theta[4] > 0.0:
        if 0.5 * q > theta[3] - theta[5] + FAR_EXPONENT:
            return theta[5]
        return np.log(np.exp(theta[3] - 0.5 * q) + theta[4])
    return theta[3] - 0.5 * q


@njit(cache=True)
def log_of(c: float) -> float:
    """``np.log`` as the kernels compute it: ``theta``'s ``log c`` comes from here, so that the
    far-point shortcut returns exactly what the full formula would."""
    return np.log(c)


@njit(cache=True)
def loglik_sum(zx: np.ndarray, zy: np.ndarray, px: float, py: float, theta: np.ndarray) -> float:
    """``sum_i l_i(x)`` over all points; the hot loop of the full-data samplers.

    The ``c > 0`` branch is hoisted out of the loop; far points take the exact shortcut of
    :data:`FAR_EXPONENT`. No fastmath: reassociation and contraction let LLVM round
    differently depending on where the loop is inlined, and a fresh compile then disagrees in
    the last bits with the cached one, which breaks bit-for-bit reproducibility across
    processes. The loop is bound by ``exp``
    and ``log`` anyway, not by the additions.
    """
    p00, p01, p11, log_a, c = theta[0], theta[1], theta[2], theta[3], theta[4]
    s = 0.0
    n = zx.shape[0]
    if c > 0.0:
        a = np.exp(log_a)
        log_c = theta[5]
        cut = log_a - log_c + FAR_EXPONENT
        for i in range(n):
            dx = zx[i] - px
            dy = zy[i] - py
            h = 0.5 * quad(dx, dy, p00, p01, p11)
            s += log_c if h > cut else np.log(a * np.exp(-h) + c)
    else:
        for i in range(n):
            dx = zx[i] - px
            dy = zy[i] - py
            s += log_a - 0.5 * quad(dx, dy, p00, p01, p11)
    return s


@njit(cache=True)
def log_terms(
    zx: np.ndarray, zy: np.ndarray, px: float, py: float, theta: np.ndarray
) -> np.ndarray:
    """Every ``l_i(x)`` as an array of length ``M``."""
    out = np.empty(zx.shape[0])
    for i in range(zx.shape[0]):
        out[i] = log_term(zx[i] - px, zy[i] - py, theta)
    return out


#: ``exp`` overflows to ``inf`` beyond ``log(DBL_MAX) = 709.7827``, where ``w`` is exactly 0.
EXP_OVERFLOW = 709.79


@njit(inline="always")
def target_weight(q: float, theta: np.ndarray) -> float:
    """``w = a e^{-q/2} / (a e^{-q/2} + c)``, written so that ``c = 0`` gives 1 and far gives 0.

    Where the ``exp`` would overflow, ``w`` is 0 either way: returning it directly skips the
    overflow path of ``exp``, which costs several normal calls, for most clutter points.
    """
    t = theta[5] - theta[3] + 0.5 * q
    if t > EXP_OVERFLOW:
        return 0.0
    return 1.0 / (1.0 + np.exp(t))


@njit(inline="always")
def grad_term(dx: float, dy: float, theta: np.ndarray) -> tuple[float, float, float]:
    """``(w, grad_x l_i, grad_y l_i)`` for the offset ``(dx, dy) = z_i - Hx`` (eq. (gradient))."""
    gx = theta[0] * dx + theta[1] * dy
    gy = theta[1] * dx + theta[2] * dy
    w = target_weight(quad(dx, dy, theta[0], theta[1], theta[2]), theta)
    return w, w * gx, w * gy


@njit(cache=True)
def gradients(
    zx: np.ndarray, zy: np.ndarray, px: float, py: float, theta: np.ndarray
) -> np.ndarray:
    """Per-point gradients ``grad_{Hx} l_i`` (paper eq. (gradient)) as an ``(M, 2)`` array."""
    out = np.empty((zx.shape[0], 2))
    for i in range(zx.shape[0]):
        _, out[i, 0], out[i, 1] = grad_term(zx[i] - px, zy[i] - py, theta)
    return out


@njit(cache=True)
def hessians(zx: np.ndarray, zy: np.ndarray, px: float, py: float, theta: np.ndarray) -> np.ndarray:
    """Per-point Hessians ``d^2 l_i / d(Hx)^2`` (paper eq. (Hessian)) as an ``(M, 2, 2)`` array."""
    p00, p01, p11 = theta[0], theta[1], theta[2]
    out = np.empty((zx.shape[0], 2, 2))
    for i in range(zx.shape[0]):
        dx = zx[i] - px
        dy = zy[i] - py
        w = target_weight(quad(dx, dy, p00, p01, p11), theta)
        gx = p00 * dx + p01 * dy
        gy = p01 * dx + p11 * dy
        v = w * (1.0 - w)
        out[i, 0, 0] = -w * p00 + v * gx * gx
        out[i, 0, 1] = -w * p01 + v * gx * gy
        out[i, 1, 0] = out[i, 0, 1]
        out[i, 1, 1] = -w * p11 + v * gy * gy
    return out


@njit(cache=True)
def third_derivatives(
    zx: np.ndarray, zy: np.ndarray, px: float, py: float, theta: np.ndarray
) -> np.ndarray:
    """Per-point third derivatives ``d^3 l_i / d(Hx)^3`` as an ``(M, 2, 2, 2)`` array.

    ``l_i = phi(q/2)`` with ``phi' = -w``, ``phi'' = w(1-w)``, ``phi''' = -w(1-w)(1-2w)``, so
    with ``g = Sigma^{-1}(Hx - z)``: ``T_abc = phi''' g_a g_b g_c + phi'' (P_ab g_c + P_ac g_b
    + P_bc g_a)``. Used to test the bound of the second-order proxies' remainder.
    """
    p = np.empty((2, 2))
    p[0, 0], p[0, 1], p[1, 0], p[1, 1] = theta[0], theta[1], theta[1], theta[2]
    out = np.empty((zx.shape[0], 2, 2, 2))
    g = np.empty(2)
    for i in range(zx.shape[0]):
        dx = px - zx[i]
        dy = py - zy[i]
        w = target_weight(quad(dx, dy, theta[0], theta[1], theta[2]), theta)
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

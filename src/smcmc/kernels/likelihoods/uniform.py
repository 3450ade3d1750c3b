"""The Poisson target + uniform clutter model at kernel level, and the formulas it shares.

Per point (paper, Section "Target and Sensor Modelling"):

* the term ``l_i(x) = log(lambda_X N(z_i; Hx, Sigma) + c)``, ``c = lambda_C / A_C``;
* eq. (gradient) ``grad l_i = w_i Sigma^{-1} (z_i - Hx)``;
* eq. (Hessian) ``H_i = -w_i Sigma^{-1} + w_i (1 - w_i) g_i g_i^T``,

with ``w_i = lambda_X N_i / (lambda_X N_i + c)`` the posterior probability that point ``i``
came from the target and ``g_i = Sigma^{-1}(z_i - Hx)``.

The ``mixture_*`` functions own these formulas for a clutter intensity given per call, so every
model of the family "Gaussian target points plus clutter of intensity ``c_i``" (this module's
uniform ``c``, :mod:`smcmc.kernels.likelihoods.clutter_map`'s ``c(z_i)``) computes them in one
place. This module's record :class:`UniformClutter` and the functions after it implement the
interface of :mod:`smcmc.kernels.likelihoods.measurement` for the uniform model.

The term is evaluated as ``log(a exp(-q/2) + c)`` with ``a = lambda_X / (2 pi sqrt|Sigma|)``:
one ``exp`` and one ``log``.  For ``c > 0`` this is exact to rounding for every offset (a far
point underflows ``exp`` to 0 and gives ``log c``, which *is* its value to double precision);
for ``c = 0`` the kernels switch to the closed form ``log a - q/2``, so no ``log(0)`` appears.
A point so far that ``a e^{-q/2} + c`` rounds to ``c`` returns ``log c`` without computing the
``exp`` and the ``log`` (:data:`FAR_EXPONENT`): the same bits, at a fraction of the cost, for
most clutter points.
"""

from __future__ import annotations

import math
import sys
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.likelihoods import measurement

#: Columns of the packed point array (:mod:`smcmc.kernels.subsampling.proxy`): ``z``, the gradient
#: and the Hessian rows at the expansion point, and the cached term of the current state.
ZX, ZY, GX, GY, HXX, HXY, HYY, CACHED = range(8)
PACKED_WIDTH = 8


class UniformClutter(NamedTuple):
    """The uniform model's constants (built by
    :meth:`smcmc.models.PoissonClutterLikelihood.kernel_record`).

    Attributes
    ----------
    p00, p01, p11 : float
        ``Sigma^{-1}``.
    log_a : float
        ``log a``, ``a = lambda_X / (2 pi sqrt|Sigma|)`` the peak target intensity.
    c, log_c : float
        The clutter intensity ``lambda_C / A_C`` and its log (``-inf`` for ``c = 0``).
    """

    p00: float
    p01: float
    p11: float
    log_a: float
    c: float
    log_c: float


@njit(inline="always")
def quad(dx: float, dy: float, p00: float, p01: float, p11: float) -> float:
    """Squared Mahalanobis distance ``d^T Sigma^{-1} d`` of the offset ``d = (dx, dy)``."""
    return p00 * dx * dx + 2.0 * p01 * dx * dy + p11 * dy * dy


#: ``q/2`` beyond ``log a - log c + FAR_EXPONENT`` makes ``a e^{-q/2} < c 2^-54``: the sum
#: ``a e^{-q/2} + c`` then rounds to ``c`` and the term *is* ``log c``, bit for bit. Returning
#: ``log c`` there skips the ``exp``, whose underflow path costs twice a normal call, for most
#: clutter points. 54 ln 2 = 37.43, plus 1 of margin for the rounding of the constants.
FAR_EXPONENT = 54.0 * 0.6931471805599453 + 1.0


@njit(cache=True)
def log_of(c: float) -> float:
    """``np.log`` as the kernels compute it: a record's ``log c`` comes from here, so that the
    far-point shortcut returns exactly what the full formula would."""
    return np.log(c)


@njit(inline="always")
def mixture_term(q: float, log_a: float, c: float, log_c: float) -> float:
    """``log(a e^{-q/2} + c)`` for the squared whitened distance ``q`` (the term ``l_i``)."""
    if c > 0.0:
        if 0.5 * q > log_a - log_c + FAR_EXPONENT:
            return log_c
        return np.log(np.exp(log_a - 0.5 * q) + c)
    return log_a - 0.5 * q


#: ``exp`` overflows to ``inf`` beyond ``log(DBL_MAX) = 709.7827``, where ``w`` is exactly 0.
EXP_OVERFLOW = 709.79


@njit(inline="always")
def mixture_weight(q: float, log_a: float, log_c: float) -> float:
    """``w = a e^{-q/2} / (a e^{-q/2} + c)``, written so that ``c = 0`` gives 1 and far gives 0.

    Where the ``exp`` would overflow, ``w`` is 0 either way: returning it directly skips the
    overflow path of ``exp``, which costs several normal calls, for most clutter points.
    """
    t = log_c - log_a + 0.5 * q
    if t > EXP_OVERFLOW:
        return 0.0
    return 1.0 / (1.0 + np.exp(t))


@njit(inline="always")
def mixture_gradient(
    dx: float, dy: float, p00: float, p01: float, p11: float, log_a: float, log_c: float
) -> tuple[float, float, float]:
    """``(w, grad_x l_i, grad_y l_i)`` for the offset ``z_i - Hx`` (eq. (gradient))."""
    gx = p00 * dx + p01 * dy
    gy = p01 * dx + p11 * dy
    w = mixture_weight(quad(dx, dy, p00, p01, p11), log_a, log_c)
    return w, w * gx, w * gy


#: Beyond ``t = log(c/a) + q/2 > FAR_WEIGHT`` a point's weight ``w < e^-40 = 4e-18`` and its
#: share of the log-likelihood above ``log c`` is as small: an expansion stores its rows as zeros
#: without an ``exp``. The remainder bounds cover the neglected terms many times over
#: (:data:`smcmc.kernels.subsampling.proxy.ROUNDING_SLACK`).
FAR_WEIGHT = 40.0


@njit(inline="always")
def mixture_expansion(
    dx: float, dy: float, p00: float, p01: float, p11: float, clutter: bool, offset: float
):
    """What an expansion stores for the offset ``(dx, dy) = z_i - e`` (expansion step).

    ``offset = log(c / a)``; ``clutter`` is ``c > 0``. Returns ``(near, l, w, g_x, g_y, H_xx,
    H_xy, H_yy)``: ``near`` False for a point beyond :data:`FAR_WEIGHT` (the rest is then 0);
    ``l = l_i - log c`` (``l_i - log a`` without clutter); ``grad l_i = w v`` and
    ``H_i = w (1 - w) v v^T - w Sigma^{-1}`` with ``v = Sigma^{-1}(z_i - e)`` (paper eqs.
    (gradient) and (Hessian)). One ``exp`` and one ``log1p``.
    """
    q = quad(dx, dy, p00, p01, p11)
    if clutter:
        t = offset + 0.5 * q
        if t > FAR_WEIGHT:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        # w = 1 / (1 + e^t) and l_i - log c = log(1 + e^-t), without overflow either way.
        if t >= 0.0:
            r = math.exp(-t)
            w = r / (1.0 + r)
            lik = math.log1p(r)
        else:
            r = math.exp(t)
            w = 1.0 / (1.0 + r)
            lik = math.log1p(r) - t
    else:
        w = 1.0
        lik = -(0.5 * q)
    v0 = p00 * dx + p01 * dy
    v1 = p01 * dx + p11 * dy
    u = w * (1.0 - w)
    return (
        True, lik, w, w * v0, w * v1, u * v0 * v0 - w * p00, u * v0 * v1 - w * p01,
        u * v1 * v1 - w * p11,
    )


@njit(inline="always")
def mixture_point_bound(d: float, rho: float, scale: float, log_kappa: float) -> float:
    """The third-derivative bound of a point at whitened distance ``d`` from ``e``, over every
    position within whitened distance ``rho`` of ``e`` (``log_kappa = log(c / a)``): with the
    point's ``r_lo, r_hi = d -+ rho``, ``|tau (3 - (1 - 2w) tau^2)| <= 3 r + r^3`` and
    ``w (1 - w) <= min(w, 1 - w)``, ``w`` decreasing in ``r``, so ``T_i = lam_max^{3/2}
    min(w(r_lo), 1 - w(r_hi)) (3 r_hi + r_hi^3)`` (the fast sampler's strata)."""
    lo = max(d - rho, 0.0)
    hi = d + rho
    w_lo = 1.0 / (1.0 + math.exp(min(log_kappa + 0.5 * lo * lo, 700.0)))
    one_minus_w_hi = 1.0 / (1.0 + math.exp(max(-(log_kappa + 0.5 * hi * hi), -700.0)))
    return scale * min(w_lo, one_minus_w_hi) * hi * (3.0 + hi * hi)


# --- the interface of smcmc.kernels.likelihoods.measurement for UniformClutter --------------------


@njit(inline="always")
def log_term(rec: UniformClutter, i: int, dx: float, dy: float) -> float:
    """``l_i`` for the offset ``(dx, dy) = z_i - Hx`` (paper, eq. for ``l_i``)."""
    return mixture_term(quad(dx, dy, rec.p00, rec.p01, rec.p11), rec.log_a, rec.c, rec.log_c)


@njit(inline="always")
def row_log_term(rec: UniformClutter, row: np.ndarray, dx: float, dy: float) -> float:
    """``l_i`` of a packed row: the same as :func:`log_term`, the clutter being uniform."""
    return mixture_term(quad(dx, dy, rec.p00, rec.p01, rec.p11), rec.log_a, rec.c, rec.log_c)


@njit(inline="always")
def grad_term(rec: UniformClutter, i: int, dx: float, dy: float) -> tuple[float, float, float]:
    """``(w, grad_x l_i, grad_y l_i)`` for the offset ``z_i - Hx`` (eq. (gradient))."""
    return mixture_gradient(dx, dy, rec.p00, rec.p01, rec.p11, rec.log_a, rec.log_c)


@njit(cache=True)
def loglik_sum(rec: UniformClutter, zx: np.ndarray, zy: np.ndarray, px: float, py: float) -> float:
    """``sum_i l_i(x)`` over all points; the hot loop of the full-data samplers.

    The ``c > 0`` branch is hoisted out of the loop; far points take the exact shortcut of
    :data:`FAR_EXPONENT`. No fastmath: reassociation and contraction let LLVM round
    differently depending on where the loop is inlined, and a fresh compile then disagrees in
    the last bits with the cached one, which breaks bit-for-bit reproducibility across
    processes. The loop is bound by ``exp`` and ``log`` anyway, not by the additions.
    """
    p00, p01, p11, log_a, c = rec.p00, rec.p01, rec.p11, rec.log_a, rec.c
    s = 0.0
    n = zx.shape[0]
    if c > 0.0:
        a = np.exp(log_a)
        log_c = rec.log_c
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
def pack_points(rec: UniformClutter, zx: np.ndarray, zy: np.ndarray) -> np.ndarray:
    """The ``(M, 8)`` packed array with the coordinates filled in and the rest zero."""
    pts = np.zeros((zx.shape[0], PACKED_WIDTH))
    for i in range(zx.shape[0]):
        pts[i, ZX] = zx[i]
        pts[i, ZY] = zy[i]
    return pts


@njit(inline="always")
def expansion_row(rec: UniformClutter, row: np.ndarray, dx: float, dy: float):
    """:func:`mixture_expansion` with the uniform ``c``."""
    return mixture_expansion(
        dx, dy, rec.p00, rec.p01, rec.p11, rec.c > 0.0, rec.log_c - rec.log_a
    )


@njit(inline="always")
def point_bound(rec: UniformClutter, row: np.ndarray, d: float, rho: float, scale: float) -> float:
    """:func:`mixture_point_bound` with the uniform ``c``; 0 without clutter, where the terms
    are quadratic and every remainder vanishes."""
    if rec.c <= 0.0:
        return 0.0
    return mixture_point_bound(d, rho, scale, rec.log_c - rec.log_a)


@njit(inline="always")
def precision(rec: UniformClutter) -> tuple[float, float, float]:
    """``Sigma^{-1}`` as ``(p00, p01, p11)``."""
    return rec.p00, rec.p01, rec.p11


measurement.register(UniformClutter, sys.modules[__name__])

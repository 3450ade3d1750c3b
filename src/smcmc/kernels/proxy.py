"""Taylor proxies of the terms ``l_i`` around an expansion point, stored one cache line a point.

The second-order proxy of Bardenet, Doucet & Holmes (JMLR 2017, Section 7) around ``e``,

    l_i(x) ~ l_i(e) + g_i^T h + h^T H_i h / 2,          h = Hx - e,

gives for a move ``x -> x*`` (offsets ``h``, ``k`` from ``e``) the proxy difference

    p_i = g_i^T (k - h) + (k^T H_i k - h^T H_i h) / 2 = sum_j P_ij c_j

with the five per-point numbers ``P_i = [g_x, g_y, H_xx, H_xy, H_yy]`` and the move's five
coefficients ``c = [k_x - h_x, k_y - h_y, (k_x^2 - h_x^2)/2, k_x k_y - h_x h_y,
(k_y^2 - h_y^2)/2]``. The sum over all points is the same dot product with the column sums, so
it costs O(1) per move; the first-order proxy of the paper (eq. (proxycalc)) is the special case
with the last three coefficients zero.

Points travel as rows of one ``(M, 8)`` array, ``[z_x, z_y, g_x, g_y, H_xx, H_xy, H_yy,
cached l_i]``: a randomly drawn point then costs one 64-byte cache line instead of eight
scattered loads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smcmc.kernels.likelihood import quad

#: Columns of the packed point array.
ZX, ZY, GX, GY, HXX, HXY, HYY, CACHED = range(8)
PACKED_WIDTH = 8

#: Slack added to every range bound: the terms are computed in floating point, and a bound of
#: exactly 0 (second-order proxies without clutter) must still cover their rounding, which for
#: terms of magnitude below 1e3 is under 1e-12.
ROUNDING_SLACK = 1e-9


@njit(cache=True)
def pack_points(zx: np.ndarray, zy: np.ndarray) -> np.ndarray:
    """The ``(M, 8)`` packed array with the coordinates filled in and the rest zero."""
    pts = np.zeros((zx.shape[0], PACKED_WIDTH))
    for i in range(zx.shape[0]):
        pts[i, ZX] = zx[i]
        pts[i, ZY] = zy[i]
    return pts


#: Beyond ``t = log(c/a) + q/2 > FAR_WEIGHT`` a point's weight ``w < e^-40 = 4e-18`` and its
#: share of the log-likelihood above ``log c`` is as small: its rows are stored as zeros without
#: an ``exp``. The remainder bounds cover the neglected terms many times over
#: (:data:`ROUNDING_SLACK`).
FAR_WEIGHT = 40.0


@njit(cache=True)
def expand(
    pts: np.ndarray, e0: float, e1: float, theta: np.ndarray, sums: np.ndarray
) -> tuple[float, float]:
    """Write every point's gradient and Hessian at ``e`` into ``pts`` and their sums into ``sums``.

    ``grad l_i = w_i v_i`` and ``H_i = w_i (1 - w_i) v_i v_i^T - w_i Sigma^{-1}`` with
    ``v_i = Sigma^{-1}(z_i - e)`` (paper eqs. (gradient) and (Hessian)): one ``exp`` and one
    ``log1p`` a point near ``e``, nothing for far ones (:data:`FAR_WEIGHT`).

    Returns
    -------
    loglik : ``sum_i l_i(e)`` less a constant (``M log c``, or ``M log a`` without clutter), for
        comparing positions of the same scan (:mod:`smcmc.kernels.mode`).
    sum_w : ``sum_i w_i``, the expected number of target points.
    """
    p00, p01, p11 = theta[0], theta[1], theta[2]
    clutter = theta[4] > 0.0
    offset = theta[5] - theta[3]  # log(c / a)
    s = np.zeros(5)
    lik = 0.0
    sw = 0.0
    for i in range(pts.shape[0]):
        dx = pts[i, ZX] - e0
        dy = pts[i, ZY] - e1
        q = quad(dx, dy, p00, p01, p11)
        if clutter:
            t = offset + 0.5 * q
            if t > FAR_WEIGHT:
                for c in range(GX, CACHED):
                    pts[i, c] = 0.0
                continue
            # w = 1 / (1 + e^t) and l_i - log c = log(1 + e^-t), without overflow either way.
            if t >= 0.0:
                r = math.exp(-t)
                w = r / (1.0 + r)
                lik += math.log1p(r)
            else:
                r = math.exp(t)
                w = 1.0 / (1.0 + r)
                lik += math.log1p(r) - t
        else:
            w = 1.0
            lik -= 0.5 * q
        sw += w
        v0 = p00 * dx + p01 * dy
        v1 = p01 * dx + p11 * dy
        u = w * (1.0 - w)
        g0, g1 = w * v0, w * v1
        h00 = u * v0 * v0 - w * p00
        h01 = u * v0 * v1 - w * p01
        h11 = u * v1 * v1 - w * p11
        pts[i, GX], pts[i, GY] = g0, g1
        pts[i, HXX], pts[i, HXY], pts[i, HYY] = h00, h01, h11
        s[0] += g0
        s[1] += g1
        s[2] += h00
        s[3] += h01
        s[4] += h11
    sums[:] = s
    return lik, sw


@njit(inline="always")
def move_coefficients(
    order: int, x0: float, x1: float, xs0: float, xs1: float, e0: float, e1: float,
    out: np.ndarray,
) -> None:
    """The five coefficients ``c`` of the move ``x -> x*`` around ``e`` (module docstring)."""
    h0, h1 = x0 - e0, x1 - e1
    k0, k1 = xs0 - e0, xs1 - e1
    out[0] = k0 - h0
    out[1] = k1 - h1
    if order == 2:
        out[2] = 0.5 * (k0 * k0 - h0 * h0)
        out[3] = k0 * k1 - h0 * h1
        out[4] = 0.5 * (k1 * k1 - h1 * h1)
    else:
        out[2] = out[3] = out[4] = 0.0


@njit(inline="always")
def proxy_sum(sums: np.ndarray, coef: np.ndarray) -> float:
    """``sum_i p_i`` from the stored column sums: O(1)."""
    return (
        sums[0] * coef[0] + sums[1] * coef[1] + sums[2] * coef[2] + sums[3] * coef[3]
        + sums[4] * coef[4]
    )


@njit(inline="always")
def residual_range(
    order: int, bound: float, x0: float, x1: float, xs0: float, xs1: float, e0: float, e1: float,
) -> float:
    """Upper bound on ``max_i r_i - min_i r_i``, ``r_i = l_i(x*) - l_i(x) - p_i``.

    Each ``r_i`` is ``B_i(x*) - B_i(x)`` with ``B_i`` the Taylor remainder of order ``order``
    around ``e``. Two bounds hold and the smaller is used, so every ``|r_i| <= b``:

    * order 1, ``bound = Y`` (paper eq. (UB)): ``|B| <= Y |h|^2 / 2``, and along the segment
      ``|grad B| <= Y |h|``, so ``b = min(Y (|h|^2 + |k|^2) / 2, Y |k - h| max(|h|, |k|))``;
    * order 2, ``bound = T`` (:attr:`~smcmc.models.PoissonClutterLikelihood.
      third_derivative_bound`): ``|B| <= T |h|^3 / 6`` and ``|grad B| <= T |h|^2 / 2``, so
      ``b = min(T (|h|^3 + |k|^3) / 6, T |k - h| max(|h|, |k|)^2 / 2)``.

    The second form is the one that pays for small local moves: it shrinks with the step. The
    range is ``2 b`` plus :data:`ROUNDING_SLACK`.
    """
    nh = math.sqrt((x0 - e0) ** 2 + (x1 - e1) ** 2)
    nk = math.sqrt((xs0 - e0) ** 2 + (xs1 - e1) ** 2)
    step = math.sqrt((xs0 - x0) ** 2 + (xs1 - x1) ** 2)
    far = max(nh, nk)
    if order == 2:
        b = bound * min((nh**3 + nk**3) / 6.0, 0.5 * step * far * far)
    else:
        b = bound * min(0.5 * (nh * nh + nk * nk), step * far)
    return 2.0 * b + ROUNDING_SLACK


@njit(cache=True)
def point_bounds(
    pts: np.ndarray, e0: float, e1: float, theta: np.ndarray, lam_max: float, radius: float,
    out: np.ndarray,
) -> None:
    """Per-point third-derivative bounds ``T_i`` valid for every position within ``radius`` of
    ``e`` (Euclidean, in position space).

    For such a position the whitened distance to ``z_i`` lies in ``[r_lo, r_hi] = [d_i - rho,
    d_i + rho]`` with ``d_i`` the whitened distance of ``e`` and ``rho = radius
    sqrt(lam_max)``. In the notation of
    :attr:`~smcmc.models.PoissonClutterLikelihood.third_derivative_bound`,
    ``|tau (3 - (1 - 2w) tau^2)| <= 3 r + r^3`` and ``w (1 - w) <= min(w, 1 - w)`` with ``w``
    decreasing in ``r``, so

        T_i = lam_max^{3/2} min(w(r_lo), 1 - w(r_hi)) (3 r_hi + r_hi^3).

    Cruder than the global ``T`` near the clutter/target transition, but orders of magnitude
    smaller for the points well inside the target's peak and for far clutter, which are most
    points: those go to the subsampled stratum, the few others are summed exactly.
    """
    if theta[4] <= 0.0:
        out[:] = 0.0  # no clutter: the terms are quadratic and every remainder vanishes
        return
    log_kappa = theta[5] - theta[3]
    rho = radius * math.sqrt(lam_max)
    scale = lam_max**1.5
    for i in range(pts.shape[0]):
        dx = pts[i, ZX] - e0
        dy = pts[i, ZY] - e1
        d = math.sqrt(quad(dx, dy, theta[0], theta[1], theta[2]))
        lo = max(d - rho, 0.0)
        hi = d + rho
        w_lo = 1.0 / (1.0 + math.exp(min(log_kappa + 0.5 * lo * lo, 700.0)))
        one_minus_w_hi = 1.0 / (1.0 + math.exp(max(-(log_kappa + 0.5 * hi * hi), -700.0)))
        out[i] = scale * min(w_lo, one_minus_w_hi) * hi * (3.0 + hi * hi)


@njit(cache=True)
def split_exact(
    pts: np.ndarray, cache_gen: np.ndarray, tb: np.ndarray, bound: float, budget: float,
) -> tuple[int, float]:
    """Choose the exactly-summed stratum and move its rows to the front of ``pts``.

    Candidate strata are ``{i : T_i > bound 2^-j}``, ``j = 0 .. 40``; the one minimising
    ``|E| + budget 2^-j`` is kept, where ``budget`` estimates the points a second stage would
    draw with the global bound (the sampled stratum's draws shrink in proportion to its bound).
    The choice affects speed only: every decision stays valid. Rows keep their cache entries.

    Returns
    -------
    n_exact : rows ``[0, n_exact)`` are summed exactly.
    rest_bound : ``max T_i`` over the other rows (``<= bound``).
    """
    m = pts.shape[0]
    counts = np.zeros(42, dtype=np.int64)
    for i in range(m):
        t = min(tb[i], bound)
        if t <= 0.0:
            j = 41
        else:
            # T_i in (bound 2^-(j+1), bound 2^-j]; int() keeps numba's typing integral
            j = min(41, int(math.floor(-math.log2(t / bound))))  # noqa: RUF046
        counts[j] += 1
    best_j = -1
    best = budget  # j = -1: no exact stratum, the global bound
    above = 0
    for j in range(41):
        above += counts[j]  # points with T_i > bound 2^-(j+1)
        cost = above + budget * 2.0 ** (-(j + 1))
        if cost < best:
            best, best_j = cost, j
    if best_j < 0:
        return 0, bound
    cut = bound * 2.0 ** (-(best_j + 1))
    n = 0
    rest = 0.0
    for i in range(m):
        if min(tb[i], bound) > cut:
            if i != n:
                for c in range(PACKED_WIDTH):
                    tmp = pts[n, c]
                    pts[n, c] = pts[i, c]
                    pts[i, c] = tmp
                g = cache_gen[n]
                cache_gen[n] = cache_gen[i]
                cache_gen[i] = g
                tt = tb[n]
                tb[n] = tb[i]
                tb[i] = tt
            n += 1
        else:
            rest = max(rest, min(tb[i], bound))
    return n, rest

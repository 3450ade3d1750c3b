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

Points travel as rows of one ``(M, W)`` array, ``[z_x, z_y, g_x, g_y, H_xx, H_xy, H_yy,
cached l_i, ...]``, built by the model's ``pack_points``: for the uniform model ``W = 8``, and a
randomly drawn point then costs one 64-byte cache line instead of eight scattered loads. A model
with per-point constants keeps them in the columns after these (a clutter map's:
:mod:`smcmc.kernels.likelihoods.clutter_map`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from smcmc.kernels.likelihoods.measurement import expansion_row
from smcmc.kernels.likelihoods.uniform import CACHED, GX, GY, HXX, HXY, HYY, ZX, ZY

#: Slack added to every range bound: the terms are computed in floating point, and a bound of
#: exactly 0 (second-order proxies without clutter) must still cover their rounding, which for
#: terms of magnitude below 1e3 is under 1e-12.
ROUNDING_SLACK = 1e-9


@njit(cache=True)
def expand(rec, pts: np.ndarray, e0: float, e1: float, sums: np.ndarray) -> tuple[float, float]:
    """Write every point's gradient and Hessian at ``e`` into ``pts`` and their sums into ``sums``.

    The model's :func:`~smcmc.kernels.likelihoods.measurement.expansion_row` gives each row's
    numbers (paper eqs. (gradient) and (Hessian)): one ``exp`` and one ``log1p`` a point near ``e``,
    nothing for far ones, whose rows are stored as zeros.

    Returns
    -------
    loglik : ``sum_i l_i(e)`` less a constant (``M log c``, or ``M log a`` without clutter, for
        the uniform model), for comparing positions of the same scan
        (:mod:`smcmc.kernels.chain.mode`).
    sum_w : ``sum_i w_i``, the expected number of target points.
    """
    s = np.zeros(5)
    lik = 0.0
    sw = 0.0
    for i in range(pts.shape[0]):
        row = pts[i]
        near, li, w, g0, g1, h00, h01, h11 = expansion_row(rec, row, row[ZX] - e0, row[ZY] - e1)
        if not near:
            for c in range(GX, CACHED):
                row[c] = 0.0
            continue
        lik += li
        sw += w
        row[GX], row[GY] = g0, g1
        row[HXX], row[HXY], row[HYY] = h00, h01, h11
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




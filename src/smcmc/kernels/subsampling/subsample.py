"""The adaptive subsampling routine (paper, Algorithm 3) and its pieces.

One MH decision compares the full-data mean log-likelihood ratio ``Lambda^{M}`` with a
threshold ``psi``. The routine draws points without replacement in growing batches, keeps the
running mean ``Lambda`` and variance ``V`` of the *proxy-corrected* terms

    r_i = l_i(x*) - l_i(x) - wp_i,      wp_i = grad l_i(x+)^T H (x* - x)     (eq. proxycalc)

and stops at look ``w`` as soon as the empirical Bernstein bound (Audibert et al. 2009)

    c = sqrt(2 V log(3/delta_w) / S) + 3 R log(3/delta_w) / S,   delta_w = (p-1)/(p w^p) delta

separates ``Lambda + (1/M) sum_i wp_i`` from ``psi``, or when ``S = M`` (then the decision is
exact). ``R`` bounds the range of the ``r_i`` over *all* ``M`` points without looking at them:
see :func:`range_bound`. The proxy sum over all points is ``G^T H(x* - x)`` with ``G`` the stored
gradient sum, so no step of a decision costs ``O(M)``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.likelihoods.measurement import grad_term, log_term

#: Range-bound modes (:func:`range_bound`).
BOUND_TAYLOR, BOUND_DATA_FREE, BOUND_TIGHTER = 0, 1, 2
BOUND_MODES = {"taylor": BOUND_TAYLOR, "data-free": BOUND_DATA_FREE, "tighter": BOUND_TIGHTER}

#: Uniforms drawn per refill of the bulk buffer used for the without-replacement draws.
UNIFORM_BLOCK = 4096
#: Slots of :attr:`SubsampleWork.cursor`: the read position in the uniform buffer, and the
#: generation that marks the cached terms of the current state as valid.
UPOS, GEN = 0, 1


class SubsampleWork(NamedTuple):
    """Buffers of the subsampled decisions of one scan, made once by :func:`subsample_work`.

    A NamedTuple of arrays: passing it to a compiled function costs what passing its arrays
    does, and the arrays stay writable. The record itself is immutable, so the two scalars that
    change between decisions live in the small array :attr:`cursor`.

    Attributes
    ----------
    perm : (M,) int64
        Index permutation; positions ``[0, S)`` hold the points drawn by the last decision. It
        persists between decisions: a partial Fisher-Yates shuffle from any permutation is
        uniform.
    uniforms : (B,) float64
        Bulk buffer of uniforms, refilled from the generator when it is used up.
    cursor : (2,) int64
        ``cursor[UPOS]``: the next unread position of :attr:`uniforms` (``B`` when a refill is
        due); ``cursor[GEN]``: the cache generation, see :attr:`cache_gen`.
    cache_val : (M,) float64
        Cached terms ``l_i(x)`` of the current state (:func:`decide`).
    cache_gen : (M,) int64
        ``cache_gen[i] == cursor[GEN]`` where the cached term of point ``i`` is valid.
    prop_buf : (M,) float64
        Terms ``l_i(x*)`` of the proposal in draw order.
    rbuf : (M,) float64
        Residuals ``r_i`` in draw order.
    """

    perm: np.ndarray
    uniforms: np.ndarray
    cursor: np.ndarray
    cache_val: np.ndarray
    cache_gen: np.ndarray
    prop_buf: np.ndarray
    rbuf: np.ndarray


class Decision(NamedTuple):
    """What one subsampled MH decision is asked: move ``x -> x*`` against ``psi``.

    Attributes
    ----------
    x0, x1 : float
        Position of the current state ``x``.
    xs0, xs1 : float
        Position of the proposal ``x*``.
    psi : float
        The threshold ``psi`` in mean form (``M psi`` divided by ``M``).
    rng_bound : float
        ``R``, the range bound of the residuals (:func:`range_bound`).
    proxy_mean : float
        ``(1/M) sum_i wp_i``, the proxies' mean over all points.
    """

    x0: float
    x1: float
    xs0: float
    xs1: float
    psi: float
    rng_bound: float
    proxy_mean: float


class Stopping(NamedTuple):
    """The stopping rule's constants (paper, Section "Parameters").

    Attributes
    ----------
    delta : float
        Total error probability ``delta`` of a decision.
    gamma : float
        Batch growth factor, ``b <- ceil(gamma S)``.
    p : float
        Exponent of the per-look split ``delta_w = (p - 1) / (p w^p) delta``.
    """

    delta: float
    gamma: float
    p: float


class Schedule(NamedTuple):
    """Batch ends and ``log(3 / delta_w)`` of every look, from :func:`look_schedule`.

    Attributes
    ----------
    ends : (W,) int64
        ``S_1 < S_2 < ... < S_W = M``.
    logs : (W,) float64
        ``log(3 / delta_w)`` for ``w = 1 .. W``.
    """

    ends: np.ndarray
    logs: np.ndarray


class Verdict(NamedTuple):
    """The outcome of one subsampled decision.

    Attributes
    ----------
    accept : bool
        ``Lambda + proxy_mean > psi``.
    size : int
        Points drawn, ``S_{m,k}``.
    looks : int
        Batches looked at, ``w``.
    evaluations : int
        Terms ``l_i`` computed (cache hits excluded).
    """

    accept: bool
    size: int
    looks: int
    evaluations: int


@njit(cache=True)
def subsample_work(m: int, block: int = UNIFORM_BLOCK) -> SubsampleWork:
    """A fresh :class:`SubsampleWork` for ``m`` points: identity permutation, an empty uniform
    buffer (refilled at the first draw), every cached term invalid."""
    cursor = np.zeros(2, dtype=np.int64)
    cursor[UPOS] = block
    return SubsampleWork(
        np.arange(m), np.empty(block), cursor, np.empty(m),
        np.full(m, -1, dtype=np.int64), np.empty(m), np.empty(m),
    )


@njit(inline="always")
def look_delta(w: int, delta: float, p: float) -> float:
    """``delta_w = (p - 1) / (p w^p) delta``; ``sum_{w >= 1} delta_w <= delta`` for ``p > 1``."""
    return (p - 1.0) / (p * w**p) * delta


@njit(inline="always")
def bernstein_radius(var: float, s: int, rng_bound: float, delta_w: float) -> float:
    """Empirical Bernstein half-width ``c`` (paper eq. (ct)) for ``s`` draws of variance ``var``."""
    log_term_ = math.log(3.0 / delta_w)
    return math.sqrt(2.0 * var * log_term_ / s) + 3.0 * rng_bound * log_term_ / s


@njit(inline="always")
def merge_batch(
    rbuf: np.ndarray, s: int, b: int, bsum: float, mean: float, m2: float
) -> tuple[float, float]:
    """Merge the batch ``rbuf[s:b]`` (sum ``bsum``) into the running mean and sum of squared
    deviations of ``rbuf[:s]``: Chan et al.'s pairwise update, one division per look rather
    than per point, and as stable as Welford's recursion."""
    nb = b - s
    bmean = bsum / nb
    bm2 = 0.0
    for t in range(s, b):
        dev = rbuf[t] - bmean
        bm2 += dev * dev
    diff = bmean - mean
    return mean + diff * nb / b, m2 + bm2 + diff * diff * s * nb / b


@njit(inline="always")
def range_bound(
    mode: int, hess_bound: float, span: float, x: tuple, xs: tuple, e: tuple, gspan: tuple,
) -> float:
    """Upper bound on ``max_i r_i - min_i r_i`` for the move ``x -> x*`` (positions ``Hx``,
    ``Hx*``, and ``e = x+``, as pairs; ``gspan`` the stored gradients' extents in x and y).

    * Taylor (paper eq. (UB)): the first-order remainder ``B(x)`` at distance ``h`` from the
      expansion point ``x+`` obeys ``|B| <= Y h^2 / 2`` (Taylor-Lagrange), and every ``r_i`` is
      ``B_i(x*) - B_i(x)``, so ``R <= Y (|H(x - x+)|^2 + |H(x* - x+)|^2)``.
    * Data-free: every ``l_i`` lies in ``[log c, log(a + c)]`` (width ``span``), so
      ``l_i(x*) - l_i(x)`` spans at most ``2 span``; the proxies ``g_i^T d`` span at most
      ``|d_x| gspan_x + |d_y| gspan_y`` with ``gspan`` the extent of the stored gradients.
      It wins when the move is far from ``x+`` (Taylor grows quadratically) or ``Sigma`` is
      peaked (``Y`` is large); Taylor wins for local moves near ``x+``.
    """
    x0, x1 = x
    xs0, xs1 = xs
    e0, e1 = e
    gspan0, gspan1 = gspan
    d0, d1 = xs0 - x0, xs1 - x1
    taylor = hess_bound * ((x0 - e0) ** 2 + (x1 - e1) ** 2 + (xs0 - e0) ** 2 + (xs1 - e1) ** 2)
    if mode == 0:
        return taylor
    free = 2.0 * span + abs(d0) * gspan0 + abs(d1) * gspan1
    if mode == 1:
        return free
    return min(taylor, free)


@njit(cache=True)
def decide(
    rec, zx: np.ndarray, zy: np.ndarray, gx: np.ndarray, gy: np.ndarray,
    q: Decision, rule: Stopping, ws: SubsampleWork, use_cache: bool, rng,
) -> Verdict:
    """One subsampled MH decision (Algorithm 3).

    Parameters
    ----------
    rec : the measurement model's record (:mod:`smcmc.kernels.likelihoods.measurement`).
    zx, zy : the scan's points.
    gx, gy : per-point gradients at the expansion point.
    q : :class:`Decision`, the move and its threshold.
    rule : :class:`Stopping`, the constants ``delta, gamma, p``.
    ws : :class:`SubsampleWork`; its permutation, uniforms and cursor move on, and with
        ``use_cache`` the terms ``l_i(x)`` of the current state are reused where valid and
        stored where computed.
    use_cache : reuse and store the current state's terms.
    rng : numpy ``Generator``, refills the uniform buffer.

    Returns
    -------
    Verdict
    """
    x0, x1, xs0, xs1 = q.x0, q.x1, q.xs0, q.xs1
    psi, rng_bound, proxy_mean = q.psi, q.rng_bound, q.proxy_mean
    delta, gamma, p = rule.delta, rule.gamma, rule.p
    perm, ubuf, cursor = ws.perm, ws.uniforms, ws.cursor
    cache_val, cache_gen, prop_buf, rbuf = ws.cache_val, ws.cache_gen, ws.prop_buf, ws.rbuf
    gen = cursor[GEN]
    m = zx.shape[0]
    s = 0
    b = 1
    w = 0
    mean = 0.0
    m2 = 0.0
    evaluations = 0
    d0 = xs0 - x0
    d1 = xs1 - x1
    while True:
        w += 1
        # Draw the batch without replacement and evaluate its proxy-corrected terms.
        bsum = 0.0
        for t in range(s, b):
            if cursor[UPOS] == ubuf.shape[0]:
                ubuf[:] = rng.random(ubuf.shape[0])
                cursor[UPOS] = 0
            j = t + int(ubuf[cursor[UPOS]] * (m - t))
            cursor[UPOS] += 1
            i = perm[j]
            perm[j] = perm[t]
            perm[t] = i
            lp = log_term(rec, i, zx[i] - xs0, zy[i] - xs1)
            evaluations += 1
            if use_cache and cache_gen[i] == gen:
                lc = cache_val[i]
            else:
                lc = log_term(rec, i, zx[i] - x0, zy[i] - x1)
                evaluations += 1
                if use_cache:
                    cache_val[i] = lc
                    cache_gen[i] = gen
            prop_buf[t] = lp
            r = lp - lc - (gx[i] * d0 + gy[i] * d1)
            rbuf[t] = r
            bsum += r
        mean, m2 = merge_batch(rbuf, s, b, bsum, mean, m2)
        s = b
        # Population variance, as in Audibert et al.'s empirical Bernstein bound.
        var = max(m2 / s, 0.0)
        c = bernstein_radius(var, s, rng_bound, look_delta(w, delta, p))
        gap = mean + proxy_mean - psi
        if abs(gap) >= c or s == m:
            return Verdict(gap > 0.0, s, w, evaluations)
        b = min(m, int(math.ceil(gamma * s)))  # noqa: RUF046 (keeps numba typing integral)


@njit(cache=True)
def exact_gap(
    rec, zx: np.ndarray, zy: np.ndarray, x0: float, x1: float, xs0: float, xs1: float,
    psi: float,
) -> float:
    """``Lambda^{M} - psi`` on the full data: the audit's reference decision is ``> 0``."""
    m = zx.shape[0]
    acc = 0.0
    for i in range(m):
        acc += log_term(rec, i, zx[i] - xs0, zy[i] - xs1) - log_term(rec, i, zx[i] - x0, zy[i] - x1)
    return acc / m - psi


@njit(cache=True)
def expansion_gradients(
    rec, zx: np.ndarray, zy: np.ndarray, e0: float, e1: float,
    gx: np.ndarray, gy: np.ndarray, out: np.ndarray,
) -> None:
    """Store every ``grad l_i(x+)`` in ``gx, gy`` and write ``[G_x, G_y, span_x, span_y]`` to
    ``out``: the gradient sum (for the O(1) proxy sum) and the extent of the gradients (for the
    data-free range bound)."""
    sx = sy = 0.0
    lo0 = lo1 = np.inf
    hi0 = hi1 = -np.inf
    for i in range(zx.shape[0]):
        _, g0, g1 = grad_term(rec, i, zx[i] - e0, zy[i] - e1)
        gx[i] = g0
        gy[i] = g1
        sx += g0
        sy += g1
        lo0, hi0 = min(lo0, g0), max(hi0, g0)
        lo1, hi1 = min(lo1, g1), max(hi1, g1)
    out[0] = sx
    out[1] = sy
    out[2] = hi0 - lo0 if zx.shape[0] else 0.0
    out[3] = hi1 - lo1 if zx.shape[0] else 0.0


@njit(cache=True)
def look_schedule(m: int, first: int, gamma: float, delta: float, p: float):
    """Batch ends ``S_1 < S_2 < ... = M`` and ``log(3 / delta_w)`` for every look ``w``.

    ``S_1 = min(M, first)`` and ``S_{w+1} = min(M, ceil(gamma S_w))`` (Algorithm 3's
    ``b <- ceil(gamma S)``) do not depend on the data, so both are computed once per scan and a
    look costs one ``sqrt``, not a ``ceil`` and a ``log`` as well.
    """
    ends = np.empty(max(m, 1), dtype=np.int64)
    logs = np.empty(max(m, 1))
    s = min(m, first)
    n = 0
    while True:
        ends[n] = s
        logs[n] = math.log(3.0 / look_delta(n + 1, delta, p))
        n += 1
        if s >= m:
            break
        s = min(m, max(s + 1, int(math.ceil(gamma * s))))  # noqa: RUF046
    return ends[:n], logs[:n]


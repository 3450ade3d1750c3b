"""One scan of sequential MCMC with Taylor-proxy surrogates: delayed acceptance and subsampling.

Each move of Algorithm 1 (joint draw or refinement) is decided in up to two stages
(Christen & Fox 2005):

1. *screen* (``delayed``): accept with probability ``min(1, exp(prior terms + P))``, where
   ``P = sum_i p_i`` is the O(1) proxy surrogate of the log-likelihood ratio
   (:mod:`smcmc.kernels.proxy`);
2. *correct*: accept with probability ``min(1, exp(sum_i r_i))``, ``r_i = l_i(x*) - l_i(x) -
   p_i``, either on the full data (exact delayed acceptance) or by adaptive subsampling with the
   empirical Bernstein rule (Quiroz, Tran, Villani & Kohn 2018 combine the two), where second-
   order proxies make the ``r_i`` cubically small near the expansion point.

The product of the two stages is the MH acceptance of a kernel that is reversible with respect
to the exact posterior for any fixed surrogate. Without ``delayed`` the single stage is the
paper's Algorithm 3 with the chosen proxy order.

The expansion point ``e`` starts at the mode of the position posterior under the Gaussian
predictive, found by :func:`~smcmc.kernels.mode.find_mode` (line-searched Newton/EM ascent from
the predicted mean plus a second ascent from the densest block of points in the predictive's
gate; ``newton`` caps the steps, ``newton = 0`` keeps the predicted mean, as the paper does), and
the chain starts there. During burn-in ``e`` moves to the chain's state when the second stages
have drawn ``kappa M`` points since the last expansion and the chain is more than ``rho``
surrogate standard deviations away: a safety net for a poor surrogate. With ``settle`` it moves
once more, to the mean position of burn-in's second half, when burn-in ends. After burn-in it
never moves, so the kept samples come from one fixed kernel.

The guard (``guard > 0``) keeps the screen to the scans where the quadratic surrogate is fit for
it. Delayed acceptance is exact for any surrogate, but where the surrogate is lighter-tailed
than the posterior it mixes badly: the screen rejects moves into the posterior's tails, and a
chain that gets there stays, since the second stage then rejects every move back (a stall the
decision audit cannot see: each decision is right for its kernel). The screen is switched off,
and every later move of the scan is decided by exact MH on the full data (the standard kernel),
when

* the mode search found a second local maximum within :data:`BIMODAL_GAP` nats of Laplace mass
  (a quadratic around one mode has no mass at the other), or fewer than
  :data:`GUARD_MIN_TARGET` expected target points ``sum_i w_i`` at the mode (a posterior far
  from Gaussian, and one too cheap to need a screen): decided before the first move;
* the second stage accepted fewer than a fraction ``guard`` of the moves that passed the screen
  during the first half of burn-in (at least :data:`GUARD_MIN_PASSES` of them): decided once,
  at mid burn-in.

Either way the decision depends on burn-in only, whose states are discarded, and the kept
samples come from one fixed kernel, delayed acceptance or MH, each exactly reversible with
respect to the posterior. The rest of burn-in lets the MH chain move on from where delayed
acceptance left it.

Strata (``strata``): once the second stages have drawn ``M`` points under the global bound
``T``, the points whose own bound over a ball around ``e`` is large are moved to the front and
summed exactly in every later second stage inside the ball; the rest is subsampled with their
largest bound instead of ``T`` (:func:`~smcmc.kernels.proxy.split_exact`). Moves that leave the
ball use the global bound on all points. A split, whenever it happens, changes how a decision is
computed, never the decision it approximates within ``delta``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.measurement import loglik_sum, pack_points, precision, row_log_term
from smcmc.kernels.mode import find_mode, predictive_moments
from smcmc.kernels.moves import (
    Chain,
    Motion,
    accept,
    block_position,
    joint_draw,
    keep,
    new_walk,
    propose,
    start_at,
)
from smcmc.kernels.proxy import (
    CACHED,
    expand,
    move_coefficients,
    point_bounds,
    proxy_sum,
    residual_range,
    split_exact,
)
from smcmc.kernels.subsample import (
    GEN,
    Decision,
    Schedule,
    SubsampleWork,
    decide_packed,
    look_schedule,
    subsample_work,
)


class ScreenConfig(NamedTuple):
    """Settings of :func:`screened_scan` (validated by :mod:`smcmc.filters`)."""

    order: int  # proxy order, 1 or 2
    delayed: bool  # screen with the surrogate first
    subsample: bool  # correct by subsampling (else on the full data; needs ``delayed``)
    delta: float
    gamma: float
    p: float
    first_batch: int
    newton: int  # ascent steps towards the mode for the first expansion point (0: none)
    kappa: float  # expansion budget: points read per expansion during burn-in (0: never)
    rho: float  # minimum distance, in surrogate standard deviations, to re-expand
    settle: bool  # re-expand at the mean of burn-in's second half when burn-in ends
    strata: bool  # sum the points with large remainder bounds exactly, subsample the rest
    cache: bool
    audit: bool
    guard: float  # switch the screen off when its second stage accepts less often (0: never)


class ScreenedScan(NamedTuple):
    """What :func:`screened_scan` returns for one scan.

    Attributes
    ----------
    kept : (N - N_burn, K, 4) float64
        Kept samples.
    accepted : (n_moves,) int64
        Accepted proposals of every row of the move list (joint draws and refinements).
    sizes, looks : (N, n_moves) int64
        Points drawn and looks of every second stage (0 when screened out).
    passes : (n_moves,) int64
        Proposals that passed the screen (all of them without ``delayed``).
    evaluations : int
        Terms ``l_i`` computed (cache hits excluded).
    expansion_evaluations : int
        Points visited by expansions (one ``exp`` each) and by strata splits (two).
    expansions : int
        Number of expansions.
    disagreements : (n_moves,) int64
        Audited decisions that differ from the exact one on the full data.
    guard_state : int
        :data:`GUARD_NONE`, :data:`GUARD_BIMODAL`, :data:`GUARD_FEW_POINTS` or
        :data:`GUARD_STAGE2` (module docstring).
    window_passes, window_accepts : int
        Screened-in proposals of burn-in's first half, and how many of them the second stage
        accepted: what the guard's acceptance test saw.
    """

    kept: np.ndarray
    accepted: np.ndarray
    sizes: np.ndarray
    looks: np.ndarray
    passes: np.ndarray
    evaluations: int
    expansion_evaluations: int
    expansions: int
    disagreements: np.ndarray
    guard_state: int
    window_passes: int
    window_accepts: int


@njit(inline="always")
def far_from_expansion(
    x0: float, x1: float, e0: float, e1: float, sums: np.ndarray, rho: float
) -> bool:
    """Is ``x`` more than ``rho`` surrogate sds from ``e``? Always when the surrogate's
    curvature ``-sum H_i`` is not positive definite, since it then has no scale (re-expansion
    step: during burn-in the scan moves ``e`` to ``x`` when this holds and the second stages
    have drawn ``kappa M`` points since the last expansion)."""
    a, b, c = -sums[2], -sums[3], -sums[4]
    if a <= 0.0 or a * c - b * b <= 0.0:
        return True
    h0, h1 = x0 - e0, x1 - e1
    return a * h0 * h0 + 2.0 * b * h0 * h1 + c * h1 * h1 > rho * rho


#: The Newton decrement below which the mode search stops: about 0.01 posterior sds.
MODE_TOL = 1e-4
#: A second local mode within this many nats of Laplace mass (a thousandth of the mode's mass)
#: makes the posterior bimodal for the guard.
BIMODAL_GAP = 6.9
#: The guard judges the second-stage acceptance rate only on at least this many decisions.
GUARD_MIN_PASSES = 10
#: Below this many expected target points at the mode (``sum_i w_i``) the posterior is too far
#: from Gaussian for the quadratic surrogate, and too cheap to need it.
GUARD_MIN_TARGET = 10.0
#: ``guard_state``: the screen stayed on; it was off from the start (a second mode, or too few
#: target points); or it was switched off at mid burn-in (its second stage rejected too often).
GUARD_NONE, GUARD_BIMODAL, GUARD_FEW_POINTS, GUARD_STAGE2 = 0, 1, 2, 3

#: The strata's per-point bounds hold for moves within this many surrogate sds of ``e``.
BALL_SDS = 4.0


class Strata(NamedTuple):
    """The split of the points after an expansion (:func:`build_strata`).

    Attributes
    ----------
    n_exact : int
        Rows ``[0, n_exact)`` of the packed points form the exact stratum, summed in full.
    rest_bound : float
        The bound that replaces the global one for the subsampled rest.
    ball : float
        Radius around ``e`` within which the per-point bounds hold (0: no split).
    """

    n_exact: int
    rest_bound: float
    ball: float


@njit(cache=True)
def build_strata(
    pts: np.ndarray, cache_gen: np.ndarray, tb: np.ndarray, sums: np.ndarray, e0: float,
    e1: float, rec, bound: float, budget: float,
) -> Strata:
    """Split the points after an expansion (strata step): the rows are reordered so that the
    exact stratum comes first, ``cache_gen`` moving with them, and ``tb`` receives the
    per-point bounds.

    ``ball`` is the radius around ``e`` within which the per-point bounds hold: ``BALL_SDS``
    times the surrogate's largest standard deviation. ``budget`` is the mean number of points a
    second stage has drawn with the global bound since the expansion
    (:func:`~smcmc.kernels.proxy.split_exact` trades it against the exact stratum's size).
    """
    a, b, c = -sums[2], -sums[3], -sums[4]
    det = a * c - b * b
    if a <= 0.0 or det <= 0.0:
        return Strata(0, bound, 0.0)  # no curvature, no scale: keep the global bound
    lam_min = 0.5 * (a + c) - np.sqrt(0.25 * (a - c) ** 2 + b * b)
    if lam_min <= 0.0:
        return Strata(0, bound, 0.0)
    ball = BALL_SDS / np.sqrt(lam_min)
    p00, p01, p11 = precision(rec)
    tr = 0.5 * (p00 + p11)
    lam_max = tr + np.sqrt(tr * tr - (p00 * p11 - p01 * p01))
    point_bounds(rec, pts, e0, e1, lam_max, ball, tb)
    n_exact, rest = split_exact(pts, cache_gen, tb, bound, budget)
    return Strata(n_exact, rest, ball)


class FirstExpansion(NamedTuple):
    """The first expansion point of a scan (:func:`first_expansion`).

    Attributes
    ----------
    e0, e1 : float
        The expansion point ``e``: the mode found, or the predicted mean with ``newton = 0``.
    passes : int
        Passes over the points the mode search made (each visits all ``M``).
    gap : float
        Log Laplace mass of the chosen mode minus that of a second local maximum (``inf``
        if none was found).
    target : float
        Expected target points ``sum_i w_i`` at the mode.
    """

    e0: float
    e1: float
    passes: int
    gap: float
    target: float


@njit(cache=True)
def first_expansion(
    prev: np.ndarray, motion: Motion, pts: np.ndarray, rec, newton: int, sums: np.ndarray,
) -> FirstExpansion:
    """Expand at the mode of the position posterior under the Gaussian predictive of ``prev``
    (N, K, 4), block 0 (first-expansion step, :func:`~smcmc.kernels.mode.find_mode`); ``sums``
    receives the surrogate's coefficient sums at ``e``. Needs at least one point."""
    pred_moments = np.empty(5)
    predictive_moments(prev, motion, 0, pred_moments)
    mode = np.empty(8)
    n_passes = find_mode(rec, pts, pred_moments, newton, MODE_TOL, sums, mode)
    return FirstExpansion(mode[0], mode[1], n_passes, mode[6], mode[7])


@njit(cache=True)
def first_guard(gap: float, target: float) -> int:
    """The guard's decision before the first move (guard step): :data:`GUARD_BIMODAL` for a
    second mode within :data:`BIMODAL_GAP` nats, :data:`GUARD_FEW_POINTS` for fewer than
    :data:`GUARD_MIN_TARGET` expected target points, else :data:`GUARD_NONE`."""
    if gap < BIMODAL_GAP:
        return GUARD_BIMODAL
    if target < GUARD_MIN_TARGET:
        return GUARD_FEW_POINTS
    return GUARD_NONE


@njit(inline="always")
def stage2_guard(passes: int, accepts: int, guard: float) -> bool:
    """The guard's decision at mid burn-in (guard step): switch the screen off when at least
    :data:`GUARD_MIN_PASSES` proposals passed it and the second stage accepted fewer than a
    fraction ``guard`` of them."""
    return passes >= GUARD_MIN_PASSES and accepts < guard * passes


class Screen(NamedTuple):
    """The first stage's outcome (:func:`screen_step`).

    Attributes
    ----------
    passed : bool
        The proposal goes on to the second stage.
    psi : float
        The second stage's threshold in mean form.
    proxy_mean : float
        The proxies' mean the second stage adds to its residuals' mean.
    """

    passed: bool
    psi: float
    proxy_mean: float


@njit(inline="always")
def screen_step(screen: bool, total: float, threshold: float, m: int, rng) -> Screen:
    """The first stage of a move (screen step).

    With ``screen``: pass with probability ``min(1, exp(total - threshold))``, where
    ``threshold = M psi`` holds the prior terms and ``log u`` and ``total`` is the proxy sum
    ``P``; a proposal that passes is corrected against ``log u' / M`` with a fresh uniform, the
    proxies already spent. Without: every proposal passes, to a single stage against
    ``threshold / M`` with the proxies' mean ``total / M``.
    """
    if screen:
        passed = total > threshold
        psi = np.log(rng.random()) / m if passed else 0.0
        return Screen(passed, psi, 0.0)
    return Screen(True, threshold / m, total / m)


class StratumSum(NamedTuple):
    """The exact stratum's part of a second stage (:func:`exact_stratum`).

    Attributes
    ----------
    shift : float
        ``sum_E r_i + M (proxy_mean - psi)``: the rest's residuals must beat ``-shift``.
    evaluations : int
        Terms ``l_i`` computed (cache hits excluded).
    """

    shift: float
    evaluations: int


@njit(cache=True)
def exact_stratum(
    rec, pts: np.ndarray, coef: np.ndarray, q: Decision, n_exact: int,
    ws: SubsampleWork, use_cache: bool, exact_buf: np.ndarray,
) -> StratumSum:
    """Sum the residuals of rows ``[0, n_exact)`` exactly (correct step, exact stratum),
    reusing and storing the current state's cached terms as :func:`decide_packed` does, and
    writing the proposal's terms to ``exact_buf``. ``q.rng_bound`` is not used."""
    m = pts.shape[0]
    x0, x1, xs0, xs1 = q.x0, q.x1, q.xs0, q.xs1
    cache_gen = ws.cache_gen
    gen = ws.cursor[GEN]
    shift = m * (q.proxy_mean - q.psi)
    ev = 0
    # Written out like decide_packed's loop (its comment says why).
    for i in range(n_exact):
        row = pts[i]
        lp = row_log_term(rec, row, row[0] - xs0, row[1] - xs1)
        ev += 1
        if use_cache and cache_gen[i] == gen:
            lc = pts[i, CACHED]
        else:
            lc = row_log_term(rec, row, row[0] - x0, row[1] - x1)
            ev += 1
            if use_cache:
                pts[i, CACHED] = lc
                cache_gen[i] = gen
        exact_buf[i] = lp
        shift += lp - lc - (
            pts[i, 2] * coef[0] + pts[i, 3] * coef[1]
            + pts[i, 4] * coef[2] + pts[i, 5] * coef[3]
            + pts[i, 6] * coef[4]
        )
    return StratumSum(shift, ev)


@njit(cache=True)
def commit_cache(
    pts: np.ndarray, ws: SubsampleWork, s: int, n_exact: int, perm_rest: np.ndarray,
    exact_buf: np.ndarray, inside: bool,
) -> None:
    """After an accepted second stage, keep the proposal's terms just computed as the new
    state's: a new cache generation, valid for the ``s`` points drawn (the exact stratum and
    the rest's draws in ``perm_rest`` when ``inside``, else the draws in ``ws.perm``)."""
    cache_gen, prop_buf, perm = ws.cache_gen, ws.prop_buf, ws.perm
    ws.cursor[GEN] += 1
    gen = ws.cursor[GEN]
    if inside:
        for i in range(n_exact):
            pts[i, CACHED] = exact_buf[i]
            cache_gen[i] = gen
        for t in range(s - n_exact):
            row = n_exact + perm_rest[t]
            pts[row, CACHED] = prop_buf[t]
            cache_gen[row] = gen
    else:
        for t in range(s):
            pts[perm[t], CACHED] = prop_buf[t]
            cache_gen[perm[t]] = gen


class Stage2(NamedTuple):
    """What the second stages of a scan share (made once per scan by :func:`screened_scan`).

    Attributes
    ----------
    pts : (M, W) float64
        The packed points (:func:`~smcmc.kernels.measurement.pack_points`, ``W = 8`` for the
        uniform model, more for a model with per-point constants); the strata step
        reorders their rows, and column ``CACHED`` holds the current state's terms.
    coef : (5,) float64
        The move's proxy coefficients (:func:`~smcmc.kernels.proxy.move_coefficients`).
    ws : SubsampleWork
        The subsampled decisions' buffers (packed: no ``cache_val``).
    sched : Schedule
        The look schedule over all ``M`` points.
    perm_rest : (M,) int64
        The rest's index permutation once the strata exist (rows ``n_exact + perm_rest[t]``).
    exact_buf : (M,) float64
        The proposal's terms of the exact stratum.
    order : int
        The proxies' order, 1 or 2.
    bound : float
        The global remainder bound ``Y`` or ``T`` (:func:`~smcmc.kernels.proxy.residual_range`).
    cache : bool
        Reuse and store the current state's terms.
    """

    pts: np.ndarray
    coef: np.ndarray
    ws: SubsampleWork
    sched: Schedule
    perm_rest: np.ndarray
    exact_buf: np.ndarray
    order: int
    bound: float
    cache: bool


class Split(NamedTuple):
    """The strata of the current expansion point, as the second stages use them.

    Attributes
    ----------
    active : bool
        The strata are built for the current expansion point (else the global bound is used).
    n_exact, rest_bound, ball : int, float, float
        As :class:`Strata`.
    sched : Schedule
        The look schedule over the rest's ``M - n_exact`` points.
    """

    active: bool
    n_exact: int
    rest_bound: float
    ball: float
    sched: Schedule


class Correction(NamedTuple):
    """The outcome of a subsampled second stage (:func:`correct_subsampled`).

    Attributes
    ----------
    accept : bool
        The move is accepted.
    size : int
        Points drawn, the exact stratum included.
    looks : int
        Batches looked at (0 when the exact stratum was all the points).
    evaluations : int
        Terms ``l_i`` computed (cache hits excluded).
    inside : bool
        Both states lay inside the strata's ball: the strata were used, not the global bound.
    """

    accept: bool
    size: int
    looks: int
    evaluations: int
    inside: bool


@njit(cache=True)
def correct_subsampled(
    rec, st: Stage2, split: Split, q: Decision, e0: float, e1: float, rng
) -> Correction:
    """The second stage by adaptive subsampling (correct step, Algorithm 3 on the residuals).

    Accept when ``mean_i r_i + q.proxy_mean > q.psi`` says so within ``delta``. Inside the
    strata's ball, the exact stratum is summed in full (:func:`exact_stratum`) and the rest
    subsampled against the shifted threshold with its own bound,
    ``sum_E r + sum_rest r + M (proxy_mean - psi) > 0``; elsewhere every point is subsampled
    with the global bound ``st.bound``. After an acceptance the proposal's terms just
    computed become the cached terms of the new state (:func:`commit_cache`).
    ``q.rng_bound`` is not used: the range bound is computed here, from the stratum used.
    """
    x0, x1, xs0, xs1 = q.x0, q.x1, q.xs0, q.xs1
    pts, coef, ws = st.pts, st.coef, st.ws
    m = pts.shape[0]
    n_exact = split.n_exact
    ball2 = split.ball * split.ball
    inside = split.active and (
        (x0 - e0) ** 2 + (x1 - e1) ** 2 <= ball2 and (xs0 - e0) ** 2 + (xs1 - e1) ** 2 <= ball2
    )
    if inside:
        r_bound = residual_range(st.order, split.rest_bound, x0, x1, xs0, xs1, e0, e1)
        qr = Decision(x0, x1, xs0, xs1, q.psi, r_bound, q.proxy_mean)
        part = exact_stratum(rec, pts, coef, qr, n_exact, ws, st.cache, st.exact_buf)
        shift, ev = part.shift, part.evaluations
        m_rest = m - n_exact
        if m_rest == 0:
            acc, s_rest, w = shift > 0.0, 0, 0
        else:
            ws_rest = SubsampleWork(
                st.perm_rest[:m_rest], ws.uniforms, ws.cursor, ws.cache_val,
                ws.cache_gen[n_exact:], ws.prop_buf, ws.rbuf,
            )
            qr = Decision(x0, x1, xs0, xs1, 0.0, r_bound, shift / m_rest)
            verdict = decide_packed(
                rec, pts[n_exact:], coef, qr, split.sched, ws_rest, st.cache, rng
            )
            acc, s_rest, w = verdict.accept, verdict.size, verdict.looks
            ev += verdict.evaluations
        s = n_exact + s_rest
    else:
        r_bound = residual_range(st.order, st.bound, x0, x1, xs0, xs1, e0, e1)
        qr = Decision(x0, x1, xs0, xs1, q.psi, r_bound, q.proxy_mean)
        verdict = decide_packed(rec, pts, coef, qr, st.sched, ws, st.cache, rng)
        acc, s, w, ev = verdict.accept, verdict.size, verdict.looks, verdict.evaluations
    if acc and st.cache:
        commit_cache(pts, ws, s, n_exact, st.perm_rest, st.exact_buf, inside)
    return Correction(acc, s, w, ev, inside)


class ExactCorrection(NamedTuple):
    """The outcome of an exact second stage (:func:`correct_exact`).

    Attributes
    ----------
    accept : bool
        The move is accepted.
    prop : float
        The proposal's log-likelihood, the chain's cached one if accepted.
    """

    accept: bool
    prop: float


@njit(cache=True)
def correct_exact(
    rec, zx: np.ndarray, zy: np.ndarray, q: Decision, cur: float, total: float
) -> ExactCorrection:
    """The second stage on the full data (correct step: exact delayed acceptance, or exact MH
    once the guard switched the screen off): accept when
    ``l(x*) - l(x) - P > M (psi - proxy_mean)``, ``cur = l(x)`` cached; ``M`` terms.
    ``q.rng_bound`` is not used."""
    m = zx.shape[0]
    prop = loglik_sum(rec, zx, zy, q.xs0, q.xs1)
    return ExactCorrection(prop - cur - total > m * (q.psi - q.proxy_mean), prop)


@njit(cache=True)
def audit_disagrees(
    rec, zx: np.ndarray, zy: np.ndarray, q: Decision, total: float, accept: bool
) -> bool:
    """Does the subsampled decision ``accept`` differ from the exact one on the full data
    (audit step)? The exact one is ``(l(x*) - l(x) - P) / M + proxy_mean > psi``; its ``2 M``
    terms are not counted as cost."""
    m = zx.shape[0]
    full = loglik_sum(rec, zx, zy, q.xs0, q.xs1) - loglik_sum(rec, zx, zy, q.x0, q.x1)
    return ((full - total) / m + q.proxy_mean > q.psi) != accept


@njit(cache=True)
def stratify(
    rec, st: Stage2, sums: np.ndarray, e0: float, e1: float, tb: np.ndarray, budget: float,
    cfg: ScreenConfig,
) -> Split:
    """Build the strata for the expansion point ``e`` (strata step, :func:`build_strata`): the
    rows of ``st.pts`` and their cache entries are reordered, the rest's permutation reset,
    and the rest's look schedule made. ``tb`` receives the per-point bounds; ``budget`` is the
    mean number of points a second stage drew with the global bound since the expansion."""
    m = st.pts.shape[0]
    n_exact, rest_bound, ball = build_strata(
        st.pts, st.ws.cache_gen, tb, sums, e0, e1, rec, st.bound, budget
    )
    st.perm_rest[: m - n_exact] = np.arange(m - n_exact)
    ends, logs = look_schedule(m - n_exact, cfg.first_batch, cfg.gamma, cfg.delta, cfg.p)
    return Split(True, n_exact, rest_bound, ball, Schedule(ends, logs))


@njit(cache=True)
def screened_scan(
    prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, chain: Chain, rec,
    bound: float, cfg: ScreenConfig, rng,
):
    """Run the ``N = n_iter`` iterations of one scan (module docstring).

    Parameters
    ----------
    prev, zx, zy, motion, chain, rec, rng :
        as :func:`smcmc.kernels.smcmc.standard_scan`.
    bound : ``Y`` for first-order proxies, ``T`` for second-order ones
        (:func:`smcmc.kernels.proxy.residual_range`).
    cfg : :class:`ScreenConfig`.

    Returns
    -------
    ScreenedScan
    """
    n_iter, n_burn, chol_prop, moves = chain.n_iter, chain.n_burn, chain.chol_prop, chain.moves
    h = motion.h
    n_moves = moves.shape[0]
    m = zx.shape[0]
    kept = np.empty((n_iter - n_burn, prev.shape[1], 4))
    accepted = np.zeros(n_moves, dtype=np.int64)
    passes = np.zeros(n_moves, dtype=np.int64)
    sizes = np.zeros((n_iter, n_moves), dtype=np.int64)
    looks = np.zeros((n_iter, n_moves), dtype=np.int64)
    disagreements = np.zeros(n_moves, dtype=np.int64)
    evaluations = 0
    expansion_evaluations = 0
    expansions = 0
    pts = pack_points(rec, zx, zy)
    sums = np.zeros(5)
    coef = np.zeros(5)
    ends, logs = look_schedule(m, cfg.first_batch, cfg.gamma, cfg.delta, cfg.p)
    sched = Schedule(ends, logs)
    st = Stage2(
        pts, coef, subsample_work(m, True), sched, np.arange(m), np.empty(m), cfg.order,
        bound, cfg.cache,
    )
    tb = np.empty(m)
    stratified = cfg.strata and cfg.subsample and cfg.order == 2
    # The strata are rebuilt lazily after each expansion, once the second stages have drawn
    # M points under the global bound: an O(M) split then costs at most what it can save.
    split = Split(False, 0, bound, 0.0, sched)  # active: built for the current expansion
    drawn = 0  # points drawn by second stages since the expansion, global bound only
    stages = 0  # the second stages that drew them
    walk = new_walk(prev.shape[1])
    x, xs = walk.x, walk.xs
    exact_stage2 = not cfg.subsample  # the guard sets it when it switches the screen off

    e0 = e1 = 0.0
    # The screen is on unless the guard finds the surrogate unfit for this scan (module
    # docstring): a second mode of comparable mass, or a second stage that rejects too often.
    screen = cfg.delayed
    guard_state = 0
    if m > 0:
        first = first_expansion(prev, motion, pts, rec, cfg.newton, sums)
        expansion_evaluations += m * first.passes
        expansions += first.passes
        e0, e1 = first.e0, first.e1
        if screen and cfg.guard > 0.0:
            guard_state = first_guard(first.gap, first.target)
            if guard_state != GUARD_NONE:
                screen = False
                exact_stage2 = True
    if m > 0:
        # Start at the expansion point: where the surrogate is lighter-tailed than the
        # likelihood, delayed acceptance from a far start stalls (the second stage rejects
        # every move towards the mode), although its stationary law is exact.
        # One expansion point, of block 0: the surrogate is built for one target (K = 1).
        start = np.empty((1, 2))
        start[0, 0], start[0, 1] = e0, e1
        start_at(prev, motion, start, rng, walk.xprev, x)
    else:
        joint_draw(prev, motion, rng, walk.xprev, x, walk.work)
    cur = 0.0
    if exact_stage2:
        p0, p1 = block_position(h, x, 0)
        cur = loglik_sum(rec, zx, zy, p0, p1)
        evaluations += m
    check_at = n_burn // 2  # the guard looks at the second stages of burn-in's first half
    window_passes = 0
    window_accepts = 0
    since = 0
    half = n_burn // 2
    burn_sum0 = burn_sum1 = 0.0
    for it in range(n_iter):
        if it == n_burn and n_burn > 0 and m > 0 and cfg.settle:
            n_avg = n_burn - half
            e0, e1 = burn_sum0 / n_avg, burn_sum1 / n_avg
            expand(rec, pts, e0, e1, sums)
            expansion_evaluations += m
            expansions += 1
            split = Split(False, split.n_exact, split.rest_bound, split.ball, split.sched)
            drawn, stages = 0, 0
        for move in range(n_moves):
            kind = moves[move, 0]
            threshold = propose(kind, moves[move, 1], prev, motion, chol_prop, walk, rng)
            prop = 0.0
            if m == 0:
                # No data: the likelihood ratio is 1 and the decision is the prior's.
                acc = threshold < 0.0
            else:
                x0, x1 = block_position(h, x, 0)
                xs0, xs1 = block_position(h, xs, 0)
                move_coefficients(cfg.order, x0, x1, xs0, xs1, e0, e1, coef)
                total = proxy_sum(sums, coef)
                passed, psi, proxy_mean = screen_step(screen, total, threshold, m, rng)
                acc = False
                s = 0
                if passed:
                    passes[move] += 1
                    q = Decision(x0, x1, xs0, xs1, psi, 0.0, proxy_mean)
                    if exact_stage2:
                        exact = correct_exact(rec, zx, zy, q, cur, total)
                        acc, prop = exact.accept, exact.prop
                        evaluations += m
                        s = m
                    else:
                        corr = correct_subsampled(rec, st, split, q, e0, e1, rng)
                        acc, s = corr.accept, corr.size
                        if not corr.inside:
                            drawn += s
                            stages += 1
                        looks[it, move] = corr.looks
                        evaluations += corr.evaluations
                        if cfg.audit and audit_disagrees(rec, zx, zy, q, total, acc):
                            disagreements[move] += 1
                    sizes[it, move] = s
                    since += s
                    if screen and passed and it < check_at:
                        window_passes += 1
                        window_accepts += acc
            if acc:
                accepted[move] += 1
                accept(kind, walk)
                cur = prop
        if stratified and not split.active and stages > 0 and drawn >= m:
            split = stratify(rec, st, sums, e0, e1, tb, drawn / stages, cfg)
            expansion_evaluations += m
        if it + 1 == check_at and screen and cfg.guard > 0.0 and stage2_guard(
            window_passes, window_accepts, cfg.guard
        ):
            screen = False
            exact_stage2 = True
            guard_state = GUARD_STAGE2
            p0, p1 = block_position(h, x, 0)
            cur = loglik_sum(rec, zx, zy, p0, p1)
            evaluations += m
        if it < n_burn:
            p0, p1 = block_position(h, x, 0)
            if it >= half:
                burn_sum0 += p0
                burn_sum1 += p1
            if (
                cfg.kappa > 0.0 and m > 0 and (screen or not exact_stage2)
                and since >= cfg.kappa * m
                and far_from_expansion(p0, p1, e0, e1, sums, cfg.rho)
            ):
                e0, e1 = p0, p1
                expand(rec, pts, e0, e1, sums)
                expansion_evaluations += m
                expansions += 1
                since = 0
                split = Split(False, split.n_exact, split.rest_bound, split.ball, split.sched)
                drawn, stages = 0, 0
        else:
            keep(kept, it - n_burn, x)
    return ScreenedScan(
        kept, accepted, sizes, looks, passes, evaluations, expansion_evaluations, expansions,
        disagreements, guard_state, window_passes, window_accepts,
    )


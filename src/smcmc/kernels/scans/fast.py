"""One scan for ``K`` targets with the surrogate screen of :mod:`smcmc.kernels.scans.delayed` and
its second stage decided by adaptive subsampling: the fast sampler with several targets.

**The second stage.** A move of target ``t`` that passed the screen (surrogate change ``dL~``)
is accepted when ``dL - dL~ > log u``, ``dL`` the exact indexed ratio. Split over the points,
``dL - dL~ = sum_i (dl_i - p_i)`` with ``p_i`` point ``i``'s part of the surrogate change. The
points that can matter are those within reach of target ``t``: ``|z_i - p^_t| <= radius_t +
ball_t`` (the cut-off disc's radius, :mod:`smcmc.kernels.likelihoods.targets`, plus the ball below);
beyond it ``t``'s share is 0 for every position in the ball, so neither ``dl_i`` nor ``p_i`` differs
from 0. Of the points within reach, with ``eps`` the scan's influence (:func:`influence`) and
each target's shares taken over its ball (:func:`_share_range`),

* a point where ``t``'s largest share stays below ``eps`` times the smallest rest of the
  intensity (``c_i`` and the other targets' shares) is *dropped*: ``|dl_i|`` is at most that
  ratio, and it is not summed;
* a point where the other targets' largest shares stay below ``eps (c_i + u_it)`` (``t``'s
  smallest share) is *solo*: whatever the others do within their balls, its term as a
  function of ``p_t`` is the one-target term ``log(c_i + u_it)`` up to their shares, which
  change it by at most ``eps``, and
  its ``p_i`` is the one-target second-order proxy at ``p^_t``
  (:mod:`smcmc.kernels.subsampling.proxy`). Its residual ``r_i = dl_i - p_i`` is the difference of
  two Taylor remainders, so ``|r_i| <= T_i min((|h|^3 + |k|^3)/6, |k - h| max(|h|, |k|)^2 / 2)``
  (:func:`~smcmc.kernels.subsampling.proxy.residual_range`) with ``h, k`` the current and proposed
  offsets of ``p_t`` from ``p^_t`` and ``T_i`` the point's third-derivative bound over the
  ball (:func:`~smcmc.kernels.likelihoods.uniform.mixture_point_bound` with its ``c_i``). Solo
  points with a large ``T_i`` join ``E_t`` (strata); the rest (``R_t``) is subsampled with the
  empirical Bernstein rule of the paper's Algorithm 3 and the range ``2 max_{R_t} T_i
  (...)``;
* every other point is *shared*; the cross blocks of the surrogate live there, and it is
  summed exactly (stratum ``E_t``).

The sum over ``E_t`` is exact: ``sum_{E_t} (dl_i - p_i) = sum_{E_t} dl_i - dL~ + sum_{R_t} p_i``,
the last sum from the stored column sums of ``R_t``'s proxies, so no point's cross terms are
needed.

**What a decision neglects.** A drawn row's term is the one-target term (off by at most
``eps``), the dropped points' ``dl_i`` are not summed, and a point of ``E_t`` that another
target drops may hold that target's stale share (its subsampled moves do not commit there),
which changes ``dl_i`` by at most the dropped share over the rest of the intensity. The last
two sum to at most ``slack_t``. The stopping rule widens its half-width by ``eps + slack_t /
|R_t|``, so a decision that stops early errs with the rule's probability; one that draws
every row can err only where ``log u`` lies within ``|R_t| eps + slack_t`` of the exact
threshold, with probability at most ``2 (|R_t| eps + slack_t)`` (``log u`` has density at most
1 there). The rule runs at ``delta`` less that, so each decision differs from the exact one
with probability at most ``delta`` (the audit counts the disagreements).

**The ball** of target ``t`` is :data:`BALL_SDS` standard deviations of the surrogate's likelihood
block ``-H_tt`` around ``p^_t``. A one-target move is subsampled only while every target's current
position, and the proposal, lie in their balls; otherwise, for a guarded target, and for all-target
draws, the move is decided on the exact indexed ratio as in :mod:`smcmc.kernels.scans.delayed`.
Which way a decision is computed depends on the current state and the proposal only.

**The cache.** Subsampled decisions read a solo point's current term from a per-row cache
valid for the target's current position (one ``exp`` and one ``log`` a drawn point otherwise)
and do not update the shared intensity cache of :mod:`smcmc.kernels.scans.standard` at solo points
when they accept: only ``E_t``'s entries are committed. The entries at the rows and dropped
points of a target whose subsampled moves were accepted are brought up to date before any exact
ratio reads them, and a
solo point of ``t`` in another target's exact stratum (``t``'s share matters there, the
other's does not) is brought up to date when that stratum is summed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.grid import Grid, cell_span
from smcmc.kernels.chain.guided import build_guide
from smcmc.kernels.chain.labels import keep_labelled, new_labelled
from smcmc.kernels.chain.moves import MOVE_REFINE, Chain, Motion, block_position, new_walk
from smcmc.kernels.likelihoods.targets import Targets, quad, share
from smcmc.kernels.scans.delayed import (
    _deviations,
    _surrogate_change,
    accept_deviations,
    eigenvalues,
    exchange_guided,
    mid_burn_guard,
    proposal_deviations,
    propose_screened,
    refine_skips,
    screen_start,
)
from smcmc.kernels.scans.standard import (
    CANCEL,
    MOVE_EXCHANGE,
    Cache,
    accept_move,
    commit_move,
    exchanges,
    is_all_block,
    move_ratio,
    one_target_ratio,
)
from smcmc.kernels.subsampling.proxy import move_coefficients, residual_range
from smcmc.kernels.subsampling.subsample import UNIFORM_BLOCK, look_schedule, merge_batch

#: Columns of a subsampled row: the point, its clutter intensity and its proxy numbers
#: ``[g_x, g_y, H_xx, H_xy, H_yy]`` at the expansion point (:mod:`smcmc.kernels.subsampling.proxy`).
RZX, RZY, RC, RG0 = 0, 1, 2, 3
ROW_WIDTH = 8
#: The largest influence ``eps`` (module docstring): a target is negligible at a point where
#: its largest share stays below ``eps`` times the smallest rest of the intensity, wherever the
#: targets are in their balls. Between any two of their positions the negligible targets then
#: change the point's term by at most ``eps``; what that costs a decision comes out of
#: ``delta`` (:func:`influence`). At 1e-6 a target 6 sds from another shares a quarter of its
#: points with it, at 1e-10 four fifths: over five K = 20 swarms, 27 % fewer evaluations a move
#: and 13 % less time than at 1e-10.
INFLUENCE = 1e-6
#: The mode search's Newton decrement at which a target's steps stop
#: (:func:`~smcmc.kernels.scans.delayed.mode_search`): a predicted gain of 5e-7 nats, a step of
#: about 0.001 of the posterior's standard deviation.
MODE_TOL = 1e-6
#: A target's ball (module docstring) is this many standard deviations of ``-H_tt``: the
#: per-point bounds of the strata hold for positions within it.
BALL_SDS = 4.0
#: Strata candidates ``T_i > T_max 2^-(j+1)``, ``j = 0 .. STRATA_LEVELS - 1``.
STRATA_LEVELS = 40


class SubConfig(NamedTuple):
    """Settings of :func:`multi_subsampled_scan` (validated by :mod:`smcmc.filters`)."""

    delta: float
    gamma: float
    p: float
    first_batch: int
    strata: bool  # solo points with large bounds join the exactly summed stratum
    audit: bool
    guard: float


class MultiSubsampledScan(NamedTuple):
    """What :func:`multi_subsampled_scan` returns for one scan.

    Attributes
    ----------
    kept, accepted, screened, evaluations, corrected, screen_accepted, guarded :
        as :class:`~smcmc.kernels.scans.delayed.MultiDelayedScan`; ``corrected`` counts, for a
        subsampled second stage, the points of ``E_t`` and the points drawn (the paper's
        ``S``).
    subsampled : int
        Second stages decided by subsampling (the others on the exact indexed ratio).
    drawn : int
        Points drawn by those decisions.
    exact_points : int
        ``sum_t |E_t|``, the exactly summed strata.
    sampled_points : int
        ``sum_t |R_t|``, the subsampled populations.
    refreshes : int
        Times a target's solo entries of the intensity cache were brought up to date.
    disagreements : int
        Subsampled decisions that differ from the exact one (with ``audit``; else 0).
    skipped : (K,) bool
        As :class:`~smcmc.kernels.scans.delayed.MultiDelayedScan`'s.
    exchanged : int
        Label exchanges (:mod:`smcmc.kernels.chain.labels`).
    """

    kept: np.ndarray
    accepted: np.ndarray
    screened: np.ndarray
    evaluations: int
    corrected: int
    screen_accepted: int
    guarded: np.ndarray
    subsampled: int
    drawn: int
    exact_points: int
    sampled_points: int
    refreshes: int
    disagreements: int
    skipped: np.ndarray
    exchanged: int


class Strata(NamedTuple):
    """Every target's exactly summed stratum and subsampled rows (module docstring).

    Target ``t``'s exact stratum is ``exact[exact_lo[t]:exact_lo[t + 1]]`` (cache positions),
    its subsampled rows ``rows[lo[t]:lo[t + 1]]`` with their cache positions ``idx``, the
    current terms ``cur`` (valid where ``stamp`` equals the target's generation), the
    proposal's terms of the last decision ``prop`` and a permutation ``perm`` of the segment's
    rows; ``owner[p]`` (M,) is the target whose rows hold cache position ``p`` (-1: none).
    ``sums[t]`` holds the column sums of the rows' proxy numbers, ``row_bound`` each row's
    ``T_i`` and ``bound[t]`` the segment's largest, ``ball[t]`` the ball's radius (``inf``: no
    ball, the target reaches every point) and ``sched_lo``, ``ends``, ``logs`` each segment's
    look schedule (:func:`~smcmc.kernels.subsampling.subsample.look_schedule`). Target ``t``'s
    dropped points are ``drop[drop_lo[t]:drop_lo[t + 1]]`` and ``slack[t]`` bounds what its
    subsampled decisions neglect beyond the rows' ``influence`` (module docstring), and ``delta[t]``
    is the stopping rule's error probability after what they neglect. ``reach[t]`` is the radius
    around ``p^_t`` of ``t``'s points, and ``coupled[t, q]`` says whether the reaches of ``t``
    and ``q`` meet (``q``'s share can then matter at ``t``'s points)."""

    exact_lo: np.ndarray
    exact: np.ndarray
    lo: np.ndarray
    rows: np.ndarray
    idx: np.ndarray
    cur: np.ndarray
    prop: np.ndarray
    stamp: np.ndarray
    perm: np.ndarray
    owner: np.ndarray
    sums: np.ndarray
    row_bound: np.ndarray
    bound: np.ndarray
    ball: np.ndarray
    sched_lo: np.ndarray
    ends: np.ndarray
    logs: np.ndarray
    drop_lo: np.ndarray
    drop: np.ndarray
    slack: np.ndarray
    delta: np.ndarray
    influence: float
    reach: np.ndarray
    coupled: np.ndarray


@njit(inline="always")
def _ball(hess: np.ndarray, t: int) -> float:
    """``BALL_SDS`` standard deviations of ``-H_tt``, or ``inf`` where it is not positive
    definite."""
    lam_min, _ = eigenvalues(-hess[2 * t, 2 * t], -hess[2 * t, 2 * t + 1],
                              -hess[2 * t + 1, 2 * t + 1])
    if not lam_min > 0.0:
        return math.inf
    return BALL_SDS / math.sqrt(lam_min)


@njit(inline="always")
def _within(zx: float, zy: float, e0: float, e1: float, reach: float) -> bool:
    return (zx - e0) ** 2 + (zy - e1) ** 2 <= reach * reach


@njit(inline="always")
def _share_range(rec: Targets, t: int, dx: float, dy: float, rho: float) -> tuple[float, float]:
    """The largest and smallest share of target ``t`` at a point ``(dx, dy)`` from its
    expansion point, the target anywhere in its ball of Mahalanobis radius ``rho`` (``inf``:
    anywhere), as :func:`~smcmc.kernels.likelihoods.targets.share` with its cut-off."""
    d = math.sqrt(max(quad(rec, t, dx, dy), 0.0))
    near = max(d - rho, 0.0) ** 2
    far = (d + rho) ** 2
    hi = rec.a[t] * math.exp(-0.5 * near) if near <= rec.cut2[t] else 0.0
    lo = rec.a[t] * math.exp(-0.5 * far) if far <= rec.cut2[t] else 0.0
    return hi, lo


class Geometry(NamedTuple):
    """Per target: the ball's radius ``ball``, the reach ``radius_t + ball_t`` around ``p^_t``,
    ``rho``, the ball's radius in ``t``'s Mahalanobis metric, and ``scale = lambda_max(
    Sigma_t^-1)^(3/2)``, which turns whitened third derivatives into Euclidean ones."""

    ball: np.ndarray
    reach: np.ndarray
    rho: np.ndarray
    scale: np.ndarray


class Ranges(NamedTuple):
    """Every target's smallest and largest share over its ball at each point within its reach,
    in the order the point is visited (target ``t``'s are ``hi[base[t]:base[t + 1]]``), and at
    each point of the scan their sums over the targets, ``vmax`` and ``vmin``."""

    base: np.ndarray
    hi: np.ndarray
    lo: np.ndarray
    vmax: np.ndarray
    vmin: np.ndarray


class Marks(NamedTuple):
    """What the targets' classes leave at the points: ``owner[p]``, the target whose rows hold
    point ``p`` (-1: none), ``dropped_max[p]``, the sum of the largest shares of the targets
    that drop it, and ``slack[t]`` (:class:`Strata`)."""

    owner: np.ndarray
    dropped_max: np.ndarray
    slack: np.ndarray


@njit
def _geometry(rec: Targets, hess: np.ndarray) -> Geometry:
    k = rec.a.shape[0]
    geo = Geometry(np.empty(k), np.empty(k), np.empty(k), np.empty(k))
    for t in range(k):
        geo.ball[t] = _ball(hess, t)
        geo.reach[t] = rec.radius[t] + geo.ball[t]
        _, lam_max = eigenvalues(rec.prec[t, 0], rec.prec[t, 1], rec.prec[t, 2])
        geo.rho[t] = geo.ball[t] * math.sqrt(lam_max)
        geo.scale[t] = lam_max**1.5
    return geo


@njit
def _share_ranges(rec: Targets, grid, cache: Cache, pos: np.ndarray, geo: Geometry) -> Ranges:
    """Each target's share ranges at the points within its reach (:class:`Ranges`)."""
    k, m = pos.shape[0], cache.zx.shape[0]
    base = np.zeros(k + 1, dtype=np.int64)
    for t in range(k):
        i0, i1, j0, j1 = cell_span(grid, pos[t, 0], pos[t, 1], geo.reach[t])
        n = 0
        for iy in range(j0, j1 + 1):
            n += grid.start[iy * grid.nx + i1 + 1] - grid.start[iy * grid.nx + i0]
        base[t + 1] = base[t] + n
    out = Ranges(base, np.empty(base[k]), np.empty(base[k]), np.zeros(m), np.zeros(m))
    for t in range(k):
        i0, i1, j0, j1 = cell_span(grid, pos[t, 0], pos[t, 1], geo.reach[t])
        n = base[t]
        for iy in range(j0, j1 + 1):
            for ix in range(i0, i1 + 1):
                cj = iy * grid.nx + ix
                for p in range(grid.start[cj], grid.start[cj + 1]):
                    if _within(cache.zx[p], cache.zy[p], pos[t, 0], pos[t, 1], geo.reach[t]):
                        hi, lo_ = _share_range(rec, t, cache.zx[p] - pos[t, 0],
                                               cache.zy[p] - pos[t, 1], geo.rho[t])
                        out.hi[n], out.lo[n] = hi, lo_
                        n += 1
                        out.vmax[p] += hi
                        out.vmin[p] += lo_
    return out


@njit
def _members(rec: Targets, grid, cache: Cache, pos: np.ndarray, t: int, geo: Geometry,
             ranges: Ranges, marks: Marks, eps: float) -> tuple:
    """Target ``t``'s points within reach by class (module docstring): the dropped points, and
    the kept ones with their smallest share and bound ``T_i`` (``inf``: shared). Adds what the
    dropped points neglect to ``marks``. Returns ``(members, low, tb, n_shared, t_max,
    dropped)``, ``t_max`` the largest solo bound."""
    k = pos.shape[0]
    n_visits = ranges.base[t + 1] - ranges.base[t]
    members = np.empty(n_visits, dtype=np.int64)
    low = np.empty(n_visits)
    tb = np.empty(n_visits)
    dr = np.empty(n_visits, dtype=np.int64)
    n = 0
    visit = ranges.base[t]
    n_drop = 0
    n_shared = 0
    t_max = 0.0
    i0, i1, j0, j1 = cell_span(grid, pos[t, 0], pos[t, 1], geo.reach[t])
    for iy in range(j0, j1 + 1):
        for ix in range(i0, i1 + 1):
            cj = iy * grid.nx + ix
            for p in range(grid.start[cj], grid.start[cj + 1]):
                if not _within(cache.zx[p], cache.zy[p], pos[t, 0], pos[t, 1], geo.reach[t]):
                    continue
                dx, dy = cache.zx[p] - pos[t, 0], cache.zy[p] - pos[t, 1]
                hi, lo_ = ranges.hi[visit], ranges.lo[visit]
                visit += 1
                c = cache.c[p]
                # The sums less t's own, with a margin for their rounding.
                margin = 4.0 * k * 2.0**-52 * ranges.vmax[p]
                others_max = max(ranges.vmax[p] - hi, 0.0) + margin
                others_min = max(ranges.vmin[p] - lo_ - margin, 0.0)
                if hi <= eps * (c + others_min):
                    # t's share is negligible against the rest of the intensity there.
                    if hi > 0.0:
                        marks.slack[t] += hi / (c + others_min)
                        marks.dropped_max[p] += hi
                    dr[n_drop] = p
                    n_drop += 1
                    continue
                members[n] = p
                low[n] = lo_
                if others_max > eps * (c + lo_) or marks.owner[p] >= 0:
                    tb[n] = math.inf  # shared: always summed exactly
                    n_shared += 1
                else:
                    d = math.sqrt(quad(rec, t, dx, dy))
                    tb[n] = _solo_bound(d + geo.rho[t], geo.scale[t], hi, lo_, c)
                    t_max = max(t_max, tb[n])
                n += 1
    return members[:n], low[:n], tb[:n], n_shared, t_max, dr[:n_drop].copy()


@njit
def _split(members: np.ndarray, low: np.ndarray, tb: np.ndarray, cut: float, t: int,
           owner: np.ndarray) -> tuple:
    """Target ``t``'s kept points split at the strata's ``cut``: the exact stratum with the
    points' smallest shares, and the rows with their bounds, which ``t`` then owns. Returns
    ``(exact, exact_low, rows, row_bound, largest row bound)``."""
    n = members.shape[0]
    n_exact = 0
    for j in range(n):
        if _summed(tb[j], cut):
            n_exact += 1
    ex = np.empty(n_exact, dtype=np.int64)
    exl = np.empty(n_exact)
    rw = np.empty(n - n_exact, dtype=np.int64)
    rb = np.empty(n - n_exact)
    a_, b_ = 0, 0
    rest = 0.0
    for j in range(n):
        if _summed(tb[j], cut):
            ex[a_] = members[j]
            exl[a_] = low[j]
            a_ += 1
        else:
            rw[b_] = members[j]
            rb[b_] = tb[j]
            owner[members[j]] = t
            b_ += 1
            rest = max(rest, tb[j])
    return ex, exl, rw, rb, rest


@njit
def _offsets(parts) -> np.ndarray:
    lo = np.zeros(len(parts) + 1, dtype=np.int64)
    for t in range(len(parts)):
        lo[t + 1] = lo[t] + parts[t].shape[0]
    return lo


@njit
def _fill(parts, lo: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out`` holding the parts one after the other, part ``t`` at ``lo[t]:lo[t + 1]``."""
    for t in range(len(parts)):
        out[lo[t]:lo[t + 1]] = parts[t]
    return out


@njit
def _coupling(pos: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """Whether the reaches of each two targets meet: only then can they move each other's
    strata (:func:`_clear`)."""
    k = pos.shape[0]
    coupled = np.zeros((k, k), dtype=np.bool_)
    for t in range(k):
        for q in range(k):
            gap = reach[t] + reach[q]
            coupled[t, q] = ((pos[t, 0] - pos[q, 0]) ** 2 + (pos[t, 1] - pos[q, 1]) ** 2
                             <= gap * gap)
    return coupled


@njit
def _proxy_rows(rec: Targets, cache: Cache, pos: np.ndarray, lo: np.ndarray,
                rows_idx: np.ndarray) -> tuple:
    """The subsampled rows (point, clutter intensity, proxy numbers at ``p^_t``) and each
    target's column sums of the proxy numbers."""
    k = pos.shape[0]
    rows = np.empty((lo[k], ROW_WIDTH))
    sums = np.zeros((k, 5))
    for t in range(k):
        p00, p01, p11 = rec.prec[t, 0], rec.prec[t, 1], rec.prec[t, 2]
        for r in range(lo[t], lo[t + 1]):
            p = rows_idx[r]
            dx, dy = cache.zx[p] - pos[t, 0], cache.zy[p] - pos[t, 1]
            u = share(rec, t, dx, dy)
            tot = cache.c[p] + u
            w = u / tot if tot > 0.0 else 0.0
            gx, gy = p00 * dx + p01 * dy, p01 * dx + p11 * dy
            b = w * (1.0 - w)
            row = rows[r]
            row[RZX], row[RZY], row[RC] = cache.zx[p], cache.zy[p], cache.c[p]
            row[RG0] = w * gx
            row[RG0 + 1] = w * gy
            row[RG0 + 2] = b * gx * gx - w * p00
            row[RG0 + 3] = b * gx * gy - w * p01
            row[RG0 + 4] = b * gy * gy - w * p11
            for c in range(5):
                sums[t, c] += row[RG0 + c]
    return rows, sums


@njit
def _schedules(lo: np.ndarray, delta: np.ndarray, cfg: SubConfig) -> tuple:
    """Every target's look schedule, ``(sched_lo, ends, logs)`` (:class:`Strata`). A target left
    below ``delta / 2`` is never subsampled: its schedule is not read."""
    k = delta.shape[0]
    end_parts = []
    log_parts = []
    for t in range(k):
        ends, logs = look_schedule(lo[t + 1] - lo[t], cfg.first_batch, cfg.gamma,
                                   max(delta[t], 0.5 * cfg.delta), cfg.p)
        end_parts.append(ends)
        log_parts.append(logs)
    sched_lo = _offsets(end_parts)
    all_ends = _fill(end_parts, sched_lo, np.empty(sched_lo[k], dtype=np.int64))
    all_logs = _fill(log_parts, sched_lo, np.empty(sched_lo[k]))
    return sched_lo, all_ends, all_logs


@njit(cache=True)
def build_strata(rec: Targets, grid, cache: Cache, pos: np.ndarray, hess: np.ndarray,
                 active: np.ndarray, cfg: SubConfig) -> Strata:
    """The strata of every target whose moves may be subsampled (``active[t]``), expanded at
    ``pos`` (K, 2), with the surrogate's Hessian ``hess`` for the balls (module docstring)."""
    k, m = pos.shape[0], cache.zx.shape[0]
    eps = influence(cfg.delta, m)
    geo = _geometry(rec, hess)
    ranges = _share_ranges(rec, grid, cache, pos, geo)
    marks = Marks(np.full(m, -1, dtype=np.int64), np.zeros(m), np.zeros(k))
    exact_parts = []
    exact_low = []
    row_parts = []
    bound_parts = []
    drop_parts = []
    bound = np.zeros(k)
    for t in range(k):
        if not (active[t] and math.isfinite(geo.ball[t])):
            exact_parts.append(np.empty(0, dtype=np.int64))
            exact_low.append(np.empty(0))
            row_parts.append(np.empty(0, dtype=np.int64))
            bound_parts.append(np.empty(0))
            drop_parts.append(np.empty(0, dtype=np.int64))
            continue
        members, low, tb, n_shared, t_max, dropped = _members(
            rec, grid, cache, pos, t, geo, ranges, marks, eps
        )
        n = members.shape[0]
        cut = _strata_cut(tb, t_max, n - n_shared) if cfg.strata else math.inf
        ex, exl, rw, rb, rest = _split(members, low, tb, cut, t, marks.owner)
        bound[t] = rest
        exact_parts.append(ex)
        exact_low.append(exl)
        row_parts.append(rw)
        bound_parts.append(rb)
        drop_parts.append(dropped)
    # A point of E_t that another target drops may hold that target's stale share
    # (module docstring): bound what it can do to t's terms.
    slack = marks.slack
    for t in range(k):
        ex, exl = exact_parts[t], exact_low[t]
        for j in range(ex.shape[0]):
            p = ex[j]
            if marks.dropped_max[p] > 0.0:
                slack[t] += marks.dropped_max[p] / (
                    cache.c[p] + max(ranges.vmin[p] - exl[j], 0.0)
                )
    exact_lo, lo, drop_lo = _offsets(exact_parts), _offsets(row_parts), _offsets(drop_parts)
    exact_all = _fill(exact_parts, exact_lo, np.empty(exact_lo[k], dtype=np.int64))
    rows_idx = _fill(row_parts, lo, np.empty(lo[k], dtype=np.int64))
    row_bound = _fill(bound_parts, lo, np.empty(lo[k]))
    drop_all = _fill(drop_parts, drop_lo, np.empty(drop_lo[k], dtype=np.int64))
    # The rule's error probability after what the decisions neglect (module docstring).
    delta = np.empty(k)
    for t in range(k):
        delta[t] = cfg.delta - 2.0 * ((lo[t + 1] - lo[t]) * eps + slack[t])
    rows, sums = _proxy_rows(rec, cache, pos, lo, rows_idx)
    sched_lo, all_ends, all_logs = _schedules(lo, delta, cfg)
    nr = lo[k]
    return Strata(exact_lo, exact_all, lo, rows, rows_idx, np.empty(nr), np.empty(nr),
                  np.full(nr, -1, dtype=np.int64), np.arange(nr), marks.owner, sums, row_bound,
                  bound, geo.ball, sched_lo, all_ends, all_logs, drop_lo, drop_all, slack, delta,
                  eps, geo.reach, _coupling(pos, geo.reach))


@njit(inline="always")
def influence(delta: float, m: int) -> float:
    """The scan's influence ``eps``: :data:`INFLUENCE`, or ``delta / (8 M)`` for ``M`` points
    if smaller, so that what a decision neglects (module docstring) stays a small part of its
    error probability: ``2 |R_t| eps <= delta / 4``, and ``slack_t`` is a sum of terms below
    ``eps``. A target for which the rule would be left less than ``delta / 2`` is decided on
    the exact indexed ratio."""
    return min(INFLUENCE, delta / (8.0 * max(m, 1)))


@njit(inline="always")
def _solo_bound(far: float, scale: float, hi: float, lo: float, c: float) -> float:
    """:func:`~smcmc.kernels.likelihoods.uniform.mixture_point_bound` from the share's range over
    the ball, ``hi`` and ``lo`` (:func:`_share_range`), and ``far``, the largest whitened distance:
    its weights are ``hi / (c + hi)`` and ``lo / (c + lo)``, with the cut-off's zeros (where
    the share is 0 throughout the ball the term is constant)."""
    if not c > 0.0:
        return 0.0  # no clutter: log u_t is quadratic in the position
    return scale * min(hi / (c + hi), c / (c + lo)) * far * (3.0 + far * far)


@njit(inline="always")
def _summed(bound: float, cut: float) -> bool:
    """Whether a point goes to the exact stratum: shared (``inf``) or above the cut."""
    return not math.isfinite(bound) or bound > cut


@njit(inline="always")
def _strata_cut(tb: np.ndarray, t_max: float, n_solo: int) -> float:
    """The bound above which a solo point is summed exactly: the candidate ``T_max 2^-(j+1)``
    that minimises the points summed exactly plus a quarter of the solo points scaled by the
    rest's bound (the draws of a decision shrink in proportion to its range). Speed only: every
    choice leaves the decisions valid. Shared points (``inf``) are always above it."""
    if not t_max > 0.0:
        return t_max
    counts = np.zeros(STRATA_LEVELS + 1, dtype=np.int64)
    for j in range(tb.shape[0]):
        v = tb[j]
        if not math.isfinite(v):
            continue
        if v <= 0.0:
            counts[STRATA_LEVELS] += 1
            continue
        lvl = min(STRATA_LEVELS, int(math.floor(-math.log2(v / t_max))))  # noqa: RUF046
        counts[lvl] += 1
    budget = 0.25 * n_solo
    best = budget
    best_cut = math.inf
    above = 0
    for j in range(STRATA_LEVELS):
        above += counts[j]
        cost = above + budget * 2.0 ** (-(j + 1))
        if cost < best:
            best = cost
            best_cut = t_max * 2.0 ** (-(j + 1))
    return best_cut


class Sync(NamedTuple):
    """How current each target's cache entries are: ``tgen[t]`` counts ``t``'s accepted moves,
    its entries were all last brought up to date at generation ``synced[t]``, and a point that
    another target's rows hold was last resynced at ``seen[p]`` (module docstring)."""

    tgen: np.ndarray
    synced: np.ndarray
    seen: np.ndarray


class Scratch(NamedTuple):
    """A scan's buffers for subsampled decisions: uniforms drawn in bulk (``ubuf``, read at
    ``cursor[0]``), the residuals of the rows drawn (``rbuf``) and the move's proxy
    coefficients (``coef``, :func:`~smcmc.kernels.subsampling.proxy.move_coefficients`)."""

    ubuf: np.ndarray
    cursor: np.ndarray
    rbuf: np.ndarray
    coef: np.ndarray


class Frame(NamedTuple):
    """What a scan's moves read and update: the targets, the grid, the intensity cache, the
    strata, the observation matrix ``h`` and the expansion points ``pos`` (K, 2)."""

    rec: Targets
    grid: Grid
    cache: Cache
    st: Strata
    h: np.ndarray
    pos: np.ndarray


#: A scan's counters (:class:`MultiSubsampledScan`), by their index in its int64 array.
EVALUATIONS, CORRECTED, SCREEN_ACCEPTED, SUBSAMPLED, DRAWN, REFRESHES, DISAGREEMENTS = range(7)


@njit(inline="always")
def _exact_part(rec: Targets, cache: Cache, st: Strata, t: int, n0: float, n1: float,
                x: np.ndarray, h: np.ndarray, sync: Sync) -> float:
    """``sum_i dl_i`` over target ``t``'s exact stratum for ``t`` moved to ``(n0, n1)``, the
    new entries in the cache's scratch (as :func:`~smcmc.kernels.scans.standard.
    one_target_ratio`, its cancellation rule included). A point that another target's rows hold
    (``st.owner``) is first brought up to that target's current position in ``x`` if its
    subsampled moves have moved it since (module docstring)."""
    u, s_cur = cache.u, cache.s
    exact = st.exact
    tgen, synced, seen = sync.tgen, sync.synced, sync.seen
    total = 0.0
    for j in range(st.exact_lo[t], st.exact_lo[t + 1]):
        p = exact[j]
        o = st.owner[p]
        if o >= 0 and tgen[o] != synced[o] and seen[p] != tgen[o]:
            _resync(rec, cache, o, p, x, h)
            seen[p] = tgen[o]
        w = share(rec, t, cache.zx[p] - n0, cache.zy[p] - n1)
        cache.new_u[p] = w
        v = s_cur[p] - u[t, p] + w
        if v < CANCEL * s_cur[p]:
            v = cache.c[p] + w
            for r in range(u.shape[0]):
                if r != t:
                    v += u[r, p]
        cache.new_s[p] = v
        lg = np.log(v)
        cache.new_log[p] = lg
        total += lg - cache.log_s[p]
    return total


@njit(inline="always")
def _resync(rec: Targets, cache: Cache, o: int, p: int, x: np.ndarray, h: np.ndarray) -> None:
    """Target ``o``'s share at cache position ``p``, and ``S_p``, at its position in ``x``."""
    c0, c1 = block_position(h, x, o)
    w = share(rec, o, cache.zx[p] - c0, cache.zy[p] - c1)
    v = cache.s[p] - cache.u[o, p] + w
    if v < CANCEL * cache.s[p]:
        v = cache.c[p] + w
        for r in range(cache.u.shape[0]):
            if r != o:
                v += cache.u[r, p]
    cache.u[o, p] = w
    cache.s[p] = v
    cache.log_s[p] = np.log(v)


@njit(inline="always")
def _commit_exact(cache: Cache, t: int, exact: np.ndarray, a: int, b: int) -> None:
    for j in range(a, b):
        p = exact[j]
        cache.u[t, p] = cache.new_u[p]
        cache.s[p] = cache.new_s[p]
        cache.log_s[p] = cache.new_log[p]


@njit(inline="always")
def _refresh(rec: Targets, cache: Cache, st: Strata, t: int, c0: float, c1: float) -> int:
    """Bring target ``t``'s entries of the intensity cache at its rows and dropped points to its
    position ``(c0, c1)``. Returns the logarithms computed."""
    for r in range(st.lo[t], st.lo[t + 1]):
        _refresh_point(rec, cache, t, st.idx[r], c0, c1)
    for j in range(st.drop_lo[t], st.drop_lo[t + 1]):
        _refresh_point(rec, cache, t, st.drop[j], c0, c1)
    return st.lo[t + 1] - st.lo[t] + st.drop_lo[t + 1] - st.drop_lo[t]


@njit(inline="always")
def _refresh_point(rec: Targets, cache: Cache, t: int, p: int, c0: float, c1: float) -> None:
    u = cache.u
    u[t, p] = share(rec, t, cache.zx[p] - c0, cache.zy[p] - c1)
    v = cache.c[p]
    for q in range(u.shape[0]):
        v += u[q, p]
    cache.s[p] = v
    cache.log_s[p] = np.log(v)


@njit(inline="always")
def _sync_all(rec: Targets, cache: Cache, st: Strata, x: np.ndarray, h: np.ndarray,
              sync: Sync) -> int:
    """Refresh every target whose subsampled moves left its rows' cache entries behind.
    Returns the logarithms computed."""
    tgen, synced = sync.tgen, sync.synced
    n = 0
    for q in range(tgen.shape[0]):
        if tgen[q] != synced[q]:
            c0, c1 = block_position(h, x, q)
            n += _refresh(rec, cache, st, q, c0, c1)
            synced[q] = tgen[q]
    return n


@njit(inline="always")
def _solo_term(rec: Targets, t: int, row: np.ndarray, p0: float, p1: float) -> float:
    return np.log(row[RC] + share(rec, t, row[RZX] - p0, row[RZY] - p1))


@njit(inline="always")
def _subsample(rec: Targets, st: Strata, t: int, gen: int, here: tuple, there: tuple,
               psi: float, rng_bound: float, scratch: Scratch, rng) -> tuple[bool, int, int]:
    """Adaptive subsampling of ``R_t`` (Algorithm 3) for target ``t`` moved from ``here`` to
    ``there`` (positions): is ``mean_i r_i > psi``? Draws without
    replacement in the segment's scheduled batches and stops at the first look whose empirical
    Bernstein half-width, widened by what the rows' terms neglect (``influence`` and
    ``slack[t]`` over the rows), separates the running mean from ``psi``, or when every row is
    drawn.
    The proposal's terms go to ``st.prop`` in draw order. Returns the verdict, the rows drawn
    and the logarithms computed."""
    a = st.lo[t]
    m = st.lo[t + 1] - a
    s0 = st.sched_lo[t]
    c0, c1 = here
    n0, n1 = there
    perm, rows, cur, stamp, prop = st.perm, st.rows, st.cur, st.stamp, st.prop
    ubuf, cursor, rbuf, coef = scratch.ubuf, scratch.cursor, scratch.rbuf, scratch.coef
    c_0, c_1, c_2, c_3, c_4 = coef[0], coef[1], coef[2], coef[3], coef[4]
    neglected = st.influence + st.slack[t] / m
    s = 0
    w = 0
    mean = 0.0
    m2 = 0.0
    evaluations = 0
    while True:
        b = st.ends[s0 + w]
        bsum = 0.0
        for j in range(s, b):
            if cursor[0] == ubuf.shape[0]:
                ubuf[:] = rng.random(ubuf.shape[0])
                cursor[0] = 0
            jj = a + j + int(ubuf[cursor[0]] * (m - j))
            cursor[0] += 1
            r = perm[jj]
            perm[jj] = perm[a + j]
            perm[a + j] = r
            row = rows[r]
            lp = _solo_term(rec, t, row, n0, n1)
            evaluations += 1
            if stamp[r] == gen:
                lc = cur[r]
            else:
                lc = _solo_term(rec, t, row, c0, c1)
                evaluations += 1
                cur[r] = lc
                stamp[r] = gen
            prop[a + j] = lp
            res = lp - lc - (row[RG0] * c_0 + row[RG0 + 1] * c_1 + row[RG0 + 2] * c_2
                             + row[RG0 + 3] * c_3 + row[RG0 + 4] * c_4)
            rbuf[j] = res
            bsum += res
        mean, m2 = merge_batch(rbuf, s, b, bsum, mean, m2)
        s = b
        var = max(m2 / s, 0.0)
        lg = st.logs[s0 + w]
        half = math.sqrt(2.0 * var * lg / s) + 3.0 * rng_bound * lg / s
        gap = mean - psi
        if abs(gap) >= half + neglected or s == m:
            return gap > 0.0, s, evaluations
        w += 1


@njit(inline="always")
def _outside(pos: np.ndarray, ball: np.ndarray, x: np.ndarray, h: np.ndarray,
             out: np.ndarray) -> int:
    """Mark in ``out`` the targets whose position in ``x`` lies outside their balls; returns
    how many."""
    n = 0
    for q in range(out.shape[0]):
        q0, q1 = block_position(h, x, q)
        out[q] = not _in_ball(pos, ball, q, q0, q1)
        n += out[q]
    return n


@njit(inline="always")
def _clear(rec: Targets, st: Strata, t: int, out: np.ndarray, pos: np.ndarray, x: np.ndarray,
           h: np.ndarray) -> bool:
    """Whether target ``t``'s strata still hold while some targets are outside their balls:
    ``t`` is inside its own, and every target outside is beyond reach of ``t``'s points. A
    target not coupled to ``t`` (:class:`Strata`) has share 0 at them from anywhere in its
    ball; outside it, so long as it stays farther than ``t``'s reach plus its own cut-off
    radius from ``p^_t``."""
    for q in range(out.shape[0]):
        if out[q]:
            if q == t or st.coupled[t, q]:
                return False
            q0, q1 = block_position(h, x, q)
            far = st.reach[t] + rec.radius[q]
            if (q0 - pos[t, 0]) ** 2 + (q1 - pos[t, 1]) ** 2 <= far * far:
                return False
    return True


@njit(inline="always")
def _in_ball(pos: np.ndarray, ball: np.ndarray, t: int, q0: float, q1: float) -> bool:
    return (q0 - pos[t, 0]) ** 2 + (q1 - pos[t, 1]) ** 2 <= ball[t] * ball[t]


@njit(inline="always")
def _subsampled_stage(fr: Frame, t: int, walk, approx: float, log_u2: float, sync: Sync,
                      scratch: Scratch, counts: np.ndarray, audit: bool, rng) -> tuple:
    """The second stage of a one-target move inside the balls: the exact stratum summed, the
    rows subsampled (module docstring); with ``audit``, the exact decision too. Returns
    ``(accepted, rows drawn)``."""
    rec, cache, st, h, pos = fr.rec, fr.cache, fr.st, fr.h, fr.pos
    c0, c1 = block_position(h, walk.x, t)
    n0, n1 = block_position(h, walk.xs, t)
    n_exact = st.exact_lo[t + 1] - st.exact_lo[t]
    exact_sum = _exact_part(rec, cache, st, t, n0, n1, walk.x, h, sync)
    coef = scratch.coef
    move_coefficients(2, c0, c1, n0, n1, pos[t, 0], pos[t, 1], coef)
    sub_proxy = 0.0
    for c in range(5):
        sub_proxy += st.sums[t, c] * coef[c]
    fixed = exact_sum - approx + sub_proxy
    n_sub = st.lo[t + 1] - st.lo[t]
    counts[EVALUATIONS] += n_exact
    counts[CORRECTED] += n_exact
    counts[SUBSAMPLED] += 1
    if n_sub == 0:
        ok = fixed > log_u2
        s_drawn = 0
    else:
        bound = residual_range(2, st.bound[t], c0, c1, n0, n1, pos[t, 0], pos[t, 1])
        ok, s_drawn, ev = _subsample(rec, st, t, sync.tgen[t], (c0, c1), (n0, n1),
                                     (log_u2 - fixed) / n_sub, bound, scratch, rng)
        counts[EVALUATIONS] += ev
        counts[CORRECTED] += s_drawn
        counts[DRAWN] += s_drawn
    if audit:
        _sync_all(rec, cache, st, walk.x, h, sync)
        full, _, _ = one_target_ratio(rec, fr.grid, cache, t, c0, c1, n0, n1)
        if (full - approx > log_u2) != ok:
            counts[DISAGREEMENTS] += 1
        # The exact ratio rewrote the scratch with the same values at E_t: the stratum's
        # entries are recomputed all the same, in case it did not.
        _exact_part(rec, cache, st, t, n0, n1, walk.x, h, sync)
    return ok, s_drawn


@njit(inline="always")
def _commit_subsampled(cache: Cache, st: Strata, t: int, s_drawn: int, sync: Sync) -> None:
    """An accepted subsampled move: its exact stratum committed, the rows drawn stamped with the
    target's next generation (module docstring)."""
    _commit_exact(cache, t, st.exact, st.exact_lo[t], st.exact_lo[t + 1])
    sync.tgen[t] += 1
    a = st.lo[t]
    for j in range(s_drawn):
        r = st.perm[a + j]
        st.cur[r] = st.prop[a + j]
        st.stamp[r] = sync.tgen[t]
    if st.lo[t + 1] == a and st.drop_lo[t + 1] == st.drop_lo[t]:
        sync.synced[t] = sync.tgen[t]  # no rows, no drops: every entry is committed


@njit(inline="always")
def _subsampled_move(fr: Frame, kind: int, t: int, walk, out: np.ndarray, n_out: int,
                     delta: float) -> bool:
    """Whether a screened move is decided by subsampling: a one-target move of a target with
    a ball and its rule's delta, whose strata hold (:func:`_clear`), proposed inside its ball."""
    st = fr.st
    if not (not is_all_block(kind) and math.isfinite(st.ball[t]) and st.delta[t] >= 0.5 * delta
            and (n_out == 0 or _clear(fr.rec, st, t, out, fr.pos, walk.x, fr.h))):
        return False
    n0, n1 = block_position(fr.h, walk.xs, t)
    return _in_ball(fr.pos, st.ball, t, n0, n1)


@njit(inline="always")
def _exact_stage(fr: Frame, kind: int, t: int, walk, gen: int, sync: Sync,
                 counts: np.ndarray) -> tuple:
    """The exact indexed ratio of a move (cache generation ``gen``), the cache entries it reads
    brought up to date first. Returns ``(ratio, cells)`` for :func:`_accept_exact`."""
    n_sync = _sync_all(fr.rec, fr.cache, fr.st, walk.x, fr.h, sync)
    counts[EVALUATIONS] += n_sync
    counts[REFRESHES] += n_sync > 0
    ratio, n, visited = move_ratio(fr.rec, fr.grid, fr.cache, kind, t, walk, fr.h, gen)
    counts[EVALUATIONS] += visited
    counts[CORRECTED] += visited
    return ratio, n


@njit(inline="always")
def _accept_exact(fr: Frame, kind: int, t: int, n: int, walk, sync: Sync) -> None:
    """A move accepted on the exact ratio: its cache entries committed and the moved targets'
    entries all current at their next generation."""
    commit_move(fr.grid, fr.cache, kind, t, n)
    accept_move(kind, t, walk)
    for q in range(sync.tgen.shape[0]):
        if is_all_block(kind) or q == t:
            sync.tgen[q] += 1
            sync.synced[q] = sync.tgen[q]


@njit(cache=True)
def multi_subsampled_scan(
    prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, chain: Chain,
    rec: Targets, cfg: SubConfig, rng,
) -> MultiSubsampledScan:
    """Run the ``N = n_iter`` iterations of one scan for ``K`` targets with the surrogate screen
    and subsampled second stages (module docstring).

    Parameters
    ----------
    prev, zx, zy, motion, chain, rec, rng :
        as :func:`smcmc.kernels.scans.standard.multi_standard_scan`.
    cfg : SubConfig

    Returns
    -------
    MultiSubsampledScan
    """
    n_iter, n_burn, chol_prop, moves = chain.n_iter, chain.n_burn, chain.chol_prop, chain.moves
    h, k = motion.h, prev.shape[1]
    n_moves = moves.shape[0]
    kept = np.empty((n_iter - n_burn, k, 4))
    accepted = np.zeros(n_moves, dtype=np.int64)
    screened = np.zeros(n_moves, dtype=np.int64)
    walk = new_walk(k)
    grid, cache, pos, g, hess, nb_lo, nb, guarded, start_evaluations = screen_start(
        prev, zx, zy, motion, rec, cfg.guard, MODE_TOL, walk, rng
    )
    counts = np.zeros(7, dtype=np.int64)
    counts[EVALUATIONS] = start_evaluations
    guide = build_guide(prev, motion, pos, g, hess, guarded)
    skip = refine_skips(moves, guide, nb_lo)
    lab = new_labelled(prev, motion, rec, exchanges(moves))
    stored = lab.prev
    st = build_strata(rec, grid, cache, pos, hess, guarded == 0, cfg)
    fr = Frame(rec, grid, cache, st, h, pos)
    # The chain starts at the expansion point, whose entries the cache holds: generation 0.
    sync = Sync(np.zeros(k, dtype=np.int64), np.zeros(k, dtype=np.int64),
                np.zeros(zx.shape[0], dtype=np.int64))
    scratch = Scratch(np.empty(UNIFORM_BLOCK), np.full(1, UNIFORM_BLOCK, dtype=np.int64),
                      np.empty(max(st.lo[k], 1)), np.zeros(5))
    out = np.zeros(k, dtype=np.bool_)
    n_out = _outside(pos, st.ball, walk.x, h, out)
    passed_t, accepted_t = np.zeros(k, dtype=np.int64), np.zeros(k, dtype=np.int64)
    n_guarded = np.count_nonzero(guarded)
    half = n_burn // 2
    d, dn = np.zeros(2 * k), np.zeros(2 * k)
    dlast = np.full(1, -1, dtype=np.int64)
    _deviations(walk.x, h, pos, d)
    gen = 0
    for it in range(n_iter):
        if it == half and cfg.guard > 0.0 and half > 0:
            n_guarded += mid_burn_guard(guarded, passed_t, accepted_t, cfg.guard)
        for mv in range(n_moves):
            kind, t = moves[mv, 0], moves[mv, 1]
            if (kind == MOVE_REFINE and skip[t]) or kind == MOVE_EXCHANGE:
                continue
            threshold = propose_screened(kind, t, stored, motion, chol_prop, walk, guide, rng)
            screen = not (n_guarded > 0 if is_all_block(kind) else guarded[t] > 0)
            approx = 0.0
            log_u2 = 0.0
            if screen:
                proposal_deviations(kind, t, h, walk.xs, pos, d, dn, dlast)
                approx = _surrogate_change(kind, t, g, hess, d, dn, nb_lo, nb)
                if not approx > threshold:
                    continue
                screened[mv] += 1
                log_u2 = np.log(rng.random())
            if screen and _subsampled_move(fr, kind, t, walk, out, n_out, cfg.delta):
                ok, s_drawn = _subsampled_stage(fr, t, walk, approx, log_u2, sync, scratch,
                                                counts, cfg.audit, rng)
                if it < half:
                    passed_t[t] += 1
                    accepted_t[t] += ok
                if ok:
                    counts[SCREEN_ACCEPTED] += 1
                    _commit_subsampled(cache, st, t, s_drawn, sync)
                    accept_move(kind, t, walk)
                    accept_deviations(kind, t, d, dn)
                    accepted[mv] += 1
                continue
            gen += 1
            ratio, n = _exact_stage(fr, kind, t, walk, gen, sync, counts)
            ok = ratio - approx > log_u2 if screen else ratio > threshold
            if screen and it < half and not is_all_block(kind):
                passed_t[t] += 1
                accepted_t[t] += ok
            if not ok:
                continue
            counts[SCREEN_ACCEPTED] += screen
            _accept_exact(fr, kind, t, n, walk, sync)
            _deviations(walk.x, h, pos, d)
            dlast[0] = -1
            accepted[mv] += 1
            n_out = _outside(pos, st.ball, walk.x, h, out)
        exchange_guided(lab, it, walk, motion, guide, rng)
        if it >= n_burn:
            keep_labelled(kept, it - n_burn, walk.x, lab.labels)
    return MultiSubsampledScan(
        kept, accepted, screened, counts[EVALUATIONS], counts[CORRECTED],
        counts[SCREEN_ACCEPTED], guarded, counts[SUBSAMPLED], counts[DRAWN], st.exact_lo[k],
        st.lo[k], counts[REFRESHES], counts[DISAGREEMENTS], skip, lab.count[0],
    )

"""One scan of exact delayed acceptance for ``K`` targets: a second-order surrogate screens
every move, and only the moves it lets through pay for the exact ratio on the indexed points.

**The surrogate.** The log-likelihood is expanded to second order in the targets' positions
``p = (p_1, ..., p_K)`` at an expansion point ``p^``:
``L~(p) = L(p^) + sum_t g_t . d_t + 1/2 sum_{t,s} d_t^T H_ts d_s``, ``d_t = p_t - p^_t``, with
the superposition's gradient ``g_t = sum_i w_it Sigma_t^{-1}(z_i - p^_t)`` and Hessian blocks
``H_tt = sum_i w_it (1 - w_it) g_it g_it^T - w_it Sigma_t^{-1}`` and, for ``t != s``,
``H_ts = -sum_i w_it w_is g_it g_is^T`` (:mod:`smcmc.models.superposition_terms`), non-zero
only where two targets share points. A move of target ``t`` changes ``L~`` by
``g_t . (d'_t - d_t) + 1/2 (d'_t^T H_tt d'_t - d_t^T H_tt d_t) + (d'_t - d_t)^T sum_{s != t}
H_ts d_s``: ``O(K)``, the cross terms carrying the blocks that are not at the expansion point.

**Delayed acceptance** (Christen & Fox 2005). Stage 1 accepts with ``min(1, e^{dL~} prior
and proposal terms)``, that is when ``dL~`` exceeds the move's threshold; stage 2 with
``min(1, e^{dL - dL~})``, ``dL`` the exact ratio (:mod:`smcmc.kernels.scans.standard`, with its
cache and index). The chain is exactly invariant for the same target as the standard sampler's;
the surrogate only decides how often stage 2 is paid for.

**The expansion point** is the mode of each target's position given the others, under the
likelihood and the Gaussian predictive ``N(H A mean_t, H (A C_t A^T + Q) H^T)`` of its stored
particles (``C_t`` their covariance): Newton steps (MAP-EM steps where the log posterior is not
concave), target by target, each step kept only if it raises that log posterior (halved
otherwise). Then, per target, a second ascent from the densest block of points in its gate
away from that mode (:func:`second_mode`, as :mod:`smcmc.kernels.chain.mode` does for the Laplace
filter); the mode of the larger Laplace mass is kept. The chain starts there
(:func:`smcmc.kernels.chain.moves.start_at`).

**The guard**, target by target. Where the quadratic surrogate is lighter-tailed than the posterior
(few target points, a broad or skewed posterior), the screen rejects the moves into the tails and a
chain that gets there stays. A target's moves are decided by exact MH from the start of the scan
when its posterior has a second mode within :data:`BIMODAL_GAP` nats of Laplace mass (a quadratic
around one mode has no mass at the other), or its mode explains fewer than :data:`GUARD_MIN_TARGET`
expected points (``sum_i w_it``), or from the middle of burn-in on when its second stage accepted
fewer than ``guard`` of the moves that passed the screen in the first half of burn-in (``guard =
0``: never). An all-target draw is screened only while no target is guarded. The decisions use
burn-in only, so the kept samples come from one fixed kernel per target.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.grid import UNION_CELLS, cell_span, union_cells
from smcmc.kernels.chain.guided import (
    Guide,
    build_guide,
    propose_guided,
    propose_guided_joint,
    reweigh,
)
from smcmc.kernels.chain.labels import Labelled, exchange_pairs, keep_labelled, new_labelled
from smcmc.kernels.chain.mode import block_sum
from smcmc.kernels.chain.moves import (
    MOVE_REFINE,
    Chain,
    Motion,
    block_position,
    new_walk,
    predictive_position,
    start_at,
)
from smcmc.kernels.likelihoods.targets import Targets
from smcmc.kernels.scans.standard import (
    MOVE_EXCHANGE,
    MOVE_GUIDED,
    MOVE_GUIDED_JOINT,
    Cache,
    accept_move,
    commit_move,
    commit_one,
    exchanges,
    is_all_block,
    move_ratio,
    one_target_ratio,
    other_blocks,
    propose_move,
    scan_grid,
    start_cache,
)

#: Below this many expected points of a target at its mode (``sum_i w_it``) its posterior is
#: too far from Gaussian for the quadratic surrogate, and too cheap to need it.
GUARD_MIN_TARGET = 10.0

#: A second local mode of a target's position within this many nats of Laplace mass (a
#: thousandth of the mode's) makes its posterior bimodal for the guard.
BIMODAL_GAP = 6.9
#: The second ascent starts at the densest block of at least this many points the target does
#: not explain within this many sds of its predictive (the gate), on at most this many cells a
#: side (:func:`_densest_block`).
MIN_BLOCK_POINTS, GATE_SDS, MAX_CELLS_PER_AXIS = 3, 5.0, 64
#: Why a target's screen is off (``guarded``): too few points at its mode, its second stage's
#: acceptance at mid burn-in, a second mode.
GUARD_FEW_POINTS, GUARD_STAGE2, GUARD_BIMODAL = 1, 2, 3

#: Newton sweeps over the targets, Newton steps per target per sweep, and step halvings.
SWEEPS, STEPS, HALVINGS = 3, 4, 6
#: Newton steps of each of the two ascents that look for a second mode (:func:`second_mode`).
ASCENT_STEPS = 20
#: The Newton decrement at which those ascents stop: 1e-6 nats, far below :data:`BIMODAL_GAP`.
ASCENT_TOL = 1e-6


class MultiDelayedScan(NamedTuple):
    """What :func:`multi_delayed_scan` returns for one scan.

    Attributes
    ----------
    kept : (N - N_burn, K, 4) float64
    accepted : (n_moves,) int64
        Moves accepted (both stages).
    screened : (n_moves,) int64
        Moves that passed stage 1, so that stage 2 computed their exact ratio.
    evaluations : int
        Terms ``log S'_i`` computed (the mode search's included).
    corrected : int
        Of those, the terms of stage 2's exact ratios: the paper's ``S`` summed over the moves
        (0 for a move the screen rejects), for ``D``.
    screen_accepted : int
        Of the moves that passed the screen, those stage 2 accepted.
    guarded : (K,) int64
        Why target ``t``'s screen was switched off: 0 not, 1 few target points at its mode, 2
        the second stage's acceptance in the first half of burn-in (module docstring).
    skipped : (K,) bool
        The targets whose refinements the scan skipped (:func:`refine_skips`).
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
    skipped: np.ndarray
    exchanged: int


@njit(inline="always")
def _expansion_block(rec: Targets, grid, cache: Cache, pos: np.ndarray, t: int,
                     cells: np.ndarray, g: np.ndarray, hess: np.ndarray, cross: bool,
                     mass: np.ndarray) -> int:
    """Add target ``t``'s gradient to ``g[t]``, its Hessian row blocks to ``hess`` (2K, 2K)
    (only ``H_tt`` unless ``cross``) and its expected points ``sum_i w_it`` to ``mass[t]`` at
    the cache's state, whose positions are ``pos`` (K, 2). Returns the points visited."""
    k = pos.shape[0]
    n = union_cells(grid, pos[t, 0], pos[t, 1], pos[t, 0], pos[t, 1], rec.radius[t], cells)
    p00, p01, p11 = rec.prec[t, 0], rec.prec[t, 1], rec.prec[t, 2]
    visited = 0
    # The targets whose shares can meet t's: within the two cut-off radii (beyond, one of the
    # shares is 0 at every point). In increasing order, as the sums over all of them.
    near = np.empty(k, dtype=np.int64)
    n_near = 0
    if cross:
        for s in range(k):
            reach = (rec.radius[t] + rec.radius[s]) * (1.0 + 1e-9)
            if s != t and (pos[s, 0] - pos[t, 0]) ** 2 + (pos[s, 1] - pos[t, 1]) ** 2 <= reach**2:
                near[n_near] = s
                n_near += 1
    for ci in range(n):
        j = cells[ci]
        lo, hi = grid.start[j], grid.start[j + 1]
        visited += hi - lo
        for p in range(lo, hi):
            ut = cache.u[t, p]
            if ut == 0.0:
                continue
            w = ut / cache.s[p]
            mass[t] += w
            dx, dy = cache.zx[p] - pos[t, 0], cache.zy[p] - pos[t, 1]
            gx, gy = p00 * dx + p01 * dy, p01 * dx + p11 * dy
            g[t, 0] += w * gx
            g[t, 1] += w * gy
            b = w * (1.0 - w)
            a = 2 * t
            hess[a, a] += b * gx * gx - w * p00
            hess[a, a + 1] += b * gx * gy - w * p01
            hess[a + 1, a] += b * gy * gx - w * p01
            hess[a + 1, a + 1] += b * gy * gy - w * p11
            if cross:
                for j in range(n_near):
                    s = near[j]
                    us = cache.u[s, p]
                    if us == 0.0:
                        continue
                    ws = us / cache.s[p]
                    ex, ey = cache.zx[p] - pos[s, 0], cache.zy[p] - pos[s, 1]
                    hx = rec.prec[s, 0] * ex + rec.prec[s, 1] * ey
                    hy = rec.prec[s, 1] * ex + rec.prec[s, 2] * ey
                    c = 2 * s
                    hess[a, c] -= w * ws * gx * hx
                    hess[a, c + 1] -= w * ws * gx * hy
                    hess[a + 1, c] -= w * ws * gy * hx
                    hess[a + 1, c + 1] -= w * ws * gy * hy
    return visited


class Sums(NamedTuple):
    """The surrogate's sums at a state (:func:`_expansion_block` adds into them): ``g`` (K, 2),
    ``hess`` (2K, 2K), ``mass`` (K,) (``sum_i w_it``), and the cells' scratch."""

    g: np.ndarray
    hess: np.ndarray
    mass: np.ndarray
    cells: np.ndarray


@njit(inline="always")
def new_sums(k: int) -> Sums:
    return Sums(np.zeros((k, 2)), np.zeros((2 * k, 2 * k)), np.zeros(k),
                np.empty(UNION_CELLS, dtype=np.int64))


@njit(inline="always")
def _ascend(rec: Targets, grid, cache: Cache, pos: np.ndarray, t: int, pred: tuple, steps: int,
            tol: float, sums: Sums) -> tuple[int, float]:
    """Up to ``steps`` Newton steps of target ``t``'s position given the others, under the
    likelihood and its predictive ``pred``
    (:func:`~smcmc.kernels.chain.moves.predictive_position`), each kept only if it raises the
    log posterior (halved otherwise), the cache following. Returns the points visited and
    the log-likelihood gained."""
    m0, m1, v00, v01, v11 = pred
    g, hess, mass, cells = sums
    visited = 0
    gain = 0.0
    for _step in range(steps):
        g[t, 0] = g[t, 1] = mass[t] = 0.0
        hess[2 * t, 2 * t] = hess[2 * t, 2 * t + 1] = 0.0
        hess[2 * t + 1, 2 * t] = hess[2 * t + 1, 2 * t + 1] = 0.0
        visited += _expansion_block(rec, grid, cache, pos, t, cells, g, hess, False, mass)
        d0, d1 = pos[t, 0] - m0, pos[t, 1] - m1
        gr0 = g[t, 0] - (v00 * d0 + v01 * d1)
        gr1 = g[t, 1] - (v01 * d0 + v11 * d1)
        a00 = hess[2 * t, 2 * t] - v00
        a01 = hess[2 * t, 2 * t + 1] - v01
        a11 = hess[2 * t + 1, 2 * t + 1] - v11
        det = a00 * a11 - a01 * a01
        if a00 < 0.0 and det > 0.0:
            s0 = -(a11 * gr0 - a01 * gr1) / det
            s1 = -(-a01 * gr0 + a00 * gr1) / det
            if s0 * gr0 + s1 * gr1 < tol:
                break
        else:
            # Not concave here (between clusters, or among clutter): the MAP-EM step of the
            # target/clutter mixture, (V + sum_i w_it Sigma_t^-1)^-1 grad, an ascent direction
            # (as :mod:`smcmc.kernels.chain.mode`'s); the predictive's scale alone overshoots by
            # orders of magnitude where it is broad.
            b00 = v00 + mass[t] * rec.prec[t, 0]
            b01 = v01 + mass[t] * rec.prec[t, 1]
            b11 = v11 + mass[t] * rec.prec[t, 2]
            bdet = b00 * b11 - b01 * b01
            s0 = (b11 * gr0 - b01 * gr1) / bdet
            s1 = (-b01 * gr0 + b00 * gr1) / bdet
        moved = False
        for _half in range(HALVINGS):
            n0, n1 = pos[t, 0] + s0, pos[t, 1] + s1
            ratio, n, vis = one_target_ratio(rec, grid, cache, t, pos[t, 0], pos[t, 1], n0, n1)
            visited += vis
            e0, e1 = n0 - m0, n1 - m1
            prior = -0.5 * (v00 * (e0 * e0 - d0 * d0) + 2.0 * v01 * (e0 * e1 - d0 * d1)
                            + v11 * (e1 * e1 - d1 * d1))
            if ratio + prior > 0.0:
                commit_one(grid, cache, t, n)
                pos[t, 0], pos[t, 1] = n0, n1
                gain += ratio
                moved = True
                break
            s0 *= 0.5
            s1 *= 0.5
        if not moved:
            break
    return visited, gain


@njit(cache=True)
def mode_search(rec: Targets, grid, cache: Cache, prev: np.ndarray, motion: Motion,
                pos: np.ndarray, tol: float = 0.0) -> int:
    """Move the cache's state to the mode of every target's position given the others (module
    docstring), starting from ``pos`` (K, 2), which it overwrites. A target's steps stop once
    its Newton decrement (twice the log posterior's predicted gain) is below ``tol``: near the
    mode a step gains less than the sums' rounding, and its halvings would each pay for an
    exact ratio to find that out. Returns the points visited."""
    k = pos.shape[0]
    sums = new_sums(k)
    visited = 0
    for _ in range(SWEEPS):
        for t in range(k):
            pred = predictive_position(prev, motion, t)
            vis, _ = _ascend(rec, grid, cache, pos, t, pred, STEPS, tol, sums)
            visited += vis
    return visited


@njit(inline="always")
def eigenvalues(a: float, b: float, c: float) -> tuple[float, float]:
    """The eigenvalues ``(lo, hi)`` of the symmetric matrix ``[[a, b], [b, c]]``."""
    half = 0.5 * (a + c)
    root = math.sqrt(0.25 * (a - c) ** 2 + b * b)
    return half - root, half + root


@njit(inline="always")
def _densest_block(rec: Targets, grid, cache: Cache, t: int, pred: tuple, a0: float,
                   a1: float) -> tuple:
    """The densest 3x3 block of cells, within :data:`GATE_SDS` sds of target ``t``'s predictive
    ``pred`` (its position's, widened by ``Sigma_t``), of the points target ``t`` at its mode
    ``(a0, a1)`` does not explain: each point counts ``1 - w_it`` (the cache's state), so the
    mode's own points count for nearly nothing and clutter or another cluster in full. Blocks
    within two measurement sds of the mode are the mode's own. Cells are as wide as
    ``Sigma_t``'s largest sd (coarser past :data:`MAX_CELLS_PER_AXIS` a side). Returns ``(n, x,
    y)``: the block's weighted count and weighted mean (``n = 0``: no such block)."""
    m0, m1, v00, v01, v11 = pred
    vdet = v00 * v11 - v01 * v01
    p00, p01, p11 = rec.prec[t, 0], rec.prec[t, 1], rec.prec[t, 2]
    pdet = p00 * p11 - p01 * p01
    s00 = v11 / vdet + p11 / pdet
    s01 = -v01 / vdet - p01 / pdet
    s11 = v00 / vdet + p00 / pdet
    det = s00 * s11 - s01 * s01
    if not det > 0.0:
        return 0.0, 0.0, 0.0
    j00, j01, j11 = s11 / det, -s01 / det, s00 / det
    half0, half1 = GATE_SDS * math.sqrt(s00), GATE_SDS * math.sqrt(s11)
    if not (math.isfinite(half0) and math.isfinite(half1)):
        return 0.0, 0.0, 0.0
    lam_min, _ = eigenvalues(p00, p01, p11)  # of Sigma_t^-1: 1 / Sigma_t's largest variance
    width = max(1.0 / math.sqrt(lam_min), 2.0 * max(half0, half1) / MAX_CELLS_PER_AXIS)
    n0 = int(math.ceil(2.0 * half0 / width))  # noqa: RUF046 (numba's ceil types as float)
    n1 = int(math.ceil(2.0 * half1 / width))  # noqa: RUF046
    lo0, lo1 = m0 - half0, m1 - half1
    counts = np.zeros((n0 + 2, n1 + 2))
    sx = np.zeros((n0 + 2, n1 + 2))
    sy = np.zeros((n0 + 2, n1 + 2))
    g2 = GATE_SDS * GATE_SDS
    ix0, ix1, iy0, iy1 = cell_span(grid, m0, m1, max(half0, half1))
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            j = iy * grid.nx + ix
            for p in range(grid.start[j], grid.start[j + 1]):
                zx, zy = cache.zx[p], cache.zy[p]
                dx, dy = zx - m0, zy - m1
                if j00 * dx * dx + 2.0 * j01 * dx * dy + j11 * dy * dy > g2:
                    continue
                c0 = min(max(int((zx - lo0) / width), 0), n0 - 1) + 1
                c1 = min(max(int((zy - lo1) / width), 0), n1 - 1) + 1
                # No intensity at all (no clutter, every share underflowed): unexplained.
                r = 1.0 - cache.u[t, p] / cache.s[p] if cache.s[p] > 0.0 else 1.0
                counts[c0, c1] += r
                sx[c0, c1] += r * zx
                sy[c0, c1] += r * zy
    best, bx, by = 0.0, 0.0, 0.0
    for c0 in range(1, n0 + 1):
        for c1 in range(1, n1 + 1):
            if counts[c0, c1] == 0.0:
                continue
            n, ax, ay = block_sum(counts, sx, sy, c0, c1)
            e0, e1 = ax / n - a0, ay / n - a1
            if n > best and p00 * e0 * e0 + 2.0 * p01 * e0 * e1 + p11 * e1 * e1 > 4.0:
                best, bx, by = n, ax / n, ay / n
    return best, bx, by


@njit(inline="always")
def _log_mass(rec: Targets, grid, cache: Cache, pos: np.ndarray, t: int, pred: tuple,
              sums: Sums) -> tuple[float, int]:
    """The Laplace log mass of target ``t``'s conditional posterior at the cache's state, less
    its log likelihood (which the caller tracks as differences): ``prior - log det(A) / 2``,
    ``A`` the negative Hessian of the log posterior (flat or a saddle: no correction). Returns it
    and the points visited."""
    m0, m1, v00, v01, v11 = pred
    g, hess, mass, cells = sums
    g[t, 0] = g[t, 1] = 0.0
    hess[2 * t, 2 * t] = hess[2 * t, 2 * t + 1] = 0.0
    hess[2 * t + 1, 2 * t] = hess[2 * t + 1, 2 * t + 1] = 0.0
    visited = _expansion_block(rec, grid, cache, pos, t, cells, g, hess, False, mass)
    d0, d1 = pos[t, 0] - m0, pos[t, 1] - m1
    out = -0.5 * (v00 * d0 * d0 + 2.0 * v01 * d0 * d1 + v11 * d1 * d1)
    a00 = v00 - hess[2 * t, 2 * t]
    a01 = v01 - hess[2 * t, 2 * t + 1]
    a11 = v11 - hess[2 * t + 1, 2 * t + 1]
    det = a00 * a11 - a01 * a01
    if a00 > 0.0 and det > 0.0:
        out -= 0.5 * math.log(det)
    return out, visited


@njit(cache=True)
def second_mode(rec: Targets, grid, cache: Cache, prev: np.ndarray, motion: Motion,
                pos: np.ndarray, t: int, tol: float) -> tuple[float, int]:
    """Look for a second local mode of target ``t``'s position given the others, away from its
    mode ``pos[t]`` (:func:`mode_search`): an ascent from the densest block of the points in its
    gate that it does not explain, more than two measurement sds from the mode
    (:func:`_densest_block`). The mode of the larger Laplace mass becomes ``pos[t]`` (the cache
    following). Returns the
    log Laplace mass of the mode less that of the other (``inf``: none found) and the points
    visited."""
    k = pos.shape[0]
    pred = predictive_position(prev, motion, t)
    a0, a1 = pos[t, 0], pos[t, 1]
    n_block, b0, b1 = _densest_block(rec, grid, cache, t, pred, a0, a1)
    if n_block < MIN_BLOCK_POINTS:
        return math.inf, 0
    p00, p01, p11 = rec.prec[t, 0], rec.prec[t, 1], rec.prec[t, 2]
    sums = new_sums(k)
    # Both ascents to convergence, so that their masses compare two modes: the mode search's
    # few steps a target can stop short of one where the start lay between two. Steps that gain
    # less than ASCENT_TOL change no mass by more than that: they are not taken.
    tol = max(tol, ASCENT_TOL)
    visited, _ = _ascend(rec, grid, cache, pos, t, pred, ASCENT_STEPS, tol, sums)
    a0, a1 = pos[t, 0], pos[t, 1]
    mass_a, vis = _log_mass(rec, grid, cache, pos, t, pred, sums)
    visited += vis
    jump, n, vis = one_target_ratio(rec, grid, cache, t, a0, a1, b0, b1)
    commit_one(grid, cache, t, n)
    pos[t, 0], pos[t, 1] = b0, b1
    vis2, gain = _ascend(rec, grid, cache, pos, t, pred, ASCENT_STEPS, tol, sums)
    visited += vis + vis2
    e0, e1 = pos[t, 0] - a0, pos[t, 1] - a1
    if p00 * e0 * e0 + 2.0 * p01 * e0 * e1 + p11 * e1 * e1 < 1e-2:
        return math.inf, visited  # the same mode, reached again
    rest, vis = _log_mass(rec, grid, cache, pos, t, pred, sums)
    visited += vis
    mass_b = jump + gain + rest  # log likelihoods as differences from the first mode's
    if mass_b > mass_a:
        return mass_b - mass_a, visited
    _, n, vis = one_target_ratio(rec, grid, cache, t, pos[t, 0], pos[t, 1], a0, a1)
    commit_one(grid, cache, t, n)
    pos[t, 0], pos[t, 1] = a0, a1
    return mass_a - mass_b, visited + vis


@njit(inline="always")
def _surrogate_change(kind: int, t: int, g: np.ndarray, hess: np.ndarray, d: np.ndarray,
                      dn: np.ndarray, nb_lo: np.ndarray, nb: np.ndarray) -> float:
    """``L~(p') - L~(p)`` for the deviations ``d`` (current) and ``dn`` (proposal) from the
    expansion point, both (2K,): the move's block only, or all of them. Cross terms are summed
    over the neighbours (:func:`neighbours`): the other cross blocks are 0. A one-target move's
    are taken in the order of the blocks, so its sum is the full one's, bit for bit."""
    if is_all_block(kind):
        # Block by block: each target's own block and those of its neighbours, the other
        # cross blocks being 0 (O(K + pairs), not O(K^2)).
        out = 0.0
        for t_ in range(d.shape[0] // 2):
            for a in range(2 * t_, 2 * t_ + 2):
                out += g[t_, a - 2 * t_] * (dn[a] - d[a])
                for b in range(2 * t_, 2 * t_ + 2):
                    out += 0.5 * hess[a, b] * (dn[a] * dn[b] - d[a] * d[b])
                for j in range(nb_lo[t_], nb_lo[t_ + 1]):
                    for b in range(2 * nb[j], 2 * nb[j] + 2):
                        out += 0.5 * hess[a, b] * (dn[a] * dn[b] - d[a] * d[b])
        return out
    a0 = 2 * t
    e0, e1 = dn[a0] - d[a0], dn[a0 + 1] - d[a0 + 1]
    out = g[t, 0] * e0 + g[t, 1] * e1
    out += 0.5 * (hess[a0, a0] * (dn[a0] ** 2 - d[a0] ** 2)
                  + 2.0 * hess[a0, a0 + 1] * (dn[a0] * dn[a0 + 1] - d[a0] * d[a0 + 1])
                  + hess[a0 + 1, a0 + 1] * (dn[a0 + 1] ** 2 - d[a0 + 1] ** 2))
    for j in range(nb_lo[t], nb_lo[t + 1]):
        for b in range(2 * nb[j], 2 * nb[j] + 2):
            out += (e0 * hess[a0, b] + e1 * hess[a0 + 1, b]) * d[b]
    return out


@njit(inline="always")
def neighbours(hess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each target's neighbours, the blocks ``s != t`` whose cross block ``H_ts`` (2, 2) of
    ``hess`` (2K, 2K) has an entry other than 0, in increasing order: ``nb[nb_lo[t]:nb_lo[t +
    1]]``. They are the targets within two cut-off radii."""
    k = hess.shape[0] // 2
    nb_lo = np.zeros(k + 1, dtype=np.int64)
    nb = np.empty(max(k * (k - 1), 1), dtype=np.int64)
    n = 0
    for t in range(k):
        for s in range(k):
            if s != t and (hess[2 * t, 2 * s] != 0.0 or hess[2 * t, 2 * s + 1] != 0.0
                           or hess[2 * t + 1, 2 * s] != 0.0
                           or hess[2 * t + 1, 2 * s + 1] != 0.0):
                nb[n] = s
                n += 1
        nb_lo[t + 1] = n
    return nb_lo, nb[:n]


@njit(inline="always")
def proposal_deviations(kind: int, t: int, h: np.ndarray, xs: np.ndarray, pos: np.ndarray,
                        d: np.ndarray, dn: np.ndarray, last: np.ndarray) -> None:
    """Fill ``dn`` (2K,) with the proposal ``xs``'s deviations from the expansion point ``pos``.
    ``dn`` equals ``d`` but at the blocks the last call wrote (``last[0]``: a block, -1: every
    block), which are reset first, so a one-target move costs O(1), not O(K)."""
    k = pos.shape[0]
    b0, b1 = (0, k) if last[0] < 0 else (last[0], last[0] + 1)
    for b in range(b0, b1):
        dn[2 * b], dn[2 * b + 1] = d[2 * b], d[2 * b + 1]
    b0, b1 = (0, k) if is_all_block(kind) else (t, t + 1)
    for b in range(b0, b1):
        q0, q1 = block_position(h, xs, b)
        dn[2 * b], dn[2 * b + 1] = q0 - pos[b, 0], q1 - pos[b, 1]
    last[0] = -1 if is_all_block(kind) else t


@njit(inline="always")
def accept_deviations(kind: int, t: int, d: np.ndarray, dn: np.ndarray) -> None:
    """The accepted proposal's deviations become the state's: ``dn`` equals ``d`` but at the
    moved blocks (:func:`proposal_deviations`)."""
    b0, b1 = (0, d.shape[0] // 2) if is_all_block(kind) else (t, t + 1)
    for b in range(2 * b0, 2 * b1):
        d[b] = dn[b]


@njit(inline="always")
def screen_start(prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, rec: Targets,
                 guard: float, tol: float, walk, rng) -> tuple:
    """A screened scan's start (module docstring): the grid and the cache, the mode search from
    the predicted positions (``tol`` as :func:`mode_search`'s), the chain's start there, the
    surrogate's gradient and Hessian blocks at the mode, the targets' neighbours
    (:func:`neighbours`) and the guard's first criterion. Returns ``(grid, cache, pos, g, hess,
    nb_lo, nb, guarded, evaluations)``."""
    k = prev.shape[1]
    # The search starts at the predicted positions: the chain's cache is built there first.
    start = np.empty((k, 4))
    pos = np.empty((k, 2))
    for t in range(k):
        m0, m1, _, _, _ = predictive_position(prev, motion, t)
        pos[t, 0], pos[t, 1] = m0, m1
        start[t, 0], start[t, 1], start[t, 2], start[t, 3] = m0, m1, 0.0, 0.0
    grid = scan_grid(rec, zx, zy)
    cache, _ = start_cache(rec, zx, zy, grid, start, motion.h)
    evaluations = zx.shape[0]
    evaluations += mode_search(rec, grid, cache, prev, motion, pos, tol)
    gaps = np.full(k, math.inf)
    for t in range(k):
        gaps[t], visited = second_mode(rec, grid, cache, prev, motion, pos, t, tol)
        evaluations += visited
    start_at(prev, motion, pos, rng, walk.xprev, walk.x)
    g = np.zeros((k, 2))
    hess = np.zeros((2 * k, 2 * k))
    mass = np.zeros(k)
    cells = np.empty(UNION_CELLS, dtype=np.int64)
    for t in range(k):
        evaluations += _expansion_block(rec, grid, cache, pos, t, cells, g, hess, True, mass)
    guarded = np.zeros(k, dtype=np.int64)
    if guard > 0.0:
        for t in range(k):
            if gaps[t] < BIMODAL_GAP:
                guarded[t] = GUARD_BIMODAL
            elif mass[t] < GUARD_MIN_TARGET:
                guarded[t] = GUARD_FEW_POINTS
    nb_lo, nb = neighbours(hess)
    return grid, cache, pos, g, hess, nb_lo, nb, guarded, evaluations


@njit(inline="always")
def propose_screened(kind: int, t: int, prev: np.ndarray, motion: Motion, chol_prop: np.ndarray,
                     walk, guide: Guide, rng) -> float:
    """A screened sampler's proposal: the guided joint draw (:mod:`smcmc.kernels.chain.guided`)
    for its kind, any other as :func:`smcmc.kernels.scans.standard.propose_move`."""
    if kind == MOVE_GUIDED:
        other_blocks(walk, t)
        return propose_guided(guide, t, prev, motion, walk, rng)
    if kind == MOVE_GUIDED_JOINT:
        return propose_guided_joint(guide, prev, motion, walk, rng)
    return propose_move(kind, t, prev, motion, chol_prop, walk, rng)


@njit(inline="always")
def refine_skips(moves: np.ndarray, guide: Guide, nb_lo: np.ndarray) -> np.ndarray:
    """Which targets' refinements the scan skips: those with a guide, a guided joint draw of
    their own in the move list, and no neighbour (:func:`neighbours`: no other target's shares
    meet theirs). Their guided draws are nearly independent draws from the conditional
    posterior, and the refinement's random walk added little but its cost (measured: the same
    NEES and effective sample sizes on the regime sweep, and about 10 % less time a scan at 500
    and 2500 points). A target that shares points with another keeps it: its guide ignores the
    cross terms, and without the refinement a chain of two targets 1 sd apart stalled (NEES 25
    on one run of the separation suite's s=1 cell of 8, 2.2-3.2 with it). The choice is fixed
    for the scan before the chain starts, so the chain is a fixed composition of invariant
    kernels."""
    skip = np.zeros(guide.active.shape[0], dtype=np.bool_)
    for mv in range(moves.shape[0]):
        t = moves[mv, 1]
        if moves[mv, 0] == MOVE_GUIDED and guide.active[t] and nb_lo[t + 1] == nb_lo[t]:
            skip[t] = True
    return skip


@njit(inline="always")
def mid_burn_guard(guarded: np.ndarray, passed: np.ndarray, accepted: np.ndarray,
                    guard: float) -> int:
    """The guard's second criterion at mid burn-in: a target whose second stages accepted less
    than a fraction ``guard`` of its passes is guarded from then on. Returns how many targets
    it guarded."""
    n = 0
    for t in range(guarded.shape[0]):
        if guarded[t] == 0 and passed[t] > 0 and accepted[t] < guard * passed[t]:
            guarded[t] = GUARD_STAGE2
            n += 1
    return n


@njit(cache=True)
def multi_delayed_scan(
    prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, chain: Chain,
    rec: Targets, guard: float, rng,
) -> MultiDelayedScan:
    """Run the ``N = n_iter`` iterations of one scan for ``K`` targets with exact delayed
    acceptance (module docstring).

    Parameters
    ----------
    prev, zx, zy, motion, chain, rec, rng :
        as :func:`smcmc.kernels.scans.standard.multi_standard_scan`.
    guard : float
        The second stage's acceptance below which a target's screen is switched off (module
        docstring); 0: never.

    Returns
    -------
    MultiDelayedScan
    """
    n_iter, n_burn, chol_prop, moves = chain.n_iter, chain.n_burn, chain.chol_prop, chain.moves
    h = motion.h
    k = prev.shape[1]
    n_moves = moves.shape[0]
    kept = np.empty((n_iter - n_burn, k, 4))
    accepted = np.zeros(n_moves, dtype=np.int64)
    screened = np.zeros(n_moves, dtype=np.int64)
    walk = new_walk(k)
    grid, cache, pos, g, hess, nb_lo, nb, guarded, evaluations = screen_start(
        prev, zx, zy, motion, rec, guard, 0.0, walk, rng
    )
    guide = build_guide(prev, motion, pos, g, hess, guarded)
    skip = refine_skips(moves, guide, nb_lo)
    lab = new_labelled(prev, motion, rec, exchanges(moves))
    stored = lab.prev
    passed_t = np.zeros(k, dtype=np.int64)
    accepted_t = np.zeros(k, dtype=np.int64)
    n_guarded = np.count_nonzero(guarded)
    half = n_burn // 2
    d = np.zeros(2 * k)
    dn = np.zeros(2 * k)
    dlast = np.full(1, -1, dtype=np.int64)
    gen = 0
    corrected = 0
    screen_accepted = 0
    for it in range(n_iter):
        if it == half and guard > 0.0 and half > 0:
            n_guarded += mid_burn_guard(guarded, passed_t, accepted_t, guard)
        for mv in range(n_moves):
            kind, t = moves[mv, 0], moves[mv, 1]
            if (kind == MOVE_REFINE and skip[t]) or kind == MOVE_EXCHANGE:
                continue
            threshold = propose_screened(kind, t, stored, motion, chol_prop, walk, guide, rng)
            exact = n_guarded > 0 if is_all_block(kind) else guarded[t] > 0
            if exact:
                # The guard: exact MH on the indexed points, as the standard sampler decides.
                gen += 1
                ratio, n, visited = move_ratio(rec, grid, cache, kind, t, walk, h, gen)
                evaluations += visited
                corrected += visited
                if ratio > threshold:
                    commit_move(grid, cache, kind, t, n)
                    accept_move(kind, t, walk)
                    _deviations(walk.x, h, pos, d)
                    dlast[0] = -1
                    accepted[mv] += 1
                continue
            proposal_deviations(kind, t, h, walk.xs, pos, d, dn, dlast)
            approx = _surrogate_change(kind, t, g, hess, d, dn, nb_lo, nb)
            if not approx > threshold:
                continue
            screened[mv] += 1
            log_u2 = np.log(rng.random())
            gen += 1
            ratio, n, visited = move_ratio(rec, grid, cache, kind, t, walk, h, gen)
            evaluations += visited
            corrected += visited
            ok = ratio - approx > log_u2
            if it < half and not is_all_block(kind):
                passed_t[t] += 1
                accepted_t[t] += ok
            if ok:
                screen_accepted += 1
                commit_move(grid, cache, kind, t, n)
                accept_move(kind, t, walk)
                accept_deviations(kind, t, d, dn)
                accepted[mv] += 1
        exchange_guided(lab, it, walk, motion, guide, rng)
        if it >= n_burn:
            keep_labelled(kept, it - n_burn, walk.x, lab.labels)
    return MultiDelayedScan(kept, accepted, screened, evaluations, corrected, screen_accepted,
                            guarded, skip, lab.count[0])


@njit(inline="always")
def exchange_guided(lab: Labelled, it: int, walk, motion: Motion, guide: Guide, rng) -> None:
    """The label exchange (:func:`smcmc.kernels.chain.labels.exchange_pairs`), the guides of
    the slots whose label changed re-weighed on their new stored particles."""
    if exchange_pairs(lab, it, walk, motion, rng):
        for t in range(lab.changed.shape[0]):
            if lab.changed[t]:
                reweigh(guide, lab.prev, motion, t)


@njit(inline="always")
def _deviations(x: np.ndarray, h: np.ndarray, pos: np.ndarray, d: np.ndarray) -> None:
    """``d = H x_t - p^_t`` of every block, (2K,)."""
    for b in range(x.shape[0]):
        q0, q1 = block_position(h, x, b)
        d[2 * b], d[2 * b + 1] = q0 - pos[b, 0], q1 - pos[b, 1]

"""One scan of sequential MCMC for ``K`` targets on the full data, with cached intensities and
the spatial index (Septier, Pang, Carmi & Godsill 2009; Carmi, Septier & Godsill 2012).

**Cache.** Every point keeps its total intensity ``S_i = c_i + sum_t u_it``, ``log S_i`` and the
share ``u_it`` of every target (:mod:`smcmc.kernels.likelihoods.targets`). A move of target ``t``
changes ``S_i`` by ``u'_it - u_it`` only, so its likelihood ratio ``sum_i log S'_i - log S_i`` costs
one share and one logarithm per visited point, whatever ``K``. ``S'_i = S_i - u_it + u'_it`` is
formed incrementally; where that cancels more than :data:`CANCEL` of ``S_i`` (a target leaving a
point with little else around it) it is summed afresh from the shares instead. ``S_i`` is summed
afresh for every point at the start of each scan, so rounding does not build up across scans.

**Index.** With the record's cut-offs (``index=True``) a share beyond ``cut2_t`` is 0, and the
points a move of target ``t`` can change are those within ``radius_t`` of its current or its
proposed position: the cells of the grid (:mod:`smcmc.kernels.chain.grid`) near either. Without
cut-offs the grid is one cell and every point is visited: the full sums.

**Moves** are the rows ``(kind, block)`` of ``chain.moves`` (:mod:`smcmc.kernels.chain.moves`):
:data:`~smcmc.kernels.chain.moves.MOVE_JOINT` (all blocks from one stored particle and the
transition: the empirical joint previous posterior), :data:`MOVE_JOINT_MARGINAL` (all blocks,
each from a stored particle of its own), :data:`MOVE_BLOCK_DRAW` (block ``t`` and its
``x_{k-1,t}`` from a stored particle's block ``t``: a per-target joint draw) and
:data:`~smcmc.kernels.chain.moves.MOVE_REFINE` (a random walk on block ``t``). Per-target draws need
target ``t``'s previous posterior alone; they take the product of the stored marginals, as
those papers do, so a chain that uses them samples ``p(z | x_k) prod_t p(x_kt | x_{k-1,t})
phat_t(x_{k-1,t})`` and its all-block draw must be the marginal one. A chain of
``MOVE_JOINT`` and refinements only samples the joint empirical previous posterior instead.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from smcmc.kernels.chain.grid import UNION_CELLS, build_grid, cell_span, union_cells
from smcmc.kernels.chain.labels import exchange_pairs, keep_labelled, new_labelled
from smcmc.kernels.chain.moves import (
    MOVE_JOINT,
    MOVE_REFINE,
    Chain,
    Motion,
    Walk,
    block_position,
    new_walk,
    noise_into_block,
    predict_block,
    refine_threshold,
)
from smcmc.kernels.likelihoods.targets import Targets, quad, share

#: Move kinds beyond :mod:`smcmc.kernels.chain.moves`'s: an all-block draw with one stored particle
#: per block, a per-target joint draw of one block (module docstring), the guided joint
#: draws of one block and of all blocks from one stored particle
#: (:mod:`smcmc.kernels.chain.guided`; the screened samplers only), and the label exchange
#: (:mod:`smcmc.kernels.chain.labels`: a row that switches it on, run at the end of every
#: :data:`~smcmc.kernels.chain.labels.EXCHANGE_EVERY`-th iteration).
MOVE_JOINT_MARGINAL, MOVE_BLOCK_DRAW, MOVE_GUIDED, MOVE_GUIDED_JOINT, MOVE_EXCHANGE = 2, 3, 4, 5, 6
#: An incremental ``S'_i`` that keeps less than this fraction of ``S_i`` is summed afresh: its
#: rounding error, about ``2^-53 S_i``, would otherwise exceed ``2^-33`` of the result.
CANCEL = 2.0**-20


class MultiScan(NamedTuple):
    """What :func:`multi_standard_scan` returns for one scan.

    Attributes
    ----------
    kept : (N - N_burn, K, 4) float64
        The kept samples of ``x_k``, in the targets' order.
    accepted : (n_moves,) int64
        Accepted proposals of every row of the move list.
    evaluations : int
        Terms ``log S'_i`` computed (points whose intensity a move changes).
    exchanged : int
        Label exchanges (:mod:`smcmc.kernels.chain.labels`).
    """

    kept: np.ndarray
    accepted: np.ndarray
    evaluations: int
    exchanged: int


class Cache(NamedTuple):
    """The scan's points in cell order and the intensities of the chain's current state (module
    docstring), with the scratch of a proposal's.

    ``zx, zy, c`` (M,): the points and their clutter intensity, cell by cell (the grid's
    order), so that every visit reads contiguous runs. ``s, log_s`` (M,) and ``u`` (K, M): the
    current ``S_i``, ``log S_i`` and shares. ``new_s, new_log, new_u`` (M,) and ``new_shares``
    (K, M): a proposal's, at the same positions. ``cells[:n]`` the cells a proposal visited,
    ``cell_stamp`` (n_cells,) marks them for an all-block move, whose targets visit
    ``block_cells[t, :block_count[t]]`` each."""

    zx: np.ndarray
    zy: np.ndarray
    c: np.ndarray
    s: np.ndarray
    log_s: np.ndarray
    u: np.ndarray
    new_s: np.ndarray
    new_log: np.ndarray
    new_u: np.ndarray
    new_shares: np.ndarray
    cells: np.ndarray
    cell_stamp: np.ndarray
    block_cells: np.ndarray
    block_count: np.ndarray


@njit(cache=True)
def start_cache(rec: Targets, zx: np.ndarray, zy: np.ndarray, grid, x: np.ndarray,
                h: np.ndarray) -> tuple[Cache, float]:
    """The :class:`Cache` of state ``x`` (K, 4) on a scan bucketed by ``grid``; its
    log-likelihood ``sum log S_i``. A target's shares are computed in the cells within its
    cut-off radius only (they are 0 beyond it), so the cost is the points near the targets,
    not ``M K``."""
    m, k = zx.shape[0], x.shape[0]
    n_cells = grid.start.shape[0] - 1
    order = grid.order
    cache = Cache(
        np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.zeros((k, m)),
        np.empty(m), np.empty(m), np.empty(m), np.empty((k, m)),
        np.empty(max(n_cells, UNION_CELLS), dtype=np.int64), np.zeros(n_cells, dtype=np.int64),
        np.empty((k, UNION_CELLS), dtype=np.int64), np.zeros(k, dtype=np.int64),
    )
    for p in range(m):
        cache.zx[p] = zx[order[p]]
        cache.zy[p] = zy[order[p]]
        cache.c[p] = rec.c[order[p]]
    for p in range(m):
        cache.s[p] = cache.c[p]
    for t in range(k):
        p0, p1 = block_position(h, x, t)
        i0, i1, j0, j1 = cell_span(grid, p0, p1, rec.radius[t])
        for iy in range(j0, j1 + 1):
            for p in range(grid.start[iy * grid.nx + i0], grid.start[iy * grid.nx + i1 + 1]):
                # share(), its exp taken only within the cut-off: most of the cells' points
                # lie beyond it, and u is 0 there already.
                dx, dy = cache.zx[p] - p0, cache.zy[p] - p1
                if quad(rec, t, dx, dy) <= rec.cut2[t]:
                    w = share(rec, t, dx, dy)
                    cache.u[t, p] = w
                    cache.s[p] += w
    total = 0.0
    for p in range(m):
        cache.log_s[p] = np.log(cache.s[p])
        total += cache.log_s[p]
    return cache, total


@njit(inline="always")
def one_target_ratio(
    rec: Targets, grid, cache: Cache, t: int, c0: float, c1: float, n0: float, n1: float,
) -> tuple[float, int, int]:
    """``sum_i log S'_i - log S_i`` for target ``t`` moved from ``(c0, c1)`` to ``(n0, n1)``:
    the new shares, ``S`` and ``log S`` of the visited cells go to the scratch
    (``cache.cells[:n]``). Returns the ratio, ``n`` and the points visited."""
    n = union_cells(grid, c0, c1, n0, n1, rec.radius[t], cache.cells)
    zx, zy, u, s_cur, log_cur = cache.zx, cache.zy, cache.u, cache.s, cache.log_s
    new_u, new_s, new_log = cache.new_u, cache.new_s, cache.new_log
    ratio = 0.0
    visited = 0
    for ci in range(n):
        j = cache.cells[ci]
        lo, hi = grid.start[j], grid.start[j + 1]
        visited += hi - lo
        for p in range(lo, hi):
            w = share(rec, t, zx[p] - n0, zy[p] - n1)
            new_u[p] = w
            new_s[p] = s_cur[p] - u[t, p] + w
        for p in range(lo, hi):
            if new_s[p] < CANCEL * s_cur[p]:
                # Cancellation (module docstring): sum the others afresh.
                v = cache.c[p] + new_u[p]
                for r in range(u.shape[0]):
                    if r != t:
                        v += u[r, p]
                new_s[p] = v
        for p in range(lo, hi):
            # Beyond the cut-off at both positions S is unchanged, bit for bit, and so is its
            # logarithm: most points of the cells, which a disc does not fill, pay no log.
            lg = log_cur[p] if new_s[p] == s_cur[p] else np.log(new_s[p])
            new_log[p] = lg
            ratio += lg - log_cur[p]
    return ratio, n, visited


@njit(inline="always")
def commit_one(grid, cache: Cache, t: int, n: int) -> None:
    """Make the last one-target proposal's intensities (its ``n`` cells) the current ones."""
    for ci in range(n):
        j = cache.cells[ci]
        for p in range(grid.start[j], grid.start[j + 1]):
            cache.u[t, p] = cache.new_u[p]
            cache.s[p] = cache.new_s[p]
            cache.log_s[p] = cache.new_log[p]


@njit(inline="always")
def all_block_ratio(
    rec: Targets, grid, cache: Cache, x: np.ndarray, xs: np.ndarray, h: np.ndarray, gen: int,
) -> tuple[float, int, int]:
    """``sum_i log S'_i - log S_i`` for every block moved from ``x`` to ``xs``. Each target
    updates the shares of the cells near its current or proposed position
    (``cache.block_cells[t]``), so a point far from all but one target pays for one share; the
    union of the cells (``cache.cells``) then takes its logarithms once. Returns the ratio, the
    number of cells in the union and the shares computed."""
    n = 0
    stamp = cache.cell_stamp
    zx, zy, u, s_cur = cache.zx, cache.zy, cache.u, cache.s
    new_s, new_shares = cache.new_s, cache.new_shares
    visited = 0
    for t in range(x.shape[0]):
        c0, c1 = block_position(h, x, t)
        n0, n1 = block_position(h, xs, t)
        mine = cache.block_cells[t]
        nt = union_cells(grid, c0, c1, n0, n1, rec.radius[t], mine)
        cache.block_count[t] = nt
        for ci in range(nt):
            j = mine[ci]
            lo, hi = grid.start[j], grid.start[j + 1]
            if stamp[j] != gen:
                stamp[j] = gen
                cache.cells[n] = j
                n += 1
                for p in range(lo, hi):
                    new_s[p] = s_cur[p]
            visited += hi - lo
            for p in range(lo, hi):
                w = share(rec, t, zx[p] - n0, zy[p] - n1)
                new_shares[t, p] = w
                new_s[p] += w - u[t, p]
    ratio = 0.0
    for ci in range(n):
        j = cache.cells[ci]
        for p in range(grid.start[j], grid.start[j + 1]):
            if new_s[p] < CANCEL * s_cur[p]:
                # Cancellation (module docstring): every share at the proposal afresh.
                v = cache.c[p]
                for t in range(xs.shape[0]):
                    n0, n1 = block_position(h, xs, t)
                    v += share(rec, t, zx[p] - n0, zy[p] - n1)
                new_s[p] = v
        for p in range(grid.start[j], grid.start[j + 1]):
            # As one_target_ratio: an unchanged S keeps its logarithm.
            lg = cache.log_s[p] if new_s[p] == s_cur[p] else np.log(new_s[p])
            cache.new_log[p] = lg
            ratio += lg - cache.log_s[p]
    return ratio, n, visited


@njit(inline="always")
def commit_all(grid, cache: Cache, n: int) -> None:
    """Make the last all-block proposal's intensities the current ones: each target's shares
    in its cells, the totals in the union's ``n`` cells."""
    for t in range(cache.u.shape[0]):
        mine = cache.block_cells[t]
        for ci in range(cache.block_count[t]):
            j = mine[ci]
            for p in range(grid.start[j], grid.start[j + 1]):
                cache.u[t, p] = cache.new_shares[t, p]
    for ci in range(n):
        j = cache.cells[ci]
        for p in range(grid.start[j], grid.start[j + 1]):
            cache.s[p] = cache.new_s[p]
            cache.log_s[p] = cache.new_log[p]


@njit(inline="always")
def _block_from(prev: np.ndarray, j: int, motion: Motion, rng, t: int, xprev_s: np.ndarray,
                xs: np.ndarray, work: np.ndarray) -> None:
    """Block ``t`` of ``(x_k*, x_{k-1}*)`` from stored particle ``j``'s block and the
    transition."""
    for r in range(4):
        xprev_s[t, r] = prev[j, t, r]
    predict_block(motion.a, xprev_s, t, work)
    noise_into_block(work, motion.chol_q, rng, xs, t)


@njit(inline="always")
def draw_block(prev: np.ndarray, motion: Motion, rng, t: int, xprev_s: np.ndarray,
               xs: np.ndarray, work: np.ndarray) -> None:
    """Block ``t`` of ``(x_k*, x_{k-1}*)``: a uniform stored particle's block ``t``, then the
    transition."""
    _block_from(prev, rng.integers(0, prev.shape[0]), motion, rng, t, xprev_s, xs, work)


@njit(inline="always")
def draw_all(prev, motion: Motion, rng, marginal: bool, xprev_out, x_out, work) -> None:
    """All blocks of ``(x_k*, x_{k-1}*)``: from one stored particle, or (``marginal``) each
    block from a stored particle of its own."""
    j = rng.integers(0, prev.shape[0])
    for t in range(prev.shape[1]):
        if marginal and t > 0:
            j = rng.integers(0, prev.shape[0])
        _block_from(prev, j, motion, rng, t, xprev_out, x_out, work)


@njit(inline="always")
def is_all_block(kind: int) -> bool:
    return kind == MOVE_JOINT or kind == MOVE_JOINT_MARGINAL or kind == MOVE_GUIDED_JOINT


@njit(inline="always")
def marginal_mix(moves: np.ndarray) -> bool:
    """Whether a move list samples the product of the stored marginals (it has per-target or
    marginal all-block draws: module docstring)."""
    for mv in range(moves.shape[0]):
        if moves[mv, 0] == MOVE_JOINT_MARGINAL or moves[mv, 0] == MOVE_BLOCK_DRAW:
            return True
    return False


@njit(inline="always")
def exchanges(moves: np.ndarray) -> bool:
    """Whether the chain exchanges labels: a :data:`MOVE_EXCHANGE` row, and a list that samples
    the product of the stored marginals (the target of :mod:`smcmc.kernels.chain.labels`)."""
    for mv in range(moves.shape[0]):
        if moves[mv, 0] == MOVE_EXCHANGE:
            return marginal_mix(moves)
    return False


@njit(inline="always")
def other_blocks(walk: Walk, t: int) -> None:
    """The proposal's blocks other than ``t`` become the state's: only those the last proposal
    wrote need copying, so a one-target move costs O(1), not O(K)."""
    x, xs = walk.x, walk.xs
    last = walk.last[0]
    b0, b1 = (0, x.shape[0]) if last < 0 else (last, last + 1)
    for b in range(b0, b1):
        if b != t:
            for r in range(4):
                xs[b, r] = x[b, r]
    walk.last[0] = t


@njit(inline="always")
def propose_move(kind: int, t: int, prev: np.ndarray, motion: Motion, chol_prop: np.ndarray,
                 walk: Walk, rng) -> float:
    """Draw one move's proposal into ``walk.xs`` (and ``walk.xprev_s``) and return its threshold
    ``log u`` (plus a refinement's prior terms), as :func:`smcmc.kernels.chain.moves.propose`."""
    x, xs, work = walk.x, walk.xs, walk.work
    if is_all_block(kind):
        draw_all(prev, motion, rng, kind == MOVE_JOINT_MARGINAL, walk.xprev_s, xs, work)
        walk.last[0] = -1
        return np.log(rng.random())
    other_blocks(walk, t)
    if kind == MOVE_REFINE:
        predict_block(motion.a, walk.xprev, t, walk.pred)
        for r in range(4):
            work[r] = x[t, r]
        noise_into_block(work, chol_prop, rng, xs, t)
        return refine_threshold(x, xs, t, walk.pred, motion.q_prec, np.log(rng.random()))
    draw_block(prev, motion, rng, t, walk.xprev_s, xs, work)
    return np.log(rng.random())


@njit(inline="always")
def accept_move(kind: int, t: int, walk: Walk) -> None:
    """Make the proposal the chain's state: every block for an all-block draw, block ``t``
    otherwise, with its ``x_{k-1}`` for a draw."""
    x, xs, xprev, xprev_s = walk.x, walk.xs, walk.xprev, walk.xprev_s
    for b in range(x.shape[0]):
        if is_all_block(kind) or b == t:
            for r in range(4):
                x[b, r] = xs[b, r]
            if kind != MOVE_REFINE:
                for r in range(4):
                    xprev[b, r] = xprev_s[b, r]


@njit(inline="always")
def scan_grid(rec: Targets, zx: np.ndarray, zy: np.ndarray):
    """The grid of a scan, with cells as wide as the widest cut-off disc's radius."""
    width = 0.0
    for t in range(rec.radius.shape[0]):
        width = max(width, rec.radius[t])
    return build_grid(zx, zy, width)


@njit(inline="always")
def move_ratio(rec: Targets, grid, cache: Cache, kind: int, t: int, walk: Walk, h: np.ndarray,
               gen: int) -> tuple[float, int, int]:
    """The exact log-likelihood ratio of the proposal in ``walk`` (scratch filled for
    :func:`commit_move`): ``(ratio, n_cells, points visited)``."""
    if is_all_block(kind):
        return all_block_ratio(rec, grid, cache, walk.x, walk.xs, h, gen)
    c0, c1 = block_position(h, walk.x, t)
    n0, n1 = block_position(h, walk.xs, t)
    return one_target_ratio(rec, grid, cache, t, c0, c1, n0, n1)


@njit(inline="always")
def commit_move(grid, cache: Cache, kind: int, t: int, n: int) -> None:
    if is_all_block(kind):
        commit_all(grid, cache, n)
    else:
        commit_one(grid, cache, t, n)


@njit(cache=True)
def multi_standard_scan(
    prev: np.ndarray, zx: np.ndarray, zy: np.ndarray, motion: Motion, chain: Chain,
    rec: Targets, rng,
) -> MultiScan:
    """Run the ``N = n_iter`` iterations of one scan for ``K`` targets on the full data.

    Parameters
    ----------
    prev : (N_p, K, 4) particles of ``x_{k-1}`` (unweighted).
    zx, zy : (M_k,) the scan's points.
    motion, chain : as :func:`smcmc.kernels.scans.paper.standard_scan`; the moves may also be
        :data:`MOVE_JOINT_MARGINAL` and :data:`MOVE_BLOCK_DRAW` rows (module docstring).
    rec : :class:`~smcmc.kernels.likelihoods.targets.Targets` of this scan (with cut-offs: the
        index).
    rng : numpy ``Generator``.

    Returns
    -------
    MultiScan

    Notes
    -----
    The chain starts from an all-block draw (marginal if the list samples the product of the
    marginals), taken as accepted. With one target and Algorithm 1's list the random numbers
    are drawn in :func:`smcmc.kernels.scans.paper.standard_scan`'s order, so the two kernels take
    the same decisions wherever the sums' rounding does not decide (the same chains, bit for
    bit, in every case tested).
    """
    n_iter, n_burn, chol_prop, moves = chain.n_iter, chain.n_burn, chain.chol_prop, chain.moves
    h = motion.h
    k = prev.shape[1]
    kept = np.empty((n_iter - n_burn, k, 4))
    accepted = np.zeros(moves.shape[0], dtype=np.int64)
    walk = new_walk(k)
    draw_all(prev, motion, rng, marginal_mix(moves), walk.xprev, walk.x, walk.work)
    grid = scan_grid(rec, zx, zy)
    cache, _ = start_cache(rec, zx, zy, grid, walk.x, h)
    evaluations = zx.shape[0]
    lab = new_labelled(prev, motion, rec, exchanges(moves))
    stored = lab.prev
    gen = 0
    for it in range(n_iter):
        for mv in range(moves.shape[0]):
            kind, t = moves[mv, 0], moves[mv, 1]
            if kind == MOVE_EXCHANGE:
                continue
            threshold = propose_move(kind, t, stored, motion, chol_prop, walk, rng)
            gen += 1
            ratio, n, visited = move_ratio(rec, grid, cache, kind, t, walk, h, gen)
            evaluations += visited
            if ratio > threshold:
                commit_move(grid, cache, kind, t, n)
                accept_move(kind, t, walk)
                accepted[mv] += 1
        exchange_pairs(lab, it, walk, motion, rng)
        if it >= n_burn:
            keep_labelled(kept, it - n_burn, walk.x, lab.labels)
    return MultiScan(kept, accepted, evaluations, lab.count[0])


#: The move mixes of :func:`target_moves`.
MIXES = ("per-target", "joint")
#: The joint draws of :func:`target_moves`: the paper's (from the predictive) or guided.
DRAWS = ("guided", "prior")


def target_moves(n_targets: int, mix: str = "per-target", draw: str = "prior",
                 exchange: bool = False) -> np.ndarray:
    """The move list of one iteration for ``n_targets`` targets.

    ``"per-target"`` (Septier et al. 2009): an all-block draw with a stored particle per block,
    then for each target a per-target joint draw and a refinement. ``"joint"``: an all-block
    draw from one stored particle (the exact empirical joint previous posterior), then a
    refinement of each target. For one target both are Algorithm 1's (joint draw, refinement).
    ``draw="guided"``: the joint draws are the guided ones (:mod:`smcmc.kernels.chain.guided`)
    instead: one target's, or (``"joint"``, ``K > 1``) all targets' from one stored particle.
    ``exchange`` (``"per-target"``, ``K > 1``): a :data:`MOVE_EXCHANGE` row last.
    """
    rows = _target_rows(n_targets, mix, draw)
    if exchange and n_targets > 1 and mix == "per-target":
        rows = np.concatenate([rows, np.array([(MOVE_EXCHANGE, -1)], dtype=np.int64)])
    return rows


def _target_rows(n_targets: int, mix: str, draw: str) -> np.ndarray:
    if mix not in MIXES:
        raise ValueError(f"moves must be one of {', '.join(MIXES)}; got {mix!r}")
    if draw not in DRAWS:
        raise ValueError(f"draw must be one of {', '.join(DRAWS)}; got {draw!r}")
    if draw == "guided":
        if n_targets > 1 and mix == "joint":
            rows = [(MOVE_GUIDED_JOINT, -1)] + [(MOVE_REFINE, t) for t in range(n_targets)]
            return np.array(rows, dtype=np.int64)
        block = [r for t in range(n_targets) for r in ((MOVE_GUIDED, t), (MOVE_REFINE, t))]
        head = [] if n_targets == 1 else [(MOVE_JOINT_MARGINAL, -1)]
        return np.array(head + block, dtype=np.int64)
    if n_targets == 1:
        return np.array([(MOVE_JOINT, -1), (MOVE_REFINE, 0)], dtype=np.int64)
    if mix == "joint":
        rows = [(MOVE_JOINT, -1)] + [(MOVE_REFINE, t) for t in range(n_targets)]
    else:
        rows = [(MOVE_JOINT_MARGINAL, -1)] + [
            r for t in range(n_targets) for r in ((MOVE_BLOCK_DRAW, t), (MOVE_REFINE, t))
        ]
    return np.array(rows, dtype=np.int64)


def acceptance_by_kind(accepted: np.ndarray, moves: np.ndarray, n_iter: int,
                       skipped: np.ndarray | None = None) -> dict[str, float]:
    """Acceptance rate per kind of move from the ``(T, n_moves)`` accepted counts: ``joint``
    (all-block draws), ``block_draw``, ``guided`` and ``refine`` (averaged over the targets and
    over the scans where the move ran: ``skipped`` (T, K) marks the targets whose refinements a
    scan skipped; a kind that never ran has no entry)."""
    names = {MOVE_JOINT: "joint", MOVE_JOINT_MARGINAL: "joint", MOVE_BLOCK_DRAW: "block_draw",
             MOVE_GUIDED: "guided", MOVE_GUIDED_JOINT: "guided", MOVE_REFINE: "refine"}
    ran = np.ones(accepted.shape, dtype=bool)
    if skipped is not None:
        for mv in range(moves.shape[0]):
            if moves[mv, 0] == MOVE_REFINE:
                ran[:, mv] = ~np.asarray(skipped, dtype=bool)[:, moves[mv, 1]]
    out: dict[str, float] = {}
    for kind in (MOVE_JOINT, MOVE_JOINT_MARGINAL, MOVE_BLOCK_DRAW, MOVE_GUIDED, MOVE_GUIDED_JOINT,
                 MOVE_REFINE):
        cols = moves[:, 0] == kind
        runs = int(ran[:, cols].sum())
        if runs:
            out[names[kind]] = float(accepted[:, cols][ran[:, cols]].sum() / (n_iter * runs))
    return out

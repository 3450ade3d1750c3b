"""The fast sampler for several targets (:mod:`smcmc.kernels.scans.fast`): its strata
against the numpy reference, its residual bound, its decisions against exact ones and its
chains against the standard sampler's."""

from __future__ import annotations

import numpy as np
import pytest

import smcmc
from smcmc.data.presets import preset
from smcmc.kernels.chain.grid import UNION_CELLS
from smcmc.kernels.chain.moves import Chain
from smcmc.kernels.scans.delayed import _expansion_block, multi_delayed_scan
from smcmc.kernels.scans.fast import (
    INFLUENCE,
    RC,
    RG0,
    Scratch,
    SubConfig,
    _clear,
    _subsample,
    build_strata,
    multi_subsampled_scan,
)
from smcmc.kernels.scans.standard import (
    multi_standard_scan,
    scan_grid,
    start_cache,
    target_moves,
)
from smcmc.kernels.subsampling.proxy import residual_range
from smcmc.kernels.subsampling.subsample import UNIFORM_BLOCK
from smcmc.models import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.models.superposition_terms import superposition_terms
from smcmc.tracking.problem import _motion_matrices

MOTION = _motion_matrices(TrackingModel(), 1.0)
PRIOR_COV = np.diag([1.0, 1.0, 0.1, 0.1])
CFG = SubConfig(delta=0.1, gamma=1.2, p=2.0, first_batch=1, strata=True, audit=False, guard=0.0)


def _scan(rng, positions, rate, n_clutter, half):
    pts = [p + rng.standard_normal((rng.poisson(rate), 2)) for p in positions]
    pts.append(rng.uniform(-half, half, (n_clutter, 2)))
    z = np.concatenate(pts)
    rng.shuffle(z)
    return np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])


def _prev(rng, means, n):
    chol = np.linalg.cholesky(PRIOR_COV)
    return np.stack([m + rng.standard_normal((n, 4)) @ chol.T for m in means], axis=1)


def _chain(n_iter, n_burn, k):
    return Chain(n_iter, n_burn, np.linalg.cholesky(0.01 * np.eye(4)), target_moves(k))


def _batch_se(samples, n_batches=20):
    n = samples.shape[0] // n_batches * n_batches
    b = samples[:n].reshape(n_batches, -1, *samples.shape[1:])
    return b.mean(axis=1).std(axis=0, ddof=1) / np.sqrt(n_batches)


#: Three targets: 0 and 1 overlap (3 sds apart), 2 stands alone; 60 points each in clutter.
POSITIONS = np.array([[0.0, 0.0], [3.0, 0.0], [40.0, 10.0]])
RATE, N_CLUTTER, HALF = 60.0, 1500, 60.0
#: Three targets 3 sds apart from each other.
TRIANGLE = np.array([[0.0, 0.0], [3.0, 0.0], [1.5, 2.6]])


def _three_targets(seed=3):
    rng = np.random.default_rng(seed)
    lik = MultiTargetLikelihood([RATE] * 3, lambda_clutter=float(N_CLUTTER),
                                clutter_area=(2 * HALF) ** 2)
    zx, zy = _scan(rng, POSITIONS, RATE, N_CLUTTER, HALF)
    return lik, zx, zy


def _strata_at(lik, zx, zy, pos, cfg=CFG):
    rec = lik.scan_record(zx, zy)
    k = pos.shape[0]
    grid = scan_grid(rec, zx, zy)
    start = np.zeros((k, 4))
    start[:, :2] = pos
    cache, _ = start_cache(rec, zx, zy, grid, start, MOTION.h)
    g, hess, mass = np.zeros((k, 2)), np.zeros((2 * k, 2 * k)), np.zeros(k)
    cells = np.empty(UNION_CELLS, dtype=np.int64)
    for t in range(k):
        _expansion_block(rec, grid, cache, pos, t, cells, g, hess, True, mass)
    st = build_strata(rec, grid, cache, pos, hess, np.ones(k, dtype=np.bool_), cfg)
    return grid, st, g


def test_strata_split_the_surrogate_into_exact_and_one_target_rows():
    lik, zx, zy = _three_targets()
    pos = POSITIONS.copy()
    grid, st, g = _strata_at(lik, zx, zy, pos)
    ref = superposition_terms(np.column_stack([zx, zy]), pos, lik.lambda_targets, lik.meas_covs,
                              lik.lambda_clutter / lik.clutter_area)
    orig = grid.order  # cache position -> index in the scan
    for t in range(3):
        rows = st.rows[st.lo[t]:st.lo[t + 1]]
        idx = orig[st.idx[st.lo[t]:st.lo[t + 1]]]
        exact = orig[st.exact[st.exact_lo[t]:st.exact_lo[t + 1]]]
        assert not set(idx) & set(exact)
        # A subsampled row is a one-target point: its proxy numbers are the superposition's
        # gradient and Hessian block of target t, and no other target shares it.
        eps = st.influence
        assert eps == INFLUENCE  # delta / (8 M) is larger here
        tol = 1e3 * eps  # gradients of order 10 at most here, Hessians of order 100
        np.testing.assert_allclose(rows[:, RG0:RG0 + 2], ref.gradients[idx, t], atol=tol)
        blk = ref.hessians[idx, 2 * t:2 * t + 2, 2 * t:2 * t + 2]
        np.testing.assert_allclose(rows[:, RG0 + 2], blk[:, 0, 0], atol=tol)
        np.testing.assert_allclose(rows[:, RG0 + 3], blk[:, 0, 1], atol=tol)
        np.testing.assert_allclose(rows[:, RG0 + 4], blk[:, 1, 1], atol=tol)
        dropped = orig[st.drop[st.drop_lo[t]:st.drop_lo[t + 1]]]
        assert not set(dropped) & (set(idx) | set(exact))
        others = [s for s in range(3) if s != t]
        # The other targets' shares there stay below eps (c_i + t's share), their weights
        # below eps, and the rows' one-target numbers differ from the superposition's by less
        # than that times their scale.
        assert np.all(ref.weights[np.ix_(idx, others)].sum(axis=1) <= eps)
        # At a dropped point t's own weight is below eps; what that neglects is in slack, and
        # comes out of the stopping rule's delta.
        assert np.all(ref.weights[dropped, t] <= eps)
        assert 0.0 <= st.slack[t] <= eps * max(dropped.size, 1) * 10
        n_rows = st.lo[t + 1] - st.lo[t]
        np.testing.assert_allclose(st.delta[t], CFG.delta - 2 * (n_rows * eps + st.slack[t]))
        assert st.delta[t] >= CFG.delta / 2
        # With the exact stratum and the dropped points they hold all of target t's surrogate.
        members = np.concatenate([idx, exact, dropped])
        np.testing.assert_allclose(ref.gradients[members, t].sum(axis=0), g[t], rtol=1e-9)
        # A point beyond them carries none of t's weight.
        rest = np.setdiff1d(np.arange(zx.size), members)
        assert np.all(ref.weights[rest, t] <= 1e-15)
    # Targets 0 and 1 share the points between them; target 2 shares none with them.
    e0 = set(orig[st.exact[st.exact_lo[0]:st.exact_lo[1]]])
    e1 = set(orig[st.exact[st.exact_lo[1]:st.exact_lo[2]]])
    shared = (ref.weights[:, 0] > st.influence) & (ref.weights[:, 1] > st.influence)
    assert shared.sum() > 50 and set(np.flatnonzero(shared)) <= e0 & e1
    # Target 2 alone: most of the points within its reach are subsampled.
    assert st.lo[3] - st.lo[2] > 2 * (st.exact_lo[3] - st.exact_lo[2])


def test_a_target_outside_its_ball_stops_only_the_subsampling_it_can_reach():
    # Targets 0 and 1 overlap, 2 stands 40 sds away: their reaches meet for 0 and 1 only. With
    # 2 outside its ball but far, 0 may still subsample; with 2 brought next to 0, or with 1
    # (coupled) outside its ball, or 0 itself outside, it may not.
    lik, zx, zy = _three_targets()
    pos = POSITIONS.copy()
    _, st, _ = _strata_at(lik, zx, zy, pos)
    rec = lik.scan_record(zx, zy)
    assert st.coupled[0, 1] and st.coupled[1, 0] and not st.coupled[0, 2]
    x = np.zeros((3, 4))
    x[:, :2] = pos
    h = MOTION.h
    far = x.copy()
    far[2, :2] += 5.0  # out of its ball (a fraction of a unit), still 40 units from 0
    assert _clear(rec, st, 0, np.array([False, False, True]), pos, far, h)
    near = x.copy()
    near[2, :2] = pos[0] + [st.reach[0] + rec.radius[2] - 0.5, 0.0]
    assert not _clear(rec, st, 0, np.array([False, False, True]), pos, near, h)
    assert not _clear(rec, st, 0, np.array([False, True, False]), pos, x, h)
    assert not _clear(rec, st, 0, np.array([True, False, False]), pos, x, h)


def test_a_pair_eight_sds_apart_keeps_its_points_solo_and_drops_the_others():
    # The paper's 500 points a target. Each target's share is negligible at the other's
    # points though within its cut-off (the ratio of shares is e^-(64 - 16 x)/2 at x sds from
    # a target towards the other), so neither sums the other's points, and its own points are
    # solo but for those beyond about 1.1 sds towards the other (less the balls: a sixth).
    rng = np.random.default_rng(4)
    pos = np.array([[0.0, 0.0], [8.0, 0.0]])
    lik = MultiTargetLikelihood([500.0] * 2, lambda_clutter=float(N_CLUTTER),
                                clutter_area=(2 * HALF) ** 2)
    zx, zy = _scan(rng, pos, 500.0, N_CLUTTER, HALF)
    grid, st, _ = _strata_at(lik, zx, zy, pos)
    ref = superposition_terms(np.column_stack([zx, zy]), pos, lik.lambda_targets, lik.meas_covs,
                              lik.lambda_clutter / lik.clutter_area)
    orig = grid.order
    for t in range(2):
        own = set(np.flatnonzero(ref.weights[:, t] > 0.5))
        rows = set(orig[st.idx[st.lo[t]:st.lo[t + 1]]])
        exact = set(orig[st.exact[st.exact_lo[t]:st.exact_lo[t + 1]]])
        dropped = set(orig[st.drop[st.drop_lo[t]:st.drop_lo[t + 1]]])
        other = set(np.flatnonzero(ref.weights[:, 1 - t] > 0.5))
        assert len(own & rows) > 0.7 * len(own)
        assert len(other & exact) < 0.25 * len(other) and len(other & dropped) > 0


def test_every_subsampled_residual_lies_within_the_range_bound():
    # Moves of target 2 within its ball, the other targets anywhere in theirs: every row's
    # residual r_i = dl_i - p_i obeys |r_i| <= half the range the decisions use.
    lik, zx, zy = _three_targets()
    pos = POSITIONS.copy()
    grid, st, _ = _strata_at(lik, zx, zy, pos)
    rng = np.random.default_rng(9)
    pts = np.column_stack([zx, zy])
    c = lik.lambda_clutter / lik.clutter_area
    t = 2
    rows = st.rows[st.lo[t]:st.lo[t + 1]]
    idx = grid.order[st.idx[st.lo[t]:st.lo[t + 1]]]
    worst = 0.0
    for _ in range(40):
        state = pos + np.array([st.ball]).T * _in_disc(rng, 3)
        prop = state.copy()
        prop[t] = pos[t] + st.ball[t] * _in_disc(rng, 1)[0]
        lx = superposition_terms(pts[idx], state, lik.lambda_targets, lik.meas_covs, c).terms
        ls = superposition_terms(pts[idx], prop, lik.lambda_targets, lik.meas_covs, c).terms
        h, k = state[t] - pos[t], prop[t] - pos[t]
        coef = np.array([k[0] - h[0], k[1] - h[1], 0.5 * (k[0] ** 2 - h[0] ** 2),
                         k[0] * k[1] - h[0] * h[1], 0.5 * (k[1] ** 2 - h[1] ** 2)])
        r = ls - lx - rows[:, RG0:RG0 + 5] @ coef
        # Each row within its own bound T_i, so within the segment's largest, which the
        # decisions use.
        unit = 0.5 * residual_range(2, 1.0, *state[t], *prop[t], *pos[t])
        own = st.row_bound[st.lo[t]:st.lo[t + 1]] * unit + 1e-9
        assert np.all(np.abs(r) <= own)
        worst = max(worst, (np.abs(r) / own).max())
    assert worst > 0.01  # not vacuous: some residual comes within 100x of its bound


def test_a_subsampled_decision_errs_with_probability_at_most_delta():
    # Target 2's rows, one move within its ball, thresholds psi at gaps of 0.001 to 0.5 range
    # bounds either side of the rows' exact mean: each verdict must be the exact one's with
    # probability >= 1 - delta. Counted per gap over 100 decisions against the binomial's mean
    # plus 4 sds at delta = 0.1 (22 errors).
    lik, zx, zy = _three_targets()
    pos = POSITIONS.copy()
    _, st, _ = _strata_at(lik, zx, zy, pos)
    rec = lik.scan_record(zx, zy)
    t = 2
    lo, hi = st.lo[t], st.lo[t + 1]
    rows = st.rows[lo:hi]
    cur = pos[t] + 0.6 * st.ball[t] * np.array([1.0, 0.0])
    new = pos[t] + 0.6 * st.ball[t] * np.array([0.0, 1.0])

    def terms(p):
        d = rows[:, :2] - p
        p00, p01, p11 = rec.prec[t]
        q = p00 * d[:, 0] ** 2 + 2 * p01 * d[:, 0] * d[:, 1] + p11 * d[:, 1] ** 2
        u = np.where(q <= rec.cut2[t], rec.a[t] * np.exp(-0.5 * q), 0.0)
        return np.log(rows[:, RC] + u)

    h, k = cur - pos[t], new - pos[t]
    coef = np.array([k[0] - h[0], k[1] - h[1], 0.5 * (k[0] ** 2 - h[0] ** 2),
                     k[0] * k[1] - h[0] * h[1], 0.5 * (k[1] ** 2 - h[1] ** 2)])
    r = terms(new) - terms(cur) - rows[:, RG0:RG0 + 5] @ coef
    bound = residual_range(2, st.bound[t], *cur, *new, *pos[t])
    assert r.max() - r.min() <= bound
    ubuf = np.empty(UNIFORM_BLOCK)
    cursor = np.array([UNIFORM_BLOCK])
    rbuf = np.empty(hi - lo)
    drawn = []
    for gap in (-0.5, -0.1, -0.01, -0.001, 0.001, 0.01, 0.1, 0.5):
        psi = r.mean() - gap * bound
        errors = 0
        for rep in range(100):
            ok, s, _ = _subsample(rec, st, t, 0, tuple(cur), tuple(new), psi, bound,
                                  Scratch(ubuf, cursor, rbuf, coef), np.random.default_rng(rep))
            errors += ok != (gap > 0)
            drawn.append(s)
        assert errors <= 22, (gap, errors)
    assert min(drawn) < hi - lo  # some decisions stopped early


def _in_disc(rng, n):
    """``n`` points uniform in the unit disc."""
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = np.sqrt(rng.uniform(0, 1, n))
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def test_without_clutter_overlapping_targets_sum_every_point_and_chain_as_delayed_acceptance():
    # No clutter and three targets 3 sds apart: at every point each target's share exceeds
    # INFLUENCE times the others' (their ratio is e^-(3 r + 4.5) at r sds beyond a target away
    # from the others, above 1e-6 to r = 3.1, and farther with the balls' margins; no point
    # here lies beyond, as sampled_points == 0 checks), so
    # every point is shared and every second stage sums its points exactly, in the order
    # delayed acceptance does: the same chain, bit for bit.
    rng = np.random.default_rng(3)
    lik = MultiTargetLikelihood([RATE] * 3, lambda_clutter=0.0, clutter_area=(2 * HALF) ** 2)
    zx, zy = _scan(rng, TRIANGLE, RATE, 0, HALF)
    rec = lik.scan_record(zx, zy)
    prev = _prev(np.random.default_rng(1), np.column_stack([TRIANGLE, np.zeros((3, 2))]), 400)
    chain = _chain(300, 75, 3)
    fast = multi_subsampled_scan(prev, zx, zy, MOTION, chain, rec, CFG._replace(guard=0.5),
                                 np.random.default_rng(2))
    exact = multi_delayed_scan(prev, zx, zy, MOTION, chain, rec, 0.5, np.random.default_rng(2))
    assert fast.sampled_points == 0 and fast.drawn == 0 and fast.subsampled > 0
    np.testing.assert_array_equal(fast.kept, exact.kept)
    np.testing.assert_array_equal(fast.accepted, exact.accepted)


def test_subsampled_decisions_agree_with_the_exact_ones_within_delta():
    # The audit: each subsampled decision against the exact indexed one. The guarantee is a
    # probability <= delta per decision; at delta = 0.1 the count is checked against the
    # binomial's mean plus 4 sds.
    lik, zx, zy = _three_targets()
    rec = lik.scan_record(zx, zy)
    prev = _prev(np.random.default_rng(1), np.column_stack([POSITIONS, np.zeros((3, 2))]), 400)
    res = multi_subsampled_scan(prev, zx, zy, MOTION, _chain(400, 100, 3), rec,
                                CFG._replace(audit=True), np.random.default_rng(5))
    n = res.subsampled
    assert n > 500 and res.drawn > 0
    assert res.disagreements <= 0.1 * n + 4 * np.sqrt(0.1 * 0.9 * n)


def test_fast_chain_agrees_with_the_standard_sampler():
    # Three targets, two overlapping: the fast kernel's posterior means and sds on one scan
    # against the standard sampler's (exact MH, itself checked against importance sampling).
    lik, zx, zy = _three_targets(seed=4)
    rec = lik.scan_record(zx, zy)
    means = np.column_stack([POSITIONS - 0.5, np.full((3, 2), 0.5)])
    prev = _prev(np.random.default_rng(6), means, 5000)
    out = []
    for kernel, args in ((multi_subsampled_scan, (CFG,)), (multi_standard_scan, ())):
        res = kernel(prev, zx, zy, MOTION, _chain(10_000, 1000, 3), rec, *args,
                     np.random.default_rng(8))
        pos = res.kept[:, :, :2]
        out.append((pos.mean(axis=0), _batch_se(pos), pos.std(axis=0), res))
    (m1, s1, sd1, fast), (m2, s2, sd2, _) = out
    assert fast.subsampled > 10_000 and fast.drawn > 0
    # 4 combined batch-means standard errors per coordinate.
    np.testing.assert_array_less(np.abs(m1 - m2), 4 * np.hypot(s1, s2))
    np.testing.assert_allclose(sd1, sd2, rtol=0.15)  # sds: about 10 % Monte Carlo error


def test_track_runs_the_fast_sampler_for_several_targets():
    sc = smcmc.simulate(preset("swarm", n_targets=3, n_steps=3, lambda_target=100.0,
                               lambda_clutter=1000.0), seed=2)
    r = smcmc.track(sc, method="subsampled", seed=1, n_iter=120, n_burn=30, audit=True)
    assert r.estimates.shape == (3, 3, 4) and r.particles.shape == (3, 90, 3, 4)
    d = r.diagnostics
    assert d["audit"]["decisions"] > 0 and 0 < d["mean_drawn"] < d["mean_sampled_population"]
    assert 0.0 < r.subsample_fraction < 1.0
    again = smcmc.track(sc, method="subsampled", seed=1, n_iter=120, n_burn=30)
    np.testing.assert_array_equal(again.particles, r.particles)  # the audit decides nothing


@pytest.mark.parametrize(
    "options, words",
    [({"variant": "paper"}, "variant"), ({"order": 1}, "order"), ({"delayed": False}, "delayed"),
     ({"cache": False}, "cache")],
)
def test_fast_options_it_cannot_honour_are_refused(options, words):
    sc = smcmc.simulate(preset("swarm", n_targets=2, n_steps=2, lambda_target=50.0,
                               lambda_clutter=200.0), seed=2)
    with pytest.raises(ValueError, match=words):
        smcmc.track(sc, method="subsampled", seed=1, n_iter=20, n_burn=5, **options)

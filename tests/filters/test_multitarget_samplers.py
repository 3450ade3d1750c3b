"""The multi-target kernels: the grid index, the cached intensities, the standard and delayed
samplers against an independent reference, and the index against the full sums."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import logsumexp

import smcmc
from smcmc.kernels.chain.grid import UNION_CELLS, build_grid, cell_span, union_cells
from smcmc.kernels.chain.moves import Chain
from smcmc.kernels.likelihoods.targets import NEGLECTED, cutoffs
from smcmc.kernels.scans.delayed import multi_delayed_scan
from smcmc.kernels.scans.standard import multi_standard_scan, target_moves
from smcmc.models import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.models.superposition_terms import superposition_terms
from smcmc.tracking.problem import _motion_matrices

MOTION = _motion_matrices(TrackingModel(), 1.0)
PRIOR_COV = np.diag([1.0, 1.0, 0.1, 0.1])


def _scan(rng, positions, rate, n_clutter, half=30.0):
    pts = [p + rng.standard_normal((rng.poisson(rate), 2)) for p in positions]
    pts.append(rng.uniform(-half, half, (n_clutter, 2)))
    z = np.concatenate(pts)
    rng.shuffle(z)
    return np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])


def _chain(n_iter, n_burn, k, mix="per-target"):
    return Chain(n_iter, n_burn, np.linalg.cholesky(0.01 * np.eye(4)), target_moves(k, mix))


def _prev(rng, means, n):
    """Stored particles of ``x_{k-1}``: independent draws per target from N(mean, PRIOR_COV)."""
    chol = np.linalg.cholesky(PRIOR_COV)
    return np.stack([m + rng.standard_normal((n, 4)) @ chol.T for m in means], axis=1)


# ----------------------------------------------------------------------------------------------
# The grid


def test_union_of_cells_covers_every_point_within_the_radius_once():
    rng = np.random.default_rng(0)
    zx, zy = rng.uniform(-50, 50, 3000), rng.uniform(-20, 70, 3000)
    r = 7.3
    grid = build_grid(zx, zy, r)
    assert grid.cell >= r
    assert sorted(grid.order) == list(range(3000))
    out = np.empty(UNION_CELLS, dtype=np.int64)
    for _ in range(200):
        a, b = rng.uniform(-60, 60, 2), rng.uniform(-60, 60, 2)
        n = union_cells(grid, a[0], a[1], b[0], b[1], r, out)
        cells = out[:n]
        assert len(set(cells.tolist())) == n
        seen = np.concatenate([grid.order[grid.start[j]:grid.start[j + 1]] for j in cells]
                              ) if n else np.array([], dtype=np.int64)
        near = np.flatnonzero(
            (np.hypot(zx - a[0], zy - a[1]) <= r) | (np.hypot(zx - b[0], zy - b[1]) <= r)
        )
        assert set(near.tolist()) <= set(seen.tolist())


def test_grid_of_an_outlier_scan_stays_small():
    zx = np.array([0.0, 1.0, 1e12])
    zy = np.array([0.0, 1.0, -1e12])
    grid = build_grid(zx, zy, 1.0)
    assert grid.nx * grid.ny <= 4 * 3
    assert cell_span(grid, math.nan, 0.0, 1.0)[1] < 0  # a non-finite position spans nothing


def test_cutoff_bounds_the_neglected_change_of_the_sum():
    # Beyond cut2 every one of the M points changes by at most a e^{-cut2/2} / c_min: summed,
    # at most 2^-52 (the rule of smcmc.kernels.likelihoods.targets).
    a, c_min, m = np.array([80.0, 3.0]), 0.05, 7000
    cut2 = cutoffs(a, c_min, m)
    np.testing.assert_allclose(m * a * np.exp(-cut2 / 2) / c_min, NEGLECTED, rtol=1e-9)
    assert np.all(np.isinf(cutoffs(a, 0.0, m)))


# ----------------------------------------------------------------------------------------------
# Index against the full sums


@pytest.mark.parametrize("mix", ["per-target", "joint"])
def test_index_on_equals_index_off_in_every_decision(mix):
    rng = np.random.default_rng(3)
    pos = np.array([[0.0, 0.0], [2.0, 0.5], [-15.0, 10.0]])
    zx, zy = _scan(rng, pos, 60, 400)
    lik = MultiTargetLikelihood([60.0, 60.0, 60.0], lambda_clutter=400.0, clutter_area=3600.0)
    prev = _prev(rng, np.column_stack([pos, np.zeros((3, 2))]), 300)
    chain = _chain(300, 50, 3, mix)
    runs = [
        multi_standard_scan(prev, zx, zy, MOTION, chain, lik.scan_record(zx, zy, index=ix),
                            np.random.default_rng(9))
        for ix in (True, False)
    ]
    np.testing.assert_array_equal(runs[0].accepted, runs[1].accepted)
    np.testing.assert_array_equal(runs[0].kept, runs[1].kept)
    assert runs[0].evaluations < runs[1].evaluations
    delayed = [
        multi_delayed_scan(prev, zx, zy, MOTION, chain, lik.scan_record(zx, zy, index=ix), 0.5,
                           np.random.default_rng(9))
        for ix in (True, False)
    ]
    # The mode search's Newton steps sum gradients over other sets of points, so the expansion
    # point (and the chain's start there) differ in the last bits; the decisions do not.
    np.testing.assert_array_equal(delayed[0].accepted, delayed[1].accepted)
    np.testing.assert_array_equal(delayed[0].screened, delayed[1].screened)
    np.testing.assert_allclose(delayed[0].kept, delayed[1].kept, rtol=0, atol=1e-9)


def test_single_target_index_keeps_the_standard_samplers_numbers():
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=4), seed=11)
    on = smcmc.track(sc, method="standard", seed=2, n_iter=200, n_burn=50)
    off = smcmc.track(sc, method="standard", seed=2, n_iter=200, n_burn=50, index=False)
    np.testing.assert_array_equal(on.particles, off.particles)
    np.testing.assert_array_equal(on.estimates, off.estimates)
    assert on.acceptance == off.acceptance
    assert on.likelihood_evaluations < off.likelihood_evaluations


# ----------------------------------------------------------------------------------------------
# Against an independent reference: importance sampling on one scan


def _log_likelihoods(pts, pos, lik, chunk=8192):
    """``sum_i log S_i`` of the scan ``pts`` for every draw of the targets' positions ``pos``
    (N, K, 2): the terms of :func:`superposition_terms`, vectorised over the draws (a loop
    over 60,000 draws of it costs a minute and a half)."""
    k = pos.shape[1]
    lam = np.broadcast_to(np.asarray(lik.lambda_targets, dtype=float), (k,))
    covs = np.broadcast_to(np.asarray(lik.meas_covs, dtype=float), (k, 2, 2))
    precs = np.linalg.inv(covs)
    log_a = np.log(lam) - np.log(2 * np.pi) - 0.5 * np.log(np.linalg.det(covs))
    log_c = np.log(lik.lambda_clutter / lik.clutter_area)
    out = np.empty(pos.shape[0])
    for lo in range(0, pos.shape[0], chunk):
        d = pts[None, :, None, :] - pos[lo:lo + chunk, None, :, :]  # (n, M, K, 2)
        q = np.einsum("nmka,nmka->nmk", d, np.einsum("kab,nmkb->nmka", precs, d))
        log_u = log_a - 0.5 * q
        both = np.concatenate([np.broadcast_to(log_c, (*log_u.shape[:2], 1)), log_u], axis=2)
        out[lo:lo + chunk] = logsumexp(both, axis=2).sum(axis=1)
    return out


def _importance_reference(rng, zx, zy, lik, means, n_draws):
    """Posterior mean and sd of both targets' positions on one scan by importance sampling
    from the exact predictive ``N(A m, A P A^T + Q)`` of each target (independent)."""
    a = MOTION.a
    q = MOTION.chol_q @ MOTION.chol_q.T
    pred_cov = a @ PRIOR_COV @ a.T + q
    chol = np.linalg.cholesky(pred_cov[:2, :2])
    k = means.shape[0]
    pos = np.stack(
        [(a @ means[t])[:2] + rng.standard_normal((n_draws, 2)) @ chol.T for t in range(k)],
        axis=1,
    )
    pts = np.column_stack([zx, zy])
    c = lik.lambda_clutter / lik.clutter_area
    logw = _log_likelihoods(pts, pos, lik)
    # The vectorised weights are those of the reference function, to the rounding of the sums.
    some = [superposition_terms(pts, pos[j], lik.lambda_targets, lik.meas_covs, c).terms.sum()
            for j in range(0, n_draws, n_draws // 20)]
    np.testing.assert_allclose(logw[:: n_draws // 20], some, rtol=1e-12, atol=1e-9)
    w = np.exp(logw - logw.max())
    w /= w.sum()
    mean = np.einsum("j,jkd->kd", w, pos)
    sd = np.sqrt(np.einsum("j,jkd->kd", w, (pos - mean) ** 2))
    return mean, sd, 1.0 / np.sum(w**2)


def _batch_se(samples, n_batches=20):
    """Monte Carlo standard error of a chain's mean by batch means."""
    n = samples.shape[0] // n_batches * n_batches
    b = samples[:n].reshape(n_batches, -1, *samples.shape[1:])
    return b.mean(axis=1).std(axis=0, ddof=1) / np.sqrt(n_batches)


def _unguarded_delayed(prev, zx, zy, motion, chain, rec, rng):
    # The screen on for every move (guard 0), so that the delayed acceptance itself is checked.
    return multi_delayed_scan(prev, zx, zy, motion, chain, rec, 0.0, rng)


@pytest.fixture(scope="module")
def overlapping_case():
    """One scan of two targets predicted 1.6 apart, its importance-sampling reference and the
    stored particles, all from one seeded generator: shared by the kernels compared to it."""
    rng = np.random.default_rng(21)
    means = np.array([[-1.0, -1.0, 1.0, 1.0], [0.6, -1.0, 1.0, 1.0]])  # predicted 1.6 apart
    truth = np.array([[0.2, 0.1], [1.4, -0.2]])
    lik = MultiTargetLikelihood([8.0, 8.0], lambda_clutter=30.0, clutter_area=900.0)
    zx, zy = _scan(rng, truth, 8, 30, half=15.0)
    ref = _importance_reference(rng, zx, zy, lik, means, 60_000)
    prev = _prev(rng, means, 20_000)
    return zx, zy, lik, ref, prev


@pytest.mark.parametrize("kernel", [multi_standard_scan, _unguarded_delayed])
def test_overlapping_targets_agree_with_importance_sampling(kernel, overlapping_case):
    zx, zy, lik, (ref_mean, ref_sd, ess), prev = overlapping_case
    assert ess > 500
    res = kernel(prev.copy(), zx, zy, MOTION, _chain(12_000, 1000, 2), lik.scan_record(zx, zy),
                 np.random.default_rng(4))
    pos = res.kept[:, :, :2]
    se = np.hypot(_batch_se(pos), ref_sd / np.sqrt(ess))
    # 4 combined standard errors (batch means for the chain, the effective sample size for the
    # importance sampler): a miss by chance has probability about 6e-5 per coordinate.
    np.testing.assert_array_less(np.abs(pos.mean(axis=0) - ref_mean), 4 * se)
    np.testing.assert_allclose(pos.std(axis=0), ref_sd, rtol=0.15)  # sd: about 10 % MC error


def test_move_mixes_agree_when_the_previous_posterior_is_independent():
    # The per-target mix samples the product of the stored marginals; with independent stored
    # particles that is the joint, so both mixes target the same posterior.
    rng = np.random.default_rng(5)
    means = np.array([[-1.0, -1.0, 1.0, 1.0], [0.8, -1.0, 1.0, 1.0]])
    lik = MultiTargetLikelihood([10.0, 10.0], lambda_clutter=30.0, clutter_area=900.0)
    zx, zy = _scan(rng, np.array([[0.1, 0.0], [1.6, 0.0]]), 10, 30, half=15.0)
    prev = _prev(rng, means, 5000)
    out = []
    for mix in ("per-target", "joint"):
        res = multi_standard_scan(prev, zx, zy, MOTION, _chain(12_000, 1000, 2, mix),
                                  lik.scan_record(zx, zy), np.random.default_rng(8))
        pos = res.kept[:, :, :2]
        out.append((pos.mean(axis=0), _batch_se(pos)))
    (m1, s1), (m2, s2) = out
    np.testing.assert_array_less(np.abs(m1 - m2), 4 * np.hypot(s1, s2))  # 4 combined SEs


# ----------------------------------------------------------------------------------------------
# Bad input


def test_bad_multi_target_models_are_named():
    with pytest.raises(ValueError, match="lambda_targets"):
        MultiTargetLikelihood([])
    with pytest.raises(ValueError, match=r"lambda_targets\[1\]"):
        MultiTargetLikelihood([5.0, -1.0])
    with pytest.raises(ValueError, match="meas_covs"):
        MultiTargetLikelihood([5.0, 5.0], meas_covs=np.stack([np.eye(2)] * 3))
    with pytest.raises(ValueError, match=r"meas_covs\[0\]"):
        MultiTargetLikelihood([5.0, 5.0], meas_covs=np.array([[1.0, 2.0], [2.0, 1.0]]))


def test_bad_multi_target_priors_are_named():
    model = TrackingModel(measurement=MultiTargetLikelihood([50.0, 50.0]))
    scans = [np.zeros((3, 2))]
    good = np.zeros((2, 4))
    with pytest.raises(ValueError, match="prior_mean"):
        smcmc.track(scans=scans, model=model, prior_mean=np.zeros((3, 4)), prior_cov=PRIOR_COV)
    bad = np.stack([PRIOR_COV, -PRIOR_COV])
    with pytest.raises(ValueError, match=r"prior_cov\[1\]"):
        smcmc.track(scans=scans, model=model, prior_mean=good, prior_cov=bad)
    with pytest.raises(ValueError, match="prior_cov"):
        smcmc.track(scans=scans, model=model, prior_mean=good, prior_cov=np.eye(3))


def test_surrogate_gradient_and_hessian_blocks_match_the_reference():
    # The delayed sampler's expansion (cross blocks included) against the numpy reference of
    # smcmc.models.superposition_terms, on three targets two of which share points.
    from smcmc.kernels.scans.delayed import _expansion_block
    from smcmc.kernels.scans.standard import scan_grid, start_cache

    rng = np.random.default_rng(6)
    pos = np.array([[0.0, 0.0], [1.2, 0.4], [9.0, -4.0]])
    zx, zy = _scan(rng, pos, 40, 200, half=20.0)
    lik = MultiTargetLikelihood([40.0, 30.0, 40.0], meas_covs=np.diag([1.0, 0.5]),
                                lambda_clutter=200.0, clutter_area=1600.0)
    state = np.column_stack([pos + 0.3, np.zeros((3, 2))])
    ref = superposition_terms(np.column_stack([zx, zy]), state[:, :2], lik.lambda_targets,
                              lik.meas_covs, 200.0 / 1600.0)
    for index in (False, True):
        rec = lik.scan_record(zx, zy, index=index)
        grid = scan_grid(rec, zx, zy)
        cache, total = start_cache(rec, zx, zy, grid, state, MOTION.h)
        np.testing.assert_allclose(total, ref.terms.sum(), rtol=1e-12)
        g, hess, mass = np.zeros((3, 2)), np.zeros((6, 6)), np.zeros(3)
        cells = np.empty(UNION_CELLS, dtype=np.int64)
        p = np.ascontiguousarray(state[:, :2])
        for t in range(3):
            _expansion_block(rec, grid, cache, p, t, cells, g, hess, True, mass)
        np.testing.assert_allclose(g, ref.gradients.sum(axis=0), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(mass, ref.weights.sum(axis=0), rtol=1e-9)
        np.testing.assert_allclose(hess, ref.hessians.sum(axis=0), rtol=1e-9, atol=1e-9)
        assert np.abs(hess[0:2, 2:4]).max() > 1.0  # the overlapping pair's cross block


def _guard_case(rates, n_clutter):
    """Two targets 8.5 apart with ``rates`` points each among ``n_clutter`` clutter points
    over 30 x 30: the scan, its record and stored particles, on a fixed seed."""
    rng = np.random.default_rng(12)
    pos = np.array([[0.0, 0.0], [8.0, 3.0]])
    lik = MultiTargetLikelihood([float(r) for r in rates], lambda_clutter=float(n_clutter),
                                clutter_area=900.0)
    pts = [pos[t] + rng.standard_normal((rates[t], 2)) for t in range(2)]
    z = np.concatenate([*pts, rng.uniform(-15, 15, (n_clutter, 2))])
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    prev = _prev(rng, np.column_stack([pos, np.zeros((2, 2))]), 500)
    return prev, zx, zy, lik.scan_record(zx, zy)


def _guarded_run(case, guard):
    prev, zx, zy, rec = case
    return multi_delayed_scan(prev, zx, zy, MOTION, _chain(400, 100, 2), rec, guard,
                              np.random.default_rng(1))


def test_guard_switches_the_screen_off_where_a_target_has_few_points():
    # Target 0 returns 60 points a scan, target 1 only 4: the mode of target 1 explains fewer
    # than GUARD_MIN_TARGET points, so its moves are exact MH (reason 1); target 0 keeps its
    # screen. guard = 0 never switches it off.
    case = _guard_case((60, 4), 200)
    on = _guarded_run(case, 0.5)
    np.testing.assert_array_equal(on.guarded, [0, 1])
    off = _guarded_run(case, 0.0)
    np.testing.assert_array_equal(off.guarded, [0, 0])
    # Guarded, target 1's moves are decided without the screen: each proposal pays the exact
    # ratio, so more of them reach it than when the screen decides.
    assert on.screened[3] < off.screened[3] or on.corrected > off.corrected


def test_guard_switches_the_screen_off_where_the_second_stage_rejects():
    # guard = 1: any second-stage rejection in the first half of burn-in switches a target's
    # screen off (reason 2). With 20 points a target among 1500 clutter points the surrogate
    # is rough enough that both targets' second stages reject some moves on this seed; at
    # guard 0.5 (they accept about 93 %) both screens stay on.
    case = _guard_case((20, 20), 1500)
    np.testing.assert_array_equal(_guarded_run(case, 1.0).guarded, [2, 2])
    usual = _guarded_run(case, 0.5)
    np.testing.assert_array_equal(usual.guarded, [0, 0])
    assert usual.screen_accepted < usual.screened.sum()


def test_a_truth_whose_layout_differs_from_the_priors_is_refused():
    # A (T, 1, 4) truth with a one-target (4,) prior would broadcast against the (T, 4)
    # estimates in the RMSE: refused by name.
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=3), seed=1)
    with pytest.raises(ValueError, match="truth"):
        smcmc.track(scans=sc.scans, model=sc.model, prior_mean=sc.prior_mean,
                    prior_cov=sc.prior_cov, truth=sc.truth[:, None, :], n_iter=5, n_burn=1)

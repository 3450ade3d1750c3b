"""The steps of :func:`smcmc.kernels.screened.screened_scan`, each on its own."""

from __future__ import annotations

import numpy as np
import pytest

import smcmc
from smcmc.kernels import screened as sc
from smcmc.kernels.measurement import loglik_sum, pack_points
from smcmc.kernels.moves import Motion
from smcmc.kernels.proxy import CACHED, expand, move_coefficients, proxy_sum, residual_range
from smcmc.kernels.subsample import (
    GEN,
    Decision,
    Schedule,
    decide_packed,
    look_schedule,
    subsample_work,
)
from smcmc.models import TrackingModel
from smcmc.tracking.problem import OBSERVATION


@pytest.fixture(scope="module")
def scan():
    s = smcmc.simulate(smcmc.ScenarioConfig(n_steps=1), seed=5)
    pts = np.asarray(s.scans[0])
    return s.model, pts, s.truth[0]


def _packed(model, pts, e):
    theta = model.measurement.kernel_record
    packed = pack_points(theta, np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]))
    sums = np.zeros(5)
    expand(theta, packed, e[0], e[1], sums)
    return theta, packed, sums


def test_screen_step_passes_with_the_surrogate_probability():
    # Pass iff P > M psi: with threshold = log u the pass rate is min(1, exp(P)).
    for total in (-1.5, -0.3, 0.4):
        rng = np.random.default_rng(1)
        n, hits = 20000, 0
        for _ in range(n):
            thr = np.log(rng.random())
            hits += sc.screen_step(True, total, thr, 50, rng).passed
        assert hits / n == pytest.approx(min(1.0, np.exp(total)), abs=4 * 0.5 / np.sqrt(n))


def test_screen_step_draws_a_fresh_uniform_only_when_it_passes():
    rng, ref = np.random.default_rng(2), np.random.default_rng(2)
    out = sc.screen_step(True, 1.0, 0.5, 10, rng)
    assert out.passed and out.psi == np.log(ref.random()) / 10 and out.proxy_mean == 0.0
    out = sc.screen_step(True, 0.0, 0.5, 10, rng)
    assert not out.passed and out.psi == 0.0
    assert rng.random() == ref.random()  # no uniform drawn by the rejected screen
    off = sc.screen_step(False, 3.0, -2.0, 4, rng)
    assert off == (True, -0.5, 0.75)


def test_first_guard_on_synthetic_modes():
    assert sc.first_guard(sc.BIMODAL_GAP - 0.1, 100.0) == sc.GUARD_BIMODAL
    assert sc.first_guard(np.inf, sc.GUARD_MIN_TARGET - 1.0) == sc.GUARD_FEW_POINTS
    assert sc.first_guard(np.inf, sc.GUARD_MIN_TARGET) == sc.GUARD_NONE


def test_stage2_guard_on_synthetic_counts():
    n = sc.GUARD_MIN_PASSES
    assert not sc.stage2_guard(n - 1, 0, 0.5)  # too few decisions to judge
    assert sc.stage2_guard(n, n // 2 - 1, 0.5)
    assert not sc.stage2_guard(n, n // 2, 0.5)  # exactly the fraction: keep the screen
    assert not sc.stage2_guard(100, 0, 0.0)


def test_first_expansion_is_a_mode_of_the_posterior(scan):
    model, pts, truth = scan
    theta = model.measurement.kernel_record
    packed = pack_points(theta, np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]))
    prev = truth + np.random.default_rng(0).normal(0, 0.3, (200, 1, 4))
    eye = np.eye(4)
    sums = np.zeros(5)
    motion = Motion(eye, 0.1 * eye, 100.0 * eye, OBSERVATION)
    first = sc.first_expansion(prev, motion, packed, theta, 20, sums)
    assert first.passes >= 1 and first.target > sc.GUARD_MIN_TARGET
    assert np.hypot(first.e0 - truth[0], first.e1 - truth[1]) < 1.0


def test_strata_step_keeps_every_row_and_its_cache(scan):
    model, pts, truth = scan
    theta, packed, sums = _packed(model, pts, truth[:2])
    m = packed.shape[0]
    cache_gen = np.arange(m, dtype=np.int64)
    packed[:, CACHED] = np.arange(m)  # tag every row with its original index
    before = packed.copy()
    bound = model.measurement.third_derivative_bound
    strata = sc.build_strata(packed, cache_gen, np.empty(m), sums, truth[0], truth[1], theta,
                             bound, 0.2 * m)
    assert 0 <= strata.n_exact <= m and strata.rest_bound <= bound and strata.ball > 0.0
    order = packed[:, CACHED].astype(np.int64)
    assert np.array_equal(np.sort(order), np.arange(m))  # a permutation: no row lost
    assert np.array_equal(packed, before[order])  # rows moved whole
    assert np.array_equal(cache_gen, order)  # cache entries moved with their rows


def test_strata_step_without_curvature_keeps_the_global_bound(scan):
    model, pts, truth = scan
    theta, packed, _ = _packed(model, pts, truth[:2])
    m = packed.shape[0]
    flat = np.zeros(5)
    out = sc.build_strata(packed, np.zeros(m, np.int64), np.empty(m), flat, 0.0, 0.0, theta,
                          2.5, 10.0)
    assert out == (0, 2.5, 0.0)


def test_exact_stratum_sums_the_residuals_and_fills_the_cache(scan):
    model, pts, truth = scan
    theta, packed, sums = _packed(model, pts, truth[:2])
    m, n = packed.shape[0], 40
    x, xs = truth[:2] + 0.05, truth[:2] - 0.03
    coef = np.zeros(5)
    move_coefficients(2, x[0], x[1], xs[0], xs[1], truth[0], truth[1], coef)
    q = Decision(x[0], x[1], xs[0], xs[1], 0.01, 0.0, proxy_sum(sums, coef) / m)
    ws = subsample_work(m, True)
    buf = np.empty(m)
    part = sc.exact_stratum(theta, packed, coef, q, n, ws, True, buf)
    terms = TrackingModel(measurement=model.measurement).log_terms
    lp, lc = terms(packed[:n, :2], xs), terms(packed[:n, :2], x)
    resid = lp - lc - packed[:n, 2:7] @ coef
    assert part.evaluations == 2 * n
    assert part.shift == pytest.approx(resid.sum() + m * (q.proxy_mean - q.psi), abs=1e-9)
    assert np.array_equal(buf[:n], lp) and np.array_equal(packed[:n, CACHED], lc)
    assert np.all(ws.cache_gen[:n] == ws.cursor[GEN]) and np.all(ws.cache_gen[n:] == -1)
    # A second call reuses the cached current-state terms.
    again = sc.exact_stratum(theta, packed, coef, q, n, ws, True, buf)
    assert again.evaluations == n and again.shift == part.shift


def test_commit_cache_moves_the_generation_and_keeps_the_drawn_terms(scan):
    model, pts, truth = scan
    _, packed, _ = _packed(model, pts, truth[:2])
    m = packed.shape[0]
    ws = subsample_work(m, True)
    ws.perm[:] = np.random.default_rng(0).permutation(m)
    ws.prop_buf[:] = np.arange(m) + 0.5
    sc.commit_cache(packed, ws, 7, 0, np.arange(m), np.empty(m), False)
    assert ws.cursor[GEN] == 1
    drawn = ws.perm[:7]
    assert np.array_equal(packed[drawn, CACHED], ws.prop_buf[:7])
    assert np.all(ws.cache_gen[drawn] == 1) and np.sum(ws.cache_gen == 1) == 7


def test_reexpansion_distance_in_surrogate_sds():
    # -sum H = diag(4, 1): sds 0.5 along x and 1 along y.
    sums = np.array([0.0, 0.0, -4.0, 0.0, -1.0])
    assert not sc.far_from_expansion(0.9, 0.0, 0.0, 0.0, sums, 2.0)  # 1.8 sds
    assert sc.far_from_expansion(1.1, 0.0, 0.0, 0.0, sums, 2.0)  # 2.2 sds
    assert not sc.far_from_expansion(0.0, 1.9, 0.0, 0.0, sums, 2.0)
    flat = np.array([0.0, 0.0, 1.0, 0.0, -1.0])  # not negative definite: no scale
    assert sc.far_from_expansion(0.0, 0.0, 0.0, 0.0, flat, 2.0)


# The second stage's steps: exact MH, subsampled correction (global bound or strata), audit.

def _config(delta: float) -> sc.ScreenConfig:
    return sc.ScreenConfig(
        order=2, delayed=False, subsample=True, delta=delta, gamma=1.2, p=2.0, first_batch=1,
        newton=20, kappa=16.0, rho=2.0, settle=False, strata=True, cache=True, audit=False,
        guard=0.5,
    )


def _stage2(model, pts, e, delta):
    theta, packed, sums = _packed(model, pts, e)
    m = packed.shape[0]
    ends, logs = look_schedule(m, 1, 1.2, delta, 2.0)
    bound = model.measurement.third_derivative_bound
    st = sc.Stage2(
        packed, np.zeros(5), subsample_work(m, True), Schedule(ends, logs), np.arange(m),
        np.empty(m), 2, bound, True,
    )
    return theta, st, sums


def _move(st, sums, x, xs, e, psi):
    """The single-stage query of the move x -> xs (no screen): threshold psi, proxies' mean."""
    m = st.pts.shape[0]
    move_coefficients(2, x[0], x[1], xs[0], xs[1], e[0], e[1], st.coef)
    total = proxy_sum(sums, st.coef)
    return Decision(x[0], x[1], xs[0], xs[1], psi, 0.0, total / m), total


def _full_gap(model, pts, x, xs):
    """``(l(x*) - l(x)) / M`` on the full data, from the numpy terms."""
    terms = TrackingModel(measurement=model.measurement).log_terms
    return (terms(pts, xs).sum() - terms(pts, x).sum()) / pts.shape[0]


def test_correct_exact_is_mh_on_the_full_data(scan):
    model, pts, truth = scan
    theta, st, sums = _stage2(model, pts, truth[:2], 0.1)
    x, xs = truth[:2] + 0.05, truth[:2] - 0.04
    zx, zy = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    cur = loglik_sum(theta, zx, zy, x[0], x[1])
    gap = _full_gap(model, pts, x, xs)
    for psi, want in ((gap - 1e-6, True), (gap + 1e-6, False)):
        q, total = _move(st, sums, x, xs, truth[:2], psi)
        out = sc.correct_exact(theta, zx, zy, q, cur, total)
        assert out.accept == want
        assert out.prop == loglik_sum(theta, zx, zy, xs[0], xs[1])


def test_audit_flags_only_a_decision_that_differs_from_the_exact_one(scan):
    model, pts, truth = scan
    theta, st, sums = _stage2(model, pts, truth[:2], 0.1)
    x, xs = truth[:2] + 0.05, truth[:2] - 0.04
    zx, zy = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    gap = _full_gap(model, pts, x, xs)
    for psi, exact in ((gap - 1e-6, True), (gap + 1e-6, False)):
        q, total = _move(st, sums, x, xs, truth[:2], psi)
        assert not sc.audit_disagrees(theta, zx, zy, q, total, exact)
        assert sc.audit_disagrees(theta, zx, zy, q, total, not exact)


def test_correct_subsampled_without_strata_is_one_decide_packed(scan):
    # The global-bound branch is decide_packed on all points, same draws, same verdict.
    model, pts, truth = scan
    x, xs = truth[:2] + 0.05, truth[:2] - 0.04
    theta, st, sums = _stage2(model, pts, truth[:2], 0.1)
    ref_theta, ref, _ = _stage2(model, pts, truth[:2], 0.1)
    off = sc.Split(False, 0, st.bound, 0.0, st.sched)
    for psi in (-0.02, 0.0, 0.02):
        q, _ = _move(st, sums, x, xs, truth[:2], psi)
        r_bound = residual_range(2, st.bound, x[0], x[1], xs[0], xs[1], truth[0], truth[1])
        out = sc.correct_subsampled(theta, st, off, q, truth[0], truth[1],
                                    np.random.default_rng(3))
        want = decide_packed(ref_theta, ref.pts, st.coef, q._replace(rng_bound=r_bound),
                             ref.sched, ref.ws, True, np.random.default_rng(3))
        assert not out.inside
        assert (out.accept, out.size, out.looks, out.evaluations) == tuple(want)
        if want.accept:  # decide_packed leaves the commit to its caller
            sc.commit_cache(ref.pts, ref.ws, want.size, 0, ref.perm_rest, ref.exact_buf, False)
        assert np.array_equal(st.pts, ref.pts, equal_nan=True)
        assert np.array_equal(st.ws.cache_gen, ref.ws.cache_gen)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_correct_subsampled_inside_the_strata_decides_as_the_full_data(scan, sign):
    # With delta = 1e-9 the subsampled decision is the exact one but with probability 1e-9.
    model, pts, truth = scan
    e = truth[:2]
    theta, st, sums = _stage2(model, pts, e, 1e-9)
    m = st.pts.shape[0]
    split = sc.stratify(theta, st, sums, e[0], e[1], np.empty(m), 0.2 * m, _config(1e-9))
    assert split.active and 0 < split.n_exact < m and split.ball > 0.1
    assert split.sched.ends[-1] == m - split.n_exact
    x, xs = e + 0.02, e - 0.03
    gap = _full_gap(model, pts, x, xs)
    q, _ = _move(st, sums, x, xs, e, gap - sign * 1e-4)
    out = sc.correct_subsampled(theta, st, split, q, e[0], e[1], np.random.default_rng(4))
    assert out.inside and out.accept == (sign > 0)
    assert split.n_exact <= out.size <= m
    assert out.evaluations == 2 * out.size  # nothing cached yet
    if out.accept:  # the proposal's terms are now the cached state's
        terms = TrackingModel(measurement=model.measurement).log_terms
        valid = st.ws.cache_gen == st.ws.cursor[GEN]
        assert np.count_nonzero(valid) == out.size
        np.testing.assert_allclose(st.pts[valid, CACHED], terms(st.pts[valid, :2], xs),
                                   rtol=0, atol=1e-12)


def test_correct_subsampled_outside_the_ball_uses_the_global_bound(scan):
    model, pts, truth = scan
    e = truth[:2]
    theta, st, sums = _stage2(model, pts, e, 0.1)
    m = st.pts.shape[0]
    split = sc.stratify(theta, st, sums, e[0], e[1], np.empty(m), 0.2 * m, _config(0.1))
    far = e + 2.0 * split.ball
    q, _ = _move(st, sums, e, far, e, 0.0)
    out = sc.correct_subsampled(theta, st, split, q, e[0], e[1], np.random.default_rng(5))
    assert not out.inside

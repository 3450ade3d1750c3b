"""Adaptive subsampling (Algorithms 2 and 3): the bound, the decisions, the filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

import smcmc
from smcmc.kernels.subsampling import subsample as ks

# --- the empirical Bernstein bound and its schedule ------------------------------------------


@pytest.mark.parametrize("p", [1.5, 2.0, 3.0])
def test_delta_schedule_sums_to_at_most_delta(p):
    delta = 0.1
    w = np.arange(1, 2_000_001, dtype=float)
    partial = float(np.sum((p - 1.0) / (p * w**p) * delta))
    # The tail beyond w = 2e6 is at most the integral, (p-1)/p * delta * w^(1-p)/(p-1).
    tail = delta / p * 2e6 ** (1.0 - p)
    assert partial + tail <= delta
    assert ks.look_delta(1, delta, p) == pytest.approx((p - 1.0) / p * delta)
    # The sum over w >= 1 is (p-1)/p zeta(p) delta: 0.822 delta for p = 2, not a loose bound.
    if p == 2.0:
        assert partial == pytest.approx(delta * math.pi**2 / 12, rel=1e-5)


@pytest.mark.parametrize("dist", ["uniform", "bernoulli_skewed", "beta_peaked"])
@pytest.mark.parametrize("n", [5, 50, 500])
def test_bernstein_interval_covers_the_mean(dist, n):
    """|mean_n - mu| <= c(V_n, n, R, delta) with frequency >= 1 - delta (Audibert et al. 2009)."""
    rng = np.random.default_rng(20150706 + n)
    reps, delta, r = 20_000, 0.1, 1.0
    if dist == "uniform":
        x, mu = rng.uniform(0.0, r, (reps, n)), 0.5
    elif dist == "bernoulli_skewed":
        x, mu = (rng.random((reps, n)) < 0.05).astype(float), 0.05
    else:
        x, mu = rng.beta(20.0, 20.0, (reps, n)), 0.5
    var = x.var(axis=1)  # population variance, as in the routine
    c = np.array([ks.bernstein_radius(v_, n, r, delta) for v_ in var])
    miss = np.mean(np.abs(x.mean(axis=1) - mu) > c)
    # The bound promises miss <= delta; with 20000 replications the Monte Carlo sd of the miss
    # frequency is at most sqrt(0.1 * 0.9 / 20000) = 0.0021, so delta + 0.01 is > 4 sd of slack.
    assert miss <= delta + 0.01
    # The bound is conservative but not vacuous: at n = 500 it is well inside the range.
    if n == 500:
        assert np.median(c) < 0.2 * r


def test_bernstein_radius_formula():
    v_, s, r, d = 0.3, 40, 2.0, 0.01
    lg = math.log(3.0 / d)
    assert ks.bernstein_radius(v_, s, r, d) == pytest.approx(
        math.sqrt(2 * v_ * lg / s) + 3 * r * lg / s, rel=1e-14
    )


# --- single decisions against exact MH --------------------------------------------------------


def _decide(model, pts, x, xs, psi, e, bound=ks.BOUND_TAYLOR, seed=0):
    """Run one decision with the proxies expanded at ``e``; returns (accept, S, looks)."""
    zx, zy = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    m = zx.size
    theta = model.measurement.kernel_record
    gx, gy, gstat = np.empty(m), np.empty(m), np.empty(4)
    ks.expansion_gradients(theta, zx, zy, e[0], e[1], gx, gy, gstat)
    lo, hi = model.measurement.term_bounds
    r = ks.range_bound(
        bound,
        model.measurement.hessian_bound,
        hi - lo,
        (x[0], x[1]),
        (xs[0], xs[1]),
        (e[0], e[1]),
        (gstat[2], gstat[3]),
    )
    proxy_mean = (gstat[0] * (xs[0] - x[0]) + gstat[1] * (xs[1] - x[1])) / m
    q = ks.Decision(x[0], x[1], xs[0], xs[1], psi, r, proxy_mean)
    ws = ks.subsample_work(m, 64)
    acc, s, w, _ = ks.decide(
        theta, zx, zy, gx, gy, q, ks.Stopping(0.1, 1.2, 2.0), ws, True,
        np.random.default_rng(seed),
    )
    return bool(acc), int(s), int(w)


@pytest.fixture(scope="module")
def scan():
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=1), seed=3)
    return sc.model, np.asarray(sc.scans[0]), sc.truth[0, :2]


def test_decision_at_a_tie_uses_every_point(scan):
    model, pts, x = scan
    xs = x + np.array([0.05, -0.03])
    exact = model.log_likelihood(pts, xs) - model.log_likelihood(pts, x)
    psi = exact / pts.shape[0] + 1e-12  # so close that no subsample can settle it
    acc, s, _ = _decide(model, pts, x, xs, psi, e=x)
    assert s == pts.shape[0]
    assert acc is False


def test_decisions_agree_with_exact_mh(scan):
    """Random local and far moves: the subsampled decision is the exact one (audit <= delta)."""
    model, pts, x = scan
    rng = np.random.default_rng(7)
    m = pts.shape[0]
    wrong, sizes = 0, []
    n = 400
    for t in range(n):
        xs = x + rng.normal(0.0, 0.1 if t % 2 else 0.6, 2)
        psi = math.log(rng.random()) / m
        exact = (model.log_likelihood(pts, xs) - model.log_likelihood(pts, x)) / m > psi
        acc, s, _ = _decide(model, pts, x, xs, psi, e=x + rng.normal(0, 0.05, 2), seed=t)
        wrong += acc != exact
        sizes.append(s)
    # Each decision is wrong with probability <= delta = 0.1; the binomial(400, 0.1) 99.9%
    # quantile is 61, and in practice the bound is so conservative that none is wrong.
    assert wrong <= 61
    assert wrong <= 2
    assert np.mean(sizes) < m  # and it does subsample


@pytest.mark.parametrize("m", [1, 2])
def test_tiny_scans_reach_all_points_when_they_must(m):
    model = smcmc.TrackingModel()
    pts = np.array([[0.2, -0.1], [1.5, 0.7]])[:m]
    x, xs = np.array([0.0, 0.0]), np.array([0.1, 0.1])
    exact = (model.log_likelihood(pts, xs) - model.log_likelihood(pts, x)) / m
    for psi in (exact - 1e-9, exact + 1e-9):
        acc, s, _ = _decide(model, pts, x, xs, psi, e=x)
        assert s == m
        assert acc == (exact > psi)


def test_far_points_give_exact_decisions():
    """Every point far from both states: all terms equal log c, the ratio is exactly 0."""
    model = smcmc.TrackingModel()
    pts = np.random.default_rng(1).uniform(60.0, 90.0, (3000, 2))
    x, xs = np.array([0.0, 0.0]), np.array([0.4, -0.3])
    for psi in (-1e-3, -1e-9, 1e-9, 1e-3):
        acc, s, _ = _decide(model, pts, x, xs, psi, e=x, bound=ks.BOUND_TIGHTER)
        assert acc == (psi < 0.0)
        assert 1 <= s <= pts.shape[0]


def test_range_bound_covers_the_true_range(scan):
    model, pts, x = scan
    rng = np.random.default_rng(11)
    lo, hi = model.measurement.term_bounds
    for _ in range(50):
        e = x + rng.normal(0, 0.3, 2)
        xa, xb = x + rng.normal(0, 0.3, 2), x + rng.normal(0, 0.3, 2)
        g = model.gradients(pts, e)
        r = model.log_terms(pts, xb) - model.log_terms(pts, xa) - g @ (xb - xa)
        true_range = r.max() - r.min()
        spans = g.max(axis=0) - g.min(axis=0)
        for mode in (ks.BOUND_TAYLOR, ks.BOUND_DATA_FREE, ks.BOUND_TIGHTER):
            bound = ks.range_bound(
                mode,
                model.measurement.hessian_bound,
                hi - lo,
                (xa[0], xa[1]),
                (xb[0], xb[1]),
                (e[0], e[1]),
                (spans[0], spans[1]),
            )
            assert true_range <= bound * (1 + 1e-12)


# --- the filter: the paper's variant (the fast default is tested in test_fast.py) -----------

#: ``method="subsampled"`` options selecting the paper's Algorithms 2 and 3.
PAPER = {"variant": "paper"}


@pytest.fixture(scope="module")
def defaults():
    return smcmc.simulate(smcmc.ScenarioConfig(), seed=5)


@pytest.mark.parametrize(
    ("config", "options"),
    [
        ({}, {}),  # the paper's defaults
        ({"lambda_target": 100.0, "lambda_clutter": 400.0}, {"delta": 0.05}),
        ({"meas_cov": 0.25 * np.eye(2)}, {"gamma": 1.5, "bound": "tighter"}),
    ],
)
def test_audit_disagreement_is_at_most_delta(config, options):
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=5, **config), seed=9)
    r = smcmc.track(
        sc, method="subsampled", seed=1, n_iter=300, n_burn=75, audit=True, **PAPER,
        **options,
    )
    audit = r.diagnostics["audit"]
    assert audit["decisions"] == 2 * 300 * 5
    # The paper's guarantee: each decision differs from exact MH with probability <= delta.
    # Over 3000 decisions a frequency above delta would be > 10 sd above it if the guarantee
    # held; in practice the bound is conservative and we see no disagreement at all.
    assert audit["disagreement_fraction"] <= options.get("delta", 0.1)
    assert r.subsample_fraction < 1.0


def test_caching_changes_no_decision(defaults):
    short = {"n_iter": 200, "n_burn": 50}
    a = smcmc.track(defaults, method="subsampled", seed=4, cache=True, **PAPER, **short)
    b = smcmc.track(defaults, method="subsampled", seed=4, cache=False, **PAPER, **short)
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.diagnostics["sample_sizes"], b.diagnostics["sample_sizes"])
    assert a.likelihood_evaluations < b.likelihood_evaluations
    # Without the cache every sampled point costs two terms.
    assert b.likelihood_evaluations == 2 * int(b.diagnostics["sample_sizes"].sum())
    # The audit reads no randomness and changes nothing either.
    c = smcmc.track(defaults, method="subsampled", seed=4, audit=True, **PAPER, **short)
    np.testing.assert_array_equal(a.particles, c.particles)


def test_accounting(defaults):
    r = smcmc.track(defaults, method="subsampled", seed=4, n_iter=100, n_burn=20, **PAPER)
    sizes = r.diagnostics["sample_sizes"]
    assert sizes.shape == (defaults.n_steps, 100, 2)
    m = defaults.n_points
    assert np.all(sizes >= 1) and np.all(sizes <= m[:, None, None])
    d = np.mean(sizes.sum(axis=(1, 2)) / (2 * 100 * m))
    assert r.subsample_fraction == pytest.approx(d)
    # Each sampled point costs one proposal term and at most one current-state term.
    assert sizes.sum() <= r.likelihood_evaluations <= 2 * sizes.sum()
    # Two expansion-point updates per scan, M_k gradients each.
    assert r.diagnostics["gradient_evaluations"] == 2 * int(m.sum())
    assert 0 < r.acceptance["joint"] < 1 and 0 < r.acceptance["refine"] < 1
    for key in ("mean_looks_joint", "mean_fraction_refine_after", "quantiles_fraction_joint_after"):
        assert key in r.diagnostics


def test_rmse_matches_standard_over_ten_seeds(ten_seed_scenarios, ten_seed_standard_rmse):
    """At the paper's defaults the subsampled filter is as accurate as the standard one."""
    sub, d = [], []
    for seed, sc in enumerate(ten_seed_scenarios):
        r_sub = smcmc.track(sc, method="subsampled", seed=seed, **PAPER)
        sub.append(r_sub.mean_rmse)
        d.append(r_sub.subsample_fraction)
    std = ten_seed_standard_rmse  # seed s: scenario seed 100 + s, the same sampler seed
    # The acceptance figure: mean RMSE within 10% of the standard filter's on the same scenarios.
    # Paired over 10 other seeds, benchmarks/bench_subsampled.py measured a ratio of 1.0006
    # (standard errors of either mean RMSE about 4% of it), so 10% is > 2 se of slack.
    assert abs(np.mean(sub) / np.mean(std) - 1.0) < 0.10
    assert max(d) < 1.0


def test_agrees_with_kalman_without_clutter():
    """As for the standard sampler (tests/filters/test_filters.py): same settings, same
    tolerances."""
    sc = smcmc.simulate(smcmc.ScenarioConfig(lambda_clutter=0.0, lambda_target=20.0), seed=11)
    kf = smcmc.track(sc, method="kalman")
    r = smcmc.track(sc, method="subsampled", seed=0, n_iter=2000, n_burn=500, **PAPER)
    kv = kf.covariances[:, range(4), range(4)]
    # ESS of 10 per scan assumed (the standard sampler's measured minimum was 12.7); 80 z-scores
    # at 4.5 sd have a union-bound false-alarm probability below 80 * 6.8e-6 = 5.4e-4.
    z = (r.estimates - kf.estimates) / np.sqrt(kv / 10.0)
    assert np.max(np.abs(z)) < 4.5
    ratio = (r.covariances[:, range(4), range(4)] / kv).mean(axis=0)
    # Sd of a variance estimate with ESS n is sqrt(2/n) of it; 20 scans x ESS 10 gives 0.1.
    assert np.all(np.abs(ratio - 1.0) < 0.3)
    assert r.subsample_fraction < 1.0


@pytest.mark.parametrize("sizes", [[0, 0, 0], [1, 0, 2], [2, 1, 1]])
def test_tiny_and_empty_scans_run(sizes):
    rng = np.random.default_rng(0)
    scans = [rng.normal(0.0, 1.0, (m, 2)) for m in sizes]
    r = smcmc.track(
        scans=scans,
        model=smcmc.TrackingModel(),
        prior_mean=np.zeros(4),
        prior_cov=np.eye(4),
        method="subsampled",
        seed=0,
        n_iter=100,
        n_burn=20,
        audit=True,
        **PAPER,
    )
    assert np.all(np.isfinite(r.estimates))
    s = r.diagnostics["sample_sizes"]
    for k, m in enumerate(sizes):
        assert np.all(s[k] == 0) if m == 0 else np.all((s[k] >= 1) & (s[k] <= m))
    # With one point S = M on every decision, so those decisions are exact.
    for k, m in enumerate(sizes):
        if m == 1:
            assert np.all(s[k] == 1)
    if "audit" in r.diagnostics:
        assert r.diagnostics["audit"]["disagreement_fraction"] <= 0.1


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("delta", 0.0),
        ("delta", 1.0),
        ("gamma", 1.0),
        ("p", 1.0),
        ("bound", "loose"),
        ("cache", "yes"),
        ("audit", 1),
    ],
)
def test_bad_subsampling_options(defaults, name, value):
    with pytest.raises(ValueError, match=name):
        smcmc.track(defaults, method="subsampled", n_iter=10, n_burn=2, **PAPER, **{name: value})

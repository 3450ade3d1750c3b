"""The fast subsampled variant and exact delayed acceptance: bounds, proxies, strata, filters."""

from __future__ import annotations

import numpy as np
import pytest

import smcmc
from derivative_checks import cubic, directions, point_bounds_within_the_ball
from smcmc.kernels.likelihoods.measurement import pack_points
from smcmc.kernels.subsampling import proxy as kp
from smcmc.kernels.subsampling.subsample import look_delta, look_schedule
from smcmc.models import PoissonClutterLikelihood, TrackingModel

MODELS = [
    PoissonClutterLikelihood(),
    PoissonClutterLikelihood(meas_cov=[[2.0, 0.9], [0.9, 0.7]]),
    PoissonClutterLikelihood(lambda_target=20.0, lambda_clutter=5000.0, clutter_area=100.0),
    PoissonClutterLikelihood(meas_cov=0.25 * np.eye(2)),
]


def _tracking(meas: PoissonClutterLikelihood) -> TrackingModel:
    return TrackingModel(measurement=meas)


# --- the third-derivative bound --------------------------------------------------------------


@pytest.mark.parametrize("meas", MODELS)
def test_third_derivatives_match_finite_differences_of_the_hessians(meas):
    model = _tracking(meas)
    rng = np.random.default_rng(0)
    pts = rng.normal(0.0, 3.0, (200, 2))
    x = np.array([0.3, -0.2])
    t = model.third_derivatives(pts, x)
    h = 1e-5
    for c in range(2):
        step = np.zeros(2)
        step[c] = h
        fd = (model.hessians(pts, x + step) - model.hessians(pts, x - step)) / (2 * h)
        # Central differences err by O(h^2 |l''''|), far below 1e-5 at these scales.
        np.testing.assert_allclose(t[:, :, :, c], fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(t, np.swapaxes(t, 1, 3), atol=1e-12)  # symmetric


@pytest.mark.parametrize("meas", MODELS)
def test_third_derivative_bound_holds_and_is_attained_on_a_dense_grid(meas):
    model = _tracking(meas)
    bound = meas.third_derivative_bound
    reach = 9.0 * np.sqrt(np.linalg.eigvalsh(meas.meas_cov)[-1])  # w(1-w) is < 1e-12 beyond
    g = np.linspace(-reach, reach, 301)
    offsets = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    vals = cubic(model.third_derivatives(offsets, np.zeros(2)), directions(90))
    assert vals.max() <= bound
    # The bound is the supremum, not just an upper bound: the grid comes within 2% of it
    # (the grid step and the 2-degree direction step cost well under 1%).
    assert vals.max() >= 0.98 * bound


def test_third_derivative_bound_is_zero_without_clutter():
    meas = PoissonClutterLikelihood(lambda_clutter=0.0)
    assert meas.third_derivative_bound == 0.0
    t = _tracking(meas).third_derivatives(np.random.default_rng(1).normal(0, 3, (50, 2)), [0, 0])
    assert np.all(t == 0.0)  # the terms are exactly quadratic


def test_point_bounds_cover_the_third_derivatives_within_the_ball():
    meas = PoissonClutterLikelihood()
    model = _tracking(meas)
    g = np.linspace(-9.0, 9.0, 91)
    z = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    pts = pack_points(meas.kernel_record, z[:, 0].copy(), z[:, 1].copy())
    e, radius = np.array([0.1, -0.05]), 0.4
    lam_max = float(np.linalg.eigvalsh(meas.precision)[-1])
    tb = point_bounds_within_the_ball(model, meas.kernel_record, pts, z, e, radius, lam_max)
    # Useful, not just valid: most points' bounds are far below the global one.
    assert np.median(tb) < meas.third_derivative_bound / 100


# --- proxies and their remainders ------------------------------------------------------------


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(3)
    target = rng.normal(0.0, 1.0, (500, 2))
    clutter = rng.uniform(-100.0, 100.0, (2000, 2))
    return np.vstack([target, clutter]), _tracking(PoissonClutterLikelihood())


def _expanded(z, meas, e):
    pts = pack_points(meas.kernel_record, z[:, 0].copy(), z[:, 1].copy())
    sums = np.zeros(5)
    kp.expand(meas.kernel_record, pts, e[0], e[1], sums)
    return pts, sums


def test_expansion_stores_gradients_hessians_and_their_sums(scene):
    z, model = scene
    e = np.array([0.05, 0.02])
    pts, sums = _expanded(z, model.measurement, e)
    grads, hess = model.gradients(z, e), model.hessians(z, e)
    np.testing.assert_allclose(pts[:, kp.GX : kp.GY + 1], grads, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(pts[:, kp.HXX], hess[:, 0, 0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(pts[:, kp.HXY], hess[:, 0, 1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(pts[:, kp.HYY], hess[:, 1, 1], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(sums, pts[:, 2:7].sum(axis=0), rtol=1e-10)


@pytest.mark.parametrize("order", [1, 2])
def test_proxy_sum_is_the_sum_of_the_taylor_differences(scene, order):
    z, model = scene
    e = np.array([0.05, 0.02])
    pts, sums = _expanded(z, model.measurement, e)
    x, xs = np.array([0.1, -0.08]), np.array([-0.02, 0.11])
    coef = np.empty(5)
    kp.move_coefficients(order, x[0], x[1], xs[0], xs[1], e[0], e[1], coef)
    h, k = x - e, xs - e
    g, hess = model.gradients(z, e), model.hessians(z, e)
    want = g @ (k - h)
    if order == 2:
        quad = np.einsum("a,iab,b->i", k, hess, k) - np.einsum("a,iab,b->i", h, hess, h)
        want = want + 0.5 * quad
    np.testing.assert_allclose(pts[:, 2:7] @ coef, want, rtol=1e-9, atol=1e-12)
    assert sums @ coef == pytest.approx(want.sum(), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("order", [1, 2])
def test_residual_range_covers_every_residual(scene, order):
    z, model = scene
    meas = model.measurement
    bound = meas.third_derivative_bound if order == 2 else meas.hessian_bound
    rng = np.random.default_rng(4)
    for scale in (0.02, 0.1, 0.5, 2.0):  # local moves near e ... far from it
        for _ in range(20):
            e = rng.normal(0.0, scale, 2)
            x, xs = e + rng.normal(0, scale, 2), e + rng.normal(0, scale, 2)
            pts, _ = _expanded(z, meas, e)
            coef = np.empty(5)
            kp.move_coefficients(order, x[0], x[1], xs[0], xs[1], e[0], e[1], coef)
            r = model.log_terms(z, xs) - model.log_terms(z, x) - pts[:, 2:7] @ coef
            rng_bound = kp.residual_range(order, bound, x[0], x[1], xs[0], xs[1], e[0], e[1])
            assert r.max() - r.min() <= rng_bound
            assert 2 * np.abs(r).max() <= rng_bound


def test_look_schedule_is_the_papers_batch_growth():
    ends, logs = look_schedule(1000, 1, 1.2, 0.1, 2.0)
    assert ends[0] == 1 and ends[-1] == 1000 and np.all(np.diff(ends) >= 1)
    for w in range(1, len(ends) - 1):
        assert ends[w] == min(1000, max(ends[w - 1] + 1, int(np.ceil(1.2 * ends[w - 1]))))
    want = [np.log(3.0 / look_delta(w + 1, 0.1, 2.0)) for w in range(len(ends))]
    np.testing.assert_allclose(logs, want)
    e, _ = look_schedule(3, 8, 1.2, 0.1, 2.0)
    assert list(e) == [3]


# --- the filters ------------------------------------------------------------------------------

FAST = ("subsampled", {})
DELAYED = ("delayed", {})


@pytest.mark.parametrize(
    ("config", "options"),
    [
        ({}, {}),  # the paper's defaults
        ({"lambda_target": 100.0, "lambda_clutter": 400.0}, {"delta": 0.05}),
        ({"meas_cov": 0.25 * np.eye(2)}, {"gamma": 1.5, "first_batch": 4}),
        ({}, {"strata": False}),
    ],
)
def test_audit_disagreement_is_at_most_delta(config, options):
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=5, **config), seed=9)
    r = smcmc.track(sc, method="subsampled", seed=1, n_iter=300, n_burn=75, audit=True, **options)
    audit = r.diagnostics["audit"]
    # Every subsampled second stage is audited against the full-data decision. The guarantee
    # is a disagreement probability <= delta per decision; we observe none.
    assert audit["decisions"] >= 100
    assert audit["disagreement_fraction"] <= options.get("delta", 0.1)
    assert r.subsample_fraction < 0.5


def test_accounting():
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=4), seed=6)
    n_iter = 100
    fast = smcmc.track(sc, method="subsampled", seed=2, n_iter=n_iter, n_burn=20)
    full = smcmc.track(sc, method="delayed", seed=2, n_iter=n_iter, n_burn=20)
    m = sc.n_points
    for r in (fast, full):
        d = r.diagnostics
        # The chain starts at the mode, so most refinements pass the screen, not all.
        assert 0.0 < d["screen_pass_fraction"] < 1.0
        assert 0.0 < d["stage2_acceptance"] <= 1.0
        assert d["guard"]["target_scans"] == sc.n_steps
        # Every scan builds its cache on all points, so at least M_k terms a scan.
        assert r.likelihood_evaluations >= m.sum()
    # Exact delayed acceptance pays the indexed ratio (the target's points and the clutter
    # near it: a small fraction of M) for every move that passes; the fast sampler subsamples
    # most of those, and costs less.
    assert 0.0 < fast.subsample_fraction < full.subsample_fraction < 0.5
    assert fast.likelihood_evaluations < full.likelihood_evaluations
    d = fast.diagnostics
    assert 0.0 < d["subsampled_fraction"] <= 1.0 and d["mean_drawn"] > 0
    assert d["mean_exact_stratum"] + d["mean_sampled_population"] <= m.max()


@pytest.mark.parametrize(("method", "options"), [FAST, DELAYED])
def test_rmse_matches_standard_over_ten_seeds(ten_seed_scenarios, ten_seed_standard_rmse,
                                              method, options):
    fast = [smcmc.track(sc, method=method, seed=seed, **options).mean_rmse
            for seed, sc in enumerate(ten_seed_scenarios)]
    std = ten_seed_standard_rmse  # seed s: scenario seed 100 + s, the same sampler seed
    # Mean RMSE within 10% of the standard filter's on the same scenarios: each mean has a
    # standard error of about 4% of itself over 10 seeds (benchmarks/RESULTS.md), so 10% is
    # > 1.7 se of the paired difference even before pairing removes the scenario noise.
    assert abs(np.mean(fast) / np.mean(std) - 1.0) < 0.10


@pytest.mark.parametrize(("method", "options"), [FAST, DELAYED])
def test_agrees_with_kalman_without_clutter(method, options):
    """As for the standard sampler (tests/filters/test_filters.py): same settings, same
    tolerances."""
    sc = smcmc.simulate(smcmc.ScenarioConfig(lambda_clutter=0.0, lambda_target=20.0), seed=11)
    kf = smcmc.track(sc, method="kalman")
    r = smcmc.track(sc, method=method, seed=0, n_iter=2000, n_burn=500, **options)
    kv = kf.covariances[:, range(4), range(4)]
    # ESS of 10 per scan assumed (the standard sampler's measured minimum was 12.7); 80 z-scores
    # at 4.5 sd have a union-bound false-alarm probability below 80 * 6.8e-6 = 5.4e-4.
    z = (r.estimates - kf.estimates) / np.sqrt(kv / 10.0)
    assert np.max(np.abs(z)) < 4.5
    ratio = (r.covariances[:, range(4), range(4)] / kv).mean(axis=0)
    # Sd of a variance estimate with ESS n is sqrt(2/n) of it; 20 scans x ESS 10 gives 0.1.
    assert np.all(np.abs(ratio - 1.0) < 0.3)


@pytest.fixture(scope="module")
def one_scan():
    """A scan of the paper's default scene with its previous particles."""
    from smcmc.filters import make_problem

    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2), seed=21)
    prev = smcmc.track(sc, method="standard", seed=0).particles[0]
    return make_problem(sc, None, None, None, None, None, None), prev


def _chains(problem, prev, kernel, zshift=0.0, n_chains=6, n_iter=3000, n_burn=500):
    """Posterior mean and sd of the position from independent chains on scan 1."""
    from smcmc.kernels.chain.moves import Chain, default_moves
    from smcmc.kernels.scans.delayed import multi_delayed_scan
    from smcmc.kernels.scans.fast import SubConfig, multi_subsampled_scan
    from smcmc.kernels.scans.paper import standard_scan
    from smcmc.models.superposition import targets_record
    from smcmc.tracking.problem import target_blocks

    meas = problem.model.measurement
    motion = problem.motion_matrices(1)
    chain = Chain(n_iter, n_burn, np.linalg.cholesky(0.01 * np.eye(4)), default_moves(1))
    prev = target_blocks(prev)
    zx, zy = problem.zx[1] + zshift, problem.zy[1]
    rec = targets_record(meas, zx, zy, True)
    cfg = SubConfig(delta=0.1, gamma=1.2, p=2.0, first_batch=1, strata=True, audit=False,
                    guard=0.5)
    means, sds = [], []
    for c in range(n_chains):
        rng = np.random.default_rng(100 + c)
        if kernel == "standard":
            kept = standard_scan(prev, zx, zy, motion, chain, meas.kernel_record, rng).kept
        elif kernel == "delayed":
            kept = multi_delayed_scan(prev, zx, zy, motion, chain, rec, 0.5, rng).kept
        else:
            kept = multi_subsampled_scan(prev, zx, zy, motion, chain, rec, cfg, rng).kept
        means.append(kept[:, 0, :2].mean(axis=0))
        sds.append(kept[:, 0, :2].std(axis=0))
    return np.array(means), np.array(sds)


def _same_posterior(a, b) -> bool:
    (ma, sa), (mb, sb) = a, b
    n = len(ma)
    # Chains are independent: the spread of chain means gives each pooled mean's standard
    # error; 4.5 se on 2 coordinates has a false-alarm probability below 1e-4. The 1e-4 floor
    # (a 400th of the posterior sd) only guards a spread that happens to be near 0: measured,
    # the combined se is 1.2e-3 to 1.7e-3. The pooled sds must agree within 25%: the per-chain
    # sds were measured to scatter by 2.5-5.7 % (standard, delayed, fast), so each pooled sd
    # is known to about 2 %.
    se = np.sqrt(ma.var(axis=0, ddof=1) / n + mb.var(axis=0, ddof=1) / n)
    means_ok = np.all(np.abs(ma.mean(axis=0) - mb.mean(axis=0)) < 4.5 * se + 1e-4)
    sds_ok = np.all(np.abs(sa.mean(axis=0) / sb.mean(axis=0) - 1.0) < 0.25)
    return bool(means_ok and sds_ok)


@pytest.mark.parametrize("kernel", ["delayed", "fast"])
def test_one_scan_posterior_matches_the_standard_sampler_in_clutter(one_scan, kernel):
    problem, prev = one_scan
    ref = _chains(problem, prev, "standard")
    assert _same_posterior(_chains(problem, prev, kernel), ref)
    # Negative control: the same check notices a posterior moved by 0.1 (about 2.5 sds).
    assert not _same_posterior(_chains(problem, prev, kernel, zshift=0.1), ref)


@pytest.mark.parametrize(("method", "options"), [FAST, DELAYED])
@pytest.mark.parametrize("sizes", [[0, 0, 0], [1, 0, 2], [2, 1, 1]])
def test_tiny_and_empty_scans_run(method, options, sizes):
    rng = np.random.default_rng(0)
    scans = [rng.normal(0.0, 1.0, (m, 2)) for m in sizes]
    r = smcmc.track(
        scans=scans, model=smcmc.TrackingModel(), prior_mean=np.zeros(4), prior_cov=np.eye(4),
        method=method, seed=0, n_iter=100, n_burn=20, **options,
    )
    assert np.all(np.isfinite(r.estimates))
    s = r.diagnostics.get("sample_sizes")
    if s is not None:
        for k, m in enumerate(sizes):
            assert np.all((s[k] >= 0) & (s[k] <= m))


@pytest.mark.parametrize(
    ("method", "name", "value"),
    [
        ("subsampled", "variant", "quick"),
        ("subsampled", "first_batch", 0),
        ("subsampled", "strata", 1),
        ("subsampled", "guard", 1.5),
        ("delayed", "guard", -0.1),
        ("subsampled", "bound", "taylor"),  # an option of variant="paper" only
        ("subsampled", "cache", False),  # the paper's only: the fast variant always caches
        ("delayed", "delta", 0.1),  # exact: no error probability to set
    ],
)
def test_bad_options_name_the_parameter(method, name, value):
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=1), seed=0)
    with pytest.raises(ValueError, match=name):
        smcmc.track(sc, method=method, n_iter=10, n_burn=2, **{name: value})


def test_paper_variant_refuses_the_fast_options():
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=1), seed=0)
    with pytest.raises(ValueError, match=r"strata.*variant='paper'"):
        smcmc.track(sc, method="subsampled", variant="paper", strata=True)


@pytest.mark.parametrize(
    ("method", "name", "value"),
    [("subsampled", "order", 1), ("delayed", "newton", 0), ("subsampled", "kappa", 0.0),
     ("delayed", "rho", 2.0), ("subsampled", "settle", True), ("subsampled", "delayed", False)],
)
def test_retired_options_are_refused_with_the_reason(method, name, value):
    """The options of the one-target screened kernel (0.1) are refused by name, with why they
    went, default values included: they would be ignored."""
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=1), seed=0)
    with pytest.raises(ValueError, match=rf"^option {name} was retired in 0\.2\.0: "):
        smcmc.track(sc, method=method, n_iter=10, n_burn=2, **{name: value})


def _two_clusters(separation: float = 5.0, n_each: int = 40, seed: int = 3):
    """One scan with two equal target-like clusters either side of the predicted mean."""
    rng = np.random.default_rng(seed)
    half = separation / 2.0
    pts = np.vstack([
        rng.normal([-half, 0.0], 1.0, (n_each, 2)),
        rng.normal([half, 0.0], 1.0, (n_each, 2)),
        rng.uniform(-20.0, 20.0, (200, 2)),
    ])
    model = smcmc.TrackingModel(
        smcmc.ConstantVelocity(dt=1.0, sigma_x=0.5),
        smcmc.PoissonClutterLikelihood(
            lambda_target=float(n_each), lambda_clutter=200.0, clutter_area=1600.0
        ),
    )
    return dict(scans=[pts], model=model, prior_mean=np.zeros(4),
                prior_cov=np.diag([9.0, 9.0, 1e-4, 1e-4]))


@pytest.mark.parametrize(("method", "options"), [FAST, DELAYED])
def test_guard_keeps_both_modes_of_a_bimodal_scan(method, options):
    data = _two_clusters()
    ref = smcmc.track(**data, method="standard", seed=0, n_iter=4000, n_burn=500)
    on = smcmc.track(**data, method=method, seed=0, n_iter=4000, n_burn=500, **options)
    off = smcmc.track(**data, method=method, seed=0, n_iter=4000, n_burn=500, guard=0.0,
                      **options)
    right = [float(np.mean(r.particles[0][:, 0] > 0.0)) for r in (ref, on, off)]
    assert on.diagnostics["guard"]["bimodal"] == 1
    assert off.diagnostics["guard"] == {
        "bimodal": 0, "few_target_points": 0, "second_stage_acceptance": 0, "target_scans": 1,
    }
    # The standard chain crosses between the modes through its joint draws and puts 0.80 of
    # its samples on the right (the draw of the points favours that side), the guarded one 0.89:
    # 0.2 of slack covers the error of chains that cross only a few dozen times.
    assert abs(right[1] - right[0]) < 0.2
    # Negative control: with the guard off, the screen's quadratic around one mode never lets
    # the chain into the other.
    assert min(right[2], 1.0 - right[2]) < 0.02


def test_guard_switches_the_screen_off_for_few_target_points():
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=3, lambda_target=4.0), seed=5)
    r = smcmc.track(sc, method="subsampled", seed=0)
    g = r.diagnostics["guard"]
    assert g["few_target_points"] + g["bimodal"] == 3
    # Exact MH from then on: no subsampled decision.
    assert r.diagnostics["subsampled_fraction"] == 0.0
    paper = smcmc.simulate(smcmc.ScenarioConfig(n_steps=3), seed=5)
    g = smcmc.track(paper, method="subsampled", seed=0).diagnostics["guard"]
    assert g["bimodal"] + g["few_target_points"] + g["second_stage_acceptance"] == 0


def test_start_at_draws_the_velocity_given_the_position():
    from smcmc.filters import _motion_matrices
    from smcmc.kernels.chain.moves import start_at

    model = smcmc.TrackingModel(smcmc.ConstantVelocity(dt=1.0, sigma_x=1.0))
    motion = _motion_matrices(model, 1.0)
    a, chol_q = motion.a, motion.chol_q
    prev = np.array([[[0.0, 0.0, 1.0, -1.0]]])
    e = np.array([1.5, -0.2])
    rng = np.random.default_rng(0)
    xp, x = np.empty((1, 4)), np.empty((1, 4))
    draws = np.empty((20000, 4))
    for i in range(draws.shape[0]):
        start_at(prev, motion, e[None, :], rng, xp, x)
        draws[i] = x[0]
    q = chol_q @ chol_q.T
    m = a @ prev[0, 0]
    gain = q[2:, :2] @ np.linalg.inv(q[:2, :2])
    mean = m[2:] + gain @ (e - m[:2])
    cov = q[2:, 2:] - gain @ q[:2, 2:]
    assert np.all(draws[:, :2] == e)
    # 20000 independent draws: the sample mean's se is sqrt(var / 20000) < 0.006 here.
    assert np.allclose(draws[:, 2:].mean(axis=0), mean, atol=5 * np.sqrt(cov.diagonal() / 2e4))
    # A sample variance from n draws has a relative sd of sqrt(2 / n) = 1 %.
    assert np.allclose(np.cov(draws[:, 2:], rowvar=False), cov, rtol=0.05, atol=0.01)


def test_moves_are_rows_and_a_refinement_moves_only_its_block():
    """Two target blocks through standard_scan (the likelihood sees block 0): a move list that
    refines block 1 only never changes block 0, and the counters have one column per row."""
    from smcmc.kernels.chain.moves import ALL_BLOCKS, MOVE_JOINT, MOVE_REFINE, Chain, default_moves
    from smcmc.kernels.scans.paper import standard_scan
    from smcmc.tracking.problem import _motion_matrices

    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=1), seed=3)
    motion = _motion_matrices(sc.model, 1.0)
    z = np.asarray(sc.scans[0])
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    prev = np.tile(sc.prior_mean, (50, 2, 1)) + np.random.default_rng(0).normal(0, 0.1, (50, 2, 4))
    rec = sc.model.measurement.kernel_record
    assert np.array_equal(
        default_moves(2), [[MOVE_JOINT, ALL_BLOCKS], [MOVE_REFINE, 0], [MOVE_REFINE, 1]]
    )
    chain = Chain(200, 0, 0.1 * np.eye(4), np.array([[MOVE_REFINE, 1]]))
    out = standard_scan(prev, zx, zy, motion, chain, rec, np.random.default_rng(1))
    assert out.kept.shape == (200, 2, 4) and out.accepted.shape == (1,)
    assert np.all(out.kept[:, 0] == out.kept[0, 0])  # block 0 stays where the start put it
    assert len(np.unique(out.kept[:, 1, 0])) > 10  # block 1 moves (prior only: most accepted)
    full = standard_scan(
        prev, zx, zy, motion, chain._replace(moves=default_moves(2)), rec,
        np.random.default_rng(1),
    )
    assert full.accepted.shape == (3,)

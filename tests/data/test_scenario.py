"""Scenario configuration and simulation (src/smcmc/data/scenario.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from smcmc import ScenarioConfig, simulate

# Every z-score below uses 4.5 standard deviations: P(|Z| > 4.5) = 6.8e-6 for a normal
# statistic, so even a few dozen of them fail by chance with probability < 1e-3 (union bound).
Z = 4.5


def test_defaults_are_the_papers():
    cfg = ScenarioConfig()
    assert cfg.n_steps == 20
    assert cfg.dt == 1.0
    assert cfg.sigma_x == 0.5
    assert cfg.lambda_target == 500.0
    assert cfg.lambda_clutter == 2000.0
    assert cfg.clutter_area == 4.0e4
    np.testing.assert_array_equal(cfg.meas_cov, np.eye(2))
    assert cfg.clutter_bounds == (-100.0, 100.0, -100.0, 100.0)
    m = cfg.model
    assert m.motion.dt == 1.0 and m.motion.sigma_x == 0.5
    assert m.measurement.lambda_target == 500.0
    assert m.measurement.lambda_clutter == 2000.0
    assert m.measurement.clutter_area == 4.0e4
    np.testing.assert_array_equal(cfg.prior_mean, cfg.initial_state)


def test_simulate_shapes():
    cfg = ScenarioConfig(n_steps=7, lambda_target=30.0, lambda_clutter=70.0)
    s = simulate(cfg, seed=3)
    assert s.truth.shape == (7, 4)
    assert isinstance(s.scans, tuple) and len(s.scans) == 7 == s.n_steps
    for k, scan in enumerate(s.scans):
        assert scan.ndim == 2 and scan.shape[1] == 2 and scan.dtype == np.float64
        assert scan.shape[0] == s.n_points[k]
        assert not scan.flags.writeable
    assert s.prior_mean.shape == (4,)
    assert s.prior_cov.shape == (4, 4)
    assert s.n_target.shape == (7,)
    assert np.all(s.n_target <= s.n_points)
    assert s.config == cfg
    assert s.times is None


def _many_scans(seeds=range(10), **changes):
    """200 scans from 10 seeds of a 20-scan scenario with lambda_X = 50, lambda_C = 200."""
    cfg = ScenarioConfig(lambda_target=50.0, lambda_clutter=200.0, **changes)
    return [simulate(cfg, seed=s) for s in seeds]


def test_point_counts_are_poisson():
    runs = _many_scans()
    m = np.concatenate([s.n_points for s in runs]).astype(float)
    m_x = np.concatenate([s.n_target for s in runs]).astype(float)
    m_c = m - m_x
    n = m.size  # 200 independent scans
    for counts, lam in ((m, 250.0), (m_x, 50.0), (m_c, 200.0)):
        # Mean of n Poisson(lam) counts has sd sqrt(lam / n).
        assert abs(counts.mean() - lam) < Z * math.sqrt(lam / n)
        # Sample variance of Poisson counts: Var(s^2) = lam/n + 2 lam^2/(n-1).
        sd_var = math.sqrt(lam / n + 2 * lam**2 / (n - 1))
        assert abs(counts.var(ddof=1) - lam) < Z * sd_var


def test_target_points_are_gaussian_around_truth():
    """Without clutter every point is a target point: residuals z - Hx_k ~ N(0, Sigma)."""
    sigma = np.array([[2.0, 0.6], [0.6, 0.5]])
    cfg = ScenarioConfig(lambda_target=2000.0, lambda_clutter=0.0, meas_cov=sigma)
    s = simulate(cfg, seed=5)
    np.testing.assert_array_equal(s.n_target, s.n_points)
    res = np.concatenate([scan - s.truth[k, :2] for k, scan in enumerate(s.scans)])
    n = res.shape[0]  # about 40000 points
    # Per scan: the point mean is within Z sd of the true position (40 z-scores).
    for k, scan in enumerate(s.scans):
        se = np.sqrt(np.diag(sigma) / scan.shape[0])
        assert np.all(np.abs(scan.mean(axis=0) - s.truth[k, :2]) < Z * se)
    # Pooled covariance: Var(S_ij) = (Sigma_ii Sigma_jj + Sigma_ij^2) / n for Gaussian data.
    cov = np.cov(res, rowvar=False)
    sd_cov = np.sqrt((np.outer(np.diag(sigma), np.diag(sigma)) + sigma**2) / n)
    assert np.all(np.abs(cov - sigma) < Z * sd_cov)


def test_clutter_is_uniform_inside_the_region():
    """With lambda_X = 1e-9 (P(any target point in 80 scans) ~ 1e-7) every point is clutter."""
    center = (50.0, -20.0)
    cfg = ScenarioConfig(lambda_target=1e-9, lambda_clutter=500.0, clutter_center=center)
    x0, x1, y0, y1 = cfg.clutter_bounds
    assert (x0, x1, y0, y1) == (-50.0, 150.0, -120.0, 80.0)
    pts = []
    for seed in range(4):
        s = simulate(cfg, seed=seed)
        assert np.all(s.n_target == 0)
        pts.extend(s.scans)
    z = np.concatenate(pts)
    assert np.all((z[:, 0] >= x0) & (z[:, 0] <= x1) & (z[:, 1] >= y0) & (z[:, 1] <= y1))
    n, width = z.shape[0], 200.0
    # Uniform on an interval of width w: mean sd w / sqrt(12 n), variance w^2 / 12 with sd
    # w^2 sqrt(1/180 n) (fourth central moment w^4 / 80).
    assert np.all(np.abs(z.mean(axis=0) - center) < Z * width / math.sqrt(12 * n))
    assert np.all(np.abs(z.var(axis=0) - width**2 / 12) < Z * width**2 * math.sqrt(1 / (180 * n)))


def test_paper_scans_lie_inside_the_region():
    cfg = ScenarioConfig()
    x0, x1, y0, y1 = cfg.clutter_bounds
    s = simulate(cfg, seed=1)
    z = np.concatenate(s.scans)
    # Target points lie within 5 sigma of a truth that is 5 sigma inside the region except
    # with probability ~ 1e4 * 6e-7; clutter points always lie inside.
    assert np.all((z[:, 0] >= x0) & (z[:, 0] <= x1) & (z[:, 1] >= y0) & (z[:, 1] <= y1))


@pytest.mark.parametrize("seed", range(8))
def test_truth_stays_inside_the_shrunk_region(seed):
    cfg = ScenarioConfig(n_steps=40, sigma_x=1.0, meas_cov=np.diag([9.0, 1.0]))
    s = simulate(cfg, seed=seed)
    margin = 5.0 * 3.0  # 5 sd of the largest measurement standard deviation
    x0, x1, y0, y1 = cfg.clutter_bounds
    pos = s.truth[:, :2]
    assert np.all((pos[:, 0] > x0 + margin) & (pos[:, 0] < x1 - margin))
    assert np.all((pos[:, 1] > y0 + margin) & (pos[:, 1] < y1 - margin))


def test_truth_follows_the_motion_model():
    """One-step residuals x_k - A x_{k-1} of the truth have covariance Q (pooled over seeds)."""
    cfg = ScenarioConfig(n_steps=20, lambda_target=1.0, lambda_clutter=1.0)
    a = cfg.model.motion.transition_matrix()
    q = cfg.model.motion.noise_covariance()
    res = []
    for seed in range(40):
        t = simulate(cfg, seed=seed).truth
        prev = np.vstack([cfg.initial_state, t[:-1]])
        res.append(t - prev @ a.T)
    res = np.concatenate(res)  # 800 residuals (the region rejection is essentially never hit)
    n = res.shape[0]
    np.testing.assert_array_less(np.abs(res.mean(axis=0)), Z * np.sqrt(np.diag(q) / n))
    cov = np.cov(res, rowvar=False)
    sd_cov = np.sqrt((np.outer(np.diag(q), np.diag(q)) + q**2) / n)
    assert np.all(np.abs(cov - q) < Z * sd_cov)


def test_truth_rejection_gives_up_with_a_named_error():
    # A 1 x 1 region cannot hold a trajectory 5 sd inside it: refused before any attempt, naming
    # the measurement covariance and the area.
    with pytest.raises(ValueError, match=r"meas_cov.*clutter_area"):
        simulate(ScenarioConfig(clutter_area=1.0, initial_state=[0.0, 0.0, 0.0, 0.0]), seed=0)
    # Process noise that carries every trajectory out of the region: every attempt is rejected.
    with pytest.raises(ValueError, match=r"initial_state.*sigma_x 100"):
        simulate(ScenarioConfig(sigma_x=100.0), seed=0)


def _assert_same_scenario(a, b):
    np.testing.assert_array_equal(a.truth, b.truth)
    np.testing.assert_array_equal(a.n_target, b.n_target)
    assert len(a.scans) == len(b.scans)
    for x, y in zip(a.scans, b.scans, strict=True):
        np.testing.assert_array_equal(x, y)


def test_same_seed_same_scenario_different_seed_different():
    cfg = ScenarioConfig(n_steps=5, lambda_target=20.0, lambda_clutter=50.0)
    a = simulate(cfg, seed=42)
    simulate(cfg, seed=43)  # something else in between must not matter
    _assert_same_scenario(a, simulate(cfg, seed=42))
    _assert_same_scenario(a, simulate(cfg, seed=np.random.SeedSequence(42)))
    c = simulate(cfg, seed=43)
    assert not np.array_equal(a.truth, c.truth)
    assert a.scans[0].shape != c.scans[0].shape or not np.array_equal(a.scans[0], c.scans[0])


def test_changing_one_rate_keeps_the_truth():
    """Truth and measurements use separate seed streams: the same seed gives the same truth."""
    a = simulate(ScenarioConfig(n_steps=5, lambda_clutter=10.0), seed=9)
    b = simulate(ScenarioConfig(n_steps=5, lambda_clutter=20.0), seed=9)
    np.testing.assert_array_equal(a.truth, b.truth)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_steps", 0),
        ("n_steps", -3),
        ("n_steps", 2.5),
        ("n_steps", True),
        ("dt", 0.0),
        ("dt", math.nan),
        ("sigma_x", -1.0),
        ("lambda_target", 0.0),
        ("lambda_target", math.inf),
        ("lambda_clutter", -1.0),
        ("clutter_area", 0.0),
        ("clutter_center", (0.0, math.nan)),
        ("clutter_center", (0.0, 1.0, 2.0)),
        ("meas_cov", [[1.0, 2.0], [2.0, 1.0]]),
        ("meas_cov", [[1.0, 0.1], [0.0, 1.0]]),
        ("meas_cov", np.eye(3)),
        ("initial_state", [0.0, 0.0, 1.0]),
        ("initial_state", [0.0, 0.0, 1.0, math.inf]),
        ("prior_cov", np.diag([1.0, 1.0, 0.1, -0.1])),
        ("prior_cov", np.eye(2)),
    ],
)
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ScenarioConfig(**{field: value})
    with pytest.raises(ValueError, match=field):
        ScenarioConfig().replace(**{field: value})


def test_simulate_rejects_non_config():
    with pytest.raises(ValueError, match="config"):
        simulate({"n_steps": 3}, seed=0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="seed"):
        simulate(ScenarioConfig(n_steps=2), seed=-1)


def test_replace():
    cfg = ScenarioConfig()
    new = cfg.replace(lambda_target=10.0, meas_cov=2.0 * np.eye(2))
    assert new.lambda_target == 10.0
    np.testing.assert_array_equal(new.meas_cov, 2.0 * np.eye(2))
    assert new.model.measurement.lambda_target == 10.0
    np.testing.assert_array_equal(new.model.measurement.meas_cov, 2.0 * np.eye(2))
    assert cfg.lambda_target == 500.0  # the original is untouched
    assert new.replace(lambda_target=500.0, meas_cov=np.eye(2)) == cfg
    assert new != cfg


def test_to_dict_from_dict_round_trip():
    cfg = ScenarioConfig(
        n_steps=7,
        dt=0.5,
        lambda_clutter=0.0,
        clutter_center=(3.0, -4.0),
        meas_cov=[[2.0, 0.6], [0.6, 0.5]],
        initial_state=[1.0, 2.0, 0.5, -0.5],
    )
    d = cfg.to_dict()
    text = json.dumps(d)  # plain JSON values only
    back = ScenarioConfig.from_dict(json.loads(text))
    assert back == cfg
    np.testing.assert_array_equal(back.meas_cov, cfg.meas_cov)
    np.testing.assert_array_equal(back.prior_cov, cfg.prior_cov)
    assert back.clutter_center == (3.0, -4.0)
    assert set(d) == {
        "n_steps",
        "dt",
        "sigma_x",
        "lambda_target",
        "lambda_clutter",
        "clutter_area",
        "clutter_center",
        "meas_cov",
        "initial_state",
        "prior_cov",
    }
    # A simulated scenario from the restored config is the same scenario.
    _assert_same_scenario(simulate(cfg, seed=2), simulate(back, seed=2))


def test_from_dict_rejects_unknown_keys():
    d = ScenarioConfig().to_dict()
    d["lambda_targets"] = 3.0
    d["zeta"] = 1
    with pytest.raises(ValueError, match="lambda_targets") as info:
        ScenarioConfig.from_dict(d)
    assert "zeta" in str(info.value)


def test_from_dict_validates_values():
    with pytest.raises(ValueError, match="sigma_x"):
        ScenarioConfig.from_dict({"sigma_x": -2.0})


# --- a clutter cluster near the track ----------------------------------------------------------

#: SHA-256 of the scans, truth and target counts of two scenarios, recorded with the simulator
#: as it was before the cluster existed: switching the cluster off must give these bit for bit.
FINGERPRINTS = {
    (4, 30.0, 120.0, 3): "17750540da090691dad8cf41864ade61769a8ab47a4119e3ae8d34f5722486e3",
    (3, 500.0, 2000.0, 11): "967df5e8c5bebf7837e39aef7e4f087b9b32850fc19983e432b072245b020403",
}


def _fingerprint(s) -> str:
    import hashlib

    h = hashlib.sha256()
    for scan in s.scans:
        h.update(np.ascontiguousarray(scan).tobytes())
    h.update(s.truth.tobytes())
    h.update(s.n_target.tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("key", sorted(FINGERPRINTS))
def test_cluster_off_draws_the_same_numbers_as_before(key):
    n_steps, lam_x, lam_c, seed = key
    cfg = ScenarioConfig(n_steps=n_steps, lambda_target=lam_x, lambda_clutter=lam_c)
    assert _fingerprint(simulate(cfg, seed=seed)) == FINGERPRINTS[key]
    # The other cluster fields do nothing while the rate is 0.
    off = cfg.replace(cluster_rate=0.0, cluster_offset=9.0, cluster_sd=2.0, cluster_angle=1.0)
    assert _fingerprint(simulate(off, seed=seed)) == FINGERPRINTS[key]


def _sorted_rows(a: np.ndarray) -> np.ndarray:
    return a[np.lexsort((a[:, 1], a[:, 0]))]


def test_cluster_only_adds_points():
    """Its own seed streams: the truth and every target and clutter point stay the same."""
    cfg = ScenarioConfig(n_steps=4, lambda_target=30.0, lambda_clutter=60.0)
    off = simulate(cfg, seed=5)
    on = simulate(cfg.replace(cluster_rate=40.0), seed=5)
    np.testing.assert_array_equal(on.truth, off.truth)
    np.testing.assert_array_equal(on.n_target, off.n_target)
    for a, b in zip(off.scans, on.scans, strict=True):
        assert b.shape[0] > a.shape[0]
        rows_b = {tuple(r) for r in b}
        assert all(tuple(r) in rows_b for r in a)


def test_cluster_points_lie_where_the_config_puts_them():
    """No uniform clutter and a tight blob 8 Mahalanobis units away, so every non-target point
    is a cluster point, and it is told apart from the target's by its distance to the centre
    (a target point would need a 6-sd excursion, probability ~1e-9)."""
    sigma = np.array([[2.0, 0.6], [0.6, 0.5]])
    rate, offset, sd, angle = 300.0, 8.0, 0.3, math.pi / 3
    cfg = ScenarioConfig(
        n_steps=10, lambda_target=20.0, lambda_clutter=0.0, meas_cov=sigma, cluster_rate=rate,
        cluster_offset=offset, cluster_sd=sd, cluster_angle=angle,
    )
    s = simulate(cfg, seed=21)
    chol = np.linalg.cholesky(sigma)
    shift = offset * chol @ np.array([math.cos(angle), math.sin(angle)])
    white = []
    for k, scan in enumerate(s.scans):
        # Whitened coordinates: a cluster point is N(0, I) there.
        w = np.linalg.solve(chol, (scan - s.truth[k, :2] - shift).T).T / sd
        near = np.sum(w**2, axis=1) < 100.0  # 10 sds: every cluster point, no target point
        assert near.sum() == s.n_points[k] - s.n_target[k]
        white.append(w[near])
    w = np.concatenate(white)
    n = w.shape[0]
    # Poisson count over 10 scans: mean 10 rate, sd sqrt(10 rate).
    assert abs(n - 10 * rate) <= Z * math.sqrt(10 * rate)
    # Standard normal points: the mean has sd 1/sqrt(n), a sample variance sqrt(2/n).
    np.testing.assert_allclose(w.mean(axis=0), 0.0, atol=Z / math.sqrt(n))
    np.testing.assert_allclose(np.cov(w.T), np.eye(2), atol=Z * math.sqrt(2.0 / n))


def test_drawn_cluster_direction_is_fixed_per_scenario():
    cfg = ScenarioConfig(n_steps=6, lambda_target=5.0, lambda_clutter=0.0, cluster_rate=400.0)
    directions = []
    for seed in (1, 2):
        s = simulate(cfg, seed=seed)
        means = []
        for k, scan in enumerate(s.scans):
            rel = scan - s.truth[k, :2]
            far = np.linalg.norm(rel, axis=1) > 1.5  # the blob is at distance 3 +- 1 (sd)
            means.append(rel[far].mean(axis=0))
        means = np.array(means)
        # The blob follows the target: the same offset at every scan. The mean of ~400 unit-sd
        # points has sd 0.05 per coordinate; the cut at 1.5 (blob points it drops, ~1.5 target
        # points a scan it keeps) moves it by less than 0.05; 0.3 is Z sds of a difference
        # of two means plus that.
        np.testing.assert_allclose(means, np.broadcast_to(means.mean(axis=0), means.shape),
                                   atol=0.3)
        assert np.linalg.norm(means.mean(axis=0)) == pytest.approx(3.0, abs=0.3)
        directions.append(means.mean(axis=0))
        assert _fingerprint(simulate(cfg, seed=seed)) == _fingerprint(s)
    assert np.linalg.norm(directions[0] - directions[1]) > 0.5  # another seed, another angle


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("cluster_rate", -1.0),
        ("cluster_rate", math.nan),
        ("cluster_rate", "many"),
        ("cluster_offset", -0.5),
        ("cluster_offset", math.inf),
        ("cluster_sd", 0.0),
        ("cluster_sd", -1.0),
        ("cluster_angle", math.inf),
        ("cluster_angle", [0.0, 1.0]),
    ],
)
def test_bad_cluster_field_is_named(field, value):
    with pytest.raises(ValueError, match=field):
        ScenarioConfig(cluster_rate=1.0).replace(**{field: value})
    d = ScenarioConfig().to_dict()
    d[field] = value
    with pytest.raises(ValueError, match=field):
        ScenarioConfig.from_dict(d)


def test_cluster_fields_in_to_dict_only_when_used():
    """Left out while all hold their defaults: every dict (and study hash) of a scenario
    without a cluster is what it was before the fields existed."""
    assert not any(k.startswith("cluster") for k in ScenarioConfig().to_dict())
    cfg = ScenarioConfig(cluster_rate=50.0, cluster_angle=0.25)
    d = json.loads(json.dumps(cfg.to_dict()))
    assert {k: d[k] for k in d if k.startswith("cluster")} == {
        "cluster_rate": 50.0, "cluster_offset": 3.0, "cluster_sd": 1.0, "cluster_angle": 0.25,
    }
    back = ScenarioConfig.from_dict(d)
    assert back == cfg and back.cluster_angle == 0.25
    assert back != ScenarioConfig(cluster_rate=50.0)
    # The tracker's model does not know about the cluster.
    assert cfg.model.measurement.lambda_clutter == ScenarioConfig().lambda_clutter

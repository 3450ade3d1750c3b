"""Scenarios of several targets: configuration, simulation, presets, archives, prior tables and
the ``simulate`` command (src/smcmc/data/scenario.py, presets.py, io.py, and
src/smcmc/cli/simulate.py)."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from smcmc import ScenarioConfig, cli, load_scenario, save_scenario, simulate
from smcmc.data.io import MODEL_FIELDS, read_prior, read_truth, write_truth
from smcmc.data.presets import PAPER_SPEED, PRESETS, preset
from smcmc.models.clutter_map import ClutterMap
from smcmc.models.superposition import MultiTargetLikelihood

# z-scores use 4.5 sds: P(|Z| > 4.5) = 6.8e-6 per check (as in test_scenario.py).
Z = 4.5

TWO = [[-10.0, -10.0, 1.0, 1.0], [10.0, -10.0, -1.0, 1.0]]


def small_two(**changes) -> ScenarioConfig:
    base = dict(n_targets=2, initial_states=TWO, n_steps=4, lambda_target=[30.0, 60.0],
                lambda_clutter=100.0)
    return ScenarioConfig(**{**base, **changes})


def digest(*arrays) -> str:
    """sha256 of shapes and bytes, the first 16 hex digits."""
    m = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        m.update(str(a.shape).encode())
        m.update(a.tobytes())
    return m.hexdigest()[:16]


# ----------------------------------------------------------------------------------------------
# One target: exactly as before


#: Digests of (truth, scans, n_target) computed with the simulator as it was before several
#: targets existed (commit 07ba826): the one-target streams must not move.
GOLDEN = {
    ("default", 0): ("610ad452e36b1272", "ae7a1505591cbb1c", "ac552e1bbcf73855"),
    ("small", 7): ("e42161e924b20298", "dc92f88d9ba80afe", "e4e9e1381eae6c79"),
    ("cluster", 1): ("4e8a4c378fffcf93", "9777244dca394443", "0cca6084b61796ee"),
}
GOLDEN_CONFIGS = {
    "default": {},
    "small": dict(n_steps=6, lambda_target=40.0, lambda_clutter=160.0),
    "cluster": dict(n_steps=5, cluster_rate=30.0),
}
OLD_DEFAULT_DICT = (
    '{"n_steps": 20, "dt": 1.0, "sigma_x": 0.5, "lambda_target": 500.0, "lambda_clutter": '
    '2000.0, "clutter_area": 40000.0, "clutter_center": [0.0, 0.0], "meas_cov": [[1.0, 0.0], '
    '[0.0, 1.0]], "initial_state": [-10.0, -10.0, 1.0, 1.0], "prior_cov": [[1.0, 0.0, 0.0, '
    '0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.1]]}'
)


@pytest.mark.parametrize("name, seed", sorted(GOLDEN))
def test_one_target_is_bit_for_bit_what_it_was(name, seed):
    for cfg in (
        ScenarioConfig(**GOLDEN_CONFIGS[name]),
        ScenarioConfig(n_targets=1, **GOLDEN_CONFIGS[name]),
        ScenarioConfig(n_targets=1, truth_noise=True, **GOLDEN_CONFIGS[name]),
    ):
        s = simulate(cfg, seed)
        assert (digest(s.truth), digest(*s.scans), digest(s.n_target)) == GOLDEN[name, seed]


def test_default_and_explicit_one_target_are_identical():
    a = simulate(ScenarioConfig(), seed=3)
    b = simulate(ScenarioConfig(n_targets=1), seed=3)
    for x, y in [(a.truth, b.truth), (a.n_target, b.n_target), (a.prior_mean, b.prior_mean),
                 (a.prior_cov, b.prior_cov), *zip(a.scans, b.scans, strict=True)]:
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    assert a.truth.shape == (20, 4) and a.n_target.shape == (20,) and a.prior_mean.shape == (4,)
    assert a.config.to_dict() == b.config.to_dict()
    assert json.dumps(ScenarioConfig(n_targets=1).to_dict()) == OLD_DEFAULT_DICT
    assert type(b.model.measurement).__name__ == "PoissonClutterLikelihood"
    # A (1, 4) initial_states is the one target's initial_state.
    c = ScenarioConfig(initial_states=[[-10.0, -10.0, 1.0, 1.0]])
    assert json.dumps(c.to_dict()) == OLD_DEFAULT_DICT


def test_one_target_archive_keeps_its_format(tmp_path):
    path = tmp_path / "one.npz"
    save_scenario(path, simulate(ScenarioConfig(n_steps=2, lambda_target=5.0), seed=1))
    with np.load(path) as f:
        assert sorted(f.files) == sorted(
            ["scan", "x", "y", "n_scans", "prior_mean", "prior_cov", "model", "truth",
             "n_target", "config"]
        )
        assert tuple(json.loads(str(f["model"]))) == MODEL_FIELDS
        record = json.loads(str(f["config"]))
        assert f["truth"].shape == (2, 4) and f["prior_mean"].shape == (4,)
    assert not {"n_targets", "initial_states", "truth_noise"} & set(record)


def test_nominal_truth_of_one_target():
    cfg = ScenarioConfig(n_steps=5, lambda_target=5.0, lambda_clutter=5.0, truth_noise=False)
    s = simulate(cfg, seed=0)
    k = np.arange(1, 6)[:, None]
    np.testing.assert_allclose(s.truth[:, :2], [-10.0, -10.0] + k * [1.0, 1.0], rtol=0, atol=1e-12)
    assert cfg.to_dict()["truth_noise"] is False
    assert ScenarioConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="initial_state: the nominal trajectory"):
        simulate(cfg.replace(initial_state=[90.0, 0.0, 5.0, 0.0]), seed=0)


# ----------------------------------------------------------------------------------------------
# Several targets: shapes, streams, counts


def test_shapes_of_several_targets():
    cfg = ScenarioConfig(
        n_targets=3, initial_states=[*TWO, [0.0, 20.0, 0.0, -1.0]], n_steps=5,
        lambda_target=[10.0, 20.0, 30.0], lambda_clutter=50.0,
        meas_cov=[np.eye(2), 2 * np.eye(2), [[1.0, 0.3], [0.3, 0.5]]],
    )
    s = simulate(cfg, seed=2)
    assert s.truth.shape == (5, 3, 4) and not s.truth.flags.writeable
    assert s.n_target.shape == (5, 3) and s.n_target.dtype == np.int64
    assert s.prior_mean.shape == (3, 4) and s.prior_cov.shape == (3, 4, 4)
    np.testing.assert_array_equal(s.prior_mean, cfg.initial_states)
    np.testing.assert_array_equal(s.prior_cov[2], np.diag([1.0, 1.0, 0.1, 0.1]))
    assert len(s.scans) == 5 and all(x.shape[1] == 2 and not x.flags.writeable for x in s.scans)
    assert np.all(s.n_target.sum(axis=1) <= s.n_points)
    meas = s.model.measurement
    assert isinstance(meas, MultiTargetLikelihood) and meas.n_targets == 3
    np.testing.assert_array_equal(meas.lambda_targets, [10.0, 20.0, 30.0])
    np.testing.assert_array_equal(meas.meas_covs[1], 2 * np.eye(2))
    assert cfg.lambda_target.shape == (3,) and cfg.meas_cov.shape == (3, 2, 2)
    # Same seed, same scenario; the record round-trips.
    again = simulate(ScenarioConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))), seed=2)
    assert all(np.array_equal(a, b) for a, b in zip(s.scans, again.scans, strict=True))
    np.testing.assert_array_equal(s.truth, again.truth)


def test_scalars_broadcast_to_every_target():
    a = ScenarioConfig(n_targets=2, initial_states=TWO, lambda_target=7.0, meas_cov=np.eye(2))
    b = ScenarioConfig(n_targets=2, initial_states=TWO, lambda_target=[7.0, 7.0],
                       meas_cov=[np.eye(2)] * 2, prior_cov=[np.diag([1.0, 1.0, 0.1, 0.1])] * 2)
    assert a == b and a.to_dict() == b.to_dict()


def test_target_zero_and_clutter_are_the_one_target_draws():
    """The extra targets draw from streams of their own: target 0's truth and points and the
    clutter are those of the one-target scenario; only the shuffle differs."""
    one = simulate(ScenarioConfig(n_steps=4, lambda_target=30.0, lambda_clutter=100.0), seed=9)
    two = simulate(small_two(), seed=9)
    np.testing.assert_array_equal(two.truth[:, 0], one.truth)
    np.testing.assert_array_equal(two.n_target[:, 0], one.n_target)
    for a, b in zip(one.scans, two.scans, strict=True):
        assert b.shape[0] - a.shape[0] > 0
        rows = {tuple(r) for r in b}
        assert all(tuple(r) in rows for r in a)


def test_every_target_has_streams_of_its_own():
    """Two targets from the same initial state get different trajectories, and changing one
    target's rate leaves the other targets' points unchanged."""
    same = simulate(small_two(initial_states=[TWO[0], TWO[0]]), seed=5)
    assert not np.array_equal(same.truth[:, 0], same.truth[:, 1])
    far = [[-60.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [60.0, 0.0, -1.0, 0.0]]
    points = []
    for rates in ([20.0, 30.0, 40.0], [20.0, 90.0, 40.0]):
        cfg = ScenarioConfig(n_targets=3, initial_states=far, n_steps=3, lambda_target=rates,
                             lambda_clutter=0.0)
        s = simulate(cfg, seed=6)
        scan = s.scans[2]
        nearest = np.linalg.norm(scan[:, None] - s.truth[2, None, :, :2], axis=2).argmin(axis=1)
        points.append({t: sorted(map(tuple, scan[nearest == t])) for t in (0, 2)})
    assert points[0] == points[1]


def test_per_target_counts_are_poisson():
    rates = np.array([5.0, 20.0, 60.0])
    cfg = ScenarioConfig(n_targets=3, initial_states=[*TWO, [0.0, 0.0, 0.0, 1.0]], n_steps=20,
                         lambda_target=rates, lambda_clutter=40.0)
    runs = [simulate(cfg, seed=s) for s in range(10)]
    counts = np.concatenate([r.n_target for r in runs]).astype(float)  # (200, 3)
    clutter = np.concatenate([r.n_points - r.n_target.sum(axis=1) for r in runs]).astype(float)
    n = counts.shape[0]  # 200 independent scans
    for t, lam in enumerate(rates):
        # The mean of n Poisson(lam) counts has sd sqrt(lam / n).
        assert abs(counts[:, t].mean() - lam) < Z * math.sqrt(lam / n), t
    assert abs(clutter.mean() - 40.0) < Z * math.sqrt(40.0 / n)
    # Different targets' counts are independent: correlation ~ N(0, 1/n).
    r = np.corrcoef(counts[:, 1], counts[:, 2])[0, 1]
    assert abs(r) < Z / math.sqrt(n)


def test_target_points_surround_their_own_target():
    """Without clutter and with targets 80 apart (40 sds of the wider one), every point is
    nearest to the target that made it: the counts and the spreads are the targets' own."""
    states = [[-40.0, 0.0, 1.0, 0.0], [40.0, 0.0, -1.0, 0.0]]
    cfg = ScenarioConfig(n_targets=2, initial_states=states, n_steps=3,
                         lambda_target=[50.0, 80.0], lambda_clutter=0.0,
                         meas_cov=[np.eye(2), 4 * np.eye(2)])
    s = simulate(cfg, seed=4)
    for k, scan in enumerate(s.scans):
        d = np.linalg.norm(scan[:, None, :] - s.truth[k, None, :, :2], axis=2)
        np.testing.assert_array_equal(np.bincount(d.argmin(axis=1), minlength=2), s.n_target[k])
        near = d.argmin(axis=1) == 1
        # Target 1's residuals have variance 4 per axis: sample variance within 4.5 of its sd
        # (var of s^2 for normal data is 2 sigma^4 / (n - 1)).
        res = scan[near] - s.truth[k, 1, :2]
        m = res.size
        assert abs(res.var() - 4.0) < Z * 4.0 * math.sqrt(2.0 / (m - 1))


def test_several_targets_with_a_clutter_map():
    cmap = ClutterMap(np.full((4, 4), 0.01), (-50.0, 50.0, -50.0, 50.0))
    s = simulate(small_two(clutter_map=cmap, lambda_clutter=2000.0, clutter_area=4e4), seed=1)
    assert s.model.measurement.clutter_map == cmap
    assert all(np.all(np.abs(x) <= 50.0) for x in s.scans)
    assert s.n_target.shape == (4, 2)


# ----------------------------------------------------------------------------------------------
# Bad inputs are named


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(n_targets=0), "n_targets"),
        (dict(n_targets=2.5), "n_targets"),
        (dict(n_targets=True), "n_targets"),
        (dict(initial_states=None), "initial_states.*needs one initial state"),
        (dict(initial_states=[[0.0, 0.0, 1.0, 1.0]]), r"initial_states must have shape \(2, 4\)"),
        (dict(initial_states=np.zeros((2, 3))), "initial_states"),
        (dict(initial_states=[[np.nan, 0, 0, 0], [0, 0, 0, 0]]), "initial_states"),
        (dict(lambda_target=[1.0, 2.0, 3.0]), r"lambda_target .*shape \(2,\)"),
        (dict(lambda_target=[1.0, -2.0]), r"lambda_target\[1\] must be > 0"),
        (dict(lambda_target=["a", 1.0]), "lambda_target must be numeric"),
        (dict(meas_cov=np.zeros((3, 2, 2))), "meas_cov"),
        (dict(meas_cov=[np.eye(2), -np.eye(2)]), r"meas_cov\[1\] must be positive definite"),
        (dict(prior_cov=np.eye(3)), "prior_cov"),
        (dict(prior_cov=[np.eye(4), np.diag([1.0, 1.0, -0.1, 0.1])]),
         r"prior_cov\[1\] must be positive definite"),
        (dict(prior_cov=np.diag([1.0, 0.0, 1.0, 1.0])), r"prior_cov\[0\] must be positive"),
        (dict(cluster_rate=5.0), "cluster_rate.*n_targets = 1"),
        (dict(initial_state=[0.0, 0.0, 1.0, 1.0]), "initial_state: applies only"),
        (dict(truth_noise="no"), "truth_noise"),
        (dict(lambda_clutter=-1.0), "lambda_clutter"),
    ],
)
def test_bad_inputs_are_named(changes, match):
    with pytest.raises(ValueError, match=match):
        small_two(**changes)


def test_one_target_refuses_other_initial_states():
    with pytest.raises(ValueError, match="initial_states"):
        ScenarioConfig(initial_states=TWO)
    with pytest.raises(ValueError, match="initial_states"):
        ScenarioConfig(initial_state=[1.0, 2.0, 0.0, 0.0], initial_states=[[0.0, 0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="prior_cov must be positive definite"):
        ScenarioConfig(prior_cov=-np.eye(4))


def test_nominal_truth_leaving_the_region_names_the_target():
    cfg = small_two(initial_states=[TWO[0], [90.0, 0.0, 3.0, 0.0]], truth_noise=False)
    with pytest.raises(ValueError, match=r"initial_states\[1\]: the nominal trajectory"):
        simulate(cfg, seed=0)


# ----------------------------------------------------------------------------------------------
# Presets do what their names say


def test_presets_are_listed_with_a_line_each():
    assert set(PRESETS) == {"crossing", "parallel", "swarm"}
    assert all(isinstance(d, str) and "\n" not in d and d for d in PRESETS.values())


def test_presets_take_the_papers_defaults():
    for name in PRESETS:
        cfg = preset(name)
        k = cfg.n_targets
        np.testing.assert_array_equal(cfg.lambda_target, np.full(k, 500.0))
        assert cfg.lambda_clutter == 2000.0 and cfg.clutter_bounds == (-100.0, 100.0, -100.0, 100.0)
        np.testing.assert_array_equal(cfg.meas_cov, np.broadcast_to(np.eye(2), (k, 2, 2)))
        np.testing.assert_array_equal(cfg.prior_cov[-1], np.diag([1.0, 1.0, 0.1, 0.1]))
        np.testing.assert_array_equal(cfg.prior_mean, cfg.initial_states)
        assert cfg.n_steps == 20 and cfg.sigma_x == 0.5
        speeds = np.linalg.norm(cfg.initial_states[:, 2:], axis=1)
        np.testing.assert_allclose(speeds, PAPER_SPEED, rtol=1e-12)
    assert preset("crossing").n_targets == 2 and not preset("crossing").truth_noise
    assert preset("parallel").n_targets == 2 and not preset("parallel").truth_noise
    assert preset("swarm").n_targets == 10 and preset("swarm").truth_noise


def test_crossing_tracks_meet_at_the_centre_at_mid_run():
    cfg = preset("crossing", lambda_target=5.0, lambda_clutter=10.0)
    s = simulate(cfg, seed=0)
    d = np.linalg.norm(s.truth[:, 0, :2] - s.truth[:, 1, :2], axis=1)
    sigma_z = 1.0
    k_min = int(d.argmin())
    assert d[k_min] < sigma_z and abs((k_min + 1) - 10.5) <= 1.0  # scan 10 of 20
    np.testing.assert_allclose(s.truth[k_min, :, :2], 0.0, atol=1e-12)  # the centre
    assert d[0] > 10 * sigma_z and d[-1] > 10 * sigma_z
    v0, v1 = s.truth[0, 0, 2:], s.truth[0, 1, 2:]
    cos = v0 @ v1 / (np.linalg.norm(v0) * np.linalg.norm(v1))
    assert math.degrees(math.acos(cos)) == pytest.approx(60.0)
    v90 = preset("crossing", angle=90.0).initial_states[:, 2:]
    assert v90[0] @ v90[1] == pytest.approx(0.0, abs=1e-12)
    # With an odd number of scans and a moved region, still the centre at the middle scan.
    odd = simulate(preset("crossing", n_steps=7, clutter_center=(30.0, -20.0),
                          lambda_target=3.0, lambda_clutter=3.0), seed=0)
    np.testing.assert_allclose(odd.truth[3, :, :2], [[30.0, -20.0]] * 2, atol=1e-12)


@pytest.mark.parametrize(
    "params, distance",
    [
        ({}, 2.0),
        (dict(n_targets=4, separation=3.0), 3.0),
        # sigma_z is the points' sd across the motion: Sigma = 4 I gives sigma_z = 2.
        (dict(separation=1.5, meas_cov=4.0 * np.eye(2)), 3.0),
        # Heading 0 (along x): across is y, whose variance is 0.25.
        (dict(heading=0.0, meas_cov=np.diag([9.0, 0.25])), 1.0),
    ],
)
def test_parallel_targets_keep_their_separation(params, distance):
    cfg = preset("parallel", lambda_target=3.0, lambda_clutter=3.0, **params)
    s = simulate(cfg, seed=1)
    k = cfg.n_targets
    for t in range(k - 1):
        d = np.linalg.norm(s.truth[:, t + 1, :2] - s.truth[:, t, :2], axis=1)
        np.testing.assert_allclose(d, distance, rtol=1e-9)
        np.testing.assert_array_equal(s.truth[:, t, 2:], s.truth[:, t + 1, 2:])
    # Side by side: the offset is perpendicular to the common velocity.
    off = s.truth[:, 1, :2] - s.truth[:, 0, :2]
    np.testing.assert_allclose(np.einsum("ij,ij->i", off, s.truth[:, 0, 2:]), 0.0, atol=1e-9)
    np.testing.assert_allclose(s.truth[9, :, :2].mean(axis=0), 0.0, atol=1e-9)


def test_swarm_is_seeded_and_spread_out():
    a, b, c = preset("swarm"), preset("swarm"), preset("swarm", layout_seed=1)
    np.testing.assert_array_equal(a.initial_states, b.initial_states)
    assert not np.array_equal(a.initial_states, c.initial_states)
    small = preset("swarm", n_targets=12, lambda_target=2.0, lambda_clutter=5.0, n_steps=10)
    s = simulate(small, seed=0)
    assert s.truth.shape == (10, 12, 4)
    angles = np.arctan2(small.initial_states[:, 3], small.initial_states[:, 2])
    assert np.ptp(angles) > 1.0  # not one common direction
    pos = s.truth[:, :, :2]
    assert np.all(np.abs(pos) < 95.0)  # inside the region less the truth's margin
    assert np.ptp(pos[0, :, 0]) > 20.0 and np.ptp(pos[0, :, 1]) > 20.0
    # Nominal tracks also stay inside.
    nominal = simulate(preset("swarm", truth_noise=False, lambda_target=1.0, lambda_clutter=1.0),
                       seed=0)
    assert np.all(np.abs(nominal.truth[:, :, :2]) < 95.0)


@pytest.mark.parametrize(
    "name, params, match",
    [
        ("nope", {}, "preset must be one of crossing, parallel, swarm"),
        ("crossing", dict(n_targets=3), "n_targets: the crossing preset has exactly 2"),
        ("crossing", dict(angle=0.0), "angle"),
        ("crossing", dict(angle=200.0), r"angle must lie in \(0, 180\]"),
        ("parallel", dict(separation=0.0), "separation"),
        ("parallel", dict(n_targets=1), "n_targets.*at least 2"),
        ("swarm", dict(n_targets=2.5), "n_targets"),
        ("swarm", dict(n_steps=400), "swarm: a nominal track"),
        ("crossing", dict(initial_states=TWO), "initial_states: the crossing preset places"),
        ("parallel", dict(initial_state=[0, 0, 0, 0]), "initial_state: the parallel preset"),
        ("swarm", dict(colour="red"), "unknown parameter.*colour"),
        ("crossing", dict(speed=-1.0), "speed"),
        ("parallel", dict(lambda_target=[1.0, 2.0, 3.0]), "lambda_target"),
        ("crossing", dict(cluster_rate=3.0), "cluster_rate"),
    ],
)
def test_bad_preset_parameters_are_named(name, params, match):
    with pytest.raises(ValueError, match=match):
        preset(name, **params)


# ----------------------------------------------------------------------------------------------
# Archives


def test_archive_of_several_targets_round_trips(tmp_path):
    cfg = small_two(meas_cov=[np.eye(2), [[2.0, 0.5], [0.5, 1.0]]],
                    prior_cov=[np.eye(4), np.diag([2.0, 2.0, 0.2, 0.2])])
    s = simulate(cfg, seed=3)
    path = tmp_path / "two.npz"
    save_scenario(path, s)
    got = load_scenario(path)
    assert got.model == s.model
    for name in ("truth", "n_target", "prior_mean", "prior_cov"):
        a, b = getattr(got, name), getattr(s, name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    assert all(np.array_equal(a, b) for a, b in zip(got.scans, s.scans, strict=True))
    assert got.config == cfg and got.config.n_targets == 2
    with np.load(path) as f:
        record = json.loads(str(f["model"]))
    assert record["lambda_targets"] == [30.0, 60.0] and np.shape(record["meas_covs"]) == (2, 2, 2)


def _damage(src, dst, **changes):
    with np.load(src) as f:
        fields = {k: f[k] for k in f.files}
    for k, val in changes.items():
        if val is None:
            fields.pop(k)
        else:
            fields[k] = val
    np.savez(dst, **fields)


def _record(src, key):
    with np.load(src) as f:
        return json.loads(str(f[key]))


def test_damaged_archives_of_several_targets_name_the_field(tmp_path):
    good = tmp_path / "good.npz"
    s = simulate(small_two(), seed=0)
    save_scenario(good, s)
    model, config = _record(good, "model"), _record(good, "config")
    three = {**model, "lambda_targets": [1.0, 2.0, 3.0],
             "meas_covs": [np.eye(2).tolist()] * 3}
    cases = [
        (dict(prior_mean=np.zeros((3, 4))), "prior_mean must have shape.*2 targets"),
        (dict(prior_mean=np.zeros(4)), "prior_mean"),
        (dict(prior_cov=np.stack([np.eye(4), -np.eye(4)])), r"prior_cov\[1\]"),
        (dict(prior_cov=np.eye(4)), "prior_cov"),
        (dict(truth=np.zeros((4, 4))), "truth"),
        (dict(truth=np.zeros((4, 3, 4))), "truth.*2 targets"),
        (dict(n_target=np.zeros((4,), dtype=np.int64)), "n_target"),
        (dict(model=np.array(json.dumps(three))), "prior_mean.*3 targets"),
        (dict(model=np.array(json.dumps({**model, "meas_covs": [[1.0]]}))), "meas_covs"),
        (dict(model=np.array(json.dumps({**model, "lambda_targets": 5.0}))), "lambda_targets"),
        (dict(model=np.array(json.dumps({**model, "lambda_targets": [1.0, -1.0]}))),
         "lambda_targets"),
        (dict(model=np.array(json.dumps({**model, "meas_cov": 1.0}))), "unknown field.*meas_cov"),
        (dict(config=np.array(json.dumps({**config, "n_targets": 3}))), "config"),
        (dict(config=np.array(json.dumps({k: v for k, v in config.items()
                                          if k not in ("n_targets", "initial_states")}))),
         "config"),
    ]
    for i, (changes, match) in enumerate(cases):
        bad = tmp_path / f"bad{i}.npz"
        _damage(good, bad, **changes)
        with pytest.raises(ValueError, match=match) as info:
            load_scenario(bad)
        assert "\n" not in str(info.value) and str(bad) in str(info.value), i


def test_one_target_archive_with_a_config_of_two_is_refused(tmp_path):
    one = tmp_path / "one.npz"
    save_scenario(one, simulate(ScenarioConfig(n_steps=4, lambda_target=5.0), seed=0))
    bad = tmp_path / "bad.npz"
    _damage(one, bad, config=np.array(json.dumps(small_two().to_dict())))
    with pytest.raises(ValueError, match="'config' describes 2 target"):
        load_scenario(bad)


def test_save_refuses_shapes_that_disagree_with_the_model(tmp_path):
    import dataclasses

    s = simulate(small_two(), seed=0)
    bad = dataclasses.replace(s, prior_mean=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="prior_mean must have shape"):
        save_scenario(tmp_path / "x.npz", bad)
    assert not (tmp_path / "x.npz").exists()


def test_truth_table_of_several_targets(tmp_path):
    s = simulate(small_two(), seed=0)
    path = tmp_path / "t.csv"
    write_truth(path, s.truth)
    import pandas as pd

    frame = pd.read_csv(path)
    assert list(frame.columns) == ["scan", "target", "x", "y", "vx", "vy"]
    table = frame[["x", "y", "vx", "vy"]].to_numpy().reshape(4, 2, 4)
    np.testing.assert_array_equal(table, s.truth)
    np.testing.assert_array_equal(read_truth(path), s.truth)


# ----------------------------------------------------------------------------------------------
# Prior tables


def _write(path, text):
    path.write_text(text)
    return path


def test_read_prior_diagonal_and_full(tmp_path):
    diag = _write(tmp_path / "d.csv", "x,y,vx,vy,var_x,var_y,var_vx,var_vy\n"
                  "-10,-10,1,1,1,1,0.1,0.1\n10, -10, -1, 1, 2, 2, 0.2, 0.2\n")
    means, covs = read_prior(diag)
    np.testing.assert_array_equal(means, [[-10, -10, 1, 1], [10, -10, -1, 1]])
    np.testing.assert_array_equal(covs[1], np.diag([2.0, 2.0, 0.2, 0.2]))
    assert means.shape == (2, 4) and covs.shape == (2, 4, 4) and not covs.flags.writeable
    full = np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 0.1, 0], [0, 0, 0, 0.1]])
    head = "X, Y ,vx,vy," + ",".join(f"c{i}{j}" for i in range(4) for j in range(4))
    row = "1,2,3,4," + ",".join(f"{x:g}" for x in full.ravel())
    means, covs = read_prior(_write(tmp_path / "f.csv", f"{head}\n{row}\n"), n_targets=1)
    np.testing.assert_array_equal(means, [[1, 2, 3, 4]])
    np.testing.assert_array_equal(covs[0], full)


@pytest.mark.parametrize(
    "text, n_targets, match",
    [
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy\n0,0,0,0,1,1,1,1\n", 3,
         "--prior.*1 row.*K = 1 in the file, K = 3 expected"),
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy\n0,0,0,0,1,1,1,1\n0,0,0,0,1,-1,1,1\n", None,
         r"--prior.*row 2 \(target 1\).*positive definite"),
        ("0,0,0,0,1,1,1,1\n1,1,1,1,1,1,1,1\n", None, "--prior.*header line"),
        ("x,y,vx,vy\n0,0,0,0\n", None, "--prior.*missing covariance column"),
        ("x,y,vx,vy,var_x,var_y,var_vx\n0,0,0,0,1,1,1\n", None, "missing covariance.*var_vy"),
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy,c00\n0,0,0,0,1,1,1,1,1\n", None, "both"),
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy,w\n0,0,0,0,1,1,1,1,1\n", None, "unknown.*w"),
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy\n", None, "no rows"),
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy\n0,a,0,0,1,1,1,1\n", None, "column 'y'"),
        ("x,y,vx,vy,var_x,var_y,var_vx,var_vy\n0,,0,0,1,1,1,1\n", None, "column 'y'"),
        ("x,y,vx,vy," + ",".join(f"c{i}{j}" for i in range(4) for j in range(4))
         + "\n0,0,0,0," + ",".join(["1"] + ["0"] * 3 + ["0.5", "1"] + ["0"] * 10) + "\n",
         None, r"row 1 \(target 0\).*symmetric"),
    ],
)
def test_read_prior_errors(tmp_path, text, n_targets, match):
    path = _write(tmp_path / "p.csv", text)
    with pytest.raises(ValueError, match=match):
        read_prior(path, n_targets=n_targets)


def test_read_prior_file_errors(tmp_path):
    with pytest.raises(ValueError, match=r"--prior.*does not exist"):
        read_prior(tmp_path / "none.csv")
    with pytest.raises(ValueError, match=r"--prior.*csv"):
        read_prior(tmp_path / "p.parquet")


# ----------------------------------------------------------------------------------------------
# smcmc simulate


def run(argv):
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)


def test_simulate_presets_write_their_archives(tmp_path, capsys):
    small = ["--n-steps", "3", "--lambda-target", "5", "--lambda-clutter", "20"]
    out = tmp_path / "c.npz"
    assert run(["simulate", "--out", str(out), "--preset", "crossing", "--angle", "90",
                *small, "--seed", "4"]) == 0
    assert "2 targets" in capsys.readouterr().out
    s = load_scenario(out)
    assert s.config == preset("crossing", angle=90.0, n_steps=3, lambda_target=5.0,
                              lambda_clutter=20.0)
    np.testing.assert_array_equal(s.truth, simulate(s.config, seed=4).truth)
    out = tmp_path / "p.npz"
    truth = tmp_path / "t.csv"
    assert run(["simulate", "--out", str(out), "--truth-out", str(truth), "--preset",
                "parallel", "--targets", "3", "--separation", "4", *small]) == 0
    s = load_scenario(out)
    assert s.truth.shape == (3, 3, 4)
    d = np.linalg.norm(s.truth[:, 1, :2] - s.truth[:, 0, :2], axis=1)
    np.testing.assert_allclose(d, 4.0)
    assert "target" in truth.read_text().splitlines()[0]
    out = tmp_path / "s.npz"
    assert run(["simulate", "--out", str(out), "--preset", "swarm", "--targets", "4",
                *small, "--seed", "2"]) == 0
    assert load_scenario(out).config == preset("swarm", n_targets=4, layout_seed=2, n_steps=3,
                                               lambda_target=5.0, lambda_clutter=20.0)
    # One target, as before.
    out = tmp_path / "one.npz"
    assert run(["simulate", "--out", str(out), "--targets", "1", *small]) == 0
    assert load_scenario(out).config == ScenarioConfig(n_steps=3, lambda_target=5,
                                                       lambda_clutter=20)


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--targets", "3"], ("--targets 3", "--preset")),
        (["--targets", "0"], ("--targets", "positive")),
        (["--targets", "2.5"], ("--targets",)),
        (["--preset", "crossing", "--targets", "3"], ("--targets", "exactly 2")),
        (["--preset", "crossing", "--angle", "0"], ("--angle",)),
        (["--preset", "crossing", "--angle", "181"], ("--angle",)),
        (["--preset", "parallel", "--separation", "-1"], ("--separation",)),
        (["--preset", "parallel", "--targets", "1"], ("--targets", "at least 2")),
        (["--separation", "2"], ("--separation", "parallel")),
        (["--preset", "parallel", "--angle", "30"], ("--angle", "crossing")),
        (["--preset", "swarm", "--initial-state", "0,0,1,1"], ("--initial-state",)),
        (["--preset", "swarm", "--n-steps", "500"], ("swarm", "n_steps")),
        (["--preset", "parallel", "--lambda-target", "-1"], ("lambda_target",)),
        (["--preset", "diamond"], ("--preset",)),
    ],
)
def test_simulate_bad_target_options(tmp_path, capsys, args, fragments):
    out = tmp_path / "x.npz"
    code = run(["simulate", "--out", str(out), *args])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smcmc: error: "), captured.err
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert not out.exists()

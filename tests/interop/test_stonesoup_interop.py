"""smcmc.interop.stonesoup against the real Stone Soup: conversions, simulator, tracker, example."""

from __future__ import annotations

import datetime
import importlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stonesoup")

from stonesoup.models.measurement.linear import LinearGaussian
from stonesoup.models.transition.linear import (
    CombinedLinearGaussianTransitionModel,
    ConstantAcceleration,
    ConstantVelocity,
)
from stonesoup.types.detection import Clutter, Detection, TrueDetection
from stonesoup.types.groundtruth import GroundTruthPath, GroundTruthState
from stonesoup.types.prediction import ParticleStatePrediction
from stonesoup.types.state import GaussianState
from stonesoup.types.update import ParticleStateUpdate

import smcmc
from smcmc.interop import stonesoup as sm

ROOT = Path(__file__).resolve().parents[2]
START = sm.DEFAULT_START
SIGMA = np.array([[2.0, 0.6], [0.6, 0.5]])


def _scans(rng, sizes=(30, 0, 7, 12)):
    return [rng.normal(size=(m, 2)) * 20.0 for m in sizes]


# --- the import guard -------------------------------------------------------------------------


def test_import_without_stonesoup_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "stonesoup", None)  # import stonesoup -> ImportError
    package = importlib.import_module("smcmc.interop")
    for name in [m for m in sys.modules if m.startswith("smcmc.interop.")]:
        monkeypatch.delitem(sys.modules, name)
        # `from smcmc.interop import x` reads the package's attribute before sys.modules.
        monkeypatch.delattr(package, name.rsplit(".", 1)[1], raising=False)
    with pytest.raises(ImportError, match=r"install smcmc\[stonesoup\]"):
        importlib.import_module("smcmc.interop.stonesoup")


# --- state order, units and models ------------------------------------------------------------


def test_state_map_is_the_explicit_reordering():
    ours = np.array([1.0, 2.0, 3.0, 4.0])  # [x, y, vx, vy]
    np.testing.assert_array_equal(sm.states_to_stonesoup(ours), [1.0, 3.0, 2.0, 4.0])
    np.testing.assert_array_equal(sm.states_from_stonesoup([1.0, 3.0, 2.0, 4.0]), ours)
    # Two seconds per unit: a velocity per unit is half of it per second; positions stay.
    clock = sm.Clock(seconds_per_unit=2.0)
    np.testing.assert_array_equal(sm.states_to_stonesoup(ours, clock), [1.0, 1.5, 2.0, 2.0])
    np.testing.assert_allclose(
        sm.states_from_stonesoup(sm.states_to_stonesoup(ours, clock), clock), ours)
    cov = np.diag([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(sm.cov_to_stonesoup(cov), np.diag([1.0, 3.0, 2.0, 4.0]))
    np.testing.assert_array_equal(sm.cov_to_stonesoup(cov, clock), np.diag([1.0, 0.75, 2.0, 1.0]))


@pytest.mark.parametrize("seconds", [1.0, 0.25, 3.0])
def test_motion_and_measurement_models_agree_with_stonesoup(seconds):
    """Our A, Q and H, mapped, are Stone Soup's F, Q and H of the same interval."""
    clock = sm.Clock(seconds_per_unit=seconds)
    motion = smcmc.ConstantVelocity(dt=1.0, sigma_x=0.7)
    ss = sm.transition_model(motion, clock)
    m = sm.state_map(clock)
    for dt in (0.5, 1.0, 2.5):
        interval = datetime.timedelta(seconds=dt * seconds)
        np.testing.assert_allclose(
            m @ motion.transition_matrix(dt) @ np.linalg.inv(m),
            ss.matrix(time_interval=interval), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            m @ motion.noise_covariance(dt) @ m.T, ss.covar(time_interval=interval),
            rtol=1e-12, atol=1e-15)
    back = sm.motion_from_stonesoup(ss, clock)
    assert back.sigma_x == pytest.approx(0.7, rel=1e-12)
    h = sm.position_measurement_model(SIGMA).matrix()
    np.testing.assert_array_equal(h @ m, np.eye(2, 4))  # our H = [I 0]
    np.testing.assert_array_equal(sm.meas_cov_of(sm.position_measurement_model(SIGMA)), SIGMA)


def test_tracking_model_from_stonesoup_models():
    tm = sm.transition_model(smcmc.ConstantVelocity(sigma_x=0.5))
    mm = sm.position_measurement_model(SIGMA)
    one = sm.tracking_model(tm, mm, lambda_target=50, lambda_clutter=200, clutter_area=1e4)
    assert isinstance(one.measurement, smcmc.PoissonClutterLikelihood)
    assert one.motion.sigma_x == pytest.approx(0.5)
    np.testing.assert_array_equal(one.measurement.meas_cov, SIGMA)
    two = sm.tracking_model(tm, mm, lambda_target=[50, 80], lambda_clutter=200, clutter_area=1e4)
    assert two.measurement.n_targets == 2
    with pytest.raises(ValueError, match="one q for x and y"):
        sm.tracking_model(
            CombinedLinearGaussianTransitionModel([ConstantVelocity(0.1), ConstantVelocity(0.2)]),
            mm, lambda_target=50, lambda_clutter=200, clutter_area=1e4)
    with pytest.raises(ValueError, match="transition_model"):
        sm.motion_from_stonesoup(CombinedLinearGaussianTransitionModel(
            [ConstantAcceleration(0.1), ConstantAcceleration(0.1)]))
    with pytest.raises(ValueError, match="measurement_model"):
        sm.tracking_model(tm, LinearGaussian(4, (0, 1), np.eye(2)), lambda_target=50,
                          lambda_clutter=200, clutter_area=1e4)


def test_prior_round_trip():
    mean = np.array([[1.0, 2.0, 0.3, -0.4], [5.0, 6.0, 0.0, 1.0]])
    cov = np.diag([1.0, 2.0, 0.1, 0.2])
    states = sm.prior_to_states(mean, cov)
    np.testing.assert_array_equal(np.asarray(states[0].state_vector).ravel(), [1.0, 0.3, 2.0, -0.4])
    m, c = sm.states_to_prior(states)
    np.testing.assert_allclose(m, mean)
    np.testing.assert_allclose(c, np.broadcast_to(cov, (2, 4, 4)))
    m1, c1 = sm.states_to_prior(states[0])
    assert m1.shape == (4,) and c1.shape == (4, 4)
    with pytest.raises(ValueError, match="4 rows"):
        sm.states_to_prior(GaussianState([1.0, 2.0], np.eye(2)))


# --- times, scans and detections --------------------------------------------------------------


def test_clock_round_trip_and_default_times():
    clock = sm.Clock(start=datetime.datetime(2024, 5, 1, 12), seconds_per_unit=0.5)
    times = np.array([0.0, 0.25, 1.7, 1234.5678])
    # Datetimes hold microseconds: 0.5 us rounding over 0.5 s per unit is 1e-6 units.
    np.testing.assert_allclose(clock.times(clock.datetimes(times)), times, rtol=0, atol=1.01e-6)
    assert clock.datetime(2.0) == datetime.datetime(2024, 5, 1, 12, 0, 1)
    np.testing.assert_array_equal(sm.scan_times(3, None, dt=2.0), [2.0, 4.0, 6.0])
    with pytest.raises(ValueError, match="seconds_per_unit"):
        sm.Clock(seconds_per_unit=0.0)
    aware = datetime.datetime(2024, 1, 1, tzinfo=datetime.UTC)
    with pytest.raises(ValueError, match="timezone-aware"):
        sm.DEFAULT_CLOCK.time(aware)


def test_scans_round_trip_through_detections():
    rng = np.random.default_rng(1)
    scans = _scans(rng)
    times = np.array([0.5, 1.5, 2.0, 4.25])
    mm = sm.position_measurement_model(SIGMA)
    feed = sm.scans_to_detections(scans, times, measurement_model=mm)
    assert [len(d) for _, d in feed] == [len(s) for s in scans]
    assert feed[0][0] == START + datetime.timedelta(seconds=0.5)
    for _, dets in feed:
        for d in dets:
            assert type(d) is Detection and d.measurement_model is mm
            assert d.state_vector.shape == (2, 1)
    back, back_times = sm.detections_to_scans(feed)
    np.testing.assert_allclose(back_times, times, rtol=0, atol=1e-6)
    for ours, theirs in zip(scans, back, strict=True):
        order = np.lexsort((ours[:, 1], ours[:, 0]))
        np.testing.assert_array_equal(theirs, ours[order])
    # Default times: scan k at (k + 1) dt, the prior at the clock's start.
    default = sm.scans_to_detections(scans, measurement_model=mm, dt=2.0)
    assert [w for w, _ in default] == [START + datetime.timedelta(seconds=2 * (k + 1))
                                       for k in range(4)]


def test_points_are_read_through_the_models_mapping():
    """A model measuring [y, x] (mapping (2, 0)) is read as such, and order is canonical."""
    pts = np.array([[1.0, -3.0], [0.5, 2.0], [1.0, -4.0]])
    swapped = LinearGaussian(ndim_state=4, mapping=(2, 0), noise_covar=np.eye(2))
    dets = sm.points_to_detections(pts, START, swapped)
    assert {tuple(np.asarray(d.state_vector).ravel()) for d in dets} == {
        (-3.0, 1.0), (2.0, 0.5), (-4.0, 1.0)}
    read = sm.detections_to_points(dets)
    np.testing.assert_array_equal(read, [[0.5, 2.0], [1.0, -4.0], [1.0, -3.0]])
    np.testing.assert_array_equal(sm.detections_to_points(list(dets)[::-1]), read)
    # One scan, two models: each detection is read through its own.
    mixed = dets | sm.points_to_detections([[7.0, 8.0]], START, sm.position_measurement_model(
        np.eye(2)))
    np.testing.assert_array_equal(sm.detections_to_points(mixed), [*read.tolist(), [7.0, 8.0]])
    with pytest.raises(ValueError, match="not a stonesoup Detection"):
        sm.detections_to_points([*dets, (1.0, 2.0)])


def test_origins_make_true_detections_and_clutter():
    rng = np.random.default_rng(2)
    scans = _scans(rng, (6, 5))
    origins = [np.array([-1, 0, 1, 0, -1, -1]), np.array([1, 1, -1, 0, 0])]
    paths = sm.truth_to_paths(np.zeros((2, 2, 4)))
    feed = sm.scans_to_detections(scans, measurement_model=sm.position_measurement_model(SIGMA),
                                  origins=origins, paths=paths)
    for (_, dets), scan, orig in zip(feed, scans, origins, strict=True):
        by_point = {tuple(np.asarray(d.state_vector).ravel()): d for d in dets}
        for p, o in zip(scan, orig, strict=True):
            d = by_point[tuple(p)]
            if o < 0:
                assert type(d) is Clutter
            else:
                assert type(d) is TrueDetection and d.groundtruth_path is paths[o]
    with pytest.raises(ValueError, match="origins"):
        sm.scans_to_detections(scans, measurement_model=sm.position_measurement_model(SIGMA),
                               origins=[np.array([0, 2, 0, 0, 0, 0]), origins[1]], paths=paths)


def test_bad_detections_are_refused_by_name():
    mm = sm.position_measurement_model(np.eye(2))
    good = [Detection([[1.0], [2.0]], timestamp=START, measurement_model=mm) for _ in range(3)]
    wrong = Detection([[1.0], [2.0], [3.0]], timestamp=START, measurement_model=mm)
    with pytest.raises(ValueError, match=r"state vector of shape \(3, 1\)"):
        sm.detections_to_points([*good, wrong])
    with pytest.raises(ValueError, match="3 rows"):
        sm.detections_to_points([wrong])
    with pytest.raises(ValueError, match="no measurement_model"):
        sm.detections_to_points([Detection([[1.0], [2.0]], timestamp=START)])
    bare = [Detection([[1.0], [2.0]], timestamp=START)]
    np.testing.assert_array_equal(sm.detections_to_points(bare, measurement_model=mm), [[1, 2]])
    with pytest.raises(ValueError, match="NaN"):
        sm.detections_to_points([Detection([[np.nan], [2.0]], measurement_model=mm)])
    later = START + datetime.timedelta(seconds=1)
    with pytest.raises(ValueError, match="strictly increasing"):
        sm.detections_to_scans([(later, set(good)), (START, set(good))])


def test_truth_round_trip_and_state_order():
    rng = np.random.default_rng(3)
    truth = rng.normal(size=(6, 3, 4))
    times = np.array([1.0, 2.0, 3.5, 4.0, 5.0, 7.0])
    paths = sm.truth_to_paths(truth, times)
    assert len(paths) == 3 and all(len(p) == 6 for p in paths)
    x, y, vx, vy = truth[2, 1]
    np.testing.assert_array_equal(np.asarray(paths[1][2].state_vector).ravel(), [x, vx, y, vy])
    back, back_times = sm.paths_to_truth(paths)
    np.testing.assert_array_equal(back, truth)
    np.testing.assert_allclose(back_times, times, atol=1e-6)
    one, _ = sm.paths_to_truth(sm.truth_to_paths(truth[:, 0]))
    np.testing.assert_array_equal(one[:, 0], truth[:, 0])
    # A set of paths: ordered by the paths' states, whatever the set's order.
    from_set, _ = sm.paths_to_truth(set(paths))
    assert sorted(map(tuple, from_set[0])) == sorted(map(tuple, truth[0]))
    short = GroundTruthPath(paths[0].states[:3])
    with pytest.raises(ValueError, match="no state at"):
        sm.paths_to_truth([paths[1], short])


# --- the detection simulator ------------------------------------------------------------------


def _fixed_truth(n_scans: int, k: int = 2):
    """Ground truth as a list of (time, set of paths), targets 40 units apart standing still."""
    paths = [GroundTruthPath() for _ in range(k)]
    feed = []
    for s in range(n_scans):
        when = START + datetime.timedelta(seconds=s)
        for t, p in enumerate(paths):
            p.append(GroundTruthState([[-20.0 + 40.0 * t], [0.0], [10.0 * t], [0.0]],
                                      timestamp=when))
        feed.append((when, set(paths)))
    return feed, paths


def _simulator(truth, seed=7, lam_x=20.0, lam_c=50.0):
    return sm.PoissonDetectionSimulator(
        groundtruth=truth, measurement_model=sm.position_measurement_model(SIGMA),
        lambda_target=lam_x, lambda_clutter=lam_c, clutter_region=(-50, 50, -30, 70),
        seed=seed)


def test_simulator_counts_are_poisson():
    n_scans, lam_x, lam_c = 200, 20.0, 50.0
    truth, paths = _fixed_truth(n_scans)
    per_target, clutter, offsets = [], [], {0: [], 1: []}
    for _, dets in _simulator(truth, lam_x=lam_x, lam_c=lam_c):
        counts = [0, 0]
        n_clutter = 0
        for d in dets:
            z = np.asarray(d.state_vector).ravel()
            if isinstance(d, TrueDetection):
                t = paths.index(d.groundtruth_path)
                counts[t] += 1
                offsets[t].append(z - [-20.0 + 40.0 * t, 10.0 * t])
            else:
                assert isinstance(d, Clutter)
                assert -50 <= z[0] <= 50 and -30 <= z[1] <= 70
                n_clutter += 1
        per_target.extend(counts)
        clutter.append(n_clutter)
    per_target, clutter = np.array(per_target), np.array(clutter)
    # Tolerances: 4 standard errors of the estimate under the Poisson model.
    # mean of 400 Poisson(20) counts: se = sqrt(20 / 400) = 0.22
    assert abs(per_target.mean() - lam_x) < 4 * np.sqrt(lam_x / per_target.size)
    # their variance equals the mean; se of a sample variance ~ sqrt((lam + 2 lam^2) / n) = 1.4
    assert abs(per_target.var(ddof=1) - lam_x) < 4 * np.sqrt((lam_x + 2 * lam_x**2) / 400)
    # mean of 200 Poisson(50) clutter counts: se = 0.5
    assert abs(clutter.mean() - lam_c) < 4 * np.sqrt(lam_c / n_scans)
    # Target points around their target with covariance Sigma: ~4000 points per target, se of
    # each covariance entry <= sqrt((S_ii S_jj + S_ij^2) / n) <= 0.05.
    for t in (0, 1):
        off = np.array(offsets[t])
        assert np.all(np.abs(off.mean(axis=0)) < 4 * np.sqrt(np.diag(SIGMA) / len(off)))
        np.testing.assert_allclose(np.cov(off.T), SIGMA, atol=4 * 0.05)


def test_simulator_is_seeded():
    truth, _ = _fixed_truth(4)
    first = sm.detections_to_scans(_simulator(truth, seed=3))[0]
    again = sm.detections_to_scans(_simulator(truth, seed=3))[0]
    other = sm.detections_to_scans(_simulator(truth, seed=4))[0]
    sim = _simulator(truth, seed=3)
    twice = [sm.detections_to_scans(sim)[0] for _ in range(2)]
    from_gen = sm.detections_to_scans(_simulator(truth, seed=np.random.default_rng(9)))[0]
    from_gen2 = sm.detections_to_scans(_simulator(truth, seed=np.random.default_rng(9)))[0]
    for a, b, c, d, e in zip(first, again, other, *twice, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(d, a)
        np.testing.assert_array_equal(e, a)
        assert a.shape != c.shape or not np.array_equal(a, c)
    for a, b in zip(from_gen, from_gen2, strict=True):
        np.testing.assert_array_equal(a, b)
    # The order in which the paths come does not decide which path gets which draws.
    _, paths = _fixed_truth(4)
    forward = [(w, list(paths)) for w, _ in truth]
    backward = [(w, list(reversed(paths))) for w, _ in truth]
    for a, b in zip(sm.detections_to_scans(_simulator(forward, seed=3))[0],
                    sm.detections_to_scans(_simulator(backward, seed=3))[0], strict=True):
        np.testing.assert_array_equal(a, b)


def test_simulator_refuses_bad_parameters():
    truth, _ = _fixed_truth(1)
    with pytest.raises(ValueError, match="lambda_target"):
        _simulator(truth, lam_x=-1.0)
    with pytest.raises(ValueError, match="clutter_region"):
        sm.PoissonDetectionSimulator(groundtruth=truth,
                                     measurement_model=sm.position_measurement_model(SIGMA),
                                     clutter_region=(1, 0, 0, 1))
    with pytest.raises(ValueError, match="measurement_model"):
        sm.PoissonDetectionSimulator(groundtruth=truth,
                                     measurement_model=LinearGaussian(4, (0, 1, 2), np.eye(3)))


# --- the tracker ------------------------------------------------------------------------------

needs_streaming = pytest.mark.skipif(
    not hasattr(smcmc, "Tracker"), reason="smcmc.Tracker (the streaming tracker) not present")

TRACK_KW = {"method": "standard", "n_iter": 60, "n_burn": 20}


def _tracker_case(k: int, n_scans: int = 4, empty: int | None = None):
    truth, _ = _fixed_truth(n_scans, k)
    sim = _simulator(truth, seed=11, lam_x=40.0, lam_c=100.0)
    feed = [(w, set() if s == empty else set(d)) for s, (w, d) in enumerate(sim)]
    tm = sm.transition_model(smcmc.ConstantVelocity(sigma_x=0.5))
    model = sm.tracking_model(tm, sim.measurement_model, lambda_target=[40.0] * k if k > 1
                              else 40.0, lambda_clutter=100.0, clutter_area=sim.clutter_area)
    prior = [GaussianState([-20.0 + 40.0 * t, 0, 10.0 * t, 0], np.diag([1, 0.1, 1, 0.1]))
             for t in range(k)]
    return feed, model, prior if k > 1 else prior[0]


@needs_streaming
@pytest.mark.parametrize("k", [1, 2])
def test_tracker_yields_one_track_per_target_with_our_estimate(k):
    feed, model, prior = _tracker_case(k, empty=2)
    tracker = sm.SMCMCTracker(detector=feed, model=model, prior=prior, seed=5, **TRACK_KW)
    mean, cov = sm.states_to_prior(prior)
    direct = smcmc.Tracker(model, mean, cov, seed=5, **TRACK_KW)
    n_keep = TRACK_KW["n_iter"] - TRACK_KW["n_burn"]
    for s, (when, tracks) in enumerate(tracker):
        assert when == feed[s][0]
        assert len(tracks) == k
        points = sm.detections_to_points(feed[s][1])
        ours = direct.update(points, time=sm.DEFAULT_CLOCK.time(when))
        np.testing.assert_array_equal(tracker.last_update.mean, ours.mean)
        est = np.asarray(ours.mean).reshape(k, 4)
        for track in tracks:
            t = track.metadata["target"]
            state = track.states[-1]
            assert len(track) == s + 1 and state.timestamp == when
            if s == 2:  # the scan without points
                assert type(state) is ParticleStatePrediction
            else:
                assert type(state) is ParticleStateUpdate
                assert isinstance(state.hypothesis, sm.ScanHypothesis) and state.hypothesis
                assert state.hypothesis.measurements == frozenset(feed[s][1])
            assert len(state) == n_keep
            np.testing.assert_allclose(sm.states_from_stonesoup(np.asarray(state.mean)[:, 0]),
                                       est[t], rtol=0, atol=1e-12)


@needs_streaming
def test_tracker_refuses_bad_input():
    feed, model, prior = _tracker_case(2)
    with pytest.raises(ValueError, match="K = 2"):
        sm.SMCMCTracker(detector=feed, model=model, prior=prior[0], **TRACK_KW)
    backwards = [feed[1], feed[0]]
    tracker = sm.SMCMCTracker(detector=backwards, model=model, prior=prior, **TRACK_KW)
    it = iter(tracker)
    next(it)
    with pytest.raises(ValueError, match="strictly increasing"):
        next(it)
    mm = sm.position_measurement_model(SIGMA)
    bad = {Detection([[1.0], [2.0], [3.0]], timestamp=feed[0][0], measurement_model=mm)}
    tracker = sm.SMCMCTracker(detector=[(feed[0][0], bad)], model=model, prior=prior, **TRACK_KW)
    with pytest.raises(ValueError, match="state vector"):
        next(iter(tracker))


# --- the example ------------------------------------------------------------------------------


@needs_streaming
def test_example_runs_quick(tmp_path):
    out = tmp_path / "pipeline.png"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MPLBACKEND": "Agg"}
    res = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "gallery" / "plot_08_stonesoup_pipeline.py"),
         str(out), "--quick"],
        capture_output=True, text=True, env=env, timeout=600, check=False,
    )
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 0
    assert "OSPA" in res.stdout and "SIAP Completeness" in res.stdout

"""``smcmc.Tracker``: scan by scan, the numbers of ``track``; checkpoints that resume bit for bit
and refuse corrupt, truncated or foreign files by name."""

from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest

import smcmc
from smcmc.data.presets import preset
from smcmc.models import TrackingModel
from smcmc.models.clutter_map import ClutterMap, MappedClutterLikelihood

N_ITER, N_BURN = 80, 20


@pytest.fixture(scope="module")
def one() -> smcmc.Scenario:
    """One target, 5 scans of about 40 + 160 points, the third scan empty."""
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=5, lambda_target=40.0,
                                             lambda_clutter=160.0), seed=3)
    scans = list(sc.scans)
    scans[2] = scans[2][:0]
    return dataclasses.replace(sc, scans=tuple(scans))


@pytest.fixture(scope="module")
def two() -> smcmc.Scenario:
    """Two parallel targets, 4 scans."""
    return smcmc.simulate(preset("parallel", n_steps=4, lambda_target=60.0), seed=4)


TIMES = np.array([2.0, 2.5, 3.75, 4.5, 6.0])

#: (method, options) one target runs through.
ONE_TARGET = [
    ("standard", {}),
    ("standard", {"index": False}),
    ("subsampled", {}),
    ("subsampled", {"variant": "paper"}),
    ("delayed", {}),
    ("bootstrap", {"n_particles": 60}),
    ("laplace", {}),
]


def _tracker(sc, method, seed=5, **opts):
    return smcmc.Tracker(sc.model, sc.prior_mean, sc.prior_cov, method=method, seed=seed,
                         n_iter=N_ITER, n_burn=N_BURN, **opts)


def _feed(tracker, scans, times):
    return [tracker.update(s, None if times is None else t)
            for s, t in zip(scans, times if times is not None else scans, strict=True)]


def _assert_same(ups, result):
    assert np.array_equal(np.stack([u.mean for u in ups]), result.estimates)
    assert np.array_equal(np.stack([u.cov for u in ups]), result.covariances)
    if result.particles is None:
        assert all(u.samples is None for u in ups)
    else:
        assert np.array_equal(np.stack([u.samples for u in ups]), result.particles)
    assert sum(u.diagnostics["evaluations"] for u in ups) == result.likelihood_evaluations


@pytest.mark.parametrize(("method", "opts"), ONE_TARGET,
                         ids=[m + "".join(f"-{v}" for v in o.values()) for m, o in ONE_TARGET])
@pytest.mark.parametrize("timed", [True, False], ids=["times", "no-times"])
def test_updates_give_the_numbers_of_track(one, method, opts, timed):
    times = TIMES if timed else None
    ref = smcmc.track(one, method=method, seed=5, n_iter=N_ITER, n_burn=N_BURN, times=times,
                      **opts)
    tr = _tracker(one, method, **opts)
    ups = _feed(tr, one.scans, times)
    _assert_same(ups, ref)
    assert [u.scan for u in ups] == list(range(len(one.scans)))
    assert [u.n_points for u in ups] == [s.shape[0] for s in one.scans]
    assert tr.scans_done == len(one.scans)
    assert tr.time == (None if times is None else TIMES[-1])


def test_kalman_and_k_targets_give_the_numbers_of_track(two):
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=4, lambda_clutter=0.0,
                                             lambda_target=20.0), seed=1)
    ref = smcmc.track(sc, method="kalman", times=TIMES[:4])
    _assert_same(_feed(_tracker(sc, "kalman"), sc.scans, TIMES[:4]), ref)
    for method, opts in (("standard", {}), ("standard", {"moves": "joint"}), ("delayed", {})):
        ref = smcmc.track(two, method=method, seed=5, n_iter=N_ITER, n_burn=N_BURN, **opts)
        tr = _tracker(two, method, **opts)
        ups = _feed(tr, two.scans, None)
        _assert_same(ups, ref)
        assert ups[0].mean.shape == (2, 4) and ups[0].cov.shape == (2, 4, 4)
        assert ups[0].samples.shape == (N_ITER - N_BURN, 2, 4)
        assert tr.particles.shape == (N_ITER - N_BURN, 2, 4)


def test_scan_update_is_a_read_only_record(one):
    tr = _tracker(one, "subsampled")
    before = tr.particles
    assert before.shape == (N_ITER - N_BURN, 4) and not before.flags.writeable
    up = tr.update(one.scans[0], time=1.0)
    assert isinstance(up, smcmc.ScanUpdate)
    with pytest.raises(dataclasses.FrozenInstanceError):
        up.scan = 3  # type: ignore[misc]
    for a in (up.mean, up.cov, up.samples):
        assert not a.flags.writeable
    assert up.mean.shape == (4,) and up.cov.shape == (4, 4)
    assert up.seconds > 0.0
    d = up.diagnostics
    assert set(d) >= {"acceptance", "subsample_fraction", "evaluations"}
    assert 0.0 < d["subsample_fraction"] <= 1.0
    assert np.array_equal(tr.particles, up.samples)
    # The empty scan: D has no points to subsample.
    tr.update(np.empty((0, 2)), time=2.0)
    assert np.isnan(tr.update(np.zeros((0, 2)), time=3.0).diagnostics["subsample_fraction"])


def test_a_tracker_validates_as_track_does(one, two):
    m, c = one.prior_mean, one.prior_cov
    with pytest.raises(ValueError, match="unknown option"):
        smcmc.Tracker(one.model, m, c, method="standard", delta=0.1)
    with pytest.raises(ValueError, match="n_burn must be < n_iter"):
        smcmc.Tracker(one.model, m, c, n_iter=10, n_burn=10)
    with pytest.raises(ValueError, match="method must be one of"):
        smcmc.Tracker(one.model, m, c, method="nope")
    with pytest.raises(ValueError, match="tracks one target"):
        smcmc.Tracker(two.model, two.prior_mean, two.prior_cov, method="bootstrap")
    with pytest.raises(ValueError, match="prior_mean"):
        smcmc.Tracker(one.model, m[:3], c)
    with pytest.raises(ValueError, match="model must be a TrackingModel"):
        smcmc.Tracker("model", m, c)
    with pytest.raises(ValueError, match="lambda_clutter must be 0"):
        smcmc.Tracker(one.model, m, c, method="kalman")
    with pytest.raises(ValueError, match=r"SMCMC_MEMORY_LIMIT|memory"):
        smcmc.Tracker(one.model, m, c, n_iter=10**12, n_burn=0)


def test_bad_scans_leave_the_tracker_as_it_was(one):
    tr = _tracker(one, "standard")
    tr.update(one.scans[0], time=1.0)
    particles = tr.particles
    for points, time, match in (
        (np.zeros((3, 3)), 2.0, r"points must have shape \(n, 2\), got \(3, 3\)"),
        ([[0.0, np.nan]], 2.0, "points"),
        ([[0.0, np.inf]], 2.0, "points"),
        ("abc", 2.0, "points must be a numeric"),
        (one.scans[1], 1.0, "time must increase"),
        (one.scans[1], 0.5, "time must increase"),
        (one.scans[1], float("nan"), "time must be finite"),
        (one.scans[1], None, "no time stamp, but the earlier scans had one"),
        (one.scans[1], 1.0 + 1e-300, "time must increase"),
    ):
        with pytest.raises(ValueError, match=match):
            tr.update(points, time)
        assert tr.scans_done == 1 and tr.time == 1.0
        assert np.array_equal(tr.particles, particles)
    untimed = _tracker(one, "standard")
    untimed.update(one.scans[0])
    with pytest.raises(ValueError, match="has a time stamp, but the earlier scans had none"):
        untimed.update(one.scans[1], 3.0)
    # The numbers go on as if nothing had been refused.
    ref = _feed(_tracker(one, "standard"), one.scans[:2], TIMES[:2])
    tr2 = _tracker(one, "standard")
    tr2.update(one.scans[0], TIMES[0])
    with pytest.raises(ValueError):
        tr2.update(np.zeros((2, 3)), TIMES[1])
    assert np.array_equal(tr2.update(one.scans[1], TIMES[1]).mean, ref[1].mean)


def test_a_scan_outside_the_clutter_map_is_named(one):
    cmap = ClutterMap.uniform(0.05, (-100.0, 100.0, -100.0, 100.0))
    model = TrackingModel(one.model.motion, MappedClutterLikelihood(40.0, cmap))
    tr = smcmc.Tracker(model, one.prior_mean, one.prior_cov, method="standard",
                       n_iter=N_ITER, n_burn=N_BURN)
    tr.update(np.array([[0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"\(scan 1\)"):
        tr.update(np.array([[500.0, 0.0]]))
    assert tr.scans_done == 1


# --- checkpoints -----------------------------------------------------------------------------


@pytest.mark.parametrize(("method", "opts"), [("subsampled", {}), ("standard", {}),
                                              ("bootstrap", {"n_particles": 40}),
                                              ("laplace", {})])
def test_a_restored_tracker_goes_on_bit_for_bit(one, tmp_path, method, opts):
    ref = _feed(_tracker(one, method, **opts), one.scans, TIMES)
    tr = _tracker(one, method, **opts)
    _feed(tr, one.scans[:3], TIMES[:3])
    path = tmp_path / "tracker.ckpt"
    tr.save(path, meta={"where": [1, 2]})
    back = smcmc.Tracker.load(path)
    assert back.scans_done == 3 and back.time == TIMES[2] and back.meta == {"where": [1, 2]}
    assert back.method == method and back.n_iter == N_ITER and back.n_burn == N_BURN
    assert json.dumps(smcmc.tracking.result.to_jsonable(back.options)) == json.dumps(
        smcmc.tracking.result.to_jsonable(tr.options))
    if tr.particles is not None:
        assert np.array_equal(back.particles, tr.particles)
    rest = _feed(back, one.scans[3:], TIMES[3:])
    for a, b in zip(ref[3:], rest, strict=True):
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.cov, b.cov)
        assert (a.samples is None and b.samples is None) or np.array_equal(a.samples, b.samples)
        assert a.diagnostics == b.diagnostics or np.isnan(a.diagnostics.get(
            "subsample_fraction", 0.0))
    # The time stamps' rule survives too.
    with pytest.raises(ValueError, match="time must increase"):
        smcmc.Tracker.load(path).update(one.scans[3], TIMES[1])


@pytest.mark.parametrize("method", ["standard", "delayed"])
def test_a_restored_k_target_tracker_goes_on_bit_for_bit(two, tmp_path, method):
    ref = _feed(_tracker(two, method), two.scans, None)
    tr = _tracker(two, method)
    _feed(tr, two.scans[:2], None)
    tr.save(tmp_path / "k2.ckpt")
    back = smcmc.Tracker.load(tmp_path / "k2.ckpt")
    assert back.model == two.model and back.n_targets == 2
    for a, b in zip(ref[2:], _feed(back, two.scans[2:], None), strict=True):
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.samples, b.samples)


def test_seeds_of_every_kind_and_clutter_maps_round_trip(one, tmp_path):
    cmap = ClutterMap.from_function(lambda x, y: 0.01 + 0.001 * (x > 0), (-80, 80, -80, 80),
                                    (8, 8))
    model = TrackingModel(one.model.motion, MappedClutterLikelihood(40.0, cmap))
    scans = [s[(np.abs(s) < 80).all(axis=1)] for s in one.scans]
    for seed in (7, np.random.SeedSequence([3, 1, 4]), np.random.default_rng(9), None):
        tr = smcmc.Tracker(model, one.prior_mean, one.prior_cov, method="subsampled",
                           seed=seed, n_iter=N_ITER, n_burn=N_BURN)
        tr.update(scans[0])
        tr.save(tmp_path / "m.ckpt")
        back = smcmc.Tracker.load(tmp_path / "m.ckpt")
        assert back.model == model
        assert np.array_equal(tr.update(scans[1]).mean, back.update(scans[1]).mean)


def test_a_model_of_your_own_is_refused_on_save(one, tmp_path):
    tr = _tracker(one, "standard")
    object.__setattr__(tr._setup, "model", dataclasses.replace(one.model))
    tr.save(tmp_path / "ok.ckpt")  # the package's models are fine

    class Mine(type(one.model.measurement)):
        pass

    from smcmc.models import register_measurement_model

    register_measurement_model(Mine)
    mine = TrackingModel(one.model.motion, Mine(40.0, 160.0, 4.0e4))
    tr = smcmc.Tracker(mine, one.prior_mean, one.prior_cov, method="standard", index=False,
                       n_iter=N_ITER, n_burn=N_BURN)
    with pytest.raises(ValueError, match="Mine"):
        tr.save(tmp_path / "mine.ckpt")
    assert not (tmp_path / "mine.ckpt").exists()


def _saved(one, tmp_path) -> tuple:
    tr = _tracker(one, "subsampled")
    tr.update(one.scans[0], TIMES[0])
    path = tmp_path / "good.ckpt"
    tr.save(path)
    return path, path.read_bytes()


def _rewrite(path, out, change):
    """The archive at ``path`` with its members changed by ``change(dict)``, checksum kept."""
    with np.load(path, allow_pickle=False) as f:
        members = {k: np.asarray(f[k]) for k in f.files}
    change(members)
    with open(out, "wb") as fh:
        np.savez(fh, **members)
    return out


def test_corrupt_truncated_and_foreign_files_are_refused_by_name(one, tmp_path):
    _, blob = _saved(one, tmp_path)
    bad = tmp_path / "bad.ckpt"
    cases = {
        "truncated": (blob[: len(blob) // 2], "truncated or corrupt"),
        "empty": (b"", "not an NPZ archive: an empty file"),
        "text": (b"scan,x,y\n0,1,2\n", "not an NPZ archive"),
        "bit flipped": (blob[:200] + bytes([blob[200] ^ 1]) + blob[201:], "corrupt"),
    }
    for name, (content, match) in cases.items():
        bad.write_bytes(content)
        with pytest.raises(ValueError, match=match) as info:
            smcmc.Tracker.load(bad)
        assert str(bad) in str(info.value), name
    # A foreign archive, and one of an object array (never unpickled).
    np.savez(tmp_path / "foreign.npz", a=np.arange(3))
    with pytest.raises(ValueError, match=r"foreign\.npz.*not a tracker checkpoint"):
        smcmc.Tracker.load(tmp_path / "foreign.npz")
    with zipfile.ZipFile(tmp_path / "pickle.npz", "w") as z:
        with z.open("header.npy", "w") as f:
            np.lib.format.write_array(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match=r"pickle\.npz.*truncated or corrupt"):
        smcmc.Tracker.load(tmp_path / "pickle.npz")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        smcmc.Tracker.load(tmp_path / "missing.ckpt")


def test_altered_content_fails_the_checksum_and_versions_are_checked(one, tmp_path):
    path, _ = _saved(one, tmp_path)

    def nudge(m):
        m["state.particles"] = m["state.particles"] + 1e-12

    with pytest.raises(ValueError, match="checksum mismatch"):
        smcmc.Tracker.load(_rewrite(path, tmp_path / "a.ckpt", nudge))

    def header(fn):
        def change(m):
            h = json.loads(str(m["header"]))
            fn(h)
            m["header"] = np.array(json.dumps(h, sort_keys=True))
        return change

    def newer(h):
        h["version"] = 99

    def other(h):
        h["format"] = "something-else"

    with pytest.raises(ValueError, match="version 99 is newer"):
        smcmc.Tracker.load(_rewrite(path, tmp_path / "v.ckpt", header(newer)))
    with pytest.raises(ValueError, match=r"not a tracker checkpoint.*something-else"):
        smcmc.Tracker.load(_rewrite(path, tmp_path / "f.ckpt", header(other)))

    def drop(m):
        del m["state.particles"]

    with pytest.raises(ValueError, match=r"d\.ckpt"):
        smcmc.Tracker.load(_rewrite(path, tmp_path / "d.ckpt", drop))


def test_a_save_is_atomic(one, tmp_path, monkeypatch):
    path, blob = _saved(one, tmp_path)
    tr = smcmc.Tracker.load(path)
    tr.update(one.scans[1], TIMES[1])

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match=r"good\.ckpt"):
        tr.save(path)
    assert path.read_bytes() == blob  # the old checkpoint is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.ckpt"]


@pytest.mark.parametrize(("method", "opts"), ONE_TARGET,
                         ids=[m + "".join(f"-{v}" for v in o.values()) for m, o in ONE_TARGET])
def test_a_scans_diagnostics_are_the_summary_of_a_one_scan_run(one, method, opts):
    ref = smcmc.track(scans=one.scans[:1], model=one.model, prior_mean=one.prior_mean,
                      prior_cov=one.prior_cov, method=method, seed=5, n_iter=N_ITER,
                      n_burn=N_BURN, **opts)
    d = _tracker(one, method, **opts).update(one.scans[0]).diagnostics
    assert d["evaluations"] == ref.likelihood_evaluations
    assert d.get("acceptance", {}) == ref.acceptance
    if "subsample_fraction" in d:
        assert d["subsample_fraction"] == ref.subsample_fraction


@pytest.mark.parametrize("method", ["standard", "delayed"])
def test_a_k_target_scans_diagnostics_are_the_summary_of_a_one_scan_run(two, method):
    ref = smcmc.track(scans=two.scans[:1], model=two.model, prior_mean=two.prior_mean,
                      prior_cov=two.prior_cov, method=method, seed=5, n_iter=N_ITER,
                      n_burn=N_BURN)
    d = _tracker(two, method).update(two.scans[0]).diagnostics
    assert d["evaluations"] == ref.likelihood_evaluations
    assert d["acceptance"] == ref.acceptance
    assert d.get("subsample_fraction", 1.0) == ref.subsample_fraction

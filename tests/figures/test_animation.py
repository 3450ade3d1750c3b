"""The animated GIF of a run (``smcmc.figures.animation``) and ``smcmc track --animate``.

Most tests animate a :class:`~smcmc.TrackResult` built by hand, so that they need no sampler;
the command-line test runs the Kalman filter, which compiles nothing. Every GIF is read back
with Pillow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from smcmc import TrackResult, cli
from smcmc.figures.animation import animate, check_animation_path, frame_scans, points_in_view


def fake_result(
    n_scans: int, n_targets: int | None = None, n_samples: int | None = 40, seed: int = 0
) -> tuple[TrackResult, list[np.ndarray]]:
    """A result of ``n_scans`` scans on a diagonal line (``n_targets`` None: the one-target
    layout), with ``n_samples`` samples a scan (None: none, as the Kalman filter's), and its
    scans (target points near the truth plus uniform clutter)."""
    rng = np.random.default_rng(seed)
    k = 1 if n_targets is None else n_targets
    t = np.arange(n_scans, dtype=float)
    truth = np.zeros((n_scans, k, 4))
    for j in range(k):
        truth[:, j, 0] = -10 + t + 3 * j
        truth[:, j, 1] = -10 + t
        truth[:, j, 2:] = 1.0
    est = truth + rng.normal(0, 0.05, truth.shape)
    particles = None
    if n_samples is not None:
        particles = est[:, None] + rng.normal(0, 0.1, (n_scans, n_samples, k, 4))
    scans = [
        np.concatenate([
            (truth[s, :, None, :2] + rng.normal(0, 1, (k, 30, 2))).reshape(-1, 2),
            rng.uniform(-100, 100, (200, 2)),
        ])
        for s in range(n_scans)
    ]
    covs = np.broadcast_to(0.01 * np.eye(4), (n_scans, k, 4, 4)).copy()
    if n_targets is None:
        truth, est, covs = truth[:, 0], est[:, 0], covs[:, 0]
        particles = None if particles is None else particles[:, :, 0]
    result = TrackResult(
        method="test", estimates=est, covariances=covs, particles=particles, truth=truth,
        rmse=np.zeros(n_scans), n_points=np.array([s.shape[0] for s in scans]),
        likelihood_evaluations=0, subsample_fraction=1.0, acceptance={}, seconds=0.0,
    )
    return result, scans


def frames_of(path: Path) -> int:
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def test_one_frame_per_scan(tmp_path):
    result, scans = fake_result(6)
    out = animate(result, scans, tmp_path / "run.gif")
    assert out == tmp_path / "run.gif"
    assert frames_of(out) == 6
    # Written atomically: nothing but the GIF is left in the folder.
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]


@pytest.mark.parametrize(
    ("n_targets", "n_samples"),
    [(2, 30), (3, None), (None, None)],
    ids=["K2", "K3-kalman", "1-kalman"],
)
def test_layouts(tmp_path, n_targets, n_samples):
    """K targets, and results without samples (an ellipse per target instead)."""
    result, scans = fake_result(4, n_targets=n_targets, n_samples=n_samples)
    assert frames_of(animate(result, scans, tmp_path / "k.gif")) == 4


def test_frames_are_capped(tmp_path):
    result, scans = fake_result(25)
    assert frames_of(animate(result, scans, tmp_path / "cap.gif", max_frames=5)) == 5
    np.testing.assert_array_equal(frame_scans(25, 5), [0, 6, 12, 18, 24])
    np.testing.assert_array_equal(frame_scans(4, 5), [0, 1, 2, 3])


def test_points_are_capped():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-10, 10, (10_000, 2))
    shown, n_inside = points_in_view(pts, (-5.0, 5.0, -5.0, 5.0), 300)
    assert n_inside == int(np.count_nonzero(np.all(np.abs(pts) <= 5, axis=1)))
    assert 0 < shown.shape[0] <= 300
    assert np.all(np.abs(shown) <= 5)
    shown, n_inside = points_in_view(np.empty((0, 2)), (0.0, 1.0, 0.0, 1.0), 10)
    assert shown.shape == (0, 2) and n_inside == 0


def test_large_recording_stays_small(tmp_path):
    """10^4 points a scan near the track: the caps keep the file small."""
    result, _ = fake_result(10)
    rng = np.random.default_rng(2)
    scans = [result.estimates[k, :2] + rng.normal(0, 3, (10_000, 2)) for k in range(10)]
    out = animate(result, scans, tmp_path / "big.gif", max_points=500)
    assert frames_of(out) == 10
    assert out.stat().st_size < 1_000_000


@pytest.mark.parametrize(
    ("name", "fragment"),
    [("run.png", "must end in .gif"), ("missing/run.gif", "does not exist"), ("run", ".gif")],
)
def test_bad_paths(tmp_path, name, fragment):
    result, scans = fake_result(3)
    with pytest.raises(ValueError, match="path") as err:
        animate(result, scans, tmp_path / name)
    assert fragment in str(err.value)
    assert not any(tmp_path.iterdir())


def test_path_is_a_folder(tmp_path):
    (tmp_path / "d.gif").mkdir()
    with pytest.raises(ValueError, match="folder"):
        check_animation_path(tmp_path / "d.gif", flag="--animate")


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"max_frames": 0}, "max_frames"),
        ({"max_points": -1}, "max_points"),
        ({"fps": 0}, "fps"),
        ({"fps": float("nan")}, "fps"),
        ({"margin": -1.0}, "margin"),
    ],
)
def test_bad_options(tmp_path, kwargs, fragment):
    result, scans = fake_result(3)
    with pytest.raises(ValueError, match=fragment):
        animate(result, scans, tmp_path / "x.gif", **kwargs)


def test_scans_must_match_the_result(tmp_path):
    result, scans = fake_result(3)
    with pytest.raises(ValueError, match="scans"):
        animate(result, scans[:2], tmp_path / "x.gif")
    with pytest.raises(ValueError, match=r"scans\[1\]"):
        animate(result, [scans[0], scans[1][:, :1], scans[2]], tmp_path / "x.gif")


# ----------------------------------------------------------------------------------------------
# smcmc track --animate

KALMAN = ["track", "--method", "kalman", "--lambda-clutter", "0", "--n-steps", "4",
          "--lambda-target", "20", "--no-progress"]


def run(argv: list[str]) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)


def test_cli_writes_the_animation(tmp_path, capsys):
    out = tmp_path / "track.gif"
    assert run([*KALMAN, "--animate", str(out)]) == 0
    assert f"animation written to {out}" in capsys.readouterr().out
    assert frames_of(out) == 4


@pytest.mark.parametrize(
    ("name", "fragment"), [("nowhere/track.gif", "does not exist"), ("track.png", ".gif")]
)
def test_cli_refuses_a_bad_path_before_tracking(tmp_path, capsys, name, fragment):
    code = run([*KALMAN, "--animate", str(tmp_path / name)])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smcmc: error: --animate: "), captured.err
    assert fragment in lines[0]
    assert captured.out == ""  # nothing was tracked
    assert not any(tmp_path.iterdir())

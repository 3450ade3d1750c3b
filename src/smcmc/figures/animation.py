"""An animated GIF of a tracking run: scan by scan, the points, the truth, the estimate and the
particle cloud (one colour per target for ``K`` targets).

Built on matplotlib's :class:`~matplotlib.animation.FuncAnimation` and its Pillow writer
(Pillow comes with matplotlib). Like :mod:`smcmc.figures.plotting` it draws on a
:class:`~matplotlib.figure.Figure` with the Agg canvas and never touches ``matplotlib.pyplot``.

What is drawn is capped, so that a long recording of many points gives a small file quickly:
at most ``max_frames`` frames (scans evenly spaced over the run when there are more), at most
``max_points`` points a frame (those inside the view first, then every ``n``-th of them) and at
most ``max_particles`` samples per target a frame (every ``n``-th). Every cap is a stride, not a
random draw, so the same run always gives the same file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from smcmc import _validation as v
from smcmc.atomic import atomic_write, check_output_path
from smcmc.figures.plotting import _ellipse, _zoom

if TYPE_CHECKING:
    from smcmc.tracking.result import TrackResult

#: The one format written.
SUFFIX = ".gif"
#: Defaults of the caps (see the module's docstring).
MAX_FRAMES = 60
MAX_POINTS = 3000
MAX_PARTICLES = 150


def check_animation_path(path: str | Path, flag: str = "path") -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` if a GIF can be written there.

    Raises
    ------
    ValueError
        The name does not end in ``.gif``, its folder does not exist, or a file cannot be
        created in it; the message starts with ``flag``.
    """
    path = Path(path)
    if path.suffix.lower() != SUFFIX:
        raise ValueError(f"{flag}: the animation is a GIF, its name must end in .gif; got "
                         f"{path.name!r}")
    folder = path.parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise ValueError(f"{flag}: cannot write {str(path)!r}: the folder {str(folder)!r} {what}")
    return check_output_path(path, flag)


def frame_scans(n_scans: int, max_frames: int) -> np.ndarray:
    """The 0-based scans that become frames: all of them, or ``max_frames`` evenly spaced ones
    from the first to the last."""
    if n_scans <= max_frames:
        return np.arange(n_scans)
    return np.unique(np.round(np.linspace(0, n_scans - 1, max_frames)).astype(np.int64))


def points_in_view(
    points: np.ndarray, view: tuple[float, float, float, float], max_points: int
) -> tuple[np.ndarray, int]:
    """The points of one frame that are drawn, and how many lie in the view.

    Parameters
    ----------
    points : ndarray, shape (M, 2)
    view : tuple of float
        ``(xmin, xmax, ymin, ymax)``.
    max_points : int
        At most this many are returned: every ``n``-th of the points in the view.

    Returns
    -------
    shown : ndarray, shape (S, 2)
        ``S <= max_points``.
    n_inside : int
        The points in the view, before the cap.
    """
    x0, x1, y0, y1 = view
    inside = points[
        (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
    ]
    step = max(1, math.ceil(inside.shape[0] / max_points))
    return inside[::step].reshape(-1, 2), int(inside.shape[0])


def animate(
    result: TrackResult,
    scans: Sequence[np.ndarray],
    path: str | Path,
    *,
    fps: float = 4.0,
    dpi: int = 80,
    max_frames: int = MAX_FRAMES,
    max_points: int = MAX_POINTS,
    max_particles: int = MAX_PARTICLES,
    margin: float = 3.0,
) -> Path:
    """Write an animated GIF of a run, one frame per scan.

    Each frame shows the scan's points (grey), the true trajectory up to the scan (dashed,
    when the result has a truth), the estimated trajectory up to the scan (solid) and the
    scan's samples (for the Kalman filter, which keeps none, the 2-sigma ellipse of the
    position); with ``K`` targets, target ``t``'s lines and samples in colour ``t``.
    The axes stay fixed on the whole run's trajectories and samples.

    Parameters
    ----------
    result : TrackResult
        What :func:`smcmc.track` returned.
    scans : sequence of ndarray
        The ``(M_k, 2)`` points of the scans the result tracked, one per scan.
    path : str or Path
        Output file; must end in ``.gif`` and its folder must exist. Written atomically.
    fps : float
        Frames per second.
    dpi : int
        Resolution (the figure is 6 x 6 inches: 480 x 480 pixels at the default).
    max_frames, max_points, max_particles : int
        Caps on the frames, the points a frame and the samples per target a frame.
    margin : float
        Room kept around every estimate, in the units of the points (3: three measurement
        sds of the paper's ``Sigma = I``, so that a target's own points stay in view).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        A bad path (:func:`check_animation_path`), ``scans`` not one ``(M_k, 2)`` array per
        scan of ``result``, or a cap or ``fps``/``dpi`` that is not positive.
    """
    path = check_animation_path(path)
    max_frames = v.positive_int("max_frames", max_frames)
    max_points = v.positive_int("max_points", max_points)
    max_particles = v.positive_int("max_particles", max_particles)
    dpi = v.positive_int("dpi", dpi)
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not (
        math.isfinite(fps) and fps > 0
    ):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    if isinstance(margin, bool) or not isinstance(margin, int | float) or not (
        math.isfinite(margin) and margin >= 0
    ):
        raise ValueError(f"margin must be a number >= 0, got {margin!r}")

    est = np.asarray(result.estimates, dtype=float)
    per_target = est.ndim == 3
    if not per_target:
        est = est[:, None, :]
    n_scans, n_targets = est.shape[:2]
    if len(scans) != n_scans:
        raise ValueError(
            f"scans: the result tracked {n_scans} scan(s), got {len(scans)} array(s) of points"
        )
    points = []
    for k, s in enumerate(scans):
        arr = np.asarray(s, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"scans[{k}] must have shape (M, 2), got {arr.shape}")
        points.append(arr)
    truth = None if result.truth is None else np.asarray(result.truth, dtype=float).reshape(
        est.shape
    )
    cloud = None
    if result.particles is not None:
        cloud = np.asarray(result.particles, dtype=float)
        if not per_target:
            cloud = cloud[:, :, None, :]
        step = max(1, math.ceil(cloud.shape[1] / max_particles))
        cloud = cloud[:, ::step]
    covs = None
    if cloud is None and result.covariances is not None:
        covs = np.asarray(result.covariances, dtype=float).reshape(n_scans, n_targets, 4, 4)

    frames = frame_scans(n_scans, max_frames)
    colours = matplotlib.colormaps["tab10"].colors
    fig = Figure(figsize=(6.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    extent = [est[..., :2].reshape(-1, 2) + d for d in ((-margin, -margin), (margin, margin))]
    if truth is not None:
        extent.append(truth[..., :2].reshape(-1, 2))
    if cloud is not None:
        extent.append(cloud[frames][..., :2].reshape(-1, 2))
    _zoom(ax, np.concatenate(extent))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()

    scatter = ax.scatter([], [], s=3, c="0.65", lw=0, label="scan points")
    artists = []
    for t in range(n_targets):
        # One target keeps plot_track's colours: the estimate red, the samples blue.
        col = colours[t % len(colours)] if per_target else "tab:blue"
        est_col = col if per_target else "tab:red"
        name = f" {t}" if per_target else ""
        a = {
            "est": ax.plot([], [], "-", color=est_col, lw=1.6, label=f"estimate{name}")[0],
            "est_now": ax.plot([], [], "x", color=est_col, ms=8, mew=2)[0],
        }
        if truth is not None:
            a["truth"] = ax.plot([], [], "--", color="black" if not per_target else col,
                                 lw=1.1, label=f"truth{name}")[0]
            a["truth_now"] = ax.plot([], [], "o", color="black" if not per_target else col,
                                     ms=4, mfc="none")[0]
        if cloud is not None:
            a["cloud"] = ax.scatter([], [], s=6, color=col, alpha=0.4, lw=0,
                                    label=None if per_target else "particles")
        artists.append(a)
    ellipses: list = []
    title = ax.set_title("")
    ax.legend(loc="upper left", fontsize="x-small", markerscale=2, ncol=2 if per_target else 1)

    def draw(k: int) -> list:
        pts = points[k]
        shown, n_inside = points_in_view(pts, (x0, x1, y0, y1), max_points)
        scatter.set_offsets(shown)
        for patch in ellipses:
            patch.remove()
        ellipses.clear()
        for t, a in enumerate(artists):
            a["est"].set_data(est[: k + 1, t, 0], est[: k + 1, t, 1])
            a["est_now"].set_data(est[k : k + 1, t, 0], est[k : k + 1, t, 1])
            if truth is not None:
                a["truth"].set_data(truth[: k + 1, t, 0], truth[: k + 1, t, 1])
                a["truth_now"].set_data(truth[k : k + 1, t, 0], truth[k : k + 1, t, 1])
            if cloud is not None:
                a["cloud"].set_offsets(cloud[k, :, t, :2])
            elif covs is not None and np.all(np.isfinite(covs[k, t])):
                ellipses.append(ax.add_patch(_ellipse(est[k, t, :2], covs[k, t, :2, :2])))
        title.set_text(
            f"{result.method}: scan {k + 1} of {n_scans}, {pts.shape[0]} points"
            + (f" ({n_inside} in view)" if n_inside != pts.shape[0] else "")
        )
        return []

    anim = FuncAnimation(fig, draw, frames=[int(k) for k in frames], blit=False, repeat=False)
    atomic_write(path, lambda tmp: anim.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi))
    return path

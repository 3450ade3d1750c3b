"""Figures of a tracking run: scan points, true and estimated trajectories, last particle cloud;
for several targets, one colour per target and the GOSPA per scan.

Pure functions: arrays (or a :class:`~smcmc.tracking.result.TrackResult`) and a path in, a file out.
They draw on a :class:`matplotlib.figure.Figure` with the Agg canvas and never touch
``matplotlib.pyplot``, so they change no global state and need no display.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from matplotlib.ticker import MaxNLocator

from smcmc.atomic import atomic_write, check_output_path

if TYPE_CHECKING:
    from smcmc.tracking.result import TrackResult

#: Half-width of the covariance ellipse drawn when there are no particles, in standard deviations.
ELLIPSE_SIGMAS = 2.0


def check_figure_path(path: str | Path, flag: str = "--plot", writable: bool = False) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` if matplotlib can write its format (and,
    with ``writable``, if a file can be created there: :func:`smcmc.atomic.check_output_path`).

    Raises
    ------
    ValueError
        The suffix is missing or names no format matplotlib supports (``.png``, ``.pdf``,
        ``.svg``, ...), or the folder does not accept the file; the message starts with
        ``flag``.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise ValueError(
            f"{flag}: figure file must end in one of "
            f"{', '.join('.' + f for f in sorted(supported))}; got {path.name!r}"
        )
    if writable:
        check_output_path(path, flag)
    return path


def plot_track(
    path: str | Path,
    scans: Sequence[np.ndarray],
    estimates: np.ndarray,
    *,
    truth: np.ndarray | None = None,
    particles: np.ndarray | None = None,
    covariance: np.ndarray | None = None,
    method: str | None = None,
    mean_rmse: float | None = None,
    dpi: int = 120,
) -> Path:
    """Save a figure of one tracking run.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix chooses the format (``.png`` recommended).
    scans : sequence of ndarray
        ``scans[k]`` is the ``(M_k, 2)`` array of points of scan ``k + 1``. Every scan is drawn
        in light grey, the last one darker.
    estimates : ndarray, shape (T, 4)
        Estimated states; their positions form the estimated trajectory.
    truth : ndarray, shape (T, 4), optional
        True states, drawn as the true trajectory.
    particles : ndarray, shape (N_p, 4), optional
        The particle cloud (or kept chain states) of the last scan.
    covariance : ndarray, shape (4, 4), optional
        Posterior covariance of the last scan, drawn as a ``2 sigma`` ellipse of the position
        when there are no particles (the Kalman filter's case).
    method : str, optional
        Method name for the title.
    mean_rmse : float, optional
        Position RMSE averaged over scans, for the title.
    dpi : int
        Resolution of raster formats.

    Returns
    -------
    Path
        ``path``, written atomically (no reader sees half a file).

    Notes
    -----
    The axes are zoomed on the trajectories and the particles rather than on the whole clutter
    region, where the paper's target (a 30-unit track in a 200-unit square) would be a speck.
    """
    path = check_figure_path(path)
    est = np.asarray(estimates, dtype=float)
    fig = Figure(figsize=(7.0, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()

    earlier = [np.asarray(s, dtype=float).reshape(-1, 2) for s in scans[:-1]]
    earlier = [s for s in earlier if s.size]
    if earlier:
        pts = np.concatenate(earlier)
        # Rasterized: tens of thousands of markers would make vector formats huge.
        ax.scatter(pts[:, 0], pts[:, 1], s=2, c="0.85", lw=0, rasterized=True, label="scan points")
    if len(scans):
        last = np.asarray(scans[-1], dtype=float).reshape(-1, 2)
        if last.size:
            ax.scatter(
                last[:, 0],
                last[:, 1],
                s=3,
                c="0.55",
                lw=0,
                rasterized=True,
                label=f"scan {len(scans)} points",
            )

    extent = [est[:, :2]]
    if truth is not None:
        tr = np.asarray(truth, dtype=float)
        ax.plot(tr[:, 0], tr[:, 1], "-o", color="black", ms=3, lw=1.2, label="truth")
        extent.append(tr[:, :2])
    ax.plot(est[:, 0], est[:, 1], "-x", color="tab:red", ms=4, lw=1.2, label="estimate")
    if particles is not None:
        cloud = np.asarray(particles, dtype=float)
        ax.scatter(
            cloud[:, 0],
            cloud[:, 1],
            s=4,
            c="tab:blue",
            alpha=0.35,
            lw=0,
            label=f"particles, scan {est.shape[0]}",
        )
        extent.append(cloud[:, :2])
    elif covariance is not None:
        ellipse = _ellipse(est[-1, :2], np.asarray(covariance, dtype=float)[:2, :2])
        ax.add_patch(ellipse)
        extent.append(est[-1:, :2] + np.array([[-1.0, -1.0], [1.0, 1.0]]) * ellipse.width / 2)

    _zoom(ax, np.concatenate(extent))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    rmse = "n/a" if mean_rmse is None or not math.isfinite(mean_rmse) else f"{mean_rmse:.4g}"
    ax.set_title(f"{method or 'track'}: mean position RMSE {rmse}")
    ax.legend(loc="best", fontsize="small", markerscale=2)
    fmt = path.suffix.lower().lstrip(".")
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi))
    return path


def plot_result(path: str | Path, result: TrackResult, scans: Sequence[np.ndarray]) -> Path:
    """:func:`plot_track` of a :class:`~smcmc.tracking.result.TrackResult` and the scans it tracked;
    :func:`plot_multi_track` for a result of ``K`` targets (the ``(T, K, 4)`` layout)."""
    particles = None if result.particles is None else result.particles[-1]
    if np.ndim(result.estimates) == 3:
        gospa = None if result.truth is None or result.gospa_cutoff is None else result.gospa()
        return plot_multi_track(
            path,
            scans,
            result.estimates,
            truth=result.truth,
            particles=particles,
            gospa=gospa,
            cutoff=result.gospa_cutoff,
            label_swaps=result.label_swaps,
            method=result.method,
        )
    return plot_track(
        path,
        scans,
        result.estimates,
        truth=result.truth,
        particles=particles,
        covariance=result.covariances[-1],
        method=result.method,
        mean_rmse=result.mean_rmse,
    )


def plot_multi_track(
    path: str | Path,
    scans: Sequence[np.ndarray],
    estimates: np.ndarray,
    *,
    truth: np.ndarray | None = None,
    particles: np.ndarray | None = None,
    gospa: dict[str, np.ndarray] | None = None,
    cutoff: float | None = None,
    label_swaps: int | None = None,
    method: str | None = None,
    dpi: int = 120,
) -> Path:
    """Save a figure of a run of ``K`` targets: trajectories above, GOSPA per scan below.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix chooses the format.
    scans : sequence of ndarray
        ``(M_k, 2)`` points per scan; the last scan's are drawn faintly.
    estimates : ndarray, shape (T, K, 4)
        Estimated states; target ``t``'s positions, a solid line in colour ``t``.
    truth : ndarray, shape (T, K, 4), optional
        True states; target ``t``'s trajectory dashed, in the colour of estimate ``t``.
    particles : ndarray, shape (N_p, K, 4), optional
        The last scan's samples, each target's in its colour.
    gospa : dict of ndarray (T,), optional
        :meth:`smcmc.TrackResult.gospa`: the distance per scan (a line, left axis) and
        its parts ``localisation``, ``missed`` and ``false`` (stacked, right axis; they sum
        to ``distance**p``). Without it the lower panel says there is no truth.
    cutoff : float, optional
        The GOSPA cut-off ``c``, for the panel's title.
    label_swaps : int, optional
        For the title.
    method : str, optional
        Method name for the title.
    dpi : int
        Resolution of raster formats.

    Returns
    -------
    Path
        ``path``, written atomically.
    """
    path = check_figure_path(path)
    est = np.asarray(estimates, dtype=float)
    if est.ndim != 3 or est.shape[-1] != 4:
        raise ValueError(f"estimates must have shape (T, K, 4), got {est.shape}")
    n_targets = est.shape[1]
    colours = matplotlib.colormaps["tab10"].colors
    fig = Figure(figsize=(7.0, 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_g = fig.subplots(2, 1, height_ratios=[3, 1.3])

    if len(scans):
        last = np.asarray(scans[-1], dtype=float).reshape(-1, 2)
        if last.size:
            ax.scatter(
                last[:, 0], last[:, 1], s=3, c="0.75", lw=0, rasterized=True,
                label=f"scan {len(scans)} points",
            )
    tr = None if truth is None else np.asarray(truth, dtype=float).reshape(est.shape)
    cloud = None if particles is None else np.asarray(particles, dtype=float)
    extent = [est[..., :2].reshape(-1, 2)]
    for t in range(n_targets):
        col = colours[t % len(colours)]
        if tr is not None:
            ax.plot(tr[:, t, 0], tr[:, t, 1], "--", color=col, lw=1.2,
                    label=f"truth {t}")
            extent.append(tr[:, t, :2])
        ax.plot(est[:, t, 0], est[:, t, 1], "-x", color=col, ms=4, lw=1.4,
                label=f"estimate {t}")
        if cloud is not None:
            ax.scatter(cloud[:, t, 0], cloud[:, t, 1], s=3, color=col, alpha=0.25, lw=0,
                       rasterized=True)
            extent.append(cloud[:, t, :2])
    _zoom(ax, np.concatenate(extent))
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    title = f"{method or 'track'}: {n_targets} targets"
    if gospa is not None:
        title += f", mean GOSPA {float(np.mean(gospa['distance'])):.4g}"
    if label_swaps is not None:
        title += f", {label_swaps} label swap{'s' if label_swaps != 1 else ''}"
    ax.set_title(title)
    ax.legend(loc="best", fontsize="small", markerscale=2, ncol=2)

    scan_no = np.arange(1, est.shape[0] + 1)
    if gospa is None:
        ax_g.text(0.5, 0.5, "no truth: no GOSPA", ha="center", va="center",
                  transform=ax_g.transAxes)
        ax_g.set_axis_off()
    else:
        parts = ("localisation", "missed", "false")
        right = ax_g.twinx()
        right.stackplot(
            scan_no, *[np.asarray(gospa[n], dtype=float) for n in parts],
            labels=[f"{n} (d^p)" for n in parts],
            colors=["tab:blue", "tab:orange", "tab:red"], alpha=0.3,
        )
        right.set_ylabel("parts, stacked (sum = distance^p)")
        ax_g.plot(scan_no, gospa["distance"], "-o", color="black", ms=3, lw=1.4,
                  label="GOSPA distance")
        ax_g.set_zorder(right.get_zorder() + 1)
        ax_g.patch.set_visible(False)
        ax_g.set_xlabel("scan")
        ax_g.set_ylabel("GOSPA distance")
        ax_g.set_ylim(bottom=0.0)
        right.set_ylim(bottom=0.0)
        cut = "" if cutoff is None else f" (c = {cutoff:.3g}, alpha = 2)"
        ax_g.set_title(f"GOSPA per scan{cut}", fontsize="medium")
        handles = ax_g.get_legend_handles_labels()
        more = right.get_legend_handles_labels()
        ax_g.legend(handles[0] + more[0], handles[1] + more[1], loc="best",
                    fontsize="x-small", ncol=2)
        ax_g.xaxis.set_major_locator(MaxNLocator(integer=True))
    fmt = path.suffix.lower().lstrip(".")
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi))
    return path


def _ellipse(center: np.ndarray, cov: np.ndarray) -> Ellipse:
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 0.0, None)
    angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
    width, height = 2.0 * ELLIPSE_SIGMAS * np.sqrt(vals[::-1])
    return Ellipse(
        tuple(center),
        width=float(width),
        height=float(height),
        angle=angle,
        fill=False,
        color="tab:blue",
        lw=1.2,
        label=f"{ELLIPSE_SIGMAS:g}-sigma ellipse, last scan",
    )


def _zoom(ax, xy: np.ndarray) -> None:
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    if xy.size == 0:
        return
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    # A square window: with equal aspect, a thin diagonal track would otherwise give a sliver.
    half = 0.5 * float(np.max(hi - lo)) * 1.15 + 1.0
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)


def plot_bench(path: str | Path, summary, slopes=None, title: str = "", dpi: int = 120) -> Path:
    """Seconds per scan against points per scan, every configuration, on log-log axes.

    Parameters
    ----------
    path : figure file (format from the suffix).
    summary : :func:`smcmc.bench.suite.summarise` table.
    slopes : optional configuration -> fitted log-log slope, shown in the legend.
    title : figure title (the machine, typically).
    """
    path = check_figure_path(path)
    fig = Figure(figsize=(8.5, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    markers = "os^vD<>ph*X"
    colours = matplotlib.colormaps["tab20"].colors
    for i, (name, g) in enumerate(summary.groupby("config", sort=False)):
        g = g.sort_values("points_per_scan")
        label = name
        if slopes is not None and name in slopes:
            label = f"{name} (slope {slopes[name]:.2f})"
        # The reference and the default are the two lines a reader looks for first.
        style = {"ls": "-", "lw": 1.2, "color": colours[(2 * i) % 20 + (i // 10) % 2]}
        if name == "standard":
            style = {"ls": ":", "lw": 2.2, "color": "black"}
        elif name == "fast":
            style = {"ls": "-", "lw": 2.8, "color": "tab:blue"}
        ax.plot(
            g["points_per_scan"], g["seconds_per_scan"], marker=markers[i % len(markers)],
            ms=5, label=label, **style,
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("mean points per scan M (clutter : target = 4 : 1)")
    ax.set_ylabel("seconds per scan (median over seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title, fontsize="small")
    ax.legend(loc="upper left", fontsize="x-small", ncol=2)
    fmt = path.suffix.lower().lstrip(".")
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight"))
    return path

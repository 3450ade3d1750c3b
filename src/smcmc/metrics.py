"""Accuracy and cost metrics of the paper's Section "Results"."""

from __future__ import annotations

import numpy as np


def position_rmse(estimates: np.ndarray, truth: np.ndarray, combine: str = "pooled") -> np.ndarray:
    r"""Position RMSE per scan over independent runs.

    Parameters
    ----------
    estimates, truth : array_like, shape (..., T, 4)
        Leading axes (if any) index independent runs; ``truth`` broadcasts against
        ``estimates``.
    combine : {"pooled", "paper"}
        ``"pooled"``: :math:`\sqrt{\mathrm{mean}_{runs, x, y} e^2}`, which for one run is the
        square root of the mean over x and y of the squared error. ``"paper"``: the paper's eq.
        (RMSE) per coordinate, :math:`\sqrt{\frac{1}{N_I}\sum_i (\hat X_i - X_i)^2}`, then the x and
        y values averaged.

    Returns
    -------
    ndarray, shape (T,)
    """
    err = np.asarray(estimates, dtype=float)[..., :2] - np.asarray(truth, dtype=float)[..., :2]
    sq = err.reshape(-1, err.shape[-2], 2) ** 2
    if combine == "pooled":
        return np.sqrt(sq.mean(axis=(0, 2)))
    if combine == "paper":
        return np.sqrt(sq.mean(axis=0)).mean(axis=1)
    raise ValueError(f"combine must be 'pooled' or 'paper', got {combine!r}")


def subsample_fraction(sample_sizes: np.ndarray, n_points: np.ndarray) -> float:
    r"""The paper's subsample fraction ``D`` (eq. for D, Section "Results").

    :math:`D = \frac{1}{T}\sum_k \frac{\sum_m (S_{m,k})_{JD} + (S_{m,k})_R}{2 N M_k}`.

    Parameters
    ----------
    sample_sizes : array_like, shape (T, N, 2)
        ``S`` of every joint draw (``[..., 0]``) and refinement (``[..., 1]``).
    n_points : array_like, shape (T,)
        ``M_k``.

    Notes
    -----
    Scans with ``M_k = 0`` have no likelihood to subsample and are left out of the average;
    ``nan`` if every scan is empty.
    """
    s = np.asarray(sample_sizes, dtype=float)
    m = np.asarray(n_points, dtype=float)
    keep = m > 0
    if not np.any(keep):
        return float("nan")
    per_scan = s[keep].sum(axis=(1, 2)) / (2.0 * s.shape[1] * m[keep])
    return float(per_scan.mean())

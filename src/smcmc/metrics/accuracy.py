"""Accuracy and cost metrics of the paper's Section "Results", and calibration metrics: one
run's (or many runs') estimates against the truth, target by target."""

from __future__ import annotations

import numpy as np

from smcmc import _validation as v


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


def assigned_position_rmse(estimates: np.ndarray, truth: np.ndarray) -> np.ndarray:
    r"""Position RMSE per scan of ``K`` targets, each scan's estimates matched to the true
    targets by the optimal assignment.

    At scan ``k`` the permutation :math:`\pi_k` minimising :math:`\sum_t \|\hat p_{k,\pi_k(t)} -
    p_{k,t}\|^2` (``scipy.optimize.linear_sum_assignment``) pairs estimates with targets, and
    :math:`\mathrm{RMSE}_k = \sqrt{\frac{1}{2K} \sum_t \|\hat p_{k,\pi_k(t)} - p_{k,t}\|^2}`:
    the square root of the mean over targets and over x and y of the squared error. A label
    swap costs nothing here (:func:`smcmc.metrics.label_swaps` counts them); for
    ``K = 1`` this is :func:`position_rmse` of one run.

    Parameters
    ----------
    estimates, truth : array_like, shape (T, K, 4)

    Returns
    -------
    ndarray, shape (T,)
    """
    from scipy.optimize import linear_sum_assignment

    est = np.asarray(estimates, dtype=float)
    tru = np.asarray(truth, dtype=float)
    if est.ndim != 3 or est.shape[-1] != 4:
        raise ValueError(f"estimates must have shape (T, K, 4), got {est.shape}")
    if tru.shape != est.shape:
        raise ValueError(f"truth must have the shape of estimates {est.shape}, got {tru.shape}")
    out = np.empty(est.shape[0])
    for k in range(est.shape[0]):
        d = est[k, None, :, :2] - tru[k, :, None, :2]
        cost = (d**2).sum(axis=-1)  # (truth target, estimate)
        rows, cols = linear_sum_assignment(cost)
        out[k] = np.sqrt(cost[rows, cols].sum() / (2.0 * est.shape[1]))
    return out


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


# --- calibration ------------------------------------------------------------------------------

#: Relative eigenvalue floor below which a covariance counts as singular (``nan`` NEES): far
#: below any sampling noise, far above rounding of a rank-deficient sample covariance.
SINGULAR_RCOND = 1e-12


def _state_arrays(
    estimates: np.ndarray, covariances: np.ndarray | None, truth: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Validate ``(..., T, 4)`` estimates and truth and ``(..., T, 4, 4)`` covariances."""
    est = _finite("estimates", estimates)
    tru = _finite("truth", truth)
    if est.ndim < 2 or est.shape[-1] != 4:
        raise ValueError(f"estimates must have shape (..., T, 4), got {est.shape}")
    if tru.shape != est.shape:
        raise ValueError(f"truth must have the shape of estimates {est.shape}, got {tru.shape}")
    if covariances is None:
        return est, None, tru
    cov = _finite("covariances", covariances)
    if cov.shape != (*est.shape, 4):
        raise ValueError(
            f"covariances must have shape {(*est.shape, 4)} (estimates' plus 4), got {cov.shape}"
        )
    return est, cov, tru


def _finite(name: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values (found NaN or infinity)")
    return arr


def _mahalanobis(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """``err^T cov^{-1} err`` over the leading axes; ``nan`` where ``cov`` is singular."""
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    eig = np.linalg.eigvalsh(sym)
    singular = ~(eig[..., 0] > SINGULAR_RCOND * np.abs(eig[..., -1]))
    safe = np.where(singular[..., None, None], np.eye(cov.shape[-1]), sym)
    sol = np.linalg.solve(safe, err[..., None])[..., 0]
    out = np.einsum("...i,...i->...", err, sol)
    return np.where(singular, np.nan, out)


def nees(estimates: np.ndarray, covariances: np.ndarray, truth: np.ndarray) -> np.ndarray:
    r"""Normalised estimation error squared of the 4-D state, per scan.

    :math:`\epsilon_k = (x_k - m_k)^\top C_k^{-1} (x_k - m_k)` with the true state :math:`x_k`,
    the posterior mean :math:`m_k` and covariance :math:`C_k`. If the truth is distributed as
    the filter's posterior (a calibrated filter), :math:`E[\epsilon_k] = \mathrm{tr}(I_4) = 4`
    whatever the posterior's shape, and :math:`\epsilon_k \sim \chi^2_4` when it is Gaussian.
    A mean above 4 means overconfident covariances (too small), below 4 underconfident.

    Parameters
    ----------
    estimates : array_like, shape (..., T, 4)
        Posterior means; leading axes (if any) index independent runs.
    covariances : array_like, shape (..., T, 4, 4)
        Posterior covariances.
    truth : array_like, shape (..., T, 4)
        True states.

    Returns
    -------
    ndarray, shape (..., T)
        ``nan`` where the covariance is singular or not positive definite (smallest eigenvalue
        at most :data:`SINGULAR_RCOND` times the largest, e.g. the sample covariance of a chain that
        never moved): no finite value is right there, and a pseudo-inverse would report the
        most overconfident posterior as perfectly calibrated (error components outside its
        range would be ignored). Average with ``np.nanmean`` and count the ``nan``.

    Raises
    ------
    ValueError
        Non-finite values or shapes that do not match, naming the argument.
    """
    est, cov, tru = _state_arrays(estimates, covariances, truth)
    return _mahalanobis(tru - est, cov)


def position_coverage(
    estimates: np.ndarray,
    covariances: np.ndarray,
    truth: np.ndarray,
    levels: float | tuple[float, ...] = (0.5, 0.9),
) -> np.ndarray:
    r"""Whether the true position lies in the Gaussian credible ellipse of each scan.

    The ellipse of level :math:`\alpha` is
    :math:`\{p : (p - \mu_k)^\top P_k^{-1} (p - \mu_k) \le \chi^2_2(\alpha)\}`, with
    :math:`\mu_k` and :math:`P_k` the position part (first two components) of the posterior
    mean and covariance, and :math:`\chi^2_2(\alpha)` the :math:`\alpha` quantile of the
    chi-square distribution with 2 degrees of freedom (``scipy.stats.chi2(2).ppf``). The mean
    over scans and runs is the *coverage*; a calibrated filter with a near-Gaussian posterior
    has coverage :math:`\alpha`. Overconfidence shows as coverage below the level.

    Parameters
    ----------
    estimates, covariances, truth : array_like
        As in :func:`nees`: ``(..., T, 4)``, ``(..., T, 4, 4)``, ``(..., T, 4)``.
    levels : float or tuple of float
        Credible levels in (0, 1).

    Returns
    -------
    ndarray of bool, shape (len(levels), ..., T)
        ``out[j]`` for ``levels[j]`` (a float ``levels`` still gives a leading axis of 1).
        A singular position block (a collapsed posterior) covers nothing: ``False``.

    Raises
    ------
    ValueError
        Bad shapes, non-finite values, or a level outside (0, 1).
    """
    from scipy.stats import chi2

    est, cov, tru = _state_arrays(estimates, covariances, truth)
    lv = np.atleast_1d(np.asarray(levels, dtype=float))
    if lv.ndim != 1 or lv.size == 0 or not np.all((lv > 0.0) & (lv < 1.0)):
        raise ValueError(f"levels must be numbers in (0, 1), got {levels!r}")
    d2 = _mahalanobis(tru[..., :2] - est[..., :2], cov[..., :2, :2])
    radius = chi2(2).ppf(lv).reshape((-1,) + (1,) * d2.ndim)
    # nan (singular) compares False: a degenerate ellipse has no area to hold the truth.
    return d2[None] <= radius


def lost_track(
    estimates: np.ndarray,
    truth: np.ndarray,
    meas_cov: np.ndarray,
    multiple: float = 5.0,
    skip: int = 3,
) -> np.ndarray | bool:
    r"""Whether a run lost the target: the lost-track indicator averaged into the lost-track rate.

    A run has *lost track* if at any scan index ``k >= skip`` (0-based) the position error
    :math:`\|\hat p_k - p_k\|` exceeds ``multiple`` times :math:`\sqrt{\lambda_{\max}(\Sigma)}`,
    the largest measurement standard deviation. With the defaults: an error of more than 5
    measurement sds after the first three scans (during which the filter is still converging
    from the prior). An error that size is far outside any posterior a tracker that follows
    the target's points can hold (the posterior sd of the position is below
    :math:`\sigma_z`), so the estimate follows something else: a decoy, clutter, or nothing.
    The *lost-track rate* of a method is the mean of this flag over independent runs. If
    ``skip >= T`` no scan is checked and the result is ``False``.

    Parameters
    ----------
    estimates, truth : array_like, shape (..., T, 4) or (..., T, 2)
        Estimated and true states (only the position, the first two components, is used);
        leading axes index independent runs.
    meas_cov : array_like, shape (2, 2)
        The measurement covariance :math:`\Sigma` of the target points.
    multiple : float
        Threshold in measurement sds (> 0).
    skip : int
        First scan index checked (>= 0).

    Returns
    -------
    bool or ndarray of bool, shape (...)
        One flag per run; a plain ``bool`` for a single run.
    """
    est = _finite("estimates", estimates)
    tru = _finite("truth", truth)
    if est.ndim < 2 or est.shape[-1] not in (2, 4):
        raise ValueError(f"estimates must have shape (..., T, 4) or (..., T, 2), got {est.shape}")
    if tru.shape != est.shape:
        raise ValueError(f"truth must have the shape of estimates {est.shape}, got {tru.shape}")
    cov = v.spd_matrix("meas_cov", meas_cov, 2)
    multiple = v.positive_float("multiple", multiple)
    skip = v.nonnegative_int("skip", skip)
    sd = float(np.sqrt(np.linalg.eigvalsh(cov)[-1]))
    err = np.linalg.norm(est[..., skip:, :2] - tru[..., skip:, :2], axis=-1)
    lost = np.any(err > multiple * sd, axis=-1)
    return bool(lost) if lost.ndim == 0 else lost

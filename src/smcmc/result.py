"""What :func:`smcmc.track` returns, and the one helper that makes results JSON-ready."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class TrackResult:
    """What a filter run returns.

    Attributes
    ----------
    method : str
    estimates : ndarray (T, 4)
        Posterior mean of ``x_k`` per scan (for the MCMC methods, the mean of the kept samples).
    covariances : ndarray (T, 4, 4)
        Posterior covariance per scan (sample covariance of the kept samples for MCMC).
    particles : ndarray (T, N_p, 4) or None
        Every scan's samples: the ``N - N_burn`` kept chain states for the MCMC methods, the
        resampled particles for the bootstrap filter, ``None`` for the Kalman filter.
    truth : ndarray (T, 4) or None
    rmse : ndarray (T,) or None
        Position RMSE per scan: square root of the mean over x and y of the squared error.
    n_points : ndarray (T,)
        ``M_k`` per scan.
    likelihood_evaluations : int
        Terms ``l_i`` really evaluated (cached values reused are not counted again).
    subsample_fraction : float
        The paper's ``D``; 1.0 for full-data methods.
    acceptance : dict
        Acceptance rate per move type (``"joint"``, ``"refine"``), empty for non-MCMC methods.
    seconds : float
        Wall time of the filtering loop (includes compilation on the first call in a process).
    diagnostics : dict
        Method-specific extras (e.g. effective sample sizes, subsample statistics).
    options : dict
        The method's options as used, defaults filled in.
    """

    method: str
    estimates: np.ndarray
    covariances: np.ndarray
    particles: np.ndarray | None
    truth: np.ndarray | None
    rmse: np.ndarray | None
    n_points: np.ndarray
    likelihood_evaluations: int
    subsample_fraction: float
    acceptance: dict[str, float]
    seconds: float
    diagnostics: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def mean_rmse(self) -> float | None:
        """RMSE averaged over scans, or ``None`` without truth."""
        return None if self.rmse is None else float(np.mean(self.rmse))

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: the keys the command line's ``--json`` prints."""
        return {
            "method": self.method,
            "rmse": self.mean_rmse,
            "subsample_fraction": self.subsample_fraction,
            "likelihood_evaluations": self.likelihood_evaluations,
            "seconds": self.seconds,
            "acceptance": self.acceptance,
            "n_steps": int(self.n_points.size),
            "mean_points_per_scan": float(self.n_points.mean()) if self.n_points.size else 0.0,
            "options": to_jsonable(self.options),
            **{k: to_jsonable(val) for k, val in self.diagnostics.items() if _is_summary(val)},
        }


def _is_summary(val: Any) -> bool:
    # Arrays (per-move sample sizes, ESS per scan) stay in ``diagnostics``; the summary keeps
    # scalars and small dicts so that its keys do not depend on the problem's size.
    return not isinstance(val, np.ndarray)


def to_jsonable(val: Any, strict: bool = False) -> Any:
    """Plain Python values (dicts, lists, floats, ints) for nested numpy arrays and scalars.

    With ``strict``, also what a strict JSON parser accepts: keys as strings, and NaN and
    infinities (which JSON does not have) as ``None``. The one JSON helper of the package: the
    command line's ``--json``, the task records and the benchmark files all use it.
    """
    if isinstance(val, dict):
        return {(str(k) if strict else k): to_jsonable(x, strict) for k, x in val.items()}
    if isinstance(val, (list, tuple)):
        return [to_jsonable(x, strict) for x in val]
    if isinstance(val, np.ndarray):
        return to_jsonable(val.tolist(), strict)
    if isinstance(val, np.generic):
        val = val.item()
    if strict and isinstance(val, float) and not math.isfinite(val):
        return None
    return val

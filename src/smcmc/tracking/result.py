"""What :func:`smcmc.track` returns, and the one helper that makes results JSON-ready."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smcmc.metrics import target_sets as mtm

#: Default GOSPA cut-off ``c`` of :meth:`TrackResult.gospa`, in measurement standard deviations
#: (the largest over the targets). The same line :func:`smcmc.metrics.lost_track` draws: an
#: estimate that follows its target has a position error well below one measurement sd (the
#: posterior sd of the position is below sigma_z), so it is never cut off, while one more than
#: 5 sds away follows something else (clutter, the other target, nothing) and is counted as a
#: missed target plus a false estimate, c^p / 2 each, rather than by how far it strayed.
GOSPA_CUTOFF_SDS = 5.0


@dataclass(frozen=True)
class TrackResult:
    """What a filter run returns.

    One target keeps the layout of the paper's filter: ``estimates`` ``(T, 4)``, ``covariances``
    ``(T, 4, 4)``, ``particles`` ``(T, N_p, 4)``, ``truth`` ``(T, 4)``. ``K`` targets (a
    :class:`~smcmc.models.MultiTargetLikelihood` with ``K > 1``) add a target axis after
    the scan (and sample) axis: ``(T, K, 4)``, ``(T, K, 4, 4)`` (one covariance per target:
    the cross-target covariances are not summarised), ``(T, N_p, K, 4)`` and ``(T, K, 4)``.
    Target ``t`` of the estimates is the chain's block ``t``, started from the prior's target
    ``t``; nothing forces it to stay on truth's target ``t`` (:attr:`label_swaps`).

    Attributes
    ----------
    method : str
    estimates : ndarray (T, 4) or (T, K, 4)
        Posterior mean of ``x_k`` per scan (for the MCMC methods, the mean of the kept samples).
    covariances : ndarray (T, 4, 4) or (T, K, 4, 4)
        Posterior covariance per scan, per target for ``K`` (sample covariance of the kept
        samples for MCMC).
    particles : ndarray (T, N_p, 4), (T, N_p, K, 4) or None
        Every scan's samples: the ``N - N_burn`` kept chain states for the MCMC methods, the
        resampled particles for the bootstrap filter, ``None`` for the Kalman filter.
    truth : ndarray (T, 4), (T, K, 4) or None
    rmse : ndarray (T,) or None
        Position RMSE per scan: square root of the mean over x and y of the squared error. For
        ``K`` targets, the mean is also over the targets, after the optimal assignment of the
        scan's estimates to the true targets (:func:`smcmc.metrics.assigned_position_rmse`),
        so that a label swap does not count as an error.
    n_points : ndarray (T,)
        ``M_k`` per scan.
    likelihood_evaluations : int
        Terms ``l_i`` really evaluated (cached values reused are not counted again).
    subsample_fraction : float
        The paper's ``D``; 1.0 for full-data methods.
    acceptance : dict
        Acceptance rate per move type (``"joint"``, ``"refine"``; for ``K`` targets also
        ``"block_draw"``, the per-target joint draws), empty for non-MCMC methods.
    seconds : float
        Wall time of the filtering loop (includes compilation on the first call in a process).
    diagnostics : dict
        Method-specific extras (e.g. effective sample sizes, subsample statistics). In the
        ``(T, K, 4)`` layout :func:`smcmc.track` adds ``measurement_sd``, ``(K,)``: each
        target's largest measurement standard deviation, from which :attr:`gospa_cutoff` is
        derived.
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

    @property
    def n_targets(self) -> int:
        """``K``, the number of targets tracked (1 for the one-target layout)."""
        return int(self.estimates.shape[1]) if self._per_target else 1

    @property
    def _per_target(self) -> bool:
        # The (T, K, 4) layout: K > 1, or one target given as a (1, 4) prior.
        return np.ndim(self.estimates) == 3

    @property
    def gospa_cutoff(self) -> float | None:
        """The default cut-off ``c`` of :meth:`gospa`: :data:`GOSPA_CUTOFF_SDS` times the
        largest measurement standard deviation of the targets (``diagnostics
        ["measurement_sd"]``, recorded by :func:`smcmc.track` in the ``(T, K, 4)`` layout);
        ``None`` if the result does not record it."""
        sd = self.diagnostics.get("measurement_sd")
        if sd is None or np.size(sd) == 0:
            return None
        return GOSPA_CUTOFF_SDS * float(np.max(sd))

    def gospa(self, c: float | None = None, p: float = 2.0) -> dict[str, np.ndarray] | None:
        """GOSPA (``alpha = 2``) of every scan's estimates against the truth.

        Parameters
        ----------
        c : float, optional
            Cut-off distance; default :attr:`gospa_cutoff` (5 measurement sds). A result that
            does not record its measurement sds (one target) needs ``c``.
        p : float
            Order (>= 1).

        Returns
        -------
        dict of ndarray (T,) or None
            ``distance``, ``localisation``, ``missed`` and ``false`` per scan
            (:func:`smcmc.metrics.gospa_series`; ``distance**p`` is the sum of the
            other three); ``None`` without truth.
        """
        if self.truth is None:
            return None
        if c is None:
            c = self.gospa_cutoff
            if c is None:
                raise ValueError(
                    "c: this result records no measurement sd to derive the GOSPA cut-off from "
                    "(one-target results do not); pass c"
                )
        return mtm.gospa_series(self.truth, self.estimates, c, p)

    @property
    def label_swaps(self) -> int | None:
        """Scans at which the optimal assignment of estimates to true targets changed from the
        previous scan's (:func:`smcmc.metrics.label_swaps`); 0 for one target,
        ``None`` without truth."""
        if self.truth is None:
            return None
        return mtm.label_swaps(self.truth, self.estimates)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: the keys the command line's ``--json`` prints.

        For ``K`` targets (the ``(T, K, 4)`` layout) it adds ``n_targets``, ``gospa`` (the
        means over scans of the distance and of each part of :meth:`gospa` at the default
        cut-off, and that ``c``), ``label_swaps`` and ``assigned_rmse`` (per target, the
        position RMSE over the scans after the optimal assignment,
        :func:`smcmc.metrics.assigned_rmse`); the last three are ``None``
        without truth. The one-target summary has none of these keys.
        """
        out = {
            "method": self.method,
            "rmse": self.mean_rmse,
            "subsample_fraction": self.subsample_fraction,
            "likelihood_evaluations": self.likelihood_evaluations,
            "seconds": self.seconds,
            "acceptance": self.acceptance,
            "n_steps": int(self.n_points.size),
            "mean_points_per_scan": float(self.n_points.mean()) if self.n_points.size else 0.0,
            "options": to_jsonable(self.options),
        }
        if self._per_target:
            out.update(self._multi_target_summary())
        out.update(
            {k: to_jsonable(val) for k, val in self.diagnostics.items() if _is_summary(val)}
        )
        return out

    def _multi_target_summary(self) -> dict[str, Any]:
        c = self.gospa_cutoff
        series = None if c is None else self.gospa(c)
        gospa = None
        if series is not None:
            gospa = {name: float(np.mean(val)) for name, val in series.items()}
            gospa["c"] = c
        truth = self.truth
        return {
            "n_targets": self.n_targets,
            "gospa": gospa,
            "label_swaps": self.label_swaps,
            "assigned_rmse": None
            if truth is None
            else mtm.assigned_rmse(truth, self.estimates).tolist(),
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

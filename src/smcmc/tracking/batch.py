"""``track``: the one entry point to every filter.

The Python layer validates and prepares arrays; the compiled kernels in :mod:`smcmc.kernels`
trust what they get. Each scan draws its randomness from its own child seed stream
(:mod:`smcmc.seeds`), so a result depends only on the seed, never on what ran before it. The
methods live in :mod:`smcmc.filters`, one module each, as per-scan steps
(:class:`smcmc.filters.common.Stepper`): :func:`track` runs them over every scan, and
:class:`smcmc.tracking.streaming.Tracker` one scan at a time, with the same numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits, seeds
from smcmc.data.scenario import Scenario
from smcmc.filters import registry
from smcmc.metrics.accuracy import assigned_position_rmse, position_rmse
from smcmc.models.base import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.tracking.problem import Problem, make_problem, n_targets_of
from smcmc.tracking.result import TrackResult

#: The methods that track ``K > 1`` targets (a :class:`~smcmc.models.MultiTargetLikelihood`
#: of several targets); :func:`track` refuses the others before running. A method that learns
#: to track several targets adds its name here.
MULTI_TARGET_METHODS = frozenset({"standard", "subsampled", "delayed"})


def track(
    scenario: Scenario | None = None,
    method: str = "standard",
    seed: seeds.SeedLike = 0,
    n_iter: int = 500,
    n_burn: int = 125,
    *,
    scans: Sequence[np.ndarray] | None = None,
    model: TrackingModel | None = None,
    prior_mean: np.ndarray | None = None,
    prior_cov: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    times: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    **options: Any,
) -> TrackResult:
    """Filter a sequence of scans.

    Parameters
    ----------
    scenario : Scenario, optional
        A simulated or loaded problem. Alternatively pass ``scans``, ``model``, ``prior_mean``
        and ``prior_cov`` (and optionally ``truth`` and ``times``) for your own data.
    method : {"standard", "subsampled", "delayed", "bootstrap", "kalman"}
        ``"standard"``: sequential MCMC on the full data (Algorithm 1). ``"subsampled"``:
        adaptive subsampling; ``variant="fast"`` (default) screens each proposal with a
        second-order Taylor surrogate (delayed acceptance) and decides the correction by
        subsampling with an exactly summed stratum, ``variant="paper"`` is the paper's
        Algorithms 2 and 3 exactly. ``"delayed"``: exact delayed acceptance with the same
        surrogate, the correction on the full data. ``"bootstrap"``: bootstrap particle filter
        (option ``n_particles``, default 500). ``"kalman"``: exact Kalman filter on the scan
        mean, valid only when ``lambda_clutter == 0``.
    seed : int, SeedSequence or Generator
        Same seed, same numbers.
    n_iter, n_burn : int
        MH iterations per scan ``N`` and burn-in ``N_burn`` (``0 <= n_burn < n_iter``);
        ``N - N_burn`` samples are kept and become the next scan's particles.
    progress : callable, optional
        Called with the number of scans done after each scan.
    **options
        Method options, as each method declares them (:func:`smcmc.filters.declared_options`;
        the README's options table lists them all): ``proposal_cov`` for the MCMC methods,
        ``delta``, ``gamma``, ``p``, ``cache``, ``audit`` and per variant ``bound`` or the
        surrogate's options for ``"subsampled"``, ``n_particles`` for ``"bootstrap"``,
        ``newton`` for ``"laplace"``. Unknown options, and options of the other variant, are
        an error.

    Several targets: pass a model whose measurement is a
    :class:`~smcmc.models.MultiTargetLikelihood` of ``K`` targets, ``prior_mean`` of shape
    ``(K, 4)``, ``prior_cov`` ``(4, 4)`` or ``(K, 4, 4)`` and ``truth`` ``(T, K, 4)``; only the
    methods of :data:`MULTI_TARGET_METHODS` take ``K > 1``. The result's arrays gain a target
    axis (:class:`~smcmc.tracking.result.TrackResult`).

    Returns
    -------
    TrackResult
    """
    _check_truth_targets(scenario, model, truth)
    problem = make_problem(scenario, scans, model, prior_mean, prior_cov, truth, times)
    spec = registry.method(method)
    check_method_targets(method, problem.model)
    n_iter, n_burn = check_iterations(n_iter, n_burn)
    opts = registry.resolve_options(method, dict(options), problem)
    # Sizes against the memory they imply (smcmc.limits), before anything is allocated.
    limits.check_track(problem.n_points, method, n_iter, int(n_burn), opts,
                       n_targets=problem.n_targets)
    base = seeds.root(seed)
    tick = progress if progress is not None else (lambda k: None)
    start = time.perf_counter()
    out = spec.runner(problem, base, n_iter, int(n_burn), opts, tick)
    seconds = time.perf_counter() - start
    est = out["estimates"]
    diagnostics = out.get("diagnostics", {})
    if est.ndim == 2:
        rmse = None if problem.truth is None else position_rmse(est, problem.truth)
    else:
        # The (T, K, 4) layout: RMSE after the optimal assignment per scan, and the targets'
        # measurement sds that set the default GOSPA cut-off (TrackResult.gospa_cutoff).
        rmse = None
        if problem.truth is not None:
            rmse = assigned_position_rmse(est, problem.truth.reshape(est.shape))
        diagnostics = {**diagnostics, "measurement_sd": _measurement_sds(problem)}
    return TrackResult(
        method=method,
        estimates=est,
        covariances=out["covariances"],
        particles=out.get("particles"),
        truth=problem.truth,
        rmse=rmse,
        n_points=problem.n_points,
        likelihood_evaluations=int(out["evaluations"]),
        subsample_fraction=float(out.get("subsample_fraction", 1.0)),
        acceptance=out.get("acceptance", {}),
        seconds=seconds,
        diagnostics=diagnostics,
        options=opts,
    )


def check_method_targets(method: str, model: TrackingModel) -> None:
    """Only the methods of :data:`MULTI_TARGET_METHODS` take ``K > 1`` targets, or a
    :class:`~smcmc.models.MultiTargetLikelihood` at all; ``ValueError`` otherwise."""
    if method in MULTI_TARGET_METHODS:
        return
    allowed = ", ".join(sorted(MULTI_TARGET_METHODS))
    k = n_targets_of(model)
    if k > 1:
        raise ValueError(
            f"method {method!r} tracks one target; with K targets use one of: {allowed} "
            f"(the model has K = {k})"
        )
    if isinstance(model.measurement, MultiTargetLikelihood):
        # One target as a superposition model: these methods' kernels take the one-target
        # measurement models only.
        raise ValueError(
            f"method {method!r} takes the one-target measurement models; a "
            f"MultiTargetLikelihood (here of one target) needs one of: {allowed}"
        )


def check_iterations(n_iter: Any, n_burn: Any) -> tuple[int, int]:
    """``n_iter`` and ``n_burn`` as ints, ``0 <= n_burn < n_iter``; ``ValueError`` otherwise."""
    n_iter = v.positive_int("n_iter", n_iter)
    n_burn = v.nonnegative_int("n_burn", n_burn)
    if n_burn >= n_iter:
        raise ValueError(f"n_burn must be < n_iter ({n_iter}), got {n_burn}")
    return n_iter, int(n_burn)


def _check_truth_targets(scenario, model, truth) -> None:
    """``truth`` must hold as many targets as the model tracks; the rest of its checks are
    :func:`smcmc.tracking.problem.make_problem`'s."""
    if model is None and isinstance(scenario, Scenario):
        model = scenario.model
    if truth is None and isinstance(scenario, Scenario):
        truth = scenario.truth
    if truth is None or not isinstance(model, TrackingModel):
        return
    try:
        shape = np.shape(truth)
    except ValueError:  # ragged: make_problem says what is wrong
        return
    k = n_targets_of(model)
    if (len(shape) == 3 and shape[1] != k) or (k > 1 and len(shape) == 2):
        got = shape[1] if len(shape) == 3 else 1
        raise ValueError(
            f"truth must hold the states of the model's K = {k} targets, shape (T, {k}, 4); "
            f"got shape {shape} ({got} target{'s' if got != 1 else ''})"
        )


def _measurement_sds(problem: Problem) -> np.ndarray:
    """Each target's largest measurement standard deviation, ``(K,)``."""
    meas = problem.model.measurement
    covs = getattr(meas, "meas_covs", None)
    if covs is None:
        covs = np.asarray(meas.meas_cov)[None]
    covs = np.broadcast_to(covs, (problem.n_targets, 2, 2))
    return np.sqrt(np.linalg.eigvalsh(covs)[:, -1])

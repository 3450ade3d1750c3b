"""``track``: the one entry point to every filter.

The Python layer validates and prepares arrays; the compiled kernels in :mod:`smcmc.kernels`
trust what they get. Each scan draws its randomness from its own child seed stream
(:mod:`smcmc.seeds`), so a result depends only on the seed, never on what ran before it. The
methods live in :mod:`smcmc.filters`, one module each.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits, seeds
from smcmc.filters import registry
from smcmc.metrics import position_rmse
from smcmc.models import TrackingModel
from smcmc.problem import make_problem
from smcmc.result import TrackResult
from smcmc.scenario import Scenario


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

    Returns
    -------
    TrackResult
    """
    problem = make_problem(scenario, scans, model, prior_mean, prior_cov, truth, times)
    spec = registry.method(method)
    n_iter = v.positive_int("n_iter", n_iter)
    n_burn = v.nonnegative_int("n_burn", n_burn)
    if n_burn >= n_iter:
        raise ValueError(f"n_burn must be < n_iter ({n_iter}), got {n_burn}")
    opts = registry.resolve_options(method, dict(options), problem)
    # Sizes against the memory they imply (smcmc.limits), before anything is allocated.
    limits.check_track(problem.n_points, method, n_iter, int(n_burn), opts)
    base = seeds.root(seed)
    tick = progress if progress is not None else (lambda k: None)
    start = time.perf_counter()
    out = spec.runner(problem, base, n_iter, int(n_burn), opts, tick)
    seconds = time.perf_counter() - start
    est = out["estimates"]
    rmse = None if problem.truth is None else position_rmse(est, problem.truth)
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
        diagnostics=out.get("diagnostics", {}),
        options=opts,
    )

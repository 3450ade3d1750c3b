"""Study methods that are not methods of :func:`smcmc.track`: the baselines a study compares with.

A study's ``methods`` list takes, besides every method of :func:`smcmc.track`, the names of
:data:`BASELINES`. Each baseline declares its options as :class:`~smcmc.options.Option` records
(checked by the study schema like a method's) and an adapter that tracks a simulated
:class:`~smcmc.data.scenario.Scenario` and returns a :class:`~smcmc.tracking.result.TrackResult`,
so that the study's task record, summaries and tables treat it like any other method. They stay
out of
:func:`smcmc.track`'s registry: they are pipelines of other libraries' parts (clustering, then
Kalman filters), not samplers of the Poisson likelihood, and take none of its options.

``cluster-track``
    :func:`smcmc.bench.cluster_track.cluster_track`: each scan clustered (DBSCAN, or k-means with
    ``K`` known), the centroids Kalman-filtered with global nearest-neighbour assignment
    (DESIGN.md, "Many targets"). It evaluates no likelihood term: its record has
    ``likelihood_evaluations = 0`` and ``subsample_fraction`` (D) ``= 0``. ``n_iter`` and
    ``n_burn`` do not apply to it. Its prior is the scenario's (the same for every target: a
    scenario whose targets have different prior or measurement covariances is refused, as
    :func:`~smcmc.bench.cluster_track.cluster_track` takes one of each).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from smcmc import filters, seeds
from smcmc.bench.cluster_track import GATE_99, cluster_track
from smcmc.data.presets import preset
from smcmc.data.scenario import simulate
from smcmc.metrics.accuracy import assigned_position_rmse, position_rmse
from smcmc.options import Option, resolve
from smcmc.tracking.result import TrackResult

CLUSTERING = Option(
    "clustering", "choice", "dbscan",
    "clustering of each scan: 'dbscan' (dense clusters, sparse clutter left out) or 'kmeans' "
    "(every point into K clusters)",
    choices=("dbscan", "kmeans"),
)
EPS_SDS = Option(
    "eps_sds", "float", 2.0,
    "DBSCAN's neighbourhood radius in measurement sds (the largest over the targets)",
    range="positive",
)
MIN_SAMPLES = Option("min_samples", "int", 10, "DBSCAN's core-point count", range="positive")
GATE = Option(
    "gate", "float", GATE_99,
    "largest squared Mahalanobis distance of a centroid to a track's predicted position for an "
    "assignment (chi-square 99 % point with 2 degrees of freedom)",
    range="positive",
)


@dataclass(frozen=True)
class Baseline:
    """A study method outside :func:`smcmc.track`.

    Attributes
    ----------
    name : str
    runner : callable
        ``runner(scenario, seed, options) -> TrackResult`` with the options resolved.
    options : tuple of Option
    summary : str
    warm_up : callable
        ``warm_up(options)``: load what the runner imports or compiles, outside any timing.
    """

    name: str
    runner: Callable[[Any, np.random.SeedSequence, dict[str, Any]], TrackResult]
    options: tuple[Option, ...]
    summary: str
    warm_up: Callable[[dict[str, Any]], None]


def _one(name: str, arr: np.ndarray) -> np.ndarray:
    """The one matrix of a per-target stack ``(K, d, d)`` whose entries are all equal."""
    arr = np.asarray(arr, dtype=float)
    if arr.ndim == 2:
        return arr
    if not np.all(arr == arr[0]):
        raise ValueError(
            f"{name}: cluster-track takes one {name} for every target; this scenario's targets "
            "differ"
        )
    return arr[0]


def _run_cluster(scenario, seed: np.random.SeedSequence, opts: dict[str, Any]) -> TrackResult:
    meas = scenario.model.measurement
    covs = getattr(meas, "meas_covs", None)
    sigma = _one("meas_cov", meas.meas_cov if covs is None else covs)
    prior_cov = _one("prior_cov", scenario.prior_cov)
    means = np.atleast_2d(scenario.prior_mean)
    k = means.shape[0]
    sd = math.sqrt(float(np.linalg.eigvalsh(sigma)[-1]))
    kmeans_seed = int(seeds.root(seed).generate_state(1)[0])
    start = time.perf_counter()
    out = cluster_track(
        scenario.scans, means, prior_cov, scenario.model.motion, sigma,
        method=opts["clustering"], eps=opts["eps_sds"] * sd, min_samples=opts["min_samples"],
        gate=opts["gate"], seed=kmeans_seed,
    )
    seconds = time.perf_counter() - start
    est, cov = out.estimates, out.covariances
    truth = scenario.truth
    diagnostics: dict[str, Any] = {
        "n_clusters": out.n_clusters,
        "assigned_fraction": float(out.assigned.mean()),
    }
    if k == 1:
        est, cov = est[:, 0], cov[:, 0]
        rmse = None if truth is None else position_rmse(est, truth)
    else:
        rmse = None if truth is None else assigned_position_rmse(est, truth)
        diagnostics["measurement_sd"] = np.full(k, sd)
    return TrackResult(
        method="cluster-track",
        estimates=est,
        covariances=cov,
        particles=None,
        truth=truth,
        rmse=rmse,
        n_points=np.array([len(z) for z in scenario.scans], dtype=np.int64),
        likelihood_evaluations=0,
        subsample_fraction=0.0,
        acceptance={},
        seconds=seconds,
        diagnostics=diagnostics,
        options=dict(opts),
    )


_WARM: set[str] = set()


def _warm_cluster(opts: dict[str, Any]) -> None:
    """Import scikit-learn and run its clustering once, so that the first timed run does not
    pay for the import."""
    key = opts["clustering"]
    if key in _WARM:
        return
    tiny = simulate(
        preset("parallel", n_steps=2, lambda_target=20.0, lambda_clutter=80.0, separation=5.0),
        seed=0,
    )
    _run_cluster(tiny, np.random.SeedSequence(0), opts)
    _WARM.add(key)


#: The baselines a study may name in ``methods``.
BASELINES: dict[str, Baseline] = {
    "cluster-track": Baseline(
        "cluster-track", _run_cluster, (CLUSTERING, EPS_SDS, MIN_SAMPLES, GATE),
        "cluster each scan (DBSCAN or k-means), then Kalman-filter the centroids with global "
        "nearest-neighbour assignment (smcmc.bench.cluster_track)",
        _warm_cluster,
    ),
}


def names() -> tuple[str, ...]:
    """The baselines' names."""
    return tuple(BASELINES)


def method_options(name: str) -> frozenset[str]:
    """The option names baseline ``name`` takes."""
    return frozenset(o.name for o in BASELINES[name].options)


def all_options() -> dict[str, Option]:
    """Every option of the baselines, by name."""
    return {o.name: o for b in BASELINES.values() for o in b.options}


def resolve_options(name: str, given: dict[str, Any]) -> dict[str, Any]:
    """The options of baseline ``name`` as used, defaults filled in; ``ValueError`` naming a
    wrong or unknown one."""
    return resolve(BASELINES[name].options, given)


def run(name: str, scenario, seed: np.random.SeedSequence, options: dict[str, Any]) -> TrackResult:
    """Track ``scenario`` with baseline ``name`` (its warm-up first, outside the timing)."""
    spec = BASELINES[name]
    opts = resolve_options(name, options)
    spec.warm_up(opts)
    return spec.runner(scenario, seed, opts)


def _check_names() -> None:
    """A baseline's option must not share a name with an option of :func:`smcmc.track`: the
    study schema keeps one kind and range per option name."""
    clash = sorted(set(all_options()) & set(filters.all_options()))
    if clash:
        raise ValueError(f"baseline option(s) {', '.join(clash)} also name options of track")
    same = sorted(set(BASELINES) & set(filters.methods()))
    if same:
        raise ValueError(f"baseline(s) {', '.join(same)} also name methods of track")


_check_names()

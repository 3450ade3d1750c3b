"""One task of a study, its seeds, and the function a worker runs for it.

Seeds
-----
Every random number of a study descends from one root, ``SeedSequence(study.seed)``, by paths
of :func:`smcmc.seeds.child` (which never mutates its parent, so any process can rebuild any
stream on its own):

- scenario of setting ``s``, run ``r``: ``child(root, SETTING, s, RUN, r)``, passed to
  :func:`smcmc.simulate` (which derives its ``TRUTH`` and ``MEASUREMENTS`` streams from it);
- sampler of method ``label`` on that scenario:
  ``child(root, SETTING, s, RUN, r, METHOD, crc32(label))``, passed to :func:`smcmc.track`.

So every method of a study sees the very same scenarios, each method has its own sampler
stream, and a task's numbers depend only on the study's parameters and ``(s, r, label)``: not
on the order tasks run in, on the number of runs asked for, or on the backend (serial, joblib,
Dask).
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from smcmc import seeds
from smcmc.data.presets import preset
from smcmc.data.scenario import ScenarioConfig, simulate
from smcmc.experiments import baselines
from smcmc.metrics import target_sets as mtm
from smcmc.metrics.accuracy import lost_track, nees, position_coverage
from smcmc.tracking.batch import track
from smcmc.tracking.result import GOSPA_CUTOFF_SDS, TrackResult, to_jsonable
from smcmc.tracking.warm import warm_up

#: Credible levels of the stored coverages ``coverage50`` and ``coverage90``.
COVERAGE_LEVELS = (0.5, 0.9)

#: Stream name of a method's sampler: :mod:`smcmc.seeds` names streams 0..5, this one comes
#: next, so no sampler path can coincide with a path that ``simulate`` or ``track`` uses.
METHOD = seeds.METHOD


def method_key(label: str) -> int:
    """A stable integer for a method label (CRC-32: the same in every process and platform,
    unlike ``hash``), so reordering the methods of a study does not change their seeds."""
    return zlib.crc32(label.encode("utf-8"))


def scenario_seed(seed: int, setting: int, run: int) -> np.random.SeedSequence:
    """Seed of the scenario of ``(setting, run)``, shared by every method."""
    return seeds.child(seed, seeds.SETTING, setting, seeds.RUN, run)


def sampler_seed(seed: int, setting: int, run: int, label: str) -> np.random.SeedSequence:
    """Seed of method ``label``'s sampler on the scenario of ``(setting, run)``."""
    return seeds.child(seed, seeds.SETTING, setting, seeds.RUN, run, METHOD, method_key(label))


@dataclass(frozen=True)
class Task:
    """Everything a worker needs to run one (setting, run, method) cell, as plain values, so
    that it pickles small and needs neither the study file nor the results folder."""

    study_hash: str
    seed: int
    setting_index: int
    setting_label: str
    run: int
    method_label: str
    method: str
    scenario: dict[str, Any]
    n_iter: int
    n_burn: int
    options: dict[str, Any]
    #: The study has settings of ``K > 1`` targets (:attr:`Study.several_targets`): the record
    #: carries the multi-target metrics, at ``K = 1`` too.
    several_targets: bool = False

    @property
    def key(self) -> tuple[int, int, str]:
        return (self.setting_index, self.run, self.method_label)

    @property
    def cost(self) -> float:
        """Relative cost (MH iterations x scans x mean points), to start big tasks first."""
        sc = self.scenario
        # lambda_target is one rate per target with K > 1.
        rate = float(np.sum(sc["lambda_target"])) + sc["lambda_clutter"] + 1.0
        return self.n_iter * sc["n_steps"] * rate


def run_task(task: Task) -> dict[str, Any]:
    """Simulate the task's scenario, track it with the task's method, and return the record.

    Returns
    -------
    dict
        One row of the results table: identifiers, per-scan position estimates and truth
        (``est_x``, ``est_y``, ``truth_x``, ``truth_y``), per-scan ``rmse`` and ``n_points``,
        ``mean_rmse``, ``subsample_fraction`` (D), ``likelihood_evaluations``,
        ``gradient_evaluations`` (or None), ``seconds`` (filtering loop only), one
        ``acceptance_<move>`` per move type, the chain's mixing for the MCMC methods
        (``ess_position``, ``ess_velocity``: the median over scans of the kept samples'
        effective sample size, :func:`smcmc.metrics.mixing.run_mixing`, of ``kept``), and the
        ``options`` as used (JSON). Calibration
        (:mod:`smcmc.metrics.accuracy`): per-scan ``nees`` of the 4-D state (``nan`` where a
        covariance is singular) and its mean over scans ``nees_mean`` (singular scans left out),
        ``coverage50`` and ``coverage90`` (fraction of scans whose true position lies in the
        50 % and 90 % Gaussian credible ellipse), and ``lost``
        (:func:`~smcmc.metrics.lost_track` with its defaults). Records written before these
        existed lack them; :mod:`~smcmc.experiments.summary` reads them as missing.

        ``K > 1`` targets: the per-scan arrays ``est_*``, ``truth_*`` and ``nees`` hold one
        entry per (scan, target), scan-major (``T K`` entries, target ``t`` of scan ``k`` at
        ``k K + t``), each estimate matched to its true target by the scan's optimal
        assignment (:func:`_matched`); ``rmse`` is per scan after that assignment, so
        ``mean_rmse`` is the assigned RMSE; the calibration columns are over (scan, target)
        pairs of matched targets, and ``lost`` says whether any target was lost. A record of
        a study with several targets (:attr:`Task.several_targets`), at any ``K``, adds
        :func:`target_metrics`.
    """
    config = ScenarioConfig.from_dict(task.scenario)
    scenario = simulate(config, seed=scenario_seed(task.seed, task.setting_index, task.run))
    sampler = sampler_seed(task.seed, task.setting_index, task.run, task.method_label)
    if task.method in baselines.names():
        result = baselines.run(task.method, scenario, sampler, task.options)
    else:
        warm_up(task.method, task.options)
        if config.n_targets > 1:
            warm_up_several(task.method, task.options)
        result = track(
            scenario,
            method=task.method,
            seed=sampler,
            n_iter=task.n_iter,
            n_burn=task.n_burn,
            **task.options,
        )
    grad = result.diagnostics.get("gradient_evaluations")
    if result.estimates.ndim == 2:
        est, covs, truth = result.estimates, result.covariances, scenario.truth
        per_scan_nees = nees(est, covs, truth)
        covered = position_coverage(est, covs, truth, levels=COVERAGE_LEVELS)
        lost = bool(lost_track(est, truth, config.meas_cov))
    else:
        est, covs, truth = _matched(result.estimates, result.covariances, scenario.truth)
        per_scan_nees = nees(est, covs, truth)
        covered = position_coverage(est, covs, truth, levels=COVERAGE_LEVELS)
        sigmas = np.reshape(config.meas_cov, (-1, 2, 2))
        sigmas = np.broadcast_to(sigmas, (truth.shape[1], 2, 2))
        lost = any(
            bool(lost_track(est[:, t], truth[:, t], sigmas[t])) for t in range(truth.shape[1])
        )
    finite = per_scan_nees[np.isfinite(per_scan_nees)]
    record: dict[str, Any] = {
        "study_hash": task.study_hash,
        "setting_index": task.setting_index,
        "setting": task.setting_label,
        "run": task.run,
        "method": task.method_label,
        "method_name": task.method,
        "n_steps": int(result.n_points.size),
        "mean_points": float(result.n_points.mean()),
        "mean_rmse": result.mean_rmse,
        "subsample_fraction": float(result.subsample_fraction),
        "likelihood_evaluations": int(result.likelihood_evaluations),
        "gradient_evaluations": None if grad is None else int(grad),
        "seconds": float(result.seconds),
        "est_x": np.asarray(est[..., 0], dtype=float).ravel(),
        "est_y": np.asarray(est[..., 1], dtype=float).ravel(),
        "truth_x": np.asarray(truth[..., 0], dtype=float).ravel(),
        "truth_y": np.asarray(truth[..., 1], dtype=float).ravel(),
        "rmse": np.asarray(result.rmse, dtype=float),
        "n_points": np.asarray(result.n_points, dtype=np.int64),
        "nees": np.asarray(per_scan_nees, dtype=float).ravel(),
        "nees_mean": float(finite.mean()) if finite.size else float("nan"),
        "coverage50": float(covered[0].mean()),
        "coverage90": float(covered[1].mean()),
        "lost": lost,
        "options": json.dumps(to_jsonable(result.options), sort_keys=True),
    }
    for move, rate in sorted(result.acceptance.items()):
        record[f"acceptance_{move}"] = float(rate)
    mixing = result.diagnostics.get("mixing")
    if mixing is not None:
        record["ess_position"] = mixing["ess_position"]
        record["ess_velocity"] = mixing["ess_velocity"]
        record["kept"] = mixing["kept"]
    if task.several_targets or result.estimates.ndim == 3:
        record.update(target_metrics(result, config))
    return record


#: Per-scan (or per-target) array columns of :func:`target_metrics`.
TARGET_ARRAYS = ("gospa_scan", "assigned_rmse")


def target_metrics(result: TrackResult, config: ScenarioConfig) -> dict[str, Any]:
    """The multi-target columns of a task record.

    ``n_targets`` (``K``); ``gospa``, the mean over scans of the GOSPA distance (``p = 2``,
    ``alpha = 2``) at the cut-off ``gospa_c`` = :data:`~smcmc.tracking.result.GOSPA_CUTOFF_SDS`
    measurement sds (the largest over the targets: :attr:`TrackResult.gospa_cutoff`'s), and
    the means over scans of its parts ``gospa_localisation``, ``gospa_missed`` and
    ``gospa_false`` (squared distances: their sum is the scan's distance squared); the
    per-scan distance ``gospa_scan`` (``T``); ``label_swaps``
    (:attr:`TrackResult.label_swaps`); ``assigned_rmse`` (``K``): each true target's position
    RMSE over the scans after the optimal assignment. At ``K = 1`` GOSPA is the position error
    cut at ``c`` and there are no swaps.
    """
    sd = float(np.sqrt(np.linalg.eigvalsh(np.reshape(config.meas_cov, (-1, 2, 2)))[:, -1].max()))
    c = GOSPA_CUTOFF_SDS * sd
    series = result.gospa(c)
    return {
        "n_targets": int(result.n_targets),
        "gospa": float(np.mean(series["distance"])),
        "gospa_localisation": float(np.mean(series["localisation"])),
        "gospa_missed": float(np.mean(series["missed"])),
        "gospa_false": float(np.mean(series["false"])),
        "gospa_c": c,
        "gospa_scan": np.asarray(series["distance"], dtype=float),
        "label_swaps": int(result.label_swaps),
        "assigned_rmse": np.atleast_1d(
            np.asarray(mtm.assigned_rmse(result.truth, result.estimates), dtype=float)
        ),
    }


def _matched(
    estimates: np.ndarray, covariances: np.ndarray, truth: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Estimates and covariances ``(T, K, ...)`` reordered so that entry ``[k, t]`` is the
    estimate matched to true target ``t`` at scan ``k`` (the assignment minimising the summed
    squared position error, as :func:`smcmc.metrics.assigned_position_rmse` pairs them), and
    the truth ``(T, K, 4)``."""
    truth = np.asarray(truth, dtype=float).reshape(estimates.shape)
    est = np.empty_like(estimates)
    cov = np.empty_like(covariances)
    for k in range(estimates.shape[0]):
        cost = ((truth[k, :, None, :2] - estimates[k, None, :, :2]) ** 2).sum(axis=-1)
        rows, cols = linear_sum_assignment(cost)
        est[k, rows], cov[k, rows] = estimates[k, cols], covariances[k, cols]
    return est, cov, truth


_WARM_SEVERAL: set[str] = set()


def warm_up_several(method: str, options: dict[str, Any]) -> None:
    """Load the multi-target kernels of ``method`` with ``options`` on a tiny two-target
    problem, once per process, so that the first timed run of ``K > 1`` targets does not pay
    for them (:func:`smcmc.tracking.warm.warm_up` warms the one-target kernels)."""
    key = method + json.dumps(options, sort_keys=True, default=repr)
    if key in _WARM_SEVERAL:
        return
    tiny = simulate(
        preset("parallel", n_steps=2, lambda_target=20.0, lambda_clutter=80.0, separation=5.0),
        seed=0,
    )
    track(tiny, method=method, seed=0, n_iter=10, n_burn=2, **options)
    _WARM_SEVERAL.add(key)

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

from smcmc import seeds
from smcmc.filters import warm_up
from smcmc.metrics import lost_track, nees, position_coverage
from smcmc.result import to_jsonable
from smcmc.scenario import ScenarioConfig, simulate
from smcmc.tracking import track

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

    @property
    def key(self) -> tuple[int, int, str]:
        return (self.setting_index, self.run, self.method_label)

    @property
    def cost(self) -> float:
        """Relative cost (MH iterations x scans x mean points), to start big tasks first."""
        sc = self.scenario
        return self.n_iter * sc["n_steps"] * (sc["lambda_target"] + sc["lambda_clutter"] + 1.0)


def run_task(task: Task) -> dict[str, Any]:
    """Simulate the task's scenario, track it with the task's method, and return the record.

    Returns
    -------
    dict
        One row of the results table: identifiers, per-scan position estimates and truth
        (``est_x``, ``est_y``, ``truth_x``, ``truth_y``), per-scan ``rmse`` and ``n_points``,
        ``mean_rmse``, ``subsample_fraction`` (D), ``likelihood_evaluations``,
        ``gradient_evaluations`` (or None), ``seconds`` (filtering loop only), one
        ``acceptance_<move>`` per move type, and the ``options`` as used (JSON). Calibration
        (:mod:`smcmc.metrics`): per-scan ``nees`` of the 4-D state (``nan`` where a covariance
        is singular) and its mean over scans ``nees_mean`` (singular scans left out),
        ``coverage50`` and ``coverage90`` (fraction of scans whose true position lies in the
        50 % and 90 % Gaussian credible ellipse), and ``lost``
        (:func:`~smcmc.metrics.lost_track` with its defaults). Records written before these
        existed lack them; :mod:`~smcmc.experiments.summary` reads them as missing.
    """
    config = ScenarioConfig.from_dict(task.scenario)
    scenario = simulate(config, seed=scenario_seed(task.seed, task.setting_index, task.run))
    warm_up(task.method, task.options)
    result = track(
        scenario,
        method=task.method,
        seed=sampler_seed(task.seed, task.setting_index, task.run, task.method_label),
        n_iter=task.n_iter,
        n_burn=task.n_burn,
        **task.options,
    )
    grad = result.diagnostics.get("gradient_evaluations")
    per_scan_nees = nees(result.estimates, result.covariances, scenario.truth)
    covered = position_coverage(
        result.estimates, result.covariances, scenario.truth, levels=COVERAGE_LEVELS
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
        "est_x": np.asarray(result.estimates[:, 0], dtype=float),
        "est_y": np.asarray(result.estimates[:, 1], dtype=float),
        "truth_x": np.asarray(scenario.truth[:, 0], dtype=float),
        "truth_y": np.asarray(scenario.truth[:, 1], dtype=float),
        "rmse": np.asarray(result.rmse, dtype=float),
        "n_points": np.asarray(result.n_points, dtype=np.int64),
        "nees": np.asarray(per_scan_nees, dtype=float),
        "nees_mean": float(finite.mean()) if finite.size else float("nan"),
        "coverage50": float(covered[0].mean()),
        "coverage90": float(covered[1].mean()),
        "lost": bool(lost_track(result.estimates, scenario.truth, config.meas_cov)),
        "options": json.dumps(to_jsonable(result.options), sort_keys=True),
    }
    for move, rate in sorted(result.acceptance.items()):
        record[f"acceptance_{move}"] = float(rate)
    return record


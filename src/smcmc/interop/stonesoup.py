"""Stone Soup interop: smcmc inside a Stone Soup pipeline, and Stone Soup's data in smcmc.

Needs Stone Soup (``pip install 'smcmc[stonesoup]'``); without it, importing this module raises
an ``ImportError`` that says so.

Conventions (details in :mod:`smcmc.interop._stonesoup_convert`): smcmc's state is
``[x, y, vx, vy]``, Stone Soup's ``[x, vx, y, vy]``; smcmc's time ``t`` (in units) is the
datetime ``clock.start + t * clock.seconds_per_unit`` seconds (:class:`Clock`: by default
2000-01-01 00:00 and one second per unit), velocities scale by the same factor; when smcmc's
scan times are ``None``, scan ``k`` (0-based) is at ``(k + 1) dt``. A point is a detection of
the position through ``LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=Sigma)``
(:func:`position_measurement_model`).

Conversions
    :func:`scans_to_detections` / :func:`detections_to_scans` (and one scan at a time,
    :func:`points_to_detections` / :func:`detections_to_points`), :func:`truth_to_paths` /
    :func:`paths_to_truth`, :func:`prior_to_states` / :func:`states_to_prior`,
    :func:`states_to_stonesoup` / :func:`states_from_stonesoup` (and covariances),
    :func:`transition_model` / :func:`motion_from_stonesoup`, :func:`tracking_model` (smcmc's
    model from Stone Soup's models and the Poisson rates).
Simulation
    :class:`PoissonDetectionSimulator`: the Poisson point model's detections for any Stone
    Soup ground truth (many points per target and scan, and uniform clutter).
Tracking
    :class:`SMCMCTracker`: a Stone Soup ``Tracker`` running :class:`smcmc.Tracker` scan by
    scan; its tracks hold ``ParticleStateUpdate`` states of the kept samples.

A Stone Soup user switches trackers like this::

    from smcmc.interop import stonesoup as sm

    model = sm.tracking_model(transition_model, measurement_model, lambda_target=500,
                              lambda_clutter=2000, clutter_area=4e4)
    tracker = sm.SMCMCTracker(detector=detector, model=model, prior=prior, seed=1)
    for time, tracks in tracker:
        ...
"""

from __future__ import annotations

from smcmc.interop import _require  # noqa: F401  (first: the clear ImportError)
from smcmc.interop._stonesoup_convert import (
    DEFAULT_CLOCK,
    DEFAULT_START,
    POSITION_MAPPING,
    STONESOUP_ORDER,
    Clock,
    cov_from_stonesoup,
    cov_to_stonesoup,
    detections_to_points,
    detections_to_scans,
    meas_cov_of,
    motion_from_stonesoup,
    paths_to_truth,
    points_to_detections,
    position_measurement_model,
    position_rows,
    prior_to_states,
    scan_times,
    scans_to_detections,
    state_map,
    states_from_stonesoup,
    states_to_prior,
    states_to_stonesoup,
    tracking_model,
    transition_model,
    truth_to_paths,
)
from smcmc.interop._stonesoup_simulator import PoissonDetectionSimulator
from smcmc.interop._stonesoup_tracker import ScanHypothesis, SMCMCTracker

__all__ = [
    "DEFAULT_CLOCK",
    "DEFAULT_START",
    "POSITION_MAPPING",
    "STONESOUP_ORDER",
    "Clock",
    "PoissonDetectionSimulator",
    "SMCMCTracker",
    "ScanHypothesis",
    "cov_from_stonesoup",
    "cov_to_stonesoup",
    "detections_to_points",
    "detections_to_scans",
    "meas_cov_of",
    "motion_from_stonesoup",
    "paths_to_truth",
    "points_to_detections",
    "position_measurement_model",
    "position_rows",
    "prior_to_states",
    "scan_times",
    "scans_to_detections",
    "state_map",
    "states_from_stonesoup",
    "states_to_prior",
    "states_to_stonesoup",
    "tracking_model",
    "transition_model",
    "truth_to_paths",
]

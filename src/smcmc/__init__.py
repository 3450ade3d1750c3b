"""smcmc: sequential MCMC tracking with adaptive subsampling of large scans.

Public API::

    import smcmc
    scenario = smcmc.simulate(smcmc.ScenarioConfig(), seed=1)
    result = smcmc.track(scenario, method="standard", seed=2)

    tracker = smcmc.Tracker(scenario.model, scenario.prior_mean, scenario.prior_cov, seed=2)
    update = tracker.update(scenario.scans[0])   # one scan at a time
"""

from smcmc._version import __version__
from smcmc.data.io import ScanData, load_scenario, read_scans, save_scenario, write_scans
from smcmc.data.scenario import Scenario, ScenarioConfig, simulate
from smcmc.filters import methods
from smcmc.metrics.accuracy import (
    lost_track,
    nees,
    position_coverage,
    position_rmse,
    subsample_fraction,
)
from smcmc.models.base import ConstantVelocity, PoissonClutterLikelihood, TrackingModel
from smcmc.tracking.batch import track
from smcmc.tracking.result import TrackResult
from smcmc.tracking.streaming import ScanUpdate, Tracker

__all__ = [
    "ConstantVelocity",
    "PoissonClutterLikelihood",
    "ScanData",
    "ScanUpdate",
    "Scenario",
    "ScenarioConfig",
    "TrackResult",
    "Tracker",
    "TrackingModel",
    "__version__",
    "load_scenario",
    "lost_track",
    "methods",
    "nees",
    "position_coverage",
    "position_rmse",
    "read_scans",
    "save_scenario",
    "simulate",
    "subsample_fraction",
    "track",
    "write_scans",
]


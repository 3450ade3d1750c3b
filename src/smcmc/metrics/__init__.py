"""How well and how cheaply a run tracked: accuracy, cost, calibration and multi-target metrics.

- :mod:`smcmc.metrics.accuracy`: the paper's RMSE and ``D`` (Section "Results"), the RMSE of
  ``K`` targets after the optimal assignment, NEES, position coverage and lost tracks;
- :mod:`smcmc.metrics.target_sets`: metrics between sets of targets, GOSPA (with its parts)
  and OSPA, per-target RMSE after the optimal assignment and label swaps;
- :mod:`smcmc.metrics.mixing`: how well a chain mixes, the effective sample size of its kept
  samples.

The names below are the metrics' public API; the modules of this package import one another
directly, never through it.
"""

from smcmc.metrics.accuracy import (
    assigned_position_rmse,
    lost_track,
    nees,
    position_coverage,
    position_rmse,
    subsample_fraction,
)
from smcmc.metrics.mixing import effective_sample_size
from smcmc.metrics.target_sets import (
    Gospa,
    assigned_rmse,
    gospa,
    gospa_series,
    label_swaps,
    ospa,
)

__all__ = [
    "Gospa",
    "assigned_position_rmse",
    "assigned_rmse",
    "effective_sample_size",
    "gospa",
    "gospa_series",
    "label_swaps",
    "lost_track",
    "nees",
    "ospa",
    "position_coverage",
    "position_rmse",
    "subsample_fraction",
]

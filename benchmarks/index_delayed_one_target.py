"""With one target: the multi-target kernels' exact delayed acceptance on the indexed points
against the one-target screen's exact and subsampled corrections, as time ratios to the indexed
standard sampler (what the subsampled correction would still buy with several targets).

Usage::

    python benchmarks/index_delayed_one_target.py [TOTAL ...]   # default 2500 10000

Prints, per total (points per scan, clutter:target 4:1), the median over 5 seeds of the paired
time ratios and the mean RMSEs.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

import smcmc
from smcmc.bench.suite import scenario_for
from smcmc.models import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood

SEEDS = 5


def as_one_of_k(scenario):
    """The scenario with its model as a one-target MultiTargetLikelihood."""
    m = scenario.model.measurement
    meas = MultiTargetLikelihood([m.lambda_target], m.meas_cov, m.lambda_clutter, m.clutter_area)
    return dataclasses.replace(scenario, model=TrackingModel(scenario.model.motion, meas))


def main(totals: list[float]) -> None:
    for name in ("standard", "subsampled", "delayed"):
        smcmc.tracking.warm.warm_up(name, {})
    smcmc.tracking.warm.warm_up("delayed", {}, measurement=MultiTargetLikelihood([500.0]))
    for total in totals:
        rows = []
        for s in range(SEEDS):
            sc = scenario_for(total, 0, s, 20)
            std = smcmc.track(sc, method="standard", seed=s)
            fast = smcmc.track(sc, method="subsampled", seed=s)
            multi = smcmc.track(as_one_of_k(sc), method="delayed", seed=s)
            one = smcmc.track(sc, method="delayed", seed=s)
            rows.append([r.seconds / std.seconds for r in (fast, multi, one)]
                        + [r.mean_rmse for r in (std, fast, multi, one)])
        r = np.array(rows)
        med = np.median(r[:, :3], axis=0)
        print(f"{total:g} points: time / indexed standard: subsampled (fast) {med[0]:.3f}, "
              f"multi-target delayed {med[1]:.3f}, one-target delayed {med[2]:.3f}; mean RMSE "
              f"standard {r[:, 3].mean():.4f}, fast {r[:, 4].mean():.4f}, multi-target delayed "
              f"{r[:, 5].mean():.4f}, one-target delayed {r[:, 6].mean():.4f}")


if __name__ == "__main__":
    main([float(a) for a in sys.argv[1:]] or [2500.0, 10000.0])

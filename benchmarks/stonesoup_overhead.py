"""What the Stone Soup wrapper costs per scan, against the tracking it wraps.

One target of the paper's scenario (lambda_X = 500, lambda_C = 2000 over [-100, 100]^2,
Sigma = I: about 2500 points a scan), its detections drawn by
:class:`~smcmc.interop.stonesoup.PoissonDetectionSimulator` from a Stone Soup ground truth,
tracked by :class:`~smcmc.interop.stonesoup.SMCMCTracker`. Per scan it times:

- ``detections -> arrays``: :func:`~smcmc.interop.stonesoup.detections_to_points` on the
  scan's set of Stone Soup detections (reading, checking and sorting the points);
- ``tracking``: the streaming tracker's ``update`` (the wall time around the call);
- ``samples -> states``: the rest of ``SMCMCTracker.update_tracker`` (the kept samples mapped to
  Stone Soup's state order, one ``ParticleStateUpdate`` with its hypothesis and prediction per
  target, appended to the track), i.e. its wall time less the two above, all three timed in
  the same call;
- for scale, what Stone Soup spends building the scan's ``Detection`` objects in the simulator.

Usage::

    python benchmarks/stonesoup_overhead.py [--scans 20] [--methods subsampled standard]

Prints medians over the scans (the first two dropped: kernels loading), in milliseconds, with
the machine.
"""

from __future__ import annotations

import argparse
import datetime
import os
import time

import numpy as np
from stonesoup.simulator.simple import MultiTargetGroundTruthSimulator
from stonesoup.types.state import GaussianState

import smcmc
from smcmc.bench.suite import machine
from smcmc.interop import _stonesoup_tracker as _wrapper
from smcmc.interop import stonesoup as sm

LAMBDA_TARGET, LAMBDA_CLUTTER = 500.0, 2000.0
REGION = (-100.0, 100.0, -100.0, 100.0)
START = np.array([-10.0, 1.0, -10.0, 1.0])  # Stone Soup order [x, vx, y, vy]


class _Timed:
    """A callable (or the streaming tracker's ``update``) with the wall time of each call
    recorded."""

    def __init__(self, inner):
        self.inner = inner
        self.seconds: list[float] = []

    def __call__(self, *args, **kwargs):
        tick = time.perf_counter()
        out = self.inner(*args, **kwargs)
        self.seconds.append(time.perf_counter() - tick)
        return out


def detections(n_scans: int, seed: int) -> tuple[list, list[float]]:
    """The scans' ``(datetime, set of Detection)`` and the seconds each took to build."""
    motion = smcmc.ConstantVelocity(dt=1.0, sigma_x=0.5)
    truth = MultiTargetGroundTruthSimulator(
        transition_model=sm.transition_model(motion, seed=seed),
        initial_state=GaussianState(START, np.eye(4), timestamp=sm.DEFAULT_START),
        birth_rate=0.0, death_probability=0.0, preexisting_states=[START],
        number_steps=n_scans, timestep=datetime.timedelta(seconds=1), seed=seed,
    )
    sim = sm.PoissonDetectionSimulator(
        groundtruth=truth, measurement_model=sm.position_measurement_model(np.eye(2)),
        lambda_target=LAMBDA_TARGET, lambda_clutter=LAMBDA_CLUTTER, clutter_region=REGION,
        seed=seed,
    )
    feed, build = [], []
    it = iter(sim)
    while True:
        tick = time.perf_counter()
        try:
            item = next(it)
        except StopIteration:
            break
        build.append(time.perf_counter() - tick)
        feed.append((item[0], set(item[1])))
    return feed, build


def run(method: str, feed: list, seed: int) -> dict[str, float]:
    measurement = sm.position_measurement_model(np.eye(2))
    model = sm.tracking_model(
        sm.transition_model(smcmc.ConstantVelocity(dt=1.0, sigma_x=0.5)), measurement,
        lambda_target=LAMBDA_TARGET, lambda_clutter=LAMBDA_CLUTTER,
        clutter_area=(REGION[1] - REGION[0]) * (REGION[3] - REGION[2]),
    )
    prior = GaussianState(START - [START[1], 0, START[3], 0], np.diag([1.0, 0.1, 1.0, 0.1]))
    tracker = sm.SMCMCTracker(detector=feed, model=model, prior=prior, method=method, seed=seed)
    # Time the two calls inside update_tracker: the streaming tracker's update and the
    # conversion of the detections (the wrapper's module-level name).
    update = _Timed(tracker._smcmc.update)
    tracker._smcmc.update = update
    convert = _Timed(_wrapper.detections_to_points)
    _wrapper.detections_to_points = convert
    total, points = [], []
    try:
        for when, dets in feed:
            tick = time.perf_counter()
            tracker.update_tracker(when, dets)
            total.append(time.perf_counter() - tick)
            points.append(tracker.last_update.n_points)
    finally:
        _wrapper.detections_to_points = convert.inner
    keep = slice(2, None)
    track = np.array(update.seconds)[keep]
    conv = np.array(convert.seconds)[keep]
    rest = np.array(total)[keep] - track - conv
    return {
        "points": float(np.mean(points)),
        "tracking": float(np.median(track)),
        "convert": float(np.median(conv)),
        "states": float(np.median(rest)),
        "overhead": float(np.median(conv + rest)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--methods", nargs="+", default=["subsampled", "standard"])
    args = parser.parse_args()
    for method in args.methods:
        smcmc.tracking.warm.warm_up(method, {})
    feed, build = detections(args.scans, args.seed)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores ({os.cpu_count()} visible); "
          f"numpy {m['numpy']}, numba {m['numba']}")
    print(f"{args.scans} scans, medians over scans 3..{args.scans}, milliseconds per scan")
    print(f"Stone Soup building the scan's Detection objects (simulator): "
          f"{1e3 * np.median(build[2:]):.2f}")
    header = (f"{'method':<11} {'points':>7} {'tracking':>9} {'dets->arrays':>13} "
              f"{'samples->states':>16} {'overhead':>9} {'overhead/tracking':>18}")
    print(header)
    for method in args.methods:
        r = run(method, feed, args.seed)
        print(f"{method:<11} {r['points']:>7.0f} {1e3 * r['tracking']:>9.2f} "
              f"{1e3 * r['convert']:>13.2f} {1e3 * r['states']:>16.2f} "
              f"{1e3 * r['overhead']:>9.2f} {r['overhead'] / r['tracking']:>18.2f}")


if __name__ == "__main__":
    main()

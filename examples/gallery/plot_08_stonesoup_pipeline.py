"""
smcmc in a Stone Soup pipeline
==============================

Two targets in heavy clutter, from ground truth to metrics, with Stone Soup's components
everywhere but the tracker: Stone Soup's ``MultiTargetGroundTruthSimulator`` draws the truth,
smcmc's :class:`~smcmc.interop.stonesoup.PoissonDetectionSimulator` draws every scan's
hundreds of points per target and the uniform clutter (Stone Soup's own detection simulator
returns at most one point per target), smcmc's
:class:`~smcmc.interop.stonesoup.SMCMCTracker` tracks them with sequential MCMC, Stone Soup's
``MultiManager`` scores the tracks (OSPA, GOSPA, SIAP) and Stone Soup's ``Plotter`` draws them.

Run::

    python examples/gallery/plot_08_stonesoup_pipeline.py          # out/stonesoup_pipeline.png
    python examples/gallery/plot_08_stonesoup_pipeline.py fig.png --quick  # 5 scans, short chains

The documentation's build runs it with ``--quick``.

It needs ``pip install 'smcmc[stonesoup]'``. The first run compiles smcmc's kernels (tens of
seconds); later runs load them from numba's cache.
"""

# %%
# Parameters
# ----------
# The paper's rates: 500 points a scan from each target, 2000 clutter points over
# ``[-100, 100]^2``, measurement covariance ``I``, process noise ``sigma_x = 0.5``.

import argparse
import datetime
import sys
import time

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from stonesoup.dataassociator.tracktotrack import TrackToTruth
from stonesoup.measures import Euclidean
from stonesoup.metricgenerator.manager import MultiManager
from stonesoup.metricgenerator.ospametric import GOSPAMetric, OSPAMetric
from stonesoup.metricgenerator.tracktotruthmetrics import SIAPMetrics
from stonesoup.plotter import Plotter
from stonesoup.simulator.simple import MultiTargetGroundTruthSimulator
from stonesoup.types.state import GaussianState

from smcmc import ConstantVelocity
from smcmc.atomic import atomic_write
from smcmc.interop import stonesoup as sm

parser = argparse.ArgumentParser(description="smcmc in a Stone Soup pipeline")
parser.add_argument("out", nargs="?", default="out/stonesoup_pipeline.png",
                    help="figure file (default: out/stonesoup_pipeline.png)")
parser.add_argument("--quick", action="store_true", help="5 scans and short chains")
parser.add_argument("--seed", type=int, default=1)
# The documentation's build (sphinx-gallery) runs the quick version and shows the figure.
GALLERY = "sphinx_gallery" in sys.modules
args = parser.parse_args(["--quick"] if GALLERY else sys.argv[1:])

LAMBDA_TARGET, LAMBDA_CLUTTER = 500.0, 2000.0
REGION = (-100.0, 100.0, -100.0, 100.0)
AREA = (REGION[1] - REGION[0]) * (REGION[3] - REGION[2])
N_STEPS = 5 if args.quick else 20
N_ITER, N_BURN = (100, 25) if args.quick else (500, 125)
START = datetime.datetime(2000, 1, 1)

# %%
# Ground truth: Stone Soup's simulator
# ------------------------------------
# Two targets that exist for the whole run (no births, no deaths), moving by smcmc's
# near-constant-velocity model written as Stone Soup's transition model.

motion = ConstantVelocity(dt=1.0, sigma_x=0.5)
# ConstantVelocity(q = 0.25) in x and in y; its own seed drives the truth's process noise.
transition = sm.transition_model(motion, seed=args.seed)
starts = [np.array([-30.0, 1.0, -10.0, 1.0]), np.array([30.0, -1.0, -10.0, 1.0])]
truth_sim = MultiTargetGroundTruthSimulator(
    transition_model=transition,
    initial_state=GaussianState([0, 0, 0, 0], np.eye(4), timestamp=START),
    birth_rate=0.0, death_probability=0.0, preexisting_states=starts,
    number_steps=N_STEPS, timestep=datetime.timedelta(seconds=1), seed=args.seed,
)

# %%
# Detections: the Poisson point model
# -----------------------------------
# Each target returns Poisson(500) points ``N(Hx, I)`` per scan and the clutter Poisson(2000)
# uniform points; the simulator draws from its own seed.

measurement = sm.position_measurement_model(np.eye(2))  # LinearGaussian, mapping (0, 2)
detector = sm.PoissonDetectionSimulator(
    groundtruth=truth_sim, measurement_model=measurement, lambda_target=LAMBDA_TARGET,
    lambda_clutter=LAMBDA_CLUTTER, clutter_region=REGION, seed=args.seed,
)

# %%
# The tracker: smcmc's sequential MCMC as a Stone Soup ``Tracker``
# ----------------------------------------------------------------
# The model is built from the same Stone Soup transition and measurement models and the
# rates; the prior is one Stone Soup ``GaussianState`` per target, of the state one interval
# before the first scan. The default ``method="subsampled"`` is smcmc's fast sampler, for
# several targets as for one.

model = sm.tracking_model(transition, measurement, lambda_target=[LAMBDA_TARGET] * 2,
                          lambda_clutter=LAMBDA_CLUTTER, clutter_area=AREA)
prior = [GaussianState(s - [s[1], 0, s[3], 0], np.diag([1.0, 0.1, 1.0, 0.1])) for s in starts]
tracker = sm.SMCMCTracker(detector=detector, model=model, prior=prior, method="subsampled",
                          seed=args.seed, n_iter=N_ITER, n_burn=N_BURN)

last_detections: set = set()
tick = time.perf_counter()
tracking_seconds = 0.0
for _time, _tracks in tracker:  # what a Stone Soup tracker yields at each scan
    tracking_seconds += tracker.last_update.seconds
    last_detections = detector.detections
wall = time.perf_counter() - tick
tracks = tracker.tracks
truths = set(truth_sim.groundtruth_paths)
print(f"{N_STEPS} scans of about {int(2 * LAMBDA_TARGET + LAMBDA_CLUTTER)} points, "
      f"{len(tracks)} tracks; sampler {tracking_seconds:.2f} s, whole loop {wall:.2f} s "
      "(simulation and conversions included)")

# %%
# Metrics: Stone Soup's ``MultiManager``
# --------------------------------------
# OSPA and GOSPA on the positions (cut-off 10), SIAP with a track-to-truth association.

position = Euclidean(mapping=(0, 2))
generators = [
    OSPAMetric(c=10, p=1, measure=position, generator_name="OSPA",
               tracks_key="tracks", truths_key="truths"),
    GOSPAMetric(c=10, p=2, measure=position, generator_name="GOSPA",
                tracks_key="tracks", truths_key="truths"),
    SIAPMetrics(position_measure=position, velocity_measure=Euclidean(mapping=(1, 3)),
                generator_name="SIAP", tracks_key="tracks", truths_key="truths"),
]
manager = MultiManager(generators, associator=TrackToTruth(association_threshold=10))
manager.add_data({"tracks": tracks, "truths": truths})
metrics = manager.generate_metrics()

ospa = metrics["OSPA"]["OSPA distances"].value
gospa = metrics["GOSPA"]["GOSPA Metrics"].value
ospa_t = [(m.timestamp - START).total_seconds() for m in ospa]
gospa_t = [(m.timestamp - START).total_seconds() for m in gospa]
print(f"OSPA (c = 10, p = 1): mean {np.mean([m.value for m in ospa]):.3f}")
print(f"GOSPA (c = 10, p = 2): mean {np.mean([m.value['distance'] for m in gospa]):.3f}")
for name in ("SIAP Completeness", "SIAP Ambiguity", "SIAP Spuriousness",
             "SIAP Position Accuracy", "SIAP Velocity Accuracy"):
    print(f"{name}: {float(metrics['SIAP'][name].value):.3f}")

# %%
# Figure: Stone Soup's ``Plotter``
# --------------------------------
# Truth, the last scan's detections (target points and clutter) and the tracks with their
# uncertainty ellipses; beside it, OSPA and GOSPA per scan.

fig, (ax_map, ax_metric) = plt.subplots(1, 2, figsize=(13, 6))
plotter = Plotter(fig=fig, ax=ax_map)
plotter.plot_measurements(last_detections, [0, 2], label="Last scan", alpha=0.3)
plotter.plot_ground_truths(truths, [0, 2])
plotter.plot_tracks(tracks, [0, 2], uncertainty=True, markersize=3)
ax_map.set_title(f"{len(tracks)} targets, {N_STEPS} scans")
# Around the targets: the clutter covers the whole region.
path_xy = np.array([[s.state_vector[0, 0], s.state_vector[2, 0]] for p in truths for s in p])
lo, hi = path_xy.min(axis=0) - 15, path_xy.max(axis=0) + 15
ax_map.set_aspect("equal", adjustable="box")
ax_map.set_xlim(lo[0], hi[0])
ax_map.set_ylim(lo[1], hi[1])
ax_metric.plot(ospa_t, [m.value for m in ospa], label="OSPA (c = 10, p = 1)")
ax_metric.plot(gospa_t, [m.value["distance"] for m in gospa], label="GOSPA (c = 10, p = 2)")
ax_metric.set_xlabel("seconds since the first scan")
ax_metric.set_ylabel("distance")
ax_metric.legend()
fig.tight_layout()
if not GALLERY:
    atomic_write(args.out, lambda tmp: fig.savefig(tmp, dpi=100))
    plt.close(fig)
    print(f"figure: {args.out}")

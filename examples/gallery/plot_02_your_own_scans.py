"""
Your own scans
==============

Real data comes as a table of points, one row per point with its scan number. This example
writes such a table (from a simulation, so that there is a truth to compare with), then does
what you would do with a sensor's file: read it, describe the model, track, and look at the
results.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import smcmc
from smcmc.data.io import read_truth, write_truth

workdir = tempfile.TemporaryDirectory()
folder = Path(workdir.name)
sim = smcmc.simulate(smcmc.ScenarioConfig(n_steps=6, lambda_target=100, lambda_clutter=1500),
                     seed=4)
smcmc.write_scans(folder / "scans.csv", sim.scans)          # columns scan, x, y
write_truth(folder / "truth.csv", sim.truth)                 # columns scan, x, y, vx, vy
print(pd.read_csv(folder / "scans.csv").head())

# %%
# Files in
# --------
# CSV, Parquet and NPZ hold the same columns; an optional ``time`` column (constant within a
# scan, increasing) gives irregular sampling intervals. A scan with no rows is an empty scan:
# the filter predicts through it.

data = smcmc.read_scans(folder / "scans.csv")
truth = read_truth(folder / "truth.csv")
print(len(data.scans), "scans;", [s.shape[0] for s in data.scans], "points")

# %%
# The model
# ---------
# Near-constant-velocity motion and the Poisson target-plus-clutter likelihood: the rates are
# the mean points a scan, ``clutter_area`` the area the clutter is spread over.

model = smcmc.TrackingModel(
    smcmc.ConstantVelocity(dt=1.0, sigma_x=0.5),
    smcmc.PoissonClutterLikelihood(lambda_target=100, lambda_clutter=1500, clutter_area=4e4,
                                   meas_cov=np.eye(2)),
)

# %%
# Track
# -----
# The prior of the state one interval before the first scan, then any method. With ``truth``
# the result carries the RMSE per scan.

result = smcmc.track(
    scans=data.scans, times=data.times, model=model, truth=truth,
    prior_mean=[-10, -10, 1, 1], prior_cov=np.diag([1, 1, 0.1, 0.1]),
    method="subsampled", seed=0, n_iter=200, n_burn=50,
)
summary = result.summary()
print({k: summary[k] for k in ("method", "rmse", "subsample_fraction",
                               "likelihood_evaluations", "n_steps")})

# %%
# Results
# -------
# ``estimates`` (T, 4) are the posterior means, ``covariances`` (T, 4, 4) the sample
# covariances, ``particles`` (T, N - N_burn, 4) every scan's kept samples. Here, the posterior
# sd of the position per scan next to its error:

sd = np.sqrt(result.covariances[:, [0, 1], [0, 1]])
err = np.abs(result.estimates[:, :2] - truth[:, :2])
table = pd.DataFrame({"x": result.estimates[:, 0], "y": result.estimates[:, 1],
                      "sd x": sd[:, 0], "sd y": sd[:, 1], "|error x|": err[:, 0],
                      "|error y|": err[:, 1]}, index=pd.RangeIndex(1, 7, name="scan"))
print(table.round(3))

fig, ax = plt.subplots(figsize=(5, 5), layout="constrained")
for k, s in enumerate(data.scans):
    near = s[np.hypot(*(s - result.estimates[k, :2]).T) < 4]
    ax.scatter(near[:, 0], near[:, 1], s=3, color="0.7", lw=0)
ax.plot(truth[:, 0], truth[:, 1], "k--o", ms=3, label="truth")
ax.errorbar(result.estimates[:, 0], result.estimates[:, 1], xerr=2 * sd[:, 0],
            yerr=2 * sd[:, 1], fmt="x", color="tab:red", label="estimate ± 2 sd")
ax.set(aspect="equal", xlabel="x", ylabel="y", title="points within 4 of each estimate")
ax.legend()
plt.show()
workdir.cleanup()

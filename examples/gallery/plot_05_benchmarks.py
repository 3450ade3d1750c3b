"""
Benchmarks: a side-by-side timing
=================================

Every method on the same scans, one after the other in this process, after each method's
kernels are compiled (``smcmc.tracking.warm.warm_up``), so that numba's compilation is not in the
times. The scenario is the paper's (about 2500 points a scan), shortened to 5 scans and
``N = 200``. The figures are printed, not checked: absolute seconds drift with the machine
and whatever else runs on it, ratios measured side by side much less. The suite behind the
README's tables is ``smcmc bench`` (``--quick`` for a smoke run).
"""

import os
import platform

import matplotlib.pyplot as plt
import numpy as np

import smcmc
from smcmc.tracking.warm import warm_up

scenario = smcmc.simulate(smcmc.ScenarioConfig(n_steps=5), seed=5)
configs = {
    "standard": {"method": "standard"},
    "standard, no index": {"method": "standard", "index": False},
    "subsampled (fast)": {"method": "subsampled"},
    "delayed (exact)": {"method": "delayed"},
    "subsampled (paper)": {"method": "subsampled", "variant": "paper"},
    "laplace": {"method": "laplace"},
    "bootstrap (500)": {"method": "bootstrap"},
}
for kw in configs.values():
    warm_up(kw["method"], {k: v for k, v in kw.items() if k != "method"})

# %%
# Three repeats each, the median kept.

seconds, rmse = {}, {}
for name, kw in configs.items():
    runs = [smcmc.track(scenario, seed=s, n_iter=200, n_burn=50, **kw) for s in range(3)]
    seconds[name] = float(np.median([r.seconds for r in runs]))
    rmse[name] = float(np.mean([r.mean_rmse for r in runs]))

print(f"{os.cpu_count()} cores, {platform.machine()}, {scenario.n_points.mean():.0f} points a scan")
ref = seconds["standard"]
print(f"{'configuration':<20} {'s / scan':>9} {'/ standard':>10} {'mean RMSE':>9}")
for name in configs:
    print(f"{name:<20} {seconds[name] / scenario.n_steps:>9.5f} {seconds[name] / ref:>10.3f} "
          f"{rmse[name]:>9.4f}")

# %%

fig, ax = plt.subplots(figsize=(7, 3.8), layout="constrained")
names = list(configs)
ax.barh(names, [seconds[n] / ref for n in names], color="tab:blue")
ax.axvline(1.0, color="black", lw=0.8)
ax.set(xscale="log", xlabel="time / standard sampler (median of 3, this build's machine)")
ax.invert_yaxis()
plt.show()

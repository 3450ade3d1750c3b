"""
Many targets
============

``K`` targets in one scan: the points are the superposition of the targets' Poisson processes
and the clutter's. The ``crossing`` preset sends two targets across the centre at 60°, the
``parallel`` preset moves them side by side a few measurement sds apart; both draw the truth
from its nominal straight lines, so that the scenario is what its name says. ``standard``,
``subsampled`` (the fast sampler) and ``delayed`` track ``K`` targets; GOSPA (α = 2) scores
the estimates against the truth, with its localisation, missed and false parts.
"""

import matplotlib.pyplot as plt

import smcmc
from smcmc.data.presets import preset

scenarios = {
    "crossing": smcmc.simulate(preset("crossing", n_steps=8), seed=1),
    "parallel": smcmc.simulate(preset("parallel", n_targets=2, separation=3.0, n_steps=8),
                               seed=1),
}
results = {}
for name, sc in scenarios.items():
    for method in ("standard", "subsampled", "delayed"):
        r = smcmc.track(sc, method=method, seed=2, n_iter=200, n_burn=50)
        results[name, method] = r
        g = r.gospa()
        print(f"{name:>8} {method:>8}: K = {r.n_targets}, mean GOSPA {g['distance'].mean():.3f} "
              f"(c = {r.gospa_cutoff:g}), label swaps {r.label_swaps}, "
              f"RMSE per target {[round(x, 4) for x in r.summary()['assigned_rmse']]}")

# %%
# The layout of a result of K targets
# -----------------------------------
# A target axis after the scan (and sample) axis.

r = results["crossing", "subsampled"]
print("estimates", r.estimates.shape, "particles", r.particles.shape, "truth", r.truth.shape)

# %%
# Tracks and GOSPA per scan
# -------------------------

fig, axes = plt.subplots(2, 2, figsize=(10, 8), height_ratios=[3, 1.2], layout="constrained")
for col, name in enumerate(scenarios):
    sc, r = scenarios[name], results[name, "subsampled"]
    ax = axes[0, col]
    last = sc.scans[-1]
    ax.scatter(last[:, 0], last[:, 1], s=2, c="0.8", lw=0)
    for t in range(r.n_targets):
        colour = f"C{t}"
        ax.plot(sc.truth[:, t, 0], sc.truth[:, t, 1], "--", color=colour, label=f"truth {t}")
        ax.plot(r.estimates[:, t, 0], r.estimates[:, t, 1], "-x", color=colour,
                label=f"estimate {t}")
    lo, hi = sc.truth[..., :2].min(axis=(0, 1)) - 3, sc.truth[..., :2].max(axis=(0, 1)) + 3
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), aspect="equal",
           title=f"{name} (subsampled)")
    ax.legend(fontsize="x-small")
    for method in ("standard", "subsampled", "delayed"):
        axes[1, col].plot(range(1, sc.n_steps + 1), results[name, method].gospa()["distance"],
                          "-o", ms=3, label=method)
    axes[1, col].set(xlabel="scan", ylabel="GOSPA")
    axes[1, col].legend(fontsize="small")
plt.show()

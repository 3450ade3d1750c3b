"""
Quick start
===========

Simulate the paper's scenario, track it with the standard sampler (the paper's Algorithm 1) and
the fast subsampled one, and compare accuracy and cost. The run is shortened (8 scans,
``N = 200`` iterations a scan) so that it takes seconds; drop ``n_steps``, ``n_iter`` and
``n_burn`` for the paper's parameters.
"""

import matplotlib.pyplot as plt

import smcmc

config = smcmc.ScenarioConfig(n_steps=8)  # lambda_X = 500, lambda_C = 2000, Sigma = I
scenario = smcmc.simulate(config, seed=1)
print(f"{scenario.n_steps} scans, {scenario.n_points.mean():.0f} points a scan on average")

# %%
# Track
# -----
# The same seed gives the same numbers, in any process.

runs = {
    m: smcmc.track(scenario, method=m, seed=2, n_iter=200, n_burn=50)
    for m in ("standard", "subsampled", "delayed")
}
for name, r in runs.items():
    print(f"{name:>10}: mean RMSE {r.mean_rmse:.4f}, D {r.subsample_fraction:.3f}, "
          f"{r.likelihood_evaluations:>9,} likelihood terms")

# %%
# What a result holds
# -------------------
# ``estimates`` are the posterior means of ``[x, y, vx, vy]`` per scan, ``particles`` the kept
# samples of every scan, ``rmse`` the position error per scan against the truth.

r = runs["subsampled"]
print(r.estimates.shape, r.particles.shape, r.covariances.shape)
print("acceptance:", {k: round(v, 3) for k, v in r.acceptance.items()})

# %%
# Draw the last scan
# ------------------

fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(10, 4.5), layout="constrained")
pts = scenario.scans[-1]
ax.scatter(pts[:, 0], pts[:, 1], s=2, c="0.75", lw=0, label="last scan's points")
ax.plot(scenario.truth[:, 0], scenario.truth[:, 1], "k--o", ms=3, label="truth")
ax.plot(r.estimates[:, 0], r.estimates[:, 1], "-x", color="tab:red", label="estimate")
ax.scatter(r.particles[-1, :, 0], r.particles[-1, :, 1], s=4, alpha=0.3, label="particles")
ax.set(xlim=(-12, 2), ylim=(-12, 2), aspect="equal", xlabel="x", ylabel="y")
ax.legend(fontsize="small")
for name, res in runs.items():
    ax_err.plot(range(1, scenario.n_steps + 1), res.rmse, "-o", ms=3, label=name)
ax_err.set(xlabel="scan", ylabel="position RMSE", title="error per scan")
ax_err.legend()
plt.show()

# %%
# The same run as an animation
# ----------------------------
# :func:`smcmc.figures.animation.animate` writes a GIF, a frame per scan (``smcmc track --animate``
# on the command line)::
#
#     from smcmc.figures.animation import animate
#     animate(r, scenario.scans, "track.gif")

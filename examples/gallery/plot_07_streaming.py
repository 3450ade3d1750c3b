"""
Streaming: one scan at a time
=============================

A sensor delivers one scan at a time. :class:`smcmc.Tracker` filters each as it arrives and
returns that scan's estimate at once (:class:`smcmc.ScanUpdate`); ``track()`` is the loop over
the same step, so the numbers are the same, bit for bit. A tracker can be checkpointed between
scans and restored, and it then goes on with exactly the numbers it would have given.

On the command line the same runs as ``smcmc track --follow -`` over lines ``scan,x,y[,time]``
(one JSON line per finished scan; ``--checkpoint PATH`` resumes where a killed run stopped).
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import smcmc

sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=8), seed=3)
times = np.cumsum(np.r_[1.0, np.full(7, 0.8)])  # irregular stamps: each interval its transition

tracker = smcmc.Tracker(sc.model, sc.prior_mean, sc.prior_cov, method="subsampled", seed=1,
                        n_iter=300, n_burn=75)
updates = []
for k, (points, t) in enumerate(zip(sc.scans, times, strict=True)):
    up = tracker.update(points, time=t)
    updates.append(up)
    print(f"scan {up.scan} at t = {up.time:.1f}: {up.n_points} points, estimate "
          f"{np.round(up.mean[:2], 3)}, sd {np.round(np.sqrt(np.diag(up.cov)[:2]), 3)}, "
          f"D {up.diagnostics['subsample_fraction']:.4f}")
    if k == 3:
        # A checkpoint between scans: an atomic, self-describing file.
        ckpt = Path(tempfile.mkdtemp()) / "tracker.ckpt"
        tracker.save(ckpt)

# %%
# Restored from the checkpoint, the tracker gives the same numbers
# ----------------------------------------------------------------

restored = smcmc.Tracker.load(ckpt)
for points, t, up in zip(sc.scans[4:], times[4:], updates[4:], strict=True):
    again = restored.update(points, time=t)
    assert np.array_equal(again.samples, up.samples)
print(f"restored from the checkpoint of scan 3: scans 4-7 identical, bit for bit "
      f"({restored.scans_done} scans done)")

# %%
# ... and ``track()`` on the whole recording gives them too
# ---------------------------------------------------------

whole = smcmc.track(scans=sc.scans, model=sc.model, prior_mean=sc.prior_mean,
                    prior_cov=sc.prior_cov, times=times, method="subsampled", seed=1,
                    n_iter=300, n_burn=75)
assert np.array_equal(whole.estimates, np.stack([u.mean for u in updates]))
print("track() on the whole recording: the same estimates")

# %%
# The estimates as they arrived
# -----------------------------

est = np.stack([u.mean for u in updates])
fig, ax = plt.subplots(figsize=(6, 5))
ax.plot(sc.truth[:, 0], sc.truth[:, 1], "k--", label="truth")
ax.plot(est[:, 0], est[:, 1], "o-", label="Tracker.update, scan by scan")
for u in updates:
    s = u.samples[::10]
    ax.scatter(s[:, 0], s[:, 1], s=2, alpha=0.3, color="C1")
ax.set(aspect="equal", xlabel="x", ylabel="y", title="Streaming estimates")
ax.legend()
plt.show()

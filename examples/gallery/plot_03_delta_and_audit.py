"""
Choosing δ and reading the audit
================================

``delta`` is the probability that one subsampled MH decision differs from the decision on all
points (the paper's Algorithm 3). A larger ``delta`` stops earlier, so it draws fewer points
(the paper's ``D``); a smaller one is closer to the exact chain. ``audit=True`` makes every
decision a second time on the full data and counts the disagreements, without counting that
work as cost: it measures the price of a ``delta`` on your data.

The paper's variant (first-order proxies, Algorithms 2 and 3 as published) and the fast default
(a second-order screen, delayed acceptance, subsampled corrections with strata) on the same
short scenario.
"""

import matplotlib.pyplot as plt

import smcmc

scenario = smcmc.simulate(smcmc.ScenarioConfig(n_steps=5), seed=3)
deltas = (0.01, 0.05, 0.1, 0.3)
rows = []
for variant in ("paper", "fast"):
    for delta in deltas:
        r = smcmc.track(scenario, method="subsampled", variant=variant, delta=delta, seed=1,
                        n_iter=200, n_burn=50, audit=True)
        audit = r.diagnostics["audit"]
        bad = audit["disagreements"]  # the paper's variant splits them by move type
        bad = sum(bad.values()) if isinstance(bad, dict) else bad
        rows.append((variant, delta, r.subsample_fraction, audit["decisions"], bad,
                     audit["disagreement_fraction"], r.mean_rmse))

print(f"{'variant':>7} {'delta':>6} {'D':>7} {'decisions':>9} {'differ':>6} {'fraction':>8} "
      f"{'RMSE':>7}")
for variant, delta, d, n, bad, frac, rmse in rows:
    print(f"{variant:>7} {delta:>6} {d:>7.4f} {n:>9} {bad:>6} {frac:>8.4f} {rmse:>7.4f}")

# %%
# Reading the audit
# -----------------
# ``decisions`` counts the decisions that were subsampled (the fast variant's screen rejects
# most proposals in O(1), and those are not audited: no points were drawn); the paper's variant
# splits the differing ones by move (joint draw, refinement). The guarantee is a fraction of at
# most ``delta``; in practice the empirical Bernstein bound is conservative and the fraction is
# far below it. The fast variant also reports how often its screen let a move through and
# whether its guard switched the screen off:

r = smcmc.track(scenario, method="subsampled", seed=1, n_iter=200, n_burn=50, audit=True)
print("audit:", r.diagnostics["audit"])
print("screen pass:", r.diagnostics["screen_pass_fraction"])
print("guard:", r.diagnostics["guard"])

# %%
# The cost of a smaller δ
# -----------------------

fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
for variant, marker in (("paper", "o"), ("fast", "s")):
    d = [row[2] for row in rows if row[0] == variant]
    ax.plot(deltas, d, marker=marker, label=f"variant={variant!r}")
ax.set(xscale="log", yscale="log", xlabel="delta", ylabel="D (fraction of points drawn)",
       title="points drawn against delta")
ax.legend()
plt.show()

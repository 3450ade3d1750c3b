"""
The paper's studies, quick preset
=================================

The paper's three studies ship as data (``smcmc.experiments.builtin_studies()``):
``measurements`` (Fig. 1: total points a scan at clutter:target 4:1), ``ratio`` (Fig. 2:
clutter:target 1:1 to 24:1) and ``covariance`` (Fig. 3: Σ = s²I). Each runs the standard
sampler, the paper's variant and the fast default on the *same* simulated scenarios, writes one
file per finished task (a rerun computes only what is missing) and a report with the figures.

Here: Fig. 1's study under its quick preset (5 scans, ``N = 100``), one run per setting, in this
process. The numbers are a smoke test, not the paper's; the full study is
``smcmc experiment measurements --jobs 2`` (50 runs a setting).
"""

import tempfile

import matplotlib.pyplot as plt

from smcmc.experiments import builtin_studies, load_results, load_study, run_study, write_report
from smcmc.experiments.summary import summary_table

print("built-in studies:", ", ".join(builtin_studies()))
study = load_study("measurements").quick_preset().replace(runs=1)
print([s.label for s in study.settings], [m.label for m in study.methods])

workdir = tempfile.TemporaryDirectory()
out = workdir.name
summary = run_study(study, out, backend="serial", progress=False)
print(f"{summary.computed} tasks computed in {summary.seconds:.1f} s")

# %%
# The results
# -----------
# One record per task (setting, run, method): the RMSE per scan, the paper's D, the
# likelihood evaluations, the seconds and the calibration of the run (NEES, coverage, lost
# track). The report's table sums them up per setting and method, with Monte Carlo standard
# errors (none here, with one run) and the ratios to the reference method.

df = load_results(out)
table = summary_table(df, [m.label for m in study.methods], study.reference)
cols = ["setting", "method", "runs", "rmse", "d", "eval_ratio", "time_ratio"]
print(table[cols].to_string(index=False, float_format=lambda x: f"{x:.4g}"))

# %%
# The report
# ----------
# ``write_report`` writes ``report.md`` and the study's figure: (a) RMSE per scan, (b) D per
# setting, (c) the time and evaluation ratios to the standard sampler.

report = write_report(out)
figure = report.parent / "figures" / "measurements.png"
fig, ax = plt.subplots(figsize=(10, 7), layout="constrained")
ax.imshow(plt.imread(figure))
ax.set_axis_off()
plt.show()
workdir.cleanup()

"""Heavy-tailed paired comparisons of a study folder against its `standard` runs.

Usage: ``python benchmarks/paired_medians.py STUDY_DIR``. Where a few lost tracks dominate the
mean RMSE (the low-rate cells of the regime sweep), the mean paired difference says little; this
prints, per cell and method, the median of the per-run RMSE ratio to `standard` and the mean
paired difference over the runs in which neither method lost the track (± its standard error).
"""

import sys

import numpy as np

from smcmc.experiments.store import load_results


def main() -> None:
    d = load_results(sys.argv[1])
    rmse = d.pivot_table(index=["setting", "run"], columns="method", values="mean_rmse")
    lost = d.pivot_table(index=["setting", "run"], columns="method", values="lost")
    print("| cell | method | median RMSE ratio | ΔRMSE %, both kept | runs both kept |")
    print("|---|---|---|---|---|")
    for cell in dict.fromkeys(d["setting"]):
        x, lk = rmse.loc[cell], lost.loc[cell].astype(bool)
        for m in x.columns.drop("standard"):
            ratio = np.median(x[m] / x["standard"])
            both = ~lk["standard"] & ~lk[m]
            diff = (x[m] - x["standard"])[both] / x["standard"][both].mean() * 100
            se = diff.std(ddof=1) / np.sqrt(both.sum())
            print(f"| {cell} | {m} | {ratio:.3f} | {diff.mean():+.1f} ± {se:.1f} | {both.sum()} |")


if __name__ == "__main__":
    main()

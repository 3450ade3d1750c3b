"""Before/after table of the regime sweep for the surrogate-screened samplers.

Usage: ``python benchmarks/regimes_before_after.py AFTER_DIR BEFORE_DIR``. ``AFTER_DIR`` is a
``regimes`` study folder; ``BEFORE_DIR`` the same cells and runs computed by an earlier commit for
the methods ``fast`` and ``delayed`` only. Both are paired with the ``standard`` runs of
``AFTER_DIR``: the standard kernel and every seed (scenario and sampler, by label) are the same
in both commits, so its runs serve both. Prints a Markdown table.
"""

import sys

import numpy as np
import pandas as pd

from smcmc.experiments.store import load_results


def per_run(df: pd.DataFrame, method: str) -> pd.DataFrame:
    return df[df["method"] == method].set_index(["setting", "run"])


def rows(after: pd.DataFrame, before: pd.DataFrame) -> list[dict]:
    std = per_run(after, "standard")
    out = []
    for label in dict.fromkeys(after["setting"]):
        ref = std.loc[label].add_suffix("_s")
        for name, df in (("before", before), ("after", after)):
            for method in ("fast", "delayed"):
                d = per_run(df, method)
                if label not in d.index.get_level_values(0):
                    continue
                j = ref.join(d.loc[label].add_suffix("_m"), how="inner")
                diff = (j["mean_rmse_m"] - j["mean_rmse_s"]) / j["mean_rmse_s"].mean() * 100
                se = diff.std(ddof=1) / np.sqrt(len(j))
                out.append({
                    "cell": label,
                    "method": f"{method} {name}",
                    "runs": len(j),
                    "diff": f"{diff.mean():+.1f} ± {se:.1f}",
                    "lost": f"{int(j['lost_m'].sum())}/{len(j)} ({int(j['lost_s'].sum())})",
                    "worst": f"{j['mean_rmse_m'].max():.3g} ({j['mean_rmse_s'].max():.3g})",
                    "nees": f"{j['nees_mean_m'].mean():.2f} ({j['nees_mean_s'].mean():.2f})",
                })
    return out


def main() -> None:
    table = rows(load_results(sys.argv[1]), load_results(sys.argv[2]))
    print("| cell | method | runs | ΔRMSE vs standard % | lost (standard) "
          "| worst run RMSE (standard) | NEES (standard) |")
    print("|---|---|---|---|---|---|---|")
    for r in table:
        print(f"| {r['cell']} | {r['method']} | {r['runs']} | {r['diff']} | {r['lost']} "
              f"| {r['worst']} | {r['nees']} |")


if __name__ == "__main__":
    main()

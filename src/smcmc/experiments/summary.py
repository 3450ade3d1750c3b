"""From task records to the numbers the figures and the report show.

Monte Carlo standard errors are over independent runs: ``sd(ddof=1) / sqrt(n)`` of the per-run
values, ``nan`` with fewer than two runs. Ratios against the reference method are formed per
run (both methods tracked the same scenario) and then averaged, so their standard error is that
of a paired comparison.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from smcmc.metrics import position_rmse


def mean_se(values) -> tuple[float, float]:
    """Mean and Monte Carlo standard error of independent per-run values (NaNs dropped)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    se = float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(x.mean()), se


def rmse_per_step(df: pd.DataFrame, setting_index: int, method: str) -> np.ndarray:
    """Position RMSE per time step over runs, the paper's way (``combine="paper"``)."""
    rows = df[(df["setting_index"] == setting_index) & (df["method"] == method)]
    if rows.empty:
        return np.empty(0)
    est = np.stack([_xy(x, y) for x, y in zip(rows["est_x"], rows["est_y"], strict=True)])
    truth = np.stack([_xy(x, y) for x, y in zip(rows["truth_x"], rows["truth_y"], strict=True)])
    return position_rmse(est, truth, combine="paper")


def paired_ratio(df: pd.DataFrame, column: str, method: str, reference: str) -> pd.DataFrame:
    """Per (setting, run) ratio ``column[method] / column[reference]`` of runs both finished."""
    wide = df.pivot_table(index=["setting_index", "run"], columns="method", values=column)
    if method not in wide or reference not in wide:
        return pd.DataFrame(columns=["setting_index", "run", "ratio"])
    ratio = (wide[method] / wide[reference]).dropna()
    return ratio.rename("ratio").reset_index()


def summary_table(df: pd.DataFrame, methods: list[str], reference: str) -> pd.DataFrame:
    """One row per (setting, method): runs, RMSE, D, evaluation and time ratios, with errors.

    Columns: ``setting_index, setting, method, runs, rmse, rmse_se, rmse_paper, d, d_se,
    eval_ratio, eval_ratio_se, time_ratio, time_ratio_se``; ``rmse`` is the mean over runs of
    each run's mean-over-scans RMSE, ``rmse_paper`` the mean over scans of
    :func:`rmse_per_step`. Ratios are ``nan`` for the reference itself.
    """
    rows = []
    if df.empty:
        return pd.DataFrame(rows)
    ratios = {
        (col, m): paired_ratio(df, col, m, reference)
        for col in ("likelihood_evaluations", "seconds")
        for m in methods
        if m != reference
    }
    labels = df.drop_duplicates("setting_index").set_index("setting_index")["setting"]
    for s, label in labels.sort_index().items():
        for m in methods:
            sub = df[(df["setting_index"] == s) & (df["method"] == m)]
            if sub.empty:
                continue
            rmse, rmse_se = mean_se(sub["mean_rmse"])
            d, d_se = mean_se(sub["subsample_fraction"])
            row = {
                "setting_index": int(s),
                "setting": label,
                "method": m,
                "runs": len(sub),
                "rmse": rmse,
                "rmse_se": rmse_se,
                "rmse_paper": float(np.mean(rmse_per_step(df, s, m))),
                "d": d,
                "d_se": d_se,
            }
            for col, name in (("likelihood_evaluations", "eval_ratio"), ("seconds", "time_ratio")):
                if m == reference:
                    row[name], row[f"{name}_se"] = float("nan"), float("nan")
                    continue
                r = ratios[(col, m)]
                row[name], row[f"{name}_se"] = mean_se(r.loc[r["setting_index"] == s, "ratio"])
            rows.append(row)
    return pd.DataFrame(rows)


def _xy(x, y) -> np.ndarray:
    return np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])

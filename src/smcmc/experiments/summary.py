"""From task records to the numbers the figures and the report show.

Monte Carlo standard errors are over independent runs: ``sd(ddof=1) / sqrt(n)`` of the per-run
values, ``nan`` with fewer than two runs. Ratios against the reference method are formed per
run (both methods tracked the same scenario) and then averaged, so their standard error is that
of a paired comparison; so is the relative RMSE difference.

Task records written before a metric existed (the calibration columns ``nees_mean``,
``coverage50``, ``coverage90``, ``lost``) simply lack it: the table shows ``nan`` there.

A run whose summaries (:data:`FINITE_SUMMARIES`) are not all finite is a *failed* run: it is
counted (column ``failed``) and left out of every mean, error and paired comparison, so that
``runs`` is always the number of runs behind the numbers of its row.

Studies of several targets (records with a ``gospa`` column, :func:`smcmc.experiments.tasks.
target_metrics`) add the GOSPA columns to :func:`summary_table`, the table of
:func:`targets_rows` and the log-log slope of the cost against ``K`` (:func:`cost_slopes`);
the tables of one-target studies are what they were.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from smcmc.metrics.accuracy import position_rmse

#: Summaries of a task record that a usable run has finite (a ``nan`` NEES is not a failure:
#: it marks a singular covariance, see :mod:`smcmc.metrics.accuracy`).
FINITE_SUMMARIES = ("mean_rmse", "subsample_fraction", "likelihood_evaluations", "seconds")


def finite_rows(df: pd.DataFrame) -> pd.Series:
    """Boolean mask of the rows whose :data:`FINITE_SUMMARIES` (those present) are finite."""
    ok = pd.Series(True, index=df.index)
    for col in FINITE_SUMMARIES:
        if col in df:
            ok &= np.isfinite(pd.to_numeric(df[col], errors="coerce").astype(float))
    return ok


def mean_se(values) -> tuple[float, float]:
    """Mean and Monte Carlo standard error of independent per-run values (NaNs dropped)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    se = float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(x.mean()), se


def rmse_per_step(df: pd.DataFrame, setting_index: int, method: str) -> np.ndarray:
    """Position RMSE per time step over runs, the paper's way (``combine="paper"``).

    ``K > 1`` targets: the square root of the mean over runs of each run's squared per-scan
    RMSE after the optimal assignment (the record's ``rmse``), i.e. pooled over runs,
    targets and coordinates."""
    rows = df[(df["setting_index"] == setting_index) & (df["method"] == method)]
    if rows.empty:
        return np.empty(0)
    if "n_targets" in rows and (_column(rows, "n_targets") > 1).any():
        per_run = np.stack([np.asarray(r, dtype=float) for r in rows["rmse"]])
        return np.sqrt((per_run**2).mean(axis=0))
    est = np.stack([_xy(x, y) for x, y in zip(rows["est_x"], rows["est_y"], strict=True)])
    truth = np.stack([_xy(x, y) for x, y in zip(rows["truth_x"], rows["truth_y"], strict=True)])
    return position_rmse(est, truth, combine="paper")


def paired_ratio(df: pd.DataFrame, column: str, method: str, reference: str) -> pd.DataFrame:
    """Per (setting, run) ratio ``column[method] / column[reference]`` of runs both finished."""
    wide = _wide(df, column)
    if method not in wide or reference not in wide:
        return pd.DataFrame(columns=["setting_index", "run", "ratio"])
    ratio = (wide[method] / wide[reference]).dropna()
    return ratio.rename("ratio").reset_index()


def paired_difference_pct(
    values: np.ndarray, reference: np.ndarray
) -> tuple[float, float]:
    r"""Mean paired difference relative to the reference's mean, in percent, and its error.

    :math:`100\,\bar d / \bar r` with :math:`d_i = v_i - r_i` over the pairs where both are
    finite, and standard error :math:`100\,\mathrm{sd}(d) / (\sqrt{n}\,\bar r)` (the
    reference's mean treated as known: its own error is second order for the small
    differences this measures). ``nan`` without pairs; the error is ``nan`` with one pair.
    """
    v = np.asarray(values, dtype=float)
    r = np.asarray(reference, dtype=float)
    ok = np.isfinite(v) & np.isfinite(r)
    if not ok.any():
        return float("nan"), float("nan")
    d, base = v[ok] - r[ok], float(r[ok].mean())
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return float(100.0 * d.mean() / base), 100.0 * se / base


def paired_ratio_of_means(values: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    r"""Ratio of the means of paired values, :math:`\bar v / \bar r = 1 + \bar d / \bar r`
    over the pairs where both are finite, and its standard error
    :math:`\mathrm{sd}(d) / (\sqrt{n}\,\bar r)`: :func:`paired_difference_pct` as a ratio
    (the pairing the RMSE difference uses, robust to runs whose reference value is near 0)."""
    pct, se = paired_difference_pct(values, reference)
    return 1.0 + pct / 100.0, se / 100.0


def _column(df: pd.DataFrame, name: str) -> pd.Series:
    """``df[name]`` as floats, all ``nan`` if the records predate that column."""
    if name not in df:
        return pd.Series(np.nan, index=df.index, dtype=float)
    return pd.to_numeric(df[name], errors="coerce").astype(float)


def _wide(df: pd.DataFrame, column: str) -> pd.DataFrame:
    frame = df[["setting_index", "run", "method"]].assign(value=_column(df, column))
    return frame.pivot_table(
        index=["setting_index", "run"], columns="method", values="value", dropna=False
    )


def summary_table(df: pd.DataFrame, methods: list[str], reference: str) -> pd.DataFrame:
    r"""One row per (setting, method): runs, RMSE, D, evaluation and time ratios, calibration.

    Columns: ``setting_index, setting, method, runs, failed, rmse, rmse_se, rmse_paper, d, d_se,
    eval_ratio, eval_ratio_se, time_ratio, time_ratio_se``; ``rmse`` is the mean over runs of
    each run's mean-over-scans RMSE, ``rmse_paper`` the mean over scans of
    :func:`rmse_per_step`. Ratios are ``nan`` for the reference itself.

    Then: ``rmse_diff_pct, rmse_diff_pct_se`` (:func:`paired_difference_pct` of the runs'
    mean RMSE against the reference's on the same scenarios), ``time_ratio_median`` (median
    of the paired time ratios), ``lost_rate, lost_rate_se`` (fraction of runs that lost the
    target, binomial error :math:`\sqrt{p(1-p)/n}`), ``nees, nees_se`` (mean over runs of each
    run's mean NEES; 4 when calibrated), ``coverage50, coverage50_se, coverage90,
    coverage90_se`` (mean over runs of each run's fraction of covered scans; the level when
    calibrated), ``ess_position, ess_velocity, kept`` (with ``_se``: the means over runs of each
    run's median effective sample size over scans, and the samples a scan keeps; ``nan`` for a
    method without a chain). Every mean is over all runs, lost ones included. ``runs`` counts the
    runs with finite summaries, ``failed`` the others (:func:`finite_rows`), which no statistic
    includes: neither their own method's nor, in paired comparisons, the other method's run
    on the same scenario.
    """
    rows = []
    if df.empty:
        return pd.DataFrame(rows)
    labels = df.drop_duplicates("setting_index").set_index("setting_index")["setting"]
    ok = finite_rows(df)
    n_failed = df[~ok].groupby(["setting_index", "method"]).size()
    df = df[ok]
    ratios = {
        (col, m): paired_ratio(df, col, m, reference)
        for col in ("likelihood_evaluations", "seconds")
        for m in methods
        if m != reference
    }
    rmse_wide = _wide(df, "mean_rmse")
    several = "gospa" in df
    gospa_wide = _wide(df, "gospa") if several else None
    for s, label in labels.sort_index().items():
        for m in methods:
            sub = df[(df["setting_index"] == s) & (df["method"] == m)]
            failed = int(n_failed.get((s, m), 0))
            if sub.empty and not failed:
                continue
            rmse, rmse_se = mean_se(sub["mean_rmse"])
            d, d_se = mean_se(sub["subsample_fraction"])
            row = {
                "setting_index": int(s),
                "setting": label,
                "method": m,
                "runs": len(sub),
                "failed": failed,
                "rmse": rmse,
                "rmse_se": rmse_se,
                # Per-step RMSE needs the per-scan estimates, which summary rows (the bench's
                # raw.csv) do not carry.
                "rmse_paper": (
                    float(np.mean(rmse_per_step(df, s, m)))
                    if "est_x" in df and not sub.empty
                    else float("nan")
                ),
                "d": d,
                "d_se": d_se,
            }
            for col, name in (("likelihood_evaluations", "eval_ratio"), ("seconds", "time_ratio")):
                if m == reference:
                    row[name], row[f"{name}_se"] = float("nan"), float("nan")
                    continue
                r = ratios[(col, m)]
                row[name], row[f"{name}_se"] = mean_se(r.loc[r["setting_index"] == s, "ratio"])
            row.update(_calibration(sub))
            row["rmse_diff_pct"], row["rmse_diff_pct_se"] = float("nan"), float("nan")
            row["time_ratio_median"] = float("nan")
            if m != reference and m in rmse_wide and reference in rmse_wide:
                pairs = rmse_wide.loc[s] if s in rmse_wide.index.get_level_values(0) else None
                if pairs is not None:
                    row["rmse_diff_pct"], row["rmse_diff_pct_se"] = paired_difference_pct(
                        pairs[m].to_numpy(), pairs[reference].to_numpy()
                    )
                t = ratios[("seconds", m)]
                t = t.loc[t["setting_index"] == s, "ratio"].astype(float)
                row["time_ratio_median"] = float(t.median()) if len(t) else float("nan")
            if several:
                row.update(_target_columns(sub, s, m, reference, gospa_wide))
            rows.append(row)
    return pd.DataFrame(rows)


def _target_columns(
    sub: pd.DataFrame, s: int, m: str, reference: str, gospa_wide: pd.DataFrame
) -> dict[str, float]:
    """The columns :func:`summary_table` adds for records of several targets."""
    k = _column(sub, "n_targets").dropna()
    out: dict[str, float] = {"n_targets": float(k.median()) if len(k) else float("nan")}
    out["gospa"], out["gospa_se"] = mean_se(_column(sub, "gospa"))
    for part in ("localisation", "missed", "false"):
        out[f"gospa_{part}"] = mean_se(_column(sub, f"gospa_{part}"))[0]
    out["label_swaps"], out["label_swaps_se"] = mean_se(_column(sub, "label_swaps"))
    per_scan = _column(sub, "seconds") / _column(sub, "n_steps")
    per_scan = per_scan[np.isfinite(per_scan)]
    out["seconds_per_scan"] = float(per_scan.median()) if len(per_scan) else float("nan")
    out["gospa_ratio"], out["gospa_ratio_se"] = float("nan"), float("nan")
    if (
        m != reference
        and m in gospa_wide
        and reference in gospa_wide
        and s in gospa_wide.index.get_level_values(0)
    ):
        pairs = gospa_wide.loc[s]
        out["gospa_ratio"], out["gospa_ratio_se"] = paired_ratio_of_means(
            pairs[m].to_numpy(), pairs[reference].to_numpy()
        )
    return out


#: Header of :func:`targets_rows`; ``{ref}`` is the reference method's label.
TARGETS_HEAD = (
    "setting", "method", "runs", "K", "GOSPA", "GOSPA/{ref}", "loc", "missed", "false", "swaps",
    "RMSE", "D", "time/{ref}", "s/scan",
)

#: What the columns of :func:`targets_rows` are, for the notes under the table.
TARGETS_NOTE = (
    "GOSPA: mean over runs of each run's mean over scans of the GOSPA distance (p = 2, "
    "alpha = 2, cut-off c = 5 measurement sds) ± se; GOSPA/{ref}: ratio of the paired means "
    "to {ref}'s on the same scenarios ± paired se; loc, missed, false: the parts of GOSPA^2 "
    "(mean over runs and scans); swaps: label swaps per run; RMSE: per-scan RMSE after the "
    "optimal assignment, mean over scans and runs ± se; time: median paired wall-time ratio to "
    "{ref}; s/scan: median seconds per scan"
)


def targets_rows(table: pd.DataFrame, reference: str) -> tuple[list[str], list[list[str]]]:
    """The per (setting, method) table of a study of several targets, as strings.

    Parameters
    ----------
    table : DataFrame
        :func:`summary_table` of records with the multi-target columns.
    reference : str
        Label of the method the paired columns compare against.

    Returns
    -------
    head, rows : list of str, list of list of str
        :data:`TARGETS_HEAD` and one row per (setting, method); ``—`` marks what the records
        do not hold. :data:`TARGETS_NOTE` says what the columns are.
    """
    head = [h.format(ref=reference) for h in TARGETS_HEAD]
    rows: list[list[str]] = []
    if table.empty or "gospa" not in table:
        return head, rows
    for _, r in table.iterrows():
        is_ref = r["method"] == reference
        k = r.get("n_targets", float("nan"))
        rows.append([
            str(r["setting"]),
            str(r["method"]),
            runs_cell(int(r["runs"]), _failed(r)),
            "—" if not math.isfinite(k) else f"{int(k)}",
            format_pm(r["gospa"], r["gospa_se"]),
            "(reference)" if is_ref else format_pm(r["gospa_ratio"], r["gospa_ratio_se"]),
            _g(r["gospa_localisation"]),
            _g(r["gospa_missed"]),
            _g(r["gospa_false"]),
            _g(r["label_swaps"], 2),
            format_pm(r["rmse"], r["rmse_se"]),
            _g(r["d"]),
            "—" if is_ref else _g(r["time_ratio_median"]),
            _g(r["seconds_per_scan"]),
        ])
    return head, rows


def cost_slopes(table: pd.DataFrame) -> dict[str, float]:
    """Per method, the least-squares slope of log(seconds per scan) on log(K) over the
    settings (their median seconds per scan, ``seconds_per_scan`` of :func:`summary_table`);
    only where the settings hold at least two values of ``K`` (else empty)."""
    if table.empty or "n_targets" not in table or "seconds_per_scan" not in table:
        return {}
    out: dict[str, float] = {}
    for m, g in table.groupby("method", sort=False):
        k = g["n_targets"].to_numpy(dtype=float)
        t = g["seconds_per_scan"].to_numpy(dtype=float)
        ok = np.isfinite(k) & np.isfinite(t) & (k > 0) & (t > 0)
        if np.unique(k[ok]).size >= 2:
            out[str(m)] = float(np.polyfit(np.log(k[ok]), np.log(t[ok]), 1)[0])
    return out


def slope_lines(table: pd.DataFrame) -> list[str]:
    """The lines that report :func:`cost_slopes` (none without two values of ``K``)."""
    slopes = cost_slopes(table)
    if not slopes:
        return []
    ks = sorted({int(k) for k in table["n_targets"].dropna()})
    width = max(len(m) for m in slopes)
    lines = [
        "log-log slope of seconds per scan against K (K = "
        + ", ".join(map(str, ks)) + "; median seconds per scan of each cell):"
    ]
    lines += [f"  {m:<{width}}  {val:6.3f}" for m, val in slopes.items()]
    return lines


def _g(x: float, digits: int = 3) -> str:
    return "—" if x is None or not math.isfinite(float(x)) else f"{float(x):.{digits}g}"


#: Header of :func:`sweep_rows`; ``{ref}`` is the reference method's label.
SWEEP_HEAD = (
    "setting", "method", "runs", "RMSE", "ΔRMSE vs {ref} %", "lost", "NEES", "cov50", "cov90",
    "ESS pos/vel", "D", "time/{ref}",
)


def sweep_rows(
    table: pd.DataFrame, reference: str
) -> tuple[list[str], list[list[str]]]:
    """The per (setting, method) calibration-and-robustness table as strings.

    Parameters
    ----------
    table : DataFrame
        :func:`summary_table`.
    reference : str
        Label of the method the paired columns compare against.

    Returns
    -------
    head, rows : list of str, list of list of str
        ``RMSE`` and the calibration columns are mean ± standard error over runs; ``ΔRMSE`` is
        the paired difference in percent of the reference's RMSE; ``lost`` counts runs that
        lost the target out of those that ran; ``time`` is the median paired time ratio.
        ``—`` marks what the records do not hold.
    """
    head = [h.format(ref=reference) for h in SWEEP_HEAD]
    rows: list[list[str]] = []
    if table.empty:
        return head, rows
    for _, r in table.iterrows():
        is_ref = r["method"] == reference
        lost = r.get("lost_rate", float("nan"))
        rows.append([
            str(r["setting"]),
            str(r["method"]),
            runs_cell(int(r["runs"]), _failed(r)),
            format_pm(r["rmse"], r["rmse_se"]),
            "(reference)" if is_ref else _pct(r["rmse_diff_pct"], r["rmse_diff_pct_se"]),
            "—" if not math.isfinite(lost) else f"{round(lost * r['runs']):d}/{int(r['runs'])}",
            format_pm(r["nees"], r["nees_se"], digits=2),
            format_pm(r["coverage50"], r["coverage50_se"], digits=2),
            format_pm(r["coverage90"], r["coverage90_se"], digits=2),
            _ess_cell(r),
            "—" if not math.isfinite(r["d"]) else f"{r['d']:.3g}",
            "—" if is_ref or not math.isfinite(r["time_ratio_median"])
            else f"{r['time_ratio_median']:.3g}",
        ])
    return head, rows


def _ess_cell(row) -> str:
    """``position / velocity`` effective samples of ``kept`` (the means over runs of each run's
    median over scans), ``—`` for a method without a chain."""
    pos, vel, kept = (float(row.get(c, float("nan"))) for c in ("ess_position", "ess_velocity",
                                                                 "kept"))
    if not (math.isfinite(pos) and math.isfinite(vel)):
        return "—"
    return f"{pos:.0f} / {vel:.0f}" + (f" of {kept:.0f}" if math.isfinite(kept) else "")


def runs_cell(runs: int, failed: int) -> str:
    """``runs``, or ``runs (+failed failed)`` when some runs failed."""
    return f"{runs} (+{failed} failed)" if failed else str(runs)


def _failed(row) -> int:
    val = row.get("failed", 0)
    return int(val) if val is not None and math.isfinite(float(val)) else 0


def format_pm(mean: float, se: float, digits: int | None = None) -> str:
    """``mean ± se`` with the precision two significant digits of ``se`` call for (or
    ``digits`` decimals); ``—`` for a missing mean, the mean alone for a missing error."""
    if not math.isfinite(mean):
        return "—"
    if digits is None:
        digits = _digits(se if math.isfinite(se) and se > 0 else abs(mean) * 1e-3)
    text = f"{mean:.{digits}f}"
    return f"{text} ± {se:.{digits}f}" if math.isfinite(se) else text


def _pct(mean: float, se: float) -> str:
    if not math.isfinite(mean):
        return "—"
    return f"{mean:+.1f} ± {se:.1f}" if math.isfinite(se) else f"{mean:+.1f}"


def _digits(scale: float) -> int:
    # Two significant digits of the standard error decide the printed precision.
    if scale <= 0 or not math.isfinite(scale):
        return 3
    return max(0, min(8, 1 - math.floor(math.log10(scale))))


def _calibration(sub: pd.DataFrame) -> dict[str, float]:
    out: dict[str, float] = {}
    lost = _column(sub, "lost").to_numpy()
    lost = lost[np.isfinite(lost)]
    p = float(lost.mean()) if lost.size else float("nan")
    out["lost_rate"] = p
    out["lost_rate_se"] = float(np.sqrt(p * (1.0 - p) / lost.size)) if lost.size else p
    for col, name in (("nees_mean", "nees"), ("coverage50", "coverage50"),
                      ("coverage90", "coverage90"), ("ess_position", "ess_position"),
                      ("ess_velocity", "ess_velocity"), ("kept", "kept")):
        out[name], out[f"{name}_se"] = mean_se(_column(sub, col))
    return out


def _xy(x, y) -> np.ndarray:
    return np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])

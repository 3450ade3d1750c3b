"""The study figure: the paper's two panels and a wall-time panel, as one PNG.

(a) RMSE per time step over runs (paper's eq. RMSE), the reference method dotted and the others
solid (then dashed, dash-dotted), one colour per setting; (b) the subsample fraction D per
setting; (c) wall time and likelihood evaluations of each method relative to the reference,
per setting (not in the paper). Error bars are one Monte Carlo standard error over runs.

The figure is drawn on a bare :class:`matplotlib.figure.Figure` with the Agg canvas, never
through ``pyplot``, so that it neither needs a display nor changes the caller's backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from smcmc.atomic import atomic_write
from smcmc.experiments.study import QUICK_LABEL
from smcmc.experiments.summary import rmse_per_step, summary_table

_OTHER_STYLES = ("-", "--", "-.", (0, (5, 1, 1, 1, 1, 1)))


def method_styles(methods: list[str], reference: str) -> dict[str, Any]:
    """Line style per method: the reference dotted, the others solid, dashed, ..."""
    others = iter(_OTHER_STYLES * (len(methods) // len(_OTHER_STYLES) + 1))
    return {m: ":" if m == reference else next(others) for m in methods}


def plot_study(df: pd.DataFrame, meta: dict[str, Any], path: str | Path) -> Path:
    """Draw :func:`study_figure` and write it to ``path`` (PNG), atomically."""
    fig = study_figure(df, meta)
    out = Path(path)
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return out


def study_figure(df: pd.DataFrame, meta: dict[str, Any]) -> Figure:
    """The three panels of one study's results.

    Parameters
    ----------
    df : DataFrame
        :func:`~smcmc.experiments.store.load_results` of the study's folder.
    meta : dict
        Its ``study.json`` (:func:`~smcmc.experiments.store.read_study_json`).
    """
    params = meta["parameters"]
    methods = [m["label"] for m in params["methods"]]
    kinds = {m["label"]: m["method"] for m in params["methods"]}
    reference = params["reference"]
    settings = [(s["index"], s["label"]) for s in params["settings"]]
    styles = method_styles(methods, reference)
    colours = _colours(len(settings))
    table = summary_table(df, methods, reference)

    fig = Figure(figsize=(16, 5.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax_rmse, ax_d, ax_time = fig.subplots(1, 3, width_ratios=[1.5, 1, 1])
    title = f"{meta['name']}: {meta.get('description', '')}".strip().rstrip(":")
    runs = int(table["runs"].max()) if not table.empty else 0
    title += f"  ({runs} runs per setting)"
    if meta.get("quick"):
        fig.suptitle(f"{QUICK_LABEL}\n{title}", color="firebrick", fontweight="bold")
    else:
        fig.suptitle(title)

    for (s, _label), colour in zip(settings, colours, strict=True):
        for m in methods:
            rmse = rmse_per_step(df, s, m)
            if rmse.size:
                steps = np.arange(1, rmse.size + 1)
                ax_rmse.plot(steps, rmse, linestyle=styles[m], color=colour, lw=1.6)
    ax_rmse.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax_rmse.set(xlabel="time step k", ylabel="position RMSE", title="(a) RMSE per time step")
    handles = [Line2D([], [], color=c, lw=2) for c in colours]
    handles += [Line2D([], [], color="black", linestyle=styles[m]) for m in methods]
    ax_rmse.legend(
        handles, [lab for _, lab in settings] + methods, fontsize="small", ncol=2, frameon=False
    )

    x = np.arange(len(settings))
    names = [lab for _, lab in settings]
    subsampled = [m for m in methods if kinds[m] == "subsampled"] or [
        m for m in methods if m != reference
    ]
    for j, m in enumerate(subsampled):
        rows = _rows(table, m, settings)
        ax_d.errorbar(
            x + _offset(j, len(subsampled)),
            rows["d"],
            yerr=rows["d_se"],
            marker="o",
            capsize=3,
            label=m,
            linestyle=styles[m],
        )
    ax_d.set(
        ylim=(0.0, 1.05),
        ylabel="D (fraction of likelihood terms)",
        title="(b) subsample fraction D",
    )
    ax_d.axhline(1.0, color="grey", lw=0.8, linestyle=":")

    others = [m for m in methods if m != reference]
    for j, m in enumerate(others):
        rows = _rows(table, m, settings)
        dx = x + _offset(j, len(others))
        ax_time.errorbar(
            dx,
            rows["time_ratio"],
            yerr=rows["time_ratio_se"],
            marker="o",
            linestyle=styles[m],
            capsize=3,
            label=f"{m}: wall time",
        )
        ax_time.errorbar(
            dx,
            rows["eval_ratio"],
            yerr=rows["eval_ratio_se"],
            fmt="s",
            mfc="none",
            linestyle="none",
            capsize=3,
            label=f"{m}: evaluations",
        )
    ax_time.axhline(1.0, color="grey", lw=0.8, linestyle=":")
    ax_time.set(ylabel=f"ratio to {reference}", title=f"(c) cost relative to {reference}")
    ax_time.set_ylim(bottom=0.0)
    for ax in (ax_d, ax_time):
        ax.set_xticks(x, names, rotation=30 if max(map(len, names)) > 6 else 0)
        ax.set_xlabel("setting")
        if ax.has_data():
            ax.legend(fontsize="small", frameon=False)
    return fig


def _rows(table: pd.DataFrame, method: str, settings: list[tuple[int, str]]) -> pd.DataFrame:
    """The table's rows of ``method`` aligned to every setting (NaN where none finished)."""
    cols = ["d", "d_se", "time_ratio", "time_ratio_se", "eval_ratio", "eval_ratio_se"]
    if table.empty:
        return pd.DataFrame(np.nan, index=range(len(settings)), columns=cols)
    sub = table[table["method"] == method].set_index("setting_index")
    return sub.reindex([s for s, _ in settings])[cols].reset_index(drop=True)


def _offset(j: int, n: int) -> float:
    # Side by side markers of several methods at one setting, so error bars do not overlap.
    return 0.0 if n == 1 else 0.15 * (j - (n - 1) / 2)


def _colours(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(i if n <= 10 else i / max(n - 1, 1)) for i in range(n)]

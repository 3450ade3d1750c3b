"""``report.md`` of a results folder: figure, results table, parameters, command, versions."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from smcmc.atomic import atomic_write
from smcmc.experiments import store
from smcmc.experiments.plots import plot_study
from smcmc.experiments.study import QUICK_LABEL
from smcmc.experiments.summary import (
    TARGETS_NOTE,
    finite_rows,
    format_pm,
    runs_cell,
    slope_lines,
    summary_table,
    sweep_rows,
    targets_rows,
)

FIGURES_DIR = "figures"
REPORT_FILE = "report.md"


#: Problems listed by name in ``report.md``; the rest are counted.
LISTED_PROBLEMS = 50


@dataclass(frozen=True)
class Report:
    """What :func:`build_report` wrote and found.

    Attributes
    ----------
    path : Path
        ``report.md``.
    problems : tuple of TaskProblem
        Damaged and misplaced task files, not counted in the report.
    failed : tuple of TaskProblem
        Tasks whose summaries are not finite, counted as failed and left out of the numbers.
    legacy : int
        Verified task files without an identity stamp.
    """

    path: Path
    problems: tuple[store.TaskProblem, ...]
    failed: tuple[store.TaskProblem, ...]
    legacy: int


def write_report(out_dir: str | Path) -> Path:
    """Write ``out_dir/figures/<study>.png`` and ``out_dir/report.md`` from the finished tasks.

    Works on a partly finished folder too (the report says how many tasks are missing), and on
    a damaged one: every task file is verified (:func:`~smcmc.experiments.store.scan_tasks`);
    damaged and misplaced ones are not counted, failed tasks are counted apart, and the report
    lists both. Nothing under ``tasks/`` is changed (the next run heals the folder).

    Returns
    -------
    Path
        The report's path.

    Raises
    ------
    ValueError
        If ``out_dir`` is not a results folder.
    """
    return build_report(out_dir).path


def build_report(out_dir: str | Path) -> Report:
    """:func:`write_report`, returning also the problems it found."""
    out = Path(out_dir)
    meta = store.read_study_json(out)
    scan = store.scan_tasks(out, meta["parameters"], meta["hash"])
    df = scan.records
    params = meta["parameters"]
    methods = [m["label"] for m in params["methods"]]
    reference = params["reference"]
    figure = out / FIGURES_DIR / f"{meta['name']}.png"
    plot_study(df[finite_rows(df)] if len(df) else df, meta, figure)
    table = summary_table(df, methods, reference)
    text = render(meta, df, table, figure.relative_to(out).as_posix(), scan=scan)
    path = out / REPORT_FILE
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return Report(path, scan.problems, scan.failed, scan.legacy)


def render(
    meta: dict[str, Any],
    df: pd.DataFrame,
    table: pd.DataFrame,
    figure: str,
    scan: store.FolderScan | None = None,
) -> str:
    """The Markdown text of the report; ``scan`` adds what the folder's check found."""
    params = meta["parameters"]
    methods = [m["label"] for m in params["methods"]]
    reference = params["reference"]
    others = [m for m in methods if m != reference]
    settings = params["settings"]
    # A method restricted to some settings has no options entry (and no tasks) elsewhere.
    expected = meta["runs"] * sum(len(s["options"]) for s in settings)
    lines = [f"# Study `{meta['name']}`", ""]
    if meta.get("description"):
        lines += [meta["description"], ""]
    if meta.get("quick"):
        lines += [
            f"> **{QUICK_LABEL}.** A smoke test of the pipeline; do not quote its numbers.",
            "",
        ]
    lines += [
        f"Finished tasks: {len(df)} of {expected} ({len(settings)} settings x "
        f"{meta['runs']} runs x {len(methods)} methods"
        + ("" if expected == meta["runs"] * len(settings) * len(methods)
           else ", some methods on some settings only") + ").",
        "",
    ]
    lines += _integrity_lines(scan)
    lines += [
        "Command:",
        "",
        "```",
        str(meta.get("command", "")),
        "```",
        "",
        f"![{meta['name']}]({figure})",
        "",
        "## Results",
        "",
    ]
    lines += _results_table(table, settings, methods, reference, others)
    lines += [
        "",
        f"RMSE: mean over runs of each run's position RMSE averaged over the {_steps(settings)} "
        "scans, ± Monte Carlo standard error over runs (panel (a) shows the paper's per-step "
        "RMSE over runs). D: the paper's subsample fraction. Evaluations and time: per run, "
        f"the method's likelihood terms really evaluated (resp. filtering wall time) divided "
        f"by those of `{reference}` on the same scenario, averaged over runs ± standard error. "
        "Wall times come from separate tasks that may have run in different worker processes "
        "of a shared machine (compilation excluded): read them as indicative, and quote speed "
        "from the benchmarks.",
        "",
        "## Calibration and robustness",
        "",
    ]
    head, rows = sweep_rows(table, reference)
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += [
        "",
        f"ΔRMSE: per run, the method's mean RMSE minus `{reference}`'s on the same scenario, "
        f"averaged over runs, in % of `{reference}`'s mean RMSE, ± paired standard error. "
        "lost: runs whose position error exceeded 5 measurement sds at some scan from the "
        "fourth on (`smcmc.metrics.lost_track`). NEES: mean over runs and scans of the "
        "normalised estimation error squared of the 4-D state (4 when the posterior "
        "covariance is calibrated; above 4: overconfident). cov50, cov90: fraction of scans "
        "whose true position lies in the 50 % and 90 % Gaussian credible ellipse of the "
        "position (0.5 and 0.9 when calibrated). Every mean includes the lost runs; `—`: not "
        f"in the records (tasks written before these metrics existed). time: median over runs "
        f"of the paired wall-time ratio to `{reference}`.",
        "",
    ]
    lines += _targets_lines(table, reference)
    lines += [
        "## Parameters",
        "",
    ]
    lines += _parameter_lines(meta)
    lines += ["", "## Software and machine", "", "| | |", "|---|---|"]
    for key, val in meta.get("versions", {}).items():
        lines.append(f"| {key} | {val} |")
    n_inv = len(meta.get("invocations", []))
    if n_inv > 1:
        lines += ["", f"Results were computed over {n_inv} invocations; versions of the last."]
    lines += _problem_lines(scan)
    return "\n".join(lines) + "\n"


def _targets_lines(table: pd.DataFrame, reference: str) -> list[str]:
    """The section of a study of several targets (records with GOSPA): its table, what the
    columns are, and the slope of the cost against ``K``; nothing for one-target studies."""
    if table.empty or "gospa" not in table:
        return []
    head, rows = targets_rows(table, reference)
    lines = ["## Several targets", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", TARGETS_NOTE.format(ref=f"`{reference}`") + ".", ""]
    slopes = slope_lines(table)
    if slopes:
        lines += ["```", *slopes, "```", ""]
    return lines


def _integrity_lines(scan: store.FolderScan | None) -> list[str]:
    """Paragraphs under "Finished tasks" on failed, damaged and legacy task files."""
    if scan is None:
        return []
    lines = []
    if scan.failed:
        lines += [
            f"**{len(scan.failed)} task(s) failed**: their records have non-finite summaries "
            "(RMSE, D, evaluations or time); they count as finished but are left out of every "
            "number below (`runs` counts the others), and are listed under Problems.",
            "",
        ]
    if scan.problems:
        lines += [
            f"**{len(scan.problems)} task file(s) damaged or misplaced**, not counted: the next "
            f"`smcmc experiment` run into this folder moves them into `{store.DAMAGED_DIR}/` and "
            "recomputes them. Listed under Problems.",
            "",
        ]
    if scan.legacy:
        lines += [
            f"{scan.legacy} task file(s) predate identity stamps: verified against their names "
            "and the study hash through their records' columns, without page checksums.",
            "",
        ]
    return lines


def _problem_lines(scan: store.FolderScan | None) -> list[str]:
    if scan is None or not (scan.failed or scan.problems):
        return []
    every = [*scan.failed, *scan.problems]
    lines = ["", "## Problems", ""]
    lines += [
        f"- `{store.TASKS_DIR}/{p.name}`: {p.kind}: {p.reason}" for p in every[:LISTED_PROBLEMS]
    ]
    if len(every) > LISTED_PROBLEMS:
        lines.append(f"- … and {len(every) - LISTED_PROBLEMS} more.")
    return lines


def _results_table(table, settings, methods, reference, others) -> list[str]:
    head = ["setting", "runs"] + [f"RMSE {m}" for m in methods]
    for m in others:
        head += [f"D {m}", f"evaluations {m}/{reference}", f"time {m}/{reference}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in settings:
        rows = table[table["setting_index"] == s["index"]] if not table.empty else table
        by = {r["method"]: r for _, r in rows.iterrows()}
        runs = min((int(r["runs"]) for r in by.values()), default=0)
        failed = sum(int(r.get("failed", 0)) for r in by.values())
        cells = [s["label"], runs_cell(runs, failed)]
        cells += [format_pm(by[m]["rmse"], by[m]["rmse_se"]) if m in by else "—" for m in methods]
        for m in others:
            if m not in by:
                cells += ["—"] * 3
                continue
            r = by[m]
            cells += [
                format_pm(r["d"], r["d_se"]),
                format_pm(r["eval_ratio"], r["eval_ratio_se"]),
                format_pm(r["time_ratio"], r["time_ratio_se"]),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _parameter_lines(meta: dict[str, Any]) -> list[str]:
    params = meta["parameters"]
    settings = params["settings"]
    flat = [_flatten(s) for s in settings]
    # Union in first-seen order: a cluster or a method restricted to some settings adds keys
    # that the first setting may lack.
    keys = list(dict.fromkeys(k for f in flat for k in f))
    varying = [k for k in keys if any(k not in f or f[k] != flat[0].get(k) for f in flat)]
    common = [k for k in keys if k not in varying]
    lines = [
        f"Study hash `{meta['hash']}`; root seed {params['seed']}; "
        f"source {meta.get('source', '?')}; ratios against `{params['reference']}`.",
        "",
        "Methods: "
        + ", ".join(
            f"`{m['label']}` (track method `{m['method']}`"
            + (f"; settings {', '.join(m['settings'])} only" if m.get("settings") else "")
            + ")"
            for m in params["methods"]
        )
        + ".",
        "",
    ]
    if meta.get("omitted_methods"):
        lines += [
            "Optional methods left out (not in the smcmc that ran this): "
            + ", ".join(f"`{m}`" for m in meta["omitted_methods"])
            + ".",
            "",
        ]
    lines += [
        "Common to every setting:",
        "",
    ]
    lines += [f"- `{k}` = {_fmt_value(flat[0][k])}" for k in common]
    if varying:
        lines += [
            "",
            "Per setting:",
            "",
            "| setting | " + " | ".join(f"`{k}`" for k in varying) + " |",
            "|" + "---|" * (len(varying) + 1),
        ]
        for s, f in zip(settings, flat, strict=True):
            lines.append(
                f"| {s['label']} | "
                + " | ".join(_fmt_value(f[k]) if k in f else "—" for k in varying)
                + " |"
            )
    return lines


def _flatten(setting: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in setting["scenario"].items()}
    out["n_iter"], out["n_burn"] = setting["n_iter"], setting["n_burn"]
    for method, opts in setting["options"].items():
        for k, v in opts.items():
            out[f"{method}.{k}"] = v
    return out


def _steps(settings) -> str:
    steps = sorted({s["scenario"]["n_steps"] for s in settings})
    return "/".join(map(str, steps))


#: Longest parameter value written out in the report; a longer one (the initial states of a
#: swarm) is shown by its shape (study.json holds every value).
LONGEST_VALUE = 120


def _fmt_value(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.6g}"
    text = str(x)
    if isinstance(x, list) and len(text) > LONGEST_VALUE:
        shape = np.shape(x)
        return "array of shape (" + ", ".join(map(str, shape)) + ") (see study.json)"
    return text



"""Command-line glue for ``smcmc experiment`` and ``smcmc report``.

The main CLI registers them::

    p = subparsers.add_parser("experiment", help="run a study and write its report")
    add_experiment_arguments(p)
    p.set_defaults(run=run_experiment)

Errors are raised as one-line ``ValueError``; the main CLI prints ``smcmc: error: ...`` and
exits with code 2 (so does a run refused because another run holds the folder). What the
folder's check finds (files moved aside, failed tasks, damaged files a report did not count)
is printed on stderr, one ``smcmc: warning: ...`` line per file (at most
:data:`LISTED_PROBLEMS`, then a count); the exit code stays 0.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from smcmc.experiments import store
from smcmc.experiments.report import build_report
from smcmc.experiments.runner import run_study
from smcmc.experiments.study import builtin_studies, load_study

#: Default results root: ``results/<study>`` (``results/<study>-quick`` for --quick).
RESULTS_ROOT = Path("results")
#: Problems printed one a line; the rest are counted.
LISTED_PROBLEMS = 10


def add_experiment_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``smcmc experiment``."""
    parser.add_argument(
        "study",
        help=f"built-in study ({', '.join(builtin_studies())}) or path to a study .toml file",
    )
    parser.add_argument("--runs", type=int, help="runs per setting (default: the study's)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument(
        "--out", help="results folder (default results/<study>, results/<study>-quick)"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="use a running Dask scheduler")
    where.add_argument(
        "--dask-local", action="store_true", help="use a local Dask cluster of --jobs workers"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="quick preset (N=100, N_burn=25, T=5; 3 runs, or what the study's [quick] table "
        "says): a smoke test, not the paper",
    )
    parser.add_argument("--seed", type=int, help="root seed (default: the study's)")
    parser.add_argument(
        "--wait",
        type=_seconds,
        default=0.0,
        metavar="SECONDS",
        help="if another run is writing into the folder, wait for it up to SECONDS ('inf': "
        "as long as it takes), then compute what is still missing (default: refuse at once)",
    )
    parser.add_argument(
        "--retry-failed",
        action="store_true",
        help="recompute tasks whose records have non-finite summaries (kept by default: a "
        "rerun reproduces them exactly, unless the code changed)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_experiment(args: argparse.Namespace) -> int:
    """Run (or resume) a study, then write its figures and report. Returns the exit code."""
    study = load_study(args.study)
    if args.seed is not None:
        study = study.replace(seed=args.seed)
    out = (
        Path(args.out)
        if args.out
        else RESULTS_ROOT / (study.name + ("-quick" if args.quick else ""))
    )
    backend = "dask-local" if args.dask_local else "joblib"
    summary = run_study(
        study,
        out,
        runs=args.runs,
        jobs=args.jobs,
        backend=backend,
        scheduler=args.scheduler,
        quick=args.quick,
        progress=not args.no_progress,
        command=_command(args, out, study.seed),
        wait=args.wait,
        retry_failed=args.retry_failed,
    )
    if summary.moved_aside:
        _warn(
            [f"{p.line()}; moved into {store.DAMAGED_DIR}/ and recomputed"
             for p in summary.moved_aside],
            f"{len(summary.moved_aside)} task file(s) moved into {out / store.DAMAGED_DIR} "
            "and recomputed",
        )
    if summary.failed:
        _warn(
            [p.line() for p in summary.failed],
            f"{len(summary.failed)} task(s) failed (non-finite summary); kept, counted and "
            "left out of the report's numbers (--retry-failed recomputes them)",
        )
    report = build_report(out)
    _warn_report(report, healed=True)
    failed = f", {len(summary.failed)} failed" if summary.failed else ""
    print(
        f"{summary.computed} task(s) computed, {summary.skipped} already done, "
        f"of {summary.total}{failed}; report: {report.path}"
    )
    return 0


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``smcmc report``."""
    parser.add_argument("dir", help="results folder written by `smcmc experiment`")


def run_report(args: argparse.Namespace) -> int:
    """Regenerate the figures and ``report.md`` of a results folder; warn (stderr) about each
    failed, damaged or misplaced task file it found."""
    report = build_report(args.dir)
    _warn_report(report, healed=False)
    print(report.path)
    return 0


def _warn_report(report, healed: bool) -> None:
    if report.problems:
        # After a run, a problem left means a file appeared or changed while it ran.
        _warn(
            [p.line() for p in report.problems],
            f"{len(report.problems)} task file(s) damaged or misplaced, not counted in the "
            "report; the next `smcmc experiment` run into this folder moves them into "
            f"{store.DAMAGED_DIR}/ and recomputes them",
        )
    if report.failed and not healed:
        _warn(
            [p.line() for p in report.failed],
            f"{len(report.failed)} task(s) failed (non-finite summary); counted apart and left "
            "out of the report's numbers",
        )


def _warn(lines: Sequence[str], head: str) -> None:
    """``smcmc: warning: head``, then one line per item (at most :data:`LISTED_PROBLEMS`)."""
    print(f"smcmc: warning: {head}:", file=sys.stderr)
    for line in lines[:LISTED_PROBLEMS]:
        print(f"smcmc: warning:   {line}", file=sys.stderr)
    if len(lines) > LISTED_PROBLEMS:
        print(f"smcmc: warning:   ... and {len(lines) - LISTED_PROBLEMS} more (see report.md)",
              file=sys.stderr)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0 or 'inf', got {text!r}")
    return value


def _command(args: argparse.Namespace, out: Path, seed: int) -> str:
    """The command line that reproduces this run, every default spelled out."""
    words = ["smcmc", "experiment", str(args.study)]
    if args.runs is not None:
        words += ["--runs", str(args.runs)]
    words += ["--jobs", str(args.jobs), "--out", str(out), "--seed", str(seed)]
    if args.scheduler:
        words += ["--scheduler", args.scheduler]
    if args.dask_local:
        words.append("--dask-local")
    if args.quick:
        words.append("--quick")
    return shlex.join(words)

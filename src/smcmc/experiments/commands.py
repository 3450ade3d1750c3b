"""Command-line glue for ``smcmc experiment`` and ``smcmc report``.

The main CLI registers them::

    p = subparsers.add_parser("experiment", help="run a study and write its report")
    add_experiment_arguments(p)
    p.set_defaults(run=run_experiment)

Errors are raised as one-line ``ValueError``; the main CLI prints ``smcmc: error: ...`` and
exits with code 2.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from smcmc.experiments.report import write_report
from smcmc.experiments.runner import run_study
from smcmc.experiments.study import builtin_studies, load_study

#: Default results root: ``results/<study>`` (``results/<study>-quick`` for --quick).
RESULTS_ROOT = Path("results")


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
    )
    report = write_report(out)
    print(
        f"{summary.computed} task(s) computed, {summary.skipped} already done, "
        f"of {summary.total}; report: {report}"
    )
    return 0


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``smcmc report``."""
    parser.add_argument("dir", help="results folder written by `smcmc experiment`")


def run_report(args: argparse.Namespace) -> int:
    """Regenerate the figures and ``report.md`` of a results folder."""
    print(write_report(args.dir))
    return 0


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

"""``smcmc experiment``: run one of the paper's studies, or a study file, and write its report
(:mod:`smcmc.experiments.commands`)."""

from __future__ import annotations

import argparse

# The command's modules import pandas, matplotlib and the study runner; they are loaded only
# when this command is parsed or run, so that ``smcmc --help`` stays fast.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.experiments.commands import add_experiment_arguments

    add_experiment_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from smcmc.experiments.commands import run_experiment

    return run_experiment(args)

"""``smcmc report``: write the Markdown report and figures of a results folder
(:mod:`smcmc.experiments.commands`)."""

from __future__ import annotations

import argparse

# The command's modules import pandas, matplotlib and the study runner; they are loaded only
# when this command is parsed or run, so that ``smcmc --help`` stays fast.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.experiments.commands import add_report_arguments

    add_report_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from smcmc.experiments.commands import run_report

    return run_report(args)

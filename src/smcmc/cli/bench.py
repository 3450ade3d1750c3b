"""``smcmc bench``: the benchmark suite side by side (:mod:`smcmc.bench.command`)."""

from __future__ import annotations

import argparse

# The command's modules import pandas, matplotlib and the study runner; they are loaded only
# when this command is parsed or run, so that ``smcmc --help`` stays fast.


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.bench.command import add_bench_arguments

    add_bench_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from smcmc.bench.command import run_bench

    return run_bench(args)

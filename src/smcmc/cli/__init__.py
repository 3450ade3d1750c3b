"""The ``smcmc`` command (``python -m smcmc`` too): its subcommands, the parser and :func:`main`.

Every subcommand is a :class:`Command` in :data:`COMMANDS`: a name, a one-line help, a function
that adds its arguments to an :class:`argparse.ArgumentParser` and a function that runs it on the
parsed namespace and returns the exit code. Each lives in a module of this package, thin: it
parses, calls the library and prints (:mod:`~smcmc.cli.simulate`, :mod:`~smcmc.cli.track`,
:mod:`~smcmc.cli.experiment`, :mod:`~smcmc.cli.report`, :mod:`~smcmc.cli.bench`; what they share
is in :mod:`~smcmc.cli.common`, and the inputs of ``track`` and ``simulate`` are assembled by
:mod:`smcmc.tracking.inputs`). A new subcommand is such a module and one
:func:`register_command` call; its heavy imports belong inside its ``run`` function so that
``smcmc --help`` stays fast.

Errors follow the house rule (``DESIGN.md``): a ``ValueError`` or ``OSError`` from anywhere, and
every usage error, is printed as one line ``smcmc: error: <message>`` on stderr with exit code 2,
never as a traceback. Sizes are checked against the memory they imply before the work starts
(:mod:`smcmc.limits`); a ``MemoryError`` that happens all the same is reported the same way.
Output paths are checked before the work too, and a figure that fails after the work does not
hide the results: they are printed first.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NoReturn

from smcmc import limits
from smcmc._version import __version__
from smcmc.cli import bench, experiment, report, simulate, track
from smcmc.cli.common import EXIT_ERROR, PROG, one_line

# ----------------------------------------------------------------------------------------------
# Subcommand registry


@dataclass(frozen=True)
class Command:
    """One subcommand of ``smcmc``.

    Attributes
    ----------
    name : str
        What the user types after ``smcmc``.
    help : str
        One line, shown by ``smcmc --help`` and as the subcommand's description.
    add_arguments : callable
        ``add_arguments(parser)`` adds the subcommand's options to its parser.
    run : callable
        ``run(args) -> int`` does the work on the parsed namespace and returns the exit code.
        It may raise ``ValueError`` or ``OSError``; :func:`main` turns them into one line.
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


#: The subcommands, in the order ``smcmc --help`` lists them.
COMMANDS: list[Command] = []


def register_command(
    name: str,
    help: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
) -> Command:
    """Add a subcommand to :data:`COMMANDS` (a second one of the same name is an error)."""
    if any(c.name == name for c in COMMANDS):
        raise ValueError(f"command {name!r} is already registered")
    cmd = Command(name, help, add_arguments, run)
    COMMANDS.append(cmd)
    return cmd


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors obey the one-line rule of every other error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_ERROR, f"{PROG}: error: {one_line(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``smcmc`` with every registered subcommand."""
    parser = _Parser(
        prog=PROG,
        description="Sequential MCMC target tracking with adaptive subsampling of large scans "
        "(De Freitas et al., FUSION 2015).",
        allow_abbrev=False,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in COMMANDS:
        # Abbreviations would silently change meaning whenever an option is added later.
        p = sub.add_parser(
            cmd.name,
            help=cmd.help,
            description=cmd.help,
            allow_abbrev=False,
        )
        cmd.add_arguments(p)
        p.set_defaults(run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``smcmc`` on ``argv`` (default ``sys.argv[1:]``) and return the exit code.

    Usage errors, ``--help`` and ``--version`` raise ``SystemExit`` as argparse does; every
    ``ValueError`` and ``OSError`` (``FileNotFoundError`` included) is printed as one line
    ``smcmc: error: <message>`` on stderr and gives exit code 2.
    """
    args_in = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(_attach_negative_lists(args_in))
    try:
        return int(args.run(args))
    except (ValueError, OSError) as exc:
        print(f"{PROG}: error: {one_line(str(exc))}", file=sys.stderr)
        return EXIT_ERROR
    except MemoryError as exc:
        # The estimates of smcmc.limits keep requests within the memory limit; this is what is
        # left when the machine has less free memory than the limit assumes.
        detail = f" ({one_line(str(exc))})" if str(exc) else ""
        try:
            limit, why = limits.memory_limit()
            hint = f"the memory limit is {limits.format_bytes(limit)} ({why}): "
        except ValueError:  # a malformed SMCMC_MEMORY_LIMIT
            hint = ""
        print(
            f"{PROG}: error: out of memory{detail}; {hint}set {limits.ENV_VAR} lower or ask "
            "for less",
            file=sys.stderr,
        )
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


_NEGATIVE_LIST = re.compile(r"^-\.?\d[^=]*[,\s]")


def _attach_negative_lists(argv: list[str]) -> list[str]:
    """Turn ``--opt -1,2`` into ``--opt=-1,2``.

    argparse takes a lone negative number as a value but reads ``-10,-10,1,1`` as an unknown
    option, so vector options such as ``--initial-state`` would otherwise need the ``=`` form.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if (
            tok.startswith("--")
            and "=" not in tok
            and nxt is not None
            and _NEGATIVE_LIST.match(nxt)
        ):
            out.append(f"{tok}={nxt}")
            i += 2
        else:
            out.append(tok)
            i += 1
    return out


# ----------------------------------------------------------------------------------------------
# The commands, in the order ``smcmc --help`` lists them.

register_command(
    "simulate",
    "Simulate a scenario and write its scans (and truth) to a file.",
    simulate.add_arguments,
    simulate.run,
)
register_command(
    "track",
    "Track a simulated scenario or scans from a file, and report accuracy and cost.",
    track.add_arguments,
    track.run,
)
register_command(
    "experiment",
    "Run one of the paper's studies (or a study file) in parallel, resumably, with its report.",
    experiment.add_arguments,
    experiment.run,
)
register_command(
    "report",
    "Write the Markdown report and figures of a results folder.",
    report.add_arguments,
    report.run,
)
register_command(
    "bench",
    "Benchmark every sampler configuration side by side; print the table, write CSV + figure.",
    bench.add_arguments,
    bench.run,
)

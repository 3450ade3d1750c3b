"""What the commands share: the program's name, the one-line error, the scenario options.

Errors follow the house rule (``DESIGN.md``): every error a command reports is one line
``smcmc: error: <message>`` on stderr with exit code :data:`EXIT_ERROR`, never a traceback.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from smcmc.data.scenario import ScenarioConfig
from smcmc.tracking.inputs import PER_TARGET_FIELDS, SCENARIO_OPTIONS

#: The program's name, in its usage and error lines.
PROG = "smcmc"
#: Exit code of every error: bad input, unreadable files, usage errors.
EXIT_ERROR = 2


def one_line(message: str) -> str:
    """``message`` as one line (``"unknown error"`` if it is empty)."""
    # Parser and OS messages may span lines; the contract is one line, so fold them.
    return " ".join(message.split()) or "unknown error"


def seed_type(text: str) -> int:
    """The argument type of a seed: a non-negative integer."""
    try:
        val = int(text)
    except ValueError:
        val = -1
    if val < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return val


def _fmt(val: Any) -> str:
    arr = np.asarray(val, dtype=float)
    if arr.ndim == 2 and np.array_equal(arr, np.diag(np.diag(arr))):
        arr = np.diag(arr)
        prefix = "diag "
    else:
        prefix = ""
    return prefix + ",".join(f"{x:g}" for x in arr.ravel())


def add_scenario_arguments(parser: argparse.ArgumentParser, per_target: bool = False) -> None:
    """The options of :data:`SCENARIO_OPTIONS`; with ``per_target``, those of
    :data:`PER_TARGET_FIELDS` take one value or one per target (a list in the namespace)."""
    defaults = ScenarioConfig()
    group = parser.add_argument_group(
        "scenario", "the paper's scenario by default (Section 'Parameters')"
    )
    for opt in SCENARIO_OPTIONS:
        # The help shows the real default, read from ScenarioConfig so it cannot drift.
        text = f"{opt.help} (default: {_fmt(getattr(defaults, opt.field))})"
        extra: dict[str, Any] = {}
        if per_target and opt.field in PER_TARGET_FIELDS:
            extra["nargs"] = "+"
            text += "; one value for every target, or one per target (as many as --prior rows)"
        group.add_argument(
            opt.flag,
            dest=opt.field,
            type=opt.type,
            metavar=opt.metavar,
            default=None,
            help=text,
            **extra,
        )
    group.add_argument(
        "--clutter-map",
        dest="clutter_map",
        metavar="FILE",
        default=None,
        help="clutter intensity map (.npz with arrays intensity, extent; or .csv with a line "
        "'# extent: xmin xmax ymin ymax' then grid rows, bottom row first): the clutter is drawn "
        "from it and the tracker's likelihood uses it; it fixes --lambda-clutter, "
        "--clutter-area and --clutter-center (default: uniform clutter)",
    )

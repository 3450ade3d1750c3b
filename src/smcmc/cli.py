"""The ``smcmc`` command: ``smcmc simulate`` and ``smcmc track`` (``python -m smcmc`` too).

Every subcommand is a :class:`Command` in :data:`COMMANDS`: a name, a one-line help, a function
that adds its arguments to an :class:`argparse.ArgumentParser` and a function that runs it on the
parsed namespace and returns the exit code. A new subcommand is one :func:`register_command`
call; its heavy imports belong inside its ``run`` function so that ``smcmc --help`` stays fast.

Errors follow the house rule (``DESIGN.md``): a ``ValueError`` or ``OSError`` from anywhere, and
every usage error, is printed as one line ``smcmc: error: <message>`` on stderr with exit code 2,
never as a traceback. Sizes are checked against the memory they imply before the work starts
(:mod:`smcmc.limits`); a ``MemoryError`` that happens all the same is reported the same way.
Output paths are checked before the work too, and a figure that fails after the work does not
hide the results: they are printed first.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import json
import math
import re
import sys
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

import smcmc
from smcmc import limits
from smcmc.clutter_map import ClutterMap
from smcmc.filters import all_options, declared_options, method, methods, warm_up
from smcmc.filters.bootstrap import DEFAULT_N_PARTICLES
from smcmc.io import FORMATS as SCAN_FORMATS
from smcmc.io import check_output_path, read_prior, read_truth, truth_format, write_truth
from smcmc.models import STATE_DIM
from smcmc.options import Option
from smcmc.problem import n_targets_of
from smcmc.result import to_jsonable
from smcmc.scenario import check_simulation

PROG = "smcmc"

#: Exit code of every error: bad input, unreadable files, usage errors.
EXIT_ERROR = 2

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
        self.exit(EXIT_ERROR, f"{PROG}: error: {_one_line(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``smcmc`` with every registered subcommand."""
    parser = _Parser(
        prog=PROG,
        description="Sequential MCMC target tracking with adaptive subsampling of large scans "
        "(De Freitas et al., FUSION 2015).",
        allow_abbrev=False,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {smcmc.__version__}")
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
        print(f"{PROG}: error: {_one_line(str(exc))}", file=sys.stderr)
        return EXIT_ERROR
    except MemoryError as exc:
        # The estimates of smcmc.limits keep requests within the memory limit; this is what is
        # left when the machine has less free memory than the limit assumes.
        detail = f" ({_one_line(str(exc))})" if str(exc) else ""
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


def _one_line(message: str) -> str:
    # Parser and OS messages may span lines; the contract is one line, so fold them.
    return " ".join(message.split()) or "unknown error"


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
# Argument types: they raise ArgumentTypeError, which argparse reports as
# "argument --opt: <message>", so the user sees which option is wrong.


def _numbers(text: str) -> list[float]:
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    if not parts:
        raise argparse.ArgumentTypeError("expected comma-separated numbers, got nothing")
    out = []
    for p in parts:
        try:
            out.append(float(p))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{p!r} is not a number") from None
    return out


def _vector(n: int) -> Callable[[str], np.ndarray]:
    def parse(text: str) -> np.ndarray:
        vals = _numbers(text)
        if len(vals) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return np.array(vals)

    return parse


def _meas_cov(text: str) -> np.ndarray:
    vals = _numbers(text)
    if len(vals) == 1:
        return np.diag([vals[0], vals[0]])  # not vals[0] * eye: inf * 0 would warn and be NaN
    if len(vals) == 3:
        xx, xy, yy = vals
        return np.array([[xx, xy], [xy, yy]])
    if len(vals) == 4:
        return np.array(vals).reshape(2, 2)
    raise argparse.ArgumentTypeError(
        f"expected 1 (sigma_z^2), 3 (xx,xy,yy) or 4 (full 2x2) numbers, got {len(vals)}"
    )


def _state_cov(text: str) -> np.ndarray:
    vals = _numbers(text)
    if len(vals) == STATE_DIM:
        return np.diag(vals)
    if len(vals) == STATE_DIM**2:
        return np.array(vals).reshape(STATE_DIM, STATE_DIM)
    raise argparse.ArgumentTypeError(
        f"expected {STATE_DIM} (diagonal) or {STATE_DIM**2} (full 4x4) numbers, got {len(vals)}"
    )


def _seed(text: str) -> int:
    try:
        val = int(text)
    except ValueError:
        val = -1
    if val < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return val


# ----------------------------------------------------------------------------------------------
# Scenario options, shared by `simulate` and `track`


@dataclass(frozen=True)
class _Option:
    field: str
    flag: str
    type: Callable[[str], Any]
    metavar: str
    help: str


def _fmt(val: Any) -> str:
    arr = np.asarray(val, dtype=float)
    if arr.ndim == 2 and np.array_equal(arr, np.diag(np.diag(arr))):
        arr = np.diag(arr)
        prefix = "diag "
    else:
        prefix = ""
    return prefix + ",".join(f"{x:g}" for x in arr.ravel())


#: Every ScenarioConfig field as a command-line option (field, flag, type, metavar, help).
#: Their defaults are None, so that a run knows which ones the user really gave.
SCENARIO_OPTIONS: tuple[_Option, ...] = (
    _Option("n_steps", "--n-steps", int, "T", "number of scans T"),
    _Option("dt", "--dt", float, "TS", "sampling interval T_s"),
    _Option("sigma_x", "--sigma-x", float, "S", "process noise intensity sigma_x"),
    _Option("lambda_target", "--lambda-target", float, "L", "mean target points per scan"),
    _Option("lambda_clutter", "--lambda-clutter", float, "L", "mean clutter points per scan"),
    _Option("clutter_area", "--clutter-area", float, "A", "area A_C of the clutter square"),
    _Option("clutter_center", "--clutter-center", _vector(2), "X,Y", "centre of the clutter"),
    _Option(
        "meas_cov",
        "--meas-cov",
        _meas_cov,
        "V[,..]",
        "measurement covariance Sigma: 1 number (sigma_z^2 I), 3 (xx,xy,yy) or 4 (full)",
    ),
    _Option(
        "initial_state",
        "--initial-state",
        _vector(STATE_DIM),
        "X,Y,VX,VY",
        "true x_0, one interval before the first scan; also the default prior mean",
    ),
    _Option(
        "prior_cov",
        "--prior-cov",
        _state_cov,
        "V[,..]",
        "prior covariance of x_0: 4 numbers (diagonal) or 16 (full 4x4)",
    ),
)


#: The scenario options that ``track`` takes once per target (``nargs="+"``): one value for
#: every target, or ``K`` values, one per target (``K`` the rows of ``--prior``).
PER_TARGET_FIELDS = ("lambda_target", "meas_cov")


def _add_scenario_arguments(parser: argparse.ArgumentParser, per_target: bool = False) -> None:
    """The options of :data:`SCENARIO_OPTIONS`; with ``per_target``, those of
    :data:`PER_TARGET_FIELDS` take one value or one per target (a list in the namespace)."""
    defaults = smcmc.ScenarioConfig()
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


def _scenario_given(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario options the user gave, as ScenarioConfig keyword arguments (the clutter
    map read from its file)."""
    given = {
        o.field: getattr(args, o.field)
        for o in SCENARIO_OPTIONS
        if getattr(args, o.field) is not None
    }
    if getattr(args, "clutter_map", None) is not None:
        given["clutter_map"] = _read_clutter_map(args.clutter_map)
    return given


def _read_clutter_map(path: str) -> ClutterMap:
    try:
        return ClutterMap.from_file(path)
    except ValueError as exc:
        raise ValueError(f"--clutter-map: {exc}") from None


def _flag_of(field: str) -> str:
    return {o.field: o.flag for o in SCENARIO_OPTIONS}.get(field, "--" + field.replace("_", "-"))


def _scenario_config(given: dict[str, Any]) -> smcmc.ScenarioConfig:
    """``ScenarioConfig(**given)``, an error about a field the map fixes naming its flag."""
    try:
        return smcmc.ScenarioConfig(**given)
    except ValueError as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0]
        if "clutter_map" in given and "does not apply with a clutter_map" in msg:
            raise ValueError(
                f"{_flag_of(field)}: does not apply with --clutter-map, which fixes it"
            ) from None
        raise


def _reject_given(args: argparse.Namespace, fields: Sequence[str], reason: str) -> None:
    flags = {o.field: o.flag for o in SCENARIO_OPTIONS} | {
        "prior_mean": "--prior-mean",
        "scenario_seed": "--scenario-seed",
        "clutter_map": "--clutter-map",
        "truth": "--truth",
        "prior": "--prior",
    }
    given = [flags.get(f, f) for f in fields if getattr(args, f, None) is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: {reason}")


# ----------------------------------------------------------------------------------------------
# smcmc simulate


def _add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="output file: .npz holds the whole scenario (scans, truth, prior, model, config); "
        ".csv or .parquet hold the scans (columns scan,x,y)",
    )
    parser.add_argument(
        "--seed", type=_seed, default=0, metavar="S", help="simulation seed (default: 0)"
    )
    parser.add_argument(
        "--truth-out",
        metavar="FILE",
        help="also write the true states (columns scan,x,y,vx,vy; with several targets "
        "scan,target,x,y,vx,vy) to this .csv or .parquet",
    )
    _add_scenario_arguments(parser)
    from smcmc.presets import PRESETS

    group = parser.add_argument_group(
        "several targets", "the superposition of K targets' points and the clutter"
    )
    group.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default=None,
        help="; ".join(f"{name}: {text}" for name, text in PRESETS.items())
        + ". The other scenario options override the preset's (paper) values; --initial-state "
        "does not apply (the preset places the targets); the swarm's layout is drawn from "
        "--seed",
    )
    group.add_argument(
        "--targets",
        dest="n_targets",
        type=int,
        default=None,
        metavar="K",
        help="number of targets K (default: 1; parallel 2, swarm 10, crossing exactly 2); "
        "K > 1 needs --preset parallel or swarm, which place the targets",
    )
    group.add_argument(
        "--separation",
        type=float,
        default=None,
        metavar="S",
        help="parallel: distance of neighbouring targets in measurement sds (default: 2)",
    )
    group.add_argument(
        "--angle",
        type=float,
        default=None,
        metavar="DEG",
        help="crossing: angle between the two tracks in degrees, in (0, 180] (default: 60)",
    )


#: Preset keywords whose errors name them, as the flags that give them.
_PRESET_FLAGS = {"n_targets": "--targets", "separation": "--separation", "angle": "--angle"}


def _simulate_config(args: argparse.Namespace) -> smcmc.ScenarioConfig:
    """The scenario of ``simulate``: a preset with the options given, or the options alone."""
    given = _scenario_given(args)
    only = {"separation": "parallel", "angle": "crossing"}
    for name, preset in only.items():
        if getattr(args, name) is not None and args.preset != preset:
            raise ValueError(f"--{name}: applies only with --preset {preset}")
    if args.preset is None:
        if args.n_targets is not None and args.n_targets != 1:
            if args.n_targets < 1:
                raise ValueError(f"--targets must be a positive integer, got {args.n_targets}")
            raise ValueError(
                f"--targets {args.n_targets}: several targets need --preset parallel or swarm "
                "(or crossing, for 2), which place them; without a preset the scenario has one "
                "target"
            )
        return _scenario_config(given)
    from smcmc.presets import preset

    if "initial_state" in given:
        raise ValueError("--initial-state: does not apply with --preset, which places the targets")
    params: dict[str, Any] = dict(given)
    for name in _PRESET_FLAGS:
        if getattr(args, name) is not None:
            params[name] = getattr(args, name)
    if args.preset == "swarm":
        params["layout_seed"] = args.seed
    try:
        return preset(args.preset, **params)
    except ValueError as exc:
        msg = str(exc)
        field = re.split(r"[\s:\[]", msg, maxsplit=1)[0]
        if field in _PRESET_FLAGS:
            raise ValueError(f"{_PRESET_FLAGS[field]}: {msg}") from None
        if "clutter_map" in given and "does not apply with a clutter_map" in msg:
            raise ValueError(
                f"{_flag_of(field)}: does not apply with --clutter-map, which fixes it"
            ) from None
        raise


def _run_simulate(args: argparse.Namespace) -> int:
    out = Path(args.out)
    # Check every output name before simulating, so that no run leaves half of its files.
    if out.suffix.lower() not in SCAN_FORMATS:
        raise ValueError(f"--out must end in one of {', '.join(SCAN_FORMATS)}; got {out.name!r}")
    truth_out = None if args.truth_out is None else Path(args.truth_out)
    if truth_out is not None:
        truth_format(truth_out, "--truth-out")
        if truth_out.resolve() == out.resolve():
            raise ValueError("--truth-out must differ from --out")
    config = _simulate_config(args)
    if config.clutter_map is not None and out.suffix.lower() == ".npz":
        raise ValueError(
            "--out: a scenario archive (.npz) holds the uniform clutter model only; with "
            "--clutter-map write the scans to .csv or .parquet"
        )
    check_output_path(out, "--out")
    if truth_out is not None:
        check_output_path(truth_out, "--truth-out")
    # The simulation and the writing of its file, against the memory limit.
    check_simulation(config, write=out.suffix.lower())
    scenario = smcmc.simulate(config, args.seed)
    n_points = int(scenario.n_points.sum())
    targets = "" if config.n_targets == 1 else f"{config.n_targets} targets, "
    if args.preset is not None:
        targets = f"preset {args.preset}, {targets}"
    what = f"{scenario.n_steps} scans ({targets}{n_points} points, seed {args.seed})"
    if out.suffix.lower() == ".npz":
        smcmc.save_scenario(out, scenario)
        msg = f"wrote scenario: {what} with truth, prior, model and config to {out}"
    else:
        smcmc.write_scans(out, scenario.scans)
        msg = f"wrote {what} to {out}"
    if truth_out is not None:
        write_truth(truth_out, scenario.truth, "--truth-out")
        msg += f"; truth to {truth_out}"
    print(msg)
    return 0


# ----------------------------------------------------------------------------------------------
# smcmc track


#: Which command-line options each method accepts, as (track keyword, namespace attribute),
#: derived from the methods' declared options (:mod:`smcmc.options`). Only these are passed to
#: ``track`` for that method, and only when given, so the library's defaults apply otherwise.
METHOD_OPTIONS: dict[str, tuple[tuple[str, str], ...]] = {
    m: tuple((o.name, o.name) for o in declared_options(m)) for m in methods()
}


def _track_default(name: str) -> Any:
    return inspect.signature(smcmc.track).parameters[name].default


def _option_help(o: Option) -> str:
    text = o.cli_help or o.help
    if o.kind == "bool":
        return text
    return f"{text} (default: {o.default_text.strip('`')})"


def _add_method_arguments(parser: argparse.ArgumentParser) -> None:
    """One flag per declared option, grouped by the methods (and variants) that take it.

    An option that several methods declare with different help or defaults gets one flag whose
    help gives each method's."""
    takers: dict[str, list[tuple[str, Option]]] = {}
    for m in methods():
        for o in declared_options(m):
            takers.setdefault(o.name, []).append((m, o))
    groups: dict[str, argparse._ArgumentGroup] = {}
    for name, rows in takers.items():
        o = rows[0][1]
        who = ", ".join(
            m + (f" (variant {'/'.join(x.variants)})" if x.variants and method(m).variants else "")
            for m, x in rows
        )
        title = f"options of method {who}"
        if title not in groups:
            groups[title] = parser.add_argument_group(title)
        helps = list(dict.fromkeys(_option_help(x) for _, x in rows))
        if len(helps) == 1:
            text = helps[0]
        else:
            text = "; ".join(
                f"{', '.join(m for m, x in rows if _option_help(x) == h)}: {h}" for h in helps
            )
        kwargs: dict[str, Any] = {"dest": name, "default": None, "help": text}
        if o.kind == "bool":
            kwargs.update(action="store_const", const=not o.default)
        elif o.kind == "choice":
            kwargs.update(choices=o.choices)
        else:
            kwargs.update(type=int if o.kind == "int" else float, metavar=o.metavar or "X")
        groups[title].add_argument(o.cli_flag, **kwargs)


def _add_track_arguments(parser: argparse.ArgumentParser) -> None:
    names = smcmc.methods()
    data = parser.add_argument_group("data")
    data.add_argument(
        "--scans",
        metavar="FILE",
        help="scans to track: a scenario .npz written by 'smcmc simulate' (model, prior and "
        "truth from the file), or a .csv/.parquet/.npz table with columns scan,x,y[,time] "
        "(model and prior from the options below); without it, a scenario is simulated",
    )
    data.add_argument(
        "--truth",
        metavar="FILE",
        help="true states for the RMSE: .csv/.parquet with columns x,y,vx,vy, one row per scan "
        "(optional 0-based scan column); of K targets one row per scan and target, columns "
        "scan,target,x,y,vx,vy (as 'smcmc simulate --truth-out' writes them)",
    )
    data.add_argument(
        "--scenario-seed",
        type=_seed,
        default=None,
        metavar="S",
        help="seed of the simulated scenario when no --scans is given (default: 0)",
    )
    data.add_argument(
        "--prior-mean",
        type=_vector(STATE_DIM),
        default=None,
        metavar="X,Y,VX,VY",
        help="prior mean of x_0 (default: --initial-state)",
    )
    data.add_argument(
        "--prior",
        metavar="FILE.csv",
        default=None,
        help="prior of x_0 of every target: a .csv table, one row per target, columns "
        "x,y,vx,vy then var_x,var_y,var_vx,var_vy (diagonal) or c00..c33 (full 4x4). With a "
        "--scans table its rows set the number of targets K; with a scenario archive it "
        "replaces the archive's prior (same K). Replaces --prior-mean, --prior-cov and "
        "--initial-state",
    )

    filt = parser.add_argument_group("filter")
    default_method = _track_default("method")
    filt.add_argument(
        "--method",
        choices=names,
        default=default_method,
        help=f"filter (default: {default_method})",
    )
    filt.add_argument(
        "--compare",
        nargs="+",
        choices=names,
        default=None,
        metavar="METHOD",
        help=f"also run these methods on the same scans and seed ({', '.join(names)})",
    )
    filt.add_argument("--seed", type=_seed, default=0, metavar="S", help="filter seed (default: 0)")
    n_iter, n_burn = _track_default("n_iter"), _track_default("n_burn")
    filt.add_argument(
        "--n-iter",
        type=int,
        default=None,
        metavar="N",
        help=f"MH iterations per scan N (default: {n_iter})",
    )
    filt.add_argument(
        "--n-burn",
        type=int,
        default=None,
        metavar="B",
        help=f"burn-in N_burn < N (default: {n_burn}, or N * {n_burn}/{n_iter} with --n-iter)",
    )
    _add_method_arguments(parser)

    _add_scenario_arguments(parser, per_target=True)

    out = parser.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print one JSON object and nothing else")
    out.add_argument(
        "--plot",
        metavar="FILE.png",
        help="save a figure: scan points, true and estimated trajectories, last scan's particles",
    )
    out.add_argument(
        "--animate",
        metavar="FILE.gif",
        help="save an animated GIF of the first method's run, a frame per scan: the points, the "
        "truth, the estimate and the particle cloud (the folder must exist)",
    )
    out.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_follow_arguments(parser)


def _add_follow_arguments(parser: argparse.ArgumentParser) -> None:
    """``--follow`` and its checkpoints (:mod:`smcmc.follow`)."""
    group = parser.add_argument_group(
        "streaming", "track points as they arrive (smcmc.Tracker), one JSON line per scan"
    )
    group.add_argument(
        "--follow",
        metavar="FILE|-",
        default=None,
        help="read points as text lines scan,x,y[,time] (optional header; scan the 0-based "
        "index, never decreasing; an empty scan as 'scan,,' or by skipping its index) from "
        "FILE or '-' (stdin), and print one JSON line per finished scan (scan, time, "
        "n_points, estimate, covariance, seconds, evaluations, acceptance, D); a scan is "
        "finished when the next one's first line arrives or the input ends. Model and prior "
        "from the options below, as for a --scans table",
    )
    group.add_argument(
        "--follow-timeout",
        type=float,
        default=None,
        metavar="S",
        help="follow FILE as it grows, until S seconds pass without new data (default: 0, read "
        "FILE to its end and stop)",
    )
    group.add_argument(
        "--checkpoint",
        metavar="PATH",
        default=None,
        help="with --follow: write the tracker's checkpoint to PATH (atomically) after every "
        "scan and at the end; if PATH exists, continue from it, skipping the scans it has done",
    )
    group.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="N",
        help="write the checkpoint every N scans instead (default: 1)",
    )


@dataclass(frozen=True)
class _TrackInput:
    """The problem to track: ``track`` keyword arguments, plus what the output needs."""

    data: dict[str, Any]
    scans: tuple[np.ndarray, ...]
    source: str
    #: The number of targets ``K`` the model tracks.
    n_targets: int = 1


def _is_scenario_archive(path: Path) -> bool:
    if path.suffix.lower() != ".npz" or not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as f:
            return "model" in f.files
    except (OSError, ValueError, zipfile.BadZipFile):
        return False  # read_scans will say what is wrong with the file


def _track_input(args: argparse.Namespace) -> _TrackInput:
    """The problem ``track`` runs on: a simulated scenario (one target), a scenario archive
    (its ``K`` targets), or a scans table with the model options and a prior (``K`` the rows
    of ``--prior``, one target without it). Every disagreement about ``K`` names its flags."""
    given = _scenario_given(args)
    if args.prior is not None:
        # --initial-state is the prior mean only with --scans (the truth's x_0 otherwise).
        _reject_given(
            args,
            ["prior_mean", "prior_cov", *(["initial_state"] if args.scans is not None else [])],
            "cannot be combined with --prior, whose table gives every target's prior mean and "
            "covariance",
        )
    prior = None if args.prior is None else read_prior(args.prior, flag="--prior")
    truth = None if args.truth is None else read_truth(args.truth, "--truth")
    if args.scans is None:
        _reject_given(
            args, ["truth"], "applies only with --scans; a simulated scenario has its own"
        )
        why = "the simulated scenario has one target (give --scans for several)"
        _check_prior_targets(prior, 1, why)
        given = _per_target_values(given, 1, why)
        seed = 0 if args.scenario_seed is None else args.scenario_seed
        scenario = smcmc.simulate(_track_config(given, None), seed)
        if args.prior_mean is not None:
            scenario = dataclasses.replace(scenario, prior_mean=args.prior_mean)
        if prior is not None:
            scenario = dataclasses.replace(scenario, prior_mean=prior[0][0], prior_cov=prior[1][0])
        return _TrackInput({"scenario": scenario}, scenario.scans, f"simulated, seed {seed}")

    _reject_given(args, ["scenario_seed"], "applies only without --scans")
    path = Path(args.scans)
    if _is_scenario_archive(path):
        # The archive fixes model and prior; silently ignoring options would mislead.
        _reject_given(
            args,
            [*given, "prior_mean"],
            f"cannot be combined with the scenario archive {str(path)!r}, which holds its own "
            "model and prior",
        )
        with _naming_file(path):
            scenario = smcmc.load_scenario(path)
        k = n_targets_of(scenario.model)
        why = f"the scenario archive {str(path)!r} holds K = {k} target(s)"
        _check_prior_targets(prior, k, why)
        _check_truth_targets(truth, k, why)
        if prior is not None:
            # A one-target archive's prior is (4,) and (4, 4).
            means, covs = prior if k > 1 else (prior[0][0], prior[1][0])
            scenario = dataclasses.replace(scenario, prior_mean=means, prior_cov=covs)
        data: dict[str, Any] = {"scenario": scenario}
        if truth is not None:
            data["truth"] = truth
        return _TrackInput(data, scenario.scans, _source(str(path), k), k)

    k = 1 if prior is None else prior[0].shape[0]
    why = (
        f"the --prior table gives K = {k} target(s)" if prior is not None
        else "without --prior one target is tracked (a --prior table gives one row per target)"
    )
    _check_truth_targets(truth, k, why)
    given = _per_target_values(given, k, why)
    # Building the config validates every option and names the one that is wrong.
    config = _track_config(given, prior)
    try:
        with _naming_file(path):
            scan_data = smcmc.read_scans(path, n_scans=given.get("n_steps"))
    except ValueError as exc:
        # read_scans calls it n_scans; here the user set it with --n-steps.
        if str(exc).startswith("n_scans "):
            raise ValueError(f"--n-steps: {exc}") from None
        raise
    data = {
        "scans": scan_data.scans,
        "model": config.model,
        "prior_mean": config.prior_mean if args.prior_mean is None else args.prior_mean,
        "prior_cov": config.prior_cov,
        "times": scan_data.times,
        "truth": truth,
    }
    if config.clutter_map is not None:
        _check_map_covers(config.clutter_map, scan_data.scans, args.clutter_map)
    return _TrackInput(data, scan_data.scans, _source(str(path), k), k)


def _source(path: str, k: int) -> str:
    return path if k == 1 else f"{path}, {k} targets"


def _check_prior_targets(prior: tuple[np.ndarray, np.ndarray] | None, k: int, why: str) -> None:
    if prior is not None and prior[0].shape[0] != k:
        raise ValueError(
            f"--prior: the table holds {prior[0].shape[0]} row(s), one per target, but {why}"
        )


def _check_truth_targets(truth: np.ndarray | None, k: int, why: str) -> None:
    if truth is None:
        return
    got = truth.shape[1] if truth.ndim == 3 else 1
    if got != k:
        raise ValueError(
            f"--truth: the table holds the states of {got} target(s), but {why}"
        )


def _per_target_values(given: dict[str, Any], k: int, why: str) -> dict[str, Any]:
    """``given`` with the lists of :data:`PER_TARGET_FIELDS` as one value (one given) or as an
    array of ``k`` (``k`` given); another count is an error naming the flag and ``why``."""
    out = dict(given)
    for field in PER_TARGET_FIELDS:
        vals = out.get(field)
        if not isinstance(vals, list):
            continue
        if len(vals) == 1:
            out[field] = vals[0]
        elif len(vals) == k:
            out[field] = np.array(vals)
        else:
            raise ValueError(
                f"{_flag_of(field)}: got {len(vals)} values, neither one (for every target) nor "
                f"one per target: {why}"
            )
    return out


#: A message about a config field (``lambda_target[1] must ...``, ``meas_cov: ...``).
_FIELD_MESSAGE = re.compile(r"^(\w+)(\[\d+\])?[\s:]")


def _track_config(
    given: dict[str, Any], prior: tuple[np.ndarray, np.ndarray] | None
) -> smcmc.ScenarioConfig:
    """The config of ``track``'s model: the options given, with ``K`` targets the rows of
    ``--prior`` (their means the initial states, their covariances the priors). An error
    about a field names its flag."""
    if prior is not None:
        means, covs = prior
        if means.shape[0] == 1:
            given = {**given, "initial_state": means[0], "prior_cov": covs[0]}
        else:
            given = {
                **given, "n_targets": means.shape[0], "initial_states": means, "prior_cov": covs,
            }
    try:
        return _scenario_config(given)
    except ValueError as exc:
        msg = str(exc)
        m = _FIELD_MESSAGE.match(msg)
        field = None if m is None else m.group(1)
        if msg.startswith("--") or field is None:
            raise
        if field in ("initial_states", "prior_cov") and prior is not None:
            raise ValueError(f"--prior: {msg}") from None
        if field in {o.field for o in SCENARIO_OPTIONS}:
            raise ValueError(f"{_flag_of(field)}: {msg}") from None
        raise


def _check_map_covers(cmap: ClutterMap, scans: Sequence[np.ndarray], path: str) -> None:
    """The map must cover every point: it says nothing about the clutter elsewhere. Checked
    here, before any tracking, to name the flag and the scan."""
    for k, s in enumerate(scans):
        try:
            cmap.evaluate(s[:, 0], s[:, 1])
        except ValueError as exc:
            reason = str(exc).removeprefix("clutter_map: ")
            raise ValueError(
                f"--clutter-map {path!r}: does not cover the scans: {reason} (scan {k})"
            ) from None


@contextlib.contextmanager
def _naming_file(path: Path) -> Iterator[None]:
    """Make sure an error while reading ``path`` says which file it was about.

    Some parser errors (pandas' ``EmptyDataError``, ``ParserError``) are ValueErrors that
    ``read_scans`` passes on unchanged, without the file name.
    """
    try:
        yield
    except ValueError as exc:
        msg = str(exc)
        if str(path) not in msg and not msg.startswith("n_scans "):
            raise ValueError(f"--scans {str(path)!r}: {msg}") from None
        raise


def _method_options(method: str, args: argparse.Namespace) -> dict[str, Any]:
    return {
        kw: getattr(args, attr)
        for kw, attr in METHOD_OPTIONS.get(method, ())
        if getattr(args, attr) is not None
    }


#: The flag of every method option's namespace attribute (``--no-cache`` for ``cache``).
_FLAGS = {o.name: o.cli_flag for o in all_options().values()}


def _reject_unused_options(args: argparse.Namespace, method_names: Sequence[str]) -> None:
    """A method option that none of the methods run takes is a mistake, not a no-op."""
    used = {attr for m in method_names for _, attr in METHOD_OPTIONS.get(m, ())}
    every = {attr for rows in METHOD_OPTIONS.values() for _, attr in rows}
    for attr in sorted(every - used):
        if getattr(args, attr, None) is not None:
            flag = _FLAGS.get(attr, "--" + attr.replace("_", "-"))
            raise ValueError(f"{flag} does not apply to method(s) {', '.join(method_names)}")


def _iteration_options(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if args.n_iter is not None:
        out["n_iter"] = args.n_iter
    if args.n_burn is not None:
        out["n_burn"] = args.n_burn
    elif args.n_iter is not None and args.n_iter > 0:
        # Keep track's default burn-in proportion, so that --n-iter alone is never rejected.
        out["n_burn"] = args.n_iter * _track_default("n_burn") // _track_default("n_iter")
    return out


@contextlib.contextmanager
def _progress(total: int, desc: str, enabled: bool) -> Iterator[Callable[[int], None] | None]:
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit="scan", file=sys.stderr, dynamic_ncols=True) as bar:
        yield lambda done: bar.update(done - bar.n)


def _run_track(args: argparse.Namespace) -> int:
    from smcmc import follow

    follow.check_follow_arguments(args)
    if args.follow is not None:
        return follow.run_follow(args)
    method_names = [args.method]
    for m in args.compare or ():
        if m not in method_names:
            method_names.append(m)
    _reject_unused_options(args, method_names)
    plot_path = None
    if args.plot is not None:
        from smcmc import plotting

        # Fail on a bad figure name or an unwritable folder before the tracking, not after it.
        plot_path = plotting.check_figure_path(args.plot, flag="--plot", writable=True)
    animate_path = _check_animate_path(args.animate)
    inp = _track_input(args)
    _check_methods_track_targets(args, inp.n_targets)
    show = not args.no_progress and not args.json and sys.stderr.isatty()
    iters = _iteration_options(args)
    _check_track_memory(inp, method_names, args, iters, plot=plot_path is not None)
    results = []
    model = inp.data["scenario"].model if "scenario" in inp.data else inp.data["model"]
    for m in method_names:
        # With the model actually tracked: a clutter map's or several targets' kernels are
        # compiled apart.
        warm_up(m, _method_options(m, args), measurement=model.measurement)
        with _progress(len(inp.scans), m, show) as tick:
            results.append(
                smcmc.track(
                    method=m,
                    seed=args.seed,
                    progress=tick,
                    **iters,
                    **_method_options(m, args),
                    **inp.data,
                )
            )
    # The results first: a figure that fails must not take them with it.
    if args.json:
        print(_track_json(results, compare=bool(args.compare)), flush=True)
    else:
        n_points = np.array([s.shape[0] for s in inp.scans])
        print(
            f"{len(inp.scans)} scans, {n_points.mean():.1f} points per scan on average "
            f"({inp.source}); seed {args.seed}"
        )
        print(_track_text(results, ratios=bool(args.compare)))
        sys.stdout.flush()
    if plot_path is not None:
        rc = _write_output("--plot", "figure", plot_path, args.json,
                           lambda: plotting.plot_result(plot_path, results[0], inp.scans))
        if rc:
            return rc
    if animate_path is not None:
        from smcmc.animation import animate

        return _write_output("--animate", "animation", animate_path, args.json,
                             lambda: animate(results[0], inp.scans, animate_path))
    return 0


def _check_animate_path(path: str | None) -> Path | None:
    """``--animate``'s file, checked before the tracking (a .gif in an existing folder)."""
    if path is None:
        return None
    from smcmc.animation import check_animation_path

    return check_animation_path(path, flag="--animate")


def _write_output(flag: str, noun: str, path: Path, quiet: bool, write) -> int:
    """Write ``--plot``'s figure or ``--animate``'s GIF (``write()``) after the results are
    printed; a failure is one line, the results staying valid."""
    try:
        write()
    except (ValueError, OSError, MemoryError) as exc:
        reason = _one_line(str(exc)) or type(exc).__name__
        print(
            f"{PROG}: error: {flag}: the {noun} {str(path)!r} could not be written "
            f"({reason}); the results above are complete",
            file=sys.stderr,
        )
        return EXIT_ERROR
    if not quiet:
        print(f"{noun} written to {path}")
    return 0


def _check_methods_track_targets(args: argparse.Namespace, k: int) -> None:
    """With ``K > 1`` targets every method run must be one of ``MULTI_TARGET_METHODS``."""
    from smcmc.tracking import MULTI_TARGET_METHODS

    if k == 1:
        return
    allowed = ", ".join(sorted(MULTI_TARGET_METHODS))
    for flag, names in (("--method", [args.method]), ("--compare", args.compare or [])):
        for m in names:
            if m not in MULTI_TARGET_METHODS:
                raise ValueError(
                    f"{flag} {m}: tracks one target, and the input has K = {k} targets; use one "
                    f"of: {allowed}"
                )


def _track_json(results: Sequence[smcmc.TrackResult], compare: bool) -> str:
    """The one JSON line of ``track --json``: the first result's summary (with ``K`` targets,
    its multi-target keys, :meth:`~smcmc.result.TrackResult.summary`), with ``compare`` the
    others' under ``compare``."""
    summary = results[0].summary()
    if compare:
        summary["compare"] = [r.summary() for r in results[1:]]
    return json.dumps(to_jsonable(summary, strict=True), default=str)


def _track_text(results: Sequence[smcmc.TrackResult], ratios: bool) -> str:
    """The table of ``track`` without ``--json``, then per result its audit line and, with
    ``K`` targets, its multi-target line."""
    lines = [_table(results, ratios=ratios)]
    for r in results:
        audit = r.diagnostics.get("audit")
        if audit:
            lines.append(
                f"audit ({r.method}): {sum(audit['disagreements'].values())} of "
                f"{audit['decisions']} decisions differ from exact MH "
                f"(fraction {audit['disagreement_fraction']:.4f}, delta {r.options['delta']})"
            )
        if np.ndim(r.estimates) == 3:
            lines.append(_multi_target_line(r))
    return "\n".join(lines)


def _multi_target_line(r: smcmc.TrackResult) -> str:
    s = r.summary()
    head = f"targets ({r.method}): K = {s['n_targets']}"
    if r.truth is None:
        return f"{head}; no truth, no GOSPA"
    g = s["gospa"]
    gospa = "GOSPA n/a" if g is None else (
        f"mean GOSPA {g['distance']:.4g} (c = {g['c']:.3g}; localisation "
        f"{g['localisation']:.4g}, missed {g['missed']:.4g}, false {g['false']:.4g})"
    )
    per_target = ", ".join(f"{x:.4f}" for x in s["assigned_rmse"])
    return (
        f"{head}, {gospa}, label swaps {s['label_swaps']}, RMSE per target (estimates "
        f"assigned to targets per scan) {per_target}"
    )


def _check_track_memory(
    inp: _TrackInput, method_names: Sequence[str], args: argparse.Namespace,
    iters: dict[str, Any], plot: bool,
) -> None:
    """Every method's run and the figure against the memory limit, before the first run.

    The copies of the scans are freed after each run, so the largest counts; the results
    (particles, per-move records) are kept side by side, so they add up.
    """
    n_points = [s.shape[0] for s in inp.scans]
    n_iter = iters.get("n_iter", _track_default("n_iter"))
    n_burn = iters.get("n_burn", _track_default("n_burn"))
    data: list[limits.Need] = []
    kept: list[limits.Need] = []
    for m in method_names:
        opts = {"n_particles": DEFAULT_N_PARTICLES, **_method_options(m, args)}
        needs = limits.track_needs(n_points, m, n_iter, n_burn, opts, n_targets=inp.n_targets)
        scans = [n for n in needs if n.name == "scans"]
        if sum(n.nbytes for n in scans) > sum(n.nbytes for n in data):
            data = scans
        kept += [n for n in needs if n.name != "scans"]
    limits.check_memory("tracking", [*data, *kept, *(limits.plot_needs(n_points) if plot else [])])


def _ratio(val: float | None, ref: float | None) -> str:
    if val is None or ref is None or not ref or not math.isfinite(val / ref):
        return "-"
    return f"{val / ref:.2f}"


def _table(results: Sequence[smcmc.TrackResult], ratios: bool) -> str:
    """Side-by-side summary; with ``ratios``, RMSE, cost and time relative to the first row."""
    head = ["method", "mean RMSE", "D", "likelihood evals", "seconds"]
    if ratios:
        head += ["RMSE ratio", "evals ratio", "time ratio"]
    ref = results[0]
    rows = []
    for r in results:
        rmse = r.mean_rmse
        row = [
            r.method,
            "-" if rmse is None else f"{rmse:.4f}",
            f"{r.subsample_fraction:.4f}",
            f"{r.likelihood_evaluations:,}",
            f"{r.seconds:.3f}",
        ]
        if ratios:
            row += [
                _ratio(rmse, ref.mean_rmse),
                _ratio(r.likelihood_evaluations, ref.likelihood_evaluations),
                _ratio(r.seconds, ref.seconds),
            ]
        rows.append(row)
    widths = [max(len(x) for x in col) for col in zip(head, *rows, strict=True)]

    def line(cells: Sequence[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = (c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True))
        return "  ".join([first, *rest])

    return "\n".join([line(head), *(line(r) for r in rows)])


# ----------------------------------------------------------------------------------------------

register_command(
    "simulate",
    "Simulate a scenario and write its scans (and truth) to a file.",
    _add_simulate_arguments,
    _run_simulate,
)
def _add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.benchmark_command import add_bench_arguments

    add_bench_arguments(parser)


def _run_bench(args: argparse.Namespace) -> int:
    from smcmc.benchmark_command import run_bench

    return run_bench(args)


def _add_experiment_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.experiments.commands import add_experiment_arguments

    add_experiment_arguments(parser)


def _run_experiment(args: argparse.Namespace) -> int:
    from smcmc.experiments.commands import run_experiment

    return run_experiment(args)


def _add_report_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.experiments.commands import add_report_arguments

    add_report_arguments(parser)


def _run_report(args: argparse.Namespace) -> int:
    from smcmc.experiments.commands import run_report

    return run_report(args)


register_command(
    "track",
    "Track a simulated scenario or scans from a file, and report accuracy and cost.",
    _add_track_arguments,
    _run_track,
)
register_command(
    "experiment",
    "Run one of the paper's studies (or a study file) in parallel, resumably, with its report.",
    _add_experiment_arguments,
    _run_experiment,
)
register_command(
    "report",
    "Write the Markdown report and figures of a results folder.",
    _add_report_arguments,
    _run_report,
)
register_command(
    "bench",
    "Benchmark every sampler configuration side by side; print the table, write CSV + figure.",
    _add_bench_arguments,
    _run_bench,
)

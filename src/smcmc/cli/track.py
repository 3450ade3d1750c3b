"""``smcmc track``: track a simulated scenario or scans from a file, and report accuracy and
cost; with ``--follow``, points as they arrive (:mod:`smcmc.tracking.follow`).

The inputs are assembled by :mod:`smcmc.tracking.inputs`; this module declares the arguments,
runs the methods and prints their results. Output paths are checked before the work, and a
figure that fails after the work does not hide the results: they are printed first.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smcmc.cli.common import EXIT_ERROR, PROG, add_scenario_arguments, one_line, seed_type
from smcmc.filters import declared_options, method, methods
from smcmc.models.base import STATE_DIM
from smcmc.options import Option
from smcmc.tracking import follow
from smcmc.tracking.batch import track
from smcmc.tracking.inputs import (
    check_methods_track_targets,
    check_track_memory,
    given_method_options,
    iteration_options,
    reject_unused_options,
    track_default,
    track_input,
    vector_type,
)
from smcmc.tracking.result import TrackResult, to_jsonable
from smcmc.tracking.warm import warm_up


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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``smcmc track``."""
    names = methods()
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
        type=seed_type,
        default=None,
        metavar="S",
        help="seed of the simulated scenario when no --scans is given (default: 0)",
    )
    data.add_argument(
        "--prior-mean",
        type=vector_type(STATE_DIM),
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
    default_method = track_default("method")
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
    filt.add_argument(
        "--seed", type=seed_type, default=0, metavar="S", help="filter seed (default: 0)"
    )
    n_iter, n_burn = track_default("n_iter"), track_default("n_burn")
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

    add_scenario_arguments(parser, per_target=True)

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
    """``--follow`` and its checkpoints (:mod:`smcmc.tracking.follow`)."""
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


@contextlib.contextmanager
def _progress(total: int, desc: str, enabled: bool) -> Iterator[Callable[[int], None] | None]:
    if not enabled:
        yield None
        return
    from tqdm import tqdm  # loaded only for a run that shows a bar

    with tqdm(total=total, desc=desc, unit="scan", file=sys.stderr, dynamic_ncols=True) as bar:
        yield lambda done: bar.update(done - bar.n)


def run(args: argparse.Namespace) -> int:
    """Run ``smcmc track`` (``--follow``: :func:`smcmc.tracking.follow.run_follow`)."""
    follow.check_follow_arguments(args)
    if args.follow is not None:
        return follow.run_follow(args)
    method_names = [args.method]
    for m in args.compare or ():
        if m not in method_names:
            method_names.append(m)
    reject_unused_options(args, method_names)
    plot_path = None
    if args.plot is not None:
        # matplotlib is loaded only for a run that draws.
        from smcmc.figures import plotting

        # Fail on a bad figure name or an unwritable folder before the tracking, not after it.
        plot_path = plotting.check_figure_path(args.plot, flag="--plot", writable=True)
    animate_path = _check_animate_path(args.animate)
    inp = track_input(args)
    check_methods_track_targets(args, inp.n_targets)
    show = not args.no_progress and not args.json and sys.stderr.isatty()
    iters = iteration_options(args)
    check_track_memory(inp, method_names, args, iters, plot=plot_path is not None)
    results = []
    model = inp.data["scenario"].model if "scenario" in inp.data else inp.data["model"]
    for m in method_names:
        # With the model actually tracked: a clutter map's or several targets' kernels are
        # compiled apart.
        warm_up(m, given_method_options(m, args), measurement=model.measurement)
        with _progress(len(inp.scans), m, show) as tick:
            results.append(
                track(
                    method=m,
                    seed=args.seed,
                    progress=tick,
                    **iters,
                    **given_method_options(m, args),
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
        from smcmc.figures.animation import animate

        return _write_output("--animate", "animation", animate_path, args.json,
                             lambda: animate(results[0], inp.scans, animate_path))
    return 0


def _check_animate_path(path: str | None) -> Path | None:
    """``--animate``'s file, checked before the tracking (a .gif in an existing folder)."""
    if path is None:
        return None
    from smcmc.figures.animation import check_animation_path

    return check_animation_path(path, flag="--animate")


def _write_output(flag: str, noun: str, path: Path, quiet: bool, write) -> int:
    """Write ``--plot``'s figure or ``--animate``'s GIF (``write()``) after the results are
    printed; a failure is one line, the results staying valid."""
    try:
        write()
    except (ValueError, OSError, MemoryError) as exc:
        reason = one_line(str(exc)) or type(exc).__name__
        print(
            f"{PROG}: error: {flag}: the {noun} {str(path)!r} could not be written "
            f"({reason}); the results above are complete",
            file=sys.stderr,
        )
        return EXIT_ERROR
    if not quiet:
        print(f"{noun} written to {path}")
    return 0


def _track_json(results: Sequence[TrackResult], compare: bool) -> str:
    """The one JSON line of ``track --json``: the first result's summary (with ``K`` targets,
    its multi-target keys, :meth:`~smcmc.tracking.result.TrackResult.summary`), with ``compare`` the
    others' under ``compare``."""
    summary = results[0].summary()
    if compare:
        summary["compare"] = [r.summary() for r in results[1:]]
    return json.dumps(to_jsonable(summary, strict=True), default=str)


def _track_text(results: Sequence[TrackResult], ratios: bool) -> str:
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


def _multi_target_line(r: TrackResult) -> str:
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


def _ratio(val: float | None, ref: float | None) -> str:
    if val is None or ref is None or not ref or not math.isfinite(val / ref):
        return "-"
    return f"{val / ref:.2f}"


def _table(results: Sequence[TrackResult], ratios: bool) -> str:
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

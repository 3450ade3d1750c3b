"""``smcmc simulate``: simulate a scenario and write its scans (and truth) to a file."""

from __future__ import annotations

import argparse
from pathlib import Path

from smcmc.atomic import check_output_path
from smcmc.cli.common import add_scenario_arguments, seed_type
from smcmc.data.io import FORMATS as SCAN_FORMATS
from smcmc.data.io import save_scenario, truth_format, write_scans, write_truth
from smcmc.data.presets import PRESETS
from smcmc.data.scenario import check_simulation, simulate
from smcmc.tracking.inputs import simulate_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``smcmc simulate``."""
    parser.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="output file: .npz holds the whole scenario (scans, truth, prior, model, config); "
        ".csv or .parquet hold the scans (columns scan,x,y)",
    )
    parser.add_argument(
        "--seed", type=seed_type, default=0, metavar="S", help="simulation seed (default: 0)"
    )
    parser.add_argument(
        "--truth-out",
        metavar="FILE",
        help="also write the true states (columns scan,x,y,vx,vy; with several targets "
        "scan,target,x,y,vx,vy) to this .csv or .parquet",
    )
    add_scenario_arguments(parser)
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


def run(args: argparse.Namespace) -> int:
    """Run ``smcmc simulate``: check the outputs, simulate, write, print one line."""
    out = Path(args.out)
    # Check every output name before simulating, so that no run leaves half of its files.
    if out.suffix.lower() not in SCAN_FORMATS:
        raise ValueError(f"--out must end in one of {', '.join(SCAN_FORMATS)}; got {out.name!r}")
    truth_out = None if args.truth_out is None else Path(args.truth_out)
    if truth_out is not None:
        truth_format(truth_out, "--truth-out")
        if truth_out.resolve() == out.resolve():
            raise ValueError("--truth-out must differ from --out")
    config = simulate_config(args)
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
    scenario = simulate(config, args.seed)
    n_points = int(scenario.n_points.sum())
    targets = "" if config.n_targets == 1 else f"{config.n_targets} targets, "
    if args.preset is not None:
        targets = f"preset {args.preset}, {targets}"
    what = f"{scenario.n_steps} scans ({targets}{n_points} points, seed {args.seed})"
    if out.suffix.lower() == ".npz":
        save_scenario(out, scenario)
        msg = f"wrote scenario: {what} with truth, prior, model and config to {out}"
    else:
        write_scans(out, scenario.scans)
        msg = f"wrote {what} to {out}"
    if truth_out is not None:
        write_truth(truth_out, scenario.truth, "--truth-out")
        msg += f"; truth to {truth_out}"
    print(msg)
    return 0

"""``smcmc bench``: run the benchmark suite, print its table, write CSV and the log-log figure.

``--suite main`` (default) is the suite of :data:`smcmc.bench.suite.CONFIGS` over the totals of
points per scan; ``--suite STUDY`` (a built-in study such as ``regimes``, or a study file) runs
that study's cells side by side in this process (:func:`smcmc.bench.suite.run_study_suite`),
with the study's own definition of the cells and methods.
"""

from __future__ import annotations

import argparse
import sys

from smcmc.atomic import atomic_write, check_output_folder
from smcmc.bench import suite as b

#: The quick preset: a smoke run of the suite's main rows in well under a minute.
QUICK = {"totals": (500.0, 2500.0), "seeds": 2, "n_steps": 5,
         "configs": ("standard", "standard-full", "paper", "delayed-exact", "fast")}
#: Defaults of the main suite's own options (None on the parser, so a study suite can tell
#: whether they were given).
MAIN_DEFAULTS = {"seed": 0, "audit_seeds": 2, "n_steps": 20}


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    from smcmc.experiments.study import builtin_studies

    names = b.config_names()
    parser.add_argument(
        "--suite", default=b.MAIN_SUITE, metavar="NAME",
        help=f"'{b.MAIN_SUITE}' (default): the configurations below over --totals; or a study "
        f"({', '.join(builtin_studies())}, or a .toml file) whose cells run side by side: "
        "RMSE paired with standard, lost-track rate, NEES, coverage, D, time ratio",
    )
    parser.add_argument(
        "--totals", type=float, nargs="+", default=None, metavar="M",
        help="main suite: mean points per scan, clutter:target 4:1 (default: "
        f"{' '.join(str(t) for t in b.DEFAULT_TOTALS)})",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, metavar="N",
        help=f"scenarios per total or per cell (default: {b.DEFAULT_SEEDS}; a study suite: "
        "the study's runs)",
    )
    parser.add_argument(
        "--configs", nargs="+", default=None, metavar="NAME",
        help=f"configurations to run, 'standard' always included (main suite: "
        f"{', '.join(names)}; a study suite: its method labels)",
    )
    parser.add_argument(
        "--cells", nargs="+", default=None, metavar="LABEL",
        help="study suite: the cells (setting labels) to run (default: all)",
    )
    parser.add_argument(
        "--out", default=None, metavar="DIR",
        help="folder of raw.csv, summary.csv (and for the main suite time_per_scan.png); a "
        "rerun resumes (default: bench-results, or bench-results-<study>)",
    )
    parser.add_argument(
        "--seed", type=int, default=None, metavar="S",
        help="root seed (default: 0, or the study's)",
    )
    parser.add_argument(
        "--audit-seeds", type=int, default=None, metavar="K",
        help="main suite: seeds on which subsampled configurations are audited (default: 2)",
    )
    parser.add_argument(
        "--n-steps", type=int, default=None, metavar="T",
        help="main suite: scans per scenario (default: 20)",
    )
    parser.add_argument(
        "--quick", action="store_true",
        help=f"smoke run: totals 500 2500, 2 seeds, 5 scans, configs {' '.join(QUICK['configs'])}"
        "; a study suite: the study's quick preset",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")


def run_bench(args: argparse.Namespace) -> int:
    if args.suite != b.MAIN_SUITE:
        return _run_study_bench(args)
    if args.cells is not None:
        raise ValueError(
            f"--cells: applies to a study suite (--suite regimes), not {b.MAIN_SUITE!r}"
        )

    def given(value, quick, default):
        if value is not None:
            return value
        return quick if args.quick else default

    totals = given(args.totals, QUICK["totals"], b.DEFAULT_TOTALS)
    n_seeds = given(args.seeds, QUICK["seeds"], b.DEFAULT_SEEDS)
    n_steps = given(args.n_steps, QUICK["n_steps"], MAIN_DEFAULTS["n_steps"])
    names = given(args.configs, QUICK["configs"], b.config_names())
    unknown = [n for n in names if n not in b.config_names()]
    if unknown:
        raise ValueError(
            f"--configs: unknown configuration {unknown[0]!r} (choose from "
            f"{', '.join(b.config_names())})"
        )
    if b.REFERENCE not in names:
        names = (b.REFERENCE, *names)
    configs = [c for c in b.CONFIGS if c.name in names]
    from smcmc.figures.plotting import check_figure_path, plot_bench

    out = args.out or "bench-results"
    # Every output is checked before the suite runs: a folder that takes files, a figure name.
    check_output_folder(out, "--out")
    figure = check_figure_path(f"{out}/time_per_scan.png", flag="--out")
    say = None if args.no_progress else (lambda s: print(s, file=sys.stderr, flush=True))
    seed = MAIN_DEFAULTS["seed"] if args.seed is None else args.seed
    audit_seeds = MAIN_DEFAULTS["audit_seeds"] if args.audit_seeds is None else args.audit_seeds
    raw = b.run_suite(
        out, totals=totals, n_seeds=n_seeds, configs=configs, seed=seed,
        audit_seeds=audit_seeds, n_steps=n_steps, progress=say,
    )
    raw = raw[raw["config"].isin(names) & raw["total"].isin([float(t) for t in totals])]
    summary = b.summarise(raw)
    slopes = b.slopes(summary)
    info = b.machine()
    floor = b.compiled_floor_ns()
    # The table first: a file that cannot be written must not take the results with it.
    print(b.format_table(summary, info))
    print()
    print("log-log slope of seconds per scan against M:")
    for name, val in slopes.items():
        print(f"  {name:<20} {val:6.3f}")
    # Per term: the full sums' sampler evaluates what the bare loop does; the indexed one
    # evaluates only near points, each an exp and a log, so both are printed.
    costs = []
    for name in (b.FULL_REFERENCE, b.REFERENCE):
        std = raw[raw["config"] == name]
        if len(std):
            per_term = 1e9 * std["seconds"].sum() / (std["evaluations_per_scan"] * n_steps).sum()
            costs.append(f"{name}: {per_term:.1f} ns per term ({per_term / floor:.2f}x)")
    print(f"compiled-loop floor: {floor:.1f} ns per term; " + "; ".join(costs), flush=True)
    title = f"{info['cores']} cores, {info['cpu']}"
    return _write_outputs(out, [
        ("summary.csv", lambda: _write_frame(f"{out}/summary.csv", summary, index=False)),
        ("slopes.csv", lambda: _write_frame(
            f"{out}/slopes.csv", slopes.rename_axis("config"), index=True)),
        ("time_per_scan.png", lambda: plot_bench(figure, summary, slopes.to_dict(), title=title)),
    ])


def _write_frame(path: str, frame, index: bool) -> None:
    atomic_write(path, lambda tmp: frame.to_csv(tmp, index=index))


def _write_outputs(out: str, writers) -> int:
    """Write each output (atomically), say which were written, and report the first that
    failed as one line on stderr (exit code 2); the results are printed before."""
    written, failed = ["raw.csv"], None
    for name, write in writers:
        try:
            write()
            written.append(name)
        except (ValueError, OSError, MemoryError) as exc:
            if failed is None:
                failed = f"{out}/{name} could not be written ({' '.join(str(exc).split())})"
    print(f"wrote {out}/{', '.join(written)}")
    if failed is not None:
        print(f"smcmc: error: {failed}; the results above are complete", file=sys.stderr)
        return 2
    return 0


def _run_study_bench(args: argparse.Namespace) -> int:
    """``--suite STUDY``: the study's cells side by side, and the calibration table."""
    from smcmc.experiments.study import load_study
    from smcmc.experiments.summary import summary_table

    for flag, value in (("--totals", args.totals), ("--n-steps", args.n_steps),
                        ("--audit-seeds", args.audit_seeds)):
        if value is not None:
            raise ValueError(f"{flag}: applies to --suite {b.MAIN_SUITE} only, not {args.suite!r}")
    study = load_study(args.suite)
    if args.quick:
        study = study.quick_preset()
    if args.seed is not None:
        study = study.replace(seed=args.seed)
    if args.seeds is not None:
        study = study.replace(runs=args.seeds)
    out = args.out or f"bench-results-{study.name}" + ("-quick" if study.quick else "")
    check_output_folder(out, "--out")
    say = None if args.no_progress else (lambda s: print(s, file=sys.stderr, flush=True))
    raw = b.run_study_suite(out, study, cells=args.cells, methods=args.configs, progress=say)
    order = [m.label for m in study.methods if m.label in set(raw["method"])]
    summary = summary_table(raw, order, study.reference)
    if study.quick:
        print("QUICK PRESET: a smoke test of the pipeline, not the study's parameters")
    print(b.format_study_table(summary, study.reference, b.machine()))
    print()
    print(
        f"{study.runs} seed(s) per cell, every method of a scenario run back to back in this "
        f"process; ΔRMSE: paired difference to {study.reference} in % ± se; lost: runs with a "
        "position error above 5 sigma_z after scan 3; NEES: 4 when calibrated; cov50/cov90: "
        f"coverage of the 50/90 % position ellipses; time: median paired ratio to "
        f"{study.reference}", flush=True
    )
    return _write_outputs(out, [
        ("summary.csv", lambda: _write_frame(f"{out}/summary.csv", summary, index=False)),
    ])

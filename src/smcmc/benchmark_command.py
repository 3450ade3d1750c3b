"""``smcmc bench``: run the benchmark suite, print its table, write CSV and the log-log figure."""

from __future__ import annotations

import argparse
import sys

from smcmc import benchmark as b

#: The quick preset: a smoke run of the suite's main rows in well under a minute.
QUICK = {"totals": (500.0, 2500.0), "seeds": 2, "n_steps": 5,
         "configs": ("standard", "paper", "delayed-exact", "fast")}


def add_bench_arguments(parser: argparse.ArgumentParser) -> None:
    names = b.config_names()
    parser.add_argument(
        "--totals", type=float, nargs="+", default=None, metavar="M",
        help="mean points per scan, clutter:target 4:1 (default: "
        f"{' '.join(str(t) for t in b.DEFAULT_TOTALS)})",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, metavar="N",
        help=f"scenarios per total (default: {b.DEFAULT_SEEDS})",
    )
    parser.add_argument(
        "--configs", nargs="+", choices=names, default=None, metavar="NAME",
        help=f"configurations to run, 'standard' always included ({', '.join(names)})",
    )
    parser.add_argument(
        "--out", default="bench-results", metavar="DIR",
        help="folder of raw.csv, summary.csv and time_per_scan.png; a rerun resumes "
        "(default: bench-results)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default: 0)")
    parser.add_argument(
        "--audit-seeds", type=int, default=2, metavar="K",
        help="seeds on which subsampled configurations are audited (default: 2)",
    )
    parser.add_argument(
        "--n-steps", type=int, default=None, metavar="T", help="scans per scenario (default: 20)"
    )
    parser.add_argument(
        "--quick", action="store_true",
        help=f"smoke run: totals 500 2500, 2 seeds, 5 scans, configs {' '.join(QUICK['configs'])}",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")


def run_bench(args: argparse.Namespace) -> int:
    def given(value, quick, default):
        if value is not None:
            return value
        return quick if args.quick else default

    totals = given(args.totals, QUICK["totals"], b.DEFAULT_TOTALS)
    n_seeds = given(args.seeds, QUICK["seeds"], b.DEFAULT_SEEDS)
    n_steps = given(args.n_steps, QUICK["n_steps"], 20)
    names = given(args.configs, QUICK["configs"], b.config_names())
    if b.REFERENCE not in names:
        names = (b.REFERENCE, *names)
    configs = [c for c in b.CONFIGS if c.name in names]
    from smcmc.plotting import check_figure_path, plot_bench

    figure = check_figure_path(f"{args.out}/time_per_scan.png")
    say = None if args.no_progress else (lambda s: print(s, file=sys.stderr, flush=True))
    raw = b.run_suite(
        args.out, totals=totals, n_seeds=n_seeds, configs=configs, seed=args.seed,
        audit_seeds=args.audit_seeds, n_steps=n_steps, progress=say,
    )
    raw = raw[raw["config"].isin(names) & raw["total"].isin([float(t) for t in totals])]
    summary = b.summarise(raw)
    slopes = b.slopes(summary)
    info = b.machine()
    floor = b.compiled_floor_ns()
    summary.to_csv(f"{args.out}/summary.csv", index=False)
    slopes.rename_axis("config").to_csv(f"{args.out}/slopes.csv")
    title = f"{info['cores']} cores, {info['cpu']}"
    plot_bench(figure, summary, slopes.to_dict(), title=title)
    print(b.format_table(summary, info))
    print()
    print("log-log slope of seconds per scan against M:")
    for name, val in slopes.items():
        print(f"  {name:<20} {val:6.3f}")
    std = raw[raw["config"] == b.REFERENCE]
    per_term = 1e9 * std["seconds"].sum() / (std["evaluations_per_scan"] * n_steps).sum()
    print(f"compiled-loop floor: {floor:.1f} ns per term; standard sampler: {per_term:.1f} ns "
          f"per term ({per_term / floor:.2f}x the floor)")
    print(f"wrote {args.out}/raw.csv, summary.csv, slopes.csv, time_per_scan.png")
    return 0

"""The paper's subsampled algorithm vs standard sequential MCMC: where the time goes.

``smcmc bench`` compares every configuration; this script decomposes the cost of the paper's
variant (``method="subsampled", variant="paper"``) alone.

For each mean total of points per scan (clutter : target = 4 : 1) and each seed, both samplers
track the *same* simulated scenario; the script prints D, the real evaluation ratio, the
wall-time ratio subsampled / standard (median over seeds), the RMSE of both (mean and standard
error over seeds), and a cost decomposition: nanoseconds per sampled point of the subsampled
sampler against nanoseconds per term of the standard one, and looks per decision.

    python benchmarks/bench_subsampled.py [--totals 500 2500 10000] [--seeds 10] [--csv F]
"""

from __future__ import annotations

import argparse

import pandas as pd

import smcmc
from smcmc.bench.suite import machine as bench_machine


def machine() -> str:
    m = bench_machine()
    return f"{m['cores']} cores, {m['cpu']}, Python {m['python']}"


def run(totals: list[int], n_seeds: int, options: dict) -> pd.DataFrame:
    # Compile (or load from the on-disk cache) before timing anything.
    warm = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2), seed=0)
    for method in ("standard", "subsampled"):
        smcmc.track(
            warm, method=method, n_iter=20, n_burn=5, **(options if method != "standard" else {})
        )
    rows = []
    for total in totals:
        cfg = smcmc.ScenarioConfig(lambda_target=total / 5.0, lambda_clutter=4.0 * total / 5.0)
        for seed in range(n_seeds):
            sc = smcmc.simulate(cfg, seed=1000 + seed)
            std = smcmc.track(sc, method="standard", seed=seed)
            sub = smcmc.track(sc, method="subsampled", seed=seed, **options)
            sizes = sub.diagnostics["sample_sizes"]
            rows.append(
                {
                    "total": total,
                    "seed": seed,
                    "rmse_standard": std.mean_rmse,
                    "rmse_subsampled": sub.mean_rmse,
                    "D": sub.subsample_fraction,
                    "eval_ratio": sub.likelihood_evaluations / std.likelihood_evaluations,
                    "work_ratio": (
                        sub.likelihood_evaluations + sub.diagnostics["gradient_evaluations"]
                    )
                    / std.likelihood_evaluations,
                    "time_ratio": sub.seconds / std.seconds,
                    "seconds_standard": std.seconds,
                    "seconds_subsampled": sub.seconds,
                    "ns_per_term_standard": 1e9 * std.seconds / std.likelihood_evaluations,
                    "ns_per_sampled_point": 1e9 * sub.seconds / sizes.sum(),
                    "ns_per_evaluation_subsampled": 1e9 * sub.seconds / sub.likelihood_evaluations,
                    "looks_joint": sub.diagnostics["mean_looks_joint"],
                    "looks_refine": sub.diagnostics["mean_looks_refine"],
                    "exact_refine": sub.diagnostics["exact_fraction_refine"],
                }
            )
    return pd.DataFrame(rows)


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    g = df.groupby("total")
    out = pd.DataFrame(
        {
            "D": g["D"].mean(),
            "eval_ratio": g["eval_ratio"].mean(),
            "work_ratio": g["work_ratio"].mean(),
            "time_ratio_median": g["time_ratio"].median(),
            "rmse_std": g["rmse_standard"].mean(),
            "rmse_std_se": g["rmse_standard"].sem(),
            "rmse_sub": g["rmse_subsampled"].mean(),
            "rmse_sub_se": g["rmse_subsampled"].sem(),
            "rmse_ratio_paired": g.apply(
                lambda d: d["rmse_subsampled"].mean() / d["rmse_standard"].mean()
            ),
            "s_std_median": g["seconds_standard"].median(),
            "s_sub_median": g["seconds_subsampled"].median(),
            "ns_term_std": g["ns_per_term_standard"].median(),
            "ns_point_sub": g["ns_per_sampled_point"].median(),
            "looks_jd": g["looks_joint"].mean(),
            "looks_ref": g["looks_refine"].mean(),
            "exact_ref": g["exact_refine"].mean(),
        }
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--totals", type=int, nargs="+", default=[500, 2500, 10000])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--bound", default="taylor", choices=["taylor", "data-free", "tighter"])
    ap.add_argument("--no-cache", action="store_true")
    ap.add_argument("--csv", help="write the per-seed rows here")
    args = ap.parse_args()
    options = {"variant": "paper", "bound": args.bound, "cache": not args.no_cache}
    print(f"machine: {machine()}; options: {options}")
    df = run(args.totals, args.seeds, options)
    if args.csv:
        df.to_csv(args.csv, index=False)
    with pd.option_context("display.width", 200, "display.max_columns", 30, "display.precision", 4):
        print(summarise(df).to_string())


if __name__ == "__main__":
    main()

"""A target crossing a clutter hot spot, tracked with a clutter map.

The clutter is a uniform background (0.05 points per unit area, the paper's 2000 over
[-100, 100]^2) plus a Gaussian bump 40 times denser, centred where the target crosses the
middle of the region (the default trajectory passes the origin at scan 10). The tracker's
likelihood knows the map (:class:`smcmc.models.MappedClutterLikelihood`). Each seed runs
the exact standard sampler, the fast subsampled one (with its decision audit) and exact delayed
acceptance on the map model, and the standard sampler with the uniform model at the map's mean
intensity (mis-specified) on the same scans. The subsampled sampler is timed without its audit;
the audit (every decision checked against the exact one) is a second, untimed run.

Run::

    PYTHONPATH=src python examples/clutter_hotspot.py --seeds 10
"""

from __future__ import annotations

import argparse
import os
import platform

import numpy as np

import smcmc
from smcmc import filters
from smcmc.models import PoissonClutterLikelihood, TrackingModel
from smcmc.models.clutter_map import ClutterMap

BACKGROUND = 0.05  # points per unit area: the paper's lambda_C / A_C
BUMP = 40.0  # the hot spot's peak is BUMP + 1 times the background
BUMP_SD = 8.0  # its spread, in units of the measurement sd
LAMBDA_TARGET = 20.0
N_ITER, N_BURN = 500, 125


def hotspot_map() -> ClutterMap:
    return ClutterMap.from_function(
        lambda x, y: BACKGROUND * (1.0 + BUMP * np.exp(-(x * x + y * y) / (2 * BUMP_SD**2))),
        (-100.0, 100.0, -100.0, 100.0),
        (200, 200),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--n-steps", type=int, default=20)
    args = parser.parse_args()

    cmap = hotspot_map()
    config = smcmc.ScenarioConfig(
        n_steps=args.n_steps, lambda_target=LAMBDA_TARGET, clutter_map=cmap
    )
    mapped = config.model.measurement
    # The uniform model an engineer would fit: the map's mean intensity over its extent.
    uniform = PoissonClutterLikelihood(LAMBDA_TARGET, cmap.expected_count, cmap.area)
    runs = {
        "standard": ("map", {"method": "standard"}),
        "subsampled": ("map", {"method": "subsampled"}),
        "delayed": ("map", {"method": "delayed"}),
        "standard (uniform)": ("uniform", {"method": "standard"}),
    }
    # Compile (or load) every kernel for both models before any timing.
    for model_name, kw in runs.values():
        opts = {k: v for k, v in kw.items() if k != "method"}
        filters.warm_up(kw["method"], opts, measurement=mapped if model_name == "map" else None)
    filters.warm_up("subsampled", {"audit": True}, measurement=mapped)

    rows: dict[str, dict[str, list]] = {k: {"rmse": [], "lost": [], "D": [], "audit": [],
                                            "ratio": []} for k in runs}
    for seed in range(args.seeds):
        sc = smcmc.simulate(config, seed=1000 + seed)
        sc_uniform = smcmc.Scenario(
            TrackingModel(sc.model.motion, uniform), sc.scans, sc.prior_mean, sc.prior_cov,
            sc.truth,
        )
        seconds = {}
        for name, (model_name, kw) in runs.items():
            res = smcmc.track(sc if model_name == "map" else sc_uniform, seed=seed,
                              n_iter=N_ITER, n_burn=N_BURN, **kw)
            seconds[name] = res.seconds
            r = rows[name]
            r["rmse"].append(res.mean_rmse)
            r["lost"].append(bool(smcmc.lost_track(res.estimates, sc.truth, mapped.meas_cov)))
            r["D"].append(res.subsample_fraction)
            audit = np.nan
            if kw["method"] == "subsampled":
                audited = smcmc.track(sc, seed=seed, n_iter=N_ITER, n_burn=N_BURN, audit=True,
                                      **kw)
                audit = audited.diagnostics["audit"]["disagreement_fraction"]
            r["audit"].append(audit)
        for name in runs:
            rows[name]["ratio"].append(seconds[name] / seconds["standard"])

    pts = np.mean([n for n in sc.n_points])
    print(f"{args.seeds} seeds x {args.n_steps} scans, ~{pts:.0f} points per scan in the last "
          f"scenario; map c in [{cmap.c_min:g}, {cmap.c_max:g}], {cmap.expected_count:.0f} "
          f"clutter points per scan; lambda_target {LAMBDA_TARGET:g}; N = {N_ITER}")
    print(f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
          f"numpy {np.__version__}")
    print()
    print("| method | model | mean RMSE (mean over seeds) | lost tracks | D | audit "
          "disagreement | time / standard (median) |")
    print("|---|---|---|---|---|---|---|")
    for name, (model_name, _) in runs.items():
        r = rows[name]
        audit = np.nanmean(r["audit"]) if np.any(np.isfinite(r["audit"])) else float("nan")
        audit_text = "-" if np.isnan(audit) else f"{audit:.4f}"
        print(f"| {name.split()[0]} | {model_name} | {np.mean(r['rmse']):.3f} | "
              f"{sum(r['lost'])}/{args.seeds} | {np.mean(r['D']):.3f} | {audit_text} | "
              f"{np.median(r['ratio']):.2f} |")


if __name__ == "__main__":
    main()

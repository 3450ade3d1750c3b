"""Streaming latency: ``Tracker.update`` per scan against ``track()``'s time per scan.

Usage::

    python benchmarks/streaming_latency.py [--method M] [--repeats R] [--scans T]
                                           [--n-iter N] [--sizes 2500,10000]

At each scan size (the paper's default scenario, 500 target + 2000 clutter points a scan, and
the same with 9500 clutter points for 10^4), one process runs, for every repeat, the same
simulated recording of ``T`` scans with the same seed both ways, in alternating order:
``track()`` (its ``seconds``, the filtering loop without loading and validation, over ``T``)
and a :class:`smcmc.Tracker` fed scan by scan (per scan the whole ``update()`` call, which
also validates the points and builds the scan's record, and its ``seconds``, the filtering step
alone). The numbers of the two are checked to be equal bit for bit. Printed: medians over the
repeats of the per-scan times, and the median of the paired ratios update / track.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import smcmc
from smcmc.tracking.warm import warm_up

#: Scan size -> clutter rate, with the paper's 500 target points a scan.
CLUTTER_FOR = {2500: 2000.0, 10_000: 9500.0}


def _one(sc, method, seed, n_iter, n_burn, order):
    out = {}
    for what in order:
        if what == "track":
            r = smcmc.track(sc, method=method, seed=seed, n_iter=n_iter, n_burn=n_burn)
            out["track"] = r.seconds / sc.n_steps
            out["est"] = r.estimates
        else:
            tr = smcmc.Tracker(sc.model, sc.prior_mean, sc.prior_cov, method=method, seed=seed,
                               n_iter=n_iter, n_burn=n_burn)
            walls, steps, est = [], [], []
            for s, t in zip(sc.scans, sc.times if sc.times is not None else sc.scans,
                            strict=True):
                start = time.perf_counter()
                up = tr.update(s, None if sc.times is None else t)
                walls.append(time.perf_counter() - start)
                steps.append(up.seconds)
                est.append(up.mean)
            out["update"] = float(np.mean(walls))
            out["step"] = float(np.mean(steps))
            out["est_stream"] = np.stack(est)
    if not np.array_equal(out["est"], out["est_stream"]):
        raise SystemExit("the tracker's estimates differ from track()'s")
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--method", default="subsampled", help="method (default: subsampled, "
                   "the Tracker's default)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--scans", type=int, default=10)
    p.add_argument("--n-iter", type=int, default=500)
    p.add_argument("--sizes", default="2500,10000")
    args = p.parse_args(argv)
    n_iter, n_burn = args.n_iter, args.n_iter * 125 // 500
    sizes = [int(x) for x in args.sizes.split(",")]
    warm_up(args.method)
    print(f"method {args.method}, N = {n_iter}, N_burn = {n_burn}, {args.scans} scans a run, "
          f"{args.repeats} paired repeats; milliseconds per scan, medians")
    print("| points a scan | track() | Tracker.update() | its step | update / track | "
          "step / track |")
    print("|---|---|---|---|---|---|")
    for m in sizes:
        cfg = smcmc.ScenarioConfig(n_steps=args.scans, lambda_clutter=CLUTTER_FOR.get(
            m, m - 500.0))
        rows = []
        for r in range(args.repeats):
            sc = smcmc.simulate(cfg, seed=1000 + r)
            order = ("track", "stream") if r % 2 == 0 else ("stream", "track")
            rows.append(_one(sc, args.method, r, n_iter, n_burn, order))
        tr = np.array([x["track"] for x in rows])
        up = np.array([x["update"] for x in rows])
        st = np.array([x["step"] for x in rows])
        print(f"| {m:,} | {1e3 * np.median(tr):.2f} | {1e3 * np.median(up):.2f} | "
              f"{1e3 * np.median(st):.2f} | {np.median(up / tr):.3f} | "
              f"{np.median(st / tr):.3f} |", flush=True)


if __name__ == "__main__":
    main()

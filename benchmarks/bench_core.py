"""Speed of the core filters at the paper's defaults (a benchmark, not a test).

Prints, for one standard sequential MCMC run (Algorithm 1, N = 500, N_burn = 125) and one
bootstrap particle filter run with 500 particles, on the paper's scenario (20 scans of about
2500 points):

* the first call in a fresh process, with numba's on-disk cache warm ("first, disk cache") and
  with an empty cache (``NUMBA_CACHE_DIR`` set to a fresh temporary folder: "first, cold",
  i.e. including compilation), each measured in its own subprocess;
* the median of ``--repeats`` later calls in this process ("steady");

each as seconds, likelihood-term evaluations, and evaluations per second (millions). It also
times the compiled ``loglik_sum`` alone over one 2500-point scan to give nanoseconds per term,
the figure DESIGN.md compares against the ~14 ns physical limit.

Usage::

    .venv/bin/python benchmarks/bench_core.py [--repeats 5] [--csv PATH] [--no-cold]

Absolute seconds drift on shared machines; quote ratios measured in one run, with the
machine line printed at the top.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import smcmc
from smcmc.bench.suite import machine as bench_machine
from smcmc.kernels.likelihoods.uniform import loglik_sum  # the uniform model's own loop

SCENARIO_SEED = 1
TRACK_SEED = 2
N_PARTICLES = 500


def machine() -> dict[str, str]:
    m = bench_machine()
    return {
        "cpu_count": str(m["cores"]),
        "cpu_model": m["cpu"],
        "python": m["python"],
        "numpy": m["numpy"],
        "numba": m["numba"],
        "smcmc": smcmc.__version__,
        "platform": platform.platform(),
    }


def _scenario():
    return smcmc.simulate(smcmc.ScenarioConfig(), seed=SCENARIO_SEED)


def _standard(scenario):
    return smcmc.track(scenario, method="standard", seed=TRACK_SEED, n_iter=500, n_burn=125)


def _bootstrap(scenario):
    return smcmc.track(scenario, method="bootstrap", seed=TRACK_SEED, n_particles=N_PARTICLES)


RUNS = {"standard": _standard, f"bootstrap (N_p={N_PARTICLES})": _bootstrap}


def _timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - start, out


def child() -> None:
    """Run in a fresh interpreter: time the first call of every run, print one JSON line."""
    scenario = _scenario()
    out = {}
    for name, fn in RUNS.items():
        sec, res = _timed(fn, scenario)
        out[name] = {"seconds": sec, "evaluations": res.likelihood_evaluations}
    print(json.dumps(out))


def first_call(cold: bool) -> dict:
    env = dict(os.environ)
    tmp = None
    if cold:
        tmp = tempfile.TemporaryDirectory(prefix="smcmc-numba-cache-")
        env["NUMBA_CACHE_DIR"] = tmp.name
    try:
        proc = subprocess.run(
            [sys.executable, __file__, "--child"],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    finally:
        if tmp is not None:
            tmp.cleanup()
    return json.loads(proc.stdout.strip().splitlines()[-1])


def steady(repeats: int) -> dict:
    scenario = _scenario()
    out = {}
    for name, fn in RUNS.items():
        fn(scenario)  # warm-up: compile or load from the disk cache
        times, evals = [], None
        for _ in range(repeats):
            sec, res = _timed(fn, scenario)
            times.append(sec)
            evals = res.likelihood_evaluations
        out[name] = {"seconds": statistics.median(times), "evaluations": evals, "all": times}
    return out


def loglik_ns_per_term(repeats: int, calls: int = 2000) -> tuple[float, int]:
    """Median over ``repeats`` of the time per term of ``loglik_sum`` on scan 1 (~2500 points).

    The Python-to-numba dispatch costs a few hundred ns per call, under 1% of one call here.
    """
    scenario = _scenario()
    z = scenario.scans[0]
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    rec = scenario.model.measurement.kernel_record
    px, py = float(scenario.truth[0, 0]), float(scenario.truth[0, 1])
    loglik_sum(rec, zx, zy, px, py)  # compile / load
    per = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(calls):
            loglik_sum(rec, zx, zy, px + 1e-6 * i, py)
        per.append((time.perf_counter() - start) / (calls * zx.size))
    return statistics.median(per) * 1e9, int(zx.size)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="later calls to take the median of")
    ap.add_argument("--csv", type=Path, help="also write the table to this CSV file")
    ap.add_argument("--no-cold", action="store_true", help="skip the empty-cache subprocess")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child()
        return 0
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")

    info = machine()
    print(
        f"machine: {info['cpu_count']} CPUs, {info['cpu_model']}; python {info['python']}, "
        f"numpy {info['numpy']}, numba {info['numba']}, smcmc {info['smcmc']}"
    )
    print("scenario: paper defaults (20 scans, lambda_X=500, lambda_C=2000), seed 1\n")

    # Steady state first: it also fills the default on-disk cache for the "disk cache" child.
    rows = []
    results = {f"steady (median of {args.repeats})": steady(args.repeats)}
    results["first call, disk cache"] = first_call(cold=False)
    if not args.no_cold:
        results["first call, cold (compiles)"] = first_call(cold=True)
    for phase, per_run in results.items():
        for name, r in per_run.items():
            rows.append(
                {
                    "run": name,
                    "phase": phase,
                    "seconds": r["seconds"],
                    "evaluations": r["evaluations"],
                    "mevals_per_s": r["evaluations"] / r["seconds"] / 1e6,
                }
            )
    ns, m = loglik_ns_per_term(args.repeats)
    rows.append(
        {
            "run": f"loglik_sum alone (M={m})",
            "phase": f"median of {args.repeats}",
            "seconds": ns * m * 1e-9,
            "evaluations": m,
            "mevals_per_s": 1e3 / ns,
        }
    )

    header = f"{'run':<28} {'phase':<30} {'seconds':>9} {'evaluations':>13} {'Meval/s':>9}"
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['run']:<28} {r['phase']:<30} {r['seconds']:>9.4g} {r['evaluations']:>13,d} "
            f"{r['mevals_per_s']:>9.1f}"
        )
    print(f"\nloglik_sum: {ns:.2f} ns per term ({1e3 / ns:.1f} million terms/s on one core)")
    steady_std = results[f"steady (median of {args.repeats})"]["standard"]
    print("standard steady runs (s): " + ", ".join(f"{t:.3f}" for t in steady_std["all"]))

    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[*rows[0], *info])
            w.writeheader()
            for r in rows:
                w.writerow({**r, **info})
        print(f"wrote {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

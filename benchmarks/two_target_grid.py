"""The K-target samplers against the exact one-scan posterior of two targets, with and without
the label exchange, at 4000 and at the default 500 iterations.

Usage::

    python benchmarks/two_target_grid.py

Prints, for each of the 16 data sets of ``tests/filters/test_two_target_grid.py`` and each of
``standard``, ``delayed`` and the fast ``subsampled``, the largest miss of the posterior mean
over the four position coordinates, in exact posterior sds (the grid of
``tests/two_target_grid.py``), then the worst over the data sets. The seeds at 4000 iterations
with the exchange are the test's.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tests" / "filters")]

import test_two_target_grid as grid  # noqa: E402


def main() -> None:
    print("| prior | λ_X | s | method | exchange, 4000 it | no exchange, 4000 it "
          "| exchange, 500 it | no exchange, 500 it |")
    print("|---|---|---|---|---|---|---|---|")
    worst: dict[tuple, float] = {}
    for cell in grid.CELLS:
        model, means, cov, z, prev, truth = grid._case(*cell)
        exact = grid._exact(model, z, prev, cell[1], truth)
        for s, method in enumerate(("standard", "delayed", "subsampled")):
            misses = []
            for n_iter in (4000, 500):
                grid.N_ITER, grid.N_BURN = n_iter, n_iter // 4
                for exchange in (True, False):
                    miss = grid._miss(grid._run(method, model, means, cov, z, prev, 10 + s,
                                                exchange=exchange), exact)
                    misses.append(miss)
                    key = (method, n_iter, exchange)
                    worst[key] = max(worst.get(key, 0.0), miss)
            print(f"| {cell[0]} | {cell[1]:g} | {cell[2]:g} | {method} | "
                  + " | ".join(f"{m:.2f}" for m in misses) + " |", flush=True)
    print()
    for (method, n_iter, exchange), miss in sorted(worst.items()):
        print(f"{method:10s} {n_iter:5d} iterations, exchange={exchange!s:5s}: worst {miss:.2f} sd")


if __name__ == "__main__":
    main()
